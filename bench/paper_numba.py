"""Hand-written numba yardsticks of the three paper designs (issue 13).

The same designs, equations, RK4 stages and logging as the pure-Python/numpy
yardsticks in ``bench/paper_monolithic.py`` (its module docstring fixes the
semantics: fixed-step classical RK4, dt = 1e-3, 60 s, every step logged, the
derivative filters s/(0.1 s + 1) with direct feedthrough, sat_a, the transport
delay read from the accepted history with the cubic Lagrange stencil
(-1, 9, 9, -1)/16 on the half steps, the band-limited white noise held per step
from ``numpy.random.default_rng(seed).standard_normal()``), but each
integration loop is one ``@numba.njit(cache=True)`` function over preallocated
arrays.  These are the "what a compiled back end could reach" yardsticks, to be
compared side by side with blocksim's future compiled back end.

What is shared with paper_monolithic.py (imported, not copied): the step count,
the reference tables r, r' on the half-step grid, the delay-step test, the
two-cart matrices A(theta), b, c and the compensator Q C^{-1} G_yu^{-1}
(``two_cart_compensator``).  Everything that is set up before the loop is
computed in Python/numpy exactly as the Python yardstick does (so the inputs
are the same floats): the r, r', theta(t), d(t) tables, the two-cart coupling
matrix Ma and output row Cv, and the noise table sqrt(P/Ts) g_k (the same draw
sequence, generated with numpy before the jitted loop and passed in).

Arithmetic is written in the same order as the Python version, and numba
compiles without fastmath (no reassociation, no FMA contraction), so the
scalar designs (Examples 5 and 6) agree with the Python yardstick bit for bit.
The two-cart RHS is the same matrix-vector product dX = Ma [X; sat(v);
u(t-tau); eps; r], here a sequential sum over the nonzeros of each row of Ma
(compressed rows, column order); numpy's Ma.dot goes through OpenBLAS, whose
kernels sum in a different order, so the two agree to round-off, not bit for
bit.  The two-cart v is logged from inside the loop (the value the first stage
used); the Python yardstick recomputes it afterwards as xs @ Cv + Dc r, the same
numbers up to round-off.

Public functions ``rohrs``, ``nonlinear``, ``two_cart`` take the same arguments
as ``simulate_rohrs``, ``simulate_nonlinear``, ``simulate_two_cart`` and return
the same dict ('t', the logged signals, 'x', 'state_names', 'finite',
'wall_time'; the two-cart also 'compensator') plus:

* ``wall_time``: the jitted integration loop only (the set-up in numpy and the
  packing of the result are outside, as they are outside the Python
  yardstick's timed loop; logging is inside both).  The log arrays are
  allocated and pre-faulted (filled with NaN) before the timed call, so the
  page faults of fresh memory are not timed (see ``_out``);
* ``compile_time``: the duration of the first call of that jitted loop in this
  process (made once, on a one-step problem, before the timed run), and
  ``compile_source``: 'compiled' when numba compiled it then, 'cache' when it
  was loaded from numba's on-disk cache.  ``cache=True`` stores the machine
  code next to this file (``bench/__pycache__/paper_numba.*.nbi/.nbc``, or
  under ``NUMBA_CACHE_DIR``), so a second process does NOT compile: its
  compile_time is the cache load (measured: ~0.5 s for the first loop loaded in
  a process, ~0.02 s for the others).  The cache is keyed on this file's
  modification time, so editing it recompiles.  For the true compile time use
  an empty cache: ``NUMBA_CACHE_DIR=$(mktemp -d) python ...``; ``main()`` does
  that in a fresh subprocess.

Run ``python bench/paper_numba.py [--repeat N]``: for each design (default
case and the sine reference; the two-cart case 2 with and without noise) it
runs the Python yardstick and the numba yardstick in the same process and
prints the numba compile time (fresh process, empty cache), the numba run
time (best of N), the Python run time (best of N), their ratio and the max abs
difference of the states (asserted <= 1e-10; exit 1 otherwise).
"""

import math
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
if HERE not in sys.path:
    sys.path.insert(0, HERE)

import numba  # noqa: E402

import paper_monolithic as pm  # noqa: E402

DT, T_FINAL = pm.DT, pm.T_FINAL
TOL = 1e-10        # max abs state difference allowed against the Python yardstick


# --------------------------------------------------------------------------
# shared jitted pieces
# --------------------------------------------------------------------------

@numba.njit(cache=True)
def _sat(v, a):
    return a if v > a else (-a if v < -a else v)


@numba.njit(cache=True)
def _delayed_generic(hist, pad, tq, dt, k_acc):
    """pm._delayed_generic on a preallocated history array (valid up to pad + k_acc)."""
    if tq < 0.0:
        return 0.0
    s = tq / dt
    j = int(math.floor(s + 1e-9))
    if abs(s - j) < 1e-9:
        return hist[pad + j]
    j0 = min(j - 1, k_acc - 3)
    f = s - j0
    u0 = hist[pad + j0]
    u1 = hist[pad + j0 + 1]
    u2 = hist[pad + j0 + 2]
    u3 = hist[pad + j0 + 3]
    return (-u0 * (f - 1) * (f - 2) * (f - 3) / 6.0 + u1 * f * (f - 2) * (f - 3) / 2.0
            - u2 * f * (f - 1) * (f - 3) / 2.0 + u3 * f * (f - 1) * (f - 2) / 6.0)


@numba.njit(cache=True)
def _delayed3(hist, pad, m, k, dt, tau):
    """u(t_k - tau), u(t_k + dt/2 - tau), u(t_k + dt - tau) from the accepted
    history hist[pad + j] = u(t_j), j <= k (pm's two branches: m >= 2 the exact
    grid with the (-1, 9, 9, -1)/16 half step; m < 0 the generic interpolation)."""
    if m >= 0:
        ud1 = hist[k + 2]
        ud2 = 0.0 if k < m else (9.0 * (hist[k + 2] + hist[k + 3])
                                 - hist[k + 1] - hist[k + 4]) / 16.0
        ud4 = hist[k + 3]
    else:
        tk = k * dt
        ud1 = _delayed_generic(hist, pad, tk - tau, dt, k)
        ud2 = _delayed_generic(hist, pad, tk + 0.5 * dt - tau, dt, k)
        ud4 = _delayed_generic(hist, pad, tk + dt - tau, dt, k)
    return ud1, ud2, ud4


@numba.njit(cache=True)
def _store(states, k, x):
    """states[k, :] = x (explicit loop: numba compiles slice assignment slowly)."""
    for j in range(x.shape[0]):
        states[k, j] = x[j]


@numba.njit(cache=True)
def _log(sigs, k, sg):
    """sigs[k, :] = the signal tuple sg."""
    for j in range(len(sg)):
        sigs[k, j] = sg[j]


def _out(shape):
    """A log / history array, allocated AND written (NaN) before the timed loop:
    the first touch of fresh pages (7-12 MB of logs at 60 s) costs page faults
    that depend on the allocator's state (measured ~6 ms of Rohrs' ~15 ms when
    the pages were fresh, 0 when reused), not on the integration.  NaN also
    shows up in 'finite' if a slot were left unwritten."""
    return np.full(shape, np.nan)


def _work(ns):
    """Stage work arrays xs, k1, k2, k3, k4 (allocated outside the jitted loop)."""
    return tuple(np.empty(ns) for _ in range(5))


def _timed_first_call(key, fn, tiny_args):
    """First call of a jitted loop in this process, on a one-step problem:
    (seconds, 'compiled' | 'cache').  Measured once per loop and process."""
    if key not in _FIRST_CALL:
        hits = sum(fn.stats.cache_hits.values())
        t0 = time.perf_counter()
        fn(*tiny_args())
        sec = time.perf_counter() - t0
        src = 'cache' if sum(fn.stats.cache_hits.values()) > hits else 'compiled'
        _FIRST_CALL[key] = (sec, src)
    return _FIRST_CALL[key]


_FIRST_CALL = {}


def _finish(out, first):
    out['finite'] = bool(np.all(np.isfinite(out['x'])))
    out['compile_time'], out['compile_source'] = first
    return out


# --------------------------------------------------------------------------
# Example 5: Rohrs' example
# --------------------------------------------------------------------------

@numba.njit(cache=True)
def _rohrs_rhs(s, r, rd, a_pl, a_nom, k_xp, tf, a, out):
    """pm.simulate_rohrs's rhs: derivatives into out; returns the signals."""
    x, h1, h2, z, xn, xp, wd, wu = s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7]
    u = z
    y = x
    dx = a_pl * x + 2.0 * h1
    d_new = y - xn
    dd = (d_new - wd) / tf
    u_p = 0.5 * (k_xp * xp + r + rd - d_new - dd)
    du = (u_p - wu) / tf
    v = 2.0 * du + u_p
    sv = _sat(v, a)
    out[0] = dx
    out[1] = h2
    out[2] = -229.0 * h1 - 30.0 * h2 + 229.0 * u
    out[3] = -0.5 * z + 0.5 * sv
    out[4] = a_nom * xn + 2.0 * u
    out[5] = a_nom * xp + 2.0 * u_p
    out[6] = dd
    out[7] = du
    return (r, y, u, d_new, u_p, v, sv)


@numba.njit(cache=True)
def _rohrs_loop(r_tab, rd_tab, n, dt, a_pl, a_nom, k_xp, tf, a,
                x, xs, k1, k2, k3, k4, states, sigs):
    ns = x.shape[0]
    h, hh, h6 = dt, 0.5 * dt, dt / 6.0
    _store(states, 0, x)
    for k in range(n):
        i = 2 * k
        _log(sigs, k, _rohrs_rhs(x, r_tab[i], rd_tab[i], a_pl, a_nom, k_xp, tf, a, k1))
        for j in range(ns):
            xs[j] = x[j] + hh * k1[j]
        _rohrs_rhs(xs, r_tab[i + 1], rd_tab[i + 1], a_pl, a_nom, k_xp, tf, a, k2)
        for j in range(ns):
            xs[j] = x[j] + hh * k2[j]
        _rohrs_rhs(xs, r_tab[i + 1], rd_tab[i + 1], a_pl, a_nom, k_xp, tf, a, k3)
        for j in range(ns):
            xs[j] = x[j] + h * k3[j]
        _rohrs_rhs(xs, r_tab[i + 2], rd_tab[i + 2], a_pl, a_nom, k_xp, tf, a, k4)
        for j in range(ns):
            x[j] = x[j] + h6 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        _store(states, k + 1, x)
    _log(sigs, n, _rohrs_rhs(x, r_tab[2 * n], rd_tab[2 * n], a_pl, a_nom, k_xp, tf, a, k1))


ROHRS_SIGNALS = ('r', 'y', 'u', 'd_new', 'u_p', 'v', 'sat_v')


def _rohrs_args(reference, dt, t_final, theta, theta_hat, a):
    n = pm._n_steps(dt, t_final)
    r_tab, rd_tab = pm._reference_tables(reference, n, dt)
    x0 = np.zeros(len(pm.ROHRS_STATES))
    x0[0] = 1.0                                  # x(0) = 1, everything else 0
    states = _out((n + 1, len(x0)))
    sigs = _out((n + 1, len(ROHRS_SIGNALS)))
    return (np.array(r_tab), np.array(rd_tab), n, float(dt),
            -(3.0 + theta), -(3.0 + theta_hat), 2.0 + theta_hat, pm.F_TIME_CONST, float(a),
            x0) + _work(len(x0)) + (states, sigs)


def rohrs(reference='step', dt=DT, t_final=T_FINAL, theta=-2.0, theta_hat=0.0, a=1.0):
    """Example 5, as pm.simulate_rohrs (same arguments, same result layout)."""
    first = _timed_first_call('rohrs', _rohrs_loop,
                              lambda: _rohrs_args(reference, dt, dt, theta, theta_hat, a))
    args = _rohrs_args(reference, dt, t_final, theta, theta_hat, a)
    t0 = time.perf_counter()
    _rohrs_loop(*args)
    wall = time.perf_counter() - t0
    n, states, sigs = args[2], args[-2], args[-1]
    out = {'t': np.arange(n + 1) * dt}
    for i, nm in enumerate(ROHRS_SIGNALS):
        out[nm] = sigs[:, i]
    out.update(x=states, state_names=pm.ROHRS_STATES, wall_time=wall)
    return _finish(out, first)


# --------------------------------------------------------------------------
# Example 6: nonlinear plant with input delay
# --------------------------------------------------------------------------

@numba.njit(cache=True)
def _nonlinear_rhs(s, r, rd, cp, dist, ud, c_nom, tf, a, out):
    """pm.simulate_nonlinear's rhs: derivatives into out; returns the signals."""
    x, z, xn, xp, wd, wu = s[0], s[1], s[2], s[3], s[4], s[5]
    u = z
    y = x
    dx = -x - cp * x * x * x + ud + dist
    d_new = y - xn
    dd = (d_new - wd) / tf
    u_p = c_nom * xp * xp * xp + rd + r - dd - d_new
    du = (u_p - wu) / tf
    v = 2.0 * du + u_p
    sv = _sat(v, a)
    out[0] = dx
    out[1] = -0.5 * z + 0.5 * sv
    out[2] = -xn - c_nom * xn * xn * xn + u
    out[3] = -xp - c_nom * xp * xp * xp + u_p
    out[4] = dd
    out[5] = du
    return (r, y, u, d_new, u_p, v, sv, ud)


@numba.njit(cache=True)
def _nonlinear_loop(r_tab, rd_tab, cp_tab, d_tab, n, dt, tau, m, pad, c_nom, tf, a,
                    x, xs, k1, k2, k3, k4, hist, states, sigs):
    ns = x.shape[0]
    h, hh, h6 = dt, 0.5 * dt, dt / 6.0
    for j in range(pad):
        hist[j] = 0.0                     # u = 0 before t = 0
    _store(states, 0, x)
    for k in range(n):
        hist[pad + k] = x[1]              # accepted u(t_k) = z_k
        i = 2 * k
        ud1, ud2, ud4 = _delayed3(hist, pad, m, k, dt, tau)
        _log(sigs, k, _nonlinear_rhs(x, r_tab[i], rd_tab[i], cp_tab[i], d_tab[i], ud1,
                                     c_nom, tf, a, k1))
        for j in range(ns):
            xs[j] = x[j] + hh * k1[j]
        _nonlinear_rhs(xs, r_tab[i + 1], rd_tab[i + 1], cp_tab[i + 1], d_tab[i + 1], ud2,
                       c_nom, tf, a, k2)
        for j in range(ns):
            xs[j] = x[j] + hh * k2[j]
        _nonlinear_rhs(xs, r_tab[i + 1], rd_tab[i + 1], cp_tab[i + 1], d_tab[i + 1], ud2,
                       c_nom, tf, a, k3)
        for j in range(ns):
            xs[j] = x[j] + h * k3[j]
        _nonlinear_rhs(xs, r_tab[i + 2], rd_tab[i + 2], cp_tab[i + 2], d_tab[i + 2], ud4,
                       c_nom, tf, a, k4)
        for j in range(ns):
            x[j] = x[j] + h6 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        _store(states, k + 1, x)
    hist[pad + n] = x[1]
    udn = hist[n + 2] if m >= 0 else _delayed_generic(hist, pad, n * dt - tau, dt, n)
    _log(sigs, n, _nonlinear_rhs(x, r_tab[2 * n], rd_tab[2 * n], cp_tab[2 * n],
                                 d_tab[2 * n], udn, c_nom, tf, a, k1))


NONLINEAR_SIGNALS = ('r', 'y', 'u', 'd_new', 'u_p', 'v', 'sat_v', 'u_delayed')


def _delay_layout(tau, dt):
    """(m, pad): m = tau/dt if that is an integer >= 2 (exact grid), else -1."""
    m = pm._delay_steps(tau, dt)
    return (m, m + 2) if m is not None else (-1, 3)


def _nonlinear_args(reference, dt, t_final, theta_hat, a, tau):
    n = pm._n_steps(dt, t_final)
    r_tab, rd_tab = pm._reference_tables(reference, n, dt)
    th_half = np.arange(2 * n + 1) * (0.5 * dt)
    cp_tab = 1.0 + 0.2 * np.sin(0.1 * th_half + 1.0)       # 1 + theta(t) (true)
    d_tab = 0.5 * np.sin(0.2 * th_half)                     # d(t)
    m, pad = _delay_layout(tau, dt)
    x0 = np.zeros(len(pm.NONLINEAR_STATES))
    x0[0] = 1.0
    return ((np.array(r_tab), np.array(rd_tab), cp_tab, d_tab, n, float(dt), float(tau),
             m, pad, 1.0 + theta_hat, pm.F_TIME_CONST, float(a), x0) + _work(len(x0))
            + (_out(pad + n + 1), _out((n + 1, len(x0))),
               _out((n + 1, len(NONLINEAR_SIGNALS)))))


def nonlinear(reference='step', dt=DT, t_final=T_FINAL, theta_hat=0.0, a=2.0, tau=0.1):
    """Example 6, as pm.simulate_nonlinear (same arguments, same result layout)."""
    first = _timed_first_call('nonlinear', _nonlinear_loop,
                              lambda: _nonlinear_args(reference, dt, dt, theta_hat, a, tau))
    args = _nonlinear_args(reference, dt, t_final, theta_hat, a, tau)
    t0 = time.perf_counter()
    _nonlinear_loop(*args)
    wall = time.perf_counter() - t0
    n, states, sigs = args[4], args[-2], args[-1]
    out = {'t': np.arange(n + 1) * dt}
    for i, nm in enumerate(NONLINEAR_SIGNALS):
        out[nm] = sigs[:, i]
    out.update(x=states, state_names=pm.NONLINEAR_STATES, wall_time=wall)
    return _finish(out, first)


# --------------------------------------------------------------------------
# Section V: the two-cart benchmark
# --------------------------------------------------------------------------

IX, IH1, IH2, IZETA, IZ, IXN, IQ = 0, 4, 5, 6, 7, 8, 12   # pm.simulate_two_cart's layout


def two_cart_system(case=2, physical_matrix=False):
    """Ma, Cv, Dc, names, compensator of pm.simulate_two_cart, built the same way:
    dX = Ma @ [X; sat(v); u(t-tau); eps; r],  v = Cv . X + Dc r."""
    th_sel, thh_sel = pm.TWO_CART_CASES[case]
    theta = pm.THETA_CART if th_sel == 'theta' else pm.THETA_CART_ALT
    theta_hat = pm.THETA_CART if thh_sel == 'theta' else pm.THETA_CART_ALT
    comp = pm.two_cart_compensator(theta_hat, physical_matrix)
    A, b, _c = pm.cart_matrices(theta, physical_matrix)
    Ah, bh, _ch = pm.cart_matrices(theta_hat, physical_matrix)
    m2 = theta[1]
    nc = len(comp['B'])
    ns = IQ + nc
    names = (('x1', 'x2', 'x1d', 'x2d', 'h1', 'h2', 'zeta', 'z',
              'xn1', 'xn2', 'xn1d', 'xn2d') + tuple('q%d' % i for i in range(nc)))
    Ma = np.zeros((ns, ns + 4))
    JS, JD, JE, JR = ns, ns + 1, ns + 2, ns + 3
    Ma[IX:IX + 4, IX:IX + 4] = A
    Ma[IX:IX + 4, IH1] = b
    Ma[IX + 3, IZETA] = 1.0 / m2
    Ma[IH1, IH2] = 1.0
    Ma[IH2, IH1] = -pm.H_W2
    Ma[IH2, IH2] = -pm.H_2ZW
    Ma[IH2, JD] = pm.H_W2
    Ma[IZETA, IZETA] = -0.1
    Ma[IZETA, JE] = 0.1
    Ma[IZ, IZ] = -0.5
    Ma[IZ, JS] = 0.5
    Ma[IXN:IXN + 4, IXN:IXN + 4] = Ah
    Ma[IXN:IXN + 4, IZ] = bh
    Ma[IQ:, IQ:ns] = comp['A']
    Ma[IQ:, IX + 1] = -comp['B']
    Ma[IQ:, IXN + 1] = comp['B']
    Ma[IQ:, JR] = comp['B']
    Cv = np.zeros(ns)
    Cv[IQ:] = comp['C']
    Dc = comp['D']
    Cv[IX + 1] -= Dc
    Cv[IXN + 1] += Dc
    return Ma, Cv, Dc, names, comp


def _csr(M):
    """Nonzeros of M row by row, in column order: (row pointer, columns, values)."""
    ptr = np.zeros(M.shape[0] + 1, dtype=np.int64)
    cols, vals = [], []
    for i, row in enumerate(M):
        nz = np.nonzero(row)[0]
        cols.extend(nz)
        vals.extend(row[nz])
        ptr[i + 1] = len(cols)
    return ptr, np.array(cols, dtype=np.int64), np.array(vals, dtype=float)


@numba.njit(cache=True)
def _two_cart_rhs(X, r, ud, eps, ptr, cols, vals, cv_cols, cv_vals, Dc, a, buf, out):
    """pm.simulate_two_cart's rhs: v = Cv . X + Dc r; dX = Ma [X; sat(v); ud; eps; r].
    Returns v (the value logged at the first stage)."""
    ns = X.shape[0]
    v = 0.0
    for j in range(cv_cols.shape[0]):
        v += cv_vals[j] * X[cv_cols[j]]
    v = v + Dc * r
    sv = _sat(v, a)
    for j in range(ns):
        buf[j] = X[j]
    buf[ns] = sv
    buf[ns + 1] = ud
    buf[ns + 2] = eps
    buf[ns + 3] = r
    for i in range(ns):
        acc = 0.0
        for p in range(ptr[i], ptr[i + 1]):
            acc += vals[p] * buf[cols[p]]
        out[i] = acc
    return v


@numba.njit(cache=True)
def _two_cart_loop(r_tab, eps_tab, spt, stage_hold, n, dt, tau, m, pad, iz, iy, ixn2,
                   ptr, cols, vals, cv_cols, cv_vals, Dc, a,
                   X, xs, k1, k2, k3, k4, buf, hist, states, sigs):
    ns = X.shape[0]
    h, hh, h6 = dt, 0.5 * dt, dt / 6.0
    for j in range(pad):
        hist[j] = 0.0
    _store(states, 0, X)
    for k in range(n):
        hist[pad + k] = X[iz]             # accepted u(t_k) = z_k
        i = 2 * k
        ud1, ud2, ud4 = _delayed3(hist, pad, m, k, dt, tau)
        e1 = eps_tab[k // spt]
        e4 = eps_tab[(k + 1) // spt] if stage_hold else e1
        v = _two_cart_rhs(X, r_tab[i], ud1, e1, ptr, cols, vals, cv_cols, cv_vals,
                          Dc, a, buf, k1)
        sigs[k, 0] = r_tab[i]
        sigs[k, 1] = X[iy]
        sigs[k, 2] = X[iz]
        sigs[k, 3] = X[iy] - X[ixn2]
        sigs[k, 4] = v
        sigs[k, 5] = _sat(v, a)
        sigs[k, 6] = ud1
        for j in range(ns):
            xs[j] = X[j] + hh * k1[j]
        _two_cart_rhs(xs, r_tab[i + 1], ud2, e1, ptr, cols, vals, cv_cols, cv_vals,
                      Dc, a, buf, k2)
        for j in range(ns):
            xs[j] = X[j] + hh * k2[j]
        _two_cart_rhs(xs, r_tab[i + 1], ud2, e1, ptr, cols, vals, cv_cols, cv_vals,
                      Dc, a, buf, k3)
        for j in range(ns):
            xs[j] = X[j] + h * k3[j]
        _two_cart_rhs(xs, r_tab[i + 2], ud4, e4, ptr, cols, vals, cv_cols, cv_vals,
                      Dc, a, buf, k4)
        for j in range(ns):
            X[j] = X[j] + h6 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        _store(states, k + 1, X)
    hist[pad + n] = X[iz]
    # the last logged point (t_n, x_n): v as the RHS would compute it there
    v = 0.0
    for j in range(cv_cols.shape[0]):
        v += cv_vals[j] * X[cv_cols[j]]
    v = v + Dc * r_tab[2 * n]
    sigs[n, 0] = r_tab[2 * n]
    sigs[n, 1] = X[iy]
    sigs[n, 2] = X[iz]
    sigs[n, 3] = X[iy] - X[ixn2]
    sigs[n, 4] = v
    sigs[n, 5] = _sat(v, a)
    sigs[n, 6] = hist[n + 2] if m >= 0 else _delayed_generic(hist, pad, n * dt - tau, dt, n)


TWO_CART_SIGNALS = ('r', 'y', 'u', 'd_new', 'v', 'sat_v', 'u_delayed')


def _two_cart_args(case, reference, noise, physical_matrix, dt, t_final, a, tau,
                   noise_power, noise_ts, seed, noise_hold, system=None):
    n = pm._n_steps(dt, t_final)
    r_tab, _ = pm._reference_tables(reference, n, dt)
    Ma, Cv, Dc, names, comp = system or two_cart_system(case, physical_matrix)
    ns = len(Cv)
    spt_f = noise_ts / dt
    spt = int(round(spt_f))
    if abs(spt_f - spt) > 1e-9:
        raise ValueError("noise sample time must be a multiple of dt")
    n_ticks = n // spt + 2
    if noise and noise_power > 0.0:      # the Python yardstick's draws, same order
        g = np.random.default_rng(seed).standard_normal(n_ticks)
        eps_tab = math.sqrt(noise_power / noise_ts) * g
    else:
        eps_tab = np.zeros(n_ticks)
    if noise_hold not in ('step', 'stage'):
        raise ValueError("noise_hold must be 'step' or 'stage'")
    m, pad = _delay_layout(tau, dt)
    ptr, cols, vals = _csr(Ma)
    cv_cols = np.nonzero(Cv)[0].astype(np.int64)
    args = (np.array(r_tab), eps_tab, spt, noise_hold == 'stage', n, float(dt), float(tau),
            m, pad, IZ, IX + 1, IXN + 1, ptr, cols, vals, cv_cols, Cv[cv_cols].copy(),
            float(Dc), float(a), np.zeros(ns)) + _work(ns) + (
            np.empty(ns + 4), _out(pad + n + 1), _out((n + 1, ns)),
            _out((n + 1, len(TWO_CART_SIGNALS))))
    return args, names, comp


def two_cart(case=2, reference='step', noise=True, physical_matrix=False,
             dt=DT, t_final=T_FINAL, a=1.0, tau=0.1, noise_power=1.0,
             noise_ts=0.01, seed=1, noise_hold='step'):
    """Section V, as pm.simulate_two_cart (same arguments, same result layout)."""
    system = two_cart_system(case, physical_matrix)
    rest = (a, tau, noise_power, noise_ts, seed, noise_hold)
    first = _timed_first_call(
        'two_cart', _two_cart_loop,
        lambda: _two_cart_args(case, reference, noise, physical_matrix, dt, dt, *rest,
                               system=system)[0])
    args, names, comp = _two_cart_args(case, reference, noise, physical_matrix, dt, t_final,
                                       *rest, system=system)
    t0 = time.perf_counter()
    _two_cart_loop(*args)
    wall = time.perf_counter() - t0
    n, states, sigs = args[4], args[-2], args[-1]
    out = {'t': np.arange(n + 1) * dt}
    for i, nm in enumerate(TWO_CART_SIGNALS):
        out[nm] = sigs[:, i]
    out.update(x=states, state_names=names, wall_time=wall, compensator=comp)
    return _finish(out, first)


# --------------------------------------------------------------------------
# side by side with the Python yardstick
# --------------------------------------------------------------------------

DESIGNS = {'rohrs': (rohrs, pm.simulate_rohrs),
           'nonlinear': (nonlinear, pm.simulate_nonlinear),
           'two_cart': (two_cart, pm.simulate_two_cart)}


def max_diff(a, b, keys=None):
    """max |a[k] - b[k]| over the states ('x') and the logged signals both have."""
    if keys is None:
        keys = ['x'] + [k for k in a if k not in ('x', 't') and k in b
                        and isinstance(a[k], np.ndarray) and a[k].shape == a['t'].shape]
    return {k: float(np.max(np.abs(np.asarray(a[k]) - np.asarray(b[k])))) for k in keys}


_PROBE = """
import sys, time, json
t0 = time.perf_counter()
sys.path.insert(0, %r)
import paper_numba as pn
out = {'import': time.perf_counter() - t0}
import numba
@numba.njit
def _one(x):
    return x + 1.0
t0 = time.perf_counter()
_one(1.0)
out['init'] = time.perf_counter() - t0
for name in ('rohrs', 'nonlinear', 'two_cart'):
    res = getattr(pn, name)(t_final=0.01)
    out[name] = (res['compile_time'], res['compile_source'])
print(json.dumps(out))
"""


def cold_compile_times():
    """Compile time of each jitted loop in a fresh process with an empty numba cache
    (NUMBA_CACHE_DIR = a new temporary directory), in the order rohrs, nonlinear,
    two_cart (helpers shared by several loops are compiled with the first that uses
    them), after numba's one-time set-up has been paid by a trivial function:
    {'import': s, 'init': s, design: (s, 'compiled')}."""
    import json
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=d)
        p = subprocess.run([sys.executable, '-c', _PROBE % HERE], env=env,
                           capture_output=True, text=True, check=True)
    return json.loads(p.stdout.strip().splitlines()[-1])


def cases():
    """(label, design, kwargs) of the side-by-side table."""
    return [('rohrs step', 'rohrs', {}),
            ('rohrs sine', 'rohrs', {'reference': 'sine'}),
            ('nonlinear step', 'nonlinear', {}),
            ('nonlinear sine', 'nonlinear', {'reference': 'sine'}),
            ('two_cart c2 step noise', 'two_cart', {}),
            ('two_cart c2 sine noise', 'two_cart', {'reference': 'sine'}),
            ('two_cart c2 step noise_free', 'two_cart', {'noise': False})]


def main(argv=None):
    import argparse
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--repeat', type=int, default=3,
                    help='runs per case and yardstick; the best wall time is printed')
    ap.add_argument('--t-final', type=float, default=T_FINAL)
    args = ap.parse_args(argv)
    repeat = max(1, args.repeat)
    print('numba %s, numpy %s, python %s; rk4 dt = %g, %g s, best of %d; load average '
          '%.2f %.2f %.2f on %d cores'
          % (numba.__version__, np.__version__, sys.version.split()[0], DT, args.t_final,
             repeat, *os.getloadavg(), os.cpu_count()))
    cold = cold_compile_times()
    print('compile = first call (one step) in a fresh process with an empty numba cache: '
          '%s; before them: import paper_numba (numba, scipy) %.2f s, numba set-up '
          '(a trivial function) %.2f s'
          % (', '.join('%s %.2f s' % (k, cold[k][0]) for k in DESIGNS), cold['import'],
             cold['init']))
    hdr = ('%-28s %10s %10s %10s %8s %11s %11s'
           % ('design', 'compile[s]', 'numba[s]', 'python[s]', 'py/nb', 'max|dx|',
              'max|dsig|'))
    print(hdr)
    print('-' * len(hdr))
    failed = []
    for label, design, kw in cases():
        fn_nb, fn_py = DESIGNS[design]
        kw = dict(kw, t_final=args.t_final)
        nb = fn_nb(**kw)
        py = fn_py(**kw)
        t_nb = min([nb['wall_time']] + [fn_nb(**kw)['wall_time'] for _ in range(repeat - 1)])
        t_py = min([py['wall_time']] + [fn_py(**kw)['wall_time'] for _ in range(repeat - 1)])
        d = max_diff(nb, py)
        dx = d.pop('x')
        dsig = max(d.values())
        ok = dx <= TOL
        if not ok:
            failed.append(label)
        print('%-28s %10.2f %10.4f %10.3f %8.1f %11.2e %11.2e%s'
              % (label, cold[design][0], t_nb, t_py, t_py / t_nb, dx, dsig,
                 '' if ok else '  FAIL (> %g)' % TOL))
        sys.stdout.flush()
    print('first call in this process (numba cache = %s): %s'
          % (numba.config.CACHE_DIR or 'next to this file',
             ', '.join('%s %s %.2f s' % (k, *_FIRST_CALL[k][::-1]) for k in _FIRST_CALL)))
    print('load average at end: %.2f %.2f %.2f' % os.getloadavg())
    if failed:
        print('FAILED: max |dx| > %g in %s' % (TOL, ', '.join(failed)))
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
