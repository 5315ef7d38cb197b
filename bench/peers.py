"""Peer side of blocksim's speed benchmarks.

Builds the same models in the peer simulators (bdsim, PathSim, python-control)
and in hand-written "monolithic" numpy/scipy yardsticks, and times them.  A
later ``bench/run.py`` calls these functions side by side with blocksim; the
model definitions are fixed in ``bench/README.md`` so that blocksim builds the
identical ones.

Every benchmark function has the same interface::

    res = chain_rk45_pathsim(100)          # -> Result
    seconds, y_final, n_rhs = res          # Result is a 3-tuple ...
    res.build_seconds, res.n_steps, res.runs, res.error, res.extra  # ... plus attributes

* ``seconds`` is the best (minimum) wall time of the simulate call alone, over
  up to ``repeat`` runs (default 3) while the accumulated run time stays under
  ``budget`` seconds (default 30 s).  Building the model is timed separately
  (``build_seconds``); it happens once per call, and each repetition restarts the
  simulation from the initial state.
* ``y_final`` is the model output at the end of the horizon.
* ``n_rhs`` is the number of right-hand-side evaluations the integrator asked
  for (see README for what counts as one per peer).
* ``check=True`` (default) asserts the result against the analytic / reference
  value; ``res.error`` holds the error either way.
* ``deadline`` (seconds, optional) aborts a single run that takes longer, by
  raising ``TooSlow`` (main thread only; used for N = 1000).

A peer is included only when it imports: see ``PEERS`` / ``peer_available``.

``python bench/peers.py`` runs everything and prints the table.
"""

from __future__ import annotations

import bisect
import contextlib
import importlib
import math
import os
import platform
import re
import signal
import statistics
import subprocess
import sys
import threading
import time

os.environ.setdefault("MPLBACKEND", "Agg")          # bdsim imports matplotlib
os.environ.setdefault("BDSIM_NO_TOOLBOXES", "1")    # no robotics/vision toolbox scan

import numpy as np
import scipy
import scipy.integrate as si
import scipy.signal
from scipy.special import gammainc

# ----------------------------------------------------------------------------
# Problem constants (mirrored in bench/README.md)
# ----------------------------------------------------------------------------

RTOL = 1e-6
ATOL = 1e-8
T_CHAIN = 10.0          # chain horizon [0, 10]
DT_RK4 = 1e-3           # fixed-step RK4 step
N_RK4 = 100             # chain length for the fixed-step benchmark
T_ROHRS = 30.0          # saturated Rohrs loop horizon [0, 30]
TAU = 0.1               # transport delay
K_ROHRS = 1.0           # loop gain in front of the saturation
SAT = 1.0               # saturation limits +-SAT
PADE_ORDER = 3          # Pade order where a peer has no transport delay
T_PROBE = 1.0           # Rohrs: y(T_PROBE) is checked (transient); y(30) is settled

# check tolerances (absolute)
TOL_CHAIN_RK45 = 1e-5   # rtol=1e-6/atol=1e-8 local -> observed global error ~3e-7
TOL_CHAIN_RK4 = 1e-9    # RK4 dt=1e-3: global error ~1e-13
TOL_ROHRS_RK45 = 1e-5   # against the reference of the same model (exact delay or Pade)
TOL_ROHRS_LININTERP = 2e-3  # PathSim: delay buffer interpolates linearly between steps
                            # (observed 6e-5 at K = 1, 5e-4 at K = 2)

DEFAULT_REPEAT = 3
DEFAULT_BUDGET = 30.0   # s of accumulated run time after which repetitions stop
MIN_TIME = 0.5          # short runs: repeat until this much accumulated run time ...
MAX_REPEAT = 25         # ... but at most this many runs


class TooSlow(RuntimeError):
    """A single run exceeded its deadline."""


class Result(tuple):
    """``(seconds, y_final, n_rhs)`` plus attributes (see module doc)."""

    def __new__(cls, seconds, y_final, n_rhs, *, build_seconds=None, n_steps=None,
                runs=(), error=None, extra=None, note=""):
        self = super().__new__(cls, (seconds, y_final, n_rhs))
        self.build_seconds = build_seconds
        self.n_steps = n_steps
        self.runs = tuple(runs)
        self.error = error
        self.extra = dict(extra or {})
        self.note = note
        return self

    seconds = property(lambda self: self[0])
    y_final = property(lambda self: self[1])
    n_rhs = property(lambda self: self[2])

    def __repr__(self):
        return (f"Result(seconds={self[0]:.4g}, y_final={self[1]!r}, n_rhs={self[2]}, "
                f"build_seconds={self.build_seconds}, n_steps={self.n_steps}, "
                f"error={self.error}, extra={self.extra})")


# ----------------------------------------------------------------------------
# Peers: included only when importable
# ----------------------------------------------------------------------------

PEER_MODULES = {"bdsim": "bdsim", "pathsim": "pathsim", "control": "control"}
# submodules a benchmark touches: imported by _probe_peer so that no import
# cost lands in a timed build
_PEER_SUBMODULES = {"bdsim": ["bdsim.blocks"], "pathsim": ["pathsim.blocks", "pathsim.solvers"],
                    "control": []}
PEERS: dict[str, dict] = {}


def _probe_peer(name):
    if name in PEERS:
        return PEERS[name]
    info = {"available": False, "version": None, "error": None}
    try:
        mod = importlib.import_module(PEER_MODULES[name])
        for sub in _PEER_SUBMODULES[name]:
            importlib.import_module(sub)
        info["available"] = True
        info["version"] = getattr(mod, "__version__", None)
        if info["version"] is None:
            from importlib.metadata import version
            info["version"] = version(name)
    except Exception as exc:  # ImportError, or anything a broken install raises
        info["error"] = f"{type(exc).__name__}: {exc}"
    PEERS[name] = info
    return info


def peer_available(name) -> bool:
    return _probe_peer(name)["available"]


def _require(name):
    p = _probe_peer(name)
    if not p["available"]:
        raise RuntimeError(f"peer {name} not available: {p['error']}")
    if name == "bdsim":
        _bdsim_sim()          # loads bdsim's block library once, outside any timing


# ----------------------------------------------------------------------------
# Reference values
# ----------------------------------------------------------------------------

def erlang_cdf(N, t=T_CHAIN):
    """Output of N cascaded 1/(s+1) driven by a unit step:
    1 - exp(-t) sum_{k<N} t^k/k!  (= regularized lower incomplete gamma P(N, t),
    evaluated with scipy.special.gammainc, which has no cancellation for large N)."""
    return float(gammainc(N, t))


def pade(T, n):
    """[n/n] Pade approximation of exp(-sT): (num, den), highest power first,
    den monic.  Same coefficients as control.pade(T, n)."""
    c = [math.factorial(2 * n - k) * math.factorial(n)
         / (math.factorial(2 * n) * math.factorial(k) * math.factorial(n - k)) * T ** k
         for k in range(n + 1)]
    num = [(-1) ** k * c[k] for k in range(n + 1)][::-1]
    den = c[::-1]
    lead = den[0]
    return [a / lead for a in num], [a / lead for a in den]


_REF_CACHE: dict = {}


def rohrs_reference(K=K_ROHRS, delay="exact", order=PADE_ORDER):
    """Reference (y(T_PROBE), y(T_ROHRS)) for the saturated Rohrs loop, DOP853 at
    rtol=1e-12.  delay="exact": method of steps over [k tau, (k+1) tau], the
    delayed signal read from the previous segments' dense output.  delay="pade":
    the loop with the [order/order] Pade approximation of the delay."""
    key = (K, delay, order)
    if key in _REF_CACHE:
        return _REF_CACHE[key]
    opts = dict(method="DOP853", rtol=1e-12, atol=1e-14, dense_output=True)

    def plant(x, u):
        xi, xid, y = x[0], x[1], x[2]
        return [xid, 229.0 * u - 30.0 * xid - 229.0 * xi, 2.0 * xi - y]

    if delay == "exact":
        segs = []
        x = np.zeros(3)
        nseg = int(round(T_ROHRS / TAU))

        def y_at(s):
            k = min(int(s / TAU), len(segs) - 1)
            return segs[k].sol(s)[2]

        for k in range(nseg):
            t0, t1 = k * TAU, (k + 1) * TAU

            def rhs(t, x):
                s = t - TAU
                u = 0.0 if (s < 0.0 or not segs) else _sat(K * (1.0 - y_at(s)))
                return plant(x, u)

            sol = si.solve_ivp(rhs, (t0, t1), x, **opts)
            segs.append(sol)
            x = sol.y[:, -1]
        ref = (float(y_at(T_PROBE)), float(x[2]))
    else:
        num, den = pade(TAU, order)
        A, B, C, D = scipy.signal.tf2ss(num, den)
        B, C, D = B[:, 0], C[0], float(D[0, 0])
        n = A.shape[0]

        def rhs(t, x):
            w = _sat(K * (1.0 - x[n + 2]))
            u = C @ x[:n] + D * w
            return np.concatenate([A @ x[:n] + B * w, plant(x[n:], u)])

        sol = si.solve_ivp(rhs, (0.0, T_ROHRS), np.zeros(n + 3), **opts)
        ref = (float(sol.sol(T_PROBE)[n + 2]), float(sol.y[n + 2, -1]))
    _REF_CACHE[key] = ref
    return ref


def _sat(v, a=SAT):
    return a if v > a else (-a if v < -a else v)


# ----------------------------------------------------------------------------
# Timing helpers
# ----------------------------------------------------------------------------

@contextlib.contextmanager
def _deadline(seconds):
    """Raise TooSlow inside the block after `seconds` of wall time (main thread only)."""
    if not seconds or threading.current_thread() is not threading.main_thread():
        yield
        return

    def _alarm(signum, frame):
        raise TooSlow(f"run exceeded {seconds:.0f} s")

    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def _measure(build, run, repeat=DEFAULT_REPEAT, budget=DEFAULT_BUDGET, deadline=None,
             peer=None, min_time=MIN_TIME, max_repeat=MAX_REPEAT):
    """build() -> model (timed once); run(model, first) -> dict(y_final, n_rhs,
    [n_steps], [extra]) (timed).  Best of `repeat` runs; fewer if the accumulated
    run time exceeds `budget`; more (up to `max_repeat`) for short runs until
    `min_time` of accumulated run time is reached."""
    if peer is not None:
        _require(peer)
    t0 = time.perf_counter()
    model = build()
    build_s = time.perf_counter() - t0
    runs, out = [], None
    while True:
        with _deadline(deadline):
            t0 = time.perf_counter()
            o = run(model, not runs)
            dt = time.perf_counter() - t0
        runs.append(dt)
        if out is None or dt <= min(runs):
            out = o
        total = sum(runs)
        if total > budget or len(runs) >= max_repeat:
            break
        if len(runs) >= max(1, repeat) and total >= min_time:
            break
    return Result(min(runs), out["y_final"], out["n_rhs"], build_seconds=build_s,
                  n_steps=out.get("n_steps"), runs=runs, extra=out.get("extra"))


def _finish(res, ref, tol, check, what):
    """ref = (reference of extra['y_probe'], reference of y_final)."""
    err = max(abs(res.y_final - ref[1]), abs(res.extra["y_probe"] - ref[0]))
    res.error = float(err)
    res.extra["tol"] = tol
    if check:
        assert err <= tol, f"{what}: error {err:.3e} exceeds tolerance {tol:.1e}"
    return res


@contextlib.contextmanager
def _spy_solve_ivp(store):
    """Record the OdeResult of scipy.integrate.solve_ivp calls made by a peer
    (bdsim and python-control call it as an attribute of scipy.integrate)."""
    orig = si.solve_ivp

    def spy(*a, **kw):
        r = orig(*a, **kw)
        store.append(r)
        return r

    si.solve_ivp = spy
    try:
        yield
    finally:
        si.solve_ivp = orig


# ----------------------------------------------------------------------------
# Fixed-step RK4 as a scipy OdeSolver (so solve_ivp-based peers can use it)
# ----------------------------------------------------------------------------

class _LinearDense(si.DenseOutput):
    def __init__(self, t_old, t, y_old, y):
        super().__init__(t_old, t)
        self.y_old, self.dy = y_old, (y - y_old) / (t - t_old)

    def _call_impl(self, t):
        t = np.asarray(t)
        if t.ndim == 0:
            return self.y_old + self.dy * (t - self.t_old)
        return self.y_old[:, None] + self.dy[:, None] * (t - self.t_old)


def fixed_rk4(h):
    """Return a scipy OdeSolver class doing classical RK4 with constant step h
    (last step clipped to t_bound; no error control; step k ends at t0 + k h).
    Pass it as ``method=`` to solve_ivp (bdsim solver_args, python-control
    solve_ivp_method).  Tolerances / max_step given by the caller are ignored."""

    class FixedRK4(si.OdeSolver):
        def __init__(self, fun, t0, y0, t_bound, vectorized=False, **ignored):
            super().__init__(fun, t0, y0, t_bound, vectorized)
            self.h, self.t0, self.k = h, t0, 0
            self.y_old = None

        def _step_impl(self):
            t, y, h = self.t, self.y, self.h
            t_new = self.t0 + (self.k + 1) * h
            if t_new > self.t_bound - 1e-9 * h:
                t_new = self.t_bound
            h = t_new - t
            f = self.fun
            k1 = f(t, y)
            k2 = f(t + 0.5 * h, y + (0.5 * h) * k1)
            k3 = f(t + 0.5 * h, y + (0.5 * h) * k2)
            k4 = f(t_new, y + h * k3)
            self.y_old = y
            self.y = y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            self.t = t_new
            self.k += 1
            return True, None

        def _dense_output_impl(self):
            return _LinearDense(self.t_old, self.t, self.y_old, self.y)

    FixedRK4.__name__ = f"FixedRK4(h={h:g})"
    return FixedRK4


# ============================================================================
# (a)/(b) chain of N first-order lags 1/(s+1), unit step at t = 0
# ============================================================================

# The final output of a long chain is ~0 at t = 10 (Erlang CDF(100, 10) = 5e-63),
# so each chain run also reports extra['y_probe'] = output of lag no. 10 (or the
# last one if N < 10) at t = 10, checked against Erlang CDF(10, 10) = 0.5421.

def _probe_block(N):
    return min(N, 10) - 1


def _chain_ref(N):
    return (erlang_cdf(_probe_block(N) + 1), erlang_cdf(N))


# --- monolithic --------------------------------------------------------------

def _chain_rhs(N):
    def rhs(t, x):
        dx = -x
        dx[0] += 1.0
        dx[1:] += x[:-1]
        return dx
    return rhs


def chain_rk45_monolithic(N, *, check=True, repeat=DEFAULT_REPEAT, budget=DEFAULT_BUDGET,
                          deadline=None):
    """Hand-written numpy RHS + scipy.integrate.solve_ivp(RK45)."""
    def build():
        return _chain_rhs(N)

    def run(rhs, first):
        sol = si.solve_ivp(rhs, (0.0, T_CHAIN), np.zeros(N), method="RK45",
                           rtol=RTOL, atol=ATOL)
        assert sol.success, sol.message
        return dict(y_final=float(sol.y[-1, -1]), n_rhs=int(sol.nfev), n_steps=len(sol.t) - 1,
                    extra={"y_probe": float(sol.y[_probe_block(N), -1])})

    res = _measure(build, run, repeat, budget, deadline)
    return _finish(res, _chain_ref(N), TOL_CHAIN_RK45, check, f"chain_rk45_monolithic({N})")


def chain_rk4_monolithic(N=N_RK4, dt=DT_RK4, *, check=True, repeat=DEFAULT_REPEAT,
                         budget=DEFAULT_BUDGET, deadline=None):
    """Hand-written fixed-step RK4 loop over the numpy RHS."""
    nsteps = int(round(T_CHAIN / dt))

    def build():
        return _chain_rhs(N)

    def run(f, first):
        x = np.zeros(N)
        t = 0.0
        h = dt
        for k in range(nsteps):
            k1 = f(t, x)
            k2 = f(t + 0.5 * h, x + (0.5 * h) * k1)
            k3 = f(t + 0.5 * h, x + (0.5 * h) * k2)
            k4 = f(t + h, x + h * k3)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            t = (k + 1) * h
        return dict(y_final=float(x[-1]), n_rhs=4 * nsteps, n_steps=nsteps,
                    extra={"y_probe": float(x[_probe_block(N)])})

    res = _measure(build, run, repeat, budget, deadline)
    return _finish(res, _chain_ref(N), TOL_CHAIN_RK4, check, f"chain_rk4_monolithic({N})")


# --- PathSim -----------------------------------------------------------------

def _pathsim_count_updates(sim):
    """Count Simulation._update calls (one = one evaluation of the whole block
    graph = PathSim's RHS evaluation) by wrapping the bound method."""
    counter = [0]
    orig = sim._update

    def counted(t):
        counter[0] += 1
        orig(t)

    sim._update = counted
    return counter


def _chain_pathsim_build(N, solver):
    from pathsim import Simulation, Connection
    from pathsim.blocks import Constant, TransferFunctionNumDen, Scope
    from pathsim.solvers import RKDP54, RK4
    src = Constant(1.0)                      # unit step at t = 0 == constant 1 on [0, T]
    lags = [TransferFunctionNumDen(Num=[1.0], Den=[1.0, 1.0]) for _ in range(N)]
    sco = Scope()
    cons = [Connection(src[0], lags[0][0])]
    cons += [Connection(lags[i][0], lags[i + 1][0]) for i in range(N - 1)]
    cons += [Connection(lags[-1][0], sco[0])]
    if solver == "rk45":
        sim = Simulation([src, *lags, sco], cons, dt=None, Solver=RKDP54, log=False,
                         tolerance_lte_rel=RTOL, tolerance_lte_abs=ATOL)
    else:
        sim = Simulation([src, *lags, sco], cons, dt=DT_RK4, Solver=RK4, log=False)
    return sim, sco, _pathsim_count_updates(sim), lags[_probe_block(N)]


def _pathsim_run(model, first, T):
    sim, sco, counter, probe = model
    if not first:
        sim.reset()
        if sim.engine.is_adaptive:
            sim.dt = None                    # re-estimate the initial step, as on the first run
    counter[0] = 0
    stats = sim.run(T)
    _, data = sco.read()
    return dict(y_final=float(np.ravel(data[0] if np.ndim(data) > 1 else data)[-1]),
                n_rhs=counter[0], n_steps=stats["successful_steps"],
                extra={"rejected_steps": stats["total_steps"] - stats["successful_steps"],
                       "y_probe": float(probe.outputs[0])})


def chain_rk45_pathsim(N, *, check=True, repeat=DEFAULT_REPEAT, budget=DEFAULT_BUDGET,
                       deadline=None):
    """PathSim blocks (Constant -> N x TransferFunctionNumDen([1],[1,1]) -> Scope),
    RKDP54 (Dormand-Prince 5(4), the RK45 of MATLAB/scipy) with the same tolerances."""
    res = _measure(lambda: _chain_pathsim_build(N, "rk45"),
                   lambda m, f: _pathsim_run(m, f, T_CHAIN), repeat, budget, deadline,
                   peer="pathsim")
    return _finish(res, _chain_ref(N), TOL_CHAIN_RK45, check, f"chain_rk45_pathsim({N})")


def chain_rk4_pathsim(N=N_RK4, *, check=True, repeat=DEFAULT_REPEAT, budget=DEFAULT_BUDGET,
                      deadline=None):
    """PathSim, native fixed-step RK4 solver, dt = 1e-3."""
    res = _measure(lambda: _chain_pathsim_build(N, "rk4"),
                   lambda m, f: _pathsim_run(m, f, T_CHAIN), repeat, budget, deadline,
                   peer="pathsim")
    return _finish(res, _chain_ref(N), TOL_CHAIN_RK4, check, f"chain_rk4_pathsim({N})")


# --- bdsim -------------------------------------------------------------------

_BDSIM = None


def _bdsim_sim():
    global _BDSIM
    if _BDSIM is None:
        import bdsim
        _BDSIM = bdsim.BDSim(banner=False, graphics=False, animation=False, progress=False,
                             sysargs=False, quiet=True, toolboxes=False)
    return _BDSIM


def _chain_bdsim_build(N):
    sim = _bdsim_sim()
    bd = sim.blockdiagram()
    prev = bd.CONSTANT(1.0)                 # unit step at t = 0 == constant 1 on [0, T]
    lags = []
    for _ in range(N):
        lag = bd.LTI_SISO(1.0, [1.0, 1.0])
        bd.connect(prev, lag)
        lags.append(lag)
        prev = lag
    bd.connect(prev, bd.NULL())
    bd.compile(verbose=False)
    return sim, bd, [prev, lags[_probe_block(N)]]


def _bdsim_run(model, T, solver_args, dt=None):
    """watch = [output block, probe block (chain only)]."""
    sim, bd, watch = model
    out = sim.run(bd, T=T, dt=dt, solver_args=solver_args, watch=watch)
    Y = np.asarray(out.y)
    o = dict(y_final=float(Y[-1, 0]), n_rhs=int(out.stats.ydot_calls),
             n_steps=int(out.stats.integration_time_points) - 1 if dt is None else None)
    if Y.shape[1] > 1:
        o["extra"] = {"y_probe": float(Y[-1, 1])}
    return out, Y[:, 0], o


def chain_rk45_bdsim(N, *, check=True, repeat=DEFAULT_REPEAT, budget=DEFAULT_BUDGET,
                     deadline=None):
    """bdsim block diagram (CONSTANT -> N x LTI_SISO(1, [1,1])), sim.run with its
    default solver RK45 (scipy solve_ivp), rtol/atol as above, max_step=inf
    (bdsim's default max_step is T/100, which the other peers do not have)."""
    args = dict(method="RK45", rtol=RTOL, atol=ATOL, max_step=np.inf)
    res = _measure(lambda: _chain_bdsim_build(N),
                   lambda m, f: _bdsim_run(m, T_CHAIN, args)[2], repeat, budget, deadline,
                   peer="bdsim")
    return _finish(res, _chain_ref(N), TOL_CHAIN_RK45, check, f"chain_rk45_bdsim({N})")


def chain_rk4_bdsim(N=N_RK4, *, check=True, repeat=DEFAULT_REPEAT, budget=DEFAULT_BUDGET,
                    deadline=None):
    """bdsim has no fixed-step RK4 of its own (it always integrates with
    solve_ivp); it forwards solver_args['method'] to solve_ivp, so we pass our
    fixed_rk4(1e-3) OdeSolver class.  bdsim's own code path is unchanged."""
    args = dict(method=fixed_rk4(DT_RK4))
    res = _measure(lambda: _chain_bdsim_build(N),
                   lambda m, f: _bdsim_run(m, T_CHAIN, args)[2], repeat, budget, deadline,
                   peer="bdsim")
    res.note = "RK4 via user OdeSolver class"
    return _finish(res, _chain_ref(N), TOL_CHAIN_RK4, check, f"chain_rk4_bdsim({N})")


# --- python-control ----------------------------------------------------------

def _chain_control_build(N):
    import control as ct
    lags = [ct.tf([1.0], [1.0, 1.0], inputs=f"u{i}", outputs=f"u{i + 1}", name=f"lag{i}")
            for i in range(N)]
    outputs = [f"u{N}"] if N == _probe_block(N) + 1 else [f"u{N}", f"u{_probe_block(N) + 1}"]
    return ct.interconnect(lags, inputs="u0", outputs=outputs, name="chain")


def _control_run(sys_, timepts, method_kwargs, probe_index=None):
    import control as ct
    spy = []
    with _spy_solve_ivp(spy):
        resp = ct.input_output_response(sys_, timepts, 1.0, solve_ivp_kwargs=method_kwargs,
                                    squeeze=False)
    Y = np.asarray(resp.outputs)            # (noutputs, ntimes)
    out = dict(y_final=float(Y[0, -1]), n_rhs=int(sum(r.nfev for r in spy)))
    if probe_index is not None:              # Rohrs: y at timepts[probe_index]
        out["extra"] = {"y_probe": float(Y[0, probe_index])}
    else:                                    # chain: probe lag's output (2nd output, if any)
        out["extra"] = {"y_probe": float(Y[-1, -1])}
    return out


def chain_rk45_control(N, *, check=True, repeat=DEFAULT_REPEAT, budget=DEFAULT_BUDGET,
                       deadline=None):
    """python-control: N x tf(1, [1,1]) with named signals, ct.interconnect(...)
    (-> LinearICSystem), ct.input_output_response(..., solve_ivp_kwargs RK45,
    rtol/atol), evaluation times [0, 10]."""
    kw = dict(method="RK45", rtol=RTOL, atol=ATOL)
    res = _measure(lambda: _chain_control_build(N),
                   lambda s, f: _control_run(s, [0.0, T_CHAIN], kw), repeat, budget, deadline,
                   peer="control")
    return _finish(res, _chain_ref(N), TOL_CHAIN_RK45, check, f"chain_rk45_control({N})")


def chain_rk4_control(N=N_RK4, *, check=True, repeat=DEFAULT_REPEAT, budget=DEFAULT_BUDGET,
                      deadline=None):
    """python-control has no fixed-step RK4; input_output_response forwards
    solve_ivp_method to solve_ivp, so we pass our fixed_rk4(1e-3) OdeSolver class."""
    kw = dict(method=fixed_rk4(DT_RK4))
    res = _measure(lambda: _chain_control_build(N),
                   lambda s, f: _control_run(s, [0.0, T_CHAIN], kw), repeat, budget, deadline,
                   peer="control")
    res.note = "RK4 via user OdeSolver class"
    return _finish(res, _chain_ref(N), TOL_CHAIN_RK4, check, f"chain_rk4_control({N})")


def chain_forced_control(N, *, check=True, repeat=DEFAULT_REPEAT, budget=DEFAULT_BUDGET,
                         deadline=None, npts=1001):
    """Informational: what a python-control user does for a purely LTI diagram:
    ct.forced_response on the interconnected StateSpace (exact zero-order-hold /
    matrix-exponential propagation on a grid of `npts` points, no ODE solver).
    n_rhs is reported as 0 (no RHS evaluations)."""
    import control as ct
    timepts = np.linspace(0.0, T_CHAIN, npts)

    def run(s, first):
        resp = ct.forced_response(s, timepts, np.ones(npts), squeeze=False)
        Y = np.asarray(resp.outputs)
        return dict(y_final=float(Y[0, -1]), n_rhs=0, n_steps=npts - 1,
                    extra={"y_probe": float(Y[-1, -1])})

    res = _measure(lambda: _chain_control_build(N), run, repeat, budget, deadline,
                   peer="control")
    res.note = f"forced_response, expm on {npts}-pt grid (not RK45)"
    return _finish(res, _chain_ref(N), 1e-9, check, f"chain_forced_control({N})")


# ============================================================================
# (c) saturated loop around Rohrs' plant with a 0.1 s transport delay
#   e = r - y, r = 1 (unit step at 0); w = sat_{+-1}(K e); u(t) = w(t - 0.1)
#   (u = 0 for t < 0.1); y = 2/(s+1) * 229/(s^2+30s+229) u, zero initial state.
# ============================================================================

def _rohrs_finish(res, K, delay, check, what, tol=TOL_ROHRS_RK45):
    res.extra["reference"] = delay
    return _finish(res, rohrs_reference(K, delay), tol, check, what)


def rohrs_rk45_monolithic(K=K_ROHRS, *, check=True, repeat=DEFAULT_REPEAT,
                          budget=DEFAULT_BUDGET, deadline=None):
    """Hand-written RHS, exact delay.  scipy's RK45 stepper is driven step by
    step; each accepted step's dense output (4th-order interpolant) is stored in
    a history buffer and u(t) = w(t - tau) is read from it.  max_step = tau
    guarantees every stage time minus tau lies in already-accepted history."""
    def build():
        return None

    def run(_, first):
        t0s, dense = [], []
        y0 = 0.0

        def rhs(t, x):
            s = t - TAU
            if s < 0.0:
                u = 0.0
            else:
                if dense:
                    i = bisect.bisect_right(t0s, s) - 1
                    ys = dense[i if i >= 0 else 0](s)[2]
                else:
                    ys = y0
                v = K * (1.0 - ys)
                u = SAT if v > SAT else (-SAT if v < -SAT else v)
            xi, xid, y = x
            return np.array([xid, 229.0 * u - 30.0 * xid - 229.0 * xi, 2.0 * xi - y])

        solver = si.RK45(rhs, 0.0, np.zeros(3), T_ROHRS, rtol=RTOL, atol=ATOL, max_step=TAU)
        nsteps = 0
        while solver.status == "running":
            msg = solver.step()
            if solver.status == "failed":
                raise RuntimeError(msg)
            t0s.append(solver.t_old)
            dense.append(solver.dense_output())
            nsteps += 1
        i = bisect.bisect_right(t0s, T_PROBE) - 1
        return dict(y_final=float(solver.y[2]), n_rhs=int(solver.nfev), n_steps=nsteps,
                    extra={"y_probe": float(dense[i](T_PROBE)[2])})

    res = _measure(build, run, repeat, budget, deadline)
    return _rohrs_finish(res, K, "exact", check, "rohrs_rk45_monolithic")


def rohrs_rk45_monolithic_pade(K=K_ROHRS, order=PADE_ORDER, *, check=True,
                               repeat=DEFAULT_REPEAT, budget=DEFAULT_BUDGET, deadline=None):
    """Hand-written RHS with the delay replaced by its [order/order] Pade
    approximation (the model bdsim and python-control simulate), solve_ivp RK45."""
    def build():
        num, den = pade(TAU, order)
        A, B, C, D = scipy.signal.tf2ss(num, den)
        return A, B[:, 0].copy(), C[0].copy(), float(D[0, 0])

    def run(m, first):
        A, B, C, D = m
        n = A.shape[0]

        def rhs(t, x):
            v = K * (1.0 - x[n + 2])
            w = SAT if v > SAT else (-SAT if v < -SAT else v)
            xp = x[:n]
            u = C @ xp + D * w
            dx = np.empty(n + 3)
            dx[:n] = A @ xp + B * w
            dx[n] = x[n + 1]
            dx[n + 1] = 229.0 * u - 30.0 * x[n + 1] - 229.0 * x[n]
            dx[n + 2] = 2.0 * x[n] - x[n + 2]
            return dx

        sol = si.solve_ivp(rhs, (0.0, T_ROHRS), np.zeros(n + 3), method="RK45",
                           rtol=RTOL, atol=ATOL, dense_output=True)
        return dict(y_final=float(sol.y[n + 2, -1]), n_rhs=int(sol.nfev),
                    n_steps=len(sol.t) - 1, extra={"y_probe": float(sol.sol(T_PROBE)[n + 2])})

    res = _measure(build, run, repeat, budget, deadline)
    return _rohrs_finish(res, K, "pade", check, "rohrs_rk45_monolithic_pade")


def _rohrs_pathsim_build(K):
    from pathsim import Simulation, Connection
    from pathsim.blocks import (Constant, Adder, Amplifier, Clip, Delay,
                                TransferFunctionNumDen, Scope)
    from pathsim.solvers import RKDP54
    ref = Constant(1.0)
    err = Adder("+-")
    gain = Amplifier(K)
    sat = Clip(-SAT, SAT)
    dly = Delay(tau=TAU)
    H = TransferFunctionNumDen(Num=[229.0], Den=[1.0, 30.0, 229.0])
    P = TransferFunctionNumDen(Num=[2.0], Den=[1.0, 1.0])
    sco = Scope()
    cons = [Connection(ref[0], err[0]), Connection(err[0], gain[0]),
            Connection(gain[0], sat[0]), Connection(sat[0], dly[0]),
            Connection(dly[0], H[0]), Connection(H[0], P[0]),
            Connection(P[0], err[1], sco[0])]
    sim = Simulation([ref, err, gain, sat, dly, H, P, sco], cons, dt=None, Solver=RKDP54,
                     log=False, tolerance_lte_rel=RTOL, tolerance_lte_abs=ATOL)
    return sim, P, _pathsim_count_updates(sim)


def rohrs_rk45_pathsim(K=K_ROHRS, *, check=True, repeat=DEFAULT_REPEAT,
                       budget=DEFAULT_BUDGET, deadline=None):
    """PathSim: Constant, Adder('+-'), Amplifier(K), Clip(-1,1), Delay(0.1)
    (continuous mode: buffer of accepted steps, linear interpolation),
    TransferFunctionNumDen x2, Scope; RKDP54 same tolerances.  The run is split
    as run(1.0) + run(29.0) to read y(1) exactly (both timed)."""
    def run(model, first):
        sim, P, counter = model
        if not first:
            sim.reset()
            sim.dt = None
        counter[0] = 0
        s1 = sim.run(T_PROBE)
        y_probe = float(P.outputs[0])
        s2 = sim.run(T_ROHRS - T_PROBE)
        ok = s1["successful_steps"] + s2["successful_steps"]
        tot = s1["total_steps"] + s2["total_steps"]
        return dict(y_final=float(P.outputs[0]), n_rhs=counter[0], n_steps=ok,
                    extra={"y_probe": y_probe, "rejected_steps": tot - ok})

    res = _measure(lambda: _rohrs_pathsim_build(K), run, repeat, budget, deadline,
                   peer="pathsim")
    return _rohrs_finish(res, K, "exact", check, "rohrs_rk45_pathsim",
                         tol=TOL_ROHRS_LININTERP)


def _rohrs_bdsim_build(K, order):
    sim = _bdsim_sim()
    bd = sim.blockdiagram()
    num, den = pade(TAU, order)
    ref = bd.CONSTANT(1.0)
    err = bd.SUM("+-")
    gain = bd.GAIN(K)
    sat = bd.CLIP(-SAT, SAT)
    dly = bd.LTI_SISO(num, den)          # bdsim has no transport-delay block
    H = bd.LTI_SISO(229.0, [1.0, 30.0, 229.0])
    P = bd.LTI_SISO(2.0, [1.0, 1.0])
    bd.connect(ref, err[0])
    bd.connect(err, gain)
    bd.connect(gain, sat)
    bd.connect(sat, dly)
    bd.connect(dly, H)
    bd.connect(H, P)
    bd.connect(P, err[1])
    bd.connect(P, bd.NULL())
    bd.compile(verbose=False)
    return sim, bd, [P]


def rohrs_rk45_bdsim(K=K_ROHRS, order=PADE_ORDER, *, check=True, repeat=DEFAULT_REPEAT,
                     budget=DEFAULT_BUDGET, deadline=None):
    """bdsim: CONSTANT, SUM('+-'), GAIN(K), CLIP(-1,1), LTI_SISO(Pade), 2 x LTI_SISO;
    RK45 same tolerances, max_step=inf; output grid dt=1 (t_eval, dense output) to
    read y(1)."""
    args = dict(method="RK45", rtol=RTOL, atol=ATOL, max_step=np.inf)

    def run(m, first):
        out, y, o = _bdsim_run(m, T_ROHRS, args, dt=1.0)
        o["extra"] = {"y_probe": float(y[np.argmin(np.abs(np.asarray(out.t) - T_PROBE))])}
        return o

    res = _measure(lambda: _rohrs_bdsim_build(K, order), run, repeat, budget, deadline,
                   peer="bdsim")
    res.note = f"delay = Pade({order})"
    return _rohrs_finish(res, K, "pade", check, "rohrs_rk45_bdsim")


def _rohrs_control_build(K, order):
    import control as ct
    num, den = ct.pade(TAU, order)
    err = ct.summing_junction(inputs=["r", "-y"], output="e", name="err")
    sat = ct.nlsys(None, lambda t, x, u, params: np.clip(K * u, -SAT, SAT),
                   inputs="e", outputs="w", name="sat")
    dly = ct.tf(num, den, inputs="w", outputs="u", name="delay")
    H = ct.tf([229.0], [1.0, 30.0, 229.0], inputs="u", outputs="xi", name="H")
    P = ct.tf([2.0], [1.0, 1.0], inputs="xi", outputs="y", name="P")
    return ct.interconnect([err, sat, dly, H, P], inputs="r", outputs="y", name="rohrs")


def rohrs_rk45_control(K=K_ROHRS, order=PADE_ORDER, *, check=True, repeat=DEFAULT_REPEAT,
                       budget=DEFAULT_BUDGET, deadline=None):
    """python-control: summing_junction, nlsys saturation, tf(*pade(0.1, n)), tf H,
    tf P; ct.interconnect (-> nonlinear InterconnectedSystem);
    input_output_response RK45 same tolerances on timepts 0, 1, ..., 30."""
    timepts = np.linspace(0.0, T_ROHRS, int(round(T_ROHRS)) + 1)
    kw = dict(method="RK45", rtol=RTOL, atol=ATOL)
    probe = int(np.argmin(np.abs(timepts - T_PROBE)))
    res = _measure(lambda: _rohrs_control_build(K, order),
                   lambda s, f: _control_run(s, timepts, kw, probe), repeat, budget, deadline,
                   peer="control")
    res.note = f"delay = pade({order})"
    return _rohrs_finish(res, K, "pade", check, "rohrs_rk45_control")


# ============================================================================
# (e) import times, each in a fresh interpreter
# ============================================================================

IMPORT_TARGETS = {
    "numpy": "import numpy",
    "scipy.integrate": "import scipy.integrate",
    "bdsim": "import bdsim",
    "bdsim+BDSim()": "import bdsim; bdsim.BDSim(banner=False, graphics=False, sysargs=False, "
                     "quiet=True, toolboxes=False)",
    "pathsim": "import pathsim",
    "control": "import control",
}


def import_time(stmt, reps=5, python=sys.executable):
    """Import cost of `stmt` in fresh interpreters: min and median over `reps`
    processes of perf_counter() around exec(stmt) inside the child (interpreter
    startup excluded by construction), plus -X importtime's cumulative time of
    the top-level imports the statement triggers (first rep).  Seconds."""
    code = ("import time, sys; t0 = time.perf_counter(); exec(sys.argv[1]); "
            "print(time.perf_counter() - t0)")
    env = dict(os.environ)
    walls = []
    for _ in range(reps):
        p = subprocess.run([python, "-c", code, stmt], capture_output=True, text=True, env=env)
        if p.returncode != 0:
            raise RuntimeError(p.stderr.strip().splitlines()[-1] if p.stderr else "failed")
        walls.append(float(p.stdout.strip().splitlines()[-1]))
    # -X importtime: sum the cumulative column of top-level (unindented) entries
    # that appear after the interpreter's own startup imports.
    base = subprocess.run([python, "-X", "importtime", "-c", "pass"],
                          capture_output=True, text=True, env=env).stderr
    p = subprocess.run([python, "-X", "importtime", "-c", stmt],
                       capture_output=True, text=True, env=env)
    base_lines = len([ln for ln in base.splitlines() if ln.startswith("import time:")])
    lines = [ln for ln in p.stderr.splitlines() if ln.startswith("import time:")]
    cum = 0
    for ln in lines[base_lines:]:
        m = re.match(r"import time:\s*(\d+)\s*\|\s*(\d+)\s*\|( *)(\S+)", ln)
        if m and m.group(3) == " ":
            cum += int(m.group(2))
    return {"min": min(walls), "median": statistics.median(walls), "importtime": cum * 1e-6}


# ============================================================================
# main: run everything, print the table
# ============================================================================

def machine_info():
    info = {"python": platform.python_version(), "numpy": np.__version__,
            "scipy": scipy.__version__, "nproc": os.cpu_count(),
            "platform": platform.platform()}
    try:
        info["nproc"] = int(subprocess.run(["nproc"], capture_output=True, text=True).stdout)
    except Exception:
        pass
    try:
        with open("/proc/cpuinfo") as fh:
            m = re.search(r"model name\s*:\s*(.*)", fh.read())
            if m:
                info["cpu"] = m.group(1).strip()
    except OSError:
        pass
    try:
        info["loadavg"] = "%.2f %.2f %.2f (1/5/15 min; > nproc means contended timings)" \
            % os.getloadavg()
    except OSError:
        pass
    for name in PEER_MODULES:
        p = _probe_peer(name)
        info[name] = p["version"] if p["available"] else f"SKIPPED ({p['error']})"
    return info


def _fmt_s(x):
    return "-" if x is None else f"{x:.3g}"


def main(argv=None):
    import argparse
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="N = 10, 100 only; skip RK4 peers")
    ap.add_argument("--K", type=float, default=K_ROHRS, help="Rohrs loop gain (default 1)")
    ap.add_argument("--deadline", type=float, default=60.0,
                    help="abort a single N=1000 run after this many seconds (default 60)")
    ap.add_argument("--no-imports", action="store_true", help="skip import-time measurement")
    ap.add_argument("--only", action="append",
                    choices=["chain", "forced", "rk4", "rohrs", "imports"],
                    help="run only these sections (repeatable; default all)")
    args = ap.parse_args(argv)

    def want(section):
        if section == "imports" and args.no_imports:
            return False
        return not args.only or section in args.only

    info = machine_info()
    print("# machine / versions")
    for k, v in info.items():
        print(f"  {k:10s} {v}")
    peers = [p for p in ("pathsim", "bdsim", "control") if peer_available(p)]
    print(f"  peers      {', '.join(peers) or 'none'}")
    print(f"  method     best of >= {DEFAULT_REPEAT} runs (short runs: until {MIN_TIME} s "
          f"accumulated, max {MAX_REPEAT}; long runs: stop after {DEFAULT_BUDGET:.0f} s), "
          f"simulate call only; build timed once, separately")
    sys.stdout.flush()

    rows, failures = [], []

    def record(model, N, peer, solver, fn, *a, yard=None, **kw):
        label = f"{model} N={N}" if N is not None else model
        try:
            r = fn(*a, **kw)
            status = "ok"
        except TooSlow as exc:
            r, status = None, f"too slow: {exc}"
        except AssertionError as exc:
            r, status = None, f"FAIL: {exc}"
            failures.append(str(exc))
        except Exception as exc:
            r, status = None, f"ERROR: {type(exc).__name__}: {exc}"
            failures.append(f"{label} {peer}: {exc}")
        rows.append(dict(model=label, peer=peer, solver=solver, res=r, status=status,
                         yard=yard))
        _print_row(rows[-1])
        return r

    print("\n# results (seconds; ratio = run_s / run_s of the monolithic yardstick of the same"
          " model, measured in this run; rhs_rat = the same ratio per RHS evaluation;"
          " Rohrs: PathSim vs the exact-delay yardstick, Pade peers vs the Pade yardstick;"
          " |err| = max over y_final and the probe, see README)")
    print(_header())

    # (a) chain RK45
    Ns = (10, 100) if args.quick else (10, 100, 1000)
    for N in (Ns if want("chain") or want("forced") else ()):
        dl = args.deadline if N >= 1000 else None
        yard = record("chain", N, "monolithic", "solve_ivp RK45", chain_rk45_monolithic, N,
                      deadline=dl)
        for p in (peers if want("chain") else ()):
            solver = {"pathsim": "RKDP54", "bdsim": "RK45 (solve_ivp)",
                      "control": "RK45 (solve_ivp)"}[p]
            prev = next((x for x in rows[::-1] if x["peer"] == p
                         and x["model"].startswith("chain N=") and x["res"] is not None), None)
            if N >= 1000 and prev is not None:
                est = prev["res"].seconds * 10
                if est > 5 * args.deadline:   # clearly hopeless: do not even try
                    rows.append(dict(model=f"chain N={N}", peer=p, solver=solver, res=None,
                                     yard=yard, status=f"too slow: est. {est:.0f} s from N=100"))
                    _print_row(rows[-1])
                    continue
            record("chain", N, p, solver, globals()[f"chain_rk45_{p}"], N, yard=yard,
                   deadline=dl)
    if "control" in peers and want("forced"):
        for N in Ns:
            yard = next(x["res"] for x in rows if x["model"] == f"chain N={N}"
                        and x["peer"] == "monolithic")
            record("chain", N, "control", "forced_response (info)", chain_forced_control, N,
                   yard=yard, deadline=args.deadline if N >= 1000 else None)

    # (b) chain fixed-step RK4
    if want("rk4"):
        yard = record("chain RK4", N_RK4, "monolithic", "hand RK4 loop", chain_rk4_monolithic)
    if want("rk4") and not args.quick:
        for p in peers:
            solver = {"pathsim": "RK4 (native)", "bdsim": "RK4 (user OdeSolver)",
                      "control": "RK4 (user OdeSolver)"}[p]
            record("chain RK4", N_RK4, p, solver, globals()[f"chain_rk4_{p}"], yard=yard,
                   deadline=300.0)

    # (c) saturated Rohrs loop with delay
    if want("rohrs"):
        yard = record(f"rohrs K={args.K:g}", None, "monolithic", "RK45 hist.buf (exact)",
                      rohrs_rk45_monolithic, args.K)
        yard_p = record(f"rohrs K={args.K:g}", None, "monolithic", f"solve_ivp RK45 Pade{PADE_ORDER}",
                        rohrs_rk45_monolithic_pade, args.K)
        for p in peers:
            solver = {"pathsim": "RKDP54 Delay (exact)", "bdsim": f"RK45 Pade{PADE_ORDER}",
                      "control": f"RK45 pade{PADE_ORDER}"}[p]
            record(f"rohrs K={args.K:g}", None, p, solver, globals()[f"rohrs_rk45_{p}"], args.K,
                   yard=yard if p == "pathsim" else yard_p)
        ex, pa = rohrs_reference(args.K, "exact"), rohrs_reference(args.K, "pade")
        print(f"\n  Rohrs reference (DOP853 rtol 1e-12): exact delay y(1)={ex[0]:.10f} "
              f"y(30)={ex[1]:.10f}; Pade{PADE_ORDER} y(1)={pa[0]:.10f} y(30)={pa[1]:.10f}; "
              f"Pade-vs-exact |dy(1)|={abs(ex[0] - pa[0]):.2e}")

    # (e) import times
    if want("imports"):
        print("\n# import time, fresh interpreter each (perf_counter around the import "
              "statement inside the child; min / median of 5; -X importtime cumulative)")
        for name, stmt in IMPORT_TARGETS.items():
            base = name.split("+")[0].split(".")[0]
            if base in PEER_MODULES and not peer_available(base):
                print(f"  {name:16s} skipped")
                continue
            try:
                it = import_time(stmt)
                print(f"  {name:16s} min {it['min']:.3f} s   median {it['median']:.3f} s   "
                      f"-X importtime {it['importtime']:.3f} s")
            except Exception as exc:
                print(f"  {name:16s} ERROR {exc}")

    try:
        print("\n  loadavg at end: %.2f %.2f %.2f" % os.getloadavg())
    except OSError:
        pass
    print("\n# summary")
    print(_header())
    for row in rows:
        _print_row(row)
    if failures:
        print("\nFAILED CHECKS:")
        for f in failures:
            print("  " + f)
        return 1
    return 0


def _header():
    return (f"  {'model':16s} {'peer':10s} {'solver':24s} {'build_s':>9s} {'run_s':>9s} "
            f"{'ratio':>7s} {'n_rhs':>7s} {'us/rhs':>8s} {'rhs_rat':>7s} {'steps':>6s} "
            f"{'y_final':>12s} {'|err|':>8s}  status")


def _print_row(row):
    r = row["res"]
    if r is None:
        print(f"  {row['model']:16s} {row['peer']:10s} {row['solver']:24s} {'':>9s} {'':>9s} "
              f"{'':>7s} {'':>7s} {'':>8s} {'':>7s} {'':>6s} {'':>12s} {'':>8s}  {row['status']}")
        sys.stdout.flush()
        return
    yard = row["yard"]
    ratio = f"{r.seconds / yard.seconds:.1f}" if yard is not None else "1"
    us = f"{r.seconds / r.n_rhs * 1e6:.1f}" if r.n_rhs else "-"
    rr = (f"{(r.seconds / r.n_rhs) / (yard.seconds / yard.n_rhs):.1f}"
          if (yard is not None and r.n_rhs and yard.n_rhs) else ("1" if yard is None else "-"))
    steps = str(r.n_steps) if r.n_steps is not None else "-"
    print(f"  {row['model']:16s} {row['peer']:10s} {row['solver']:24s} "
          f"{_fmt_s(r.build_seconds):>9s} {_fmt_s(r.seconds):>9s} {ratio:>7s} {r.n_rhs:>7d} "
          f"{us:>8s} {rr:>7s} {steps:>6s} {r.y_final:12.5e} {r.error:8.1e}  {row['status']}"
          f"{'  [' + r.note + ']' if r.note else ''}")
    sys.stdout.flush()


if __name__ == "__main__":
    sys.exit(main())
