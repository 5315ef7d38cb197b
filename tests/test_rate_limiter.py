"""RateLimiter as a hybrid block, against an independent closed-form truth.

The truth of ``u = A sin(w t)`` through rates ``[F, R]`` with ``A w > R``: the
ideal (continuous-time) rate limiter tracks ``u`` while ``F <= u' <= R``; where
``u'`` leaves the band at ``t1`` it ramps from ``(t1, u(t1))`` at the rate until the
ramp meets ``u`` again at ``t2`` (brentq here, never blocksim); there it tracks, or
ramps at the other rate at once if ``u'`` is beyond it.
"""

import numpy as np
import pytest
from scipy.optimize import brentq

import blocksim
from test_backends import assert_same

A, W, R, F = 1.0, 2.0, 1.0, -1.0


def u(t):
    return A * np.sin(W * t)


def du(t):
    return A * W * np.cos(W * t)


def first_root(g, a, b, n=20000):
    s = np.linspace(a, b, n)
    v = g(s)
    k = np.flatnonzero(np.sign(v[1:]) != np.sign(v[:-1]))
    if not k.size:
        return b
    return brentq(g, s[k[0]], s[k[0] + 1], xtol=1e-15, rtol=1e-15)


def truth_pieces(t_final):
    """``[(start, rate or None, y at start)]`` of the ideal rate limiter, from t = 0."""
    pieces, t, y = [], 0.0, 0.0
    rate = R if du(0.0) > R else None
    while t < t_final:
        pieces.append((t, rate, y))
        if rate is None:
            t = first_root(lambda s: np.minimum(du(s) - F, R - du(s)), t + 1e-9, t_final + 1)
            y, rate = u(t), (R if du(t + 1e-9) > R else F)
        else:
            # from a tangent start the ramp leaves u quadratically: search past it
            t_end = first_root(lambda s: u(s) - (y + rate * (s - t)), t + 1e-6, t_final + 1)
            y, t = y + rate * (t_end - t), t_end
            rate = R if du(t) > R else F if du(t) < F else None
    return pieces


def truth(t, pieces):
    out = np.empty_like(t)
    for k, (a, rate, y) in enumerate(pieces):
        sel = t >= a
        out[sel] = u(t[sel]) if rate is None else y + rate * (t[sel] - a)
    return out


def integral_truth(t_final):
    """``int_0^T y`` for ``T`` before the first tangent point (a ramp, then u)."""
    (_, _, _), (t2, _, _) = truth_pieces(t_final)[:2]
    return R * t2 ** 2 / 2 + (np.cos(W * t2) - np.cos(W * t_final)) * A / W


def sine_limiter(integrate=False):
    d = blocksim.Diagram()
    d.add("src", "Sine", amplitude=A, frequency=W)
    d.add("rl", "RateLimiter", rising=R, falling=F)
    d.connect("src.out", "rl.in")
    d.name_signal("u", "src.out")
    d.name_signal("y", "rl.out")
    if integrate:
        d.add("int", "Integrator")
        d.connect("rl.out", "int.in")
        d.name_signal("x", "int.out")
    return d


def leaving_times(res):
    return np.array([t for t, _, kind in res.events if kind == "switch"])


@pytest.mark.parametrize("solver,dt", [("RK45", None), ("rk4", 0.01), ("DOP853", None)])
def test_leaving_a_ramp_is_located_at_the_time_tolerance(solver, dt):
    pieces = truth_pieces(6.0)
    want = [a for (a, rate, _), (_, before, _) in zip(pieces[1:], pieces) if before is not None]
    res = blocksim.simulate(sine_limiter(), t_final=6.0, solver=solver, dt=dt)
    got = leaving_times(res)
    assert got.size == len(want) == 4
    # the first ramp starts exactly (at t = 0): its end is exact to the tolerance
    assert abs(got[0] - want[0]) < 1e-11
    # the others inherit the entering's error (u'' d^2 / 2 over the ramp's slope)
    assert np.max(np.abs(got - want)) < (2e-3 if dt is None else 1e-4)


def test_rk4_keeps_its_order_where_location_off_is_first_order():
    # x = int y over [0, 1]: a ramp from t = 0 (exact start) that meets the sine at
    # 0.9477 s, before u' reaches the falling rate: no entering to decide.
    exact = integral_truth(1.0)
    err = {}
    for zc in (True, False):
        err[zc] = [abs(blocksim.simulate(sine_limiter(True), t_final=1.0, solver="rk4", dt=dt,
                                         zero_crossings=zc)["x"][-1] - exact)
                   for dt in (0.04, 0.02, 0.01)]
    on = np.log2(np.array(err[True][:-1]) / err[True][1:])
    off = np.log2(np.array(err[False][:-1]) / err[False][1:])
    assert max(err[True]) < 1e-8 and on.min() > 3.5, (err[True], on)
    assert err[False][-1] > 1e-6 and off.max() < 2.5, (err[False], off)


@pytest.mark.parametrize("solver,dt,bound", [("rk4", 0.01, 2e-4), ("RK45", None, 2e-3)])
def test_sine_through_the_limiter_matches_the_ideal_within_the_entering_error(solver, dt,
                                                                                bound):
    pieces = truth_pieces(6.0)
    res = blocksim.simulate(sine_limiter(), t_final=6.0, solver=solver, dt=dt)
    y = res["y"]
    assert np.max(np.abs(y - truth(res.t, pieces))) < bound
    # the output never exceeds the rates, between any two logged points
    slope = np.diff(y) / np.diff(res.t)
    assert slope.max() <= R + 1e-6 and slope.min() >= F - 1e-6


@pytest.mark.parametrize("solver,dt", [("RK45", None), ("rk4", 0.01), ("rk4", 0.001),
                                       ("heun", 0.003)])
def test_one_mode_change_per_switch_of_the_ideal_no_chattering(solver, dt):
    # 10 s: the start (a ramp, tracking, the falling ramp) and then the periodic
    # triangle from t = 2.69 s, whose ramps meet ramps (leave and enter at one
    # instant) at 5 switches of both kinds, R to F and F to R; a longer run repeats
    # those same switches (20 s: 10 of them, nothing new).
    pieces = truth_pieces(10.0)
    res = blocksim.simulate(sine_limiter(), t_final=10.0, solver=solver, dt=dt)
    # every piece of the ideal starts with one switch (the first at t = 0), or two
    # at one instant (the ramp met, then at once the other rate: leave, then enter)
    times = np.array([e[0] for e in res.events])
    starts = np.concatenate([[True], np.diff(times) > 1e-9])
    assert starts.sum() == len(pieces)
    sizes = np.diff(np.flatnonzero(np.append(starts, True)))
    assert sizes.max() <= 2


def test_the_summary_says_that_entering_a_limit_is_decided_on_the_step():
    res = blocksim.simulate(sine_limiter(), t_final=6.0, solver="RK45")
    decided = res.event_times("rl", kind="unlocated")
    assert decided.size == 2         # t = 0 and the tangent of the falling rate
    warning, = res.warnings
    assert warning.startswith("2 switches (rl) were decided by a block's rule on the step")
    assert "first order in the step" in warning
    # a ramp that only ends (from a jump) has nothing to decide
    res = blocksim.simulate(step_limiter(0.3137), t_final=1.0, solver="RK45")
    assert not res.warnings and not res.event_times("rl", kind="unlocated").size


def step_limiter(t_step, rising=2.0):
    d = blocksim.Diagram()
    d.add("src", "Step", time=t_step)
    d.add("rl", "RateLimiter", rising=rising, falling=-1.0)
    d.connect("src.out", "rl.in")
    d.name_signal("y", "rl.out")
    return d


@pytest.mark.parametrize("solver,dt", [("rk4", 0.01), ("euler", 0.05), ("RK45", None),
                                       ("BDF", None)])
def test_a_step_is_a_ramp_that_ends_exactly(solver, dt):
    t_s = 0.3137
    res = blocksim.simulate(step_limiter(t_s), t_final=1.5, solver=solver, dt=dt)
    (t_end, name, kind), = res.events
    assert (name, kind) == ("rl", "switch")
    assert abs(t_end - (t_s + 0.5)) < (1e-9 * dt if dt else 1e-11)   # the tolerance
    want = np.clip(2.0 * (res.t - t_s), 0.0, 1.0)
    np.testing.assert_allclose(res["y"], want, rtol=0, atol=1e-10)
    assert np.all(res["y"][res.t > t_end] == 1.0)


def test_location_off_keeps_the_per_step_rule_and_says_so():
    d = sine_limiter()
    res = blocksim.simulate(d, t_final=6.0, solver="rk4", dt=0.01, zero_crossings=False)
    y = np.empty_like(res["u"])
    y[0] = res["u"][0]
    for k in range(1, y.size):
        h = res.t[k] - res.t[k - 1]
        y[k] = y[k - 1] + np.clip(res["u"][k] - y[k - 1], F * h, R * h)
    np.testing.assert_allclose(res["y"], y, rtol=0, atol=1e-14)
    warning, = res.warnings
    assert "zero-crossing location is off" in warning and "(rl)" in warning
    # the step too: the ramp ends at the first step past 0.8137 s
    res = blocksim.simulate(step_limiter(0.3137), t_final=1.5, solver="rk4", dt=0.01,
                            zero_crossings=False)
    k = np.searchsorted(res.t, 0.8137)
    assert res["y"][k - 1] < 1.0 and res["y"][k] == 1.0 and res.t[k] > 0.8137 + 1e-3


def test_a_vector_limiter_moves_each_element_on_its_own():
    d = blocksim.Diagram()
    d.add("src", "Step", time=0.25, initial=[0.0, 1.0], final=[1.0, 0.0])
    d.add("rl", "RateLimiter", rising=[2.0, 1.0], falling=[-1.0, -4.0])
    d.connect("src.out", "rl.in")
    d.name_signal("y", "rl.out")
    res = blocksim.simulate(d, t_final=1.0, solver="RK45")
    t = res.t
    np.testing.assert_allclose(res["y"][:, 0], np.clip(2 * (t - 0.25), 0, 1), atol=1e-10)
    np.testing.assert_allclose(res["y"][:, 1], np.clip(1 - 4 * (t - 0.25), 0, 1), atol=1e-10)
    assert sorted(round(e[0], 9) for e in res.events) == [0.5, 0.75]


def two_limiters():
    d = sine_limiter(True)
    d.add("st", "Step", time=0.7, final=0.5)
    d.add("sum", "Sum", signs="++")
    d.connect("int.out", "sum.in1")
    d.connect("st.out", "sum.in2")
    d.add("rl2", "RateLimiter", rising=0.4, falling=-0.3)
    d.connect("sum.out", "rl2.in")
    d.name_signal("z", "rl2.out")
    return d


def test_the_python_backend_gives_the_interpreted_run():
    # the generated python module calls the block's methods; the numba kernel
    # (rate_limiter_kernel) is tested in tests/test_backends.py's more_kernel_blocks
    # plan (one numba compile for every kernel there)
    d = two_limiters()
    for zc in (True, False):
        # (the back ends compared step for step: a coarse rk4 step serves, every switch
        # of the 4 s still in it)
        for opts in ({"solver": "rk4", "dt": 2e-3}, {"solver": "RK45"}):
            ref = blocksim.simulate(d, t_final=4.0, zero_crossings=zc, backend="interpreted",
                                    **opts)
            gen = blocksim.simulate(d, t_final=4.0, zero_crossings=zc, backend="python",
                                    **opts)
            assert gen.complete and gen.stats["backend"] == "python", gen.warnings
            assert_same(ref, gen)
            assert [e[1:] for e in gen.events] == [e[1:] for e in ref.events]
            np.testing.assert_allclose([e[0] for e in gen.events],
                                       [e[0] for e in ref.events], rtol=0, atol=1e-12)
            assert gen.warnings[-1] == ref.warnings[-1]


@pytest.mark.parametrize("backend", ["python", "numba"])
def test_generated_loops_log_a_switch_seen_after_on_step_where_the_driver_does(backend):
    """Location off: the example's limiter starts ramping at its step's time, where
    its witness is 0 before its on_step and active (the smallest float) after it. The
    driver sees the switch there; the generated loops, which look before on_step and
    hand each switch back, logged it one step late until they looked again after
    on_step (status 8: the point accepted, the driver finishing it)."""
    if backend == "numba":
        pytest.importorskip("numba")
    import os

    path = os.path.join(os.path.dirname(__file__), "..", "diagrams", "examples",
                        "rate_limiter.yaml")
    opts = dict(solver="rk4", dt=1e-3, t_final=3.0, zero_crossings=False)
    ref = blocksim.simulate(blocksim.load(path), backend="interpreted", **opts)
    gen = blocksim.simulate(blocksim.load(path), backend=backend, **opts)
    assert gen.stats["backend"] == backend
    assert ref.events == gen.events == [(1.5, "rl", "unlocated")]
    assert ref.warnings == gen.warnings
    assert_same(ref, gen)


def test_ensemble_runs_equal_their_single_runs(tmp_path):
    path = tmp_path / "rl.yaml"
    path.write_text("""\
blocksim: 1
parameters: {rise: 1.0, amp: 1.0}
simulation: {solver: rk4, dt: 0.01, t_final: 4, output_interval: 0.05}
blocks:
  src: {type: Sine, amplitude: amp, frequency: 2}
  rl: {type: RateLimiter, rising: rise, falling: -1}
  int: {type: Integrator}
connections:
  - src.out -> rl.in
  - rl.out -> int.in
signals: {y: rl.out, x: int.out}
""")
    runs = [{"rise": 1.0}, {"rise": 0.5, "amp": 0.7}, {"rise": 3.0, "amp": 0.4}]
    for zc in (False, True):
        ens = blocksim.simulate_ensemble(str(path), runs, zero_crossings=zc)
        assert ens.ok.all()
        for i, p in enumerate(runs):
            alone = blocksim.simulate(blocksim.load(str(path), overrides=p), zero_crossings=zc)
            err = max(float(np.max(np.abs(ens[n][i] - alone[n]))) for n in ("y", "x"))
            # location off: the same steps; on: the runs' crossings are steps of all,
            # which moves where the secant rule decides (second order in the step)
            assert err <= (1e-12 if not zc else 1e-4), (zc, i, err)
            assert ens.unlocated[i] == len(alone.event_times("rl", kind="unlocated"))
        assert ens.unlocated[2] == 0 and ens.unlocated[0] > 0
        assert any("were not located" in w for w in ens.stats["warnings"])
