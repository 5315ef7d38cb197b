"""Solvers: fixed-step Runge-Kutta, scipy's adaptive methods, and the time loop."""

from .driver import SOLVERS, Options, run

__all__ = ["SOLVERS", "Options", "run"]
