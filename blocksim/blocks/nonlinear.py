"""Static nonlinearities with kinks and jumps: Abs, Sign, MinMax, Quantizer, Backlash.

Each keeps a *mode* per element (which branch it is on) in its per-run
``work`` and declares witness functions, so the engine locates every kink or
jump at the time the input crosses it (see the block contract in
:mod:`blocksim.blocks.base`). Abs, Sign, MinMax and Quantizer are functions of
the input alone (``memoryless_modes``); Backlash remembers its output.
Every one also computes a batch of runs at once (``batched``; a Quantizer's
``interval`` and a Backlash's ``deadband`` and ``initial`` may differ between the
runs).
"""

from __future__ import annotations

import numpy as np

from ..errors import DiagramError
from .base import Block, Param, register, run_rows
from .checks import as_port_count, as_vector
from .modes import BatchModes, Modes, at_least, at_least_line, check_width, run_values

__all__ = ["Abs", "Sign", "MinMax", "Quantizer", "Backlash"]


@register
class Abs(Block):
    """Absolute value ``y = |u|``, elementwise.

    Ports
    -----
    in : any width.
    out : same width.

    Parameters
    ----------
    None.

    Feedthrough
    -----------
    ``in -> out``.

    Notes
    -----
    The mode is the sign of ``u`` (``y = u`` for ``u >= 0``, ``y = -u``
    below); the kink at ``u = 0`` is located as a zero crossing (witness:
    ``u``, active at 0 too).
    """

    memoryless_modes = True

    modes_follow_witnesses = True      # the mode is 1 exactly where the witness is active
    batched = True

    def setup(self):
        self.declare_ports(inputs=["in"], outputs=["out"])

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        self.n_witnesses = in_widths["in"]

    def start(self, t0):
        return Modes(self.inputs["in"])

    def start_batch(self, t0, runs):
        return BatchModes(runs, self.inputs["in"])

    def witness(self, t, x, u, work, w):
        w[:] = at_least(u[0], 0.0)

    def update_mode(self, t, x, u, work):
        work.m[:] = np.where(u[0] >= 0, 1, -1)
        return False

    def output(self, t, x, u, y, work):
        np.multiply(work.m, u[0], out=y[0])

    def kernel(self, k):
        for i in range(self.inputs["in"]):
            u = k.u("in", i)
            if k.what == "witness":
                at_least_line(k, k.w(i), u)
            elif k.what == "mode":      # as update_mode (NaN: -1)
                k.line(f"{k.mode(i)} = 1 if {u} >= 0.0 else -1")
            elif k.what != "output":
                return False
            elif k.locked:
                k.line(f"{k.y('out', i)} = {k.mode(i)} * {u}")
            else:       # the mode update_mode would choose from u
                k.line(f"{k.y('out', i)} = (1.0 if {u} >= 0.0 else -1.0) * {u}")
        return True


@register
class Sign(Block):
    """Sign of the input: ``y = 1`` for ``u > 0``, ``-1`` for ``u < 0``, ``0`` at 0.

    Ports
    -----
    in : any width.
    out : same width.

    Parameters
    ----------
    None.

    Feedthrough
    -----------
    ``in -> out``.

    Notes
    -----
    Elementwise (Simulink's Sign). The output is the mode, set at accepted
    points; two witnesses per element (``u`` and ``-u``) locate where the
    input crosses, reaches or leaves zero.
    """

    memoryless_modes = True

    modes_follow_witnesses = True      # +1, -1: the first or second witness active; 0: neither
    batched = True

    def setup(self):
        self.declare_ports(inputs=["in"], outputs=["out"])

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        self.n_witnesses = 2 * in_widths["in"]

    def start(self, t0):
        return Modes(self.inputs["in"])

    def start_batch(self, t0, runs):
        return BatchModes(runs, self.inputs["in"])

    def witness(self, t, x, u, work, w):
        n = u[0].shape[-1]
        w[..., :n] = u[0]
        np.negative(u[0], out=w[..., n:])

    def update_mode(self, t, x, u, work):
        work.m[:] = np.sign(u[0])
        return False

    def output(self, t, x, u, y, work):
        y[0][:] = work.m

    def kernel(self, k):
        n = self.inputs["in"]
        for i in range(n):
            u = k.u("in", i)
            if k.what == "witness":
                k.line(f"{k.w(i)} = {u}")
                k.line(f"{k.w(n + i)} = -{u}")
            elif k.what == "mode":      # as update_mode's np.sign (NaN: 0 in the int mode)
                k.line(f"{k.mode(i)} = 1 if {u} > 0.0 else (-1 if {u} < 0.0 else 0)")
            elif k.what != "output":
                return False
            elif k.locked:
                k.line(f"{k.y('out', i)} = float({k.mode(i)})")
            else:       # np.sign (NaN: no branch, 0)
                k.line(f"{k.y('out', i)} = 1.0 if {u} > 0.0 else (-1.0 if {u} < 0.0 else 0.0)")
        return True


_FUNCTIONS = ("min", "max")


@register
class MinMax(Block):
    """Minimum or maximum of the inputs, elementwise, or of one vector's elements.

    Ports
    -----
    in : any width (only with ``inputs: 1``); reduced to one value.
    in1 ... inN : width ``w`` or 1, broadcast (with ``inputs: N >= 2``).
    out : width 1 (``inputs: 1``) or ``w``, the widest input.

    Parameters
    ----------
    function : str, default "max"
        ``"min"`` or ``"max"``.
    inputs : int, default 2
        Number of input ports ``N >= 1``; with 1, the elements of the one
        input are reduced.

    Feedthrough
    -----------
    Every input to ``out``.

    Notes
    -----
    The mode is which candidate is selected (the first one on a tie). The
    order of the candidates is watched by one witness per candidate and
    output element (another candidate overtaking the selected one), so the
    kink where the selection changes is located as a zero crossing.
    """

    memoryless_modes = True
    batched = True

    parameters = (
        Param("function", "max", "min or max", "str"),
        Param("inputs", 2, "number of input ports (1: reduce the elements of one input)",
              "int"),
    )

    def setup(self):
        fn = self.params["function"]
        if fn not in _FUNCTIONS:
            raise self.param_error("function", f"expected one of {_FUNCTIONS}, got {fn!r}")
        self.sign = 1.0 if fn == "max" else -1.0
        self.n_inputs = as_port_count("inputs", self.params["inputs"])
        if self.n_inputs == 1:
            self.declare_ports(inputs=["in"], outputs={"out": 1})
        else:
            self.declare_ports(inputs=[f"in{k + 1}" for k in range(self.n_inputs)],
                               outputs=["out"])

    def output_widths(self, in_widths):
        if self.n_inputs == 1:
            return {"out": 1}
        known = [w for w in in_widths.values() if w is not None]
        if None in in_widths.values():
            known = [w for w in known if w != 1]
        return {"out": max(known) if known else None}

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        w = out_widths["out"]
        if self.n_inputs == 1:
            self.n_candidates = in_widths["in"]
        else:
            for port, pw in in_widths.items():
                if pw not in (1, w):
                    raise DiagramError(f"width {pw} does not match the output width {w}",
                                       port=port)
            self.n_candidates = self.n_inputs
        self.n_witnesses = self.n_candidates * w
        self._cols = np.arange(w)

    def _candidates(self, u):
        """Shape ``(n_candidates, width)``, or ``(M, n_candidates, width)`` for a batch
        of ``M`` runs: the values compared, times ``sign``."""
        if self.n_inputs == 1:
            return self.sign * u[0][..., None]
        w = self.outputs["out"]
        lead = u[0].shape[:-1]
        return self.sign * np.stack([np.broadcast_to(v, lead + (w,)) for v in u], axis=-2)

    def start(self, t0):
        return Modes(self.outputs["out"]) if self.n_candidates < 128 else _WideModes(
            self.outputs["out"])

    def start_batch(self, t0, runs):
        return BatchModes(runs, self.outputs["out"],
                          dtype=np.int8 if self.n_candidates < 128 else np.intp)

    def witness(self, t, x, u, work, w):
        c = self._candidates(u)
        if c.ndim == 3:         # a batch: (M, candidates, width)
            at = work.m[:, None, :]
            d = c - np.take_along_axis(c, at, axis=1)
            np.put_along_axis(d, at, -1.0, axis=1)
            w[:] = d.reshape(d.shape[0], -1)
            return
        chosen = c[work.m, self._cols]
        d = c - chosen
        d[work.m, self._cols] = -1.0
        w[:] = d.ravel()

    def update_mode(self, t, x, u, work):
        work.m[:] = np.argmax(self._candidates(u), axis=-2)
        return False

    def output(self, t, x, u, y, work):
        c = self._candidates(u)
        if c.ndim == 3:
            y[0][:] = self.sign * np.take_along_axis(c, work.m[:, None, :], axis=1)[:, 0, :]
        else:
            y[0][:] = self.sign * c[work.m, self._cols]

    def kernel(self, k):
        if k.what not in ("output", "witness"):
            return False
        if not k.locked:
            k.fail("location off (numpy's argmax, NaN first, at every evaluation)")
        if self.n_candidates >= 128:
            k.fail("128 candidates or more")
        w, n = self.outputs["out"], self.n_candidates
        neg = "" if self.sign > 0 else "-"
        for col in range(w):
            if self.n_inputs == 1:
                cands = [f"{neg}{k.u('in', j)}" for j in range(n)]
            else:
                cands = [f"{neg}{k.u(f'in{j + 1}', col if self.inputs[f'in{j + 1}'] == w else 0)}"
                         for j in range(n)]
            m = k.mode(col)
            chosen = k.local("c")
            expr = cands[-1]
            for j in range(n - 2, -1, -1):
                expr = f"({cands[j]} if {m} == {j} else {expr})"
            k.line(f"{chosen} = {expr}")
            if k.what == "output":        # sign * (sign * u): u itself
                k.line(f"{k.y('out', col)} = {neg}{chosen}")
                continue
            for j in range(n):            # another candidate overtaking the chosen one
                k.line(f"{k.w(j * w + col)} = -1.0 if {m} == {j} else ({cands[j]} - {chosen})")
        return True


class _WideModes:
    """Modes of a MinMax with many candidates (indices beyond int8)."""

    __slots__ = ("m",)

    def __init__(self, width):
        self.m = np.zeros(width, dtype=np.intp)


class _Levels:
    """Per-run memory of a Quantizer: the held level index per element."""

    __slots__ = ("n",)

    def __init__(self, width):
        self.n = np.zeros(width)


class _BatchLevels(BatchModes):
    """The levels of ``M`` Quantizers, shape ``(M, width)``, and each run's interval
    (``values["q"]``)."""

    __slots__ = ("n",)

    def __init__(self, runs, width):
        super().__init__(runs, width, ("q",))
        self.n = np.zeros((len(runs), width))


@register
class Quantizer(Block):
    """Round the input to a multiple of ``interval``, elementwise.

    Ports
    -----
    in : any width.
    out : same width.

    Parameters
    ----------
    interval : float or array_like
        Quantization interval ``q`` (input units), > 0. Default 0.5.

    Feedthrough
    -----------
    ``in -> out``.

    Notes
    -----
    ``y = q n`` with ``n = floor(u / q + 1/2)``: the level ``n`` holds on
    ``[(n - 1/2) q, (n + 1/2) q)`` (a half rounds up; Simulink rounds it
    away from zero, which differs only at negative half-integers). The level
    is the mode; two witnesses per element watch the boundaries above and
    below the held level, so every jump is located as a zero crossing.
    """

    memoryless_modes = True
    batched = True
    batch_varying = ("interval",)

    parameters = (Param("interval", 0.5, "quantization interval q (> 0), input units",
                        "vector"),)

    def setup(self):
        q = as_vector("interval", self.params["interval"])
        if np.any(q <= 0):
            raise self.param_error("interval", f"must be > 0, got {q.tolist()}")
        self.q = q if q.size > 1 else float(q[0])
        self.declare_ports(inputs=["in"], outputs=["out"])

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        check_width("in", in_widths["in"], {"interval": self.q})
        self.n_witnesses = 2 * in_widths["in"]

    def start(self, t0):
        return _Levels(self.inputs["in"])

    def start_batch(self, t0, runs):
        return _BatchLevels(runs, self.inputs["in"])

    def witness(self, t, x, u, work, w):
        (q,) = run_values(self, work, "q")
        k = u[0].shape[-1]
        w[..., :k] = at_least(u[0], (work.n + 0.5) * q)
        w[..., k:] = (work.n - 0.5) * q - u[0]

    def update_mode(self, t, x, u, work):
        (q,) = run_values(self, work, "q")
        v = u[0]
        n = np.floor(v / q + 0.5)
        # the boundaries exactly as the witnesses compute them
        n = np.where(v >= (n + 0.5) * q, n + 1, n)
        n = np.where(v < (n - 0.5) * q, n - 1, n)
        work.n[:] = n
        return False

    def mode_arrays(self, work):
        return (work.n,)

    def output(self, t, x, u, y, work):
        (q,) = run_values(self, work, "q")
        np.multiply(work.n, q, out=y[0])

    kernel_functions = {"quantizer_level": "blocksim.blocks.table_kernels:quantizer_level"}

    def kernel(self, k):
        # numba: the levels are the packed memory (update_mode is the driver's)
        if k.dialect != "numba" or k.what not in ("output", "witness"):
            return False
        w = self.inputs["in"]
        qs = k.param(np.broadcast_to(self.q, (w,)))
        levels = k.memory(0)
        for i in range(w):
            u, q = k.u("in", i), qs[i]
            if k.what == "witness":
                at_least_line(k, k.w(i), f"{u} - ({levels}[{i}] + 0.5) * {q}")
                k.line(f"{k.w(w + i)} = ({levels}[{i}] - 0.5) * {q} - {u}")
            elif k.locked:
                k.line(f"{k.y('out', i)} = {levels}[{i}] * {q}")
            else:       # the level chosen at this evaluation (output_unlocked)
                k.line(f"{k.y('out', i)} = quantizer_level({u}, {q}) * {q}")
        return True

    def kernel_pack(self, work, room):
        return (work.n,)


class _Backlash:
    """Per-run memory of a Backlash: mode ``m`` and output ``y`` at the last accepted
    step (in a batch: one row per run, and ``half`` the runs' half deadbands)."""

    __slots__ = ("m", "y", "half")

    def __init__(self, y, half=None):
        self.m = np.zeros(y.shape, dtype=np.int8)
        self.y = y
        self.half = half


@register
class Backlash(Block):
    """Play between input and output (Simulink's Backlash), elementwise.

    Ports
    -----
    in : any width.
    out : same width.

    Parameters
    ----------
    deadband : float or array_like
        Width of the play ``d`` (input units), >= 0. Default 1.
    initial : float or array_like
        Output at the start time. Default 0.

    Feedthrough
    -----------
    ``in -> out``.

    Notes
    -----
    The output holds (mode 0) while ``|u - y| <= d/2``; once the input moves
    the play's width it engages and drives the output: ``y = u - d/2``
    pushing up (mode +1), ``y = u + d/2`` pushing down (mode -1). The held
    value is the output at the last accepted step (while engaged, the
    extreme one reached). Engagement (``u`` reaching
    ``y_held +- d/2``) is located as a zero crossing. Disengagement happens
    when the input turns back: it is located where ``u - d/2`` (``u + d/2``)
    falls (rises) below (above) its value at the last accepted step, so
    at an extremum of a smooth input the held output may miss the very top
    by the input's variation over one step (``u'' h^2 / 8``); the run's
    summary counts these releases as not located (events of kind
    ``"unlocated"``). An input whose turning points fall on accepted steps
    (breakpoints, or a fixed-step grid through a triangle wave's corners)
    is followed exactly.
    """

    batched = True
    batch_varying = ("deadband", "initial")

    parameters = (
        Param("deadband", 1.0, "width of the play d (>= 0), input units", "vector"),
        Param("initial", 0.0, "output at the start time", "vector"),
    )

    def setup(self):
        d = as_vector("deadband", self.params["deadband"])
        if np.any(d < 0):
            raise self.param_error("deadband", f"must be >= 0, got {d.tolist()}")
        self.half = d / 2 if d.size > 1 else float(d[0]) / 2
        init = as_vector("initial", self.params["initial"])
        self.initial = init if init.size > 1 else float(init[0])
        self.declare_ports(inputs=["in"], outputs=["out"])

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        w = in_widths["in"]
        check_width("in", w, {"deadband": self.half, "initial": self.initial})
        # w[:w] engage upwards, w[w:2w] downwards (located exactly), w[2w:] release
        # (the input back past its value at the last step: not its turning point)
        self.n_witnesses = 3 * w
        self.witness_exact = np.repeat([True, True, False], w)

    def start(self, t0):
        w = self.inputs["in"]
        return _Backlash(np.broadcast_to(self.initial, (w,)).astype(float))

    def start_batch(self, t0, runs):
        w = self.inputs["in"]
        return _Backlash(run_rows(runs, "initial", w), run_rows(runs, "half", w))

    def _half(self, work):
        return self.half if work.half is None else work.half

    def _value(self, u, work):
        m, half = work.m, self._half(work)
        return np.where(m > 0, u - half, np.where(m < 0, u + half, work.y))

    def witness(self, t, x, u, work, w):
        v, m, held, k = u[0], work.m, work.y, u[0].shape[-1]
        half = self._half(work)
        up, down = v - half, v + half
        w[..., :k] = np.where(m == 0, up - held, -1.0)
        w[..., k:2 * k] = np.where(m == 0, held - down, -1.0)
        w[..., 2 * k:] = np.where(m < 0, down - held, np.where(m > 0, held - up, -1.0))

    def update_mode(self, t, x, u, work):
        v, m, held = u[0], work.m, work.y
        half = self._half(work)
        up, down = v - half, v + half
        keep_up = (m > 0) & (up >= held)
        keep_down = (m < 0) & (down <= held)
        m[:] = np.where(keep_up | (up > held), 1,
                        np.where(keep_down | (down < held), -1, 0))
        return False

    def output(self, t, x, u, y, work):
        y[0][:] = self._value(u[0], work)

    def on_step(self, t, x, u, work):
        # engaged, the output only moves in the pushing direction: a step ending
        # just past the turning point keeps the extreme value
        m, v = work.m, self._value(u[0], work)
        work.y[:] = np.where(m > 0, np.maximum(work.y, v),
                             np.where(m < 0, np.minimum(work.y, v), v))

    def kernel(self, k):
        # numba: the held output is the packed memory, the mode locked in M
        if k.dialect != "numba" or k.what not in ("output", "witness", "mode", "step"):
            return False
        w = self.inputs["in"]
        halves = k.param(np.broadcast_to(self.half, (w,)))
        held = k.memory(0)
        for i in range(w):
            v, m, h, y = k.u("in", i), k.mode(i), halves[i], f"{held}[{i}]"
            up, down = k.local("up"), k.local("dn")
            k.line(f"{up} = {v} - {h}")
            k.line(f"{down} = {v} + {h}")
            value = f"({up} if {m} > 0 else ({down} if {m} < 0 else {y}))"
            if k.what == "output":
                k.line(f"{k.y('out', i)} = {value}")
            elif k.what == "witness":
                k.line(f"{k.w(i)} = ({up} - {y}) if {m} == 0 else -1.0")
                k.line(f"{k.w(w + i)} = ({y} - {down}) if {m} == 0 else -1.0")
                k.line(f"{k.w(2 * w + i)} = ({down} - {y}) if {m} < 0 else "
                       f"(({y} - {up}) if {m} > 0 else -1.0)")
            elif k.what == "mode":
                k.line(f"{m} = 1 if (({m} > 0 and {up} >= {y}) or {up} > {y}) else "
                       f"(-1 if (({m} < 0 and {down} <= {y}) or {down} < {y}) else 0)")
            else:       # np.maximum / np.minimum: a NaN propagates
                s = k.local("v")
                k.line(f"{s} = {value}")
                nan = f"({s} != {s} or {y} != {y})"
                k.line(f"{y} = (math.nan if {nan} else ({y} if {y} >= {s} else {s})) "
                       f"if {m} > 0 else ((math.nan if {nan} else ({y} if {y} <= {s} else "
                       f"{s})) if {m} < 0 else {s})")
        return True

    def kernel_pack(self, work, room):
        return (work.y,)
