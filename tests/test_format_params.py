"""Parameters: variants and overrides compose in order; expressions cannot run code."""

import builtins
import textwrap
import time

import pytest

import blocksim
from blocksim.errors import DiagramError, ExpressionError, ParameterError
from blocksim.format.loader import load_file


def write(tmp_path, text, name="d.yaml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text), encoding="utf-8")
    return p


VARIANTS = """\
    blocksim: 1
    parameters:
      a: 1
      b: 2
      c: "a + b"
      den: "[c, 1]"
    simulation:
      t_final: 5
    blocks:
      g: {type: Gain, K: c}
      tf: {type: TransferFunction, num: [1], den: den}
    variants:
      big_a:
        description: a is ten
        parameters: {a: 10}
      big_b:
        parameters: {b: 20}
      huge_a:
        parameters: {a: "100"}
        simulation: {t_final: 50, solver: rk4, dt: 0.01}
      long:
        simulation: {t_final: 7}
      from_b:
        parameters: {a: "2*b"}
"""


@pytest.fixture
def vfile(tmp_path):
    return write(tmp_path, VARIANTS)


def test_no_variant(vfile):
    d = load_file(vfile)
    assert d.parameters == {"a": 1, "b": 2, "c": 3, "den": [3.0, 1.0]}
    assert d.variants == {"big_a": "a is ten", "big_b": "", "huge_a": "", "long": "",
                          "from_b": ""}
    assert d.applied_variants == ()


def test_variant_changes_dependents(vfile):
    d = load_file(vfile, variants=["big_a"])
    assert d.parameters["c"] == 12
    assert d.blocks["g"].params["K"] == 12
    assert d.blocks["tf"].params["den"] == [12.0, 1.0]


def test_variants_compose(vfile):
    d = load_file(vfile, variants=["big_a", "big_b"])
    assert d.parameters["c"] == 30 and d.applied_variants == ("big_a", "big_b")


def test_later_variant_wins(vfile):
    assert load_file(vfile, variants=["big_a", "huge_a"]).parameters["a"] == 100
    assert load_file(vfile, variants=["huge_a", "big_a"]).parameters["a"] == 10


def test_variant_value_is_evaluated_in_place(vfile):
    # from_b sets a = 2*b, but b is defined below a: the replaced definition keeps a's place.
    with pytest.raises(ExpressionError) as info:
        load_file(vfile, variants=["from_b"])
    assert str(info.value) == (f"{vfile}:24:21: parameter 'a': expression '2*b' uses 'b', "
                               f"which is defined later (line 4); a parameter can use only the "
                               f"parameters above it")


def test_variant_simulation_settings_compose(vfile):
    d = load_file(vfile, variants=["huge_a", "long"])
    assert d.simulation == {"t_final": 7.0, "solver": "rk4", "dt": 0.01}
    d = load_file(vfile, variants=["long"])
    assert d.simulation == {"t_final": 7.0}


def test_overrides_apply_after_variants(vfile):
    d = load_file(vfile, variants=["big_a"], overrides={"a": 5, "b": "2*a"})
    assert d.parameters["a"] == 5 and d.parameters["b"] == 10 and d.parameters["c"] == 15


def test_override_with_list_and_array(vfile):
    import numpy as np
    d = load_file(vfile, overrides={"den": [1, 2]})
    assert d.blocks["tf"].params["den"] == [1.0, 2.0]
    d = load_file(vfile, overrides={"den": np.array([1.0, 3.0])})
    assert d.blocks["tf"].params["den"] == [1.0, 3.0]


def test_unknown_variant(vfile):
    with pytest.raises(DiagramError) as info:
        load_file(vfile, variants=["big_c"])
    assert str(info.value) == f"{vfile}: no variant 'big_c' in this file; did you mean 'big_b'?"
    with pytest.raises(DiagramError) as info:
        load_file(vfile, variants=["zzz"])
    assert str(info.value) == (f"{vfile}: no variant 'zzz' in this file (it defines 'big_a', "
                               f"'big_b', 'huge_a', 'long', 'from_b')")


def test_unknown_override(vfile):
    with pytest.raises(ParameterError) as info:
        load_file(vfile, overrides={"bb": 1})
    assert str(info.value) == (f"{vfile}: override sets unknown parameter 'bb': the file declares "
                               f"no such parameter; did you mean 'b'?")


def test_variant_setting_unknown_parameter_is_an_error_even_unused(tmp_path):
    p = write(tmp_path, """\
        blocksim: 1
        parameters: {k: 1}
        variants:
          fine: {parameters: {k: 2}}
          typo: {parameters: {kk: 2}}
    """)
    with pytest.raises(ParameterError) as info:
        load_file(p, variants=["fine"])
    assert str(info.value) == (f"{p}:5:23: variant 'typo' sets unknown parameter 'kk'; did you "
                               f"mean 'k'?")


def test_variant_unknown_key(tmp_path):
    p = write(tmp_path, """\
        blocksim: 1
        parameters: {k: 1}
        variants:
          v:
            params: {k: 2}
    """)
    with pytest.raises(DiagramError) as info:
        load_file(p)
    assert str(info.value).startswith(f"{p}:5:5: unknown key 'params' in variant 'v'")
    assert str(info.value).endswith("did you mean 'parameters'?")


def test_variant_not_a_mapping(tmp_path):
    p = write(tmp_path, "blocksim: 1\nvariants:\n  v: 3\n")
    with pytest.raises(DiagramError) as info:
        load_file(p)
    assert str(info.value) == (f"{p}:3:6: variant 'v': expected a mapping with 'parameters' "
                               f"and/or 'simulation', got the number 3")


def test_variants_run(vfile):
    """A variant changes the result (the two-cart cases are chosen this way)."""
    r1 = blocksim.simulate(_with_step(load_file(vfile)), t_final=1)
    r2 = blocksim.simulate(_with_step(load_file(vfile, variants=["big_a"])), t_final=1)
    assert r2["y"][-1] == pytest.approx(4 * r1["y"][-1])


def _with_step(d):
    d.add("r", "Step", time=0)
    d.connect("r.out", "g.in")
    d.name_signal("y", "g.out")
    d.add("t", "Terminator")
    d.add("u", "Constant")
    d.connect("u.out", "tf.in")
    d.connect("tf.out", "t.in")
    return d


# -- safety of expressions -----------------------------------------------------------
INJECTIONS = [
    ("__import__('os').system('touch {s}')", "attribute access is not allowed"),
    ("__import__('os')", "'__import__'"),
    ("open('{s}', 'w')", "'open'"),
    ("eval('1')", "'eval'"),
    ("exec('x=1')", "'exec'"),
    ("(1).__class__.__bases__[0].__subclasses__()", "attribute access is not allowed"),
    ("[c for c in ().__class__.__base__.__subclasses__()]", "not allowed"),
    ("(lambda: 1)()", "only to whitelisted functions"),
    ("{{1: 2}}", "not allowed"),
    ("'abc'", "not allowed"),
    ("9**9**9", "too large"),
    ("zeros(10**9)", "limit"),
    ("ones([100000, 100000])", "limit"),
    ("globals()", "'globals'"),
    ("__builtins__", "__builtins__"),
    ("x.__dict__", "attribute access is not allowed"),
]


@pytest.fixture
def no_eval(monkeypatch, tmp_path):
    """Any call of eval/exec/compile/__import__ during loading fails the test."""
    calls = []
    # the first load imports modules (the block library, a codec), and importing
    # runs their code through exec: load one diagram before the trap
    warm = tmp_path / "warm-up.yaml"
    warm.write_text("blocksim: 1\nblocks:\n  g: {type: Gain, K: 2}\n", encoding="utf-8")
    try:
        load_file(warm)
    except DiagramError:
        pass        # its input is not connected: loaded all the same

    def trap(name, real):
        def f(*a, **k):
            calls.append(name)
            return real(*a, **k)
        return f

    for name in ("eval", "exec", "compile"):
        monkeypatch.setattr(builtins, name, trap(name, getattr(builtins, name)))
    yield calls


@pytest.mark.parametrize("source,why", INJECTIONS)
@pytest.mark.parametrize("place", ["parameter", "block", "simulation", "variant", "override",
                                   "binding"])
def test_injection_refused_and_not_executed(tmp_path, no_eval, source, why, place):
    sentinel = tmp_path / "pwned"
    src = source.format(s=sentinel)
    q = src.replace('"', '\\"')
    files = {
        "parameter": f'blocksim: 1\nparameters:\n  a: "{q}"\n',
        "block": f'blocksim: 1\nblocks:\n  g: {{type: Gain, K: "{q}"}}\n',
        "simulation": f'blocksim: 1\nsimulation:\n  t_final: "{q}"\n',
        "variant": f'blocksim: 1\nparameters: {{a: 1}}\nvariants:\n  v: {{parameters: {{a: "{q}"}}}}\n',
        "override": "blocksim: 1\nparameters: {a: 1}\n",
        "binding": (f'blocksim: 1\nblocks:\n  s:\n    subsystem:\n      parameters: {{k: 1}}\n'
                    f'    parameters: {{k: "{q}"}}\n'),
    }
    p = write(tmp_path, files[place])
    kw = {"variants": ["v"]} if place == "variant" else {}
    if place == "parameter" and source == "'abc'":
        # a quoted literal in 'parameters:' declares a string parameter (a file or a
        # name): kept as text, never evaluated
        assert load_file(p).parameters == {"a": "abc"}
        assert not [c for c in no_eval if c in ("eval", "exec")]
        return
    if place == "override":
        kw["overrides"] = {"a": src}
    t = time.perf_counter()
    with pytest.raises(ExpressionError) as info:
        load_file(p, **kw)
    assert time.perf_counter() - t < 10.0   # a runaway guard, not a speed goal
    assert why in str(info.value), str(info.value)
    assert str(info.value).startswith(str(p))
    assert not sentinel.exists()
    assert not [c for c in no_eval if c in ("eval", "exec")]


def test_expression_errors_carry_the_block_and_parameter(tmp_path):
    p = write(tmp_path, 'blocksim: 1\nblocks:\n  g: {type: Gain, K: "__import__(1)"}\n')
    with pytest.raises(ExpressionError) as info:
        load_file(p)
    err = info.value
    assert (err.file, err.line, err.column, err.block, err.param) == (str(p), 3, 22, "g", "K")


def test_variant_null_simulation_setting_removes_it(tmp_path):
    p = write(tmp_path, """\
        blocksim: 1
        simulation: {t_final: 5, solver: rk4, dt: 0.01}
        variants:
          adaptive: {simulation: {solver: RK45, dt: null}}
    """)
    assert load_file(p, variants=["adaptive"]).simulation == {"t_final": 5.0, "solver": "RK45"}
