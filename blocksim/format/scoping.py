"""Diagram parameters seen by the runtime expressions of blocks.

Blocks such as ``Function``, ``NonlinearSystem`` and ``FromExpression`` hold
expressions that they evaluate during the run. In a diagram file these
expressions see the parameters of the scope the block is in (the file, or
its subsystem) without listing them under ``constants:``::

    parameters: {sigma: 10}
    blocks:
      dx: {type: Function, inputs: [x, y], expression: "sigma*(y - x)"}

Rules, innermost first (an inner name hides an outer one):

1. the block's own variables: its inputs (``u``, ``u1``, or the names in
   ``inputs``), states (``x``), the time ``t``, and its ``let`` definitions;
2. its ``constants:``;
3. the index of an array of blocks (``lag[i in 1..N]``);
4. the parameters of the enclosing scope (only that scope: a subsystem's
   block sees the subsystem's parameters, not the parent's; pass them down
   with the subsystem block's ``parameters:``);
5. the built-in constants (``pi``, ``e``, ...).

A parameter used by an expression is copied into the block's ``constants``
(so the block, and a file written by :mod:`blocksim.format.writer`, holds
it); a parameter hidden by a variable of rule 1 gives a note that
``blocksim check`` prints. Only numeric parameters are copied.

A block type takes part when it has a ``constants``-kind parameter and the
classmethod ``expression_variables(params) -> set of str``.
"""

from __future__ import annotations

import numpy as np

from ..blocks.expressions import free_names
from . import params as _params

__all__ = ["scope_constants"]


def _numeric(value):
    if isinstance(value, (bool, np.bool_)):
        return False
    return isinstance(value, (int, float, np.number)) or isinstance(value, np.ndarray)


def scope_constants(cls, values, env):
    """The parameters a block's expressions use, and notes on hidden ones.

    Parameters
    ----------
    cls : type
        The block type.
    values : dict
        The block's parameter values as the loader read them.
    env : dict
        The parameters in scope (array index included).

    Returns
    -------
    constants : dict or None
        The block's ``constants`` value completed with the parameters its
        expressions use (explicit constants win); ``None`` when nothing
        changes.
    notes : list of str
        One per parameter hidden by a variable of the block.
    """
    hook = getattr(cls, "expression_variables", None)
    const_params = [p.name for p in cls.parameters if p.kind in _params.MAPPING_KINDS]
    if hook is None or not const_params or not env:
        return None, []
    used = set()
    for p in cls.parameters:
        v = values.get(p.name)
        if p.kind == "expr":
            used |= free_names(v)
        elif p.kind == "definitions" and isinstance(v, dict):
            used |= free_names([s for s in v.values() if isinstance(s, str)])
    if not used:
        return None, []
    try:
        bound = set(hook(values))
    except Exception:   # the block reports a malformed parameter itself
        bound = set()
    cname = const_params[0]
    explicit = values.get(cname)
    explicit = explicit if isinstance(explicit, dict) else {}
    added, notes = {}, []
    for name in sorted(used):
        if name not in env or not _numeric(env[name]):
            continue
        if name in bound:
            notes.append(f"the variable '{name}' of the block hides the parameter '{name}' "
                         f"in its expressions")
        elif name not in explicit:
            added[name] = _params.to_plain(env[name])
    if not added:
        return None, notes
    return {**added, **explicit}, notes
