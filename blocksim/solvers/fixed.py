"""Fixed-step explicit Runge-Kutta methods over preallocated arrays.

Each method advances ``x' = f(t, x)`` by one step ``h`` given ``k1 = f(t, x)``
(the driver already has it from the accepted point, and writes it into the
method's own ``k1`` array). The right-hand side is
``f(t)`` evaluated at the state the method writes into ``stage`` (the run
context's own state view, so no copy is made); ``f`` may return the same array
on every call, and the methods copy what they keep. Without states a step
evaluates nothing (its stages have nothing to integrate).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["FIXED_METHODS", "Euler", "Heun", "RK4", "FixedStepSolver"]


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
        if not out.size:        # no states: the stages have nothing to integrate
            return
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
        if not out.size:        # no states: the stages have nothing to integrate
            return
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


class FixedStepSolver:
    """A fixed-step method driven like scipy's ``OdeSolver`` over one segment.

    Steps land on the global grid ``grid0 + k * dt`` and on ``t_bound`` (a
    breakpoint, a located crossing or the end); a step that starts off the
    grid (after a crossing) goes to the next grid point.

    Parameters
    ----------
    method : Euler, Heun or RK4
        The method instance (its arrays are reused across segments).
    f : callable
        ``f(t)``: the derivative at the state written into ``stage``.
    stage : ndarray
        Where the method writes stage states (the run context's state).
    t, y : float, ndarray
        Start of the segment and the state there.
    t_bound : float
        End of the segment, s.
    grid0, dt : float
        The grid.
    snap : float
        Times closer than this are equal (s).

    Attributes
    ----------
    k1 : ndarray
        ``f`` at ``(t, y)``: the driver writes it after every accepted point
        (it has the signals current then), so a step costs ``order - 1``
        further evaluations for Heun and RK4 instead of ``order``.
    """

    def __init__(self, method, f, stage, t, y, t_bound, grid0, dt, snap):
        self.method, self.f, self.stage = method, f, stage
        self.t, self.t_bound = t, t_bound
        self.y = np.array(y, dtype=float)
        self._y_new = np.empty_like(self.y)
        self._y_old = np.empty_like(self.y)
        self.k1 = method.k1
        self.grid0, self.dt, self.snap = grid0, dt, snap
        self.n = int(math.floor((t - grid0 + snap) / dt)) + 1   # next grid point index
        self.status = "running" if t < t_bound - snap else "finished"
        self.step_size = None
        self.t_old = t

    def step(self):
        """Advance to the next grid point or ``t_bound``; returns ``None``."""
        t = self.t
        t_grid = self.grid0 + self.n * self.dt
        if t_grid >= self.t_bound - self.snap:
            t_next = self.t_bound
            if abs(t_grid - self.t_bound) <= self.snap:
                self.n += 1
        else:
            t_next = t_grid
            self.n += 1
        y_old = self.y
        self.method.step(self.f, self.stage, t, y_old, t_next - t, self.k1, self._y_new)
        # rotate the three buffers: no copy per step
        self.y, self._y_new, self._y_old = self._y_new, self._y_old, y_old
        self.t_old, self.t = t, t_next
        self.step_size = t_next - t
        if t_next >= self.t_bound - self.snap:
            self.status = "finished"
        return None

    @property
    def y_old(self):
        """The state at the start of the last step (at ``t_old``)."""
        return self._y_old

    def dense_output(self):
        """The method's own solution at any time of the last step.

        Not an interpolant: the step is taken again from its start with the
        shorter length, so a point located inside the step (a zero crossing)
        carries the method's order.
        """
        return _ReStep(type(self.method), self.f, self.stage, self.t_old,
                       self._y_old.copy(), self.method.k1.copy())


class _ReStep:
    """``x(t)`` on the last fixed step, by stepping again from its start."""

    def __init__(self, cls, f, stage, t, y, k1):
        self.m, self.f, self.stage = cls(y.size), f, stage
        self.t, self.y, self.k1 = t, y, k1

    def __call__(self, t):
        times = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.empty((self.y.size, times.size))
        col = np.empty(self.y.size)
        for j, tq in enumerate(times):
            if tq <= self.t:
                col[:] = self.y
            else:
                self.m.step(self.f, self.stage, self.t, self.y, tq - self.t, self.k1, col)
            out[:, j] = col
        return out if np.ndim(t) else out[:, 0]
