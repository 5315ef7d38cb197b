"""``blocksim check``: validate a diagram without running it."""

from __future__ import annotations

from blocksim.errors import excerpt

from .common import EXIT_OK, load_diagram, plural, say

__all__ = ["add_parser", "command", "describe"]

EPILOG = """\
examples:
  blocksim check diagrams/lag.yaml
  blocksim check lag.yaml --variant slow --set 'tau=0.2'
  blocksim check lag.yaml --quiet && echo valid
  blocksim check diagrams/examples/algebraic_loop.yaml --algebraic-loops solve

Exit status 0 when the diagram is valid, 1 when it is not: the error names
file:line:column, block and port; an algebraic loop is reported with every
cycle spelled out, port by port, unless the loops are solved
(--algebraic-loops solve, or algebraic_loops: solve in the file): each loop
is then listed with how it is solved (linear solve or Newton).
"""


def add_parser(sub, parents):
    from argparse import RawDescriptionHelpFormatter

    from .run import add_load_options, add_loop_options

    p = sub.add_parser(
        "check", parents=parents, help="validate a diagram without running it",
        description="Load and compile a diagram; print its blocks, states, sample times "
                    "and evaluation order. Nothing is simulated.",
        epilog=EPILOG, formatter_class=RawDescriptionHelpFormatter)
    p.add_argument("file", metavar="FILE", help="diagram file (YAML)")
    add_load_options(p)
    add_loop_options(p.add_argument_group("algebraic loops (default: the file's simulation "
                                          "section)"))
    p.set_defaults(command=command)
    return p


def _check_simulation_section(diagram, plan=None):
    """Validate the file's default simulation options like a run would.

    With ``plan``, the run's budgets (steps, sample hits, log bytes, of
    :mod:`blocksim.limits`) are checked too, so ``check`` and ``run``
    refuse the same files with the same exit code.
    """
    from blocksim.budget import check_run
    from blocksim.errors import BlocksimError
    from blocksim.simulate import simulation_options

    try:
        opts = simulation_options(diagram)
        if plan is not None:
            check_run(plan, opts)
            plan.breakpoint_sources(opts.t0, opts.t_final)  # max_breakpoints
    except BlocksimError as err:
        if diagram.source is not None:
            err.located(file=diagram.source)
        raise


def _sample_text(st):
    period, offset = (tuple(st) + (0.0,))[:2] if isinstance(st, (tuple, list)) else (st, 0.0)
    text = f"{period:g} s"
    if offset:
        text += f" (offset {offset:g} s)"
    return text


def _short_value(v, limit=40):
    return f"{v:g}" if isinstance(v, float) else excerpt(v, limit)


def _shadow_notes(diagram):
    """A note per parameter named like a built-in constant (``e``, ``pi``)."""
    from blocksim.format.params import shadowed_constants

    scopes = [("the file", diagram.parameters)]
    scopes += [(f"subsystem '{path}'", g.get("parameters") or {})
               for path, g in diagram.groups.items()]
    notes = []
    for label, params in scopes:
        for name, value in shadowed_constants(params).items():
            notes.append(f"note: parameter '{name}' shadows the built-in constant {name} = "
                         f"{value:.6g} in the expressions of {label}")
    return notes


#: Width of the report: longer lists are wrapped.
WIDTH = 100
#: Most state names listed on the ``states:`` line.
MAX_STATE_NAMES = 60


def wrapped(head, items, indent="  ", width=WIDTH):
    """``head`` followed by ``items`` joined by ``", "``, wrapped to ``width``.

    Parameters
    ----------
    head : str
        The start of the first line, e.g. ``"states: 3 ("``.
    items : list of str
        The entries; a line breaks only between two of them.
    indent : str
        Prefix of the continuation lines.
    width : int
        Longest line wanted (an entry longer than that gets a line of its own).

    Returns
    -------
    list of str
    """
    lines, line = [], head
    for k, item in enumerate(items):
        text = item + ("," if k < len(items) - 1 else "")
        sep = "" if line == head or line == indent else " "
        if line not in (head, indent) and len(line) + len(sep) + len(text) > width:
            lines.append(line)
            line, sep = indent, ""
        line += sep + text
    lines.append(line)
    return lines


def _stage_lines(prefix, stage):
    """One evaluation stage; a long ``linear[...]`` wraps under its first port."""
    head, bracket, rest = stage.partition("[")
    if not bracket or len(prefix) + len(stage) <= WIDTH:
        return [prefix + stage]
    items = rest[:-1].split(", ")
    items[-1] += "]"
    start = prefix + head + "["
    return wrapped(start, items, indent=" " * len(start))


def _backend_lines(plan):
    """How the python and numba back ends would run the plan."""
    from blocksim.compile.backends import report

    solver = plan.diagram.simulation.get("solver")
    method = solver if solver in ("euler", "heun", "rk4") else None
    located = plan.diagram.simulation.get("zero_crossings", True) is not False
    rep = report(plan, method=method, zero_crossings=located)
    import textwrap

    lines = ["back ends:"]
    for dialect in ("python", "numba"):
        r = rep[dialect]
        if not r["ok"]:
            text = f"{dialect}: not used ({r['why']})"
        else:
            called = len(plan.called)
            text = f"{dialect}: generated code; kernels for {called - len(r['fallbacks'])} " \
                   f"of {plural(called, 'called block')}"
            if method and r["loop"] is not None:
                text += f"; {method} loop interpreted ({r['loop']})"
            elif method:
                text += f"; {method} loop generated" + (
                    ", through sample hits and breakpoints" if r["crossing"] is None
                    else f", stopping at each sample hit and breakpoint ({r['crossing']})")
                if r["events"] is None:
                    text += (", switching at its located crossings itself" if located else
                             ", switching at its accepted points itself (location off)")
        lines += textwrap.wrap(text, WIDTH, initial_indent="  ", subsequent_indent="    ",
                               break_on_hyphens=False)
        if r["ok"] and r["fallbacks"]:
            lines += wrapped("    calls the methods of: ", sorted(r["fallbacks"]),
                             indent="      ")
    return lines


def describe(file, plan):
    """The report lines of a valid compiled ``plan``.

    Blocks are listed in file order (the order they were added), their
    states with them; the sample-time groups are sorted naturally (``g2``
    before ``g10``); long lists wrap at :data:`WIDTH` columns.
    """
    from blocksim.errors import natural_key

    d = plan.diagram
    blocks = d.blocks
    lines = [f"{file}: valid"]
    width = max((len(n) for n in blocks), default=4)
    tw = max((len(b.type_name) for b in blocks.values()), default=4)
    lines.append(f"blocks ({len(blocks)}):")
    for name in blocks:
        b = blocks[name]
        extra = []
        sl = plan.state_slices.get(name)
        if b.n_states:
            extra.append(f"{plural(b.n_states, 'state')} x[{sl.start}:{sl.stop}]")
        if b.sample_time is not None:
            extra.append("sample time " + _sample_text(b.sample_time))
        if name in plan.fused:
            extra.append("fused")
        lines.append(f"  {name:<{width}}  {b.type_name:<{tw}}  {'; '.join(extra)}".rstrip())
    names = plan.state_names()
    if plan.n_states:
        by_file = [names[k] for name in blocks if blocks[name].n_states
                   for k in range(plan.state_slices[name].start, plan.state_slices[name].stop)]
        shown = by_file[:MAX_STATE_NAMES]
        if len(by_file) > MAX_STATE_NAMES:
            shown.append(f"... ({len(by_file) - MAX_STATE_NAMES} more)")
        shown[-1] += ")"
        lines.extend(wrapped(f"states: {plan.n_states} (", shown, indent="    "))
    else:
        lines.append("states: 0")
    groups = {}
    for name in sorted(plan.sampled, key=natural_key):
        groups.setdefault(_sample_text(blocks[name].sample_time), []).append(name)
    if groups:
        lines.append("sample times:")
        for text, members in sorted(groups.items(), key=lambda kv: natural_key(kv[0])):
            lines.extend(wrapped(f"  {text}: ", members, indent="    "))
    else:
        lines.append("sample times: none (continuous only)")
    order = plan.evaluation_order()
    lines.append(f"evaluation order ({plural(len(order), 'stage')}):")
    nw = len(str(len(order)))
    for k, stage in enumerate(order, 1):
        lines.extend(_stage_lines(f"  {k:>{nw}}. ", stage))
    lines.extend(_backend_lines(plan))
    loops = [st for st in plan.stages if st.kind == "loop"]
    if loops:
        opts = plan.loop_options
        newton = ""
        if any(st.method == "Newton" for st in loops):
            newton = (f"; Newton: loop_rtol {opts['loop_rtol']:g}, loop_atol "
                      f"{opts['loop_atol']:g}, loop_max_iter {opts['loop_max_iter']}")
        lines.append(f"algebraic loops ({len(loops)}, solved at every evaluation{newton}):")
        for st in loops:
            blocks_in = sorted({p.block for p in st.ports})
            lines.append(f"  [{', '.join(map(str, st.ports))}]: {st.method} "
                         f"({plural(len(blocks_in), 'block')}: {', '.join(blocks_in)})")
    if d.parameters:
        lines.extend(wrapped("parameters: ", [f"{k} = {_short_value(v)}"
                                              for k, v in d.parameters.items()], indent="    "))
    lines.extend(_shadow_notes(d))
    lines.extend(getattr(d, "notes", None) or [])
    if d.variants:
        applied = d.applied_variants
        lines.append("variants:" + (f" (applied: {', '.join(applied)})" if applied else ""))
        vw = max(len(k) for k in d.variants)
        for k, text in d.variants.items():
            lines.append(f"  {k:<{vw}}  {text or ''}".rstrip())
    logged = [(n, str(ref)) for n, ref in plan.logged]
    if logged:
        lines.extend(wrapped("logged signals: ", [n if n == r else f"{n} = {r}"
                                                  for n, r in logged], indent="    "))
    return lines


def command(args):
    import blocksim

    diagram = load_diagram(args)
    from .run import loop_options

    plan = blocksim.compile_diagram(diagram, **loop_options(args))
    _check_simulation_section(diagram, plan)
    if not args.quiet:
        for line in describe(args.file, plan):
            say(line)
    return EXIT_OK
