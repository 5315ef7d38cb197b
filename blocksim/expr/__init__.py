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

Modules
-------
:mod:`~blocksim.expr.limits`
    The size limits and the checks that enforce them.
:mod:`~blocksim.expr.functions`
    The whitelisted functions and constants.
:mod:`~blocksim.expr.validate`
    Parsing and the whitelist check: :func:`validated_tree` gives the
    validated :mod:`ast` tree (for a code generator).
:mod:`~blocksim.expr.compiler`
    The validated tree turned into closures.
:mod:`~blocksim.expr.emit`, :mod:`~blocksim.expr.emit_runtime`
    The validated tree of a scalar expression written as Python source (for
    the generated back ends), and the helpers that source calls.
This module holds the API: :func:`compile_expr`, :class:`Expr`,
:func:`evaluate`.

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
from collections.abc import Iterable, Mapping
from functools import lru_cache
from types import MappingProxyType
from typing import Any

from ..errors import ExpressionError
from .compiler import compile_tree, failed
from .functions import (CONSTANTS, ELEMENTWISE, FUNCTION_DOCS, FUNCTION_SIGNATURES,
                        FUNCTIONS)
from .limits import (MAX_DEPTH, MAX_ELEMENTS, MAX_INT_BITS, MAX_NODES, MAX_SOURCE_LENGTH,
                     MAX_WORK)
from .validate import parse, validated_tree

__all__ = [
    "Expr",
    "compile_expr",
    "evaluate",
    "validated_tree",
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
    bound : Mapping[str, Any]
        The ``bound`` values it was compiled with (read-only; empty if none),
        so that a code generator (:mod:`blocksim.expr.emit`) resolves names
        exactly as the compiler did.
    """

    __slots__ = ("source", "names", "_bound", "_func")

    def __init__(self, source, names, func, bound=None):
        self.source = source
        self.names = names
        self._bound = dict(bound or {})
        self._func = func

    @property
    def bound(self):
        return MappingProxyType(self._bound)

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
            raise failed("evaluation", "", exc) from exc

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
    tree, src = parse(source)
    if isinstance(names, str):
        raise TypeError("names must be an iterable of names, not a string")
    name_set = None if names is None else frozenset(names)
    func, free = compile_tree(tree, src, name_set, bound)
    return Expr(source, free, func, bound)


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
