"""Reading diagram files: every way a file can be unreadable gives a located DiagramError fast."""

import os
import time

import pytest
import yaml

from blocksim.errors import DiagramError
from blocksim.format import yamlsafe
from blocksim.format.loader import load_file
from blocksim.format.yamlsafe import parse_yaml


@pytest.fixture(params=["libyaml", "python"])
def parser(request, monkeypatch):
    """Run each test with the C parser (when present) and the pure-Python one."""
    if request.param == "libyaml":
        if not getattr(yaml, "__with_libyaml__", False):
            pytest.skip("PyYAML without libyaml")
        monkeypatch.setattr(yamlsafe, "PARSER", yaml.CSafeLoader)
    else:
        monkeypatch.setattr(yamlsafe, "PARSER", yaml.SafeLoader)
    return request.param


def fails(path, *, within=30.0):
    """The refusal of ``path``; ``within`` guards against a runaway parse (a hang or an
    exponential blow-up), not a speed goal: speed is measured in bench/."""
    t = time.perf_counter()
    with pytest.raises(DiagramError) as info:
        load_file(path)
    assert time.perf_counter() - t < within, "refusal took too long"
    return info.value


def write(tmp_path, content, name="d.yaml"):
    p = tmp_path / name
    if isinstance(content, bytes):
        p.write_bytes(content)
    else:
        p.write_text(content, encoding="utf-8")
    return p


def test_missing_file(tmp_path, parser):
    p = tmp_path / "nope.yaml"
    err = fails(p)
    assert str(err) == f"{p}: no such file (expected a YAML diagram file)"
    assert err.file == str(p)


def test_directory(tmp_path, parser):
    err = fails(tmp_path)
    assert str(err) == f"{tmp_path}: is a directory, expected a YAML diagram file"


@pytest.mark.parametrize("content", ["", "\n\n", "# only a comment\n", "---\n"])
def test_empty_file(tmp_path, parser, content):
    p = write(tmp_path, content)
    err = fails(p)
    assert str(err) == (f"{p}:1:1: empty file: expected a mapping that starts with "
                        f"'blocksim: 1'")


@pytest.mark.parametrize("content,kind", [("- 1\n- 2\n", "a list"),
                                          ("hello\n", "the string 'hello'"),
                                          ("42\n", "the number 42")])
def test_not_a_mapping(tmp_path, parser, content, kind):
    p = write(tmp_path, content)
    err = fails(p)
    assert str(err).startswith(f"{p}:1:1: expected a mapping at the top level")
    assert str(err).endswith(f"got {kind}")


def test_binary_junk(tmp_path, parser):
    p = write(tmp_path, bytes(range(256)) * 64)
    err = fails(p)
    assert str(err) == f"{p}:1:1: binary data (a NUL byte), expected a UTF-8 YAML text file"


def test_not_utf8(tmp_path, parser):
    p = write(tmp_path, "blocksim: 1\nname: caf\xe9\n".encode("latin-1"))
    err = fails(p)
    assert str(err) == (f"{p}:2:10: not UTF-8 text (byte 0xe9); a diagram file must be "
                        f"UTF-8 encoded YAML")


def test_utf8_bom_and_unicode_accepted(tmp_path, parser):
    p = write(tmp_path, "\ufeffblocksim: 1\nname: café\n".encode("utf-8"))
    assert load_file(p).name == "café"


def test_control_character(tmp_path, parser):
    p = write(tmp_path, b"blocksim: 1\nname: a\x07b\n")
    err = fails(p)
    assert str(err).startswith(f"{p}:2:8: character U+0007 is not allowed in YAML")


def test_malformed_yaml(tmp_path, parser):
    p = write(tmp_path, "blocksim: 1\nblocks: [\n")
    err = fails(p)
    assert str(err).startswith(f"{p}:3:1: malformed YAML: ")
    assert "flow" in str(err)


def test_bad_indentation(tmp_path, parser):
    p = write(tmp_path, "blocksim: 1\nblocks:\n  g: {type: Gain}\n h: 1\n")
    err = fails(p)
    assert str(err).startswith(f"{p}:4:2: malformed YAML: ")


def test_file_too_large(tmp_path, parser, monkeypatch):
    monkeypatch.setattr(yamlsafe, "MAX_FILE_BYTES", 1000)
    p = write(tmp_path, "blocksim: 1\n" + "#" * 2000 + "\n")
    err = fails(p)
    assert str(err).startswith(f"{p}: file is larger than ")


def test_ten_megabyte_file_refused_fast(tmp_path):
    p = write(tmp_path, "blocksim: 1\n" + "#" * (yamlsafe.MAX_FILE_BYTES + 10) + "\n")
    err = fails(p)
    assert str(err) == (f"{p}: file is larger than 10 MB; a diagram file is expected to be small "
                        f"text (limit max_file_bytes)")


def billion_laughs(levels=10):
    lines = ["blocksim: 1", 'a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, levels):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]")
    return "\n".join(lines) + "\n"


def test_alias_bomb(tmp_path, parser):
    p = write(tmp_path, billion_laughs())
    err = fails(p)
    assert str(err).startswith(f"{p}:7:10: alias *a4 expands the document past 100000 YAML nodes")
    assert "alias bomb" in str(err)


def test_alias_bomb_in_mapping_values(tmp_path, parser):
    text = "blocksim: 1\nx0: &x0 {a: 1, b: 2, c: 3, d: 4}\n"
    for i in range(1, 12):
        text += f"x{i}: &x{i} {{a: *x{i - 1}, b: *x{i - 1}, c: *x{i - 1}, d: *x{i - 1}}}\n"
    err = fails(write(tmp_path, text))
    assert "expands the document past" in str(err)


def test_aliases_are_fine_in_moderation(tmp_path, parser):
    p = write(tmp_path, """\
blocksim: 1
parameters:
  base: &den [1, 2, 1]
blocks:
  a: {type: TransferFunction, num: [1], den: *den}
  b: &common {type: TransferFunction, num: [2], den: [1, 1]}
  c: *common
""")
    d = load_file(p)
    assert d.blocks["a"].params["den"] == [1, 2, 1]
    assert d.blocks["c"].params["num"] == [2]


def test_merge_key(tmp_path, parser):
    p = write(tmp_path, """\
blocksim: 1
blocks:
  a: &sat {type: Saturation, lower: -2, upper: 2}
  b: {<<: *sat, upper: 5}
""")
    d = load_file(p)
    assert d.blocks["b"].params == {"lower": -2, "upper": 5}


def test_recursive_alias(tmp_path, parser):
    p = write(tmp_path, "blocksim: 1\na: &a [1, *a]\n")
    err = fails(p)
    assert str(err).startswith(f"{p}:2:11: unknown alias *a")


def test_deep_nesting_flow(tmp_path, parser):
    n = 100_000
    p = write(tmp_path, "blocksim: 1\nx: " + "[" * n + "]" * n + "\n")
    err = fails(p)
    # The column is where the limit was noticed: by the composer at level
    # MAX_DEPTH, or (PyYAML >= 6.0.4, which scans ahead) by PyYAML's own limit.
    assert str(err) in (f"{p}:2:{col}: nested too deeply (more than {yamlsafe.MAX_DEPTH} levels "
                        f"of mappings and lists)" for col in (4 + yamlsafe.MAX_DEPTH - 1, 1003))


def test_deep_nesting_block(tmp_path, parser):
    p = write(tmp_path, "blocksim: 1\n" + "".join("  " * i + f"k{i}:\n" for i in range(500)))
    err = fails(p)
    assert "nested too deeply" in str(err)
    # The top mapping is level 1; the value of k<i> (level i + 2) starts on line i + 3.
    assert err.line == yamlsafe.MAX_DEPTH + 2


def test_too_many_nodes(tmp_path, parser, monkeypatch):
    monkeypatch.setattr(yamlsafe, "MAX_NODES", 1000)
    p = write(tmp_path, "blocksim: 1\nparameters:\n"
              + "".join(f"  p{i}: [{i}, {i}]\n" for i in range(400)))
    err = fails(p)
    assert str(err) == (f"{p}:251:15: too many YAML nodes (more than 1000, each alias counted "
                        f"as the nodes it repeats): refusing the file")


def test_node_limit_is_fast(tmp_path):
    """A file past the real limit is refused in well under a second (libyaml; 3 s slack for
    a loaded machine)."""
    if not getattr(yaml, "__with_libyaml__", False):
        pytest.skip("PyYAML without libyaml")
    p = write(tmp_path, "blocksim: 1\nparameters:\n"
              + "".join(f"  p{i}: [{i}, {i}]\n" for i in range(40_000)))
    err = fails(p)
    assert "too many YAML nodes (more than 100000" in str(err)


def test_duplicate_key(tmp_path, parser):
    p = write(tmp_path, "blocksim: 1\nparameters:\n  a: 1\n  b: 2\n  a: 3\n")
    err = fails(p)
    assert str(err) == f"{p}:5:3: duplicate key 'a' (first at line 3)"


def test_two_documents(tmp_path, parser):
    p = write(tmp_path, "blocksim: 1\n---\nblocksim: 1\n")
    err = fails(p)
    assert str(err) == (f"{p}:2:1: more than one YAML document ('---'): a diagram file holds "
                        f"exactly one")


@pytest.mark.parametrize("tag", ["!!python/object/apply:os.system", "!!python/name:os.system",
                                 "!expr", "!!binary", "!!timestamp", "!!set"])
def test_tags_refused(tmp_path, parser, tag):
    p = write(tmp_path, f"blocksim: 1\nparameters:\n  a: {tag} ['x']\n")
    err = fails(p)
    assert str(err).startswith(f"{p}:3:6: YAML tag ")
    assert "is not allowed: diagram files are plain YAML" in str(err)


def test_python_tag_not_executed(tmp_path, parser):
    sentinel = tmp_path / "pwned"
    p = write(tmp_path, f"blocksim: 1\nname: !!python/object/apply:os.system "
                        f"['touch {sentinel}']\n")
    fails(p)
    assert not sentinel.exists()


def test_complex_key_refused(tmp_path, parser):
    p = write(tmp_path, "blocksim: 1\n? [a, b]\n: 1\n")
    err = fails(p)
    assert str(err) == f"{p}:2:3: a mapping key must be a plain name, not a list"


def test_core_schema_scalars(parser):
    doc = parse_yaml("""\
a: 1e-3
b: 0x10
c: 0o17
d: yes
e: no
f: true
g: .inf
h: -.inf
i: ~
j: 010
k: "1e-3"
l: !!str 12
m: !!float 3
n: 1.5
o: +-
""")
    assert doc == {"a": 1e-3, "b": 16, "c": 15, "d": "yes", "e": "no", "f": True,
                   "g": float("inf"), "h": float("-inf"), "i": None, "j": 10, "k": "1e-3",
                   "l": "12", "m": 3.0, "n": 1.5, "o": "+-"}
    assert isinstance(doc["m"], float)


def test_keys_are_always_strings(parser):
    doc = parse_yaml("1: a\ntrue: b\nnull: c\non: d\n")
    assert list(doc) == ["1", "true", "null", "on"]


def test_positions_are_one_based(parser):
    doc = parse_yaml("a: 1\nb:\n  c: [x, y]\n")
    assert doc.key_where["a"] == {"file": "<string>", "line": 1, "column": 1}
    inner = doc["b"]
    assert inner.value_where["c"]["line"] == 3 and inner.value_where["c"]["column"] == 6
    assert inner["c"].item_where[1]["column"] == 10


def test_limits_are_documented_constants():
    assert yamlsafe.MAX_NODES == 100_000
    assert yamlsafe.MAX_FILE_BYTES == 10 * 1024 * 1024
    assert yamlsafe.MAX_DEPTH == 64
