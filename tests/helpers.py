"""Small diagram builders shared by the engine tests."""

import blocksim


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
