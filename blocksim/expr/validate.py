"""Parse an expression and check it against the whitelist.

The result is a validated :mod:`ast` tree: every node is one the grammar of
:mod:`blocksim.expr` allows, every call is to a whitelisted function with an
acceptable number of arguments and keywords, and the tree is within
:data:`~blocksim.expr.limits.MAX_NODES` and
:data:`~blocksim.expr.limits.MAX_DEPTH`. The closure compiler
(:mod:`blocksim.expr.compiler`) turns such a tree into closures; a code
generator can translate the same tree to source text, relying on the same
guarantees (:func:`validated_tree`).
"""

from __future__ import annotations

import ast
import operator
import re
import unicodedata

from ..errors import ExpressionError, did_you_mean
from .functions import FUNCTION_SIGNATURES, FUNCTIONS, SIGNATURES
from .limits import MAX_DEPTH, MAX_NODES, MAX_SOURCE_LENGTH

__all__ = ["parse", "validated_tree", "Source", "refusal", "BINARY_OPERATORS",
           "UNARY_OPERATORS", "COMPARISON_OPERATORS"]

BINARY_OPERATORS = {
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
UNARY_OPERATORS = {
    ast.UAdd: ("+", operator.pos),
    ast.USub: ("-", operator.neg),
    ast.Not: ("not", operator.not_),
}
COMPARISON_OPERATORS = {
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


class Source:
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


def refusal(src, node, message, hint=""):
    return ExpressionError(message + src.at(node) + hint)


#: A whole expression that reads as a data file's name (``noise.npz``, ``runs/a.csv``).
_FILE_NAME = re.compile(r"[\w.-]+(/[\w.-]+)*\.(npz|npy|csv|txt|dat|mat|json|ya?ml)\Z",
                        re.IGNORECASE)


def _string_hint(src):
    """The remedy where the whole text reads as a file name: values are expressions, so
    a string is written as a quoted literal (``math.pi`` gets no such hint)."""
    text = src.text.strip()
    if _FILE_NAME.match(text):
        return f" (for the file name as a string, quote it: \"'{text}'\")"
    return ""


def _check_name(src, node, name, what="names"):
    if name.startswith("_"):
        raise refusal(src, node,
                      f"{what} starting with '_' are not allowed: '{name}'")


def _check_tree(tree, src):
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
            raise refusal(src, node, f"expression is nested too deeply "
                                     f"(more than {MAX_DEPTH} levels)")
        kind = type(node)
        children = ()
        if kind is ast.Constant:
            value = node.value
            if isinstance(value, str):
                raise refusal(src, node, f"strings are not allowed: "
                                         f"{src.segment(node)}")
            if isinstance(value, bytes):
                raise refusal(src, node, f"bytes are not allowed: "
                                         f"{src.segment(node)}")
            if isinstance(value, complex):
                raise refusal(src, node, f"complex literals are not allowed: "
                                         f"{src.segment(node)}")
            if value is Ellipsis:
                raise refusal(src, node, "'...' is not allowed")
        elif kind is ast.Name:
            _check_name(src, node, node.id)
            if not isinstance(node.ctx, ast.Load):
                raise refusal(src, node, "assignment is not allowed")
        elif kind is ast.BinOp:
            op = type(node.op)
            if op not in BINARY_OPERATORS:
                sym = _REFUSED_BINOPS.get(op, op.__name__)
                raise refusal(src, node, f"operator '{sym}' is not allowed")
            children = (node.left, node.right)
        elif kind is ast.UnaryOp:
            if type(node.op) not in UNARY_OPERATORS:
                raise refusal(src, node, "operator '~' is not allowed")
            children = (node.operand,)
        elif kind is ast.Compare:
            for op in node.ops:
                if type(op) not in COMPARISON_OPERATORS:
                    sym = _REFUSED_CMPOPS.get(type(op), type(op).__name__)
                    raise refusal(src, node,
                                  f"operator '{sym}' is not allowed")
            children = (node.left, *node.comparators)
        elif kind is ast.BoolOp:
            children = tuple(node.values)
        elif kind is ast.IfExp:
            children = (node.test, node.body, node.orelse)
        elif kind is ast.List or kind is ast.Tuple:
            if not isinstance(node.ctx, ast.Load):
                raise refusal(src, node, "assignment is not allowed")
            children = tuple(node.elts)
        elif kind is ast.Subscript:
            if not isinstance(node.ctx, ast.Load):
                raise refusal(src, node, "assignment is not allowed")
            children = (node.value, node.slice)
        elif kind is ast.Slice:
            children = tuple(c for c in (node.lower, node.upper, node.step)
                             if c is not None)
        elif kind is ast.Call:
            children = _validate_call(node, src)
        elif kind is ast.Attribute:
            raise refusal(src, node, f"attribute access is not allowed: "
                                     f"'{src.segment(node)}'", _string_hint(src))
        else:
            message = _REFUSED_NODES.get(kind,
                                         f"'{kind.__name__}' is not allowed")
            raise refusal(src, node, message)
        stack.extend((child, depth + 1) for child in reversed(children))


def _validate_call(node, src):
    func = node.func
    if type(func) is ast.Attribute:
        raise refusal(src, node, f"attribute access is not allowed: "
                                 f"'{src.segment(func)}'")
    if type(func) is not ast.Name:
        raise refusal(src, node, f"calls are allowed only to whitelisted "
                                 f"functions, by name: "
                                 f"'{src.segment(func)}'")
    name = func.id
    if name not in FUNCTIONS:
        raise refusal(src, node,
                      f"calls are allowed only to whitelisted functions: "
                      f"'{name}'", did_you_mean(name, FUNCTIONS, n=3))
    sig = SIGNATURES[name]
    for arg in node.args:
        if type(arg) is ast.Starred:
            raise refusal(src, arg, "'*' unpacking is not allowed")
    seen = set()
    for kw in node.keywords:
        if kw.arg is None:
            raise refusal(src, kw, "'**' unpacking is not allowed")
        if kw.arg in seen:
            raise refusal(src, kw, f"keyword argument '{kw.arg}' repeated")
        seen.add(kw.arg)
    npos = len(node.args)
    if npos < sig.required or (sig.max_positional is not None
                               and npos > sig.max_positional):
        raise refusal(src, node,
                      f"wrong number of arguments for "
                      f"{FUNCTION_SIGNATURES[name]}: got {npos}")
    for kw in node.keywords:
        _check_name(src, kw, kw.arg, "keyword arguments")
        if kw.arg not in sig.keywords:
            raise refusal(src, kw,
                          f"{name}() has no keyword argument '{kw.arg}' "
                          f"(signature: {FUNCTION_SIGNATURES[name]})")
        index = sig.keywords[kw.arg]
        if index is not None and index < npos:
            raise refusal(src, kw, f"{name}() got two values for "
                                   f"'{kw.arg}'")
    return (*node.args, *(kw.value for kw in node.keywords))


_WORD = re.compile(r"[^\W\d]\w*")


def _check_normal_form(src):
    """Refuse a name that Python would silently read as another (NFKC).

    Python identifiers are compared after NFKC normalisation, so a fullwidth
    ``ｋ`` would be the parameter ``k`` and a script ``ℯ`` the constant
    ``e``; such a name is refused rather than silently changed.
    """
    for line_no, line in enumerate(src.text.split("\n"), 1):
        for m in _WORD.finditer(line):
            word = m.group()
            if word.isascii():
                continue
            norm = unicodedata.normalize("NFKC", word)
            if norm != word:
                raise ExpressionError(
                    f"name {word!r}{src.position(line_no, m.start() + 1)} is not in Unicode "
                    f"normal form (NFKC): Python would read it as {norm!r}; write {norm!r} "
                    f"if that is meant")


def parse(source):
    """Parse ``source`` and validate the tree against the whitelist.

    Parameters
    ----------
    source : str
        An expression in the grammar of :mod:`blocksim.expr`; leading and
        trailing whitespace is ignored, a newline is allowed only inside
        brackets.

    Returns
    -------
    tree : ast.Expression
        The validated tree, parsed from ``src.text`` (so its line and column
        offsets refer to the stripped source).
    src : Source
        The stripped source and how to describe positions in it.

    Raises
    ------
    ExpressionError
        Not a string, empty, too long, too large, nested too deeply, invalid
        syntax, or anything outside the whitelist; the message says what and
        where (``at column N``).
    """
    if not isinstance(source, str):
        raise ExpressionError(f"an expression must be a string, got "
                              f"{type(source).__name__}")
    if len(source) > MAX_SOURCE_LENGTH:
        raise ExpressionError(f"expression is too long ({len(source)} "
                              f"characters, limit {MAX_SOURCE_LENGTH})")
    src = Source(source)
    if not src.text:
        raise ExpressionError("empty expression")
    if not src.text.isascii():
        _check_normal_form(src)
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
    _check_tree(tree, src)
    return tree, src


def validated_tree(source):
    """The validated :mod:`ast` tree of an expression, for code generators.

    Every node of the returned tree is one the grammar allows: numbers,
    names not starting with ``_``, the operators of :data:`BINARY_OPERATORS`,
    :data:`UNARY_OPERATORS` and :data:`COMPARISON_OPERATORS`, ``and``/``or``,
    ``a if c else b``, list and tuple literals, subscripts, and calls by name
    to :data:`~blocksim.expr.functions.FUNCTIONS` whose arguments fit
    :data:`~blocksim.expr.functions.FUNCTION_SIGNATURES`.

    Parameters
    ----------
    source : str
        The expression.

    Returns
    -------
    ast.Expression
        The tree; ``tree.body`` is the expression node.

    Raises
    ------
    ExpressionError
        As :func:`parse` raises it.

    Examples
    --------
    >>> import ast
    >>> tree = validated_tree("2*sin(x) + y[0]")
    >>> type(tree.body).__name__
    'BinOp'
    >>> sorted({n.id for n in ast.walk(tree) if isinstance(n, ast.Name)})
    ['sin', 'x', 'y']
    """
    return parse(source)[0]
