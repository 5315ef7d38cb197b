"""Source blocks against analytic results."""

import numpy as np
import pytest

import blocksim
from blocksim.errors import DiagramError, ParameterError

SOLVERS = [("rk4", 0.01), ("RK45", None)]


def run(d, t_final, solver="rk4", dt=0.01, **kw):
    return blocksim.simulate(d, t_final=t_final, solver=solver, dt=dt, **kw)


def with_integrator(src_type, **params):
    """``src -> Integrator``: the integral checks what the solver saw."""
    d = blocksim.Diagram()
    d.add("src", src_type, **params)
    d.add("int", "Integrator")
    d.connect("src.out", "int.in")
    d.name_signal("y", "src.out")
    d.name_signal("z", "int.out")
    return d


# -- Ramp ----------------------------------------------------------------------
@pytest.mark.parametrize("solver,dt", SOLVERS)
def test_ramp_matches_analytic_and_lands_on_start(solver, dt):
    d = with_integrator("Ramp", slope=2.0, start=0.37, initial=1.0)
    res = run(d, 2.0, solver, dt)
    t = res.t
    assert 0.37 in t
    np.testing.assert_allclose(res["y"], np.where(t >= 0.37, 1 + 2 * (t - 0.37), 1.0),
                               rtol=0, atol=1e-13)
    # z = t + (t - 0.37)^2 after the start: exact for rk4 and RK45 (polynomial
    # of degree 2 on each segment, and the kink is a breakpoint).
    z = t + np.where(t >= 0.37, (t - 0.37) ** 2, 0.0)
    np.testing.assert_allclose(res["z"], z, rtol=0, atol=1e-10)


def test_ramp_vector_and_validation():
    d = blocksim.Diagram()
    d.add("r", "Ramp", slope=[1.0, -1.0], start=0.0, initial=0.5)
    d.name_signal("y", "r.out")
    res = run(d, 1.0)
    np.testing.assert_allclose(res["y"], np.column_stack([0.5 + res.t, 0.5 - res.t]),
                               atol=1e-14)
    with pytest.raises(ParameterError, match="slope"):
        blocksim.Diagram().add("r", "Ramp", slope=[1, 2], initial=[1, 2, 3])
    with pytest.raises(ParameterError, match="start"):
        blocksim.Diagram().add("r", "Ramp", start=float("nan"))


# -- Pulse ---------------------------------------------------------------------
def pulse_truth(t, amp, period, duty, delay):
    phase = np.mod(t - delay, period)
    return np.where((t >= delay) & (phase < period * duty / 100), amp, 0.0)


@pytest.mark.parametrize("solver,dt", SOLVERS)
def test_pulse_edges_landed_and_integral_exact(solver, dt):
    amp, period, duty, delay = 2.0, 0.7, 30.0, 0.25
    d = with_integrator("Pulse", amplitude=amp, period=period, duty_cycle=duty,
                        phase_delay=delay)
    res = run(d, 3.0, solver, dt)
    t = res.t
    rises = delay + np.arange(5) * period
    falls = rises + period * duty / 100
    edges = np.concatenate([rises, falls])
    edges = edges[edges <= 3.0]
    assert np.isin(edges, t).all(), "every edge time is in the log"
    # At logged points away from edges the value is the ideal pulse; at an
    # edge the accepted value is the right limit.
    y_edge = {float(e): (amp if e in rises else 0.0) for e in edges}
    for tk, yk in zip(t, res["y"]):
        if float(tk) in y_edge:
            assert yk == y_edge[float(tk)]
    away = np.min(np.abs(t[:, None] - edges[None, :]), axis=1) > 1e-9
    np.testing.assert_array_equal(res["y"][away], pulse_truth(t[away], amp, period, duty, delay))
    # The integral is piecewise linear: exact only if the edges were landed.
    width = period * duty / 100

    def integral(tt):
        full = np.floor((tt - delay) / period)
        rem = np.clip(tt - delay - full * period, 0, width)
        return np.where(tt >= delay, amp * (full * width + rem), 0.0)
    np.testing.assert_allclose(res["z"], integral(t), rtol=0, atol=1e-12)


def test_pulse_validation():
    with pytest.raises(ParameterError, match="period"):
        blocksim.Diagram().add("p", "Pulse", period=0)
    for bad in (0, 100, -5):
        with pytest.raises(ParameterError, match="duty_cycle"):
            blocksim.Diagram().add("p", "Pulse", duty_cycle=bad)
    with pytest.raises(ParameterError, match="phase_delay"):
        blocksim.Diagram().add("p", "Pulse", phase_delay="soon")


# -- Clock ---------------------------------------------------------------------
@pytest.mark.parametrize("solver,dt", SOLVERS)
def test_clock_is_time_and_integrates_to_half_t_squared(solver, dt):
    d = with_integrator("Clock")
    res = run(d, 2.0, solver, dt)
    np.testing.assert_array_equal(res["y"], res.t)
    np.testing.assert_allclose(res["z"], res.t ** 2 / 2, rtol=0, atol=1e-12)


# -- FromExpression ------------------------------------------------------------
def test_from_expression_scalar_and_vector():
    d = blocksim.Diagram()
    d.add("a", "FromExpression", expression="0.5*sin(0.2*t) + pi")
    d.add("b", "FromExpression", expression="array([t, t**2, 1])")
    d.name_signal("a", "a.out")
    d.name_signal("b", "b.out")
    res = run(d, 1.0, dt=0.1)
    t = res.t
    np.testing.assert_allclose(res["a"], 0.5 * np.sin(0.2 * t) + np.pi, atol=1e-15)
    np.testing.assert_allclose(res["b"], np.column_stack([t, t ** 2, np.ones_like(t)]),
                               atol=1e-15)


@pytest.mark.parametrize("solver,dt", SOLVERS)
def test_from_expression_breakpoints_are_landed(solver, dt):
    d = with_integrator("FromExpression", expression="3 if t >= 0.333 else -1",
                        breakpoints=[0.333, 5.0])
    res = run(d, 1.0, solver, dt)
    assert 0.333 in res.t
    z = np.where(res.t >= 0.333, -0.333 + 3 * (res.t - 0.333), -res.t)
    np.testing.assert_allclose(res["z"], z, rtol=0, atol=1e-12)


def test_from_expression_errors_name_the_parameter():
    with pytest.raises(DiagramError, match="parameter 'expression'"):
        blocksim.Diagram().add("e", "FromExpression", expression="sin(")
    with pytest.raises(DiagramError, match="parameter 'expression'"):
        blocksim.Diagram().add("e", "FromExpression", expression="x + t")
    with pytest.raises(DiagramError, match="parameter 'expression'"):
        blocksim.Diagram().add("e", "FromExpression", expression="__import__('os')")
    with pytest.raises(ParameterError, match="expression"):
        blocksim.Diagram().add("e", "FromExpression", expression="eye(2)")
    with pytest.raises(ParameterError, match="expression"):
        blocksim.Diagram().add("e", "FromExpression")
    with pytest.raises(ParameterError, match="breakpoints"):
        blocksim.Diagram().add("e", "FromExpression", expression="t", breakpoints=["x"])


# -- FromTable -----------------------------------------------------------------
TIME = [0.0, 1.0, 2.0, 3.0]
VALUES = [0.0, 2.0, 1.0, 1.5]


def table(**params):
    d = blocksim.Diagram()
    d.add("tab", "FromTable", **params)
    d.name_signal("y", "tab.out")
    return d


def test_from_table_interpolates_and_holds():
    res = run(table(time=TIME, values=VALUES), 4.0, t0=-1.0, dt=0.05)
    np.testing.assert_allclose(res["y"], np.interp(res.t, TIME, VALUES), atol=1e-14)


def test_from_table_extrapolation_options():
    res = run(table(time=TIME, values=VALUES, extrapolation="linear"), 4.0, t0=-1.0, dt=0.05)
    lin = np.interp(res.t, TIME, VALUES)
    lin = np.where(res.t < 0, 2 * res.t, lin)
    lin = np.where(res.t > 3, 1.5 + 0.5 * (res.t - 3), lin)
    np.testing.assert_allclose(res["y"], lin, atol=1e-13)
    res = run(table(time=TIME, values=VALUES, extrapolation="zero"), 4.0, t0=-1.0, dt=0.05)
    zero = np.where((res.t >= 0) & (res.t < 3), np.interp(res.t, TIME, VALUES), 0.0)
    np.testing.assert_allclose(res["y"], zero, atol=1e-13)


@pytest.mark.parametrize("solver,dt", SOLVERS)
def test_from_table_jump_is_a_breakpoint(solver, dt):
    # A repeated time is a jump: 0 -> 1 ramp, then 5 from t = 1.234 on.
    d = table(time=[0, 1.234, 1.234, 2], values=[0, 1.234, 5, 5])
    d.add("int", "Integrator")
    d.connect("tab.out", "int.in")
    d.name_signal("z", "int.out")
    res = run(d, 2.0, solver, dt)
    assert 1.234 in res.t
    k = int(np.flatnonzero(res.t == 1.234)[0])
    assert res["y"][k] == 5.0
    z = np.where(res.t < 1.234, res.t ** 2 / 2, 1.234 ** 2 / 2 + 5 * (res.t - 1.234))
    np.testing.assert_allclose(res["z"], z, rtol=0, atol=1e-11)


def test_from_table_files(tmp_path):
    t = np.array(TIME)
    v = np.column_stack([VALUES, np.array(VALUES) * 10])
    csv = tmp_path / "series.csv"
    csv.write_text("t,a,b\n" + "\n".join(f"{a},{b},{c}" for a, (b, c) in zip(t, v)) + "\n")
    npz = tmp_path / "series.npz"
    np.savez(npz, t=t, y=v)
    want = np.column_stack([np.interp(np.linspace(0, 3, 31), t, v[:, 0]),
                            np.interp(np.linspace(0, 3, 31), t, v[:, 1])])
    for path in (csv, npz, str(csv)):
        res = run(table(path=path), 3.0, dt=0.1)
        np.testing.assert_allclose(res["y"], want, atol=1e-13)


def test_from_table_reads_a_result_csv(tmp_path):
    d = blocksim.Diagram()
    d.add("s", "Sine")
    d.name_signal("y", "s.out")
    res = run(d, 1.0, dt=0.1)
    res.to_csv(tmp_path / "out.csv")
    back = run(table(path=tmp_path / "out.csv"), 1.0, dt=0.1)
    np.testing.assert_allclose(back["y"], res["y"], atol=1e-15)


def test_from_table_validation(tmp_path):
    add = blocksim.Diagram().add
    with pytest.raises(ParameterError, match="time"):
        add("a", "FromTable", time=[0, 2, 1], values=[0, 1, 2])
    with pytest.raises(ParameterError, match="time"):
        add("a", "FromTable", time=[0, 1, 1, 1], values=[0, 1, 2, 3])
    with pytest.raises(ParameterError, match="values"):
        add("a", "FromTable", time=[0, 1, 2], values=[0, 1])
    with pytest.raises(ParameterError, match="values"):
        add("a", "FromTable", time=[0, 1])
    with pytest.raises(ParameterError, match="path"):
        add("a", "FromTable", path=tmp_path / "missing.csv")
    with pytest.raises(ParameterError, match="path"):
        add("a", "FromTable", path=tmp_path / "x.csv", time=[0], values=[1])
    bad = tmp_path / "bad.csv"
    bad.write_text("time,y\n0,1\n")
    with pytest.raises(ParameterError, match="path"):
        add("a", "FromTable", path=bad)
    npz = tmp_path / "noy.npz"
    np.savez(npz, t=[0, 1])
    with pytest.raises(ParameterError, match="path"):
        add("a", "FromTable", path=npz)
    with pytest.raises(ParameterError, match="extrapolation"):
        add("a", "FromTable", time=[0, 1], values=[0, 1], extrapolation="cubic")


# -- BandLimitedWhiteNoise -----------------------------------------------------
def noise(power=1.0, ts=0.01, seed=1, integrate=False):
    d = blocksim.Diagram()
    d.add("n", "BandLimitedWhiteNoise", power=power, sample_time=ts, seed=seed)
    d.name_signal("y", "n.out")
    if integrate:
        d.add("int", "Integrator")
        d.connect("n.out", "int.in")
        d.name_signal("z", "int.out")
    return d


def draws(seed, n, w=None):
    """Reference: the documented draw order (sample-major, element-minor)."""
    rng = np.random.default_rng(seed)
    if w is None:
        return np.array([rng.standard_normal() for _ in range(n)])
    return np.array([rng.standard_normal(w) for _ in range(n)])


def test_noise_statistics():
    P, Ts, n = np.array([1.0, 4.0]), 0.01, 20000
    res = run(noise(P, Ts), (n - 1) * Ts, dt=Ts)
    y = res["y"]
    assert y.shape == (n, 2)
    var = P / Ts
    for i in range(2):
        # Sample variance of n iid normals: Var(s^2) = 2 sigma^4 / (n - 1).
        # Assert within 5 standard errors (a false alarm has odds ~6e-7).
        s2 = np.var(y[:, i], ddof=1)
        assert abs(s2 - var[i]) < 5 * np.sqrt(2 / (n - 1)) * var[i]
        # Mean within 5 sigma / sqrt(n).
        assert abs(np.mean(y[:, i])) < 5 * np.sqrt(var[i] / n)
    # Successive samples uncorrelated (white): |r1| < 5 / sqrt(n).
    r1 = np.corrcoef(y[:-1, 0], y[1:, 0])[0, 1]
    assert abs(r1) < 5 / np.sqrt(n)


@pytest.mark.parametrize("solver,dt,interval", [("rk4", 0.0025, None), ("RK45", None, None),
                                                ("RK45", None, 0.025)])
def test_noise_values_exact_held_and_reproducible(solver, dt, interval):
    P, Ts, seed = 2.0, 0.1, 7
    res = run(noise(P, Ts, seed, integrate=True), 3.0, solver, dt, output_interval=interval)
    t, y = res.t, res["y"]
    if solver == "rk4" or interval:
        assert len(t) > 100  # points between the hits: the value is held there
    k = np.floor(t / Ts + 1e-9).astype(int)
    g = draws(seed, k.max() + 1)
    # Exactly sqrt(P/Ts) * g_k on [k Ts, (k+1) Ts), hits landed.
    assert np.isin(np.arange(31) * Ts, t).all()
    np.testing.assert_array_equal(y, np.sqrt(P / Ts) * g[k])
    # The integral of a held sequence is exact for both solvers.
    z = Ts * np.concatenate([[0], np.cumsum(np.sqrt(P / Ts) * g)])
    zt = z[k] + (t - k * Ts) * np.sqrt(P / Ts) * g[k]
    np.testing.assert_allclose(res["z"], zt, rtol=0, atol=1e-12)
    again = run(noise(P, Ts, seed, integrate=True), 3.0, solver, dt, output_interval=interval)
    assert np.array_equal(again["y"], y) and np.array_equal(again["z"], res["z"])
    other = run(noise(P, Ts, seed + 1, integrate=True), 3.0, solver, dt,
                output_interval=interval)
    assert not np.array_equal(other["y"], y)


def test_noise_vector_draw_order_and_same_plan_twice():
    P, Ts, seed = [1.0, 0.5, 3.0], 0.2, 11
    plan = blocksim.compile_diagram(noise(P, Ts, seed))
    a = blocksim.simulate(plan, t_final=1.0, solver="rk4", dt=0.2)
    b = blocksim.simulate(plan, t_final=1.0, solver="rk4", dt=0.2)
    g = draws(seed, 6, w=3)
    np.testing.assert_array_equal(a["y"], np.sqrt(np.array(P) / Ts) * g)
    assert np.array_equal(a["y"], b["y"])  # the generator is reset per run


def test_noise_start_time_skips_earlier_draws():
    Ts, seed = 0.1, 3
    res = run(noise(1.0, Ts, seed), 1.0, t0=0.35, dt=0.05)
    g = draws(seed, 11)
    k = np.floor(res.t / Ts + 1e-9).astype(int)
    np.testing.assert_array_equal(res["y"], np.sqrt(1.0 / Ts) * g[k])


def test_noise_zero_power_and_validation():
    res = run(noise(0.0, 0.01), 0.1)
    assert not res["y"].any()
    add = blocksim.Diagram().add
    with pytest.raises(ParameterError, match="sample_time"):
        add("n", "BandLimitedWhiteNoise", sample_time=0)
    with pytest.raises(ParameterError, match="power"):
        add("n", "BandLimitedWhiteNoise", power=[1, -1])
    with pytest.raises(ParameterError, match="seed"):
        add("n", "BandLimitedWhiteNoise", seed=-1)
    with pytest.raises(ParameterError, match="seed"):
        add("n", "BandLimitedWhiteNoise", seed=1.5)


def test_from_table_path_in_a_diagram_file_is_relative_to_the_file(tmp_path, monkeypatch):
    sub = tmp_path / "sub"
    sub.mkdir()
    (sub / "table.csv").write_text("t,y\n0,0\n1,2\n2,2\n")
    (sub / "d.yaml").write_text(
        "blocksim: 1\nblocks:\n  tab: {type: FromTable, path: table.csv}\n"
        "signals:\n  y: tab.out\n")
    monkeypatch.chdir(tmp_path)  # not the file's folder
    d = blocksim.load(sub / "d.yaml")
    res = run(d, 2.0, dt=0.5)
    np.testing.assert_array_equal(res["y"], [0.0, 1.0, 2.0, 2.0, 2.0])
