"""The PID controller: parallel and ideal forms, filtered derivative, anti-windup.

One block, continuous or discrete (with ``sample_time``). Without output
limits the continuous controller is linear and the compiler may fuse it; with
limits it has a saturation mode per element, located as a zero crossing like
:class:`~blocksim.blocks.discontinuous.Saturation`, and the anti-windup scheme
acts on its integral state. The limited and the discrete controllers also compute
a batch of ``M`` runs at once (``batched``), with each run's gains and limits.
"""

from __future__ import annotations

import numpy as np

from ..errors import DiagramError
from .base import Block, Param, register
from .checks import as_float, as_positive
from .linear import LinearBlock

__all__ = ["PID"]

_FORMS = ("parallel", "ideal")
_ANTI_WINDUP = ("none", "back_calculation", "clamping")


class _PIDModes:
    """Per-run memory of a PID.

    ``m``: the modes, int8: the saturation mode per element (+1 upper, -1
    lower, 0 linear), then with clamping anti-windup (``clamping``) the clamp
    flag per element (1: integration stopped), so that all of them are the
    generated back ends' mode vector. For the discrete controller also the
    integral ``i``, the filter state ``f`` and the values of the last hit
    (``f_new``, ``v`` unsaturated and ``y`` held output). In a batch of ``runs``
    runs each has one row per run, and ``gains`` the runs' gains and limits
    (see :meth:`PID._gains`), each of shape ``(M, 1)``.
    """

    __slots__ = ("m", "i", "f", "f_new", "v", "y", "gains")

    def __init__(self, w, clamping=False, runs=None):
        lead = () if runs is None else (runs,)
        self.m = np.zeros(lead + (2 * w if clamping else w,), dtype=np.int8)
        self.i = np.zeros(lead + (w,))
        self.f = np.zeros(lead + (w,))
        self.f_new = np.zeros(lead + (w,))
        self.v = np.zeros(lead + (w,))
        self.y = np.zeros(lead + (w,))
        self.gains = None


@register
class PID(LinearBlock):
    """PID controller with filtered derivative, output limits and anti-windup.

    Ports
    -----
    r : width ``w`` (or 1, broadcast). The setpoint.
    y : width ``w`` (or 1, broadcast). The measurement.
    u : width ``w``, the wider of ``r`` and ``y``. The control signal.

    Parameters
    ----------
    form : str, default "parallel"
        ``"parallel"``: ``u = P + I + D`` with gains ``Kp``, ``Ki``, ``Kd``
        as given; ``"ideal"``: ``u = Kp (P' + I' + D')``, i.e. the parallel
        form with ``Ki`` and ``Kd`` multiplied by ``Kp`` (Simulink's forms).
    Kp : float, default 1
        Proportional gain (units of ``u`` per unit of error).
    Ki : float, default 0
        Integral gain, 1/s (parallel form: ``u`` units per error unit per s).
    Kd : float, default 0
        Derivative gain, s.
    N : float, default 100
        Derivative filter coefficient, rad/s, > 0: the derivative term is
        ``Kd N s / (s + N)`` (Simulink's ``N``; the filter time constant is
        ``1/N``).
    b : float, default 1
        Setpoint weight of the proportional term: ``P = Kp (b r - y)``.
    c : float, default 1
        Setpoint weight of the derivative term: it acts on ``c r - y``.
    lower, upper : float, default -inf, +inf
        Output limits, ``lower <= upper`` (``u`` units).
    anti_windup : str, default "none"
        ``"none"``, ``"back_calculation"`` (the integral is driven by
        ``Kb (u - v)`` too, ``v`` the unsaturated output) or ``"clamping"``
        (integration stops while the output is saturated and the integrator
        input pushes it further out).
    Kb : float, default 1
        Back-calculation gain, 1/s, >= 0.
    sample_time : float or None, default None
        Period in s (> 0) of a discrete controller; ``None``: continuous.
    offset : float, default 0
        Time of the first sample hit of the discrete controller, s (>= 0).

    States
    ------
    Continuous: ``w`` integral states (the integral term ``I`` itself, in
    ``u`` units), then ``w`` derivative-filter states when ``Kd != 0``; all
    start at 0. Discrete: the same quantities as discrete states, no
    continuous ones.

    Feedthrough
    -----------
    ``r -> u`` when ``Kp b != 0`` or ``Kd c != 0``; ``y -> u`` when
    ``Kp != 0`` or ``Kd != 0`` (the gains after the ideal form's scaling).

    Notes
    -----
    With ``e = r - y`` and ``x_f`` the filter state, the continuous controller
    is ``I' = Ki e``, ``x_f' = N (c r - y - x_f)``, the unsaturated output
    ``v = Kp (b r - y) + I + Kd N (c r - y - x_f)`` and ``u = clip(v, lower,
    upper)``. Without limits this is the transfer function
    ``U = (Kp b + Ki/s + Kd c N s/(s+N)) R - (Kp + Ki/s + Kd N s/(s+N)) Y``.
    The filter starts at 0, so a non-zero ``c r(t0) - y(t0)`` gives an
    initial derivative kick that decays with time constant ``1/N``, as the
    transfer function's step response does.

    Anti-windup (with limits): ``back_calculation`` integrates
    ``I' = Ki e + Kb (u - v)``; ``clamping`` sets ``I' = 0`` while
    ``u`` is at the upper limit with ``Ki e > 0`` or at the lower limit with
    ``Ki e < 0``. Entering and leaving saturation, and the sign change of
    ``Ki e`` while saturated, are located as zero crossings.

    Discrete (``sample_time`` ``Ts`` given): at hit ``k`` the integral uses
    forward Euler, ``I[k+1] = I[k] + Ts Ki e[k]`` (plus ``Ts Kb (u[k] -
    v[k])`` for back-calculation, or no change while clamped), ``I[0] = 0``;
    the derivative filter uses backward Euler (Simulink's "backward Euler"
    filter method), ``x_f[k] = (x_f[k-1] + Ts N (c r[k] - y[k])) / (1 + Ts
    N)``, so the derivative term is ``Kd N (z - 1) / ((1 + N Ts) z - 1)``
    of ``c r - y``. The output is held between hits; before the first hit it
    is ``clip(0, lower, upper)``.
    """

    memoryless_modes = True

    #: The saturation mode is +1 (-1) exactly where the upper (lower) witness is
    #: active, and the clamp flag where the third one is.
    modes_follow_witnesses = True
    batched = True
    batch_varying = ("Kp", "Ki", "Kd", "N", "b", "c", "lower", "upper", "Kb")

    parameters = (
        Param("form", "parallel", "parallel (Kp + Ki/s + Kd D) or ideal (Kp (1 + Ki/s + Kd D))",
              "str"),
        Param("Kp", 1.0, "proportional gain", "number"),
        Param("Ki", 0.0, "integral gain, 1/s", "number"),
        Param("Kd", 0.0, "derivative gain, s", "number"),
        Param("N", 100.0, "derivative filter coefficient, rad/s (> 0): D = Kd N s/(s+N)",
              "number"),
        Param("b", 1.0, "setpoint weight of the proportional term", "number"),
        Param("c", 1.0, "setpoint weight of the derivative term", "number"),
        Param("lower", -np.inf, "lower output limit (-inf: none)", "number"),
        Param("upper", np.inf, "upper output limit (+inf: none)", "number"),
        Param("anti_windup", "none", "none, back_calculation or clamping", "str"),
        Param("Kb", 1.0, "back-calculation gain, 1/s (>= 0)", "number"),
        Param("sample_time", None, "period of a discrete PID, s (None: continuous)", "number"),
        Param("offset", 0.0, "first sample time of a discrete PID, s (>= 0)", "number"),
    )

    def setup(self):
        p = self.params
        form = p["form"]
        if form not in _FORMS:
            raise self.param_error("form", f"expected one of {_FORMS}, got {form!r}")
        aw = p["anti_windup"]
        if aw not in _ANTI_WINDUP:
            raise self.param_error("anti_windup", f"expected one of {_ANTI_WINDUP}, got {aw!r}")
        kp, ki, kd = (as_float(n, p[n]) for n in ("Kp", "Ki", "Kd"))
        self.N = as_positive("N", p["N"])
        self.b, self.c = as_float("b", p["b"]), as_float("c", p["c"])
        self.Kb = as_positive("Kb", p["Kb"], allow_zero=True)
        lo = as_float("lower", p["lower"], finite=False)
        hi = as_float("upper", p["upper"], finite=False)
        if np.isnan(lo) or np.isnan(hi):
            raise self.param_error("lower" if np.isnan(lo) else "upper", "must not be NaN")
        if lo > hi:
            raise self.param_error("lower", f"lower ({lo}) > upper ({hi})")
        self.lower, self.upper = lo, hi
        self.limited = bool(np.isfinite(lo) or np.isfinite(hi))
        self.anti_windup = aw
        scale = kp if form == "ideal" else 1.0
        self.P, self.I, self.D = kp, ki * scale, kd * scale
        if p["sample_time"] is None:
            self.discrete = False
        else:
            self.discrete = True
            ts = as_positive("sample_time", p["sample_time"])
            offset = as_float("offset", p["offset"])
            if offset < 0:
                raise self.param_error("offset", f"must be >= 0, got {offset}")
            self.sample_time = (ts, offset)
        self._own = (self.P, self.I, self.D, self.N, self.b, self.c, self.Kb, lo, hi)
        self.declare_ports(inputs=["r", "y"], outputs=["u"])
        pairs = []
        if self.P * self.b != 0 or self.D * self.c != 0:
            pairs.append(("r", "u"))
        if self.P != 0 or self.D != 0:
            pairs.append(("y", "u"))
        self.set_feedthrough(pairs)

    def output_widths(self, in_widths):
        known = [w for w in in_widths.values() if w is not None]
        if len(known) < 2:
            known = [w for w in known if w != 1]
        return {"u": max(known) if known else None}

    def configure(self, in_widths, out_widths):
        Block.configure(self, in_widths, out_widths)
        w = out_widths["u"]
        for port in ("r", "y"):
            if in_widths[port] not in (1, w):
                raise DiagramError(f"width {in_widths[port]} does not match the controller's "
                                   f"width {w}", port=port)
        self.width = w
        self.has_filter = self.D != 0
        if self.discrete:
            return
        if not self.limited:
            self._set_linear(w, in_widths)
            return
        self._model = None
        self.n_states = w * (2 if self.has_filter else 1)
        self.x0 = np.zeros(self.n_states)
        self.n_witnesses = 2 * w + (w if self.anti_windup == "clamping" else 0)

    def _set_linear(self, w, in_widths):
        """The unlimited continuous PID as a LinearModel (inputs ``[r, y]`` stacked)."""
        wr, wy = in_widths["r"], in_widths["y"]
        er = np.eye(w) if wr == w else np.ones((w, 1))
        ey = np.eye(w) if wy == w else np.ones((w, 1))
        N, P, I, D = self.N, self.P, self.I, self.D
        rows_B = [np.hstack([I * er, -I * ey])]
        C = [np.eye(w)]
        if self.has_filter:
            rows_B.append(np.hstack([N * self.c * er, -N * ey]))
            C.append(-D * N * np.eye(w))
        n = w * len(rows_B)
        A = np.zeros((n, n))
        if self.has_filter:
            A[w:, w:] = -N * np.eye(w)
        B = np.vstack(rows_B)
        Dm = np.hstack([(P * self.b + D * N * self.c) * er, -(P + D * N) * ey])
        self.set_model(A, B, np.hstack(C), Dm)

    def linear_model(self):
        return self._model

    # -- continuous, limited -------------------------------------------------------
    def start(self, t0):
        work = _PIDModes(self.width, clamping=self.anti_windup == "clamping")
        if self.discrete:
            work.y[:] = min(max(0.0, self.lower), self.upper)
        return work

    def batch_compatible(self, runs):
        # (the form of the controller and its feedthrough are the plan's; a linear
        # one called unfused is LinearBlock's, run by run)
        return self._model is None and all(
            r.limited == self.limited and r.has_filter == self.has_filter
            and r.feedthrough() == self.feedthrough() for r in runs)

    def start_batch(self, t0, runs):
        work = _PIDModes(self.width, clamping=self.anti_windup == "clamping", runs=len(runs))
        work.gains = tuple(np.array([[r._own[j]] for r in runs], dtype=float)
                           for j in range(len(self._own)))
        if self.discrete:
            lo, hi = work.gains[7:]
            work.y[:] = np.minimum(np.maximum(0.0, lo), hi)
        return work

    def _gains(self, work):
        """``(P, I, D, N, b, c, Kb, lower, upper)``: the block's own, or in a batch
        the runs' columns, ``(M, 1)`` each."""
        return self._own if work.gains is None else work.gains

    def _unsaturated(self, x, u, g):
        P, _, D, N, b, c = g[:6]
        r, y = u
        w = self.width
        v = P * (b * r - y) + x[..., :w]
        if self.has_filter:
            v = v + D * N * (c * r - y - x[..., w:])
        return v

    def witness(self, t, x, u, work, w):
        g = self._gains(work)
        lo, hi = g[7:]
        n = self.width
        v = self._unsaturated(x, u, g)
        w[..., :n] = v - hi
        w[..., n:2 * n] = lo - v
        if self.anti_windup == "clamping":
            push = g[1] * (u[0] - u[1])
            m = work.m[..., :n]
            w[..., 2 * n:] = np.where(m != 0, m * push, -1.0)

    def update_mode(self, t, x, u, work):
        if self.discrete or self._model is not None:
            return False
        g = self._gains(work)
        lo, hi = g[7:]
        v = self._unsaturated(x, u, g)
        n = self.width
        m = work.m[..., :n]
        m[...] = np.where(v > hi, 1, np.where(v < lo, -1, 0))
        if self.anti_windup == "clamping":    # the clamp flags, after the saturation modes
            work.m[..., n:] = (m != 0) & (m * g[1] * (u[0] - u[1]) > 0)
        return False

    def output_unlocked(self, t, x, u, y, work):
        # the branch chosen here is kept: the derivative integrates the branch of
        # this evaluation (as the generated kernels do), and the saturation
        # witnesses do not read it (the clamp witness reads it as its mode at t)
        self.update_mode(t, x, u, work)
        self.output(t, x, u, y, work)

    def output(self, t, x, u, y, work):
        if self.discrete:
            y[0][:] = work.y
        elif self._model is not None:
            super().output(t, x, u, y, work)
        else:
            g = self._gains(work)
            lo, hi = g[7:]
            m = work.m[..., :self.width]
            y[0][:] = np.where(m > 0, hi, np.where(m < 0, lo, self._unsaturated(x, u, g)))

    def derivative(self, t, x, u, dx, work):
        if self._model is not None:
            super().derivative(t, x, u, dx, work)
            return
        g = self._gains(work)
        r, y = u
        n = self.width
        di = g[1] * (r - y)
        if self.anti_windup == "back_calculation":
            lo, hi = g[7:]
            m = work.m[..., :n]
            v = self._unsaturated(x, u, g)
            sat = np.where(m > 0, hi, np.where(m < 0, lo, v))
            di = di + g[6] * (sat - v)
        elif self.anti_windup == "clamping":
            di = np.where(work.m[..., n:] != 0, 0.0, di)
        dx[..., :n] = di
        if self.has_filter:
            dx[..., n:] = g[3] * (g[5] * r - y - x[..., n:])

    def kernel(self, k):
        """The continuous PID with limits, every anti-windup scheme (both dialects).

        With clamping, the clamp flags are modes ``k.mode(n + i)`` after the
        saturation modes (``work.m[n:]``), chosen in the ``"mode"`` pass as
        :meth:`update_mode` chooses them; with the modes unlocked (location
        off) the output, the derivative and the clamp witness take the branch
        of their own evaluation, as :meth:`output_unlocked` leaves it for them.
        """
        if self.discrete or self._model is not None or k.what not in (
                "output", "derivative", "witness", "mode"):
            return False
        n = self.width
        clamping = self.anti_windup == "clamping"
        P, b, I = k.param(self.P), k.param(self.b), k.param(self.I)
        lo, hi = k.param(self.lower), k.param(self.upper)
        if self.has_filter:
            D, N, c = k.param(self.D), k.param(self.N), k.param(self.c)
        for i in range(n):
            r = k.u("r", i if self.inputs["r"] == n else 0)
            y = k.u("y", i if self.inputs["y"] == n else 0)
            v = k.local("v")          # as _unsaturated(), the same order of operations
            k.line(f"{v} = {P} * ({b} * {r} - {y}) + {k.x(i)}")
            if self.has_filter:
                k.line(f"{v} = {v} + {D} * {N} * ({c} * {r} - {y} - {k.x(n + i)})")
            m = k.mode(i)
            chosen = f"(1 if {v} > {hi} else (-1 if {v} < {lo} else 0))"   # NaN: 0
            if clamping and k.what != "output":
                # (unlocked: the mode of this evaluation, as output_unlocked sets it)
                mi = m if k.locked or k.what == "mode" else k.local("m")
                if mi != m:
                    k.line(f"{mi} = {chosen}")
            if k.what == "witness":
                k.line(f"{k.w(i)} = {v} - {hi}")
                k.line(f"{k.w(n + i)} = {lo} - {v}")
                if clamping:          # m * push where saturated, else inactive
                    k.line(f"{k.w(2 * n + i)} = {mi} * ({I} * ({r} - {y})) if {mi} != 0 "
                           f"else -1.0")
                continue
            if k.what == "mode":      # as update_mode
                k.line(f"{m} = {chosen}")
                if clamping:          # (m * I) * (r - y) > 0, in update_mode's order
                    k.line(f"{k.mode(n + i)} = 1 if {m} != 0 and {m} * {I} * ({r} - {y}) "
                           f"> 0.0 else 0")
                continue
            sat = (f"({hi} if {m} > 0 else ({lo} if {m} < 0 else {v}))" if k.locked else
                   f"({hi} if {v} > {hi} else ({lo} if {v} < {lo} else {v}))")
            if k.what == "output":
                k.line(f"{k.y('u', i)} = {sat}")
                continue
            di = f"{I} * ({r} - {y})"
            if self.anti_windup == "back_calculation":
                di = f"{di} + {k.param(self.Kb)} * ({sat} - {v})"
            elif clamping:
                held = (f"{k.mode(n + i)} != 0" if k.locked else
                        f"{mi} != 0 and {mi} * {I} * ({r} - {y}) > 0.0")
                di = f"0.0 if {held} else {di}"
            k.line(f"{k.dx(i)} = {di}")
            if self.has_filter:
                k.line(f"{k.dx(n + i)} = {N} * ({c} * {r} - {y} - {k.x(n + i)})")
        return True

    # -- discrete ------------------------------------------------------------------
    def on_sample(self, t, tick, u, work):
        P, _, D, N, b, c, _, lo, hi = self._gains(work)
        r, y = u
        ts = self.sample_time[0]
        v = P * (b * r - y) + work.i
        if self.has_filter:
            ed = c * r - y
            work.f_new[:] = (work.f + ts * N * ed) / (1.0 + ts * N)
            v = v + D * N * (ed - work.f_new)
        work.v[:] = v
        work.y[:] = np.clip(v, lo, hi)

    def on_update(self, t, tick, u, work):
        _, I, _, _, _, _, Kb, lo, hi = self._gains(work)
        r, y = u
        ts = self.sample_time[0]
        di = I * (r - y)
        if self.anti_windup == "back_calculation":
            di = di + Kb * (work.y - work.v)
        elif self.anti_windup == "clamping":
            m = np.where(work.v > hi, 1, np.where(work.v < lo, -1, 0))
            di = np.where(m * di > 0, 0.0, di)
        work.i += ts * di
        work.f[:] = work.f_new

