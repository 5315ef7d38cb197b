"""``blocksim linearize``: the linear model of a diagram at an operating point."""

from __future__ import annotations

import math

import numpy as np

from .common import EXIT_OK, CLIError, Staged, UsageError, check_writable, load_diagram, say

__all__ = ["add_parser", "command"]

EPILOG = """\
examples:
  blocksim linearize loop.yaml --input r.out --output G.out
  blocksim linearize loop.yaml --input r.out --output G.out --at t=2 -o model.npz
  blocksim linearize diagrams/rohrs.yaml --input r.out --output plant.y --trim --step step.png
  blocksim linearize diagrams/rohrs.yaml --loop controller.u --trim --bode loop.png
  blocksim linearize delayed.yaml --input r.out --output y.out --pade 3

A PORT is block.port: an output port (the input is added to that signal,
e.g. a source's r.out), an input port (added to what it receives), or an
inport/outport name. --loop PORT opens the loop at PORT and reports the loop
transfer function L (negative-feedback convention, L = -G from the injected
signal to the returning one): its margins are the loop's stability margins.
--bode marks the gain and phase margins of what it draws, read as a loop
transfer function in unity negative feedback. Delays need --pade N.
"""


def add_parser(sub, parents):
    from argparse import RawDescriptionHelpFormatter

    from .run import add_load_options

    p = sub.add_parser(
        "linearize", parents=parents, help="linear model at an operating point",
        description="Linearize a diagram from input points to output ports at an operating "
                    "point; print the sizes of A, B, C, D, the poles, zeros and DC gain.",
        epilog=EPILOG, formatter_class=RawDescriptionHelpFormatter)
    p.add_argument("file", metavar="FILE", help="diagram file (YAML)")
    add_load_options(p)
    g = p.add_argument_group("model")
    g.add_argument("--input", action="append", default=[], metavar="PORT",
                   help="input point (repeatable; default: the diagram's inports)")
    g.add_argument("--output", action="append", default=[], metavar="PORT",
                   help="output port (repeatable; default: the diagram's outports)")
    g.add_argument("--open", action="append", default=[], metavar="PORT",
                   help="cut the signal at output port PORT (repeatable)")
    g.add_argument("--loop", metavar="PORT",
                   help="loop transfer function broken at output port PORT")
    g.add_argument("--at", action="append", default=[], metavar="t=T",
                   help="operating time, s (default t=0)")
    g.add_argument("--trim", action="store_true",
                   help="take the equilibrium (dx/dt = 0) nearest the initial states")
    g.add_argument("--pade", type=int, metavar="N", help="replace delays by Padé order N")
    o = p.add_argument_group("outputs")
    o.add_argument("-o", "--output-file", dest="npz", metavar="MODEL.npz",
                   help="write A, B, C, D and the names")
    o.add_argument("--bode", metavar="OUT.png", help="Bode plot with gain and phase margins")
    o.add_argument("--step", metavar="OUT.png",
                   help="linear step response beside the nonlinear simulation")
    o.add_argument("--step-size", type=float, default=1.0, metavar="A",
                   help="height of the step of --step (default 1)")
    o.add_argument("--t-final", type=float, metavar="T", help="duration of --step, s")
    p.set_defaults(command=command)
    return p


def _parse_at(items):
    t = 0.0
    for item in items:
        key, eq, val = item.partition("=")
        if key.strip() != "t" or not eq:
            raise UsageError(f"--at expects t=VALUE, got {item!r}")
        try:
            t = float(val)
        except ValueError:
            raise UsageError(f"--at {item!r}: {val!r} is not a number") from None
        if not math.isfinite(t):
            raise UsageError(f"--at {item!r}: the time must be finite")
    return t


def _fmt(z):
    z = complex(z)
    if abs(z.imag) <= 1e-12 * max(1.0, abs(z.real)):
        return f"{z.real:.6g}"
    sign = "+" if z.imag >= 0 else "-"
    return f"{z.real:.6g}{sign}{abs(z.imag):.6g}j"


def _list(values, limit=24):
    vals = [_fmt(v) for v in values]
    shown = ", ".join(vals[:limit]) + (", ..." if len(vals) > limit else "")
    return shown or "none"


def command(args):
    import blocksim

    if args.pade is not None and not 1 <= args.pade <= 10:
        raise UsageError(f"--pade must be from 1 to 10, got {args.pade}")
    if args.step_size == 0 or not math.isfinite(args.step_size):
        raise UsageError("--step-size must be finite and non-zero")
    if args.t_final is not None and not args.t_final > 0:
        raise UsageError("--t-final must be > 0")
    t = _parse_at(args.at)
    inputs, outputs, openings = list(args.input), list(args.output), list(args.open)
    if args.loop:
        if inputs or outputs:
            raise UsageError("--loop replaces --input and --output")
        inputs = outputs = [args.loop]
        openings.append(args.loop)
    for path, what in ((args.npz, "model"), (args.bode, "--bode"), (args.step, "--step")):
        if path:
            check_writable(path, what)
    if args.bode or args.step:
        from .plot import require_matplotlib
        require_matplotlib()

    diagram = load_diagram(args)
    x = None
    if args.trim:
        eq = blocksim.trim(diagram, inputs=[] if args.loop else inputs, t=t)
        if not eq.success:
            raise CLIError(f"--trim found no equilibrium: {eq.message}")
        x = eq
    lin = blocksim.linearize(diagram, inputs or None, outputs or None, t=t, x=x,
                             pade_order=args.pade, openings=openings)
    if args.loop:
        lin = -lin
    if args.step and (args.loop or not args.input or not args.output):
        raise UsageError("--step needs --input and --output (a closed-loop response), "
                         "not --loop or the default inports")
    if (args.bode or args.step) and (lin.n_inputs != 1 or lin.n_outputs != 1):
        raise UsageError(f"--bode and --step need one input and one output; the model has "
                         f"{lin.n_inputs} inputs and {lin.n_outputs} outputs")

    if not args.quiet:
        _report(args.file, lin, t, bool(args.loop), x)
    with Staged() as staged:
        if args.npz:
            tmp = staged.temp(args.npz)
            with open(tmp, "wb") as fh:
                lin.to_npz(fh)
        if args.bode:
            _bode(lin, staged.temp(args.bode), args.bode, title=_title(args, lin))
        if args.step:
            _step(diagram, lin, args, x, t, staged.temp(args.step))
        written = staged.commit()
    if not args.quiet:
        for path in written:
            say(f"wrote {path}")
    return EXIT_OK


def _title(args, lin):
    if args.loop:
        return f"loop transfer function at {args.loop}"
    return f"{', '.join(lin.input_names)} -> {', '.join(lin.output_names)}"


def _report(file, lin, t, loop, x):
    n, m, p = lin.n_states, lin.n_inputs, lin.n_outputs
    where = "the equilibrium" if x is not None else "the initial states"
    say(f"{file}: linearized at t = {t:g} s, {where}"
        + (" (loop transfer function L = -G)" if loop else ""))
    say(f"inputs: {', '.join(lin.input_names) or 'none'}")
    say(f"outputs: {', '.join(lin.output_names) or 'none'}")
    say(f"A: {n} x {n}, B: {n} x {m}, C: {p} x {n}, D: {p} x {m}")
    if n:
        shown = ", ".join(lin.state_names[:12]) + (", ..." if n > 12 else "")
        say(f"states: {shown}")
    say(f"poles ({n}): {_list(lin.poles())}")
    if m == p and m:
        z = lin.zeros()
        say(f"zeros ({len(z)}): {_list(z)}")
    else:
        say(f"zeros: not computed for a non-square system ({m} inputs, {p} outputs)")
    if m and p:
        with np.errstate(all="ignore"):
            g = lin.dc_gain()
        rows = ["[" + ", ".join(f"{v:.6g}" for v in row) + "]" for row in g]
        say(f"DC gain: {rows[0] if p == 1 else '[' + ', '.join(rows) + ']'}")
    unstable = [z for z in lin.poles() if z.real > 1e-9]
    if unstable:
        say(f"unstable poles: {len(unstable)}")


def _grid(lin):
    poles = [abs(p) for p in lin.poles() if abs(p) > 0]
    zeros = [abs(z) for z in lin.zeros() if abs(z) > 0] if lin.n_inputs == lin.n_outputs else []
    marks = poles + zeros or [1.0]
    lo = max(min(marks) / 100.0, 1e-4)
    hi = min(max(marks) * 100.0, 1e6)
    return np.logspace(np.log10(lo), np.log10(hi), 1500)


def _bode(lin, tmp, final, title):
    from matplotlib.figure import Figure

    w = _grid(lin)
    g = lin.frequency_response(w)[0, 0]
    gm, pm, wg, wp = lin.margins()
    fig = Figure(figsize=(8, 6.5))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    mag_db = 20 * np.log10(np.maximum(np.abs(g), 1e-300))
    phase = np.degrees(np.unwrap(np.angle(g)))
    ax1.semilogx(w, mag_db)
    ax1.axhline(0.0, color="0.6", lw=0.8)
    ax2.semilogx(w, phase)
    for ref in (-180.0, 180.0):
        if phase.min() <= ref <= phase.max():
            ax2.axhline(ref, color="0.6", lw=0.8)
    notes = []
    if math.isfinite(wg) and math.isfinite(gm):
        ax1.axvline(wg, color="C3", ls="--", lw=0.8)
        ax1.plot([wg, wg], [0.0, -20 * math.log10(gm)], color="C3", lw=2)
        notes.append(f"gain margin {20 * math.log10(gm):.3g} dB at {wg:.3g} rad/s")
    else:
        notes.append("gain margin: infinite")
    if math.isfinite(wp) and math.isfinite(pm):
        ax2.axvline(wp, color="C2", ls="--", lw=0.8)
        ph_at = np.interp(wp, w, phase)
        ax2.plot([wp, wp], [ph_at, ph_at - pm], color="C2", lw=2)
        notes.append(f"phase margin {pm:.3g} deg at {wp:.3g} rad/s")
    else:
        notes.append("phase margin: infinite")
    ax1.set_ylabel("magnitude, dB")
    ax2.set_ylabel("phase, deg")
    ax2.set_xlabel("frequency, rad/s")
    ax1.set_title(title + "\n" + "; ".join(notes), fontsize=9)
    for ax in (ax1, ax2):
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(tmp, format=_fmt_of(final))
    say(f"margins: {'; '.join(notes)}")


def _fmt_of(path):
    ext = path.rsplit(".", 1)[-1].lower() if "." in path else "png"
    from .plot import FORMATS
    if ext not in FORMATS:
        raise UsageError(f"{path}: unknown figure format .{ext} (use "
                         f"{', '.join('.' + f for f in FORMATS)})")
    return ext


def _step(diagram, lin, args, x, t, tmp):
    from matplotlib.figure import Figure

    from blocksim.linearize import step_deviation

    fmt = _fmt_of(args.step)
    t_final = args.t_final
    if t_final is None:
        slow = [abs(p.real) for p in lin.poles() if abs(p.real) > 1e-9]
        t_final = min(max(7.0 / min(slow), 1e-3), 1e4) if slow else 10.0
    opts = {}
    sim = diagram.simulation
    if sim.get("solver") in ("euler", "heun", "rk4"):
        opts = {"solver": sim["solver"], "dt": sim.get("dt")}
    else:
        opts = {"solver": "RK45", "rtol": 1e-8, "atol": 1e-10}
    tt, dy = step_deviation(diagram, args.input[0], args.output[0],
                            size=args.step_size, t_final=t + t_final, t=t, x=x,
                            openings=args.open, **opts)
    ylin = args.step_size * lin.step_response(tt)[:, 0, 0]
    fig = Figure(figsize=(8, 4.5))
    ax = fig.subplots()
    ax.plot(tt, dy[:, 0], label="nonlinear simulation (deviation)")
    ax.plot(tt, ylin, "--", label="linear model")
    ax.set_xlabel(f"time after t = {t:g} s, s")
    ax.set_ylabel(f"{lin.output_names[0]} deviation")
    ax.set_title(f"step of {args.step_size:g} at {lin.input_names[0]}", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(tmp, format=fmt)
    err = float(np.max(np.abs(dy[:, 0] - ylin))) if tt.size else 0.0
    say(f"step: max |nonlinear - linear| = {err:.3g} over {t_final:g} s")
