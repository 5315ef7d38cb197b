"""The plan-independent pieces of the generated fixed-step loop: plain functions over arrays.

The loop that :mod:`blocksim.compile.codegen` emits for a plan calls these
instead of carrying their statements in its text. In the numba back end they
are jitted once (:mod:`blocksim.compile.loop_jit`) and cached with the
package, so a new plan's compile pays only for its own code: numba's compile
time grows with the statements of a function, and these are the same in
every plan. They compute exactly what the statements they replace computed
(the same operations in the same order), so every back end keeps the
interpreted one's numbers to round-off.

Shapes: state vectors ``(n_states,)``; ``buf`` the signal buffer; ``w``,
``wp`` the witnesses at the end and the start of a step ``(>= nw,)``;
``BP`` the pending breakpoint times (sorted in ``[ib, nbp)``), ``BD`` the
delay each comes out of (-1: the driver's own), ``BR`` the replays each
schedules (a row of taus, NaN for none, then their delays' numbers).
"""

from __future__ import annotations

import math

__all__ = ["axpy", "heun_sum", "rk4_sum", "all_finite", "any_changed", "log_point",
           "copy_into", "same_signals", "next_stop", "hit_flags", "replays", "illinois_point",
           "illinois_update", "masked_max", "masked_changed", "start_location",
           "event_replays", "record_event"]


def axpy(out, k, h, x):
    """``out = k * h + x`` element by element (an explicit stage's state)."""
    for i in range(out.size):
        out[i] = k[i] * h + x[i]
    return 0


def heun_sum(xn, x, k1, k2, h):
    """Heun's step: ``xn = (k1 + k2) * (h / 2) + x``."""
    for i in range(xn.size):
        xn[i] = (k1[i] + k2[i]) * (0.5 * h) + x[i]
    return 0


def rk4_sum(xn, x, k1, k2, k3, k4, h6):
    """The classic Runge-Kutta step: ``xn = (k1 + 2 k2 + 2 k3 + k4) * h6 + x``, ``h6 = h / 6``."""
    for i in range(xn.size):
        xn[i] = (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) * h6 + x[i]
    return 0


def all_finite(buf):
    """Whether every signal in ``buf`` is finite (their sum is: one pass, no branch)."""
    tot = 0.0
    for i in range(buf.size):
        tot += buf[i]
    return math.isfinite(tot)


def any_changed(w, wp, nw):
    """Whether a witness changed activity (``> 0``) between ``wp`` and ``w``."""
    for i in range(nw):
        if (w[i] > 0.0) != (wp[i] > 0.0):
            return True
    return False


def log_point(LT, LD, LI, buf, row, k_out, out_t, every, t, snap):
    """Log the point ``t`` into row ``row`` of ``LT``/``LD`` (the signals ``buf[LI]``)
    when it is logged: every point, or the next output time ``out_t[k_out]``
    (within ``snap`` s). Returns the next ``(row, k_out)``."""
    if every or (k_out < out_t.size and abs(out_t[k_out] - t) <= snap):
        LT[row] = t if every else out_t[k_out]
        for j in range(LI.size):
            LD[row, j] = buf[LI[j]]
        row += 1
        if not every:
            k_out += 1
    return row, k_out


def copy_into(dst, src):
    """``dst[:] = src`` (sizes equal)."""
    for i in range(src.size):
        dst[i] = src[i]
    return 0


def same_signals(buf, old):
    """Whether ``buf`` equals ``old`` (NaN equal to NaN): the signals settled."""
    for i in range(buf.size):
        if buf[i] != old[i] and (buf[i] == buf[i] or old[i] == old[i]):
            return False
    return True


def next_stop(t_stop, P, TK, TI, BP, ib, nbp):
    """The next point the loop must land on (s): the next sample hit, the next pending
    breakpoint ``BP[ib]`` or ``t_stop``, whichever comes first.

    Sampled block ``j``'s next hit is ``P[TI[j, 0]] + TK[j] * P[TI[j, 1]]`` (offset
    plus tick times period, as ``Context.due_hits`` computes it). A Python float.
    """
    se = t_stop
    for j in range(TK.size):
        tj = float(P[TI[j, 0]] + TK[j] * P[TI[j, 1]])
        if tj < se:
            se = tj
    if ib < nbp and BP[ib] < se:
        se = float(BP[ib])
    return se


def hit_flags(HF, P, TK, TI, t, snap):
    """``HF[j] = 1`` where sampled block ``j`` has a hit at ``t`` (within ``snap`` s), else 0."""
    for j in range(TK.size):
        HF[j] = 1 if P[TI[j, 0]] + TK[j] * P[TI[j, 1]] <= t + snap else 0
    return 0


def replays(table, row, t, tfin, BP, BD, BR, ib, nbp):
    """Schedule the replays of one origin at ``t`` (s) into the pending breakpoints.

    ``table[row]`` holds the taus (s; NaN: none) of the delays it passes
    through, then those delays' numbers; each replay at ``t + tau <= tfin``
    is inserted into ``BP[ib:nbp]`` in order (as the driver's
    ``_Breakpoints.discontinuity`` schedules it), with no replays of its own.

    Returns
    -------
    (nbp, full)
        The new end of the pending breakpoints, and whether one did not fit
        (``BP`` is full: the loop stops with an internal error).
    """
    half = table.shape[1] // 2
    full = False
    for r in range(half):
        tau = table[row, r]
        if tau == tau:
            tn = t + tau
            if tn <= tfin:
                if nbp < BP.size:
                    p = nbp
                    while p > ib and BP[p - 1] > tn:
                        BP[p] = BP[p - 1]
                        BD[p] = BD[p - 1]
                        for r2 in range(BR.shape[1]):
                            BR[p, r2] = BR[p - 1, r2]
                        p -= 1
                    BP[p] = tn
                    BD[p] = int(table[row, half + r])
                    for r2 in range(BR.shape[1]):
                        BR[p, r2] = math.nan
                    nbp += 1
                else:
                    full = True
    return nbp, full


def illinois_point(a, b, fa, fb, since, width, tol):
    """The next point of the Illinois location of a crossing in the bracket ``(a, b]``.

    The secant point of ``(a, fa)``, ``(b, fb)``, or the midpoint where three
    iterations did not halve the bracket (``since``) or the secant is
    undefined; kept ``tol / 2`` inside the bracket. Returns
    ``(t, since, width)``.
    """
    if since >= 3 or not fb > fa:
        tc = 0.5 * (a + b)
        since = 0
        width = 0.5 * (b - a)
    else:
        tc = b - fb * (b - a) / (fb - fa)
    return float(min(max(tc, a + 0.5 * tol), b - 0.5 * tol)), since, width


def illinois_update(hit, g, tc, a, b, fa, fb, side, since, width):
    """The bracket after the point ``tc`` with ``g`` there (``hit``: crossed by then).

    The end on the point's side moves to it; the other end's value is
    halved when the same side moved twice (Illinois). Returns
    ``(a, b, fa, fb, side, since, width)``.
    """
    if hit:
        b = tc
        fb = max(g, 0.0)
        if side == 1:
            fa *= 0.5
        side = 1
    else:
        a = tc
        fa = min(g, -1e-300)
        if side == -1:
            fb *= 0.5
        side = -1
    if b - a <= 0.5 * width:
        since = 0
        width = b - a
    else:
        since += 1
    return a, b, fa, fb, side, since, width


def masked_max(mask, sg, w, nw):
    """The largest of the crossing witnesses ``sg * w`` (``mask``), ``-inf`` for none."""
    g = -math.inf
    for i in range(nw):
        if mask[i]:
            v = sg[i] * w[i]
            if v > g:
                g = v
    return g


def start_location(mask, sg, w, wp, nw):
    """Mark the witnesses that changed activity (``mask``), sign them to rise through
    0 (``sg``), and return ``(fa, fb)``: their largest at the step's start and end."""
    for i in range(nw):
        mask[i] = (w[i] > 0.0) != (wp[i] > 0.0)
        sg[i] = -1.0 if wp[i] > 0.0 else 1.0
    return masked_max(mask, sg, wp, nw), masked_max(mask, sg, w, nw)


def masked_changed(mask, w, wp, nw):
    """Whether a witness of ``mask`` changed activity between ``wp`` and ``w``."""
    for i in range(nw):
        if mask[i] and (w[i] > 0.0) != (wp[i] > 0.0):
            return True
    return False


def event_replays(EW, e, nw, RW, t, tfin, BP, BD, BR, ib, nbp):
    """Schedule the replays of crossing ``e`` at ``t`` (s): those of every witness that
    changed activity there (``EW[e]``; its delays in ``RW[i]``). Returns
    ``(nbp, full)`` as :func:`replays`."""
    full = False
    for i in range(nw):
        if EW[e, i] != EW[e, nw + i]:
            nbp, f = replays(RW, i, t, tfin, BP, BD, BR, ib, nbp)
            full = full or f
    return nbp, full


def record_event(EW, e, w, wp, nw):
    """Row ``e`` of ``EW``: the witnesses' activity before (``[:nw]``) and at (``[nw:]``)
    the crossing."""
    for i in range(nw):
        EW[e, i] = 1 if wp[i] > 0.0 else 0
        EW[e, nw + i] = 1 if w[i] > 0.0 else 0
    return 0
