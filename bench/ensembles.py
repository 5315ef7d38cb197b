"""Ensembles (issue 12): batched runs against one run, a Python loop, PathSim and Dask.

    python bench/ensembles.py                      # the issue's sizes (~30-60 min here)
    python bench/ensembles.py --runs 200 --t-final 20   # smaller
    python bench/ensembles.py --only rohrs --only cart  # sections: rohrs, cart, alone, dask, peers, blocks

Sections, all ratios measured side by side in this run:

rohrs  101 runs of diagrams/rohrs.yaml over theta in [-3, 0] (rk4, dt = 1e-3, 60 s,
       logging at 0.1 s) against ONE run of the same file (load + compile + simulate,
       the work the ensemble does per run; best of 3). Target: <= 5x one run.
cart   1000 runs of diagrams/two_cart.yaml with noise seeds 1..1000 (same solver,
       logging at 0.1 s) against one run interpreted (also said: against one run on
       the python back end). Target: <= 20x one run. Measured with zero-crossing
       location on (the file's default) and off; the row says which mode ran (batched,
       or each run alone on numba).
alone  the cart sweep with location on, every run alone on the numba back end
       (backend="numba": each run its own steps and crossings), in this process and
       on 2 Dask workers, against one run interpreted and one run on numba (cached).
       --alone-runs (default 200: the time per run does not depend on M here).
dask   the cart sweep (location off) on a local Dask cluster of 1 and of 2 worker
       processes, with the same two tasks (batch_size: half the runs), then with the
       defaults (the row says which mode and back end ran). Target: 2 workers >= 1.6x
       faster than 1.
peers  a plain Python loop over blocksim.simulate and PathSim looping the same design
       (bench/pathsim_paper.py), each timed over --loop-runs runs and scaled to the
       ensemble's size (said in the table).
blocks --block-runs runs (default 50) of shipped examples whose blocks have modes or
       memory (thermostat: Relay; rate_limiter: RateLimiter; discrete_pi_zoh:
       ZeroOrderHold and DiscreteTransferFunction), interpreted, rk4, location off,
       their batched forms against the same batch with those blocks called run by
       run (the form they had before they were batched), alternated, best of 2.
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
sys.path.insert(0, HERE)

import blocksim  # noqa: E402

ROWS = []


def row(status, what, target, measured):
    ROWS.append((status, what, target, measured))
    print(f"  {status:8s} {what:58s} {target:22s} {measured}", flush=True)


def one_run(path, params, repeat=3, **opts):
    """Best of ``repeat``: load + compile + simulate of one parameter set."""
    best = None
    for _ in range(repeat):
        t = time.perf_counter()
        res = blocksim.simulate(blocksim.load(path, overrides=params), **opts)
        dt = time.perf_counter() - t
        best = dt if best is None else min(best, dt)
    return best, res


def ensemble(path, runs, **opts):
    t = time.perf_counter()
    res = blocksim.simulate_ensemble(path, runs, **opts)
    return time.perf_counter() - t, res


def section_rohrs(args):
    path = os.path.join(ROOT, "diagrams", "rohrs.yaml")
    opts = dict(t_final=args.t_final, output_interval=0.1)
    runs = blocksim.grid(theta=np.linspace(-3.0, 0.0, args.rohrs_runs))
    # one run on the reference engine (numba's one run, cached, takes milliseconds:
    # the ratio would then count numba's speed-up of one run against the ensemble)
    t1, r1 = one_run(path, runs[0], backend="interpreted", **opts)
    for backend in ("interpreted", "auto"):
        te, re_ = ensemble(path, runs, backend=backend, **opts)
        _rohrs_row(runs, te, t1, re_, r1)


def _rohrs_row(runs, te, t1, re_, r1):
    dev = float(np.max(np.abs(re_["y"][0] - r1["y"])))
    ratio = te / t1
    row("MET" if ratio <= 5 else "NOT MET",
        f"Rohrs {len(runs)} runs over theta vs one interpreted run",
        "<= 5x", f"{ratio:.2f}x ({te:.2f} s vs {t1:.2f} s; {re_.stats['mode']}, "
        f"{re_.stats['backend']}, {re_.stats['batches']} batches, "
        f"{re_.stats['steps']} steps; run 0 vs alone {dev:.1e})")


def cart_runs(args):
    return blocksim.grid(seed=list(range(1, args.cart_runs + 1)))


def section_cart(args):
    path = os.path.join(ROOT, "diagrams", "two_cart.yaml")
    for zc in (True, False):
        n = args.cart_runs_located if zc and args.cart_runs_located else args.cart_runs
        tf = args.t_final_located if zc and args.t_final_located else args.t_final
        runs = blocksim.grid(seed=list(range(1, n + 1)))
        opts = dict(t_final=tf, output_interval=0.1, signals=["r", "y"],
                    zero_crossings=zc)
        single = {k: v for k, v in opts.items() if k != "signals"}
        # one run interpreted (the engine the batches use; what "auto" ran for one run
        # when the issue was filed), and on the python back end (auto's choice for one
        # run too short to pay for numba's compiling, when numba has not cached it)
        t1, r1 = one_run(path, runs[0], backend="interpreted", **single)
        t_py, _ = one_run(path, runs[0], backend="python", **single)
        te, re_ = ensemble(path, runs, **opts)
        dev = float(np.max(np.abs(re_["y"][0] - r1["y"])))
        ratio = te / t1
        label = "location on" if zc else "location off"
        row("MET" if ratio <= 20 else "NOT MET",
            f"two-cart {len(runs)} seeds, {tf:g} s, vs one interpreted run ({label})", "<= 20x",
            f"{ratio:.2f}x ({te:.1f} s vs {t1:.2f} s; {te / t_py:.1f}x one python run, "
            f"{t_py:.2f} s; {re_.stats['mode']}, "
            f"{re_.stats['backend']}, {re_.stats['batches']} batches, "
            f"{re_.stats['steps']} steps; run 0 vs alone {dev:.1e})")


def section_alone(args):
    path = os.path.join(ROOT, "diagrams", "two_cart.yaml")
    runs = blocksim.grid(seed=list(range(1, args.alone_runs + 1)))
    opts = dict(t_final=args.t_final, output_interval=0.1, signals=["r", "y"])
    single = {k: v for k, v in opts.items() if k != "signals"}
    blocksim.simulate(blocksim.load(path), backend="numba", t_final=1.0)   # compiled, cached
    t_int, _ = one_run(path, runs[0], repeat=1, backend="interpreted", **single)
    t_nb, r_nb = one_run(path, runs[0], backend="numba", **single)
    for workers in (None, 2):
        te, re_ = ensemble(path, runs, backend="numba", workers=workers, **opts)
        dev = float(np.max(np.abs(re_["y"][0] - r_nb["y"])))
        where = "this process" if workers is None else f"{workers} Dask workers"
        per = te / len(runs)
        scaled = per * 1000
        row("MET" if scaled <= 20 * t_int else "NOT MET",
            f"two-cart {len(runs)} seeds, location on, each alone on numba, {where}",
            "<= 20x one run (1000)",
            f"{per * 1e3:.0f} ms per run: 1000 runs {scaled:.0f} s = {scaled / t_int:.1f}x one "
            f"interpreted run ({t_int:.2f} s), {scaled / t_nb:.0f}x one numba run "
            f"({t_nb:.2f} s); run 0 vs alone {dev:.1e}; {int(re_.events.mean())} events "
            "per run")


def section_dask(args):
    path = os.path.join(ROOT, "diagrams", "two_cart.yaml")
    runs = cart_runs(args)
    opts = dict(t_final=args.t_final, output_interval=0.1, signals=["r", "y"],
                zero_crossings=False)
    # the same batches on 1 and 2 workers (scale-out), then each with its defaults
    half = (len(runs) + 1) // 2
    for label, kw in (("same 2 batches", {"batch_size": half}), ("defaults", {})):
        times = {}
        for w in (1, 2):
            times[w], res = ensemble(path, runs, workers=w, **kw, **opts)
        speed = times[1] / times[2]
        row("MET" if speed >= 1.6 else "NOT MET",
            f"two-cart {len(runs)} runs, 2 Dask workers vs 1 ({label})", ">= 1.6x faster",
            f"{speed:.2f}x ({times[2]:.1f} s vs {times[1]:.1f} s, cluster start included; "
            f"{res.stats['mode']}, {res.stats['backend']})")


def section_peers(args):
    path = os.path.join(ROOT, "diagrams", "two_cart.yaml")
    runs = cart_runs(args)
    k = min(args.loop_runs, len(runs))
    opts = dict(t_final=args.t_final, output_interval=0.1, zero_crossings=False)
    t = time.perf_counter()
    for p in runs[:k]:
        blocksim.simulate(blocksim.load(path, overrides=p), **opts)
    loop = (time.perf_counter() - t) / k * len(runs)
    te, _ = ensemble(path, runs, signals=["r", "y"], **opts)
    row("info", f"two-cart {len(runs)} runs: Python loop over simulate / ensemble",
        "info", f"{loop / te:.1f}x ({loop:.1f} s, from {k} runs, vs {te:.1f} s)")
    try:
        import pathsim  # noqa: F401
        import pathsim_paper
    except Exception as exc:  # noqa: BLE001 - the peer is optional
        row("skipped", "PathSim loop", "info", f"({type(exc).__name__}: {exc})")
        return
    kp = max(1, min(2, k))
    t = time.perf_counter()
    for seed in range(1, kp + 1):
        pathsim_paper.run_design(pathsim_paper.build_twocart, case=2, seed=seed,
                                 t_end=args.t_final)
    ps = (time.perf_counter() - t) / kp * len(runs)
    row("info", f"two-cart {len(runs)} runs: PathSim loop / ensemble", "info",
        f"{ps / te:.1f}x ({ps:.0f} s, from {kp} runs, vs {te:.1f} s)")


#: Shipped examples with blocks that have modes or memory: (file, varied parameter and
#: its range, the block types, rk4's step).
BLOCK_SWEEPS = [("thermostat", "H", (3.0, 8.0), ("Relay",), 1e-3),
                ("rate_limiter", "rise", (0.5, 2.0), ("RateLimiter",), 1e-3),
                ("discrete_pi_zoh", "Kp", (5.0, 15.0),
                 ("ZeroOrderHold", "DiscreteTransferFunction"), 1e-3)]


def section_blocks(args):
    from blocksim.blocks.base import Block, block_types

    for name, param, (lo, hi), types, dt in BLOCK_SWEEPS:
        path = os.path.join(ROOT, "diagrams", "examples", f"{name}.yaml")
        runs = blocksim.grid(**{param: np.linspace(lo, hi, args.block_runs)})
        opts = dict(backend="interpreted", solver="rk4", dt=dt, zero_crossings=False)
        times, results = {"batched": [], "run by run": []}, {}
        for _ in range(2):
            for mode in ("batched", "run by run"):
                if mode == "run by run":
                    for t in types:
                        block_types()[t].batch_compatible = lambda self, runs: False
                te, results[mode] = ensemble(path, runs, **opts)
                for t in types:
                    block_types()[t].batch_compatible = Block.batch_compatible
                times[mode].append(te)
        b, lo_ = min(times["batched"]), min(times["run by run"])
        dev = max(float(np.max(np.abs(results["batched"][k] - results["run by run"][k])))
                  for k in results["batched"].signals)
        row("INFO", f"{name}: {len(runs)} runs over {param}, {'/'.join(types)} batched",
            "faster than run by run", f"{lo_ / b:.2f}x ({b:.2f} s against {lo_:.2f} s; "
            f"the two differ by {dev:.1e})")


SECTIONS = {"rohrs": section_rohrs, "cart": section_cart, "alone": section_alone,
            "dask": section_dask, "peers": section_peers, "blocks": section_blocks}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", action="append", choices=sorted(SECTIONS))
    ap.add_argument("--t-final", type=float, default=60.0)
    ap.add_argument("--rohrs-runs", type=int, default=101)
    ap.add_argument("--cart-runs", type=int, default=1000)
    ap.add_argument("--loop-runs", type=int, default=5)
    ap.add_argument("--alone-runs", type=int, default=200)
    ap.add_argument("--block-runs", type=int, default=50)
    ap.add_argument("--cart-runs-located", type=int,
                    help="runs of the location-on cart sweep (default --cart-runs)")
    ap.add_argument("--t-final-located", type=float,
                    help="horizon of the location-on cart sweep (default --t-final)")
    args = ap.parse_args()
    print(f"== ensembles: {time.strftime('%Y-%m-%d %H:%M')}, nproc {os.cpu_count()}, "
          f"load {os.getloadavg()[0]:.2f}, t_final {args.t_final} s ==", flush=True)
    for name in args.only or list(SECTIONS):
        SECTIONS[name](args)
    print(f"== done, load {os.getloadavg()[0]:.2f} ==")


if __name__ == "__main__":
    main()
