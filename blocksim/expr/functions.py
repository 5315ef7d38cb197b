"""The functions and constants that expressions may use.

Each whitelisted function is a numpy (or scipy) function, or a wrapper that
first checks its arguments against :mod:`~blocksim.expr.limits` so that no
call can allocate an oversized array. :data:`FUNCTIONS` maps a name to the
callable, :data:`FUNCTION_SIGNATURES` gives the call signature the validator
enforces (:data:`SIGNATURES` is its parsed form) and :data:`FUNCTION_DOCS`
the one-line description shown to users.
"""

from __future__ import annotations

import math
from types import MappingProxyType

import numpy as np

from .limits import (FAST_TYPES, FLOAT_TYPES, Refusal, check_broadcast, check_count,
                     check_matmul, check_work, short, size_of)

__all__ = ["CONSTANTS", "FUNCTIONS", "FUNCTION_DOCS", "FUNCTION_SIGNATURES", "ELEMENTWISE",
           "SIGNATURES", "Signature"]

#: Named constants. Read-only mapping ``name -> float``.
CONSTANTS = MappingProxyType({
    "pi": math.pi,
    "e": math.e,
    "inf": math.inf,
    "nan": math.nan,
})


def _as_int(value, what):
    """``value`` as a Python int; integral floats are accepted."""
    if isinstance(value, (bool, np.bool_)):
        raise Refusal(f"{what}: expected an integer, got {value!r}")
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)) and float(value).is_integer():
        return int(value)
    if isinstance(value, np.ndarray) and value.ndim == 0:
        return _as_int(value[()], what)
    raise Refusal(f"{what}: expected an integer, got {short(value)}")


def _dims(shape, what, allow_minus_one=False):
    """A shape argument (int or sequence of ints) as a tuple of ints."""
    if isinstance(shape, (list, tuple, np.ndarray)):
        if isinstance(shape, np.ndarray) and shape.ndim > 1:
            raise Refusal(f"{what}: a shape must be an integer or a flat "
                           f"list of integers")
        if len(shape) > 64:
            raise Refusal(f"{what}: too many dimensions ({len(shape)})")
        dims = tuple(_as_int(d, what) for d in shape)
    else:
        dims = (_as_int(shape, what),)
    for d in dims:
        if d < 0 and not (allow_minus_one and d == -1):
            raise Refusal(f"{what}: negative dimension {d}")
    return dims


def _floatify(a):
    if a.dtype.kind in "biu":
        return a.astype(float)
    return a


def _elementwise2(ufunc, name):
    def call(a, b):
        if a.__class__ not in FAST_TYPES or b.__class__ not in FAST_TYPES:
            check_broadcast(f"{name}()", a, b)
        return ufunc(a, b)
    call.__name__ = name
    return call


def _reduce_or_elementwise(reduce, ufunc, name):
    def call(x, *more, axis=None):
        if not more:
            return reduce(x, axis=axis)
        if axis is not None:
            raise Refusal(f"{name}(): 'axis' applies only to {name}(x)")
        check_broadcast(f"{name}()", x, *more)
        result = ufunc(x, more[0])
        for other in more[1:]:
            result = ufunc(result, other)
        return result
    call.__name__ = name
    return call


def _sat(x, a):
    if x.__class__ in FLOAT_TYPES and a.__class__ in FAST_TYPES:
        if x != x or a != a:
            return math.nan
        m = abs(x)
        if a < m:
            m = a
        return m if x > 0 else -m if x < 0 else 0.0 * m
    check_broadcast("sat()", x, a)
    return np.sign(x) * np.minimum(np.abs(x), a)


def _clip(x, lo, hi):
    check_broadcast("clip()", x, lo, hi)
    return np.clip(x, lo, hi)


def _where(cond, a, b):
    check_broadcast("where()", cond, a, b)
    return np.where(cond, a, b)


def _array(x):
    a = np.array(x)
    if a.dtype.kind not in "biufc":
        raise Refusal(f"array(): expected numbers, got elements of type "
                       f"{a.dtype}")
    return _floatify(a)


def _zeros(shape):
    dims = _dims(shape, "zeros()")
    check_count(math.prod(dims), "zeros()")
    return np.zeros(dims)


def _ones(shape):
    dims = _dims(shape, "ones()")
    check_count(math.prod(dims), "ones()")
    return np.ones(dims)


def _full(shape, value):
    dims = _dims(shape, "full()")
    check_count(math.prod(dims), "full()")
    return _floatify(np.full(dims, value))


def _eye(n, m=None):
    n = _as_int(n, "eye()")
    m = n if m is None else _as_int(m, "eye()")
    if n < 0 or m < 0:
        raise Refusal("eye(): negative dimension")
    check_count(n * m, "eye()")
    return np.eye(n, m)


def _diag(v, k=0):
    k = _as_int(k, "diag()")
    a = np.asarray(v)
    if a.ndim == 1:
        side = a.size + abs(k)
        check_count(side * side, "diag()")
    return np.diag(a, k)


def _arange(start, stop=None, step=None):
    if stop is None:
        start, stop = 0, start
    if step is None:
        step = 1
    try:
        lo, hi, st = float(start), float(stop), float(step)
    except (TypeError, ValueError):
        raise Refusal("arange(): start, stop and step must be numbers") \
            from None
    if st == 0:
        raise Refusal("arange(): step must not be zero")
    span = (hi - lo) / st
    if not math.isfinite(span):
        raise Refusal("arange(): start, stop and step must be finite")
    check_count(max(math.ceil(span), 0), "arange()")
    return np.arange(lo, hi, st)


def _linspace(start, stop, num=50):
    num = _as_int(num, "linspace()")
    if num < 0:
        raise Refusal("linspace(): num must not be negative")
    check_count(num * max(size_of(start), size_of(stop)), "linspace()")
    return np.linspace(start, stop, num)


def _joined_size(arrays, what):
    if isinstance(arrays, np.ndarray):
        return arrays.size
    if not isinstance(arrays, (list, tuple)):
        raise Refusal(f"{what}: expected a list of arrays, got "
                       f"{short(arrays)}")
    total = sum(size_of(a) for a in arrays)
    check_count(total, what)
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
            raise Refusal("repeat(): repeats must be integers")
        along = a.size if axis is None else a.shape[_as_int(axis, "repeat()")]
        rest = a.size // along if along else 0
        total = rest * int(np.maximum(r, 0).sum(dtype=object))
    check_count(total, "repeat()")
    return np.repeat(a, repeats, axis=axis)


def _tile(a, reps):
    reps_t = _dims(reps, "tile()")
    check_count(size_of(a) * math.prod(reps_t), "tile()")
    return np.tile(a, reps_t)


def _reshape(x, shape):
    return np.reshape(x, _dims(shape, "reshape()", allow_minus_one=True))


def _dot(a, b):
    check_matmul("dot()", a, b, dot=True)
    return np.dot(a, b)


def _matmul(a, b):
    check_matmul("matmul()", a, b)
    return np.matmul(a, b)


def _outer(a, b):
    check_count(size_of(a) * size_of(b), "outer()")
    return np.outer(a, b)


def _kron(a, b):
    check_count(size_of(a) * size_of(b), "kron()")
    return np.kron(a, b)


def _norm(x, ord=None, axis=None):
    return np.linalg.norm(x, ord=ord, axis=axis)


def _poly1d_arg(p, what):
    a = np.atleast_1d(np.asarray(p))
    if a.ndim != 1:
        raise Refusal(f"{what}: expected a 1-D coefficient array, got shape "
                       f"{a.shape}")
    return a


def _polymul(a, b):
    a, b = _poly1d_arg(a, "polymul()"), _poly1d_arg(b, "polymul()")
    check_work(a.size * b.size, "polymul()")
    check_count(a.size + b.size - 1, "polymul()")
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
    check_work(p.size * size_of(x), "polyval()")
    return np.polyval(p, x)


def _polyder(p, m=1):
    p = _floatify(_poly1d_arg(p, "polyder()"))
    m = _as_int(m, "polyder()")
    if m < 0:
        raise Refusal("polyder(): order m must not be negative")
    m = min(m, p.size)
    check_work(m * p.size, "polyder()")
    for _ in range(m):  # iterative: np.polyder recurses m levels deep
        p = np.polyder(p)
    return p


def _polyint(p, m=1, k=None):
    p = _floatify(_poly1d_arg(p, "polyint()"))
    m = _as_int(m, "polyint()")
    if m < 0:
        raise Refusal("polyint(): order m must not be negative")
    check_count(p.size + m, "polyint()")
    check_work(m * (p.size + m), "polyint()")
    if k is None:
        ks = np.zeros(m)
    else:
        ks = np.atleast_1d(np.asarray(k, dtype=float))
        if ks.size == 1 and m > 1:
            ks = np.full(m, ks[0])
        if ks.ndim != 1 or ks.size < m:
            raise Refusal("polyint(): k must be a scalar or have m values")
    for i in range(m):  # iterative: np.polyint recurses m levels deep
        p = np.polyint(p, 1, k=[ks[i]])
    return p


def _poly(seq):
    a = np.asarray(seq)
    if a.ndim == 1:
        check_work(a.size * a.size, "poly()")
    return np.poly(a)


def _roots(p):
    p = _poly1d_arg(p, "roots()")
    check_count(max(p.size - 1, 0) ** 2, "roots()")
    return np.roots(p)


def _convolve(a, b):
    a, b = _poly1d_arg(a, "convolve()"), _poly1d_arg(b, "convolve()")
    check_work(a.size * b.size, "convolve()")
    check_count(a.size + b.size - 1, "convolve()")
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
        raise Refusal(
            f"ss2tf(): only single-input single-output systems are supported "
            f"(B is {B.shape[0]}x{B.shape[1] if B.ndim == 2 else 1}, "
            f"C is {C.shape[0]}x{C.shape[1]}, D has {D.size} elements)")
    check_work(10 * n ** 3, "ss2tf()")  # eigenvalues of A and of A - B C
    num, den = signal.ss2tf(A, B, C, D)
    return np.atleast_1d(np.squeeze(num)), np.atleast_1d(den)


def _cubic(func, name):
    """``func`` of one or two matrices, refused when its O(m n min(m, n)) cost is too high."""
    def checked(A, *rest):
        shape = np.shape(A)
        if len(shape) >= 2:
            m, n = shape[-2], shape[-1]
            check_work(m * n * min(m, n), f"{name}()")
        return func(A, *rest)
    checked.__name__ = name
    checked.__doc__ = func.__doc__
    return checked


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
_fn("inv", _cubic(np.linalg.inv, "inv"), "A", "inverse of a square matrix")
_fn("det", _cubic(np.linalg.det, "det"), "A", "determinant of a square matrix")
_fn("solve", _cubic(np.linalg.solve, "solve"), "A, b", "solution x of A @ x = b")
_fn("pinv", _cubic(np.linalg.pinv, "pinv"), "A", "Moore-Penrose pseudo-inverse")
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


class Signature:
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
#: Functions that act elementwise on scalars (a width-1 array and its element
#: give the same value); see :meth:`blocksim.expr.Expr.scalar_safe`.
ELEMENTWISE = frozenset((
    "sin", "cos", "tan", "arcsin", "arccos", "arctan", "sinh", "cosh", "tanh", "exp",
    "log", "log10", "log2", "sqrt", "abs", "sign", "floor", "ceil", "deg2rad", "rad2deg",
    "arctan2", "hypot", "minimum", "maximum", "clip", "sat", "where", "float"))
#: One-line description of each function in :data:`FUNCTIONS`.
FUNCTION_DOCS = MappingProxyType({name: doc for name, _, _, doc in _TABLE})
#: Call signature of each function, e.g. ``"sum(x, axis=None)"``. Parameters
#: with a default may be given by keyword; the others only by position.
FUNCTION_SIGNATURES = MappingProxyType(
    {name: f"{name}({sig})" for name, _, sig, _ in _TABLE})
#: Parsed :data:`FUNCTION_SIGNATURES`: read-only mapping ``name -> Signature``.
SIGNATURES = MappingProxyType({name: Signature(sig) for name, _, sig, _ in _TABLE})
del _TABLE

