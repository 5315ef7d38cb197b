"""The one validation layer of block parameter values.

Every block checks its parameters through here, whether they come from a
diagram file or from Python: :meth:`blocksim.blocks.base.Block.__init__`
calls :func:`check_param` for every value given, by the declared
:attr:`~blocksim.blocks.base.Param.kind`, before the block's own
``setup`` sees it. What is refused, with a
:class:`~blocksim.errors.ParameterError` naming the parameter (the loader
adds file, line, column and block):

* numeric kinds (``number``, ``vector``, ``matrix``, ``int``): anything but a
  real number or a rectangular (nested) list or array of real numbers: a
  string, a mapping, ``null`` (unless the parameter's default is ``null``:
  "not given"), a ragged matrix; NaN; an infinity, unless the parameter
  accepts one (``Param.allow_inf``, or an infinite default: a limit meaning
  "none"); an integer too large for a float; ``int`` parameters beyond
  ``+-2**53``; more than :attr:`~blocksim.limits.Limits.max_param_elements`
  numbers;
* ``bool``: anything but true/false (or 0/1);
* ``str``, ``path``: anything but a string; a path with a NUL byte;
* ``constants``: anything but a mapping of names to numbers;
* ``any``, ``expr``: nested data with a NaN or an integer too large, strings
  longer than ``max_string_chars``, more than ``max_param_elements`` leaves.

Values are returned unchanged (blocks convert them as they always did); the
count of numbers feeds the diagram's total budget
(:attr:`~blocksim.limits.Limits.max_total_elements`).
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from .errors import ParameterError, excerpt
from . import limits as _limits

__all__ = ["check_param", "MAX_STRING", "MAX_PATH", "MAX_INT", "describe"]

#: Longest string parameter, characters, by default (the budget is
#: :attr:`~blocksim.limits.Limits.max_string_chars`).
MAX_STRING = _limits.DEFAULTS.max_string_chars
#: Longest file name, characters.
MAX_PATH = 4096
#: Largest magnitude of an ``int`` parameter (every integer below is exact as a float).
MAX_INT = 2 ** 53
_FLOAT_MAX = 1.7976931348623157e308

_NUMERIC = frozenset({"number", "vector", "matrix", "int"})


def describe(value):
    """``a mapping``, ``the string 'x'``, ``null``...: a value in a message (bounded)."""
    if isinstance(value, dict):
        return "a mapping"
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"the boolean {value}"
    if isinstance(value, str):
        return f"the string {excerpt(value)}"
    if isinstance(value, (list, tuple)):
        return f"the list {excerpt(value)}"
    if isinstance(value, numbers.Number):
        return f"the number {excerpt(value)}"
    return f"a {type(value).__name__}"


def check_param(param, value, limits=None):
    """Check the value given for a declared block parameter.

    Parameters
    ----------
    param : blocksim.blocks.base.Param
        The declaration (name, kind, default, ``allow_inf``).
    value : object
        The value given.
    limits : blocksim.limits.Limits, optional
        The budgets (default: those in force).

    Returns
    -------
    value : object
        ``value``, unchanged.
    count : int
        How many numbers it holds (for the diagram's total budget).

    Raises
    ------
    ParameterError
        With ``param`` set; see the module docstring.
    """
    lim = limits or _limits.current()
    kind = param.kind
    name = param.name
    if value is None:
        if param.default is None:
            return value, 0
        raise ParameterError("has no value (null); leave the parameter out to use its "
                             f"default ({excerpt(param.default, 40)})"
                             if param.default is not _required() else
                             "has no value (null); this parameter is required", param=name)
    if kind in _NUMERIC:
        return value, _numeric(param, value, lim)
    if kind == "bool":
        if isinstance(value, (bool, np.bool_)) or (
                isinstance(value, numbers.Number) and not isinstance(value, complex)
                and value in (0, 1)):
            return value, 1
        raise ParameterError(f"expected true or false, got {describe(value)}", param=name)
    if kind in ("str", "path"):
        import os
        if kind == "path" and isinstance(value, os.PathLike):
            value = os.fspath(value)
        if not isinstance(value, str):
            what = "a file name" if kind == "path" else "a string"
            raise ParameterError(f"expected {what}, got {describe(value)}", param=name)
        limit = MAX_PATH if kind == "path" else lim.max_string_chars
        if len(value) > limit:
            raise ParameterError(f"string too long ({len(value)} characters, limit {limit}"
                                 + (")" if kind == "path" else " = max_string_chars)"),
                                 param=name)
        if kind == "path" and "\x00" in value:
            raise ParameterError(f"file name {excerpt(value)} contains a NUL byte",
                                 param=name)
        return value, 0
    if kind == "constants":
        if not isinstance(value, dict):
            raise ParameterError(f"expected a mapping of names to numbers, got "
                                 f"{describe(value)}", param=name)
        total = 0
        for key, v in value.items():
            if not isinstance(key, str):
                raise ParameterError(f"constant names must be strings, got {describe(key)}",
                                     param=name)
            if isinstance(v, (list, tuple, np.ndarray, numbers.Number)) \
                    and not isinstance(v, (bool, complex)):
                total += _numeric(param, v, lim, what=f"constant {key!r}")
        return value, total
    return value, _data(param, value, lim)


def _required():
    from .blocks.base import REQUIRED
    return REQUIRED


def _numeric(param, value, lim, what=None):
    """Check a number or rectangular array of numbers; return its size."""
    name = param.name
    head = f"{what}: " if what else ""
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "biuf":
            raise ParameterError(f"{head}expected an array of real numbers, got an array "
                                 f"of dtype {value.dtype}", param=name)
        count = int(value.size)
        _check_count(name, count, lim, head)
        arr = value
    else:
        count = _leaves(param, value, lim, head)
        try:
            arr = np.asarray(value, dtype=float)
        except (ValueError, TypeError):
            raise ParameterError(f"{head}{_ragged(value)}", param=name) from None
        except OverflowError:  # pragma: no cover - _leaves refuses such integers
            raise ParameterError(f"{head}a number is too large", param=name) from None
    if arr.dtype.kind == "f":
        finite = np.isfinite(arr)
        if not finite.all():
            bad = arr[~finite]
            if np.isnan(bad).any():
                raise ParameterError(f"{head}must be finite, got NaN", param=name)
            if not _allows_inf(param):
                raise ParameterError(f"{head}must be finite, got {bad.flat[0]:g} (a number "
                                     f"beyond +-1.8e308 reads as infinite)", param=name)
    if param.kind == "int" and arr.size and arr.dtype.kind in "iuf":
        big = np.abs(arr.astype(float)) > MAX_INT
        if big.any():
            raise ParameterError(f"{head}integer out of range (|value| > 2**53), got "
                                 f"{excerpt(arr[big].flat[0])}", param=name)
    return count


def _allows_inf(param):
    if getattr(param, "allow_inf", False):
        return True
    d = param.default
    try:
        return bool(np.any(np.isinf(np.asarray(d, dtype=float))))
    except (TypeError, ValueError):
        return False


def _check_count(name, count, lim, head=""):
    if count > lim.max_param_elements:
        raise ParameterError(f"{head}too many numbers ({count}; limit max_param_elements = "
                             f"{lim.max_param_elements})", param=name)


def _leaves(param, value, lim, head):
    """Walk nested lists of numbers iteratively; refuse what is not a real number."""
    name = param.name
    count = 0
    stack = [value]
    while stack:
        v = stack.pop()
        if isinstance(v, (list, tuple)):
            stack.extend(v)
            if len(stack) > lim.max_param_elements + 1:
                _check_count(name, len(stack), lim, head)
            continue
        if isinstance(v, np.ndarray):
            if v.dtype.kind not in "biuf":
                raise ParameterError(f"{head}expected real numbers, got an array of dtype "
                                     f"{v.dtype}", param=name)
            count += int(v.size)
        elif isinstance(v, (bool, np.bool_)):
            count += 1
        elif isinstance(v, numbers.Integral):
            if abs(int(v)) > _FLOAT_MAX:
                raise ParameterError(f"{head}number too large: {excerpt(int(v))} is beyond "
                                     f"the range of a float (+-1.8e308)", param=name)
            count += 1
        elif isinstance(v, numbers.Real):
            count += 1
        elif isinstance(v, str):
            raise ParameterError(f"{head}expected a number, got {describe(v)}" +
                                 ("" if v is value else " inside the list"), param=name)
        elif v is None:
            raise ParameterError(f"{head}expected a number, got null" +
                                 ("" if v is value else " inside the list"), param=name)
        elif isinstance(v, complex):
            raise ParameterError(f"{head}expected a real number, got the complex {v!r}",
                                 param=name)
        else:
            raise ParameterError(f"{head}expected a number or a list of numbers, got "
                                 f"{describe(v)}", param=name)
        if count > lim.max_param_elements:
            _check_count(name, count, lim, head)
    return count


def _ragged(value):
    """What makes nested lists not a rectangular array (first difference)."""
    def shape(v, path):
        if not isinstance(v, (list, tuple)):
            return ()
        subs = [shape(x, path + (i,)) for i, x in enumerate(v)]
        for i, s in enumerate(subs):
            if s != subs[0]:
                where = "".join(f"[{k}]" for k in path)
                raise _Ragged(f"not a rectangular array: item{where}[{i}] has shape "
                              f"{_shape_text(s)} but item{where}[0] has {_shape_text(subs[0])} "
                              f"(every row of a matrix must have the same length)")
        return (len(v),) + (subs[0] if subs else ())

    try:
        shape(value, ())
    except _Ragged as exc:
        return str(exc)
    except RecursionError:
        return "not a rectangular array (nested too deeply)"
    return "not a rectangular array of numbers"


def _shape_text(s):
    return "a number" if s == () else f"({', '.join(map(str, s))})"


class _Ragged(Exception):
    pass


def _data(param, value, lim):
    """Nested data of an ``any`` or ``expr`` parameter: bounded, no NaN, no huge int."""
    name = param.name
    count = 0
    stack = [(value, 0)]
    while stack:
        v, depth = stack.pop()
        count += 1
        if count > lim.max_param_elements:
            _check_count(name, count, lim)
        if depth > 64:
            raise ParameterError("nested too deeply (more than 64 levels)", param=name)
        if isinstance(v, dict):
            stack.extend((x, depth + 1) for x in v.values())
        elif isinstance(v, (list, tuple)):
            stack.extend((x, depth + 1) for x in v)
        elif isinstance(v, np.ndarray):
            if v.dtype.kind == "f" and np.isnan(v).any():
                raise ParameterError("NaN is not a valid value", param=name)
            count += int(v.size) - 1
        elif isinstance(v, bool):
            pass
        elif isinstance(v, numbers.Integral):
            if abs(int(v)) > _FLOAT_MAX:
                raise ParameterError(f"number too large: {excerpt(int(v))}", param=name)
        elif isinstance(v, float):
            if math.isnan(v):
                raise ParameterError("NaN is not a valid value", param=name)
        elif isinstance(v, str):
            if len(v) > lim.max_string_chars:
                raise ParameterError(f"string too long ({len(v)} characters, limit "
                                     f"max_string_chars = {lim.max_string_chars})", param=name)
    return count
