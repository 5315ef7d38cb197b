"""Continuous blocks against truth: scipy.signal.lsim, analytic solutions, shifted sines."""

import math

import numpy as np
import pytest
from scipy import signal

import blocksim
from blocksim.blocks.delay import Delay

W = 2 * math.pi  # 1 Hz test sine, rad/s


# -- helpers -------------------------------------------------------------------------

def lsim_with_sines(A, B, C, D, x0, freqs, amps, phases, bias, t):
    """Response of ``x' = Ax + Bu, y = Cx + Du`` to ``u_i = a_i sin(w_i t + p_i) + b_i``.

    The inputs are generated exactly by an augmented autonomous system (one
    oscillator per input, one constant state), so ``scipy.signal.lsim`` of it
    is exact up to rounding (matrix exponentials, no input interpolation).
    """
    A, B, C, D = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (A, B, C, D))
    n, m = B.shape
    k = 2 * m + 1                      # [sin_i, cos_i]*m, 1
    Ag = np.zeros((n + k, n + k))
    Ag[:n, :n] = A
    Cu = np.zeros((m, k))              # u = Cu @ xu
    Au = np.zeros((k, k))
    xu0 = np.zeros(k)
    for i, (w, a, p, b) in enumerate(zip(freqs, amps, phases, bias)):
        s, c = 2 * i, 2 * i + 1
        Au[s, c], Au[c, s] = w, -w     # (sin, cos)' = (w cos, -w sin)
        xu0[s], xu0[c] = math.sin(p), math.cos(p)
        Cu[i, s] = a
        Cu[i, -1] = b
    xu0[-1] = 1.0
    Ag[:n, n:] = B @ Cu
    Ag[n:, n:] = Au
    Cg = np.hstack([C, D @ Cu])
    sys = signal.StateSpace(Ag, np.zeros((n + k, 1)), Cg, np.zeros((Cg.shape[0], 1)))
    _, y, _ = signal.lsim(sys, np.zeros(t.size), t, X0=np.concatenate([x0, xu0]))
    return y


def tf_diagram(num, den, **sine):
    d = blocksim.Diagram("tf")
    d.add("u", "Sine", **sine)
    d.add("g", "TransferFunction", num=num, den=den)
    d.connect("u.out", "g.in")
    d.name_signal("y", "g.out")
    return d


# Tolerances. rk4 with dt = 1e-3 on these systems (poles within |s| < 5) has a
# global error ~ C dt^4 ~ 1e-12; we allow 1e-9. The adaptive runs use
# rtol = 1e-10, atol = 1e-12: the global error of a tolerance-controlled run
# is a few hundred times rtol at most, hence 1e-7 (logged on a uniform grid
# through the dense output, as lsim wants equal steps).
RUNS = [("rk4", dict(dt=1e-3), 1e-9),
        ("RK45", dict(rtol=1e-10, atol=1e-12, output_interval=0.01), 1e-7)]


# -- TransferFunction, StateSpace ----------------------------------------------------

@pytest.mark.parametrize("solver,opts,tol", RUNS)
@pytest.mark.parametrize("fuse", [True, False])
def test_transfer_function_third_order_against_lsim(solver, opts, tol, fuse):
    num = [2.0, 1.0, 3.0]
    den = np.polymul([1.0, 1.0], [1.0, 2.0, 5.0])  # (s+1)(s^2+2s+5)
    sine = dict(amplitude=1.0, frequency=2.0, phase=0.3, bias=0.5)
    res = blocksim.simulate(tf_diagram(num, den, **sine), t_final=6.0, solver=solver,
                            fuse=fuse, **opts)
    A, B, C, D = signal.tf2ss(num, den)
    exact = lsim_with_sines(A, B, C, D, np.zeros(3), [2.0], [1.0], [0.3], [0.5], res.t)
    assert np.max(np.abs(res["y"] - exact)) < tol


@pytest.mark.parametrize("solver,opts,tol", RUNS)
def test_biproper_transfer_function_against_lsim(solver, opts, tol):
    num, den = [1.0, 0.5, 2.0], [1.0, 3.0, 2.0]
    sine = dict(amplitude=2.0, frequency=3.0, phase=0.0, bias=-1.0)
    res = blocksim.simulate(tf_diagram(num, den, **sine), t_final=5.0, solver=solver, **opts)
    A, B, C, D = signal.tf2ss(num, den)
    exact = lsim_with_sines(A, B, C, D, np.zeros(2), [3.0], [2.0], [0.0], [-1.0], res.t)
    assert np.max(np.abs(res["y"] - exact)) < tol
    # The feedthrough is direct: y(0) = D u(0) = 1 * (2 sin 0 - 1).
    assert res["y"][0] == pytest.approx(-1.0, abs=1e-15)


@pytest.mark.parametrize("solver,opts,tol", RUNS)
@pytest.mark.parametrize("fuse", [True, False])
def test_mimo_state_space_against_lsim(solver, opts, tol, fuse):
    A = [[-1.0, 2.0], [-3.0, -0.5]]
    B = [[1.0, 0.0], [0.5, 2.0]]
    C = [[1.0, -1.0], [0.0, 2.0]]
    D = [[0.5, 0.0], [0.0, -1.0]]
    x0 = [1.0, -0.5]
    d = blocksim.Diagram("mimo")
    d.add("u", "Sine", amplitude=[1.0, 0.5], frequency=[2.0, 3.0], phase=[0.0, math.pi / 2],
          bias=[0.0, 0.2])
    d.add("g", "StateSpace", A=A, B=B, C=C, D=D, x0=x0)
    d.connect("u.out", "g.in")
    d.name_signal("y", "g.out")
    res = blocksim.simulate(d, t_final=5.0, solver=solver, fuse=fuse, **opts)
    exact = lsim_with_sines(A, B, C, D, np.array(x0), [2.0, 3.0], [1.0, 0.5],
                            [0.0, math.pi / 2], [0.0, 0.2], res.t)
    assert res["y"].shape == (res.t.size, 2)
    assert np.max(np.abs(res["y"] - exact)) < tol


@pytest.mark.parametrize("btype,params,param", [
    ("TransferFunction", dict(num=[1.0], den=[0.0, 1.0, 1.0]), "den"),
    ("TransferFunction", dict(num=[1.0, 2.0, 3.0], den=[1.0, 1.0]), "num"),
    ("StateSpace", dict(A=[[1.0, 2.0]], B=[[1.0]], C=[[1.0]]), "A"),
    ("StateSpace", dict(A=np.eye(2), B=[[1.0], [0.0], [0.0]], C=[[1.0, 0.0]]), "B"),
    ("StateSpace", dict(A=np.eye(2), B=[[1.0], [0.0]], C=[[1.0, 0.0, 0.0]]), "C"),
    ("StateSpace", dict(A=np.eye(2), B=[[1.0], [0.0]], C=[[1.0, 0.0]], D=[[1.0, 2.0]]), "D"),
    ("StateSpace", dict(A=np.eye(2), B=[[1.0], [0.0]], C=[[1.0, 0.0]], x0=[1, 2, 3]), "x0"),
])
def test_linear_parameter_errors_name_the_parameter(btype, params, param):
    d = blocksim.Diagram()
    with pytest.raises(blocksim.ParameterError) as info:
        d.add("g", btype, **params)
    assert info.value.param == param
    assert info.value.block == "g"


# -- Integrator ------------------------------------------------------------------------

def clipped_ramp(t, upper, lower):
    """Slope +1 from 0 until ``upper`` is held, slope -1 from t = 1, held at ``lower``."""
    up = np.minimum(t, upper)
    x1 = min(1.0, upper)
    down = np.maximum(x1 - (t - 1.0), lower)
    return np.where(t < 1.0, up, down)


def limited_integrator(upper, lower, solver_fuse=True):
    d = blocksim.Diagram("lim")
    d.add("u", "Step", time=1.0, initial=1.0, final=-1.0)
    d.add("i", "Integrator", x0=0.0, upper=upper, lower=lower)
    d.connect("u.out", "i.in")
    d.name_signal("y", "i.out")
    return d


@pytest.mark.parametrize("solver,opts,tol", [
    # The limit 0.5004 is reached between grid points: located, the state is set
    # onto it, and the ramp is exact to rounding on every solver.
    ("rk4", dict(dt=1e-3), 1e-12),
    ("RK45", dict(rtol=1e-8, atol=1e-10), 1e-12),
    ("LSODA", dict(), 1e-12),
])
def test_integrator_with_limits_against_clipped_ramp(solver, opts, tol):
    upper, lower = 0.5004, -0.3
    d = limited_integrator(upper, lower)
    res = blocksim.simulate(d, t_final=2.5, solver=solver, **opts)
    exact = clipped_ramp(res.t, upper, lower)
    assert np.max(np.abs(res["y"] - exact)) < tol
    # The output never leaves the limits, and holds exactly at them.
    assert res["y"].max() == upper and res["y"].min() == lower
    # Reaching each limit is an event at the closed-form time.
    np.testing.assert_allclose(res.event_times("i"), [upper, 1.0 + upper - lower], atol=1e-11)
    plan = blocksim.compile_diagram(d)
    assert "i" not in plan.fused  # limited: not linear


def test_integrator_limit_reached_on_a_grid_point():
    # Reaching the limit exactly at a step end: the point is exact and so is
    # every other one (before zero-crossing location, that point was dt/6 off).
    res = blocksim.simulate(limited_integrator(0.5, -0.3), t_final=2.5, solver="rk4", dt=1e-3)
    err = np.abs(res["y"] - clipped_ramp(res.t, 0.5, -0.3))
    assert err.max() <= 1e-12


def test_integrator_limits_without_location_say_so():
    res = blocksim.simulate(limited_integrator(0.5004, -0.3), t_final=2.5, solver="rk4",
                            dt=1e-3, zero_crossings=False)
    # held from the first grid point past the limit: still exactly at it
    assert res["y"].max() == 0.5004
    assert [k for _, _, k in res.events] == ["unlocated", "unlocated"]
    assert res.warnings and "not located" in res.warnings[0]


def test_integrator_without_limits_is_fused_and_vector():
    d = blocksim.Diagram()
    d.add("u", "Constant", value=[1.0, -2.0])
    d.add("i", "Integrator", x0=[0.5, 0.0], upper=np.inf)
    d.connect("u.out", "i.in")
    d.name_signal("y", "i.out")
    assert "i" in blocksim.compile_diagram(d).fused
    res = blocksim.simulate(d, t_final=1.0, solver="rk4", dt=0.01)
    assert np.allclose(res["y"][-1], [1.5, -2.0], atol=1e-13)


def test_integrator_vector_limits():
    d = blocksim.Diagram()
    d.add("u", "Constant", value=[1.0, -1.0])
    d.add("i", "Integrator", lower=[-np.inf, -0.25], upper=[0.5, np.inf])
    d.connect("u.out", "i.in")
    d.name_signal("y", "i.out")
    res = blocksim.simulate(d, t_final=1.0, solver="rk4", dt=0.01)
    assert np.allclose(res["y"][-1], [0.5, -0.25], atol=1e-13)


@pytest.mark.parametrize("params,param", [
    (dict(lower=1.0, upper=0.0), "lower"),
    (dict(x0=2.0, upper=1.0), "x0"),
])
def test_integrator_parameter_errors(params, param):
    d = blocksim.Diagram()
    d.add("u", "Constant", value=1.0)
    with pytest.raises(blocksim.ParameterError) as info:
        d.add("i", "Integrator", **params)
        d.connect("u.out", "i.in")
        blocksim.compile_diagram(d)
    assert info.value.param == param and info.value.block == "i"


# -- Derivative ------------------------------------------------------------------------

def filtered_derivative_of_sine(t, w, tau):
    """Response of s/(tau s + 1), zero state, to sin(w t), transient included."""
    wt = w * tau
    state = (np.sin(w * t) - wt * np.cos(w * t) + wt * np.exp(-t / tau)) / (1 + wt ** 2)
    return (np.sin(w * t) - state) / tau


@pytest.mark.parametrize("solver,opts,tol", [
    ("rk4", dict(dt=1e-3), 1e-8),
    ("DOP853", dict(rtol=1e-10, atol=1e-12), 1e-7),
])
@pytest.mark.parametrize("fuse", [True, False])
def test_derivative_against_analytic_sine_response(solver, opts, tol, fuse):
    # rk4: the pole at -1/tau = -20 and the 1/tau output gain make the error
    # (dt/tau)^4-ish: reached 1.5e-9 (tolerance 1e-8).
    w, tau = 3.0, 0.05
    d = blocksim.Diagram()
    d.add("u", "Sine", frequency=w)
    d.add("dd", "Derivative", tau=tau)
    d.connect("u.out", "dd.in")
    d.name_signal("y", "dd.out")
    res = blocksim.simulate(d, t_final=2.0, solver=solver, fuse=fuse, **opts)
    assert ("dd" in blocksim.compile_diagram(d).fused) is True
    assert np.max(np.abs(res["y"] - filtered_derivative_of_sine(res.t, w, tau))) < tol


def test_derivative_default_and_errors():
    d = blocksim.Diagram()
    assert d.add("a", "Derivative").tau == 0.01
    with pytest.raises(blocksim.ParameterError) as info:
        d.add("b", "Derivative", tau=0.0)
    assert info.value.param == "tau"


# -- Delay -----------------------------------------------------------------------------

def sine_delay(tau, **delay):
    """1 Hz sine source -> Delay; signals u (input) and y (delayed)."""
    d = blocksim.Diagram("delay")
    d.add("s", "Sine", frequency=W)
    d.add("dl", "Delay", delay=tau, **delay)
    d.connect("s.out", "dl.in")
    d.name_signal("u", "s.out")
    d.name_signal("y", "dl.out")
    return d


def oscillator_delay(tau, **delay):
    """The sine is the state of an oscillator (so adaptive solvers take real steps)."""
    d = blocksim.Diagram("osc_delay")
    d.add("o", "StateSpace", A=[[0.0, W], [-W, 0.0]], B=[[0.0], [0.0]], C=[[1.0, 0.0]],
          x0=[0.0, 1.0])
    d.add("z", "Constant", value=0.0)
    d.add("dl", "Delay", delay=tau, **delay)
    d.connect("z.out", "o.in")
    d.connect("o.out", "dl.in")
    d.name_signal("u", "o.out")
    d.name_signal("y", "dl.out")
    return d


def delay_error(res, tau, t0=0.0):
    after = res.t >= t0 + tau
    assert np.all(res["y"][~after] == 0.0)
    return np.max(np.abs(res["y"][after] - np.sin(W * (res.t[after] - tau))))


def test_delay_multiple_of_dt_is_exact_on_the_grid():
    dt, tau = 1e-3, 0.1
    res = blocksim.simulate(sine_delay(tau), t_final=1.5, solver="rk4", dt=dt)
    k = 100
    # Grid times t - tau hit stored samples: the output is the stored input itself.
    assert np.array_equal(res["y"][k:], res["u"][:-k])
    assert delay_error(res, tau) < 1e-14
    # An rk4-integrated input: the delayed signal carries exactly rk4's error.
    res = blocksim.simulate(oscillator_delay(tau), t_final=1.5, solver="rk4", dt=dt)
    assert np.array_equal(res["y"][k:], res["u"][:-k])
    rk4_error = np.max(np.abs(res["u"] - np.sin(W * res.t)))
    assert rk4_error < 1e-9  # reached 1.2e-10
    assert delay_error(res, tau) <= rk4_error


def test_delay_inside_dynamics_multiple_of_dt():
    """y = integral of sin(W (t - tau)) from tau: the RK4 stages at half steps interpolate."""
    dt, tau = 1e-3, 0.1
    d = sine_delay(tau)
    d.add("i", "Integrator")
    d.connect("dl.out", "i.in")
    d.name_signal("z", "i.out")
    res = blocksim.simulate(d, t_final=1.5, solver="rk4", dt=dt)
    exact = np.where(res.t < tau, 0.0, (1 - np.cos(W * (res.t - tau))) / W)
    # rk4 here is Simpson's rule (error ~ dt^4/2880 W^4 t ~ 1e-12) plus the cubic
    # interpolant at the half-step stages (weight 2/3 of each step, each at most
    # 9/16 W^4 dt^4 / 24 = 3.7e-11): <= 4e-11 over 1.4 s. Reached: 7.6e-12.
    assert np.max(np.abs(res["z"] - exact)) < 4e-11


def test_delay_not_a_multiple_cubic_interpolation_bound():
    dt, tau = 1e-3, 0.1234
    res = blocksim.simulate(sine_delay(tau), t_final=1.5, solver="rk4", dt=dt)
    # Lagrange remainder: |u - p| <= max|u''''| / 4! * |prod (q - t_i)| and the
    # product is <= dt^4 for every stencil used (9/16 dt^4 in the middle), so the
    # error is <= W^4 dt^4 / 24 = 6.5e-11. Reached: 3.5e-11.
    bound = W ** 4 * dt ** 4 / 24
    err = delay_error(res, tau)
    assert err <= bound
    assert err > bound / 10  # the interpolant is really used


@pytest.mark.parametrize("order,ratio", [(1, 4), (3, 16), (5, 64)])
def test_delay_interpolation_convergence_order(order, ratio):
    """Halving dt divides the error by 2^(order + 1).

    tau = (k + 1/3) dt1: the query falls at 1/3 of an interval for dt1 and at
    2/3 for dt1/2, where the Lagrange error factor takes the same value, so the
    ratio is 2^(order+1) up to higher-order terms.
    """
    dt1 = 0.02 if order == 5 else 0.004
    tau = 5 * dt1 + dt1 / 3
    errs = []
    for dt in (dt1, dt1 / 2):
        res = blocksim.simulate(sine_delay(tau, order=order), t_final=2.0, solver="rk4", dt=dt)
        errs.append(delay_error(res, tau))
    assert errs[0] / errs[1] > 0.8 * ratio
    assert errs[0] / errs[1] > 8 or order == 1


@pytest.mark.parametrize("solver,opts,order,tol", [
    # RK45, rtol 1e-8, cubic: reached 1.6e-6, the cubic interpolation over RK45's
    # ~0.013 s steps; quintic interpolation brings it to 1.5e-8.
    ("RK45", dict(rtol=1e-8, atol=1e-10), 3, 3e-6),
    ("RK45", dict(rtol=1e-8, atol=1e-10), 5, 3e-8),
    # DOP853 takes ~0.09 s steps (capped at tau): cubic interpolation over them
    # reaches only 4.2e-3 ...
    ("DOP853", dict(rtol=1e-8, atol=1e-10), 3, 6e-3),
    # ... order 7 and max_step 0.02 bring it to 4.1e-11.
    ("DOP853", dict(rtol=1e-8, atol=1e-10, max_step=0.02), 7, 1e-9),
])
def test_delay_adaptive(solver, opts, order, tol):
    tau = 0.1234
    res = blocksim.simulate(oscillator_delay(tau, order=order), t_final=2.0, solver=solver,
                            **opts)
    assert np.max(np.diff(res.t)) <= tau * (1 + 1e-12)  # max_step = tau
    assert delay_error(res, tau) < tol


def test_delay_initial_output_and_breakpoint():
    t0, tau = 0.5, 0.1
    d = blocksim.Diagram()
    d.add("s", "Sine", amplitude=[1.0, 2.0], frequency=W)
    d.add("dl", "Delay", delay=tau, initial=[0.7, -0.2])
    d.connect("s.out", "dl.in")
    d.name_signal("u", "s.out")
    d.name_signal("y", "dl.out")
    res = blocksim.simulate(d, t0=t0, t_final=1.0, solver="rk4", dt=0.003)
    # 0.6 is not on the grid 0.5 + k 0.003: it is a breakpoint.
    assert np.any(res.t == t0 + tau)
    before = res.t < t0 + tau
    assert np.all(res["y"][before] == [0.7, -0.2])
    at = np.flatnonzero(res.t == t0 + tau)[0]
    assert np.array_equal(res["y"][at], res["u"][0])
    exact = np.array([1.0, 2.0]) * np.sin(W * (res.t[~before] - tau))[:, None]
    # 0.1 / 0.003 is not an integer: interpolation error <= 2 W^4 dt^4 / 24 = 1e-8.
    assert np.max(np.abs(res["y"][~before] - exact)) < 2 * W ** 4 * 0.003 ** 4 / 24


def test_delay_zero_is_feedthrough():
    d = sine_delay(0.0)
    res = blocksim.simulate(d, t_final=1.0, solver="rk4", dt=0.01)
    assert np.array_equal(res["y"], res["u"])
    assert d.blocks["dl"].feedthrough() == {("in", "out")}
    assert d.blocks["dl"].max_step is None


def loop_through(tau):
    """y = 1 + 0.5 Delay(y)."""
    d = blocksim.Diagram("loop")
    d.add("c", "Constant", value=1.0)
    d.add("sum", "Sum", signs="++")
    d.add("dl", "Delay", delay=tau)
    d.add("k", "Gain", K=0.5)
    d.connect("c.out", "sum.in1")
    d.connect("sum.out", "dl.in")
    d.connect("dl.out", "k.in")
    d.connect("k.out", "sum.in2")
    d.name_signal("y", "sum.out")
    return d


def test_delay_zero_algebraic_loop_rejected_positive_delay_runs():
    with pytest.raises(blocksim.AlgebraicLoopError):
        blocksim.simulate(loop_through(0.0), t_final=1.0, solver="rk4", dt=0.01)
    res = blocksim.simulate(loop_through(0.1), t_final=0.55, solver="rk4", dt=1e-3)
    # y(t) = sum_{k <= t/0.1} 0.5^k, right-continuous steps at multiples of 0.1.
    k = np.floor(res.t / 0.1 + 1e-9)
    exact = 2.0 * (1.0 - 0.5 ** (k + 1))
    assert np.max(np.abs(res["y"] - exact)) < 1e-12


def test_delay_extrapolates_when_dt_exceeds_tau():
    # Fixed step dt > tau: t - tau lies beyond the newest point; linear extrapolation.
    res = blocksim.simulate(sine_delay(0.01), t_final=1.0, solver="rk4", dt=0.02)
    assert delay_error(res, 0.01) < 0.02
    # ... and the summary says so (the same words on every back end)
    note = ("dl: the delayed value was extrapolated past the newest accepted point (a fixed "
            "step longer than the delay 0.01 s): first order in the step there; choose dt "
            "<= the delay")
    assert res.warnings == [note]
    assert blocksim.simulate(sine_delay(0.01), t_final=1.0, solver="rk4", dt=0.02,
                             backend="python").warnings == [note]
    assert blocksim.simulate(sine_delay(0.01), t_final=1.0, solver="rk4", dt=0.01).warnings == []


def test_delay_history_stays_bounded_and_exact():
    blk = Delay(delay=0.05, buffer=8)
    blk.configure({"in": 1}, {"out": 1})
    work = blk.start(0.0)
    dt = 1e-3
    y = (np.zeros(1),)
    for i in range(20000):
        t = i * dt
        blk.on_step(t, None, (np.array([math.sin(t)]),), work)
        if t >= 0.05:
            blk.output(t + 0.5 * dt, None, None, y, work)
            assert abs(y[0][0] - math.sin(t + 0.5 * dt - 0.05)) < 1e-13
    assert work.t.size <= 256  # 50 live points: a few doublings, then compaction
    assert work.n <= work.t.size
    # Same simulation result with a tiny and a large initial buffer.
    a = blocksim.simulate(sine_delay(0.1234, buffer=8), t_final=2.0, solver="rk4", dt=1e-3)
    b = blocksim.simulate(sine_delay(0.1234, buffer=10 ** 5), t_final=2.0, solver="rk4", dt=1e-3)
    assert np.array_equal(a["y"], b["y"])


@pytest.mark.parametrize("order", [1, 3, 5, 7])
def test_delay_scalar_lookup_equals_the_array_lookup(order):
    """``value_at`` (the python back end's Delay) takes a width-1 history in Python
    floats: bit for bit what ``output`` computes over the arrays, on uneven steps,
    across jumps of the input (two points at one time), on the points themselves
    and extrapolated past the newest one."""
    rng = np.random.default_rng(order)
    blk = Delay(delay=0.05, order=order, buffer=8)
    blk.configure({"in": 1}, {"out": 1})
    work = blk.start(0.0)
    t, queries, scalar_paths = 0.0, 0, 0
    for i in range(600):
        t += float(rng.uniform(2e-4, 4e-3))
        blk.on_step(t, None, (np.array([math.sin(7 * t)]),), work)
        if i % 97 == 50:       # a jump: the same time again with another value
            blk.on_step(t, None, (np.array([math.sin(7 * t) + 1.0]),), work)
        if t < 0.06:
            continue
        jump_q = work.jump_times[-1] + 0.05 if work.jump_times else t
        for q in (t - float(rng.uniform(0.0, 0.05)), t + 0.05 + float(rng.uniform(1e-4, 2e-3)),
                  float(work.t[work.n // 2]) + 0.05,
                  jump_q, math.nextafter(jump_q, 0.0)):
            out = np.empty(1)
            k = work.k
            blk._lookup(q, out, work)
            work.k = k
            v = blk._scalar_lookup(q, work)
            queries += 1
            if v is not None:
                scalar_paths += 1
                assert v == out[0], (q, v, out[0])
    assert queries > 2000
    assert scalar_paths == queries if order in (1, 3) else 0 < scalar_paths < queries
    assert work.extrapolations > 0


@pytest.mark.parametrize("params,param", [
    (dict(delay=-0.1), "delay"),
    (dict(delay=0.1, order=2), "order"),
    (dict(delay=0.1, buffer=0), "buffer"),
])
def test_delay_parameter_errors(params, param):
    with pytest.raises(blocksim.ParameterError) as info:
        blocksim.Diagram().add("dl", "Delay", **params)
    assert info.value.param == param


# -- NonlinearSystem -------------------------------------------------------------------

def logistic(t, r, K, x0):
    return K / (1 + (K / x0 - 1) * np.exp(-r * t))


@pytest.mark.parametrize("form", ["expression", "list", "callable"])
def test_nonlinear_system_logistic(form):
    r, K, x0 = 2.0, 3.0, 0.1
    f = {"expression": "r*x*(1 - x/K)",
         "list": ["r*x[0]*(1 - x[0]/K)"],
         "callable": lambda t, x, u: r * x * (1 - x / K)}[form]
    d = blocksim.Diagram()
    kw = {} if form == "callable" else dict(constants={"r": r, "K": K})
    d.add("p", "NonlinearSystem", f=f, x0=x0, inputs=0, **kw)
    d.name_signal("x", "p.out")
    res = blocksim.simulate(d, t_final=5.0, solver="rk4", dt=1e-3)
    assert np.max(np.abs(res["x"] - logistic(res.t, r, K, x0))) < 1e-11
    res = blocksim.simulate(d, t_final=5.0, solver="DOP853", rtol=1e-11, atol=1e-13)
    assert np.max(np.abs(res["x"] - logistic(res.t, r, K, x0))) < 1e-9


def test_nonlinear_system_input_output_map_and_feedthrough():
    # x' = -x + u, y = x^2 + u, u = sin(t): x = (sin t - cos t + e^-t)/2.
    d = blocksim.Diagram()
    d.add("u", "Sine")
    d.add("p", "NonlinearSystem", f="-x + u", h=["x[0]**2 + u[0]", "t"], x0=0.0)
    d.connect("u.out", "p.in")
    d.name_signal("y", "p.out")
    res = blocksim.simulate(d, t_final=3.0, solver="rk4", dt=1e-3)
    x = (np.sin(res.t) - np.cos(res.t) + np.exp(-res.t)) / 2
    assert res["y"].shape == (res.t.size, 2)
    assert np.max(np.abs(res["y"][:, 0] - (x ** 2 + np.sin(res.t)))) < 1e-11
    assert np.array_equal(res["y"][:, 1], res.t)
    assert d.blocks["p"].feedthrough() == {("in", "out")}


def loop_with_nonlinear(feedthrough):
    d = blocksim.Diagram()
    d.add("p", "NonlinearSystem", f="-x + u", h="2*x", x0=1.0, feedthrough=feedthrough)
    d.add("k", "Gain", K=-1.0)
    d.connect("p.out", "k.in")
    d.connect("k.out", "p.in")
    d.name_signal("y", "p.out")
    return d


def test_nonlinear_system_feedthrough_false_breaks_loop():
    with pytest.raises(blocksim.AlgebraicLoopError):
        blocksim.compile_diagram(loop_with_nonlinear(True))
    res = blocksim.simulate(loop_with_nonlinear(False), t_final=1.0, solver="rk4", dt=1e-3)
    # x' = -x - 2x = -3x, y = 2x.
    assert np.max(np.abs(res["y"] - 2 * np.exp(-3 * res.t))) < 1e-12


@pytest.mark.parametrize("params,param", [
    (dict(f="-x + ", x0=1.0), "f"),            # syntax error
    (dict(f="-x + k", x0=1.0), "f"),           # unknown name
    (dict(f="-x", h="x + q", x0=1.0), "h"),
    (dict(f="[1, 2, 3]", x0=[1.0, 2.0]), "f"),  # wrong size (a list literal)
    (dict(f="-x", x0=1.0, constants={"x": 1.0}), "constants"),
    (dict(f="-x"), "x0"),
])
def test_nonlinear_system_parameter_errors(params, param):
    with pytest.raises(blocksim.ParameterError) as info:
        blocksim.Diagram().add("p", "NonlinearSystem", **params)
    assert info.value.param == param


def test_nonlinear_system_runtime_failure_names_block():
    d = blocksim.Diagram()
    d.add("p", "NonlinearSystem", f=lambda t, x, u: -x if t < 0.5 else 1 / 0, x0=1.0,
          inputs=0)
    with pytest.raises(blocksim.SimulationError) as info:
        blocksim.simulate(d, t_final=1.0, solver="rk4", dt=0.1)
    assert info.value.block == "p"


@pytest.mark.parametrize("solver", ["RK45", "DOP853", "rk4"])
@pytest.mark.parametrize("order", [1, 3, 5])
def test_delayed_step_stays_a_step(solver, order):
    # The jump of the input at the breakpoint t = 0.5 is stored as two points; no
    # interpolant straddles it, so the delayed step neither rings nor overshoots.
    d = blocksim.Diagram()
    d.add("u", "Step", time=0.5)
    d.add("dl", "Delay", delay=0.2, order=order)
    d.connect("u.out", "dl.in")
    d.name_signal("y", "dl.out")
    res = blocksim.simulate(d, t_final=2.0, solver=solver, dt=0.01, output_interval=0.01)
    expected = np.where(res.t >= 0.7 - 1e-12, 1.0, 0.0)
    near = np.abs(res.t - 0.7) < 1e-9
    np.testing.assert_allclose(res["y"][~near], expected[~near], rtol=0, atol=1e-14)


def test_nonlinear_system_feedthrough_is_inferred_from_h():
    def block(**kw):
        d = blocksim.Diagram()
        d.add("p", "NonlinearSystem", f="-x + u", x0=1.0, **kw)
        return d.blocks["p"]

    assert block().feedthrough() == set()                           # y = x
    assert block(h="2*x").feedthrough() == set()
    assert block(h="x[0] + sin(t)").feedthrough() == set()
    assert block(h="x + u").feedthrough() == {("in", "out")}
    assert block(h=["x[0]", "u[0]**2"]).feedthrough() == {("in", "out")}
    assert block(h=lambda t, x, u: x).feedthrough() == {("in", "out")}  # cannot tell
    assert block(h="x + u", feedthrough=False).feedthrough() == set()  # override
    assert block(feedthrough=True).feedthrough() == {("in", "out")}


def test_plant_without_output_function_closes_a_loop():
    # x' = -x + u, u = -2 y, y = x: x = exp(-3 t); used to be an algebraic loop.
    d = blocksim.Diagram()
    d.add("p", "NonlinearSystem", f="-x + u", x0=1.0)
    d.add("k", "Gain", K=-2.0)
    d.connect("p.out", "k.in")
    d.connect("k.out", "p.in")
    d.name_signal("y", "p.out")
    res = blocksim.simulate(d, t_final=1.0, solver="rk4", dt=1e-3)
    assert np.max(np.abs(res["y"] - np.exp(-3 * res.t))) < 1e-12
    # with h(x) alone as well: y = 2 x, u = -y, x' = -3 x
    res = blocksim.simulate(loop_with_nonlinear(None), t_final=1.0, solver="rk4", dt=1e-3)
    assert np.max(np.abs(res["y"] - 2 * np.exp(-3 * res.t))) < 1e-12


def test_nonlinear_system_using_u_in_h_is_still_a_loop():
    d = blocksim.Diagram()
    d.add("p", "NonlinearSystem", f="-x", h="x + u", x0=1.0)
    d.add("k", "Gain", K=-1.0)
    d.connect("p.out", "k.in")
    d.connect("k.out", "p.in")
    with pytest.raises(blocksim.AlgebraicLoopError):
        blocksim.compile_diagram(d)
