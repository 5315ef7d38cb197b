"""Adaptive solvers: scipy's ``OdeSolver`` classes driven step by step."""

from __future__ import annotations

import numpy as np

__all__ = ["ADAPTIVE_METHODS", "make_solver", "initial_step"]

ADAPTIVE_METHODS = ("RK45", "DOP853", "Radau", "BDF", "LSODA")
_ORDER = {"RK45": 4, "DOP853": 7, "Radau": 5, "BDF": 5, "LSODA": 5}
_SHARES_BUFFER_SAFELY = ("RK45", "DOP853")


def initial_step(f, t0, x0, order, rtol, atol, t_bound, max_step):
    """First step size by Hairer's rule (``solve_ivp``'s choice), using copies."""
    if x0.size == 0:
        return min(t_bound - t0, max_step)
    f0 = np.array(f(t0, x0))
    scale = atol + np.abs(x0) * rtol
    d0 = np.sqrt(np.mean((x0 / scale) ** 2))
    d1 = np.sqrt(np.mean((f0 / scale) ** 2))
    h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
    h0 = min(h0, t_bound - t0, max_step)
    f1 = np.array(f(t0 + h0, x0 + h0 * f0))
    d2 = np.sqrt(np.mean(((f1 - f0) / scale) ** 2)) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1 / (order + 1))
    return min(100 * h0, h1, t_bound - t0, max_step)


def make_solver(method, f, t0, x0, t_bound, *, rtol, atol, max_step, first_step=None):
    """A scipy ``OdeSolver`` for one segment ``[t0, t_bound]``.

    Parameters
    ----------
    method : str
        One of :data:`ADAPTIVE_METHODS`.
    f : callable
        ``f(t, x)``; may return the same array on every call.
    first_step : float, optional
        Initial step; estimated when ``None``.
    """
    from scipy import integrate

    cls = getattr(integrate, method)
    if method in _SHARES_BUFFER_SAFELY:
        fun = f
        if first_step is None:
            first_step = initial_step(f, t0, x0, _ORDER[method], rtol, atol, t_bound, max_step)
        first_step = min(first_step, t_bound - t0)
    else:
        def fun(t, x):
            return f(t, x).copy()
    kwargs = dict(rtol=rtol, atol=atol, max_step=max_step)
    if first_step is not None and first_step > 0:
        kwargs["first_step"] = first_step
    return cls(fun, t0, np.array(x0, dtype=float), t_bound, **kwargs)
