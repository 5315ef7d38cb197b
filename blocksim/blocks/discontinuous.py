"""Discontinuous blocks: nonlinearities, switches and slew limits.

None of them has continuous states. Saturation, DeadZone, Relay and Switch
have *modes* (which branch they are on), kept in their per-run ``work``
and locked within a solver step; they declare witness functions whose zero
crossings the engine locates, so every branch change happens at the time
the input crosses the threshold (see the block contract in
:mod:`blocksim.blocks.base`). With ``zero_crossings`` off the mode changes
at the first accepted step past the threshold. RateLimiter limits the
slope relative to the last accepted step (Simulink's semantics); its modes
(tracking, on a ramp) are locked too, leaving a ramp is located, entering
one is decided on the step by the secant rule and reported. Each also computes a
batch of runs at once (``batched``), with each run's limits, ends, points and
values, threshold or rates.
"""

from __future__ import annotations

import numpy as np

from ..errors import DiagramError
from .base import Block, Param, register, run_rows
from .checks import as_float, as_vector
from .modes import BatchModes, Modes, at_least, at_least_line, check_width, run_values
from .rate_limiter_kernel import rate_limiter_kernel

__all__ = ["Saturation", "DeadZone", "RateLimiter", "Relay", "Switch"]


class _BatchLimits(Modes):
    """Modes of a batch of saturations, with each run's limits, shape (M, width).

    ``up``/``down`` are the masks of the upper/lower branch (set with the modes).
    """

    __slots__ = ("lower", "upper", "up", "down", "n_up", "n_down")

    def __init__(self, shape):
        self.m = np.zeros(shape, dtype=np.int8)
        self.up = np.zeros(shape, dtype=bool)
        self.down = np.zeros(shape, dtype=bool)
        self.n_up = self.n_down = 0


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

    Notes
    -----
    Zero crossings: the branch (below, linear, above) is locked within a
    solver step and changes where ``u`` crosses a limit, located by the
    engine; with ``zero_crossings`` off the input is clipped at every
    evaluation.
    """

    modes_follow_witnesses = True

    memoryless_modes = True
    batched = True
    batch_varying = ("lower", "upper")

    parameters = (
        Param("lower", -1.0, "lower limit (-inf: none)", "vector", allow_inf=True),
        Param("upper", 1.0, "upper limit (+inf: none)", "vector", allow_inf=True),
    )

    def setup(self):
        lo = as_vector("lower", self.params["lower"], finite=False)
        hi = as_vector("upper", self.params["upper"], finite=False)
        if np.any(lo > hi):
            raise self.param_error("lower", f"lower ({lo.tolist()}) > upper ({hi.tolist()})")
        self.lower = lo if lo.size > 1 else float(lo[0])
        self.upper = hi if hi.size > 1 else float(hi[0])
        self._scalar = False
        self.declare_ports(inputs=["in"], outputs=["out"])

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        w = in_widths["in"]
        check_width("in", w, {"lower": self.lower, "upper": self.upper})
        # A scalar signal is clipped in Python floats (np.clip costs ~5 us).
        self._scalar = w == 1 and isinstance(self.lower, float) \
            and isinstance(self.upper, float)
        self.n_witnesses = 2 * w

    def start(self, t0):
        return Modes(self.inputs["in"])

    def start_batch(self, t0, runs):
        w = self.inputs["in"]
        work = _BatchLimits((len(runs), w))
        work.lower, work.upper = run_rows(runs, "lower", w), run_rows(runs, "upper", w)
        return work

    def _limits(self, work):
        if isinstance(work, _BatchLimits):
            return work.lower, work.upper
        return self.lower, self.upper

    def witness(self, t, x, u, work, w):
        # active: above upper (w[:n]) / below lower (w[n:])
        if self._scalar and u[0].ndim == 1:
            v = u[0][0]
            w[0] = v - self.upper
            w[1] = self.lower - v
        else:
            lo, hi = self._limits(work)
            n = u[0].shape[-1]
            np.subtract(u[0], hi, out=w[..., :n])
            np.subtract(lo, u[0], out=w[..., n:])

    def update_mode(self, t, x, u, work):
        v = u[0]
        if self._scalar and v.ndim == 1:
            s = v.item(0)
            work.m[0] = 1 if s > self.upper else (-1 if s < self.lower else 0)
        else:
            lo, hi = self._limits(work)
            work.m[:] = np.where(v > hi, 1, np.where(v < lo, -1, 0))
            if isinstance(work, _BatchLimits):
                np.greater(work.m, 0, out=work.up)
                np.less(work.m, 0, out=work.down)
                work.n_up, work.n_down = int(work.up.sum()), int(work.down.sum())
        return False

    def output(self, t, x, u, y, work):
        m = work.m
        if self._scalar and m.ndim == 1:
            k = m.item(0)
            y[0][0] = self.upper if k > 0 else (self.lower if k < 0 else u[0][0])
        elif isinstance(work, _BatchLimits):
            out = y[0]
            np.copyto(out, u[0])
            if work.n_up:
                np.copyto(out, work.upper, where=work.up)
            if work.n_down:
                np.copyto(out, work.lower, where=work.down)
        else:
            y[0][:] = np.where(m > 0, self.upper, np.where(m < 0, self.lower, u[0]))


    def output_unlocked(self, t, x, u, y, work):
        if self._scalar and u[0].ndim == 1:
            v = u[0][0]
            lo, hi = self.lower, self.upper
            y[0][0] = lo if v < lo else (hi if v > hi else v)   # NaN passes through
        else:
            lo, hi = self._limits(work)
            np.maximum(u[0], lo, out=y[0])
            np.minimum(y[0], hi, out=y[0])

    def kernel(self, k):
        w = self.inputs["in"]
        lo = np.broadcast_to(self.lower, (w,))
        hi = np.broadcast_to(self.upper, (w,))
        los, his = k.param(lo), k.param(hi)
        for i in range(w):
            u = k.u("in", i)
            if k.what == "witness":
                k.line(f"{k.w(i)} = {u} - {his[i]}")
                k.line(f"{k.w(w + i)} = {los[i]} - {u}")
            elif k.what == "mode":      # as update_mode (NaN: 0)
                k.line(f"{k.mode(i)} = 1 if {u} > {his[i]} else (-1 if {u} < {los[i]} else 0)")
            elif k.what != "output":
                return False
            elif k.locked:
                m = k.mode(i)
                k.line(f"{k.y('out', i)} = {his[i]} if {m} > 0 else ({los[i]} if {m} < 0 "
                       f"else {u})")
            elif self._scalar:
                k.line(f"{k.y('out', i)} = {los[i]} if {u} < {los[i]} else ({his[i]} if "
                       f"{u} > {his[i]} else {u})")
            else:   # np.maximum then np.minimum: NaN propagates
                v = k.local("v")
                k.line(f"{v} = {u} if {u} != {u} else ({los[i]} if {u} < {los[i]} else {u})")
                k.line(f"{k.y('out', i)} = {v} if {v} != {v} else ({his[i]} if {v} > {his[i]} "
                       f"else {v})")
        return True


def _scalar_or_vector(v):
    return v if v.size > 1 else float(v[0])


@register
class DeadZone(Block):
    """Zero output inside ``[start, end]``, shifted input outside.

    Ports
    -----
    in : any width.
    out : same width.

    Parameters
    ----------
    start : float or array_like
        Lower end of the dead zone (input units). Default -0.5.
    end : float or array_like
        Upper end, ``start <= end``. Default 0.5.

    Feedthrough
    -----------
    ``in -> out``.

    Notes
    -----
    Elementwise (Simulink's Dead Zone): ``y = u - end`` for ``u > end``,
    ``y = u - start`` for ``u < start``, ``y = 0`` otherwise. The output is
    continuous in ``u``.
    Its branch is a zero-crossing mode, as for Saturation.
    """

    modes_follow_witnesses = True

    memoryless_modes = True
    batched = True
    batch_varying = ("start", "end")

    parameters = (
        Param("start", -0.5, "lower end of the dead zone", "vector"),
        Param("end", 0.5, "upper end of the dead zone", "vector"),
    )

    def setup(self):
        lo = as_vector("start", self.params["start"])
        hi = as_vector("end", self.params["end"])
        if lo.size > 1 and hi.size > 1 and lo.size != hi.size:
            raise self.param_error("end", f"width {hi.size} does not match start's {lo.size}")
        if np.any(lo > hi):
            raise self.param_error("start", f"start ({lo.tolist()}) > end ({hi.tolist()})")
        self.lower, self.upper = _scalar_or_vector(lo), _scalar_or_vector(hi)
        self.declare_ports(inputs=["in"], outputs=["out"])

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        check_width("in", in_widths["in"], {"start": self.lower, "end": self.upper})
        self.n_witnesses = 2 * in_widths["in"]

    def start(self, t0):
        return Modes(self.inputs["in"])

    def start_batch(self, t0, runs):
        return BatchModes(runs, self.inputs["in"], ("lower", "upper"))

    def witness(self, t, x, u, work, w):
        lo, hi = run_values(self, work, "lower", "upper")
        n = u[0].shape[-1]
        np.subtract(u[0], hi, out=w[..., :n])
        np.subtract(lo, u[0], out=w[..., n:])

    def update_mode(self, t, x, u, work):
        lo, hi = run_values(self, work, "lower", "upper")
        v = u[0]
        work.m[:] = np.where(v > hi, 1, np.where(v < lo, -1, 0))
        return False

    def output(self, t, x, u, y, work):
        lo, hi = run_values(self, work, "lower", "upper")
        v, m = u[0], work.m
        y[0][:] = np.where(m > 0, v - hi, np.where(m < 0, v - lo, 0.0))

    def kernel(self, k):
        w = self.inputs["in"]
        los = k.param(np.broadcast_to(self.lower, (w,)))
        his = k.param(np.broadcast_to(self.upper, (w,)))
        for i in range(w):
            u, lo, hi = k.u("in", i), los[i], his[i]
            if k.what == "witness":
                k.line(f"{k.w(i)} = {u} - {hi}")
                k.line(f"{k.w(w + i)} = {lo} - {u}")
            elif k.what == "mode":      # as update_mode (NaN: 0)
                k.line(f"{k.mode(i)} = 1 if {u} > {hi} else (-1 if {u} < {lo} else 0)")
            elif k.what != "output":
                return False
            elif k.locked:
                m = k.mode(i)
                k.line(f"{k.y('out', i)} = ({u} - {hi}) if {m} > 0 else "
                       f"(({u} - {lo}) if {m} < 0 else 0.0)")
            else:       # the branch update_mode would choose from u
                k.line(f"{k.y('out', i)} = ({u} - {hi}) if {u} > {hi} else "
                       f"(({u} - {lo}) if {u} < {lo} else 0.0)")
        return True


class _RateMemory(Modes):
    """Per-run memory of a RateLimiter.

    ``m[i]``: 0 tracking the input, +1/-1 on the rising/falling ramp (set by
    ``update_mode`` only). ``t``, ``y``, ``u``: time, output and input at the
    last accepted step (``t`` is None before the first); ``t_prev``,
    ``u_prev``: time and input at the accepted step before it. In a batch
    (``width`` a shape ``(M, width)``) one row per run, the runs sharing their
    steps, and ``values`` the runs' ``rising``, ``falling`` and ``initial``.
    """

    __slots__ = ("t", "y", "u", "t_prev", "u_prev", "values")

    def __init__(self, width, values=None):
        super().__init__(width)
        self.t = self.t_prev = None
        self.y = np.zeros(width)
        self.u = np.zeros(width)
        self.u_prev = np.zeros(width)
        self.values = values


#: A jump of the input at an instant (a breakpoint) smaller than this times
#: ``1 + |u|`` is taken for the round-off of a continuous input.
_JUMP = 1e-12


@register
class RateLimiter(Block):
    """Limit the rate of change of a signal (Simulink's Rate Limiter).

    Ports
    -----
    in : any width.
    out : same width.

    Parameters
    ----------
    rising : float or array_like
        Largest rate of increase, units/s, > 0 (``inf``: no limit). Default 1.
    falling : float or array_like
        Largest rate of decrease, units/s, < 0 (``-inf``: no limit).
        Default -1.
    initial : float, array_like or None
        Output at the start time. Default ``None``: the input at the start
        time. (Where the rate towards the input is infinite, the output is
        the input from the start.)

    Feedthrough
    -----------
    ``in -> out``.

    Notes
    -----
    Elementwise, the output is continuous and its slope stays within
    ``[falling, rising]`` units/s. With ``t_p``, ``y_p`` the time and output
    of the last accepted (major) step, as in Simulink, and ``h = t - t_p``.

    **Zero crossings on** (the default). Each element has a mode, locked
    within a solver step: tracking (``y = u``), rising-limited
    (``y = y_p + rising * h``, a ramp) or falling-limited
    (``y = y_p + falling * h``).

    - *Leaving a limit* is located as a zero crossing: the instant the input
      meets the ramp again (``u - ramp`` changes sign) is found to the time
      tolerance and the block tracks from there; the error is of the
      solver's order.
    - *Entering a limit* depends on the input's slope, which the block does
      not see. It is decided by the secant rule on the step: the limit
      starts where the input's mean slope since the last accepted step
      reaches ``rising`` (``falling``); that instant is located, so the
      output never exceeds the rate, but it lies up to one step after the
      instant ``u'`` reaches the rate. The output error there is
      ``u'' d^2 / 2`` for a delay ``d`` (second order in the step): the
      run's summary counts these switches and says so (``Result.warnings``;
      their events have kind ``"unlocated"``).
    - A jump of the input (at a breakpoint, or at the start against
      ``initial``) starts a ramp at the jump from the output just before it;
      so a unit step at ``t_s`` through ``rising = 2`` gives a ramp ending
      at ``t_s + 0.5`` exactly (located).

    **Zero crossings off.** Simulink's per-step rule at every evaluation
    (every solver stage too): the output at ``t`` is ``y_p + rising * h`` if
    ``u(t) - y_p > rising * h``, ``y_p + falling * h`` if
    ``u(t) - y_p < falling * h``, and ``u(t)`` itself otherwise; at
    ``t = t_p`` it is ``y_p``. Under a fixed-step solver this is the
    recursion ``y[k] = y[k-1] + clip(u[k] - y[k-1], falling*dt, rising*dt)``
    (with ``y[k] = u[k]`` exactly when the limits are not active). A jump
    of the input at a breakpoint ``t_b`` is seen at the accepted step
    ending at ``t_b`` and limited relative to the step before it. The
    summary counts the switches, first order in the step.
    """

    batched = True
    batch_varying = ("rising", "falling", "initial")

    parameters = (
        Param("rising", 1.0, "largest rate of increase, units/s (> 0; inf: none)", "vector",
              allow_inf=True),
        Param("falling", -1.0, "largest rate of decrease, units/s (< 0; -inf: none)", "vector",
              allow_inf=True),
        Param("initial", None, "output at the start time (default: the input)", "vector"),
    )

    def setup(self):
        rise = as_vector("rising", self.params["rising"], finite=False)
        fall = as_vector("falling", self.params["falling"], finite=False)
        if np.any(np.isnan(rise)) or np.any(rise <= 0):
            raise self.param_error("rising", f"must be > 0, got {rise.tolist()}")
        if np.any(np.isnan(fall)) or np.any(fall >= 0):
            raise self.param_error("falling", f"must be < 0, got {fall.tolist()}")
        init = self.params["initial"]
        self.initial = None if init is None else _scalar_or_vector(as_vector("initial", init))
        self.rising, self.falling = _scalar_or_vector(rise), _scalar_or_vector(fall)
        self.declare_ports(inputs=["in"], outputs=["out"])

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        w = in_widths["in"]
        limits = {"rising": self.rising, "falling": self.falling}
        if self.initial is not None:
            limits["initial"] = self.initial
        check_width("in", w, limits)
        # w[:w] enter the rising limit, w[w:2w] the falling one (tracking: the
        # secant rule, not the instant u' reaches the rate), w[2w:] leave a limit
        self.n_witnesses = 3 * w
        self.witness_exact = np.repeat([False, False, True], w)

    def start(self, t0):
        return _RateMemory(self.outputs["out"])

    def batch_compatible(self, runs):
        # (an initial output in every run or in none)
        return all((r.initial is None) == (self.initial is None) for r in runs)

    def start_batch(self, t0, runs):
        w = self.outputs["out"]
        names = ("rising", "falling") + (() if self.initial is None else ("initial",))
        return _RateMemory((len(runs), w), {n: run_rows(runs, n, w) for n in names})

    def _rates(self, work):
        """``(rising, falling)``: the block's, or in a batch the runs' rows."""
        v = work.values
        return (self.rising, self.falling) if v is None else (v["rising"], v["falling"])

    def _initial(self, work):
        return self.initial if work.values is None else work.values.get("initial")

    def _bands(self, h, work):
        """The change allowed over ``h`` s: ``(rising * h, falling * h)`` (``h = 0``: none,
        or unlimited where the rate is infinite)."""
        rising, falling = self._rates(work)
        if h > 0:
            return rising * h, falling * h
        return (np.where(np.isinf(rising), np.inf, 0.0),
                np.where(np.isinf(falling), -np.inf, 0.0))

    def _limited(self, t, u, work):
        """Simulink's per-step rule: ``u`` limited relative to the last accepted step."""
        if work.t is None:
            initial = self._initial(work)
            return u if initial is None else initial
        h = t - work.t
        if h <= 0:
            return work.y
        up, down = self._bands(h, work)
        delta = u - work.y
        return np.where(delta > up, work.y + up, np.where(delta < down, work.y + down, u))

    def _secant(self, v, t, t_ref, u_ref, work):
        """How far the input's secant since ``(t_ref, u_ref)`` exceeds the rates:
        ``(rising, falling)`` arrays, positive beyond (never for an infinite rate)."""
        up, down = self._bands(t - t_ref, work)
        return (np.where(np.isinf(up), -1.0, v - u_ref - up),
                np.where(np.isinf(down), -1.0, u_ref + down - v))

    def _entering_now(self, v, t, work):
        """At the instant of the last accepted step: how far the rule's output there
        is off the input (a jump, beyond round-off) or the input's secant over the
        step before beyond the rates; positive: the limit is on."""
        up, down = self._bands(0.0, work)
        slack = _JUMP * (1.0 + np.abs(v))
        rise, fall = v - work.y - slack - up, work.y - v - slack + down
        if work.t_prev is not None:
            s_rise, s_fall = self._secant(v, t, work.t_prev, work.u_prev, work)
            rise, fall = np.maximum(rise, s_rise), np.maximum(fall, s_fall)
        return rise, fall

    def output(self, t, x, u, y, work):
        m = work.m
        if work.t is None or not m.any():
            y[0][:] = u[0]
            return
        up, down = self._bands(t - work.t, work)
        y[0][:] = np.where(m > 0, work.y + up, np.where(m < 0, work.y + down, u[0]))

    def output_unlocked(self, t, x, u, y, work):
        y[0][:] = self._limited(t, u[0], work)

    def witness(self, t, x, u, work, w):
        v, m, n = u[0], work.m, u[0].shape[-1]
        if work.t is None:
            w[:] = -1.0
            return
        h = t - work.t
        if h > 0:
            # tracking: the input's secant since the last step beyond a rate;
            # on a ramp: the input back across it
            enter_up, enter_down = self._secant(v, t, work.t, work.u, work)
            up, down = self._bands(h, work)
            leave_up, leave_down = work.y + up - v, v - work.y - down
        else:
            # at the last step's instant: as update_mode decides there
            enter_up, enter_down = self._entering_now(v, t, work)
            leave_up, leave_down = at_least(work.y, v), at_least(v, work.y)
        w[..., :n] = np.where(m == 0, enter_up, -1.0)
        w[..., n:2 * n] = np.where(m == 0, enter_down, -1.0)
        w[..., 2 * n:] = np.where(m > 0, leave_up, np.where(m < 0, leave_down, -1.0))

    def update_mode(self, t, x, u, work):
        v, m = u[0], work.m
        if work.t is None:          # the start: the output is `initial`
            initial = self._initial(work)
            work.t = t
            work.y[:] = v if initial is None else initial
            work.u[:] = v
        h = t - work.t
        if h > 0:
            # tracking: the input's secant since the last step (as the witnesses);
            # on a ramp: the input against the ramp (Simulink's rule)
            s_rise, s_fall = self._secant(v, t, work.t, work.u, work)
            up, down = self._bands(h, work)
            rise = np.where(m == 0, s_rise > 0, v - work.y > up)
            fall = np.where(m == 0, s_fall > 0, v - work.y < down)
        else:
            # after on_step at t (a located crossing, a breakpoint): the rule's
            # output there against the input, or the secant over the step before
            s_rise, s_fall = self._entering_now(v, t, work)
            rise, fall = s_rise > 0, s_fall > 0
        m[:] = np.where(rise, 1, np.where(fall, -1, 0))
        return False

    def on_step(self, t, x, u, work):
        if work.t is not None and t > work.t:
            work.t_prev = work.t
            work.u_prev[:] = work.u
        work.y[:] = self._limited(t, u[0], work)
        work.u[:] = u[0]
        work.t = t

    def kernel(self, k):
        return rate_limiter_kernel(self, k)

    def kernel_pack(self, work, room):
        # the times, NaN for none yet; the arrays are the memory's own
        tm = np.array([np.nan if work.t is None else work.t,
                       np.nan if work.t_prev is None else work.t_prev])
        return tm, work.y, work.u, work.u_prev

    def kernel_unpack(self, work, arrays):
        tm = arrays[0]
        work.t = None if np.isnan(tm[0]) else float(tm[0])
        work.t_prev = None if np.isnan(tm[1]) else float(tm[1])


@register
class Relay(Block):
    """Two-level switch with hysteresis (Simulink's Relay).

    Ports
    -----
    in : any width.
    out : same width.

    Parameters
    ----------
    on_point : float or array_like
        Switch-on point: the relay turns on when ``u >= on_point``.
        Default 0.
    off_point : float or array_like
        Switch-off point, ``<= on_point``: the relay turns off when
        ``u <= off_point``. Default 0.
    on_value : float or array_like
        Output when on. Default 1.
    off_value : float or array_like
        Output when off. Default 0.

    Feedthrough
    -----------
    ``in -> out``.

    Notes
    -----
    Elementwise. The output is ``on_value`` while the relay is on and
    ``off_value`` while it is off; the state changes only at accepted points:
    it turns on where ``u`` reaches ``on_point`` while off, and off where
    ``u`` reaches ``off_point`` while on (the switching instants are located
    as zero crossings, so hysteresis is kept exactly and a loop through the
    relay cannot slide along a threshold). At the start the relay is on if
    ``u >= on_point``, else off. ``off_point < on_point`` gives hysteresis;
    equal points give a threshold (on at or above it).
    """

    modes_follow_witnesses = True
    batched = True
    batch_varying = ("on_point", "off_point", "on_value", "off_value")

    parameters = (
        Param("on_point", 0.0, "input at or above which the relay turns on", "vector"),
        Param("off_point", 0.0, "input at or below which the relay turns off", "vector"),
        Param("on_value", 1.0, "output when on", "vector"),
        Param("off_value", 0.0, "output when off", "vector"),
    )

    def setup(self):
        vals = {n: as_vector(n, self.params[n]) for n in
                ("on_point", "off_point", "on_value", "off_value")}
        sizes = {v.size for v in vals.values()} - {1}
        if len(sizes) > 1:
            raise self.param_error("on_point", "on_point, off_point, on_value and off_value "
                                   "must have equal widths or be scalars, got "
                                   f"{[v.size for v in vals.values()]}")
        if np.any(vals["off_point"] > vals["on_point"]):
            raise self.param_error("off_point", f"off_point ({vals['off_point'].tolist()}) > "
                                   f"on_point ({vals['on_point'].tolist()})")
        self.on_point, self.off_point, self.on_value, self.off_value = (
            _scalar_or_vector(vals[n]) for n in ("on_point", "off_point", "on_value", "off_value"))
        self.declare_ports(inputs=["in"], outputs=["out"])

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        check_width("in", in_widths["in"], {n: getattr(self, n) for n in
                                             ("on_point", "off_point", "on_value", "off_value")})
        self.n_witnesses = out_widths["out"]

    def start(self, t0):
        return Modes(self.outputs["out"])

    def start_batch(self, t0, runs):
        return BatchModes(runs, self.outputs["out"], self.batch_varying)

    def witness(self, t, x, u, work, w):
        # active: a switch is due (off and above on_point, or on and below off_point)
        on_pt, off_pt = run_values(self, work, "on_point", "off_point")
        v = u[0]
        w[:] = np.where(work.m > 0, at_least(off_pt, v), at_least(v, on_pt))

    def update_mode(self, t, x, u, work):
        on_pt, off_pt = run_values(self, work, "on_point", "off_point")
        v, on = u[0], work.m > 0
        on = np.where(v >= on_pt, True, np.where(v <= off_pt, False, on))
        work.m[:] = on
        return False

    def output(self, t, x, u, y, work):
        on_val, off_val = run_values(self, work, "on_value", "off_value")
        y[0][:] = np.where(work.m > 0, on_val, off_val)

    def kernel(self, k):
        w = self.outputs["out"]
        on_pt, off_pt, on_val, off_val = (
            k.param(np.broadcast_to(v, (w,))) for v in
            (self.on_point, self.off_point, self.on_value, self.off_value))
        for i in range(w):
            u, m = k.u("in", i), k.mode(i)
            if k.what == "witness":     # as witness(): a switch is due
                at_least_line(k, k.w(i),
                              f"({off_pt[i]} - {u}) if {m} > 0 else ({u} - {on_pt[i]})")
            elif k.what == "output":     # the relay's memory is its mode, locked or not
                k.line(f"{k.y('out', i)} = {on_val[i]} if {m} > 0 else {off_val[i]}")
            elif k.what == "mode":       # as update_mode: on, off, or kept between (NaN)
                k.line(f"{m} = 1 if {u} >= {on_pt[i]} else (0 if {u} <= {off_pt[i]} else "
                       f"(1 if {m} > 0 else 0))")
            else:
                return False
        return True


_CRITERIA = (">=", ">", "!=0")


@register
class Switch(Block):
    """Pass ``in1`` or ``in2`` depending on ``control`` (Simulink's Switch).

    Ports
    -----
    in1 : width ``w`` (or 1, broadcast).
    control : width 1 or ``w``.
    in2 : width ``w`` (or 1, broadcast).
    out : width ``w``, the wider of ``in1`` and ``in2``.

    Parameters
    ----------
    criteria : str
        ``">="`` (default): pass ``in1`` when ``control >= threshold``;
        ``">"``: when ``control > threshold``; ``"!=0"``: when
        ``control != 0``.
    threshold : float
        Threshold of the first two criteria. Default 0.

    Feedthrough
    -----------
    Every input to ``out``.

    Notes
    -----
    Elementwise when ``control`` has width ``w``. Otherwise ``in2`` is
    passed. Which input is passed is a mode, changed at accepted points
    where ``control`` crosses ``threshold`` (for ``"!=0"``: where it jumps
    to or from zero), located as a zero crossing.
    """

    modes_follow_witnesses = True

    memoryless_modes = True
    batched = True
    batch_varying = ("threshold",)

    parameters = (
        Param("criteria", ">=", "pass in1 when: '>=' or '>' threshold, or '!=0'", "str"),
        Param("threshold", 0.0, "threshold of the control input", "number"),
    )

    def setup(self):
        crit = self.params["criteria"]
        if crit not in _CRITERIA:
            raise self.param_error("criteria", f"expected one of {_CRITERIA}, got {crit!r}")
        self.criteria = crit
        self.threshold = as_float("threshold", self.params["threshold"])
        self.declare_ports(inputs=["in1", "control", "in2"], outputs=["out"])

    def output_widths(self, in_widths):
        data = [in_widths["in1"], in_widths["in2"]]
        if None in data:
            known = [w for w in data if w is not None and w != 1]
            return {"out": known[0] if known else None}
        return {"out": max(data)}

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        w = out_widths["out"]
        for port in ("in1", "control", "in2"):
            if in_widths[port] not in (1, w):
                raise DiagramError(f"width {in_widths[port]} does not match the switch's "
                                   f"width {w}", port=port)

        self.n_witnesses = in_widths["control"]

    def start(self, t0):
        return Modes(self.inputs["control"])

    def start_batch(self, t0, runs):
        return BatchModes(runs, self.inputs["control"], ("threshold",))

    def witness(self, t, x, u, work, w):
        # active: the control crossed the threshold away from the current input
        (th,) = run_values(self, work, "threshold")
        c, take = u[1], work.m > 0
        if self.criteria == ">=":
            w[:] = np.where(take, th - c, at_least(c, th))
        elif self.criteria == ">":
            w[:] = np.where(take, at_least(th, c), c - th)
        else:
            w[:] = np.where(take, at_least(0.0, np.abs(c)), np.abs(c))

    def _take(self, c, work):
        (th,) = run_values(self, work, "threshold")
        if self.criteria == ">=":
            return c >= th
        if self.criteria == ">":
            return c > th
        return c != 0

    def update_mode(self, t, x, u, work):
        work.m[:] = self._take(u[1], work)
        return False

    def output(self, t, x, u, y, work):
        y[0][:] = np.where(work.m > 0, u[0], u[2])

    def output_unlocked(self, t, x, u, y, work):
        # the input chosen from the control at this evaluation; the mode (and
        # with it the witnesses, which depend on it) stays that of the last
        # accepted point, so a switch inside a step is seen and counted there
        y[0][:] = np.where(self._take(u[1], work), u[0], u[2])

    def kernel(self, k):
        w = self.outputs["out"]
        wc = self.inputs["control"]
        th = k.param(self.threshold)
        crit = self.criteria
        if k.what == "witness":
            for i in range(wc):
                c, m, target = k.u("control", i), k.mode(i), k.w(i)
                if crit == ">=":
                    a = k.local("a")
                    at_least_line(k, a, f"{c} - {th}")
                    k.line(f"{target} = ({th} - {c}) if {m} > 0 else {a}")
                elif crit == ">":
                    a = k.local("a")
                    at_least_line(k, a, f"{th} - {c}")
                    k.line(f"{target} = {a} if {m} > 0 else ({c} - {th})")
                else:
                    a = k.local("a")
                    at_least_line(k, a, f"0.0 - abs({c})")
                    k.line(f"{target} = {a} if {m} > 0 else abs({c})")
            return True
        take_of = {">=": "{c} >= {th}", ">": "{c} > {th}", "!=0": "{c} != 0.0"}[crit]
        if k.what == "mode":        # as update_mode: the control's test (NaN: only != 0)
            for i in range(wc):
                k.line(f"{k.mode(i)} = 1 if " + take_of.format(c=k.u("control", i), th=th)
                       + " else 0")
            return True
        if k.what != "output":
            return False
        for i in range(w):
            j = i if wc == w else 0
            a = k.u("in1", i if self.inputs["in1"] == w else 0)
            b = k.u("in2", i if self.inputs["in2"] == w else 0)
            if k.locked:
                take = f"{k.mode(j)} > 0"
            else:       # the input update_mode would choose from the control
                take = take_of.format(c=k.u("control", j), th=th)
            k.line(f"{k.y('out', i)} = {a} if {take} else {b}")
        return True
