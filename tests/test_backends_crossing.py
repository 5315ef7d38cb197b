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
from test_backends import add_limited_pids, assert_same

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
      history and replayed 0.0375 s later, and every hit upstream too;
    * the other blocks whose modes follow their witnesses on sines, into a
      second plant: a DeadZone, a Relay with hysteresis, a Switch of each
      criterion (in1, control and in2 of different widths), an Abs and a Sign;
      two limited PIDs (filtered derivative with back-calculation, and a PI
      without anti-windup) around lags, tracking the slow sine.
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
    d.add("slow", "Sine", amplitude=1.0, frequency=7.0, phase=0.4)
    d.add("dz", "DeadZone", start=-0.4, end=0.7)
    d.add("relay", "Relay", on_point=0.5, off_point=-0.3, on_value=2.0, off_value=-1.0)
    d.add("sw_ge", "Switch", criteria=">=", threshold=0.2)
    d.add("sw_gt", "Switch", criteria=">", threshold=-0.3)
    d.add("sw_nz", "Switch", criteria="!=0")
    d.add("pair", "Mux", inputs=2)
    d.add("both", "Gain", K=[[1.0, 1.0]])
    d.add("abs", "Abs")
    d.add("sign", "Sign")
    d.add("mix2", "Sum", signs="++++++")
    d.add("plant2", "TransferFunction", num=[1.0], den=[0.3, 1.0])
    d.connect("wave.out", "dz.in")
    d.connect("slow.out", "relay.in")
    d.connect("dz.out", "pair.in1")
    d.connect("relay.out", "pair.in2")
    d.connect("pair.out", "sw_ge.in1")          # width 2, control and in2 width 1
    d.connect("slow.out", "sw_ge.control")
    d.connect("relay.out", "sw_ge.in2")
    d.connect("dz.out", "sw_gt.in1")
    d.connect("wave.out", "sw_gt.control")
    d.connect("relay.out", "sw_gt.in2")
    d.connect("slow.out", "sw_nz.in1")
    d.connect("delay.out", "sw_nz.control")     # 0, then 1 from the replayed step on
    d.connect("relay.out", "sw_nz.in2")
    d.connect("sw_ge.out", "both.in")
    d.connect("both.out", "mix2.in1")
    d.connect("sw_gt.out", "mix2.in2")
    d.connect("sw_nz.out", "mix2.in3")
    d.connect("dz.out", "mix2.in4")
    d.connect("slow.out", "abs.in")
    d.connect("wave.out", "sign.in")
    d.connect("abs.out", "mix2.in5")
    d.connect("sign.out", "mix2.in6")
    d.connect("mix2.out", "plant2.in")
    add_limited_pids(d, "slow.out", ("pplant", "pplant2"), (-0.6, 0.8), (-0.4, 0.4))
    d.name_signal("y", "plant.out")
    d.name_signal("y2", "plant2.out")
    d.name_signal("switched", "sw_ge.out")
    d.name_signal("nz", "sw_nz.out")
    d.name_signal("relay", "relay.out")
    d.name_signal("slow", "slow.out")
    d.name_signal("held", "sat1.out")
    d.name_signal("delayed", "delay.out")
    d.name_signal("noise", "noise.out")
    return d


OPTS = dict(solver="rk4", dt=DT, t_final=1.5, output_interval=DT)


@pytest.fixture(scope="module")
def reference():
    return blocksim.simulate(hybrid(), backend="interpreted", **OPTS)


#: The tests that read :func:`reference` share one xdist worker, so it is computed
#: once (the numba tests below join them: one plan, compiled once).
REFERENCE_GROUP = pytest.mark.xdist_group("crossing:numba")


def test_the_loop_passes_every_kind_of_point_itself():
    rep = backends.report(blocksim.compile_diagram(hybrid()), method="rk4")
    # every block with modes has a "mode" kernel: the loop switches them itself
    assert rep["python"]["ok"] and rep["python"]["loop"] is None
    assert rep["python"]["crossing"] is None and rep["python"]["events"] is None
    if HAS_NUMBA:
        assert rep["numba"]["ok"] and rep["numba"]["fallbacks"] == {}
        assert rep["numba"]["crossing"] is None and rep["numba"]["events"] is None


@REFERENCE_GROUP
def test_python_loop_equals_interpreted(reference):
    res = blocksim.simulate(hybrid(), backend="python", **OPTS)
    assert res.stats["backend"] == "python"
    assert len(reference.events) >= 8      # located switches of sat2, ...
    assert {e[1] for e in reference.events} >= {"sat2", "dz", "relay", "sw_ge", "sw_gt",
                                                "abs", "sign", "pid", "pi"}
    # the loop switched every one itself (sat1's, at the hold's hits, are no crossings)
    assert res.stats["loop_events"] == len(reference.events)
    assert_same(reference, res, tol=1e-11)


def test_python_loop_with_location_off_equals_interpreted():
    """The unlocked kernels (branches chosen at every evaluation, the relay's at
    accepted points) and the switches counted where they were not located."""
    opts = dict(OPTS, zero_crossings=False)
    ref = blocksim.simulate(hybrid(), backend="interpreted", **opts)
    res = blocksim.simulate(hybrid(), backend="python", **opts)
    assert res.stats["backend"] == "python"
    assert {e[1] for e in ref.events} >= {"dz", "relay", "sat2", "sw_ge", "sw_gt", "abs",
                                          "sign"}
    assert_same(ref, res, tol=1e-11)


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
#: xdist worker compiles it once (the group of the reference's readers).
NUMBA_GROUP = REFERENCE_GROUP


@pytest.mark.skipif(not HAS_NUMBA, reason="numba is not installed")
@NUMBA_GROUP
def test_numba_loop_equals_interpreted(reference):
    res = blocksim.simulate(hybrid(), backend="numba", **OPTS)
    assert res.stats["backend"] == "numba", res.stats["warnings"]
    assert res.stats["loop_events"] == len(reference.events)
    assert_same(reference, res, tol=1e-11)


@REFERENCE_GROUP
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
    # (the interpolation's weights sum to 1 within round-off: 1.4e-14 reached where
    # located crossings make the history's spacing uneven)
    np.testing.assert_allclose(delayed[t > 0.2505 + 0.0375 + 1e-9], 1.0, rtol=0, atol=1e-13)
    # the "!=0" switch passes in2 (the relay) until the delayed step makes its
    # control nonzero, in1 (a sine) from then on
    before, after = t < 0.2505 + 0.0375 - 1e-9, t > 0.2505 + 0.0375 + 1e-9
    assert np.array_equal(reference["nz"][before], reference["relay"][before])
    assert np.array_equal(reference["nz"][after], reference["slow"][after])
    # the relay keeps its hysteresis: on from u >= 0.5 until u <= -0.3
    u, on = reference["slow"], reference["relay"] > 0
    assert np.all(u[1:][on[1:] & ~on[:-1]] >= 0.5 - 1e-9)
    assert np.all(u[1:][~on[1:] & on[:-1]] <= -0.3 + 1e-9)
    assert on.any() and (~on).any()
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


def test_a_non_finite_value_at_a_crossing_the_loop_switched_is_named():
    """At the located corner the saturation's output is its limit, and 1/(u - 1) is
    infinite there: the loop stops at the crossing it handled and the run fails as the
    interpreted one does, naming the block, the port and the time."""
    def diagram():
        d = blocksim.Diagram("inf_at_corner")
        d.add("wave", "Sine", amplitude=2.0, frequency=3.0)
        d.add("sat", "Saturation", lower=-1.0, upper=1.0)
        d.add("f", "Function", expression="1.0/(u - 1.0)")
        d.add("lag", "TransferFunction", num=[1.0], den=[1.0, 1.0])
        d.connect("wave.out", "sat.in")
        d.connect("sat.out", "f.in")
        d.connect("f.out", "lag.in")
        return d

    rep = backends.report(blocksim.compile_diagram(diagram()), method="rk4")
    assert rep["python"]["events"] is None       # the loop switches the corner itself
    messages = []
    for backend in ("interpreted", "python"):
        with pytest.raises(blocksim.NonFiniteError) as err:
            blocksim.simulate(diagram(), backend=backend, solver="rk4", dt=DT, t_final=2.0)
        messages.append(str(err.value))
    assert messages[0] == messages[1]
    assert "block 'f', port 'out': non-finite value inf at t = 0.17453292" in messages[1]
