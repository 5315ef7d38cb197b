"""Compile numba's shared loop once while a parallel test run's workers start.

Started in the background by ``conftest.py`` (the controller of an xdist run, where
numba is installed): a small diagram with a located crossing, run on numba with a
fixed step and with an adaptive solver, compiles ``loop_generic``'s loop, its
crossing location and the adaptive RHS into numba's cache. Workers that need them
meanwhile wait on the lock of :func:`blocksim.compile.compile_lock.compile_once`
and then load the cache, instead of each compiling them for about ten seconds.
"""

import blocksim
from blocksim.compile import backends


def main():
    d = blocksim.Diagram("warmup")
    d.add("sine", "Sine", amplitude=2.0, frequency=3.0)
    d.add("sat", "Saturation", lower=-1.0, upper=1.0)
    d.add("int", "Integrator")
    d.connect("sine.out", "sat.in")
    d.connect("sat.out", "int.in")
    d.name_signal("y", "int.out")
    blocksim.simulate(d, backend="numba", solver="rk4", dt=1e-2, t_final=1.0)
    backends.PY_LOCATE_CROSSINGS = 0        # (numba's own location from the first crossing)
    blocksim.simulate(d, backend="numba", solver="RK45", t_final=1.0)


if __name__ == "__main__":
    main()
