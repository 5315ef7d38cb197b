"""Math blocks against analytic results; fused and unfused routing agree."""

import numpy as np
import pytest

import blocksim
from blocksim.errors import DiagramError, ParameterError


def run(d, t_final=1.0, solver="rk4", dt=0.05, **kw):
    return blocksim.simulate(d, t_final=t_final, solver=solver, dt=dt, **kw)


def sources(d, exprs):
    for k, e in enumerate(exprs):
        d.add(f"s{k + 1}", "FromExpression", expression=e)


# -- Product -------------------------------------------------------------------
def test_product_pattern_multiply_divide():
    d = blocksim.Diagram()
    sources(d, ["2 + sin(t)", "array([t, 2*t])", "1 + t**2"])
    d.add("p", "Product", inputs="**/")
    for k in range(3):
        d.connect(f"s{k + 1}.out", f"p.in{k + 1}")
    d.name_signal("y", "p.out")
    res = run(d)
    t = res.t
    want = (2 + np.sin(t))[:, None] * np.column_stack([t, 2 * t]) / (1 + t ** 2)[:, None]
    np.testing.assert_allclose(res["y"], want, rtol=1e-15, atol=0)
    # "/*" is u2 / u1: computed from 1, left to right.
    d = blocksim.Diagram()
    sources(d, ["2 + t", "3*t"])
    d.add("p", "Product", inputs="/*")
    d.connect("s1.out", "p.in1")
    d.connect("s2.out", "p.in2")
    d.name_signal("y", "p.out")
    res = run(d)
    np.testing.assert_allclose(res["y"], 3 * res.t / (2 + res.t), rtol=1e-15)


def test_product_count_and_single_input_collapse():
    d = blocksim.Diagram()
    d.add("c", "Constant", value=[2.0, 3.0, 4.0])
    d.add("m", "Product", inputs="*")
    d.add("r", "Product", inputs="/")
    d.add("sq", "Product", inputs=2)
    d.connect("c.out", "m.in1")
    d.connect("c.out", "r.in1")
    d.connect("c.out", "sq.in1")
    d.connect("c.out", "sq.in2")
    for n in ("m", "r", "sq"):
        d.name_signal(n, f"{n}.out")
    res = run(d, 0.1)
    assert res["m"][-1] == 24.0 and res["r"][-1] == 1 / 24
    np.testing.assert_array_equal(res["sq"][-1], [4.0, 9.0, 16.0])


def test_product_validation():
    add = blocksim.Diagram().add
    with pytest.raises(ParameterError, match="inputs"):
        add("p", "Product", inputs="*+")
    with pytest.raises(ParameterError, match="inputs"):
        add("p", "Product", inputs=0)
    d = blocksim.Diagram()
    d.add("a", "Constant", value=[1.0, 2.0])
    d.add("b", "Constant", value=[1.0, 2.0, 3.0])
    d.add("p", "Product")
    d.connect("a.out", "p.in1")
    d.connect("b.out", "p.in2")
    with pytest.raises(DiagramError, match="in1"):
        blocksim.compile_diagram(d)


# -- Function ------------------------------------------------------------------
def test_function_named_inputs_and_time():
    d = blocksim.Diagram()
    sources(d, ["sin(t)", "array([1, t])"])
    d.add("f", "Function", expression="0.5*((2 + th)*x + r) + t", inputs=["x", "r"],
          constants={"th": 1.0})
    d.connect("s1.out", "f.x")
    d.connect("s2.out", "f.r")
    d.name_signal("y", "f.out")
    res = run(d)
    t = res.t
    want = 0.5 * (3 * np.sin(t)[:, None] + np.column_stack([np.ones_like(t), t])) + t[:, None]
    np.testing.assert_allclose(res["y"], want, rtol=0, atol=1e-15)


def test_function_counts_widths_and_integration():
    d = blocksim.Diagram()
    sources(d, ["cos(t)", "2.0"])
    d.add("f", "Function", expression="hstack([u1*u2, u1**2, [1]])", inputs=2)
    d.add("g", "Function", expression="u + u1")  # single input: u and u1
    d.add("i", "Integrator")
    d.connect("s1.out", "f.in1")
    d.connect("s2.out", "f.in2")
    d.connect("f.out", "g.in")
    d.connect("g.out", "i.in")
    d.name_signal("y", "f.out")
    d.name_signal("z", "i.out")
    res = run(d, 2.0, solver="RK45", rtol=1e-10, atol=1e-12)
    t = res.t
    np.testing.assert_allclose(res["y"], np.column_stack([2 * np.cos(t), np.cos(t) ** 2,
                                                          np.ones_like(t)]), atol=1e-15)
    z = 2 * np.column_stack([2 * np.sin(t), t / 2 + np.sin(2 * t) / 4, t])
    np.testing.assert_allclose(res["z"], z, atol=1e-8)


def test_function_width_parameter_breaks_a_width_loop():
    # x' = -x through a Function in a loop: the Integrator's width comes only
    # from the Function, whose width comes only from the Integrator.
    d = blocksim.Diagram()
    d.add("f", "Function", expression="-u", width=2)
    d.add("i", "Integrator", x0=1.0)
    d.connect("f.out", "i.in")
    d.connect("i.out", "f.in")
    d.name_signal("x", "i.out")
    res = run(d, 1.0, dt=0.01)
    np.testing.assert_allclose(res["x"], np.exp(-res.t)[:, None] * [1, 1], rtol=1e-9)


def test_function_errors_name_the_parameter():
    add = blocksim.Diagram().add
    with pytest.raises(DiagramError, match="parameter 'expression'"):
        add("f", "Function", expression="u1 + y", inputs=2)
    with pytest.raises(DiagramError, match="parameter 'expression'"):
        add("f", "Function", expression="u.real")
    with pytest.raises(ParameterError, match="inputs"):
        add("f", "Function", expression="t", inputs=["t"])
    with pytest.raises(ParameterError, match="inputs"):
        add("f", "Function", expression="a", inputs=["a", "a"])
    with pytest.raises(ParameterError, match="width"):
        add("f", "Function", expression="u", width=0)
    d = blocksim.Diagram()
    d.add("c", "Constant", value=[1.0, 2.0])
    d.add("f", "Function", expression="u[5]")
    d.connect("c.out", "f.in")
    with pytest.raises(DiagramError, match="expression"):
        blocksim.compile_diagram(d)


def test_function_runtime_failure_names_the_block():
    d = blocksim.Diagram()
    d.add("c", "FromExpression", expression="array([1, 2, 3]) if t < 0.5 else array([1, 2])")
    d.add("f", "Function", expression="u[2]")
    d.connect("c.out", "f.in")
    with pytest.raises(blocksim.SimulationError) as err:
        run(d, 1.0)
    assert err.value.block in ("c", "f")


# -- Mux / Demux / Selector ----------------------------------------------------
def routing():
    """x' = M x with M applied by Demux -> Selector/Mux -> Gain, 4 states."""
    d = blocksim.Diagram()
    d.add("x", "Integrator", x0=[1.0, 2.0, -1.0, 0.5])
    d.add("dm", "Demux", outputs=[1, 3])
    d.add("sel", "Selector", indices=[2, 0, 1, 1])
    d.add("mx", "Mux", inputs=[1, 4])
    d.add("k", "Gain", K=[[-1, 0.5, 0, 0, 0], [0, -2, 0, 0, 1], [0.3, 0, -1, 0, 0],
                          [0, 0, 0, -0.5, -0.1]])
    d.connect("x.out", "dm.in")
    d.connect("dm.out1", "mx.in1")
    d.connect("dm.out2", "sel.in")
    d.connect("sel.out", "mx.in2")
    d.connect("mx.out", "k.in")
    d.connect("k.out", "x.in")
    d.name_signal("x", "x.out")
    d.name_signal("m", "mx.out")
    d.name_signal("d2", "dm.out2")
    return d


def test_routing_values():
    res = run(routing(), 0.5)
    x = res["x"]
    np.testing.assert_array_equal(res["d2"], x[:, 1:])
    np.testing.assert_array_equal(res["m"], np.column_stack([x[:, 0], x[:, 3], x[:, 1],
                                                             x[:, 2], x[:, 2]]))


@pytest.mark.parametrize("solver,dt", [("rk4", 0.01), ("RK45", None)])
def test_pure_routing_fused_is_bit_identical_to_unfused(solver, dt):
    # Routing matrices are 0/1 with one entry per row: fusing them changes
    # no rounding, so the runs are identical (the arithmetic is in Function).
    d = routing()
    del d.blocks["k"]
    d.connections = [c for c in d.connections if c.src.block != "k" and c.dst.block != "k"]
    d.add("k", "Function", expression="-u[:4]*array([1, 2, 0.5, 0.25]) + 0.1*u[4]")
    d.connect("mx.out", "k.in")
    d.connect("k.out", "x.in")
    plan = blocksim.compile_diagram(d, fuse=True)
    assert {"dm", "sel", "mx", "x"} <= set(plan.fused)
    a = blocksim.simulate(d, t_final=3.0, solver=solver, dt=dt, fuse=True)
    b = blocksim.simulate(d, t_final=3.0, solver=solver, dt=dt, fuse=False)
    np.testing.assert_array_equal(a.t, b.t)
    for name in ("x", "m", "d2"):
        np.testing.assert_array_equal(a[name], b[name])


@pytest.mark.parametrize("solver,dt", [("rk4", 0.01), ("RK45", None)])
def test_routing_with_gain_fused_equals_unfused(solver, dt):
    d = routing()
    fused = blocksim.compile_diagram(d, fuse=True)
    assert {"dm", "sel", "mx", "k"} <= set(fused.fused)
    a = blocksim.simulate(d, t_final=3.0, solver=solver, dt=dt, fuse=True)
    b = blocksim.simulate(d, t_final=3.0, solver=solver, dt=dt, fuse=False)
    # Fusing Gain with the routing reorders the sums: rounding-level only
    # (and, under RK45, step sizes that differ at that level).
    np.testing.assert_allclose(a.t, b.t, rtol=1e-10)
    for name in ("x", "m", "d2"):
        np.testing.assert_allclose(a[name], b[name], rtol=0, atol=1e-10)
    # And against the matrix exponential of the assembled system.
    from scipy.linalg import expm
    S = np.zeros((5, 4))
    S[0, 0], S[1, 3], S[2, 1], S[3, 2], S[4, 2] = 1, 1, 1, 1, 1
    K = np.array([[-1, 0.5, 0, 0, 0], [0, -2, 0, 0, 1], [0.3, 0, -1, 0, 0],
                  [0, 0, 0, -0.5, -0.1]])
    x_end = expm(K @ S * 3.0) @ [1.0, 2.0, -1.0, 0.5]
    np.testing.assert_allclose(a["x"][-1], x_end, rtol=1e-5 if solver == "RK45" else 1e-8)


def test_demux_equal_parts_and_mux_count():
    d = blocksim.Diagram()
    d.add("c", "FromExpression", expression="array([1, 2, 3, 4, 5, 6])*t")
    d.add("dm", "Demux", outputs=3)
    d.add("mx", "Mux", inputs=3)
    d.connect("c.out", "dm.in")
    for k in (1, 2, 3):
        d.connect(f"dm.out{4 - k}", f"mx.in{k}")
    d.name_signal("y", "mx.out")
    res = run(d, 1.0, dt=0.25)
    np.testing.assert_array_equal(res["y"], np.outer(res.t, [5, 6, 3, 4, 1, 2]))


def test_routing_validation():
    add = blocksim.Diagram().add
    with pytest.raises(ParameterError, match="inputs"):
        add("m", "Mux", inputs=0)
    with pytest.raises(ParameterError, match="outputs"):
        add("m", "Demux", outputs=[2, 0])
    with pytest.raises(ParameterError, match="indices"):
        add("s", "Selector", indices=[-1])
    with pytest.raises(ParameterError, match="indices"):
        add("s", "Selector", indices=[])
    with pytest.raises(ParameterError, match="indices"):
        add("s", "Selector")

    def wired(block, **params):
        d = blocksim.Diagram()
        d.add("c", "Constant", value=[1.0, 2.0, 3.0])
        d.add("b", block, **params)
        d.connect("c.out", "b.in" if block != "Mux" else "b.in1")
        if block == "Mux":
            d.connect("c.out", "b.in2")
        return d
    with pytest.raises(ParameterError, match="indices"):
        blocksim.compile_diagram(wired("Selector", indices=[0, 3]))
    with pytest.raises(DiagramError, match="equal parts"):
        blocksim.compile_diagram(wired("Demux", outputs=2))
    with pytest.raises(DiagramError, match="width mismatch"):
        blocksim.compile_diagram(wired("Demux", outputs=[1, 1]))
    with pytest.raises(DiagramError, match="width mismatch"):
        blocksim.compile_diagram(wired("Mux", inputs=[3, 2]))


@pytest.mark.parametrize("backend", ["interpreted", "python"])
def test_product_division_by_zero_is_reported_as_non_finite(backend):
    """numpy's inf at a zero divisor, reported with the block: the python kernel's
    quotient (no ZeroDivisionError) gives the interpreted method's error."""
    from blocksim.compile import backends

    d = blocksim.Diagram()
    d.add("a", "Constant", value=1.0)
    d.add("b", "FromExpression", expression="0.5 - t")
    d.add("p", "Product", inputs="*/")
    d.connect("a.out", "p.in1")
    d.connect("b.out", "p.in2")
    d.add("i", "Integrator")
    d.connect("p.out", "i.in")
    assert "p" not in backends.report(blocksim.compile_diagram(d), method="rk4")[
        "python"]["fallbacks"]
    with pytest.raises(blocksim.NonFiniteError) as err:
        run(d, 1.0, dt=0.25, backend=backend)
    assert err.value.result.stats["backend"] == backend
    assert (err.value.block, err.value.port, err.value.time) == ("p", "out", 0.5)
    assert "non-finite value inf at t = 0.5" in str(err.value)


@pytest.mark.parametrize("typ,params", [("Sum", {"signs": 10 ** 8}), ("Scope", {"inputs": 10 ** 8}),
                                        ("Mux", {"inputs": 10 ** 8}), ("Product", {"inputs": 10 ** 8}),
                                        ("Demux", {"outputs": 10 ** 8})])
def test_port_counts_are_bounded(typ, params):
    import time
    start = time.perf_counter()
    with pytest.raises(blocksim.ParameterError, match="must be <= 10000"):
        blocksim.Diagram().add("b", typ, **params)
    assert time.perf_counter() - start < 10.0   # refused before anything is allocated (a guard)
