"""Helpers of the blocks that evaluate safe expressions (FromExpression, Function).

The expressions are compiled by :func:`blocksim.format.expr.compile_expr`;
nothing here calls :func:`eval`.
"""

from __future__ import annotations

import numpy as np

from ..errors import BlocksimError, ParameterError

__all__ = ["compile_param", "as_output", "run_expr", "parse_constants"]


def parse_constants(name, value, reserved):
    """Named constants of a block expression: ``{name: float or ndarray}``.

    ``value`` is ``None`` or a mapping of identifiers to numbers or arrays;
    a name in ``reserved`` (a variable of the expression) is refused.
    """
    import keyword

    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ParameterError(f"expected a mapping of names to numbers, got {value!r}",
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
        except (TypeError, ValueError):
            raise ParameterError(f"constant {key!r}: expected a number or an array of "
                                 f"numbers, got {val!r}", param=name) from None
        out[key] = float(arr) if arr.ndim == 0 else arr.copy()
    return out


def compile_param(name, source, names):
    """Compile the expression held by parameter ``name`` (errors name it)."""
    from ..format.expr import compile_expr

    if not isinstance(source, str):
        raise ParameterError(f"expected an expression string, got {source!r}", param=name)
    try:
        return compile_expr(source, names=names)
    except BlocksimError as err:
        raise err.located(param=name)


def as_output(value, width=None, error=None):
    """An expression value as a flat float array (``width`` checks the size).

    ``error(message)`` makes the exception raised (default ``ValueError``).
    """
    error = error or ValueError
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise error(f"the expression must give numbers, got {value!r}") from None
    if arr.ndim > 1:
        raise error(f"the expression must give a scalar or a vector, got shape {arr.shape}")
    arr = arr.reshape(-1)
    if width is not None and arr.size not in (1, width):
        raise error(f"the expression gave {arr.size} values, its output has width {width}")
    return arr


def run_expr(expr, env):
    """Evaluate at run time.

    A failure is re-raised as a plain :class:`ValueError`: the runtime passes
    a :class:`~blocksim.errors.BlocksimError` raised by a block through
    without naming the block, but blames the block for any other exception.
    """
    try:
        return expr.evaluate(env)
    except BlocksimError as err:
        raise ValueError(f"expression {expr.source!r}: {err.message}") from err
