"""Plain functions the kernels of sources with breakpoints and of tables call.

The numba back end jits them (:attr:`Block.kernel_functions`); the python back
end calls them as they are where a block's python kernel uses them. Each
computes exactly what the block's method computes, with the same floating
operations in the same order:

* :func:`pulse_high` — ``Pulse._high``;
* :func:`wave_value` — ``SignalGenerator._wave`` (square, sawtooth, triangle);
* :func:`quantizer_level` — the level ``Quantizer.update_mode`` chooses;
* :func:`cell_right`, :func:`cell_left` — the cell ``numpy.searchsorted``
  gives (a NaN sorts last, as numpy's);
* :func:`lookup2_value` — one element of ``Lookup2D.output``;
* :func:`table_value` — one element of ``FromTable.output``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["pulse_high", "wave_value", "quantizer_level", "cell_right", "cell_left",
           "lookup2_value", "table_value"]


def pulse_high(t, phase_delay, period, width):
    """Whether a Pulse is high at ``t`` (``Pulse._high``)."""
    if t < phase_delay:
        return False
    k = max(0, int(math.floor((t - phase_delay) / period)))
    while k > 0 and t < phase_delay + k * period:
        k -= 1
    while t >= phase_delay + (k + 1) * period:
        k += 1
    return t < (phase_delay + k * period) + width


def wave_value(t, f, phase, frac, kind):
    """``SignalGenerator._wave`` for ``kind`` 0 (square, ``frac`` its duty),
    1 (sawtooth) or 2 (triangle, ``frac`` 0.5)."""
    k = math.floor(t * f + phase / (2 * math.pi))
    while t < (k - phase / (2 * math.pi)) / f:
        k -= 1
    while t >= (k + 1 - phase / (2 * math.pi)) / f:
        k += 1
    edge = (k + frac - phase / (2 * math.pi)) / f
    if kind == 0:
        return 1.0 if t < edge else -1.0
    s = (t - (k - phase / (2 * math.pi)) / f) * f
    if kind == 1:
        return -1.0 + 2.0 * s
    return -1.0 + 4.0 * s if t < edge else 3.0 - 4.0 * s


def quantizer_level(v, q):
    """The level ``n`` of ``Quantizer.update_mode`` for input ``v`` (NaN: NaN)."""
    n = np.floor(v / q + 0.5)
    if v >= (n + 0.5) * q:
        n = n + 1
    if v < (n - 0.5) * q:
        n = n - 1
    return n


def cell_right(hi, v):
    """``numpy.searchsorted(hi[:-1], v, side="right")`` (the first ``i`` with
    ``hi[i] > v``; a NaN sorts last, as numpy's): the cell of ``v`` among cells
    whose tops are ``hi`` (the last one infinite)."""
    lo, top = 0, hi.size - 1
    while lo < top:
        mid = (lo + top) // 2
        if v < hi[mid]:
            top = mid
        else:
            lo = mid + 1
    return lo


def cell_left(hi, v):
    """``numpy.searchsorted(hi[:-1], v, side="left")``: the first ``i`` with ``hi[i] >= v``."""
    lo, top = 0, hi.size - 1
    while lo < top:
        mid = (lo + top) // 2
        if v <= hi[mid]:
            top = mid
        else:
            lo = mid + 1
    return lo


def lookup2_value(z, a1, a2, k1, k2, v1, v2):
    """One element of ``Lookup2D.output`` in cells ``k1``, ``k2`` at ``(v1, v2)``; ``a1``,
    ``a2`` the axes' rows per cell: bottom, top, segment, clamp, ``x[seg]``, ``x[seg + 1]``."""
    i, j = int(a1[2, k1]), int(a2[2, k2])
    tx = (v1 - a1[4, k1]) / (a1[5, k1] - a1[4, k1])
    tx = 0.0 if a1[3, k1] < 0 else (1.0 if a1[3, k1] > 0 else tx)
    ty = (v2 - a2[4, k2]) / (a2[5, k2] - a2[4, k2])
    ty = 0.0 if a2[3, k2] < 0 else (1.0 if a2[3, k2] > 0 else ty)
    return ((1 - tx) * (1 - ty) * z[i, j] + tx * (1 - ty) * z[i + 1, j]
            + (1 - tx) * ty * z[i, j + 1] + tx * ty * z[i + 1, j + 1])


def table_value(tv, ext, t, c):
    """Element ``c`` of ``FromTable.output`` at ``t``; ``tv`` the times (column 0)
    and values; ``ext`` 0 hold, 1 linear, 2 zero."""
    n = tv.shape[0]
    c += 1
    if t < tv[0, 0] or t >= tv[n - 1, 0]:
        first = t < tv[0, 0]
        if ext == 2:
            return 0.0
        if ext == 1 and n > 1 and (tv[1, 0] > tv[0, 0] if first else tv[n - 1, 0] > tv[n - 2, 0]):
            i = 0 if first else n - 2
        else:
            return tv[0, c] if first else tv[n - 1, c]
    else:
        lo, hi = 0, n            # bisect_right over the times
        while lo < hi:
            mid = (lo + hi) // 2
            if t < tv[mid, 0]:
                hi = mid
            else:
                lo = mid + 1
        i = lo - 1
    w = (t - tv[i, 0]) / (tv[i + 1, 0] - tv[i, 0])
    return tv[i, c] + w * (tv[i + 1, c] - tv[i, c])
