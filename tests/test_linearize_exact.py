"""linearize is exact where blocks are linear: against models built by hand.

The references are written here from the blocks' transfer functions and the
paper's equations (``docs/designs.md``), realized with ``scipy.signal.tf2ss``
and closed with python-control's ``interconnect``; nothing is read back from
blocksim's own matrices. Central differences over the whole plan (the method
before the exact one) miss these tolerances by four orders of magnitude on a
diagram with one nonlinear block (the Rohrs design's Saturation).
"""

import numpy as np
import pytest
from scipy import signal

import blocksim
from helpers import pid_loop

control = pytest.importorskip("control")

W = np.logspace(-2, 2.5, 25)


def _rel(a, b):
    """Largest entry difference over the largest entry: ``|a - b|_max / |b|_max``."""
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def _tf(num, den, inp, out, name):
    """A python-control StateSpace of ``num/den`` in the controllable form of tf2ss."""
    A, B, C, D = signal.tf2ss(num, den)
    return control.ss(A, B, C, D, inputs=inp, outputs=out, name=name)


def _gain(k, inp, out, name):
    return control.ss([], [], [], [[k]], inputs=inp, outputs=out, name=name)


def test_pid_loop_matrices_equal_interconnect_to_rounding():
    kp, ki, kd, tf = 2.0, 1.0, 0.5, 0.01
    lin = blocksim.linearize(pid_loop(kp, ki, kd, tf), ["r.out"], ["G.out"])
    assert lin.state_names == ["D", "G[0]", "G[1]", "I"]
    # the same states in the same order: D, G, I
    parts = [_tf([kd, 0], [tf, 1], "e", "ud", "D"), _tf([1], [1, 2, 3], "u", "y", "G"),
             _tf([1], [1, 0], "ei", "ui", "I"), _gain(kp, "e", "up", "P"),
             _gain(ki, "e", "ei", "Ki"),
             control.summing_junction(["r", "-y"], "e", name="E"),
             control.summing_junction(["up", "ui", "ud"], "u", name="U")]
    cl = control.interconnect(parts, inplist=["r"], outlist=["y"])
    for got, want in ((lin.A, cl.A), (lin.B, cl.B), (lin.C, cl.C), (lin.D, cl.D)):
        assert _rel(got, want) < 1e-14


def _pid_example_reference(p):
    """``diagrams/examples/pid_second_order.yaml`` closed from set point to plant output."""
    s = control.tf("s")
    K = p["Kp"] + p["Ki"] / s + p["Kd"] * s / (p["tau_d"] * s + 1)
    G = p["K"] / (s * (p["T_act"] * s + 1))
    return control.feedback(K * G, 1)


def test_pid_example_file_frequency_response_to_rounding():
    d = blocksim.load("diagrams/examples/pid_second_order.yaml")
    lin = blocksim.linearize(d, ["sp.out"], ["plant.out"])
    ref = _pid_example_reference({"Kp": 1.5, "Ki": 0.5, "Kd": 0.1, "tau_d": 0.1, "K": 0.4,
                                  "T_act": 0.5})
    got = lin.frequency_response(W)[0, 0]
    want = ref(1j * W)
    assert _rel(got, want) < 1e-13
    np.testing.assert_allclose(np.sort_complex(lin.poles()), np.sort_complex(ref.poles()),
                               rtol=1e-12)


def _rohrs_reference(theta, theta_hat=0.0, with_h=True, tau_f=0.1, c_tau=2.0):
    """The closed loop r -> y of designs.md's Example 5, written from its equations.

    The saturation is inactive (slope 1); ``r'`` is a separate source, not an input.
    """
    f = ([1.0, 0.0], [tau_f, 1.0])               # s / (tau_f s + 1)
    parts = [
        _tf([229.0], [1, 30, 229], "u", "uxi", "H") if with_h else _gain(1.0, "u", "uxi", "H"),
        control.ss([[-(3 + theta)]], [[2.0]], [[1.0]], [[0.0]], inputs="uxi", outputs="y",
                   name="x"),
        # observer xn' = -(3+theta_hat) xn + 2 u, d = y - xn
        control.ss([[-(3 + theta_hat)]], [[2.0]], [[1.0]], [[0.0]], inputs="u", outputs="xn",
                   name="obs"),
        control.summing_junction(["y", "-xn"], "d", name="dsum"),
        # primary xp' = -(3+theta_hat) xp + 2 up
        control.ss([[-(3 + theta_hat)]], [[2.0]], [[1.0]], [[0.0]], inputs="up", outputs="xp",
                   name="prim"),
        _tf(*f, "d", "dd", "dd"),
        _tf(*f, "up", "dup", "dup"),
        control.ss([], [], [], [[0.5 * (2 + theta_hat), 0.5, -0.5, -0.5]],
                   inputs=["xp", "r", "d", "dd"], outputs="up", name="law"),
        control.ss([], [], [], [[c_tau, 1.0]], inputs=["dup", "up"], outputs="v", name="vsum"),
        _tf([1.0], [c_tau, 1.0], "v", "u", "C"),
    ]
    return control.interconnect(parts, inplist=["r"], outlist=["y"])


def _rohrs(theta, with_h=True):
    d = blocksim.load("diagrams/rohrs.yaml", variants=() if with_h else ("no_H",),
                      overrides={"theta": theta})
    return d, blocksim.trim(d)


@pytest.mark.parametrize("with_h", [True, False])
@pytest.mark.parametrize("theta", [-2.0, 0.0])
def test_rohrs_closed_loop_equals_the_papers_equations(theta, with_h):
    d, eq = _rohrs(theta, with_h)
    assert eq.success
    lin = blocksim.linearize(d, ["r.out"], ["plant.y"], x=eq)
    ref = _rohrs_reference(theta, with_h=with_h)
    got = lin.frequency_response(W)[0, 0]
    want = np.array([ref(1j * w) for w in W])
    assert _rel(got, want) < 1e-13
    assert _rel(lin.dc_gain(), ref.dcgain()) < 1e-13
    # the transfer functions agree; the realizations differ only by a change of basis
    assert lin.n_states == ref.nstates


def test_a_solved_algebraic_loop_is_closed_by_the_linear_solve():
    """y = u - y^3 (a Sum and a Function): dy/du = 1 / (1 + 3 y^2) at the root."""
    d = blocksim.Diagram("cubic")
    d.add("u", "Constant", value=10.0)
    d.add("sum", "Sum", signs="+-")
    d.add("f", "Function", expression="u**3")
    d.add("g", "TransferFunction", num=[1], den=[1, 1])
    d.connect("u.out", "sum.in1")
    d.connect("sum.out", "f.in")
    d.connect("sum.out", "g.in")
    d.connect("f.out", "sum.in2")
    d.simulation["algebraic_loops"] = "solve"
    lin = blocksim.linearize(d, ["u.out"], ["sum.out"])
    y = 2.0                                # 2 + 8 = 10
    assert lin.operating_point["y"][0] == pytest.approx(y, rel=1e-12)
    assert lin.D[0, 0] == pytest.approx(1.0 / (1.0 + 3.0 * y * y), rel=1e-9)
    # the loop feeds a lag: A = -1, B = D of the loop, C = 0
    lin2 = blocksim.linearize(d, ["u.out"], ["g.out"])
    np.testing.assert_allclose([lin2.A[0, 0], lin2.B[0, 0]], [-1.0, 1 / 13.0], rtol=1e-9)


def test_the_linear_parts_are_never_differenced(monkeypatch):
    """Only the blocks without ``linear_model()`` are evaluated by differences."""
    from blocksim import interconnect

    seen = []
    real = interconnect.difference_jacobian

    def spy(block, *args):
        seen.append(block.type_name)
        return real(block, *args)

    import sys
    monkeypatch.setattr(sys.modules["blocksim.linearize"], "difference_jacobian", spy)
    d, eq = _rohrs(-2.0)
    blocksim.linearize(d, ["r.out"], ["plant.y"], x=eq)
    assert seen == ["Saturation"]
    blocksim.linearize(pid_loop(), ["r.out"], ["G.out"])
    assert seen == ["Saturation"]

