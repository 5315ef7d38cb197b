"""Kernels of the expression blocks: their expressions as scalar code.

Function, NonlinearSystem, Observer and ASDSplit evaluate expressions from
diagram files. Their kernels write each expression with
:func:`blocksim.expr.emit.emit`, from its validated tree: variables become
the kernel's scalar sources (``x[0]`` the state's local, ``u[1]`` an input
element) and the block's ``constants`` become per-run parameters (they are
compiled here as variables, so their values never enter the source). What
the emitter cannot write as scalar code (matrices, slices, array functions,
``let`` definitions, Python callables) raises
:class:`~blocksim.compile.codegen.Unsupported` through ``k.fail``, and the
block keeps its Python methods.
"""

from __future__ import annotations

import ast
import functools

import numpy as np

__all__ = ["scalar", "system_function", "linear_terms"]


def linear_terms(k, matrix, sources):
    """Sources of ``matrix @ v`` for ``v`` given by its element ``sources`` (a row each).

    The coefficients are per-run parameters; a row sums left to right.
    """
    M = np.atleast_2d(np.asarray(matrix, dtype=float))
    out = []
    for row in M:
        coef = k.param(row)
        out.append("(" + " + ".join(f"{c}*{s}" for c, s in zip(coef, sources)) + ")"
                   if len(sources) else "0.0")
    return out


def _compile(expr, names):
    return _compiled(expr.source, tuple(names))


@functools.lru_cache(maxsize=1024)
def _compiled(source, names):
    """The expression compiled with the constants as variables (an Expr is immutable;
    each generated module of a plan compiles the same ones again otherwise)."""
    from ..expr import compile_expr

    return compile_expr(source, names=list(names))


def scalar(k, expr, variables, constants, numpy_names=()):
    """Source of one scalar expression.

    Parameters
    ----------
    k : KernelWriter
    expr : Expr
        As the block compiled it (its source is compiled again with the
        constants as variables).
    variables : dict of str to (str or list of str)
        Variable name -> its scalar source, or the sources of its elements.
    constants : dict of str to value
        The block's constants (scalars or vectors): per-run parameters.
    numpy_names : iterable of str
        Variables the block's evaluator sees as numpy arrays.
    """
    from ..expr.emit import NotEmittable, emit

    names = list(variables) + [c for c in constants if c not in variables]
    try:
        ex = _compile(expr, names)
    except Exception as exc:   # (the block compiled it once: should not happen)
        k.fail(f"expression {expr.source!r}: {exc}")
    params = {}

    def bind(name, index):
        if name in variables:
            v = variables[name]
            if isinstance(v, str):
                if index is not None:
                    raise NotEmittable(f"{name} is a scalar")
                return v
            if index is None:
                raise NotEmittable(f"{name} is a vector used whole")
            return v[index]
        value = np.asarray(constants[name], dtype=float)
        if value.ndim == 0 and index is None:
            key = (name, None)
            if key not in params:
                params[key] = k.param(float(value))
            return params[key]
        if value.ndim == 1 and index is not None:
            if name not in params:
                params[name] = k.param(value)
            return params[name][index]
        raise NotEmittable(f"constant {name} is not used as a scalar")

    widths = {n: len(v) for n, v in variables.items() if not isinstance(v, str)}
    numpy_names = list(numpy_names)
    for c, v in constants.items():
        if np.ndim(v) == 1:
            widths[c] = int(np.size(v))
        if isinstance(v, (np.ndarray, np.generic)) and c not in variables:
            numpy_names.append(c)      # the evaluator sees numpy values there
    try:
        return emit(ex, bind, widths=widths, numpy_names=numpy_names)
    except NotEmittable as exc:
        k.fail(f"expression {expr.source!r}: {exc}")


def _elements(fn, n):
    """The per-element expressions of a SystemFunction of ``n`` values, or None."""
    if len(fn.exprs) > 1 or not fn.vector:
        return fn.exprs
    from ..expr import compile_expr
    from ..expr.validate import validated_tree

    tree = validated_tree(fn.exprs[0].source)
    body = tree.body if isinstance(tree, ast.Expression) else tree
    if isinstance(body, (ast.List, ast.Tuple)) and len(body.elts) == n:
        # each element of the validated list literal, compiled (and validated) again
        return [compile_expr(ast.unparse(e), names=list(fn.variables), bound=fn.constants)
                for e in body.elts]
    return None


def system_function(k, fn, n, args):
    """Sources of the ``n`` values of a :class:`SystemFunction`.

    Parameters
    ----------
    k : KernelWriter
    fn : SystemFunction
    n : int
        Number of values (the states of ``f``, the outputs of ``h``).
    args : dict of str to (str or list of str)
        The function's variables (``t``, ``x``, inputs) -> sources.

    Returns
    -------
    list of str
        One source per value (a scalar expression is broadcast, as
        ``evaluate_into`` does).
    """
    if fn.func is not None:
        k.fail("a Python callable")
    if fn.definitions:
        k.fail("local definitions (let)")
    numpy_names = [v for v, listed in zip(fn.variables, fn.as_list)
                   if not listed and not isinstance(args.get(v), str)]
    exprs = _elements(fn, n)
    if exprs is None:
        src = scalar(k, fn.exprs[0], args, fn.constants, numpy_names)
        return [src] * n
    if len(exprs) != n:
        k.fail(f"{len(exprs)} expressions for {n} values")
    return [scalar(k, e, args, fn.constants, numpy_names) for e in exprs]
