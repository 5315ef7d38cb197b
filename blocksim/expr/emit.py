"""Python source for a scalar expression, emitted from its validated tree.

A compiled back end turns a plan into one Python module (run by CPython, or
the same source compiled with ``numba.njit``). The expressions of its blocks
(``Function``'s ``expression``, ``NonlinearSystem``'s ``f``/``h``, ``let``
definitions) become Python source here: :func:`emit` gives the source of one
**scalar** expression, with the values :meth:`blocksim.expr.Expr.evaluate`
gives, or raises :class:`NotEmittable` so that the caller keeps calling the
block's Python method for it.

API
---
``emit(expr, bind, *, widths=None, numpy_names=()) -> str``

``expr`` is an :class:`~blocksim.expr.Expr` (from
:func:`~blocksim.expr.compile_expr`). ``bind(name, index)`` is the caller's:
it returns the source fragment of the value of a free variable of ``expr``
(a name in ``expr.names``): ``index`` is ``None`` for a bare ``name`` and an
``int`` for ``name[k]`` with ``k`` a constant integer index (``x[0]``,
``u[-1]``, ``x[1 + 1]``). Without ``widths`` the index is passed as written
(after constant folding), so it may be negative; with ``widths`` (a mapping
``name -> width``) an index of a listed name is checked (``-width <= k <
width``, else :class:`NotEmittable`, since the evaluator would raise
``IndexError``) and passed normalised to ``0 <= k < width``. ``bind`` may
raise :class:`NotEmittable` itself (a variable it cannot give as a scalar:
a bare name is a scalar for the evaluator only if the caller passes it as
one, see :meth:`~blocksim.expr.Expr.scalar_safe`). A fragment may appear
several times in the emitted source (``x*x`` for ``x**2``, ``a / b if b
else ...``): it must be cheap and free of side effects (a local name, a
constant subscript). Fragments evaluate to Python floats (CPython) or
``float64`` (numba); numpy ``float64`` values work in CPython too (a boolean
operand of arithmetic is passed through ``int()``, so a numpy bool at run
time counts as Python's).

Name resolution is the compiler's: a name in ``expr.names`` is a variable
(so a signal called ``e`` shadows Euler's number, and ``bind("e", None)`` is
asked for it); otherwise a name in ``expr.bound`` (the constants it was
compiled with) or in :data:`~blocksim.expr.CONSTANTS` is a constant.

Semantics
---------
The reference is :meth:`Expr.evaluate` with Python floats for the variables
(what the blocks pass for width-1 inputs and index-only vectors);
``numpy_names`` lists the variables the evaluator sees as numpy ``float64``
(array elements) instead. Values agree exactly (or within the last bits of
the ``math`` and numpy elementary functions, which may differ by an ulp),
including ``-0.0``, ``inf`` and ``nan``:

* subexpressions without variables are evaluated now **by the evaluator
  itself** (the closure compiler) and emitted as literals; an ``and``/``or``
  operand or an ``if`` condition that is such a constant is decided now, as
  Python decides it at run time (``True or x`` is ``True``);
* ``+ - *`` and comparisons are emitted inline; ``/ // %`` inline when the
  divisor is a non-zero constant, else with a test of the divisor
  (``a / b if b else _rt_div0(a, b)``) or a helper; ``**`` is a product for
  the exponent 2 and a helper otherwise (CPython raises on overflow, on
  ``0.0**-1`` and goes complex for ``(-8.0)**0.5``; numpy gives inf/nan);
* functions are taken from a fixed table (see :data:`SUPPORTED_FUNCTIONS`)
  mapping to ``math`` functions or the helpers of
  :mod:`~blocksim.expr.emit_runtime`, with numpy's values for special
  arguments (``sqrt(-1)`` nan, ``log(0)`` -inf, ``sin(inf)`` nan,
  ``sign(-0.0)`` 0.0, ``round`` half to even by numpy's ``rint(x*10**d)/10**d``,
  ``minimum`` nan-propagating...);
* Python integers and booleans keep their meaning: ``(x > 0) - (x < 0)`` is
  an integer, its magnitude bounded statically; arithmetic on integers that
  could exceed ``2**53`` (where CPython's exact integers, numba's int64 and
  float comparisons stop agreeing) is not emitted. Integer ``**`` needs a
  constant exponent, integer ``//`` and ``%`` a non-zero constant divisor.

Under numba, a value that may be an integer or a float (``x if c else 0``,
``c or y``) has the float type, so an integer zero becomes ``0.0``; the few
operations that tell ``0`` from ``0.0`` by the sign of the result are not
emitted on such values (see below), so CPython and numba agree with the
evaluator there too.

Not emitted (:class:`NotEmittable`): anything that is not a scalar (list and
tuple values, slices, ``A[i, j]``, variables indexed by a variable, a
non-scalar constant used by a variable part, ``@``), array functions
(``array``, ``dot``, ``sum``...), ``int()``, keyword arguments other than
``round``'s constant ``decimals``, and the corners where the evaluator's
numpy semantics are not plain scalar arithmetic: arithmetic on numpy booleans
(``(sin(x) > 0) + (cos(x) > 0)`` is a logical or in numpy), elementwise
functions of booleans (numpy computes ``sin(True)`` in float16), integer
``//``/``%`` by a non-constant, integer powers with a variable exponent,
``-v``, ``v * k`` and ``v // k``/``v % k`` for a ``v`` that may be an
integer or a float and an integer ``k`` that may be negative (the sign of a
zero: ``-(x if c else 0)`` is ``0`` for the evaluator, ``-0.0`` in numba),
``sat(x, k)`` with an integer limit that is not a non-zero constant (for the
same reason), ``sat`` of a non-float ``x``, ``where(...) ** y`` for ``y``
not a constant other than ``0.5`` (the value of ``where`` is a 0-d array, and
numpy's array power takes ``sqrt`` for the exponent ``0.5``), integers
beyond ``2**53``, ``None``, and constant subexpressions that fail (the
evaluator raises each time).

Safety
------
The guarantees of the evaluator hold unchanged, because no text of the
expression reaches :func:`compile` or :func:`exec`:

* the tree is made by :func:`blocksim.expr.validate.parse` from
  ``expr.source``, the same parser and whitelist the evaluator uses, so a
  hand-made ``Expr`` with a hostile source is refused exactly as
  :func:`~blocksim.expr.compile_expr` refuses it (``ExpressionError``);
* every node is emitted by this module, one validated node type at a time
  (numbers, variables, ``+ - * / // % **``, unary ``+ - not``, comparisons,
  ``and``/``or``, ``if``-``else``, constant subscripts of variables, calls);
  anything else is refused;
* literals are formatted here from exact ``int``/``float``/``bool`` values
  (``float.__repr__``), never copied from the source; ``inf``/``nan`` are the
  runtime names ``_rt_inf``/``_rt_nan``;
* variables reach the output only as the caller's ``bind`` fragments;
* function names come only from the fixed table here (``_rt_*`` names of
  :mod:`~blocksim.expr.emit_runtime`); the callee of a call is looked up by
  its validated name, never emitted as written;
* constant subexpressions are evaluated by the evaluator's own closure
  compiler, within its size limits.

The emitted source is compiled once here (``compile``, not run) only to refuse
output nested beyond Python's parser limits.
"""

from __future__ import annotations

import ast
import functools
import math
import re
from collections.abc import Callable, Iterable, Mapping

import numpy as np

from ..errors import ExpressionError
from . import Expr
from .compiler import index_part, compile_tree
from .emit_runtime import RUNTIME_NAMES, runtime_namespace
from .functions import CONSTANTS, FUNCTION_SIGNATURES, FUNCTIONS
from .limits import Refusal
from .validate import parse, refusal

__all__ = ["emit", "NotEmittable", "SUPPORTED_FUNCTIONS", "RUNTIME_NAMES", "runtime_namespace"]


class NotEmittable(Exception):
    """The expression (or a part of it) has no scalar Python source here.

    The caller falls back to evaluating the block's expression with
    :meth:`~blocksim.expr.Expr.evaluate`. ``reason`` says what was not
    emittable.
    """

    def __init__(self, reason):
        super().__init__(reason)
        self.reason = reason


#: Largest integer magnitude emitted: up to 2**53 CPython ints, numba int64
#: and their float conversions all agree.
_INT_LIMIT = 2 ** 53

# Python precedence levels (higher binds tighter).
_P_IF, _P_OR, _P_AND, _P_NOT, _P_CMP = 1, 2, 3, 4, 5
_P_ADD, _P_MUL, _P_UNARY, _P_POW, _P_ATOM = 10, 11, 12, 13, 15

#: A fragment that needs no parentheses.
_PLAIN_FRAGMENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\[[0-9]+\])?")
#: Longest operand source duplicated by ``a / b if b else ...``.
_DUPLICATE_LIMIT = 80

_BOOLS = frozenset("bB")
_FLOATS = frozenset("fF")
_F, _B = frozenset("f"), frozenset("b")

_UNARY_FUNCTIONS = {
    "sin": "_rt_sin", "cos": "_rt_cos", "tan": "_rt_tan", "arcsin": "_rt_arcsin",
    "arccos": "_rt_arccos", "arctan": "_rt_arctan", "sinh": "_rt_sinh", "cosh": "_rt_cosh",
    "tanh": "_rt_tanh", "exp": "_rt_exp", "log": "_rt_log", "log10": "_rt_log10",
    "log2": "_rt_log2", "sqrt": "_rt_sqrt",
}
_DEGREES = {"deg2rad": math.pi / 180.0, "rad2deg": 180.0 / math.pi}

#: The whitelisted functions :func:`emit` emits (for scalar arguments).
SUPPORTED_FUNCTIONS = frozenset((
    *_UNARY_FUNCTIONS, *_DEGREES, "abs", "sign", "floor", "ceil", "round", "arctan2",
    "hypot", "minimum", "maximum", "min", "max", "clip", "sat", "where", "float"))


class _Val:
    """An emitted subexpression.

    ``atoms``: the types its value may have in the evaluator, each one of
    ``b i f`` (Python bool, int, float) or ``B I F`` (numpy bool_, int64,
    float64). ``bound``: a bound of the magnitude of its integer values.
    ``simple``: a literal or a ``bind`` fragment (may be duplicated).
    ``const``: the Python value of a literal, else None. ``zero_d``: a 0-d
    numpy array in the evaluator (the value of ``where``).
    """

    __slots__ = ("src", "prec", "atoms", "bound", "simple", "const", "zero_d")

    def __init__(self, src, prec, atoms, bound=0, simple=False, const=None, zero_d=False):
        self.src = src
        self.prec = prec
        self.atoms = frozenset(atoms)
        self.bound = bound
        self.simple = simple
        self.const = const
        self.zero_d = zero_d

    @property
    def intish(self):
        return not (self.atoms & _FLOATS)

    @property
    def floaty(self):
        return self.atoms <= _FLOATS

    @property
    def numpy(self):
        return any(a.isupper() for a in self.atoms)

    @property
    def mixed(self):
        """May be an int (or bool) or a float: numba gives it the float type."""
        return bool(self.atoms & _FLOATS) and bool(self.atoms - _FLOATS)


def _wrap(v, prec):
    return v.src if v.prec >= prec else f"({v.src})"


def _check_int(value):
    if abs(value) > _INT_LIMIT:
        raise NotEmittable(f"integer {value if abs(value) < 10**30 else '...'} is beyond "
                           f"2**53 (CPython, numba and float arithmetic would disagree)")


def _literal(value, zero_d=False):
    """A literal for an exact scalar value of the evaluator (else NotEmittable)."""
    t = type(value)
    if t is np.ndarray:
        if value.ndim == 0 and value.dtype in (np.float64, np.int64, np.bool_):
            return _literal(value[()], zero_d=True)
        raise NotEmittable(f"value of shape {value.shape} is not a scalar")
    if t is bool or t is np.bool_:
        b = bool(value)
        return _Val("True" if b else "False", _P_ATOM, "B" if t is np.bool_ else "b", 1,
                    True, b, zero_d)
    if t is int or t is np.int64:
        v = int(value)
        _check_int(v)
        return _Val(int.__repr__(v), _P_ATOM if v >= 0 else _P_UNARY,
                    "I" if t is np.int64 else "i", abs(v), True, v, zero_d)
    if t is float or t is np.float64:
        v = float(value)
        atoms = "F" if t is np.float64 else "f"
        if v != v:
            return _Val("_rt_nan", _P_ATOM, atoms, 0, True, v, zero_d)
        if v in (math.inf, -math.inf):
            return _Val("_rt_inf" if v > 0 else "-_rt_inf", _P_ATOM if v > 0 else _P_UNARY,
                        atoms, 0, True, v, zero_d)
        text = float.__repr__(v)
        return _Val(text, _P_UNARY if text.startswith("-") else _P_ATOM, atoms, 0, True, v,
                    zero_d)
    if value is None:
        raise NotEmittable("None is not a number")
    if isinstance(value, (list, tuple)):
        raise NotEmittable(f"a {t.__name__} is not a scalar")
    raise NotEmittable(f"a value of type {t.__name__} is not emitted")


def _float_literal(value):
    return _literal(float(value))


def _power_of_ten(n):
    """numpy's ``power_of_ten(n)`` (the factor of ``round``), as a float."""
    table = (1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8)
    if n < 9:
        return table[n]
    r = 1e9
    for _ in range(min(n, 400) - 9):   # inf long before 400
        r *= 10.0
    return r


@functools.lru_cache(maxsize=1024)
def _parsed(source):
    """:func:`~blocksim.expr.validate.parse`, once per source (the emitter only reads
    the tree; every generated module of a plan emits the same expressions)."""
    return parse(source)


class _Emitter:
    def __init__(self, expr, bind, widths, numpy_names):
        tree, self.src = _parsed(expr.source)   # the evaluator's parser and whitelist
        self.tree = tree
        self.names = frozenset(expr.names)
        bound = getattr(expr, "bound", None)
        self.bound = dict(bound) if bound else {}
        self.bind = bind
        self.widths = dict(widths) if widths else {}
        self.numpy_names = frozenset(numpy_names)
        self.variable = {}   # id(node) -> whether the subtree reads a variable
        self._scan(tree.body)

    # --- resolution -----------------------------------------------------------

    def _scan(self, node):
        """Resolve names as the compiler does; mark subtrees that read variables."""
        kind = type(node)
        if kind is ast.Name:
            name = node.id
            if name in self.names:
                found = True
            elif name in self.bound or name in CONSTANTS:
                found = False
            elif name in FUNCTIONS:
                raise refusal(self.src, node, f"function '{name}' can only be called, as "
                                              f"{FUNCTION_SIGNATURES[name]}")
            else:
                raise refusal(self.src, node, f"unknown name '{name}'")
        else:
            if kind is ast.Call:
                children = [*node.args, *(kw.value for kw in node.keywords)]
            else:
                children = ast.iter_child_nodes(node)
            found = False
            for child in children:
                found |= self._scan(child)
        self.variable[id(node)] = found
        return found

    # --- constants --------------------------------------------------------------

    def _value(self, node):
        """The evaluator's value of a subtree without variables."""
        try:
            with np.errstate(all="ignore"):
                func, _ = compile_tree(ast.Expression(body=node), self.src, frozenset(),
                                       self.bound)
                return func({})
        except ExpressionError as exc:
            raise NotEmittable(f"constant subexpression '{self.src.segment(node)}' fails "
                               f"when evaluated: {exc}") from None

    def _fold(self, node):
        return _literal(self._value(node))

    # --- nodes ------------------------------------------------------------------

    def emit(self, node):
        if not self.variable[id(node)]:
            return self._fold(node)
        method = getattr(self, "_emit_" + type(node).__name__, None)
        if method is None:
            what = {"List": "a list", "Tuple": "a tuple"}.get(type(node).__name__,
                                                              type(node).__name__)
            raise NotEmittable(f"{what} is not a scalar: '{self.src.segment(node)}'")
        return method(node)

    def _bind(self, name, index):
        fragment = self.bind(name, index)
        if not isinstance(fragment, str):
            raise TypeError(f"bind({name!r}, {index!r}) must return a str, got "
                            f"{type(fragment).__name__}")
        if not _PLAIN_FRAGMENT.fullmatch(fragment):
            fragment = f"({fragment})"
        return _Val(fragment, _P_ATOM, "F" if name in self.numpy_names else "f", 0, True)

    def _emit_Name(self, node):
        return self._bind(node.id, None)

    def _emit_Subscript(self, node):
        value, index = node.value, node.slice
        if type(index) in (ast.Slice, ast.Tuple):
            raise NotEmittable(f"'{self.src.segment(node)}': slices and multi-dimensional "
                               f"indices do not give a scalar")
        if type(value) is not ast.Name or value.id not in self.names:
            raise NotEmittable(f"'{self.src.segment(node)}': only a variable can be indexed")
        if self.variable[id(index)]:
            raise NotEmittable(f"'{self.src.segment(node)}': the index is not a constant")
        try:
            k = index_part(self._value(index))
        except Refusal as exc:
            raise ExpressionError(f"indexing failed{self.src.at(node)}: {exc}") from None
        name = value.id
        width = self.widths.get(name)
        if width is not None:
            if not -width <= k < width:
                raise NotEmittable(f"index {k} is out of range for '{name}' of width {width}")
            k %= width
        return self._bind(name, k)

    # --- operators ----------------------------------------------------------------

    def _operand(self, v):
        """An arithmetic operand: booleans as ints (the same in Python arithmetic,
        and robust to numpy bools at run time)."""
        if v.atoms <= _BOOLS:
            if v.const is not None:   # (the atoms stay: a numpy bool is refused later)
                return _Val(str(int(v.const)), _P_ATOM, v.atoms, 1, True, int(v.const))
            return _Val(f"_rt_int({v.src})", _P_ATOM, v.atoms, 1, False)
        return v

    def _to_float(self, v):
        """``v`` as the float numpy or CPython converts it to (ints exactly)."""
        if v.floaty:
            return v
        if v.const is not None:
            return _float_literal(v.const)
        if v.intish:
            return _Val(f"{_wrap(v, _P_ADD)} + 0.0", _P_ADD, "f")
        return _Val(f"_rt_float({v.src})", _P_ATOM, "f")

    def _combine(self, sym, a, b):
        """Result atoms of ``a sym b`` and whether integer (int/bool) pairs occur."""
        atoms = set()
        intint = False
        for x in a.atoms:
            for y in b.atoms:
                numpy = x.isupper() or y.isupper()
                if x in _BOOLS and y in _BOOLS and numpy:
                    raise NotEmittable(f"operator '{sym}' on numpy booleans (numpy's boolean "
                                       f"arithmetic is not Python's)")
                if x in _FLOATS or y in _FLOATS or sym == "/":
                    atoms.add("F" if numpy else "f")
                    if x not in _FLOATS and y not in _FLOATS:
                        intint = True
                else:
                    atoms.add("I" if numpy else "i")
                    intint = True
        return atoms, intint

    def _emit_BinOp(self, node):
        op = type(node.op)
        if op is ast.MatMult:
            raise NotEmittable("'@' is a matrix product")
        a = self.emit(node.left)
        b = self.emit(node.right)
        if op is ast.Pow:
            return self._power(a, b)
        a, b = self._operand(a), self._operand(b)
        sym = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.FloorDiv: "//",
               ast.Mod: "%"}[op]
        atoms, intint = self._combine(sym, a, b)
        if sym in "+-":
            bound = a.bound + b.bound
        elif sym == "*":
            bound = a.bound * b.bound
        elif sym == "//":
            bound = a.bound
        else:
            bound = b.bound if sym == "%" else 0
        int_result = any(x in "iI" for x in atoms)
        if int_result:
            _check_int(bound)
        self._zero_sign(sym, a, b)
        if sym in ("+", "-", "*"):
            prec = _P_ADD if sym in "+-" else _P_MUL
            return _Val(f"{_wrap(a, prec)} {sym} {_wrap(b, prec + 1)}", prec, atoms, bound)
        divisor = b.const
        nonzero_constant = divisor is not None and divisor != 0   # nan and inf included
        if sym != "/" and intint and not (nonzero_constant and type(divisor) is int):
            raise NotEmittable(f"integer '{sym}' by a divisor that is not a non-zero "
                               f"constant integer")
        inline = f"{_wrap(a, _P_MUL)} {sym} {_wrap(b, _P_MUL + 1)}"
        if nonzero_constant:
            return _Val(inline, _P_MUL, atoms, bound)
        helper = {"/": "_rt_div", "//": "_rt_floordiv", "%": "_rt_mod"}[sym]
        if b.simple and len(a.src) <= _DUPLICATE_LIMIT:
            zero = "_rt_nan" if sym == "%" else f"_rt_div0({a.src}, {b.src})"
            return _Val(f"{inline} if {_wrap(b, _P_OR)} else {zero}", _P_IF, atoms, bound)
        return _Val(f"{helper}({a.src}, {b.src})", _P_ATOM, atoms, bound)

    def _zero_sign(self, sym, a, b):
        """Refuse where an integer zero and ``+0.0`` give zeros of different signs.

        numba gives a value that may be an int or a float (``x if c else 0``)
        the float type, so its integer zero becomes ``0.0``; Python keeps
        ``0``. Only these operations tell them apart (``-0`` is ``0``,
        ``-0.0`` is ``-0.0``; ``0 * -2`` is ``0``, ``0.0 * -2`` is ``-0.0``).
        """
        def signed(v):   # may be a negative integer
            return not v.floaty and not v.atoms <= _BOOLS and \
                not (v.const is not None and v.const >= 0)
        if sym == "-unary":
            if a.mixed:
                raise NotEmittable("'-' of a value that may be an integer or a float (the "
                                   "sign of a zero would differ under numba)")
        elif sym == "*":
            if (a.mixed and signed(b)) or (b.mixed and signed(a)):
                raise NotEmittable("'*' of a value that may be an integer or a float by an "
                                   "integer (the sign of a zero would differ under numba)")
        elif sym in ("//", "%"):
            if a.mixed and b.const is not None and not b.floaty and b.const < 0:
                raise NotEmittable(f"'{sym}' of a value that may be an integer or a float "
                                   f"by a negative integer (the sign of a zero would differ "
                                   f"under numba)")

    def _power(self, a, b):
        if a.zero_d and (b.const is None or b.const == 0.5):
            raise NotEmittable("'**' of a where() value: numpy's array power uses sqrt for "
                               "the exponent 0.5")
        a, b = self._operand(a), self._operand(b)
        k = b.const
        pairs = [(x, y) for x in a.atoms for y in b.atoms]
        intint = any(x not in _FLOATS and y not in _FLOATS for x, y in pairs)
        floaty = any(x in _FLOATS or y in _FLOATS for x, y in pairs)
        for x, y in pairs:
            if x in _BOOLS and y in _BOOLS and (x.isupper() or y.isupper()):
                raise NotEmittable("operator '**' on numpy booleans")
        atoms = {("F" if x.isupper() or y.isupper() else "f")
                 for x, y in pairs if x in _FLOATS or y in _FLOATS}
        bound = 0
        if intint:
            if type(k) is not int:
                raise NotEmittable("integer power with an exponent that is not a constant "
                                   "integer")
            numpy = any(x.isupper() or y.isupper() for x, y in pairs
                        if x not in _FLOATS and y not in _FLOATS)
            if k >= 0:
                if a.bound > 1 and k * math.log2(a.bound) > 53:
                    raise NotEmittable("integer power beyond 2**53")
                bound = a.bound ** k   # (0 or 1 to any power is quick)
                atoms.add("I" if numpy else "i")
            elif numpy:
                raise NotEmittable("numpy integers to negative integer powers are an error")
            else:
                atoms.add("f")   # CPython: int ** negative int is a float power
        if not floaty:                       # integers only
            if k >= 0:
                if k == 2 and a.simple:
                    return _Val(f"{_wrap(a, _P_MUL)} * {_wrap(a, _P_MUL + 1)}", _P_MUL, atoms,
                                bound)
                return _Val(f"{_wrap(a, _P_POW + 1)} ** {b.src}", _P_POW, atoms, bound)
            return _Val(f"_rt_pow({self._to_float(a).src}, {_float_literal(k).src})",
                        _P_ATOM, atoms)
        if not intint:                       # floats (at least one float per pair)
            fa = self._to_float(a) if a.intish else a
            fb = self._to_float(b) if b.intish else b
            if k is not None and k == 2:     # x**2 is exactly x*x (and never raises)
                if fa.simple:
                    return _Val(f"{_wrap(fa, _P_MUL)} * {_wrap(fa, _P_MUL + 1)}", _P_MUL,
                                atoms)
                return _Val(f"_rt_sq({fa.src})", _P_ATOM, atoms)
            if k is not None and k in (3, 4) and type(k) is int and fa.simple:
                # a product, within two roundings of C pow (which a libm call costs
                # ten times more for); signs of zero, inf and nan as pow gives them
                f = _wrap(fa, _P_MUL + 1)
                return _Val(" * ".join([f] * k), _P_MUL, atoms)
            return _Val(f"_rt_pow({fa.src}, {fb.src})", _P_ATOM, atoms)
        # A base that may be an int or a float, a constant integer exponent: a
        # float exponent (numba's float ** int64 is an integer-power loop) gives
        # the same values; an int result becomes a float one, which the result
        # (an int-or-float value) allows.
        return _Val(f"_rt_pow({a.src}, {_float_literal(k).src})", _P_ATOM, atoms, bound)

    def _emit_UnaryOp(self, node):
        v = self.emit(node.operand)
        if type(node.op) is ast.Not:
            return _Val(f"not {_wrap(v, _P_NOT)}", _P_NOT, "b")
        sym = "-" if type(node.op) is ast.USub else "+"
        if "B" in v.atoms:
            raise NotEmittable(f"operator '{sym}' of a numpy boolean is an error")
        if sym == "-":
            self._zero_sign("-unary", v, None)
        v = self._operand(v)
        atoms = {"i" if x == "b" else x for x in v.atoms}
        return _Val(f"{sym}{_wrap(v, _P_UNARY)}", _P_UNARY, atoms, v.bound)

    def _emit_Compare(self, node):
        values = [self.emit(node.left)] + [self.emit(c) for c in node.comparators]
        syms = {ast.Eq: "==", ast.NotEq: "!=", ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">",
                ast.GtE: ">="}
        atoms = set()
        for left, right in zip(values, values[1:]):
            numpy = left.numpy or right.numpy
            plain = any(x.islower() for x in left.atoms) and \
                any(y.islower() for y in right.atoms)
            if numpy:
                atoms.add("B")
            if plain:
                atoms.add("b")
        parts = [_wrap(values[0], _P_CMP + 1)]
        for op, v in zip(node.ops, values[1:]):
            parts.append(f"{syms[type(op)]} {_wrap(v, _P_CMP + 1)}")
        return _Val(" ".join(parts), _P_CMP, atoms)

    def _emit_BoolOp(self, node):
        is_and = type(node.op) is ast.And
        values = []
        for child in node.values:
            v = self.emit(child)
            if v.const is not None:      # decided now, as Python decides it at run time
                if bool(v.const) is not is_and:
                    values.append(v)     # returned if reached: the rest is never evaluated
                    break
                if child is not node.values[-1]:
                    continue             # never returned (unless last): skipped
            values.append(v)
        if len(values) == 1:
            return values[0]
        prec = _P_AND if is_and else _P_OR
        word = " and " if is_and else " or "
        return _Val(word.join(_wrap(v, prec + 1) for v in values), prec,
                    set().union(*(v.atoms for v in values)), max(v.bound for v in values),
                    zero_d=any(v.zero_d for v in values))

    def _emit_IfExp(self, node):
        test = self.emit(node.test)
        if test.const is not None:       # a constant condition: its branch only
            return self.emit(node.body if test.const else node.orelse)
        body, orelse = self.emit(node.body), self.emit(node.orelse)
        return _Val(f"{_wrap(body, _P_OR)} if {_wrap(test, _P_OR)} else {_wrap(orelse, _P_IF)}",
                    _P_IF, body.atoms | orelse.atoms, max(body.bound, orelse.bound),
                    zero_d=body.zero_d or orelse.zero_d)

    # --- calls ------------------------------------------------------------------

    def _emit_Call(self, node):
        name = node.func.id
        if name not in SUPPORTED_FUNCTIONS:
            raise NotEmittable(f"{name}() is not emitted (only the scalar functions "
                               f"{', '.join(sorted(SUPPORTED_FUNCTIONS))})")
        keywords = {kw.arg: kw.value for kw in node.keywords}
        if keywords and not (name == "round" and set(keywords) == {"decimals"}):
            raise NotEmittable(f"keyword arguments of {name}() are not emitted")
        if name == "round":
            return self._round(node, keywords)
        args = [self.emit(a) for a in node.args]
        if name in _UNARY_FUNCTIONS:
            x, = args
            self._no_bools(name, x)
            x = self._to_float(x) if x.intish else x
            return _Val(f"{_UNARY_FUNCTIONS[name]}({x.src})", _P_ATOM, "F")
        if name in _DEGREES:
            x, = args
            self._no_bools(name, x)
            return _Val(f"{_wrap(x, _P_MUL)} * {float.__repr__(_DEGREES[name])}", _P_MUL, "F")
        if name in ("abs", "sign", "floor", "ceil"):
            return self._kind_preserving(name, args[0])
        if name in ("arctan2", "hypot"):
            for x, y in ((x, y) for x in args[0].atoms for y in args[1].atoms):
                if x in _BOOLS and y in _BOOLS:
                    raise NotEmittable(f"{name}() of booleans (numpy computes it in float16)")
            fx, fy = (self._to_float(v) if not v.floaty else v for v in args)
            return _Val(f"_rt_{name}({fx.src}, {fy.src})", _P_ATOM, "F")
        if name in ("min", "max") and len(args) == 1:
            x, = args   # min(x) of a scalar: x itself, as a numpy scalar
            return _Val(x.src, x.prec, {a.upper() for a in x.atoms}, x.bound, x.simple,
                        x.const)
        if name in ("minimum", "maximum", "min", "max"):
            helper = "_rt_minimum" if name in ("minimum", "min") else "_rt_maximum"
            result = args[0]
            for other in args[1:]:
                atoms, (x, y) = self._promote(name, [result, other], bools_ok=True)
                result = _Val(f"{helper}({x.src}, {y.src})", _P_ATOM, atoms,
                              max(result.bound, other.bound))
            return result
        if name == "clip":
            atoms, xs = self._promote(name, args, bools_ok=False)
            return _Val(f"_rt_clip({', '.join(v.src for v in xs)})", _P_ATOM, atoms,
                        max(v.bound for v in args))
        if name == "sat":
            x, a = args
            if not x.atoms <= _FLOATS or x.zero_d:
                raise NotEmittable("sat(x, a) with an x that is not a float (the evaluator "
                                   "takes numpy's path)")
            if not a.atoms <= _FLOATS:
                # An int limit k is returned as the int k or -k (never 0 for k != 0:
                # then the float k gives the same values and signs of zeros).
                if a.const is None or a.const == 0 or a.zero_d or not a.atoms <= _B | {"i"}:
                    raise NotEmittable("sat(x, a) with a limit that is an integer but not "
                                       "a non-zero constant")
                a = _float_literal(a.const)
            return _Val(f"_rt_sat({x.src}, {a.src})", _P_ATOM, x.atoms | a.atoms)
        if name == "where":
            cond, a, b = args
            atoms, (a, b) = self._promote(name, [a, b], bools_ok=True)
            if cond.const is not None:
                chosen = a if cond.const else b
                return _Val(chosen.src, chosen.prec, atoms, chosen.bound, chosen.simple,
                            chosen.const, zero_d=True)
            return _Val(f"{_wrap(a, _P_OR)} if {_wrap(cond, _P_OR)} else {_wrap(b, _P_IF)}",
                        _P_IF, atoms, max(a.bound, b.bound), zero_d=True)
        assert name == "float", name
        x, = args
        if x.atoms == _F:
            return x
        if x.intish:
            return self._to_float(x)
        return _Val(f"_rt_float({x.src})", _P_ATOM, "f")

    def _no_bools(self, name, x):
        if x.atoms & _BOOLS:
            raise NotEmittable(f"{name}() of a boolean (numpy computes it in float16)")

    def _kind_preserving(self, name, x):
        """abs, sign, floor, ceil: numpy keeps integers integers."""
        if x.atoms & _BOOLS:
            raise NotEmittable(f"{name}() of a boolean (numpy gives a bool, float16 or an "
                               f"error)")
        if not (x.floaty or x.intish):
            raise NotEmittable(f"{name}() of a value that may be an int or a float")
        if x.floaty:
            return _Val(f"_rt_{name}({x.src})", _P_ATOM, "F")
        atoms = {"I"}
        if name == "abs":
            return _Val(f"_rt_abs({x.src})", _P_ATOM, atoms, x.bound)
        if name == "sign":
            return _Val(f"_rt_isign({x.src})", _P_ATOM, atoms, 1)
        return _Val(x.src, x.prec, atoms, x.bound, x.simple, x.const)   # floor/ceil of int

    def _promote(self, name, args, bools_ok):
        """numpy's result type of ``name(*args)``: float if any argument is a float.

        Returns the result atoms and the arguments converted to that type.
        """
        kinds = set()
        combos = [()]
        for v in args:
            combos = [c + (x,) for c in combos for x in v.atoms]
        for combo in combos:
            if all(x in _BOOLS for x in combo):
                if not bools_ok:
                    raise NotEmittable(f"{name}() of booleans only")
                kinds.add("B")
            elif any(x in _FLOATS for x in combo):
                kinds.add("F")
            else:
                kinds.add("I")
        if "F" in kinds and len(kinds) > 1:
            raise NotEmittable(f"{name}() whose result may be an int or a float")
        if kinds == {"F"}:
            args = [v if v.floaty else self._to_float(v) for v in args]
        return kinds, args

    def _round(self, node, keywords):
        if len(node.args) > 1:
            decimals = node.args[1]
        else:
            decimals = keywords.get("decimals")
        d = 0
        if decimals is not None:
            if self.variable[id(decimals)]:
                raise NotEmittable("round() with decimals that are not a constant")
            d = self._value(decimals)
            if type(d) is not int:
                raise NotEmittable("round() with decimals that are not an integer")
        x = self.emit(node.args[0])
        if not x.floaty:
            raise NotEmittable("round() of an integer or boolean")
        if d == 0:
            return _Val(f"_rt_rint({x.src})", _P_ATOM, "F")
        factor = _float_literal(_power_of_ten(abs(d)))
        helper = "_rt_round_mul" if d > 0 else "_rt_round_div"
        return _Val(f"{helper}({x.src}, {factor.src})", _P_ATOM, "F")


def emit(expr: Expr, bind: Callable[[str, int | None], str], *,
         widths: Mapping[str, int] | None = None,
         numpy_names: Iterable[str] = ()) -> str:
    """The Python source of a scalar expression, from its validated tree.

    Parameters
    ----------
    expr : Expr
        A compiled expression. Its ``source`` is parsed and validated again
        (the evaluator's parser and whitelist); its ``names`` and ``bound``
        resolve names as the compiler did.
    bind : callable
        ``bind(name, index) -> str``: the source of the value of variable
        ``name`` (``index`` ``None``) or of its element ``name[index]``
        (``index`` an ``int``; negative unless ``widths`` gives the width of
        ``name``). It may raise :class:`NotEmittable`.
    widths : mapping of str to int, optional
        Widths of indexed variables: their indices are checked and passed to
        ``bind`` as ``0 <= index < width``.
    numpy_names : iterable of str
        Variables the evaluator sees as numpy ``float64`` rather than Python
        floats (only the semantics of arithmetic on their comparisons
        differ).

    Returns
    -------
    str
        A Python expression using the ``bind`` fragments and the names of
        :data:`RUNTIME_NAMES` (values from :func:`runtime_namespace`); it runs
        in CPython and in ``numba.njit`` functions.

    Raises
    ------
    NotEmittable
        The expression or a part of it is not a scalar that is emitted here;
        ``reason`` says which.
    ExpressionError
        ``expr.source`` is refused by the validator (a hand-made hostile
        ``Expr``), or uses an unknown name, or a bad constant index.
    TypeError
        ``expr`` is not an :class:`Expr`, or ``bind`` returned a non-string.

    Examples
    --------
    >>> from blocksim.expr import compile_expr
    >>> expr = compile_expr("(1 + th)*u**3", names=["u"], bound={"th": 0.5})
    >>> emit(expr, lambda name, index: name)
    '1.5 * (u * u * u)'
    >>> f = compile_expr("-x[0] - (1 + u[1])*x[0]**3 + u[0] + u[2]", names=["x", "u"])
    >>> emit(f, lambda name, index: f"{name}{index}")
    '-x0 - (1 + u1) * (x0 * x0 * x0) + u0 + u2'
    """
    if not isinstance(expr, Expr):
        raise TypeError(f"expected an Expr (from compile_expr), got {type(expr).__name__}")
    if isinstance(numpy_names, str):
        raise TypeError("numpy_names must be an iterable of names, not a string")
    emitter = _Emitter(expr, bind, widths, numpy_names)
    source = emitter.emit(emitter.tree.body).src
    try:
        compile(source, "<emitted expression>", "eval")
    except (SyntaxError, RecursionError, MemoryError, ValueError) as exc:
        raise NotEmittable(f"the emitted source does not compile: {exc}") from None
    return source
