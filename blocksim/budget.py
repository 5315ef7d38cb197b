"""The budgets of one run, checked before it starts (see :mod:`blocksim.limits`).

:func:`check_run` estimates, from the compiled plan and the run's options
alone, the solver steps, the sample hits of the discrete blocks and the bytes
of the log, and refuses with a :class:`~blocksim.errors.LimitError` giving
the numbers and the options that bound them. The block breakpoints are
counted as they are generated (:func:`take_breakpoints`), never more than the
budget plus one. An adaptive run's steps, which no option bounds in advance,
are forecast as it goes once they settle (:class:`StepForecast`).
"""

from __future__ import annotations

import itertools
import math

from .errors import LimitError
from . import limits as _limits

__all__ = ["check_run", "take_breakpoints", "log_row_bytes", "StepForecast", "run_location"]


def _fmt(x):
    return f"{x:.3g}" if isinstance(x, float) else str(x)


def log_row_bytes(plan, opts):
    """Bytes of one logged point: the logged signals, the states, the time."""
    width = sum(plan.signal_slices[ref].stop - plan.signal_slices[ref].start
                for _, ref in plan.logged)
    if opts.log_states:
        width += plan.n_states
    return 8 * (width + 1)


def check_run(plan, opts, limits=None):
    """Refuse a run whose steps, sample hits or log would pass the budgets.

    Parameters
    ----------
    plan : blocksim.compile.plan.Plan
        The compiled diagram.
    opts : blocksim.solvers.driver.Options
        The checked options of the run.
    limits : blocksim.limits.Limits, optional
        Default: those in force.

    Raises
    ------
    LimitError
        ``max_steps``: ``(t_final - t0) / dt`` for a fixed-step solver, or
        ``/ max_step`` (the option or a block's bound, such as a transport
        delay) for an adaptive one; ``max_sample_hits``: the hits of every
        discrete block together; ``max_log_bytes``: output points times the
        bytes of a logged row.
    """
    lim = limits or _limits.current()
    span = float(opts.t_final) - float(opts.t0)
    fixed = opts.dt is not None and opts.solver in _fixed_methods()
    culprit = {}
    if fixed:
        steps = span / opts.dt
        bound = f"(t_final - t0) / dt = {_fmt(span)} / {_fmt(opts.dt)}"
        remedy = "a larger dt or a shorter t_final"
    else:
        max_step = min(opts.max_step or math.inf, plan.max_step or math.inf)
        steps = span / max_step if math.isfinite(max_step) else 0.0
        who, culprit = "max_step", {}
        if not (opts.max_step and opts.max_step <= (plan.max_step or math.inf)):
            blocks = plan.diagram.blocks
            name = min((n for n in blocks if blocks[n].max_step),
                       key=lambda n: blocks[n].max_step, default=None)
            who = f"the largest step of block '{name}' (a transport delay?)"
            culprit = {"block": name, **plan.diagram.block_location(name)}
        bound = f"(t_final - t0) / {who} = {_fmt(span)} / {_fmt(max_step)}"
        remedy = "a larger max_step (or delay) or a shorter t_final"
    if steps > lim.max_steps:
        raise LimitError(f"the run would take at least {_fmt(steps)} solver steps, "
                         f"{bound}; limit max_steps = {lim.max_steps}: use {remedy}, or "
                         f"raise the limit (--limit max_steps=N)", limit="max_steps",
                         needed=steps, allowed=lim.max_steps,
                         **(culprit if not fixed and culprit else
                            run_location(plan, "dt" if fixed else "max_step", "t_final")))
    hits = 0.0
    for name in plan.sampled:
        period, offset = (tuple(plan.diagram.blocks[name].sample_time) + (0.0,))[:2]
        n = max(0.0, (float(opts.t_final) - max(float(opts.t0), float(offset)))) / period + 1
        hits += n
        if hits > lim.max_sample_hits:
            raise LimitError(f"the run would have at least {_fmt(hits)} sample hits (block "
                             f"'{name}': sample time {_fmt(float(period))} s over "
                             f"{_fmt(span)} s); limit max_sample_hits = "
                             f"{lim.max_sample_hits}: use a larger sample time or a shorter "
                             f"t_final, or raise the limit (--limit max_sample_hits=N)",
                             limit="max_sample_hits", needed=hits,
                             allowed=lim.max_sample_hits, block=name)
    if opts.output_times is not None:
        rows, how = float(len(opts.output_times)), "output_times"
    elif opts.output_interval:
        rows = span / opts.output_interval + 2
        how = f"(t_final - t0) / output_interval = {_fmt(span)} / {_fmt(opts.output_interval)}"
    else:
        # every accepted step is logged: at least the estimated steps
        rows, how = steps + 2, "every solver step (" + bound + ")"
    row = log_row_bytes(plan, opts)
    need = rows * row
    if need > lim.max_log_bytes:
        raise LimitError(f"the log would take {_fmt(need)} bytes ({_fmt(rows)} points of "
                         f"{row} bytes; points: {how}); limit max_log_bytes = "
                         f"{lim.max_log_bytes}: log fewer points (--output-interval), fewer "
                         f"signals (--signals, log_states=False), a shorter t_final or a "
                         f"larger dt, or raise the limit (--limit max_log_bytes=N)",
                         limit="max_log_bytes", needed=need, allowed=lim.max_log_bytes,
                         **run_location(plan, "output_interval", "output_times", "t_final"))


def run_location(plan, *keys):
    """Error fields locating a run's option: the first of ``keys`` the file sets.

    Parameters
    ----------
    plan : blocksim.compile.plan.Plan
    *keys : str
        Keys of the ``simulation`` section, the most telling first.

    Returns
    -------
    dict
        ``file``, ``line``, ``column`` of the first key the diagram file sets,
        else ``file`` alone (a diagram read from a file), else empty.
    """
    from .errors import location_fields

    where = getattr(plan.diagram, "where", {})
    for key in keys:
        if ("simulation", key) in where:
            return location_fields(where[("simulation", key)])
    source = getattr(plan.diagram, "source", None)
    return {"file": source} if source and not str(source).startswith("<") else {}


def _fixed_methods():
    from .solvers.fixed import FIXED_METHODS
    return FIXED_METHODS


class StepForecast:
    """Refuse an adaptive run early once its steps have settled too small.

    An adaptive solver's step count is not known before the run; the budget
    ``max_steps`` is counted as it goes. So that a run that would need
    ``10^300`` steps (``t_final = 1e300`` on a limit cycle) is refused at
    once rather than after ``max_steps`` of them, the count is forecast at
    every doubling of the steps from ``first``: over the last ``n / 2``
    accepted steps the mean step is ``h``; when it has grown less than
    ``growth`` times over the ``n / 4`` steps before them (the steps have
    settled: no transient still growing them, as on a stiff decay) and
    ``(t_final - t) / h`` passes ``margin`` times the steps left in the
    budget, the run is refused, naming the time, the step and the forecast.

    Parameters
    ----------
    t0, t_final : float
        The run's span, s.
    budget : int
        ``max_steps`` of the run.
    where : dict, optional
        Error fields locating the run (:func:`run_location`).
    first : int
        Steps before the first forecast.
    growth, margin : float
        See above.
    """

    def __init__(self, t0, t_final, budget, where=None, first=2048, growth=2.0, margin=4.0):
        self.t_final, self.budget = float(t_final), int(budget)
        self.where = dict(where or {})
        self.growth, self.margin = float(growth), float(margin)
        self.at = int(first)
        self.marks = {0: float(t0)}       # step count -> time, at n/4, n/2 (powers of 2)

    def step(self, n, t):
        """Note accepted step ``n`` ending at ``t``; raise when refused.

        Raises
        ------
        LimitError
            ``max_steps``, with the forecast.
        """
        if n & (n - 1) == 0 and n >= self.at // 4:
            self.marks[n] = float(t)
        if n < self.at or n & (n - 1):
            return
        quarter, half = self.marks.get(n // 4), self.marks.get(n // 2)
        if quarter is None or half is None:
            return
        h_recent = (t - half) / (n - n // 2)
        h_before = (half - quarter) / (n // 2 - n // 4)
        if not h_recent > 0 or h_recent > self.growth * h_before:
            return
        needed = (self.t_final - t) / h_recent
        left = self.budget - n
        if needed > self.margin * left:
            raise LimitError(
                f"the run would take about {_fmt(needed + n)} solver steps: after {n} "
                f"steps, at t = {t:.6g} of t_final = {self.t_final:.6g}, the steps have "
                f"settled near {h_recent:.3g} s; limit max_steps = {self.budget}: use a "
                f"shorter t_final (or looser tolerances, another solver), or raise the "
                f"limit (--limit max_steps=N)", limit="max_steps", needed=needed + n,
                allowed=self.budget, **self.where)


def take_breakpoints(name, times, limit, already=0):
    """The breakpoints ``times`` of block ``name``, refused past ``limit`` in all.

    Parameters
    ----------
    name : str
        The block (for the message).
    times : iterable of float
        What its :meth:`~blocksim.blocks.base.Block.breakpoints` returned
        (a generator is consumed no further than the limit).
    limit : int
        Most breakpoints of the run.
    already : int
        Breakpoints of the run counted so far.

    Returns
    -------
    list of float

    Raises
    ------
    LimitError
        ``max_breakpoints``, with the block named.
    """
    out = list(itertools.islice(times, max(0, limit - already) + 1))
    if already + len(out) > limit:
        raise LimitError(f"more than {limit} breakpoints in the run (limit max_breakpoints): "
                         f"this block's output jumps too often over [t0, t_final] (a period "
                         f"too short?); use a longer period or a shorter t_final, or raise "
                         f"the limit (--limit max_breakpoints=N)", limit="max_breakpoints",
                         needed=already + len(out), allowed=limit, block=name)
    return out
