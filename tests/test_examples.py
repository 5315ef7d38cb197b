"""diagrams/examples/: every classic diagram runs as shipped and matches an independent truth.

Each truth is written here from the equations (closed form, scipy.integrate.solve_ivp
of the same ODE, exact discretization, scipy.linalg), never from blocksim; the
python-control cross-checks run when python-control is installed.
"""

import glob
import os
import re

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm, solve_continuous_are

import blocksim

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLES = os.path.join(ROOT, "diagrams", "examples")
PEERS = ("PathSim", "bdsim", "python-control", "Simulink")


def load(name, **kw):
    return blocksim.load(os.path.join(EXAMPLES, name + ".yaml"), **kw)


def run(name, **options):
    return blocksim.simulate(load(name), **options)


def ode_truth(f, y0, t, **kw):
    """solve_ivp of ``f`` on ``[0, t[-1]]``, tight tolerances, values at ``t``."""
    kw.setdefault("rtol", 1e-11)
    kw.setdefault("atol", 1e-12)
    sol = solve_ivp(f, (0.0, t[-1]), y0, method="DOP853", t_eval=t, **kw)
    assert sol.success
    return sol.y


def test_every_example_names_its_origin_and_is_tested():
    files = sorted(glob.glob(os.path.join(EXAMPLES, "*.yaml")))
    assert len(files) >= 12
    here = open(__file__, encoding="utf-8").read()
    for path in files:
        head = open(path, encoding="utf-8").read().split("blocksim:")[0]
        assert "Origin:" in head and any(p in head for p in PEERS), path
        name = os.path.basename(path)[:-5]
        # tested here, or (the hybrid and loop examples) in their own test files
        elsewhere = {"thermostat": "test_hybrid.py", "bouncing_ball": "test_hybrid.py",
                     "algebraic_loop": "test_algebraic_loops.py"}
        if name in elsewhere:
            other = open(os.path.join(os.path.dirname(__file__), elsewhere[name]),
                         encoding="utf-8").read()
            covered = f"{name}.yaml" in other
        else:
            covered = f'"{name}"' in here
        assert covered, f"{name} has no test"


def test_harmonic_oscillator_closed_form():
    d = load("harmonic_oscillator")
    p = d.parameters
    res = blocksim.simulate(d)
    m, c, k, x0, v0 = (p[n] for n in ("m", "c", "k", "x0", "v0"))
    sig, wd = c / (2 * m), np.sqrt(k / m - (c / (2 * m)) ** 2)
    t = res.t
    x = np.exp(-sig * t) * (x0 * np.cos(wd * t) + (v0 + sig * x0) / wd * np.sin(wd * t))
    assert np.max(np.abs(res["x"] - x)) < 1e-6
    assert res.t[-1] == 30.0


def test_van_der_pol_against_solve_ivp():
    res = run("van_der_pol")
    lam = 0.3
    ref = ode_truth(lambda t, z: [z[1], -z[0] + lam * (1 - z[0] ** 2) * z[1]], [1, 1], res.t)
    assert np.max(np.abs(res["x"] - ref[0])) < 1e-6
    assert np.max(np.abs(res["y"] - ref[1])) < 1e-6


def test_pendulum_against_solve_ivp_and_energy():
    res = run("pendulum")
    g = 9.81
    ref = ode_truth(lambda t, z: [z[1], -g * np.sin(z[0])], [0.9 * np.pi, 0.0], res.t)
    assert np.max(np.abs(res["phi"] - ref[0])) < 1e-5
    energy = 0.5 * res["omega"] ** 2 - g * np.cos(res["phi"])
    assert np.ptp(energy) < 1e-6


def test_linear_feedback_closed_form():
    res = run("linear_feedback")
    t, tau = res.t, 3.0
    x3 = 2 * np.exp(-tau)
    x = np.where(t < tau, 2 * np.exp(-t), 1 + (x3 - 1) * np.exp(-(t - tau)))
    assert np.max(np.abs(res["x"] - x)) < 1e-8


def _pid_loop_polys():
    Kp, Ki, Kd, tau, K, Ta = 1.5, 0.5, 0.1, 0.1, 0.4, 0.5
    # C = (Kp s (tau s + 1) + Ki (tau s + 1) + Kd s^2) / (s (tau s + 1)), P = K / (s (Ta s + 1))
    cn = np.polyadd(np.polyadd(Kp * np.array([tau, 1, 0]), Ki * np.array([tau, 1])),
                    [Kd, 0, 0])
    cd = np.array([tau, 1, 0])
    pn, pd = np.array([K]), np.array([Ta, 1, 0])
    num = np.polymul(cn, pn)
    den = np.polyadd(np.polymul(cd, pd), num)
    return num, den


def test_pid_second_order_against_scipy_signal():
    from scipy import signal

    res = run("pid_second_order")
    num, den = _pid_loop_polys()
    sys = signal.lti(num, den)
    t = res.t

    def step_at(t0):
        y = np.zeros_like(t)
        on = t >= t0
        _, y[on] = signal.step(sys, T=t[on] - t0)
        return y

    y = step_at(20.0) - 0.5 * step_at(60.0)
    assert np.max(np.abs(res["y"] - y)) < 1e-6
    assert res["y"][-1] == pytest.approx(0.5, abs=1e-4)


def test_pid_block_equals_the_composed_pid_and_the_closed_form():
    """The PID block (Kd N s/(s + N), N = 1/tau_d) is the controller that
    pid_second_order builds from Gain, Integrator, Derivative and Sum."""
    from scipy import signal

    res, composed = run("pid_block"), run("pid_second_order")
    assert np.max(np.abs(res["y"] - composed["y"])) < 1e-9
    assert np.max(np.abs(res["u"] - composed["u"])) < 1e-9
    sys = signal.lti(*_pid_loop_polys())
    t = res.t
    y = np.zeros_like(t)
    for t0, size in ((20.0, 1.0), (60.0, -0.5)):
        on = t >= t0
        y[on] += size * signal.step(sys, T=t[on] - t0)[1]
    assert np.max(np.abs(res["y"] - y)) < 1e-6


def test_pid_second_order_against_python_control():
    ct = pytest.importorskip("control")
    res = blocksim.simulate(load("pid_second_order"), output_times=np.linspace(20, 59.9, 200))
    num, den = _pid_loop_polys()
    _, y = ct.step_response(ct.tf(num, den), T=res.t - 20.0)
    assert np.max(np.abs(res["y"] - y)) < 1e-5


def _cruise_truth(t, kaw):
    m, g, Cr, Cd, rho, A, alpha = 1600, 9.8, 0.01, 0.32, 1.3, 2.4, 12
    Tm, wm, beta, kp, ki, vref = 190, 420, 0.4, 0.5, 0.1, 20
    torque = lambda w: max(Tm * (1 - beta * (w / wm - 1) ** 2), 0.0)  # noqa: E731
    u0 = (m * g * Cr + 0.5 * rho * Cd * A * vref ** 2) / (alpha * torque(alpha * vref))

    def f(tt, s):
        v, z = s
        theta = 6 * np.pi / 180 * min(max(tt - 5, 0.0), 1.0)
        u = kp * (vref - v) + ki * z
        thr = min(max(u, 0.0), 1.0)
        F = alpha * torque(alpha * v) * thr
        dv = (F - m * g * np.sin(theta) - m * g * Cr * np.sign(v)
              - 0.5 * rho * Cd * A * abs(v) * v) / m
        return [dv, (vref - v) + kaw / ki * (thr - u)]

    sol = solve_ivp(f, (0, t[-1]), [vref, u0 / ki], method="LSODA", t_eval=t,
                    rtol=1e-10, atol=1e-10, max_step=0.01)
    assert sol.success
    v, z = sol.y
    return v, kp * (vref - v) + ki * z


@pytest.mark.parametrize("variant,kaw", [((), 2.0), (("windup",), 0.0)])
def test_cruise_control_against_solve_ivp(variant, kaw):
    d = load("cruise_control", variants=variant)
    res = blocksim.simulate(d, output_interval=0.5)
    v, u = _cruise_truth(res.t, kaw)
    assert np.max(np.abs(res["v"] - v)) < 1e-4
    assert np.max(np.abs(res["u"] - u)) < 1e-4
    assert np.max(res["u"]) > 1.0                  # the hill saturates the throttle
    assert np.array_equal(res["throttle"], np.clip(res["u"], 0, 1))
    if kaw == 0:                                   # windup: a larger overshoot
        good = blocksim.simulate(load("cruise_control"), output_interval=0.5)
        assert np.max(res["v"]) > np.max(good["v"]) + 0.1


def test_discrete_pi_zoh_exact_discretization():
    res = run("discrete_pi_zoh")
    Ts, Kp, Ki = 0.1, 10.0, 3.0
    a, b = np.exp(-Ts / 2), 0.5 * (1 - np.exp(-Ts / 2))
    n = 50
    y, u = np.zeros(n + 1), np.zeros(n + 1)
    w = 0.0
    for k in range(n + 1):
        r = 1.0 if k * Ts >= 1.0 - 1e-12 else 0.0
        e = r - y[k]
        u[k] = Kp * e + w
        w += Ki * Ts * e
        if k < n:
            y[k + 1] = a * y[k] + b * u[k]
    t = res.t
    k = np.minimum(np.floor(t / Ts + 1e-9).astype(int), n)
    exact = 0.5 * u[k] + (y[k] - 0.5 * u[k]) * np.exp(-(t - k * Ts) / 2)
    assert np.max(np.abs(res["y"] - exact)) < 1e-9
    assert np.max(np.abs(res["u"] - u[k])) < 1e-9


def test_discrete_pi_zoh_against_scipy_cont2discrete():
    from scipy import signal

    res = blocksim.simulate(load("discrete_pi_zoh"), output_times=np.arange(51) * 0.1)
    plant = signal.cont2discrete(([0.5], [2, 1]), 0.1, method="zoh")
    bz, az = np.ravel(plant[0]), plant[1]
    # closed loop in z: T = C P / (1 + C P), C = (Kp z + Ki Ts - Kp) / (z - 1)
    cn, cd = np.array([10.0, 0.3 - 10.0]), np.array([1.0, -1.0])
    num = np.polymul(cn, bz)
    den = np.polyadd(np.polymul(cd, az), num)
    r = (np.arange(51) >= 10).astype(float)
    _, y = signal.dlsim((np.trim_zeros(num, "f"), den, 0.1), r)
    assert np.max(np.abs(res["y"] - np.ravel(y))) < 1e-9


def _pvtol():
    m, J, r, g, c = 4, 0.0475, 0.25, 9.8, 0.05
    A = np.zeros((6, 6))
    A[0, 3] = A[1, 4] = A[2, 5] = 1
    A[3, 2], A[3, 3], A[4, 4] = -g, -c / m, -c / m
    B = np.zeros((6, 2))
    B[3, 0], B[4, 1], B[5, 0] = 1 / m, 1 / m, r / J
    return A, B


def test_pvtol_lqr_gain_and_closed_loop():
    d = load("pvtol_lqr")
    A, B = _pvtol()
    assert np.allclose(d.parameters["A"], A) and np.allclose(d.parameters["B"], B)
    K = B.T @ solve_continuous_are(A, B, np.eye(6), np.eye(2))
    assert np.allclose(d.parameters["K"], K, atol=1e-11)
    res = blocksim.simulate(d)
    xd = np.array([1.0, 0, 0, 0, 0, 0])
    Acl = A - B @ K
    x = np.array([xd + expm(Acl * t) @ (-xd) for t in res.t])
    assert np.max(np.abs(res["x"] - x)) < 1e-7
    assert np.max(np.abs(res["u"] - (-(x - xd) @ K.T))) < 1e-6


def test_pvtol_lqr_gain_matches_python_control():
    ct = pytest.importorskip("control")
    A, B = _pvtol()
    K, _, _ = ct.lqr(A, B, np.eye(6), np.eye(2))
    assert np.allclose(load("pvtol_lqr").parameters["K"], K, atol=1e-11)


def test_lorenz_against_solve_ivp():
    res = run("lorenz")
    s, r, b = 10.0, 28.0, 8.0 / 3.0
    ref = ode_truth(lambda t, v: [s * (v[1] - v[0]), v[0] * (r - v[2]) - v[1],
                                  v[0] * v[1] - b * v[2]], [1, 1, 1], res.t,
                    rtol=1e-13, atol=1e-13)
    early = res.t <= 5
    for k, name in enumerate("xyz"):
        assert np.max(np.abs(res[name][early] - ref[k][early])) < 1e-6
        assert np.max(np.abs(res[name] - ref[k])) < 1e-3   # chaos amplifies round-off


def test_lotka_volterra_against_solve_ivp_and_invariant():
    res = run("lotka_volterra")
    al, be, de, ga = 1.0, 0.1, 0.5, 1.2
    ref = ode_truth(lambda t, v: [al * v[0] - be * v[0] * v[1], de * v[0] * v[1] - ga * v[1]],
                    [10, 5], res.t)
    assert np.max(np.abs(res["prey"] - ref[0])) < 1e-6
    assert np.max(np.abs(res["predator"] - ref[1])) < 1e-6
    x, y = res["prey"], res["predator"]
    V = de * x - ga * np.log(x) + be * y - al * np.log(y)
    assert np.ptp(V) < 1e-7


def test_mass_spring_damper_step_closed_form():
    res = run("mass_spring_damper")
    m, k, b = 250.0, 40.0, 60.0
    wn, z = np.sqrt(k / m), b / (2 * np.sqrt(k * m))
    wd, t = wn * np.sqrt(1 - z ** 2), res.t
    x = (1 - np.exp(-z * wn * t) * (np.cos(wd * t) + z / np.sqrt(1 - z ** 2)
                                    * np.sin(wd * t))) / k
    assert np.max(np.abs(res["x"] - x)) < 1e-10


def test_mass_spring_damper_against_python_control():
    ct = pytest.importorskip("control")
    res = run("mass_spring_damper")
    sys = ct.ss([[0, 1.0], [-40 / 250, -60 / 250]], [[0], [1 / 250]], [[1.0, 0]], 0)
    _, y = ct.step_response(sys, T=res.t)
    assert np.max(np.abs(res["x"] - y)) < 1e-9


@pytest.mark.parametrize("name", [os.path.basename(p)[:-5] for p in
                                  sorted(glob.glob(os.path.join(EXAMPLES, "*.yaml")))])
def test_check_accepts_every_example(name):
    from blocksim_cli.main import main
    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["check", "-q", os.path.join(EXAMPLES, name + ".yaml")]) == 0


def yaml_lines(path):
    """Lines of a YAML file that are neither blank nor comments."""
    with open(path, encoding="utf-8") as f:
        return sum(1 for ln in f if ln.strip() and not ln.strip().startswith("#"))


def test_docs_state_the_yaml_line_counts():
    text = open(os.path.join(ROOT, "docs", "coming-from.md"), encoding="utf-8").read()
    for path in sorted(glob.glob(os.path.join(EXAMPLES, "*.yaml"))):
        name = os.path.basename(path)
        row = re.search(rf"\[`{re.escape(name)}`\][^\n]*", text)
        assert row, f"{name} missing from docs/coming-from.md"
        assert f"| {yaml_lines(path)} |" in row.group(0), (name, yaml_lines(path))


def test_lag_chain_against_the_exact_step_response():
    # the 50 lags in series as one state space x_k' = (x_{k-1} - x_k)/tau_k, stepped
    # exactly with the matrix exponential of the system augmented by the step input
    d = load("lag_chain")
    assert [b for b in d.blocks if b.startswith("lag")] == [f"lag[{i}]" for i in range(1, 51)]
    res = blocksim.simulate(d, rtol=1e-9, atol=1e-12)
    n, tau = 50, 0.02
    taus = tau * (1 + np.arange(1, n + 1) / n)
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = np.diag(-1 / taus) + np.diag(1 / taus[1:], -1)
    M[0, n] = 1 / taus[0]
    ref = np.array([expm(M * t)[:n, n] for t in res.t])
    assert np.max(np.abs(res["y"] - ref[:, -1])) < 1e-7
    assert np.max(np.abs(res["y10"] - ref[:, 9])) < 1e-7
    # the product of the 50 transfer functions: DC gain 1, mean delay sum(tau_k)
    t, y = res.t, res["y"]
    assert y[-1] == pytest.approx(1, abs=1e-5)
    mean_delay = np.trapezoid(1 - y, t) if hasattr(np, "trapezoid") else np.trapz(1 - y, t)
    assert mean_delay == pytest.approx(taus.sum(), rel=2e-3)


def _rate_limiter_truth(t, rise=1.0, fall=-0.5, tau=1.0):
    """The ideal rate limiter's output ``v`` (0, a ramp at ``rise`` from 0.5 s to 1,
    1, a ramp at ``fall`` from 5 s to 0, 0) and the lag ``tau y' = v - y``, y(0) = 0:
    on a segment ``v = a + b s`` (``s`` from the segment's start, ``y0`` there),
    ``y = a + b (s - tau) + (y0 - a + b tau) exp(-s / tau)``."""
    segs = [(0.0, 0.0, 0.0), (0.5, 0.0, rise), (0.5 + 1 / rise, 1.0, 0.0), (5.0, 1.0, fall),
            (5.0 - 1 / fall, 0.0, 0.0)]
    ends = [s[0] for s in segs[1:]] + [np.inf]
    v, y, y0 = np.full_like(t, np.nan), np.full_like(t, np.nan), 0.0
    for (t0, a, b), end in zip(segs, ends):
        lag = lambda s: a + b * (s - tau) + (y0 - a + b * tau) * np.exp(-s / tau)  # noqa: E731
        on = (t >= t0) & (t <= end)
        v[on], y[on] = a + b * (t[on] - t0), lag(t[on] - t0)
        y0 = lag(end - t0) if np.isfinite(end) else None
    return v, y


def test_rate_limiter_truth_is_the_lag_of_the_ramps():
    # the closed form against solve_ivp of the same lag, integrated across the kinks
    t = np.linspace(0, 10, 201)
    v, y = _rate_limiter_truth(t)
    vin = lambda s: np.interp(s, [0, 0.5, 1.5, 5, 7, 10], [0, 0, 1, 1, 0, 0])  # noqa: E731
    assert np.array_equal(v, vin(t))
    ref = ode_truth(lambda s, z: [vin(s) - z[0]], [0.0], t, max_step=0.01)
    assert np.max(np.abs(y - ref[0])) < 1e-9


@pytest.mark.parametrize("options", [{}, {"solver": "DOP853"}, {"solver": "BDF"},
                                     {"solver": "rk4", "dt": 0.01}],
                         ids=["RK45 as shipped", "DOP853", "BDF", "rk4"])
def test_rate_limiter_closed_form(options):
    res = run("rate_limiter", **options)
    v, y = _rate_limiter_truth(res.t)
    r = np.where(res.t < 0.5, 0.0, np.where(res.t < 5, 1.0, 0.0))
    assert np.array_equal(res["r"], r)
    # both ramps start at a step of the input and end where it is met again,
    # located: no switch is decided by the block's rule, so nothing to report
    assert [e[1:] for e in res.events] == [("rl", "switch")] * 2
    assert np.max(np.abs([e[0] for e in res.events] - np.array([1.5, 7.0]))) < 1e-11
    assert not any("rule" in w for w in res.warnings), res.warnings
    assert np.max(np.abs(res["v"] - v)) < 1e-9      # a ramp off by 1e-8 s fails
    assert np.max(np.abs(res["y"] - y)) < 1e-7
