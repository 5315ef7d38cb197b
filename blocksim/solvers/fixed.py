"""Fixed-step explicit Runge-Kutta methods over preallocated arrays.

Each method advances ``x' = f(t, x)`` by one step ``h`` given ``k1 = f(t, x)``
(the driver already has it from the accepted point, and writes it into the
method's own ``k1`` array). The right-hand side is
``f(t)`` evaluated at the state the method writes into ``stage`` (the run
context's own state view, so no copy is made); ``f`` may return the same array
on every call, and the methods copy what they keep.
"""

from __future__ import annotations

import numpy as np

__all__ = ["FIXED_METHODS", "Euler", "Heun", "RK4"]


class Euler:
    """Forward Euler, order 1: ``x + h k1``."""

    order = 1

    def __init__(self, n):
        self.k1 = np.zeros(n)

    def step(self, f, stage, t, x, h, k1, out):
        """Write the state at ``t + h`` into ``out``."""
        np.multiply(k1, h, out=out)
        out += x


class Heun:
    """Heun's method (explicit trapezoid), order 2."""

    order = 2

    def __init__(self, n):
        self.k1 = np.zeros(n)
        self.k2 = np.zeros(n)

    def step(self, f, stage, t, x, h, k1, out):
        k2 = self.k2
        np.multiply(k1, h, out=stage)
        stage += x
        np.copyto(k2, f(t + h))
        np.add(k1, k2, out=out)
        out *= 0.5 * h
        out += x


class RK4:
    """The classical fourth-order Runge-Kutta method."""

    order = 4
    _WEIGHTS = np.array([1.0, 2.0, 2.0, 1.0])

    def __init__(self, n):
        self.K = np.zeros((4, n))      # k1 .. k4, one row each
        self.k1 = self.K[0]

    def step(self, f, stage, t, x, h, k1, out):
        K = self.K
        if k1 is not self.k1:
            np.copyto(self.k1, k1)
        half = 0.5 * h
        np.multiply(K[0], half, out=stage)
        stage += x
        np.copyto(K[1], f(t + half))
        np.multiply(K[1], half, out=stage)
        stage += x
        np.copyto(K[2], f(t + half))
        np.multiply(K[2], h, out=stage)
        stage += x
        np.copyto(K[3], f(t + h))
        # out = x + h/6 (k1 + 2 k2 + 2 k3 + k4): one product for the weighted sum
        np.dot(self._WEIGHTS, K, out=out)
        out *= h / 6.0
        out += x


FIXED_METHODS = {"euler": Euler, "heun": Heun, "rk4": RK4}
