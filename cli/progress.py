"""A progress bar on stderr for long runs.

The library reports progress through a callback option of
:func:`blocksim.simulate`: ``progress(t, t_final)``, called every few hundred
accepted steps and once at the end. :class:`ProgressBar` is such a callable.
It draws nothing during the first ``delay`` seconds (short runs stay quiet),
redraws at most ten times a second, and erases itself when done, so the
terminal is left clean. It is only created when stderr is a terminal and
``--quiet`` is not given (see :func:`make_progress`).
"""

from __future__ import annotations

import os
import shutil
import sys
import time

__all__ = ["ProgressBar", "make_progress", "DELAY_ENV"]


class ProgressBar:
    """Callable ``bar(t, t_final)`` drawing ``[#####.....]  48%  t = 4.8 / 10 s``.

    Parameters
    ----------
    stream : file
        Where to draw (a terminal).
    delay : float
        Seconds of silence before the bar first appears.
    interval : float
        Least time between two redraws, s.
    t0 : float
        Start time of the simulation, s.
    clock : callable
        Wall clock (for tests).
    unit : str
        ``"time"``: the bar counts simulation time ``t`` in s; anything else
        names what it counts (``"runs"``).
    """

    def __init__(self, stream=None, *, delay=1.0, interval=0.1, t0=0.0, clock=time.monotonic,
                 unit="time"):
        self.stream = sys.stderr if stream is None else stream
        self.unit = unit
        self.delay = delay
        self.interval = interval
        self.t0 = t0
        self.clock = clock
        self.start = clock()
        self.last_draw = None
        self.shown = False

    def __call__(self, t, t_final):
        now = self.clock()
        elapsed = now - self.start
        if elapsed < self.delay:
            return
        if self.last_draw is not None and now - self.last_draw < self.interval \
                and t < t_final:
            return
        self.last_draw = now
        self.draw(t, t_final, elapsed)

    def line(self, t, t_final, elapsed, width=80):
        """The text of the bar for simulation time ``t``."""
        span = t_final - self.t0
        frac = 0.0 if span <= 0 else min(max((t - self.t0) / span, 0.0), 1.0)
        where = (f"t = {t:.4g} / {t_final:.4g} s" if self.unit == "time"
                 else f"{t:.0f} / {t_final:.0f} {self.unit}")
        tail = f" {frac * 100:3.0f}%  {where}  {elapsed:.1f} s"
        if 0 < frac < 1:
            left = elapsed * (1 - frac) / frac
            tail += f", ~{left:.0f} s left" if left >= 1 else ", <1 s left"
        # A fixed bar length (the tail's length varies from draw to draw).
        cells = max(10, min(40, width - 60))
        done = int(round(frac * cells))
        return "[" + "#" * done + "." * (cells - done) + "]" + tail

    def draw(self, t, t_final, elapsed):
        width = shutil.get_terminal_size((80, 24)).columns
        text = self.line(t, t_final, elapsed, width)[:max(width - 1, 1)]
        try:
            self.stream.write("\r" + text + "\x1b[K")
            self.stream.flush()
            self.shown = True
        except (OSError, ValueError):
            pass

    def close(self):
        """Erase the bar if it was drawn."""
        if self.shown:
            try:
                self.stream.write("\r\x1b[K")
                self.stream.flush()
            except (OSError, ValueError):
                pass
            self.shown = False


DELAY_ENV = "BLOCKSIM_PROGRESS_DELAY"
"""Environment variable: seconds before the bar appears (default 1; for tests)."""


def make_progress(quiet, stream=None, unit="time"):
    """A :class:`ProgressBar` on stderr, or ``None`` when not on a terminal or quiet."""
    stream = sys.stderr if stream is None else stream
    if quiet:
        return None
    try:
        tty = stream.isatty()
    except (AttributeError, ValueError):
        tty = False
    if not tty or os.environ.get("TERM") == "dumb":
        return None
    try:
        delay = float(os.environ.get(DELAY_ENV, "1"))
    except ValueError:
        delay = 1.0
    return ProgressBar(stream, delay=delay, unit=unit)
