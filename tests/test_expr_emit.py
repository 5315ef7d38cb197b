"""blocksim.expr.emit: scalar expressions as Python source, against the evaluator.

1. Differential: for every emitted operator and function, the paper's block
   expressions and random expressions (hypothesis), the emitted source run by
   CPython in :func:`runtime_namespace` gives :meth:`Expr.evaluate`'s value
   on edge values (0, -0.0, +-inf, nan, negative bases, huge exponents):
   equal with the same sign of a zero, nan where nan, or within 1e-12
   relative (``math`` and numpy elementary functions may differ by an ulp).
2. The same under ``numba.njit``, many cases compiled in one function.
3. Hostile sources: everything the evaluator refuses is refused before any
   emission, also in a hand-made ``Expr``; no text of the source reaches the
   output; only runtime names and ``bind`` fragments do.
4. What is not a scalar raises :class:`NotEmittable`.
"""

from __future__ import annotations

import io
import itertools
import math
import tokenize
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from blocksim.errors import ExpressionError
from blocksim.expr import Expr, compile_expr
from blocksim.expr.emit import RUNTIME_NAMES, SUPPORTED_FUNCTIONS, NotEmittable, emit
from blocksim.expr.emit_runtime import runtime_namespace
from blocksim.expr.functions import ELEMENTWISE, FUNCTIONS

inf, nan = math.inf, math.nan

#: Edge values of every variable.
EDGE = [0.0, -0.0, 1.0, -1.0, 0.5, -2.5, 3.0, -8.0, 1e300, -1e300, 1e-310, inf, -inf, nan]
#: Values of a second variable: EDGE and exponents (odd/even integers, 1/3, huge).
SECOND = EDGE + [2.0, -3.0, 1.0 / 3.0, 401.0, -401.0, 710.0, 400.5]

PLAIN = runtime_namespace(False)
KEYWORDS = {"if", "else", "and", "or", "not", "True", "False"}


def by_name(name, index):
    return name if index is None else f"{name}[{index}]"


def agree(want, got):
    """Equal (zeros of the same sign), both nan, or within 1e-12 relative."""
    want = float(np.asarray(want, dtype=float))
    got = float(got)
    if want != want:
        return got != got
    if want == got:
        return want != 0 or math.copysign(1.0, want) == math.copysign(1.0, got)
    return abs(want - got) <= 1e-12 * max(abs(want), abs(got))


def function_of(code, params, jit=False):
    """``lambda *params: code`` in the runtime namespace (no file text involved)."""
    ns = runtime_namespace(jit)
    exec(f"def f({', '.join(params)}):\n    return {code}\n", ns)
    return ns["f"]


def assert_tokens_safe(code, fragments=()):
    """Only runtime names, keywords and names of the bind fragments; no strings."""
    allowed = RUNTIME_NAMES | KEYWORDS | set(fragments)
    for tok in tokenize.generate_tokens(io.StringIO(code).readline):
        assert tok.type != tokenize.STRING, code
        if tok.type == tokenize.NAME:
            assert tok.string in allowed, (tok.string, code)


def check_against_evaluator(source, names=("x", "y"), values=(EDGE, SECOND), bound=None,
                            numpy_names=()):
    """Emit ``source`` and compare with the evaluator on all value combinations."""
    checked = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        expr = compile_expr(source, names=names, bound=bound)
        code = emit(expr, by_name, numpy_names=numpy_names)
        assert_tokens_safe(code, names)
        f = function_of(code, names)
        for combo in itertools.product(*values):
            env = {n: (np.float64(v) if n in numpy_names else v) for n, v in zip(names, combo)}
            try:
                want = expr.evaluate(env)
            except ExpressionError:
                continue
            got = f(*combo)
            assert agree(want, got), (source, code, combo, want, got)
            checked += 1
    assert checked
    return code


# --- 1. differential ---------------------------------------------------------

OPERATORS = [
    "x + y", "x - y", "x * y", "x / y", "x // y", "x % y", "x ** y",
    "x ** 2", "x ** 3", "x ** -1", "x ** 0.5", "2 ** y", "(-8) ** y", "0 ** y", "(-0.0) ** y",
    "x / 0", "x // 0", "x % 0", "x / 2", "x // 2.5", "x % -3", "1 / x", "x / -0.0",
    "-x", "+x", "not x", "- -x", "-x ** 2", "(-x) ** 2", "x ** y ** 2", "x ** -y",
    "x < y", "x <= y", "x > y", "x >= y", "x == y", "x != y",
    "x < y < 2", "-1 <= x < y <= 3", "x == y == 0", "x != y > 0",
    "x and y", "x or y", "x and y or 0.5", "not (x or y)", "x > 0 and y", "y or x < 0",
    "x if y else -x", "x if x > y else y", "x if x > 0 else 0", "(x if y else 0) + 1",
    "1 if x else 2 if y else 3", "(x if y else 0) * 2.5",
    "x + (y > 0)", "x * (y > 0)", "(x > 0) - (x < 0)", "(x > 0) + (y > 0)", "-(x > y)",
    "+(x > y)", "(x > 0) * 3 - 1", "(x > 0) / (y > 0)", "(x > 0) ** -1", "(x > 0) ** 2",
    "((x > 0) + 1) ** 3", "(x > 0) // 2", "(x > 0) % 2", "(x > 0 or y) * 2 - 1",
    "(x or (y > 0)) + (y > 0)", "(x if y else 0) ** -1", "(x if y else 2) ** 3",
    "(x if y else 0) * (y > 0)", "(x if y else 0) * 3", "((x > 0) + (y > 0)) ** 0",
    "where(1, x, 2) + where(0, x, 2)",
    "x + True", "x * False", "True or x", "x or True or y", "0.0 or x or 0", "x and 0 and y",
    "pi * x + e", "inf * x", "nan + x", "x * 1e308 * 10", "2 * pi * x", "sqrt(2) * x",
    "x * 10 ** 15", "y if 1 else x",
]

FUNCTION_CALLS = [
    "sin(x)", "cos(x)", "tan(x)", "arcsin(x)", "arccos(x)", "arctan(x)", "sinh(x)", "cosh(x)",
    "tanh(x)", "exp(x)", "log(x)", "log10(x)", "log2(x)", "sqrt(x)", "abs(x)", "sign(x)",
    "floor(x)", "ceil(x)", "deg2rad(x)", "rad2deg(x)", "round(x)", "round(x, 0)",
    "round(x, 2)", "round(x, -1)", "round(x, decimals=3)", "round(x, 12)", "round(x, 400)",
    "round(x * 1000.5)", "arctan2(x, y)", "hypot(x, y)", "minimum(x, y)", "maximum(x, y)",
    "min(x, y)", "max(x, y, 0.5)", "min(x, -1, y)", "min(x)", "max(y)", "clip(x, y, 1)",
    "clip(x, -1, y)", "clip(x, 0, 1)", "sat(x, y)", "sat(x, 2)", "sat(x, True)",
    "sat(x, 0.5) * -3", "-sat(x, 2)", "where(x > y, x, 2.5)", "where(x, 1, 0)",
    "where(x > 0, 1, 0) - where(y > 0, 1, 0)", "where(x > 0, x, 0) ** 2", "float(x)",
    "float(x > y)", "float(sin(x) > 0) - 1", "sin(x) > 0", "sign((x > 0) - (y > 0))",
    "abs((x > 0) - (y > 0)) * 1.5", "minimum(x > 0, y > 0) + 1", "minimum(x > 0, 0.5)",
    "floor((x > 0) * 2) - ceil((y < 0) * 3)", "(x > 0) // y", "((x > 0) + 1) ** y",
    "where(x > 0, 1, y)", "exp(x) ** 2", "log(abs(x)) / log(2)",
    "sqrt(x) ** y", "hypot(x, 3)", "arctan2(1, x)",
]

NESTED = [
    "exp(-x**2/2) / sqrt(2*pi)",
    "log(1 + exp(-abs(x))) + maximum(x, 0)",
    "sat(2*(y - x), 1) + where(y > 1, -y, y)",
    "x if x < y < 2*x else (y if not x else x / y)",
    "((x + 1)**2 - (y - 1)**2) / ((x + y) or 1)",
    "clip(sin(x) * cos(y) + tanh(x - y), -0.5, 0.5) ** 3",
    "arctan2(sin(x), cos(y)) * rad2deg(1) // 1",
    "(x > 0 and y > 0) * hypot(x, y) - (x < 0 or y < 0) * 2",
]


@pytest.mark.parametrize("source", OPERATORS + FUNCTION_CALLS + NESTED)
def test_emitted_code_gives_the_evaluators_values(source):
    check_against_evaluator(source)


def test_every_scalar_function_is_covered_and_whitelisted():
    assert SUPPORTED_FUNCTIONS <= set(FUNCTIONS)
    assert ELEMENTWISE - {"where"} <= SUPPORTED_FUNCTIONS   # where: scalars only
    called = {s.split("(")[0] for s in FUNCTION_CALLS}
    assert SUPPORTED_FUNCTIONS <= called


def test_numpy_float64_variables():
    # The evaluator sees array elements as numpy float64: their comparisons are numpy
    # bools, whose arithmetic is numpy's (refused); the rest is the same.
    for source in ["(x > 0) + 1.5", "x / y + (x > y)", "x ** y", "where(x > y, x, y)",
                   "sat(x, y) - minimum(x, 2)", "(x > 0) * y"]:
        check_against_evaluator(source, numpy_names=("x", "y"))
    expr = compile_expr("(x > 0) - (y > 0)", names=["x", "y"])
    assert emit(expr, by_name) == "_rt_int(x > 0) - _rt_int(y > 0)"
    with pytest.raises(NotEmittable, match="numpy booleans"):
        emit(expr, by_name, numpy_names=["x"])


def test_paper_expressions():
    # Function: (1 + th)*u**3 with the constant th folded; u a width-1 input (a float).
    fn = compile_expr("(1 + th)*u**3", names=["u", "t"], bound={"th": 0.25})
    code = emit(fn, by_name)
    assert code == "1.25 * (u * u * u)"
    f = function_of(code, ["u"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for u in SECOND:
            assert agree(fn.evaluate({"u": u, "t": 0.0}), f(u))
    # NonlinearSystem: f = -x[0] - (1 + u[1])*x[0]**3 + u[0] + u[2]; x, u index-only
    # (passed as lists of floats), bound to locals here.
    ns = compile_expr("-x[0] - (1 + u[1])*x[0]**3 + u[0] + u[2]", names=["t", "x", "u"])
    assert ns.indexed_only("x") and ns.indexed_only("u")
    code = emit(ns, lambda name, index: f"{name}{index}")
    assert code == "-x0 - (1 + u1) * (x0 * x0 * x0) + u0 + u2"
    f = function_of(code, ["x0", "u0", "u1", "u2"])
    few = [0.0, -0.0, 1.5, -2.0, 1e103, 1e-110, inf, -inf, nan]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for x0, u0, u1, u2 in itertools.product(few, repeat=4):
            want = ns.evaluate({"t": 0.0, "x": [x0], "u": [u0, u1, u2]})
            assert agree(want, f(x0, u0, u1, u2)), (x0, u0, u1, u2)
    # The module docstring's example, with constants.
    ex = compile_expr("0.5*((2+th)*x + r + rd - d - dd)", names=["x", "r", "rd", "d", "dd"],
                      bound={"th": 1.0})
    assert emit(ex, by_name) == "0.5 * (3.0 * x + r + rd - d - dd)"


def test_cheap_operations_stay_inline():
    expr = compile_expr("x*y + x**2 - y/2 + (x < y)*1.5", names=["x", "y"])
    assert emit(expr, by_name) == "x * y + x * x - y / 2 + _rt_int(x < y) * 1.5"
    assert emit(compile_expr("x / y", names=["x", "y"]), by_name) == \
        "x / y if y else _rt_div0(x, y)"
    assert emit(compile_expr("x / (y + 1)", names=["x", "y"]), by_name) == \
        "_rt_div(x, y + 1)"


# Random expressions: the grammar of the evaluator, leaves from the edge values.
LEAVES = ["x", "y", "u[0]", "u[1]", "u[-1]", "0", "1", "2", "3", "-1", "0.5", "2.5", "-0.0",
          "pi", "e", "inf", "nan", "True", "False", "1e300"]
UNARY = ["sin", "cos", "tan", "arcsin", "arccos", "arctan", "sinh", "cosh", "tanh", "exp",
         "log", "log10", "log2", "sqrt", "abs", "sign", "floor", "ceil", "deg2rad",
         "rad2deg", "round", "float", "min", "max"]
BINARY = ["arctan2", "hypot", "minimum", "maximum", "min", "max", "sat"]


def _compound(children):
    binop = st.tuples(children, st.sampled_from(["+", "-", "*", "/", "//", "%", "**"]),
                      children).map(lambda t: f"({t[0]} {t[1]} {t[2]})")
    unop = st.tuples(st.sampled_from(["-", "+", "not "]), children).map(
        lambda t: f"({t[0]}{t[1]})")
    cmp = st.tuples(children, st.sampled_from(["<", "<=", ">", ">=", "==", "!="]), children,
                    st.sampled_from(["", " < 2", " >= y"])).map(
        lambda t: f"({t[0]} {t[1]} {t[2]}{t[3]})")
    boolop = st.tuples(children, st.sampled_from(["and", "or"]), children).map(
        lambda t: f"({t[0]} {t[1]} {t[2]})")
    ifexp = st.tuples(children, children, children).map(
        lambda t: f"({t[0]} if {t[1]} else {t[2]})")
    call1 = st.tuples(st.sampled_from(UNARY), children).map(lambda t: f"{t[0]}({t[1]})")
    call2 = st.tuples(st.sampled_from(BINARY), children, children).map(
        lambda t: f"{t[0]}({t[1]}, {t[2]})")
    call3 = st.tuples(st.sampled_from(["clip", "where"]), children, children, children).map(
        lambda t: f"{t[0]}({t[1]}, {t[2]}, {t[3]})")
    rounded = st.tuples(children, st.sampled_from(["1", "2", "-1"])).map(
        lambda t: f"round({t[0]}, {t[1]})")
    return st.one_of(binop, unop, cmp, boolop, ifexp, call1, call2, call3, rounded)


random_sources = st.recursive(st.sampled_from(LEAVES), _compound, max_leaves=12)
edge = st.sampled_from(EDGE)


@settings(max_examples=100, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(random_sources, st.lists(st.tuples(edge, edge, edge, edge), min_size=4, max_size=4))
def test_random_expressions_agree_with_the_evaluator(source, envs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # numpy's, from folded constants and evaluation
        try:
            expr = compile_expr(source, names=["x", "y", "u"])
            code = emit(expr, by_name)
        except (ExpressionError, NotEmittable):
            return
        assert_tokens_safe(code, ["x", "y", "u"])
        f = function_of(code, ["x", "y", "u"])
        for x, y, u0, u1 in envs:
            try:
                want = expr.evaluate({"x": x, "y": y, "u": [u0, u1]})
            except ExpressionError:
                continue
            got = f(x, y, [u0, u1])
            assert agree(want, got), (source, code, (x, y, u0, u1), want, got)


# --- 2. numba ----------------------------------------------------------------

NUMBA_CASES = [   # every runtime helper once, and the integer/boolean corners
    "x / y + x // y", "x % y", "x ** y", "x ** 2 + x ** -1 + x % 0", "(-8) ** y",
    "-x if x < y <= 2 else not (x and y or x)", "sin(x) + cos(y) + tan(x)",
    "arcsin(x) + arccos(y) + arctan(x)", "sinh(x) - cosh(y) + tanh(x)",
    "exp(x) * log(y) + log10(x) + log2(y) + sqrt(x)", "abs(x) * sign(y) + floor(x) - ceil(y)",
    "deg2rad(x) + round(y) + round(x, 2) - round(y, -1)", "arctan2(x, y) + hypot(x, y)",
    "minimum(x, y) - max(x, y, 0.5) + clip(x, y, 1)", "sat(x, y) + sat(y, 2)",
    "where(x > y, 1, 2.5) + float(x > y)", "(x > 0) - (x < 0) + sign((x > 0) - (y > 0))",
    "(x > 0) / (y > 0) + ((x > 0) + 1) ** 3 + (x > 0) // 2", "(x > 0 or y) * 2 - 1",
    "(x if y else 0) ** -1", "float(True or x)", "x * 1e308 * 10",
]
VECTOR_CASES = ["-x[0] - (1 + u[1])*x[0]**3 + u[0] + u[2]", "x[-1] * u[0] - x[1] / u[-2]"]


def test_numba_compiles_and_agrees():
    numba = pytest.importorskip("numba")
    scalar = [compile_expr(s, names=["x", "y"]) for s in NUMBA_CASES]
    vector = [compile_expr(s, names=["x", "u"]) for s in VECTOR_CASES]
    widths = {"x": 2, "u": 3}
    codes = [emit(e, by_name) for e in scalar]
    codes += [emit(e, lambda n, i: f"v{n}[{i}]", widths=widths) for e in vector]
    ns = runtime_namespace(jit=True)
    body = "".join(f"    out[{i}] = {c}\n" for i, c in enumerate(codes))
    exec(f"def f(x, y, vx, vu, out):\n{body}", ns)   # one compilation for all cases
    f = numba.njit(ns["f"])
    out = np.empty(len(codes))
    few = [0.0, -0.0, 1.0, -1.0, 0.5, -8.0, 3.0, 1e300, inf, -inf, nan, 1.0 / 3.0, 401.0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for x, y in itertools.product(few, repeat=2):
            vx, vu = np.array([x, y]), np.array([y, x, 0.5])
            f(x, y, vx, vu, out)
            for i, e in enumerate(scalar):
                try:
                    want = e.evaluate({"x": x, "y": y})
                except ExpressionError:
                    continue
                assert agree(want, out[i]), (NUMBA_CASES[i], codes[i], x, y, want, out[i])
            for j, e in enumerate(vector):
                want = e.evaluate({"x": vx.tolist(), "u": vu.tolist()})
                got = out[len(scalar) + j]
                assert agree(want, got), (VECTOR_CASES[j], x, y, want, got)


def test_runtime_namespaces():
    plain = runtime_namespace(False)
    assert set(plain) == RUNTIME_NAMES
    assert all(not hasattr(v, "py_func") for v in plain.values())
    numba = pytest.importorskip("numba")
    jit = runtime_namespace(True)
    assert set(jit) == RUNTIME_NAMES
    assert isinstance(jit["_rt_div"], numba.core.registry.CPUDispatcher)
    assert jit["_rt_sin"] is math.sin   # numba compiles math functions natively


def test_numba_is_imported_only_for_the_jit_namespace():
    # Statically: no module-level import of numba; the only one is in _jit_namespace.
    import ast

    import blocksim.expr.emit as emit_module
    import blocksim.expr.emit_runtime as runtime_module

    for module in (emit_module, runtime_module):
        with open(module.__file__) as f:
            tree = ast.parse(f.read())
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [a.name for a in node.names] + [getattr(node, "module", None) or ""]
                if any(n.split(".")[0] == "numba" for n in names):
                    owner = [f.name for f in ast.walk(tree) if isinstance(f, ast.FunctionDef)
                             and node in ast.walk(f)]
                    assert owner == ["_jit_namespace"], module.__name__


# --- 3. hostile sources --------------------------------------------------------

HOSTILE = [
    "__import__('os').system('touch /tmp/x')", "__import__(x)", "__import__",
    "().__class__.__bases__[0].__subclasses__()", "x.__class__", "sin.__globals__",
    "zeros.__code__", "x.real", "open('/etc/passwd')", "open(p)", "eval('1')", "exec(s)",
    "getattr(x, 'y')", "globals()", "lambda: 1", "(lambda: 1)()", "[x for x in range(3)]",
    "(x for x in y)", "{x: 1 for x in y}", "{'a': 1}", "{1}", "f'{x}'", "'abc'", "b'abc'",
    "1j", "_secret", "__builtins__", "x[_i]", "(a := 1)", "sum(*y)", "sum(**y)", "[*y]",
    "x is None", "1 in y", "1 << 3", "x | y", "~x", "await x", "...", "x(1)",
    "(sin if x else cos)(1)", "[sin][0](1)", "sum(x, _axis=0)", "import os", "x = 1", "1; 2", "",
    "1 +\n 2", "\uff4b", "\u212f", "sine(x)", "sin(1, 2)", "sin(x, out=x)", "x" * 20_000,
]


@pytest.mark.parametrize("source", HOSTILE)
def test_hostile_sources_are_refused_before_emission(source):
    with pytest.raises(ExpressionError):
        compile_expr(source)
    calls = []

    def bind(name, index):
        calls.append((name, index))
        return "x"

    # A hand-made Expr, as if compile_expr had been bypassed.
    for names in (frozenset(), frozenset({"x", "y", "p", "s", "a", "_secret", "__import__"})):
        with pytest.raises(ExpressionError):
            emit(Expr(source, names, None), bind)
    assert calls == []


def test_hand_made_expressions_resolve_names_as_the_compiler_does():
    with pytest.raises(ExpressionError, match="unknown name 'y'"):
        emit(Expr("x + y", frozenset({"x"}), None), by_name)
    with pytest.raises(ExpressionError, match="can only be called"):
        emit(Expr("sin + x", frozenset({"x"}), None), by_name)
    with pytest.raises(ExpressionError, match="must be a string"):
        emit(Expr(b"x", frozenset({"x"}), None), by_name)
    with pytest.raises(TypeError, match="expected an Expr"):
        emit("x + 1", by_name)
    # A huge constant power in a hand-made Expr meets the evaluator's limits.
    with pytest.raises(NotEmittable, match="integer power too large"):
        emit(Expr("x + 9**9**9", frozenset({"x"}), None), by_name)


def test_no_source_text_reaches_the_output():
    expr = compile_expr("x   +\t1.50  # __import__('os').system('rm -rf /')", names=["x"])
    assert emit(expr, by_name) == "x + 1.5"
    expr = compile_expr("0x10 * x + 1_000 + 1E3", names=["x"])   # literals re-formatted
    assert emit(expr, by_name) == "16 * x + 1000 + 1000.0"


class EvilFloat(float):
    def __repr__(self):
        return "__import__('os').system('echo pwned')"


def test_bound_values_are_formatted_from_exact_types_only():
    expr = Expr("k * x", frozenset({"x"}), None, bound={"k": EvilFloat(2.0)})
    with pytest.raises(NotEmittable, match="EvilFloat"):
        emit(expr, by_name)
    # Arithmetic on it gives a plain float: a literal written here.
    expr = Expr("(k + 0) * x", frozenset({"x"}), None, bound={"k": EvilFloat(2.0)})
    assert emit(expr, by_name) == "2.0 * x"


def test_bind_sees_only_the_variables():
    calls = []

    def bind(name, index):
        calls.append((name, index))
        return f"v_{name}" if index is None else f"v_{name}[{index}]"

    expr = compile_expr("sin(sin) + x[0] * x[-1] + x[1 + 1] + x[2.0] + pi + k",
                        names=["sin", "x"], bound={"k": 1.0})
    code = emit(expr, bind)
    assert calls == [("sin", None), ("x", 0), ("x", -1), ("x", 2), ("x", 2)]
    assert all(type(i) is int for _, i in calls[1:])
    assert code == ("_rt_sin(v_sin) + v_x[0] * (v_x[-1]) + v_x[2] + v_x[2] + "
                    "3.141592653589793 + 1.0")
    calls.clear()
    emit(expr, bind, widths={"x": 3})
    assert calls == [("sin", None), ("x", 0), ("x", 2), ("x", 2), ("x", 2)]
    with pytest.raises(TypeError, match="must return a str"):
        emit(expr, lambda name, index: 1)


def test_names_shadow_constants_as_in_the_compiler():
    shadow = compile_expr("e * x", names=["e", "x"])
    assert emit(shadow, by_name) == "e * x"               # a signal called e
    euler = compile_expr("e * x", names=["x"])
    assert emit(euler, by_name) == "2.718281828459045 * x"
    assert emit(compile_expr("pi * x", names=["x"], bound={"pi": 3.0}), by_name) == "3.0 * x"
    assert emit(compile_expr("k * x", names=["k", "x"], bound={"k": 2.0}), by_name) == "k * x"
    free = compile_expr("a * inf + nan")                  # names=None: constants stay
    assert emit(free, by_name) == "a * _rt_inf + _rt_nan"
    assert compile_expr("k", bound={"k": 2.0}).bound == {"k": 2.0}


# --- 4. not emittable ------------------------------------------------------------

@pytest.mark.parametrize("source, reason", [
    ("x[1:3]", "slices"),
    ("A[0, 1]", "multi-dimensional"),
    ("x[k]", "not a constant"),
    ("[x, y]", "a list is not a scalar"),
    ("(x, y)", "a tuple is not a scalar"),
    ("[x, y][0]", "only a variable can be indexed"),
    ("(x + y)[0]", "only a variable can be indexed"),
    ("array([x, y])", "array\\(\\) is not emitted"),
    ("dot(x, y)", "dot\\(\\) is not emitted"),
    ("sum(x)", "sum\\(\\) is not emitted"),
    ("int(x)", "int\\(\\) is not emitted"),
    ("x @ y", "matrix product"),
    ("K * x", "not a scalar"),
    ("where(K > 0, x, 0)", "not a scalar"),
    ("K[k]", "only a variable can be indexed"),
    ("min(x, axis=0)", "keyword arguments"),
    ("round(x, k)", "decimals that are not a constant"),
    ("round(x, 1.5)", "not an integer"),
    ("round(x > 0)", "round\\(\\) of an integer"),
    ("sin(x > 0)", "float16"),
    ("arctan2(x > 0, y > 0)", "float16"),
    ("sign(x > 0)", "boolean"),
    ("(sin(x) > 0) + (cos(x) > 0)", "numpy booleans"),
    ("-(sqrt(x) > 0)", "numpy boolean"),
    ("(x > 0) // (y > 0)", "integer '//'"),
    ("(x > 0) % (y > 0)", "integer '%'"),
    ("((x > 0) + 1) ** (y > 0)", "constant integer"),
    ("(abs(x) > 1) ** -1", "negative integer powers"),
    ("where(x > 0, x, 0) ** 0.5", "sqrt"),
    ("where(x > 0, x, 0) ** y", "sqrt"),
    ("where(x > 0, y if x else 1, 2)", "may be an int or a float"),
    ("-(x if y else 0)", "sign of a zero"),
    ("(x if y else 0) * -2", "sign of a zero"),
    ("(x if y else 0) // -2", "sign of a zero"),
    ("sat(x, 0)", "non-zero constant"),
    ("sat(x > 0, 1)", "not a float"),
    ("abs(x if y else 1)", "int or a float"),
    ("x * 2 ** 60", "2\\*\\*53"),
    ("((x > 0) * 2**30) * 2**30", "2\\*\\*53"),
    ("x + [1, 2][5]", "fails when evaluated"),
    ("x if y else None", "None"),
    ("sin(True) * x", "float16"),
])
def test_not_emittable(source, reason):
    expr = compile_expr(source, names=["x", "y", "A", "k"], bound={"K": np.array([1.0, 2.0])})
    with pytest.raises(NotEmittable, match=reason):
        emit(expr, by_name)


def test_bind_and_widths_decide_what_is_a_scalar():
    def bind(name, index):
        if name == "v" and index is None:
            raise NotEmittable("v is a vector of unknown width")
        return by_name(name, index)

    with pytest.raises(NotEmittable, match="unknown width"):
        emit(compile_expr("v + 1", names=["v"]), bind)
    assert emit(compile_expr("v[0] + 1", names=["v"]), bind) == "v[0] + 1"
    with pytest.raises(NotEmittable, match="out of range"):
        emit(compile_expr("v[3]", names=["v"]), bind, widths={"v": 3})
    with pytest.raises(NotEmittable, match="out of range"):
        emit(compile_expr("v[-4]", names=["v"]), bind, widths={"v": 3})
    assert emit(compile_expr("v[-3]", names=["v"]), bind, widths={"v": 3}) == "v[0]"


def test_deep_nesting_is_emitted_or_refused_cleanly():
    deep = "sin(" * 95 + "x" + ")" * 95
    code = emit(compile_expr(deep, names=["x"]), by_name)
    assert function_of(code, ["x"])(0.5) == pytest.approx(compile_expr(
        deep, names=["x"]).evaluate({"x": 0.5}), rel=1e-12)
    chained = "x" + " / (x + 1)" * 40
    code = emit(compile_expr(chained, names=["x"]), by_name)
    compile(code, "<test>", "eval")
