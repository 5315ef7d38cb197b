"""The back ends side by side (issue 13): interpreted, python, numba, and the yardsticks.

    python bench/backends.py                 # the three paper designs, rk4 dt = 1e-3, 60 s
    python bench/backends.py --t-final 10    # shorter
    python bench/backends.py --cold          # numba compile timed from an empty cache

For each paper design (diagrams/*.yaml, default case) in one run:

* blocksim ``simulate(plan, backend=...)`` for interpreted, python and numba
  (the plan compiled once; best of --repeat runs; numba's first call, which
  compiles or loads the cache, timed separately);
* the hand-written yardsticks of the same equations: the Python loop of
  bench/paper_monolithic.py and, when numba is installed, the numba loop of
  bench/paper_numba.py, each timed by its own ``wall_time`` (the integration loop
  with its logging; blocksim's time is the whole ``simulate`` call);
* the ratios asked by issue 13: python / hand-written Python (target <= 1.5),
  numba / hand-written numba (target <= 2), and max |dy| between back ends.

Then the adaptive RHS: the cost of one RHS call as scipy makes it (``ctx.rhs(t, y)``)
for the python and numba back ends against a hand-written numba RHS of Rohrs'
loop called the same way (target <= 2x), and the whole-process time of a cached
``blocksim run diagrams/nonlinear.yaml --backend numba`` (target <= 1.0 s).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
sys.path.insert(0, ROOT)

import blocksim  # noqa: E402
import paper_monolithic as mono  # noqa: E402
from blocksim.compile import backends  # noqa: E402

DESIGNS = {"rohrs": mono.simulate_rohrs, "nonlinear": mono.simulate_nonlinear,
           "two_cart": mono.simulate_two_cart}


def best(fn, repeat, own=False):
    """Best wall time of ``repeat`` calls; ``own``: the yardstick's own ``wall_time``
    (its integration loop, without building its tables and log arrays)."""
    times = []
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(out["wall_time"] if own else time.perf_counter() - t)
    return min(times), out


def numba_yardstick(name, t_final):
    """The hand-written numba loop of bench/paper_numba.py (None if absent)."""
    try:
        import paper_numba
    except Exception as exc:   # not written yet, or numba missing
        return None, f"no numba yardstick ({type(exc).__name__}: {exc})"
    fn = getattr(paper_numba, {"two_cart": "two_cart"}.get(name, name), None)
    if fn is None:
        return None, "no numba yardstick for this design"
    return (lambda: fn(t_final=t_final)), None


def design(name, t_final, repeat):
    path = os.path.join(ROOT, "diagrams", f"{name}.yaml")
    plan = blocksim.compile_diagram(blocksim.load(path))
    opts = dict(solver="rk4", dt=1e-3, t_final=t_final)
    rows, results = [], {}
    for b in ("interpreted", "python", "numba"):
        if b == "numba" and not backends.numba_available():
            rows.append((b, None, None, "numba not installed"))
            continue
        t = time.perf_counter()
        res = blocksim.simulate(plan, backend=b, **opts)
        first = time.perf_counter() - t
        ran = res.stats["backend"]
        run, res = best(lambda: blocksim.simulate(plan, backend=b, **opts), repeat)
        results[b] = res
        rows.append((b, first, run, f"ran {ran}" + ("" if ran == b else
                                                   f" ({'; '.join(res.stats['warnings'])})")))
    hand_py, _ = best(lambda: DESIGNS[name](t_final=t_final), repeat, own=True)
    rows.append(("hand-written Python", None, hand_py, "bench/paper_monolithic.py"))
    fn, why = numba_yardstick(name, t_final)
    hand_nb = None
    if fn is not None:
        t = time.perf_counter()
        fn()
        first = time.perf_counter() - t
        hand_nb, _ = best(fn, repeat, own=True)
        rows.append(("hand-written numba", first, hand_nb, "bench/paper_numba.py"))
    else:
        rows.append(("hand-written numba", None, None, why))
    ref = results["interpreted"]
    diffs = {}
    for b, r in results.items():
        diffs[b] = max(float(np.max(np.abs(np.asarray(r.signals[k]) - np.asarray(
            ref.signals[k])))) for k in ref.signals)
    return rows, hand_py, hand_nb, diffs


def rhs_cost(n_calls=20000):
    """One adaptive RHS call (ctx.rhs) against a hand-written numba RHS of Rohrs' loop."""
    import numba

    d = blocksim.load(os.path.join(ROOT, "diagrams", "rohrs.yaml"))
    plan = blocksim.compile_diagram(d)
    out = []
    for b in ("python", "numba"):
        ctx, _ = backends.new_context(plan, 0.0, False, [b], None)
        y = plan.x0.copy()
        ctx.rhs(0.0, y)
        t = time.perf_counter()
        for i in range(n_calls):
            ctx.rhs(1e-3 * i, y)
        out.append((b, (time.perf_counter() - t) / n_calls))

    @numba.njit
    def hand(t, s, dx):     # the Rohrs RHS of paper_monolithic, theta = -2, a = 1
        x, h1, h2, z, xn, xp, wd, wu = s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7]
        d_new = x - xn
        dd = (d_new - wd) / 0.1
        u_p = 0.5 * (2.0 * xp + 0.5 - d_new - dd)
        du = (u_p - wu) / 0.1
        v = 2.0 * du + u_p
        sv = 1.0 if v > 1.0 else (-1.0 if v < -1.0 else v)
        dx[0] = -x + 2.0 * h1
        dx[1] = h2
        dx[2] = -229.0 * h1 - 30.0 * h2 + 229.0 * z
        dx[3] = -0.5 * z + 0.5 * sv
        dx[4] = -3.0 * xn + 2.0 * z
        dx[5] = -3.0 * xp + 2.0 * u_p
        dx[6] = dd
        dx[7] = du
        return dx

    s = plan.x0.copy()
    dx = np.zeros(8)

    def call(t, s):         # as scipy calls it: a Python function of (t, y)
        return hand(t, s, dx)

    call(0.0, s)
    t = time.perf_counter()
    for i in range(n_calls):
        call(1e-3 * i, s)
    out.append(("hand-written numba", (time.perf_counter() - t) / n_calls))
    return out


def cached_process():
    """Whole-process seconds of a cached ``blocksim run nonlinear.yaml --backend numba``."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "blocksim", "run",
               os.path.join(ROOT, "diagrams", "nonlinear.yaml"), "--backend", "numba",
               "-o", os.path.join(tmp, "y.csv"), "--quiet"]
        subprocess.run(cmd, check=True, capture_output=True)        # fills the cache
        times = []
        for _ in range(3):
            t = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            times.append(time.perf_counter() - t)
    return min(times)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--t-final", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cold", action="store_true",
                    help="time numba's compile from an empty cache (BLOCKSIM_CACHE)")
    args = ap.parse_args(argv)
    if args.cold:
        os.environ["BLOCKSIM_CACHE"] = tempfile.mkdtemp(prefix="blocksim-cold-")
    print(f"# back ends, rk4 dt = 1e-3, t_final = {args.t_final:g} s, best of {args.repeat}")
    print(f"  loadavg {' '.join(f'{v:.2f}' for v in os.getloadavg())} (nproc "
          f"{os.cpu_count()}); numba {'yes' if backends.numba_available() else 'no'}; "
          f"cache {backends.cache_dir()}")
    for name in DESIGNS:
        rows, hand_py, hand_nb, diffs = design(name, args.t_final, args.repeat)
        print(f"\n## {name}")
        print(f"  {'who':<22} {'first s':>9} {'run s':>9}  note")
        runs = {}
        for who, first, run, note in rows:
            runs[who] = run
            f = "-" if first is None else f"{first:9.4f}"
            r = "-" if run is None else f"{run:9.4f}"
            print(f"  {who:<22} {f:>9} {r:>9}  {note}")
        if runs.get("python") is not None:
            print(f"  python / hand-written Python = {runs['python'] / hand_py:.2f} "
                  f"(target <= 1.5); interpreted / python = "
                  f"{runs['interpreted'] / runs['python']:.2f}")
        if runs.get("numba") is not None and hand_nb is not None:
            print(f"  numba / hand-written numba = {runs['numba'] / hand_nb:.2f} (target <= 2)")
        print("  max |dy| against interpreted: " + ", ".join(f"{b} {v:.1e}"
                                                          for b, v in diffs.items()))
    if backends.numba_available():
        print("\n## adaptive RHS, one call as scipy makes it (Rohrs)")
        costs = rhs_cost()
        hand = costs[-1][1]
        for who, c in costs:
            print(f"  {who:<22} {c * 1e6:8.2f} us   ratio to hand-written numba "
                  f"{c / hand:.2f} (target <= 2 for numba)")
        print(f"\n## cached whole process: blocksim run diagrams/nonlinear.yaml --backend numba"
              f"\n  {cached_process():.3f} s (target <= 1.0)")
    print(f"\n  loadavg at the end {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
