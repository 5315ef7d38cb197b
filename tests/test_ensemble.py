"""Ensembles: batched runs equal single runs; failures, groups, results, memory guard."""

import os

import numpy as np
import pytest

import blocksim
from blocksim import OptionError
from blocksim.blocks.base import block_types
from blocksim.compile.batch import BatchContext, configure_like, same_params
from blocksim.ensemble import Normal, Uniform, grid, parse_values, sample
from blocksim.ensemble.batches import SHARED_STEPS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# A loop with every kind of batched part: a fused plant whose matrix depends on a
# parameter (per-run products), a saturation with per-run limits, a delay, seeded
# noise, sources and an elementwise Function; a delay whose tau differs is called run
# by run.
DIAGRAM = """\
blocksim: 1
name: ens
parameters:
  k: 1.0
  a: 0.8
  seed: 1
  tau: 0.05
  order: 1
simulation: {solver: rk4, dt: 0.01, t_final: 2, output_interval: 0.05}
blocks:
  r: {type: Sine, amplitude: 1, frequency: 2, bias: 0.2}
  st: {type: Step, time: 1.0, final: 0.5}
  n: {type: BandLimitedWhiteNoise, power: 0.001, sample_time: 0.1, seed: seed}
  e: {type: Sum, signs: "+++-"}
  sat: {type: Saturation, lower: "-a", upper: a}
  sq: {type: Function, expression: "u + 0.1*u**3"}
  d: {type: Delay, delay: tau}
  p: {type: TransferFunction, num: "[k]", den: "[0.5, 1] if order == 1 else [0.1, 0.5, 1]"}
connections:
  - r.out -> e.in1
  - st.out -> e.in2
  - n.out -> e.in3
  - p.out -> e.in4
  - e.out -> sat.in
  - sat.out -> sq.in
  - sq.out -> d.in
  - d.out -> p.in
signals: {y: p.out, u: sat.out, w: n.out}
"""


@pytest.fixture(scope="module")
def path(tmp_path_factory):
    p = tmp_path_factory.mktemp("ens") / "ens.yaml"
    p.write_text(DIAGRAM)
    return str(p)


def single(path, params, **opts):
    return blocksim.simulate(blocksim.load(path, overrides=params), **opts)


def max_diff(ens, i, res):
    return max(float(np.max(np.abs(ens[n][i] - res[n]))) for n in ens.signals)


def test_fixed_step_runs_equal_single_runs_to_round_off(path):
    # Location off: every run has the same breakpoints, so the batch takes each
    # run's own steps; runs differ in per-run matrices, limits and seeds.
    runs = [{"k": 1.0, "a": 0.8, "seed": 1}, {"k": 2.0, "a": 0.5, "seed": 7},
            {"k": 0.5, "a": 1.5, "seed": 3}, {"k": 1.0, "a": 0.8, "seed": 1}]
    ens = blocksim.simulate_ensemble(path, runs, zero_crossings=False)
    assert ens.ok.all() and ens.stats["batches"] == 1
    for i, p in enumerate(runs):
        assert max_diff(ens, i, single(path, p, zero_crossings=False)) <= 1e-12
    assert not any("share their steps" in w for w in ens.stats["warnings"])
    assert np.array_equal(ens["y"][0], ens["y"][3])


def test_stacked_products_equal_entry_updates(path, monkeypatch):
    # Many differing entries take one batched product: the same runs.
    import blocksim.compile.batch as batch

    runs = grid(k=[0.5, 2.0], order=[2])
    a = blocksim.simulate_ensemble(path, runs, zero_crossings=False)
    monkeypatch.setattr(batch, "PER_RUN_ENTRIES", 0)
    b = blocksim.simulate_ensemble(path, runs, zero_crossings=False)
    for i, p in enumerate(runs):
        assert max_diff(b, i, single(path, p, zero_crossings=False)) <= 1e-12
        assert max_diff(a, i, single(path, p, zero_crossings=False)) <= 1e-12


def test_noise_of_a_run_does_not_depend_on_the_batch(path):
    alone = blocksim.simulate_ensemble(path, [{"seed": 5}], zero_crossings=False)
    inside = blocksim.simulate_ensemble(path, grid(seed=[3, 5, 7]), zero_crossings=False)
    first = blocksim.simulate_ensemble(path, grid(seed=[5, 9]), zero_crossings=False)
    w = single(path, {"seed": 5})["w"]
    assert np.array_equal(alone["w"][0], w)
    assert np.array_equal(inside["w"][1], w)
    assert np.array_equal(first["w"][0], w)
    assert not np.array_equal(inside["w"][0], w)


def test_located_crossings_are_shared_steps_and_stay_accurate(path):
    # With location on, a crossing of one run is a step of all: each run stays
    # within the method's accuracy of its single run (an rk4 reference at dt/8).
    runs = grid(a=[0.3, 0.6, 0.9])
    ens = blocksim.simulate_ensemble(path, runs)
    assert ens.ok.all() and ens.events.min() > 0
    for i, p in enumerate(runs):
        alone = single(path, p)
        ref = single(path, p, dt=0.01 / 8)
        err_alone = max(float(np.max(np.abs(alone[n] - ref[n]))) for n in ("y", "u"))
        err_ens = max(float(np.max(np.abs(ens[n][i] - ref[n]))) for n in ("y", "u"))
        assert err_ens <= 3 * err_alone + 1e-9
    # identical runs in one batch stay identical to the single run
    same = blocksim.simulate_ensemble(path, [{"a": 0.6}] * 3)
    assert max_diff(same, 2, single(path, {"a": 0.6})) <= 1e-12


def test_adaptive_batch_controls_each_run_at_the_tolerance_over_sqrt_m(path):
    # One step control for the batch with rtol and atol divided by sqrt(M): M equal
    # runs are each the single run at the divided tolerances (to 1e-9: rounding
    # differences of the batched products move the adaptive steps a little).
    o = dict(solver="RK45", rtol=1e-6, atol=1e-8, t_final=1.2)
    ens = blocksim.simulate_ensemble(path, [{"k": 2.0}] * 3, batch_size=3, **o)
    root = np.sqrt(3)
    alone = single(path, {"k": 2.0}, **dict(o, rtol=1e-6 / root, atol=1e-8 / root))
    assert max_diff(ens, 2, alone) <= 1e-9
    # different runs: each within the errors of its single runs (at either tolerance)
    runs = grid(k=[0.5, 1.0, 2.0])
    ens = blocksim.simulate_ensemble(path, runs, batch_size=3, **o)
    for i, p in enumerate(runs):
        ref = single(path, p, **dict(o, rtol=1e-10, atol=1e-12))
        bound = max(float(np.max(np.abs(single(path, p, **dict(o, rtol=r, atol=a))["y"]
                                        - ref["y"])))
                    for r, a in ((1e-6, 1e-8), (1e-6 / root, 1e-8 / root)))
        assert float(np.max(np.abs(ens["y"][i] - ref["y"]))) <= 3 * bound


def test_failed_run_is_marked_and_the_others_complete(path):
    # Huge gain and limits: the loop overflows to inf/NaN within the horizon.
    runs = [{"k": 1.0}, {"k": 1e155, "a": 1e150}, {"k": 2.0}]
    ens = blocksim.simulate_ensemble(path, runs, zero_crossings=False)
    assert ens.ok.tolist() == [True, False, True]
    assert "non-finite" in ens.errors[1] and ens.status[1].startswith("failed")
    assert np.isnan(ens["y"][1]).all()
    for i in (0, 2):
        assert max_diff(ens, i, single(path, runs[i], zero_crossings=False)) <= 1e-12
    assert np.isnan(ens.metrics()["final:y"][1])


@pytest.mark.parametrize("backend", ["python"])
def test_each_run_alone_on_a_generated_back_end_equals_its_single_run(path, backend):
    # location on, crossings at other times in every run, two structures and a
    # failing run: nothing is shared but the compiled code. (numba runs the same
    # path with another module: its equality with python is test_backends'; its
    # compile of two structures would cost this suite ~10 s.)
    runs = [{"k": 1.0, "a": 0.3}, {"k": 2.0, "a": 0.6, "seed": 7}, {"k": 1e155, "a": 1e150},
            {"a": 0.4, "order": 2}]
    ens = blocksim.simulate_ensemble(path, runs, backend=backend)
    assert ens.stats["mode"] == "each run alone" and ens.stats["batches"] == 0
    assert ens.ok.tolist() == [True, True, False, True]
    assert "non-finite" in ens.errors[2]
    for i in (0, 1, 3):
        alone = single(path, runs[i], backend=backend)
        assert max_diff(ens, i, alone) == 0.0
        assert ens.events[i] == len(alone.events) > 0
    steps = [single(path, runs[i], backend=backend).stats["steps"] for i in (0, 1, 3)]
    assert ens.stats["steps"] == sum(steps)


@pytest.mark.parametrize("backend", ["auto", "python"])
def test_switches_not_located_are_counted_per_run_and_reported(path, backend):
    runs = grid(a=[0.3, 5.0, 0.6])        # a = 5: never saturated
    ens = blocksim.simulate_ensemble(path, runs, zero_crossings=False, backend=backend)
    for i, p in enumerate(runs):
        alone = single(path, p, zero_crossings=False)
        assert ens.unlocated[i] == len(alone.event_times("sat", kind="unlocated"))
    assert ens.unlocated[0] > 0 and ens.unlocated[1] == 0 and ens.unlocated[2] > 0
    warning, = ens.stats["warnings"]
    assert f"{ens.unlocated.sum()} switches in 2 of 3 runs were not located" in warning
    located = blocksim.simulate_ensemble(path, runs, backend=backend)
    assert not located.unlocated.any()
    # batched, the runs' located switches split each other's steps: said so
    assert located.stats["warnings"] == ([SHARED_STEPS] if backend == "auto" else [])


@pytest.mark.parametrize("backend", ["auto", "python"])
def test_a_blocks_note_of_its_run_reaches_the_ensemble_summary(tmp_path, backend):
    """A delay extrapolating past its newest point (dt > tau) in one run: the
    ensemble's summary says it, once, batched (auto) or each run alone (python)."""
    path = tmp_path / "delay.yaml"
    path.write_text("""\
blocksim: 1
parameters: {tau: 0.01}
simulation: {solver: rk4, dt: 0.02, t_final: 1, output_interval: 0.1}
blocks:
  u: {type: Sine, frequency: 1}
  dl: {type: Delay, delay: tau}
  i: {type: Integrator}
connections:
  - u.out -> dl.in
  - dl.out -> i.in
signals: {z: i.out}
""")
    note = ("dl: the delayed value was extrapolated past the newest accepted point (a fixed "
            "step longer than the delay 0.01 s): first order in the step there; choose dt "
            "<= the delay")
    ens = blocksim.simulate_ensemble(str(path), [{"tau": 0.01}, {"tau": 0.01}, {"tau": 0.05}],
                                     backend=backend)
    # (batched, the runs' delays differ: their steps are shared, which is said too)
    shared = [SHARED_STEPS] if backend == "auto" else []
    assert ens.stats["warnings"] == [note] + shared
    assert blocksim.simulate_ensemble(str(path), [{"tau": 0.05}, {"tau": 0.04}],
                                      backend=backend).stats["warnings"] == shared


def test_runs_of_different_structure_get_their_own_plan(path):
    runs = [{"order": 1}, {"order": 2}, {"order": 1, "k": 3.0}]
    ens = blocksim.simulate_ensemble(path, runs, zero_crossings=False)
    assert ens.ok.all() and ens.stats["batches"] == 2
    for i, p in enumerate(runs):
        assert max_diff(ens, i, single(path, p, zero_crossings=False)) <= 1e-12


def test_a_run_with_a_bad_parameter_fails_alone(path):
    ens = blocksim.simulate_ensemble(path, [{"k": 1.0}, {"tau": -1.0}], zero_crossings=False)
    assert ens.ok.tolist() == [True, False]
    assert "delay" in ens.errors[1]


def test_unfused_blocks_are_called_run_by_run(path):
    runs = grid(k=[1.0, 2.0])
    ens = blocksim.simulate_ensemble(path, runs, fuse=False, zero_crossings=False)
    for i, p in enumerate(runs):
        alone = blocksim.simulate(blocksim.load(path, overrides=p), fuse=False,
                                  zero_crossings=False)
        assert max_diff(ens, i, alone) <= 1e-12


def test_result_exports(path, tmp_path):
    runs = grid(k=[1.0, 2.0], a=[0.5, 1.0])
    ens = blocksim.simulate_ensemble(path, runs, signals=["y", "u"], zero_crossings=False)
    assert list(ens.signals) == ["y", "u"] and ens["y"].shape == (4, ens.t.size)
    assert ens.t[1] - ens.t[0] == pytest.approx(0.05)
    ens.to_npz(tmp_path / "e.npz")
    with np.load(tmp_path / "e.npz") as z:
        assert z["y"].shape == (4, ens.t.size) and z["param:k"].tolist() == [1, 1, 2, 2]
        assert z["ok"].all()
    ens.to_csv(tmp_path / "e.csv")
    lines = (tmp_path / "e.csv").read_text().splitlines()
    assert lines[0].startswith("run,k,a,") and len(lines) == 5
    m = ens.metrics(reference="u", output="y")
    keep = ens.t >= ens.t[-1] - 0.25 * (ens.t[-1] - ens.t[0])
    e = ens["u"][:, keep] - ens["y"][:, keep]
    assert np.allclose(m["rms_error"], np.sqrt(np.mean(e ** 2, axis=1)))
    assert np.allclose(m["max_abs:y"], np.abs(ens["y"]).max(axis=1))
    band = ens.envelope("y")
    assert band.shape == (3, ens.t.size) and np.all(band[0] <= band[2])


def test_memory_guard_refuses_before_running(path):
    with pytest.raises(OptionError, match=r"MiB .*output_interval"):
        blocksim.simulate_ensemble(path, grid(k=[1.0, 2.0]), memory_limit=1000)


def test_bad_arguments(path):
    with pytest.raises(OptionError):
        blocksim.simulate_ensemble(path, [])
    with pytest.raises(OptionError):
        blocksim.simulate_ensemble(path, {"k": 1})
    with pytest.raises(OptionError, match="batch_size"):
        blocksim.simulate_ensemble(path, [{}], batch_size=0)
    with pytest.raises(OptionError, match="unknown signal"):
        blocksim.simulate_ensemble(path, [{}], signals=["nope"])
    with pytest.raises(blocksim.DiagramError):
        blocksim.simulate_ensemble(path, [{"nope": 1}])


def test_small_batches_give_the_same_runs(path):
    runs = grid(seed=[1, 2, 3, 4, 5])
    a = blocksim.simulate_ensemble(path, runs, zero_crossings=False)
    b = blocksim.simulate_ensemble(path, runs, zero_crossings=False, batch_size=2)
    assert b.stats["batches"] == 3
    assert max(float(np.max(np.abs(a[n] - b[n]))) for n in a.signals) <= 1e-12


# -- run builders --------------------------------------------------------------------
def test_grid_and_sample():
    assert grid(a=[1, 2], b=np.array([0.5])) == [{"a": 1, "b": 0.5}, {"a": 2, "b": 0.5}]
    s1 = sample(5, seed=3, x=Uniform(0, 1), y=Normal(10, 0.1), z=7)
    s2 = sample(5, seed=3, x=Uniform(0, 1), y=Normal(10, 0.1), z=7)
    assert s1 == s2 and len(s1) == 5 and all(0 <= r["x"] < 1 and r["z"] == 7 for r in s1)
    rng = np.random.default_rng(3)
    assert [r["x"] for r in s1] == list(rng.uniform(0, 1, 5))
    with pytest.raises(OptionError):
        sample(0, x=Uniform(0, 1))


@pytest.mark.parametrize("text, want", [
    ("0:1:3", [0.0, 0.5, 1.0]), ("1,2,5", [1, 2, 5]), ("1..4", [1, 2, 3, 4]),
    ("2.5", [2.5]), ("-1e-3,2", [-0.001, 2]),
    ("uniform(0,0.3)", Uniform(0.0, 0.3)), ("normal(1, 0.1)", Normal(1.0, 0.1)),
])
def test_parse_values(text, want):
    assert parse_values(text) == want


@pytest.mark.parametrize("text", ["1:2", "a,b", "3..1", "uniform(1,0)", "normal(0,-1)", ""])
def test_parse_values_refuses(text):
    with pytest.raises(OptionError):
        parse_values(text)


# -- the batched block contract --------------------------------------------------------
# For every block class with a batched form: M instances (differing in their
# batch_varying parameters) called once on (M, width) arrays give the rows that
# M single calls give.
BATCH_CASES = {
    "Constant": [dict(value=[1.0, 2.0])] * 3,
    "Step": [dict(time=0.5, initial=[0.0, 1.0], final=2.0)] * 3,
    "Sine": [dict(amplitude=2.0, frequency=3.0, phase=0.1, bias=0.5)] * 3,
    "Saturation": [dict(lower=-1, upper=1), dict(lower=-0.2, upper=0.3), dict(lower=0, upper=5)],
    "Delay": [dict(delay=0.3, initial=0.0), dict(delay=0.3, initial=1.0),
              dict(delay=0.3, initial=-2.0, buffer=16)],
    # (runs with delays of their own: each looks the shared history up at its t - tau;
    # histories of 8 points, so the batch's drops only what the longest delay no
    # longer needs)
    "Delay:taus": [dict(delay=0.3, initial=0.0, buffer=8), dict(delay=0.125, initial=1.0,
                   buffer=8), dict(delay=0.45, initial=-2.0, buffer=8)],
    "Ramp": [dict(slope=[1.0, -2.0], start=0.3, initial=[0.5, 0.0])] * 3,
    "Pulse": [dict(amplitude=[1.0, 2.0], period=0.3, duty_cycle=40, phase_delay=0.1)] * 3,
    "SignalGenerator": [dict(waveform="triangle", amplitude=[1.0, 0.5], frequency=2.0,
                             bias=[0.0, 0.1])] * 3,
    "FromTable": [dict(time=[0.0, 0.4, 1.0], values=[[0.0, 1.0], [1.0, 3.0], [0.5, 0.0]],
                       extrapolation="linear")] * 3,
    "Clock": [dict()] * 3,
    "Product": [dict(inputs="*/*")] * 3,
    "Product:collapse": [dict(inputs="/")] * 3,
    # blocks with modes: the modes (M, width), and each run's thresholds where they vary
    "Abs": [dict()] * 3,
    "Sign": [dict()] * 3,
    "DeadZone": [dict(start=-0.5, end=0.5), dict(start=-1.0, end=0.2), dict(start=0.0, end=0.0)],
    "Relay": [dict(on_point=0.5, off_point=-0.5), dict(on_value=2.0, off_value=-1.0),
              dict(on_point=1.0, off_point=0.2, on_value=3.0)],
    "Switch": [dict(threshold=0.0), dict(threshold=0.5), dict(threshold=-1.0)],
    "Switch:strict": [dict(criteria=">", threshold=t) for t in (0.0, 0.3, -0.3)],
    "Switch:nonzero": [dict(criteria="!=0")] * 3,
    "MinMax": [dict(function="max", inputs=3)] * 3,
    "MinMax:reduce": [dict(function="min", inputs=1)] * 3,
    "Quantizer": [dict(interval=0.5), dict(interval=0.25), dict(interval=1.5)],
    "Lookup1D": [dict(x=[-1.0, 0.0, 1.5], y=[0.0, 1.0, -1.0], extrapolation="linear")] * 3,
    "Lookup1D:nearest": [dict(x=[-1.0, 0.0, 1.5], y=[0.0, 1.0, -1.0],
                              interpolation="nearest")] * 3,
    "Lookup1D:next": [dict(x=[-1.0, 0.0, 1.5], y=[0.0, 1.0, -1.0], interpolation="next")] * 3,
    "Lookup2D": [dict(x=[-1.0, 0.0, 1.0], y=[-1.0, 2.0],
                      z=[[0.0, 1.0], [2.0, 3.0], [1.0, -1.0]])] * 3,
    # discrete blocks: held outputs and states (M, width), per-run initial values,
    # gains, limits and matrices (stacked where they differ, shared where not)
    "ZeroOrderHold": [dict(sample_time=0.1, initial=v) for v in (0.0, 1.0, -2.0)],
    "UnitDelay": [dict(sample_time=0.1, offset=0.05, initial=v) for v in (0.0, 1.0, -2.0)],
    "DiscreteTransferFunction": [dict(num=[1.0, 0.5], den=[1.0, -0.8, 0.1], sample_time=0.1),
                                 dict(num=[0.3, 0.2], den=[1.0, -0.5, 0.2], sample_time=0.1),
                                 dict(num=[1.0, 0.0], den=[1.0, 0.9, 0.3], sample_time=0.1)],
    "DiscreteTransferFunction:shared": [dict(num=[0.5, 1.0, 0.5], den=[1.0, -0.8, 0.1],
                                             sample_time=0.2)] * 3,
    "DiscreteStateSpace": [dict(A=[[0.9, 0.1], [-0.2, 0.8]], B=[[1.0, 0.0], [0.5, 1.0]],
                                C=[[1.0, -1.0]], D=[[0.1, 0.0]], x0=[1.0, 0.0], sample_time=0.1),
                           dict(A=[[0.5, 0.0], [0.3, 0.7]], B=[[0.2, 0.1], [0.0, 1.0]],
                                C=[[0.0, 2.0]], D=[[0.0, 0.3]], x0=[0.0, -1.0], sample_time=0.1),
                           dict(A=[[0.9, 0.1], [-0.2, 0.8]], B=[[1.0, 0.0], [0.5, 1.0]],
                                C=[[1.0, -1.0]], D=[[0.1, 0.2]], sample_time=0.1)],
    "DiscreteIntegrator": [dict(method="trapezoidal", gain=g, lower=lo, upper=0.7,
                                sample_time=0.1, x0=0.1) for g, lo in ((1.0, -0.5),
                                                                      (3.0, -2.0), (-2.0, 0.0))],
    "DiscreteIntegrator:forward": [dict(gain=g, upper=1.0, sample_time=0.1)
                                   for g in (1.0, 2.0, 0.5)],
    "DiscreteIntegrator:backward": [dict(method="backward_euler", gain=2.0, x0=x0,
                                         lower=-1.0, sample_time=0.1) for x0 in (0.0, 0.5, -1.0)],
    "Memory": [dict(initial=v) for v in (0.0, 1.0, -2.0)],
    "FromExpression": [dict(expression="c * sin(2*t) + t", constants={"c": 0.5})] * 3,
    "FromExpression:constants": [dict(expression="c * sin(w*t) + (t > c)",
                                      constants={"c": c, "w": w})
                                 for c, w in ((0.5, 2.0), (0.2, 1.0), (0.8, 3.0))],
    "FromExpression:vector": [dict(expression="[sin(t), k * t]", constants={"k": 2.0},
                                   let={"s": "t * t"})] * 3,
    "Integrator": [dict(lower=lo, upper=hi, x0=x0) for lo, hi, x0 in ((-0.5, 0.5, 0.0),
                                                                      (-1.0, 0.2, 0.1),
                                                                      (0.0, 2.0, 1.0))],
    # resets: each run's own (to its own x0, or to the input), limits or not
    "Integrator:reset": [dict(reset="rising", x0=x0) for x0 in (0.0, 1.0, -1.0)],
    "Integrator:reset_input": [dict(reset="either", reset_to="input", lower=-1.0, upper=hi)
                               for hi in (1.0, 2.0, 0.5)],
    "Backlash": [dict(deadband=d, initial=y0) for d, y0 in ((1.0, 0.0), (0.4, 0.5), (2.0, -1.0))],
    "RateLimiter": [dict(rising=r, falling=f) for r, f in ((1.0, -1.0), (5.0, -0.5),
                                                          (float("inf"), -2.0))],
    "RateLimiter:initial": [dict(rising=2.0, falling=-3.0, initial=y0) for y0 in (0.0, 1.0, -1.0)],
    # PIDs: limited (each anti-windup scheme, the gains and limits per run) and discrete
    "PID": [dict(Kp=kp, Ki=ki, Kd=0.05, N=20.0, lower=lo, upper=1.0)
            for kp, ki, lo in ((2.0, 1.0, -1.0), (1.0, 3.0, -0.5), (0.5, 0.2, -2.0))],
    "PID:clamping": [dict(Kp=kp, Ki=2.0, b=b, lower=-0.8, upper=0.8, anti_windup="clamping")
                     for kp, b in ((2.0, 0.0), (1.0, 0.0), (3.0, 0.0))],
    "PID:back_calculation": [dict(Kp=1.0, Ki=ki, Kd=0.1, c=0.5, lower=-1.0, upper=1.0, Kb=kb,
                                  anti_windup="back_calculation", form="ideal")
                             for ki, kb in ((1.0, 1.0), (2.0, 0.5), (0.5, 3.0))],
    "PID:discrete": [dict(Kp=kp, Ki=1.0, Kd=0.02, N=30.0, lower=-1.0, upper=up,
                          anti_windup="clamping", sample_time=0.1)
                     for kp, up in ((2.0, 1.0), (1.0, 0.5), (4.0, 2.0))],
    "BandLimitedWhiteNoise": [dict(power=0.1, sample_time=0.1, seed=s) for s in (1, 2, 3)],
    "UniformNoise": [dict(lower=-1, upper=2, sample_time=0.1, seed=s) for s in (4, 5, 6)],
}


#: Types whose instances say whether they are batched (a limited or resettable
#: Integrator is; the linear one is fused, never called).
INSTANCE_BATCHED = ("Integrator",)


def test_every_batched_block_has_a_contract_case():
    batched = sorted([n for n, cls in block_types().items() if cls.batched]
                     + list(INSTANCE_BATCHED))
    assert batched == sorted({c.split(":")[0] for c in BATCH_CASES})


@pytest.mark.parametrize("case", sorted(BATCH_CASES))
@pytest.mark.parametrize("width", [1, 2, 3])
def test_batched_calls_equal_single_calls(case, width):
    type_name = case.split(":")[0]
    cls = block_types()[type_name]
    cases = BATCH_CASES[case]
    if type_name in ("Constant", "Step", "Ramp", "Pulse", "SignalGenerator", "FromTable",
                     "DiscreteStateSpace") and width != 2 \
            or type_name in ("Clock", "DiscreteTransferFunction") and width != 1 \
            or case in ("FromExpression", "FromExpression:constants") and width != 1 \
            or case == "FromExpression:vector" and width != 2:
        pytest.skip("width fixed by the parameters")
    if type_name == "Sine" and width != 1:
        cases = [dict(c, amplitude=[2.0] * width) for c in cases]
    if type_name == "BandLimitedWhiteNoise":
        cases = [dict(c, power=[0.1] * width) for c in cases]
    if type_name == "UniformNoise":
        cases = [dict(c, lower=[-1] * width, upper=[2] * width) for c in cases]
    runs = [cls(**c) for c in cases]
    m = len(runs)
    for b in runs:
        ins = {p: width for p in b.inputs}
        outs = {p: (w if w is not None else width)
                for p, w in b.output_widths(ins).items()}
        b.configure(ins, outs)
    b0 = runs[0]
    assert b0.batched and b0.batch_compatible(runs)
    assert all(same_params(r.params, b0.params, b0.batch_varying) for r in runs)
    rng = np.random.default_rng(0)
    wb = b0.start_batch(0.0, runs)
    ws = [r.start(0.0) for r in runs]
    nw = int(b0.n_witnesses)
    ns = int(b0.n_states)
    for step, t in enumerate(np.linspace(0.0, 1.0, 41)):
        u = tuple(rng.normal(size=(m, width)) * 2 for _ in b0.inputs)
        xb = rng.normal(size=(m, ns))
        yb = tuple(np.zeros((m, w)) for w in b0.outputs.values())
        hit = None
        if b0.sample_time is not None:
            ts, offset = b0.sample_time
            tick = int(round((t - offset) / ts))
            if tick >= 0 and abs(offset + tick * ts - t) < 1e-9:
                hit = tick
                b0.on_sample(t, tick, u, wb)
                for k, r in enumerate(runs):
                    r.on_sample(t, tick, tuple(a[k] for a in u), ws[k])
        if b0.has_hook("update_mode"):
            xs = xb.copy()          # (the single runs' own states: a reset acts on them)
            rb = b0.update_mode(t, xb, u, wb)
            reset = [k for k, r in enumerate(runs)
                     if r.update_mode(t, xs[k], tuple(a[k] for a in u), ws[k]) == "reset"]
            assert np.array_equal(xb, xs), (type_name, "states after update_mode", step)
            assert (rb == "reset") == bool(reset)
            if reset:               # the runs reset, named for their events
                assert list(getattr(wb, "reset_runs", range(m))) == reset
        b0.output(t, xb, u, yb, wb)
        for k, r in enumerate(runs):
            ys = tuple(np.zeros(w) for w in r.outputs.values())
            r.output(t, xb[k], tuple(a[k] for a in u), ys, ws[k])
            for a, b in zip(yb, ys):
                assert np.array_equal(a[k], b), (type_name, step, k)
        if b0.has_hook("update_mode") and b0.unlocked_outputs():
            # location off: the branch chosen from these inputs, the modes kept
            u = tuple(rng.normal(size=(m, width)) * 2 for _ in b0.inputs)
            b0.output_unlocked(t, xb, u, yb, wb)
            for k, r in enumerate(runs):
                ys = tuple(np.zeros(w) for w in r.outputs.values())
                r.output_unlocked(t, xb[k], tuple(a[k] for a in u), ys, ws[k])
                for a, b in zip(yb, ys):
                    assert np.array_equal(a[k], b), (type_name, "unlocked", step, k)
        if nw:
            wv = np.zeros((m, nw))
            b0.witness(t, xb, u, wb, wv)
            for k, r in enumerate(runs):
                w1 = np.zeros(nw)
                r.witness(t, xb[k], tuple(a[k] for a in u), ws[k], w1)
                assert np.array_equal(wv[k], w1)
        if ns:
            db = np.zeros((m, ns))
            b0.derivative(t, xb, u, db, wb)
            for k, r in enumerate(runs):
                d1 = np.zeros(ns)
                r.derivative(t, xb[k], tuple(a[k] for a in u), d1, ws[k])
                assert np.array_equal(db[k], d1), (type_name, "derivative", step, k)
        if hit is not None and b0.has_hook("on_update"):
            b0.on_update(t, hit, u, wb)
            for k, r in enumerate(runs):
                r.on_update(t, hit, tuple(a[k] for a in u), ws[k])
        if b0.has_hook("on_step"):
            b0.on_step(t, xb, u, wb)
            for k, r in enumerate(runs):
                r.on_step(t, xb[k], tuple(a[k] for a in u), ws[k])


def test_function_batched_when_elementwise():
    cls = block_types()["Function"]
    runs = [cls(expression="th*sin(u) + u**3 - t", constants={"th": 0.5}) for _ in range(3)]
    for b in runs:
        b.configure({"in": 1}, {"out": 1})
    assert runs[0].batched
    work = runs[0].start_batch(0.0, runs)
    u = np.array([[0.3], [-1.2], [2.0]])
    y = np.zeros((3, 1))
    runs[0].output(0.7, np.zeros((3, 0)), (u,), (y,), work)
    for k, r in enumerate(runs):
        ys = np.zeros(1)
        r.output(0.7, np.zeros(0), (u[k],), (ys,), r.start(0.0))
        assert y[k, 0] == pytest.approx(ys[0], rel=1e-15, abs=0)
    # other constants: bound per run, a column each
    other = [cls(expression="th*sin(u) + u**3 - t", constants={"th": th})
             for th in (0.5, 2.0, -1.0)]
    for b in other:
        b.configure({"in": 1}, {"out": 1})
    assert same_params(other[1].params, other[0].params, other[0].batch_varying)
    assert other[0].batch_compatible(other)
    work = other[0].start_batch(0.0, other)
    other[0].output(0.7, np.zeros((3, 0)), (u,), (y,), work)
    for k, r in enumerate(other):
        ys = np.zeros(1)
        r.output(0.7, np.zeros(0), (u[k],), (ys,), r.start(0.0))
        assert y[k, 0] == pytest.approx(ys[0], rel=1e-15, abs=0)
    # ... unless the expression could mix them (a constant vector, whole) or the
    # constants' shapes differ
    for a, b in ((dict(expression="K*u", constants={"K": [1.0]}),
                  dict(expression="K*u", constants={"K": [3.0]})),
                 (dict(expression="K*u", constants={"K": 1.0}),
                  dict(expression="K*u", constants={"K": [1.0]}))):
        pair = [cls(**a), cls(**b)]
        for r in pair:
            r.configure({"in": 1}, {"out": 1})
        assert pair[0].batched and not pair[0].batch_compatible(pair)
    # branches, vectors and local definitions stay run by run
    for kw in (dict(expression="u if u > 0 else -u"), dict(expression="u", inputs={"u": 2}),
               dict(expression="d", let={"d": "2*u"})):
        b = cls(**kw)
        w = 2 if "inputs" in kw else 1
        b.configure({"in": w} if "inputs" not in kw else {"u": w}, {"out": w})
        assert not b.batched


#: Systems of expressions given (x, u) column by column in a batch; the Observer and
#: ASDSplit those of Example 6 (diagrams/nonlinear.yaml), with a second input and output.
SYSTEM_CASES = {
    "NonlinearSystem": dict(f=["x[1]", "-k[0]*sin(x[0]) - c*x[1] + u[0]*where(u[1] > 0, 1, -1)"],
                            h="[x[0] + u[1], t*x[1]]", x0=[0.3, -0.2], inputs=2,
                            constants={"k": [9.81, 1.0], "c": 0.5}),
    "Observer": dict(f="[-x[0] - (1 + th)*x[0]**3, x[0] - 2*x[1]]", b=[[1, 0], [0.5, 1]],
                     c=[[1, 0], [0, 1]], x0=[0.1, 0.0], constants={"th": 0.2}),
    "ASDSplit": dict(f="[-x[0] - (1 + th)*x[0]**3, x[0] - 2*x[1]]", b=[[1, 0], [0.5, 1]],
                     c=[[1, 0.5]], x0=[0.1, 0.0], constants={"th": 0.2}),
}


@pytest.mark.parametrize("type_name", sorted(SYSTEM_CASES))
def test_systems_of_expressions_batched_when_columnwise(type_name):
    """NonlinearSystem, Observer and ASDSplit compute M runs in one call where their
    expressions are elementwise over indexed arguments: each row equals its single
    call (to round-off: numpy's functions over columns against Python floats)."""
    cls = block_types()[type_name]
    m = 4
    case = SYSTEM_CASES[type_name]
    for varying in (False, True):
        # the runs' constants (a scalar and a vector) and initial states differ
        kws = [dict(case) for _ in range(m)]
        if varying:
            for k, kw in enumerate(kws):
                kw["x0"] = [0.1 * k, -0.2]
                kw["constants"] = {name: np.asarray(v, dtype=float) * (1 + 0.5 * k)
                                   for name, v in case["constants"].items()}
        _check_system_batch(cls, [cls(**kw) for kw in kws], varying)


def _check_system_batch(cls, runs, varying):
    m = len(runs)
    b0 = runs[0]
    for b in runs:
        ins = {p: w for p, w in b.expected_input_widths().items()}
        b.configure(ins, b.output_widths(ins))
    assert b0.batched and not cls.batched
    assert all(same_params(r.params, b0.params, b0.batch_varying) for r in runs)
    assert b0.batch_compatible(runs)
    work = b0.start_batch(0.0, runs)
    assert (work is not None) == varying
    rng = np.random.default_rng(3)
    n = b0.n_states
    for t in (0.0, 0.37, 1.5):
        x = rng.normal(size=(m, n))
        u = tuple(rng.normal(size=(m, w)) for w in b0.inputs.values())
        yb = tuple(np.zeros((m, w)) for w in b0.outputs.values())
        dxb = np.zeros((m, n))
        b0.output(t, x, u, yb, work)
        b0.derivative(t, x, u, dxb, work)
        for k, r in enumerate(runs):
            ys = tuple(np.zeros(w) for w in r.outputs.values())
            dx = np.zeros(n)
            uk = tuple(a[k] for a in u)
            r.output(t, x[k], uk, ys, None)
            r.derivative(t, x[k], uk, dx, None)
            for a, b in zip(yb, ys):
                np.testing.assert_allclose(a[k], b, rtol=1e-14, atol=1e-15)
            np.testing.assert_allclose(dxb[k], dx, rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize("kw", [
    dict(f="-x[0] if x[0] > 0 else x[0]"),              # a branch
    dict(f="-x"),                                        # the whole state
    dict(f="-sum(x)"),                                   # a reduction over it
    dict(f="-K*x[0]", constants={"K": [1.0]}),           # a constant vector, whole
    dict(f="-x[0:1]"),                                   # a slice
    dict(f="-d", let={"d": "x[0]"}),                     # local definitions
    dict(f=lambda t, x, u: -x),                          # a callable
])
def test_systems_of_expressions_run_by_run_otherwise(kw):
    b = block_types()["NonlinearSystem"](x0=[1.0], inputs=0, **kw)
    b.configure({}, b.output_widths({}))
    assert not b.batched


def test_example6_ensemble_calls_every_block_batched():
    """Example 6 over the saturation level: its Observer, ASDSplit, Function and plant
    (systems of expressions), the delay, the sines and the saturation (its limits per
    run) computed for every run at once, no block run by run; with location off (each
    run's own steps) each run equals its single run to round-off; so over theta_hat, a
    constant of their expressions, bound per run."""
    path = os.path.join(ROOT, "diagrams", "nonlinear.yaml")
    runs = [{"a": 2.0}, {"a": 0.5}, {"a": 1.0}]
    opts = dict(solver="rk4", dt=1e-3, t_final=0.5, output_interval=0.01,
                zero_crossings=False)
    plan = blocksim.compile_diagram(blocksim.load(path, overrides=runs[0]))
    diagrams = [plan.diagram] + [blocksim.load(path, overrides=r) for r in runs[1:]]
    assert all(configure_like(plan, d) is None for d in diagrams[1:])
    assert BatchContext(plan, 0.0, diagrams).looped == []
    ens = blocksim.simulate_ensemble(path, runs, backend="interpreted", **opts)
    assert ens.stats["mode"] == "batched" and ens.stats["batches"] == 1
    for i, p in enumerate(runs):
        alone = single(path, p, backend="interpreted", **opts)
        assert max_diff(ens, i, alone) <= 1e-12
    assert np.ptp(ens["u"][:, -1]) > 1e-3       # (the limits make the runs differ)
    runs = [{"a": 2.0, "theta_hat": th} for th in (0.0, 0.1, -0.3)]
    others = [plan.diagram] + [blocksim.load(path, overrides=r) for r in runs[1:]]
    assert all(configure_like(plan, d) is None for d in others[1:])
    assert BatchContext(plan, 0.0, others).looped == []
    ens = blocksim.simulate_ensemble(path, runs, backend="interpreted", **opts)
    assert ens.stats["batches"] == 1
    for i, p in enumerate(runs):
        assert max_diff(ens, i, single(path, p, backend="interpreted", **opts)) <= 1e-12
    assert np.ptp(ens["y"][:, -1]) > 1e-6


def test_runs_with_delays_of_their_own_equal_the_runs_called_one_by_one(monkeypatch):
    """Example 6 over the input delay tau: the delay batched, each run looking the
    shared history up at its own t - tau, equals the same batch with the delay called
    run by run (the same steps: every run's breakpoints t0 + tau and replays are the
    batch's), to round-off."""
    from blocksim.blocks.delay import Delay

    path = os.path.join(ROOT, "diagrams", "nonlinear.yaml")
    runs = [{"tau": 0.1}, {"tau": 0.05}, {"tau": 0.23}]
    opts = dict(solver="rk4", dt=1e-3, t_final=0.6, output_interval=0.01)
    plan = blocksim.compile_diagram(blocksim.load(path, overrides=runs[0]))
    diagrams = [plan.diagram] + [blocksim.load(path, overrides=r) for r in runs[1:]]
    assert all(configure_like(plan, d) is None for d in diagrams[1:])
    assert BatchContext(plan, 0.0, diagrams).looped == []
    batched = blocksim.simulate_ensemble(path, runs, backend="interpreted", **opts)
    # (each run's switch at t0 + tau splits the others' steps: the summary says so)
    assert any("share their steps" in w for w in batched.stats["warnings"])
    monkeypatch.setattr(Delay, "batch_varying", ("initial", "buffer"))
    assert BatchContext(plan, 0.0, diagrams).looped == ["plant.delay"]
    looped = blocksim.simulate_ensemble(path, runs, backend="interpreted", **opts)
    assert batched.stats["batches"] == looped.stats["batches"] == 1
    for i in range(len(runs)):
        assert max_diff(batched, i, {n: looped[n][i] for n in looped.signals}) <= 1e-12
    assert np.ptp([batched["y"][i][-1] for i in range(len(runs))]) > 1e-3   # (they differ)


def test_to_dataframe_one_row_per_run(path):
    pd = pytest.importorskip("pandas")
    ens = blocksim.simulate_ensemble(path, grid(k=[1.0, 2.0]), zero_crossings=False,
                                     t_final=0.5)
    df = ens.to_dataframe()
    assert isinstance(df, pd.DataFrame) and len(df) == 2
    assert df["k"].tolist() == [1.0, 2.0] and (df["status"] == "ok").all()


def test_algebraic_loops_solved_at_run_time_are_refused():
    import os

    path = os.path.join(os.path.dirname(__file__), "..", "diagrams", "examples",
                        "algebraic_loop.yaml")
    with pytest.raises(OptionError, match="algebraic loops"):
        blocksim.simulate_ensemble(path, [{}], algebraic_loops="solve", t_final=0.1)


def test_same_params_compares_by_value_all_the_way_down():
    big = np.zeros((50, 50))
    other = big.copy()
    other[25, 25] = 1.0          # repr() of both is the same truncated text
    assert same_params({"c": {"A": big}}, {"c": {"A": big.copy()}})
    assert not same_params({"c": {"A": big}}, {"c": {"A": other}})
    assert same_params({"s": "+-", "v": [1, 2.0]}, {"s": "+-", "v": [1.0, 2]})
    assert not same_params({"s": "+-"}, {"s": "-+"})
    assert not same_params({"f": len}, {"f": abs}) and same_params({"f": len}, {"f": len})
    assert same_params({"k": 1, "seed": 1}, {"k": 1, "seed": 2}, skip=("seed",))
    assert not same_params({"x": [[1, 2], [3]]}, {"x": [[1, 2], [4]]})


def test_auto_runs_each_run_alone_on_numba_where_it_pays(path, monkeypatch):
    from blocksim.compile import backends
    from blocksim.ensemble import simulate as ens_sim
    from blocksim.simulate import simulation_options

    plan = blocksim.compile_diagram(blocksim.load(path))
    opts = simulation_options(plan.diagram, t_final=2.0, output_interval=0.05)
    monkeypatch.setattr(backends, "numba_available", lambda: True)
    assert ens_sim._numba_pays(plan, opts, 2000)          # 400 000 steps
    assert not ens_sim._numba_pays(plan, opts, 4)         # 800 steps: batches
    adaptive = simulation_options(plan.diagram, solver="RK45", t_final=2.0)
    assert not ens_sim._numba_pays(plan, adaptive, 2000)
    # location off: the loop switches at its accepted points itself
    off = simulation_options(plan.diagram, t_final=2.0, output_interval=0.05,
                             zero_crossings=False)
    assert ens_sim._numba_pays(plan, off, 2000)
    # ... but not where a block's modes are not numba's (Backlash chooses its mode at
    # every breakpoint: each switch would return to the driver; batches are faster)
    lash = blocksim.load(path)
    lash.add("lash", "Backlash", deadband=0.1)
    lash.connect("p.out", "lash.in")
    lash_plan = blocksim.compile_diagram(lash)
    off = simulation_options(lash_plan.diagram, t_final=2.0, output_interval=0.05,
                             zero_crossings=False)
    assert not ens_sim._numba_pays(lash_plan, off, 2000)
    monkeypatch.setattr(backends, "numba_available", lambda: False)
    assert not ens_sim._numba_pays(plan, opts, 2000)


def test_a_zeno_run_fails_alone():
    """Bouncing balls of three restitutions over 8 s: with e = 0.5 the impacts pile up
    at t0 (1 + e) / (1 - e) = 4.28 s (t0 = sqrt(2 h0 / g)); that run is marked failed
    with the Zeno message naming its block, and the others equal their single runs."""
    import os

    path = os.path.join(os.path.dirname(__file__), "..", "diagrams", "examples",
                        "bouncing_ball.yaml")
    runs = [{"restitution": 0.8}, {"restitution": 0.5}, {"restitution": 0.9}]
    ens = blocksim.simulate_ensemble(path, runs, t_final=8.0, output_interval=0.01)
    assert ens.ok.tolist() == [True, False, True]
    assert ens.status[1].startswith("failed") and "Zeno" in ens.errors[1]
    assert "vel" in ens.errors[1]
    t_rest = np.sqrt(2 * 10 / 9.81) * 1.5 / 0.5
    assert float(ens.errors[1].split("up to t = ")[1].split(";")[0]) < t_rest
    for i in (0, 2):
        alone = blocksim.simulate(blocksim.load(path, overrides=runs[i]), t_final=8.0,
                                  output_interval=0.01)
        assert np.max(np.abs(ens["x"][i] - alone["x"])) < 1e-9


MODED = """\
blocksim: 1
name: moded
parameters:
  on: 0.4          # relay on point
  q: 0.25          # quantizer interval
  th: 0.0          # switch threshold
  dz: 0.3          # dead zone half-width
simulation: {t_final: 1.0, solver: rk4, dt: 0.01}
blocks:
  sine: {type: Sine, amplitude: 1.2, frequency: 2.0}
  cos: {type: Sine, amplitude: 0.9, frequency: 1.5, phase: 1.0}
  relay: {type: Relay, on_point: on, off_point: -on, on_value: 1.0, off_value: -1.0}
  quant: {type: Quantizer, interval: q}
  sw: {type: Switch, threshold: th}
  dead: {type: DeadZone, start: -dz, end: dz}
  abs: {type: Abs}
  sign: {type: Sign}
  mm: {type: MinMax, function: max, inputs: 2}
  lut: {type: Lookup1D, x: [-1.0, 0.0, 1.0], y: [1.0, -0.5, 2.0]}
  lut2: {type: Lookup2D, x: [-1.0, 1.0], y: [-1.0, 0.0, 1.0],
         z: [[0.0, 1.0, 0.5], [2.0, -1.0, 1.0]]}
  sum: {type: Sum, signs: "+++++++++"}
  int: {type: Integrator}
connections:
  - sine.out -> relay.in, quant.in, sw.in1, dead.in, abs.in, mm.in1, lut.in, lut2.in1
  - cos.out -> sw.control, sign.in, mm.in2, lut2.in2
  - quant.out -> sw.in2
  - relay.out -> sum.in1
  - sw.out -> sum.in2
  - dead.out -> sum.in3
  - abs.out -> sum.in4
  - sign.out -> sum.in5
  - mm.out -> sum.in6
  - lut.out -> sum.in7
  - lut2.out -> sum.in8
  - quant.out -> sum.in9
  - sum.out -> int.in
signals:
  y: int.out
  relay: relay.out
  sw: sw.out
"""


MEMORY = """\
blocksim: 1
name: memory
parameters:
  kp: 2.0          # PID gain
  lim: 0.8         # PID output limit
  d: 0.4           # backlash deadband
  rate: 2.0        # rate limit
  y0: 0.0          # memory's initial output
simulation: {t_final: 1.0, solver: rk4, dt: 0.01}
blocks:
  sine: {type: Sine, amplitude: 1.2, frequency: 2.0}
  tri: {type: SignalGenerator, waveform: triangle, frequency: 1.5, amplitude: 0.9}
  pid: {type: PID, Kp: kp, Ki: 1.0, Kd: 0.05, N: 30.0, b: 0.0, lower: -lim, upper: lim,
        anti_windup: clamping}
  pidd: {type: PID, Kp: kp, Ki: 0.5, lower: -lim, upper: lim, sample_time: 0.05}
  lash: {type: Backlash, deadband: d}
  rl: {type: RateLimiter, rising: rate, falling: -rate}
  mem: {type: Memory, initial: y0}
  dint: {type: DiscreteIntegrator, method: trapezoidal, gain: kp, lower: -lim, upper: lim,
         sample_time: 0.05}
  ud: {type: UnitDelay, sample_time: 0.05, initial: y0}
  held: {type: Integrator, lower: -lim, upper: lim}
  sum: {type: Sum, signs: "++++++++"}
  int: {type: Integrator}
connections:
  - sine.out -> pid.r, pidd.r, rl.in, mem.in, dint.in, ud.in, held.in
  - tri.out -> pid.y, pidd.y, lash.in
  - pid.u -> sum.in1
  - pidd.u -> sum.in2
  - lash.out -> sum.in3
  - rl.out -> sum.in4
  - mem.out -> sum.in5
  - dint.out -> sum.in6
  - ud.out -> sum.in7
  - held.out -> sum.in8
  - sum.out -> int.in
signals:
  y: int.out
  pid: pid.u
  rl: rl.out
"""

BATCHED_DIAGRAMS = {
    # blocks with modes: their thresholds varied
    "modes": (MODED, [{}, {"on": 0.1, "q": 0.5, "th": 0.3, "dz": 0.05},
                      {"on": 0.9, "q": 0.1, "th": -0.4}],
              ("Abs", "Sign", "DeadZone", "Relay", "Switch", "MinMax", "Quantizer",
               "Lookup1D", "Lookup2D")),
    # blocks with memory: gains, limits, deadband, rates and initial outputs varied
    "memory": (MEMORY, [{}, {"kp": 1.0, "lim": 0.5, "d": 0.2, "rate": 4.0, "y0": 1.0},
                        {"kp": 3.0, "lim": 1.5, "d": 0.8, "rate": 1.0, "y0": -0.5}],
               ("PID", "Backlash", "RateLimiter", "Memory", "DiscreteIntegrator",
                "UnitDelay", "Integrator")),
}


@pytest.mark.parametrize("location", [True, False], ids=["location_on", "location_off"])
@pytest.mark.parametrize("diagram", sorted(BATCHED_DIAGRAMS))
def test_blocks_with_modes_or_memory_are_batched_and_equal_their_single_runs(
        diagram, location, tmp_path, monkeypatch):
    """Blocks with modes (Abs, Sign, DeadZone, Relay, Switch, MinMax, Quantizer, the
    lookup tables) and with memory (the limited and the discrete PID, Backlash,
    RateLimiter, Memory, DiscreteIntegrator, UnitDelay, a limited Integrator), their
    parameters varied per run: one batched call each (none run by run). Location off,
    each run of the batch equals the same run alone; located, the runs' crossings are
    the batch's steps (the summary says so), so the batch equals the same batch with
    these blocks called run by run, and each run switches as often as alone."""
    text, runs, types = BATCHED_DIAGRAMS[diagram]
    path = tmp_path / f"{diagram}.yaml"
    path.write_text(text)
    path = str(path)
    opts = dict(backend="interpreted", zero_crossings=location, output_interval=0.01)
    plan = blocksim.compile_diagram(blocksim.load(path, overrides=runs[0]))
    diagrams = [plan.diagram] + [blocksim.load(path, overrides=r) for r in runs[1:]]
    assert all(configure_like(plan, d) is None for d in diagrams[1:])
    assert BatchContext(plan, 0.0, diagrams).looped == []
    ens = blocksim.simulate_ensemble(path, runs, **opts)
    assert ens.stats["batches"] == 1 and ens.ok.all()
    assert np.ptp(ens["y"][:, -1]) > 1e-3
    alone = [single(path, p, **opts) for p in runs]
    shared = [w for w in ens.stats["warnings"] if "share their steps" in w]
    if not location:
        for i in range(len(runs)):
            assert max_diff(ens, i, alone[i]) <= 1e-12, i
        assert not shared
        return
    assert len(shared) == 1         # (the runs' crossings differ: the summary says so)
    # (switches counted per run: located ones, and those not located)
    assert list(ens.events + ens.unlocated) == [len(a.events) for a in alone]
    for name in types:      # (called run by run)
        monkeypatch.setattr(block_types()[name], "batch_compatible", lambda self, runs: False)
    assert len(BatchContext(plan, 0.0, diagrams).looped) == \
        sum(type(plan.diagram.blocks[n]).type_name in types for n in plan.called)
    looped = blocksim.simulate_ensemble(path, runs, **opts)
    for i in range(len(runs)):
        assert max_diff(ens, i, {n: looped[n][i] for n in looped.signals}) <= 1e-12, i
        if diagram == "modes":      # (within rk4's error at dt = 0.01; a memory's output
            # is the input at its last accepted step, which the other runs' crossings move)
            assert max_diff(ens, i, alone[i]) <= 1e-6, i


def test_a_batched_table_names_the_run_that_leaves_it(tmp_path):
    """A table with extrapolation "error" in a batch: the run whose input leaves it
    fails alone, named by its index; the others run on in the batch."""
    path = tmp_path / "table.yaml"
    path.write_text("""\
blocksim: 1
name: table
parameters:
  a: 0.5
simulation: {t_final: 1.0, solver: rk4, dt: 0.01}
blocks:
  sine: {type: Sine, amplitude: a, frequency: 2.0}
  lut: {type: Lookup1D, x: [-1.0, 0.0, 1.0], y: [1.0, -0.5, 2.0], extrapolation: error}
  int: {type: Integrator}
connections:
  - sine.out -> lut.in
  - lut.out -> int.in
signals:
  y: int.out
""")
    ens = blocksim.simulate_ensemble(str(path), [{"a": 0.5}, {"a": 1.5}, {"a": 0.8}],
                                     backend="interpreted")
    assert list(ens.ok) == [True, False, True]
    assert "block 'lut'" in ens.errors[1] and "outside the table" in ens.errors[1]
    assert ens.stats["batches"] == 2        # (the first batch stopped at the failure)


def test_discrete_controllers_are_batched_and_equal_their_single_runs():
    """bdsim's sampled PI loop over its gains: the zero-order hold and the discrete
    transfer function (its numerator differing per run) called once per batch, each
    run equal to the same run alone."""
    path = os.path.join(ROOT, "diagrams", "examples", "discrete_pi_zoh.yaml")
    runs = grid(Kp=[5.0, 10.0], Ki=[1.0, 3.0])
    opts = dict(solver="rk4", dt=0.01, t_final=3.0, backend="interpreted")
    plan = blocksim.compile_diagram(blocksim.load(path, overrides=runs[0]))
    diagrams = [plan.diagram] + [blocksim.load(path, overrides=r) for r in runs[1:]]
    assert all(configure_like(plan, d) is None for d in diagrams[1:])
    assert BatchContext(plan, 0.0, diagrams).looped == []
    ens = blocksim.simulate_ensemble(path, runs, **opts)
    assert ens.ok.all() and ens.stats["batches"] == 1
    for i, p in enumerate(runs):
        assert max_diff(ens, i, single(path, p, **opts)) <= 1e-12
    assert np.ptp(ens["y"][:, 150]) > 1e-3          # (t = 1.5 s: the gains tell)


def test_resets_are_batched_and_counted_per_run():
    """The bouncing ball from three heights: the reset integrator called once per
    batch, each run's bounces its own (events of kind "reset" per run, as many as
    the run alone has), its height within the solver's tolerance of the run alone."""
    path = os.path.join(ROOT, "diagrams", "examples", "bouncing_ball.yaml")
    runs = grid(h0=[10.0, 5.0, 2.0])
    opts = dict(backend="interpreted", t_final=4.0, output_interval=0.01)
    plan = blocksim.compile_diagram(blocksim.load(path, overrides=runs[0]))
    diagrams = [plan.diagram] + [blocksim.load(path, overrides=r) for r in runs[1:]]
    assert all(configure_like(plan, d) is None for d in diagrams[1:])
    assert BatchContext(plan, 0.0, diagrams).looped == []
    ens = blocksim.simulate_ensemble(path, runs, **opts)
    assert ens.ok.all() and ens.stats["batches"] == 1
    alone = [single(path, p, **opts) for p in runs]
    bounces = [len(a.event_times("vel", kind="reset")) for a in alone]
    assert list(ens.events) == bounces and len(set(bounces)) == 3     # (their own)
    for i in range(len(runs)):
        assert max_diff(ens, i, alone[i]) <= 1e-5, i


def test_from_expression_with_constants_of_its_own_batched_where_columnwise():
    """A FromExpression whose runs differ in their constants: batched where the
    expression keeps the runs apart (a scalar, arithmetic and single comparisons), run
    by run where it could mix them (a branch, a vector value, local definitions, a
    constant vector used whole, constants of different shapes); shared constants are
    always batched."""
    cls = block_types()["FromExpression"]

    def pair(**kw):
        a, b = kw.pop("a"), kw.pop("b")
        runs = [cls(constants=a, **kw), cls(constants=b, **kw)]
        return runs[0].batch_compatible(runs)

    assert pair(expression="c * sin(t) + (t > c)", a={"c": 0.5}, b={"c": 2.0})
    assert pair(expression="[sin(t), c]", a={"c": 1.0}, b={"c": 1.0})      # (shared)
    assert not pair(expression="c if t > 1 else 0", a={"c": 0.5}, b={"c": 2.0})
    assert not pair(expression="[sin(t), c]", a={"c": 1.0}, b={"c": 2.0})
    assert not pair(expression="d", let={"d": "c * t"}, a={"c": 1.0}, b={"c": 2.0})
    assert not pair(expression="sum(K) * t", a={"K": [1.0, 2.0]}, b={"K": [1.0, 3.0]})
    assert not pair(expression="K * t", a={"K": 1.0}, b={"K": [1.0]})
