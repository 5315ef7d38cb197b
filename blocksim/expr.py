"""Safe evaluation of the expressions found in diagram files.

Diagram files hold expressions in two places: parameter values such as
``[1, 2*k]``, ``polymul(num1, num2)`` or ``ss2tf(A, b, c, 0)``, and block
expressions such as ``0.5*((2+th)*x + r + rd - d - dd)`` that the simulator
evaluates at every step. File content is never passed to :func:`eval` or
:func:`exec`. The source is parsed with :mod:`ast`, checked against a
whitelist, and turned once into a tree of Python closures;
:meth:`Expr.evaluate` only calls those closures.

Grammar
-------
Allowed:

* numbers: ``int`` and ``float`` literals; ``True``, ``False``, ``None``;
* names: free variables (looked up in the environment), the constants in
  :data:`CONSTANTS`; no name may start with ``_``;
* unary ``+ - not``; binary ``+ - * / // % ** @``; comparisons
  ``== != < <= > >=`` (chained, as in Python); ``and``, ``or``;
  ``a if c else b``;
* list and tuple literals (they stay Python lists and tuples; ``array()``
  converts);
* subscripts whose index is an integer, a slice of integers, or a tuple of
  those: ``u[0]``, ``x[1:3]``, ``A[0, 1]``, ``A[:, 0]``;
* calls, by bare name, to the functions in :data:`FUNCTIONS`, with positional
  arguments and the keyword arguments listed in :data:`FUNCTION_SIGNATURES`.

Everything else is refused with an :class:`~blocksim.errors.ExpressionError`
saying what was refused: attribute access, strings (and f-strings), complex
literals, dicts, sets, comprehensions, generator expressions, lambdas,
``*``/``**`` unpacking, ``:=``, ``await``, ``is``/``in``, bitwise operators,
and calls to anything that is not a whitelisted function.

Semantics
---------
* Arithmetic follows Python for Python numbers and numpy for arrays, except
  that a Python-scalar operation that would raise (``1/0``, ``0**-1``,
  ``1 % 0``, ``10.0**400``) is redone in numpy ``float64``, giving
  ``inf``/``nan`` (with numpy's usual ``RuntimeWarning``) instead of an error,
  and a negative float raised to a fractional power gives ``nan`` (numpy)
  rather than a Python complex. Expressions evaluated in the simulation loop
  therefore do not raise on such values; the simulator checks for non-finite
  signals itself. numpy floating-point warnings are left to numpy's error
  state (``numpy.errstate``); they are not turned into errors here.
* Operators do not accept list or tuple operands (``[0]*3`` would be list
  repetition in Python, elementwise in numpy; both readings are surprising),
  so ``[1, 2]*k`` is refused: write ``array([1, 2])*k``.
* ``and``, ``or``, ``not`` and ``a if c else b`` use Python truth values, so
  they need scalar conditions; use ``where(c, a, b)`` for arrays.
* Name resolution is fixed when the expression is compiled. With ``names``
  given, a name in ``names`` is a variable even if it is also a constant
  (a signal called ``e`` shadows Euler's number); otherwise constants are
  constants. A function name is only callable: ``sin`` alone is refused
  unless it is in ``names``.
* Operators and calls whose operands are all scalar constants (``2*pi``,
  ``sqrt(2)``, ``9**9**9``) are evaluated at compile time, and kept as a
  constant when the result is a scalar; errors in them are reported by
  :func:`compile_expr`.

Limits
------
Sizes are bounded so that a file cannot exhaust memory or hang the process:
the source length (:data:`MAX_SOURCE_LENGTH`), the number of syntax nodes
(:data:`MAX_NODES`), the nesting depth (:data:`MAX_DEPTH`), integer powers
(:data:`MAX_INT_BITS`), the number of elements of any array a function or a
broadcasting operator creates (:data:`MAX_ELEMENTS`, checked before
allocating), the elements held by one list or tuple literal or one argument
list (:data:`MAX_ELEMENTS` in total), and the work of convolution-like
functions (:data:`MAX_WORK`). The limits are per operation: values alive at
the same time along nested subexpressions (at most :data:`MAX_DEPTH` levels)
each stay within the element limit (the arguments of one call within four
times it), and the total CPU time of a long
expression made of many expensive calls is not bounded.

Examples
--------
>>> expr = compile_expr("0.5*((2+th)*x + r)", names=["th", "x", "r"])
>>> sorted(expr.names)
['r', 'th', 'x']
>>> float(expr.evaluate({"th": 1.0, "x": 2.0, "r": 4.0}))
5.0
>>> evaluate("polymul([1, 1], [1, 2])", {}).tolist()
[1.0, 3.0, 2.0]
"""

from __future__ import annotations

import ast
import difflib
import math
import operator
from collections.abc import Iterable, Mapping
from functools import lru_cache
from types import MappingProxyType
from typing import Any

import numpy as np

from blocksim.errors import ExpressionError

__all__ = [
    "Expr",
    "compile_expr",
    "evaluate",
    "FUNCTIONS",
    "FUNCTION_DOCS",
    "FUNCTION_SIGNATURES",
    "ELEMENTWISE",
    "CONSTANTS",
    "MAX_SOURCE_LENGTH",
    "MAX_NODES",
    "MAX_DEPTH",
    "MAX_ELEMENTS",
    "MAX_WORK",
    "MAX_INT_BITS",
]

#: Longest accepted source, in characters.
MAX_SOURCE_LENGTH = 10_000
#: Most syntax nodes (numbers, names, operators, calls...) in one expression.
MAX_NODES = 5_000
#: Deepest nesting of subexpressions.
MAX_DEPTH = 100
#: Most elements of an array created by a function or a broadcasting operator.
MAX_ELEMENTS = 1_000_000
#: Most multiply-adds of one convolution-like call (convolve, polymul, ...).
MAX_WORK = 100_000_000
#: Largest integer a ``**`` of two Python integers may produce, in bits.
MAX_INT_BITS = 4096

#: Named constants. Read-only mapping ``name -> float``.
CONSTANTS = MappingProxyType({
    "pi": math.pi,
    "e": math.e,
    "inf": math.inf,
    "nan": math.nan,
})


class _Refusal(Exception):
    """A limit or argument check failed inside an operator or function.

    Raised by the helpers below; the closure that called them turns it into
    an :class:`ExpressionError` carrying the column.
    """


_SEQ = frozenset({list, tuple})
#: Operand types of the fast path of arithmetic and comparisons.
_FAST = frozenset({float, int, bool, np.float64})
_FLOATS = frozenset({float, np.float64})
_INTS = frozenset({int, bool})
_ndarray = np.ndarray


# ---------------------------------------------------------------------------
# Checks shared by operators and functions
# ---------------------------------------------------------------------------

def _short(value, limit=40):
    """A short description of ``value`` for messages."""
    if isinstance(value, np.ndarray):
        return f"array of shape {value.shape}"
    if isinstance(value, (list, tuple)) and len(value) > 8:
        return f"{type(value).__name__} of length {len(value)}"
    if isinstance(value, int) and not isinstance(value, bool) \
            and value.bit_length() > 128:
        return f"<integer of {value.bit_length()} bits>"
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _check_count(count, what):
    if count > MAX_ELEMENTS:
        raise _Refusal(f"{what}: result would have {count} elements, "
                       f"more than the limit of {MAX_ELEMENTS}")


def _check_work(work, what):
    if work > MAX_WORK:
        raise _Refusal(f"{what}: inputs too large ({work} multiply-adds, "
                       f"limit {MAX_WORK})")


def _as_int(value, what):
    """``value`` as a Python int; integral floats are accepted."""
    if isinstance(value, (bool, np.bool_)):
        raise _Refusal(f"{what}: expected an integer, got {value!r}")
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)) and float(value).is_integer():
        return int(value)
    if isinstance(value, np.ndarray) and value.ndim == 0:
        return _as_int(value[()], what)
    raise _Refusal(f"{what}: expected an integer, got {_short(value)}")


def _dims(shape, what, allow_minus_one=False):
    """A shape argument (int or sequence of ints) as a tuple of ints."""
    if isinstance(shape, (list, tuple, np.ndarray)):
        if isinstance(shape, np.ndarray) and shape.ndim > 1:
            raise _Refusal(f"{what}: a shape must be an integer or a flat "
                           f"list of integers")
        if len(shape) > 64:
            raise _Refusal(f"{what}: too many dimensions ({len(shape)})")
        dims = tuple(_as_int(d, what) for d in shape)
    else:
        dims = (_as_int(shape, what),)
    for d in dims:
        if d < 0 and not (allow_minus_one and d == -1):
            raise _Refusal(f"{what}: negative dimension {d}")
    return dims


def _size(value):
    """Number of elements ``value`` would have as an array (an estimate for
    ragged lists; at least ``MAX_ELEMENTS + 1`` when over the limit)."""
    if isinstance(value, np.ndarray):
        return value.size
    if isinstance(value, (list, tuple)):
        return _payload(value)
    return 1


def _shape(value):
    if isinstance(value, np.ndarray):
        return value.shape
    return np.shape(value)


def _check_broadcast(what, *values):
    """Refuse when broadcasting ``values`` together makes a too-large array."""
    shapes = [_shape(v) for v in values]
    first = shapes[0]
    if all(s == first for s in shapes):
        return
    try:
        shape = np.broadcast_shapes(*shapes)
    except ValueError:
        return  # numpy raises the real error when the operation runs
    _check_count(math.prod(shape), what)


def _check_matmul(what, a, b, dot=False):
    """Refuse a matrix product whose result would be too large."""
    sa, sb = _shape(a), _shape(b)
    if not sa or not sb:
        if dot:
            _check_count(math.prod(sa) * math.prod(sb), what)
        return
    if dot:
        shape = sa[:-1] + (sb[:-2] + sb[-1:] if len(sb) > 1 else ())
    else:
        a2 = sa if len(sa) > 1 else (1,) + sa
        b2 = sb if len(sb) > 1 else sb + (1,)
        try:
            batch = np.broadcast_shapes(a2[:-2], b2[:-2])
        except ValueError:
            return
        shape = batch + (a2[-2], b2[-1])
    _check_count(math.prod(shape), what)


def _check_operands(sym, a, b):
    """Checks of the general (non-scalar) path of binary operators."""
    if a.__class__ in _SEQ or b.__class__ in _SEQ:
        raise _Refusal(f"operator '{sym}' does not accept a list or tuple "
                       f"operand; use array(...) for elementwise arithmetic")
    if isinstance(a, np.ndarray) and isinstance(b, np.ndarray):
        if sym == "@":
            if a.size * b.size > MAX_ELEMENTS or not a.size or not b.size:
                _check_matmul("operator '@'", a, b)
        elif a.shape != b.shape and a.size * b.size > MAX_ELEMENTS:
            # A broadcast result never has more elements than the product of
            # the operand sizes, so the exact check is needed only here.
            _check_broadcast(f"operator '{sym}'", a, b)
    elif sym == "**" and a.__class__ in _INTS and b.__class__ in _INTS:
        _check_int_pow(a, b)


def _check_int_pow(base, exp):
    if exp > 1 and abs(base) > 1:
        bits = exp * math.log2(abs(base))
        if bits > MAX_INT_BITS:
            raise _Refusal(
                f"integer power too large: {_short(base)} ** {_short(exp)} "
                f"would have about {bits:.3g} bits (limit {MAX_INT_BITS}); "
                f"use a float base for floating-point overflow to inf")


def _np_scalar(value):
    """Python numbers as numpy scalars, for numpy division semantics."""
    cls = value.__class__
    if cls in _INTS or cls is float:
        return np.float64(value)
    if cls is complex:
        return np.complex128(value)
    return value


# ---------------------------------------------------------------------------
# Whitelisted functions
# ---------------------------------------------------------------------------

def _floatify(a):
    if a.dtype.kind in "biu":
        return a.astype(float)
    return a


def _elementwise2(ufunc, name):
    def call(a, b):
        if a.__class__ not in _FAST or b.__class__ not in _FAST:
            _check_broadcast(f"{name}()", a, b)
        return ufunc(a, b)
    call.__name__ = name
    return call


def _reduce_or_elementwise(reduce, ufunc, name):
    def call(x, *more, axis=None):
        if not more:
            return reduce(x, axis=axis)
        if axis is not None:
            raise _Refusal(f"{name}(): 'axis' applies only to {name}(x)")
        _check_broadcast(f"{name}()", x, *more)
        result = ufunc(x, more[0])
        for other in more[1:]:
            result = ufunc(result, other)
        return result
    call.__name__ = name
    return call


def _sat(x, a):
    if x.__class__ in _FLOATS and a.__class__ in _FAST:
        if x != x or a != a:
            return math.nan
        m = abs(x)
        if a < m:
            m = a
        return m if x > 0 else -m if x < 0 else 0.0 * m
    _check_broadcast("sat()", x, a)
    return np.sign(x) * np.minimum(np.abs(x), a)


def _clip(x, lo, hi):
    _check_broadcast("clip()", x, lo, hi)
    return np.clip(x, lo, hi)


def _where(cond, a, b):
    _check_broadcast("where()", cond, a, b)
    return np.where(cond, a, b)


def _array(x):
    a = np.array(x)
    if a.dtype.kind not in "biufc":
        raise _Refusal(f"array(): expected numbers, got elements of type "
                       f"{a.dtype}")
    return _floatify(a)


def _zeros(shape):
    dims = _dims(shape, "zeros()")
    _check_count(math.prod(dims), "zeros()")
    return np.zeros(dims)


def _ones(shape):
    dims = _dims(shape, "ones()")
    _check_count(math.prod(dims), "ones()")
    return np.ones(dims)


def _full(shape, value):
    dims = _dims(shape, "full()")
    _check_count(math.prod(dims), "full()")
    return _floatify(np.full(dims, value))


def _eye(n, m=None):
    n = _as_int(n, "eye()")
    m = n if m is None else _as_int(m, "eye()")
    if n < 0 or m < 0:
        raise _Refusal("eye(): negative dimension")
    _check_count(n * m, "eye()")
    return np.eye(n, m)


def _diag(v, k=0):
    k = _as_int(k, "diag()")
    a = np.asarray(v)
    if a.ndim == 1:
        side = a.size + abs(k)
        _check_count(side * side, "diag()")
    return np.diag(a, k)


def _arange(start, stop=None, step=None):
    if stop is None:
        start, stop = 0, start
    if step is None:
        step = 1
    try:
        lo, hi, st = float(start), float(stop), float(step)
    except (TypeError, ValueError):
        raise _Refusal("arange(): start, stop and step must be numbers") \
            from None
    if st == 0:
        raise _Refusal("arange(): step must not be zero")
    span = (hi - lo) / st
    if not math.isfinite(span):
        raise _Refusal("arange(): start, stop and step must be finite")
    _check_count(max(math.ceil(span), 0), "arange()")
    return np.arange(lo, hi, st)


def _linspace(start, stop, num=50):
    num = _as_int(num, "linspace()")
    if num < 0:
        raise _Refusal("linspace(): num must not be negative")
    _check_count(num * max(_size(start), _size(stop)), "linspace()")
    return np.linspace(start, stop, num)


def _joined_size(arrays, what):
    if isinstance(arrays, np.ndarray):
        return arrays.size
    if not isinstance(arrays, (list, tuple)):
        raise _Refusal(f"{what}: expected a list of arrays, got "
                       f"{_short(arrays)}")
    total = sum(_size(a) for a in arrays)
    _check_count(total, what)
    return total


def _hstack(arrays):
    _joined_size(arrays, "hstack()")
    return np.hstack(arrays)


def _vstack(arrays):
    _joined_size(arrays, "vstack()")
    return np.vstack(arrays)


def _concatenate(arrays, axis=0):
    _joined_size(arrays, "concatenate()")
    return np.concatenate(arrays, axis=None if axis is None
                          else _as_int(axis, "concatenate()"))


def _repeat(a, repeats, axis=None):
    a = np.asarray(a)
    r = np.asarray(repeats)
    if r.ndim == 0 or r.size == 1:
        total = a.size * max(_as_int(r.reshape(-1)[0], "repeat()"), 0)
    else:
        if r.dtype.kind not in "iu":
            raise _Refusal("repeat(): repeats must be integers")
        along = a.size if axis is None else a.shape[_as_int(axis, "repeat()")]
        rest = a.size // along if along else 0
        total = rest * int(np.maximum(r, 0).sum(dtype=object))
    _check_count(total, "repeat()")
    return np.repeat(a, repeats, axis=axis)


def _tile(a, reps):
    reps_t = _dims(reps, "tile()")
    _check_count(_size(a) * math.prod(reps_t), "tile()")
    return np.tile(a, reps_t)


def _reshape(x, shape):
    return np.reshape(x, _dims(shape, "reshape()", allow_minus_one=True))


def _dot(a, b):
    _check_matmul("dot()", a, b, dot=True)
    return np.dot(a, b)


def _matmul(a, b):
    _check_matmul("matmul()", a, b)
    return np.matmul(a, b)


def _outer(a, b):
    _check_count(_size(a) * _size(b), "outer()")
    return np.outer(a, b)


def _kron(a, b):
    _check_count(_size(a) * _size(b), "kron()")
    return np.kron(a, b)


def _norm(x, ord=None, axis=None):
    return np.linalg.norm(x, ord=ord, axis=axis)


def _poly1d_arg(p, what):
    a = np.atleast_1d(np.asarray(p))
    if a.ndim != 1:
        raise _Refusal(f"{what}: expected a 1-D coefficient array, got shape "
                       f"{a.shape}")
    return a


def _polymul(a, b):
    a, b = _poly1d_arg(a, "polymul()"), _poly1d_arg(b, "polymul()")
    _check_work(a.size * b.size, "polymul()")
    _check_count(a.size + b.size - 1, "polymul()")
    return _floatify(np.polymul(a, b))


def _polyadd(a, b):
    return _floatify(np.polyadd(_poly1d_arg(a, "polyadd()"),
                                _poly1d_arg(b, "polyadd()")))


def _polytrim(p, tol):
    arr = _floatify(np.atleast_1d(np.asarray(_poly1d_arg(p, "polytrim()"), dtype=float)))
    big = np.max(np.abs(arr)) if arr.size else 0.0
    keep = np.flatnonzero(np.abs(arr) > float(tol) * big)
    return arr[keep[0]:] if keep.size else arr[-1:]


def _polysub(a, b):
    return _floatify(np.polysub(_poly1d_arg(a, "polysub()"),
                                _poly1d_arg(b, "polysub()")))


def _polyval(p, x):
    p = _poly1d_arg(p, "polyval()")
    _check_work(p.size * _size(x), "polyval()")
    return np.polyval(p, x)


def _polyder(p, m=1):
    p = _floatify(_poly1d_arg(p, "polyder()"))
    m = _as_int(m, "polyder()")
    if m < 0:
        raise _Refusal("polyder(): order m must not be negative")
    m = min(m, p.size)
    _check_work(m * p.size, "polyder()")
    for _ in range(m):  # iterative: np.polyder recurses m levels deep
        p = np.polyder(p)
    return p


def _polyint(p, m=1, k=None):
    p = _floatify(_poly1d_arg(p, "polyint()"))
    m = _as_int(m, "polyint()")
    if m < 0:
        raise _Refusal("polyint(): order m must not be negative")
    _check_count(p.size + m, "polyint()")
    _check_work(m * (p.size + m), "polyint()")
    if k is None:
        ks = np.zeros(m)
    else:
        ks = np.atleast_1d(np.asarray(k, dtype=float))
        if ks.size == 1 and m > 1:
            ks = np.full(m, ks[0])
        if ks.ndim != 1 or ks.size < m:
            raise _Refusal("polyint(): k must be a scalar or have m values")
    for i in range(m):  # iterative: np.polyint recurses m levels deep
        p = np.polyint(p, 1, k=[ks[i]])
    return p


def _poly(seq):
    a = np.asarray(seq)
    if a.ndim == 1:
        _check_work(a.size * a.size, "poly()")
    return np.poly(a)


def _roots(p):
    p = _poly1d_arg(p, "roots()")
    _check_count(max(p.size - 1, 0) ** 2, "roots()")
    return np.roots(p)


def _convolve(a, b):
    a, b = _poly1d_arg(a, "convolve()"), _poly1d_arg(b, "convolve()")
    _check_work(a.size * b.size, "convolve()")
    _check_count(a.size + b.size - 1, "convolve()")
    return np.convolve(a, b)


def _ss2tf(A, B, C, D):
    from scipy import signal  # lazy: importing this module must stay cheap

    A = np.atleast_2d(np.asarray(A, dtype=float))
    n = A.shape[0]
    B = np.asarray(B, dtype=float)
    C = np.asarray(C, dtype=float)
    if B.ndim <= 1:
        B = B.reshape(n, 1) if B.size == n else np.atleast_2d(B)
    if C.ndim <= 1:
        C = C.reshape(1, -1)
    D = np.atleast_2d(np.asarray(D, dtype=float))
    if B.ndim != 2 or B.shape[1] != 1 or C.shape[0] != 1 or D.size != 1:
        raise _Refusal(
            f"ss2tf(): only single-input single-output systems are supported "
            f"(B is {B.shape[0]}x{B.shape[1] if B.ndim == 2 else 1}, "
            f"C is {C.shape[0]}x{C.shape[1]}, D has {D.size} elements)")
    num, den = signal.ss2tf(A, B, C, D)
    return np.atleast_1d(np.squeeze(num)), np.atleast_1d(den)


_TABLE = []


def _fn(name, func, signature, doc):
    _TABLE.append((name, func, signature, doc))


# Elementwise functions of one array.
_fn("sin", np.sin, "x", "sine of x (radians), elementwise")
_fn("cos", np.cos, "x", "cosine of x (radians), elementwise")
_fn("tan", np.tan, "x", "tangent of x (radians), elementwise")
_fn("arcsin", np.arcsin, "x", "inverse sine, elementwise (nan outside [-1, 1])")
_fn("arccos", np.arccos, "x", "inverse cosine, elementwise (nan outside [-1, 1])")
_fn("arctan", np.arctan, "x", "inverse tangent, elementwise")
_fn("sinh", np.sinh, "x", "hyperbolic sine, elementwise")
_fn("cosh", np.cosh, "x", "hyperbolic cosine, elementwise")
_fn("tanh", np.tanh, "x", "hyperbolic tangent, elementwise")
_fn("exp", np.exp, "x", "exponential, elementwise")
_fn("log", np.log, "x", "natural logarithm, elementwise (-inf at 0, nan below)")
_fn("log10", np.log10, "x", "base-10 logarithm, elementwise")
_fn("log2", np.log2, "x", "base-2 logarithm, elementwise")
_fn("sqrt", np.sqrt, "x", "square root, elementwise (nan for negative x)")
_fn("abs", np.abs, "x", "absolute value, elementwise")
_fn("sign", np.sign, "x", "sign of x: -1, 0 or 1, elementwise")
_fn("floor", np.floor, "x", "largest integer <= x, as a float, elementwise")
_fn("ceil", np.ceil, "x", "smallest integer >= x, as a float, elementwise")
_fn("deg2rad", np.deg2rad, "x", "degrees to radians, elementwise")
_fn("rad2deg", np.rad2deg, "x", "radians to degrees, elementwise")
_fn("round", np.round, "x, decimals=0",
    "round to the given number of decimals, halves to even, elementwise")
# Elementwise functions of several arrays (broadcasting).
_fn("arctan2", _elementwise2(np.arctan2, "arctan2"), "y, x",
    "angle of the point (x, y) in radians, in [-pi, pi], elementwise")
_fn("hypot", _elementwise2(np.hypot, "hypot"), "x, y",
    "sqrt(x**2 + y**2) without overflow, elementwise")
_fn("minimum", _elementwise2(np.minimum, "minimum"), "a, b",
    "elementwise minimum (nan if either is nan)")
_fn("maximum", _elementwise2(np.maximum, "maximum"), "a, b",
    "elementwise maximum (nan if either is nan)")
_fn("min", _reduce_or_elementwise(np.min, np.minimum, "min"),
    "x, *more, axis=None",
    "min(x): smallest element (along axis); min(a, b, ...): elementwise "
    "minimum")
_fn("max", _reduce_or_elementwise(np.max, np.maximum, "max"),
    "x, *more, axis=None",
    "max(x): largest element (along axis); max(a, b, ...): elementwise "
    "maximum")
_fn("clip", _clip, "x, lo, hi", "x limited to [lo, hi], elementwise")
_fn("sat", _sat, "x, a",
    "saturation sign(x)*min(|x|, a), elementwise (a >= 0 is the limit)")
_fn("where", _where, "cond, a, b", "a where cond is true, else b, elementwise")
# Reductions.
_fn("sum", np.sum, "x, axis=None", "sum of the elements (along axis)")
_fn("prod", np.prod, "x, axis=None", "product of the elements (along axis)")
_fn("mean", np.mean, "x, axis=None", "mean of the elements (along axis)")
_fn("norm", _norm, "x, ord=None, axis=None",
    "vector or matrix norm (numpy.linalg.norm; default 2-norm / Frobenius)")
# Construction and shape.
_fn("array", _array, "x",
    "nested lists as a float64 (or complex) array")
_fn("zeros", _zeros, "shape", "float64 array of zeros; shape is n or (n, m, ...)")
_fn("ones", _ones, "shape", "float64 array of ones; shape is n or (n, m, ...)")
_fn("full", _full, "shape, value", "float64 array of the given shape filled with value")
_fn("eye", _eye, "n, m=None", "n-by-m (default n-by-n) identity matrix")
_fn("diag", _diag, "v, k=0",
    "matrix with v on diagonal k, or diagonal k of matrix v")
_fn("arange", _arange, "start, stop=None, step=None",
    "float64 values from start (default 0) up to but excluding stop; "
    "arange(n) is 0..n-1")
_fn("linspace", _linspace, "start, stop, num=50",
    "num evenly spaced values from start to stop inclusive")
_fn("hstack", _hstack, "arrays", "arrays of a list joined horizontally")
_fn("vstack", _vstack, "arrays", "arrays of a list stacked as rows")
_fn("concatenate", _concatenate, "arrays, axis=0",
    "arrays of a list joined along an existing axis")
_fn("repeat", _repeat, "a, repeats, axis=None",
    "each element of a repeated (flattened unless axis is given)")
_fn("tile", _tile, "a, reps", "a repeated reps times (per axis)")
_fn("reshape", _reshape, "x, shape", "x with a new shape (one entry may be -1)")
_fn("transpose", np.transpose, "x", "x with its axes reversed")
# Linear algebra.
_fn("dot", _dot, "a, b", "dot product (numpy.dot)")
_fn("matmul", _matmul, "a, b", "matrix product, same as a @ b")
_fn("outer", _outer, "a, b", "outer product of two vectors")
_fn("kron", _kron, "a, b", "Kronecker product")
_fn("inv", np.linalg.inv, "A", "inverse of a square matrix")
_fn("det", np.linalg.det, "A", "determinant of a square matrix")
_fn("solve", np.linalg.solve, "A, b", "solution x of A @ x = b")
_fn("pinv", np.linalg.pinv, "A", "Moore-Penrose pseudo-inverse")
# Polynomials (coefficients highest power first, as in numpy).
_fn("polymul", _polymul, "a, b", "product of two polynomials")
_fn("polyadd", _polyadd, "a, b", "sum of two polynomials")
_fn("polysub", _polysub, "a, b", "difference a - b of two polynomials")
_fn("polytrim", lambda p, tol=1e-10: _polytrim(p, tol), "p, tol=1e-10",
    "p without leading coefficients of magnitude <= tol * max|p| (round-off "
    "of ss2tf); keeps at least one coefficient")
_fn("polyval", _polyval, "p, x", "polynomial p evaluated at x, elementwise")
_fn("polyder", _polyder, "p, m=1", "m-th derivative of polynomial p")
_fn("polyint", _polyint, "p, m=1, k=None",
    "m-th antiderivative of p; k: integration constant(s), default 0")
_fn("poly", _poly, "r",
    "polynomial with roots r (or characteristic polynomial of a matrix)")
_fn("roots", _roots, "p", "roots of polynomial p (complex if needed)")
_fn("convolve", _convolve, "a, b", "full discrete convolution of two vectors")
# Conversions and control helpers.
_fn("float", float, "x", "x as a Python float")
_fn("int", int, "x", "x as a Python int, truncated toward zero")
_fn("ss2tf", _ss2tf, "A, B, C, D",
    "(num, den) 1-D arrays of the transfer function of a SISO state-space "
    "system (scipy.signal.ss2tf); B may be a flat list, C a flat list, "
    "D a scalar")


class _Signature:
    """Parsed form of a signature string such as ``"x, *more, axis=None"``.

    Parameters without a default are required and positional only; those
    with a default may also be passed by keyword; those after ``*name`` are
    keyword only.
    """

    __slots__ = ("text", "required", "max_positional", "keywords")

    def __init__(self, text):
        self.text = text
        self.required = 0
        self.keywords = {}  # name -> positional index, or None if kw-only
        positional = 0
        varargs = False
        for item in (p.strip() for p in text.split(",") if p.strip()):
            if item.startswith("*"):
                varargs = True
                continue
            name, eq, _ = item.partition("=")
            if eq:
                self.keywords[name] = None if varargs else positional
            elif varargs or self.keywords:
                raise ValueError(f"bad signature {text!r}")
            else:
                self.required += 1
            if not varargs:
                positional += 1
        self.max_positional = None if varargs else positional


#: Whitelisted functions: read-only mapping ``name -> callable``.
FUNCTIONS = MappingProxyType({name: func for name, func, _, _ in _TABLE})
#: One-line description of each function in :data:`FUNCTIONS`.
#: Functions that act elementwise on scalars (a width-1 array and its element
#: give the same value); see :meth:`Expr.scalar_safe`.
ELEMENTWISE = frozenset((
    "sin", "cos", "tan", "arcsin", "arccos", "arctan", "sinh", "cosh", "tanh", "exp",
    "log", "log10", "log2", "sqrt", "abs", "sign", "floor", "ceil", "deg2rad", "rad2deg",
    "arctan2", "hypot", "minimum", "maximum", "clip", "sat", "where", "float"))
FUNCTION_DOCS = MappingProxyType({name: doc for name, _, _, doc in _TABLE})
#: Call signature of each function, e.g. ``"sum(x, axis=None)"``. Parameters
#: with a default may be given by keyword; the others only by position.
FUNCTION_SIGNATURES = MappingProxyType(
    {name: f"{name}({sig})" for name, _, sig, _ in _TABLE})
_SIGNATURES = {name: _Signature(sig) for name, _, sig, _ in _TABLE}
del _TABLE


# ---------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------

_BINOPS = {
    ast.Add: ("+", operator.add),
    ast.Sub: ("-", operator.sub),
    ast.Mult: ("*", operator.mul),
    ast.Div: ("/", operator.truediv),
    ast.FloorDiv: ("//", operator.floordiv),
    ast.Mod: ("%", operator.mod),
    ast.Pow: ("**", operator.pow),
    ast.MatMult: ("@", operator.matmul),
}
_REFUSED_BINOPS = {
    ast.LShift: "<<", ast.RShift: ">>", ast.BitOr: "|", ast.BitXor: "^",
    ast.BitAnd: "&",
}
_UNARYOPS = {
    ast.UAdd: ("+", operator.pos),
    ast.USub: ("-", operator.neg),
    ast.Not: ("not", operator.not_),
}
_CMPOPS = {
    ast.Eq: ("==", operator.eq),
    ast.NotEq: ("!=", operator.ne),
    ast.Lt: ("<", operator.lt),
    ast.LtE: ("<=", operator.le),
    ast.Gt: (">", operator.gt),
    ast.GtE: (">=", operator.ge),
}
_REFUSED_CMPOPS = {ast.Is: "is", ast.IsNot: "is not", ast.In: "in",
                   ast.NotIn: "not in"}
_REFUSED_NODES = {
    ast.Attribute: "attribute access is not allowed",
    ast.Lambda: "lambda expressions are not allowed",
    ast.ListComp: "comprehensions are not allowed",
    ast.SetComp: "comprehensions are not allowed",
    ast.DictComp: "comprehensions are not allowed",
    ast.GeneratorExp: "generator expressions are not allowed",
    ast.JoinedStr: "f-strings are not allowed",
    ast.FormattedValue: "f-strings are not allowed",
    ast.Dict: "dict literals are not allowed",
    ast.Set: "set literals are not allowed",
    ast.Starred: "'*' unpacking is not allowed",
    ast.NamedExpr: "assignment expressions (':=') are not allowed",
    ast.Await: "'await' is not allowed",
    ast.Yield: "'yield' is not allowed",
    ast.YieldFrom: "'yield' is not allowed",
}


class _Source:
    """The stripped source and how to describe positions in it."""

    def __init__(self, source):
        text = source.lstrip()
        lead = source[:len(source) - len(text)]
        self.text = text.rstrip()
        self.multiline = "\n" in self.text
        self.line_shift = lead.count("\n")
        self.col_shift = len(lead) - (lead.rfind("\n") + 1)
        self._lines = self.text.split("\n")
        self._ascii = [line.isascii() for line in self._lines]

    def at(self, node):
        """`` at column N`` (1-based, in characters) for ``node``."""
        lineno = getattr(node, "lineno", None)
        col = getattr(node, "col_offset", None)
        if lineno is None or col is None:
            return ""
        if lineno <= len(self._lines) and not self._ascii[lineno - 1]:
            # ast offsets count UTF-8 bytes; report characters.
            line = self._lines[lineno - 1]
            col = len(line.encode("utf-8")[:col].decode("utf-8", "replace"))
        return self.position(lineno, col + 1)

    def position(self, lineno, column):
        if lineno == 1:
            column += self.col_shift
        if self.multiline or self.line_shift:
            return f" at line {lineno + self.line_shift}, column {column}"
        return f" at column {column}"

    def segment(self, node, limit=60):
        text = ast.get_source_segment(self.text, node) or "?"
        text = " ".join(text.split())
        return text if len(text) <= limit else text[:limit - 3] + "..."


def _refuse(src, node, message, hint=""):
    return ExpressionError(message + src.at(node) + hint)


def _suggest(word, candidates):
    matches = difflib.get_close_matches(word, sorted(candidates), n=3)
    if not matches:
        return ""
    quoted = [f"'{m}'" for m in matches]
    if len(quoted) == 1:
        return f"; did you mean {quoted[0]}?"
    return f"; did you mean {', '.join(quoted[:-1])} or {quoted[-1]}?"


def _check_name(src, node, name, what="names"):
    if name.startswith("_"):
        raise _refuse(src, node,
                      f"{what} starting with '_' are not allowed: '{name}'")


def _validate(tree, src):
    """Check every node of ``tree`` against the whitelist, iteratively."""
    stack = [(tree.body, 1)]
    count = 0
    while stack:
        node, depth = stack.pop()
        count += 1
        if count > MAX_NODES:
            raise ExpressionError(f"expression is too large (more than "
                                  f"{MAX_NODES} elements)")
        if depth > MAX_DEPTH:
            raise _refuse(src, node, f"expression is nested too deeply "
                                     f"(more than {MAX_DEPTH} levels)")
        kind = type(node)
        children = ()
        if kind is ast.Constant:
            value = node.value
            if isinstance(value, str):
                raise _refuse(src, node, f"strings are not allowed: "
                                         f"{src.segment(node)}")
            if isinstance(value, bytes):
                raise _refuse(src, node, f"bytes are not allowed: "
                                         f"{src.segment(node)}")
            if isinstance(value, complex):
                raise _refuse(src, node, f"complex literals are not allowed: "
                                         f"{src.segment(node)}")
            if value is Ellipsis:
                raise _refuse(src, node, "'...' is not allowed")
        elif kind is ast.Name:
            _check_name(src, node, node.id)
            if not isinstance(node.ctx, ast.Load):
                raise _refuse(src, node, "assignment is not allowed")
        elif kind is ast.BinOp:
            op = type(node.op)
            if op not in _BINOPS:
                sym = _REFUSED_BINOPS.get(op, op.__name__)
                raise _refuse(src, node, f"operator '{sym}' is not allowed")
            children = (node.left, node.right)
        elif kind is ast.UnaryOp:
            if type(node.op) not in _UNARYOPS:
                raise _refuse(src, node, "operator '~' is not allowed")
            children = (node.operand,)
        elif kind is ast.Compare:
            for op in node.ops:
                if type(op) not in _CMPOPS:
                    sym = _REFUSED_CMPOPS.get(type(op), type(op).__name__)
                    raise _refuse(src, node,
                                  f"operator '{sym}' is not allowed")
            children = (node.left, *node.comparators)
        elif kind is ast.BoolOp:
            children = tuple(node.values)
        elif kind is ast.IfExp:
            children = (node.test, node.body, node.orelse)
        elif kind is ast.List or kind is ast.Tuple:
            if not isinstance(node.ctx, ast.Load):
                raise _refuse(src, node, "assignment is not allowed")
            children = tuple(node.elts)
        elif kind is ast.Subscript:
            if not isinstance(node.ctx, ast.Load):
                raise _refuse(src, node, "assignment is not allowed")
            children = (node.value, node.slice)
        elif kind is ast.Slice:
            children = tuple(c for c in (node.lower, node.upper, node.step)
                             if c is not None)
        elif kind is ast.Call:
            children = _validate_call(node, src)
        elif kind is ast.Attribute:
            raise _refuse(src, node, f"attribute access is not allowed: "
                                     f"'{src.segment(node)}'")
        else:
            message = _REFUSED_NODES.get(kind,
                                         f"'{kind.__name__}' is not allowed")
            raise _refuse(src, node, message)
        stack.extend((child, depth + 1) for child in reversed(children))


def _validate_call(node, src):
    func = node.func
    if type(func) is ast.Attribute:
        raise _refuse(src, node, f"attribute access is not allowed: "
                                 f"'{src.segment(func)}'")
    if type(func) is not ast.Name:
        raise _refuse(src, node, f"calls are allowed only to whitelisted "
                                 f"functions, by name: "
                                 f"'{src.segment(func)}'")
    name = func.id
    if name not in FUNCTIONS:
        raise _refuse(src, node,
                      f"calls are allowed only to whitelisted functions: "
                      f"'{name}'", _suggest(name, FUNCTIONS))
    sig = _SIGNATURES[name]
    for arg in node.args:
        if type(arg) is ast.Starred:
            raise _refuse(src, arg, "'*' unpacking is not allowed")
    seen = set()
    for kw in node.keywords:
        if kw.arg is None:
            raise _refuse(src, kw, "'**' unpacking is not allowed")
        if kw.arg in seen:
            raise _refuse(src, kw, f"keyword argument '{kw.arg}' repeated")
        seen.add(kw.arg)
    npos = len(node.args)
    if npos < sig.required or (sig.max_positional is not None
                               and npos > sig.max_positional):
        raise _refuse(src, node,
                      f"wrong number of arguments for "
                      f"{FUNCTION_SIGNATURES[name]}: got {npos}")
    for kw in node.keywords:
        _check_name(src, kw, kw.arg, "keyword arguments")
        if kw.arg not in sig.keywords:
            raise _refuse(src, kw,
                          f"{name}() has no keyword argument '{kw.arg}' "
                          f"(signature: {FUNCTION_SIGNATURES[name]})")
        index = sig.keywords[kw.arg]
        if index is not None and index < npos:
            raise _refuse(src, kw, f"{name}() got two values for "
                                   f"'{kw.arg}'")
    return (*node.args, *(kw.value for kw in node.keywords))


# ---------------------------------------------------------------------------
# Compilation to closures
# ---------------------------------------------------------------------------

def _failed(what, at, exc):
    """The ExpressionError for ``exc`` raised by operation ``what``."""
    if isinstance(exc, _Refusal):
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
                raise _failed(what, at, exc) from exc
        except Exception as exc:
            raise _failed(what, at, exc) from exc
        if result.__class__ is complex and sym == "**" \
                and a.__class__ is not complex and b.__class__ is not complex:
            # (-8.0) ** 0.5: numpy gives nan where Python gives a complex.
            try:
                return fn(_np_scalar(a), _np_scalar(b))
            except Exception as exc:
                raise _failed(what, at, exc) from exc
        return result
    return apply


def _make_binop(sym, fn, fa, fb, at):
    apply = _binary(sym, fn, at)
    fast = _FLOATS if sym == "**" else _FAST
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
            if cb in _FAST or (cb is _ndarray and a.shape == b.shape):
                try:
                    return fn(a, b)  # no broadcasting growth possible
                except Exception:
                    pass
        elif cb is _ndarray and ca in _FAST:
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
                raise _failed("chained comparison", at, exc) from exc
            left = right
    return compare


def _make_unary(sym, fn, fv, at):
    what = f"operator '{sym}'"

    def unary(env):
        v = fv(env)
        try:
            return fn(v)
        except Exception as exc:
            raise _failed(what, at, exc) from exc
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
                raise _failed(what, at, exc) from exc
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
            raise _failed("condition of 'if'", at, exc) from exc
        return fbody(env) if truth else felse(env)
    return ifexp


def _index_part(value):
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
        raise _Refusal(f"an index must be an integer, got {value!r}")
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)) and float(value).is_integer():
        return int(value)
    raise _Refusal(f"an index must be an integer, got {_short(value)}")


def _payload(value):
    """Number of array elements held by ``value`` (nested lists included)."""
    total = 0
    stack = [value]
    while stack:
        v = stack.pop()
        if isinstance(v, np.ndarray):
            total += v.size
        elif isinstance(v, (list, tuple)):
            stack.extend(v)
            total += not v
        else:
            total += 1
        if total > MAX_ELEMENTS:
            break
    return total


def _collect(funcs, env, what, at, limit=MAX_ELEMENTS):
    """Evaluate ``funcs`` in order, refusing once the values together hold
    more than ``limit`` elements (``[x, x, x, ...]`` with a big x).
    """
    out = []
    total = 0
    for f in funcs:
        v = f(env)
        if v.__class__ in _FAST:
            total += 1
        else:
            total += _payload(v)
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
                raise _failed(what, at, exc) from exc
    elif len(fargs) == 1:
        f0, = fargs

        def call(env):
            a = f0(env)
            try:
                return func(a)
            except Exception as exc:
                raise _failed(what, at, exc) from exc
    elif len(fargs) == 2:
        f0, f1 = fargs

        def call(env):
            a = f0(env)
            b = f1(env)
            try:
                return func(a, b)
            except Exception as exc:
                raise _failed(what, at, exc) from exc
    else:
        def call(env):
            args = _collect(fargs, env, args_what, at, _ARGS_LIMIT)
            try:
                return func(*args)
            except Exception as exc:
                raise _failed(what, at, exc) from exc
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
            raise _refuse(self.src, node,
                          f"function '{name}' can only be called, as "
                          f"{FUNCTION_SIGNATURES[name]}")
        elif names is not None:
            raise _refuse(self.src, node, f"unknown name '{name}'", _suggest(
                name, set(names) | set(self.bound) | set(CONSTANTS) | set(FUNCTIONS)))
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
        sym, fn = _BINOPS[type(node.op)]
        func = _make_binop(sym, fn, left[0], right[0], self.src.at(node))
        return self._fold(func, (left, right))

    def _compile_UnaryOp(self, node):
        operand = self.compile(node.operand)
        sym, fn = _UNARYOPS[type(node.op)]
        func = _make_unary(sym, fn, operand[0], self.src.at(node))
        return self._fold(func, (operand,))

    def _compile_Compare(self, node):
        left = self.compile(node.left)
        parts = [left]
        pairs = []
        for op, comparator in zip(node.ops, node.comparators):
            right = self.compile(comparator)
            parts.append(right)
            sym, fn = _CMPOPS[type(op)]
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
                    raise _failed("indexing", at, exc) from exc
        else:
            def subscript(env):
                v = value(env)
                try:
                    return v[index(env)]
                except ExpressionError:
                    raise
                except Exception as exc:
                    raise _failed("indexing", at, exc) from exc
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
                values = [_index_part(v) for v in values]
            except _Refusal as exc:
                raise _failed("indexing", at, exc) from None
            return (tuple(values) if type(node) is ast.Tuple
                    else values[0]), True
        funcs = [(v if c else None, None if c else v) for v, c in parts]
        single = type(node) is not ast.Tuple

        def index(env):
            try:
                out = [c if f is None else _index_part(f(env))
                       for c, f in funcs]
            except _Refusal as exc:
                raise _failed("indexing", at, exc) from None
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


# ---------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------

class Expr:
    """A validated, compiled expression.

    Create with :func:`compile_expr`. Evaluating never parses again: the
    expression is a tree of closures built once.

    Attributes
    ----------
    source : str
        The expression text as given.
    names : frozenset of str
        The free variables it uses: names that :meth:`evaluate` looks up in
        its environment (not constants, not function names).
    """

    __slots__ = ("source", "names", "_func")

    def __init__(self, source, names, func):
        self.source = source
        self.names = names
        self._func = func

    def indexed_only(self, name):
        """Whether every use of variable ``name`` is ``name[k]``, ``k`` an integer literal.

        Such a variable may be passed as a list of Python floats, which
        evaluates about twice as fast as a small numpy array. ``False`` when
        ``name`` is not used at all.
        """
        tree = ast.parse(self.source.strip(), mode="eval")
        parents = {child: node for node in ast.walk(tree) for child in ast.iter_child_nodes(node)}
        uses = [n for n in ast.walk(tree) if isinstance(n, ast.Name) and n.id == name]
        for node in uses:
            sub = parents.get(node)
            if not (isinstance(sub, ast.Subscript) and sub.value is node):
                return False
            k = sub.slice
            if isinstance(k, ast.UnaryOp) and isinstance(k.op, (ast.USub, ast.UAdd)):
                k = k.operand
            if not (isinstance(k, ast.Constant) and type(k.value) is int):
                return False
        return bool(uses)

    def scalar_safe(self, name):
        """Whether a width-1 variable ``name`` may be passed as a Python float.

        True when ``name`` is used and never subscripted, and the expression
        is built only of arithmetic, comparisons, conditionals and the
        elementwise functions in :data:`ELEMENTWISE` (no ``@``, no array
        construction): its value is then the same for ``u`` and ``u[0]``.
        """
        tree = ast.parse(self.source.strip(), mode="eval")
        used = False
        for node in ast.walk(tree):
            if isinstance(node, ast.Name) and node.id == name:
                used = True
            elif isinstance(node, (ast.Subscript, ast.List, ast.Tuple)):
                return False
            elif isinstance(node, ast.BinOp) and isinstance(node.op, ast.MatMult):
                return False
            elif isinstance(node, ast.Call) and not (isinstance(node.func, ast.Name)
                                                     and node.func.id in ELEMENTWISE):
                return False
        return used

    def evaluate(self, env: Mapping[str, Any]) -> Any:
        """Evaluate the expression.

        Parameters
        ----------
        env : Mapping[str, Any]
            Values of the free variables (at least those in :attr:`names`).
            Values are numbers or numpy arrays; lists and tuples are accepted
            by functions and subscripts but not by operators.

        Returns
        -------
        Any
            A Python or numpy scalar, a numpy array, or a list or tuple for
            list and tuple literals (and functions returning tuples, such as
            ``ss2tf``).

        Raises
        ------
        ExpressionError
            A variable is missing from ``env``, or an operator, subscript or
            function failed or was refused; the message names the operation
            and its column.
        """
        try:
            return self._func(env)
        except ExpressionError:
            raise
        except Exception as exc:  # safety net: every known path wraps itself
            raise _failed("evaluation", "", exc) from exc

    def __repr__(self):
        return f"Expr({self.source!r})"


def compile_expr(source: str, *,
                 names: Iterable[str] | None = None,
                 bound: Mapping[str, Any] | None = None) -> Expr:
    """Parse, validate and compile an expression.

    Parameters
    ----------
    source : str
        The expression, in the restricted Python syntax described in the
        module documentation. Leading and trailing whitespace is ignored;
        a newline is allowed only inside brackets.
    names : iterable of str, optional
        The variables that may appear. When given, any other name that is
        not a constant raises an error with a did-you-mean suggestion, and
        these names shadow constants of the same name. When omitted, every
        name that is not a constant is a free variable.
    bound : mapping of str to number or array, optional
        Names with values fixed now (a block's constants): they are
        substituted at compile time, so constant subexpressions such as
        ``(1 + th)`` are folded. ``names`` shadow them.

    Returns
    -------
    Expr
        The compiled expression; ``Expr.names`` lists its free variables.

    Raises
    ------
    ExpressionError
        The source is not a string, is empty, too long, too deeply nested or
        too large; is not valid syntax; uses anything outside the whitelist;
        uses an unknown name (with ``names``); or a constant subexpression
        fails or exceeds a limit (e.g. ``9**9**9``). The message says what
        was refused and, where known, ``at column N`` (1-based, within the
        expression; ``at line L, column N`` for a multi-line source). Callers
        add the file location with ``err.located(...)``.
    """
    if not isinstance(source, str):
        raise ExpressionError(f"an expression must be a string, got "
                              f"{type(source).__name__}")
    if len(source) > MAX_SOURCE_LENGTH:
        raise ExpressionError(f"expression is too long ({len(source)} "
                              f"characters, limit {MAX_SOURCE_LENGTH})")
    src = _Source(source)
    if not src.text:
        raise ExpressionError("empty expression")
    try:
        tree = ast.parse(src.text, mode="eval")
    except SyntaxError as exc:
        message = exc.msg
        if "nested" in message or "too complex" in message:
            raise ExpressionError(f"expression is nested too deeply "
                                  f"({message})") from None
        where = "" if exc.lineno is None or exc.offset is None \
            else src.position(exc.lineno, exc.offset)
        hint = ""
        if src.multiline and "\n" in src.text:
            hint = " (a line break is allowed only inside brackets)"
        raise ExpressionError(f"invalid syntax{where}: {message}{hint}") \
            from None
    except (RecursionError, MemoryError):
        raise ExpressionError("expression is nested too deeply") from None
    except ValueError as exc:
        raise ExpressionError(f"invalid expression: {exc}") from None
    _validate(tree, src)
    if isinstance(names, str):
        raise TypeError("names must be an iterable of names, not a string")
    name_set = None if names is None else frozenset(names)
    compiler = _Compiler(src, name_set, dict(bound or {}))
    func, _ = compiler.compile(tree.body)
    return Expr(source, frozenset(compiler.free), func)


@lru_cache(maxsize=1024)
def _compile_cached(source, names):
    return compile_expr(source, names=names)


def evaluate(source: str, env: Mapping[str, Any]) -> Any:
    """Compile ``source`` with the keys of ``env`` as names and evaluate it.

    Same as ``compile_expr(source, names=env.keys()).evaluate(env)``; compiled
    expressions are cached by source and names.

    Parameters
    ----------
    source : str
        The expression.
    env : Mapping[str, Any]
        Values of the variables; its keys are the allowed names.

    Returns
    -------
    Any
        The value, as :meth:`Expr.evaluate` returns it.

    Raises
    ------
    ExpressionError
        As :func:`compile_expr` and :meth:`Expr.evaluate` raise it.
    """
    if not isinstance(source, str):
        compile_expr(source)  # raises the error for a non-string
    return _compile_cached(source, frozenset(env.keys())).evaluate(env)
