"""Run-time helpers of the code emitted by :mod:`blocksim.expr.emit`.

The emitted source refers to a fixed set of names, all starting with
``_rt_`` (:data:`RUNTIME_NAMES`); :func:`runtime_namespace` gives their
values, for plain CPython or for ``numba.njit``. Each helper gives the scalar
value the expression evaluator (:mod:`blocksim.expr.compiler`) gives: where a
Python scalar operation would raise (``1/0``, ``0.0**-1``, ``1 % 0``,
``10.0**400``, ``sqrt(-1)``, ``log(0)``, ``sin(inf)``) the evaluator gives the
numpy ``float64`` value (``inf``, ``-inf`` or ``nan``), and so do these.

Two variants exist where CPython and numba differ:

* plain CPython (``jit=False``): the ``math`` functions raise on domain and
  range errors, so the helpers catch those (``try`` costs nothing in CPython
  3.11 when nothing is raised) or test the one argument value that fails;
* numba (``jit=True``): numba's ``math`` functions and ``**`` on floats never
  raise (they give the C library's ``inf``/``nan``, which is what numpy
  gives), so those helpers are the ``math`` functions themselves; the others
  are plain functions compiled with ``numba.njit(inline="always")``.

Division, floor division and modulo by zero raise in both (numba's default
error model is Python's), so their helpers test the divisor first and are
shared. Every helper expects float (or, in CPython, int or bool) arguments;
the emitter converts pure integer operands where numba needs a float.
"""

from __future__ import annotations

import math

__all__ = ["runtime_namespace", "RUNTIME_NAMES"]

inf = math.inf
nan = math.nan
_TWO52 = 4503599627370496.0   # 2**52: floats at or above it are integers


# --- arithmetic -------------------------------------------------------------

def div0(a, b):
    """numpy's ``a / b`` for ``b == 0``: nan for ``a`` zero or nan, else inf signed."""
    if a != a or a == 0:
        return nan
    return math.copysign(inf, a) * math.copysign(1.0, b)


def div(a, b):
    """``a / b`` with numpy's values for a zero divisor."""
    if b:
        return a / b
    if a != a or a == 0:
        return nan
    return math.copysign(inf, a) * math.copysign(1.0, b)


def floordiv(a, b):
    """``a // b``; numpy's ``a // 0`` is ``a / 0`` (inf, -inf or nan)."""
    if b:
        return a // b
    if a != a or a == 0:
        return nan
    return math.copysign(inf, a) * math.copysign(1.0, b)


def mod(a, b):
    """``a % b``; numpy's ``a % 0`` is nan."""
    if b:
        return a % b
    return nan


def sq(a):
    """``a**2``: the one power that is exactly a product (and never raises)."""
    return a * a


def _odd_integer(b):
    return b == b and abs(b) < 9007199254740992.0 and math.fmod(b, 2.0) in (1.0, -1.0)


def pow_plain(a, b):
    """``a ** b`` with numpy's values where CPython raises or goes complex."""
    try:
        r = a ** b
    except (ZeroDivisionError, OverflowError):
        return _pow_failed(a, b)
    if r.__class__ is complex:           # negative base, fractional exponent
        return nan
    return r


def _pow_failed(a, b):
    """C ``pow`` (numpy's value) where CPython's ``a ** b`` raised."""
    if a == 0:                           # ZeroDivisionError: 0.0 ** negative
        return math.copysign(inf, a) if _odd_integer(b) else inf
    if a < 0 and math.isfinite(b) and b != math.floor(b):
        return nan                       # the complex power overflowed
    return -inf if a < 0 and _odd_integer(b) else inf   # overflow


def pow_jit(a, b):
    """``a ** b`` under numba: C ``pow`` (what numpy uses), which never raises."""
    return a ** b


# --- elementary functions, plain CPython -------------------------------------

def sin_plain(x):
    try:
        return math.sin(x)
    except ValueError:                   # +-inf
        return nan


def cos_plain(x):
    try:
        return math.cos(x)
    except ValueError:
        return nan


def tan_plain(x):
    try:
        return math.tan(x)
    except ValueError:
        return nan


def arcsin_plain(x):
    try:
        return math.asin(x)
    except ValueError:                   # |x| > 1
        return nan


def arccos_plain(x):
    try:
        return math.acos(x)
    except ValueError:
        return nan


def sinh_plain(x):
    try:
        return math.sinh(x)
    except OverflowError:
        return math.copysign(inf, x)


def cosh_plain(x):
    try:
        return math.cosh(x)
    except OverflowError:
        return inf


def exp_plain(x):
    try:
        return math.exp(x)
    except OverflowError:
        return inf


def log_plain(x):
    try:
        return math.log(x)
    except ValueError:                   # x <= 0
        return -inf if x == 0 else nan


def log10_plain(x):
    try:
        return math.log10(x)
    except ValueError:
        return -inf if x == 0 else nan


def log2_plain(x):
    try:
        return math.log2(x)
    except ValueError:
        return -inf if x == 0 else nan


def sqrt_plain(x):
    try:
        return math.sqrt(x)
    except ValueError:                   # x < 0 (sqrt(-0.0) is -0.0)
        return nan


# --- functions shared by both variants ----------------------------------------

def sign(x):
    """numpy's sign of a float: -1.0, 0.0 (also for -0.0) or 1.0; nan for nan."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    if x == 0.0:
        return 0.0
    return x


def isign(x):
    """numpy's sign of an integer: the int -1, 0 or 1."""
    return (x > 0) - (x < 0)


def floor(x):
    """numpy's floor: a float, the sign of a zero kept, inf and nan unchanged."""
    if -_TWO52 < x < _TWO52:
        r = float(math.floor(x))
        if r == 0.0:
            return math.copysign(r, x)
        return r
    return x


def ceil(x):
    """numpy's ceil: ``ceil(-0.5)`` is ``-0.0``."""
    if -_TWO52 < x < _TWO52:
        r = float(math.ceil(x))
        if r == 0.0:
            return math.copysign(r, x)
        return r
    return x


def rint(x):
    """Round half to even, as numpy's ``rint`` (``round(x)``): the sign of a zero kept."""
    a = abs(x)
    if a < _TWO52:
        # Adding 2**52 leaves no fraction bits: the sum is rounded half to even.
        return math.copysign((a + _TWO52) - _TWO52, x)
    return x


def round_mul(x, f):
    """numpy's ``round(x, d)`` for ``d > 0``, ``f = 10.0**d``: ``rint(x*f)/f``."""
    y = x * f
    a = abs(y)
    if a < _TWO52:
        y = math.copysign((a + _TWO52) - _TWO52, y)
    return y / f


def round_div(x, f):
    """numpy's ``round(x, d)`` for ``d < 0``, ``f = 10.0**-d``: ``rint(x/f)*f``."""
    y = x / f
    a = abs(y)
    if a < _TWO52:
        y = math.copysign((a + _TWO52) - _TWO52, y)
    return y * f


def minimum(a, b):
    """numpy's minimum of scalars: nan if either is nan, ``b`` on ties."""
    if a < b or a != a:
        return a
    return b


def maximum(a, b):
    """numpy's maximum of scalars: nan if either is nan, ``b`` on ties."""
    if a > b or a != a:
        return a
    return b


def clip(x, lo, hi):
    """numpy's clip of scalars: nan if any is nan, ``hi`` when ``lo > hi``."""
    if x != x or lo != lo or hi != hi:
        return nan
    if x < lo:
        x = lo
    if x > hi:
        return hi
    return x


def sat(x, a):
    """The evaluator's ``sat(x, a)`` for a float ``x`` (its scalar fast path)."""
    if x != x or a != a:
        return nan
    m = abs(x)
    if a < m:
        m = a
    if x > 0:
        return m
    if x < 0:
        return -m
    return 0.0 * m


# --- the namespaces -----------------------------------------------------------

#: Names the emitted code may use -> (plain value, numba value). A numba value
#: that is a Python function of this module is compiled with numba.njit; math
#: functions and builtins are used as they are (numba supports them natively).
_TABLE = {
    "_rt_inf": (inf, inf),
    "_rt_nan": (nan, nan),
    "_rt_div0": (div0, div0),
    "_rt_div": (div, div),
    "_rt_floordiv": (floordiv, floordiv),
    "_rt_mod": (mod, mod),
    "_rt_sq": (sq, sq),
    "_rt_pow": (pow_plain, pow_jit),
    "_rt_sin": (sin_plain, math.sin),
    "_rt_cos": (cos_plain, math.cos),
    "_rt_tan": (tan_plain, math.tan),
    "_rt_arcsin": (arcsin_plain, math.asin),
    "_rt_arccos": (arccos_plain, math.acos),
    "_rt_arctan": (math.atan, math.atan),
    "_rt_sinh": (sinh_plain, math.sinh),
    "_rt_cosh": (cosh_plain, math.cosh),
    "_rt_tanh": (math.tanh, math.tanh),
    "_rt_exp": (exp_plain, math.exp),
    "_rt_log": (log_plain, math.log),
    "_rt_log10": (log10_plain, math.log10),
    "_rt_log2": (log2_plain, math.log2),
    "_rt_sqrt": (sqrt_plain, math.sqrt),
    "_rt_abs": (abs, abs),
    "_rt_sign": (sign, sign),
    "_rt_floor": (floor, floor),
    "_rt_ceil": (ceil, ceil),
    "_rt_rint": (rint, rint),
    "_rt_round_mul": (round_mul, round_mul),
    "_rt_round_div": (round_div, round_div),
    "_rt_arctan2": (math.atan2, math.atan2),
    "_rt_hypot": (math.hypot, math.hypot),
    "_rt_minimum": (minimum, minimum),
    "_rt_maximum": (maximum, maximum),
    "_rt_clip": (clip, clip),
    "_rt_sat": (sat, sat),
    "_rt_float": (float, float),
    "_rt_int": (int, int),
    "_rt_isign": (isign, isign),
}

#: Every name the emitted code may refer to (besides the caller's fragments).
RUNTIME_NAMES = frozenset(_TABLE)

_JIT_NAMESPACE = None


def _jit_namespace():
    global _JIT_NAMESPACE
    if _JIT_NAMESPACE is None:
        import numba   # lazy: only the jit back end needs it

        jitted = {}    # one dispatcher per helper function
        out = {}
        for name, (_, value) in _TABLE.items():
            if callable(value) and getattr(value, "__module__", None) == __name__:
                if value not in jitted:
                    jitted[value] = numba.njit(cache=False, inline="always")(value)
                value = jitted[value]
            out[name] = value
        _JIT_NAMESPACE = out   # (no helper calls another: each compiles alone)
    return _JIT_NAMESPACE


def runtime_namespace(jit: bool = False) -> dict:
    """The values of the names emitted code uses (:data:`RUNTIME_NAMES`).

    Parameters
    ----------
    jit : bool
        ``False``: plain Python functions, for code run by CPython. ``True``:
        functions numba compiles inline (``numba.njit(inline="always")``) or
        supports natively (``math`` functions, ``abs``, ``float``), for code
        compiled with ``numba.njit``; numba is imported only then.

    Returns
    -------
    dict
        A new dict ``name -> value``; the caller may add its own names (none
        of which should start with ``_rt_``).
    """
    if jit:
        return dict(_jit_namespace())
    return {name: plain for name, (plain, _) in _TABLE.items()}
