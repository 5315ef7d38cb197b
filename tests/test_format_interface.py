"""The Diagram owns what the loader fills in: parameters, variants, groups, inports, outports."""

import textwrap

import pytest

import blocksim
from blocksim.errors import DiagramError, location_fields
from blocksim.format.loader import load_file, load_string
from blocksim.format.writer import dump, write
from blocksim.model import Diagram, PortRef
from blocksim.errors import listing


def text(s):
    return textwrap.dedent(s)


SUB = text("""\
    blocksim: 1
    name: pair
    parameters: {k: 2.0}
    variants:
      big: {description: a larger gain, parameters: {k: 5.0}}
    blocks:
      a: {type: Gain, K: k}
      b: {type: Gain, K: 1}
      inner:
        subsystem:
          blocks:
            g: {type: Gain, K: 3}
            h: {type: Gain, K: 4}
          inports: {u: [g.in, h.in]}
          outports: {y: g.out}
    connections:
      - a.out -> b.in
    inports:
      u: a.in
      both: [a.in, inner.u]
    outports:
      y: b.out
      z: inner.y
""")


def test_a_new_diagram_declares_every_field():
    d = Diagram("x")
    assert d.parameters == {} and d.variants == {} and d.applied_variants == ()
    assert d.groups == {} and d.inports == {} and d.outports == {}


def test_loader_fills_the_declared_fields():
    d = load_string(SUB, variants=["big"])
    assert d.parameters == {"k": 5.0}
    assert d.variants == {"big": "a larger gain"} and d.applied_variants == ("big",)
    assert list(d.groups) == ["inner"]
    assert d.inports == {"u": [PortRef("a", "in")],
                         "both": [PortRef("a", "in"), PortRef("inner.g", "in"),
                                  PortRef("inner.h", "in")]}
    assert d.outports == {"y": PortRef("b", "out"), "z": PortRef("inner.g", "out")}
    assert d.where["inport", "both"]["line"] == 20
    assert d.where["outport", "z"]["line"] == 23


def test_a_file_without_an_interface_has_none():
    d = load_string("blocksim: 1\nblocks:\n  g: {type: Gain}\n")
    assert d.inports == {} and d.outports == {}


def test_interface_errors_are_located():
    bad = SUB.replace("z: inner.y", "z: inner.w")
    with pytest.raises(DiagramError) as info:
        load_string(bad, source="sub.yaml")
    err = info.value
    assert (err.file, err.line, err.block, err.port) == ("sub.yaml", 23, "inner", "w")
    assert "subsystem has no outport 'w' (it has 'y')" in err.message
    bad = SUB.replace("u: a.in\n", "u: b.inn\n")
    with pytest.raises(DiagramError) as info:
        load_string(bad, source="sub.yaml")
    assert str(info.value).startswith("sub.yaml:19:6: block 'b', port 'inn': unknown input port")


def test_interface_is_part_of_equality_and_survives_writing(tmp_path):
    d = load_string(SUB)
    path = tmp_path / "flat.yaml"
    write(d, path)
    back = load_file(path)
    assert back == d
    assert back.inports == d.inports and back.outports == d.outports
    assert "inports:" in dump(d) and "outports:" in dump(d)
    other = load_string(SUB.replace("z: inner.y", "z: a.out"))
    assert other != d


def test_add_inport_and_outport_in_python():
    d = Diagram("p")
    d.add("g", "Gain")
    d.add("s", "Sum", signs="++")
    assert d.add_inport("u", "g") == [PortRef("g", "in")]
    assert d.add_inport("w", ["s.in1", PortRef("s", "in2")]) == [PortRef("s", "in1"),
                                                                   PortRef("s", "in2")]
    assert d.add_outport("y", "s.out") == PortRef("s", "out")
    with pytest.raises(DiagramError, match="duplicate inport name 'u'"):
        d.add_inport("u", "g.in")
    with pytest.raises(DiagramError, match="duplicate outport name 'y'"):
        d.add_outport("y", "g.out")
    with pytest.raises(DiagramError) as info:
        d.add_outport("z", "s.in1", where={"file": "f.yaml", "line": 3, "column": 4})
    assert str(info.value) == ("f.yaml:3:4: block 's', port 'in1': unknown output port 'in1' "
                               "(it has 'out')")
    with pytest.raises(DiagramError, match="has 2 input ports"):
        d.add_inport("v", "s")


def test_port_ref_is_public_and_checks():
    d = Diagram()
    d.add("g", "Gain")
    assert d.port_ref("g", "output") == PortRef("g", "out")
    assert d.port_ref(PortRef("g", "in"), "input") == PortRef("g", "in")
    with pytest.raises(DiagramError, match="unknown block 'h'"):
        d.port_ref("h.out", "output")


def test_one_location_helper_and_one_listing():
    assert location_fields(None) == {}
    assert location_fields({"file": "a", "line": None, "column": 2, "block": "g"}) == \
        {"file": "a", "column": 2}
    assert listing(["a", "b"]) == "'a', 'b'" and listing({}) == "none"


def test_the_cli_reads_the_fields_directly(tmp_path, capsys):
    from blocksim_cli.main import main

    path = tmp_path / "sub.yaml"
    path.write_text(SUB)
    assert main(["check", str(path), "--variant", "big"]) == 1   # inports are unconnected
    out, err = capsys.readouterr()
    assert "input is not connected" in err
    d = blocksim.load(path, variants=["big"])
    assert d.applied_variants == ("big",)
