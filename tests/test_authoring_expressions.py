"""Issue 11, item 4: local definitions (let), diagram parameters seen by block
expressions, named input ports with widths, string parameters."""

import textwrap

import numpy as np
import pytest

import blocksim
from blocksim.errors import BlocksimError, DiagramError, ExpressionError, ParameterError
from blocksim.format.loader import load_string
from blocksim.format.writer import dump
from test_cli import cli


def load(text, **kw):
    return load_string(textwrap.dedent(text), source="e.yaml", **kw)


# -- (b) diagram parameters in block expressions --------------------------------------

SCOPED = """\
    blocksim: 1
    parameters: {a: 2, w: 3, x: 100}
    simulation: {t_final: 1}
    blocks:
      src: {type: FromExpression, expression: "a*sin(w*t)"}
      f:   {type: Function, inputs: [x], expression: "a*x + w"}
      g:   {type: Function, expression: "a*u", constants: {a: 5}}
      p:   {type: NonlinearSystem, f: "-w*x + u", x0: [0], h: "a*x"}
      sub:
        subsystem:
          parameters: {a: 7}
          blocks:
            k: {type: Function, expression: "a*u + w2"}
          inports: {in: k.in}
          outports: {out: k.out}
          parameters: {a: 7, w2: 0.5}
    connections:
      - src.out -> f.x, g.in, p.in, sub.in
"""


def test_expressions_see_the_parameters_of_their_scope():
    text = SCOPED.replace("          parameters: {a: 7, w2: 0.5}\n", "").replace(
        "          parameters: {a: 7}\n", "          parameters: {a: 7, w2: 0.5}\n")
    d = load(text)
    b = d.blocks
    assert b["src"].params["constants"] == {"a": 2, "w": 3}
    assert b["f"].params["constants"] == {"a": 2, "w": 3}     # input x hides parameter x
    assert b["g"].params["constants"] == {"a": 5}             # constants: win
    assert b["p"].params["constants"] == {"a": 2, "w": 3}
    assert b["sub.k"].params["constants"] == {"a": 7, "w2": 0.5}   # its own scope only
    # the values: f = 2*(2 sin 3t) + 3 at t = 1, g = 5*(2 sin 3t)
    res = blocksim.simulate(d, t_final=1.0, output_interval=0.5)
    s = 2 * np.sin(3 * res.t)
    assert np.allclose(res["f.out"], 2 * s + 3)
    assert np.allclose(res["g.out"], 5 * s)
    assert np.allclose(res["sub.k.out"], 7 * s + 0.5)
    # the written flat file holds the copied constants and loads back equal
    assert load_string(dump(d)) == d


def test_a_subsystem_does_not_see_the_parents_parameters():
    text = SCOPED.replace("          parameters: {a: 7, w2: 0.5}\n", "")
    with pytest.raises(BlocksimError) as e:
        load(text)
    assert e.value.block == "sub.k" and "w2" in e.value.message and e.value.line == 13


def test_check_notes_an_input_hiding_a_parameter(tmp_path):
    text = SCOPED.replace("          parameters: {a: 7, w2: 0.5}\n", "").replace(
        "          parameters: {a: 7}\n", "          parameters: {a: 7, w2: 0.5}\n")
    p = tmp_path / "s.yaml"
    p.write_text(textwrap.dedent(text))
    out = cli("check", p)
    assert out.returncode == 0, out.stderr
    assert ("note: block 'f': the variable 'x' of the block hides the parameter 'x'"
            in out.stdout)
    assert "note: block 'p': the variable 'x'" in out.stdout
    assert "block 'g'" not in out.stdout


def test_a_parameter_named_e_reaches_block_expressions():
    d = load("""\
        blocksim: 1
        parameters: {e: 0.5}
        blocks:
          f: {type: FromExpression, expression: "e*t"}
    """)
    assert d.blocks["f"].params["constants"] == {"e": 0.5}
    res = blocksim.simulate(d, t_final=1.0, output_interval=1.0)
    assert res["f.out"][-1] == pytest.approx(0.5)


def test_array_index_is_visible_in_block_expressions():
    d = load("""\
        blocksim: 1
        parameters: {a: 2}
        blocks:
          f[i in 1..3]: {type: FromExpression, expression: "a*i + t"}
    """)
    res = blocksim.simulate(d, t_final=1.0, output_interval=1.0)
    assert [res[f"f[{i}].out"][-1] for i in (1, 2, 3)] == [3, 5, 7]


# -- (a) local definitions -------------------------------------------------------------

def test_function_let_definitions_in_order():
    d = load("""\
        blocksim: 1
        parameters: {k: 3}
        blocks:
          c1: {type: Constant, value: 4}
          c2: {type: Constant, value: 1}
          f:
            type: Function
            inputs: [x, y]
            let: {d: "x - y", d2: "d*d", s: "k*d2"}
            expression: "s + d"
        connections:
          - c1.out -> f.x
          - c2.out -> f.y
    """)
    res = blocksim.simulate(d, t_final=0.1, output_interval=0.1)
    assert res["f.out"][-1] == pytest.approx(3 * 9 + 3)


def test_nonlinear_system_let_and_feedthrough_through_a_definition():
    # pendulum x0'' = -(g/l) sin(x0) - c x1 + u, written with definitions
    text = """\
        blocksim: 1
        parameters: {g: 9.81, l: 1.0, c: 0.2}
        blocks:
          u: {type: Constant, value: 0.5}
          p:
            type: NonlinearSystem
            x0: [1.0, 0.0]
            let: {th: "x[0]", om: "x[1]", acc: "-(g/l)*sin(th) - c*om + u[0]"}
            f: "[om, acc]"
            h: HOUT
        connections:
          - u.out -> p.in
    """
    from scipy.integrate import solve_ivp
    d = load(text.replace("HOUT", '"th"'))
    assert d.blocks["p"].feedthrough() == set()
    res = blocksim.simulate(d, t_final=1.0, rtol=1e-10, atol=1e-12, output_interval=0.25)
    ref = solve_ivp(lambda t, v: [v[1], -9.81 * np.sin(v[0]) - 0.2 * v[1] + 0.5], (0, 1),
                    [1.0, 0.0], t_eval=res.t, rtol=1e-11, atol=1e-12)
    assert np.max(np.abs(res["p.out"] - ref.y[0])) < 1e-7
    d = load(text.replace("HOUT", '"acc"'))          # acc uses u: feedthrough
    assert d.blocks["p"].feedthrough() == {("in", "out")}


def test_from_expression_let():
    d = load("""\
        blocksim: 1
        blocks:
          f: {type: FromExpression, let: {w: "2*pi", s: "sin(w*t)"}, expression: "s*s"}
    """)
    res = blocksim.simulate(d, t_final=0.3, output_interval=0.1)
    assert np.allclose(res["f.out"], np.sin(2 * np.pi * res.t) ** 2)


@pytest.mark.parametrize("let,msg", [
    ('{a: "b + 1", b: "1"}', "unknown name 'b'"),       # a later definition is not seen
    ('{x: "1"}', "clashes with the variable 'x'"),
    ('{a: "q.real"}', "attribute access is not allowed"),
    ('"a = 1"', "expected a mapping"),
])
def test_let_errors_name_block_and_parameter(let, msg):
    with pytest.raises(ParameterError) as e:
        load(f"""\
            blocksim: 1
            blocks:
              f: {{type: Function, inputs: [x], let: {let}, expression: "x"}}
        """)
    assert e.value.block == "f" and e.value.param == "let" and e.value.line == 3
    assert msg in e.value.message


# -- (c) named input ports with widths ---------------------------------------------------

def test_nonlinear_system_named_input_ports_with_widths():
    d = load("""\
        blocksim: 1
        blocks:
          v: {type: Constant, value: 2}
          d: {type: Constant, value: [1, 3]}
          p: {type: NonlinearSystem, inputs: {v: 1, d: 2}, x0: [0], f: "v[0]*(d[0] + d[1])",
              h: "x + v"}
        connections:
          - v.out -> p.v
          - d.out -> p.d
    """)
    p = d.blocks["p"]
    assert p.inputs == {"v": 1, "d": 2} and p.feedthrough() == {("v", "out")}
    res = blocksim.simulate(d, t_final=1.0, output_interval=1.0)
    assert res["p.out"][-1] == pytest.approx(8 + 2)


def test_function_input_widths_are_fixed_by_a_mapping():
    d = load("""\
        blocksim: 1
        blocks:
          a: {type: Constant, value: [1, 2, 3]}
          f: {type: Function, inputs: {x: 3}, expression: "sum(x)"}
        connections:
          - a.out -> f.x
    """)
    assert d.blocks["f"].inputs == {"x": 3}
    with pytest.raises(DiagramError):
        blocksim.simulate(load("""\
            blocksim: 1
            blocks:
              a: {type: Constant, value: [1, 2]}
              f: {type: Function, inputs: {x: 3}, expression: "sum(x)"}
            connections:
              - a.out -> f.x
        """), t_final=0.1)


def test_nonlinear_system_input_names_are_checked():
    with pytest.raises(ParameterError) as e:
        load("""\
            blocksim: 1
            blocks:
              p: {type: NonlinearSystem, inputs: [x], x0: [0], f: "-x"}
        """)
    assert e.value.param == "inputs" and "t, x and out" in e.value.message


# -- (d) string parameters -------------------------------------------------------------

def test_string_parameters_for_files(tmp_path):
    np.savez(tmp_path / "a.npz", t=np.array([0.0, 1.0]), y=np.array([1.0, 1.0]))
    np.savez(tmp_path / "b.npz", t=np.array([0.0, 1.0]), y=np.array([2.0, 2.0]))
    text = textwrap.dedent("""\
        blocksim: 1
        parameters: {data: "'a.npz'", same: data}
        variants:
          b: {parameters: {data: b.npz}}
        blocks:
          f: {type: FromTable, path: "=data"}
          s:
            subsystem:
              parameters: {file: "'none.npz'"}
              blocks:
                g: {type: FromTable, path: "=file"}
              outports: {out: g.out}
            parameters: {file: b.npz}
    """)
    p = tmp_path / "d.yaml"
    p.write_text(text)
    d = blocksim.load(p)
    assert d.parameters == {"data": "a.npz", "same": "a.npz"}
    assert d.blocks["f"].params["path"] == str(tmp_path / "a.npz")
    assert d.blocks["s.g"].params["path"] == str(tmp_path / "b.npz")
    assert blocksim.load(p, variants=["b"]).blocks["f"].params["path"] == str(tmp_path / "b.npz")
    assert blocksim.load(p, overrides={"data": "b.npz"}).parameters["same"] == "b.npz"
    out = cli("run", p, "--set", "data=b.npz", "-o", tmp_path / "r.csv")
    assert out.returncode == 0, out.stderr


@pytest.mark.parametrize("use,msg", [
    ('k: "2*data"', "'data' is a string parameter"),
    ("k: 1\nblocks: {g: {type: Gain, K: data}}", "expected a number, got the string"),
])
def test_string_parameters_are_not_numbers(use, msg):
    with pytest.raises(BlocksimError) as e:
        load(f"blocksim: 1\nparameters:\n  data: \"'a.npz'\"\n  {use}\n")
    assert msg in e.value.message and e.value.file == "e.yaml" and e.value.line is not None


def test_plain_file_names_in_str_and_path_parameters_stay_literal():
    d = load("""\
        blocksim: 1
        blocks:
          m: {type: MinMax, function: min}
    """)
    assert d.blocks["m"].params["function"] == "min"


def test_observer_drift_with_let_equals_the_inlined_drift():
    def observer(extra):
        return load(f"""\
            blocksim: 1
            parameters: {{k: 2}}
            blocks:
              u: {{type: Constant, value: 1}}
              y: {{type: Constant, value: 0.5}}
              o: {{type: Observer, b: [0, 1], c: [1, 0], x0: [0.1, 0], {extra}}}
            connections:
              - u.out -> o.u
              - y.out -> o.y
        """)
    plain = observer('f: "[x[1], -k*sin(x[0]) - x[1]]"')
    local = observer('let: {s: "sin(x[0])", v: "x[1]"}, f: "[v, -k*s - v]"')
    a = blocksim.simulate(plain, t_final=0.5, output_interval=0.25)
    b = blocksim.simulate(local, t_final=0.5, output_interval=0.25)
    assert local.blocks["o"].params["constants"] == {"k": 2}
    assert np.array_equal(a["o.xhat"], b["o.xhat"]) and np.ptp(a["o.xhat"]) > 0
