"""The numba kernel of :class:`~blocksim.blocks.discontinuous.RateLimiter`.

Each pass computes, element by element, what the block's method of the same
name computes (``output`` / ``output_unlocked``, ``witness``,
``update_mode``, ``on_step``), on the memory the block packs for it:

``tm`` (2,)
    The times of the last two accepted points ``[t_p, t_pp]``; NaN: none yet.
``yp``, ``up``, ``upp`` (width,)
    The output and the input at ``t_p`` and the input at ``t_pp``.

The rates are parameters (``inf`` where unlimited), never source text.
"""

from __future__ import annotations

import numpy as np

from .modes import at_least_line

__all__ = ["rate_limiter_kernel"]

_INF = "math.inf"


def rate_limiter_kernel(block, k):
    """Write pass ``k.what`` of ``block`` (see :meth:`Block.kernel`); numba only.

    Parameters
    ----------
    block : RateLimiter
        The configured block.
    k : KernelWriter

    Returns
    -------
    bool
        False for the python dialect (which calls the block's methods) and for
        passes the block has none of.
    """
    if k.dialect != "numba" or k.what not in ("output", "witness", "mode", "step"):
        return False
    n = block.outputs["out"]
    rise = _per_element(k, block.rising, n)
    fall = _per_element(k, block.falling, n)
    init = None if block.initial is None else _per_element(k, block.initial, n)
    tm, yp, up, upp = (k.memory(j) for j in range(4))
    us = [k.u("in", i) for i in range(n)]
    t = k.t
    fresh = k.local("fz")
    if k.what == "mode":
        # the start: the output is `initial`, the memory the point itself
        k.line(f"{fresh} = {tm}[0] != {tm}[0]")
        for i in range(n):
            k.line(f"{yp}[{i}] = ({_start(us, init, i)}) if {fresh} else {yp}[{i}]")
            k.line(f"{up}[{i}] = {us[i]} if {fresh} else {up}[{i}]")
        k.line(f"{tm}[0] = {t} if {fresh} else {tm}[0]")
    else:
        k.line(f"{fresh} = {tm}[0] != {tm}[0]")
    h = k.local("h")
    k.line(f"{h} = {t} - {tm}[0]")
    if k.what == "step":
        _step(k, us, init, rise, fall, tm, yp, up, upp, fresh, h, n)
        return True
    for i in range(n):
        u, m, r, f = us[i], k.mode(i), rise[i], fall[i]
        bu, bd = _bands(k, h, r, f)
        if k.what == "output":
            if k.locked:
                k.line(f"{k.y('out', i)} = {u} if ({fresh} or {m} == 0) else "
                       f"(({yp}[{i}] + {bu}) if {m} > 0 else ({yp}[{i}] + {bd}))")
            else:
                k.line(f"{k.y('out', i)} = {_limited(us, init, i, yp, h, r, f, fresh)}")
            continue
        enter_up, enter_down = _entering_now(k, u, i, t, r, f, bu, bd, tm, yp, upp)
        sec_up, sec_down = k.local("su"), k.local("sd")
        k.line(f"{sec_up} = -1.0 if math.isinf({bu}) else {u} - {up}[{i}] - {bu}")
        k.line(f"{sec_down} = -1.0 if math.isinf({bd}) else {up}[{i}] + {bd} - {u}")
        if k.what == "mode":
            rises, falls = k.local("ri"), k.local("fa")
            k.line(f"{rises} = (({sec_up} > 0.0) if {m} == 0 else ({u} - {yp}[{i}] > {bu})) "
                   f"if {h} > 0.0 else ({enter_up} > 0.0)")
            k.line(f"{falls} = (({sec_down} > 0.0) if {m} == 0 else ({u} - {yp}[{i}] < {bd})) "
                   f"if {h} > 0.0 else ({enter_down} > 0.0)")
            k.line(f"{m} = 1 if {rises} else (-1 if {falls} else 0)")
            continue
        # witness: entering (tracking), leaving (on a ramp); none before the start
        leave_up, leave_down = k.local("lu"), k.local("ld")
        at_least_line(k, leave_up, f"{yp}[{i}] - {u}")
        at_least_line(k, leave_down, f"{u} - {yp}[{i}]")
        k.line(f"{k.w(i)} = -1.0 if {fresh} else ((({sec_up}) if {h} > 0.0 else {enter_up}) "
               f"if {m} == 0 else -1.0)")
        k.line(f"{k.w(n + i)} = -1.0 if {fresh} else ((({sec_down}) if {h} > 0.0 else "
               f"{enter_down}) if {m} == 0 else -1.0)")
        k.line(f"{k.w(2 * n + i)} = -1.0 if {fresh} else (((({yp}[{i}] + {bu} - {u}) if {h} > "
               f"0.0 else {leave_up}) if {m} > 0 else ((({u} - {yp}[{i}] - {bd}) if {h} > 0.0 "
               f"else {leave_down}) if {m} < 0 else -1.0)))")
    return True


def _per_element(k, value, n):
    """Parameter sources, one per element (a scalar broadcast)."""
    return k.param(np.broadcast_to(np.asarray(value, dtype=float), (n,)))


def _start(us, init, i):
    """The output at the start: the input, or ``initial``."""
    return us[i] if init is None else init[i]


def _bands(k, h, r, f):
    """Locals of ``RateLimiter._bands(h)``: ``(r h, f h)``, at ``h <= 0`` none or unlimited."""
    bu, bd = k.local("bu"), k.local("bd")
    k.line(f"{bu} = {r} * {h} if {h} > 0.0 else ({_INF} if math.isinf({r}) else 0.0)")
    k.line(f"{bd} = {f} * {h} if {h} > 0.0 else (-{_INF} if math.isinf({f}) else 0.0)")
    return bu, bd


def _maximum(a, b):
    """Source of ``np.maximum(a, b)`` of two floats (NaN if either is)."""
    return f"(({a} if {a} >= {b} else {b}) if ({a} == {a} and {b} == {b}) else math.nan)"


def _entering_now(k, u, i, t, r, f, bu0, bd0, tm, yp, upp):
    """Locals of ``RateLimiter._entering_now`` (used where ``h <= 0``, so that
    ``bu0``, ``bd0`` are the bands of ``h = 0``)."""
    slack, rise, fall = k.local("sl"), k.local("er"), k.local("ef")
    h2 = k.local("h2")
    k.line(f"{slack} = 1e-12 * (1.0 + abs({u}))")
    k.line(f"{rise} = {u} - {yp}[{i}] - {slack} - {bu0}")
    k.line(f"{fall} = {yp}[{i}] - {u} - {slack} + {bd0}")
    k.line(f"{h2} = {t} - {tm}[1]")
    b2u, b2d = _bands(k, h2, r, f)
    s2u, s2d = k.local("tu"), k.local("td")
    k.line(f"{s2u} = -1.0 if math.isinf({b2u}) else {u} - {upp}[{i}] - {b2u}")
    k.line(f"{s2d} = -1.0 if math.isinf({b2d}) else {upp}[{i}] + {b2d} - {u}")
    k.line(f"{rise} = {rise} if {tm}[1] != {tm}[1] else {_maximum(rise, s2u)}")
    k.line(f"{fall} = {fall} if {tm}[1] != {tm}[1] else {_maximum(fall, s2d)}")
    return rise, fall


def _limited(us, init, i, yp, h, r, f, fresh):
    """Source of ``RateLimiter._limited`` for element ``i`` (Simulink's per-step rule)."""
    u = us[i]
    d = f"({u} - {yp}[{i}])"
    return (f"({_start(us, init, i)}) if {fresh} else ({yp}[{i}] if {h} <= 0.0 else "
            f"(({yp}[{i}] + {r} * {h}) if {d} > {r} * {h} else "
            f"(({yp}[{i}] + {f} * {h}) if {d} < {f} * {h} else {u})))")


def _step(k, us, init, rise, fall, tm, yp, up, upp, fresh, h, n):
    """``on_step``: the last point becomes the one before; the output there is the
    per-step rule's; then the point itself."""
    later = k.local("adv")
    k.line(f"{later} = (not {fresh}) and {k.t} > {tm}[0]")
    for i in range(n):
        k.line(f"{upp}[{i}] = {up}[{i}] if {later} else {upp}[{i}]")
    k.line(f"{tm}[1] = {tm}[0] if {later} else {tm}[1]")
    values = []
    for i in range(n):
        v = k.local("lim")
        k.line(f"{v} = {_limited(us, init, i, yp, h, rise[i], fall[i], fresh)}")
        values.append(v)
    for i in range(n):
        k.line(f"{yp}[{i}] = {values[i]}")
        k.line(f"{up}[{i}] = {us[i]}")
    k.line(f"{tm}[0] = {k.t}")
