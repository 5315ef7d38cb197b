"""Resource budgets: how much work and memory a diagram may ask for.

Every budget of blocksim that a diagram file can push on is listed here, in
one dataclass, :class:`Limits`, with defaults sane for a laptop. They are
checked *before* the work is done (a file of 2^21 subsystem instances is
refused after reading its 22 files once, a log of 10^10 rows before anything
is allocated), so a hostile or broken file is refused in bounded time and
memory with a :class:`~blocksim.errors.BlocksimError` that gives the numbers
and the options that bound them.

The limits in force are those of the innermost :func:`using` block (a
context variable, so threads and asyncio tasks each see their own), else
:data:`DEFAULTS`. :func:`blocksim.load` and :func:`blocksim.simulate` take a
``limits=`` argument, the command line ``--limit NAME=VALUE``.

Examples
--------
>>> import blocksim.limits as limits
>>> limits.current().max_blocks
20000
>>> with limits.using(max_blocks=500_000):
...     limits.current().max_blocks
500000
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import math
from dataclasses import dataclass

__all__ = ["Limits", "DEFAULTS", "current", "using", "resolve", "parse_assignment",
           "EXCERPT"]

#: Most characters of the input quoted in a message.
EXCERPT = 80


@dataclass(frozen=True)
class Limits:
    """The resource budgets of loading and running a diagram.

    Parameters
    ----------
    max_file_bytes : int
        Largest diagram (YAML) file read, bytes.
    max_table_bytes : int
        Largest table file read by a block (``FromTable path:``), bytes; for
        an ``.npz`` the uncompressed size its headers declare.
    max_param_elements : int
        Most numbers in one block parameter (a matrix of 1000 x 1000 is
        10^6).
    max_total_elements : int
        Most numbers in all block parameters of one diagram together; also
        most numbers in all the diagram-level parameters of one load (every
        scope together, counted as each value is made).
    max_blocks : int
        Most block instances after subsystem expansion (counted before
        expanding: a file including another twice, 20 levels deep, is
        refused at once).
    max_string_chars : int
        Longest string in a block parameter (a ``str`` parameter, the signs
        of a Sum...), characters.
    max_ports : int
        Most input or output ports of one block (``inputs: 10000``, a Sum
        of 600 signs).
    max_width : int
        Widest signal (elements of one port).
    max_signal_elements : int
        Most signal elements of the whole diagram together.
    max_breakpoints : int
        Most block breakpoints (pulse edges, steps...) in one run.
    max_sample_hits : int
        Most sample hits of the discrete blocks together in one run.
    max_steps : int
        Most solver steps in one run: estimated before the run from
        ``(t_final - t0) / dt`` (fixed step) or ``/ max_step`` (adaptive,
        also a delay's bound), and counted during it; an adaptive run is
        also forecast once its steps settle
        (:class:`~blocksim.budget.StepForecast`).
    max_log_bytes : int
        Largest log (the recorded signals and states), bytes, estimated
        before allocating from the number of output points.
    """

    max_file_bytes: int = 10 * 1024 * 1024
    max_table_bytes: int = 100 * 1024 * 1024
    max_param_elements: int = 1_000_000
    max_total_elements: int = 5_000_000
    max_blocks: int = 20_000
    max_string_chars: int = 100_000
    max_ports: int = 10_000
    max_width: int = 1_000_000
    max_signal_elements: int = 10_000_000
    max_breakpoints: int = 1_000_000
    max_sample_hits: int = 10_000_000
    max_steps: int = 10_000_000
    max_log_bytes: int = 1024 * 1024 * 1024

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                from .errors import OptionError
                raise OptionError(f"limit {f.name} must be an integer >= 1, got {v!r}",
                                  param=f.name)

    def replace(self, **changes):
        """A copy with some budgets changed (unknown names are refused).

        Raises
        ------
        OptionError
            An unknown limit name (with a did-you-mean hint) or a value that
            is not an integer >= 1.
        """
        names = [f.name for f in dataclasses.fields(self)]
        for key in changes:
            if key not in names:
                from .errors import OptionError, did_you_mean
                raise OptionError(f"unknown limit {key!r} (limits: {', '.join(names)})"
                                  + did_you_mean(key, names), param=key)
        return dataclasses.replace(self, **changes)


#: The budgets in force when nothing else is asked for.
DEFAULTS = Limits()

_CURRENT: contextvars.ContextVar[Limits] = contextvars.ContextVar("blocksim_limits",
                                                                  default=DEFAULTS)


def current():
    """The :class:`Limits` in force (the innermost :func:`using`, else defaults)."""
    return _CURRENT.get()


def resolve(limits=None, **changes):
    """A :class:`Limits` from ``None`` (the current ones), a Limits or a dict.

    Parameters
    ----------
    limits : Limits or dict or None
        The budgets, or changes to the current ones by name.
    **changes
        More changes by name.

    Returns
    -------
    Limits
    """
    base = current()
    if isinstance(limits, Limits):
        base = limits
    elif isinstance(limits, dict):
        changes = {**limits, **changes}
    elif limits is not None:
        from .errors import OptionError
        raise OptionError(f"limits must be a blocksim.limits.Limits or a dict of name -> "
                          f"int, got {type(limits).__name__}", param="limits")
    return base.replace(**changes) if changes else base


@contextlib.contextmanager
def using(limits=None, **changes):
    """Context manager: run the block under other budgets.

    Parameters
    ----------
    limits : Limits or dict or None
        As for :func:`resolve`.
    **changes
        Budgets to change by name, e.g. ``max_blocks=500_000``.

    Yields
    ------
    Limits
        The budgets in force inside the block.
    """
    token = _CURRENT.set(resolve(limits, **changes))
    try:
        yield _CURRENT.get()
    finally:
        _CURRENT.reset(token)


def parse_assignment(text):
    """``"max_steps=1e8"`` -> ``("max_steps", 100000000)`` (for ``--limit``).

    Raises
    ------
    OptionError
        No ``=``, an unknown name, or a value that is not a whole number >= 1.
    """
    from .errors import OptionError

    name, eq, value = str(text).partition("=")
    name = name.strip()
    if not eq or not name:
        raise OptionError(f"--limit expects NAME=VALUE, got {str(text)[:EXCERPT]!r}")
    try:
        number = float(value.strip().replace("_", ""))
    except ValueError:
        number = math.nan
    if not math.isfinite(number) or number != int(number) or number < 1:
        raise OptionError(f"--limit {name}: expected a whole number >= 1, got "
                          f"{value.strip()[:EXCERPT]!r}", param=name)
    DEFAULTS.replace(**{name: int(number)})  # checks the name
    return name, int(number)
