"""Algebraic loops: rejected by default, solved on request, against closed forms.

The gain loop ``y = u + a y`` has ``y = u / (1 - a)``; the nonlinear loop
``y = u - y^3`` has ``y`` the real root of ``y^3 + y - u = 0``. The source is
``u = U sin(t)`` and an integrator downstream, ``z' = y``, checks that the loop
is solved inside the solvers' stages too.
"""

import contextlib
import io
import os

import numpy as np
import pytest
from scipy.integrate import quad

import blocksim
from blocksim import AlgebraicLoopError, DiagramError, OptionError, SimulationError
from blocksim.format.loader import load_string
from blocksim.solvers import SOLVERS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLE = os.path.join(ROOT, "diagrams", "examples", "algebraic_loop.yaml")


def gain_loop(a=0.5, bias=0.0):
    """``y = u + a y``: Sum and Gain, ``u = sin(t) + bias``, ``z = int y``."""
    d = blocksim.Diagram("gain loop")
    d.add("u", "Sine", bias=bias)
    d.add("sum", "Sum", signs="++")
    d.add("g", "Gain", K=a)
    d.add("int", "Integrator")
    d.connect("u.out", "sum.in1")
    d.connect("sum.out", "g.in")
    d.connect("g.out", "sum.in2")
    d.connect("sum.out", "int.in")
    d.name_signal("y", "sum.out")
    d.name_signal("z", "int.out")
    return d


def cubic_loop(source=("Sine", {"amplitude": 3.0})):
    """``y = u - y^3``: Sum and Function, ``z = int y``."""
    d = blocksim.Diagram("cubic loop")
    d.add("u", source[0], **source[1])
    d.add("sum", "Sum", signs="+-")
    d.add("f", "Function", expression="u**3")
    d.add("int", "Integrator")
    d.connect("u.out", "sum.in1")
    d.connect("sum.out", "f.in")
    d.connect("f.out", "sum.in2")
    d.connect("sum.out", "int.in")
    d.name_signal("y", "sum.out")
    d.name_signal("z", "int.out")
    return d


def cubic_root(u):
    """The real root of ``y^3 + y - u = 0`` (the only one: the cubic is increasing)."""
    roots = np.roots([1.0, 0.0, 1.0, -float(u)])
    return float(roots[np.argmin(np.abs(roots.imag))].real)


def run_options(solver):
    if solver in ("euler", "heun", "rk4"):
        return {"solver": solver, "dt": 1e-2}
    if solver == "Radau":
        # The loop's y is algebraic in u(t): its error is Newton's (loop_rtol 1e-10),
        # whatever the ODE tolerance. Only z is integrated, and Radau (order 5) at
        # rtol 1e-8 has z(3) within 5e-11 of the quadrature (measured, cubic and mixed
        # loops), far inside the 1e-7 asserted, at a quarter of the steps of 1e-10.
        return {"solver": solver, "rtol": 1e-8, "atol": 1e-10}
    return {"solver": solver, "rtol": 1e-10, "atol": 1e-12}


# -- detection stays the default ----------------------------------------------------


@pytest.mark.parametrize("make", [gain_loop, cubic_loop])
def test_loops_are_rejected_by_default_naming_the_cycle(make):
    with pytest.raises(AlgebraicLoopError) as exc:
        blocksim.compile_diagram(make())
    cycle = "g.out -> sum.in2 -> sum.out -> g.in" if make is gain_loop \
        else "f.out -> sum.in2 -> sum.out -> f.in"
    assert str(exc.value) == "algebraic loop: " + cycle
    with pytest.raises(AlgebraicLoopError, match=cycle):
        blocksim.simulate(make(), t_final=1.0)
    with pytest.raises(AlgebraicLoopError, match=cycle):
        blocksim.compile_diagram(make(), algebraic_loops="error")


def test_an_unknown_mode_is_refused():
    with pytest.raises(OptionError, match="algebraic_loops must be 'error' or 'solve'"):
        blocksim.compile_diagram(gain_loop(), algebraic_loops="iterate")
    with pytest.raises(OptionError, match="loop_max_iter"):
        blocksim.compile_diagram(gain_loop(), algebraic_loops="solve", loop_max_iter=0)


def test_loop_options_cannot_come_with_a_compiled_plan():
    plan = blocksim.compile_diagram(gain_loop(), algebraic_loops="solve")
    with pytest.raises(OptionError, match="compilation option"):
        blocksim.simulate(plan, algebraic_loops="solve", t_final=1.0)


# -- the gain loop ---------------------------------------------------------------------


@pytest.mark.parametrize("fuse, method", [(True, "linear solve"), (False, "Newton")])
def test_gain_loop_is_one_stage_solved_as_announced(fuse, method):
    plan = blocksim.compile_diagram(gain_loop(), fuse=fuse, algebraic_loops="solve")
    loops = [st for st in plan.stages if st.kind == "loop"]
    assert len(loops) == 1
    assert [str(p) for p in loops[0].ports] == ["g.out", "sum.out"]
    assert loops[0].method == method
    assert f"loop[g.out, sum.out] ({method})" in plan.evaluation_order()


@pytest.mark.parametrize("fuse", [True, False])
@pytest.mark.parametrize("solver", ["rk4", "RK45"])
@pytest.mark.parametrize("a", [0.5, -2.0])
def test_gain_loop_matches_its_closed_form(fuse, solver, a):
    res = blocksim.simulate(gain_loop(a), fuse=fuse, algebraic_loops="solve", t_final=3.0,
                            **run_options(solver))
    t = res.t
    assert np.max(np.abs(res["y"] - np.sin(t) / (1 - a))) < 1e-9
    # z' = y inside every stage of the solver: z = (1 - cos t) / (1 - a)
    assert np.max(np.abs(res["z"] - (1 - np.cos(t)) / (1 - a))) < 1e-7


@pytest.mark.parametrize("solver", list(SOLVERS))
@pytest.mark.parametrize("fuse", [True, False])
def test_every_solver_sees_the_loop_solution(solver, fuse):
    res = blocksim.simulate(gain_loop(0.75), fuse=fuse, algebraic_loops="solve",
                            t_final=1.0, **run_options(solver))
    assert len(res.t) > 2
    assert np.max(np.abs(res["y"] - np.sin(res.t) / 0.25)) < 1e-9


def test_singular_linear_loop_is_refused_at_compile_time_naming_it():
    with pytest.raises(DiagramError, match=r"algebraic loop \[g\.out, sum\.out\] is singular"):
        blocksim.compile_diagram(gain_loop(a=1.0), algebraic_loops="solve")


def test_singular_newton_loop_stops_the_run_naming_it():
    with pytest.raises(SimulationError) as exc:
        blocksim.simulate(gain_loop(a=1.0, bias=1.0), fuse=False, algebraic_loops="solve",
                          t_final=1.0,
                          solver="rk4", dt=0.1)
    msg = str(exc.value)
    assert "algebraic loop [g.out, sum.out] has a singular Jacobian" in msg
    assert "at t = 0" in msg and "residual" in msg
    assert exc.value.time == 0.0


# -- the nonlinear loop ----------------------------------------------------------------


@pytest.mark.parametrize("fuse", [True, False])
def test_cubic_loop_is_solved_by_newton(fuse):
    plan = blocksim.compile_diagram(cubic_loop(), fuse=fuse, algebraic_loops="solve")
    assert "loop[f.out, sum.out] (Newton)" in plan.evaluation_order() or \
        "loop[sum.out, f.out] (Newton)" in plan.evaluation_order()


@pytest.mark.parametrize("fuse", [True, False])
@pytest.mark.parametrize("solver", list(SOLVERS))
def test_cubic_loop_matches_the_real_root(fuse, solver):
    res = blocksim.simulate(cubic_loop(), fuse=fuse, algebraic_loops="solve", t_final=3.0,
                            **run_options(solver))
    exact = np.array([cubic_root(3.0 * np.sin(t)) for t in res.t])
    assert np.max(np.abs(res["y"] - exact)) < 1e-9
    assert np.max(np.abs(res["y"] + res["y"] ** 3 - 3.0 * np.sin(res.t))) < 1e-9
    # z(3) = int_0^3 y dt, to the method's order at dt = 1e-2 (euler 1, heun 2)
    z3, _ = quad(lambda t: cubic_root(3.0 * np.sin(t)), 0.0, 3.0, epsabs=1e-13, epsrel=1e-13)
    assert abs(res["z"][-1] - z3) < {"euler": 1e-2, "heun": 1e-4}.get(solver, 1e-7)


def test_newton_starts_from_the_last_solution():
    plan = blocksim.compile_diagram(cubic_loop(("Constant", {"value": 10.0})),
                                    algebraic_loops="solve")
    ctx = plan.new_context()
    ctx.outputs(0.0)
    (solver,) = ctx.loop_solvers
    first = solver.iterations
    assert first >= 3                       # from y = 0 to the root 2
    assert abs(solver.last[plan.stages[-1].ports.index(
        blocksim.model.PortRef("sum", "out"))] - 2.0) < 1e-12
    ctx.outputs(0.0)
    assert solver.iterations == first       # converged at once from the last solution


def test_a_loop_that_does_not_converge_stops_the_run_naming_it():
    d = cubic_loop(("Constant", {"value": 100.0}))
    with pytest.raises(SimulationError) as exc:
        blocksim.simulate(d, algebraic_loops="solve", loop_max_iter=2, t_final=1.0,
                          solver="rk4", dt=0.1)
    msg = str(exc.value)
    assert "algebraic loop [" in msg and "f.out" in msg and "sum.out" in msg
    assert "did not converge in 2 Newton iterations at t = 0" in msg
    assert "residual" in msg
    assert exc.value.time == 0.0
    # the same diagram converges with the default limit: y = 4.6243..., y^3 + y = 100
    res = blocksim.simulate(d, algebraic_loops="solve", t_final=1.0, solver="rk4", dt=0.1)
    assert abs(res["y"][-1] - cubic_root(100.0)) < 1e-10


def test_tolerances_are_used():
    d = cubic_loop(("Constant", {"value": 10.0}))
    loose = blocksim.compile_diagram(d, algebraic_loops="solve", loop_rtol=0.0, loop_atol=1e-2)
    tight = blocksim.compile_diagram(cubic_loop(("Constant", {"value": 10.0})),
                                     algebraic_loops="solve")
    counts = []
    for plan in (loose, tight):
        ctx = plan.new_context()
        ctx.outputs(0.0)
        counts.append(ctx.loop_solvers[0].iterations)
    assert counts[0] < counts[1]


# -- the file format, the CLI and the example -----------------------------------------

FILE = """\
blocksim: 1
name: gain loop
parameters: {a: 0.5}
simulation: {t_final: 2, solver: rk4, dt: 0.01, algebraic_loops: solve, loop_max_iter: 20}
blocks:
  u: {type: Sine}
  sum: {type: Sum, signs: "++"}
  g: {type: Gain, K: a}
connections:
  - u.out -> sum.in1
  - sum.out -> g.in
  - g.out -> sum.in2
signals: {y: sum.out}
"""


def test_the_file_turns_solving_on():
    d = load_string(FILE)
    assert d.simulation["algebraic_loops"] == "solve"
    assert d.simulation["loop_max_iter"] == 20
    plan = blocksim.compile_diagram(d)
    assert plan.loop_options["loop_max_iter"] == 20
    res = blocksim.simulate(d)
    assert np.max(np.abs(res["y"] - 2 * np.sin(res.t))) < 1e-12
    # an explicit argument wins over the file
    with pytest.raises(AlgebraicLoopError):
        blocksim.compile_diagram(d, algebraic_loops="error")


@pytest.mark.parametrize("entry, message", [
    ("algebraic_loops: iterate", "simulation 'algebraic_loops': unknown mode 'iterate'"),
    ("algebraic_loops: 1", "simulation 'algebraic_loops': expected 'error' or 'solve'"),
    ("loop_max_iter: 2.5", "simulation 'loop_max_iter': expected an integer"),
    ("loop_rtol: -1", "simulation 'loop_rtol': must be >= 0"),
])
def test_bad_file_values_are_located(entry, message):
    text = FILE.replace("algebraic_loops: solve, loop_max_iter: 20", entry)
    with pytest.raises(DiagramError) as exc:
        load_string(text, source="loop.yaml")
    assert message in str(exc.value)
    assert exc.value.line == 4


def cli(*args):
    from blocksim_cli.main import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in args])
    return code, out.getvalue(), err.getvalue()


def test_cli_check_lists_each_loop_and_its_method(tmp_path):
    path = tmp_path / "loop.yaml"
    path.write_text(FILE.replace(", algebraic_loops: solve, loop_max_iter: 20", ""))
    code, out, err = cli("check", path)
    assert code == 1
    assert "algebraic loop: g.out -> sum.in2 -> sum.out -> g.in" in err
    code, out, err = cli("check", path, "--algebraic-loops", "solve")
    assert code == 0, err
    assert "loop[g.out, sum.out] (linear solve)" in out
    assert "algebraic loops (1, solved at every evaluation):" in out
    assert "[g.out, sum.out]: linear solve (2 blocks: g, sum)" in out
    path.write_text(FILE.replace("type: Gain, K: a", "type: Function, expression: '0.5*u'"))
    code, out, err = cli("check", path)
    assert code == 0, err
    assert "[sum.out, g.out]: Newton" in out and "loop_max_iter 20" in out


def test_cli_run_solves_on_request(tmp_path):
    path = tmp_path / "loop.yaml"
    path.write_text(FILE.replace(", algebraic_loops: solve, loop_max_iter: 20", ""))
    code, out, err = cli("run", path, "-o", tmp_path / "out.csv")
    assert code == 1 and "algebraic loop: g.out -> sum.in2 -> sum.out -> g.in" in err
    code, out, err = cli("run", path, "--algebraic-loops", "solve", "-o", tmp_path / "out.csv")
    assert code == 0, err
    table = np.genfromtxt(tmp_path / "out.csv", delimiter=",", names=True)
    assert np.max(np.abs(table["y"] - 2 * np.sin(table["t"]))) < 1e-12
    code, out, err = cli("run", path, "--algebraic-loops", "solve", "--loop-max-iter", "0")
    assert code != 0


def test_cli_run_reports_a_failed_loop(tmp_path):
    path = tmp_path / "loop.yaml"
    path.write_text(FILE.replace("type: Gain, K: a", "type: Function, expression: 'u**3'")
                    .replace("type: Sine}", "type: Constant, value: 100}")
                    .replace("loop_max_iter: 20", "loop_max_iter: 2"))
    code, out, err = cli("run", path)
    assert code == 1
    assert "algebraic loop [sum.out, g.out] did not converge in 2 Newton iterations" in err


def test_pathsim_example_matches_its_closed_form():
    d = blocksim.load(EXAMPLE)
    with pytest.raises(AlgebraicLoopError, match="add.out -> amp.in -> amp.out -> add.in2"):
        blocksim.compile_diagram(d, algebraic_loops="error")
    a = d.parameters["a"]
    for fuse in (True, False):
        res = blocksim.simulate(blocksim.load(EXAMPLE), fuse=fuse)
        t = res.t
        assert t[-1] == pytest.approx(5.0) and len(t) == 51
        assert np.max(np.abs(res["src"] - 2 * np.cos(t))) < 1e-12
        assert np.max(np.abs(res["add"] - 2 * np.cos(t) / (1 - a))) < 1e-10
        assert np.max(np.abs(res["amp"] - a * 2 * np.cos(t) / (1 - a))) < 1e-10
        # rk4 with dt = 0.1 on z' = 2 cos(t) / (1 - a): error O(dt^4)
        assert np.max(np.abs(res["int"] - 2 * np.sin(t) / (1 - a))) < 1e-5


# -- the Newton Jacobian: exact from the fused rows, differences of one block elsewhere --


def mixed_loop(K=2.0, source=("Sine", {"amplitude": 3.0})):
    """``y = u - K y^3``: Sum and Gain (fused) around a Function, ``z = int y``."""
    d = blocksim.Diagram("mixed loop")
    d.add("u", source[0], **source[1])
    d.add("sum", "Sum", signs="+-")
    d.add("f", "Function", expression="u**3")
    d.add("g", "Gain", K=K)
    d.add("int", "Integrator")
    d.connect("u.out", "sum.in1")
    d.connect("sum.out", "f.in")
    d.connect("f.out", "g.in")
    d.connect("g.out", "sum.in2")
    d.connect("sum.out", "int.in")
    d.name_signal("y", "sum.out")
    d.name_signal("z", "int.out")
    return d


def mixed_root(u, K=2.0):
    """The real root of ``K y^3 + y - u = 0`` (increasing cubic: one real root)."""
    roots = np.roots([K, 0.0, 1.0, -float(u)])
    return float(roots[np.argmin(np.abs(roots.imag))].real)


@pytest.mark.parametrize("fuse", [True, False])
@pytest.mark.parametrize("solver", list(SOLVERS))
def test_mixed_loop_matches_the_real_root(fuse, solver):
    res = blocksim.simulate(mixed_loop(), fuse=fuse, algebraic_loops="solve", t_final=3.0,
                            **run_options(solver))
    exact = np.array([mixed_root(3.0 * np.sin(t)) for t in res.t])
    assert np.max(np.abs(res["y"] - exact)) < 1e-9


@pytest.mark.parametrize("fuse, calls_per_iteration", [(True, 1), (False, 3)])
def test_a_newton_iteration_costs_one_evaluation_and_one_call_per_loop_input(
        fuse, calls_per_iteration):
    """Fused: the Sum and Gain rows are exact, only the Function (one loop input) is
    differenced. Unfused: Function, Gain and Sum read one loop signal each (the Sum's
    in1 is u, outside the loop). Differences of F would cost 3 evaluations of F each."""
    d = mixed_loop(source=("Constant", {"value": 100.0}))
    plan = blocksim.compile_diagram(d, fuse=fuse, algebraic_loops="solve")
    ctx = plan.new_context()
    ctx.outputs(0.0)
    (solver,) = ctx.loop_solvers
    it = solver.iterations
    assert it >= 5                               # a cold start from y = 0
    assert solver.evaluations == it + 1          # one evaluation of F per iteration, + the last
    assert solver.block_calls == calls_per_iteration * it
    y = ctx.s[plan.signal_slices[blocksim.model.PortRef("sum", "out")]][0]
    assert y == pytest.approx(mixed_root(100.0), rel=1e-9)   # loop_rtol 1e-10


def test_the_exact_jacobian_converges_quadratically():
    """From y = 0 to the root of 2 y^3 + y = 100: the iterations of Newton's method with
    the analytic Jacobian of the loop's F, evaluated in the documented order (the fused
    rows sum = 100 - g, g = 2 f from the guess, then f = sum^3 from the new sum)."""
    plan = blocksim.compile_diagram(mixed_loop(source=("Constant", {"value": 100.0})),
                                    algebraic_loops="solve")
    ctx = plan.new_context()
    ctx.outputs(0.0)
    (solver,) = ctx.loop_solvers
    assert [str(p) for p in plan.stages[-1].ports] == ["g.out", "sum.out", "f.out"]
    y = np.zeros(3)                               # [g, sum, f]
    for k in range(60):
        g, _, f = y
        F = np.array([2.0 * f, 100.0 - g, (100.0 - g) ** 3])
        r = y - F
        if np.all(np.abs(r) <= 1e-10 * np.abs(F) + 1e-12):
            break
        dF = np.array([[0.0, 0.0, 2.0], [-1.0, 0.0, 0.0], [-3.0 * (100.0 - g) ** 2, 0.0, 0.0]])
        y = y - np.linalg.solve(np.eye(3) - dF, r)
    assert solver.iterations == k
    np.testing.assert_allclose(solver.last, F, rtol=1e-12)
