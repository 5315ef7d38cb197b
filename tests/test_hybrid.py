"""Hybrid dynamics against closed-form truth: zero crossings, resets, delayed jumps.

Every case runs on each solver family (explicit fixed step, explicit adaptive,
implicit adaptive, LSODA) and the fixed-step methods keep their order.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import blocksim

EXAMPLES = Path(__file__).resolve().parents[1] / "diagrams" / "examples"
FAMILIES = [("rk4", dict(dt=1e-3)), ("RK45", dict(rtol=1e-10, atol=1e-12)),
            ("DOP853", dict(rtol=1e-10, atol=1e-12)), ("Radau", dict(rtol=1e-10, atol=1e-12)),
            ("BDF", dict(rtol=1e-10, atol=1e-12)), ("LSODA", dict(rtol=1e-10, atol=1e-12))]
FAMILY_IDS = [s for s, _ in FAMILIES]


def observed_order(errors, dts):
    return np.polyfit(np.log(dts), np.log(errors), 1)[0]


# -- thermostat ----------------------------------------------------------------------
A, T_AMB, HEAT = 0.45, 15.0, 5.0


def thermostat_truth(t_final=30.0):
    """Switching times and T(t) of the room, in closed form."""
    times, starts = [], [(0.0, 15.0, True)]
    t, temp, on = 0.0, 15.0, True
    while True:
        t_inf = T_AMB + HEAT / A if on else T_AMB
        target = 25.0 if on else 23.0
        t_next = t + np.log((temp - t_inf) / (target - t_inf)) / A
        if t_next > t_final:
            break
        times.append(t_next)
        t, temp, on = t_next, target, not on
        starts.append((t, temp, on))

    def T(tq):
        tq = np.asarray(tq, dtype=float)
        out = np.empty_like(tq)
        for i, (ts, T0, heating) in enumerate(starts):
            t_end = starts[i + 1][0] if i + 1 < len(starts) else np.inf
            sel = (tq >= ts) & (tq <= t_end)
            t_inf = T_AMB + HEAT / A if heating else T_AMB
            out[sel] = t_inf + (T0 - t_inf) * np.exp(-A * (tq[sel] - ts))
        return out
    return np.array(times), T


@pytest.fixture(scope="module")
def thermostat():
    return blocksim.load(EXAMPLES / "thermostat.yaml")


@pytest.mark.parametrize("solver,opts", FAMILIES, ids=FAMILY_IDS)
def test_thermostat_switches_where_the_closed_form_says(thermostat, solver, opts):
    times, T = thermostat_truth()
    assert len(times) == 18
    res = blocksim.simulate(thermostat, solver=solver, output_interval=0.01, **opts)
    got = res.event_times("heater")
    assert len(got) == 18
    # rk4 at dt = 1e-3 and the adaptive methods at rtol = 1e-10 (BDF, order <= 5
    # with a looser error estimate, at 1e-7)
    tol = {"rk4": 1e-10, "BDF": 1e-6, "LSODA": 1e-7}.get(solver, 1e-8)
    np.testing.assert_allclose(got, times, atol=tol)
    assert np.max(np.abs(res["T"] - T(res.t))) < 10 * tol
    # it cycles between 23 and 25 and the heater is 5 or 0
    assert res["T"].max() < 25 + 1e-8 and res["T"][res.t > 6].min() > 23 - 1e-8
    assert set(np.unique(res["h"])) == {0.0, 5.0}
    assert res.complete and not res.warnings


@pytest.mark.parametrize("solver,order,dts", [("euler", 1, [0.02, 0.01, 0.005]),
                                              ("heun", 2, [0.1, 0.05, 0.025]),
                                              ("rk4", 4, [0.2, 0.1, 0.05])])
def test_thermostat_keeps_the_fixed_step_order(thermostat, solver, order, dts):
    times, T = thermostat_truth(12.0)
    errors = []
    for dt in dts:
        res = blocksim.simulate(thermostat, t_final=12.0, solver=solver, dt=dt)
        errors.append(max(np.max(np.abs(res["T"] - T(res.t))),
                          np.max(np.abs(res.event_times("heater") - times))))
    assert observed_order(errors, dts) == pytest.approx(order, abs=0.3)


def test_thermostat_without_location_is_first_order_and_says_so(thermostat):
    res = blocksim.simulate(thermostat, solver="rk4", dt=1e-2, zero_crossings=False)
    times, _ = thermostat_truth()
    got = res.event_times("heater", kind="unlocated")
    assert len(got) == 18     # it switches: no sliding along the threshold
    # each switch at the first grid point past the crossing: late by less than a
    # step in its own cycle (plus the overshoot it causes), so the lag grows by
    # less than 2 dt per switch
    lag = got - times
    assert 0 <= lag[0] < 1e-2
    assert np.all(np.diff(lag) > -1e-9) and np.all(np.diff(lag) < 2e-2)
    assert len(res.warnings) == 1 and "not located" in res.warnings[0]


# -- bouncing ball --------------------------------------------------------------------
G, H0, E = 9.81, 10.0, 0.8


def ball_truth(t_final=10.0):
    t_hit, v = np.sqrt(2 * H0 / G), np.sqrt(2 * G * H0)
    hits, apexes = [t_hit], []
    while True:
        v *= E
        apexes.append((hits[-1] + v / G, v * v / (2 * G)))
        t_next = hits[-1] + 2 * v / G
        if t_next > t_final:
            break
        hits.append(t_next)
    return np.array(hits), apexes


@pytest.fixture(scope="module")
def ball():
    return blocksim.load(EXAMPLES / "bouncing_ball.yaml")


@pytest.mark.parametrize("solver,opts", FAMILIES, ids=FAMILY_IDS)
def test_bouncing_ball_impacts_and_heights(ball, solver, opts):
    hits, apexes = ball_truth()
    res = blocksim.simulate(ball, solver=solver, **opts)
    got = res.event_times("vel", kind="reset")
    assert len(got) == len(hits) == 7
    tol = 1e-9 if solver != "BDF" else 1e-7
    np.testing.assert_allclose(got, hits, atol=tol)
    assert [b for _, b, _ in res.events] == ["vel"] * 7
    assert res["x"].min() > -1e-8           # never through the floor
    # heights at the apexes (dense output at those times)
    t_apex = [t for t, _ in apexes if t < 10]
    res2 = blocksim.simulate(ball, solver=solver, output_interval=None, **opts)
    for ta, ha in zip(t_apex, [h for t, h in apexes if t < 10]):
        i = np.argmin(np.abs(res2.t - ta))
        # x is flat at the apex: within the sampling's curvature
        assert abs(res2["x"][i] - ha) <= 0.5 * G * (res2.t[i] - ta) ** 2 + 1e-6


@pytest.mark.parametrize("solver", ["euler", "heun", "rk4"])
def test_bouncing_ball_keeps_the_fixed_step_order(ball, solver):
    hits, _ = ball_truth(4.0)
    dts = [0.02, 0.01, 0.005]
    errors = []
    for dt in dts:
        res = blocksim.simulate(ball, t_final=4.0, solver=solver, dt=dt)
        errors.append(np.max(np.abs(res.event_times("vel") - hits)) + 1e-16)
    if solver == "euler":
        # the height is integrated at first order (x' = v, v linear in t)
        assert observed_order(errors, dts) == pytest.approx(1.0, abs=0.1)
    else:
        # gravity is constant: heun and rk4 integrate the flights exactly, so the
        # impacts are exact to the location tolerance at every step size
        assert max(errors) < 1e-10


def test_bouncing_ball_zeno_stops_with_a_clear_message(ball):
    with pytest.raises(blocksim.SimulationError, match="Zeno") as info:
        blocksim.simulate(ball, t_final=20.0)
    err = info.value
    assert err.block == "vel" and 12.0 < err.time < 12.86   # accumulation at 12.85 s
    assert not err.result.complete and err.result.t[-1] < err.time + 1e-9


def test_chattering_relay_is_zeno():
    # x' = -relay(x) with no hysteresis: a sliding mode at x = 0
    d = blocksim.Diagram()
    d.add("r", "Relay", on_point=0.0, off_point=0.0, on_value=1.0, off_value=-1.0)
    d.add("k", "Gain", K=[[-1.0]])
    d.add("x", "Integrator", x0=1.0)
    d.connect("x.out", "r.in")
    d.connect("r.out", "k.in")
    d.connect("k.out", "x.in")
    with pytest.raises(blocksim.SimulationError, match="Zeno") as info:
        blocksim.simulate(d, t_final=3.0, solver="RK45")
    assert info.value.block == "r" and info.value.time == pytest.approx(1.0, abs=1e-6)


# -- relay of a sine, switches -------------------------------------------------------------
@pytest.mark.parametrize("solver,opts", [("euler", dict(dt=0.01)), ("heun", dict(dt=0.01)),
                                         ("rk4", dict(dt=0.01)), ("RK45", {}), ("DOP853", {}),
                                         ("Radau", {}), ("BDF", {}), ("LSODA", {})])
def test_relay_of_a_sine_keeps_its_hysteresis(solver, opts):
    d = blocksim.Diagram()
    d.add("s", "Sine", frequency=2 * np.pi)
    d.add("r", "Relay", on_point=0.5, off_point=-0.5)
    d.connect("s.out", "r.in")
    d.name_signal("y", "r.out")
    d.name_signal("u", "s.out")
    res = blocksim.simulate(d, t_final=2.0, solver=solver, **opts)
    # on where sin(2 pi t) reaches 0.5 (t = 1/12 + k), off where it reaches -0.5
    want = np.sort(np.concatenate([np.arange(2) + 1 / 12, np.arange(2) + 7 / 12]))
    np.testing.assert_allclose(res.event_times("r"), want, atol=1e-10)
    on = (res.t % 1 > 1 / 12 + 1e-9) & (res.t % 1 < 7 / 12 - 1e-9)
    off = (res.t % 1 > 7 / 12 + 1e-9) | (res.t % 1 < 1 / 12 - 1e-9)
    assert np.all(res["y"][on] == 1.0) and np.all(res["y"][off] == 0.0)


@pytest.mark.parametrize("solver,opts", [("euler", dict(dt=0.01)), ("heun", dict(dt=0.01))]
                         + FAMILIES, ids=["euler", "heun"] + FAMILY_IDS)
def test_switch_follows_its_control_at_the_crossing(solver, opts):
    d = blocksim.Diagram()
    d.add("c", "Sine", frequency=1.0)
    d.add("a", "Constant", value=1.0)
    d.add("b", "Constant", value=-1.0)
    d.add("s", "Switch", criteria=">=", threshold=0.5)
    d.add("i", "Integrator")
    d.connect("a.out", "s.in1")
    d.connect("c.out", "s.control")
    d.connect("b.out", "s.in2")
    d.connect("s.out", "i.in")
    d.name_signal("y", "i.out")
    t1, t2 = np.arcsin(0.5), np.pi - np.arcsin(0.5)
    res = blocksim.simulate(d, t_final=3.0, solver=solver, **opts)
    np.testing.assert_allclose(res.event_times("s"), [t1, t2], atol=1e-10)
    exact = -3.0 + 2.0 * (t2 - t1)     # a piecewise-constant integrand: exact for every method
    assert res["y"][-1] == pytest.approx(exact, abs=1e-9)


# Blocks that choose their branch from the input alone, driven by a sine: with
# location off each switch must still be seen (and reported) at the first step
# past it, whether or not the block's witnesses read its mode.
MEMORYLESS = {
    "Abs": ("Abs", {}),
    "Sign": ("Sign", {}),
    "MinMax": ("MinMax", {"function": "max", "inputs": 2}),
    "Quantizer": ("Quantizer", {"interval": 1.0}),
    "Lookup1D": ("Lookup1D", {"x": [-2, -1, 0, 1, 2], "y": [0, 1, 0, 1, 0]}),
    "Lookup1D-nearest": ("Lookup1D", {"x": [-2, -1, 0, 1, 2], "y": [0, 1, 0, 1, 0],
                                      "interpolation": "nearest"}),
    "Lookup2D": ("Lookup2D", {"x": [-2, 0, 2], "y": [-1, 1], "z": [[0, 1], [2, 3], [4, 5]]}),
    "Saturation": ("Saturation", {"lower": -1.0, "upper": 1.0}),
    "DeadZone": ("DeadZone", {"start": -1.0, "end": 1.0}),
    "Switch": ("Switch", {"threshold": 0.5}),
}


def sine_into(block_type, params):
    d = blocksim.Diagram()
    d.add("s", "Sine", amplitude=3.0, frequency=3.0)
    d.add("c", "Constant", value=0.5)
    d.add("b", block_type, **params)
    d.add("i", "Integrator")
    ports = list(d.blocks["b"].inputs)
    d.connect("s.out", f"b.{'control' if 'control' in ports else ports[0]}")
    for p in ports:
        if p != "control" and (p != ports[0] or "control" in ports):
            d.connect("c.out", f"b.{p}")
    d.connect("b.out", "i.in")
    d.name_signal("y", "i.out")
    return d


@pytest.mark.parametrize("key", list(MEMORYLESS))
def test_switches_without_location_are_seen_at_the_next_step(key):
    d = sine_into(*MEMORYLESS[key])
    dt = 1e-2
    located = blocksim.simulate(d, t_final=5.0, solver="rk4", dt=dt).event_times("b")
    assert len(located) >= 4
    # the input is a source: its crossings do not depend on the run, and each
    # step that holds one ends at the first grid point past it (Sign leaves 0
    # at t = 0: seen at the end of the first step)
    expected = np.unique(np.maximum(np.ceil(located / dt - 1e-9), 1)) * dt
    for backend in ("interpreted", "python"):
        res = blocksim.simulate(d, t_final=5.0, solver="rk4", dt=dt, zero_crossings=False,
                                backend=backend)
        np.testing.assert_allclose(res.event_times("b", kind="unlocated"), expected,
                                   atol=1e-12)
        assert len(res.warnings) == 1 and f"{expected.size} switches (b)" in res.warnings[0]


# -- saturated loop ------------------------------------------------------------------------
def saturated_loop():
    """x' = sat(2 (1 - x)), |sat| <= 0.5, x(0) = 0."""
    d = blocksim.Diagram()
    d.add("r", "Constant", value=1.0)
    d.add("e", "Sum", signs="+-")
    d.add("k", "Gain", K=2.0)
    d.add("sat", "Saturation", lower=-0.5, upper=0.5)
    d.add("x", "Integrator", x0=0.0)
    d.connect("r.out", "e.in1")
    d.connect("x.out", "e.in2")
    d.connect("e.out", "k.in")
    d.connect("k.out", "sat.in")
    d.connect("sat.out", "x.in")
    d.name_signal("x", "x.out")
    return d


def saturated_truth(t):
    # saturated ramp until 2 (1 - x) = 0.5 at x = 0.75, t = 1.5; then a lag
    return np.where(t <= 1.5, 0.5 * t, 1.0 - 0.25 * np.exp(-2.0 * (t - 1.5)))


@pytest.mark.parametrize("solver,opts", FAMILIES, ids=FAMILY_IDS)
def test_saturated_loop_against_piecewise_analytic(solver, opts):
    res = blocksim.simulate(saturated_loop(), t_final=4.0, solver=solver, **opts)
    tol = 2e-9 if solver != "BDF" else 1e-7
    assert np.max(np.abs(res["x"] - saturated_truth(res.t))) < tol
    np.testing.assert_allclose(res.event_times("sat"), [1.5], atol=10 * tol)


def test_saturated_loop_keeps_rk4_order():
    dts = [0.1, 0.05, 0.025]
    errors = []
    for dt in dts:
        res = blocksim.simulate(saturated_loop(), t_final=4.0, solver="rk4", dt=dt)
        errors.append(np.max(np.abs(res["x"] - saturated_truth(res.t))))
    assert observed_order(errors, dts) == pytest.approx(4.0, abs=0.3)


# -- delayed discontinuities -----------------------------------------------------------------
def delayed_step(delays=(0.05,)):
    d = blocksim.Diagram()
    d.add("st", "Step", time=0.5)
    src = "st.out"
    for i, tau in enumerate(delays):
        d.add(f"dl{i}", "Delay", delay=tau)
        d.connect(src, f"dl{i}.in")
        src = f"dl{i}.out"
    d.add("i", "Integrator")
    d.connect(src, "i.in")
    d.name_signal("y", "i.out")
    return d


@pytest.mark.parametrize("solver,opts", [("euler", dict(dt=1e-3)), ("heun", dict(dt=1e-3)),
                                         ("rk4", dict(dt=1e-3)), ("rk4", dict(dt=0.007))]
                         + FAMILIES[1:], ids=["euler", "heun", "rk4", "rk4-offgrid"]
                         + FAMILY_IDS[1:])
def test_delayed_step_is_exact(solver, opts):
    res = blocksim.simulate(delayed_step(), t_final=1.0, solver=solver, **opts)
    exact = np.maximum(res.t - 0.55, 0.0)
    # BDF's own error on the ramp that starts at the jump (its order restarts at 1)
    tol = 1e-6 if solver == "BDF" else 1e-12
    assert np.max(np.abs(res["y"] - exact)) < tol
    assert res["y"][-1] == pytest.approx(0.45, abs=tol)


def test_delayed_step_through_a_chain_of_delays():
    res = blocksim.simulate(delayed_step((0.05, 0.13, 0.021)), t_final=1.5, solver="rk4",
                            dt=1e-2)
    exact = np.maximum(res.t - (0.5 + 0.05 + 0.13 + 0.021), 0.0)
    assert np.max(np.abs(res["y"] - exact)) < 1e-12


def test_located_crossing_replayed_by_a_delay():
    # a relay switched at t = asin(0.5) by a sine, delayed by 0.3, integrated
    d = blocksim.Diagram()
    d.add("s", "Sine", frequency=1.0)
    d.add("r", "Relay", on_point=0.5, off_point=-0.5)
    d.add("dl", "Delay", delay=0.3)
    d.add("i", "Integrator")
    d.connect("s.out", "r.in")
    d.connect("r.out", "dl.in")
    d.connect("dl.out", "i.in")
    d.name_signal("y", "i.out")
    res = blocksim.simulate(d, t_final=2.0, solver="rk4", dt=0.01)
    t_on = np.arcsin(0.5) + 0.3
    # exact up to the location tolerance of the switch (1e-9 dt)
    assert res["y"][-1] == pytest.approx(2.0 - t_on, abs=1e-10)


# (RK45 over four decades of rtol shows the slope; a fourth at 1e-10 cost as much as
# the other runs of this test together)
@pytest.mark.parametrize("solver,rtols", [("RK45", [1e-4, 1e-6, 1e-8]),
                                         ("DOP853", [1e-4, 1e-6]), ("Radau", [1e-4, 1e-6]),
                                         ("BDF", [1e-4, 1e-6]), ("LSODA", [1e-4, 1e-6])])
def test_delayed_sine_error_follows_rtol(solver, rtols):
    d = blocksim.Diagram()
    d.add("s", "Sine", frequency=3.0)
    d.add("dl", "Delay", delay=0.3)
    d.add("i", "Integrator")
    d.connect("s.out", "dl.in")
    d.connect("dl.out", "i.in")
    d.name_signal("y", "dl.out")
    d.name_signal("z", "i.out")
    errors = []
    for rtol in rtols:
        res = blocksim.simulate(d, t_final=10.0, solver=solver, rtol=rtol, atol=rtol * 1e-2)
        exact = np.where(res.t >= 0.3, np.sin(3.0 * (res.t - 0.3)), 0.0)
        errors.append(np.max(np.abs(res["y"] - exact)))
        assert errors[-1] < 30 * rtol          # the law: error ~ C rtol, C < 30
    if solver != "LSODA":
        # falls in proportion to rtol (slope ~1 in log-log); LSODA bounds its steps by
        # the delay only at restarts (its warning says so) and is far inside the law here
        assert observed_order(errors, rtols) == pytest.approx(1.0, abs=0.35)


def test_delayed_sine_without_states_follows_rtol():
    d = blocksim.Diagram()
    d.add("s", "Sine", frequency=1.0)
    d.add("dl", "Delay", delay=0.3)
    d.connect("s.out", "dl.in")
    d.name_signal("y", "dl.out")
    for rtol in (1e-6, 1e-9):
        res = blocksim.simulate(d, t_final=10.0, solver="RK45", rtol=rtol, atol=rtol * 1e-3)
        exact = np.where(res.t >= 0.3, np.sin(res.t - 0.3), 0.0)
        assert np.max(np.abs(res["y"] - exact)) < 10 * rtol


# -- honest outputs ------------------------------------------------------------------------------
@pytest.mark.parametrize("solver,opts", [("RK45", dict(max_step=0.013)), ("rk4", dict(dt=0.01)),
                                         ("LSODA", {})])
def test_one_row_per_output_time_exactly(solver, opts):
    res = blocksim.simulate(saturated_loop(), t_final=10.0, solver=solver, output_interval=0.1,
                            **opts)
    k = np.arange(101)
    np.testing.assert_array_equal(res.t, k * 0.1)
    assert np.max(np.abs(res["x"] - saturated_truth(res.t))) < 1e-5


def test_output_times_include_a_final_time_off_the_grid():
    res = blocksim.simulate(saturated_loop(), t_final=1.05, output_interval=0.1)
    np.testing.assert_array_equal(res.t, np.append(np.arange(11) * 0.1, 1.05))


def test_harness_shows_the_locked_mode():
    from blocksim.testing import BlockHarness

    h = BlockHarness("Saturation", in_widths=1, lower=-1.0, upper=1.0)
    assert h.output(0.0, 2.0)["out"][0] == 1.0
    # inside a step the branch is locked: the upper limit holds though u fell
    assert h.output(0.0, 0.5, mode=False)["out"][0] == 1.0
    assert h.output(0.0, 0.5)["out"][0] == 0.5
    np.testing.assert_array_equal(h.witness(0.0, 0.5), [-0.5, -1.5])


def test_crossing_on_a_sample_hit():
    """x = t crosses the relay's 0.5 exactly where a zero-order hold samples:
    the hit and the switch happen at one point, neither is lost."""
    d = blocksim.Diagram()
    d.add("one", "Constant", value=1.0)
    d.add("x", "Integrator")
    d.add("r", "Relay", on_point=0.5, off_point=0.0)
    d.add("clk", "Clock")
    d.add("zoh", "ZeroOrderHold", sample_time=0.25)
    d.add("sum", "Sum", signs="++")
    d.add("z", "Integrator")
    d.connect("one.out", "x.in")
    d.connect("x.out", "r.in")
    d.connect("clk.out", "zoh.in")
    d.connect("zoh.out", "sum.in1")
    d.connect("r.out", "sum.in2")
    d.connect("sum.out", "z.in")
    d.name_signal("z", "z.out")
    # int_0^1 floor(4t)/4 dt = 0.375, plus the relay on over [0.5, 1]
    for solver, opts in (("RK45", {}), ("rk4", dict(dt=0.125)), ("rk4", dict(dt=0.1))):
        res = blocksim.simulate(d, t_final=1.0, solver=solver, **opts)
        assert res["z"][-1] == pytest.approx(0.875, abs=1e-11)
        np.testing.assert_allclose(res.event_times("r"), [0.5], atol=1e-11)
