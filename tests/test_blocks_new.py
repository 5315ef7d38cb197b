"""The blocks of the authoring issue against independent truth (scipy, numpy, closed form)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

import blocksim
from blocksim.errors import ParameterError
from blocksim.testing import BlockHarness

TIGHT = dict(rtol=1e-10, atol=1e-12)
SOLVERS = [("RK45", TIGHT), ("rk4", dict(dt=1e-3))]
SOLVER_IDS = [s for s, _ in SOLVERS]


# -- PID ------------------------------------------------------------------------------
def _pid_polys(Kp, Ki, Kd, N, b, c):
    """Numerators/denominator of C_r(s) and C_y(s) over s (s + N)."""
    den = np.polymul([1.0, 0.0], [1.0, N])
    num_r = np.polyadd(np.polyadd(Kp * b * den, Ki * np.array([1.0, N])),
                       Kd * c * N * np.array([1.0, 0.0, 0.0]))
    num_y = np.polyadd(np.polyadd(Kp * den, Ki * np.array([1.0, N])),
                       Kd * N * np.array([1.0, 0.0, 0.0]))
    return num_r, num_y, den


def _pid_loop(**pid):
    """Unit setpoint step into a PID around the plant 1/(s + 1); signals y and u."""
    d = blocksim.Diagram("pid")
    d.add("r", "Step", time=0.0)
    d.add("pid", "PID", **pid)
    d.add("plant", "TransferFunction", num=[1.0], den=[1.0, 1.0])
    d.connect("r.out", "pid.r")
    d.connect("plant.out", "pid.y")
    d.connect("pid.u", "plant.in")
    d.name_signal("y", "plant.out")
    d.name_signal("u", "pid.u")
    return d


@pytest.mark.parametrize("form", ["parallel", "ideal"])
@pytest.mark.parametrize("fuse", [True, False])
def test_pid_closed_loop_matches_lsim(form, fuse):
    Kp, Ki, Kd, N, b, c = 2.0, 1.5, 0.3, 20.0, 0.6, 0.4
    d = _pid_loop(form=form, Kp=Kp, Ki=Ki, Kd=Kd, N=N, b=b, c=c)
    res = blocksim.simulate(d, t_final=5.0, output_interval=0.01, fuse=fuse, **TIGHT)
    if form == "ideal":
        Ki, Kd = Kp * Ki, Kp * Kd
    num_r, num_y, den = _pid_polys(Kp, Ki, Kd, N, b, c)
    plant_num, plant_den = [1.0], [1.0, 1.0]
    # y/r = G C_r / (1 + G C_y)
    cl_num = np.polymul(plant_num, num_r)
    cl_den = np.polyadd(np.polymul(plant_den, den), np.polymul(plant_num, num_y))
    _, y_ref, _ = signal.lsim((cl_num, cl_den), np.ones_like(res.t), res.t)
    np.testing.assert_allclose(res["y"], y_ref, atol=1e-7)


def test_pid_limits_unreached_are_the_linear_controller():
    args = dict(Kp=2.0, Ki=1.5, Kd=0.3, N=20.0)
    free = blocksim.simulate(_pid_loop(**args), t_final=3.0, output_interval=0.01, **TIGHT)
    lim = blocksim.simulate(_pid_loop(**args, lower=-100, upper=100,
                                      anti_windup="clamping"),
                            t_final=3.0, output_interval=0.01, **TIGHT)
    np.testing.assert_allclose(lim["y"], free["y"], atol=1e-8)
    assert not lim.events


def _windup_case(anti_windup, **extra):
    """r: 1 -> -1 at t = 2, y = 0, Kp = 0.5, Ki = 1, upper = 1: saturates at t = 0.5."""
    d = blocksim.Diagram("windup")
    d.add("r", "Step", time=2.0, initial=1.0, final=-1.0)
    d.add("y", "Constant", value=0.0)
    d.add("pid", "PID", Kp=0.5, Ki=1.0, upper=1.0, lower=-10.0, anti_windup=anti_windup,
          **extra)
    d.connect("r.out", "pid.r")
    d.connect("y.out", "pid.y")
    d.name_signal("u", "pid.u")
    return d


@pytest.mark.parametrize("solver,opts", SOLVERS, ids=SOLVER_IDS)
def test_pid_anti_windup_against_closed_form(solver, opts):
    t = np.linspace(0.0, 4.0, 401)
    # none: I = t until 2, then I = 2 - (t - 2); u = min(1, 0.5 + I) then -0.5 + I
    res = blocksim.simulate(_windup_case("none"), t_final=4.0, solver=solver,
                            output_interval=0.01, **opts)
    I = np.where(t < 2, t, 4 - t)
    u = np.minimum(1.0, np.where(t < 2, 0.5, -0.5) + I)
    np.testing.assert_allclose(res["u"], u, atol=1e-8)
    # clamping: I frozen at 0.5 from t = 0.5 to 2, then 0.5 - (t - 2)
    res = blocksim.simulate(_windup_case("clamping"), t_final=4.0, solver=solver,
                            output_interval=0.01, **opts)
    I = np.where(t < 0.5, t, np.where(t < 2, 0.5, 0.5 - (t - 2)))
    u = np.minimum(1.0, np.where(t < 2, 0.5, -0.5) + I)
    np.testing.assert_allclose(res["u"], u, atol=1e-8)
    np.testing.assert_allclose(res.event_times("pid")[0], 0.5, atol=1e-9)
    # back-calculation, Kb = 2: I' = 1 + 2 (1 - 0.5 - I) on [0.5, 2]
    res = blocksim.simulate(_windup_case("back_calculation", Kb=2.0), t_final=2.0,
                            solver=solver, output_interval=0.01, **opts)
    t = res.t
    I = np.where(t < 0.5, t, 1.0 - 0.5 * np.exp(-2.0 * (t - 0.5)))
    np.testing.assert_allclose(res.states[:, 0], I, atol=1e-8 if solver == "RK45" else 1e-9)
    np.testing.assert_allclose(res.event_times("pid"), [0.5], atol=1e-9)


def test_pid_discrete_matches_dlsim():
    Kp, Ki, Kd, N, b, c, Ts = 1.2, 0.8, 0.05, 30.0, 0.7, 0.2, 0.02
    h = BlockHarness("PID", in_widths=1, Kp=Kp, Ki=Ki, Kd=Kd, N=N, b=b, c=c, sample_time=Ts)
    k = np.arange(200)
    r = np.sin(0.1 * k) + (k > 50)
    y = 0.5 * np.cos(0.07 * k)
    _, out = h.run_discrete(np.stack([r, y], axis=1)[:, :, None])
    # C(z) = Kp w + Ki Ts / (z - 1) + Kd w N (z - 1) / ((1 + N Ts) z - 1)
    def tf(wp, wd):
        dI = np.polymul([1.0, -1.0], [1.0 + N * Ts, -1.0])
        num = np.polyadd(np.polyadd(Kp * wp * dI, Ki * Ts * np.array([1.0 + N * Ts, -1.0])),
                         Kd * wd * N * np.polymul([1.0, -1.0], [1.0, -1.0]))
        return num, dI
    ur = signal.dlsim((*tf(b, c), Ts), r)[1][:, 0]
    uy = signal.dlsim((*tf(1.0, 1.0), Ts), y)[1][:, 0]
    np.testing.assert_allclose(out["u"][:, 0], ur - uy, atol=1e-10)


def test_pid_discrete_clamping_holds_the_integral():
    h = BlockHarness("PID", in_widths=1, Kp=0.0, Ki=1.0, upper=0.35, sample_time=0.1,
                     anti_windup="clamping")
    _, out = h.run_discrete([[1.0, 0.0]] * 8 + [[-1.0, 0.0]] * 3)
    # forward Euler: I[k] = 0.1 k, held once u saturates (I = 0.4 > 0.35), then falls
    np.testing.assert_allclose(out["u"][:, 0],
                               [0, .1, .2, .3, .35, .35, .35, .35, .35, .3, .2], atol=1e-12)


def test_pid_discrete_back_calculation_against_its_recursion():
    """Discrete PI with back-calculation: at each hit v = Kp (b r - y) + I, u = clip(v);
    then I += Ts (Ki (r - y) + Kb (u - v)), written out by hand."""
    Kp, Ki, Kb, b, Ts, lo, hi = 2.0, 3.0, 1.5, 0.8, 0.1, -0.5, 2.5
    h = BlockHarness("PID", in_widths=1, Kp=Kp, Ki=Ki, b=b, lower=lo, upper=hi,
                     anti_windup="back_calculation", Kb=Kb, sample_time=Ts)
    r = [1.0] * 12 + [-1.0] * 10
    y = [0.2 * np.sin(k) for k in range(22)]
    _, out = h.run_discrete(np.stack([r, y], axis=1)[:, :, None])
    want, integral = [], 0.0
    for rk, yk in zip(r, y):
        v = Kp * (b * rk - yk) + integral
        u = min(max(v, lo), hi)
        want.append(u)
        integral += Ts * (Ki * (rk - yk) + Kb * (u - v))
    assert max(want) == hi and min(want) == lo       # both limits are reached
    np.testing.assert_allclose(out["u"][:, 0], want, atol=1e-12)


def test_pid_parameters_are_checked():
    with pytest.raises(ParameterError, match="form"):
        blocksim.Diagram("x").add("p", "PID", form="series")
    with pytest.raises(ParameterError, match="lower"):
        BlockHarness("PID", in_widths=1, lower=1.0, upper=0.0)
    with pytest.raises(ParameterError, match="anti_windup"):
        BlockHarness("PID", in_widths=1, anti_windup="yes")
    with pytest.raises(ParameterError, match="N"):
        BlockHarness("PID", in_widths=1, N=0.0)


# -- Abs, Sign, MinMax, Quantizer, Backlash ---------------------------------------------
def _through(block_type, source=("Sine", {}), t_final=10.0, solver="RK45", opts=TIGHT,
             **params):
    """source -> block 'b' -> Integrator; signals s (source), y (block), iy (integral)."""
    d = blocksim.Diagram(block_type)
    d.add("src", source[0], **source[1])
    d.add("b", block_type, **params)
    d.add("int", "Integrator")
    d.connect("src.out", "b.in")
    d.connect("b.out", "int.in")
    d.name_signal("s", "src.out")
    d.name_signal("y", "b.out")
    d.name_signal("iy", "int.out")
    return blocksim.simulate(d, t_final=t_final, solver=solver, output_interval=0.01, **opts)


@pytest.mark.parametrize("solver,opts", SOLVERS, ids=SOLVER_IDS)
def test_abs_kinks_located(solver, opts):
    res = _through("Abs", solver=solver, opts=opts)
    np.testing.assert_allclose(res["y"], np.abs(np.sin(res.t)), atol=1e-12)
    np.testing.assert_allclose(res.event_times("b"), [np.pi, 2 * np.pi, 3 * np.pi], atol=1e-9)
    # the integral of |sin| is 2 k + 1 - cos(t - k pi) on [k pi, (k+1) pi]
    k = np.floor(res.t / np.pi)
    np.testing.assert_allclose(res["iy"], 2 * k + 1 - np.cos(res.t - k * np.pi), atol=1e-8)


@pytest.mark.parametrize("solver,opts", SOLVERS, ids=SOLVER_IDS)
def test_sign_jumps_located(solver, opts):
    res = _through("Sign", solver=solver, opts=opts)
    away = np.abs(np.sin(res.t)) > 1e-6
    np.testing.assert_array_equal(res["y"][away], np.sign(np.sin(res.t[away])))
    # sin leaves 0 at t = 0: the output jumps from 0 to 1 just after the start
    np.testing.assert_allclose(res.event_times("b"), [0.0, np.pi, 2 * np.pi, 3 * np.pi],
                               atol=1e-9)
    # triangle: the integral of sign(sin t)
    ref = np.where(np.sin(res.t) >= 0, res.t % (2 * np.pi), 2 * np.pi - res.t % (2 * np.pi))
    np.testing.assert_allclose(res["iy"], ref, atol=1e-8)
    assert BlockHarness("Sign", in_widths=3).output(0.0, [-2.0, 0.0, 5.0])["out"].tolist() \
        == [-1.0, 0.0, 1.0]


@pytest.mark.parametrize("solver,opts", SOLVERS, ids=SOLVER_IDS)
def test_minmax_order_changes_located(solver, opts):
    d = blocksim.Diagram("mm")
    d.add("s", "Sine")
    d.add("c", "Sine", phase=np.pi / 2)
    d.add("b", "MinMax", function="max")
    d.add("int", "Integrator")
    d.connect("s.out", "b.in1")
    d.connect("c.out", "b.in2")
    d.connect("b.out", "int.in")
    d.name_signal("y", "b.out")
    d.name_signal("iy", "int.out")
    res = blocksim.simulate(d, t_final=7.0, solver=solver, output_interval=0.01, **opts)
    t = res.t
    np.testing.assert_allclose(res["y"], np.maximum(np.sin(t), np.cos(t)), atol=1e-12)
    np.testing.assert_allclose(res.event_times("b"), [np.pi / 4, 5 * np.pi / 4], atol=1e-9)
    # closed form of the integral of max(sin, cos) on [0, 7]
    a, b = np.pi / 4, 5 * np.pi / 4
    ref = np.where(t < a, np.sin(t),
                   np.where(t < b, np.sin(a) + np.cos(a) - np.cos(t),
                            np.sin(a) + np.cos(a) - np.cos(b) + np.sin(t) - np.sin(b)))
    np.testing.assert_allclose(res["iy"], ref, atol=1e-8)


def test_minmax_reduces_a_vector_and_broadcasts():
    rng = np.random.default_rng(3)
    v = rng.normal(size=6)
    assert BlockHarness("MinMax", in_widths=6, function="min", inputs=1).output(
        0.0, v)["out"][0] == v.min()
    h = BlockHarness("MinMax", in_widths=[3, 1, 3], inputs=3)
    a, c = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_array_equal(h.output(0.0, [a, [0.1], c])["out"],
                                  np.maximum(np.maximum(a, 0.1), c))
    with pytest.raises(ParameterError, match="function"):
        BlockHarness("MinMax", in_widths=1, function="median")


@pytest.mark.parametrize("solver,opts", SOLVERS, ids=SOLVER_IDS)
def test_quantizer_levels_located(solver, opts):
    q = 0.5
    res = _through("Quantizer", source=("Clock", {}), t_final=3.0, solver=solver, opts=opts,
                   interval=q)
    t = res.t
    np.testing.assert_allclose(res["y"], q * np.floor(t / q + 0.5), atol=1e-12)
    np.testing.assert_allclose(res.event_times("b"), np.arange(0.25, 3.0, 0.5), atol=1e-9)
    # integral of the staircase
    n = np.floor(t / q + 0.5)
    edges = (np.arange(1, 7) - 0.5) * q
    ref = np.array([sum(q * k * (min(tt, e + q) - e) for k, e in enumerate(edges, 1)
                        if tt > e) for tt in t])
    np.testing.assert_allclose(res["iy"], ref, atol=1e-8)
    assert n[-1] == 6


@pytest.mark.parametrize("solver,opts", SOLVERS, ids=SOLVER_IDS)
def test_backlash_follows_a_sine(solver, opts):
    # d = 1, y(0) = 0: engaged up at pi/6 (y = sin - 1/2) to the top (y = 1/2), held until
    # sin < 0 at pi, engaged down to the bottom (-1/2), held until 2 pi, engaged up again
    opts = dict(opts, max_step=0.01) if solver == "RK45" else opts
    res = _through("Backlash", t_final=8.0, solver=solver, opts=opts, deadband=1.0)
    t, s = res.t, np.sin(res.t)
    ph = t % (2 * np.pi)
    ref = np.where(ph < np.pi / 2, s - 0.5, np.where(ph < np.pi, 0.5,
                   np.where(ph < 1.5 * np.pi, s + 0.5, -0.5)))
    ref[t < np.pi / 6] = 0.0
    np.testing.assert_allclose(res["y"], ref, atol=2e-5)
    ev = res.event_times("b")
    engage = [e for e in ev if min(abs(e - np.pi / 6), abs(e - np.pi), abs(e - 2 * np.pi))
              < 1e-3]
    # the first engagement is exact; the others start from a top/bottom held to u'' h^2 / 8
    np.testing.assert_allclose(engage[0], np.pi / 6, atol=1e-9)
    np.testing.assert_allclose(engage[1:], [np.pi, 2 * np.pi], atol=1e-5)
    # the releases at the sine's turning points (pi/2, 3 pi/2, 5 pi/2) are the block's
    # rule on the step, and the summary says so
    released = [t for t, _, kind in res.events if kind == "unlocated"]
    np.testing.assert_allclose(released, np.pi / 2 + np.pi * np.arange(3), atol=0.02)
    assert any(w.startswith("3 switches (b) were decided by a block's rule")
               for w in res.stats["warnings"])


def test_backlash_on_a_triangle_wave():
    # corners at 2 and 4 s: a fixed-step grid lands on them and the releases are exact;
    # adaptive steps span them (a table's corners are no breakpoints), release up to a
    # step late, and the summary says so
    d = blocksim.Diagram()
    d.add("u", "FromTable", time=[0.0, 2.0, 4.0, 6.0], values=[0.0, 2.0, -2.0, 2.0])
    d.add("b", "Backlash", deadband=1.0)
    d.connect("u.out", "b.in")
    for solver, opts in (("rk4", {"dt": 0.01}), ("RK45", {})):
        res = blocksim.simulate(d, t_final=6.0, solver=solver, output_interval=0.01, **opts)
        t = res.t
        u = np.interp(t, [0.0, 2.0, 4.0, 6.0], [0.0, 2.0, -2.0, 2.0])
        ref = np.select([t < 0.5, t <= 2.0, t <= 2.5, t <= 4.0, t <= 4.5],
                        [0.0, u - 0.5, 1.5, u + 0.5, -1.5], u - 0.5)
        err = np.abs(res["b.out"] - ref).max()
        released = [e for e, _, kind in res.events if kind == "unlocated"]
        assert len(released) == 2 and any("decided by a block's rule" in w
                                          for w in res.stats["warnings"])
        if solver == "rk4":
            assert err < 1e-9
            np.testing.assert_allclose(released, [2.0, 4.0], atol=1e-9)
        else:
            assert err < 0.2 and np.all(np.abs(np.subtract(released, [2.0, 4.0])) < 0.1)


def test_backlash_on_accepted_steps():
    h = BlockHarness("Backlash", in_widths=1, deadband=2.0, initial=0.5)
    ys = []
    for k, u in enumerate([0.0, 1.0, 2.0, 3.0, 2.5, 1.0, 0.5, -1.0, 0.0]):
        ys.append(h.output(k, u)["out"][0])
        h.step(k, u)
    np.testing.assert_allclose(ys, [0.5, 0.5, 1.0, 2.0, 2.0, 2.0, 1.5, 0.0, 0.0])


# -- Lookup1D, Lookup2D -------------------------------------------------------------------
XS, YS = [0.0, 1.0, 2.5, 4.0], [1.0, 3.0, -1.0, 0.5]


@pytest.mark.parametrize("interpolation,extrapolation", [
    ("linear", "clip"), ("linear", "linear"), ("nearest", "clip"), ("previous", "clip"),
    ("next", "clip")])
def test_lookup1d_against_scipy(interpolation, extrapolation):
    from scipy.interpolate import interp1d
    u = np.linspace(-1.31, 5.1, 97)   # no midpoint: scipy rounds a half down, we up
    h = BlockHarness("Lookup1D", in_widths=u.size, x=XS, y=YS, interpolation=interpolation,
                     extrapolation=extrapolation)
    got = h.output(0.0, u)["out"]
    if interpolation == "linear" and extrapolation == "clip":
        ref = np.interp(u, XS, YS)
    elif extrapolation == "linear":
        ref = interp1d(XS, YS, fill_value="extrapolate")(u)
    else:
        ref = interp1d(XS, YS, kind=interpolation, bounds_error=False,
                       fill_value=(YS[0], YS[-1]))(np.clip(u, XS[0], XS[-1]))
    np.testing.assert_allclose(got, ref, atol=1e-12)


@pytest.mark.parametrize("solver,opts", SOLVERS, ids=SOLVER_IDS)
def test_lookup1d_kinks_located(solver, opts):
    res = _through("Lookup1D", source=("Clock", {}), t_final=5.0, solver=solver, opts=opts,
                   x=XS, y=YS)
    np.testing.assert_allclose(res["y"], np.interp(res.t, XS, YS), atol=1e-12)
    np.testing.assert_allclose(res.event_times("b"), XS[1:], atol=1e-9)
    # exact integral of the piecewise-linear table (trapezoids up to t)
    fine = np.linspace(0.0, 5.0, 500001)
    vals = np.interp(fine, XS, YS)
    cum = np.concatenate([[0], np.cumsum(0.5 * (vals[1:] + vals[:-1]) * np.diff(fine))])
    np.testing.assert_allclose(res["iy"], np.interp(res.t, fine, cum), atol=1e-9)


def test_lookup1d_jumps_located_and_errors():
    res = _through("Lookup1D", source=("Clock", {}), t_final=5.0, x=XS, y=YS,
                   interpolation="previous")
    np.testing.assert_allclose(res.event_times("b"), XS[1:], atol=1e-9)
    with pytest.raises(blocksim.SimulationError, match="outside"):
        _through("Lookup1D", source=("Clock", {}), t_final=5.0, x=XS, y=YS,
                 extrapolation="error")
    with pytest.raises(ParameterError, match="increasing"):
        BlockHarness("Lookup1D", in_widths=1, x=[0, 2, 1], y=[0, 1, 2])
    with pytest.raises(ParameterError, match="y"):
        BlockHarness("Lookup1D", in_widths=1, x=[0, 1, 2], y=[0, 1])
    with pytest.raises(ParameterError, match="extrapolation"):
        BlockHarness("Lookup1D", in_widths=1, x=XS, y=YS, interpolation="nearest",
                     extrapolation="linear")


@pytest.mark.parametrize("extrapolation", ["clip", "linear"])
def test_lookup2d_against_regular_grid_interpolator(extrapolation):
    from scipy.interpolate import RegularGridInterpolator
    x, y = np.array([0.0, 1.0, 3.0]), np.array([-1.0, 0.0, 0.5, 2.0])
    z = np.arange(12.0).reshape(3, 4) ** 1.5 - 3 * np.outer(x, y)
    rng = np.random.default_rng(0)
    p = rng.uniform([-1, -2], [4, 3], size=(50, 2))
    h = BlockHarness("Lookup2D", in_widths=50, x=x, y=y, z=z.tolist(),
                     extrapolation=extrapolation)
    got = h.output(0.0, [p[:, 0], p[:, 1]])["out"]
    rgi = RegularGridInterpolator((x, y), z, bounds_error=False, fill_value=None)
    q = p if extrapolation == "linear" else np.column_stack(
        [np.clip(p[:, 0], x[0], x[-1]), np.clip(p[:, 1], y[0], y[-1])])
    np.testing.assert_allclose(got, rgi(q), atol=1e-12)


@pytest.mark.parametrize("solver,opts", SOLVERS, ids=SOLVER_IDS)
def test_lookup2d_grid_lines_located(solver, opts):
    d = blocksim.Diagram("lut2")
    d.add("t", "Clock")
    d.add("c", "Constant", value=0.25)
    d.add("b", "Lookup2D", x=[0.0, 1.0, 3.0], y=[0.0, 1.0], z=[[0.0, 1.0], [2.0, 0.0],
                                                                 [1.0, 1.0]])
    d.connect("t.out", "b.in1")
    d.connect("c.out", "b.in2")
    d.name_signal("z", "b.out")
    res = blocksim.simulate(d, t_final=4.0, solver=solver, output_interval=0.01, **opts)
    np.testing.assert_allclose(res.event_times("b"), [1.0, 3.0], atol=1e-9)
    ref = np.interp(res.t, [0.0, 1.0, 3.0], [0.25, 1.5, 1.0])
    np.testing.assert_allclose(res["z"], ref, atol=1e-12)


# -- SignalGenerator, UniformNoise ----------------------------------------------------------
@pytest.mark.parametrize("waveform", ["square", "sawtooth", "triangle", "chirp"])
def test_signal_generator_against_scipy(waveform):
    f, phi, duty = 1.3, 0.7, 0.3
    h = BlockHarness("SignalGenerator", waveform=waveform, frequency=f, phase=phi, duty=duty,
                     amplitude=2.0, bias=0.5, target_frequency=4.0, target_time=2.0)
    t = np.linspace(0.0, 3.0, 301) + 1e-4      # off the jumps
    got = np.array([h.output(tt)["out"][0] for tt in t])
    theta = 2 * np.pi * f * t + phi
    ref = {"square": lambda: signal.square(theta, duty),
           "sawtooth": lambda: signal.sawtooth(theta),
           "triangle": lambda: signal.sawtooth(theta, 0.5),
           "chirp": lambda: signal.chirp(t, f, 2.0, 4.0, phi=np.degrees(phi))}[waveform]()
    np.testing.assert_allclose(got, 0.5 + 2.0 * ref, atol=1e-9)


def test_signal_generator_breakpoints_and_integral():
    f, phi, duty = 2.0, 0.5, 0.25
    block = blocksim.Diagram("g").add("g", "SignalGenerator", frequency=f, phase=phi, duty=duty)
    starts = (np.arange(0, 8) - phi / (2 * np.pi)) / f
    jumps = np.sort(np.concatenate([starts, starts + duty / f]))
    np.testing.assert_allclose(list(block.breakpoints(0.0, 3.0)), jumps[(jumps > 0) & (jumps <= 3)],
                               atol=1e-12)
    saw = blocksim.Diagram("s").add("s", "SignalGenerator", waveform="sawtooth", frequency=f)
    np.testing.assert_allclose(list(saw.breakpoints(0.0, 2.0)), [0.5, 1.0, 1.5, 2.0])
    # the integral of the square wave is piecewise linear: exact with breakpoints
    res = _through("Gain", source=("SignalGenerator", dict(frequency=f, phase=phi,
                                                           duty=duty)), t_final=3.0)
    fine = np.linspace(0.0, 3.0, 3000001)
    sq = signal.square(2 * np.pi * f * fine + phi, duty)
    cum = np.concatenate([[0], np.cumsum(0.5 * (sq[1:] + sq[:-1]) * np.diff(fine))])
    np.testing.assert_allclose(res["iy"], np.interp(res.t, fine, cum), atol=1e-5)
    with pytest.raises(ParameterError, match="duty"):
        BlockHarness("SignalGenerator", duty=1.0)


def test_uniform_noise_is_seeded_like_band_limited_white_noise():
    d = blocksim.Diagram("n")
    d.add("n", "UniformNoise", lower=[0.0, -2.0], upper=[1.0, 3.0], sample_time=0.5, seed=7)
    d.add("scope", "Scope")
    d.connect("n.out", "scope.in1")
    d.name_signal("v", "n.out")
    res = blocksim.simulate(d, t_final=2.9, solver="rk4", dt=0.1, output_interval=0.1)
    draws = np.random.default_rng(7).random((6, 2))
    ref = np.array([0.0, -2.0]) + np.array([1.0, 5.0]) * draws
    k = np.floor(res.t / 0.5 + 1e-9).astype(int)
    np.testing.assert_allclose(res["v"], ref[k], atol=1e-15)
    # a late start skips the earlier draws
    late = blocksim.simulate(d, t0=1.2, t_final=2.9, solver="rk4", dt=0.1, output_interval=0.1)
    kl = np.floor(late.t / 0.5 + 1e-9).astype(int)
    np.testing.assert_allclose(late["v"], ref[kl], atol=1e-15)
    many = BlockHarness("UniformNoise", lower=2.0, upper=4.0, sample_time=1.0)
    _, out = many.run_discrete([None] * 20000)
    assert 2.0 <= out["out"].min() and out["out"].max() < 4.0
    assert abs(out["out"].mean() - 3.0) < 0.02 and abs(out["out"].var() - 4 / 12) < 0.02


# -- DiscreteIntegrator, Memory ---------------------------------------------------------------
@pytest.mark.parametrize("method,num", [("forward_euler", [1.0]),
                                        ("backward_euler", [1.0, 0.0]),
                                        ("trapezoidal", [0.5, 0.5])])
def test_discrete_integrator_matches_dlsim(method, num):
    K, T, x0 = 1.7, 0.05, 0.3
    u = np.sin(0.3 * np.arange(60)) + 0.2
    h = BlockHarness("DiscreteIntegrator", in_widths=1, method=method, gain=K, x0=x0,
                     sample_time=T)
    _, out = h.run_discrete(u[:, None])
    ref = signal.dlsim((K * T * np.array(num), [1.0, -1.0], T), u)[1][:, 0]
    np.testing.assert_allclose(out["out"][:, 0], x0 + ref, atol=1e-12)


def test_discrete_integrator_limits_and_diagram():
    h = BlockHarness("DiscreteIntegrator", in_widths=1, upper=0.25, sample_time=0.1)
    _, out = h.run_discrete([[1.0]] * 5 + [[-1.0]] * 2)
    np.testing.assert_allclose(out["out"][:, 0], [0, .1, .2, .25, .25, .25, .15], atol=1e-12)
    # in a diagram: the integral of a constant 2 held at 0.1 s steps
    d = blocksim.Diagram("di")
    d.add("c", "Constant", value=2.0)
    d.add("di", "DiscreteIntegrator", sample_time=0.1)
    d.connect("c.out", "di.in")
    d.name_signal("y", "di.out")
    res = blocksim.simulate(d, t_final=1.0, solver="rk4", dt=0.05)
    np.testing.assert_allclose(res["y"], 0.2 * np.floor(res.t / 0.1 + 1e-9), atol=1e-12)
    with pytest.raises(ParameterError, match="x0"):
        BlockHarness("DiscreteIntegrator", in_widths=1, x0=2.0, upper=1.0)
    with pytest.raises(ParameterError, match="method"):
        BlockHarness("DiscreteIntegrator", in_widths=1, method="euler")


def test_memory_is_the_previous_accepted_step():
    d = blocksim.Diagram("mem")
    d.add("t", "Clock")
    d.add("m", "Memory", initial=-1.0)
    d.connect("t.out", "m.in")
    d.name_signal("y", "m.out")
    res = blocksim.simulate(d, t_final=1.0, solver="rk4", dt=0.1)
    np.testing.assert_allclose(res.t, np.linspace(0, 1, 11), atol=1e-12)
    np.testing.assert_allclose(res["y"], np.concatenate([[-1.0], res.t[:-1]]), atol=1e-12)
    h = BlockHarness("Memory", in_widths=1)
    assert h.block.feedthrough() == set()


def test_memory_breaks_an_algebraic_loop():
    # y = 1 + y_prev / 2 with y_prev(0) = 0: y_k = 2 - 2^-k on the rk4 grid
    d = blocksim.Diagram("loop")
    d.add("one", "Constant", value=1.0)
    d.add("s", "Sum", signs="++")
    d.add("m", "Memory")
    d.add("g", "Gain", K=0.5)
    d.connect("one.out", "s.in1")
    d.connect("g.out", "s.in2")
    d.connect("s.out", "m.in")
    d.connect("m.out", "g.in")
    d.name_signal("y", "s.out")
    res = blocksim.simulate(d, t_final=1.0, solver="rk4", dt=0.1)
    np.testing.assert_allclose(res["y"], 2.0 - 2.0 ** -np.arange(11), atol=1e-12)
