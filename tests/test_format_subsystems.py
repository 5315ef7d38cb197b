"""Subsystems: files and inline diagrams, flattened by rewiring, with scoped parameters."""

import textwrap

import numpy as np
import pytest

import blocksim
from blocksim.errors import DiagramError, ExpressionError, ParameterError
from blocksim.format.loader import load_file


def write(path, text):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


PLANT = """\
    blocksim: 1
    name: msd
    description: mass-spring-damper, force in, position out
    parameters:
      m: 1.0
      k: 4.0
      c: 0.8
      den: "[m, c, k]"
    blocks:
      H: {type: TransferFunction, num: [1], den: den}
      pos: {type: Gain, K: 1}
    connections:
      - H.out -> pos.in
    inports:
      force: H.in
    outports:
      x: pos.out
"""


@pytest.fixture
def plant(tmp_path):
    return write(tmp_path / "lib" / "plant.yaml", PLANT)


def test_file_subsystem_flattened(tmp_path, plant):
    top = write(tmp_path / "top.yaml", """\
        blocksim: 1
        parameters:
          mass: 2.0
        blocks:
          f: {type: Step, time: 0, final: 4}
          cart:
            subsystem: lib/plant.yaml
            parameters: {m: mass}
        connections:
          - f.out -> cart.force
        signals:
          x: cart.x
    """)
    d = load_file(top)
    assert sorted(d.blocks) == ["cart.H", "cart.pos", "f"]
    assert d.blocks["cart.H"].params["den"] == [2.0, 0.8, 4.0]
    assert sorted(map(str, d.connections)) == ["cart.H.out -> cart.pos.in", "f.out -> cart.H.in"]
    assert str(d.signals["x"]) == "cart.pos.out"
    res = blocksim.simulate(d, t_final=40.0)
    assert res["x"][-1] == pytest.approx(1.0, abs=1e-3)   # static gain 4 * 1/k
    g = d.groups["cart"]
    assert g == {"parent": None, "name": "msd", "source": str(plant),
                 "blocks": ["cart.H", "cart.pos"], "inports": {"force": ["cart.H.in"]},
                 "outports": {"x": "cart.pos.out"},
                 "parameters": {"m": 2.0, "k": 4.0, "c": 0.8, "den": [2.0, 0.8, 4.0]},
                 "where": {"file": str(top), "line": 6, "column": 3}}


def test_same_file_twice_with_different_parameters(tmp_path, plant):
    top = write(tmp_path / "top.yaml", """\
        blocksim: 1
        blocks:
          f: {type: Step, time: 0}
          a: {subsystem: lib/plant.yaml, parameters: {k: 1}}
          b: {subsystem: lib/plant.yaml, parameters: {k: 2}}
        connections:
          - f.out -> a.force, b.force
    """)
    d = load_file(top)
    assert d.blocks["a.H"].params["den"] == [1.0, 0.8, 1.0]
    assert d.blocks["b.H"].params["den"] == [1.0, 0.8, 2.0]


def test_inline_nested_subsystems_and_fan_out_inport(tmp_path):
    top = write(tmp_path / "top.yaml", """\
        blocksim: 1
        parameters: {g: 3}
        blocks:
          r: {type: Constant, value: 1}
          outer:
            parameters: {gain: "2*g"}
            subsystem:
              parameters: {gain: 1}
              blocks:
                a: {type: Gain, K: gain}
                b: {type: Gain, K: 10}
                s: {type: Sum, signs: "++"}
                inner:
                  parameters: {h: "gain + 1"}
                  subsystem:
                    parameters: {h: 0}
                    blocks:
                      k: {type: Gain, K: h}
                    inports: {u: k.in}
                    outports: {y: k.out}
              connections:
                - a.out -> s.in1
                - b.out -> s.in2
              inports:
                u: [a.in, b.in, inner.u]
              outports:
                y: s.out
                z: inner.y
        connections:
          - r.out -> outer.u
        signals:
          y: outer.y
          z: outer.z
    """)
    d = load_file(top)
    assert d.blocks["outer.a"].params["K"] == 6.0
    assert d.blocks["outer.inner.k"].params["K"] == 7.0
    assert sorted(map(str, d.connections)) == [
        "outer.a.out -> outer.s.in1", "outer.b.out -> outer.s.in2",
        "r.out -> outer.a.in", "r.out -> outer.b.in", "r.out -> outer.inner.k.in"]
    res = blocksim.simulate(d, t_final=1.0)
    assert res["y"][-1] == pytest.approx(16.0) and res["z"][-1] == pytest.approx(7.0)
    assert d.groups["outer.inner"]["parent"] == "outer"
    assert d.groups["outer.inner"]["source"] is None
    assert d.groups["outer"]["inports"] == {"u": ["outer.a.in", "outer.b.in",
                                                  "outer.inner.k.in"]}
    assert list(d.groups) == ["outer", "outer.inner"]


def test_subsystem_signals_are_prefixed(tmp_path):
    write(tmp_path / "p.yaml", PLANT.replace("    outports:", "    signals:\n      raw: H.out\n"
                                             "    outports:"))
    d = load_file(write(tmp_path / "top.yaml", """\
        blocksim: 1
        blocks:
          f: {type: Step}
          p: {subsystem: p.yaml}
        connections: ["f.out -> p.force"]
    """))
    assert str(d.signals["p.raw"]) == "p.H.out"


# -- scoping ---------------------------------------------------------------------
def test_subsystem_cannot_see_parent_parameters(tmp_path):
    top = write(tmp_path / "top.yaml", """\
        blocksim: 1
        parameters: {secret: 5}
        blocks:
          s:
            subsystem:
              blocks:
                g: {type: Gain, K: secret}
    """)
    with pytest.raises(ExpressionError) as info:
        load_file(top)
    assert str(info.value) == (f"{top}:7:28: block 's.g', parameter 'K': expression 'secret': "
                               f"unknown name 'secret' (no parameters are defined here)")


def test_subsystem_parameters_do_not_change_the_parent(tmp_path, plant):
    top = write(tmp_path / "top.yaml", """\
        blocksim: 1
        parameters: {k: 100}
        blocks:
          f: {type: Step}
          p: {subsystem: lib/plant.yaml}
          g: {type: Gain, K: k}
        connections: ["f.out -> p.force, g.in"]
    """)
    d = load_file(top)
    assert d.blocks["g"].params["K"] == 100           # the parent's k
    assert d.blocks["p.H"].params["den"][2] == 4.0    # the child's own k
    assert d.parameters == {"k": 100}


def test_passing_unknown_parameter(tmp_path, plant):
    top = write(tmp_path / "top.yaml", """\
        blocksim: 1
        blocks:
          p:
            subsystem: lib/plant.yaml
            parameters: {mass: 2}
    """)
    with pytest.raises(ParameterError) as info:
        load_file(top)
    assert str(info.value) == (f"{top}:5:18: block 'p', parameter 'mass': subsystem block passes "
                               f"unknown parameter 'mass': the file '{plant}' declares no such "
                               f"parameter (it has: 'm', 'k', 'c', 'den')")


def test_binding_is_evaluated_in_parent_scope(tmp_path, plant):
    top = write(tmp_path / "top.yaml", """\
        blocksim: 1
        blocks:
          p:
            subsystem: lib/plant.yaml
            parameters: {k: "2*m"}
    """)
    with pytest.raises(ExpressionError) as info:
        load_file(top)
    assert str(info.value) == (f"{top}:5:21: block 'p', parameter 'k': expression '2*m': unknown "
                               f"name 'm' (no parameters are defined here)")


def test_required_child_parameter(tmp_path):
    write(tmp_path / "g.yaml", """\
        blocksim: 1
        parameters: {K: null}
        blocks:
          g: {type: Gain, K: K}
        inports: {u: g.in}
        outports: {y: g.out}
    """)
    wiring = "  c: {type: Constant}\nconnections: ['c.out -> a.u']\n"
    top = write(tmp_path / "top.yaml", "blocksim: 1\nblocks:\n  a: {subsystem: g.yaml}\n" + wiring)
    with pytest.raises(ParameterError) as info:
        load_file(top)
    assert str(info.value).startswith(f"{tmp_path / 'g.yaml'}:2:17: parameter 'K' of the "
                                      f"subsystem 'a' has no value (null)")
    top.write_text("blocksim: 1\nblocks:\n  a: {subsystem: g.yaml, parameters: {K: 3}}\n"
                   + wiring)
    assert load_file(top).blocks["a.g"].params["K"] == 3.0


def test_variants_reach_subsystems_through_bindings(tmp_path, plant):
    top = write(tmp_path / "top.yaml", """\
        blocksim: 1
        parameters: {stiffness: 4}
        blocks:
          p: {subsystem: lib/plant.yaml, parameters: {k: stiffness}}
          f: {type: Step}
        connections: ["f.out -> p.force"]
        variants:
          stiff: {parameters: {stiffness: 40}}
    """)
    assert load_file(top, variants=["stiff"]).blocks["p.H"].params["den"] == [1.0, 0.8, 40.0]


# -- interface errors --------------------------------------------------------------
def test_unknown_inport(tmp_path, plant):
    top = write(tmp_path / "top.yaml", """\
        blocksim: 1
        blocks:
          f: {type: Step}
          p: {subsystem: lib/plant.yaml}
        connections:
          - f.out -> p.forc
    """)
    with pytest.raises(DiagramError) as info:
        load_file(top)
    assert str(info.value) == (f"{top}:6:14: block 'p', port 'forc': subsystem has no inport "
                               f"'forc' (it has 'force'); did you mean 'force'?")


def test_unknown_outport(tmp_path, plant):
    top = write(tmp_path / "top.yaml", """\
        blocksim: 1
        blocks:
          f: {type: Step}
          p: {subsystem: lib/plant.yaml}
          t: {type: Terminator}
        connections:
          - f.out -> p.force
          - p.y -> t.in
    """)
    with pytest.raises(DiagramError) as info:
        load_file(top)
    assert str(info.value) == (f"{top}:8:5: block 'p', port 'y': subsystem has no outport 'y' "
                               f"(it has 'x')")


def test_inport_not_connected(tmp_path, plant):
    top = write(tmp_path / "top.yaml", "blocksim: 1\nblocks:\n  p: {subsystem: lib/plant.yaml}\n")
    with pytest.raises(DiagramError) as info:
        load_file(top)
    assert str(info.value) == (f"{top}:3:3: block 'p': inport 'force' of subsystem 'p' is not "
                               f"connected (connect it: '... -> p.force')")


def test_inport_to_an_output_port(tmp_path):
    top = write(tmp_path / "top.yaml", """\
        blocksim: 1
        blocks:
          s:
            subsystem:
              blocks: {g: {type: Gain}}
              inports: {u: g.out}
    """)
    with pytest.raises(DiagramError) as info:
        load_file(top)
    assert str(info.value).startswith(f"{top}:6:20: block 's.g', port 'out': unknown input port "
                                      f"'out'")


def test_unknown_block_in_outport(tmp_path):
    top = write(tmp_path / "top.yaml", """\
        blocksim: 1
        blocks:
          s:
            subsystem:
              blocks: {g: {type: Gain}}
              outports: {y: h.out}
    """)
    with pytest.raises(DiagramError) as info:
        load_file(top)
    assert str(info.value) == f"{top}:6:21: unknown block 'h' in 'h.out' (blocks here: g)"


def test_inner_blocks_not_visible_from_outside(tmp_path, plant):
    top = write(tmp_path / "top.yaml", """\
        blocksim: 1
        blocks:
          f: {type: Step}
          p: {subsystem: lib/plant.yaml}
        connections:
          - f.out -> p.H.in
    """)
    with pytest.raises(DiagramError) as info:
        load_file(top)
    assert str(info.value).startswith(f"{top}:6:14: unknown block 'p.H' in 'p.H.in'")


def test_missing_subsystem_file(tmp_path):
    top = write(tmp_path / "top.yaml", "blocksim: 1\nblocks:\n  p: {subsystem: nope.yaml}\n")
    with pytest.raises(DiagramError) as info:
        load_file(top)
    assert str(info.value) == (f"{top}:3:18: block 'p': subsystem file 'nope.yaml': no such file "
                               f"(expected a YAML diagram file)")


def test_error_inside_subsystem_file_names_that_file(tmp_path):
    bad = write(tmp_path / "bad.yaml", "blocksim: 1\nblocks:\n  g: {type: Gian}\n")
    top = write(tmp_path / "top.yaml", "blocksim: 1\nblocks:\n  p: {subsystem: bad.yaml}\n")
    with pytest.raises(DiagramError) as info:
        load_file(top)
    assert str(info.value) == f"{bad}:3:13: block 'p.g': unknown block type 'Gian'; did you mean 'Gain'?"


def test_subsystem_file_needs_version(tmp_path):
    bad = write(tmp_path / "bad.yaml", "blocks: {}\n")
    top = write(tmp_path / "top.yaml", "blocksim: 1\nblocks:\n  p: {subsystem: bad.yaml}\n")
    with pytest.raises(DiagramError) as info:
        load_file(top)
    assert str(info.value).startswith(f"{bad}:1:1: missing the format version")


def test_subsystem_cycle(tmp_path):
    write(tmp_path / "a.yaml", "blocksim: 1\nblocks:\n  b: {subsystem: b.yaml}\n")
    write(tmp_path / "b.yaml", "blocksim: 1\nblocks:\n  a: {subsystem: a.yaml}\n")
    with pytest.raises(DiagramError) as info:
        load_file(tmp_path / "a.yaml")
    assert str(info.value) == (f"{tmp_path / 'b.yaml'}:3:18: block 'b.a': subsystem file 'a.yaml' "
                               f"includes itself (a cycle of subsystem files)")


def test_unknown_key_in_subsystem_block_and_inline_body(tmp_path):
    top = write(tmp_path / "top.yaml", """\
        blocksim: 1
        blocks:
          s:
            subsystem: {blocks: {}}
            params: {a: 1}
    """)
    with pytest.raises(DiagramError) as info:
        load_file(top)
    assert str(info.value).startswith(f"{top}:5:5: unknown key 'params' in subsystem block 's'")
    top.write_text("blocksim: 1\nblocks:\n  s:\n    subsystem: {blocks: {}, simulation: {}}\n")
    with pytest.raises(DiagramError) as info:
        load_file(top)
    assert str(info.value).startswith(f"{top}:4:29: unknown key 'simulation' in inline subsystem 's'")


def test_subsystem_in_subdirectory_resolves_its_own_relative_paths(tmp_path):
    write(tmp_path / "lib" / "inner.yaml", """\
        blocksim: 1
        blocks: {g: {type: Gain, K: 5}}
        inports: {u: g.in}
        outports: {y: g.out}
    """)
    write(tmp_path / "lib" / "outer.yaml", """\
        blocksim: 1
        blocks: {i: {subsystem: inner.yaml}}
        inports: {u: i.u}
        outports: {y: i.y}
    """)
    d = load_file(write(tmp_path / "top.yaml", """\
        blocksim: 1
        blocks:
          c: {type: Constant}
          o: {subsystem: lib/outer.yaml}
        connections: ["c.out -> o.u"]
        signals: {y: o.y}
    """))
    assert str(d.signals["y"]) == "o.i.g.out"
    assert np.isclose(blocksim.simulate(d, t_final=1)["y"][-1], 5.0)


def test_subsystem_file_loaded_alone_checks_its_interface(tmp_path, plant):
    d = load_file(plant)
    assert sorted(d.blocks) == ["H", "pos"]
    bad = write(tmp_path / "bad.yaml", PLANT.replace("force: H.in", "force: H.inn"))
    with pytest.raises(DiagramError) as info:
        load_file(bad)
    assert str(info.value).startswith(f"{bad}:15:10: block 'H', port 'inn': unknown input port")


def test_subsystem_depth_limit(tmp_path, monkeypatch):
    from blocksim.format import loader
    monkeypatch.setattr(loader, "MAX_SUBSYSTEM_DEPTH", 3)
    inner = "{blocks: {g: {type: Gain}}}"
    for _ in range(4):
        inner = "{blocks: {s: {subsystem: %s}}}" % inner
    top = write(tmp_path / "top.yaml", "blocksim: 1\nblocks:\n  s: {subsystem: %s}\n" % inner)
    with pytest.raises(DiagramError) as info:
        load_file(top)
    assert "subsystems nested more than 3 deep" in str(info.value)
    assert info.value.block == "s.s.s.s"
