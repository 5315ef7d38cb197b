"""Writing diagrams: the flat form, reloaded to an equal diagram."""

import math
import textwrap

import numpy as np
import pytest

import blocksim
from blocksim.blocks.base import Block, block_types
from blocksim.errors import DiagramError
from blocksim.format.loader import load_file, load_string
from blocksim.format.writer import dump, write


def python_built():
    d = blocksim.Diagram("kitchen_sink", "every kind of value\nover two lines",
                         simulation={"t_final": 3.0, "solver": "rk4", "dt": 1e-3,
                                     "output_interval": 0.01})
    d.add("r", "Step", time=0.5, final=[1.0, 2.0])
    d.add("w", "Sine", amplitude=0.5, frequency=2 * math.pi / 3)
    d.add("mux", "Mux", inputs=2)
    d.add("sel", "Selector", indices=[0, 2])
    d.add("ss", "StateSpace", A=np.array([[0.0, 1.0], [-4.0, -0.8]]), B=[[0], [1]],
          C=np.eye(2), D=np.zeros((2, 1)), x0=[0.1, 0.0])
    d.add("sum", "Sum", signs="+-")
    d.add("wsum", "Sum", signs=[1.0, -0.5])
    d.add("K", "Gain", K=np.float64(2.5))
    d.add("sat", "Saturation", lower=-math.inf, upper=1e-3)
    d.add("dl", "Delay", delay=0.1, order=1)
    d.add("f", "FromExpression", expression="1e-3")        # a string YAML would read as a number
    d.add("f2", "Function", expression="2*on", inputs=["on"])  # YAML 1.1 reads 'on' as true
    d.add("nl", "NonlinearSystem", f="-k*x[0] + u[0]", x0=[1.0], constants={"k": 2.0})
    d.add("sw", "Switch", criteria=">", threshold=0.2)
    d.add("sc", "Scope", inputs=3)
    for t in ("t1", "t2", "t3", "t4"):
        d.add(t, "Terminator")
    d.connect("r.out", "mux.in1")
    d.connect("w.out", "mux.in2")
    d.connect("mux.out", "sel.in")
    d.connect("sel.out", "t1.in")
    d.connect("w.out", "ss.in")
    d.connect("ss.out", "t2.in")
    d.connect("w.out", "sum.in1")
    d.connect("f.out", "sum.in2")
    d.connect("sum.out", "K.in")
    d.connect("K.out", "sat.in")
    d.connect("sat.out", "dl.in")
    d.connect("dl.out", "nl.in")
    d.connect("nl.out", "wsum.in1")
    d.connect("f2.out", "wsum.in2")
    d.connect("wsum.out", "sw.in1")
    d.connect("w.out", "sw.control")
    d.connect("f.out", "sw.in2")
    d.connect("sw.out", "sc.in1")
    d.connect("w.out", "sc.in2")
    d.connect("nl.out", "sc.in3")
    d.connect("f2.out", "t3.in")
    d.connect("w.out", "f2.on")
    d.connect("K.out", "t4.in")
    d.name_signal("y", "nl.out")
    d.name_signal("u", "sat.out")
    return d


def test_round_trip_of_a_python_built_diagram():
    d = python_built()
    text = dump(d)
    e = load_string(text)
    assert e == d
    assert dump(e) == text           # writing is stable


def test_round_trip_through_a_file(tmp_path):
    d = python_built()
    p = tmp_path / "out" / "sink.yaml"
    p.parent.mkdir()
    write(d, p)
    assert load_file(p) == d
    assert not [f for f in p.parent.iterdir() if f.name != "sink.yaml"]   # no temp files left


def test_round_trip_runs_the_same():
    d = python_built()
    e = load_string(dump(d))
    a = blocksim.simulate(d)
    b = blocksim.simulate(e)
    assert np.array_equal(a.t, b.t)
    for name in a.signals:
        assert np.array_equal(a[name], b[name])


def test_written_text_is_readable():
    text = dump(python_built())
    assert text.startswith("blocksim: 1\nname: kitchen_sink\ndescription: |-\n  every kind")
    assert "    A:\n      - [0.0, 1.0]\n      - [-4.0, -0.8]\n" in text
    assert "    expression: '1e-3'\n" in text and "    inputs:\n      - 'on'\n" in text
    assert "    lower: -.inf\n" in text
    assert "  - w.out -> mux.in2, ss.in, sum.in1, sw.control, sc.in2, f2.on\n" in text
    assert "    signs: +-\n" in text
    assert "time: 0.5\n" in text and "initial:" not in text.split("r:")[1].split("w:")[0]


def test_only_non_default_parameters_are_written():
    d = blocksim.Diagram("d")
    d.add("g", "Gain")
    d.add("s", "Step", time=1.0, final=2.0)
    text = dump(d)
    assert "  g:\n    type: Gain\n  s:\n    type: Step\n    final: 2.0\n" in text


def test_round_trip_of_a_loaded_diagram_with_subsystems(tmp_path):
    (tmp_path / "plant.yaml").write_text(textwrap.dedent("""\
        blocksim: 1
        parameters: {k: 4}
        blocks:
          H: {type: TransferFunction, num: [1], den: "[1, 1, k]"}
        inports: {u: H.in}
        outports: {y: H.out}
    """))
    top = tmp_path / "top.yaml"
    top.write_text(textwrap.dedent("""\
        blocksim: 1
        parameters: {k: 9}
        simulation: {t_final: 2}
        blocks:
          r: {type: Step, time: 0}
          p: {subsystem: plant.yaml, parameters: {k: k}}
          q:
            subsystem:
              blocks: {g: {type: Gain, K: 3}}
              inports: {u: g.in}
              outports: {y: g.out}
        connections:
          - r.out -> p.u, q.u
        signals:
          y: p.y
          z: q.y
    """))
    d = load_file(top)
    out = tmp_path / "flat.yaml"
    write(d, out)
    e = load_file(out)
    assert e == d
    assert sorted(e.blocks) == ["p.H", "q.g", "r"]
    assert "  p.H:\n    type: TransferFunction\n" in out.read_text()


@pytest.mark.parametrize("text", ["yes", "no", "on", "null", "~", "1e5", "0o17", "0x1f", ".inf",
                                  "true", "12", "-1.5", "", "a: b", "#x", "- x", "'q'", "+-"])
def test_strings_that_look_like_other_things_survive(text):
    d = blocksim.Diagram(name=text or "x", description=text)
    e = load_string(dump(d))
    assert e.description == text and e.name == (text or "x")


def test_unregistered_block_class_is_refused():
    class Local(Block):
        type_name = "Local"

    d = blocksim.Diagram("d")
    d.add("x", Local())
    with pytest.raises(DiagramError) as info:
        dump(d)
    assert str(info.value) == ("block 'x': block type 'Local' is not registered, so a file naming "
                               "it could not be loaded")
    assert "Local" not in block_types()


def test_bad_block_name_is_refused():
    d = blocksim.Diagram("d")
    d.add("my gain", "Gain")
    with pytest.raises(DiagramError) as info:
        dump(d)
    assert str(info.value).startswith("block 'my gain': cannot write this block name")


def test_callable_parameter_is_refused():
    d = blocksim.Diagram("d")
    d.add("nl", "NonlinearSystem", f=lambda t, x, u: -x, x0=[1.0], inputs=0)
    with pytest.raises(DiagramError) as info:
        dump(d)
    assert str(info.value) == ("block 'nl', parameter 'f': cannot write a function value in a "
                               "diagram file (parameters are numbers, lists of numbers or strings)")


def test_unknown_simulation_option_is_refused():
    d = blocksim.Diagram("d", simulation={"log_states": False})
    with pytest.raises(DiagramError) as info:
        dump(d)
    assert str(info.value).startswith("simulation option 'log_states' cannot be written")
