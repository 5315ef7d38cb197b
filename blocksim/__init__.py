"""blocksim: block-diagram simulation for control engineering.

The data path, one module per step::

    YAML  --blocksim.format-->  Diagram (blocksim.model)
          --blocksim.compile--> Plan --blocksim.solvers--> Result (blocksim.result)

Public API: :class:`Diagram`, :func:`load`, :func:`simulate`,
:func:`compile_diagram`, :class:`Result`, :func:`linearize`, :func:`trim`,
:class:`LinearSystem`, :func:`simulate_ensemble`, :class:`EnsembleResult`,
:func:`grid`, :func:`sample`, :func:`block_types`, and the error classes.
"""

from .blocks.base import Block, block_types, register
from .compile import compile_diagram
from .errors import (AlgebraicLoopError, BlocksimError, DiagramError, ExpressionError,
                     LimitError, NonFiniteError, OptionError, ParameterError, SimulationError)
from . import limits
from .linear_system import LinearSystem
from .linearize import TrimResult, linearize, trim
from .model import Diagram
from .result import Result
from .simulate import simulate

__version__ = "0.1.0"

__all__ = [
    "Diagram", "load", "simulate", "compile_diagram", "Result", "Block", "block_types",
    "register", "linearize", "trim", "LinearSystem", "TrimResult", "simulate_ensemble",
    "EnsembleResult", "grid", "sample", "Uniform", "Normal", "BlocksimError", "DiagramError", "ParameterError", "ExpressionError",
    "AlgebraicLoopError", "OptionError", "SimulationError", "NonFiniteError", "LimitError",
    "limits",
]


def load(path, *, variants=(), overrides=None, limits=None):
    """Load a diagram file.

    Parameters
    ----------
    path : str or os.PathLike
        A YAML diagram file.
    variants : sequence of str
        Named parameter overrides of the file, applied in order.
    overrides : dict, optional
        Parameter name -> value, applied last.
    limits : blocksim.limits.Limits or dict, optional
        Resource budgets for this load (a dict changes the ones in force by
        name, e.g. ``{"max_blocks": 500_000}``); see :mod:`blocksim.limits`.

    Returns
    -------
    Diagram
    """
    from . import limits as _limits
    from .format.loader import load_file

    with _limits.using(limits):
        return load_file(path, variants=variants, overrides=overrides)


#: Names of blocksim.ensemble re-exported here, imported when first used
#: (``import blocksim`` stays quick for a single run).
_ENSEMBLE = ("simulate_ensemble", "EnsembleResult", "grid", "sample", "Uniform", "Normal")


def __getattr__(name):
    if name in _ENSEMBLE:
        from . import ensemble

        return getattr(ensemble, name)
    raise AttributeError(f"module 'blocksim' has no attribute {name!r}")
