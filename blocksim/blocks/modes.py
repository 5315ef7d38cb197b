"""Per-run modes of blocks with branches, and the helpers of their witnesses.

A block with a discontinuity keeps its branch (its *mode*) in a :class:`Modes`
and declares witness functions (see :mod:`blocksim.blocks.base`). In a batch of
``M`` runs (:meth:`Block.start_batch`) the modes are shaped ``(M, width)``, and a
:class:`BatchModes` holds each run's values of the parameters that may differ.
"""

from __future__ import annotations

import numpy as np

from ..errors import DiagramError
from .base import run_rows

__all__ = ["Modes", "BatchModes", "run_values", "at_least", "at_least_line", "check_width"]


class Modes:
    """Per-run mode of a block with branches: one int per element.

    ``m[i]`` is ``+1``/``-1`` on the upper/lower branch and ``0`` in
    between; it is set by ``update_mode`` at accepted points only.
    """

    __slots__ = ("m",)

    def __init__(self, width):
        self.m = np.zeros(width, dtype=np.int8)


class BatchModes(Modes):
    """Modes of ``M`` runs computed at once, shape ``(M, width)``, with each run's
    values of the block's varying parameters.

    Parameters
    ----------
    runs : list of Block
        The configured instances, one per run.
    width : int
        Elements per run.
    names : tuple of str
        Attributes of the blocks that may differ between runs (scalars or vectors
        of ``width``), each held as ``values[name]``, shape ``(M, width)``.
    dtype : numpy dtype, default int8
        Of the modes.
    """

    __slots__ = ("values",)

    def __init__(self, runs, width, names=(), dtype=np.int8):
        self.m = np.zeros((len(runs), width), dtype=dtype)
        self.values = {n: run_rows(runs, n, width) for n in names}


def run_values(block, work, *names):
    """The values of the attributes ``names`` a runtime call computes with: each
    run's rows, shape ``(M, width)``, where ``work`` is a :class:`BatchModes`, else
    ``block``'s own (scalars or vectors)."""
    if isinstance(work, BatchModes):
        return tuple(work.values[n] for n in names)
    return tuple(getattr(block, n) for n in names)


_TINY = float(np.finfo(float).tiny)


def at_least(a, b):
    """``a - b``, made positive where ``a >= b``: a witness active at equality too."""
    d = np.subtract(a, b)
    return np.where(d >= 0, np.maximum(d, _TINY), d)


def at_least_line(k, target, diff):
    """Kernel code (see ``Block.kernel``) of :func:`at_least`: ``target`` gets the
    source ``diff`` (``a - b``), made positive where it is ``>= 0`` (NaN stays NaN)."""
    d = k.local("d")
    k.line(f"{d} = {diff}")
    k.line(f"{target} = ({d} if {d} > {_TINY!r} else {_TINY!r}) if {d} >= 0.0 else {d}")


def check_width(port, width, params):
    """A vector parameter must have width 1 or the signal's width."""
    for name, value in params.items():
        if np.size(value) not in (1, width):
            raise DiagramError(f"parameter {name!r} has {np.size(value)} elements, the input "
                               f"has width {width}", port=port)
