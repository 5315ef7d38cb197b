"""Regenerate docs/robustness.md: the paper's designs studied over many runs (ensembles).

    python docs/make_robustness.py             # everything (about 15-25 minutes on 2 cores)
    python docs/make_robustness.py --quick     # a few runs per study, to try the script

Three studies, each one `blocksim.simulate_ensemble` call (the same as a
`blocksim sweep` command, printed in the page):

(a) Rohrs' example (diagrams/rohrs.yaml): tracking error against the plant
    parameter theta (the true pole is -(3 + theta); the controller assumes
    theta_hat = 0), over a range wide enough to see where tracking stops.
(b) Example 6 (diagrams/nonlinear.yaml): tracking error against the input
    delay tau, from 0 until tracking fails.
(c) The two-cart benchmark (diagrams/two_cart.yaml, case 2, noise P = 1): RMS
    tracking error over 200 noise seeds for each saturation level a in
    {1, 2, 5, 10, 50}, as box plots; with zero-crossing location off (the
    location's cost grows with the crossings of a whole batch), and a check on
    20 seeds per level that location on gives the same RMS.

The error is measured as the ensembles' metrics do: RMS and max of r - y over
the last quarter of the 60 s run. A run "tracks" when that RMS is below
TRACKS (a tenth of the reference's amplitude 0.5). Writes the figures to
docs/figures/robustness_*.png and the page between the markers.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

import blocksim  # noqa: E402

DIAGRAMS = os.path.join(ROOT, "diagrams")
FIGURES = os.path.join(HERE, "figures")
PAGE = os.path.join(HERE, "robustness.md")
BEGIN, END = "<!-- BEGIN GENERATED -->", "<!-- END GENERATED -->"
TRACKS = 0.05
DPI = 80


def figure(rows=1, height=3.0):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, height * rows), dpi=DPI)
    return fig, fig.subplots(rows, 1, squeeze=False)[:, 0]


def save(fig, name):
    path = os.path.join(FIGURES, name)
    fig.tight_layout()
    fig.savefig(path)
    return f"figures/{name}"


def envelope(ax, res, name, label):
    lo, mid, hi = res.envelope(name)
    ax.fill_between(res.t, lo, hi, alpha=0.3, linewidth=0, label=f"{label}: 5-95 %")
    ax.plot(res.t, mid, linewidth=1.2, label=f"{label}: median")


def rms_panel(ax, values, res, xlabel):
    """The tracking error of every completed run against the varied value."""
    ax.semilogy(values, np.where(res.ok, res.metrics()["rms_error"], np.nan), "o-")
    ax.axhline(TRACKS, color="0.5", linestyle="--", linewidth=1)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("RMS(r - y), last 15 s")
    ax.grid(True, alpha=0.3)


def sweep_table(values, name, res, unit=""):
    m = res.metrics()
    lines = [f"| {name}{unit} | RMS(r - y), last quarter | max abs(r - y) | events | status |",
             "| ---: | ---: | ---: | ---: | --- |"]
    for i, v in enumerate(values):
        ok = res.ok[i]
        rms = f"{m['rms_error'][i]:.3g}" if ok else "-"
        mx = f"{m['max_error'][i]:.3g}" if ok else "-"
        status = ("tracks" if ok and m["rms_error"][i] < TRACKS else
                  "does not track" if ok else res.status[i][:70])
        lines.append(f"| {v:g} | {rms} | {mx} | {res.events[i]} | {status} |")
    return lines


def boundary(values, res):
    """The least and the largest value whose run tracks (None, None if none does)."""
    m = res.metrics()["rms_error"]
    good = [v for v, ok, e in zip(values, res.ok, m) if ok and e < TRACKS]
    return (min(good), max(good)) if good else (None, None)


def study_rohrs(args, out):
    values = np.round(np.linspace(-4.0, 12.0, 5 if args.quick else 33), 6)
    runs = blocksim.grid(theta=values)
    t = time.perf_counter()
    res = blocksim.simulate_ensemble(os.path.join(DIAGRAMS, "rohrs.yaml"), runs,
                                     output_interval=0.05)
    wall = time.perf_counter() - t
    lo, hi = boundary(values, res)
    fig, (a1, a2) = figure(2)
    rms_panel(a1, values, res, "theta")
    envelope(a2, res, "y", "y")
    a2.plot(res.t, res["r"][0], "k--", linewidth=1, label="r")
    a2.set_xlabel("t [s]")
    a2.legend(fontsize="small")
    a2.grid(True, alpha=0.3)
    fig_path = save(fig, "robustness_rohrs.png")
    out += ["## (a) Rohrs' example against theta", "",
            "```sh", f"blocksim sweep diagrams/rohrs.yaml --vary theta={values[0]:g}:"
            f"{values[-1]:g}:{len(values)} --output-interval 0.05 -o rohrs.csv --plot rohrs.png",
            "```", "",
            f"{len(runs)} runs (rk4, dt = 1e-3, 60 s), {res.stats['batches']} batch(es), "
            f"{wall:.0f} s wall. The plant's pole is -(3 + theta); the controller keeps "
            "theta_hat = 0. "
            + (f"The design tracks (RMS below {TRACKS}) for theta from {lo:g} to {hi:g} on "
               "this grid." if lo is not None else "No run tracks on this grid."), "",
            f"![Rohrs against theta]({fig_path})", ""]
    out += sweep_table(values, "theta", res) + [""]


def study_delay(args, out):
    values = np.round(np.linspace(0.0, 0.6, 4 if args.quick else 13), 6)
    runs = blocksim.grid(tau=values)
    t = time.perf_counter()
    res = blocksim.simulate_ensemble(os.path.join(DIAGRAMS, "nonlinear.yaml"), runs,
                                     output_interval=0.05)
    wall = time.perf_counter() - t
    lo, hi = boundary(values, res)
    m = res.metrics()
    fails = [v for v, ok, e in zip(values, res.ok, m["rms_error"])
             if not ok or e >= TRACKS]
    fig, (a1, a2) = figure(2)
    rms_panel(a1, values, res, "input delay tau [s]")
    for i in range(len(values)):
        if res.ok[i]:
            a2.plot(res.t, res["y"][i], linewidth=0.8, label=f"tau = {values[i]:g}")
    a2.plot(res.t, res["r"][0], "k--", linewidth=1, label="r")
    a2.set_xlabel("t [s]")
    a2.set_ylim(-1, 2)
    a2.legend(fontsize="x-small", ncol=4)
    a2.grid(True, alpha=0.3)
    fig_path = save(fig, "robustness_delay.png")
    first_fail = min(fails) if fails else None
    out += ["## (b) Example 6 against the input delay", "",
            "```sh", f"blocksim sweep diagrams/nonlinear.yaml --vary tau={values[0]:g}:"
            f"{values[-1]:g}:{len(values)} --output-interval 0.05 -o delay.csv", "```", "",
            f"{len(runs)} runs, {wall:.0f} s wall (each delay is its own Delay block, so these "
            "runs are called one by one inside the batch). "
            + (f"The design tracks up to tau = {hi:g} s on this grid"
               + (f"; from tau = {first_fail:g} s it does not." if first_fail is not None
                  else ".") if lo is not None else "No run tracks on this grid."), "",
            f"![Example 6 against tau]({fig_path})", ""]
    out += sweep_table(values, "tau", res, " [s]") + [""]


def study_noise(args, out):
    levels = [1, 2, 5, 10, 50]
    n_seeds = 8 if args.quick else 200
    n_check = 3 if args.quick else 20
    path = os.path.join(DIAGRAMS, "two_cart.yaml")
    runs = blocksim.grid(a=levels, seed=list(range(1, n_seeds + 1)))
    t = time.perf_counter()
    res = blocksim.simulate_ensemble(path, runs, output_interval=0.1, signals=["r", "y"],
                                     zero_crossings=False)
    wall = time.perf_counter() - t
    rms = res.metrics()["rms_error"].reshape(len(levels), n_seeds)
    check_runs = blocksim.grid(a=levels, seed=list(range(1, n_check + 1)))
    t = time.perf_counter()
    on = blocksim.simulate_ensemble(path, check_runs, output_interval=0.1, signals=["r", "y"])
    wall_on = time.perf_counter() - t
    rms_on = on.metrics()["rms_error"].reshape(len(levels), n_check)
    diff = np.max(np.abs(rms_on - rms[:, :n_check]) / rms_on)
    fig, (ax,) = figure(1, 3.6)
    ax.boxplot([r[np.isfinite(r)] for r in rms])
    ax.set_xticks(range(1, len(levels) + 1), [str(a) for a in levels])
    ax.set_yscale("log")
    ax.axhline(TRACKS, color="0.5", linestyle="--", linewidth=1)
    ax.set_xlabel("saturation level a")
    ax.set_ylabel(f"RMS(r - y), last 15 s ({n_seeds} seeds)")
    ax.grid(True, alpha=0.3)
    fig_path = save(fig, "robustness_noise.png")
    out += ["## (c) The two-cart benchmark: noise seeds and saturation levels", "",
            "```sh", f"blocksim sweep diagrams/two_cart.yaml --vary a=1,2,5,10,50 "
            f"--vary seed=1..{n_seeds} --no-zero-crossings --output-interval 0.1 "
            "--signals r,y -o cart.csv", "```", "",
            f"{len(runs)} runs (case 2, noise power 1, rk4, dt = 1e-3, 60 s), "
            f"{res.stats['batches']} batch(es), {wall:.0f} s wall, zero-crossing location off "
            "(the saturation switches at the first step past its limit: first order there; "
            f"every run says so). Check: {len(check_runs)} of these runs again with location "
            f"on ({wall_on:.0f} s): the RMS errors differ by at most {diff * 100:.2g} %.", "",
            f"![RMS tracking error against a]({fig_path})", "",
            "| a | median RMS | 5 % | 95 % | runs tracking (RMS < "
            f"{TRACKS}) |", "| ---: | ---: | ---: | ---: | ---: |"]
    for a, r in zip(levels, rms):
        r = r[np.isfinite(r)]
        out.append(f"| {a} | {np.median(r):.3g} | {np.percentile(r, 5):.3g} | "
                   f"{np.percentile(r, 95):.3g} | {int(np.sum(r < TRACKS))} of {r.size} |")
    out.append("")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a few runs per study")
    ap.add_argument("--only", action="append", choices=["rohrs", "delay", "noise"])
    args = ap.parse_args()
    os.environ.setdefault("MPLBACKEND", "Agg")
    os.makedirs(FIGURES, exist_ok=True)
    out = [f"Generated by `python docs/make_robustness.py` on {time.strftime('%Y-%m-%d')} "
           f"(2-core machine){' with --quick' if args.quick else ''}.", ""]
    studies = {"rohrs": study_rohrs, "delay": study_delay, "noise": study_noise}
    for name in args.only or list(studies):
        t = time.perf_counter()
        studies[name](args, out)
        print(f"{name}: {time.perf_counter() - t:.0f} s", flush=True)
    with open(PAGE, encoding="utf-8") as f:
        text = f.read()
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    with open(PAGE, "w", encoding="utf-8") as f:
        f.write(head + BEGIN + "\n" + "\n".join(out) + "\n" + END + tail)
    print("\n".join(out))


if __name__ == "__main__":
    main()
