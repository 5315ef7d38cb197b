"""The ensemble entry point :func:`simulate_ensemble`: many runs, batched, optionally on Dask."""

from __future__ import annotations

import math
import os
import time

import numpy as np

from ..errors import OptionError, SimulationError
from .batches import (COMPILE_OPTIONS, RunSpec, grid_size, load_run, logged_signals,
                      per_run, run_options, run_runs)
from .result import EnsembleResult
from .runs import MAX_RUNS

__all__ = ["simulate_ensemble", "CLUSTER_HINT", "BATCH_SMOOTH", "LOCATE_COST"]

CLUSTER_HINT = 'Dask is not installed: pip install "blocksim[cluster]"'
"""What to install for ``workers``/``scheduler``."""

#: Steps of a whole batch that one located crossing adds (the step is split
#: at the crossing and restarts there): measured on the two-cart design with
#: noise, 1.96 for batches of 64 and of 256 runs (bench/ensembles.py).
LOCATE_COST = 2
#: Share of the horizon over which the first run measures the switching rate.
PILOT_SHARE = 0.1
#: Runs per batch otherwise (and the largest batch).
BATCH_SMOOTH = 1024
#: Runs per task when every run runs alone (a generated back end): the most, and
#: on a cluster about a quarter of the runs over the workers.
PER_RUN_TASK = 64


def simulate_ensemble(diagram, runs, *, variants=(), overrides=None, signals=None,
                      batch_size=None, workers=None, scheduler=None, memory_limit=None,
                      progress=None, **options):
    """Simulate many parameter sets of one diagram file, batched through shared plans.

    Parameters
    ----------
    diagram : str, os.PathLike or Diagram
        The diagram file (a :class:`Diagram` stands for its ``source`` file
        and ``applied_variants``; every run loads the file with its own
        parameters).
    runs : list of dict
        One ``{parameter: value}`` per run (diagram-level parameters, as
        ``--set`` takes them); see :func:`blocksim.grid` and
        :func:`blocksim.sample`.
    variants : sequence of str
        Variants applied to every run, in order.
    overrides : dict, optional
        Parameters set in every run, before the run's own.
    signals : sequence of str, optional
        The logged signals kept (default: all); bounds the memory.
    batch_size : int, optional
        Runs per batch (one plan, one step sequence). Default: 1024; when
        the diagram locates zero crossings, sized from how often the first
        run switches over the first tenth of the horizon (a crossing of any
        run is a step of its whole batch); on a cluster, at most the runs
        over the workers. A local run with the batch size of a cluster run gives
        the same result. With a generated ``backend``: runs per task.
    workers : int, optional
        Run the batches on a local Dask cluster of this many worker
        processes (needs ``blocksim[cluster]``).
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``) to use.
    memory_limit : int, optional
        Largest log in bytes (default: half the machine's available memory).
    progress : callable, optional
        ``progress(done, total)`` after every batch, in runs.
    **options
        Simulation options as for :func:`blocksim.simulate` (``t_final``,
        ``solver``, ``dt``, ``output_interval``, ``zero_crossings``,
        ``fuse``, ``backend``, ...). The runs are logged on one grid:
        ``output_interval`` (or ``output_times``) comes from the options or
        the file; without either, 1000 intervals over the horizon.
        ``backend`` ``"interpreted"`` runs batches (below); ``"python"`` or
        ``"numba"`` runs every run alone through the plan's generated module,
        compiled once for all runs; ``"auto"`` (default) is numba when it is
        installed, the plan's fixed-step loop compiles there and the
        ensemble is long enough to pay for compiling (the runs' steps
        together, as for one run), else batches.

    Returns
    -------
    EnsembleResult
        Runs in the order of ``runs``; a run that failed is marked and its
        rows are NaN.

    Raises
    ------
    BlocksimError
        The diagram or an option is invalid (before anything runs), or the
        log would not fit in ``memory_limit``.

    Notes
    -----
    Runs of one batch share their steps: every breakpoint, sample hit and
    located zero crossing of any of them is a step boundary of all. A
    fixed-step run thus equals the same run alone to round-off when the
    runs share their breakpoints and events (e.g. they differ in a noise
    seed with location off, or nothing switches), and to within the
    method's own accuracy otherwise. An adaptive batch controls one step
    for all its runs with the tolerances divided by ``sqrt(M)``, so that
    every run meets the error norm of ``rtol``/``atol`` on its own.

    With ``backend="python"`` or ``"numba"`` nothing is shared but the
    compiled code: each run takes its own steps and locates its own
    crossings, and equals :func:`blocksim.simulate` of the same parameters
    and back end exactly, for every solver, location on or off.
    """
    from ..model import Diagram

    t_start = time.perf_counter()
    if isinstance(diagram, Diagram):
        if diagram.source is None:
            raise OptionError("simulate_ensemble needs a diagram file (this Diagram was built "
                              "in Python): write it with blocksim.format.writer.write first")
        variants = tuple(diagram.applied_variants) + tuple(variants)
        source = str(diagram.source)
    else:
        source = os.fspath(diagram)
    runs = _checked_runs(runs)
    spec = RunSpec(source, tuple(variants), dict(overrides or {}), dict(options),
                   None if signals is None else list(signals))
    # The first run, loaded and compiled here: options, widths, memory, batch size.
    first = load_run(spec, runs[0])
    if "output_interval" not in options and "output_times" not in options \
            and first.simulation.get("output_interval") is None \
            and first.simulation.get("output_times") is None:
        spec.options["output_interval"] = _default_interval(first, options)
    opts = run_options(first, spec.options)
    spec.options["solver"] = opts.solver
    from ..compile import compile_diagram

    plan = compile_diagram(first, **{k: options[k] for k in COMPILE_OPTIONS
                                     if options.get(k) is not None})
    if plan.loops:
        raise OptionError("an ensemble cannot solve algebraic loops yet: simulate the runs "
                          "one by one with blocksim.simulate", param="algebraic_loops")
    _check_memory(plan, opts, len(runs), spec.signals, memory_limit)
    moded = any(plan.diagram.blocks[n].n_witnesses for n in plan.called) \
        and opts.zero_crossings
    if batch_size is not None and (isinstance(batch_size, bool) or not isinstance(
            batch_size, (int, np.integer)) or batch_size < 1):
        raise OptionError(f"batch_size must be an integer >= 1, got {batch_size!r}",
                          param="batch_size")
    # With crossings to locate and no batch_size given, the first run over the first
    # PILOT_SHARE of the horizon measures how often a run switches; the batches are
    # sized from it (_batch_for). A result depends on the batches only (the runs of a
    # batch share their steps), not on where they ran.
    if opts.backend == "auto" and _numba_pays(plan, opts, len(runs)):
        spec.options["backend"] = "numba"
    alone = per_run(spec.options)
    if alone:
        from ..compile.backends import choose
        choose(opts.backend, 0)        # (numba missing: the message names the pip command)
    size = int(batch_size) if batch_size is not None else \
        PER_RUN_TASK if alone else BATCH_SMOOTH
    if batch_size is None and moded and len(runs) > 2 and not alone:
        size = _batch_for(_pilot(spec, runs[0], opts))
    runner = _Local(spec, runs, progress) if workers is None and scheduler is None else \
        _Dask(spec, runs, workers, scheduler, progress)
    with runner:
        spread = batch_size is None and runner.n_workers > 1
        if alone and spread:
            size = max(1, min(size, math.ceil(len(runs) / (4 * runner.n_workers))))
            spread = False
        chunks = _chunks(0, len(runs), _spread(size, len(runs), runner, spread))
        outputs = runner.map(chunks)
        n_workers = runner.n_workers
    return _assemble(outputs, chunks, runs, t_start, n_workers, alone)


def _numba_pays(plan, opts, n_runs):
    """Whether ``backend="auto"`` runs each run alone on numba: numba is installed,
    the plan's fixed-step loop compiles there (every block has a kernel) and the
    ensemble's steps, over all runs, pay for compiling it (``NUMBA_MIN_STEPS``, as
    for one long run), and the loop switches at its crossings itself where blocks
    switch. Measured on the noisy two-cart, 1000 seeds: 0.055 s a run alone with
    location on or off, against 2 s (on) and 0.084 s (off) a run in batches
    (docs/ensembles.md)."""
    from ..compile import backends

    if opts.solver not in ("euler", "heun", "rk4") or not backends.numba_available():
        return False
    steps = n_runs * (opts.t_final - opts.t0) / opts.dt
    if steps < backends.NUMBA_MIN_STEPS:
        return False
    rep = backends.report(plan, method=opts.solver, zero_crossings=opts.zero_crossings)["numba"]
    if not rep["ok"] or rep["loop"] is not None:
        return False
    # where the blocks switch, only if the loop switches them itself (located, or with
    # location off at its accepted points; where each switch returned to the driver,
    # batches were faster: 0.14 s a run of the noisy two-cart against 0.3 s)
    moded = any(plan.diagram.blocks[n].n_witnesses for n in plan.called)
    return not moded or rep["events"] is None


def _pilot(spec, params, opts):
    """One run over the first ``PILOT_SHARE`` of the horizon (its steps and events)."""
    short = dict(spec.options, t_final=opts.t0 + PILOT_SHARE * (opts.t_final - opts.t0))
    short.pop("output_times", None)
    if opts.output_interval is not None:
        short["output_interval"] = opts.output_interval
    else:
        short["output_interval"] = short["t_final"] - opts.t0
    pilot = RunSpec(spec.source, spec.variants, spec.base, short, spec.signals)
    return run_runs(pilot, [params])


def _spread(size, n, runner, spread):
    """On a cluster with no batch_size given: at least one batch per worker.

    (Not more: a batch step costs little more for more runs, so smaller
    batches cost more in all; bench/ensembles.py measures both.)
    """
    if not spread:
        return size
    return max(1, min(size, math.ceil(n / runner.n_workers)))


def _batch_for(out):
    """Runs per batch from the switching rate of a pilot (the first run, shortly).

    Every located crossing of a run adds about ``LOCATE_COST`` steps to its
    whole batch, so a batch of ``B`` runs each switching ``e`` times per grid
    step takes ``1 + LOCATE_COST * B * e`` times the steps of one run. The
    cost per run, the steps times the (sublinear) cost of a batch step over
    ``B``, is least about where the crossings double the steps:
    ``B = 1 / (LOCATE_COST * e)``, about 60 on the two-cart design with
    noise, where the time per run was least when measured (docs/ensembles.md).
    """
    runs = max(1, sum(1 for e in out.errors if e is None))
    events = sum(out.events)
    grid = max(1.0, out.steps - LOCATE_COST * events)
    rate = events / runs / grid
    if rate <= 0:
        return BATCH_SMOOTH
    return int(min(BATCH_SMOOTH, max(8, 1.0 / (LOCATE_COST * rate))))


def _checked_runs(runs):
    if isinstance(runs, dict):
        raise OptionError("runs must be a list of {parameter: value} dicts (see "
                          "blocksim.grid and blocksim.sample), not one dict")
    runs = list(runs)
    if not runs:
        raise OptionError("runs is empty: give at least one {parameter: value} dict")
    if len(runs) > MAX_RUNS:
        raise OptionError(f"{len(runs)} runs, more than {MAX_RUNS}")
    for i, r in enumerate(runs):
        if not isinstance(r, dict) or not all(isinstance(k, str) for k in r):
            raise OptionError(f"run {i} is not a {{parameter: value}} dict: {r!r:.80}")
    return runs


def _default_interval(diagram, options):
    """1000 output intervals over the horizon (a multiple of ``dt`` for fixed steps)."""
    sim = diagram.simulation
    t_final = options.get("t_final", sim.get("t_final", 10.0))
    t0 = options.get("t0", sim.get("t0", 0.0))
    span = float(t_final) - float(t0)
    dt = options.get("dt", sim.get("dt"))
    solver = options.get("solver", sim.get("solver", "RK45"))
    interval = span / 1000.0
    if dt and solver in ("euler", "heun", "rk4"):
        interval = max(1, round(interval / float(dt))) * float(dt)
    return interval


def _available_memory():
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 8 << 30


def _check_memory(plan, opts, n_runs, signals, limit):
    """Refuse, before running, a log that would not fit in memory."""
    widths = [plan.signal_slices[ref].stop - plan.signal_slices[ref].start
              for _, ref in logged_signals(plan, signals)]
    n_times = grid_size(opts)
    need = n_runs * n_times * sum(widths) * 8
    limit = _available_memory() // 2 if limit is None else int(limit)
    if need > limit:
        raise OptionError(
            f"the ensemble's log would take {need / 2**20:.0f} MiB ({n_runs} runs x {n_times} "
            f"times x {sum(widths)} values x 8 bytes), more than the {limit / 2**20:.0f} MiB "
            "allowed: log fewer times (output_interval / --output-interval), fewer signals "
            "(signals / --signals) or fewer runs, or raise memory_limit", param="memory_limit")


def _chunks(start, stop, batch_size):
    """``[(a, b)]`` of the batches of runs ``start..stop-1``: at most ``batch_size`` each."""
    n = stop - start
    if n <= 0:
        return []
    k = max(1, math.ceil(n / batch_size))
    bounds = start + np.linspace(0, n, k + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


class _Local:
    """Batches run in this process, in order."""

    n_workers = 1

    def __init__(self, spec, runs, progress):
        self.spec, self.runs, self.progress = spec, runs, progress
        self.done = 0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def map(self, chunks):
        out = []
        for a, b in chunks:
            out.append(run_runs(self.spec, self.runs[a:b]))
            self._advance(b - a)
        return out

    def _advance(self, n):
        self.done += n
        if self.progress is not None:
            self.progress(self.done, len(self.runs))


class _Dask(_Local):
    """Batches run as Dask tasks (a local cluster of ``workers`` processes, or ``scheduler``)."""

    def __init__(self, spec, runs, workers, scheduler, progress):
        super().__init__(spec, runs, progress)
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise OptionError(CLUSTER_HINT, param="workers") from None
        self.cluster = None
        if scheduler is not None:
            self.client = Client(scheduler)
        else:
            if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) \
                    or workers < 1:
                raise OptionError(f"workers must be an integer >= 1, got {workers!r}",
                                  param="workers")
            self.cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1,
                                        processes=True, host="127.0.0.1",
                                        dashboard_address=None, silence_logs=50)
            self.client = Client(self.cluster)
        self.n_workers = len(self.client.scheduler_info().get("workers", {})) or (workers or 1)

    def __exit__(self, *exc):
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        return False

    def map(self, chunks):
        from dask.distributed import as_completed

        futures = {self.client.submit(run_runs, self.spec, self.runs[a:b], pure=False): k
                   for k, (a, b) in enumerate(chunks)}
        out = [None] * len(chunks)
        for fut in as_completed(futures):
            k = futures[fut]
            out[k] = fut.result()
            self._advance(chunks[k][1] - chunks[k][0])
        return out


def _assemble(outputs, chunks, runs, t_start, n_workers, alone):
    n = len(runs)
    t = next((o.t for o in outputs if o.t.size), np.zeros(0))
    signals, errors, events, unlocated = {}, [None] * n, [0] * n, [0] * n
    batches = steps = 0
    backends, notes = {}, []
    for (a, b), o in zip(chunks, outputs):
        batches += o.batches
        steps += o.steps
        errors[a:b] = o.errors
        events[a:b] = o.events
        unlocated[a:b] = o.unlocated
        for name, k in o.backends.items():
            backends[name] = backends.get(name, 0) + k
        notes += [text for text in o.notes if text not in notes]
        if o.t.size and (o.t.size != t.size or not np.allclose(o.t, t, rtol=0, atol=1e-9)):
            raise SimulationError("the batches of the ensemble logged different times")
        for name, v in o.signals.items():
            arr = signals.get(name)
            if arr is None:
                arr = signals[name] = np.full((n,) + v.shape[1:], np.nan)
            arr[a:b] = v
    warnings = list(notes)
    missed = [u for u in unlocated if u]
    if missed:
        warnings.append(f"{sum(missed)} switches in {len(missed)} of {n} runs were not "
                        "located (zero-crossing location off: a block changed branch inside "
                        "a step, or acted at the first accepted step past its threshold; or "
                        "a block's rule on the step decided the switch, as a rate limiter "
                        "starting to limit): accuracy there is first order in the step "
                        "(EnsembleResult.unlocated: per run)")
    ran = ", ".join(f"{name} ({k})" if len(backends) > 1 else name
                    for name, k in sorted(backends.items())) or "none"
    stats = {"runs": n, "failed": sum(e is not None for e in errors), "batches": batches,
             "steps": steps, "wall_time": time.perf_counter() - t_start, "workers": n_workers,
             "mode": "each run alone" if alone else "batched", "backend": ran,
             "warnings": warnings}
    return EnsembleResult(t, signals, runs, errors, events, stats, unlocated=unlocated)
