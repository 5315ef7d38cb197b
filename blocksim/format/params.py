"""Parameter scopes, value resolution and variants of diagram files.

A diagram file (and each subsystem in it) has its own *scope*: the ordered
``parameters:`` mapping. Values are evaluated top to bottom, each seeing only
the parameters above it; the result is the environment in which block
parameters and simulation settings are evaluated.

Before evaluation, *layers* may replace definitions (later layers win):

1. the variants chosen at run time, in the order given;
2. the ``overrides`` mapping of :func:`blocksim.load` (e.g. the CLI's ``--set NAME=VALUE``);
3. for a subsystem: the ``parameters:`` of the block that instantiates it,
   evaluated in the *parent's* scope.

A replaced definition keeps its position, so parameters below it are
recomputed from the new value (change ``theta_hat`` in a variant and the
compensator derived from it follows).

How a string is read
--------------------
* In ``parameters:`` and in the bindings of a subsystem block every string is
  an expression (:mod:`blocksim.expr`).
* In a block entry, it depends on the ``kind`` of the block parameter
  (:class:`blocksim.blocks.base.Param`):

  - ``number``, ``vector``, ``matrix``, ``int``, ``bool``: a string is a
    load-time expression; inside a list, each string element is one;
  - ``str``, ``expr`` (runtime expression source, evaluated by the block
    during the run, never at load), ``path`` (a file name, resolved relative
    to the file that names it): a string is taken literally;
  - ``constants``: a mapping name -> value whose strings are expressions
    (named constants of a block's runtime expressions);
  - ``ports`` (the input ports of an expression block): a string is an
    expression (a count or a width), a list holds literal port names, a
    mapping port name -> width has expression strings as widths;
  - anything else (``any`` ...): a string is literal unless it starts with
    ``=``, then the rest is a load-time expression (also inside lists and
    mappings).

  A leading ``=`` is accepted wherever expressions are read, so ``"=2*k"``
  is an expression in every numeric place.

String parameters
-----------------
A ``parameters:`` entry whose value is a quoted string literal, such as
``data: "'noise.npz'"``, is a *string parameter* (a file or a name, never
evaluated). A ``str`` or ``path`` block parameter refers to it as
``"=data"``; a parameter below it may copy it (``other: data``). Values that
replace a string parameter (variants, ``--set``, a subsystem block's
``parameters:``) are read literally (``--set data=other.npz``); a quoted
literal or an ``=expression`` (naming another string parameter) works too.
"""

from __future__ import annotations

import keyword
import os
import re
from dataclasses import dataclass, field

import numpy as np

from ..errors import (BlocksimError, ExpressionError, LimitError, ParameterError, did_you_mean,
                      excerpt, listing, location_fields)
from .. import expr as _expr
from .. import limits as _limits

__all__ = [
    "NAME_PATTERN",
    "NUMERIC_KINDS",
    "LITERAL_KINDS",
    "PATH_KINDS",
    "MAPPING_KINDS",
    "Definition",
    "ElementTally",
    "Scope",
    "check_name",
    "shadowed_constants",
    "evaluate_expression",
    "parameter_value",
    "block_value",
    "to_plain",
    "string_is_expression",
]

#: Param kinds whose string values are load-time expressions.
NUMERIC_KINDS = frozenset({"number", "vector", "matrix", "int", "bool"})
#: Param kinds whose string values are taken literally.
LITERAL_KINDS = frozenset({"str", "expr", "path"})
#: Param kinds naming a file, resolved relative to the including file.
PATH_KINDS = frozenset({"path"})
#: Param kinds holding a mapping name -> number (constants of block expressions).
MAPPING_KINDS = frozenset({"constants"})
#: Param kinds giving input ports: a count or width (a string is an expression),
#: a list of port names (literal) or a mapping port name -> width (expressions).
PORT_KINDS = frozenset({"ports"})

_FLOAT_MAX = 1.7976931348623157e308
#: A parameter's (or an array index's) name: a letter, then letters, digits or ``_``.
NAME_PATTERN = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")
#: Most elements of an array written as a YAML list in a parameter.
MAX_LIST_ELEMENTS = _expr.MAX_ELEMENTS


def check_name(name, where, what="parameter"):
    """Refuse a parameter name that expressions could not use unambiguously.

    A name of a built-in constant (``e``, ``pi``) is allowed: the parameter
    shadows the constant in the expressions of its scope (see
    :func:`shadowed_constants`).
    """
    if not isinstance(name, str) or not NAME_PATTERN.match(name):
        raise ParameterError(
            f"invalid {what} name {excerpt(name)}: expected a letter followed by letters, digits "
            f"or '_' (like 'k' or 'theta_hat')", **location_fields(where))
    if keyword.iskeyword(name) or name in ("True", "False", "None"):
        raise ParameterError(f"invalid {what} name {excerpt(name)}: it is a Python keyword",
                             **location_fields(where))
    if name in _expr.FUNCTIONS:
        raise ParameterError(f"invalid {what} name {excerpt(name)}: it is a function of the "
                             f"expression language", **location_fields(where))


def shadowed_constants(names):
    """The built-in constants that parameters of these names shadow.

    Parameters
    ----------
    names : iterable of str
        Parameter names of one scope.

    Returns
    -------
    dict of str to float
        Name -> the built-in value it hides (``{"e": 2.718...}``), in the
        order of ``names``.

    Examples
    --------
    >>> shadowed_constants(["k", "e"])
    {'e': 2.718281828459045}
    """
    return {n: _expr.CONSTANTS[n] for n in names if n in _expr.CONSTANTS}


# ---------------------------------------------------------------------------
# Values
# ---------------------------------------------------------------------------

def normalize(value, where=None, what="value"):
    """The form a parameter takes in the environment of expressions.

    Python and numpy scalars become Python ``bool``/``int``/``float``; lists,
    tuples and arrays become float ``ndarray`` (so ``2*v`` works on a vector
    written ``[1, 2]``).
    """
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        if abs(int(value)) > _FLOAT_MAX:
            raise ParameterError(f"{what} is too large ({excerpt(int(value))}, beyond the "
                                 f"range of a float, +-1.8e308)", **location_fields(where))
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    if isinstance(value, (complex, np.complexfloating)) or (
            isinstance(value, np.ndarray) and value.dtype.kind == "c"):
        raise ParameterError(f"{what} is complex ({_short(value)}); parameters are real "
                             f"numbers", **location_fields(where))
    if isinstance(value, (list, tuple, np.ndarray)):
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError, OverflowError):
            raise ParameterError(
                f"{what} must be a number or a rectangular array of numbers "
                f"(every row of a matrix the same length), got {_short(value)}",
                **location_fields(where)) from None
        if arr.ndim == 0:
            return float(arr)
        return arr
    if value is None:
        raise ParameterError(f"{what} has no value (null)", **location_fields(where))
    raise ParameterError(f"{what} must be a number, a boolean or an array of numbers, "
                         f"got {type(value).__name__} {_short(value)}", **location_fields(where))


def to_plain(value):
    """Arrays and numpy scalars as plain Python lists and numbers."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [to_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: to_plain(v) for k, v in value.items()}
    if isinstance(value, np.generic):
        return value.item()
    return value


def _short(value, limit=60):
    return excerpt(to_plain(value), limit)


def string_literal(value):
    """The text of a quoted string literal ``'...'`` or ``"..."``, else ``None``.

    Examples
    --------
    >>> string_literal("'noise.npz'")
    'noise.npz'
    >>> string_literal("2*k") is None
    True
    """
    if not isinstance(value, str):
        return None
    text = value.strip()
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "'\"" \
            and text[0] not in text[1:-1] and "\\" not in text:
        return text[1:-1]
    return None


def string_value(value, env, where, *, name):
    """A new value of the string parameter ``name``: literal text unless quoted or ``=expr``."""
    text = string_literal(value)
    if text is not None:
        return text
    if value.lstrip().startswith("="):
        result = evaluate_expression(value, env, where, what=f"parameter {excerpt(name)}")
        if not isinstance(result, str):
            raise ParameterError(f"parameter {excerpt(name)} is a string parameter (a file or a "
                                 f"name); {value.strip()!r} is not a string",
                                 **location_fields(where))
        return result
    return value


def _string_reference(value, env):
    """The string parameter that ``=name`` refers to (``str``/``path`` kinds), else ``None``."""
    if isinstance(value, str) and value.lstrip().startswith("="):
        name = value.lstrip()[1:].strip()
        if isinstance(env.get(name), str):
            return env[name]
    return None


def string_is_expression(kind, text):
    """Whether the string ``text`` given for a parameter of ``kind`` is evaluated."""
    if kind in NUMERIC_KINDS:
        return True
    if kind in LITERAL_KINDS:
        return False
    return text.lstrip().startswith("=")


def evaluate_expression(source, env, where=None, *, what=None, later=()):
    """Evaluate a load-time expression over the parameters in ``env``.

    Parameters
    ----------
    source : str
        The expression; one leading ``=`` is ignored.
    env : dict
        Parameter name -> value visible here.
    where : dict
        ``file``/``line``/``column`` of the YAML value, for errors.
    what : str, optional
        What is being evaluated (``"parameter 'k'"``), to open messages.
    later : mapping of str to dict
        Parameters defined below this one (name -> where), to explain a
        forward reference.

    Raises
    ------
    ExpressionError
        Located at ``where``.
    """
    text = source.strip()
    if text.startswith("="):
        text = text[1:].strip()
    def head():  # built only for a message
        return (f"{what}: " if what else "") + f"expression {excerpt(text)}"

    try:
        try:
            # A parameter named like a built-in constant (e, pi) wins in its scope.
            shadow = {n: env[n] for n in _expr.CONSTANTS if n in env}
            # (kept by text, as expr.evaluate keeps its own: an ensemble loads its
            # file once per run)
            compiled = (_expr.compile_expr(text, bound=shadow) if shadow
                        else _expr._compile_cached(text, None))
        except ExpressionError as err:
            raise ExpressionError(f"{head()}: {err.message}") from None
        missing = sorted(n for n in compiled.names if n not in env)
        if missing:
            name = missing[0]
            if name in later:
                line = later[name].get("line")
                at = f" (line {line})" if line else ""
                raise ExpressionError(
                    f"{head()} uses {excerpt(name)}, which is defined later{at}; a parameter can use "
                    f"only the parameters above it")
            raise ExpressionError(
                f"{head()}: unknown name {excerpt(name)}"
                + (did_you_mean(name, env) or
                   (f" (known parameters: {listing(sorted(env), most=20, quote=False)})" if env
                    else " (no parameters are defined here)")))
        strings = sorted(n for n in compiled.names if isinstance(env.get(n), str))
        if strings and text != strings[0]:
            raise ExpressionError(f"{head}: {excerpt(strings[0])} is a string parameter (a file or "
                                  f"a name); it can only be used alone, as {excerpt(strings[0])}")
        try:
            # an overflow gives inf, refused with the parameter named by the checks
            # of blocksim.values; no raw RuntimeWarning
            with np.errstate(all="ignore"):
                value = compiled.evaluate(env)
        except ExpressionError as err:
            raise ExpressionError(f"{head()}: {err.message}") from None
    except BlocksimError as err:
        raise _relocate(err, where)
    return value


def _relocate(err, where):
    """Point ``err`` at ``where`` unless it already has a line."""
    if where and err.line is None:
        err.file = err.file or where.get("file")
        err.line = where.get("line")
        err.column = where.get("column")
    return err


def _evaluate_tree(value, env, where, what, later, strings_are_expressions):
    """Evaluate expression strings in a YAML value (scalars and nested lists)."""
    if isinstance(value, str):
        if strings_are_expressions:
            return evaluate_expression(value, env, where, what=what, later=later)
        return value
    if isinstance(value, (list, tuple)):
        marks = getattr(value, "item_where", None)
        out = []
        for i, item in enumerate(value):
            w = marks[i] if marks else where
            out.append(_evaluate_tree(item, env, w, what, later, strings_are_expressions))
        return out
    if isinstance(value, dict):
        raise ParameterError(f"{what}: expected a number, a list or an expression string, "
                             f"got a mapping", **location_fields(where))
    return value


def parameter_value(value, env, where, *, name, later=(), what=None):
    """Value of a ``parameters:`` entry: strings are expressions.

    ``what`` opens error messages (default ``"parameter 'name'"``; ``""`` for
    none, when the error already names the parameter).
    """
    what = f"parameter {excerpt(name)}" if what is None else (what or None)
    raw = _evaluate_tree(value, env, where, what, later, True)
    if isinstance(raw, str):
        return raw           # a copy of a string parameter

    return normalize(raw, where, what)


def block_value(value, kind, env, where, *, block, param, base_dir=None):
    """Value passed to a block constructor for a parameter of ``kind``.

    Strings are evaluated or kept by the rules in the module docstring;
    arrays become plain lists; ``path`` strings are resolved against
    ``base_dir``. A mapping is accepted only by ``constants`` parameters
    (name -> number, strings are expressions) and by kinds outside the
    numeric and literal ones (``any``: the ``=`` rule applies to its values).
    """
    try:
        if isinstance(value, dict):
            if kind in NUMERIC_KINDS or kind in LITERAL_KINDS:
                expected = "a number, a list or an expression string" \
                    if kind in NUMERIC_KINDS else "a string"
                raise ParameterError(f"expected {expected}, got a mapping",
                                     **location_fields(where))
            mode = "numeric" if kind in MAPPING_KINDS or kind in PORT_KINDS else "eq"
        elif kind in MAPPING_KINDS and value is not None:
            raise ParameterError("expected a mapping of names to numbers or expressions, "
                                 "such as {k: 2, m: \"2*m0\"}", **location_fields(where))
        elif kind in NUMERIC_KINDS:
            mode = "numeric"
        elif kind in PORT_KINDS:
            mode = "eq" if isinstance(value, list) else "numeric"
        elif kind in LITERAL_KINDS:
            if kind != "expr" and _string_reference(value, env) is not None:
                value = _string_reference(value, env)
            if isinstance(value, str) and kind in PATH_KINDS:
                return resolve_path(value, base_dir)
            return to_plain(value)
        else:
            mode = "eq"
        result = _block_tree(value, mode, env, where)
    except BlocksimError as err:
        raise err.located(block=block, param=param)
    result = to_plain(result)
    if (kind == "int" or kind in PORT_KINDS) and isinstance(result, float) \
            and result.is_integer():
        result = int(result)
    if kind == "bool" and isinstance(result, (int, float)) and not isinstance(result, bool) \
            and result in (0, 1):
        result = bool(result)
    return result


def _block_tree(value, mode, env, where):
    """Evaluate the expression strings of a block parameter value.

    ``mode``: ``"numeric"`` (every string is an expression) or ``"eq"``
    (only strings starting with ``=``).
    """
    if isinstance(value, str):
        if mode == "numeric" or value.lstrip().startswith("="):
            result = evaluate_expression(value, env, where)
            if isinstance(result, str):
                raise ParameterError(f"expected a number, got the string parameter "
                                     f"{value.strip().lstrip('=').strip()!r} "
                                     f"(= {excerpt(result)})", **location_fields(where))
            return result
        return value
    if isinstance(value, list):
        marks = getattr(value, "item_where", None)
        return [_block_tree(v, mode, env, marks[i] if marks else where)
                for i, v in enumerate(value)]
    if isinstance(value, dict):
        marks = getattr(value, "value_where", None)
        return {k: _block_tree(v, mode, env, marks[k] if marks else where)
                for k, v in value.items()}
    return value


def resolve_path(text, base_dir):
    """``text`` relative to ``base_dir`` (absolute paths and ``~`` unchanged)."""
    path = os.path.expanduser(text)
    if base_dir is not None and not os.path.isabs(path):
        path = os.path.normpath(os.path.join(base_dir, path))
    return path


# ---------------------------------------------------------------------------
# Scopes and layers
# ---------------------------------------------------------------------------

class _Later:
    """The parameters defined below position ``k``: name -> where (a lazy view)."""

    def __init__(self, defs, index, k):
        self.defs, self.index, self.k = defs, index, k

    def __contains__(self, name):
        return self.index.get(name, -1) > self.k

    def __getitem__(self, name):
        if name not in self:
            raise KeyError(name)
        return self.defs[name].where


@dataclass
class Definition:
    """One parameter definition: its raw YAML value and where it came from.

    ``evaluated`` is true for a value already computed elsewhere (a
    subsystem binding, evaluated in the parent's scope).
    """

    value: object
    where: dict = field(default_factory=dict)
    origin: str = "file"
    evaluated: bool = False


class ElementTally:
    """The numbers held by the evaluated parameters of one load, every scope together.

    Charged against :attr:`~blocksim.limits.Limits.max_total_elements` as each
    value is computed, so a file of many large parameters (each within the
    per-value limit) is refused after at most that many numbers, before the rest
    are made.
    """

    def __init__(self):
        self.total = 0

    def charge(self, value, where, name):
        """Count ``value``'s numbers; raise LimitError past the budget."""
        if isinstance(value, str):
            return
        self.total += int(np.size(value))
        allowed = _limits.current().max_total_elements
        if self.total > allowed:
            raise LimitError(f"parameter {excerpt(name)}: the diagram's parameters hold more "
                             f"than {allowed} numbers in all (limit max_total_elements)",
                             limit="max_total_elements", needed=self.total, allowed=allowed,
                             **location_fields(where))


class Scope:
    """The ordered parameters of one diagram or subsystem.

    Parameters
    ----------
    label : str
        How messages name the scope (``"file"``, ``"subsystem 'plant'"``).
    """

    def __init__(self, label="file"):
        self.label = label
        self.defs: dict[str, Definition] = {}
        self.values: dict[str, object] = {}
        #: Names of the string parameters (declared as quoted literals).
        self.strings: set[str] = set()

    def define(self, name, value, where, key_where=None):
        """Add a definition from the ``parameters:`` section."""
        check_name(name, key_where or where)
        self.defs[name] = Definition(value, where)
        if string_literal(value) is not None:
            self.strings.add(name)

    def override(self, name, value, where=None, *, origin, evaluated=False, hint=""):
        """Replace the definition of an existing parameter (a layer).

        Raises
        ------
        ParameterError
            ``name`` is not a parameter of this scope.
        """
        if name not in self.defs:
            known = (f" (it has {', '.join(repr(n) for n in self.defs)})" if self.defs
                     else " (it has no parameters)")
            raise ParameterError(
                f"{origin} sets unknown parameter {excerpt(name)}: the {self.label} declares no such "
                f"parameter" + (did_you_mean(name, self.defs) or known) + hint,
                **location_fields(where))
        self.defs[name] = Definition(value, where or self.defs[name].where, origin, evaluated)

    def resolve(self, tally=None):
        """Evaluate every definition in order; return ``{name: value}``.

        ``tally`` (an :class:`ElementTally`) counts the numbers they hold.
        """
        env = {}
        names = list(self.defs)
        index = {n: k for k, n in enumerate(names)}
        for k, name in enumerate(names):
            d = self.defs[name]
            if d.value is None:
                raise ParameterError(
                    f"parameter {excerpt(name)} of the {self.label} has no value (null): it must be "
                    f"given by a variant, an override or, for a subsystem, the block's "
                    f"'parameters:'", **location_fields(d.where))
            if isinstance(d.value, str) and name in self.strings:
                value = d.value if d.evaluated else string_value(d.value, env, d.where,
                                                                 name=name)
            elif d.evaluated:
                value = normalize(d.value, d.where, f"parameter {excerpt(name)}")
            else:
                later = _Later(self.defs, index, k)  # read only on an error: O(1) here
                value = parameter_value(d.value, env, d.where, name=name, later=later)
            if tally is not None:
                tally.charge(value, d.where, name)
            env[name] = value
        self.values = env
        return env
