"""``blocksim run``: simulate a diagram, write its outputs, print a summary."""

from __future__ import annotations

import os
import sys

from blocksim.errors import listing

from .common import (EXIT_ERROR, EXIT_OK, CLIError, Staged, UsageError, check_writable,
                     load_diagram, plural, say)

__all__ = ["add_parser", "command"]

DATA_FORMATS = ("csv", "npz")

EPILOG = """\
examples:
  blocksim run diagrams/lag.yaml
  blocksim run lag.yaml --t-final 5 --solver rk4 --dt 1e-3 -o out.csv --plot out.png
  blocksim run lag.yaml --variant slow --set 'tau=0.2' --set 'den=[1, 2*tau, 1]'
  blocksim run lag.yaml --signals y+r,u --plot out.png    # y and r in one panel
  blocksim run lag.yaml -o - | head                         # CSV on stdout
  blocksim run diagrams/examples/algebraic_loop.yaml --algebraic-loops solve
  blocksim run lag.yaml --output-times 0,0.5,1,2 -o out.csv  # rows at these times
  blocksim run lag.yaml --output-interval none              # every step, not the file's grid

Outputs are written only when the run succeeds, through temporary files
renamed into place: a failed run writes nothing and leaves existing files as
they were. --set values are YAML scalars or lists; anything else is kept as
an expression over the diagram's parameters (e.g. --set 'k=2*pi').
"""


def add_parser(sub, parents):
    from argparse import RawDescriptionHelpFormatter

    p = sub.add_parser(
        "run", parents=parents, help="simulate a diagram and write its outputs",
        description="Simulate a diagram file; write the logged signals (-o) and a plot "
                    "(--plot); print a short summary.",
        epilog=EPILOG, formatter_class=RawDescriptionHelpFormatter)
    p.add_argument("file", metavar="FILE", help="diagram file (YAML)")
    add_load_options(p)
    g = add_simulation_options(p)
    add_loop_options(g)
    o = p.add_argument_group("outputs")
    o.add_argument("-o", "--output", metavar="OUT",
                   help="write the signals to OUT.csv or OUT.npz ('-': CSV on stdout)")
    o.add_argument("--plot", metavar="OUT.png",
                   help=f"plot the signals ({', '.join('.' + f for f in _plot_formats())})")
    o.add_argument("--signals", action="append", metavar="A,B",
                   help="signals to write and plot, comma-separated; 'a+b' draws a and b "
                        "in one panel (default: every logged signal)")
    p.set_defaults(command=command)
    return p


#: The simulation options of run and sweep, as ``blocksim.simulate`` keywords.
SIMULATION_OPTIONS = ("t_final", "solver", "dt", "rtol", "atol", "max_step", "output_interval",
                      "zero_crossings", "output_times", "backend")


def simulation_options(args):
    """The simulation options given on the command line."""
    return {key: getattr(args, key) for key in SIMULATION_OPTIONS
            if getattr(args, key) is not None}


def add_simulation_options(p):
    """The solver and logging options shared by run and sweep; returns their group."""
    g = p.add_argument_group("simulation options (default: the file's simulation section)")
    g.add_argument("--t-final", type=float, metavar="T", help="end time, s")
    g.add_argument("--solver", metavar="NAME", help=f"one of {_solver_list()}")
    g.add_argument("--dt", type=float, metavar="DT", help="step of the fixed-step solvers, s")
    g.add_argument("--rtol", type=float, metavar="R", help="relative tolerance (adaptive)")
    g.add_argument("--atol", type=float, metavar="A", help="absolute tolerance (adaptive)")
    g.add_argument("--max-step", type=float, metavar="H", help="largest adaptive step, s")
    g.add_argument("--output-interval", type=_interval, metavar="T",
                   help="log every T s; 0, 'none' or 'steps': every step, whatever the "
                        "file says (default: the file's setting, else every step)")
    g.add_argument("--output-times", type=_times, metavar="T1,T2,...",
                   help="log exactly at these times, s (comma-separated, within "
                        "[t0, t_final]; replaces the file's output_interval)")
    g.add_argument("--no-zero-crossings", dest="zero_crossings", action="store_false",
                   default=None, help="do not locate the switching instants of saturations, "
                   "relays, switches, limits and resets (faster; the summary says where "
                   "accuracy is lost)")
    g.add_argument("--backend", choices=("auto", "interpreted", "python", "numba"),
                   metavar="NAME", help="who evaluates the plan: auto (default), interpreted, "
                   "python (generated code) or numba (generated code compiled; "
                   "pip install 'blocksim[fast]')")
    return g


def add_loop_options(g):
    """``--algebraic-loops`` and the Newton settings, shared by run and check."""
    g.add_argument("--algebraic-loops", choices=("error", "solve"), metavar="MODE",
                   help="'error' (default): reject algebraic loops; 'solve': solve each loop "
                        "at every evaluation (linear solve or Newton)")
    g.add_argument("--loop-rtol", type=float, metavar="R",
                   help="relative tolerance of the Newton loops (default 1e-10)")
    g.add_argument("--loop-atol", type=float, metavar="A",
                   help="absolute tolerance of the Newton loops (default 1e-12)")
    g.add_argument("--loop-max-iter", type=int, metavar="N",
                   help="most Newton iterations per loop evaluation (default 50)")


def loop_options(args):
    """The loop options given on the command line, for :func:`blocksim.compile_diagram`."""
    return {key: getattr(args, key) for key in
            ("algebraic_loops", "loop_rtol", "loop_atol", "loop_max_iter")
            if getattr(args, key, None) is not None}


def add_load_options(p):
    """``--variant`` and ``--set``, shared by run, check and graph."""
    g = p.add_argument_group("diagram")
    g.add_argument("--variant", action="append", default=[], metavar="NAME",
                   help="apply the file's variant NAME (repeatable, applied in order)")
    g.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override parameter NAME (repeatable, applied after variants)")
    g.add_argument("--limit", action="append", default=[], metavar="NAME=VALUE",
                   help="raise or lower a resource budget, e.g. max_steps=1e8 (repeatable; "
                        "the budgets are listed in docs/format.md, 'Limits and safety')")


def _interval(text):
    """``--output-interval``: a number of seconds, or 0/none/steps for every step."""
    import argparse

    if text.strip().lower() in ("none", "steps", "0"):
        return "steps"
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, or 0, 'none' or "
                                         f"'steps' for every step, got {text!r}") from None
    return "steps" if value == 0 else value


def _times(text):
    """``--output-times``: comma-separated numbers."""
    import argparse

    try:
        times = [float(t) for t in text.replace(" ", "").split(",") if t]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated times such as "
                                         f"0,0.5,1, got {text!r}") from None
    if not times:
        raise argparse.ArgumentTypeError("expected at least one time")
    return times


def _solver_list():
    from blocksim.solvers import SOLVERS
    return ", ".join(SOLVERS)


def _plot_formats():
    from .plot import FORMATS
    return FORMATS


def extension(path):
    """The lower-case extension of ``path`` without the dot."""
    return os.path.splitext(path)[1].lower().lstrip(".")


def parse_signals(items):
    """``["y+r,u"]`` -> ``(["y", "r", "u"], [["y", "r"], ["u"]])``; ``None`` if not given."""
    if not items:
        return None, None
    names, panels = [], []
    for item in items:
        for group in item.split(","):
            panel = [n.strip() for n in group.split("+") if n.strip()]
            if not panel:
                if group.strip():
                    raise UsageError(f"--signals: empty name in {item!r}")
                continue
            panels.append(panel)
            for n in panel:
                if n not in names:
                    names.append(n)
    if not names:
        raise UsageError("--signals: no signal named")
    return names, panels


def check_plot(args, out):
    """Validate --plot (type, writable, not the data file, matplotlib present)."""
    if args.plot is None:
        return
    from .plot import FORMATS, require_matplotlib
    if extension(args.plot) not in FORMATS:
        raise UsageError(f"--plot {args.plot}: unknown image type; use "
                         + ", ".join("." + f for f in FORMATS))
    if out is not None and out != "-" and os.path.abspath(out) == os.path.abspath(args.plot):
        raise UsageError("-o and --plot name the same file")
    check_writable(args.plot, "--plot")
    require_matplotlib()


def _check_outputs(args):
    """Validate -o and --plot before anything is loaded or run."""
    out = args.output
    if out is not None and out != "-":
        if extension(out) not in DATA_FORMATS:
            raise UsageError(f"-o {out}: unknown output type; use a .csv or .npz file, "
                             f"or '-' for CSV on stdout")
        check_writable(out, "-o")
    check_plot(args, out)


def _resolve_signals(diagram, plan, names, loops=None):
    """Compile again with ``block.port`` names logged; check every name exists."""
    import blocksim
    from blocksim.errors import did_you_mean

    logged = [n for n, _ in plan.logged]
    missing = [n for n in names if n not in logged]
    if missing:
        added = False
        for n in missing:
            block, dot, port = n.rpartition(".")
            if dot and block in diagram.blocks and port in diagram.blocks[block].outputs \
                    and n not in diagram.signals:
                diagram.name_signal(n, n)
                added = True
        if added:
            plan = blocksim.compile_diagram(diagram, **(loops or {}))
            logged = [n for n, _ in plan.logged]
        missing = [n for n in names if n not in logged]
    if missing:
        n = missing[0]
        raise CLIError(f"--signals: no logged signal {n!r}" + did_you_mean(n, logged)
                       + f" (logged: {', '.join(logged) or 'none'}; an output port can be "
                       f"named as block.port)")
    return plan


def simulate_with_progress(plan, options, bar):
    """:func:`blocksim.simulate` reporting to the progress ``bar`` (or none)."""
    import blocksim

    if bar is None:
        return blocksim.simulate(plan, **options)
    try:
        return blocksim.simulate(plan, progress=bar, **options)
    finally:
        bar.close()


def _format_value(v):
    import numpy as np

    v = np.asarray(v)
    if v.ndim == 0:
        return f"{float(v):.6g}"
    if v.size <= 4:
        return "[" + ", ".join(f"{float(x):.4g}" for x in v) + "]"
    return f"(width {v.size})"


def _summary(args, result, plan, written, stream):
    st = result.stats
    t = result.t
    span = f"t = {t[0]:g} to {t[-1]:g} s" if len(t) else "no output points"
    say(f"{args.file}: {plural(st.get('blocks', len(plan.diagram.blocks)), 'block')}, "
        f"{plural(st.get('states', plan.n_states), 'state')}; "
        f"{st.get('solver', '?')}: {plural(st.get('steps', 0), 'step')}, "
        f"{plural(st.get('rhs_evaluations', 0), 'rhs evaluation')}, "
        f"{span} in {st.get('wall_time', 0.0):.3g} s wall"
        + (f" ({st['backend']} back end)" if "backend" in st else ""), file=stream)
    if len(t) and result.signals:
        items = list(result.signals.items())
        shown = ", ".join(f"{n} = {_format_value(v[-1])}" for n, v in items[:8])
        more = f", ... ({len(items) - 8} more)" if len(items) > 8 else ""
        say(f"final values: {shown}{more}", file=stream)
    if result.events:
        kinds = {}
        for _, block, kind in result.events:
            kinds.setdefault(kind, set()).add(block)
        parts = [f"{sum(1 for e in result.events if e[2] == k)} "
                 f"{_EVENT_PLURALS.get(k, k + 's')} ({listing(sorted(b), most=3, quote=False)})"
                 for k, b in sorted(kinds.items())]
        say(f"events: {', '.join(parts)}", file=stream)
    for path, what in written:
        say(f"wrote {path} ({what})", file=stream)


#: How the summary counts the events of each kind (:attr:`blocksim.result.Result.events`).
_EVENT_PLURALS = {"switch": "switches", "unlocated": "unlocated switches"}


def command(args):
    import blocksim

    _check_outputs(args)
    names, panels = parse_signals(args.signals)
    diagram = load_diagram(args)
    loops = loop_options(args)
    plan = blocksim.compile_diagram(diagram, **loops)
    if names is not None:
        plan = _resolve_signals(diagram, plan, names, loops)
    options = simulation_options(args)
    # Only an .npz output holds the states; do not log them otherwise.
    options["log_states"] = (args.output is not None and args.output != "-"
                             and extension(args.output) == "npz")

    from .progress import make_progress
    bar = make_progress(args.quiet)
    if bar is not None:
        bar.t0 = float(plan.diagram.simulation.get("t0", 0.0) or 0.0)
    try:
        result = simulate_with_progress(plan, options, bar)
    except blocksim.SimulationError as err:
        if err.file is None:
            err.located(file=args.file)
        partial = err.result
        upto = ""
        if partial is not None and len(partial.t):
            upto = f" (computed up to t = {partial.t[-1]:g} s)"
        if args.debug:
            import traceback
            traceback.print_exc()
        print(f"blocksim: error: {err}", file=sys.stderr)
        print(f"blocksim: run failed{upto}; no output written", file=sys.stderr)
        return EXIT_ERROR

    to_stdout = args.output == "-"
    summary_stream = sys.stderr if to_stdout else sys.stdout
    written, notes = [], []
    with Staged() as staged:
        if args.output is not None and not to_stdout:
            tmp = staged.temp(args.output)
            if extension(args.output) == "csv":
                result.to_csv(tmp, signals=names)
            else:
                result.to_npz(tmp, signals=names)
            header, _ = result.columns(names)
            written.append((args.output, f"{plural(len(result.t), 'row')}, "
                                         f"columns {_columns_text(header)}"))
        if args.plot is not None:
            from . import plot
            chosen = names if names is not None else list(result.signals)
            groups = panels if panels is not None else plot.default_panels(chosen)
            discrete = {n for n, ref in plan.logged if ref.block in set(plan.sampled)}
            tmp = staged.temp(args.plot)
            plot.render(result, groups, tmp, extension(args.plot),
                        title=_title(plan.diagram, args.file), steps=discrete, notes=notes)
            written.append((args.plot, plural(min(len(groups), plot.MAX_PANELS), "panel")))
        staged.commit()
    if to_stdout:
        header, table = result.columns(names)
        _write_csv(sys.stdout, header, table)
    for note in notes:
        print(note, file=sys.stderr)
    for warning in result.warnings:
        # where accuracy is not guaranteed: said once, even with --quiet
        print(f"blocksim: warning: {warning}", file=sys.stderr)
    if not args.quiet:
        _summary(args, result, plan, written, summary_stream)
    return EXIT_OK


def _columns_text(header, limit=6):
    if len(header) <= limit:
        return ",".join(header)
    return ",".join(header[:limit]) + f",... ({len(header)} in all)"


def _title(diagram, path):
    name = diagram.name or ""
    base = os.path.basename(path)
    return f"{name} ({base})" if name and name != "diagram" else base


def _write_csv(stream, header, table):
    import numpy as np

    stream.write(",".join(header) + "\n")
    np.savetxt(stream, table, delimiter=",", fmt="%.17g")
    stream.flush()
