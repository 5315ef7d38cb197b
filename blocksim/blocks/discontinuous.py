"""Discontinuous (nonlinear, memoryless) blocks."""

from __future__ import annotations

import numpy as np

from .base import Block, Param, register
from .checks import as_vector

__all__ = ["Saturation"]


@register
class Saturation(Block):
    """Clip the input to ``[lower, upper]`` elementwise.

    Ports
    -----
    in : any width.
    out : same width.

    Parameters
    ----------
    lower, upper : float or array_like
        Limits, ``lower <= upper``; scalars broadcast.

    Feedthrough
    -----------
    ``in -> out``.
    """

    parameters = (
        Param("lower", -1.0, "lower limit", "vector"),
        Param("upper", 1.0, "upper limit", "vector"),
    )

    def setup(self):
        lo = as_vector("lower", self.params["lower"], finite=False)
        hi = as_vector("upper", self.params["upper"], finite=False)
        if np.any(lo > hi):
            raise self.param_error("lower", f"lower ({lo.tolist()}) > upper ({hi.tolist()})")
        self.lower = lo if lo.size > 1 else float(lo[0])
        self.upper = hi if hi.size > 1 else float(hi[0])
        self.declare_ports(inputs=["in"], outputs=["out"])

    def output(self, t, x, u, y, work):
        np.clip(u[0], self.lower, self.upper, out=y[0])
