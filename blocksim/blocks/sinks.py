"""Sink blocks: ends of signal lines."""

from __future__ import annotations

from .base import Block, Param, register
from .checks import as_port_count

__all__ = ["Scope", "Terminator"]


@register
class Scope(Block):
    """Log the connected signals in the result.

    Ports
    -----
    in1 ... inN : any widths.

    Parameters
    ----------
    inputs : int
        Number of input ports, >= 1. Default 1.

    Notes
    -----
    Each connected output port is logged under its signal name (or
    ``block.port`` when it has none). A scope adds no computation: it only
    marks signals for the result.
    """

    parameters = (Param("inputs", 1, "number of inputs", "int"),)
    logs_inputs = True

    def setup(self):
        n = self.params["inputs"]
        if not isinstance(n, int) or isinstance(n, bool):
            raise self.param_error("inputs", f"expected an integer >= 1, got {n!r}")
        n = as_port_count("inputs", n)
        self.declare_ports(inputs=[f"in{k + 1}" for k in range(n)])


@register
class Terminator(Block):
    """Terminate an unused output (nothing is computed or logged).

    Ports
    -----
    in : any width.

    Parameters
    ----------
    None.

    Notes
    -----
    Every input must be connected; wire an output nobody reads here.
    """

    def setup(self):
        self.declare_ports(inputs=["in"])
