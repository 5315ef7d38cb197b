"""blocksim.linearize / trim against python-control and analytic Jacobians."""

import numpy as np
import pytest

import blocksim
from blocksim import DiagramError
from blocksim.linear_system import LinearSystem
from helpers import pid_loop

W = np.logspace(-2, 3, 40)


def _same_poles(a, b, rtol=1e-7):
    a = np.sort_complex(np.asarray(a, dtype=complex))
    b = np.sort_complex(np.asarray(b, dtype=complex))
    assert a.shape == b.shape
    np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol)


def test_pid_on_second_order_plant_matches_control_feedback():
    control = pytest.importorskip("control")
    lin = blocksim.linearize(pid_loop(), inputs=["r.out"], outputs=["G.out"])
    s = control.tf("s")
    K = 2.0 + 1.0 / s + 0.5 * s / (0.01 * s + 1)
    G = 1 / (s ** 2 + 2 * s + 3)
    cl = control.feedback(K * G, 1)
    _same_poles(lin.poles(), cl.poles())
    np.testing.assert_allclose(lin.frequency_response(W)[0, 0], cl(1j * W), rtol=1e-9)
    np.testing.assert_allclose(lin.dc_gain(), [[1.0]], rtol=1e-9)
    _same_poles(lin.zeros(), control.ss(cl).zeros(), rtol=1e-6)
    # The loop opened at the plant input: -G_{u->u} = L = K G.
    L = -blocksim.linearize(pid_loop(), ["u.out"], ["u.out"], openings=["u.out"])
    np.testing.assert_allclose(L.frequency_response(W)[0, 0], (K * G)(1j * W), rtol=1e-9)


def test_lead_compensator_on_double_integrator():
    control = pytest.importorskip("control")
    d = blocksim.Diagram("lead")
    d.add("r", "Constant", value=0.0)
    d.add("e", "Sum", signs="+-")
    d.add("C", "TransferFunction", num=[10, 10], den=[0.1, 1])  # 10 (s+1)/(0.1 s+1)
    d.add("i1", "Integrator")
    d.add("i2", "Integrator")
    d.connect("r.out", "e.in1")
    d.connect("i2.out", "e.in2")
    d.connect("e.out", "C.in")
    d.connect("C.out", "i1.in")
    d.connect("i1.out", "i2.in")
    lin = blocksim.linearize(d, ["r.out"], ["i2.out"])
    C = control.tf([10, 10], [0.1, 1])
    P = control.tf([1], [1, 0, 0])
    cl = control.feedback(C * P, 1)
    _same_poles(lin.poles(), cl.poles())
    np.testing.assert_allclose(lin.frequency_response(W)[0, 0], cl(1j * W), rtol=1e-9)
    # open loop at the error: margins of C P
    L = -blocksim.linearize(d, ["e.out"], ["e.out"], openings=["e.out"])
    gm, pm, wg, wp = control.margin(L.to_control())
    gm2, pm2, _, wp2 = control.margin(C * P)
    assert pm == pytest.approx(pm2, rel=1e-6) and wp == pytest.approx(wp2, rel=1e-6)


def test_mimo_2x2_loop_matches_interconnect():
    control = pytest.importorskip("control")
    Ap = np.array([[-1.0, 0.5], [0.0, -2.0]])
    Bp = np.array([[1.0, 0.0], [0.3, 1.0]])
    Cp = np.array([[1.0, 0.0], [0.2, 1.0]])
    Ak = np.array([[0.0, 0.0], [0.0, 0.0]])
    Bk = np.eye(2)
    Ck = np.array([[0.8, 0.0], [0.1, 1.5]])
    Dk = np.array([[2.0, 0.1], [0.0, 3.0]])
    d = blocksim.Diagram("mimo")
    d.add("r", "Constant", value=[0.0, 0.0])
    d.add("e", "Sum", signs="+-")
    d.add("K", "StateSpace", A=Ak, B=Bk, C=Ck, D=Dk)
    d.add("P", "StateSpace", A=Ap, B=Bp, C=Cp)
    d.connect("r.out", "e.in1")
    d.connect("P.out", "e.in2")
    d.connect("e.out", "K.in")
    d.connect("K.out", "P.in")
    lin = blocksim.linearize(d, ["r.out"], ["P.out"])
    assert lin.input_names == ["r.out[0]", "r.out[1]"]
    P = control.ss(Ap, Bp, Cp, 0, inputs=["u[0]", "u[1]"], outputs=["y[0]", "y[1]"], name="P")
    K = control.ss(Ak, Bk, Ck, Dk, inputs=["e[0]", "e[1]"], outputs=["u[0]", "u[1]"], name="K")
    S = control.summing_junction(inputs=["r", "-y"], output="e", dimension=2, name="S")
    cl = control.interconnect([P, K, S], inplist=["r[0]", "r[1]"],
                             outlist=["y[0]", "y[1]"])
    _same_poles(lin.poles(), cl.poles())
    got = lin.frequency_response(W)
    want = np.stack([[cl(1j * w)[i, j] for w in W] for i in range(2) for j in range(2)])
    np.testing.assert_allclose(got.reshape(4, -1), want, rtol=1e-9)


def test_pendulum_and_van_der_pol_match_analytic_jacobian():
    g, l, c = 9.81, 0.7, 0.3
    d = blocksim.Diagram("pend")
    d.add("tau", "Constant", value=0.0)
    d.add("p", "NonlinearSystem", f=lambda t, x, u: [x[1], -g / l * np.sin(x[0]) - c * x[1]
                                                     + u[0]],
          h=lambda t, x, u: [np.sin(x[0])], x0=[0.0, 0.0])
    d.connect("tau.out", "p.in")
    for theta in (0.0, 0.4, np.pi):
        lin = blocksim.linearize(d, ["tau.out"], ["p.out"], x=[theta, 0.0])
        A = np.array([[0, 1], [-g / l * np.cos(theta), -c]])
        np.testing.assert_allclose(lin.A, A, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(lin.B, [[0], [1]], atol=1e-9)
        np.testing.assert_allclose(lin.C, [[np.cos(theta), 0]], atol=1e-9)
    mu = 1.5
    v = blocksim.Diagram("vdp")
    v.add("o", "NonlinearSystem", f="[x[1], mu*(1 - x[0]**2)*x[1] - x[0]]", inputs=0,
          x0=[0.0, 0.0], constants={"mu": mu})
    lin = blocksim.linearize(v, [], ["o.out"])
    np.testing.assert_allclose(lin.A, [[0, 1], [-1, mu]], atol=1e-9)
    assert lin.poles().real.min() > 0   # unstable origin
    lin = blocksim.linearize(v, [], ["o.out"], x=[1.0, 2.0])
    np.testing.assert_allclose(lin.A, [[0, 1], [-1 - 2 * mu * 1 * 2, mu * (1 - 1)]], atol=1e-8)


def test_saturation_branch_is_the_operating_points():
    d = blocksim.Diagram("sat")
    d.add("r", "Constant", value=0.0)
    d.add("s", "Saturation", lower=-1, upper=1)
    d.add("g", "TransferFunction", num=[1], den=[1, 1])
    d.connect("r.out", "s.in")
    d.connect("s.out", "g.in")
    assert blocksim.linearize(d, ["r.out"], ["g.out"]).dc_gain()[0, 0] == pytest.approx(1.0)
    assert blocksim.linearize(d, ["r.out"], ["g.out"], u=[3.0]).dc_gain()[0, 0] == 0.0


def test_delay_needs_pade_and_matches_control_pade():
    control = pytest.importorskip("control")
    d = blocksim.Diagram("dl")
    d.add("r", "Constant", value=0.0)
    d.add("e", "Sum", signs="+-")
    d.add("G", "TransferFunction", num=[2], den=[1, 1])
    d.add("dly", "Delay", delay=0.3)
    d.connect("r.out", "e.in1")
    d.connect("dly.out", "e.in2")
    d.connect("e.out", "G.in")
    d.connect("G.out", "dly.in")
    with pytest.raises(DiagramError, match="dly.*pade_order"):
        blocksim.linearize(d, ["r.out"], ["G.out"])
    lin = blocksim.linearize(d, ["r.out"], ["G.out"], pade_order=3)
    num, den = control.pade(0.3, 3)
    G = control.tf([2], [1, 1])
    cl = control.feedback(G, control.tf(num, den))
    _same_poles(lin.poles(), cl.poles())
    np.testing.assert_allclose(lin.frequency_response(W)[0, 0], cl(1j * W), rtol=1e-9)


def test_pade_matches_exp_at_low_frequency():
    from blocksim.linearize import pade
    num, den = pade(0.5, 4)
    w = np.array([0.1, 1.0])
    val = np.polyval(num, 1j * w) / np.polyval(den, 1j * w)
    np.testing.assert_allclose(val, np.exp(-0.5j * w), atol=1e-8)


def test_rejections_are_one_clear_message():
    d = blocksim.Diagram("z")
    d.add("r", "Constant", value=1.0)
    d.add("z", "UnitDelay", sample_time=0.1)
    d.connect("r.out", "z.in")
    with pytest.raises(DiagramError, match="'z'.*discrete"):
        blocksim.linearize(d, ["r.out"], ["z.out"])
    d = pid_loop()
    with pytest.raises(DiagramError, match="'G.ot' is not an output port.*did you mean 'G.out'"):
        blocksim.linearize(d, ["r.out"], ["G.ot"])
    with pytest.raises(DiagramError, match="x has 3 elements"):
        blocksim.linearize(d, ["r.out"], ["G.out"], x=[0, 0, 0])
    with pytest.raises(DiagramError, match="pade_order"):
        blocksim.linearize(d, ["r.out"], ["G.out"], pade_order=0)


def test_input_at_an_input_port_and_at_an_inport():
    d = blocksim.Diagram("two")
    d.add("a", "Gain", K=3.0)
    d.add("g1", "TransferFunction", num=[1], den=[1, 1])
    d.add("g2", "TransferFunction", num=[1], den=[1, 2])
    d.connect("a.out", "g1.in")
    d.connect("a.out", "g2.in")
    d.add_inport("u", "a.in")
    d.add_outport("y1", "g1.out")
    d.add_outport("y2", "g2.out")
    lin = blocksim.linearize(d)          # the diagram's own inports and outports
    np.testing.assert_allclose(lin.dc_gain(), [[3.0], [1.5]], rtol=1e-12)
    assert lin.input_names == ["u"] and lin.output_names == ["y1", "y2"]
    # at the input port g1.in only g1 sees the input
    d2 = blocksim.Diagram("two")
    d2.add("c", "Constant", value=1.0)
    for b in ("a", "g1", "g2"):
        d2.add(b, d.blocks[b].copy())   # an instance belongs to one diagram
    d2.connect("c.out", "a.in")
    d2.connect("a.out", "g1.in")
    d2.connect("a.out", "g2.in")
    lin = blocksim.linearize(d2, ["g1.in"], ["g1.out", "g2.out"])
    np.testing.assert_allclose(lin.dc_gain(), [[1.0], [0.0]], atol=1e-12)
    assert lin.operating_point["y"] == pytest.approx([0.0, 0.0])


def test_trim_pendulum_with_torque():
    g, l = 9.81, 1.0
    d = blocksim.Diagram("pend")
    d.add("tau", "Constant", value=0.0)
    d.add("p", "NonlinearSystem", f="[x[1], -g/l*sin(x[0]) - 0.5*x[1] + u[0]]",
          x0=[0.3, 0.0], constants={"g": g, "l": l})
    d.connect("tau.out", "p.in")
    res = blocksim.trim(d, ["tau.out"], u=[4.0])
    assert res.success and res.max_residual < 1e-10
    assert res.x[0] == pytest.approx(np.arcsin(4.0 / g), abs=1e-10)
    lin = blocksim.linearize(d, ["tau.out"], ["p.out"], x=res, u=[4.0])
    assert lin.A[1, 0] == pytest.approx(-g * np.cos(res.x[0]), rel=1e-8)


def _rohrs(with_h=True, **over):
    """The Rohrs design; ``with_h=False``: its variant no_H (H(s) = 1)."""
    return blocksim.load("diagrams/rohrs.yaml", variants=() if with_h else ("no_H",),
                         overrides=over or None)


@pytest.mark.parametrize("with_h", [True, False])
def test_rohrs_linearization_predicts_a_small_step(with_h):
    """At the equilibrium for r = 0.5 the saturation is inactive: the linear model's
    step response is the nonlinear diagram's response to r = 0.5 -> 0.51."""
    d = _rohrs(with_h)
    eq = blocksim.trim(d)
    assert eq.success
    lin = blocksim.linearize(d, ["r.out"], ["plant.y"], x=eq)
    assert lin.n_states == (8 if with_h else 6)
    assert lin.poles().real.max() < 0          # the loop is stable there
    assert lin.dc_gain()[0, 0] == pytest.approx(1.0, abs=1e-9)   # y tracks r
    d2 = _rohrs(with_h, r_bias=0.51)
    plan = blocksim.compile_diagram(d2)
    plan.x0[:] = eq.x
    res = blocksim.simulate(plan, solver="RK45", t_final=20.0, rtol=1e-10, atol=1e-12)
    t = res.t
    want = 0.5 + 0.01 * lin.step_response(t)[:, 0, 0]
    np.testing.assert_allclose(res["y"], want, atol=1e-7)
    # the step moves y: the comparison is not trivially of constants
    assert np.ptp(res["y"]) > 5e-3


def test_linear_system_npz_round_trip_and_control(tmp_path):
    lin = blocksim.linearize(pid_loop(), ["r.out"], ["G.out"])
    lin.to_npz(tmp_path / "m.npz")
    back = LinearSystem.from_npz(tmp_path / "m.npz")
    for k in "ABCD":
        np.testing.assert_array_equal(getattr(back, k), getattr(lin, k))
    assert back.state_names == lin.state_names and back.input_names == ["r.out"]
    z = np.load(tmp_path / "m.npz")
    assert set(z.files) >= {"A", "B", "C", "D", "state_names", "input_names", "output_names"}


def test_to_control_without_control_names_the_extra(monkeypatch):
    import builtins
    real = builtins.__import__

    def fake(name, *a, **k):
        if name == "control" or name.startswith("control."):
            raise ImportError("No module named 'control'")
        return real(name, *a, **k)
    monkeypatch.setattr(builtins, "__import__", fake)
    lin = LinearSystem([[-1.0]], [[1.0]], [[1.0]], [[0.0]])
    with pytest.raises(ImportError, match=r'pip install "blocksim\[control\]"'):
        lin.to_control()
