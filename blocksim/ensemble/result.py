"""The outcome of an ensemble: every run's signals on one time grid, and per-run status."""

from __future__ import annotations

import numpy as np

from ..atomic import atomic_write

__all__ = ["EnsembleResult"]


class EnsembleResult:
    """Outcome of :func:`blocksim.simulate_ensemble`.

    Parameters
    ----------
    t : ndarray, shape (T,)
        Output times, s (shared by every run).
    signals : dict of str to ndarray
        Signal name -> values, shape ``(M, T)``, or ``(M, T, width)``.
    parameters : list of dict
        One dict per run: the parameters the run set.
    errors : list of str or None
        Per run: ``None`` when it completed, else why it failed (its rows
        of ``signals`` are then NaN).
    events : sequence of int
        Per run: number of events (located switches and resets).
    stats : dict
        ``runs``, ``failed``, ``batches`` (0: every run alone), ``steps``
        (summed over batches or runs), ``wall_time`` (s), ``workers``,
        ``mode`` (``"batched"`` or ``"each run alone"``), ``backend`` (who
        evaluated the runs) and ``warnings`` (what the runs could not
        guarantee, e.g. switches not located).
    unlocated : sequence of int, optional
        Per run: switches not located (zero-crossing location off); default 0.

    Attributes
    ----------
    t, signals, parameters, errors, stats
        As given.
    events, unlocated : ndarray of int, shape (M,)
    ok : ndarray of bool, shape (M,)
        Which runs completed.
    status : list of str
        ``"ok"`` or ``"failed: <message>"`` per run.

    Examples
    --------
    ``res["y"]`` is the ``(M, T)`` array of signal ``y``; ``res.t`` its times.
    """

    def __init__(self, t, signals, parameters, errors, events, stats=None, unlocated=None):
        self.t = np.asarray(t, dtype=float)
        self.signals = dict(signals)
        self.parameters = [dict(p) for p in parameters]
        self.errors = list(errors)
        self.events = np.asarray(events, dtype=int)
        self.unlocated = np.zeros(len(self.errors), dtype=int) if unlocated is None else \
            np.asarray(unlocated, dtype=int)
        self.ok = np.array([e is None for e in self.errors], dtype=bool)
        self.stats = dict(stats or {})

    def __getitem__(self, name):
        return self.signals[name]

    def __len__(self):
        return len(self.parameters)

    @property
    def status(self):
        """``"ok"`` or ``"failed: <message>"`` for each run."""
        return ["ok" if e is None else f"failed: {e}" for e in self.errors]

    @property
    def varied(self):
        """The parameter names set by the runs, in first-seen order."""
        names = {}
        for p in self.parameters:
            names.update(dict.fromkeys(p))
        return list(names)

    def parameter_table(self):
        """Parameter name -> ndarray of shape (M,) (object dtype when not numeric)."""
        out = {}
        for name in self.varied:
            vals = [p.get(name) for p in self.parameters]
            try:
                arr = np.asarray(vals, dtype=float)
                if arr.ndim != 1:
                    raise ValueError
            except (TypeError, ValueError):
                arr = np.empty(len(vals), dtype=object)
                arr[:] = vals
            out[name] = arr
        return out

    # -- summaries -----------------------------------------------------------------
    def metrics(self, reference="r", output="y", tail=0.25):
        """Per-run summary metrics, each an ndarray of shape (M,) (NaN for failed runs).

        ``final:<s>`` (the last value) and ``max_abs:<s>`` (the largest
        absolute value) of every scalar signal; when ``reference`` and
        ``output`` are both logged, ``rms_error`` and ``max_error``: RMS and
        maximum of ``|reference - output|`` over the last ``tail`` of the
        run (the tracking error once transients have passed).

        Parameters
        ----------
        reference, output : str
            The signals compared (default ``r`` and ``y``).
        tail : float
            Fraction of the horizon, from its end, over which the errors are
            taken (default 0.25).

        Returns
        -------
        dict of str to ndarray
        """
        out = {}
        if reference in self.signals and output in self.signals \
                and self.signals[reference].ndim == 2 and self.signals[output].ndim == 2:
            t = self.t
            keep = t >= t[-1] - tail * (t[-1] - t[0]) if t.size else np.zeros(0, bool)
            e = self.signals[reference][:, keep] - self.signals[output][:, keep]
            with np.errstate(invalid="ignore"):
                out["rms_error"] = np.sqrt(np.mean(e ** 2, axis=1)) if e.shape[1] else \
                    np.full(len(self), np.nan)
                out["max_error"] = np.max(np.abs(e), axis=1) if e.shape[1] else \
                    np.full(len(self), np.nan)
        for name, v in self.signals.items():
            if v.ndim != 2 or v.shape[1] == 0:
                continue
            out[f"final:{name}"] = v[:, -1].copy()
            with np.errstate(invalid="ignore"):
                out[f"max_abs:{name}"] = np.max(np.abs(v), axis=1)
        for arr in out.values():
            arr[~self.ok] = np.nan
        return out

    def envelope(self, name, percentiles=(5, 50, 95)):
        """Percentiles over the completed runs of signal ``name`` at every time.

        Parameters
        ----------
        name : str
            A scalar signal.
        percentiles : sequence of float
            In 0..100 (default 5, 50, 95: the median and the 90 % band).

        Returns
        -------
        ndarray, shape (len(percentiles), T)
        """
        v = self.signals[name][self.ok]
        if v.ndim != 2:
            raise ValueError(f"signal {name!r} is not scalar: take one element first")
        if v.shape[0] == 0:
            return np.full((len(percentiles), self.t.size), np.nan)
        return np.percentile(v, percentiles, axis=0)

    # -- export ----------------------------------------------------------------------
    def summary_table(self):
        """``(header, rows)``: one row per run, the parameters, the metrics, the events,
        the switches not located and the status."""
        params = self.parameter_table()
        metrics = self.metrics()
        header = ["run"] + list(params) + list(metrics) + ["events", "unlocated", "status"]
        rows = []
        for i in range(len(self)):
            row = [str(i)]
            row += [_cell(params[n][i]) for n in params]
            row += [_cell(metrics[n][i]) for n in metrics]
            row += [str(int(self.events[i])), str(int(self.unlocated[i])), self.status[i]]
            rows.append(row)
        return header, rows

    def to_csv(self, path):
        """Write the summary table (one row per run) to a CSV file atomically.

        Parameters
        ----------
        path : str or path-like
            Replaced atomically: never half-written.
        """
        import csv

        header, rows = self.summary_table()

        def write(f):
            w = csv.writer(f, lineterminator="\n")
            w.writerow(header)
            w.writerows(rows)
        atomic_write(path, write, text=True)

    def to_npz(self, path):
        """Write ``t``, every signal ``(M, T)`` and every varied parameter ``(M,)`` atomically.

        Also ``ok`` (bool per run), ``status`` (strings), ``events`` and
        ``unlocated`` (ints per run). Non-numeric
        parameters are stored as strings.

        Parameters
        ----------
        path : str or path-like
            Replaced atomically: never half-written.
        """
        arrays = {"t": self.t, "ok": self.ok,
                  "status": np.array(self.status, dtype=str), "events": self.events,
                  "unlocated": self.unlocated}
        for name, v in self.signals.items():
            arrays[name] = v
        for name, v in self.parameter_table().items():
            arrays[f"param:{name}"] = v if v.dtype != object else np.array(
                [repr(x) for x in v], dtype=str)

        def write(f):
            np.savez(f, **arrays)
        atomic_write(path, write, text=False)

    def to_dataframe(self):
        """The summary table as a ``pandas.DataFrame``, one row per run (needs pandas)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("to_dataframe needs pandas: pip install pandas") from None
        data = dict(self.parameter_table())
        data.update(self.metrics())
        data["events"] = self.events
        data["unlocated"] = self.unlocated
        data["status"] = self.status
        return pd.DataFrame(data, index=pd.RangeIndex(len(self), name="run"))


def _cell(v):
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    return str(v)
