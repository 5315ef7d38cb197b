"""Time of ``blocksim check`` against the size of the diagram file.

Generates diagrams of growing size in a temporary folder and times what
``blocksim check`` does (load, compile, check the simulation section and the
run's budgets, format the report), for each family:

* ``chain``: N Gain blocks in a chain (N blocks, N connections);
* ``params``: N parameters, each an expression over the one above;
* ``fanin``: a Sum of N inputs fed by one Constant (one connection line
  with N destinations); run under ``--limit max_ports`` raised;
* ``loop``: N Integrators in one feedback loop whose width nothing fixes
  (the width solver's assumed-loop pass);
* ``nested``: K files, each including the next twice (2^K instances):
  refused by ``max_blocks`` after reading K files.

Usage::

    python bench/check_scaling.py            # the default sizes
    python bench/check_scaling.py --quick    # small sizes (a smoke test)

Each line prints the family, the size, the file size and the time; a pass
that is near-linear shows a time growing like the size.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))


def chain(n):
    lines = ["blocksim: 1", "simulation: {t_final: 1}", "blocks:",
             "  c: {type: Constant, value: 1}"]
    lines += [f"  g{k}: {{type: Gain}}" for k in range(n)]  # 5 YAML nodes a block
    lines.append("connections:")
    lines.append("  - c.out -> g0.in")
    lines += [f"  - g{k}.out -> g{k + 1}.in" for k in range(n - 1)]
    return "\n".join(lines) + "\n"


def params(n):
    lines = ["blocksim: 1", "parameters:", "  p0: 1"]
    lines += [f"  p{k}: \"p{k - 1} + 1\"" for k in range(1, n)]
    lines += ["blocks:", f"  c: {{type: Constant, value: p{n - 1}}}"]
    return "\n".join(lines) + "\n"


def fanin(n):
    lines = ["blocksim: 1", "blocks:", "  c: {type: Constant, value: 1}",
             f"  s: {{type: Sum, signs: {'+' * n}}}", "connections:"]
    lines.append("  - c.out -> " + ", ".join(f"s.in{k + 1}" for k in range(n)))
    return "\n".join(lines) + "\n"


def loop(n):
    lines = ["blocksim: 1", "blocks:"]
    lines += [f"  i{k}: {{type: Integrator}}" for k in range(n)]
    lines.append("  s: {type: Sum, signs: '+-'}")
    lines.append("  c: {type: Constant, value: 1}")
    lines.append("connections:")
    lines.append("  - c.out -> s.in1")
    lines.append("  - s.out -> i0.in")
    lines += [f"  - i{k}.out -> i{k + 1}.in" for k in range(n - 1)]
    lines.append(f"  - i{n - 1}.out -> s.in2")
    return "\n".join(lines) + "\n"


def nested(folder, k):
    for level in range(k):
        if level == k - 1:
            body = ("blocks:\n  c: {type: Constant}\n  g: {type: Gain}\n"
                    "connections:\n  - c.out -> g.in\noutports: {y: g.out}\n")
        else:
            nxt = f"n{level + 1}.yaml"
            body = (f"blocks:\n  a: {{subsystem: {nxt}}}\n  b: {{subsystem: {nxt}}}\n"
                    f"outports: {{y: a.y}}\n")
        with open(os.path.join(folder, f"n{level}.yaml"), "w") as f:
            f.write("blocksim: 1\n" + body)
    return os.path.join(folder, "n0.yaml")


def timed_check(path, limits=()):
    from blocksim_cli.main import main

    argv = ["check", "-q", path] + [a for item in limits for a in ("--limit", item)]
    t0 = time.perf_counter()
    code = main(argv)
    return time.perf_counter() - t0, code


def run(quick=False):
    sizes = {
        "chain": [500, 2000] if quick else [1000, 5000, 10000, 19000],
        "params": [500, 2000] if quick else [1000, 10000, 45000],
        "fanin": [500, 2000] if quick else [1000, 10000, 100000, 600000],
        "loop": [100, 400] if quick else [200, 1000, 5000],
    }
    gens = {"chain": chain, "params": params, "fanin": fanin, "loop": loop}
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for family, ns in sizes.items():
            for n in ns:
                path = os.path.join(folder, f"{family}{n}.yaml")
                with open(path, "w") as f:
                    f.write(gens[family](n))
                limits = ["max_ports=1000000"] if family == "fanin" else []
                dt, code = timed_check(path, limits)
                rows.append((family, n, os.path.getsize(path), dt, code))
                print(f"{family:7s} n={n:7d} file={os.path.getsize(path) / 1e6:7.2f} MB "
                      f"check={dt:7.2f} s exit={code}", flush=True)
        for k in ([6, 10] if quick else [10, 16, 22]):
            sub = os.path.join(folder, f"nested{k}")
            os.makedirs(sub)
            path = nested(sub, k)
            dt, code = timed_check(path)
            rows.append(("nested", 2 ** (k - 1), 0, dt, code))
            print(f"nested  k={k:3d} ({2 ** (k - 1)} instances) check={dt:7.2f} s exit={code}",
                  flush=True)
    return rows


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes only")
    run(ap.parse_args().quick)
