"""The numba yardsticks (bench/paper_numba.py) against the Python yardsticks
(bench/paper_monolithic.py): the same equations, RK4 stages and logging, so the
same numbers to round-off.

A short horizon (2 s: the saturated start, the delay's first interpolated
stages at tau = 0.1 s and 200 noise ticks) keeps the Python side fast.  Each
design's jitted loop is compiled once per process (~2-4 s each with an empty
numba cache, ~9 s for the three; loaded from numba's cache in bench/__pycache__
in well under a second after that).  Skipped when numba is not installed.
"""

import numpy as np
import pytest

from helpers import bench_module

pytest.importorskip("numba")

SHORT = 2.0
TOL = 1e-10


@pytest.fixture(scope="module")
def mods():
    return bench_module("paper_numba"), bench_module("paper_monolithic")


CASES = [("rohrs", "simulate_rohrs", {}),
         ("rohrs", "simulate_rohrs", {"reference": "sine"}),
         ("nonlinear", "simulate_nonlinear", {}),
         ("nonlinear", "simulate_nonlinear", {"reference": "sine"}),
         ("two_cart", "simulate_two_cart", {}),
         ("two_cart", "simulate_two_cart", {"case": 1, "reference": "sine"}),
         ("two_cart", "simulate_two_cart", {"case": 3, "noise": False})]


# one xdist worker for the whole file, the one of the paper's two-cart tests, whose
# full-horizon noisy references are this module's two_cart (tests/test_paper.py): each
# design is compiled (or loaded) once
@pytest.mark.xdist_group("paper:two_cart")
@pytest.mark.parametrize("nb_name,py_name,kw", CASES,
                         ids=["-".join([c[0]] + ["%s=%s" % i for i in c[2].items()])
                              for c in CASES])
def test_numba_equals_python(mods, nb_name, py_name, kw):
    pn, pm = mods
    nb = getattr(pn, nb_name)(t_final=SHORT, **kw)
    py = getattr(pm, py_name)(t_final=SHORT, **kw)
    assert nb["compile_source"] in ("compiled", "cache") and nb["compile_time"] > 0
    assert nb["wall_time"] > 0 and nb["finite"]
    assert tuple(nb["state_names"]) == tuple(py["state_names"])
    np.testing.assert_array_equal(nb["t"], py["t"])
    sig = [k for k in py if isinstance(py[k], np.ndarray) and py[k].shape == py["t"].shape
           and k != "t"]
    assert sig and set(sig) <= set(nb)                 # every logged signal is there
    assert nb["x"].shape == py["x"].shape
    for k in ["x"] + sig:
        d = float(np.max(np.abs(nb[k] - py[k])))
        assert d <= TOL, (k, d)
    if nb_name != "two_cart":      # the scalar designs: same arithmetic, bit for bit
        np.testing.assert_array_equal(nb["x"], py["x"])
