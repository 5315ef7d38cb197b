"""Source blocks: signals that depend on time only."""

from __future__ import annotations

import numpy as np

from .base import Block, Param, register
from .checks import as_float, as_vector

__all__ = ["Constant", "Step", "Sine"]


@register
class Constant(Block):
    """Constant value.

    Ports
    -----
    out : width of ``value``.

    Parameters
    ----------
    value : float or array_like
        Output value (any unit), scalar or 1-D.
    """

    parameters = (Param("value", 1.0, "output value; scalar or vector", "vector"),)
    constant_output = True

    def setup(self):
        self.value = as_vector("value", self.params["value"], finite=False)
        self.declare_ports(outputs={"out": self.value.size})

    def output(self, t, x, u, y, work):
        y[0][:] = self.value


@register
class Step(Block):
    """Step from ``initial`` to ``final`` at ``time``.

    Ports
    -----
    out : width of ``initial``/``final`` (broadcast).

    Parameters
    ----------
    time : float
        Switch time in s; the output is ``final`` for ``t >= time``.
    initial, final : float or array_like
        Values before and after the switch.

    Notes
    -----
    ``time`` is a breakpoint: the solver lands on it and restarts.
    """

    parameters = (
        Param("time", 1.0, "switch time, s", "number"),
        Param("initial", 0.0, "value for t < time", "vector"),
        Param("final", 1.0, "value for t >= time", "vector"),
    )

    def setup(self):
        self.time = as_float("time", self.params["time"])
        a = as_vector("initial", self.params["initial"], finite=False)
        b = as_vector("final", self.params["final"], finite=False)
        try:
            a, b = np.broadcast_arrays(a, b)
        except ValueError:
            raise self.param_error("final", f"width {b.size} does not match initial's {a.size}")
        self.initial, self.final = a.copy(), b.copy()
        self.declare_ports(outputs={"out": a.size})

    def breakpoints(self, t0, t_final):
        return (self.time,) if t0 < self.time <= t_final else ()

    def output(self, t, x, u, y, work):
        y[0][:] = self.final if t >= self.time else self.initial


@register
class Sine(Block):
    """Sine wave ``amplitude * sin(frequency * t + phase) + bias``.

    Ports
    -----
    out : width of the broadcast parameters.

    Parameters
    ----------
    amplitude : float or array_like
    frequency : float or array_like
        Angular frequency in rad/s.
    phase : float or array_like
        Phase in rad.
    bias : float or array_like
    """

    parameters = (
        Param("amplitude", 1.0, "amplitude", "vector"),
        Param("frequency", 1.0, "angular frequency, rad/s", "vector"),
        Param("phase", 0.0, "phase, rad", "vector"),
        Param("bias", 0.0, "offset added to the sine", "vector"),
    )

    def setup(self):
        vals = [as_vector(n, self.params[n]) for n in ("amplitude", "frequency", "phase", "bias")]
        try:
            vals = [v.copy() for v in np.broadcast_arrays(*vals)]
        except ValueError:
            raise self.param_error("amplitude", "amplitude, frequency, phase and bias "
                                   "must have equal widths or be scalars") from None
        self.amplitude, self.frequency, self.phase, self.bias = vals
        self.declare_ports(outputs={"out": self.amplitude.size})

    def output(self, t, x, u, y, work):
        y[0][:] = self.amplitude * np.sin(self.frequency * t + self.phase) + self.bias
