"""Running a list of runs of one diagram file as batches of one plan each.

:func:`run_runs` is the unit of work of an ensemble (a local call, or one
Dask task): it loads the diagram once per run, groups the runs by the plan
they fit (:func:`~blocksim.compile.batch.configure_like`), runs each group
as one :class:`~blocksim.compile.batch.BatchContext` and returns every
run's log in run order. A run that fails (NaN, Zeno, a solver failure)
is marked, dropped from its batch, and the batch goes on without it.

With a generated back end (``backend`` ``"python"`` or ``"numba"``) every
run is simulated on its own instead, through the plan's generated module
(compiled once: its source depends on the structure only, the run's
parameters enter as its parameter vector): each run takes its own steps
and locates its own crossings, exactly as :func:`blocksim.simulate` of the
same parameters does.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ..compile import compile_diagram
from ..compile.batch import BatchContext, configure_like
from ..errors import BlocksimError, OptionError, SimulationError
from ..budget import check_run
from ..simulate import simulation_options
from ..solvers.driver import Run
from ..solvers.fixed import FIXED_METHODS

__all__ = ["logged_signals", "RunSpec", "BatchOutput", "run_runs", "COMPILE_OPTIONS",
           "PER_RUN_BACKENDS", "per_run"]

#: The options that belong to compilation rather than to the run.
COMPILE_OPTIONS = ("fuse", "algebraic_loops", "loop_rtol", "loop_atol", "loop_max_iter")

#: Back ends with which an ensemble simulates each run on its own (generated code).
PER_RUN_BACKENDS = ("python", "numba")


def per_run(options):
    """Whether the ensemble ``options`` run every run alone on a generated back end."""
    return options.get("backend") in PER_RUN_BACKENDS


@dataclass
class RunSpec:
    """What every run of an ensemble shares.

    Attributes
    ----------
    source : str
        The diagram file.
    variants : tuple of str
        Variants applied to every run, in order.
    base : dict
        Parameter overrides of every run (``--set``), before the run's own.
    options : dict
        Simulation options (as for :func:`blocksim.simulate`).
    signals : list of str or None
        The logged signals kept (``None``: all of them).
    """

    source: str
    variants: tuple = ()
    base: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)
    signals: list | None = None


@dataclass
class BatchOutput:
    """The outcome of :func:`run_runs` for ``M`` runs.

    Attributes
    ----------
    t : ndarray, shape (T,)
        Output times, s (one grid for every run).
    signals : dict of str to ndarray
        Signal name -> values, shape ``(M, T)`` (``(M, T, width)`` when wider).
    errors : list of str or None
        Per run: ``None`` when it completed, else the error message.
    events : list of int
        Per run: number of events (located crossings, resets).
    unlocated : list of int
        Per run: switches not located (zero-crossing location off).
    batches : int
        Number of batched plans the runs were split into (0: every run alone).
    steps : int
        Accepted steps, summed over the batches (or the runs).
    backends : dict of str to int
        Who evaluated the runs (``"interpreted"`` for batches, else the back
        end of each run alone) -> number of runs.
    notes : list of str
        Distinct warnings of the runs other than the unlocated switches (a
        back end that did not apply, a block's :meth:`~blocksim.blocks.base.Block.run_notes`,
        ...).
    """

    t: np.ndarray
    signals: dict
    errors: list
    events: list
    unlocated: list = field(default_factory=list)
    batches: int = 0
    steps: int = 0
    backends: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)


def load_run(spec, params):
    """The diagram of one run: the shared overrides, then the run's own."""
    from ..format.loader import load_file

    overrides = dict(spec.base)
    overrides.update(params)
    return load_file(spec.source, variants=spec.variants, overrides=overrides)


def run_options(diagram, options):
    """Checked run options; an ensemble logs on a fixed grid."""
    opts = {k: v for k, v in options.items() if k not in COMPILE_OPTIONS}
    opts.setdefault("log_states", False)
    checked = simulation_options(diagram, **opts)
    if checked.output_times is None and checked.output_interval is None:
        raise OptionError("an ensemble logs every run on one grid: give output_interval "
                          "(--output-interval) or output_times", param="output_interval")
    return checked


def run_runs(spec, runs):
    """Simulate ``runs`` (a list of parameter dicts) of ``spec``; see the module docstring.

    Returns
    -------
    BatchOutput
        In the order of ``runs``.

    Raises
    ------
    BlocksimError
        The diagram or an option is invalid for every run (a diagram error
        of one run alone marks that run failed).
    """
    comp = {k: spec.options[k] for k in COMPILE_OPTIONS if spec.options.get(k) is not None}
    diagrams, errors = [], [None] * len(runs)
    for i, params in enumerate(runs):
        try:
            diagrams.append(load_run(spec, params))
        except BlocksimError as err:
            if len(runs) == 1:
                raise
            diagrams.append(None)
            errors[i] = str(err)
    pending = [i for i, d in enumerate(diagrams) if d is not None]
    if not pending:
        raise SimulationError(f"no run could be loaded: {errors[0]}")
    opts = run_options(diagrams[pending[0]], spec.options)
    out = _Collector(len(runs), opts)
    out.errors = errors
    if per_run(spec.options):
        for i in pending:
            _run_alone(diagrams[i], i, comp, opts, spec.signals, out)
        return out.finish()
    while pending:
        first = pending[0]
        try:
            plan = compile_diagram(diagrams[first], **comp)
        except BlocksimError as err:
            if len(runs) == 1:
                raise
            errors[first] = str(err)
            pending = pending[1:]
            continue
        group, rest = [first], []
        for i in pending[1:]:
            if configure_like(plan, diagrams[i]) is None:
                group.append(i)
            else:       # its own plan later, from a fresh load (configure_like may have
                rest.append(i)     # configured its blocks)
                diagrams[i] = load_run(spec, runs[i])
        _run_group(plan, [diagrams[i] for i in group], group, opts, spec.signals, out)
        pending = rest
    return out.finish()


class _Collector:
    """The per-run logs of :func:`run_runs`, filled group by group."""

    def __init__(self, n, opts):
        self.n, self.opts = n, opts
        self.t = None
        self.signals = {}
        self.events = [0] * n
        self.unlocated = [0] * n
        self.errors = [None] * n
        self.batches = self.steps = 0
        self.backends = {}
        self.notes = []

    def put(self, index, t, signals, events, unlocated):
        if self.t is None:
            self.t = np.array(t)
        for name, vals in signals.items():
            arr = self.signals.get(name)
            if arr is None:
                arr = self.signals[name] = np.full((self.n,) + vals.shape[1:], np.nan)
            arr[index] = vals
        for i, e, u in zip(index, events, unlocated):
            self.events[i] = e
            self.unlocated[i] = u

    def ran(self, backend, n=1):
        self.backends[backend] = self.backends.get(backend, 0) + n

    def note(self, text):
        if text not in self.notes:
            self.notes.append(text)

    def finish(self):
        t = self.t if self.t is not None else np.zeros(0)
        return BatchOutput(t, self.signals, self.errors, self.events, self.unlocated,
                           self.batches, self.steps, self.backends, self.notes)


def _counts(events, m, run_of):
    """Per run of ``m``: located events and unlocated switches of ``events``
    (``(t, owner, kind)``; ``run_of(owner)`` is the run's index)."""
    located, unlocated = [0] * m, [0] * m
    for _, owner, kind in events:
        (unlocated if kind == "unlocated" else located)[run_of(owner)] += 1
    return located, unlocated


def _run_alone(diagram, i, comp, opts, signals, out):
    """Run ``i`` alone on its generated back end (see the module docstring)."""
    try:
        plan = compile_diagram(diagram, **comp)
        logged = logged_signals(plan, signals)
        check_run(plan, opts)
        run = Run(plan, opts)
        res = run.execute()
    except SimulationError as err:
        out.errors[i] = str(err)
        return
    except BlocksimError as err:      # (a diagram of this run's parameters)
        if out.n == 1:
            raise
        out.errors[i] = str(err)
        return
    out.steps += run.stats["steps"]
    out.ran(run.stats["backend"])
    for text in run.backend_notes + run.block_notes():
        out.note(text)
    located, unlocated = _counts(run.events, 1, lambda owner: 0)
    out.put([i], res.t, {name: res[name][None] for name, _ in logged}, located, unlocated)


#: The note of a fixed-step batch whose runs' breakpoints, delays or located switches
#: differ (``BatchContext.steps_split``).
SHARED_STEPS = ("the runs of a batch share their steps, and their breakpoints, delays or "
                "located switches differ: each run's fixed steps were also split where the "
                "others' are, so a run agrees with the same run alone to the method's "
                "accuracy, not to round-off (a Memory, a Backlash's release or a "
                "RateLimiter's entry into its limit, which follow the accepted steps, by "
                "the change of the step); simulate a run alone for its own steps")


def _run_group(plan, diagrams, index, opts, signals, out):
    """Run one group as a batch; drop the runs that fail and go on with the others."""
    logged = logged_signals(plan, signals)
    alive = list(range(len(diagrams)))
    while alive:
        ds = [diagrams[k] for k in alive]
        bopts = opts
        if opts.solver not in FIXED_METHODS and len(ds) > 1:
            # one error norm over the batch: sqrt(M) tighter, each run meets its own
            root = math.sqrt(len(ds))
            bopts = dataclasses.replace(opts, rtol=opts.rtol / root, atol=opts.atol / root)
        try:
            check_run(plan, bopts)  # the budgets of blocksim.limits, per run of the batch
            ctx = BatchContext(plan, opts.t0, ds, zero_crossings=opts.zero_crossings,
                               logged=logged)
            run = Run(plan, bopts, ctx)
            run.execute()
        except SimulationError as err:
            bad = _failed_run(err)
            out.batches += 1
            if bad is None:
                if len(alive) == 1:
                    out.errors[index[alive[0]]] = str(err)
                    return
                # unknown culprit: each run alone
                for k in alive:
                    _run_group(plan, [diagrams[k]], [index[k]], opts, signals, out)
                return
            out.errors[index[alive[bad]]] = str(err)
            alive = alive[:bad] + alive[bad + 1:]
            continue
        out.batches += 1
        out.steps += run.stats["steps"]
        for text in run.block_notes():
            out.note(text)
        if opts.solver in FIXED_METHODS and ctx.steps_split(run.events, opts.t0, opts.t_final):
            out.note(SHARED_STEPS)
        t, data = run.rec.columns()
        m = len(alive)
        per = data.reshape(data.shape[0], m, -1)        # (T, M, k): run-major log
        sig, k = {}, 0
        for name, ref in logged:
            sl = plan.signal_slices[ref]
            w = sl.stop - sl.start
            vals = np.ascontiguousarray(np.moveaxis(per[:, :, k:k + w], 1, 0))  # (M, T, w)
            sig[name] = vals[:, :, 0] if w == 1 else vals
            k += w
        events, unlocated = _counts(run.events, m, lambda owner: owner.run)
        out.ran("interpreted", m)
        out.put([index[k] for k in alive], t, sig, events, unlocated)
        return


def logged_signals(plan, signals):
    """``[(name, PortRef)]`` of the ``signals`` kept (all of ``plan.logged`` for None).

    Raises
    ------
    OptionError
        A name that is not logged.
    """
    if signals is None:
        return list(plan.logged)
    known = dict(plan.logged)
    missing = [s for s in signals if s not in known]
    if missing:
        raise OptionError(f"unknown signal {missing[0]!r} (logged: {', '.join(known)})",
                          param="signals")
    return [(s, known[s]) for s in signals]


def _failed_run(err):
    """The batch index of the run an error names, or None."""
    run = getattr(err, "run", None)
    if run is None:
        run = getattr(err.block, "run", None)
    return None if run is None else int(run)


def grid_size(opts):
    """Number of output times of a run with checked options ``opts``."""
    if opts.output_times is not None:
        return len(opts.output_times)
    return int(math.floor((opts.t_final - opts.t0) / opts.output_interval + 1e-9)) + 2
