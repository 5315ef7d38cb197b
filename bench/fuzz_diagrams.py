"""A long fuzz campaign over mutations of the shipped diagrams.

The same property as ``tests/test_fuzz.py`` (every failure of load, compile
and the run's checks is a located :class:`~blocksim.errors.BlocksimError`
with a bounded message and no warning), with many more examples and a fresh
random seed each time. A failure prints the shrunk mutant; add it to
``REGRESSIONS`` in ``tests/test_fuzz.py``.

Usage::

    python bench/fuzz_diagrams.py -n 5000 [--seed 1] [--run]
"""

from __future__ import annotations

import argparse
import collections
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))


def main(argv=None):
    from hypothesis import HealthCheck, given, seed, settings

    import fuzz_mutations as fm

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=2000, help="examples (default 2000)")
    ap.add_argument("--seed", type=int, default=None, help="random seed")
    ap.add_argument("--run", action="store_true", help="also simulate the valid mutants")
    args = ap.parse_args(argv)
    docs = fm.shipped_documents()
    outcomes = collections.Counter()
    folder = tempfile.mkdtemp(prefix="blocksim-fuzz-")
    slowest = [0.0, ""]

    @settings(max_examples=args.n, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(fm.mutated(docs))
    def campaign(case):
        name, text = case
        t0 = time.perf_counter()
        err = fm.check_one(text, folder, run=args.run)
        dt = time.perf_counter() - t0
        if dt > slowest[0]:
            slowest[:] = [dt, name]
        outcomes[type(err).__name__ if err is not None else "valid"] += 1

    if args.seed is not None:
        campaign = seed(args.seed)(campaign)
    t0 = time.perf_counter()
    campaign()
    print(f"{sum(outcomes.values())} examples in {time.perf_counter() - t0:.1f} s; "
          f"slowest {slowest[0]:.2f} s ({slowest[1]})")
    for kind, n in outcomes.most_common():
        print(f"  {kind:20s} {n}")


if __name__ == "__main__":
    main()
