"""Size limits of the safe expressions, and the checks that enforce them.

The limits keep a diagram file from exhausting memory or hanging the
process; see :mod:`blocksim.expr` ("Limits") for what is bounded and what is
not. The checks run *before* an operator or function allocates: they
estimate the result's size from the operands' shapes and raise
:class:`Refusal`, which the closure that called them turns into an
:class:`~blocksim.errors.ExpressionError` carrying the column.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import excerpt

__all__ = [
    "MAX_SOURCE_LENGTH", "MAX_NODES", "MAX_DEPTH", "MAX_ELEMENTS", "MAX_WORK",
    "MAX_INT_BITS", "Refusal", "FAST_TYPES", "FLOAT_TYPES", "INT_TYPES",
    "SEQUENCE_TYPES", "short", "size_of", "payload", "check_count", "check_work",
    "check_broadcast", "check_matmul", "check_int_pow",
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


class Refusal(Exception):
    """A limit or argument check failed inside an operator or function.

    Raised by the checks here and by the whitelisted functions; the closure
    that called them turns it into an
    :class:`~blocksim.errors.ExpressionError` carrying the column.
    """


SEQUENCE_TYPES = frozenset({list, tuple})
#: Operand types of the fast path of arithmetic and comparisons.
FAST_TYPES = frozenset({float, int, bool, np.float64})
FLOAT_TYPES = frozenset({float, np.float64})
INT_TYPES = frozenset({int, bool})


def short(value, limit=40):
    """A short description of ``value`` for messages (an array by its shape, a long
    sequence by its length, else :func:`~blocksim.errors.excerpt`)."""
    if isinstance(value, np.ndarray):
        return f"array of shape {value.shape}"
    if isinstance(value, (list, tuple)) and len(value) > 8:
        return f"{type(value).__name__} of length {len(value)}"
    return excerpt(value, limit)


def check_count(count, what):
    if count > MAX_ELEMENTS:
        raise Refusal(f"{what}: result would have {count} elements, "
                       f"more than the limit of {MAX_ELEMENTS}")


def check_work(work, what):
    if work > MAX_WORK:
        raise Refusal(f"{what}: inputs too large ({work} multiply-adds, "
                       f"limit {MAX_WORK})")


def size_of(value):
    """Number of elements ``value`` would have as an array (an estimate for
    ragged lists; at least ``MAX_ELEMENTS + 1`` when over the limit)."""
    if isinstance(value, np.ndarray):
        return value.size
    if isinstance(value, (list, tuple)):
        return payload(value)
    return 1


def _shape(value):
    if isinstance(value, np.ndarray):
        return value.shape
    return np.shape(value)


def check_broadcast(what, *values):
    """Refuse when broadcasting ``values`` together makes a too-large array."""
    shapes = [_shape(v) for v in values]
    first = shapes[0]
    if all(s == first for s in shapes):
        return
    try:
        shape = np.broadcast_shapes(*shapes)
    except ValueError:
        return  # numpy raises the real error when the operation runs
    check_count(math.prod(shape), what)


def check_matmul(what, a, b, dot=False):
    """Refuse a matrix product whose result would be too large."""
    sa, sb = _shape(a), _shape(b)
    if not sa or not sb:
        if dot:
            check_count(math.prod(sa) * math.prod(sb), what)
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
    check_count(math.prod(shape), what)


def payload(value):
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


def check_int_pow(base, exp):
    if exp > 1 and abs(base) > 1:
        bits = exp * math.log2(abs(base))
        if bits > MAX_INT_BITS:
            raise Refusal(
                f"integer power too large: {short(base)} ** {short(exp)} "
                f"would have about {bits:.3g} bits (limit {MAX_INT_BITS}); "
                f"use a float base for floating-point overflow to inf")
