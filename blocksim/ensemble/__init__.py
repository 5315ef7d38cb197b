"""Ensembles: many parameter sets and noise seeds of one diagram through shared plans.

:func:`simulate_ensemble` loads the diagram once per run, groups the runs
by plan, runs each group as batches (:mod:`blocksim.compile.batch`) locally
or on Dask, and returns an :class:`EnsembleResult`. :func:`grid` and
:func:`sample` build the runs.
"""

from .result import EnsembleResult
from .runs import Normal, Uniform, grid, parse_values, sample
from .simulate import simulate_ensemble

__all__ = ["simulate_ensemble", "EnsembleResult", "grid", "sample", "Uniform", "Normal",
           "parse_values"]
