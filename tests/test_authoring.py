"""Authoring details of issue 11: shadowed constants, locations, check listings, output times."""

import textwrap

import numpy as np
import pytest

import blocksim
from blocksim.format.loader import load_file
from test_cli import cli


def write(path, text):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


# -- parameters may shadow built-in constants --------------------------------------

SHADOW = """\
    blocksim: 1
    name: shadow
    parameters:
      e: 0.5          # an error signal's gain, not Euler's number
      k: 2*e
    simulation: {t_final: 1}
    blocks:
      c: {type: Constant, value: "k + e"}
      g: {type: Gain, K: "=e"}
      sub:
        subsystem:
          parameters: {a: "2*pi"}
          blocks:
            h: {type: Gain, K: "a + e"}
          inports: {in: h.in}
          outports: {out: h.out}
    connections:
      - c.out -> g.in
      - g.out -> sub.in
    signals:
      y: g.out
      z: sub.out
"""


def test_a_parameter_named_e_wins_in_its_scope(tmp_path):
    d = load_file(write(tmp_path / "s.yaml", SHADOW))
    assert d.parameters == {"e": 0.5, "k": 1.0}
    assert d.blocks["c"].params["value"] == 1.5
    assert d.blocks["g"].params["K"] == 0.5
    # the subsystem's scope has no parameter e: there e is Euler's number
    assert d.blocks["sub.h"].params["K"] == pytest.approx(2 * np.pi + np.e)


def test_a_subsystem_parameter_named_pi_shadows_only_there(tmp_path):
    text = SHADOW.replace('{a: "2*pi"}', '{pi: 3, a: "2*pi"}')
    d = load_file(write(tmp_path / "s.yaml", text))
    assert d.blocks["sub.h"].params["K"] == pytest.approx(6 + np.e)
    assert d.blocks["c"].params["value"] == 1.5


def test_check_notes_the_shadowing(tmp_path):
    p = write(tmp_path / "s.yaml", SHADOW.replace('{a: "2*pi"}', '{pi: 3, a: "2*pi"}'))
    out = cli("check", p)
    assert out.returncode == 0, out.stderr
    assert ("note: parameter 'e' shadows the built-in constant e = 2.71828 in the expressions "
            "of the file") in out.stdout
    assert ("note: parameter 'pi' shadows the built-in constant pi = 3.14159 in the "
            "expressions of subsystem 'sub'") in out.stdout


def test_no_note_without_shadowing(tmp_path):
    p = write(tmp_path / "s.yaml", SHADOW.replace("  e: 0.5", "  q: 0.5")
              .replace("2*e", "2*q").replace('"k + e"', '"k + q"').replace('"=e"', '"=q"'))
    out = cli("check", p)
    assert out.returncode == 0, out.stderr
    assert "shadows" not in out.stdout


# -- output at given times ------------------------------------------------------------

LAG = """\
    blocksim: 1
    name: lag
    simulation: {t_final: 2, solver: RK45, rtol: 1.0e-10, atol: 1.0e-12, SETTING}
    blocks:
      r: {type: Step, time: 0}
      g: {type: TransferFunction, num: [1], den: [1, 1]}
    connections:
      - r.out -> g.in
    signals:
      y: g.out
"""


def lag(tmp_path, setting="output_interval: 0.5"):
    return write(tmp_path / "lag.yaml", LAG.replace("SETTING", setting))


def test_output_times_from_the_api_sorted_and_exact(tmp_path):
    d = load_file(lag(tmp_path))
    res = blocksim.simulate(d, output_times=[1.7, 0.1, 0.3, 0.3])
    assert res.t.tolist() == [0.1, 0.3, 1.7]           # the file's interval is replaced
    assert np.allclose(res["y"], 1 - np.exp(-res.t), atol=1e-9)


@pytest.mark.parametrize("solver", ["euler", "rk4", "RK45", "BDF"])
def test_output_times_off_the_step_grid(tmp_path, solver):
    d = load_file(lag(tmp_path))
    times = [0.0, 0.123, 0.5, 1.0 / 3.0, 2.0]
    res = blocksim.simulate(d, solver=solver, dt=0.01, output_times=times)
    assert np.array_equal(res.t, np.sort(times))
    tol = {"euler": 5e-3, "rk4": 1e-9}.get(solver, 1e-5)
    assert np.allclose(res["y"], 1 - np.exp(-res.t), atol=tol)


def test_output_times_rk4_logs_the_method_solution_not_an_interpolant(tmp_path):
    # x' = -x + 1 by rk4 from 0 with step 0.123: one step of the method, exactly
    d = load_file(lag(tmp_path))
    h = 0.123
    res = blocksim.simulate(d, solver="rk4", dt=0.5, output_times=[h])
    k1 = 1.0
    k2 = 1 - h / 2 * k1
    k3 = 1 - h / 2 * k2
    k4 = 1 - h * k3
    assert res["y"][0] == pytest.approx(h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), abs=1e-14)


def test_output_times_from_the_file_as_a_list_or_an_expression(tmp_path):
    d = load_file(lag(tmp_path, "output_times: [0, 0.25, '2*0.5']"))
    assert d.simulation["output_times"] == [0.0, 0.25, 1.0]
    assert blocksim.simulate(d).t.tolist() == [0.0, 0.25, 1.0]
    d = load_file(lag(tmp_path, "output_times: 'linspace(0, 2, 5)'"))
    assert blocksim.simulate(d).t.tolist() == [0.0, 0.5, 1.0, 1.5, 2.0]
    # an explicit interval replaces the file's times
    assert blocksim.simulate(d, output_interval=1.0).t.tolist() == [0.0, 1.0, 2.0]


def test_output_times_errors(tmp_path):
    d = load_file(lag(tmp_path))
    with pytest.raises(blocksim.OptionError, match=r"output time 3 is outside \[t0, t_final\]"):
        blocksim.simulate(d, output_times=[0.5, 3.0])
    with pytest.raises(blocksim.OptionError, match="non-empty"):
        blocksim.simulate(d, output_times=[])
    with pytest.raises(blocksim.OptionError, match="not both"):
        blocksim.simulate(d, output_times=[1.0], output_interval=0.5)
    with pytest.raises(blocksim.DiagramError, match="not both") as err:
        load_file(lag(tmp_path, "output_interval: 0.5, output_times: [1]"))
    assert err.value.line == 3
    with pytest.raises(blocksim.DiagramError, match="finite times") as err:
        load_file(lag(tmp_path, "output_times: [0, inf]"))
    # a time outside the run, written in the file: located at the file's line
    d = load_file(lag(tmp_path, "output_times: [0, 5]"))
    with pytest.raises(blocksim.OptionError) as err:
        blocksim.simulate(d)
    assert err.value.line == 3 and "output time 5" in str(err.value)


def test_every_step_overrides_the_file_interval(tmp_path):
    d = load_file(lag(tmp_path))
    grid = blocksim.simulate(d)
    assert grid.t.tolist() == [0.0, 0.5, 1.0, 1.5, 2.0]
    assert blocksim.simulate(d, output_interval=None).t.tolist() == grid.t.tolist()
    for every in ("steps", 0):
        res = blocksim.simulate(d, output_interval=every)
        assert res.t.size == res.stats["steps"] + 1 > 5
    d = load_file(lag(tmp_path, "output_times: [1]"))
    assert blocksim.simulate(d, output_interval="steps").t.size > 5


def test_cli_output_times_and_interval_off(tmp_path):
    p = lag(tmp_path)
    out = cli("run", p, "--output-times", "0.1,1.7,0.3", "-o", "-")
    assert out.returncode == 0, out.stderr
    assert [ln.split(",")[0] for ln in out.stdout.splitlines()[1:]] == \
        ["0.10000000000000001", "0.29999999999999999", "1.7"]
    for off in ("0", "none", "steps"):
        out = cli("run", p, "--output-interval", off, "-o", "-")
        assert out.returncode == 0, out.stderr
        assert len(out.stdout.splitlines()) > 7
    out = cli("run", p, "--output-interval", "fast", "-o", "-")
    assert out.returncode == 2 and "'none' or 'steps'" in out.stderr
    out = cli("run", p, "--output-times", "0,x", "-o", "-")
    assert out.returncode == 2 and "comma-separated" in out.stderr


def test_fixed_step_solver_without_dt_is_located_at_the_solver(tmp_path):
    p = lag(tmp_path, "output_interval: 0.5").read_text().replace("solver: RK45", "solver: rk4")
    p = write(tmp_path / "rk.yaml", p)
    with pytest.raises(blocksim.OptionError) as err:
        blocksim.simulate(load_file(p))
    assert (err.value.file, err.value.line) == (str(p), 3)
    assert "give dt" in str(err.value)
    out = cli("check", p)
    assert out.returncode == 1 and f"{p}:3:" in out.stderr and "give dt" in out.stderr
    out = cli("run", p, "--dt", "0.1", "-o", "-")
    assert out.returncode == 0, out.stderr


# -- locations and listings -------------------------------------------------------

LOOP = """\
    blocksim: 1
    name: loop
    blocks:
      r: {type: Step}
      s: {type: Sum, signs: "+-"}
      k: {type: Gain, K: 2}
    connections:
      - r.out -> s.in1
      - s.out -> k.in
      - k.out -> s.in2
"""


def test_algebraic_loop_names_file_line_of_each_block(tmp_path):
    p = write(tmp_path / "loop.yaml", LOOP)
    with pytest.raises(blocksim.AlgebraicLoopError) as err:
        blocksim.compile_diagram(load_file(p))
    e = err.value
    assert (e.file, e.line, e.column) == (str(p), 6, 3)        # the first block of the cycle
    assert e.blocks == [("k", "Gain", f"{p}:6:3"), ("s", "Sum", f"{p}:5:3")]
    assert str(e).splitlines() == [
        f"{p}:6:3: algebraic loop: k.out -> s.in2 -> s.out -> k.in",
        f"  blocks: k (Gain) at {p}:6:3, s (Sum) at {p}:5:3"]
    out = cli("check", p)
    assert out.returncode == 1 and f"s (Sum) at {p}:5:3" in out.stderr


def test_algebraic_loop_in_a_subsystem_names_the_subsystem_file(tmp_path):
    write(tmp_path / "inner.yaml", """\
        blocksim: 1
        blocks:
          g: {type: Gain, K: 2}
        inports: {in: g.in}
        outports: {out: g.out}
    """)
    p = write(tmp_path / "top.yaml", """\
        blocksim: 1
        blocks:
          r: {type: Step}
          s: {type: Sum, signs: "+-"}
          sub: {subsystem: inner.yaml}
        connections:
          - r.out -> s.in1
          - s.out -> sub.in
          - sub.out -> s.in2
    """)
    with pytest.raises(blocksim.AlgebraicLoopError) as err:
        blocksim.compile_diagram(load_file(p))
    where = dict((n, at) for n, _, at in err.value.blocks)
    assert where["sub.g"].startswith(str(tmp_path / "inner.yaml") + ":3:")
    assert where["s"] == f"{p}:4:3"


def test_sum_port_suggestion_is_the_first_free_input():
    d = blocksim.Diagram()
    d.add("r", "Step")
    d.add("s", "Sum", signs="+++")
    with pytest.raises(blocksim.DiagramError, match="did you mean 'in1'"):
        d.connect("r.out", "s.in")
    d.connect("r.out", "s.in1")
    with pytest.raises(blocksim.DiagramError, match="did you mean 'in2'"):
        d.connect("r.out", "s.in")
    with pytest.raises(blocksim.DiagramError, match="did you mean 'out'"):
        d.connect("s.ot", "s.in2")


def chain_file(tmp_path, n=50):
    lines = ["blocksim: 1", "name: chain", "blocks:", "  r: {type: Step}"]
    lines += [f"  g{k}: {{type: TransferFunction, num: [1], den: [1, 1]}}"
              for k in range(n, 0, -1)]                   # written last to first
    lines += ["  z10: {type: UnitDelay, sample_time: 0.1}",
              "  z9: {type: UnitDelay, sample_time: 0.1}",
              "connections:", "  - r.out -> g1.in"]
    lines += [f"  - g{k}.out -> g{k + 1}.in" for k in range(1, n)]
    lines += [f"  - g{n}.out -> z10.in", "  - z10.out -> z9.in"]
    return write(tmp_path / "chain.yaml", "\n".join(lines) + "\n")


def test_check_lists_in_file_order_sorts_naturally_and_wraps(tmp_path):
    out = cli("check", chain_file(tmp_path))
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert max(len(ln) for ln in lines) <= 100
    listed = [ln.split()[0] for ln in lines[2:2 + 53]]
    assert listed == ["r"] + [f"g{k}" for k in range(50, 0, -1)] + ["z10", "z9"]  # file order
    text = out.stdout
    states = text[text.index("states: 50 ("):text.index("sample times")]
    names = [s.strip(" ,()\n") for s in states[len("states: 50 ("):].split(",")]
    assert names == [f"g{k}" for k in range(50, 0, -1)]       # with their blocks, file order
    assert "  0.1 s: z9, z10" in text                            # natural sort
    order = text[text.index("evaluation order"):text.index("logged signals")]
    ports = [p.strip(" ,[]\n") for p in order.split("linear[")[1].split("]")[0].split(",")]
    assert ports == [f"g{k}.out" for k in range(1, 51)]         # natural tie-break
    assert len(order.splitlines()) > 3                          # wrapped


def test_plan_lays_out_states_in_natural_order(tmp_path):
    plan = blocksim.compile_diagram(load_file(chain_file(tmp_path, 12)))
    assert plan.state_names() == [f"g{k}" for k in range(1, 13)]


def test_a_bare_file_name_parameter_is_refused_with_the_remedy(tmp_path):
    """Values are expressions: ``fname: noise.npz`` reads as attribute access; the
    error says how to write the string (quoted), and the quoted form loads."""
    bare = write(tmp_path / "bare.yaml", """\
        blocksim: 1
        parameters:
          fname: noise.npz
        blocks:
          c: {type: Constant, value: 1.0}
        """)
    with pytest.raises(blocksim.ExpressionError) as err:
        load_file(bare)
    msg = str(err.value)
    assert "bare.yaml:3:10" in msg and "parameter 'fname'" in msg
    assert "quote it: \"'noise.npz'\"" in msg
    quoted = write(tmp_path / "quoted.yaml", """\
        blocksim: 1
        parameters:
          fname: "'noise.npz'"
        blocks:
          c: {type: Constant, value: 1.0}
        """)
    assert load_file(quoted).parameters["fname"] == "noise.npz"
    # a dotted name that is no file name gets no such hint
    with pytest.raises(blocksim.ExpressionError) as err:
        blocksim.expr.evaluate("math.pi", {})
    assert "quote" not in str(err.value)
