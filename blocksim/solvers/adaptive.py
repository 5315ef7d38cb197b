"""Adaptive solvers: scipy's ``OdeSolver`` classes driven step by step."""

from __future__ import annotations

import numpy as np

__all__ = ["ADAPTIVE_METHODS", "make_solver"]

ADAPTIVE_METHODS = ("RK45", "DOP853", "Radau", "BDF", "LSODA")


def make_solver(method, f, t0, x0, t_bound, *, rtol, atol, max_step, first_step=None):
    """A scipy ``OdeSolver`` for one segment ``[t0, t_bound]``.

    Parameters
    ----------
    method : str
        One of :data:`ADAPTIVE_METHODS`.
    f : callable
        ``f(t, x)``; may return the same array on every call.
    first_step : float, optional
        Initial step (e.g. the last step of the previous segment);
        scipy's estimate when ``None``.

    Notes
    -----
    scipy keeps the derivative arrays it is given (the FSAL value, stages
    reused after a rejected step, dense output), so each value of ``f`` is
    handed over as a copy.
    """
    from scipy import integrate

    cls = getattr(integrate, method)

    def fun(t, x):
        return f(t, x).copy()

    kwargs = dict(rtol=rtol, atol=atol, max_step=max_step)
    if first_step is not None and first_step > 0:
        kwargs["first_step"] = min(first_step, t_bound - t0)
    return cls(fun, t0, np.array(x0, dtype=float), t_bound, **kwargs)
