"""Compile a validated expression tree into a tree of Python closures.

Each node becomes a closure ``f(env) -> value``; constant scalar subtrees are
evaluated once, at compile time. Operators take a fast path for Python and
numpy scalars and fall back to checked evaluation (limits, numpy semantics
for division by zero and overflow) otherwise. Every failure becomes an
:class:`~blocksim.errors.ExpressionError` naming the operation and its column.
"""

from __future__ import annotations

import ast

import numpy as np

from ..errors import ExpressionError, did_you_mean
from .functions import CONSTANTS, FUNCTION_SIGNATURES, FUNCTIONS
from .limits import (FAST_TYPES, FLOAT_TYPES, INT_TYPES, MAX_ELEMENTS, SEQUENCE_TYPES,
                     Refusal, check_broadcast, check_int_pow, check_matmul, payload, short)
from .validate import BINARY_OPERATORS, COMPARISON_OPERATORS, UNARY_OPERATORS, refusal

__all__ = ["compile_tree", "failed", "index_part"]

_ndarray = np.ndarray


def _check_operands(sym, a, b):
    """Checks of the general (non-scalar) path of binary operators."""
    if a.__class__ in SEQUENCE_TYPES or b.__class__ in SEQUENCE_TYPES:
        raise Refusal(f"operator '{sym}' does not accept a list or tuple "
                       f"operand; use array(...) for elementwise arithmetic")
    if isinstance(a, np.ndarray) and isinstance(b, np.ndarray):
        if sym == "@":
            if a.size * b.size > MAX_ELEMENTS or not a.size or not b.size:
                check_matmul("operator '@'", a, b)
        elif a.shape != b.shape and a.size * b.size > MAX_ELEMENTS:
            # A broadcast result never has more elements than the product of
            # the operand sizes, so the exact check is needed only here.
            check_broadcast(f"operator '{sym}'", a, b)
    elif sym == "**" and a.__class__ in INT_TYPES and b.__class__ in INT_TYPES:
        check_int_pow(a, b)


def _np_scalar(value):
    """Python numbers as numpy scalars, for numpy division semantics."""
    cls = value.__class__
    if cls in INT_TYPES or cls is float:
        return np.float64(value)
    if cls is complex:
        return np.complex128(value)
    return value


def failed(what, at, exc):
    """The ExpressionError for ``exc`` raised by operation ``what``."""
    if isinstance(exc, Refusal):
        return ExpressionError(f"{exc}{at}")
    text = str(exc)
    if len(text) > 300:
        text = text[:297] + "..."
    return ExpressionError(f"{what} failed{at}: {type(exc).__name__}: {text}")


def _binary(sym, fn, at):
    """The function applying binary operator ``fn`` outside the fast path."""
    what = f"operator '{sym}'"

    def apply(a, b):
        try:
            _check_operands(sym, a, b)
            result = fn(a, b)
        except (ZeroDivisionError, OverflowError):
            # Python scalars: redo with numpy float64 semantics (inf / nan).
            try:
                return fn(_np_scalar(a), _np_scalar(b))
            except Exception as exc:
                raise failed(what, at, exc) from exc
        except Exception as exc:
            raise failed(what, at, exc) from exc
        if result.__class__ is complex and sym == "**" \
                and a.__class__ is not complex and b.__class__ is not complex:
            # (-8.0) ** 0.5: numpy gives nan where Python gives a complex.
            try:
                return fn(_np_scalar(a), _np_scalar(b))
            except Exception as exc:
                raise failed(what, at, exc) from exc
        return result
    return apply


def _make_binop(sym, fn, fa, fb, at):
    apply = _binary(sym, fn, at)
    fast = FLOAT_TYPES if sym == "**" else FAST_TYPES
    if sym == "@":
        def binop(env):
            return apply(fa(env), fb(env))
        return binop

    def binop(env):
        a = fa(env)
        b = fb(env)
        ca = a.__class__
        cb = b.__class__
        if ca in fast and cb in fast:
            try:
                result = fn(a, b)
            except Exception:
                return apply(a, b)  # redone there with the fallbacks
            if result.__class__ is complex:
                return apply(a, b)
            return result
        if ca is _ndarray:
            if cb in FAST_TYPES or (cb is _ndarray and a.shape == b.shape):
                try:
                    return fn(a, b)  # no broadcasting growth possible
                except Exception:
                    pass
        elif cb is _ndarray and ca in FAST_TYPES:
            try:
                return fn(a, b)
            except Exception:
                pass
        return apply(a, b)
    return binop


def _make_compare(pairs, fa):
    """Chained comparison ``a < b <= c`` with Python semantics."""
    if len(pairs) == 1:
        (sym, fn, fb, at), = pairs
        return _make_binop(sym, fn, fa, fb, at)
    appliers = [(_binary(sym, fn, at), fb, at) for sym, fn, fb, at in pairs]
    last = len(appliers) - 1

    def compare(env):
        left = fa(env)
        for i, (apply, fb, at) in enumerate(appliers):
            right = fb(env)
            result = apply(left, right)
            if i == last:
                return result
            try:
                if not result:
                    return result
            except Exception as exc:
                raise failed("chained comparison", at, exc) from exc
            left = right
    return compare


def _make_unary(sym, fn, fv, at):
    what = f"operator '{sym}'"

    def unary(env):
        v = fv(env)
        try:
            return fn(v)
        except Exception as exc:
            raise failed(what, at, exc) from exc
    return unary


def _make_boolop(is_and, funcs, at):
    what = "'and'" if is_and else "'or'"
    first, rest = funcs[0], funcs[1:]

    def boolop(env):
        value = first(env)
        for func in rest:
            try:
                truth = bool(value)
            except Exception as exc:
                raise failed(what, at, exc) from exc
            if truth is not is_and:
                return value
            value = func(env)
        return value
    return boolop


def _make_ifexp(ftest, fbody, felse, at):
    def ifexp(env):
        test = ftest(env)
        try:
            truth = bool(test)
        except Exception as exc:
            raise failed("condition of 'if'", at, exc) from exc
        return fbody(env) if truth else felse(env)
    return ifexp


def index_part(value):
    """Check one component of an index at run time; return it."""
    cls = value.__class__
    if cls is int:
        return value
    if cls is slice:
        return slice(*(None if p is None else _index_int(p)
                       for p in (value.start, value.stop, value.step)))
    return _index_int(value)


def _index_int(value):
    if isinstance(value, (bool, np.bool_)):
        raise Refusal(f"an index must be an integer, got {value!r}")
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)) and float(value).is_integer():
        return int(value)
    raise Refusal(f"an index must be an integer, got {short(value)}")


def _collect(funcs, env, what, at, limit=MAX_ELEMENTS):
    """Evaluate ``funcs`` in order, refusing once the values together hold
    more than ``limit`` elements (``[x, x, x, ...]`` with a big x).
    """
    out = []
    total = 0
    for f in funcs:
        v = f(env)
        if v.__class__ in FAST_TYPES:
            total += 1
        else:
            total += payload(v)
        if total > limit:
            raise ExpressionError(
                f"{what} would hold more than {limit} elements in "
                f"total{at}")
        out.append(v)
    return out


#: Elements all arguments of one call may hold together: a few full-size
#: arrays (``where(c, a, b)``), not hundreds (``max(x, x, x, ...)``).
_ARGS_LIMIT = 4 * MAX_ELEMENTS


def _make_call(name, func, fargs, fkwargs, at):
    what = f"call to '{name}'"
    args_what = f"the arguments of '{name}'"
    if fkwargs:
        keys = tuple(fkwargs)
        fvals = tuple(fkwargs.values())

        def call(env):
            args = _collect(fargs, env, args_what, at, _ARGS_LIMIT)
            kwargs = {k: f(env) for k, f in zip(keys, fvals)}
            try:
                return func(*args, **kwargs)
            except Exception as exc:
                raise failed(what, at, exc) from exc
    elif len(fargs) == 1:
        f0, = fargs

        def call(env):
            a = f0(env)
            try:
                return func(a)
            except Exception as exc:
                raise failed(what, at, exc) from exc
    elif len(fargs) == 2:
        f0, f1 = fargs

        def call(env):
            a = f0(env)
            b = f1(env)
            try:
                return func(a, b)
            except Exception as exc:
                raise failed(what, at, exc) from exc
    else:
        def call(env):
            args = _collect(fargs, env, args_what, at, _ARGS_LIMIT)
            try:
                return func(*args)
            except Exception as exc:
                raise failed(what, at, exc) from exc
    return call


def _is_scalar_value(value):
    return value is None or value.__class__ in (int, float, bool) \
        or isinstance(value, np.generic)


def _constant(value):
    def const(env):
        return value
    const.value = value
    return const


class _Compiler:
    """Turns a validated AST into closures ``f(env) -> value``.

    Each ``_compile_*`` method returns ``(func, is_constant)``. Constant
    subtrees with a scalar value are folded into one constant closure.
    """

    def __init__(self, src, names, bound):
        self.src = src
        self.names = names
        self.bound = bound
        self.free = set()

    def compile(self, node):
        method = getattr(self, "_compile_" + type(node).__name__)
        return method(node)

    def _fold(self, func, parts):
        """Fold ``func`` into a constant when all ``parts`` are constant."""
        if all(is_const for _, is_const in parts):
            value = func({})
            if _is_scalar_value(value):
                return _constant(value), True
        return func, False

    def _compile_Constant(self, node):
        return _constant(node.value), True

    def _compile_Name(self, node):
        name = node.id
        names = self.names
        if names is not None and name in names:
            pass
        elif name in self.bound:
            return _constant(self.bound[name]), True
        elif name in CONSTANTS:
            return _constant(CONSTANTS[name]), True
        elif name in FUNCTIONS:
            raise refusal(self.src, node,
                          f"function '{name}' can only be called, as "
                          f"{FUNCTION_SIGNATURES[name]}")
        elif names is not None:
            raise refusal(self.src, node, f"unknown name '{name}'", did_you_mean(
                name, sorted(set(names) | set(self.bound) | set(CONSTANTS) | set(FUNCTIONS)),
                n=3))
        self.free.add(name)
        at = self.src.at(node)

        def variable(env):
            try:
                return env[name]
            except KeyError:
                raise ExpressionError(
                    f"variable '{name}' is not defined{at}") from None
        return variable, False

    def _compile_BinOp(self, node):
        left = self.compile(node.left)
        right = self.compile(node.right)
        sym, fn = BINARY_OPERATORS[type(node.op)]
        func = _make_binop(sym, fn, left[0], right[0], self.src.at(node))
        return self._fold(func, (left, right))

    def _compile_UnaryOp(self, node):
        operand = self.compile(node.operand)
        sym, fn = UNARY_OPERATORS[type(node.op)]
        func = _make_unary(sym, fn, operand[0], self.src.at(node))
        return self._fold(func, (operand,))

    def _compile_Compare(self, node):
        left = self.compile(node.left)
        parts = [left]
        pairs = []
        for op, comparator in zip(node.ops, node.comparators):
            right = self.compile(comparator)
            parts.append(right)
            sym, fn = COMPARISON_OPERATORS[type(op)]
            pairs.append((sym, fn, right[0], self.src.at(comparator)))
        return self._fold(_make_compare(pairs, left[0]), parts)

    def _compile_BoolOp(self, node):
        parts = [self.compile(v) for v in node.values]
        func = _make_boolop(type(node.op) is ast.And, [f for f, _ in parts],
                            self.src.at(node))
        return self._fold(func, parts)

    def _compile_IfExp(self, node):
        parts = [self.compile(n) for n in (node.test, node.body, node.orelse)]
        func = _make_ifexp(*(f for f, _ in parts), self.src.at(node))
        return self._fold(func, parts)

    def _compile_List(self, node):
        funcs = [self.compile(e)[0] for e in node.elts]
        at = self.src.at(node)

        def make_list(env):
            return _collect(funcs, env, "a list", at)
        return make_list, False  # lists are mutable: never folded

    def _compile_Tuple(self, node):
        parts = [self.compile(e) for e in node.elts]
        funcs = [f for f, _ in parts]
        if all(c for _, c in parts):
            value = tuple(f.value for f in funcs)
            return _constant(value), True

        at = self.src.at(node)

        def make_tuple(env):
            return tuple(_collect(funcs, env, "a tuple", at))
        return make_tuple, False

    def _compile_Subscript(self, node):
        value = self.compile(node.value)[0]
        at = self.src.at(node)
        index, is_const = self._compile_index(node.slice)

        if is_const:
            idx = index

            def subscript(env):
                v = value(env)
                try:
                    return v[idx]
                except Exception as exc:
                    raise failed("indexing", at, exc) from exc
        else:
            def subscript(env):
                v = value(env)
                try:
                    return v[index(env)]
                except ExpressionError:
                    raise
                except Exception as exc:
                    raise failed("indexing", at, exc) from exc
        return subscript, False

    def _compile_index(self, node):
        """An index: ``(value, True)`` if constant, else ``(func, False)``."""
        if type(node) is ast.Tuple:
            parts = [self._compile_index_part(e) for e in node.elts]
        else:
            parts = [self._compile_index_part(node)]
        at = self.src.at(node)
        if all(c for _, c in parts):
            values = [v for v, _ in parts]
            try:
                values = [index_part(v) for v in values]
            except Refusal as exc:
                raise failed("indexing", at, exc) from None
            return (tuple(values) if type(node) is ast.Tuple
                    else values[0]), True
        funcs = [(v if c else None, None if c else v) for v, c in parts]
        single = type(node) is not ast.Tuple

        def index(env):
            try:
                out = [c if f is None else index_part(f(env))
                       for c, f in funcs]
            except Refusal as exc:
                raise failed("indexing", at, exc) from None
            return out[0] if single else tuple(out)
        return index, False

    def _compile_index_part(self, node):
        if type(node) is ast.Slice:
            bounds = [None if n is None else self.compile(n)
                      for n in (node.lower, node.upper, node.step)]
            if all(b is None or b[1] for b in bounds):
                return slice(*(None if b is None else b[0].value
                               for b in bounds)), True
            funcs = [None if b is None else b[0] for b in bounds]

            def make_slice(env):
                return slice(*(None if f is None else f(env) for f in funcs))
            return make_slice, False
        func, is_const = self.compile(node)
        if is_const:
            return func.value, True
        return func, False

    def _compile_Call(self, node):
        name = node.func.id
        args = [self.compile(a) for a in node.args]
        kwargs = {kw.arg: self.compile(kw.value) for kw in node.keywords}
        func = _make_call(name, FUNCTIONS[name], [f for f, _ in args],
                          {k: f for k, (f, _) in kwargs.items()},
                          self.src.at(node))
        parts = args + list(kwargs.values())
        # Fold only calls on scalar constants (not lists): cheap and pure.
        if all(c and _is_scalar_value(f.value) for f, c in parts):
            return self._fold(func, parts)
        return func, False


def compile_tree(tree, src, names=None, bound=None):
    """Compile a validated expression tree into one closure.

    Parameters
    ----------
    tree : ast.Expression
        A tree returned by :func:`blocksim.expr.validate.parse` (only its
        guarantees make the compilation safe).
    src : blocksim.expr.validate.Source
        The source the tree was parsed from (for columns in messages).
    names : frozenset of str, optional
        The variables that may appear; ``None`` allows any name that is not
        a constant (see :func:`blocksim.expr.compile_expr`).
    bound : mapping of str to value, optional
        Names whose values are substituted now.

    Returns
    -------
    func : callable
        ``func(env) -> value``, ``env`` a mapping of variable names to values.
    free : frozenset of str
        The free variables ``func`` looks up in ``env``.

    Raises
    ------
    ExpressionError
        An unknown name (with ``names``), a function used as a value, an
        invalid constant index, or a failed constant subexpression.
    """
    compiler = _Compiler(src, names, dict(bound or {}))
    func, _ = compiler.compile(tree.body)
    return func, frozenset(compiler.free)
