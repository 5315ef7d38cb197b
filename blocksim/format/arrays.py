"""Arrays of blocks and connection patterns in diagram files.

A block entry whose key carries an index range is repeated, once per
index, with the index in scope::

    blocks:
      lag[i in 1..50]: {type: TransferFunction, num: [1], den: "[tau*i, 1]"}
    connections:
      - r.out -> lag[1].in
      - lag[i].out -> lag[i+1].in  for i in 1..49
    signals:
      y: lag[50].out

* ``NAME[VAR in FIRST..LAST]`` declares the instances ``NAME[FIRST]`` ...
  ``NAME[LAST]`` (both bounds included; ``FIRST`` and ``LAST`` are
  load-time expressions over the parameters that must give integers; an
  empty range, ``LAST < FIRST``, declares no instance). Instance names are
  plain strings: ``lag[3]`` is a block like any other (the writer writes it
  so, and a file may name a block ``lag[3]`` directly).
* In the entry's parameter values the index ``VAR`` is a parameter
  (it shadows a diagram parameter of the same name); a subsystem entry's
  ``parameters:`` bindings see it too.
* In any reference (``connections``, ``signals``, ``inports``, ``outports``)
  a subscript ``NAME[expr]`` is evaluated (the safe evaluator of
  :mod:`blocksim.expr`, over the parameters) and must give an integer:
  ``lag[N].out`` with a parameter ``N``.
* A connection ending in ``for VAR in FIRST..LAST`` is repeated once per
  index, ``VAR`` visible in its subscripts.

Sizes are bounded: at most :data:`MAX_INSTANCES` instances per array or
pattern and :data:`MAX_TOTAL_INSTANCES` per load; beyond, a
:class:`~blocksim.errors.DiagramError` names the declaration's
``file:line:column``.
"""

from __future__ import annotations

import re

from ..errors import BlocksimError, DiagramError, excerpt, location_fields
from . import params as _params

__all__ = [
    "MAX_INSTANCES",
    "MAX_TOTAL_INSTANCES",
    "ArrayKey",
    "parse_array_key",
    "index_range",
    "split_pattern",
    "expand_subscripts",
    "Budget",
]

#: Most instances of one array of blocks, or repetitions of one connection pattern.
MAX_INSTANCES = 10_000
#: Most instances and pattern repetitions of all arrays in one load.
MAX_TOTAL_INSTANCES = 100_000

_IDENT = r"[A-Za-z_][A-Za-z0-9_]*"
_ARRAY_KEY = re.compile(rf"\s*({_IDENT})\s*\[\s*({_IDENT})\s+in\s+(.+?)\.\.(.+)\]\s*\Z")
_PATTERN_HEAD = re.compile(rf"\s*({_IDENT})\s+in\s+")
#: A subscript in a reference: ``name[...]`` (no nested brackets).
_SUBSCRIPT = re.compile(rf"({_IDENT})\[([^\[\]]*)\]")


class ArrayKey:
    """A parsed array declaration ``NAME[VAR in FIRST..LAST]``."""

    __slots__ = ("base", "var", "first", "last")

    def __init__(self, base, var, first, last):
        self.base, self.var, self.first, self.last = base, var, first.strip(), last.strip()


def parse_array_key(key):
    """The :class:`ArrayKey` of a block key, or ``None`` for a plain name.

    Examples
    --------
    >>> k = parse_array_key("lag[i in 1..N]")
    >>> (k.base, k.var, k.first, k.last)
    ('lag', 'i', '1', 'N')
    >>> parse_array_key("lag") is None
    True
    """
    if not isinstance(key, str) or " in " not in key:
        return None
    m = _ARRAY_KEY.match(key)
    if not m:
        return None
    return ArrayKey(*m.groups())


class Budget:
    """Counts the instances made in one load against :data:`MAX_TOTAL_INSTANCES`."""

    def __init__(self, total=None):
        self.total = MAX_TOTAL_INSTANCES if total is None else total
        self.left = self.total

    def take(self, n, where, what):
        if n > self.left:
            raise DiagramError(f"{what}: {n} instances exceed what is left of the budget of "
                               f"{self.total} instances per diagram",
                               **location_fields(where))
        self.left -= n


def _integer(text, env, where, what):
    value = _params.to_plain(_params.evaluate_expression(text, env, where, what=what))
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value != value \
            or value in (float("inf"), float("-inf")) or value != int(value):
        raise DiagramError(f"{what}: expression {excerpt(text)} must give an integer, got "
                           f"{excerpt(value)}", **location_fields(where))
    return int(value)


def index_range(first, last, env, where, *, what, budget=None):
    """The indices ``first..last`` (both included) as a :class:`range`.

    Parameters
    ----------
    first, last : str
        Expressions over ``env`` giving integers.
    env : dict
        The parameters in scope.
    where : dict
        Location of the declaration, for errors.
    what : str
        Opens error messages (``"array 'lag'"``).
    budget : Budget, optional
        Charged with the number of indices.

    Raises
    ------
    DiagramError
        A bound is not an integer, or the range is larger than
        :data:`MAX_INSTANCES` (or the budget).
    """
    lo = _integer(first, env, where, f"{what}: first index")
    hi = _integer(last, env, where, f"{what}: last index")
    if lo < 0:
        raise DiagramError(f"{what}: indices must be >= 0, got {lo}..{hi}",
                           **location_fields(where))
    n = max(0, hi - lo + 1)
    if n > MAX_INSTANCES:
        raise DiagramError(f"{what}: {lo}..{hi} is {n} instances, more than the limit of "
                           f"{MAX_INSTANCES}", **location_fields(where))
    if budget is not None:
        budget.take(n, where, what)
    return range(lo, hi + 1)


def split_pattern(item):
    """``(connection, ArrayKey-like range)`` of ``'a -> b  for i in 1..N'``, or ``None``.

    Examples
    --------
    >>> text, key = split_pattern("lag[i].out -> lag[i+1].in  for i in 1..49")
    >>> text, key.var, key.first, key.last
    ('lag[i].out -> lag[i+1].in', 'i', '1', '49')
    """
    # string operations only (linear time, whatever the text)
    text, sep, tail = item.rpartition(" for ")
    if not sep:
        return None
    m = _PATTERN_HEAD.match(tail)
    if not m:
        return None
    first, dots, last = tail[m.end():].partition("..")
    if not dots or not first.strip() or not last.strip() or not text.strip():
        return None
    return text.rstrip(), ArrayKey("", m.group(1), first, last)


def expand_subscripts(text, env, where):
    """``text`` with every subscript ``name[expr]`` evaluated to ``name[k]``.

    A subscript that is already an integer literal is kept as is.

    Raises
    ------
    DiagramError
        A subscript does not give an integer; located at ``where``.

    Examples
    --------
    >>> expand_subscripts("lag[i+1].in", {"i": 2}, None)
    'lag[3].in'
    """
    if "[" not in text:
        return text

    def one(m):
        inner = m.group(2).strip()
        if inner.isdigit():
            return f"{m.group(1)}[{int(inner)}]"
        try:
            k = _integer(inner, env, where, f"index of {m.group(1)!r} in {text.strip()!r}")
        except BlocksimError as err:
            raise err if err.line is not None else DiagramError(
                err.message, **location_fields(where)) from None
        return f"{m.group(1)}[{k}]"

    return _SUBSCRIPT.sub(one, text)
