"""Building the list of runs of an ensemble: grids and seeded random draws.

A *run* is a dict ``{parameter: value}`` of diagram-level parameters (what
``--set`` takes). :func:`grid` makes the full product of value lists;
:func:`sample` draws ``n`` runs from distributions with a seed;
:func:`parse_values` reads the CLI's ``VALUES`` notation.
"""

from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass

import numpy as np

from ..errors import OptionError

__all__ = ["Uniform", "Normal", "grid", "sample", "parse_values", "MAX_RUNS"]

MAX_RUNS = 1_000_000
"""Most runs an ensemble accepts (a grid larger than this is refused before anything runs)."""


@dataclass(frozen=True)
class Uniform:
    """Uniform distribution on ``[low, high)``.

    Parameters
    ----------
    low, high : float
        The bounds.
    """

    low: float
    high: float

    def draw(self, rng, n):
        """``n`` draws.

        Parameters
        ----------
        rng : numpy.random.Generator
        n : int

        Returns
        -------
        ndarray, shape (n,)
        """
        return rng.uniform(self.low, self.high, n)


@dataclass(frozen=True)
class Normal:
    """Normal distribution.

    Parameters
    ----------
    mu : float
        Mean.
    sigma : float
        Standard deviation, >= 0.
    """

    mu: float
    sigma: float

    def draw(self, rng, n):
        """``n`` draws.

        Parameters
        ----------
        rng : numpy.random.Generator
        n : int

        Returns
        -------
        ndarray, shape (n,)
        """
        return rng.normal(self.mu, self.sigma, n)


def _plain(v):
    """numpy scalars as Python numbers (parameters are written as YAML values)."""
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


def grid(**axes):
    """Every combination of the given values (the full grid), first axis slowest.

    Parameters
    ----------
    **axes : sequence
        Parameter name -> the values it takes.

    Returns
    -------
    list of dict
        One ``{name: value}`` per run, ``prod(len(values))`` runs.

    Examples
    --------
    >>> grid(a=[1, 2], b=[0.5, 1.0])
    [{'a': 1, 'b': 0.5}, {'a': 1, 'b': 1.0}, {'a': 2, 'b': 0.5}, {'a': 2, 'b': 1.0}]
    """
    names = list(axes)
    values = [list(np.asarray(axes[n], dtype=object).reshape(-1)) if np.ndim(axes[n]) else
              [axes[n]] for n in names]
    total = math.prod(len(v) for v in values)
    if total > MAX_RUNS:
        raise OptionError(f"the grid has {total} runs, more than {MAX_RUNS}")
    return [{n: _plain(v) for n, v in zip(names, combo)} for combo in itertools.product(*values)]


def sample(n, seed=0, **dists):
    """``n`` runs drawn at random: one value per run for each parameter.

    Parameters
    ----------
    n : int
        Number of runs.
    seed : int
        Seed of ``numpy.random.default_rng``: the same seed gives the same runs.
    **dists : Uniform, Normal, sequence or scalar
        Parameter name -> a distribution (drawn, in the order given), a
        sequence of ``n`` values, or one value for every run.

    Returns
    -------
    list of dict
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= MAX_RUNS:
        raise OptionError(f"the number of samples must be an integer in 1..{MAX_RUNS}, "
                          f"got {n!r}", param="samples")
    rng = np.random.default_rng(seed)
    cols = {}
    for name, d in dists.items():
        if hasattr(d, "draw"):
            cols[name] = list(d.draw(rng, int(n)))
        elif np.ndim(d):
            vals = list(np.asarray(d, dtype=object).reshape(-1))
            if len(vals) != n:
                raise OptionError(f"{name} has {len(vals)} values for {n} samples", param=name)
            cols[name] = vals
        else:
            cols[name] = [d] * int(n)
    return [{name: _plain(cols[name][i]) for name in cols} for i in range(int(n))]


_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


def parse_values(text):
    """The values of ``--vary NAME=VALUES``.

    ``start:stop:count`` is ``numpy.linspace(start, stop, count)``;
    ``a,b,c`` a list of numbers; ``i..j`` the integers ``i`` to ``j``
    inclusive; ``uniform(lo,hi)`` and ``normal(mu,sigma)`` a distribution
    (drawn with ``--samples``). A single number is a list of one.

    Returns
    -------
    list or Uniform or Normal

    Raises
    ------
    OptionError
        Anything else, with the accepted forms.
    """
    s = text.strip().replace(" ", "")
    m = re.fullmatch(rf"({_NUM}):({_NUM}):(\d+)", s)
    if m:
        count = int(m.group(3))
        if not 1 <= count <= MAX_RUNS:
            raise OptionError(f"count {count} in {text!r} must be in 1..{MAX_RUNS}")
        return [float(v) for v in np.linspace(float(m.group(1)), float(m.group(2)), count)]
    m = re.fullmatch(r"([-+]?\d+)\.\.([-+]?\d+)", s)
    if m:
        i, j = int(m.group(1)), int(m.group(2))
        if j < i or j - i + 1 > MAX_RUNS:
            raise OptionError(f"{text!r}: the range i..j needs i <= j and at most {MAX_RUNS} "
                              "values")
        return list(range(i, j + 1))
    m = re.fullmatch(rf"(uniform|normal)\(({_NUM}),({_NUM})\)", s)
    if m:
        a, b = float(m.group(2)), float(m.group(3))
        if m.group(1) == "uniform":
            if not a < b:
                raise OptionError(f"{text!r}: uniform(lo,hi) needs lo < hi")
            return Uniform(a, b)
        if not b >= 0:
            raise OptionError(f"{text!r}: normal(mu,sigma) needs sigma >= 0")
        return Normal(a, b)
    if re.fullmatch(rf"{_NUM}(,{_NUM})*", s):
        return [_number(v) for v in s.split(",")]
    raise OptionError(f"cannot read the values {text!r}: use start:stop:count, a,b,c, i..j, "
                      "uniform(lo,hi) or normal(mu,sigma)")


def _number(v):
    f = float(v)
    if re.fullmatch(r"[-+]?\d+", v):
        return int(v)
    if not math.isfinite(f):
        raise OptionError(f"{v!r} is not a finite number")
    return f
