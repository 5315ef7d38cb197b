"""The time loop: one loop for every solver, with breakpoints and zero crossings.

Every solver is driven through one protocol, scipy's ``OdeSolver`` (``t``,
``y``, ``status``, ``step()``, ``dense_output()``): scipy's adaptive methods
as they are, the fixed-step methods through
:class:`~blocksim.solvers.fixed.FixedStepSolver`, a diagram without states
through :class:`_NoStates`.

Breakpoints (block discontinuities, sample hits counted in integer ticks,
and the times where a transport delay replays an earlier discontinuity)
split ``[t0, t_final]`` into segments; the solver lands exactly on each,
evaluations at it from inside the segment see the left limit, and the next
segment starts afresh. Inside a segment the modes of discontinuous blocks
are locked; after each step the witness functions are compared with the
step's start and a change is located by root finding on the step's dense
output (for fixed-step methods: the step taken again, shorter). The run
then stops there, switches the modes and restarts. At every accepted point
the context makes all signals current, values are checked for NaN/Inf and
the requested output times are logged.
"""

from __future__ import annotations

import heapq
import math
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from ..errors import BlocksimError, OptionError, SimulationError
from ..result import Recorder, Result
from ..budget import StepForecast, run_location
from .adaptive import ADAPTIVE_METHODS, make_solver
from .fixed import FIXED_METHODS, FixedStepSolver

__all__ = ["Options", "SOLVERS", "run", "Run"]

SOLVERS = tuple(FIXED_METHODS) + ADAPTIVE_METHODS

#: Depth of the propagation of a discontinuity through transport delays
#: (a jump at t gives breakpoints t + tau1, t + tau1 + tau2, ...).
DELAY_DEPTH = 4
#: Zeno: this many events of one block within ``ZENO_WINDOW * max(1, |t|)`` s.
ZENO_EVENTS = 20
ZENO_WINDOW = 1e-6
#: Most crossings a generated loop handles before the driver records them (and
#: checks them for Zeno behaviour).
LOOP_EVENTS = 4 * ZENO_EVENTS
#: With location off, most switches a generated loop takes before the driver counts
#: them (no Zeno test: a switch at an accepted point cannot pile up in time).
LOOP_SWITCHES = 4096
#: Zeno: this many successive intervals between one block's events shrinking by a
#: steady ratio (within 20 %), the next one below what the solver resolves.
ZENO_GEOMETRIC = 5
#: Fewest rows of room in the log a generated loop is run into (it stops there and
#: goes on after the log grew) rather than growing the log first.
LOG_ROOM = 1024
#: Most steps of one call of a generated loop whose blocks keep packed memory (a
#: delay's history gets room for two points a step). Each call costs about 0.25 ms of
#: Python (Example 6: 29.5 ms in 15 calls of 4096 steps, 26.0 ms in 4 of 16384), but
#: more room costs more where a run calls the loop often: when each switch of the
#: two-cart with location off still returned to the driver, 65536 steps made its
#: ensembles 60 % slower on a Dask worker (whose allocator returns freed memory at
#: once, MALLOC_TRIM_THRESHOLD_ = 64 KiB: every call's room was fresh pages).
MEMORY_CHUNK = 16384
#: With witness functions an adaptive step is at most ``span / WITNESS_STEPS``
#: (Simulink's automatic maximum step): a witness that crosses and returns
#: within one step would not be seen, and the error control of the states
#: does not limit the step where a signal switches (a ballistic flight is
#: integrated exactly in one step).
WITNESS_STEPS = 50
#: Interior points (fractions of the step) where witnesses are also checked
#: on an adaptive step.
SCAN_POINTS = (0.25, 0.5, 0.75)


@dataclass
class Options:
    """Validated options of one run. See :func:`blocksim.simulate`."""

    t_final: float = 10.0
    t0: float = 0.0
    solver: str = "RK45"
    dt: float | None = None
    rtol: float = 1e-6
    atol: float = 1e-9
    max_step: float | None = None
    output_interval: float | None = None
    #: Log exactly at these times (s); sorted and deduplicated by :meth:`check`.
    output_times: tuple | None = None
    log_states: bool = True
    progress: object = None
    zero_crossings: bool = True
    #: Who evaluates the plan (see :mod:`blocksim.compile.backends`).
    backend: str = "auto"

    def check(self):
        """Raise :class:`OptionError` for an invalid combination."""
        from ..errors import did_you_mean

        if self.solver not in SOLVERS:
            raise OptionError(f"unknown solver {self.solver!r} (choose from "
                              f"{', '.join(SOLVERS)})" + did_you_mean(self.solver, SOLVERS),
                              param="solver")
        for name in ("t_final", "t0"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise OptionError(f"{name} must be a finite number, got {v!r}", param=name)
        if self.t_final <= self.t0:
            raise OptionError(f"t_final ({self.t_final}) must be > t0 ({self.t0})",
                              param="t_final")
        for name in ("dt", "rtol", "atol", "max_step", "output_interval"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, (int, float)) or not v > 0
                                  or not math.isfinite(v)):
                raise OptionError(f"{name} must be a finite number > 0, got {v!r}", param=name)
        if self.rtol is not None and self.rtol < RTOL_FLOOR:
            # scipy's solvers would raise it to this floor with a warning
            raise OptionError(f"rtol must be >= {RTOL_FLOOR:.3g} (100 machine epsilons: no "
                              f"solver resolves less), got {self.rtol!r}", param="rtol")
        if not isinstance(self.zero_crossings, bool):
            raise OptionError(f"zero_crossings must be true or false, got "
                              f"{self.zero_crossings!r}", param="zero_crossings")
        from ..compile.backends import check_backend
        check_backend(self.backend)
        if self.progress is not None and not callable(self.progress):
            raise OptionError("progress must be a callable progress(t, t_final)",
                              param="progress")
        if self.solver in FIXED_METHODS and self.dt is None:
            raise OptionError(f"solver {self.solver!r} is fixed-step: give dt", param="dt")
        if self.output_times is not None:
            self.output_times = self._checked_times()
        if self.solver in FIXED_METHODS and self.output_interval is not None:
            stride = self.output_interval / self.dt
            if abs(stride - round(stride)) > 1e-9 * max(1.0, stride) or round(stride) < 1:
                raise OptionError(f"output_interval ({self.output_interval}) must be a "
                                  f"multiple of dt ({self.dt}) for a fixed-step solver",
                                  param="output_interval")
        return self

    def _checked_times(self):
        """``output_times`` sorted, deduplicated, within ``[t0, t_final]``."""
        if self.output_interval is not None:
            raise OptionError("give output_times or output_interval, not both",
                              param="output_times")
        try:
            times = np.asarray(self.output_times, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise OptionError(f"output_times must be a list of numbers, got "
                              f"{self.output_times!r}", param="output_times") from None
        if times.size == 0 or not np.all(np.isfinite(times)):
            raise OptionError(f"output_times must be a non-empty list of finite times, got "
                              f"{self.output_times!r}", param="output_times")
        slack = 1e-12 * max(1.0, abs(self.t0), abs(self.t_final))
        outside = times[(times < self.t0 - slack) | (times > self.t_final + slack)]
        if outside.size:
            raise OptionError(f"output time {outside[0]:g} is outside [t0, t_final] = "
                              f"[{self.t0:g}, {self.t_final:g}]", param="output_times")
        return tuple(np.unique(np.clip(times, self.t0, self.t_final)).tolist())


#: Smallest relative tolerance accepted: ``100 eps``, the floor of scipy's solvers.
RTOL_FLOOR = 100 * np.finfo(float).eps


def run(plan, opts):
    """Simulate a compiled plan.

    Returns
    -------
    Result
        With ``complete=False`` when a :class:`SimulationError` stopped the
        run; that error is then raised with ``err.result`` set.
    """
    from ..budget import check_run

    opts.check()
    check_run(plan, opts)  # steps, sample hits and log bytes within blocksim.limits
    return Run(plan, opts).execute()


class _Breakpoints:
    """Breakpoints ahead of the current time, with the blocks they come from.

    Static ones come from the blocks; dynamic ones are added while running
    (a discontinuity at ``t`` upstream of a transport delay ``tau`` gives
    ``t + tau``). Sample hits come from the context's tick counters.
    """

    def __init__(self, plan, ctx, opts, tol):
        self.ctx, self.tol, self.t_final = ctx, tol, opts.t_final
        self.heap = [(t, name, 0) for t, name in ctx.breakpoint_sources(opts.t0, opts.t_final)]
        heapq.heapify(self.heap)
        self.reach = ctx.delay_reach
        self.scheduled = set()
        self.real = False

    def next_after(self, t):
        """The first breakpoint or sample hit (or ``t_final``) strictly after ``t``.

        Sets :attr:`real`: whether that time is a breakpoint or a sample hit
        (``t_final`` alone is not).
        """
        heap = self.heap
        while heap and heap[0][0] <= t + self.tol:
            heapq.heappop(heap)
        nxt = heap[0][0] if heap else math.inf
        nxt = min(nxt, self.ctx.next_hit(t, self.tol))
        self.real = nxt <= self.t_final + self.tol
        return min(nxt, self.t_final)

    def due(self, t):
        """Pop the breakpoints at ``t``: ``[(block, depth)]``."""
        out, heap = [], self.heap
        while heap and heap[0][0] <= t + self.tol:
            _, name, depth = heapq.heappop(heap)
            out.append((name, depth))
        return out

    def discontinuity(self, t, origins):
        """A discontinuity at ``t`` from ``origins`` ``[(block, depth)]``: replay it
        after every transport delay it reaches."""
        if not self.reach:
            return
        for name, depth in origins:
            if depth >= DELAY_DEPTH:
                continue
            # (in a batch an owner is one run's RunLabel: its block's delays)
            for delay, tau in self.reach.get(getattr(name, "block", name), ()):
                t_new = t + tau
                key = (t_new, delay)
                if t_new <= self.t_final + self.tol and key not in self.scheduled:
                    self.scheduled.add(key)
                    heapq.heappush(self.heap, (t_new, delay, depth + 1))


class _NoStates:
    """Stand-in solver for a diagram without continuous states.

    Steps by ``max_step`` (a delay's bound, the witness sampling) or straight
    to ``t_bound``.
    """

    def __init__(self, t0, t_bound, max_step):
        self.t, self.t_bound, self.y = t0, t_bound, np.zeros(0)
        self.max_step = max_step
        self.status, self.step_size = "running", None

    def step(self):
        self.t = min(self.t + self.max_step, self.t_bound)
        if self.t >= self.t_bound:
            self.t, self.status = self.t_bound, "finished"

    def dense_output(self):
        return lambda t: np.zeros((0, np.size(t))) if np.ndim(t) else np.zeros(0)


def _in_direction(active_before, dirs):
    """Where a crossing from activity ``active_before`` (bool) goes the way its
    witness's declared direction (``dirs``: +1 rising, -1 falling, 0 both) asks."""
    rising = ~active_before
    return (dirs == 0) | ((dirs > 0) & rising) | ((dirs < 0) & ~rising)


class Run:
    """One simulation: the loop and what it records.

    Parameters
    ----------
    plan : Plan
    opts : Options
        Checked (:meth:`Options.check`).
    ctx : Context, optional
        The run-time context (default: a fresh one of ``plan``; an ensemble
        passes a :class:`~blocksim.compile.batch.BatchContext`).

    After :meth:`execute`: ``rec`` (the log), ``stats`` and ``events``.
    """

    def __init__(self, plan, opts, ctx=None):
        self.plan, self.opts = plan, opts
        self.backend_notes = []
        if ctx is None:
            ctx = self._context(plan, opts)
        elif opts.backend not in ("auto", getattr(ctx, "backend", "interpreted")):
            self.backend_notes.append(f"backend {opts.backend} does not apply to a batch of "
                                      "runs (an ensemble runs its batched blocks): ran "
                                      "interpreted")
        self.ctx = ctx
        self.fixed = opts.solver in FIXED_METHODS
        span = opts.t_final - opts.t0
        scale = max(1.0, abs(opts.t_final), abs(opts.t0))
        self.tol = 1e-9 * opts.dt if self.fixed else 1e-12 * scale
        self.bps = _Breakpoints(plan, ctx, opts, self.tol)
        self.zc = opts.zero_crossings and ctx.n_witnesses > 0
        self.moded = ctx.has_modes
        index = ctx.log_index(opts.log_states)
        if opts.output_times is not None:
            self.out_times = np.asarray(opts.output_times, dtype=float)
            capacity = self.out_times.size
        elif opts.output_interval:
            n = int(math.floor(span / opts.output_interval + 1e-9))
            times = opts.t0 + np.arange(n + 1) * opts.output_interval
            if opts.t_final - times[-1] > self.tol:
                times = np.append(times, opts.t_final)
            else:
                times[-1] = min(times[-1], opts.t_final)
            self.out_times = times
            capacity = times.size
        else:
            self.out_times = None
            # a hint (the log doubles when full, copying it): the first point, the
            # steps (the generated loop reserves room for its most steps, two more
            # than the grid has), the breakpoints and room for located crossings
            # (each adds a step or two: the noisy two-cart's 530 add 1060 to its
            # 60 000; rows never written cost no memory, the pages untouched)
            grid = int(span / opts.dt) if self.fixed else 0
            capacity = (grid + 3 + 64 + grid // 16 if self.fixed else 1024) \
                + len(self.bps.heap)
        self.k_out = 0
        self.rec = Recorder(index, capacity)
        self.stats = {"solver": opts.solver, "steps": 0, "blocks": len(plan.diagram.blocks),
                      "states": plan.n_states, "events": 0,
                      "backend": getattr(ctx, "backend", "interpreted")}
        self.events = []
        self.unlocated = {}
        #: Block -> crossings located that were its rule on the step (Block.witness_exact).
        self.decided = {}
        self.recent = {}
        self.logged = {}
        self.step_bound = math.inf
        from .. import limits
        self.max_steps_budget = limits.current().max_steps  # counted as the run goes
        self.max_step = min(opts.max_step or math.inf, ctx.max_step or math.inf)
        if not self.fixed and ctx.n_witnesses:
            self.max_step = min(self.max_step, span / WITNESS_STEPS)
        # for the generated loop's windows (see _advance)
        reach = self.bps.reach
        self._shortest_delay = min((tau for lst in reach.values() for _, tau in lst),
                                   default=math.inf)
        self._periods = [plan.diagram.blocks[n].sample_time[0] for n in plan.sampled]

    def _context(self, plan, opts):
        """A context of ``plan`` from the back end ``opts.backend`` asks for."""
        from ..compile import backends

        span = opts.t_final - opts.t0
        steps = span / opts.dt if opts.dt and opts.solver in FIXED_METHODS else \
            span / opts.max_step if opts.max_step else 0
        dialects = backends.choose(opts.backend, steps)
        method = opts.solver if opts.solver in FIXED_METHODS else None
        ctx, why = backends.new_context(plan, opts.t0, opts.zero_crossings, dialects, method)
        ran = getattr(ctx, "backend", "interpreted")
        if opts.backend != "auto" and opts.backend != ran:
            self.backend_notes.append(f"backend {opts.backend} does not apply to this "
                                      f"diagram ({why.get(opts.backend, '?')}): ran {ran}")
        return ctx

    # -- the run -------------------------------------------------------------------
    def execute(self):
        opts, ctx = self.opts, self.ctx
        t_start = time.perf_counter()
        error = None
        try:
            # Overflow and NaN are reported by check_finite with block and port.
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                self._loop()
        except BlocksimError as err:
            error = err
        if error is None and opts.progress is not None:
            opts.progress(opts.t_final, opts.t_final)
        self.stats["rhs_evaluations"] = ctx.n_rhs
        self.stats["wall_time"] = time.perf_counter() - t_start
        self.stats["events"] = len(self.events)
        result = self._result(error)
        if error is not None:
            if isinstance(error, SimulationError):
                error.result = result
            raise error
        return result

    def _loop(self):
        plan, ctx, opts, tol = self.plan, self.ctx, self.opts, self.tol
        bps = self.bps
        t = opts.t0
        x = ctx.x.copy()
        ctx.set_segment(bps.next_after(t))
        ctx.major(t, x, ctx.due_hits(t, tol), modes=self.moded)
        x = ctx.x.copy()
        ctx.check_finite(t)
        self._log_point(t)
        if plan.step_bounded and not self.fixed:
            self._bound_step(None, t)
        w_prev = ctx.witnesses(t).copy() if self.zc or self.moded else None
        method = FIXED_METHODS[opts.solver](ctx.x.size) if self.fixed else None
        # fixed steps in generated code (a compiled back end), through sample hits
        # and breakpoints where it can (see _advance), not into a step where a
        # witness changes (located, or switched at the step with location off),
        # an output time or a NaN
        fast = self.fixed and getattr(ctx, "can_advance", False)
        if fast and w_prev is None:
            w_prev = np.zeros(0)
        h = None
        forecast = None if self.fixed else StepForecast(
            t, opts.t_final, self.max_steps_budget, run_location(plan, "t_final"))
        while t < opts.t_final - tol:
            t_bound = bps.next_after(t)
            ctx.set_segment(t_bound)
            solver = self._solver(method, t, x, t_bound, h)
            if self.fixed:
                np.copyto(solver.k1, ctx.derivatives(t))
            restarted = False
            while solver.status == "running" and not restarted:
                if fast:
                    if self._advance(solver, w_prev):
                        t, x = solver.t, ctx.x.copy()    # a point the loop handed back
                        restarted = True
                        break
                    t_bound = solver.t_bound
                t_prev = solver.t
                message = solver.step()
                if solver.status == "failed":
                    raise _solver_failure(ctx, opts.solver, t_prev, message)
                t_new = solver.t
                self.stats["steps"] += 1
                if self.stats["steps"] > self.max_steps_budget:
                    raise _too_many_steps(self.max_steps_budget, t_new, opts,
                                          run_location(plan, "t_final"))
                if forecast is not None:
                    forecast.step(self.stats["steps"], t_new)
                if solver.step_size:
                    h = solver.step_size
                at_bound = t_new >= t_bound - tol
                fresh = False
                if self.zc:
                    ctx.outputs_left(t_new, solver.y)
                    w_new = ctx.witnesses(t_new)
                    crossed, t_b = self._crossed(w_prev, w_new), t_new
                    if crossed is None and not self.fixed:
                        crossed, t_b = self._scan(solver, t_prev, t_new, w_prev)
                    if crossed is not None:
                        t, x, w_prev = self._event(solver, t_prev, t_b, w_prev, t_bound)
                        restarted = True
                        break
                    fresh = not at_bound
                if self._dense_outputs(solver, t_new):
                    fresh = False
                hits = ctx.due_hits(t_new, tol) if at_bound else ()
                real = at_bound and bps.real
                if self.moded and not self.zc and at_bound:
                    # the modes are chosen again at a bound: count a switch inside
                    # the step first (the left limits, against the held modes)
                    ctx.outputs_left(t_new, solver.y)
                    self._count_unlocated(t_new, w_prev, ctx.witnesses(t_new))
                reset = ctx.major(t_new, solver.y, hits, real, modes=at_bound and self.moded,
                                  fresh=fresh)
                if self.moded and not self.zc and not at_bound:
                    reset = self._unlocated(t_new, w_prev) or reset
                ctx.check_finite(t_new)
                self._log_point(t_new)
                if real:
                    bps.discontinuity(t_new, bps.due(t_new) + [(n, 0) for n, _ in hits])
                if self.zc or self.moded:
                    # ctx.w holds the witnesses at t_new, unless modes were re-chosen
                    # at a breakpoint there
                    if at_bound:
                        ctx.witnesses(t_new)
                    w_prev = ctx.w.copy()
                if reset:
                    t, x = t_new, ctx.x.copy()
                    restarted = True
                    break
                if self.fixed:
                    np.copyto(solver.k1, ctx.derivatives(t_new))
                elif plan.step_bounded:
                    self._bound_step(solver, t_new)
                if opts.progress is not None and not self.stats["steps"] & 255:
                    opts.progress(t_new, opts.t_final)   # every 256 accepted steps
            if not restarted:
                t = solver.t
                x = np.array(solver.y)
            if h is not None:
                h = min(h, self.max_step, self.step_bound)

    def _advance(self, solver, w_prev):
        """Fixed steps in the context's generated loop, logged and counted.

        Where the loop passes sample hits and breakpoints itself, it runs in
        windows that end where a breakpoint it passes could first come out of
        a transport delay (the first one plus the shortest delay): after each
        window the points passed are replayed through the delays, and
        ``solver`` is moved to the segment it is in.

        Returns
        -------
        bool
            True when the loop handed back a breakpoint it reached (a mode to
            change there, or a non-finite value), finished here: the segment
            restarts from ``solver.t``.
        """
        opts, ctx, bps = self.opts, self.ctx, self.bps
        # progress every 256 steps (as the interpreted loop); a memory block's
        # packed history grows by at most a chunk
        chunk = 256 if opts.progress is not None else \
            MEMORY_CHUNK if getattr(ctx, "packs_memory", False) else 1 << 30
        crosses = ctx.crosses
        replays = crosses and getattr(ctx, "loop_replays", False)
        max_events = 0 if not getattr(ctx, "loop_events", False) else \
            LOOP_EVENTS if self.zc else LOOP_SWITCHES
        while True:
            if crosses:
                if replays:
                    # the loop schedules the replays itself: one run to t_final
                    t_stop = opts.t_final
                    entries = sorted(e for e in bps.heap if e[0] < t_stop)
                    pending = [(e[0], self._reach(e[1], e[2])) for e in entries]
                else:
                    t_stop = min(solver.t_bound + self._shortest_delay, opts.t_final)
                    pending = sorted(e[0] for e in bps.heap if e[0] < t_stop)
                span = t_stop - solver.t
                grid = int(span / opts.dt) + 2
                extra = min(len(pending) + sum(int(span / p) + 1 for p in self._periods), grid)
            else:
                t_stop, pending = solver.t_bound, ()
                span, extra = t_stop - solver.t, 0
            n = min(int(span / opts.dt) + 2 + extra,
                    self.max_steps_budget - self.stats["steps"])
            cut = n >= chunk
            n = min(n, chunk)
            room = self.rec.capacity - self.rec.n
            if self.out_times is None and n > room >= LOG_ROOM:
                # the log's room first (a most-steps bound past it would copy the
                # whole log to grow it, where the steps left may well fit)
                n, cut = room, True
            if n <= 0:
                return False
            ticks = dict(ctx.ticks)
            steps, self.k_out, status, passed, events, scheduled = ctx.advance(
                solver, self.rec, self.out_times, self.k_out, w_prev, n, t_stop, pending,
                t_final=opts.t_final + self.tol, max_events=max_events)
            self.stats["steps"] += steps
            if replays:
                self._after_loop(passed, events, scheduled)
            elif passed.size:
                self._replay(passed, ticks)
            if status == 7:
                raise RuntimeError("internal error: the generated loop ran out of room for "
                                   "the replays through the delays")
            if status == 6:       # a NaN/Inf at a crossing the loop handled
                ctx.check_finite(solver.t)
            if status == 5:
                self._finish_point(solver.t, w_prev)
                return True
            if status == 8:
                self._finish_switch(solver.t, w_prev)
                return True
            if crosses:
                t_bound = bps.next_after(solver.t)
                ctx.set_segment(t_bound)
                solver.t_bound = t_bound
            if opts.progress is not None and steps:
                opts.progress(solver.t, opts.t_final)
            if steps and (status == 0 and cut
                          or status == 1 and crosses and t_stop < opts.t_final - self.tol):
                continue          # a full chunk, or the end of a window: go on
            return False

    def _reach(self, name, depth):
        """``[(delay, tau)]``: the delays a breakpoint of ``name`` at ``depth`` comes
        out of again (as ``_Breakpoints.discontinuity`` schedules it)."""
        if depth >= DELAY_DEPTH:
            return []
        return list(self.bps.reach.get(getattr(name, "block", name), ()))

    def _after_loop(self, passed, events, scheduled):
        """The breakpoints and crossings of a generated loop that scheduled the
        replays through the delays itself: the points it passed leave the heap,
        the replays it scheduled and did not reach (``scheduled``) enter it, and
        each crossing it handled is recorded (Zeno included) as ``_event``
        records it; with location off, each switch as ``_count_unlocated`` counts
        it."""
        ctx, bps = self.ctx, self.bps
        heap = bps.heap
        if passed.size:
            last = float(passed[-1]) + self.tol
            while heap and heap[0][0] <= last:
                heapq.heappop(heap)
        for t_new, delay in scheduled:
            key = (t_new, delay)
            if key not in bps.scheduled:
                bps.scheduled.add(key)
                heapq.heappush(heap, (t_new, delay, 1))
        if not events:
            return
        self.stats["loop_events"] = self.stats.get("loop_events", 0) + len(events)
        # (the masks of all crossings at once: a generated loop hands back hundreds)
        before = np.array([b for _, b, _ in events])
        changed = before != np.array([a for _, _, a in events])
        wanted = changed & _in_direction(before, ctx.witness_directions)
        owner = ctx.witness_owner.tolist()
        if not self.zc:
            # location off: switches at accepted points, as _count_unlocated counts them
            for (t_c, _, _), wa in zip(events, wanted.tolist()):
                self._note_unlocated(t_c, {owner[i] for i, c in enumerate(wa) if c})
            return
        for (t_c, _, _), ch, wa in zip(events, changed.tolist(), wanted.tolist()):
            which = [i for i, c in enumerate(ch) if c]
            logged = {owner[i] for i in which if wa[i]}
            inexact = self._inexact(which)
            for name in sorted({owner[i] for i in which}):
                self._record_event(t_c, name, "unlocated" if name in inexact else "switch",
                                   logged=name in logged, resolution=self.opts.dt)

    def _replay(self, passed, ticks):
        """The breakpoints the generated loop passed (times ``passed``, in order):
        pop them and replay them through the transport delays. ``ticks``: the
        sample-hit counters before the loop ran."""
        ctx, bps = self.ctx, self.bps
        for tb in passed.tolist():
            hits = ctx.due_hits(tb, self.tol, ticks)
            for name, k in hits:
                ticks[name] = k + 1
            bps.discontinuity(tb, bps.due(tb) + [(n, 0) for n, _ in hits])

    def _finish_point(self, t, w_prev):
        """Finish the breakpoint ``t`` the generated loop reached and handed back
        (its sample hits taken): modes, hooks, updates, the log, its replays."""
        ctx, bps = self.ctx, self.bps
        hits = ctx.flagged_hits()
        ctx.finish_major(t, hits, self.moded)
        ctx.check_finite(t)
        self._log_point(t)
        bps.discontinuity(t, bps.due(t) + [(n, 0) for n, _ in hits])
        if self.zc or self.moded:
            w_prev[:] = ctx.witnesses(t)

    def _finish_switch(self, t, w_prev):
        """Location off: finish the accepted point ``t`` the generated loop handed back
        after its ``on_step`` (a switch showing only then): as the end of a step in
        :meth:`_loop`, the switch counted, the modes chosen, the point logged."""
        ctx = self.ctx
        self._unlocated(t, w_prev)
        ctx.check_finite(t)
        self._log_point(t)
        w_prev[:] = ctx.w

    def _solver(self, method, t, x, t_bound, h):
        opts = self.opts
        if self.fixed:
            return FixedStepSolver(method, self.ctx.rhs_in_place, self.ctx.x, t, x, t_bound,
                                   opts.t0, float(opts.dt), self.tol)
        max_step = min(self.max_step, self.step_bound)
        if self.ctx.x.size == 0:
            return _NoStates(t, t_bound, max_step)
        return make_solver(opts.solver, self.ctx.rhs, t, x, t_bound, rtol=opts.rtol,
                           atol=opts.atol, max_step=max_step, first_step=h)

    def _bound_step(self, solver, t):
        """Let blocks bound the next step (a delay resolving its input)."""
        opts = self.opts
        bound = self.ctx.max_step_after(t, opts.rtol, opts.atol)
        self.step_bound = bound
        if solver is not None:
            solver.max_step = min(self.max_step, bound)

    # -- zero crossings --------------------------------------------------------------
    def _crossed(self, w_prev, w_new):
        """Indices of the witnesses whose activity changed, or None.

        Every change is located, in either direction: a block that acts on
        one direction only (a reset on a falling edge) must still learn of
        the other to keep its memory of the trigger (see ``_wanted``).
        """
        if w_new.size <= 16:       # a few witnesses: Python floats are cheaper
            if all((p > 0) == (q > 0) for p, q in zip(w_prev.tolist(), w_new.tolist())):
                return None
        changed = (w_prev > 0) != (w_new > 0)
        if not changed.any():
            return None
        return np.flatnonzero(changed)

    def _wanted(self, w_before, idx):
        """The crossings among ``idx`` in the direction their block declares."""
        return idx[_in_direction(w_before[idx] > 0, self.ctx.witness_directions[idx])]

    def _scan(self, solver, t_prev, t_new, w_prev):
        """Witnesses at interior points of an adaptive step (a crossing and its
        return inside one step leave the ends alike).

        Returns ``(crossed, t)`` at the first interior point where a witness
        changed, else ``(None, t_new)`` with the signals and witnesses of
        ``t_new`` put back into the context.
        """
        ctx = self.ctx
        dense = solver.dense_output()
        for frac in SCAN_POINTS:
            tc = t_prev + frac * (t_new - t_prev)
            ctx.outputs_left(tc, dense(tc))
            found = self._crossed(w_prev, ctx.witnesses(tc))
            if found is not None:
                return found, tc
        ctx.outputs_left(t_new, solver.y)
        ctx.witnesses(t_new)
        return None, t_new

    def _locate(self, dense, t_a, t_b, w_a, w_b, crossed):
        """The first crossing in ``(t_a, t_b]``: ``(t, x, crossed)`` just past it.

        Illinois (modified regula falsi) on ``g``, the most advanced of the
        crossing witnesses (signed to rise through 0), with a bisection step
        whenever three iterations did not halve the bracket; ends when the
        bracket is shorter than the time tolerance. The returned point is
        the bracket's right end: every crossing there has happened.
        """
        ctx = self.ctx
        act_a = w_a > 0
        sign = np.where(act_a, -1.0, 1.0)[crossed]     # g = sign * w: < 0 before, >= 0 after
        a, b = t_a, t_b
        fa = float(np.max(sign * w_a[crossed]))
        fb = float(np.max(sign * w_b[crossed]))
        x_b = dense(t_b)
        side, since_halved, width = 0, 0, b - a
        tol = self.tol if self.fixed else 1e-12 * max(1.0, abs(t_b))
        for _ in range(200):
            if b - a <= tol:
                break
            if since_halved >= 3 or not fb > fa:
                tc, since_halved, width = 0.5 * (a + b), 0, 0.5 * (b - a)
            else:
                tc = b - fb * (b - a) / (fb - fa)
            tc = min(max(tc, a + 0.5 * tol), b - 0.5 * tol)
            x_c = dense(tc)
            ctx.outputs_left(tc, x_c)
            w_c = ctx.witnesses(tc)
            hit = bool(np.any((w_c[crossed] > 0) != act_a[crossed]))
            g = float(np.max(sign * w_c[crossed]))
            if hit:
                b, fb, x_b = tc, max(g, 0.0), x_c
                if side == 1:
                    fa *= 0.5
                side = 1
            else:
                a, fa = tc, min(g, -1e-300)
                if side == -1:
                    fb *= 0.5
                side = -1
            if b - a <= 0.5 * width:
                since_halved, width = 0, b - a
            else:
                since_halved += 1
        ctx.outputs_left(b, x_b)
        w_b = ctx.witnesses(b)
        return b, x_b, self._crossed(w_a, w_b)

    def _event(self, solver, t_prev, t_b, w_prev, t_bound):
        """Locate the first crossing in ``(t_prev, t_b]``, accept the point past it.

        The witnesses at ``t_b`` are the context's current ones. Events are
        logged for the crossings in their block's declared direction and for
        resets; every located crossing counts towards Zeno detection.
        """
        ctx = self.ctx
        dense = solver.dense_output()
        w_b = ctx.w.copy()
        crossed = self._crossed(w_prev, w_b)
        if self.fixed and getattr(ctx, "can_locate", False) and solver.t == t_b:
            # the same search in the generated code
            t_c, x_c = ctx.locate(solver, t_prev, t_b, w_prev, w_b, crossed, self.tol)
            which = self._crossed(w_prev, ctx.w)
        else:
            t_c, x_c, which = self._locate(dense, t_prev, t_b, w_prev, w_b, crossed)
        if which is None:         # cannot happen: the bracket keeps a crossing
            which = crossed
        bps = self.bps
        hits, origins = (), []
        if t_c >= t_bound - self.tol:      # on the breakpoint itself: it happens here too
            t_c = t_bound
            hits = ctx.due_hits(t_c, self.tol) if bps.real else ()
            origins = bps.due(t_c) + [(n, 0) for n, _ in hits]
        self._dense_outputs_upto(dense, t_c)
        # outputs at t_c are current (left, with the old modes): switch the modes
        ctx.resets.clear()
        ctx.major(t_c, x_c, hits, True, modes=True)
        ctx.check_finite(t_c)
        wanted = set(ctx.witness_owner[self._wanted(w_prev, which)]) | ctx.resets
        owners = sorted(set(ctx.witness_owner[which]))
        resolution = self.opts.dt if self.fixed else \
            min(self.max_step, self.step_bound) / (len(SCAN_POINTS) + 1)
        inexact = self._inexact(which)
        for name in owners:
            kind = "reset" if name in ctx.resets else "unlocated" if name in inexact else "switch"
            self._record_event(t_c, name, kind, logged=name in wanted, resolution=resolution)
        self._log_point(t_c)
        bps.discontinuity(t_c, origins + [(n, 0) for n in owners])
        return t_c, ctx.x.copy(), ctx.witnesses(t_c).copy()

    def _inexact(self, which):
        """The owners of the crossings ``which`` that are a block's rule on the step
        (``Block.witness_exact``), not the instant of their switch; counted."""
        exact, owner = self.ctx.witness_exact, self.ctx.witness_owner
        names = {owner[i] for i in which if not exact[i]}
        for name in names:
            self.decided[name] = self.decided.get(name, 0) + 1
        return names

    def _unlocated(self, t, w_prev):
        """Location off: switch modes at the accepted point past a crossing.

        Returns whether a state was reset; leaves the witnesses at ``t`` in
        the context's ``w``.
        """
        ctx = self.ctx
        if not self._count_unlocated(t, w_prev, ctx.witnesses(t)):
            return False
        reset = ctx.major(t, ctx.x.copy(), (), False, modes=True)
        ctx.witnesses(t)               # with the new modes
        return reset

    def _count_unlocated(self, t, w_prev, w):
        """Record the switches of witnesses ``w`` at ``t`` against ``w_prev``
        (location off); returns whether any witness changed activity."""
        crossed = self._crossed(w_prev, w)
        if crossed is None:
            return False
        self._note_unlocated(t, set(self.ctx.witness_owner[self._wanted(w_prev, crossed)]))
        return True

    def _note_unlocated(self, t, names):
        """Log a switch of each block of ``names`` at ``t`` as not located, counted."""
        for name in sorted(names):
            self.unlocated[name] = self.unlocated.get(name, 0) + 1
            self.events.append((float(t), name, "unlocated"))

    def _record_event(self, t, name, kind, logged=True, resolution=0.0):
        """Log an event and stop the run when events of one block pile up (Zeno).

        Two signs of Zeno behaviour: ``ZENO_EVENTS`` crossings within
        ``ZENO_WINDOW * max(1, |t|)`` s (chattering), or logged events whose
        intervals shrink ``ZENO_GEOMETRIC`` times running by a steady ratio,
        the next one (extrapolated) below what the solver resolves (``dt``, or a quarter
        of the largest adaptive step): it could be missed, which would be
        silently wrong.
        """
        t = float(t)
        q = self.recent.setdefault(name, deque(maxlen=ZENO_EVENTS))
        q.append(t)
        why = None
        if len(q) == ZENO_EVENTS and q[-1] - q[0] <= ZENO_WINDOW * max(1.0, abs(t)):
            why = f"{ZENO_EVENTS} crossings within {q[-1] - q[0]:.3g} s"
        if logged:
            self.events.append((t, name, kind))
            times = self.logged.setdefault(name, deque(maxlen=ZENO_GEOMETRIC + 2))
            times.append(t)
            g1 = t - times[-2] if len(times) == ZENO_GEOMETRIC + 2 else 0.0
            g2 = times[-2] - times[-3] if g1 > 0 else 0.0
            # (the last ratio below 1 and the next gap below the resolution first: a
            # few Python floats, where most events stop)
            if g2 > 0 and g1 < g2 and g1 * (g1 / g2) < resolution:
                ts = list(times)
                gaps = [b - a for a, b in zip(ts, ts[1:])]
                if all(g > 0 for g in gaps):
                    ratios = [b / a for a, b in zip(gaps, gaps[1:])]
                    top = max(ratios)
                    if top < 1.0 and top < 1.2 * min(ratios) \
                            and gaps[-1] * ratios[-1] < resolution:
                        why = (f"events {gaps[-1]:.3g} s apart and closing in geometrically "
                               f"(ratio {ratios[-1]:.3g}), the next one below the step's "
                               f"resolution ({resolution:.3g} s)")
        if why is not None:
            raise SimulationError(
                f"Zeno behaviour: {why}, up to t = {t:.10g}; events pile up (a bouncing "
                "contact coming to rest, or a switch without hysteresis that chatters); "
                "stop the run before it, add hysteresis, model the resting phase, or "
                "lower dt / max_step to resolve more of them",
                block=name, time=t)

    # -- logging ------------------------------------------------------------------------
    def _log_point(self, t):
        """Log the accepted point ``t`` if it is an output time (or every step)."""
        times = self.out_times
        if times is None:
            self.rec.add(t, self.ctx.buf)
            return
        k = self.k_out
        if k < times.size and abs(times[k] - t) <= self.tol:
            self.rec.add(times[k], self.ctx.buf)
            self.k_out = k + 1

    def _dense_outputs(self, solver, t_new):
        """Log the output times inside the last step; True if there were any."""
        times = self.out_times
        if times is not None and self.k_out < times.size \
                and times[self.k_out] < t_new - self.tol:
            self._dense_outputs_upto(solver.dense_output(), t_new)
            return True
        return False

    def _dense_outputs_upto(self, dense, t_end):
        """Log the output times strictly before ``t_end`` from the dense output."""
        times = self.out_times
        if times is None:
            return
        k0 = k1 = self.k_out
        while k1 < times.size and times[k1] < t_end - self.tol:
            k1 += 1
        if k1 == k0:
            return
        ctx = self.ctx
        states = dense(times[k0:k1])
        for j in range(k1 - k0):
            t_out = times[k0 + j]
            ctx.x[:] = states[:, j]
            ctx.outputs(t_out)
            ctx.check_finite(t_out)
            self.rec.add(t_out, ctx.buf)
        self.k_out = k1

    def block_notes(self):
        """What the blocks say of the run (:meth:`Block.run_notes`), each after its
        block's name: where their answer is only approximate."""
        ctx, notes = self.ctx, []
        for name in self.plan.called:
            notes += [f"{name}: {note}"
                      for note in ctx.blocks[name].run_notes(ctx.works.get(name))]
        return notes

    def _result(self, error):
        plan, opts = self.plan, self.opts
        t, data = self.rec.columns()           # views: the log is not copied
        signals, k = {}, 0
        for name, ref in self.ctx.logged:
            sl = plan.signal_slices[ref]
            w = sl.stop - sl.start
            signals[name] = data[:, k] if w == 1 else data[:, k:k + w]
            k += w
        states = data[:, k:] if opts.log_states else np.zeros((self.rec.n, 0))
        warnings = list(self.backend_notes)
        if self.unlocated:
            n = sum(self.unlocated.values())
            names = ", ".join(sorted(self.unlocated))
            warnings.append(f"zero-crossing location is off: {n} switches ({names}) were not "
                            "located (a saturation, dead zone or switch changed branch inside "
                            "a step; a relay, limit, rate limiter or reset acted at the first "
                            "accepted step past its threshold): accuracy there is first order "
                            "in the step")
        if self.decided:
            n = sum(self.decided.values())
            names = ", ".join(sorted(self.decided))
            warnings.append(f"{n} switches ({names}) were decided by a block's rule on the "
                            "step, not located at their instant (the instant depends on "
                            "the input's slope, which a block does not see: a rate limiter "
                            "entering its limit, a backlash releasing at the input's turning "
                            "point): accuracy there is first order in the step in time "
                            "(second order in the output)")
        warnings += self.block_notes()
        if self.plan.step_bounded and opts.solver == "LSODA" and self.step_bound < math.inf:
            warnings.append("LSODA applies a delay's step bound only when it restarts (at "
                            "breakpoints); the delayed signal may be less accurate than rtol")
        self.stats["warnings"] = warnings
        return Result(t, signals, states, plan.state_names() if opts.log_states else [],
                      complete=error is None, error=None if error is None else str(error),
                      stats=self.stats, events=list(self.events))


def _too_many_steps(limit, t, opts, where):
    from ..errors import LimitError

    return LimitError(f"the run took more than {limit} solver steps (reached t = {t:.6g} of "
                      f"t_final = {opts.t_final:g}; limit max_steps): a stiff or chattering "
                      f"system? try another solver, looser tolerances or a shorter t_final, "
                      f"or raise the limit (--limit max_steps=N)", limit="max_steps",
                      needed=limit + 1, allowed=limit, **where)


def _solver_failure(ctx, method, t, message):
    try:
        ctx.check_finite(t)
    except SimulationError as err:
        return SimulationError(f"solver {method} failed near t = {t:.10g} ({message}); "
                               f"{err.message}", block=err.block, port=err.port, time=t)
    return SimulationError(f"solver {method} failed at t = {t:.10g}: {message}", time=t)
