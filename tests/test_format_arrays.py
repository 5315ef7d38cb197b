"""Arrays of blocks and connection patterns (issue 11, item 5): blocksim/format/arrays.py."""

import json
import re
import textwrap

import numpy as np
import pytest

import blocksim
from blocksim.errors import DiagramError
from blocksim.format import arrays
from blocksim.format.loader import load_string
from blocksim.format.schema import generate
from blocksim.format.writer import dump


def load(text, **kw):
    return load_string(textwrap.dedent(text), source="a.yaml", **kw)


CHAIN = """\
    blocksim: 1
    parameters: {N: 4, tau: 0.5}
    simulation: {t_final: 1}
    blocks:
      r: {type: Step, time: 0}
      lag[i in 1..N]: {type: TransferFunction, num: [1], den: "[tau*i, 1]"}
    connections:
      - r.out -> lag[1].in
      - lag[i].out -> lag[i+1].in  for i in 1..N-1
    signals:
      y: lag[N].out
"""


def test_array_instances_see_their_index_and_are_wired_by_the_pattern():
    d = load(CHAIN)
    assert list(d.blocks) == ["r", "lag[1]", "lag[2]", "lag[3]", "lag[4]"]
    assert [d.blocks[f"lag[{i}]"].params["den"] for i in range(1, 5)] == \
        [[0.5 * i, 1] for i in range(1, 5)]
    wires = sorted((str(c.src), str(c.dst)) for c in d.connections)
    assert wires == sorted([("r.out", "lag[1].in")] +
                           [(f"lag[{i}].out", f"lag[{i + 1}].in") for i in range(1, 4)])
    assert str(d.signals["y"]) == "lag[4].out"
    # the chain 1/((0.5 s + 1)(s + 1)(1.5 s + 1)(2 s + 1)) at t = 1 s, by partial fractions
    res = blocksim.simulate(d, rtol=1e-10, atol=1e-12)
    taus = 0.5 * np.arange(1, 5)
    resid = [taus[k] ** 3 / np.prod([taus[k] - taus[j] for j in range(4) if j != k])
             for k in range(4)]
    y1 = 1 - sum(r * np.exp(-1 / tk) for r, tk in zip(resid, taus))
    assert res["y"][-1] == pytest.approx(y1, abs=1e-8)


def test_a_variant_or_override_changes_the_size():
    d = load(CHAIN, overrides={"N": 2})
    assert [b for b in d.blocks if b.startswith("lag")] == ["lag[1]", "lag[2]"]
    d = load(CHAIN, overrides={"N": 1})          # empty pattern 1..0: no connection
    assert len(d.connections) == 1


def test_natural_order_in_check_listing(tmp_path):
    from test_cli import cli

    p = tmp_path / "c.yaml"
    p.write_text(textwrap.dedent(CHAIN).replace("N: 4", "N: 12"))
    out = cli("check", p)
    assert out.returncode == 0, out.stderr
    listed = re.findall(r"^  (lag\[\d+\]) ", out.stdout, flags=re.M)
    assert listed == [f"lag[{i}]" for i in range(1, 13)]   # lag[2] before lag[10]
    assert "states: 12 (lag[1], lag[2], lag[3]" in out.stdout


def test_array_of_subsystems_with_index_in_bindings():
    text = """\
        blocksim: 1
        parameters: {k: 2}
        blocks:
          c: {type: Constant, value: 1}
          st[j in 0..2]:
            subsystem:
              parameters: {g: 1}
              blocks:
                G: {type: Gain, K: g}
              inports: {in: G.in}
              outports: {out: G.out}
            parameters: {g: "k*j + 1"}
        connections:
          - c.out -> st[0].in
          - st[j].out -> st[j+1].in  for j in 0..1
        signals:
          y: st[2].out
    """
    d = load(text)
    assert [d.blocks[f"st[{j}].G"].params["K"] for j in range(3)] == [1, 3, 5]
    assert set(d.groups) == {"st[0]", "st[1]", "st[2]"}
    res = blocksim.simulate(d, t_final=0.1)
    assert res["y"][-1] == pytest.approx(15)


def where(err):
    return (err.file, err.line)


def test_errors_name_the_declaration():
    with pytest.raises(DiagramError) as e:
        load(CHAIN.replace("1..N]", "1..N/3]"))
    assert where(e.value) == ("a.yaml", 6) and "must give an integer" in e.value.message
    with pytest.raises(DiagramError) as e:
        load(CHAIN.replace("1..N]", "1..1e9]"))
    assert where(e.value) == ("a.yaml", 6)
    assert f"more than the limit of {arrays.MAX_INSTANCES}" in e.value.message
    with pytest.raises(DiagramError) as e:
        load(CHAIN.replace("1..N-1", "1..N"))       # lag[5] does not exist
    assert where(e.value) == ("a.yaml", 9)
    assert "lag[5]" in e.value.message and "lag[1] ... lag[4]" in e.value.message
    with pytest.raises(DiagramError) as e:
        load(CHAIN.replace('"[tau*i, 1]"', '"[tau*i, q]"'))
    assert where(e.value) == ("a.yaml", 6) and e.value.block == "lag[1]"
    with pytest.raises(DiagramError) as e:
        load(CHAIN.replace("lag[i+1].in  for", "lag[i/2].in  for"))
    assert where(e.value) == ("a.yaml", 9) and "integer" in e.value.message
    with pytest.raises(DiagramError) as e:
        load(CHAIN.replace("1..N]", "-1..N]"))
    assert ">= 0" in e.value.message


def test_the_total_budget_bounds_many_arrays(monkeypatch):
    monkeypatch.setattr(arrays, "MAX_TOTAL_INSTANCES", 6)
    text = CHAIN.replace("      r: {type: Step, time: 0}\n",
                         "      r: {type: Step, time: 0}\n"
                         "      extra[k in 1..3]: {type: Gain, K: k}\n")
    with pytest.raises(DiagramError) as e:
        load(text)
    assert "budget" in e.value.message and e.value.line == 7


def test_index_expressions_use_the_safe_evaluator():
    with pytest.raises(DiagramError) as e:
        load(CHAIN.replace("lag[N].out", "lag[N.real].out"))
    assert "attribute access is not allowed" in e.value.message


def test_writer_expands_arrays_and_the_file_loads_back():
    d = load(CHAIN)
    text = dump(d)
    assert "lag[3]:" in text and " in 1.." not in text
    again = load_string(text)
    assert again == d


def test_schema_accepts_arrays_and_patterns():
    s = generate()["$defs"]
    keys = s["blocks"]["propertyNames"]["pattern"]
    conn = s["connections"]["items"]["pattern"]
    for k in ("lag[i in 1..N]", "lag[3]", "st[2].G", "plant.H"):
        assert re.search(keys, k), k
    assert not re.search(keys, "lag[i in 1]")
    assert re.search(conn, "lag[i].out -> lag[i+1].in  for i in 1..N-1")
    assert re.search(conn, "r.out -> lag[1].in, lag[2].in")
    json.dumps(s)


def test_parse_helpers():
    k = arrays.parse_array_key(" lag [ i in 2 .. 2*N ] ")
    assert (k.base, k.var, k.first, k.last) == ("lag", "i", "2", "2*N")
    assert arrays.parse_array_key("lag[3]") is None
    assert arrays.split_pattern("a.out -> b.in") is None
    assert arrays.expand_subscripts("m[2*i].out", {"i": 3}, None) == "m[6].out"


def test_signal_arrays_name_every_instance():
    d = load(CHAIN.replace("      y: lag[N].out\n", "      y[k in 1..N]: lag[k].out\n"))
    assert list(d.signals) == ["y[1]", "y[2]", "y[3]", "y[4]"]
    assert str(d.signals["y[3]"]) == "lag[3].out"
    assert load_string(dump(d)) == d


def test_pattern_parsing_is_linear_in_the_text():
    import time

    hostile = "a.out -> b.in" + " for i in 1" * 50_000
    t = time.perf_counter()
    assert arrays.split_pattern(hostile) is None
    assert arrays.parse_array_key("lag[i in " + "1." * 50_000 + "]") is None   # no ".."
    assert time.perf_counter() - t < 10.0   # quadratic would take hours; speed is in bench/
