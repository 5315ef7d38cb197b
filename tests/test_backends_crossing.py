"""The generated fixed-step loop through sample hits and breakpoints.

The loop of the python and numba back ends passes sample hits (each discrete
block's ``on_sample`` before its output, ``on_update`` after all outputs),
source breakpoints and the replays of both through transport delays itself,
and locates crossings in generated code. Here one diagram has all of them, on
times off the grid, and every back end must give the interpreted numbers.
"""

from __future__ import annotations

import numpy as np
import pytest

import blocksim
from blocksim.compile import backends
from test_backends import assert_same

HAS_NUMBA = backends.numba_available()
DT = 1e-3


def hybrid():
    """Every kind of point the loop passes, none on the grid of dt = 1e-3.

    * a Step at 0.2505 s through a lag into a ZeroOrderHold (period 0.05,
      offset 0.013), a UnitDelay (0.02) and a DiscreteTransferFunction (0.03);
    * band-limited noise (0.01) through a lag;
    * a sine sampled by a hold (0.1) into a Saturation: the held value jumps
      across a limit at a hit, so the mode changes there (the loop hands the
      point back to the driver);
    * a sine into a Saturation: crossings inside steps, located;
    * the Step through a Delay (0.0375): its jump is stored in the delay's
      history and replayed 0.0375 s later, and every hit upstream too.
    """
    d = blocksim.Diagram("hybrid")
    d.add("step", "Step", time=0.2505, final=1.0)
    d.add("lag", "TransferFunction", num=[1.0], den=[0.2, 1.0])
    d.add("zoh", "ZeroOrderHold", sample_time=0.05, offset=0.013)
    d.add("ud", "UnitDelay", sample_time=0.02)
    d.add("dtf", "DiscreteTransferFunction", num=[0.5, 0.2], den=[1.0, -0.6],
          sample_time=0.03)
    d.add("noise", "BandLimitedWhiteNoise", power=0.01, sample_time=0.01, seed=7)
    d.add("nlag", "TransferFunction", num=[1.0], den=[0.5, 1.0])
    d.add("wave", "Sine", amplitude=2.0, frequency=12.0)
    d.add("hold", "ZeroOrderHold", sample_time=0.1)
    d.add("sat1", "Saturation", lower=-1.0, upper=1.0)
    d.add("sat2", "Saturation", lower=-0.5, upper=0.5)
    d.add("delay", "Delay", delay=0.0375)
    d.add("mix", "Sum", signs="++++++")
    d.add("plant", "TransferFunction", num=[1.0], den=[1.0, 1.0, 1.0])
    d.connect("step.out", "lag.in")
    d.connect("lag.out", "zoh.in")
    d.connect("zoh.out", "ud.in")
    d.connect("ud.out", "dtf.in")
    d.connect("noise.out", "nlag.in")
    d.connect("wave.out", "hold.in")
    d.connect("hold.out", "sat1.in")
    d.connect("wave.out", "sat2.in")
    d.connect("step.out", "delay.in")
    for k, src in enumerate(("dtf.out", "nlag.out", "sat1.out", "sat2.out", "delay.out",
                             "zoh.out"), start=1):
        d.connect(src, f"mix.in{k}")
    d.connect("mix.out", "plant.in")
    d.name_signal("y", "plant.out")
    d.name_signal("held", "sat1.out")
    d.name_signal("delayed", "delay.out")
    d.name_signal("noise", "noise.out")
    return d


OPTS = dict(solver="rk4", dt=DT, t_final=1.5, output_interval=DT)


@pytest.fixture(scope="module")
def reference():
    return blocksim.simulate(hybrid(), backend="interpreted", **OPTS)


def test_the_loop_passes_every_kind_of_point_itself():
    rep = backends.report(blocksim.compile_diagram(hybrid()), method="rk4")
    assert rep["python"]["ok"] and rep["python"]["loop"] is None
    assert rep["python"]["crossing"] is None
    if HAS_NUMBA:
        assert rep["numba"]["ok"] and rep["numba"]["fallbacks"] == {}
        assert rep["numba"]["crossing"] is None


def test_python_loop_equals_interpreted(reference):
    res = blocksim.simulate(hybrid(), backend="python", **OPTS)
    assert res.stats["backend"] == "python"
    assert len(reference.events) >= 8      # located switches of sat2
    assert_same(reference, res, tol=1e-11)


@pytest.mark.parametrize("method", ["euler", "heun"])
def test_python_loop_of_the_other_methods_equals_interpreted(method):
    """(numba writes the same steps; checked by hand for both methods, 10 s of
    compiling each)"""
    opts = dict(OPTS, solver=method)
    ref = blocksim.simulate(hybrid(), backend="interpreted", **opts)
    res = blocksim.simulate(hybrid(), backend="python", **opts)
    assert res.stats["backend"] == "python"
    assert_same(ref, res, tol=1e-11)


#: The two numba tests run one plan (the start time is data, not structure): one
#: xdist worker compiles it once.
NUMBA_GROUP = pytest.mark.xdist_group("crossing:numba")


@pytest.mark.skipif(not HAS_NUMBA, reason="numba is not installed")
@NUMBA_GROUP
def test_numba_loop_equals_interpreted(reference):
    res = blocksim.simulate(hybrid(), backend="numba", **OPTS)
    assert res.stats["backend"] == "numba", res.stats["warnings"]
    assert_same(reference, res, tol=1e-11)


def test_the_truth_of_the_pieces(reference):
    """Independent of any back end: the held sine switches at the hold's hits only,
    the delayed step comes out exactly at 0.2505 + 0.0375, the noise is the seeded
    stream held per sample."""
    t = reference.t
    held = reference["held"]
    k = np.floor(t / 0.1 + 1e-9)
    expect = np.clip(2.0 * np.sin(12.0 * k * 0.1), -1.0, 1.0)
    np.testing.assert_allclose(held, expect, rtol=0, atol=1e-12)
    delayed = reference["delayed"]
    assert np.all(delayed[t < 0.2505 + 0.0375 - 1e-9] == 0.0)
    np.testing.assert_allclose(delayed[t > 0.2505 + 0.0375 + 1e-9], 1.0, rtol=0, atol=1e-14)
    g = np.random.default_rng(7).standard_normal(int(1.5 / 0.01) + 2)
    j = np.floor(t / 0.01 + 1e-9).astype(int)
    np.testing.assert_allclose(reference["noise"], np.sqrt(0.01 / 0.01) * g[j], rtol=0,
                               atol=1e-15)


def test_a_block_that_chooses_its_mode_at_breakpoints_stops_the_loop_there():
    """A relay's mode follows its witnesses, an Integrator with limits' does not
    declare it: the loop stops at each point and the driver takes it (same numbers)."""
    d = hybrid()
    d.add("int", "Integrator", lower=-0.1, upper=0.1)
    d.connect("zoh.out", "int.in")
    d.name_signal("clamped", "int.out")
    rep = backends.report(blocksim.compile_diagram(d), method="rk4")
    assert "chooses its mode at every breakpoint" in rep["python"]["crossing"]
    ref = blocksim.simulate(d, backend="interpreted", **OPTS)
    res = blocksim.simulate(d, backend="python", **OPTS)
    assert_same(ref, res, tol=1e-11)


@pytest.mark.skipif(not HAS_NUMBA, reason="numba is not installed")
@NUMBA_GROUP
def test_noise_from_a_later_start_time_on_numba():
    d = hybrid()
    opts = dict(OPTS, t_final=1.2)
    ref = blocksim.simulate(d, backend="interpreted", t0=0.537, **opts)
    res = blocksim.simulate(d, backend="numba", t0=0.537, **opts)
    assert_same(ref, res, tol=1e-11)
