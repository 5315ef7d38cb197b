"""The numba fixed-step loop and crossing location, compiled once for every plan.

A plan's numba module holds its passes only (:mod:`.codegen`): ``_f`` (the
derivative at a state, every signal on the way), ``witness``, ``_step`` (the
``on_step`` kernels), ``_modes`` (the mode choice) and ``_upd`` (the sample
hits' ``on_update``), numba ``cfunc`` s over addresses: ``_f(t, x, d, frame)``
and ``g(t, frame)``, where ``frame`` is the address of an int64 vector of the
addresses and sizes of the arrays they read (``GeneratedContext._frame``).
The loop below takes them as arguments (numba types them
``FunctionType``), so it compiles once, is cached beside the package, and
serves every plan: a new plan compiles its passes only. An adaptive solver's
RHS is the same ``_f``, called through its address (:func:`rhs_at`, :func:`rhs_with`).

The plan's features the generated loop was written for are arguments here
(``method`` 0 euler, 1 heun, 2 rk4; ``nw`` witnesses; ``events``: the loop
takes its crossings itself, 1 located, 2 with location off: the switches at
its accepted points; 3: location off, each switch handed back, status 8 where
one shows at an accepted point only after ``on_step``; ``cross``: it passes sample hits and
breakpoints; ``hooks``: ``on_step`` kernels; ``hits``: ``on_update`` at
sample hits; ``replays``: it schedules the delays' replays; ``settle``: most
evaluations until the modes settle; ``checked``: a stage with a non-finite
signal ends the loop, status 4; else the stages' ``_f`` stores no signals, the
frame's ``FRAME_STORE`` off). The arithmetic is the generated loop's,
step for step (see :meth:`blocksim.compile.codegen._Generator.advance` and
``locate``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import carray, literal_unroll, njit

from .codegen import FRAME_STORE
from .loop_jit import (all_finite, any_changed, axpy, call_f, copy_into, event_replays,
                       frame_pointer, heun_sum, hit_flags, illinois_point, illinois_update,
                       log_point, masked_changed, masked_max, next_stop, record_event,
                       replays, rk4_sum, same_signals, start_location)

__all__ = ["advance", "locate", "rhs_at", "rhs_with"]

_jit = njit(cache=True, error_model="numpy")


@_jit
def _stages(method, f, t, h, tl, x, k1, xn, xs, k2, k3, k4, fa, buf, checked):
    """``xn``: the state at ``t + h`` from ``x`` and ``k1`` (the last stage at ``tl``).
    Returns False where ``checked`` and a stage left a non-finite signal."""
    xp, k2p, k3p, k4p = xs.ctypes.data, k2.ctypes.data, k3.ctypes.data, k4.ctypes.data
    if method == 0:
        axpy(xn, k1, h, x)
        return True
    if method == 1:
        axpy(xs, k1, h, x)
        f(tl, xp, k2p, fa)
        if checked and not all_finite(buf):
            return False
        heun_sum(xn, x, k1, k2, h)
        return True
    hh = 0.5 * h
    axpy(xs, k1, hh, x)
    f(t + hh, xp, k2p, fa)
    if checked and not all_finite(buf):
        return False
    axpy(xs, k2, hh, x)
    f(t + hh, xp, k3p, fa)
    if checked and not all_finite(buf):
        return False
    axpy(xs, k3, h, x)
    f(tl, xp, k4p, fa)
    if checked and not all_finite(buf):
        return False
    h6 = h / 6.0
    rk4_sum(xn, x, k1, k2, k3, k4, h6)
    return True


@_jit
def _settle(mds, f, t, x, k1, fa, buf, BB, settle):
    """Every block with modes chooses its mode, the signals and ``k1`` follow, until
    no signal changes (at most ``settle`` rounds): ``Context._settle_modes``."""
    it = 0
    while True:
        copy_into(BB, buf)
        mds(t, fa)
        f(t, x.ctypes.data, k1.ctypes.data, fa)
        it += 1
        if same_signals(buf, BB) or it == settle:
            return


@_jit
def _switch_at(hooks, stp, mds, f, wit, t, x, k1, fa, buf, BB, settle, w, wp, LT, LD, LI,
               row, k_out, out_t, every, snap):
    """An accepted point where modes switch, as ``Context.major`` with the modes: the
    ``on_step`` kernels, the modes settled (``k1`` the derivative after), ``on_step``
    again, the point logged and its witnesses kept. Returns ``(finite, row, k_out)``:
    False where a signal is not finite (the point is not logged)."""
    if hooks:
        stp(t, fa)
    _settle(mds, f, t, x, k1, fa, buf, BB, settle)
    if hooks:
        stp(t, fa)
    if not all_finite(buf):
        return False, row, k_out
    row, k_out = log_point(LT, LD, LI, buf, row, k_out, out_t, every, t, snap)
    wit(t, fa)
    copy_into(wp, w)
    return True, row, k_out


@_jit
def _changed_after(wit, t, fa, w, wp, nw):
    """Location off, the switches handed back: the witnesses at the accepted point
    ``t`` again after ``on_step`` (as the driver's ``Run._unlocated`` sees them: a
    rate limiter's read its last point), and whether one changed activity."""
    wit(t, fa)
    return any_changed(w, wp, nw)


@_jit
def _next(cross, t_stop, P, TK, TI, BP, ib, nbp):
    return next_stop(t_stop, P, TK, TI, BP, ib, nbp) if cross else t_stop


@_jit
def advance(method, nw, events, cross, hooks, hits, replay, settle, checked,
            f, wit, stp, mds, upd, FR0, FR1,
            t, n, t_stop, dt, grid0, snap, max_n, y_arr, k1_arr, buf, w, wp, P, M,
            out_t, k_out, every, LT, LD, LI, row, TK, HF, BP, BT, WK, HZ, nbp0, tfin,
            BR, BD, RW, RS, EVT, EW, EM, BB, WB, TI):
    """Plain fixed steps through sample hits and breakpoints: what the generated
    ``advance`` does (same arguments and returns, see ``codegen``), for any plan."""
    fa0 = FR0.ctypes.data
    fa1 = FR1.ctypes.data
    x = WK[0]
    k1 = WK[1]
    xn = WK[2]
    k1n = WK[3]
    xs = WK[4]
    k2 = WK[5]
    k3 = WK[6]
    k4 = WK[7]
    for i in range(x.size):
        x[i] = y_arr[i]
        k1[i] = k1_arr[i]
    # (the counters start as int64, not as the literal 0: numba would compile each
    # helper they are passed to once more for the literal)
    zero = np.int64(0)
    steps = zero
    status = 0
    n_out = out_t.size
    nb = zero
    ib = zero
    nbp = nbp0
    nev = zero
    loc = 0
    la = lb = fa = fb = width = 0.0
    side = since = lit = zero
    sg = WB[0]
    se = _next(cross, t_stop, P, TK, TI, BP, ib, nbp)
    sm = np.nextafter(se, -math.inf)
    while steps < max_n:
        if status == 7:
            break
        if loc == 0:
            tg = grid0 + n * dt
            bound = False
            if tg >= se - snap:
                if se >= t_stop - snap:
                    status = 1
                    break
                te = se
                bound = True
            else:
                te = tg
            if not every and k_out < n_out and out_t[k_out] < te - snap:
                status = 2
                break
        else:
            bound = False
            if loc == 1:
                te, since, width = illinois_point(la, lb, fa, fb, since, width, snap)
            else:
                te = lb
        h = te - t
        tl = t + h
        if bound and tl >= se:
            tl = sm
        if not checked:
            FR0[FRAME_STORE] = 0        # (the stages' signals: nothing reads them)
        ok = _stages(method, f, t, h, tl, x, k1, xn, xs, k2, k3, k4, fa0, buf, checked)
        FR0[FRAME_STORE] = 1
        if not ok:
            status = 4
            break
        f(sm if bound else te, xn.ctypes.data, k1n.ctypes.data, fa0)
        if nw:
            wit(te, fa0)
        switched = False
        if events == 2:
            # location off: a switch at the accepted point, as the driver's
            # Run._unlocated takes it (on_step, the modes settled, on_step again);
            # on a breakpoint, its modes are chosen there (below)
            if any_changed(w, wp, nw):
                if nev >= EVT.size or not all_finite(buf):
                    status = 3
                    break
                record_event(EW, nev, w, wp, nw)
                EVT[nev] = te
                nev += 1
                switched = True
            if switched and not bound:
                steps += 1
                n += 1
                t = te
                x, xn = xn, x
                ok, row, k_out = _switch_at(hooks, stp, mds, f, wit, t, x, k1, fa0, buf, BB,
                                            settle, w, wp, LT, LD, LI, row, k_out, out_t,
                                            every, snap)
                if not ok:
                    status = 6
                    break
                continue
        elif events == 1:
            if loc == 1:
                g = masked_max(EM, sg, w, nw)
                hit = masked_changed(EM, w, wp, nw)
                la, lb, fa, fb, side, since, width = illinois_update(
                    hit, g, te, la, lb, fa, fb, side, since, width)
                lit += 1
                if lb - la <= snap or lit >= 200:
                    loc = 2
                continue
            if loc == 2:
                loc = 0
                if lb >= se - snap:
                    status = 3
                    break
                record_event(EW, nev, w, wp, nw)
                EVT[nev] = te
                nev += 1
                steps += 1
                t = te
                x, xn = xn, x
                ok, row, k_out = _switch_at(hooks, stp, mds, f, wit, t, x, k1, fa0, buf, BB,
                                            settle, w, wp, LT, LD, LI, row, k_out, out_t,
                                            every, snap)
                if not ok:
                    status = 6
                    break
                nbp, full = event_replays(EW, nev - 1, nw, RW, t, tfin, BP, BD, BR, ib, nbp)
                if full:
                    status = 7
                n = int(math.floor((t - grid0 + snap) / dt)) + 1
                se = _next(cross, t_stop, P, TK, TI, BP, ib, nbp)
                sm = np.nextafter(se, -math.inf)
                continue
            if any_changed(w, wp, nw):
                if nev >= EVT.size:
                    status = 3
                    break
                fa, fb = start_location(EM, sg, w, wp, nw)
                la = t
                lb = te
                side = since = lit = zero
                width = lb - la
                loc = 2 if lb - la <= snap else 1
                continue
        elif any_changed(w, wp, nw):
            status = 3
            break
        if not all_finite(buf):
            status = 4
            break
        t = te
        x, xn = xn, x
        steps += 1
        if bound:
            if hooks:
                stp(t, fa0)
            hit_flags(HF, P, TK, TI, t, snap)
            f(t, x.ctypes.data, k1n.ctypes.data, fa1)
            if nw:
                wit(t, fa0)
            if events == 2 and (switched or any_changed(w, wp, nw)):
                # location off: the modes chosen at the point (Context.major there)
                _settle(mds, f, t, x, k1n, fa0, buf, BB, settle)
                wit(t, fa0)
            elif any_changed(w, wp, nw):
                status = 5
            if not all_finite(buf):
                status = 5
            if status == 5:
                n = int(math.floor((t - grid0 + snap) / dt)) + 1
                break
            if hooks:
                stp(t, fa0)
            if hits:
                upd(t, fa1)
            if replay and hits:
                for j in range(HF.size):
                    if HF[j]:
                        nbp, full = replays(RS, j, t, tfin, BP, BD, BR, ib, nbp)
                        if full:
                            status = 7
            BT[nb] = t
            nb += 1
            while ib < nbp and BP[ib] <= t + snap:
                if replay:
                    nbp, full = replays(BR, ib, t, tfin, BP, BD, BR, ib, nbp)
                    if full:
                        status = 7
                ib += 1
            n = int(math.floor((t - grid0 + snap) / dt)) + 1
            se = _next(cross, t_stop, P, TK, TI, BP, ib, nbp)
            sm = np.nextafter(se, -math.inf)
        else:
            n += 1
            if hooks:
                stp(t, fa0)
                if events == 3 and _changed_after(wit, t, fa0, w, wp, nw):
                    status = 8
                    break
        row, k_out = log_point(LT, LD, LI, buf, row, k_out, out_t, every, t, snap)
        copy_into(wp, w)
        k1, k1n = k1n, k1
    for i in range(x.size):
        y_arr[i] = x[i]
        k1_arr[i] = k1[i]
    return t, n, steps, row, k_out, status, nb, nev, ib, nbp


@_jit
def _dense(method, f, ta, tq, se, sm, x, k1, out, xs, k2, k3, k4, fa, buf):
    """The step from ``(ta, x)`` taken again to ``tq`` (its last stage at the left limit
    ``sm`` where ``tq`` reaches the segment's end ``se``), its state into ``out``."""
    h = tq - ta
    tl = ta + h
    if tl >= se:
        tl = sm
    _stages(method, f, ta, h, tl, x, k1, out, xs, k2, k3, k4, fa, buf, False)


@_jit
def _at(f, wit, tq, xv, dd, se, sm, fa):
    """The left limits of the signals and the witnesses at ``tq`` from the state ``xv``."""
    tc = tq
    if tq >= se:
        tc = sm
    f(tc, xv.ctypes.data, dd.ctypes.data, fa)
    wit(tq, fa)


@_jit
def locate(method, nw, f, wit, FR0, ta, xa, k1a, tb, wa, wb, mask, tol, se, sm, buf, w, xb):
    """A crossing of the witnesses ``mask`` in the last step ``(ta, tb]``, taken again
    shorter: what the generated ``locate`` does (Illinois with bisections, see
    ``codegen``), for any plan. Returns the bracket's right end; ``xb`` gets the
    state there, ``buf`` and ``w`` its signals (left limits) and witnesses."""
    fa0 = FR0.ctypes.data
    x = xa
    k1 = k1a
    xs = np.empty(xa.size)
    k2 = np.empty(xa.size)
    k3 = np.empty(xa.size)
    k4 = np.empty(xa.size)
    dd = np.empty(xa.size)
    xc = np.empty(xa.size)
    xbt = xb
    sg = np.empty(nw)
    for i in range(nw):
        sg[i] = -1.0 if wa[i] > 0.0 else 1.0
    a = ta
    b = tb
    fa = masked_max(mask, sg, wa, nw)
    fb = masked_max(mask, sg, wb, nw)
    _dense(method, f, ta, tb, se, sm, x, k1, xbt, xs, k2, k3, k4, fa0, buf)
    side = since = np.int64(0)      # (int64, not the literal 0: see advance)
    width = b - a
    for _it in range(200):
        if b - a <= tol:
            break
        tc, since, width = illinois_point(a, b, fa, fb, since, width, tol)
        _dense(method, f, ta, tc, se, sm, x, k1, xc, xs, k2, k3, k4, fa0, buf)
        _at(f, wit, tc, xc, dd, se, sm, fa0)
        g = masked_max(mask, sg, w, nw)
        hit = masked_changed(mask, w, wa, nw)
        if hit:
            for i in range(xa.size):
                xbt[i] = xc[i]
        a, b, fa, fb, side, since, width = illinois_update(
            hit, g, tc, a, b, fa, fb, side, since, width)
    _at(f, wit, b, xbt, dd, se, sm, fa0)
    return b


@_jit
def rhs_at(address, t, xa, da, fa, ma):
    """The adaptive solver's RHS: the plan's ``_f`` at its ``address`` (``cfunc.address``),
    from the state at address ``xa`` into the derivative at ``da``, over the frame at
    ``fa``; ``_f``'s memo (its time at address ``ma``) is forgotten first, as memory may
    have changed since the last call. Compiled once for every plan and called from
    Python with integers and a float only, which numba's dispatcher types in well
    under a microsecond."""
    carray(frame_pointer(ma), (1,), np.float64)[0] = math.nan
    return call_f(address, t, xa, da, fa)


@_jit
def rhs_with(address, t, xa, da, ma, F, head, *A):
    """:func:`rhs_at` where the plan's kernels read memory arrays ``A``, packed for this
    call: their addresses and two dimensions go into the frame ``F`` from entry
    ``head`` on (``GeneratedContext._frame``'s layout) first. (Compiled once for each
    combination of the arrays' types; an address read in Python costs microseconds.)"""
    o = head
    for a in literal_unroll(A):
        F[o] = a.ctypes.data
        F[o + 1] = a.shape[0]
        F[o + 2] = a.size // a.shape[0] if a.shape[0] else 1
        o += 3
    return rhs_at(address, t, xa, da, F.ctypes.data, ma)
