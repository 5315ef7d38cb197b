"""Small diagram builders shared by the engine tests, and the bench yardsticks."""

import importlib
import os
import sys

import blocksim

BENCH = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "bench")


def bench_module(name):
    """The module ``bench/<name>.py``, imported once per process under its own name.

    The numba yardsticks (``paper_numba``) keep their machine code in numba's cache
    beside the file, which refers to the module by name: every test that uses them
    imports them through here, so a cache written by one worker loads in another.
    """
    if BENCH not in sys.path:
        sys.path.append(BENCH)         # (last: bench's run.py, backends.py shadow nothing)
    return importlib.import_module(name)


def chain(n, *, step_time=0.0):
    """Unit step into a chain of ``n`` blocks ``1/(s+1)``; signal ``y`` is the last output."""
    d = blocksim.Diagram(f"chain{n}")
    d.add("u", "Step", time=step_time)
    prev = "u.out"
    for k in range(n):
        d.add(f"g{k:04d}", "TransferFunction", num=[1.0], den=[1.0, 1.0])
        d.connect(prev, f"g{k:04d}.in")
        prev = f"g{k:04d}.out"
    d.name_signal("y", prev)
    return d


def second_order(wn=2.0, zeta=0.3):
    """Unit step into ``wn^2 / (s^2 + 2 zeta wn s + wn^2)``; signal ``y``."""
    d = blocksim.Diagram("so")
    d.add("u", "Step", time=0.0)
    d.add("g", "TransferFunction", num=[wn ** 2], den=[1.0, 2 * zeta * wn, wn ** 2])
    d.connect("u.out", "g.in")
    d.name_signal("y", "g.out")
    return d


def pid_loop(kp=2.0, ki=1.0, kd=0.5, tf=0.01):
    """A PID (filtered derivative) around 1 / (s^2 + 2 s + 3), reference r.out, output G.out."""
    d = blocksim.Diagram("pid")
    d.add("r", "Step", time=0.0)
    d.add("e", "Sum", signs="+-")
    d.add("P", "Gain", K=kp)
    d.add("I", "Integrator")
    d.add("Ki", "Gain", K=ki)
    d.add("D", "TransferFunction", num=[kd, 0], den=[tf, 1])
    d.add("u", "Sum", signs="+++")
    d.add("G", "TransferFunction", num=[1], den=[1, 2, 3])
    d.connect("r.out", "e.in1")
    d.connect("G.out", "e.in2")
    for k in ("P", "Ki", "D"):
        d.connect("e.out", f"{k}.in")
    d.connect("Ki.out", "I.in")
    d.connect("P.out", "u.in1")
    d.connect("I.out", "u.in2")
    d.connect("D.out", "u.in3")
    d.connect("u.out", "G.in")
    return d
