"""Every hostile file through the command line: exit code, wall time and peak memory.

Runs ``blocksim check`` and ``blocksim run`` as separate processes on each
file of ``tests/data/hostile`` and on the big inputs the tests make at run
time (22 files including the next one twice, an .npz header claiming 10^12
elements, a FIFO as a table), and checks issue 15's bound for each: ``run`` exits
1 or 2 (``check`` also 0, for errors only a run finds), no traceback, no output file left, under ``--seconds`` (5) of wall time
and ``--megabytes`` (500) of peak resident memory (``ru_maxrss`` of that
process, so the Python start-up and the imports are included).

Usage::

    python bench/hostile_cli.py                 # the whole corpus (about a minute)
    python bench/hostile_cli.py --only tiny     # files whose name contains 'tiny'

Prints one line per file and command and exits 1 if any is outside the bound.
Wall times depend on the machine's load (printed at the end).
"""

from __future__ import annotations

import argparse
import os
import struct
import subprocess
import sys
import tempfile
import time
import zipfile

HERE = os.path.dirname(os.path.abspath(__file__))
HOSTILE = os.path.join(HERE, "..", "tests", "data", "hostile")


def generated(folder):
    """The big hostile inputs, made in ``folder``: ``{name: path}``."""
    out = {}
    nested = os.path.join(folder, "nested")
    os.makedirs(nested)
    for k in range(22):
        body = ("blocks:\n  g: {type: Constant}\noutports: {y: g.out}\n" if k == 21 else
                f"blocks:\n  a: {{subsystem: n{k + 1}.yaml}}\n  b: {{subsystem: "
                f"n{k + 1}.yaml}}\noutports: {{y: a.y}}\n")
        with open(os.path.join(nested, f"n{k}.yaml"), "w") as f:
            f.write("blocksim: 1\n" + body)
    out["nested_2^21_instances"] = os.path.join(nested, "n0.yaml")
    header = b"{'descr': '<f8', 'fortran_order': False, 'shape': (1000000000000,), }"
    header += b" " * (63 - len(header) % 64) + b"\n"
    with zipfile.ZipFile(os.path.join(folder, "big.npz"), "w") as z:
        z.writestr("t.npy", b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header)
    table = os.path.join(folder, "npz_header.yaml")
    with open(table, "w") as f:
        f.write("blocksim: 1\nblocks:\n  t: {type: FromTable, path: big.npz}\n")
    out["npz_header_10^12"] = table
    if hasattr(os, "mkfifo"):
        os.mkfifo(os.path.join(folder, "fifo.csv"))
        fifo = os.path.join(folder, "fifo_table.yaml")
        with open(fifo, "w") as f:
            f.write("blocksim: 1\nblocks:\n  t: {type: FromTable, path: fifo.csv}\n")
        out["fifo_table"] = fifo
    return out


_PROBE = r"""
import resource, subprocess, sys
proc = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
sys.stderr.buffer.write(proc.stderr)
peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
sys.stdout.write(f"{proc.returncode} {peak:.1f}\n")
"""


def run_one(args, timeout):
    """``(exit code, wall s, peak MB, stderr)`` of ``python -m blocksim args``."""
    t0 = time.perf_counter()
    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE, sys.executable, "-m", "blocksim"]
                              + args, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        return None, time.perf_counter() - t0, float("nan"), str(exc.stderr or "")
    wall = time.perf_counter() - t0
    code, peak = proc.stdout.split()
    return int(code), wall, float(peak), proc.stderr


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="", help="run the files whose name contains this")
    ap.add_argument("--seconds", type=float, default=5.0, help="wall-time bound (default 5)")
    ap.add_argument("--megabytes", type=float, default=500.0,
                    help="peak-memory bound (default 500)")
    args = ap.parse_args(argv)
    folder = tempfile.mkdtemp(prefix="blocksim-hostile-")
    cases = {f: os.path.join(HOSTILE, f) for f in sorted(os.listdir(HOSTILE))
             if f.endswith(".yaml")}
    cases.update(generated(folder))
    bad, worst_t, worst_m = [], 0.0, 0.0
    print(f"{'file':34s} {'cmd':5s} exit   wall s   peak MB")
    for name, path in cases.items():
        if args.only not in name:
            continue
        for cmd in ("check", "run"):
            out = os.path.join(folder, "out.csv")
            argv = [cmd, "-q", path] + (["-o", out] if cmd == "run" else [])
            code, wall, peak, err = run_one(argv, timeout=10 * args.seconds)
            # check passes a file whose error shows only in the run (a NaN, a
            # forecast of the steps): run must refuse every one
            ok = (code in ((1, 2) if cmd == "run" else (0, 1, 2)) and "Traceback" not in err and not os.path.exists(out)
                  and wall <= args.seconds and peak <= args.megabytes)
            worst_t, worst_m = max(worst_t, wall), max(worst_m, peak if peak == peak else 0)
            print(f"{name[:34]:34s} {cmd:5s} {str(code):4s} {wall:8.2f} {peak:9.1f}"
                  f"{'' if ok else '   <-- outside the bound'}")
            if not ok:
                bad.append((name, cmd, code, err.strip().splitlines()[-1:] or [""]))
            if os.path.exists(out):
                os.remove(out)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"worst: {worst_t:.2f} s, {worst_m:.0f} MB; load average {load:.2f} on "
          f"{os.cpu_count()} cores")
    for name, cmd, code, last in bad:
        print(f"outside the bound: {name} ({cmd}, exit {code}): {last[0][:200]}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
