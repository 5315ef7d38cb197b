"""``--plot``: the logged signals over time, one panel per group of signals.

Grouping
--------
* With ``--signals``, each comma-separated item is a panel, and ``+`` puts
  several signals in one panel: ``--signals y+r,u`` draws ``y`` and ``r``
  together above ``u``.
* Without it, each logged signal gets its own panel, except that a reference
  shares the panel of the signal it is a reference for: ``r``, ``ref``,
  ``reference`` or ``setpoint`` go with ``y``, and ``X_ref``, ``Xref``,
  ``X_sp`` go with ``X``. References are drawn dashed.
* A vector signal is one panel with one line per element (``name[i]``).
* At most :data:`MAX_PANELS` panels; the rest are left out with a note.

Outputs of discrete blocks are drawn as steps. The figure uses matplotlib's
object API (no pyplot, no display), so it works on machines without a screen.
"""

from __future__ import annotations

import importlib.util
import re

from .common import CLIError

__all__ = ["MAX_PANELS", "FORMATS", "require_matplotlib", "default_panels", "render"]

MAX_PANELS = 6
"""Most panels in one figure."""

FORMATS = ("png", "svg", "pdf")
"""File types ``--plot`` writes (from the extension)."""

_REFERENCE_OF_Y = ("r", "ref", "reference", "setpoint")
_MAX_LEGEND = 10


def require_matplotlib():
    """Raise :class:`CLIError` (exit 1) when matplotlib is not installed."""
    if importlib.util.find_spec("matplotlib") is None:
        raise CLIError("--plot needs matplotlib, which is not installed; install it with "
                       "pip install 'blocksim[plot]' (or pip install matplotlib)")


def _reference_target(name, names):
    """The signal that ``name`` is a reference for, or ``None``."""
    if name in _REFERENCE_OF_Y and "y" in names and name != "y":
        return "y"
    m = re.fullmatch(r"(.+?)(_ref|ref|_sp|_setpoint)", name)
    if m and m.group(1) in names:
        return m.group(1)
    return None


def default_panels(names):
    """Panels for the signals ``names`` (in order) when ``--signals`` is not given."""
    names = list(names)
    panels, where = [], {}
    targets = {n: _reference_target(n, names) for n in names}
    for n in names:
        if targets[n] is None:
            where[n] = len(panels)
            panels.append([n])
    for n in names:
        t = targets[n]
        if t is not None:
            if t in where:
                panels[where[t]].append(n)
            else:  # a reference of a reference: its own panel
                where[n] = len(panels)
                panels.append([n])
    return panels


def is_reference(name, panel):
    """Whether ``name`` is drawn as a reference (dashed) in ``panel``."""
    return len(panel) > 1 and _reference_target(name, panel) is not None


def render(result, panels, path, fmt, *, title="", steps=(), notes=None):
    """Draw ``panels`` of ``result`` into ``path`` as ``fmt``.

    Parameters
    ----------
    result : blocksim.Result
    panels : list of list of str
        Signal names per panel, top to bottom (at most :data:`MAX_PANELS`
        are drawn; the names left out are appended to ``notes``).
    path : str
        File to write (the caller makes the write atomic).
    fmt : str
        One of :data:`FORMATS`.
    title : str
        Figure title.
    steps : collection of str
        Signals drawn as steps (outputs of discrete blocks).
    notes : list, optional
        Receives human-readable remarks (panels left out).
    """
    from matplotlib.figure import Figure

    if len(panels) > MAX_PANELS:
        left = [n for p in panels[MAX_PANELS:] for n in p]
        if notes is not None:
            notes.append(f"plot: {len(panels)} panels, drew the first {MAX_PANELS}; left out "
                         f"{', '.join(left)} (choose with --signals)")
        panels = panels[:MAX_PANELS]
    n = max(len(panels), 1)
    fig = Figure(figsize=(8.0, 1.2 + 2.1 * n), dpi=110)
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    t = result.t
    for ax, panel in zip(axes, panels):
        lines = 0
        for name in panel:
            v = result.signals[name]
            cols = [v] if v.ndim == 1 else [v[:, i] for i in range(v.shape[1])]
            labels = [name] if v.ndim == 1 else [f"{name}[{i}]" for i in range(len(cols))]
            style = {"drawstyle": "steps-post"} if name in steps else {}
            if is_reference(name, panel):
                style.update(linestyle="--", color="0.35")
            for col, label in zip(cols, labels):
                ax.plot(t, col, label=label, linewidth=1.4,
                        marker="o" if len(t) == 1 else None, **style)
                lines += 1
        ax.set_ylabel(", ".join(panel) if len(", ".join(panel)) <= 24 else panel[0] + ", ...")
        ax.grid(True, alpha=0.3)
        if lines > 1:
            handles, labels = ax.get_legend_handles_labels()
            if len(handles) > _MAX_LEGEND:
                handles = handles[:_MAX_LEGEND]
                labels = labels[:_MAX_LEGEND - 1] + ["..."]
            ax.legend(handles, labels, loc="best", fontsize="small", framealpha=0.8)
    if not panels:
        axes[0].text(0.5, 0.5, "no signals", ha="center", va="center",
                     transform=axes[0].transAxes)
    axes[-1].set_xlabel("t [s]")
    if len(t):
        axes[-1].set_xlim(t[0], t[-1] if t[-1] > t[0] else t[0] + 1)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, format=fmt)


def render_envelopes(result, names, path, fmt, *, title=""):
    """Draw the envelope of each scalar signal of an ensemble into ``path``.

    The median over the completed runs as a line and the 5-95 % band
    shaded, one panel per signal (at most :data:`MAX_PANELS`).

    Parameters
    ----------
    result : blocksim.EnsembleResult
    names : list of str
        The signals; wider ones are left out.
    path : str
        File to write (the caller makes the write atomic).
    fmt : str
        One of :data:`FORMATS`.
    title : str
        Figure title.
    """
    from matplotlib.figure import Figure

    names = [n for n in names if result.signals[n].ndim == 2][:MAX_PANELS]
    n = max(len(names), 1)
    fig = Figure(figsize=(8.0, 1.2 + 2.1 * n), dpi=110)
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    t = result.t
    for ax, name in zip(axes, names):
        lo, mid, hi = result.envelope(name)
        ax.fill_between(t, lo, hi, alpha=0.3, linewidth=0, label="5-95 %")
        ax.plot(t, mid, linewidth=1.4, label="median")
        ax.set_ylabel(name)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small", framealpha=0.8)
    if not names:
        axes[0].text(0.5, 0.5, "no scalar signals", ha="center", va="center",
                     transform=axes[0].transAxes)
    axes[-1].set_xlabel("t [s]")
    if len(t) > 1:
        axes[-1].set_xlim(t[0], t[-1])
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, format=fmt)
