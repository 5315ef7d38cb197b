"""``blocksim sweep``: run a diagram over a grid or a random sample of its parameters."""

from __future__ import annotations

import sys

from .common import (EXIT_ERROR, EXIT_OK, Staged, UsageError, check_writable, parse_sets,
                     plural, say)
from .run import (add_load_options, add_simulation_options, check_plot, extension,
                  simulation_options)

__all__ = ["add_parser", "command", "build_runs"]

EPILOG = """\
VALUES:
  start:stop:count   numpy.linspace(start, stop, count)      theta=-3:0:31
  a,b,c              a list                                  a=1,2,5,10,50
  i..j               the integers i to j, inclusive          seed=1..200
  uniform(lo,hi)     random, with --samples N (and --seed)   tau=uniform(0,0.3)
  normal(mu,sigma)   random, with --samples N (and --seed)   k=normal(1,0.1)
Several --vary make the full grid (the random ones: N samples at every grid point).

examples:
  blocksim sweep diagrams/rohrs.yaml --vary theta=-3:0:31 -o rohrs.csv
  blocksim sweep diagrams/two_cart.yaml --vary a=1,2,5 --vary seed=1..200 \\
      --output-interval 0.1 --signals r,y -o cart.npz --plot cart.png
  blocksim sweep diagrams/nonlinear.yaml --vary tau=uniform(0,0.3) --samples 100 --seed 4
  blocksim sweep diagrams/two_cart.yaml --vary seed=1..1000 --workers 2 -o cart.csv

OUT.npz holds t (T,), every logged signal (M, T) and every varied parameter
(M,) as param:NAME; OUT.csv one row per run: the varied parameters, summary
metrics (final value and max |.| per signal; RMS and max of r - y over the
last quarter when r and y are logged), the number of events and the status.
A run that fails is marked in the status and does not stop the others.
"""


def add_parser(sub, parents):
    from argparse import RawDescriptionHelpFormatter

    p = sub.add_parser(
        "sweep", parents=parents, help="run a diagram over many parameter values",
        description="Simulate a diagram file for every combination of parameter values "
                    "(a grid) or for random draws, batched through one compiled plan (or "
                    "each run alone on a generated --backend, python or numba); write "
                    "the signals (.npz) or one summary row per run (.csv).",
        epilog=EPILOG, formatter_class=RawDescriptionHelpFormatter)
    p.add_argument("file", metavar="FILE", help="diagram file (YAML)")
    v = p.add_argument_group("runs")
    v.add_argument("--vary", action="append", default=[], metavar="NAME=VALUES",
                   help="a parameter and its values (repeatable; see VALUES below)")
    v.add_argument("--samples", type=int, metavar="N",
                   help="number of random draws of the uniform(...)/normal(...) values")
    v.add_argument("--seed", type=int, default=0, metavar="S",
                   help="seed of the random draws (default 0)")
    v.add_argument("--batch-size", type=int, metavar="N",
                   help="runs per batch (default: 1024, or sized from how often the first "
                        "run switches when zero crossings are located)")
    v.add_argument("--workers", type=int, metavar="N",
                   help="run the batches on a local Dask cluster of N processes "
                        "(pip install \"blocksim[cluster]\")")
    v.add_argument("--scheduler", metavar="ADDRESS",
                   help="use the Dask scheduler at ADDRESS (tcp://host:8786)")
    add_load_options(p)
    add_simulation_options(p)
    o = p.add_argument_group("outputs")
    o.add_argument("-o", "--output", metavar="OUT",
                   help="OUT.npz (every run's signals) or OUT.csv (one row per run)")
    o.add_argument("--plot", metavar="OUT.png",
                   help="draw the envelope (median, 5-95 %% band) of each signal")
    o.add_argument("--signals", metavar="A,B",
                   help="the logged signals kept, comma-separated (default: all); bounds "
                        "the memory")
    p.set_defaults(command=command)
    return p


def build_runs(varies, samples, seed):
    """The runs of ``--vary`` items (``["a=1,2", "k=uniform(0,1)"]``), ``--samples`` and ``--seed``.

    Returns
    -------
    list of dict
        The grid of the listed values; at each grid point ``samples`` random
        draws of the random ones.

    Raises
    ------
    UsageError
        A malformed item, a parameter varied twice, random values without
        ``--samples`` or ``--samples`` without random values.
    """
    from blocksim import BlocksimError
    from blocksim.ensemble import grid, parse_values, sample

    lists, dists = {}, {}
    for item in varies:
        name, eq, text = item.partition("=")
        name = name.strip()
        if not eq or not name or not text.strip():
            raise UsageError(f"--vary expects NAME=VALUES, got {item!r}")
        if name in lists or name in dists:
            raise UsageError(f"--vary {name}: given twice")
        try:
            values = parse_values(text)
        except BlocksimError as err:
            raise UsageError(f"--vary {name}: {err.message}") from None
        (lists if isinstance(values, list) else dists)[name] = values
    if not lists and not dists:
        raise UsageError("give at least one --vary NAME=VALUES")
    if dists and samples is None:
        raise UsageError(f"--vary {next(iter(dists))}: random values need --samples N")
    if samples is not None and not dists:
        raise UsageError("--samples needs a random --vary (uniform(lo,hi) or normal(mu,sigma))")
    try:
        points = grid(**lists) if lists else [{}]
        draws = sample(samples, seed, **dists) if dists else [{}]
    except BlocksimError as err:
        raise UsageError(err.message) from None
    return [dict(p, **d) for p in points for d in draws]


def command(args):
    import blocksim

    out = args.output
    if out is not None:
        if extension(out) not in ("csv", "npz"):
            raise UsageError(f"-o {out}: unknown output type; use a .npz or a .csv file")
        check_writable(out, "-o")
    check_plot(args, out)
    runs = build_runs(args.vary, args.samples, args.seed)
    signals = [s.strip() for s in args.signals.split(",") if s.strip()] if args.signals \
        else None
    options = simulation_options(args)
    from .progress import make_progress
    bar = make_progress(args.quiet, unit="runs")
    try:
        res = blocksim.simulate_ensemble(
            args.file, runs, variants=tuple(args.variant), overrides=parse_sets(args.set),
            signals=signals, batch_size=args.batch_size, workers=args.workers,
            scheduler=args.scheduler, progress=bar, **options)
    except blocksim.OptionError as err:
        if err.param in ("workers", "batch_size", "memory_limit", "signals"):
            raise UsageError(str(err)) from None
        raise
    finally:
        if bar is not None:
            bar.close()
    written = []
    with Staged() as staged:
        if out is not None:
            tmp = staged.temp(out)
            if extension(out) == "npz":
                res.to_npz(tmp)
                what = f"{plural(len(res), 'run')} x {plural(res.t.size, 'time')}"
            else:
                res.to_csv(tmp)
                what = plural(len(res), "row")
            written.append((out, what))
        if args.plot is not None:
            from .plot import render_envelopes
            tmp = staged.temp(args.plot)
            render_envelopes(res, list(res.signals), tmp, extension(args.plot),
                             title=f"{args.file}: {plural(int(res.ok.sum()), 'run')}")
            written.append((args.plot, "envelopes"))
        staged.commit()
    for text in res.stats.get("warnings", ()):
        print(f"blocksim: warning: {text}", file=sys.stderr)
    failed = int((~res.ok).sum())
    if failed:
        first = next(i for i, e in enumerate(res.errors) if e is not None)
        print(f"blocksim: warning: {plural(failed, 'run')} of {len(res)} failed; run {first} "
              f"({_params(res.parameters[first])}): {res.errors[first]}", file=sys.stderr)
    if not args.quiet:
        _summary(args, res, written)
    return EXIT_OK if failed < len(res) else EXIT_ERROR


def _params(p):
    return ", ".join(f"{k} = {v}" for k, v in p.items())


def _summary(args, res, written):
    st = res.stats
    how = f"each alone ({st['backend']} back end)" if st.get("mode") == "each run alone" \
        else f"in {plural(st['batches'], 'batch', 'batches')}"
    say(f"{args.file}: {plural(len(res), 'run')} ({int(res.ok.sum())} ok) {how}, "
        f"{plural(st['steps'], 'step')}, "
        f"{st['wall_time']:.3g} s wall" + (f" on {st['workers']} workers"
                                          if st.get("workers", 1) > 1 else ""))
    m = res.metrics()
    if "rms_error" in m and res.ok.any():
        import numpy as np

        e = m["rms_error"][res.ok]
        say(f"rms(r - y) over the last quarter: median {np.median(e):.4g}, "
            f"max {np.max(e):.4g} (run {int(np.nanargmax(m['rms_error']))})")
    for path, what in written:
        say(f"wrote {path} ({what})")
