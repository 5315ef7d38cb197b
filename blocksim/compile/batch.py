"""One plan, ``M`` runs at once: the batch axis of the run-time context.

An ensemble loads the diagram once per run (each run its own parameters);
runs whose structure matches a compiled plan (same blocks, widths, states,
sample times, fused set) share that plan and run as one batch:

- the buffer holds every run: the states of all runs ``X`` of shape
  ``(M, n_states)`` (flat, so the solvers integrate one vector of
  ``M * n_states``), then the signals ``S`` of shape ``(M, n_signals)``;
- a fused linear operation is one matrix product over the batch when its
  matrix is the same in every run; where a parameter changes a few entries,
  that product with them zeroed plus one per-run update per entry; where it
  changes many, a batched product (``(M, rows, cols)``);
- a block with a batched form (``Block.batched``) is called once for all
  runs; any other block, or one whose runs differ in a parameter outside its
  ``batch_varying``, is called once per run on row views (:class:`LoopedBlock`).

The batch shares one step sequence: every breakpoint, sample hit and located
zero crossing of any run is a step boundary of all runs.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import BlocksimError, NonFiniteError, OptionError
from ..model import PortRef
from .plan import structure_key
from .runtime import Context

__all__ = ["BatchContext", "LoopedBlock", "RunLabel", "configure_like", "same_params"]


class RunLabel(str):
    """The name of a block in one run of a batch: ``"sat (run 3)"``.

    Owners of witnesses, events and resets in a batch; ``block`` and
    ``run`` give the parts.
    """

    def __new__(cls, block, run):
        label = super().__new__(cls, f"{block} (run {run})")
        label.block, label.run = block, int(run)
        return label


# -- runs of one plan ------------------------------------------------------------------
def configure_like(plan, diagram):
    """Configure the blocks of ``diagram`` with the port widths of ``plan``.

    ``diagram`` is another run of the same file (other parameter values).
    Returns ``None`` when it fits the plan, else a short reason why it
    needs its own plan (its wiring, a width, a number of states, a sample
    time or the fused form differs). A diagram refused after its blocks
    were configured (``structure_key`` differs) must be loaded again before
    it is compiled on its own.
    """
    if set(diagram.blocks) != set(plan.diagram.blocks):
        return "the blocks differ"
    try:
        drivers = diagram.validate()
    except BlocksimError:      # the run's own compile reports it properly
        return "the wiring differs"
    if drivers != plan.drivers:
        return "the wiring differs"
    widths = plan.widths
    todo = []
    for name in sorted(diagram.blocks):
        b, b0 = diagram.blocks[name], plan.diagram.blocks[name]
        if type(b) is not type(b0) or list(b.inputs) != list(b0.inputs) \
                or list(b.outputs) != list(b0.outputs):
            return f"block {name!r} differs"
        ins = {p: widths[drivers[PortRef(name, p)]] for p in b.inputs}
        outs = {p: widths[PortRef(name, p)] for p in b.outputs}
        for p, w in b.expected_input_widths().items():
            if w is not None and w != ins[p]:
                return f"the width of {name}.{p} differs"
        for p, w in b.output_widths(ins).items():
            if w is not None and w != outs[p]:
                return f"the width of {name}.{p} differs"
        todo.append((b, ins, outs))
    for b, ins, outs in todo:
        b.configure(ins, outs)
    for name in sorted(diagram.blocks):
        if structure_key(diagram.blocks[name]) != structure_key(plan.diagram.blocks[name]):
            return f"block {name!r} differs in its states, sample time or form"
    return None


def same_params(a, b, skip=()):
    """Whether parameter dicts ``a`` and ``b`` are equal, ignoring the keys in ``skip``.

    Values are compared by value all the way down (dicts, lists, arrays
    element by element); callables only by identity.
    """
    if a.keys() != b.keys():
        return False
    return all(_same(a[k], b[k]) for k in a if k not in skip)


def _same(va, vb):
    if va is vb:
        return True
    if isinstance(va, dict) or isinstance(vb, dict):
        return (isinstance(va, dict) and isinstance(vb, dict) and va.keys() == vb.keys()
                and all(_same(va[k], vb[k]) for k in va))
    if isinstance(va, (str, bytes)) or isinstance(vb, (str, bytes)):
        return type(va) is type(vb) and va == vb
    if callable(va) or callable(vb):
        return False
    if isinstance(va, (list, tuple)) or isinstance(vb, (list, tuple)):
        try:
            xa, xb = np.asarray(va, dtype=float), np.asarray(vb, dtype=float)
        except (TypeError, ValueError):      # ragged or not numbers: element by element
            return (isinstance(va, (list, tuple)) and isinstance(vb, (list, tuple))
                    and len(va) == len(vb) and all(_same(x, y) for x, y in zip(va, vb)))
        return xa.shape == xb.shape and np.array_equal(xa, xb, equal_nan=True)
    try:
        xa, xb = np.asarray(va), np.asarray(vb)
    except Exception:       # noqa: BLE001 - an exotic value: never shared
        return False
    if xa.dtype == object or xb.dtype == object:
        return False
    return xa.shape == xb.shape and bool(np.array_equal(xa, xb))


# -- blocks called run by run ----------------------------------------------------------
class LoopedBlock:
    """``M`` instances of one block presented as one batched block.

    Every runtime call is made once per run, on the rows of the batch views
    (a block without a batched form, or runs that differ in a parameter).
    Attributes other than the runtime methods are those of ``runs[0]``.
    """

    def __init__(self, runs):
        self.runs = list(runs)
        self.reset_runs = []
        self._rows = {}

    def __getattr__(self, name):
        return getattr(self.runs[0], name)

    def has_hook(self, name):
        return self.runs[0].has_hook(name)

    def start(self, t0):
        return [b.start(t0) for b in self.runs]

    def run_notes(self, works):
        """The notes of the runs (``works``: theirs, in run order), each once."""
        notes = []
        for b, work in zip(self.runs, works):
            notes += [n for n in b.run_notes(work) if n not in notes]
        return notes

    def _r(self, arr):
        """The rows of a batch view (cached: the context passes the same arrays)."""
        key = id(arr)
        rows = self._rows.get(key)
        if rows is None:
            rows = self._rows[key] = (arr, [arr[m] for m in range(arr.shape[0])])
        return rows[1]

    def _ru(self, u):
        key = ("u",) + tuple(id(a) for a in u)
        rows = self._rows.get(key)
        if rows is None:
            per = [self._r(a) for a in u]
            rows = self._rows[key] = (u, [tuple(p[m] for p in per) for m in range(len(self.runs))])
        return rows[1]

    def output(self, t, x, u, y, work):
        for b, xm, um, ym, wm in zip(self.runs, self._r(x), self._ru(u), self._ru(y), work):
            b.output(t, xm, um, ym, wm)

    def output_unlocked(self, t, x, u, y, work):
        for b, xm, um, ym, wm in zip(self.runs, self._r(x), self._ru(u), self._ru(y), work):
            b.output_unlocked(t, xm, um, ym, wm)

    def derivative(self, t, x, u, dx, work):
        for b, xm, um, dm, wm in zip(self.runs, self._r(x), self._ru(u), self._r(dx), work):
            b.derivative(t, xm, um, dm, wm)

    def on_sample(self, t, tick, u, work):
        for b, um, wm in zip(self.runs, self._ru(u), work):
            b.on_sample(t, tick, um, wm)

    def on_update(self, t, tick, u, work):
        for b, um, wm in zip(self.runs, self._ru(u), work):
            b.on_update(t, tick, um, wm)

    def on_step(self, t, x, u, work):
        for b, xm, um, wm in zip(self.runs, self._r(x), self._ru(u), work):
            b.on_step(t, xm, um, wm)

    def witness(self, t, x, u, work, w):
        for b, xm, um, wm, ww in zip(self.runs, self._r(x), self._ru(u), work, self._r(w)):
            b.witness(t, xm, um, wm, ww)

    def update_mode(self, t, x, u, work):
        out, self.reset_runs = False, []
        for m, (b, xm, um, wm) in enumerate(zip(self.runs, self._r(x), self._ru(u), work)):
            r = b.update_mode(t, xm, um, wm)
            if r == "reset":
                self.reset_runs.append(m)
                out = "reset"
            elif r and out is False:
                out = True
        return out

    def max_step_after(self, t, work, rtol, atol):
        return min((b.max_step_after(t, wm, rtol, atol) for b, wm in zip(self.runs, work)),
                   default=math.inf)


# -- the context -----------------------------------------------------------------------
class BatchContext(Context):
    """Run-time state of ``M`` runs of one plan (see the module docstring).

    Parameters
    ----------
    plan : Plan
        Compiled from the first run's diagram.
    t0 : float
        Start time, s.
    diagrams : list of Diagram
        The ``M`` runs, each configured for ``plan`` (:func:`configure_like`;
        ``diagrams[0]`` is ``plan.diagram``).
    zero_crossings : bool
    logged : list of (str, PortRef), optional
        The signals logged (default ``plan.logged``).

    Attributes
    ----------
    n_runs : int
    X, S : ndarray, shapes (M, n_states), (M, n_signals)
        Views of the buffer: the states and signals of every run.
    looped : list of str
        The blocks called run by run.
    """

    def __init__(self, plan, t0, diagrams, zero_crossings=True, logged=None):
        if plan.loops:
            raise OptionError("algebraic loops solved at run time are not batched: simulate "
                              "the runs one by one", param="algebraic_loops")
        self.plan = plan
        self.logged = plan.logged if logged is None else logged
        self.t0 = float(t0)
        self.n_runs = len(diagrams)
        self.diagrams = diagrams
        self.blocks, self.looped = {}, []
        works = {}
        for name in plan.called:
            runs = [d.blocks[name] for d in diagrams]
            b0 = runs[0]
            shared = all(same_params(r.params, b0.params, b0.batch_varying) for r in runs[1:])
            if b0.batched and shared and b0.batch_compatible(runs):
                self.blocks[name] = b0
                works[name] = b0.start_batch(self.t0, runs)
            else:
                self.blocks[name] = LoopedBlock(runs)
                works[name] = self.blocks[name].start(self.t0)
                self.looped.append(name)
        self._linear = _LinearOps(plan, diagrams)
        self._allocate()
        self.works = works
        self._build(zero_crossings)

    def _allocate(self):
        plan, m = self.plan, self.n_runs
        ns, nsig = plan.n_states, plan.n_signals
        self.buf = np.zeros(m * (ns + nsig))
        self.x = self.buf[:m * ns]
        self.X = self.x.reshape(m, ns)
        self.S = self.s = self.buf[m * ns:].reshape(m, nsig)
        self.dx = np.zeros(m * ns)
        self.DX = self._dx_rows = self.dx.reshape(m, ns)
        for k, d in enumerate(self.diagrams):
            for name, sl in plan.state_slices.items():
                self.X[k, sl] = np.asarray(d.blocks[name].x0, dtype=float).reshape(-1)
        self._views = {}
        for name in plan.called:
            b = self.blocks[name]
            sx = plan.state_slices[name]
            u = tuple(self.S[:, plan.signal_slices[plan.drivers[PortRef(name, p)]]]
                      for p in b.inputs)
            y = tuple(self.S[:, plan.signal_slices[PortRef(name, p)]] for p in b.outputs)
            self._views[name] = (self.X[:, sx], u, y, self.DX[:, sx])

    def _bind(self, op, out):
        return self._linear.bind(op, self.X, self.S, out)

    def _witness_array(self, n):
        W = np.zeros((self.n_runs, n))
        self.W = W
        return W.reshape(-1), {name: W[:, sl] for name, sl in self.witness_slices.items()}

    def _own_witnesses(self, name, sl, directions, exact=None):
        nw = self.W.shape[1]
        for m in range(self.n_runs):
            s = slice(m * nw + sl.start, m * nw + sl.stop)
            label = RunLabel(name, m)
            for k in range(s.start, s.stop):
                self.witness_owner[k] = label
            if directions is not None:
                self.witness_directions[s] = directions
            if exact is not None:
                self.witness_exact[s] = exact

    def _note_reset(self, name):
        # (the runs reset: a looped block's, or those a batched block's work names)
        b = self.blocks[name]
        if isinstance(b, LoopedBlock):
            runs = b.reset_runs
        else:
            runs = getattr(self.works[name], "reset_runs", None)
            runs = range(self.n_runs) if runs is None else runs
        self.resets.update(RunLabel(name, m) for m in runs)

    def _mode(self, block, name, t):
        r = super()._mode(block, name, t)
        if isinstance(r, np.ndarray):
            return bool(r.any())
        return r

    # -- the driver's questions, answered for the batch ---------------------------------
    def breakpoint_sources(self, t0, t_final):
        out = set()
        for d in self.diagrams:
            out.update(self.plan.breakpoint_sources(t0, t_final, diagram=d, counted=len(out)))
        return sorted(out)

    def steps_split(self, events, t0, t_final):
        """Whether the runs' own step boundaries differ, so that a fixed-step batch
        split some runs' steps at others' (see the module docstring): their
        breakpoints, their delays (replays at ``t + tau``) or the times of their
        located ``events`` (``(t, owner, kind)``, owners :class:`RunLabel`).

        Parameters
        ----------
        events : list of tuple
            The batch run's events.
        t0, t_final : float
            The run's interval, s.

        Returns
        -------
        bool
        """
        if self.n_runs < 2:
            return False
        own = {tuple(t for t, _ in self.plan.breakpoint_sources(t0, t_final, diagram=d))
               for d in self.diagrams}
        if len(own) > 1:
            return True
        for entries in self.delay_reach.values():
            taus = {}
            for delay, tau in entries:
                taus.setdefault(delay, set()).add(tau)
            if any(len(v) > 1 for v in taus.values()):
                return True
        times = [[] for _ in range(self.n_runs)]
        for t, owner, kind in events:
            run = getattr(owner, "run", None)
            if kind != "unlocated" and run is not None:
                times[run].append(t)
        return len({tuple(v) for v in times}) > 1

    @property
    def delay_reach(self):
        reach = {}
        for b, entries in self.plan.delay_reach.items():
            taus = set()
            for delay, _ in entries:
                for d in self.diagrams:
                    taus.add((delay, float(d.blocks[delay].transport_delay)))
            reach[b] = sorted(taus)
        return reach

    @property
    def max_step(self):
        steps = [d.blocks[n].max_step for d in self.diagrams for n in d.blocks
                 if d.blocks[n].max_step]
        return min(steps) if steps else None

    def log_index(self, log_states):
        plan, m = self.plan, self.n_runs
        ns, nsig = plan.n_states, plan.n_signals
        sig = [i for _, ref in self.logged
               for i in range(plan.signal_slices[ref].start, plan.signal_slices[ref].stop)]
        index = []
        for k in range(m):
            index += [m * ns + k * nsig + i for i in sig]
            if log_states:
                index += [k * ns + j for j in range(ns)]
        return index

    def check_finite(self, t):
        """Raise :class:`NonFiniteError` naming the block and port of a NaN/Inf.

        The error's ``run`` attribute is the index in the batch of the first
        run with a non-finite value.
        """
        if math.isfinite(self._sum(self.buf)) or np.isfinite(self.buf).all():
            return
        plan = self.plan
        bad_runs = np.flatnonzero(~(np.isfinite(self.X).all(axis=1)
                                    & np.isfinite(self.S).all(axis=1)))
        m = int(bad_runs[0])
        for st in plan.stages:
            for ref in st.ports:
                vals = self.S[m, plan.signal_slices[ref]]
                if not np.isfinite(vals).all():
                    err = NonFiniteError(f"non-finite value {vals[~np.isfinite(vals)][0]} "
                                         f"at t = {t:.10g}", block=ref.block, port=ref.port,
                                         time=t)
                    err.run = m
                    raise err
        for name, sl in plan.state_slices.items():
            vals = self.X[m, sl]
            if not np.isfinite(vals).all():
                err = NonFiniteError(f"non-finite state at t = {t:.10g}",
                                     block=name, port="state", time=t)
                err.run = m
                raise err


#: Plans with at most this many buffer entries per run multiply whole rows.
FULL_WIDTH = 64
#: Most matrix entries that may differ between runs before a fused operation
#: becomes one batched product (else: a shared product and one update per entry).
PER_RUN_ENTRIES = 16


class _LinearOps:
    """The fused operations of a batch: shared matrices, or one per run."""

    def __init__(self, plan, diagrams):
        self.plan = plan
        self.ns = plan.n_states
        self.per_run = {}          # id(op) -> list of the runs' ops (only where they differ)
        if len(diagrams) == 1 or not plan.fused:
            return
        base = [plan.deriv_op] + [plan.batch_ops[i][0] for i in sorted(plan.batch_ops)]
        runs = [base]
        for d in diagrams[1:]:
            deriv, batch = plan.linear_ops_for(d)
            runs.append([deriv] + [batch[i][0] for i in sorted(batch)])
        for j, op0 in enumerate(base):
            full0 = _full(op0)
            ops = [r[j] for r in runs]
            if any(not np.array_equal(_full(op), full0) for op in ops[1:]):
                self.per_run[id(op0)] = ops

    def bind(self, op, X, S, out):
        """``out[m] = op_m @ [X[m] | S[m]]`` for every run ``m``, no allocation per call."""
        ops = self.per_run.get(id(op))
        if ops is None:
            return self._shared(_full(op), X, S, out)
        stack = np.stack([_full(o) for o in ops])            # (M, rows, n_buf)
        varies = np.any(stack != stack[0], axis=0)
        rows, cols = np.nonzero(varies)
        if rows.size > PER_RUN_ENTRIES:
            return self._stacked(stack, X, S, out)
        # Few entries differ (a parameter in a few places of A, B, C or D): one
        # product with them zeroed, then each entry's per-run value times its column.
        base = stack[0].copy()
        base[rows, cols] = 0.0
        shared = self._shared(base, X, S, out)
        ns = self.ns
        entries = [(np.ascontiguousarray(stack[:, i, j]),
                    X[:, j] if j < ns else S[:, j - ns], out[:, i])
                   for i, j in zip(rows.tolist(), cols.tolist())]
        tmp = np.empty(X.shape[0])
        multiply, add = np.multiply, np.add

        def apply(*a):
            shared()
            for coef, src, dst in entries:
                multiply(coef, src, out=tmp)
                add(dst, tmp, out=dst)
        return apply

    def _shared(self, full, X, S, out):
        """``out = [X | S] @ full.T``: one matrix for every run."""
        ns = self.ns
        if not full.any():
            return lambda *a: out.fill(0.0)
        ax = np.ascontiguousarray(full[:, :ns].T)
        as_ = np.ascontiguousarray(full[:, ns:].T)
        xcols = np.flatnonzero(ax.any(axis=1))
        scols = np.flatnonzero(as_.any(axis=1))
        x0, x1 = (int(xcols[0]), int(xcols[-1]) + 1) if xcols.size else (0, 0)
        s0, s1 = (int(scols[0]), int(scols[-1]) + 1) if scols.size else (0, 0)
        if full.shape[1] <= FULL_WIDTH:
            # small plans: whole contiguous rows (one BLAS call each), zeros unused
            x0, x1, s0, s1 = (0, ns, 0, S.shape[1]) if xcols.size and scols.size else \
                (x0, x1, s0, s1)
        ax, as_ = ax[x0:x1], as_[s0:s1]
        xv, sv = X[:, x0:x1], S[:, s0:s1]
        tmp = np.empty(out.shape)
        tmp2 = np.empty(out.shape)
        matmul, add = np.matmul, np.add
        if x1 > x0 and s1 > s0:
            def apply(*a):
                matmul(xv, ax, out=tmp2)
                matmul(sv, as_, out=tmp)
                add(tmp2, tmp, out=out)
        elif x1 > x0:
            def apply(*a):
                matmul(xv, ax, out=out)
        else:
            def apply(*a):
                matmul(sv, as_, out=out)
        return apply

    def _stacked(self, stack, X, S, out):
        """``out[m] = stack[m] @ [X[m] | S[m]]``: a batched product over the used columns."""
        ns = self.ns
        used = np.flatnonzero(np.any(stack != 0, axis=(0, 1)))
        xc, sc = used[used < ns], used[used >= ns] - ns
        x0, x1 = (int(xc[0]), int(xc[-1]) + 1) if xc.size else (0, 0)
        s0, s1 = (int(sc[0]), int(sc[-1]) + 1) if sc.size else (0, 0)
        ax = np.ascontiguousarray(stack[:, :, x0:x1])
        as_ = np.ascontiguousarray(stack[:, :, ns + s0:ns + s1])
        out3 = out[:, :, None]
        tmp = np.empty(out3.shape)
        xv, sv = X[:, x0:x1, None], S[:, s0:s1, None]
        matmul, add = np.matmul, np.add

        def apply(*a):
            matmul(ax, xv, out=out3)
            matmul(as_, sv, out=tmp)
            add(out3, tmp, out=out3)
        return apply


def _full(op):
    """The dense ``(rows, n_buf)`` matrix of a :class:`LinearOp`."""
    full = np.zeros(op.shape)
    if op.dense is not None:
        full[:, op.c0:op.c1] = op.dense
    elif op.csr is not None:
        full[:] = op.csr.toarray()
    return full
