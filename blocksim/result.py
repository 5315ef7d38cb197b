"""Simulation results: logged signals and states over time, and their export."""

from __future__ import annotations

import numpy as np

from .atomic import atomic_write

__all__ = ["Result", "Recorder"]


class Recorder:
    """Preallocated log of chosen buffer entries at output times.

    The log is column-major, so each logged entry's history is one
    contiguous column that the :class:`Result` hands out without copying.

    Parameters
    ----------
    index : ndarray of int
        Buffer positions recorded at each time (signals, then states).
    capacity : int
        Rows allocated up front; the log doubles when full.
    """

    def __init__(self, index, capacity):
        self.index = np.asarray(index, dtype=np.intp)
        self.capacity = max(int(capacity), 16)
        self.t = np.empty(self.capacity)
        self.data = np.empty((self.capacity, self.index.size), order="F")
        self.n = 0

    def reserve(self, rows):
        """Make room for ``rows`` more rows (doubling the capacity as needed)."""
        cap = self.capacity
        while self.n + rows > cap:
            cap *= 2
        if cap != self.capacity:
            self.capacity = cap
            t = np.empty(cap)
            t[:self.n] = self.t[:self.n]
            data = np.empty((cap, self.index.size), order="F")
            data[:self.n] = self.data[:self.n]
            self.t, self.data = t, data

    def add(self, t, buf):
        """Record ``buf[index]`` at time ``t``."""
        if self.n == self.capacity:
            self.reserve(1)
        self.t[self.n] = t
        self.data[self.n] = buf[self.index]
        self.n += 1

    def columns(self):
        """``(t, data)``: views of the rows recorded so far (no copy)."""
        return self.t[:self.n], self.data[:self.n]


_CSV_ROWS = 4096      # rows formatted by one string operation (bounds the memory)


class Result:
    """Outcome of :func:`blocksim.simulate`.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Output times, s.
    signals : dict of str to ndarray
        Logged signals (see Attributes).
    states : ndarray, shape (n, n_states)
        Logged continuous states.
    state_names : list of str
        One name per state column.
    complete : bool, default True
        False when the run stopped early.
    error : str, optional
        The message of the error that stopped it.
    stats : dict, optional
        Run statistics (see Attributes).
    events : list of (float, str, str), optional
        The run's events (see Attributes).

    Attributes
    ----------
    t : ndarray, shape (n,)
        Output times, s.
    signals : dict of str to ndarray
        Logged signal name -> values, shape ``(n,)`` for width 1 else
        ``(n, width)``.
    states : ndarray, shape (n, n_states)
        Continuous states at the output times.
    state_names : list of str
        ``block`` or ``block[i]`` per state column.
    complete : bool
        ``False`` when the run stopped early on an error.
    error : str or None
        The message of that error.
    stats : dict
        ``solver``, ``steps`` (accepted), ``rhs_evaluations``,
        ``wall_time`` (s), ``blocks``, ``states``, ``events`` (how many),
        ``warnings`` (list of str: where accuracy is not guaranteed).
    events : list of (float, str, str)
        ``(t, block, kind)`` of every event, in time order: ``"switch"`` (a
        located zero crossing changed the block's mode), ``"reset"`` (it
        also reset a state), ``"unlocated"`` (a switch with zero-crossing
        location off, at the first accepted step past the crossing, or one
        a block decides by its rule on the step, not at the instant it
        stands for: a rate limiter starting to limit).
    """

    def __init__(self, t, signals, states, state_names, *, complete=True, error=None,
                 stats=None, events=None):
        self.t = t
        self.signals = signals
        self.states = states
        self.state_names = state_names
        self.complete = complete
        self.error = error
        self.stats = dict(stats or {})
        self.events = list(events or [])

    @property
    def warnings(self):
        """Statements of where this run's accuracy is not guaranteed (list of str)."""
        return list(self.stats.get("warnings", ()))

    def event_times(self, block=None, kind=None):
        """Times of the events, in s.

        Parameters
        ----------
        block : str, optional
            Only this block's events.
        kind : str, optional
            Only events of this kind (``"switch"``, ``"reset"``, ``"unlocated"``).

        Returns
        -------
        ndarray, shape (n,)
        """
        return np.array([t for t, b, k in self.events
                         if (block is None or b == block) and (kind is None or k == kind)])

    def __getitem__(self, name):
        return self.signals[name]

    def __contains__(self, name):
        return name in self.signals

    def __repr__(self):
        state = "complete" if self.complete else f"incomplete ({self.error})"
        return (f"<Result {len(self.t)} points, t in [{self.t[0] if len(self.t) else 0:g}, "
                f"{self.t[-1] if len(self.t) else 0:g}], signals {list(self.signals)}, {state}>")

    # -- tables -----------------------------------------------------------------
    def columns(self, signals=None):
        """Header and matrix of the CSV layout.

        Parameters
        ----------
        signals : sequence of str, optional
            Signal names to include (default all, in logging order).

        Returns
        -------
        header : list of str
            ``t``, then one column per signal (``name[i]`` for element i
            of a vector signal).
        table : ndarray, shape (n, len(header))
        """
        names = list(self.signals) if signals is None else list(signals)
        header, cols = ["t"], [self.t]
        for name in names:
            v = self.signals[name]
            if v.ndim == 1:
                header.append(name)
                cols.append(v)
            else:
                for i in range(v.shape[1]):
                    header.append(f"{name}[{i}]")
                    cols.append(v[:, i])
        return header, np.column_stack(cols)

    def to_csv(self, path, signals=None):
        """Write the CSV (header ``t,...``) atomically to ``path``.

        Parameters
        ----------
        path : str or path-like
            The file to write (replaced atomically: never half-written).
        signals : sequence of str, optional
            Signal names to include (default all, in logging order).
        """
        header, table = self.columns(signals)

        def write(f):
            f.write(",".join(header) + "\n")
            # what np.savetxt(fmt="%.17g") writes, formatted a block of rows at a time
            row = ",".join(["%.17g"] * table.shape[1]) + "\n"
            for k in range(0, table.shape[0], _CSV_ROWS):
                block = table[k:k + _CSV_ROWS]
                f.write((row * block.shape[0]) % tuple(block.ravel().tolist()))
        atomic_write(path, write, text=True)

    def to_npz(self, path, signals=None):
        """Write ``t``, each signal and ``states`` to an ``.npz`` atomically.

        Parameters
        ----------
        path : str or path-like
            The file to write (replaced atomically: never half-written).
        signals : sequence of str, optional
            Signal names to include (default all, in logging order).
        """
        names = list(self.signals) if signals is None else list(signals)
        arrays = {"t": self.t, "states": self.states,
                  "state_names": np.array(self.state_names, dtype=str)}
        arrays.update({f"signal:{n}": self.signals[n] for n in names})

        def write(f):
            np.savez(f, **arrays)
        atomic_write(path, write, text=False)

    def to_dataframe(self, signals=None):
        """The CSV table as a ``pandas.DataFrame`` indexed by ``t`` (needs pandas).

        Parameters
        ----------
        signals : sequence of str, optional
            Signal names to include (default all, in logging order).

        Returns
        -------
        pandas.DataFrame
        """
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("to_dataframe needs pandas: pip install pandas") from None
        header, table = self.columns(signals)
        return pd.DataFrame(table[:, 1:], index=pd.Index(table[:, 0], name="t"),
                            columns=header[1:])

