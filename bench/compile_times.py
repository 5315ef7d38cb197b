"""numba's first compile of each plan, in CPU seconds, from an empty plan cache.

    python bench/compile_times.py                      # this tree: rohrs, nonlinear, two_cart
    python bench/compile_times.py --cold-pieces        # also the loop's pieces (loop_kernels)
    python bench/compile_times.py --root /tmp/old      # another checkout, e.g. a git worktree

Each diagram runs once on the numba back end (rk4, dt = 1e-3, 60 s) in one new
process with an empty ``$BLOCKSIM_CACHE``; the time is the process's CPU time of
that ``simulate`` call (compiling is single-threaded: CPU time is less noisy than
wall time on a shared machine). The first diagram also pays numba's start-up
(its typing registries, about 1 s) and, with ``--cold-pieces``, the compile of
the loop's plan-independent pieces (``blocksim/compile/loop_kernels.py``, cached
beside the package afterwards). To compare two versions, alternate runs of both
(``--root``) in one session: this machine's speed drifts by up to 2x over minutes.
"""

from __future__ import annotations

import argparse
import glob
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))

_CHILD = r"""
import os, sys, time
root = sys.argv[1]
sys.path.insert(0, root)
import numba, blocksim
assert blocksim.__file__.startswith(root), blocksim.__file__
out = []
for name in sys.argv[2:]:
    d = blocksim.load(os.path.join(root, "diagrams", name + ".yaml"))
    t0 = time.process_time()
    res = blocksim.simulate(d, backend="numba", solver="rk4", dt=1e-3, t_final=60.0)
    assert res.stats["backend"] == "numba", res.stats["warnings"]
    out.append(f"{name} {time.process_time() - t0:.2f} s")
print("  " + ", ".join(out))
"""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", default=os.path.dirname(HERE), help="the checkout to time")
    ap.add_argument("--cold-pieces", action="store_true",
                    help="delete numba's cache of the package's own functions first")
    ap.add_argument("diagrams", nargs="*", default=["rohrs", "nonlinear", "two_cart"])
    args = ap.parse_args(argv)
    root = os.path.abspath(args.root)
    if args.cold_pieces:
        for f in glob.glob(os.path.join(root, "blocksim", "**", "*.nb[ic]"), recursive=True):
            os.remove(f)
    with tempfile.TemporaryDirectory(prefix="blocksim-compile-") as cache:
        env = dict(os.environ, BLOCKSIM_CACHE=cache)
        print(f"# numba first compile, CPU s ({root}; pieces "
              f"{'cold' if args.cold_pieces else 'as cached'})")
        subprocess.run([sys.executable, "-c", _CHILD, root] + args.diagrams, env=env,
                       check=True)


if __name__ == "__main__":
    main()
