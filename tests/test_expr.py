"""Tests of the safe expression evaluator blocksim.expr."""

import math
import os
import time
import warnings

import numpy as np
import pytest
import scipy.signal

from blocksim.errors import ExpressionError
from blocksim.expr import (
    CONSTANTS,
    FUNCTION_DOCS,
    FUNCTION_SIGNATURES,
    FUNCTIONS,
    MAX_DEPTH,
    MAX_ELEMENTS,
    Expr,
    compile_expr,
    evaluate,
)


def ev(source, **env):
    return evaluate(source, env)


def refused(source, match=None, **env):
    """Assert ``source`` is refused (at compile or evaluation) quickly."""
    start = time.perf_counter()
    with pytest.raises(ExpressionError, match=match) as info:
        evaluate(source, env)
    assert time.perf_counter() - start < 10.0, "refusal ran away"   # a guard, not a speed goal
    return str(info.value)


# --- arithmetic and syntax -------------------------------------------------

@pytest.mark.parametrize("source, expected", [
    ("1 + 2*3", 7),
    ("(1 + 2)*3", 9),
    ("2**3**2", 512),
    ("-2**2", -4),
    ("7 // 2", 3),
    ("7 % 3", 1),
    ("7 / 2", 3.5),
    ("+3 - -2", 5),
    ("1e3 * 2", 2000.0),
    ("2 * pi", 2 * math.pi),
    ("e", math.e),
    ("True + True", 2),
    ("not 0", True),
])
def test_arithmetic_and_precedence(source, expected):
    assert ev(source) == expected


def test_variables():
    assert ev("0.5*((2+th)*x + r + rd - d - dd)", th=1.0, x=2.0, r=1.0,
              rd=0.5, d=0.25, dd=0.25) == 0.5 * (6.0 + 1.0)


def test_block_expression_matches_python_on_arrays():
    env = {k: np.linspace(0, 1, 5) + i for i, k in
           enumerate(["th", "x", "r", "rd", "d", "dd"])}
    out = evaluate("0.5*((2+th)*x + r + rd - d - dd)", env)
    th, x, r, rd, d, dd = (env[k] for k in ["th", "x", "r", "rd", "d", "dd"])
    np.testing.assert_array_equal(out, 0.5 * ((2 + th) * x + r + rd - d - dd))


def test_comparisons_and_logic():
    assert ev("1 < 2 < 3") is True
    assert ev("1 < 3 < 2") is False
    assert ev("x == 2", x=2) is True
    assert ev("x != 2", x=2) is False
    assert ev("1 <= 1 >= 0")
    assert ev("0 and 1") == 0
    assert ev("0 or 5") == 5
    assert ev("x > 0 and y > 0", x=1, y=-1) is False
    np.testing.assert_array_equal(ev("x > 1", x=np.arange(3.0)),
                                  [False, False, True])


def test_conditional():
    assert ev("a if c else b", a=1, b=2, c=True) == 1
    assert ev("a if c else b", a=1, b=2, c=0) == 2
    # Only the chosen branch is evaluated.
    assert ev("1 if True else missing", missing=None) == 1


def test_conditional_on_array_names_where():
    with pytest.raises(ExpressionError, match="condition of 'if'"):
        ev("1 if x else 2", x=np.arange(3.0))


def test_indexing():
    A = np.arange(6.0).reshape(2, 3)
    assert ev("A[0, 1]", A=A) == 1.0
    assert ev("A[1][2]", A=A) == 5.0
    np.testing.assert_array_equal(ev("A[:, 0]", A=A), [0.0, 3.0])
    np.testing.assert_array_equal(ev("x[1:3]", x=np.arange(5.0)), [1.0, 2.0])
    np.testing.assert_array_equal(ev("x[::-2]", x=np.arange(5.0)),
                                  [4.0, 2.0, 0.0])
    assert ev("u[0]", u=[7, 8]) == 7
    assert ev("x[n - 1]", x=np.arange(5.0), n=3) == 2.0
    assert ev("x[k]", x=np.arange(5.0), k=2.0) == 2.0  # integral float
    assert ev("x[-1]", x=[1, 2, 3]) == 3


@pytest.mark.parametrize("source", ["x[1.5]", "x[None]", "x[True]",
                                    "x[[0, 1]]", "x[y]", "x[0:y]"])
def test_bad_indices_refused(source):
    refused(source, "index", x=np.arange(3.0), y=np.array([0, 1]))


def test_index_out_of_range():
    refused("x[10]", "indexing failed at column 1: IndexError",
            x=np.arange(3.0))


def test_lists_and_tuples():
    assert ev("[1, 2*k]", k=3) == [1, 6]
    assert ev("[[1, 2], [3, 4]]") == [[1, 2], [3, 4]]
    assert ev("(1, 2)") == (1, 2)
    assert ev("1, 2") == (1, 2)
    assert ev("()") == ()
    np.testing.assert_array_equal(ev("array([[1, 2], [3, 4]])"),
                                  [[1.0, 2.0], [3.0, 4.0]])


def test_list_literal_is_a_fresh_list_each_time():
    expr = compile_expr("[1, 2]")
    first = expr.evaluate({})
    first.append(3)
    assert expr.evaluate({}) == [1, 2]


def test_operators_refuse_lists():
    for source in ["[1, 2] * 2", "[1] + [2]", "2 * (1, 2)", "[1] < [2]",
                   "x * 2"]:
        refused(source, "list or tuple operand", x=[1, 2])
    np.testing.assert_array_equal(ev("array([1, 2]) * 2"), [2.0, 4.0])


def test_matrix_product():
    A = np.array([[1.0, 2.0], [3.0, 4.0]])
    x = np.array([1.0, -1.0])
    np.testing.assert_array_equal(ev("A @ x", A=A, x=x), A @ x)
    np.testing.assert_array_equal(ev("A @ A + eye(2)", A=A),
                                  A @ A + np.eye(2))
    refused("A @ y", "operator '@' failed", A=A, y=np.ones(3))


def test_numpy_division_semantics():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        assert ev("1/0") == math.inf
        assert ev("-1/x", x=0) == -math.inf
        assert math.isnan(ev("0/0.0"))
        assert ev("x/y", x=1.0, y=0.0) == math.inf
        assert math.isnan(ev("x % y", x=1, y=0))
        assert ev("0**-1") == math.inf
        assert ev("10.0**400") == math.inf
        assert math.isnan(ev("(-8.0)**(1/3)"))
        assert math.isnan(ev("x**0.5", x=-4.0))
        np.testing.assert_array_equal(ev("x/0", x=np.array([1.0])), [np.inf])


def test_integer_powers_within_limit_are_exact():
    assert ev("2**100") == 2**100
    assert ev("(-3)**3") == -27
    assert ev("1**10**9") == 1
    assert ev("2**-2") == 0.25


def test_constants_shadowed_by_names():
    assert ev("e", e=5.0) == 5.0
    assert compile_expr("e").names == frozenset()
    assert compile_expr("e", names=["e"]).names == frozenset({"e"})
    assert set(CONSTANTS) >= {"pi", "e", "inf"}


def test_numpy_scalars_and_int_arrays():
    assert ev("2*x + 1", x=np.float64(1.5)) == 4.0
    assert ev("x[0] + x[1]", x=np.array([1, 2])) == 3
    assert ev("x // 2", x=np.int64(7)) == 3
    np.testing.assert_array_equal(ev("x * 2", x=np.array([1, 2])), [2, 4])


def test_evaluate_caches_compilation():
    env = {"a": 1.0}
    assert evaluate("a + 1", env) == evaluate("a + 1", env) == 2.0
    with pytest.raises(ExpressionError, match="unknown name 'b'"):
        evaluate("b", env)
    with pytest.raises(ExpressionError, match="unknown name 'b'"):
        evaluate("b", env)


def test_names_attribute():
    expr = compile_expr("k*sin(w*t) + pi + x[i]")
    assert isinstance(expr, Expr)
    assert expr.source == "k*sin(w*t) + pi + x[i]"
    assert expr.names == frozenset({"k", "w", "t", "x", "i"})
    assert "Expr(" in repr(expr)


def test_constant_folding_keeps_semantics():
    expr = compile_expr("2*pi*f")
    assert expr.names == frozenset({"f"})
    assert expr.evaluate({"f": 1.0}) == 2 * math.pi
    assert compile_expr("sqrt(4) + 1").evaluate({}) == 3.0


def test_missing_variable_at_evaluation():
    expr = compile_expr("a + b")
    with pytest.raises(ExpressionError, match="variable 'b' is not defined"):
        expr.evaluate({"a": 1})


def test_unknown_name_suggestion():
    msg = refused("sine(t)", "whitelisted functions: 'sine'", t=0.0)
    assert "did you mean 'sin'" in msg
    msg = refused("gian * x", "unknown name 'gian'", gain=1.0, x=1.0)
    assert "did you mean 'gain'" in msg
    with pytest.raises(ExpressionError, match="unknown name 'foo'"):
        compile_expr("foo + 1", names=["bar"])


def test_function_names_are_not_values():
    refused("sin", "can only be called")
    assert ev("sum + 1", sum=1) == 2  # a variable may shadow it as a value
    assert ev("sum([sum, 1])", sum=1) == 2


def test_whitespace_and_newlines():
    assert ev("  1 + 2  ") == 3
    assert ev("\n  (1 +\n 2)\n") == 3
    assert ev("1 + 2  # comment") == 3
    msg = refused("1 +\n 2", "line break")
    assert "line 1" in msg


def test_column_in_messages():
    msg = refused("1 + x.y", x=1)
    assert "attribute access is not allowed: 'x.y' at column 5" in msg
    msg = refused("  1 + 'a'")
    assert "at column 7" in msg
    msg = refused("(a +\n  b.c)", a=1, b=1)
    assert "at line 2, column 3" in msg


def test_error_can_be_located():
    with pytest.raises(ExpressionError) as info:
        compile_expr("x.y")
    err = info.value.located(file="d.yaml", line=3, column=7, block="g",
                             param="k")
    assert str(err).startswith("d.yaml:3:7: block 'g', parameter 'k': ")


def test_evaluation_errors_are_expression_errors():
    refused("inv(A)", "call to 'inv' failed at column 1: LinAlgError",
            A=np.zeros((2, 2)))
    refused("reshape(x, 4)", "call to 'reshape' failed", x=np.ones(3))
    refused("x + y", "operator '\\+' failed", x=np.ones(2), y=np.ones(3))
    refused("-x", "operator '-' failed", x=None)
    refused("x and 1", "'and' failed", x=np.ones(3))


# --- functions --------------------------------------------------------------

A2 = [[2.0, 1.0], [1.0, 3.0]]

# name -> (source, expected); expected may be a callable checking the value.
SAMPLES = {
    "sin": ("sin(pi/2)", 1.0),
    "cos": ("cos(0)", 1.0),
    "tan": ("tan(pi/4)", 1.0),
    "arcsin": ("arcsin(1)", math.pi / 2),
    "arccos": ("arccos(1)", 0.0),
    "arctan": ("arctan(1)", math.pi / 4),
    "arctan2": ("arctan2(1, -1)", 3 * math.pi / 4),
    "sinh": ("sinh(1)", math.sinh(1)),
    "cosh": ("cosh(1)", math.cosh(1)),
    "tanh": ("tanh(1)", math.tanh(1)),
    "exp": ("exp(1)", math.e),
    "log": ("log(e)", 1.0),
    "log10": ("log10(1000)", 3.0),
    "log2": ("log2(8)", 3.0),
    "sqrt": ("sqrt(array([4, 9]))", [2.0, 3.0]),
    "abs": ("abs(array([-1, 2]))", [1.0, 2.0]),
    "sign": ("sign(array([-3, 0, 2]))", [-1.0, 0.0, 1.0]),
    "floor": ("floor(-1.5)", -2.0),
    "ceil": ("ceil(1.2)", 2.0),
    "round": ("round(2.567, decimals=2)", 2.57),
    "minimum": ("minimum(array([1, 5]), 3)", [1.0, 3.0]),
    "maximum": ("maximum(array([1, 5]), 3)", [3.0, 5.0]),
    "min": ("[min([3, 1, 2]), min(4, 2, 3)]", [1, 2]),
    "max": ("max(array([[1, 5], [7, 2]]), axis=1)", [5.0, 7.0]),
    "clip": ("clip(array([-2, 0.5, 2]), -1, 1)", [-1.0, 0.5, 1.0]),
    "where": ("where(array([1, 0]) > 0, 10, 20)", [10, 20]),
    "hypot": ("hypot(3, 4)", 5.0),
    "sum": ("sum([[1, 2], [3, 4]], axis=0)", [4, 6]),
    "prod": ("prod([1, 2, 3, 4])", 24),
    "mean": ("mean([[1, 2], [3, 4]], 1)", [1.5, 3.5]),
    "array": ("array([[1, 2]])", [[1.0, 2.0]]),
    "zeros": ("zeros((2, 3))", np.zeros((2, 3))),
    "ones": ("ones(2)", [1.0, 1.0]),
    "eye": ("eye(2, 3)", np.eye(2, 3)),
    "full": ("full((2, 2), 7)", [[7.0, 7.0], [7.0, 7.0]]),
    "diag": ("diag([1, 2])", [[1, 0], [0, 2]]),
    "arange": ("[arange(3), arange(1, 2, 0.25)]",
               lambda v: (np.array_equal(v[0], [0, 1, 2])
                          and np.allclose(v[1], [1, 1.25, 1.5, 1.75]))),
    "linspace": ("linspace(0, 1, num=5)", [0, 0.25, 0.5, 0.75, 1]),
    "hstack": ("hstack([[1, 2], [3]])", [1, 2, 3]),
    "vstack": ("vstack([[1, 2], [3, 4]])", [[1, 2], [3, 4]]),
    "concatenate": ("concatenate([[[1]], [[2]]], axis=1)", [[1, 2]]),
    "repeat": ("repeat([1, 2], 2)", [1, 1, 2, 2]),
    "tile": ("tile([1, 2], 2)", [1, 2, 1, 2]),
    "reshape": ("reshape(arange(6), (2, -1))", [[0, 1, 2], [3, 4, 5]]),
    "transpose": ("transpose([[1, 2]])", [[1], [2]]),
    "dot": ("dot([1, 2], [3, 4])", 11),
    "matmul": ("matmul([[1, 2]], [[3], [4]])", [[11]]),
    "outer": ("outer([1, 2], [1, 10])", [[1, 10], [2, 20]]),
    "kron": ("kron([1, 2], [1, 10])", [1, 10, 2, 20]),
    "inv": ("inv(A2) @ A2", np.eye(2)),
    "det": ("det(A2)", 5.0),
    "solve": ("solve(A2, [3, 4])", [1.0, 1.0]),
    "pinv": ("pinv(A2)", np.linalg.inv(A2)),
    "norm": ("[norm([3, 4]), norm([3, -4], ord=inf)]", [5.0, 4.0]),
    "polymul": ("polymul([1, 1], [1, -1])", [1, 0, -1]),
    "polyadd": ("polyadd([1, 1], [1])", [1, 2]),
    "polysub": ("polysub([1, 1], [1, 1, 1])", [-1, 0, 0]),
    "polytrim": ("polytrim([1e-16, 0, 2, 1])", [2, 1]),
    "polyval": ("polyval([1, 0, -1], 3)", 8),
    "polyder": ("polyder([1, 1, 1, 1], m=2)", [6, 2]),
    "polyint": ("polyint([3, 2], k=5)", [1.5, 2, 5]),
    "poly": ("poly([1, 2])", [1, -3, 2]),
    "roots": ("roots([1, -3, 2])",
              lambda v: np.allclose(np.sort(v), [1, 2])),
    "convolve": ("convolve([1, 2], [1, 3])", [1, 5, 6]),
    "sat": ("[sat(3.0, 1), sat(-3.0, 1), sat(0.5, 1), sat(0.0, 1)]",
            [1.0, -1.0, 0.5, 0.0]),
    "deg2rad": ("deg2rad(180)", math.pi),
    "rad2deg": ("rad2deg(pi)", 180.0),
    "float": ("float(3)", 3.0),
    "int": ("int(-2.7)", -2),
    "ss2tf": ("ss2tf([[0, 1], [-2, -3]], [[0], [1]], [[1, 0]], 0)",
              lambda v: (np.allclose(v[0], [0, 0, 1])
                         and np.allclose(v[1], [1, 3, 2]))),
}


def test_every_function_has_a_sample():
    assert set(SAMPLES) == set(FUNCTIONS)


def test_every_function_is_documented():
    assert set(FUNCTION_DOCS) == set(FUNCTIONS) == set(FUNCTION_SIGNATURES)
    for name, doc in FUNCTION_DOCS.items():
        assert doc and "\n" not in doc
        assert FUNCTION_SIGNATURES[name].startswith(name + "(")


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_function_sample(name):
    source, expected = SAMPLES[name]
    assert name in source
    value = evaluate(source, {"A2": np.array(A2)})
    if callable(expected):
        assert expected(value), value
    else:
        np.testing.assert_allclose(np.asarray(value, dtype=float),
                                   np.asarray(expected, dtype=float),
                                   atol=1e-12)


def test_tables_are_read_only():
    with pytest.raises(TypeError):
        FUNCTIONS["system"] = os.system
    with pytest.raises(TypeError):
        CONSTANTS["pi"] = 3


def test_wrong_argument_count_refused():
    refused("sin(1, 2)", "wrong number of arguments for sin\\(x\\)")
    refused("hypot(1)", "wrong number of arguments")
    refused("sum(x, foo=1)", "no keyword argument 'foo'", x=[1])
    refused("sin(x, out=x)", "no keyword argument 'out'", x=np.ones(2))
    refused("linspace(start=0, stop=1)", "wrong number of arguments")
    refused("round(1, 2, decimals=3)", "two values for 'decimals'")
    refused("round(1, 2, 3)", "wrong number of arguments")
    refused("eye(2, 3, m=4)", "two values for 'm'")
    refused("max(1, 2, axis=0)", "'axis' applies only")


def test_ufunc_out_argument_cannot_mutate_env():
    x = np.ones(2)
    with pytest.raises(ExpressionError):
        evaluate("sin(1.0, x)", {"x": x})
    np.testing.assert_array_equal(x, [1.0, 1.0])


def test_min_max_elementwise_and_reduction():
    np.testing.assert_array_equal(
        ev("min(array([1, 5]), array([3, 2]), 4)"), [1.0, 2.0])
    assert ev("max(x)", x=np.array([1.0, 7.0, 3.0])) == 7.0
    assert math.isnan(ev("min(nan, 1.0)"))


def test_sat_elementwise():
    x = np.array([-3.0, -0.5, 0.0, 0.5, 3.0])
    np.testing.assert_array_equal(ev("sat(x, 1)", x=x),
                                  [-1.0, -0.5, 0.0, 0.5, 1.0])
    np.testing.assert_array_equal(ev("sat(x, a)", x=x, a=np.full(5, 2.0)),
                                  [-2.0, -0.5, 0.0, 0.5, 2.0])
    assert math.isnan(ev("sat(nan, 1.0)"))
    assert ev("sat(x, 2)", x=-5.0) == -2.0


def test_ss2tf_matches_scipy_4_states():
    A = np.array([[0.0, 1.0, 0.0, 0.0],
                  [-2.0, -0.5, 1.0, 0.0],
                  [0.0, 0.0, 0.0, 1.0],
                  [1.0, 0.0, -3.0, -0.2]])
    b = np.array([[0.0], [1.0], [0.0], [0.5]])
    c = np.array([[1.0, 0.0, 2.0, 0.0]])
    num_ref, den_ref = scipy.signal.ss2tf(A, b, c, np.zeros((1, 1)))
    num, den = evaluate("ss2tf(A, b, c, 0)", {"A": A, "b": b, "c": c})
    assert num.ndim == 1 and den.ndim == 1
    np.testing.assert_allclose(num, num_ref[0], atol=1e-12)
    np.testing.assert_allclose(den, den_ref, atol=1e-12)
    # Flat b and c, and indexing the result tuple.
    den2 = evaluate("ss2tf(A, b, c, 0)[1]",
                    {"A": A, "b": b.ravel().tolist(), "c": c.ravel()})
    np.testing.assert_allclose(den2, den_ref, atol=1e-12)
    num3 = evaluate("ss2tf(A, [0, 1, 0, 0.5], [1, 0, 2, 0], 0)[0]",
                    {"A": A})
    np.testing.assert_allclose(num3, num_ref[0], atol=1e-12)


def test_ss2tf_refuses_mimo():
    refused("ss2tf(eye(2), eye(2), eye(2), zeros((2, 2)))", "single-input")


def test_polymul_polyadd():
    num1, num2 = [1.0, 2.0], [1.0, 0.0, 3.0]
    np.testing.assert_array_equal(ev("polymul(num1, num2)", num1=num1,
                                     num2=num2), np.polymul(num1, num2))
    np.testing.assert_array_equal(ev("polyadd(num1, num2)", num1=num1,
                                     num2=num2), np.polyadd(num1, num2))
    np.testing.assert_array_equal(
        ev("polyadd(polymul([1, 1], [1, 1]), [-1])"), [1.0, 2.0, 0.0])


def test_importing_expr_does_not_import_scipy():
    import subprocess
    import sys
    code = ("import sys, blocksim.expr; "
            "print('scipy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True,
                         text=True, check=True,
                         cwd=os.path.dirname(os.path.dirname(__file__)))
    assert out.stdout.strip() == "False"


# --- refusals -----------------------------------------------------------------

def test_import_injection_refused_and_not_executed(tmp_path):
    target = tmp_path / "pwned"
    for source in [f"__import__('os').system('touch {target}')",
                   f"__import__(x).system(y)"]:
        refused(source, "not allowed|whitelisted", x="os",
                y=f"touch {target}")
    assert not target.exists()


INJECTIONS = [
    "__import__('os').system('touch /tmp/x')",
    "().__class__.__bases__[0].__subclasses__()",
    "open('/etc/passwd')",
    "eval('1')",
    "exec('1')",
    "getattr(x, 'y')",
    "lambda: 1",
    "[x for x in range(3)]",
    "(x for x in y)",
    "{'a': 1}",
    "{1}",
    "f'{x}'",
    "'abc'",
    "x.y",
    "_secret",
    "(a := 1)",
    "[].append(1)",
    "sin.__globals__",
    "zeros.__code__",
]


@pytest.mark.parametrize("source", INJECTIONS)
def test_injections_refused_before_anything_runs(source, monkeypatch):
    """Refused by compile_expr itself, so no part of it is ever evaluated."""
    calls = []
    monkeypatch.setattr(os, "system", lambda *a: calls.append(a))
    with pytest.raises(ExpressionError):
        compile_expr(source)
    assert calls == []


def test_import_call_refused_as_not_whitelisted():
    refused("__import__(x)", "whitelisted functions: '__import__'", x="os")


@pytest.mark.parametrize("source, match", [
    ("().__class__.__bases__[0].__subclasses__()", "attribute access"),
    ("open('/etc/passwd')", "whitelisted functions: 'open'"),
    ("open(p)", "whitelisted functions: 'open'"),
    ("eval('1')", "whitelisted functions: 'eval'"),
    ("exec('1')", "whitelisted functions: 'exec'"),
    ("exec(s)", "whitelisted functions: 'exec'"),
    ("getattr(x, 'y')", "whitelisted functions: 'getattr'"),
    ("getattr", "unknown name 'getattr'"),
    ("lambda: 1", "lambda"),
    ("[x for x in range(3)]", "comprehension"),
    ("[x for x in y]", "comprehension"),
    ("{x: 1 for x in y}", "comprehension"),
    ("(x for x in y)", "generator"),
    ("{'a': 1}", "dict"),
    ("{1}", "set"),
    ("f'{x}'", "f-string"),
    ("'abc'", "strings are not allowed"),
    ("b'abc'", "bytes"),
    ("1j", "complex"),
    ("x.y", "attribute access is not allowed: 'x.y'"),
    ("x.__class__", "attribute access"),
    ("_secret", "names starting with '_' are not allowed: '_secret'"),
    ("x[_i]", "names starting with '_'"),
    ("a := 1", "invalid syntax"),
    ("(a := 1)", "assignment expressions"),
    ("sum(*y)", "unpacking"),
    ("sum(**y)", "unpacking"),
    ("[*y]", "unpacking"),
    ("x is None", "operator 'is'"),
    ("1 in y", "operator 'in'"),
    ("1 << 3", "operator '<<'"),
    ("x | y", "operator '\\|'"),
    ("~x", "operator '~'"),
    ("await x", "await"),
    ("...", "'...'"),
    ("x(1)", "whitelisted functions: 'x'"),
    ("(sin)(1) + (sin if x else cos)(1)", "whitelisted functions, by name"),
    ("[sin][0](1)", "whitelisted functions, by name"),
    ("sum(x, _axis=0)", "keyword arguments starting with '_'"),
    ("import os", "invalid syntax"),
    ("x = 1", "invalid syntax"),
    ("1; 2", "invalid syntax"),
    ("", "empty expression"),
])
def test_refused_syntax(source, match):
    env = {"x": 1.0, "y": [1, 2], "p": "/etc/passwd", "s": "1", "a": 0}
    refused(source, match, **env)


@pytest.mark.parametrize("source, match", [
    ("9**9**9", "integer power too large"),
    ("10**100000", "integer power too large"),
    ("x**y", "integer power too large"),
    ("zeros(10**9)", "zeros\\(\\): result would have 1000000000 elements"),
    ("ones((100000, 100000))", "ones\\(\\): result would have"),
    ("eye(10**6)", "eye\\(\\): result would have"),
    ("full(n, 0)", "full\\(\\): result"),
    ("arange(0, 1e12)", "arange\\(\\): result"),
    ("arange(0, inf)", "finite"),
    ("linspace(0, 1, 10**7)", "linspace\\(\\): result"),
    ("diag(ones(10**5))", "diag\\(\\): result"),
    ("repeat([1], 10**9)", "repeat\\(\\): result"),
    ("tile([1, 2], (10**5, 10**5))", "tile\\(\\): result"),
    ("kron(ones(10**4), ones(10**4))", "kron\\(\\): result"),
    ("outer(ones(10**4), ones(10**4))", "outer\\(\\): result"),
    ("[0]*10**9", "list or tuple operand"),
    ("(0,)*10**9", "list or tuple operand"),
    ("ones((10**6, 1)) + ones((1, 10**6))", "operator '\\+': result"),
    ("ones((10**6, 1)) < ones((1, 10**6))", "operator '<': result"),
    ("ones((10**6, 1)) @ ones((1, 10**6))", "operator '@': result"),
    ("matmul(ones((10**6, 1)), ones((1, 10**6)))", "matmul\\(\\): result"),
    ("dot(ones((10**6, 1)), ones((1, 10**6)))", "dot\\(\\): result"),
    ("where(ones((10**6, 1)) > 0, ones((1, 10**6)), 0)", "where\\(\\)"),
    ("minimum(ones((10**6, 1)), ones((1, 10**6)))", "minimum\\(\\)"),
    ("hstack([ones(10**6), ones(10**6)])", "more than 1000000 elements"),
    ("convolve(ones(10**6), ones(10**6))", "convolve\\(\\): inputs too"),
    ("polymul(ones(10**6), ones(10**6))", "polymul\\(\\): inputs too"),
    ("roots(ones(10**5))", "roots\\(\\): result"),
    ("polyint([1], 10**9)", "polyint\\(\\)"),
    ("polyder(ones(10**5), 10**5)", "polyder\\(\\): inputs too"),
])
def test_size_limits(source, match):
    refused(source, match, x=9, y=10**6, n=(10**4, 10**4))


def test_live_elements_bounded():
    big = np.zeros(MAX_ELEMENTS)
    refused("array([x, x])", "a list would hold more than", x=big)
    refused("sum((x, x))", "a tuple would hold more than", x=big)
    refused("max(x, x, x, x, x)", "arguments of 'max' would hold", x=big)
    assert ev("sum(where(x > 0, x, x))", x=big) == 0.0
    assert ev("[x][0][0]", x=big) == 0.0


def test_constant_limit_refused_at_compile_time():
    start = time.perf_counter()
    with pytest.raises(ExpressionError, match="integer power too large"):
        compile_expr("1 + 9**9**9")
    with pytest.raises(ExpressionError, match="zeros"):
        compile_expr("zeros(10**9)")
    assert time.perf_counter() - start < 10.0   # a runaway guard, not a speed goal


def test_float_powers_overflow_to_inf():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        assert ev("9.0**9**9") == math.inf


def test_limits_allow_the_maximum():
    assert ev("sum(ones(n))", n=MAX_ELEMENTS) == MAX_ELEMENTS
    assert ev("sum(ones((1000, 1)) + ones((1, 1000)))") == 2 * MAX_ELEMENTS


def test_deep_nesting_refused_cleanly():
    for source in ["(" * 1000 + "1" + ")" * 1000,
                   "-" * 100_000 + "1",
                   "-" * 9_999 + "1",
                   "not " * 2_400 + "1",
                   "1" + "+1" * 4_999,
                   "[" * 150 + "]" * 150,
                   "x" + "[0]" * 3_000,
                   "a if b else " * 900 + "1",
                   "sin(" * 150 + "1" + ")" * 150]:
        msg = refused(source, None, x=1, a=1, b=1)
        assert "nested" in msg or "too long" in msg or "too large" in msg


def test_moderate_nesting_is_fine():
    depth = MAX_DEPTH // 2 - 2
    assert ev("(" * depth + "1" + "+1)" * depth) == depth + 1
    assert ev("1" + "+1" * (MAX_DEPTH - 5)) == MAX_DEPTH - 4


def test_huge_source_refused():
    refused("1+" * 6_000 + "1", "too long")
    refused("x" * 20_000, "too long")


def test_non_string_source_refused():
    with pytest.raises(ExpressionError, match="must be a string"):
        compile_expr(42)
    with pytest.raises(ExpressionError, match="must be a string"):
        evaluate(["x"], {})


def test_null_byte_refused():
    refused("1\x00", "null bytes|invalid")


def test_bound_names_are_folded_and_not_free():
    from blocksim.expr import compile_expr
    e = compile_expr("(1 + th) * u**3", names=["u"], bound={"th": 0.5})
    assert e.names == frozenset({"u"})
    assert e.evaluate({"u": 2.0}) == 12.0
    # names shadow bound values
    e = compile_expr("th + 1", names=["th"], bound={"th": 5.0})
    assert e.evaluate({"th": 1.0}) == 2.0
    with pytest.raises(ExpressionError, match="did you mean 'theta'"):
        compile_expr("thet + 1", names=["u"], bound={"theta": 1.0})


@pytest.mark.parametrize("src,indexed,scalar", [
    ("x[0] + 2*x[1]", True, False), ("x + 1", False, True), ("sin(x) * 2", False, True),
    ("x @ x", False, False), ("sum(x)", False, False), ("x[0:1]", False, False),
    ("[x, 1]", False, False), ("y + 1", False, False),
])
def test_variable_use_analysis(src, indexed, scalar):
    from blocksim.expr import compile_expr
    e = compile_expr(src, names=["x", "y"])
    assert e.indexed_only("x") is indexed
    assert e.scalar_safe("x") is scalar
