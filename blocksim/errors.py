"""Error types of blocksim.

Every error a user can cause carries where it happened: the file, line and
column of the YAML node (when the diagram came from a file), the block, and the
port or parameter. ``str(err)`` renders all of it on one line, e.g.::

    plant.yaml:12:5: block 'sat', parameter 'lower': lower (2) > upper (1)

The CLI prints that line and exits non-zero; it never shows a traceback.
"""

from __future__ import annotations

import difflib
import functools
import re
import reprlib

__all__ = [
    "BlocksimError",
    "DiagramError",
    "ParameterError",
    "ExpressionError",
    "OptionError",
    "AlgebraicLoopError",
    "SimulationError",
    "NonFiniteError",
    "LimitError",
    "did_you_mean",
    "listing",
    "natural_key",
    "location_fields",
    "excerpt",
    "MAX_LINE",
]

#: Longest line of a rendered error message; longer lines are cut in the
#: middle (a safety net: messages quote only short excerpts of the input).
MAX_LINE = 2000


def excerpt(value, limit=80):
    """``repr(value)``, cut to at most ``limit`` characters.

    Messages quote the input through this, so a 10 MB string in a file gives
    a message of one line, not 10 MB.

    Parameters
    ----------
    value : object
        What to quote (a string is shown with quotes, as by ``repr``).
    limit : int, optional
        Most characters (default 80).

    Returns
    -------
    str

    Examples
    --------
    >>> excerpt("x" * 200, 12)
    "'xxx...xxxx'"
    >>> excerpt(12)
    '12'
    """
    try:
        text = _Excerpt(limit).repr(value)
    except Exception:  # noqa: BLE001 - a repr that fails must not hide the error
        text = f"<{type(value).__name__}>"
    if len(text) <= limit:
        return text
    tail = text[-1] if text[:1] in "'\"[(" else ""
    return text[:limit - 3 - len(tail)] + "..." + tail


class _Excerpt(reprlib.Repr):
    """``reprlib`` with short lists and strings, and huge integers described."""

    def __init__(self, limit):
        super().__init__()
        self.maxstring = limit
        self.maxother = limit
        self.maxlist = self.maxtuple = self.maxdict = self.maxset = 12
        self.maxlevel = 4

    def repr_int(self, x, level):
        if x.bit_length() > 256:
            return f"<an integer of about {int(x.bit_length() * 0.30103) + 1} digits>"
        return repr(x)

    def repr_str(self, x, level):
        return super().repr_str(x[:4 * self.maxstring], level)


def _cap_lines(text, limit=MAX_LINE):
    lines = text.split("\n")
    if all(len(ln) <= limit for ln in lines):
        return text
    half = limit // 2 - 20
    return "\n".join(ln if len(ln) <= limit else
                     f"{ln[:half]} ... ({len(ln) - 2 * half} characters left out) ... {ln[-half:]}"
                     for ln in lines)


def listing(names, *, most=None, quote=True):
    """Names in a message: ``'a', 'b'``, cut after ``most``, or ``none``.

    The one helper that lists names in messages (ports, parameters, blocks).

    Parameters
    ----------
    names : iterable of str
        In the order to show.
    most : int, optional
        Show at most this many, then ``and N more``. Default: all.
    quote : bool
        Quote each name (``repr``), as messages quote what a file says.

    Examples
    --------
    >>> listing(["in1", "in2"])
    "'in1', 'in2'"
    >>> listing([])
    'none'
    >>> listing(["a", "b", "c", "d"], most=2, quote=False)
    'a, b and 2 more'
    """
    names = list(names)
    shown = names if most is None else names[:most]
    text = ", ".join(repr(n) if quote else str(n) for n in shown) or "none"
    return text + (f" and {len(names) - len(shown)} more" if len(shown) < len(names) else "")


def did_you_mean(word, candidates, *, n=1):
    """The hint ``"; did you mean 'x'?"`` for an unknown name, or ``""``.

    Parameters
    ----------
    word : str
        The name that was not found.
    candidates : iterable
        The names that exist (converted with ``str``).
    n : int, optional
        Most suggestions to make (default 1). A candidate equal to ``word``
        up to case is the only suggestion; otherwise the up to ``n`` closest
        candidates by :func:`difflib.get_close_matches`, best first.

    Returns
    -------
    str
        ``"; did you mean 'x'?"`` or ``"; did you mean 'x', 'y' or 'z'?"``,
        to append to an error message; ``""`` when nothing is close.

    Examples
    --------
    >>> did_you_mean("gian", ["gain", "sum"])
    "; did you mean 'gain'?"
    >>> did_you_mean("Gain", ["gain"])
    "; did you mean 'gain'?"
    >>> did_you_mean("xyz", ["gain"])
    ''
    """
    candidates = [str(c) for c in candidates]
    word = str(word)
    folded = {c.lower(): c for c in candidates}
    if word.lower() in folded:
        return f"; did you mean {folded[word.lower()]!r}?"
    close = difflib.get_close_matches(word, candidates, n=n)
    if not close:
        return ""
    quoted = [repr(c) for c in close]
    if len(quoted) == 1:
        return f"; did you mean {quoted[0]}?"
    return f"; did you mean {', '.join(quoted[:-1])} or {quoted[-1]}?"


def natural_key(name):
    """Sort key ordering embedded numbers by value: ``g2`` before ``g10``.

    Parameters
    ----------
    name : str
        A name such as a block, port or state name (converted with ``str``).

    Returns
    -------
    tuple
        Compare these to sort names naturally.

    Examples
    --------
    >>> sorted(["g10", "g2", "g1", "k"], key=natural_key)
    ['g1', 'g2', 'g10', 'k']
    """
    return _natural_key(str(name))


@functools.lru_cache(maxsize=1 << 16)
def _natural_key(text):
    # memoized: sorting the ports of a 20 000-block diagram asks for each name often
    parts = re.split(r"(\d+)", text)
    return tuple((0, int(p), p) if p.isdigit() else (1, p, p) for p in parts if p)


class BlocksimError(Exception):
    """Base class of every error blocksim raises on purpose.

    Parameters
    ----------
    message : str
        What went wrong and what was expected.
    file : str, optional
        Diagram file the error refers to.
    line, column : int, optional
        1-based position in ``file``.
    block : str, optional
        Name of the block concerned (dotted path inside subsystems).
    port : str, optional
        Port of ``block`` concerned.
    param : str, optional
        Parameter of ``block`` concerned.
    """

    def __init__(self, message, *, file=None, line=None, column=None,
                 block=None, port=None, param=None):
        super().__init__(message)
        self.message = message
        self.file = file
        self.line = line
        self.column = column
        self.block = block
        self.port = port
        self.param = param

    def located(self, *, file=None, line=None, column=None, block=None,
                port=None, param=None):
        """Fill in location fields that are still unknown.

        Parameters
        ----------
        file, line, column, block, port, param : optional
            As for the constructor; a field already set is kept.

        Returns
        -------
        BlocksimError
            ``self``, so that ``raise err.located(...)`` works.
        """
        for key, value in (("file", file), ("line", line), ("column", column),
                           ("block", block), ("port", port), ("param", param)):
            if getattr(self, key) is None and value is not None:
                setattr(self, key, value)
        return self

    def location(self):
        """The ``file:line:column`` prefix, or ``''`` when unknown."""
        if self.file is None:
            return ""
        text = str(self.file)
        if self.line is not None:
            text += f":{self.line}"
            if self.column is not None:
                text += f":{self.column}"
        return text

    def __str__(self):
        parts = []
        where = self.location()
        if where:
            parts.append(where)
        subject = []
        if self.block is not None:
            subject.append(f"block '{self.block}'")
        if self.port is not None:
            subject.append(f"port '{self.port}'")
        if self.param is not None:
            subject.append(f"parameter '{self.param}'")
        if subject:
            parts.append(", ".join(subject))
        parts.append(str(self.message))
        return _cap_lines(": ".join(parts))


class DiagramError(BlocksimError):
    """The diagram is invalid: bad file, unknown block or port, bad wiring."""


class ParameterError(DiagramError):
    """A block parameter is missing, of the wrong shape, or out of range."""


class ExpressionError(DiagramError):
    """An expression is malformed, refused by the safe evaluator, or failed."""


class AlgebraicLoopError(DiagramError):
    """Direct-feedthrough cycles make the diagram unsolvable by ordering.

    Parameters
    ----------
    cycles : list of list of str
        The cycles, as :attr:`cycles`.
    blocks : list of (str, str, str), optional
        ``(block, type name, "file:line:column")`` of each block in the
        cycles, in order of appearance; listed on one line under the cycles
        (``blocks: k Gain at f.yaml:7:3, ...``), so an editor can jump to
        every block of the loop.
    **where
        Location fields of :class:`BlocksimError` (``file``, ``block``...).

    Attributes
    ----------
    cycles : list of list of str
        Each cycle as the sequence of ``block.port`` names it passes through,
        starting at an output port; the last input feeds the first output.
    blocks : list of (str, str, str)
        As given (empty when the diagram has no file locations).
    """

    def __init__(self, cycles, blocks=None, **where):
        self.cycles = cycles
        self.blocks = list(blocks or [])
        lines = [" -> ".join(c) for c in cycles]
        if len(lines) == 1:
            message = "algebraic loop: " + lines[0]
        else:
            message = f"{len(lines)} algebraic loops:\n  " + "\n  ".join(lines)
        if self.blocks:
            message += "\n  blocks: " + ", ".join(f"{name} ({tname}) at {at}"
                                                 for name, tname, at in self.blocks)
        super().__init__(message, **where)


class LimitError(DiagramError):
    """A resource budget of :mod:`blocksim.limits` would be exceeded.

    Raised before the work is done; the message gives the numbers, the
    limit's name and what bounds the demand.

    Parameters
    ----------
    message : str
        What would be too large, and what bounds it.
    limit : str
        Name of the :class:`~blocksim.limits.Limits` field (``"max_steps"``).
    needed, allowed : int or float, optional
        The estimated demand and the limit in force.
    **where
        Location fields of :class:`BlocksimError`.
    """

    def __init__(self, message, *, limit, needed=None, allowed=None, **where):
        super().__init__(message, **where)
        self.limit = limit
        self.needed = needed
        self.allowed = allowed


class OptionError(BlocksimError):
    """A simulation option is invalid (unknown solver, ``dt <= 0``, ...)."""


class SimulationError(BlocksimError):
    """The run failed: a solver diverged, a block raised, a step was refused.

    Parameters
    ----------
    message : str
        What failed.
    result : blocksim.Result, optional
        What was computed up to the failure.
    time : float, optional
        Simulation time of the failure, s.
    **where
        Location fields of :class:`BlocksimError` (``block``, ``port``...).

    Attributes
    ----------
    result : blocksim.Result or None
        What was computed up to the failure, marked incomplete.
    time : float or None
        Simulation time of the failure in seconds.
    """

    def __init__(self, message, *, result=None, time=None, **where):
        super().__init__(message, **where)
        self.result = result
        self.time = time


class NonFiniteError(SimulationError):
    """A NaN or Inf appeared in a signal or state."""


def location_fields(where):
    """The known ``file``, ``line`` and ``column`` of a location mapping.

    Parameters
    ----------
    where : dict or None
        A location such as the YAML reader records (``{"file": ..., "line":
        ..., "column": ...}``); missing or ``None`` entries are left out.

    Returns
    -------
    dict
        Keyword arguments for :class:`BlocksimError` and
        :meth:`BlocksimError.located`.

    Examples
    --------
    >>> location_fields({"file": "a.yaml", "line": 3, "column": None})
    {'file': 'a.yaml', 'line': 3}
    """
    return {k: where[k] for k in ("file", "line", "column")
            if where and where.get(k) is not None}
