"""Discrete-time blocks: outputs held between sample hits."""

from __future__ import annotations

import numpy as np

from .base import Block, Param, register
from .checks import as_float, as_positive, as_vector

__all__ = ["ZeroOrderHold", "UnitDelay"]


def _sample_time(block):
    ts = as_positive("sample_time", block.params["sample_time"])
    offset = as_float("offset", block.params["offset"])
    if offset < 0:
        raise block.param_error("offset", f"must be >= 0, got {offset}")
    return ts, offset


class _Held:
    """Per-run memory of a discrete block: held output and discrete state."""

    __slots__ = ("y", "x")

    def __init__(self, y, x):
        self.y = y
        self.x = x


@register
class ZeroOrderHold(Block):
    """Sample the input at ``offset + k * sample_time`` and hold it.

    Ports
    -----
    in : any width.
    out : same width.

    Parameters
    ----------
    sample_time : float
        Period in s, > 0.
    offset : float
        Time of the first hit in s, >= 0.
    initial : float or array_like
        Output before the first hit.

    Feedthrough
    -----------
    ``in -> out`` (the output at a hit is the input at that instant).
    """

    parameters = (
        Param("sample_time", 1.0, "period, s", "number"),
        Param("offset", 0.0, "first sample time, s", "number"),
        Param("initial", 0.0, "output before the first hit", "vector"),
    )

    def setup(self):
        self.sample_time = _sample_time(self)
        self.initial = as_vector("initial", self.params["initial"])
        self.declare_ports(inputs=["in"], outputs=["out"])

    def start(self, t0):
        w = self.outputs["out"]
        return _Held(np.broadcast_to(self.initial, (w,)).astype(float), None)

    def on_sample(self, t, tick, u, work):
        work.y[:] = u[0]

    def output(self, t, x, u, y, work):
        y[0][:] = work.y


@register
class UnitDelay(Block):
    """Delay the input by one sample: ``y[k] = u[k-1]``, ``y[0] = initial``.

    Ports
    -----
    in : any width.
    out : same width.

    Parameters
    ----------
    sample_time : float
        Period in s, > 0.
    offset : float
        Time of the first hit in s, >= 0.
    initial : float or array_like
        Output until the second hit.

    Feedthrough
    -----------
    None.
    """

    parameters = ZeroOrderHold.parameters

    def setup(self):
        self.sample_time = _sample_time(self)
        self.initial = as_vector("initial", self.params["initial"])
        self.declare_ports(inputs=["in"], outputs=["out"])
        self.set_feedthrough(())

    def start(self, t0):
        w = self.outputs["out"]
        x = np.broadcast_to(self.initial, (w,)).astype(float)
        return _Held(x.copy(), x)

    def on_sample(self, t, tick, u, work):
        work.y[:] = work.x

    def on_update(self, t, tick, u, work):
        work.x[:] = u[0]

    def output(self, t, x, u, y, work):
        y[0][:] = work.y
