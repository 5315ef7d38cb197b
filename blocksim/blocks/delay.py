"""Transport delay: ``y(t) = u(t - tau)`` over a history of accepted points."""

from __future__ import annotations

import math
from bisect import bisect_right

import numpy as np

from ..errors import DiagramError
from .base import Block, Param, register, run_rows
from .checks import as_int, as_positive, as_vector

__all__ = ["Delay"]


class _DelayMemory:
    """Per-run history of a :class:`Delay`: accepted times and inputs."""

    __slots__ = ("t", "v", "tm", "vm", "n", "k", "t_switch", "initial", "j0", "bw",
                 "extrapolations", "jumps", "jump_times", "meta", "memo_key", "memo",
                 "taus", "switches", "ks", "J", "JT")

    def __init__(self, capacity, shape, t_switch, initial):
        self.store(np.empty(capacity), np.empty((capacity,) + tuple(shape)))
        self.n = 0              # points stored in t[:n], v[:n]
        self.k = 0              # cursor: interval of the last lookup
        self.t_switch = t_switch
        self.initial = initial
        self.j0 = -1            # stencil start of the cached weights bw
        self.bw = np.zeros(0)
        self.extrapolations = 0
        self.jumps = []         # indices i with t[i] == t[i-1]: a jump of the input
        self.jump_times = []    # t[i] of each jump, for bisection
        self.meta = np.zeros(4, dtype=np.int64)   # [n, extrapolations, k, nj] (kernels)
        # the last lookup: (t, points, jumps) -> output (a Runge-Kutta step asks twice
        # for its midpoint, and the accepted point asks what the last stage asked)
        self.memo_key = None
        self.memo = None
        # a batch whose runs have delays of their own: each run's tau and lookup cursor
        self.taus = None
        self.switches = None
        self.ks = None
        # the jumps as arrays for the kernels (kernel_pack), kept while they have room
        self.J = self.JT = None

    def store(self, t, v):
        """Hold the arrays ``t`` (capacity,) and ``v`` (capacity, width) or, in a batch,
        (capacity, runs, width), with memoryviews ``tm`` of ``t`` and, for one run of
        width 1, ``vm`` of ``v`` flat (else None): their items are Python floats, read
        three times faster than ``ndarray.item``."""
        self.t, self.v = t, v
        self.tm = memoryview(t)
        self.vm = memoryview(v.reshape(-1)) if v.shape[1:] == (1,) else None


def _close(a, b):
    """``np.allclose(a, b, rtol=1e-10, atol=1e-300)``, in Python floats for one value."""
    if a.size == 1:
        x, y = a.item(0), b.item(0)
        return x == y or abs(x - y) <= 1e-300 + 1e-10 * abs(y)
    return bool(np.allclose(a, b, rtol=1e-10, atol=1e-300))


@register
class Delay(Block):
    """Transport delay ``e^{-tau s}``: ``y(t) = u(t - tau)`` (Simulink's Transport Delay).

    Ports
    -----
    in : any width ``w``.
    out : width ``w``.

    Parameters
    ----------
    delay : float, default 1
        The delay ``tau`` in s, >= 0.
    initial : float or array_like, default 0
        Output while ``t - tau < t0`` (scalar broadcast to the width).
    buffer : int, default 1024
        Initial capacity of the history, in points (>= 8); it grows by
        doubling and old points are dropped, so this is only a hint.
    order : int, default 3
        Degree of the interpolating polynomial: 1 (linear, Simulink's
        default), 3 (cubic), 5 or 7.

    States
    ------
    None (the history of the input is per-run memory, not a state).

    Feedthrough
    -----------
    ``in -> out`` when ``delay == 0`` (the block is then the identity);
    none when ``delay > 0``, so a delay breaks an algebraic loop.

    Notes
    -----
    The input is recorded after every accepted step (``on_step``). The
    output at time ``t >= t0 + tau`` is the history interpolated at
    ``t - tau`` by the Lagrange polynomial through the ``order + 1``
    accepted points around it (as many on each side, one-sided at the ends
    of the history). For ``order = 3`` that is third-order accurate for
    smooth inputs: an error of at most ``(9/16) h^4 max|u''''| / 24`` for a
    point spacing ``h`` (``h^4 max|u''''| / 24`` at the ends). A query
    within ``1e-9`` of a point spacing of a stored time returns that sample
    exactly, so on a fixed step with ``tau`` a multiple of ``dt`` the output
    at the grid points is the stored input itself; the intermediate stages
    of a Runge-Kutta step use the interpolant.

    The block sets ``max_step = tau``, so an adaptive solver never asks for
    ``t - tau`` beyond the newest accepted point. Only a fixed step
    ``dt > tau`` can; the value is then extrapolated linearly from the last
    two points (counted in ``work.extrapolations``), a first-order estimate
    (held, order zero, where the newest point is a jump of the input: the
    only point on its side): choose ``dt <= tau``.

    Under an adaptive solver the points are the solver's accepted steps,
    and the delay takes part in the step control: after every step it bounds
    the next one so that the interpolation error of its history, estimated
    from the divided differences of the newest points (see
    :meth:`max_step_after`), stays below ``atol + rtol max|u|``. The error
    of the delayed signal then falls in proportion to the tolerance, like
    the error of the states (``docs/discontinuities.md`` gives the measured
    law). LSODA applies such a bound only at its restarts.

    ``t0 + tau`` is a breakpoint: the output switches there from
    ``initial`` to the delayed input (left limit ``initial``). At a
    breakpoint of the diagram (a source's jump, a sample hit, a located zero
    crossing) the engine shows the block the input's left limit and then its
    value; a difference is stored as a jump (two points at one time) and no
    interpolation stencil straddles it. Every discontinuity upstream of the
    input at ``t`` makes ``t + tau`` a breakpoint too (``transport_delay``),
    so the solver lands exactly where the delayed jump comes out: a delayed
    step stays a step and every method keeps its order.
    """

    outputs_of_time = True

    batched = True
    batch_varying = ("initial", "buffer", "delay")
    kernel_functions = {"delay_value": "blocksim.blocks.delay_kernel:delay_value",
                        "delay_push": "blocksim.blocks.delay_kernel:delay_push"}

    parameters = (
        Param("delay", 1.0, "delay tau, s (>= 0)", "number"),
        Param("initial", 0.0, "output for t - tau < t0", "vector"),
        Param("buffer", 1024, "initial history capacity, points (hint)", "int"),
        Param("order", 3, "interpolation order: 1, 3, 5 or 7", "int"),
    )

    def setup(self):
        self.tau = as_positive("delay", self.params["delay"], allow_zero=True)
        self.initial = as_vector("initial", self.params["initial"])
        from .. import limits
        self.capacity = as_int("buffer", self.params["buffer"], minimum=8,
                               maximum=limits.current().max_param_elements)
        self.order = as_int("order", self.params["order"])
        if self.order not in (1, 3, 5, 7):
            raise self.param_error("order", f"must be 1, 3, 5 or 7, got {self.order}")
        self.n_points = self.order + 1
        self._below = self.order // 2   # stencil points below T[k]
        w = self.initial.size if self.initial.size > 1 else None
        self.declare_ports(inputs={"in": w}, outputs={"out": w})
        self.set_feedthrough([("in", "out")] if self.tau == 0 else [])
        self.max_step = self.tau if self.tau > 0 else None
        self.transport_delay = self.tau if self.tau > 0 else None
        # error constant of the interpolant: max |prod (s - i)| on the middle interval
        mid = self.order / 2.0
        self._err_const = float(np.prod([abs(mid - i) for i in range(self.order + 1)]))

    def output_widths(self, in_widths):
        return {"out": self.declared_outputs["out"] or in_widths.get("in")}

    def configure(self, in_widths, out_widths):
        super().configure(in_widths, out_widths)
        w = out_widths["out"]
        if self.initial.size not in (1, w):
            raise DiagramError(f"initial has {self.initial.size} elements, input width is {w}",
                               port="in")

    def breakpoints(self, t0, t_final):
        t = t0 + self.tau
        return (t,) if self.tau > 0 and t0 < t <= t_final else ()

    def start(self, t0):
        if self.tau == 0:
            return None
        w = self.outputs["out"]
        initial = np.broadcast_to(self.initial, (w,)).astype(float)
        return _DelayMemory(self.capacity, (w,), t0 + self.tau, initial)

    def batch_compatible(self, runs):
        # (a zero delay is the identity, with feedthrough: another structure)
        return all((r.tau == 0) == (self.tau == 0) for r in runs)

    def start_batch(self, t0, runs):
        # The runs of a batch share the accepted points: one history of times,
        # the values of every run side by side; runs whose delays differ each look
        # it up at their own t - tau.
        if self.tau == 0:
            return None
        w = self.outputs["out"]
        initial = run_rows(runs, "initial", w)
        work = _DelayMemory(max(r.capacity for r in runs), (len(runs), w), t0 + self.tau,
                            initial)
        taus = np.array([r.tau for r in runs])
        if np.any(taus != self.tau):
            work.taus = taus
            work.switches = [t0 + r.tau for r in runs]    # (as each run alone has it)
            work.t_switch = min(work.switches)
            work.ks = [0] * len(runs)
        return work

    def on_step(self, t, x, u, work):
        if work is None:
            return
        n = work.n
        if n and t <= work.tm[n - 1]:
            # Same time again: the engine shows the left limit, then the value at
            # a breakpoint. A different value is a jump, kept as a second point.
            # (a continuous input differs only by rounding: not a jump)
            if _close(work.v[n - 1], u[0]):
                return
            if work.jumps and work.jumps[-1] == n - 1:
                work.v[n - 1] = u[0]
                return
            work.jumps.append(n)
            work.jump_times.append(float(work.t[n - 1]))
            t = work.t[n - 1]
        if n == work.t.size:
            self._make_room(t, work)
            n = work.n
        work.tm[n] = t
        if work.vm is not None:          # (one run of width 1: Python floats)
            work.vm[n] = u[0].item(0)
        else:
            work.v[n] = u[0]
        work.n = n + 1

    # -- the compiled form (numba back end; see delay_kernel) ------------------------
    def kernel(self, k):
        w = self.outputs["out"]
        if self.tau == 0:           # the identity, with no memory
            if k.what == "output":
                for i in range(w):
                    k.line(f"{k.y('out', i)} = {k.u('in', i)}")
            return k.what in ("output", "step")
        if k.dialect != "numba":
            if k.what != "output":
                return False
            for i in range(w):       # plain Python: the method, memo included
                k.line(f"{k.y('out', i)} = {k.block()}.value_at({k.t}, {k.work()}, {i})")
            return True
        T, V, meta, J, JT = (k.memory(i) for i in range(5))
        tau = k.param(self.tau)
        if k.what == "output":
            t_switch = k.param(k.t0 + self.tau)
            initial = k.param(np.broadcast_to(self.initial, (w,)))
            order = k.param(float(self.order))
            for i in range(w):
                k.line(f"{k.y('out', i)} = {initial[i]} if {k.t} < {t_switch} else "
                       f"delay_value({T}, {V}, {meta}, {J}, {JT}, {k.t}, {tau}, "
                       f"int({order}), {i})")
            return True
        if k.what == "step":
            for i in range(w):
                k.line(f"delay_push({T}, {V}, {meta}, {J}, {JT}, {k.t}, {i}, {k.u('in', i)})")
            return True
        return False

    def kernel_pack(self, work, room):
        """The history as arrays for the kernels, with room for ``room`` more points."""
        if work is None:
            return ()
        while work.n + room + 1 > work.t.size:
            self._make_room(float(work.t[work.n - 1]) if work.n else 0.0, work)
        work.meta[0] = work.n
        work.meta[1] = work.extrapolations
        work.meta[2] = work.k
        nj = len(work.jumps)
        work.meta[3] = nj
        # (the same arrays from call to call while they have room: a caller's frame of
        # their addresses stays valid)
        if work.J is None or work.J.size < nj + room + 1:
            work.J = np.zeros(nj + room + 1, dtype=np.int64)
            work.JT = np.zeros(nj + room + 1)
        work.J[:nj] = work.jumps
        work.JT[:nj] = work.jump_times
        return (work.t, work.v, work.meta, work.J, work.JT)

    def kernel_unpack(self, work, arrays):
        """Take back what the kernels changed (points, extrapolations, jumps)."""
        if work is not None:
            work.n = int(work.meta[0])
            work.extrapolations = int(work.meta[1])
            work.k = int(work.meta[2])
            nj = int(work.meta[3])
            if nj != len(work.jumps):
                work.jumps = arrays[3][:nj].tolist()
                work.jump_times = arrays[4][:nj].tolist()

    def max_step_after(self, t, work, rtol, atol):
        """Step bound that keeps the interpolation error of the history within tolerance.

        The error of the degree-``order`` interpolant over points spaced ``h``
        is about ``C h^(order+1) |D|``, where ``D`` is the divided difference
        of order ``order + 1`` of the newest points and ``C`` the maximum of
        the node polynomial on a middle interval (9/16 for cubic). The bound
        asks for ``0.9 (tol / (C |D|))^(1/(order+1))`` with
        ``tol = atol + rtol max|u|``, grows at most 2x per step, and is
        ``tau / 64`` until there are enough points to estimate ``D``.
        """
        if work is None:
            return math.inf
        tau = self.tau if work.taus is None else float(work.taus.min())
        m = self.order + 2
        n = work.n
        if n < 2:
            return tau / 64.0
        h_last = float(work.t[n - 1] - work.t[n - 2])
        if n < m:
            return tau / 64.0
        if work.jumps and work.jumps[-1] > n - m:
            return tau / 64.0       # just after a jump: start afresh
        ts = work.t[n - m:n]
        dd = np.array(work.v[n - m:n], dtype=float)
        trail = (1,) * (dd.ndim - 1)
        for k in range(1, m):
            dd[:m - k] = (dd[1:m - k + 1] - dd[:m - k]) / (ts[k:] - ts[:m - k]).reshape(
                (-1,) + trail)
        d = float(np.max(np.abs(dd[0])))
        tol = atol + rtol * float(np.max(np.abs(work.v[n - m:n])))
        if d == 0.0 or not math.isfinite(d):
            return max(2.0 * h_last, tau / 64.0)
        h = 0.9 * (tol / (self._err_const * d)) ** (1.0 / (self.order + 1))
        return min(h, max(2.0 * h_last, tau / 64.0))

    def _make_room(self, t, work):
        """Drop points no future query can reach, else double the capacity."""
        n = work.n
        T = work.t
        # Future queries are >= t - tau (the longest of a batch's); the stencil reaches
        # `_below` points lower.
        tau = self.tau if work.taus is None else float(work.taus.max())
        keep = max(0, int(np.searchsorted(T[:n], t - tau, side="right"))
                   - self._below - 2)
        if keep > 0 and keep >= n // 2:      # (dropping nothing would not make room)
            m = n - keep
            T[:m] = T[keep:n]
            work.v[:m] = work.v[keep:n]
            work.n = m
            work.k = max(0, work.k - keep)
            if work.ks is not None:
                work.ks = [max(0, k - keep) for k in work.ks]
            work.j0 = -1
            kept = [(i - keep, tj) for i, tj in zip(work.jumps, work.jump_times) if i - keep > 0]
            work.jumps = [i for i, _ in kept]
            work.jump_times = [tj for _, tj in kept]
        else:
            cap = 2 * T.size
            t_new = np.empty(cap)
            v_new = np.empty((cap,) + work.v.shape[1:])
            t_new[:n] = T[:n]
            v_new[:n] = work.v[:n]
            work.store(t_new, v_new)

    def run_notes(self, work):
        # (not how many: the compiled kernel counts every query, the methods each
        # distinct one)
        if not getattr(work, "extrapolations", 0):
            return []
        tau = self.tau if work.taus is None else float(work.taus.min())   # (a batch's least)
        return [f"the delayed value was extrapolated past the newest accepted point (a "
                f"fixed step longer than the delay {tau:g} s): first order in the "
                "step there; choose dt <= the delay"]

    def value_at(self, t, work, i):
        """Element ``i`` of the output at ``t`` (a float; what :meth:`output` writes)."""
        if t < work.t_switch:
            return float(work.initial[i])
        key = (t, work.n, len(work.jumps))
        if key != work.memo_key:
            where = self._stencil(t, work)
            v = self._scalar_value(where, work) if work.vm is not None else None
            if v is None:
                out = np.empty(work.initial.size)
                self._array_value(where, out, work)
                v = out.item(0) if out.size == 1 else out
            work.memo_key = key
            work.memo = v
        m = work.memo
        return m if type(m) is float else float(m[i])   # (width 1: a float)

    def output(self, t, x, u, y, work):
        if work is None:
            y[0][:] = u[0]
            return
        if t < work.t_switch:
            y[0][:] = work.initial
            return
        key = (t, work.n, len(work.jumps))
        out = y[0]
        if key == work.memo_key:             # the same query of the same history
            if out.size == 1:
                out.flat[0] = work.memo
            else:
                np.copyto(out, work.memo)
            return
        if work.taus is None:
            self._lookup(t, out, work)
        else:
            self._lookup_each_run(t, out, work)
        work.memo_key = key
        work.memo = out.item(0) if out.size == 1 else out.copy()

    def _lookup(self, t, out, work):
        """The history at ``t - tau`` into ``out`` (see the class notes)."""
        self._array_value(self._stencil(t, work), out, work)

    def _lookup_each_run(self, t, out, work):
        """A batch whose runs have delays of their own: row ``m`` of ``out`` is run
        ``m``'s history at ``t - tau_m`` (its initial output before ``t0 + tau_m``), each
        run with its own lookup cursor."""
        for m, tau in enumerate(work.taus.tolist()):
            if t < work.switches[m]:
                out[m] = work.initial[m]
                continue
            work.k = work.ks[m]
            where = self._stencil(t, work, tau)
            work.ks[m] = work.k
            self._array_value(where, out[m], work, m)

    def _scalar_lookup(self, t, work):
        """:meth:`_lookup` of a width-1 history in Python floats (the same
        arithmetic), or None where it takes the array path (a barycentric stencil)."""
        return self._scalar_value(self._stencil(t, work), work)

    def _stencil(self, t, work, tau=None):
        """Where the history at ``t - tau`` comes from, found once for both
        evaluations (:meth:`_array_value`, :meth:`_scalar_value`):

        ``("at", j)``: the point ``V[j]``; ``("line", a, j1, j0)``: ``V[j1] a +
        (1 - a) V[j0]``; ``("cubic", j0, (w0, w1, w2, w3))``: Lagrange weights of
        ``V[j0:j0+4]``; ``("bary", j0, m, q)``: the barycentric formula over
        ``T[j0:j0+m]`` at ``q``. Moves the lookup's cursor ``work.k`` and counts
        an extrapolation past the newest point. ``tau``: a run's own delay in a batch
        (default the block's)."""
        tau = self.tau if tau is None else tau
        n = work.n
        at = work.tm                    # Python floats: cheaper than numpy scalars
        q = float(t) - tau
        if work.jumps:
            jt = work.jump_times
            i = bisect_right(jt, q)
            snap = 1e-12 * max(1.0, abs(q))
            for c in (i - 1, i):
                if 0 <= c < len(jt) and abs(jt[c] - q) <= snap:
                    # At a jump: its side follows t against the replay time t_jump + tau
                    # (the breakpoint the driver landed on), not the rounded q.
                    j = work.jumps[c]
                    return ("at", j if t >= jt[c] + tau else j - 1)
        last = n - 1
        t_last = at[last]
        if q >= t_last:
            if n == 1 or q - t_last <= 1e-9 * (t_last - at[last - 1]):
                return ("at", last)
            work.extrapolations += 1      # only a fixed step dt > tau gets here
            if t_last <= at[last - 1]:    # past a jump at the newest point: held
                return ("at", last)
            return ("line", (q - at[last - 1]) / (t_last - at[last - 1]), last, last - 1)
        if q <= at[0]:
            return ("at", 0)
        # Find k with T[k] <= q < T[k+1], walking from the last interval.
        k = work.k if work.k < last else last - 1
        steps = 0
        while at[k] > q:
            k -= 1
            steps += 1
            if steps > 8:
                k = bisect_right(at, q, 0, n) - 1
                break
        while at[k + 1] <= q:
            k += 1
            steps += 1
            if steps > 8:
                k = bisect_right(at, q, 0, n) - 1
                break
        work.k = k
        tk = at[k]
        h = at[k + 1] - tk
        s = q - tk
        if s <= 1e-9 * h:
            return ("at", k)
        if h - s <= 1e-9 * h:
            return ("at", k + 1)
        # The stencil stays on one side of every jump of the input.
        lo, hi = 0, n
        for i in work.jumps:
            if i <= k:
                lo = i
            else:
                hi = i
                break
        m = self.n_points if self.n_points < hi - lo else hi - lo
        if m == 1:
            return ("at", k)
        j0 = k - self._below if k - self._below > lo else lo
        if j0 > hi - m:
            j0 = hi - m
        if m == 2:
            return ("line", s / h, k + 1, k)
        if m == 4:
            # Cubic (the default): Lagrange weights in scalar arithmetic.
            a, b, c, e = at[j0], at[j0 + 1], at[j0 + 2], at[j0 + 3]
            qa, qb, qc, qe = q - a, q - b, q - c, q - e
            return ("cubic", j0, (qb * qc * qe / ((a - b) * (a - c) * (a - e)),
                                  qa * qc * qe / ((b - a) * (b - c) * (b - e)),
                                  qa * qb * qe / ((c - a) * (c - b) * (c - e)),
                                  qa * qb * qc / ((e - a) * (e - b) * (e - c))))
        return ("bary", j0, m, q)

    @staticmethod
    def _scalar_value(where, work):
        """The value :meth:`_stencil` found, in Python floats (width 1), or None for a
        barycentric stencil (:meth:`_array_value` computes it)."""
        val = work.vm
        kind = where[0]
        if kind == "at":
            return val[where[1]]
        if kind == "line":
            _, a, j1, j0 = where
            return val[j1] * a + (1.0 - a) * val[j0]
        if kind == "cubic":
            _, j0, (w0, w1, w2, w3) = where
            return w0 * val[j0] + w1 * val[j0 + 1] + w2 * val[j0 + 2] \
                + w3 * val[j0 + 3]
        return None

    @staticmethod
    def _array_value(where, out, work, run=None):
        """The value :meth:`_stencil` found, into ``out`` (any width; ``run``: of that run
        of a batch only)."""
        T, V = work.t, (work.v if run is None else work.v[:, run])
        kind = where[0]
        if kind == "at":
            out[:] = V[where[1]]
        elif kind == "line":
            _, a, j1, j0 = where
            np.multiply(V[j1], a, out=out)
            out += (1.0 - a) * V[j0]
        elif kind == "cubic":
            _, j0, (w0, w1, w2, w3) = where
            if V.ndim == 2 and V.shape[1] == 1:
                v0, v1, v2, v3 = V[j0:j0 + 4, 0].tolist()
                out[0] = w0 * v0 + w1 * v1 + w2 * v2 + w3 * v3
            else:
                np.multiply(V[j0], w0, out=out)
                out += w1 * V[j0 + 1]
                out += w2 * V[j0 + 2]
                out += w3 * V[j0 + 3]
        else:
            _, j0, m, q = where
            if work.j0 != j0 or work.bw.size != m:
                # Barycentric weights of the stencil T[j0:j0+m], cached per stencil.
                ts = T[j0:j0 + m]
                diff = ts[:, None] - ts[None, :]
                np.fill_diagonal(diff, 1.0)
                work.bw = 1.0 / diff.prod(axis=1)
                work.j0 = j0
            # Barycentric formula of the second kind: constants are reproduced exactly.
            d = q - T[j0:j0 + m]
            wts = work.bw / d
            if V.ndim == 2:
                np.dot(wts, V[j0:j0 + m], out=out)
            else:
                out[:] = np.tensordot(wts, V[j0:j0 + m], axes=1)
            out /= wts.sum()
