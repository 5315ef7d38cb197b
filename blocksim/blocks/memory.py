"""Memory: the input at the previous accepted (major) step, like Simulink's Memory."""

from __future__ import annotations

import numpy as np

from ..errors import DiagramError
from .base import Block, Param, register, run_rows
from .checks import as_vector

__all__ = ["Memory"]


class _Steps:
    """Per-run memory: the inputs at the last two accepted points, the last time and
    the initial output (in a batch: one row per run; the runs share their steps)."""

    __slots__ = ("t", "last", "prev", "initial")

    def __init__(self, y):
        self.t = None
        self.initial = y.copy()
        self.last = y.copy()
        self.prev = y


@register
class Memory(Block):
    """Output the input of the previous accepted step (Simulink's Memory).

    Ports
    -----
    in : any width.
    out : same width.

    Parameters
    ----------
    initial : float or array_like, default 0
        Output at the start time (a scalar is broadcast).

    Feedthrough
    -----------
    None: the output depends on past inputs only, so a Memory breaks an
    algebraic loop.

    Notes
    -----
    With ``t_0 < t_1 < ...`` the accepted steps of the solver, the output at
    ``t_k`` is ``u(t_{k-1})`` and at the start ``initial``; within the step
    from ``t_k`` to ``t_{k+1}`` (solver stages) it is ``u(t_k)``. The result
    depends on the steps taken: under a fixed-step solver it is a unit delay
    of one ``dt``. At a breakpoint the engine shows the block the left limit
    and then the value after the jump at the same time: it remembers the
    value after it.
    """

    parameters = (Param("initial", 0.0, "output at the start time", "vector"),)
    batched = True
    batch_varying = ("initial",)

    def setup(self):
        self.initial = as_vector("initial", self.params["initial"])
        self.declare_ports(inputs=["in"], outputs=["out"])
        self.set_feedthrough(())

    def output_widths(self, in_widths):
        w = in_widths.get("in")
        if w is None and self.initial.size > 1:
            w = self.initial.size
        return {"out": w}

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        if self.initial.size not in (1, in_widths["in"]):
            raise DiagramError(f"initial has {self.initial.size} elements, the input has "
                               f"width {in_widths['in']}", port="in")

    def start(self, t0):
        return _Steps(np.broadcast_to(self.initial, (self.inputs["in"],)).astype(float))

    def start_batch(self, t0, runs):
        w = self.inputs["in"]
        return _Steps(run_rows(runs, "initial", w))

    def output(self, t, x, u, y, work):
        # at the last accepted time itself the previous step's input
        y[0][:] = work.prev if (work.t is None or t <= work.t) else work.last

    def on_step(self, t, x, u, work):
        if work.t is None or t > work.t:
            work.prev[:] = work.last
            if work.t is None:
                work.prev[:] = work.initial
            work.t = t
        work.last[:] = u[0]

    def kernel(self, k):
        # numba: one packed array [t, last..., prev...] (t NaN: none yet)
        if k.dialect != "numba" or k.what not in ("output", "step"):
            return False
        mem = k.memory(0)
        w = self.inputs["in"]
        tm = f"{mem}[0]"

        def last(i):
            return f"{mem}[{1 + i}]"

        def prev(i):
            return f"{mem}[{1 + w + i}]"

        if k.what == "output":
            before = k.local("bf")
            k.line(f"{before} = {tm} != {tm} or {k.t} <= {tm}")
            for i in range(w):
                k.line(f"{k.y('out', i)} = {prev(i)} if {before} else {last(i)}")
            return True
        fresh, later = k.local("fr"), k.local("lt")
        k.line(f"{fresh} = {tm} != {tm}")
        k.line(f"{later} = {fresh} or {k.t} > {tm}")
        inits = k.param(np.broadcast_to(self.initial, (w,)))
        for i in range(w):
            k.line(f"{prev(i)} = ({inits[i]} if {fresh} else {last(i)}) if {later} "
                   f"else {prev(i)}")
        k.line(f"{tm} = {k.t} if {later} else {tm}")
        for i in range(w):
            k.line(f"{last(i)} = {k.u('in', i)}")
        return True

    def kernel_pack(self, work, room):
        # one array; kernel_unpack copies it back
        return (np.concatenate([[np.nan if work.t is None else work.t], work.last,
                                work.prev]),)

    def kernel_unpack(self, work, arrays):
        mem = arrays[0]
        w = work.last.size
        work.t = None if np.isnan(mem[0]) else float(mem[0])
        work.last[:] = mem[1:1 + w]
        work.prev[:] = mem[1 + w:]
