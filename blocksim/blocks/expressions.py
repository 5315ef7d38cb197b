"""Helpers of the blocks that evaluate safe expressions.

Used by FromExpression, Function, NonlinearSystem, Observer and ASDSplit.

The expressions are compiled by :func:`blocksim.expr.compile_expr`;
nothing here calls :func:`eval`.
"""

from __future__ import annotations

import ast

import numpy as np

from ..errors import BlocksimError, ExpressionError, ParameterError, excerpt
from ..expr import compile_expr
from ..expr.functions import CONSTANTS, ELEMENTWISE
from ..expr.validate import validated_tree
from .checks import show_value

__all__ = ["compile_param", "as_output", "run_expr", "parse_constants", "Definitions",
           "SystemFunction", "free_names", "constants_match", "batch_constants", "columnwise"]


def free_names(source):
    """Names a block expression reads as variables (not the functions it calls).

    ``source`` is a string or a list of strings; a source that does not
    parse gives no names (the block reports the syntax error).
    """
    sources = [source] if isinstance(source, str) else (
        [s for s in source if isinstance(s, str)] if isinstance(source, (list, tuple)) else [])
    out = set()
    for src in sources:
        try:
            tree = validated_tree(src)
        except BlocksimError:
            continue
        called = {id(n.func) for n in ast.walk(tree) if isinstance(n, ast.Call)}
        out.update(n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and id(n) not in called)
    return out


class Definitions:
    """Local definitions of a block's expressions (its ``let`` parameter).

    Parameters
    ----------
    param : str
        Parameter name, for errors (``"let"``).
    value : dict or None
        Ordered name -> expression (or number). Each definition is compiled
        once (the validated syntax of :mod:`blocksim.expr`) and may use the
        block's variables, its constants and the definitions above it.
    variables : iterable of str
        The block's variables (inputs, states, ``t``); a definition may not
        reuse one of these names.
    constants : dict
        Named values of the block, folded at compile time.

    Notes
    -----
    :meth:`apply` evaluates the definitions in order into an environment
    holding the variables, before the block's expressions are evaluated.
    """

    def __init__(self, param, value, variables, constants):
        import keyword

        self.param = param
        self.items = []
        if value is None:
            value = {}
        if not isinstance(value, dict):
            raise ParameterError("expected a mapping of names to expressions, such as "
                                 "{a: \"x - y\", b: \"a**2\"}", param=param)
        variables = list(variables)
        known = list(variables)
        for key, src in value.items():
            if (not isinstance(key, str) or not key.isidentifier() or keyword.iskeyword(key)
                    or key.startswith("_")):
                raise ParameterError(f"invalid definition name {key!r}", param=param)
            if key in variables:
                raise ParameterError(f"definition {key!r} clashes with the variable {key!r}",
                                     param=param)
            if key in constants:
                raise ParameterError(f"definition {key!r} clashes with the constant {key!r}",
                                     param=param)
            if isinstance(src, (int, float)) and not isinstance(src, bool):
                src = repr(float(src))
            if not isinstance(src, str):
                raise ParameterError(f"definition {key!r}: expected an expression string, "
                                     f"got {src!r}", param=param)
            try:
                expr = compile_expr(src, names=known, bound=constants)
            except BlocksimError as err:
                raise ParameterError(f"definition {key!r}: {err.message}", param=param) from None
            self.items.append((key, expr))
            known.append(key)
        self.names = tuple(k for k, _ in self.items)

    def __len__(self):
        return len(self.items)

    def apply(self, env):
        """Evaluate the definitions in order, writing each into ``env``."""
        for key, expr in self.items:
            try:
                env[key] = expr.evaluate(env)
            except BlocksimError as err:
                raise ExpressionError(f"{self.param} {key} = {expr.source!r}: "
                                      f"{err.message}") from err

    def depends_on(self, name):
        """Names of the definitions whose value may depend on variable ``name``."""
        out = set()
        for key, expr in self.items:
            if name in expr.names or out & expr.names:
                out.add(key)
        return out


def parse_constants(name, value, reserved):
    """Named constants of a block expression: ``{name: float or ndarray}``.

    ``value`` is ``None`` or a mapping of identifiers to numbers or arrays;
    a name in ``reserved`` (a variable of the expression) is refused.
    """
    import keyword

    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ParameterError(f"expected a mapping of names to numbers, got {excerpt(value)}",
                             param=name)
    out = {}
    for key, val in value.items():
        if (not isinstance(key, str) or not key.isidentifier() or keyword.iskeyword(key)
                or key.startswith("_")):
            raise ParameterError(f"invalid constant name {key!r}", param=name)
        if key in reserved:
            raise ParameterError(f"constant {key!r} clashes with the variable {key!r}",
                                 param=name)
        try:
            arr = np.asarray(val, dtype=float)
        except (TypeError, ValueError, OverflowError):
            raise ParameterError(f"constant {key!r}: expected a number or an array of "
                                 f"numbers, got {excerpt(val)}", param=name) from None
        out[key] = float(arr) if arr.ndim == 0 else arr.copy()
    return out


def compile_param(name, source, names, constants=None):
    """Compile the expression held by parameter ``name`` (errors name it).

    ``constants`` are substituted at compile time (folded where possible).
    """
    if not isinstance(source, str):
        raise ParameterError(f"expected an expression string, got {excerpt(source)}",
                             param=name)
    try:
        return compile_expr(source, names=names, bound=constants)
    except BlocksimError as err:
        raise err.located(param=name)


def as_output(value, width=None, error=None):
    """An expression value as a flat float array (``width`` checks the size).

    ``error(message)`` makes the exception raised (default ``ValueError``).
    """
    error = error or ValueError
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise error(f"the expression must give real numbers within the range of a float, "
                    f"got {excerpt(value)}") from None
    if arr.ndim > 1:
        raise error(f"the expression must give a scalar or a vector, got shape {arr.shape}")
    arr = arr.reshape(-1)
    if width is not None and arr.size not in (1, width):
        raise error(f"the expression gave {arr.size} values, its output has width {width}")
    return arr


def run_expr(expr, env):
    """Evaluate at run time; a failure is an :class:`ExpressionError` quoting the source.

    The run-time context adds the block's name to it.
    """
    try:
        return expr.evaluate(env)
    except BlocksimError as err:
        raise ExpressionError(f"expression {excerpt(expr.source)}: {err.message}") from err


class SystemFunction:
    """A vector function of ``(t, x[, u])`` given as expressions or a callable.

    Parameters
    ----------
    param : str
        Parameter name (for errors).
    value : str, list of str, or callable
        One expression giving the whole vector, one expression per element,
        or a Python callable ``value(*args)``.
    variables : tuple of str
        Argument names, e.g. ``("t", "x", "u")``; the expressions see them
        (``x[0]``, ``u[1]``) and the ``constants``.
    constants : dict
        Extra named values visible to the expressions.

    :meth:`evaluate` returns a 1-D float array; an expression that fails
    raises :class:`~blocksim.errors.ExpressionError` (the run-time context
    names the block).
    """

    def __init__(self, param, value, variables, constants, definitions=None):
        self.param = param
        self.variables = tuple(variables)
        self.constants = dict(constants)
        self.exprs = None
        self.func = None
        self.columnwise = False
        self._free = None       # (evaluate_batch's expressions with free constants)
        self.definitions = definitions or None
        names = list(self.variables) + list(definitions.names if definitions else ())
        if callable(value):
            self.func = value
            self.source = getattr(value, "__name__", repr(value))
            return
        sources = [value] if isinstance(value, str) else value
        if not isinstance(sources, (list, tuple)) or not sources or not all(
                isinstance(s, str) for s in sources):
            raise ParameterError("expected an expression string, a list of expression "
                                 f"strings or a callable, got {value!r}", param=param)
        compiled = []
        for i, src in enumerate(sources):
            try:
                compiled.append(compile_expr(src, names=names, bound=self.constants))
            except ExpressionError as err:
                where = f"[{i}] " if len(sources) > 1 else ""
                raise ParameterError(f"{where}{err.message}", param=param) from None
        self.exprs = compiled
        self.vector = isinstance(value, str)
        self.source = value
        self._env = dict(self.constants)   # reused by evaluate_into
        # Arguments only ever indexed (x[0], u[2]) are passed as lists of floats.
        # (not with local definitions, which may index what they compute)
        self.as_list = tuple(all(e.indexed_only(v) or v not in e.names for e in compiled)
                             and any(v in e.names for e in compiled)
                             and not self.definitions
                             for v in self.variables)
        #: Every value is computed elementwise from indexed arguments (``x[0]``), scalar
        #: constants and ``t``: the runs of a batch at once, one column each
        #: (:meth:`evaluate_batch`).
        self.columnwise = not self.definitions and all(
            columnwise(src, self.variables, self.constants, self.vector) for src in sources)

    def uses(self, name):
        """Whether the variable ``name`` may affect the value.

        Read from the validated syntax trees of the expressions
        (:func:`blocksim.expr.validate.validated_tree`): ``True`` when
        ``name`` appears in one of them as a variable (a function name
        does not count). A callable may use anything: ``True``.

        Parameters
        ----------
        name : str
            One of the :attr:`variables`, e.g. ``"u"``.

        Returns
        -------
        bool
        """
        if self.func is not None:
            return True
        via = self.definitions.depends_on(name) if self.definitions else set()
        if any(via & e.names for e in self.exprs):
            return True
        for e in self.exprs:
            tree = validated_tree(e.source)
            called = {id(n.func) for n in ast.walk(tree) if isinstance(n, ast.Call)}
            if any(isinstance(n, ast.Name) and n.id == name and id(n) not in called
                   for n in ast.walk(tree)):
                return True
        return False

    def evaluate(self, *args):
        if self.func is not None:
            return np.asarray(self.func(*args), dtype=float).reshape(-1)
        env = dict(self.constants)
        for name, value, listed in zip(self.variables, args, self.as_list):
            env[name] = value.tolist() if listed and type(value) is np.ndarray else value
        try:
            if self.definitions:
                self.definitions.apply(env)
            if self.vector:
                return np.asarray(self.exprs[0].evaluate(env), dtype=float).reshape(-1)
            out = np.empty(len(self.exprs))
            for i, e in enumerate(self.exprs):
                v = np.asarray(e.evaluate(env), dtype=float)
                if v.size != 1:
                    raise ExpressionError(f"{self.param}[{i}] = {e.source!r} gives "
                                          f"{v.size} values, expected 1")
                out[i] = v.reshape(())
            return out
        except ExpressionError as err:
            raise ExpressionError(f"{self.param}: {err.message}") from err

    def evaluate_into(self, out, *args):
        """Evaluate and write the values into the 1-D array ``out`` (no allocation
        for scalar results); a single value is broadcast to ``out``."""
        if self.func is not None:
            out[:] = np.asarray(self.func(*args), dtype=float).reshape(-1)
            return
        env = self._env
        for name, value, listed in zip(self.variables, args, self.as_list):
            env[name] = value.tolist() if listed and type(value) is np.ndarray else value
        try:
            if self.definitions:
                self.definitions.apply(env)
            if self.vector:
                v = self.exprs[0].evaluate(env)
                if type(v) is float or type(v) is int:
                    out.fill(v)
                else:
                    out[:] = np.asarray(v, dtype=float).reshape(-1)
                return
            for i, e in enumerate(self.exprs):
                v = e.evaluate(env)
                if type(v) is not float:
                    v = np.asarray(v, dtype=float)
                    if v.size != 1:
                        raise ExpressionError(f"{self.param}[{i}] = {e.source!r} gives "
                                              f"{v.size} values, expected 1")
                    v = v.reshape(())
                out[i] = v
        except ExpressionError as err:
            raise ExpressionError(f"{self.param}: {err.message}") from err

    def evaluate_batch(self, out, *args, constants=None):
        """:meth:`evaluate_into` for ``M`` runs at once (:attr:`columnwise` only).

        Parameters
        ----------
        out : ndarray, shape (M, n)
            Receives row ``m`` for run ``m``.
        *args
            The variables in order: ``t`` a float, the others shape (M, width);
            the expressions see each one's columns (``x[0]``: the first state of
            every run, shape (M,)).
        constants : dict, optional
            The runs' own constants, from :func:`batch_constants` (a column per
            run); None: every run has this function's (compiled in).
        """
        if constants is None:
            env, exprs = self._env, self.exprs
        else:
            env, exprs = dict(constants), self._exprs_of_free_constants()
        for name, value in zip(self.variables, args):
            env[name] = value.T if type(value) is np.ndarray else value
        try:
            if not self.vector:
                for i, e in enumerate(exprs):
                    out[:, i] = e.evaluate(env)
                return
            v = exprs[0].evaluate(env)
            if type(v) is list or type(v) is tuple:
                if len(v) == 1:
                    v = v[0]
                else:
                    if len(v) != out.shape[1]:
                        raise ExpressionError(f"gives {len(v)} values, expected "
                                              f"{out.shape[1]}")
                    for i, vi in enumerate(v):
                        out[:, i] = vi
                    return
            # one value per run, for every element (as evaluate_into broadcasts it)
            out[:] = v[:, None] if type(v) is np.ndarray and v.ndim == 1 else v
        except ExpressionError as err:
            raise ExpressionError(f"{self.param}: {err.message}") from err

    def _exprs_of_free_constants(self):
        """The expressions compiled again with the constants as variables (a batch of
        runs whose constants differ binds them per run); compiled once."""
        if self._free is None:
            names = list(self.variables) + list(self.constants)
            sources = [self.source] if isinstance(self.source, str) else self.source
            self._free = [compile_expr(src, names=names) for src in sources]
        return self._free

    def probe(self, *args):
        """Evaluate once at setup; a failure is a :class:`ParameterError`."""
        try:
            return self.evaluate(*args)
        except ParameterError:
            raise
        except Exception as exc:
            at = ", ".join(f"{n}={show_value(np.asarray(a))}" for n, a in zip(self.variables, args))
            raise ParameterError(f"evaluation at {at} failed: {exc}", param=self.param) from exc


def constants_match(functions):
    """Whether the ``functions`` (one per run of a batch, the same sources; anything
    with a ``constants`` dict) have constants of the same names and shapes: the runs'
    constants can then be bound per run (:func:`batch_constants`)."""
    c0 = functions[0].constants
    return all(f.constants.keys() == c0.keys()
               and all(np.shape(f.constants[k]) == np.shape(c0[k]) for k in c0)
               for f in functions[1:])


def batch_constants(functions):
    """The constants of the runs of ``functions`` (see :func:`constants_match`) for
    :meth:`SystemFunction.evaluate_batch`: name -> a column per run (a scalar: shape
    (M,); a vector: (k, M), so that ``K[0]`` is a column); None where every run has the
    first one's (compiled into its expressions)."""
    c0 = functions[0].constants
    if all(all(np.array_equal(f.constants[k], c0[k]) for k in c0) for f in functions[1:]):
        return None
    return {k: np.array([np.asarray(f.constants[k], dtype=float) for f in functions]).T
            for k in c0}


def columnwise(source, variables, constants, vector=False, scalars=("t",)):
    """Whether ``source``, given each variable as its columns over runs, gives each run's
    value in its column: only arithmetic, single comparisons and the functions of
    :data:`~blocksim.expr.functions.ELEMENTWISE` (no branches, ``@`` or array
    construction, but for the list of a vector form) over the ``scalars`` (one value
    per run: ``t``), scalar constants and elements ``v[k]`` (``k`` an integer literal)
    of the ``variables`` or of constant vectors. Anything else (a whole array, a slice,
    a reduction) could mix the runs."""
    try:
        root = validated_tree(source).body
    except BlocksimError:
        return False
    items = root.elts if vector and isinstance(root, (ast.List, ast.Tuple)) else [root]
    parents = {c: n for item in items for n in ast.walk(item) for c in ast.iter_child_nodes(n)}
    for item in items:
        for node in ast.walk(item):
            if isinstance(node, ast.Call):
                if not (isinstance(node.func, ast.Name) and node.func.id in ELEMENTWISE) \
                        or node.keywords:
                    return False
            elif isinstance(node, ast.Subscript):
                if not (isinstance(node.value, ast.Name) and _int_literal(node.slice)):
                    return False
            elif isinstance(node, ast.Name):
                if isinstance(parents.get(node), ast.Call) and parents[node].func is node:
                    continue            # (a function's name)
                sub = parents.get(node)
                indexed = isinstance(sub, ast.Subscript) and sub.value is node
                if node.id in scalars or node.id in CONSTANTS and node.id not in constants:
                    if indexed:
                        return False
                elif node.id in variables:
                    if not indexed:
                        return False
                elif node.id in constants:
                    ndim = np.ndim(constants[node.id])
                    if ndim > 1 or (ndim == 1) != indexed:
                        return False
                else:
                    return False
            elif isinstance(node, ast.Compare):
                if len(node.ops) > 1:
                    return False
            elif isinstance(node, ast.BinOp):
                if isinstance(node.op, ast.MatMult):
                    return False
            elif not isinstance(node, (ast.Constant, ast.UnaryOp, ast.Load, ast.operator,
                                       ast.unaryop, ast.cmpop)):
                return False
    return True


def _int_literal(node):
    """Whether ``node`` is an integer literal, maybe signed."""
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        node = node.operand
    return isinstance(node, ast.Constant) and type(node.value) is int
