"""Discontinuous blocks against analytic results and their documented recursions."""

import numpy as np
import pytest

import blocksim
from blocksim.errors import DiagramError, ParameterError

SOLVERS = [("rk4", 0.01), ("RK45", None)]


def run(d, t_final, solver="rk4", dt=0.01, **kw):
    return blocksim.simulate(d, t_final=t_final, solver=solver, dt=dt, **kw)


def through(block_type, source=("Sine", {}), **params):
    d = blocksim.Diagram()
    d.add("src", source[0], **source[1])
    d.add("b", block_type, **params)
    d.connect("src.out", "b.in")
    d.name_signal("u", "src.out")
    d.name_signal("y", "b.out")
    return d


# -- DeadZone ------------------------------------------------------------------
def test_dead_zone_matches_analytic():
    res = run(through("DeadZone", ("Sine", {"amplitude": 2.0}), start=-0.5, end=1.0), 7.0)
    u = res["u"]
    want = np.where(u > 1.0, u - 1.0, np.where(u < -0.5, u + 0.5, 0.0))
    np.testing.assert_array_equal(res["y"], want)


def test_dead_zone_vector_and_validation():
    src = ("Constant", {"value": [-2.0, 0.0, 3.0]})
    res = run(through("DeadZone", src, start=[-1, -1, -1], end=1.0), 0.02)
    np.testing.assert_array_equal(res["y"][-1], [-1.0, 0.0, 2.0])
    with pytest.raises(ParameterError, match="start"):
        blocksim.Diagram().add("d", "DeadZone", start=1, end=0)
    d = through("DeadZone", ("Constant", {"value": [1.0, 2.0]}), start=[-1, -1, -1])
    with pytest.raises(DiagramError, match="start"):
        blocksim.compile_diagram(d)


# -- RateLimiter ---------------------------------------------------------------
@pytest.mark.parametrize("solver,dt", SOLVERS)
def test_rate_limiter_step_gives_ramp(solver, dt):
    # A unit step at t = 0 from initial 0, rising 0.8/s: y = min(0.8 t, 1),
    # whatever the accepted steps are (the limit accumulates 0.8 * h).
    d = through("RateLimiter", ("Step", {"time": 0.0}), rising=0.8, falling=-2.0, initial=0.0)
    d.add("int", "Integrator")
    d.connect("b.out", "int.in")
    res = run(d, 2.0, solver, dt)
    np.testing.assert_allclose(res["y"], np.minimum(0.8 * res.t, 1.0), rtol=0, atol=1e-12)
    # Falling: from 1 down to 0 at t = 0, falling -2/s.
    d = through("RateLimiter", ("Step", {"time": 0.0, "initial": 1.0, "final": 0.0}),
                rising=1.0, falling=-2.0, initial=1.0)
    d.add("int", "Integrator")
    d.connect("b.out", "int.in")
    res = run(d, 1.5, solver, dt)
    np.testing.assert_allclose(res["y"], np.maximum(1 - 2 * res.t, 0.0), rtol=0, atol=1e-12)


@pytest.mark.parametrize("solver,dt", SOLVERS)
def test_rate_limiter_sees_a_jump_at_a_breakpoint_as_a_jump(solver, dt):
    # At the breakpoint t = 0.5 the block first sees the left limit u = 1, then
    # u(0.5) = 0 with no time elapsed: the descent starts at t = 0.5 exactly.
    d = through("RateLimiter", ("Step", {"time": 0.5, "initial": 1.0, "final": 0.0}),
                rising=1.0, falling=-2.0)
    res = run(d, 1.5, solver, dt)
    want = np.where(res.t <= 0.5, 1.0, np.maximum(1 - 2 * (res.t - 0.5), 0.0))
    np.testing.assert_allclose(res["y"], want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("solver,dt", SOLVERS)
def test_rate_limiter_follows_slow_input_and_the_major_step_recursion(solver, dt):
    # Slow: |du/dt| = 0.5 < 1, passed through unchanged.
    res = run(through("RateLimiter", ("Sine", {"amplitude": 0.5})), 5.0, solver, dt)
    np.testing.assert_array_equal(res["y"], res["u"])
    # Fast, location off: the documented recursion over the accepted steps, exactly.
    res = run(through("RateLimiter", ("Sine", {"amplitude": 2.0, "frequency": 3.0}),
                      rising=1.5, falling=-0.7), 5.0, solver, dt, zero_crossings=False)
    y = np.empty_like(res["u"])
    y[0] = res["u"][0]
    for k in range(1, len(y)):
        h = res.t[k] - res.t[k - 1]
        delta = res["u"][k] - y[k - 1]
        y[k] = (y[k - 1] + 1.5 * h if delta > 1.5 * h else
                y[k - 1] - 0.7 * h if delta < -0.7 * h else res["u"][k])
    np.testing.assert_array_equal(res["y"], y)
    assert np.all(np.diff(res["y"]) <= 1.5 * np.diff(res.t) + 1e-12)
    assert np.all(np.diff(res["y"]) >= -0.7 * np.diff(res.t) - 1e-12)


def test_rate_limiter_validation():
    add = blocksim.Diagram().add
    with pytest.raises(ParameterError, match="rising"):
        add("r", "RateLimiter", rising=0)
    with pytest.raises(ParameterError, match="falling"):
        add("r", "RateLimiter", falling=1)
    with pytest.raises(ParameterError, match="initial"):
        add("r", "RateLimiter", initial="x")


# -- Relay ---------------------------------------------------------------------
@pytest.mark.parametrize("solver,dt", SOLVERS)
def test_relay_hysteresis_on_a_sine(solver, dt):
    d = through("Relay", on_point=0.5, off_point=-0.5, on_value=3.0, off_value=-1.0)
    res = run(d, 13.0, solver, dt)
    t = res.t
    # sin t >= 0.5 first at pi/6; off again when sin t <= -0.5 at 7 pi/6.
    phase = np.mod(t, 2 * np.pi)
    on = (phase >= np.pi / 6) & (phase < 7 * np.pi / 6)
    near = np.min(np.abs(phase[:, None] - np.array([np.pi / 6, 7 * np.pi / 6])), axis=1) < 1e-9
    np.testing.assert_array_equal(res["y"][~near], np.where(on, 3.0, -1.0)[~near])


def test_relay_starts_off_and_thresholds():
    src = ("Constant", {"value": [0.2, 0.7, -0.7]})
    res = run(through("Relay", src, on_point=0.5, off_point=-0.5), 0.05)
    np.testing.assert_array_equal(res["y"][0], [0.0, 1.0, 0.0])
    # Equal points: a threshold, on at u >= point.
    src = ("Constant", {"value": [0.0, -1e-300]})
    res = run(through("Relay", src), 0.05)
    np.testing.assert_array_equal(res["y"][-1], [1.0, 0.0])
    with pytest.raises(ParameterError, match="off_point"):
        blocksim.Diagram().add("r", "Relay", on_point=0, off_point=1)
    with pytest.raises(ParameterError, match="on_point"):
        blocksim.Diagram().add("r", "Relay", on_point=[0, 1], off_value=[0, 0, 0])


# -- Switch --------------------------------------------------------------------
def switch(criteria, control, threshold=0.5):
    d = blocksim.Diagram()
    d.add("a", "Constant", value=[1.0, 2.0])
    d.add("b", "Constant", value=-1.0)
    d.add("c", "FromExpression", expression=control)
    d.add("s", "Switch", criteria=criteria, threshold=threshold)
    d.connect("a.out", "s.in1")
    d.connect("c.out", "s.control")
    d.connect("b.out", "s.in2")
    d.name_signal("y", "s.out")
    d.name_signal("c", "c.out")
    return d


@pytest.mark.parametrize("criteria,test", [(">=", lambda c: c >= 0.5),
                                           (">", lambda c: c > 0.5),
                                           ("!=0", lambda c: c != 0)])
def test_switch_criteria(criteria, test):
    d = switch(criteria, "floor(4*t)/4")  # exact values 0, 0.25, 0.5, ...
    res = run(d, 2.0, dt=0.05)
    want = np.where(test(res["c"])[:, None], [1.0, 2.0], [-1.0, -1.0])
    np.testing.assert_array_equal(res["y"], want)
    assert (res["c"] == 0.5).any()


def test_switch_validation():
    with pytest.raises(ParameterError, match="criteria"):
        blocksim.Diagram().add("s", "Switch", criteria="<")
    with pytest.raises(ParameterError, match="threshold"):
        blocksim.Diagram().add("s", "Switch", threshold=[1, 2])
    d = switch(">=", "array([t, t, t])")
    with pytest.raises(DiagramError, match="control"):
        blocksim.compile_diagram(d)
