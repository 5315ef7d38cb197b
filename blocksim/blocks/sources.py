"""Source blocks: signals that depend on time only."""

from __future__ import annotations

import math

import numpy as np

from ..errors import BlocksimError, excerpt
from .base import REQUIRED, Block, Param, register
from .checks import as_float, as_int, as_positive, as_vector, broadcast_params
from .expressions import (Definitions, as_output, batch_constants, columnwise, compile_param,
                          constants_match, parse_constants, run_expr)

__all__ = ["Constant", "Step", "Sine", "Ramp", "Pulse", "Clock", "FromExpression", "FromTable",
           "BandLimitedWhiteNoise", "SampledNoise", "NoiseMemory"]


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
    batched = True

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

    outputs_of_time = True

    batched = True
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

    def kernel(self, k):
        if k.what != "output":
            return False
        time = k.param(self.time)
        finals, initials = k.param(self.final), k.param(self.initial)
        for i, (f, a) in enumerate(zip(finals, initials)):
            k.line(f"{k.y('out', i)} = {f} if {k.t} >= {time} else {a}")
        return True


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

    outputs_of_time = True

    batched = True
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
        # A zero amplitude or frequency gives a constant: evaluated once per run.
        self.constant_output = bool(np.all((vals[0] == 0) | (vals[1] == 0)))
        # Width 1 is computed in Python floats (several times faster than numpy).
        self._scalar = tuple(float(v[0]) for v in vals) if vals[0].size == 1 else None
        self.declare_ports(outputs={"out": self.amplitude.size})

    def output(self, t, x, u, y, work):
        if self._scalar is not None and y[0].ndim == 1:
            a, w, p, b = self._scalar
            y[0][0] = a * math.sin(w * t + p) + b
        else:
            y[0][:] = self.amplitude * np.sin(self.frequency * t + self.phase) + self.bias

    def kernel(self, k):
        if k.what != "output":
            return False
        cols = [k.param(v) for v in (self.amplitude, self.frequency, self.phase, self.bias)]
        for i, (a, w, p, b) in enumerate(zip(*cols)):
            # (a zero amplitude is data, not structure: the same source, no sine)
            k.line(f"{k.y('out', i)} = {b} if {a} == 0.0 else "
                   f"{a} * math.sin({w} * {k.t} + {p}) + {b}")
        return True


@register
class Ramp(Block):
    """Ramp of slope ``slope`` starting at ``start``.

    Ports
    -----
    out : width of the broadcast parameters.

    Parameters
    ----------
    slope : float or array_like
        Rate of change after ``start``, units/s. Default 1.
    start : float
        Start time in s. Default 0.
    initial : float or array_like
        Output before ``start``. Default 0.

    Notes
    -----
    ``y(t) = initial`` for ``t < start`` and
    ``y(t) = initial + slope * (t - start)`` for ``t >= start`` (Simulink's
    Ramp). The kink at ``start`` is a breakpoint: the solver lands on it.
    """

    outputs_of_time = True

    #: (the runs of a batch share the output: one call writes every row)
    batched = True

    parameters = (
        Param("slope", 1.0, "slope, units/s", "vector"),
        Param("start", 0.0, "start time, s", "number"),
        Param("initial", 0.0, "output before the start time", "vector"),
    )

    def setup(self):
        self.start_time = as_float("start", self.params["start"])
        slope = as_vector("slope", self.params["slope"])
        initial = as_vector("initial", self.params["initial"])
        self.slope, self.initial = broadcast_params(self, ("slope", "initial"), [slope, initial])
        self.declare_ports(outputs={"out": self.slope.size})

    def breakpoints(self, t0, t_final):
        return (self.start_time,) if t0 < self.start_time <= t_final else ()

    def output(self, t, x, u, y, work):
        if t >= self.start_time:
            y[0][:] = self.initial + self.slope * (t - self.start_time)
        else:
            y[0][:] = self.initial

    def kernel(self, k):
        if k.what != "output":
            return False
        start = k.param(self.start_time)
        for i, (c, s) in enumerate(zip(k.param(self.initial), k.param(self.slope))):
            k.line(f"{k.y('out', i)} = ({c} + {s} * ({k.t} - {start})) if {k.t} >= {start} "
                   f"else {c}")
        return True


@register
class Pulse(Block):
    """Rectangular pulse train (Simulink's time-based Pulse Generator).

    Ports
    -----
    out : width of ``amplitude``.

    Parameters
    ----------
    amplitude : float or array_like
        Output during a pulse (any unit). Default 1.
    period : float
        Period in s, > 0. Default 1.
    duty_cycle : float
        Pulse width in percent of the period, ``0 < duty_cycle < 100``.
        Default 50.
    phase_delay : float
        Time of the first rising edge in s. Default 0.

    Notes
    -----
    With ``r_k = phase_delay + k * period`` (``k = 0, 1, ...``) and
    ``w = period * duty_cycle / 100``, the output is ``amplitude`` on each
    ``[r_k, r_k + w)`` and 0 elsewhere, in particular 0 before
    ``phase_delay``. Both edges are right-continuous and every edge in the
    simulated interval is a breakpoint: the solver lands exactly on it, the
    step ending there sees the value before the edge and the next one starts
    with the value after it.
    """

    outputs_of_time = True

    #: (the runs of a batch share the output: one call writes every row)
    batched = True

    parameters = (
        Param("amplitude", 1.0, "output during a pulse", "vector"),
        Param("period", 1.0, "period, s (> 0)", "number"),
        Param("duty_cycle", 50.0, "pulse width, percent of the period (0 < d < 100)", "number"),
        Param("phase_delay", 0.0, "time of the first rising edge, s", "number"),
    )

    def setup(self):
        self.amplitude = as_vector("amplitude", self.params["amplitude"])
        self.period = as_positive("period", self.params["period"])
        duty = as_float("duty_cycle", self.params["duty_cycle"])
        if not 0 < duty < 100:
            raise self.param_error("duty_cycle", f"must be in (0, 100) percent, got {duty}")
        self.duty_cycle = duty
        self.width = self.period * duty / 100.0
        self.phase_delay = as_float("phase_delay", self.params["phase_delay"])
        self.declare_ports(outputs={"out": self.amplitude.size})

    # The edge times are computed by these two expressions only, so that the
    # output switches exactly at the floats handed to the solver.
    def _rise(self, k):
        return self.phase_delay + k * self.period

    def _fall(self, k):
        return self._rise(k) + self.width

    def _high(self, t):
        if t < self.phase_delay:
            return False
        k = max(0, int(np.floor((t - self.phase_delay) / self.period)))
        while k > 0 and t < self._rise(k):
            k -= 1
        while t >= self._rise(k + 1):
            k += 1
        return t < self._fall(k)

    def breakpoints(self, t0, t_final):
        # a generator: the engine takes no more edges than its budget
        k = max(0, int(np.floor((t0 - self.phase_delay) / self.period)) - 1)
        while self._rise(k) <= t_final:
            if not self._rise(k + 1) > self._rise(k):
                raise self.param_error("period", f"period {self.period:g} s is below the "
                                       f"resolution of the time {self._rise(k):g} s")
            for edge in (self._rise(k), self._fall(k)):
                if t0 < edge <= t_final:
                    yield edge
            k += 1

    def output(self, t, x, u, y, work):
        y[0][:] = self.amplitude if self._high(t) else 0.0

    kernel_functions = {"pulse_high": "blocksim.blocks.table_kernels:pulse_high"}

    def kernel(self, k):
        if k.what != "output":
            return False
        high = k.local("hi")
        args = ", ".join(k.param(v) for v in (self.phase_delay, self.period, self.width))
        k.line(f"{high} = pulse_high({k.t}, {args})")
        for i, a in enumerate(k.param(self.amplitude)):
            k.line(f"{k.y('out', i)} = {a} if {high} else 0.0")
        return True


@register
class Clock(Block):
    """Simulation time ``y(t) = t``.

    Ports
    -----
    out : width 1.

    Parameters
    ----------
    None.

    Notes
    -----
    Evaluations from inside a step that ends at a breakpoint ``t_b`` see
    the largest float below ``t_b`` (the left limit), like every source.
    """

    outputs_of_time = True

    #: (the runs of a batch share the output: one call writes every row)
    batched = True

    def setup(self):
        self.declare_ports(outputs={"out": 1})

    def output(self, t, x, u, y, work):
        y[0][:] = t

    def kernel(self, k):
        if k.what != "output":
            return False
        k.line(f"{k.y('out', 0)} = {k.t}")
        return True


def _breakpoint_list(block, name, value):
    if value is None:
        return np.zeros(0)
    return np.unique(as_vector(name, value))


@register
class FromExpression(Block):
    """A signal given by a safe expression of the time ``t``.

    Ports
    -----
    out : width of the expression's value at ``t = 0``.

    Parameters
    ----------
    expression : str
        Expression of ``t`` (s) in the safe syntax of
        :mod:`blocksim.expr`, e.g. ``"0.5*sin(0.2*t)"``; a scalar or
        a vector. Required.
    breakpoints : list of float
        Times in s where the expression jumps or has a kink, e.g. the ``2`` of
        ``"1 if t >= 2 else 0"``. Default none.
    constants : dict
        Named numbers or arrays visible to the expression, e.g.
        ``{"w": 0.2}``. Default none.
    let : dict
        Local definitions, evaluated in order before ``expression``: name ->
        expression of ``t``, the constants and the definitions above it.
        Default none.

    Notes
    -----
    The expression is compiled once, when the block is made; only ``t``,
    the ``constants`` and the evaluator's constants (``pi``, ``e``, ...) may
    appear. Its width is
    fixed by evaluating it at ``t = 0`` (the start time is not known when
    widths are resolved); a scalar value at a later time is broadcast, any
    other size change is an error. Give every discontinuity in
    ``breakpoints`` so the solver lands on it; at a breakpoint the value is
    the expression's value there (write jumps right-continuously, with
    ``>=``).
    """

    outputs_of_time = True

    parameters = (
        Param("expression", REQUIRED, "expression of the time t (s)", "expr"),
        Param("breakpoints", None, "times of jumps or kinks of the expression, s", "vector"),
        Param("constants", None, "named constants of the expression", "constants"),
        Param("let", None, "local definitions {name: expression}, evaluated in order",
              "definitions"),
    )

    @classmethod
    def expression_variables(cls, params):
        """Names the expression binds itself (``t``, ``let``)."""
        return {"t", *(params.get("let") or {})}

    def setup(self):
        source = self.params["expression"]
        self.constants = parse_constants("constants", self.params["constants"], ["t"])
        self.defs = Definitions("let", self.params["let"], ["t"], self.constants)
        self.expr = compile_param("expression", source, ["t", *self.defs.names],
                                  self.constants)
        with np.errstate(all="ignore"):
            value = self._evaluate(0.0)
        self.width = as_output(value, error=lambda m: self.param_error("expression", m)).size
        self.times = _breakpoint_list(self, "breakpoints", self.params["breakpoints"])
        self.declare_ports(outputs={"out": self.width})

    def _evaluate(self, t):
        try:
            env = dict(self.constants, t=t)
            self.defs.apply(env)
            return self.expr.evaluate(env)
        except BlocksimError as err:
            raise err.located(param="expression")

    def breakpoints(self, t0, t_final):
        return [float(t) for t in self.times if t0 < t <= t_final]

    def start(self, t0):
        return dict(self.constants)  # the evaluation environment of this run

    #: (in a batch: evaluated once, the value in every row; where the runs' constants
    #: differ, a scalar expression that keeps the runs apart takes them as columns)
    batched = True
    batch_varying = ("constants",)

    def batch_compatible(self, runs):
        if not constants_match(runs):
            return False
        return batch_constants(runs) is None or (
            self.width == 1 and not self.defs.items
            and columnwise(self.params["expression"], (), self.constants))

    def start_batch(self, t0, runs):
        per_run = batch_constants(runs)
        if per_run is None:
            return self.start(t0)
        # the expression again with its constants free: each a column, one value per run
        free = compile_param("expression", self.params["expression"], ["t", *self.constants])
        return _RunConstants(per_run, free)

    def output(self, t, x, u, y, work):
        if isinstance(work, _RunConstants):
            work.env["t"] = t
            y[0][:, 0] = run_expr(work.expr, work.env)
            return
        work["t"] = t
        if self.defs.items:
            self.defs.apply(work)
        value = run_expr(self.expr, work)
        if type(value) is not np.ndarray or value.size != self.width:
            value = as_output(value, self.width)
        y[0][:] = value

    def kernel(self, k):
        from .kernel_expr import scalar

        if k.what != "output":
            return False
        if self.defs.items:
            k.fail("local definitions (let)")
        if self.width != 1:
            k.fail("a vector expression")
        k.line(f"{k.y('out', 0)} = {scalar(k, self.expr, {'t': k.t}, self.constants)}")
        return True


class _RunConstants:
    """A batch of FromExpression runs with constants of their own: the environment
    (each constant a column over the runs) and the expression compiled with them free."""

    __slots__ = ("env", "expr")

    def __init__(self, env, expr):
        self.env, self.expr = env, expr


_EXTRAPOLATIONS = ("hold", "linear", "zero")


@register
class FromTable(Block):
    """A time series read from a table, linearly interpolated.

    Ports
    -----
    out : number of value columns ``w``.

    Parameters
    ----------
    time : array_like, shape (n,)
        Sample times in s, non-decreasing; a time given twice marks a jump
        (the second value applies from that time on). Default none: use
        ``path``.
    values : array_like, shape (n,) or (n, w)
        Values at ``time``. Default none: use ``path``.
    path : str
        A ``.csv`` file with the header ``t,name1,...`` and one row per
        sample (the layout of :meth:`blocksim.Result.to_csv`), or a ``.npz``
        file holding arrays ``t`` (n,) and ``y`` (n,) or (n, w). Default none.
    extrapolation : str
        Outside ``[time[0], time[-1]]``: ``"hold"`` the first/last value
        (default), ``"linear"`` extension of the first/last segment, or
        ``"zero"``.

    Notes
    -----
    Give either ``path`` or both ``time`` and ``values``. The file is read
    when the block is made. In a diagram file a relative ``path`` is
    relative to that file (the loader resolves parameters of kind ``path``);
    from Python it is relative to the current directory.

    The output is right-continuous: at a repeated time and, with ``"zero"``,
    at ``time[0]`` and ``time[-1]`` (0 from ``time[-1]`` on) the value
    jumps, and those times are breakpoints. The kinks of the interpolation
    at the other sample times are not breakpoints.
    """

    outputs_of_time = True

    #: (the runs of a batch share the output: one call writes every row)
    batched = True

    parameters = (
        Param("time", None, "sample times, s (n,)", "vector"),
        Param("values", None, "values at the sample times (n,) or (n, w)", "matrix"),
        Param("path", None, "CSV (header t,...) or NPZ (arrays t, y) file", "path"),
        Param("extrapolation", "hold", "outside the table: 'hold', 'linear' or 'zero'", "str"),
    )

    def setup(self):
        p = self.params
        if p["path"] is not None:
            if p["time"] is not None or p["values"] is not None:
                raise self.param_error("path", "give either path or time and values, not both")
            tt, vv, where = self._read(p["path"])
        else:
            if p["time"] is None or p["values"] is None:
                missing = "time" if p["time"] is None else "values"
                raise self.param_error(missing, "give path, or both time and values")
            tt, vv, where = p["time"], p["values"], None
        tt = as_vector(where or "time", tt)
        try:
            vv = np.asarray(vv, dtype=float)
        except (TypeError, ValueError):
            raise self.param_error(where or "values", "expected an array of numbers") from None
        if vv.ndim == 1:
            vv = vv.reshape(-1, 1)
        name_v = where or "values"
        if vv.ndim != 2 or vv.shape[0] != tt.size:
            raise self.param_error(name_v, f"expected {tt.size} rows of values (one per time), "
                                   f"got shape {vv.shape}")
        if tt.size == 0 or vv.shape[1] == 0:
            raise self.param_error(name_v, "the table is empty")
        if not np.all(np.isfinite(vv)):
            raise self.param_error(name_v, "values must be finite")
        steps = np.diff(tt)
        if np.any(steps < 0):
            k = int(np.flatnonzero(steps < 0)[0])
            raise self.param_error(where or "time", f"times must be non-decreasing: "
                                   f"{tt[k + 1]} follows {tt[k]}")
        if np.any((steps[:-1] == 0) & (steps[1:] == 0)):
            raise self.param_error(where or "time", "a time may appear at most twice (a jump)")
        ext = p["extrapolation"]
        if ext not in _EXTRAPOLATIONS:
            raise self.param_error("extrapolation", f"expected one of {_EXTRAPOLATIONS}, "
                                   f"got {ext!r}")
        self.extrapolation = ext
        self.time, self.values = tt, vv
        jumps = tt[1:][steps == 0]
        if ext == "zero":
            jumps = np.concatenate([jumps, tt[:1], tt[-1:]])
        self.jumps = np.unique(jumps)
        self.declare_ports(outputs={"out": vv.shape[1]})

    def _read(self, path):
        import os

        try:
            path = os.fspath(path)
        except TypeError:
            raise self.param_error("path", f"expected a file name, got {path!r}") from None
        from ..errors import DiagramError
        from ..files import read_csv_table, read_npz_table

        try:
            if path.lower().endswith(".npz"):
                data, members = read_npz_table(path)
                missing = [k for k in ("t", "y") if k not in data]
                if missing:
                    raise self.param_error("path", f"{excerpt(path)}: NPZ file has no array "
                                           f"{missing[0]!r} (it has {excerpt(members)})")
                return data["t"], data["y"], "path"
            header, table = read_csv_table(path)
        except DiagramError as err:
            raise self.param_error("path", f"{excerpt(path)}: {err.message}") from None
        if table.shape[1] != len(header):
            raise self.param_error("path", f"{excerpt(path)}: {table.shape[1]} columns for "
                                   f"{len(header)} header names")
        return table[:, 0], table[:, 1:], "path"

    def breakpoints(self, t0, t_final):
        return [float(t) for t in self.jumps if t0 < t <= t_final]

    def _segment(self, i, t):
        tt, vv = self.time, self.values
        w = (t - tt[i]) / (tt[i + 1] - tt[i])
        return vv[i] + w * (vv[i + 1] - vv[i])

    def output(self, t, x, u, y, work):
        tt, vv = self.time, self.values
        n = tt.size
        if t < tt[0] or t >= tt[-1]:
            first = t < tt[0]
            if self.extrapolation == "zero":
                y[0][:] = 0.0
            elif self.extrapolation == "linear" and n > 1 and \
                    (tt[1] > tt[0] if first else tt[-1] > tt[-2]):
                y[0][:] = self._segment(0 if first else n - 2, t)
            else:
                y[0][:] = vv[0] if first else vv[-1]
            return
        i = int(np.searchsorted(tt, t, side="right")) - 1
        y[0][:] = self._segment(i, t)

    kernel_functions = {"table_value": "blocksim.blocks.table_kernels:table_value"}

    def kernel(self, k):
        # numba: the table is packed memory (its size is not in the source)
        if k.dialect != "numba" or k.what != "output":
            return False
        tv = k.memory(0)
        ext = ("hold", "linear", "zero").index(self.extrapolation)
        for i in range(self.outputs["out"]):
            k.line(f"{k.y('out', i)} = table_value({tv}, {ext}, {k.t}, {i})")
        return True

    def kernel_pack(self, work, room):
        # the times and the values in one array
        if getattr(self, "_tv", None) is None:
            self._tv = np.ascontiguousarray(np.column_stack([self.time, self.values]))
        return (self._tv,)


class NoiseMemory:
    """Per-run memory of a :class:`SampledNoise` block.

    The samples are drawn ahead in chunks (the same stream as one draw per
    hit): ``ahead[k - base]`` is sample ``k`` for ``base <= k < base + have``,
    already scaled; ``drawn`` samples have left the generator.
    """

    __slots__ = ("rng", "y", "drawn", "ahead", "base", "have", "meta")

    def __init__(self, rng, y):
        self.rng = rng
        self.y = y
        self.drawn = self.base = self.have = 0
        self.ahead = np.zeros((0, y.size))
        #: ``[base, last tick sampled]`` for the numba kernels
        self.meta = np.array([0, -1], dtype=np.int64)


class _BatchNoise:
    """Memory of a batch of :class:`SampledNoise` runs: a generator per run."""

    __slots__ = ("rngs", "y", "drawn", "chunk", "ahead", "base", "have")

    def __init__(self, rngs, y, chunk):
        self.rngs, self.y, self.chunk = rngs, y, chunk
        self.drawn = self.base = self.have = 0
        self.ahead = None


class SampledNoise(Block):
    """Base of seeded noise held over each sample interval (not registered).

    Sample ``k`` is the ``k``-th draw of ``numpy.random.default_rng(seed)``
    whatever the start time, so a run's noise does not depend on ``t0``.
    A subclass sets ``self.seed``, ``self.sample_time`` and the output width
    in ``setup``, and defines :meth:`_raw` (the stream's draws) and
    :meth:`_value` (a sample from ``width`` draws).
    """

    def _raw(self, rng, size):
        """``size`` draws of the stream (ndarray)."""
        raise NotImplementedError

    def _value(self, raw):
        """The held sample from ``width`` draws."""
        raise NotImplementedError

    def _discard(self, rng, samples):
        """Advance ``rng`` by ``samples`` samples (in chunks: bounded memory)."""
        w = self.outputs["out"]
        while samples > 0:
            n = min(samples, 1 << 16)
            self._raw(rng, n * w)
            samples -= n

    #: Samples drawn ahead at a time by one run.
    CHUNK = 256

    def _fill(self, work, tick, upto):
        """Make ``work.ahead`` hold samples ``tick .. upto - 1`` (drawn ahead in chunks)."""
        end = work.base + work.have
        if work.base <= tick and upto <= end:
            return
        w = self.outputs["out"]
        if tick < work.base:
            raise ValueError("a noise block cannot go back in its stream")
        if tick >= end:                       # nothing to keep
            if work.drawn < tick:
                self._discard(work.rng, tick - work.drawn)
                work.drawn = tick
            keep = np.zeros((0, w))
            start = tick
        else:
            keep = work.ahead[tick - work.base:work.have]
            start = tick
        n = max(upto - max(end, tick), self.CHUNK)
        fresh = self._value(self._raw(work.rng, n * w).reshape(n, w))
        work.ahead = np.concatenate([keep, fresh]) if keep.size else fresh
        work.base, work.have = start, keep.shape[0] + n
        work.drawn = start + work.have

    batched = True
    batch_varying = ("seed",)
    #: Samples drawn ahead per run and refill in a batch (one generator call each).
    BATCH_CHUNK = 1024

    def start_batch(self, t0, runs):
        # Each run keeps its own generator; the batch draws BATCH_CHUNK samples of
        # every run at a time (the stream is the same as drawn one by one).
        w = self.outputs["out"]
        work = _BatchNoise([np.random.default_rng(r.seed) for r in runs],
                           np.zeros((len(runs), w)), self.BATCH_CHUNK)
        ts = self.sample_time[0]
        first = self.first_tick(t0)
        if first >= 1 and first * ts > t0 + 1e-9 * ts:
            self.on_sample(t0, first - 1, (), work)
        return work

    def _batch_sample(self, tick, work):
        """Sample ``tick`` of every run from the chunks drawn ahead."""
        w = self.outputs["out"]
        if tick < work.base:
            raise ValueError("a batched noise block cannot go back in its stream")
        if tick >= work.base + work.have:
            for rng in work.rngs:       # the samples between the last chunk and tick
                self._discard(rng, tick - work.drawn)
            work.base = tick
            work.have = work.chunk
            work.ahead = np.stack([self._raw(rng, work.chunk * w).reshape(work.chunk, w)
                                   for rng in work.rngs], axis=1)      # (chunk, M, w)
            work.drawn = tick + work.chunk
        work.y[:] = self._value(work.ahead[tick - work.base])

    def start(self, t0):
        work = NoiseMemory(np.random.default_rng(self.seed), np.zeros(self.outputs["out"]))
        ts = self.sample_time[0]
        # Before the first hit the run makes, hold the sample of the interval
        # containing t0.
        first = self.first_tick(t0)
        work.meta[1] = first - 1
        if first >= 1 and first * ts > t0 + 1e-9 * ts:
            self.on_sample(t0, first - 1, (), work)
        return work

    def on_sample(self, t, tick, u, work):
        if isinstance(work, _BatchNoise):
            self._batch_sample(tick, work)
            return
        self._fill(work, tick, tick + 1)
        work.y[:] = work.ahead[tick - work.base]
        work.meta[1] = tick

    def output(self, t, x, u, y, work):
        y[0][:] = work.y

    def kernel(self, k):
        if k.dialect != "numba":
            if k.what != "output":
                return False
            for i in range(self.outputs["out"]):
                k.line(f"{k.y('out', i)} = {k.work()}.y.item({i})")
            return True
        if k.what not in ("output", "sample"):
            return False
        held, ahead, meta = k.memory(0), k.memory(1), k.memory(2)
        for i in range(self.outputs["out"]):
            if k.what == "output":
                k.line(f"{k.y('out', i)} = {held}[{i}]")
            else:
                k.line(f"{held}[{i}] = {ahead}[{k.tick} - {meta}[0], {i}]")
        if k.what == "sample":
            k.line(f"{meta}[1] = {k.tick}")
        return True

    def kernel_pack(self, work, room):
        # samples for every hit the call can make: one per accepted point
        nxt = int(work.meta[1]) + 1
        self._fill(work, nxt, nxt + room + 1)
        work.meta[0] = work.base
        return (work.y, work.ahead, work.meta)


@register
class BandLimitedWhiteNoise(SampledNoise):
    """Band-limited white noise: a held Gaussian sequence of power ``power``.

    Ports
    -----
    out : width of ``power``.

    Parameters
    ----------
    power : float or array_like
        Noise power ``P`` (height of the power spectral density), units^2/Hz
        (units^2 s), >= 0; one value per output element, or a scalar for
        width 1. Default 0.1.
    sample_time : float
        Correlation time ``Ts`` in s, > 0. Default 0.1.
    seed : int
        Seed of :func:`numpy.random.default_rng`, >= 0. Default 23341.

    States
    ------
    None (the generator lives in the per-run memory and is re-seeded at the
    start of every run, so two runs are bit-identical).

    Notes
    -----
    A discrete block with sample time ``(Ts, 0)``: its hits are breakpoints.
    On ``[k Ts, (k+1) Ts)`` the output is held at ``sqrt(P / Ts) * g_k``,
    so its variance is ``P / Ts`` and, for ``Ts`` small against the time
    constants of the system it drives, it approximates continuous white
    noise of intensity ``P``. ``g_k`` is the ``k``-th draw of
    ``rng = numpy.random.default_rng(seed)``: sample ``k`` is
    ``rng.standard_normal(w)`` for width ``w``, so the stream is consumed
    sample-major, element-minor (element ``i`` of sample ``k`` is scalar
    draw ``k * w + i``; for ``w = 1``, ``g_k = rng.standard_normal()`` of
    the ``k``-th call). ``k`` counts from ``t = 0`` whatever the start time:
    a run starting at ``t0 > 0`` skips the earlier draws. Before ``t = 0``
    the output is 0.
    """

    parameters = (
        Param("power", 0.1, "noise power P (PSD height), units^2 s; >= 0", "vector"),
        Param("sample_time", 0.1, "sample time Ts, s (> 0)", "number"),
        Param("seed", 23341, "seed of numpy.random.default_rng (int >= 0)", "int"),
    )

    def setup(self):
        power = as_vector("power", self.params["power"])
        if np.any(power < 0):
            raise self.param_error("power", f"must be >= 0, got {power.tolist()}")
        ts = as_positive("sample_time", self.params["sample_time"])
        self.seed = as_int("seed", self.params["seed"], minimum=0)
        self.power = power
        self.scale = np.sqrt(power / ts)
        self.sample_time = (ts, 0.0)
        self.set_feedthrough(())
        self.declare_ports(outputs={"out": power.size})

    def _raw(self, rng, size):
        return rng.standard_normal(size)

    def _value(self, raw):
        return self.scale * raw
