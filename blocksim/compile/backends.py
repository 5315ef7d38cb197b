"""Back ends: who evaluates a plan's hot passes.

``interpreted``
    The reference: :class:`~blocksim.compile.runtime.Context` calls every
    block's methods and applies the fused products with numpy.
``python``
    The plan's generated module (:mod:`.codegen`), plain Python: one
    function per pass over scalar locals; blocks without a kernel are called
    through their methods from the generated code.
``numba``
    The same module jitted by numba (optional extra ``pip install
    'blocksim[fast]'``), cached on disk keyed by the source, which depends
    only on the plan's structure: a second run of the same diagram, or of
    the same diagram with other parameter values, does not compile again.
``auto``
    numba when it is installed, every block has a kernel and either the plan's
    module is in the cache already or the run is long enough to pay for
    compiling (:data:`NUMBA_MIN_STEPS` expected steps; a cached plan from
    :data:`NUMBA_CACHED_MIN_STEPS`); else python when the plan can be generated
    and the run is long enough (:data:`PYTHON_MIN_STEPS`); else interpreted. Expected steps are
    ``span / dt`` (fixed step) or ``span / max_step`` (adaptive, when given).

Every back end computes the same numbers (to round-off, 1e-12) through the
same driver; only the passes differ.
"""

from __future__ import annotations

import hashlib
import math
import os
import sys
import weakref

import numpy as np

from ..errors import OptionError
from .codegen import FRAME_HEAD, FRAME_STORE, Unsupported, generate, parameter_globals
from .compile_lock import compile_once
from .runtime import Context

__all__ = ["BACKENDS", "GeneratedContext", "check_backend", "choose", "new_context", "report",
           "numba_available", "is_cached", "cache_dir", "numba_index_dir", "NUMBA_MIN_STEPS",
           "NUMBA_CACHED_MIN_STEPS", "PYTHON_MIN_STEPS"]

BACKENDS = ("auto", "interpreted", "python", "numba")

NUMBA_MIN_STEPS = 200000
"""``auto`` compiles with numba for runs of at least this many expected solver steps
(a compilation takes seconds); shorter runs use numba only when the plan's module is
already in the cache."""

NUMBA_CACHED_MIN_STEPS = 30000
"""``auto`` uses a plan numba has compiled already for runs of at least this many
expected steps (loading numba and its cache takes about a second in a new process)."""

PY_LOCATE_CROSSINGS = 64
"""A numba run locates its first crossings with the python module's ``locate``
(compiling numba's takes seconds; it serves from this many crossings on, or from the
first once this process has it compiled, e.g. for the next run of an ensemble)."""

PYTHON_MIN_STEPS = 1000
"""``auto`` picks the python back end for runs of at least this many expected steps
(generating the module costs about as much as a few hundred interpreted steps)."""

_PIP_FAST = "pip install 'blocksim[fast]'  (or: pip install numba)"


def numba_available():
    """Whether numba imports (without importing it when it is absent)."""
    import importlib.util
    return importlib.util.find_spec("numba") is not None


def cache_dir():
    """Directory of the numba modules: ``$BLOCKSIM_CACHE`` or ``~/.cache/blocksim``."""
    root = os.environ.get("BLOCKSIM_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "blocksim")
    return os.path.join(root, "kernels")


def check_backend(name):
    """Raise :class:`OptionError` unless ``name`` is a back end."""
    if name not in BACKENDS:
        from ..errors import did_you_mean
        raise OptionError(f"unknown backend {name!r} (choose from {', '.join(BACKENDS)})"
                          + did_you_mean(str(name), BACKENDS), param="backend")
    return name


def choose(requested, expected_steps):
    """The dialects to try for ``requested``, in order (``[]``: interpreted).

    ``"numba?"`` is numba only if the plan's module is in the cache already.

    Raises
    ------
    OptionError
        ``numba`` requested and numba is not installed (the message names the
        pip command).
    """
    check_backend(requested)
    if requested == "interpreted":
        return []
    if requested == "python":
        return ["python"]
    if requested == "numba":
        if not numba_available():
            raise OptionError(f"backend 'numba' needs numba: {_PIP_FAST}", param="backend")
        return ["numba"]
    if expected_steps < PYTHON_MIN_STEPS:
        return []
    if numba_available() and expected_steps >= NUMBA_CACHED_MIN_STEPS:
        return ["numba?" if expected_steps < NUMBA_MIN_STEPS else "numba", "python"]
    return ["python"]


class GeneratedContext(Context):
    """A :class:`Context` whose hot passes are the plan's generated module.

    Everything else (sample hits, mode updates, step hooks, events, blame of
    a failing block) is the interpreted context's, on the same buffers.

    Attributes
    ----------
    backend : {"python", "numba"}
    fallbacks : dict of str to str
        Blocks called through their Python methods, and why.
    """

    #: RHS evaluations of one fixed step after its first stage, by method.
    _STAGES = {"euler": 0, "heun": 1, "rk4": 3}

    def __init__(self, plan, t0, zero_crossings=True, dialect="python", method=None):
        cached_only = dialect == "numba?"
        dialect = dialect.rstrip("?")
        super().__init__(plan, t0, zero_crossings=zero_crossings)
        src = _generated(plan, self, dialect, zero_crossings, method)
        if cached_only and not is_cached(src):
            raise Unsupported("numba has not compiled this plan yet and the run is short "
                              f"(compiling pays from about {NUMBA_MIN_STEPS} steps; "
                              "--backend numba compiles and caches it)")
        # The passes the driver calls from Python (a few per segment) are the
        # python module's; numba compiles only the loop (or an adaptive RHS).
        py = src
        if dialect != "python":
            try:    # (with the method: its locate serves the first crossings)
                py = _generated(plan, self, "python", zero_crossings, method)
            except Unsupported:
                py = None     # (the interpreted passes serve)
        self.source = src
        self.backend = dialect
        self.fallbacks = src.fallbacks
        #: numba kernels write NaN where their blocks' methods raise (see check_finite)
        self._nan_errors = dialect == "numba" and bool(src.nan_errors)
        # One mode vector M; every block's work.m becomes a view of it.
        self.M = np.zeros(max(src.n_modes, 1), dtype=np.int8)
        for name, k in src.mode_start.items():
            work = self.works[name]
            n = work.m.size
            self.M[k:k + n] = work.m
            work.m = self.M[k:k + n]
        # Python floats in a list are several times cheaper to index and
        # multiply than numpy scalars; numba takes the array.
        #: numba's RHS (an adaptive solver's): the address of ``_f``, else None
        self._nb_rhs = None
        if py is not None:
            self.P = py.params.tolist()
            mod = _load(py)
            self._bind_globals(mod, zero_crossings)
            self._g_outputs, self._g_rhs = mod["outputs"], mod["rhs"]
            self._g_derivs, self._g_witness = mod["derivs"], mod["witness"]
            self._py_locate = mod.get("locate") if py.has_advance else None
        else:
            self._py_locate = None
            self.P = None
            self._g_outputs = self._g_rhs = self._g_derivs = self._g_witness = None
        self._P_loop = self.P
        if dialect == "numba":
            # the plan's passes; the loop, the location and the adaptive RHS over
            # them are loop_generic's, compiled once for every plan
            from . import loop_generic

            mod = _load(src)
            self._P_loop = src.params
            loop = src.has_advance and method is not None
            # an adaptive solver's RHS is numba's _f; with a generated fixed-step loop
            # the driver's few own steps use the python module's
            if py is None or not loop:
                self._nb_rhs = mod["_f"].address
                self._rhs_at, self._rhs_with = loop_generic.rhs_at, loop_generic.rhs_with
            self._passes = tuple(mod[n] for n in ("_f", "witness", "_step", "_modes", "_upd")) \
                if loop else ()
            self._g_advance = loop_generic.advance if loop else None
            self._nb_locate = loop_generic.locate if loop else None
        else:
            self._g_advance = mod.get("advance") if src.has_advance else None
            self._nb_locate = None
            self._passes = ()
        self._n_located = 0
        if py is None:     # the interpreted passes, where numba does not serve
            base = super()
            for name in ("outputs", "_outputs", "derivatives", "outputs_left", "witnesses"):
                setattr(self, name, getattr(base, name))
        #: ``[(block, work)]`` whose memory the kernels read as arrays (numba).
        self._packers = [(self.blocks[n], self.works[n]) for n in src.packers]
        self.packs_memory = bool(self._packers)
        self.method = method
        #: Why the fixed-step loop is not generated (None when it is).
        self.no_advance = src.no_advance
        # the loop's tick counters, hit flags and the times of breakpoints passed
        self._TK = np.zeros(len(plan.sampled), dtype=np.int64)
        self._HF = np.zeros(len(plan.sampled), dtype=np.int8)
        self._HZ = np.zeros(len(plan.sampled), dtype=np.int8)      # no hits (the RHS)
        #: numba's RHS: its frame, the addresses its calls take and the packed arrays the
        #: frame holds (see :meth:`_rhs_frame`)
        self._rhs_F = self._rhs_args = None
        self._rhs_arrays = ()
        self._rhs_changed = self._rhs_moving = False
        self._BT = np.empty(0)
        self._WK = np.empty((8, self.x.size))      # the loop's stage arrays (numba)
        # numba: _f's memo of the outputs of time (codegen._Generator.memo_blocks)
        self._MEMO = np.full(src.memo_size, np.nan)
        #: The loop schedules the replays through the delays itself / handles its
        #: own crossings (see codegen.Source).
        self.loop_replays = src.loop_replays
        self.loop_events = src.loop_events
        self._loop_arrays = None

    def _bind_globals(self, ns, zero_crossings):
        """Bind what the python module's calls of block methods name: for block
        number ``i`` its methods ``O<i>`` (output), ``D<i>``, ``G<i>``, ``H<i>``
        (on_step), ``S<i>``, ``UP<i>`` (sample hits), its views ``X<i>``, ``U<i>``,
        ``Y<i>``, ``DX<i>``, ``WV<i>``, its work ``K<i>`` and the block ``B<i>``;
        ``LOC(exc, i, t, what)`` locates an exception of block ``i``'s method."""
        from .runtime import located_error

        plan = self.plan
        wviews = {name: self.w[sl] for name, sl in self.witness_slices.items()}
        ns["DXA"] = self.dx
        ns["BUF"] = self.buf     # (the array the blocks' views belong to)
        called = list(plan.called)
        ns["LOC"] = lambda exc, i, t, what: located_error(exc, called[i], t, what)
        for i, name in enumerate(plan.called):
            b = self.blocks[name]
            x, u, y, dx = self._views[name]
            unlocked = not zero_crossings and b.unlocked_outputs()
            ns.update({f"O{i}": b.output_unlocked if unlocked else b.output,
                       f"D{i}": b.derivative, f"G{i}": b.witness, f"X{i}": x, f"U{i}": u,
                       f"Y{i}": y, f"DX{i}": dx, f"K{i}": self.works[name],
                       f"WV{i}": wviews.get(name), f"H{i}": b.on_step, f"B{i}": b,
                       f"S{i}": b.on_sample, f"UP{i}": b.on_update})

    # -- the fixed-step loop, generated ----------------------------------------------
    @property
    def can_advance(self):
        """Whether :meth:`advance` runs plain fixed steps in generated code."""
        return self._g_advance is not None

    @property
    def crosses(self):
        """Whether :meth:`advance` passes sample hits and breakpoints itself."""
        return self._g_advance is not None and self.source.no_crossing is None

    def advance(self, solver, rec, out_times, k_out, w_prev, max_n, t_stop, pending=(),
                t_final=math.inf, max_events=0):
        """Take fixed steps of ``solver`` (a FixedStepSolver) in generated code.

        Stops before the step onto ``t_stop``, before a step with an output
        time inside it, a witness change (unless the loop handles it) or a
        non-finite value (the driver takes those), or after ``max_n`` steps.
        Where :attr:`crosses`, the sample hits and the breakpoints
        ``pending`` before ``t_stop`` are passed on the way (see
        ``codegen.advance``); else ``t_stop`` must be the segment's end.
        Accepted points are logged into ``rec``; ``w_prev`` is updated in
        place.

        Parameters
        ----------
        pending : sequence
            Sorted times; where :attr:`loop_replays`, ``(time, reach)`` pairs
            instead: each breakpoint with the ``(delay, tau)`` (s) its replays
            come out of (scheduled up to ``t_final``, s).
        max_events : int
            Most crossings the loop handles itself (where :attr:`loop_events`).

        Returns
        -------
        (steps, k_out, status, passed, events, scheduled)
            Steps accepted, the next output-time index, the loop's status (5:
            the driver finishes the point reached, whose hits are
            :meth:`flagged_hits`; 6: a non-finite value at a crossing the
            loop handled; 7: no room for a replay, an internal error; 8: with
            location off, a switch seen at the accepted point after its
            ``on_step``, the driver counts it and finishes the point), the
            times of the breakpoints passed and the crossings handled:
            ``[(t, before, after)]``, the witnesses' activity (bool arrays)
            before and at each, and the replays the loop scheduled and did not
            reach, ``[(time, delay)]``.
        """
        every = out_times is None
        times = _EMPTY if every else out_times
        rows = max_n if every else min(max_n, times.size - k_out)
        rec.reserve(rows)
        # a breakpoint may store two points in a history (its left limit and value)
        packs = self._pack(2 * max_n + 2)
        A = _flat(packs)
        TK = self._TK
        for j, name in enumerate(self.plan.sampled):
            TK[j] = self.ticks[name]
        if self._BT.size < max_n + 1:
            self._BT = np.empty(max_n + 1)
        BP, BR, BD, RW, RS, EVT, EW, EM, BB, WB = self._loop_args(pending, max_n, max_events)
        if self.backend == "numba":     # loop_generic's, over the plan's passes
            stages = self._frame(self._HZ, A)
            hits = stages.copy()      # (the same frame with the hit flags HF)
            hits[8], hits[9] = self._HF.ctypes.data, self._HF.size
            head = (_METHOD_ID[self.method], *self.source.loop_flags, *self._passes,
                    stages, hits)
            A = ()
        else:
            head = ()
        # (every scalar of one type: numba compiles once per combination)
        args = (*head, float(solver.t), int(solver.n), float(t_stop), float(solver.dt),
                float(solver.grid0), float(solver.snap), int(max_n), solver.y, solver.k1,
                self.buf, self.w, w_prev, self._P_loop, self.M, *A,
                times, int(k_out), bool(every), rec.t, rec.data, rec.index, int(rec.n), TK,
                self._HF, BP, self._BT, self._WK, self._HZ, int(len(pending)),
                float(t_final), BR, BD, RW, RS, EVT, EW, EM, BB, WB, self.source.ticks)
        try:
            if self._passes:        # loop_generic's: compiled once by processes together
                compile_once(self._g_advance, args, cache_dir())
            t, n, steps, row, k_out, status, nb, nev, ib, nbp = self._g_advance(*args)
        except Exception as exc:
            raise self._blame(solver.t, exc) from exc
        finally:
            for (block, work), arrays in zip(self._packers, packs):
                block.kernel_unpack(work, arrays)
        for j, name in enumerate(self.plan.sampled):
            self.ticks[name] = int(TK[j])
        if steps:
            solver.t, solver.n = t, n
            rec.n = row
            self.n_rhs += steps * self._STAGES[self.method]
        nw = self.n_witnesses
        events = [(float(EVT[e]), EW[e, :nw] > 0, EW[e, nw:] > 0) for e in range(nev)]
        scheduled = [(t_new, self._delays[d]) for t_new, d in
                     zip(BP[ib:nbp].tolist(), BD[ib:nbp].tolist()) if d >= 0]
        return steps, k_out, status, self._BT[:nb], events, scheduled

    def _loop_args(self, pending, max_n, max_events):
        """The arrays of the loop's breakpoints, replays and own crossings."""
        nw, nx = self.n_witnesses, self.x.size
        if self._loop_arrays is None:
            reach = self.plan.delay_reach
            owners = [reach.get(str(o), ()) for o in self.witness_owner] if nw else []
            hits = [reach.get(name, ()) for name in self.plan.sampled]
            r = max([len(v) for v in owners + hits] + [1])
            self._delays = sorted({d for lst in reach.values() for d, _ in lst})
            self._delay_index = {d: i for i, d in enumerate(self._delays)}

            def table(rows):
                # per origin: the delays' taus, then their numbers (NaN: none)
                out = np.full((max(len(rows), 1), 2 * r), np.nan)
                for i, lst in enumerate(rows):
                    out[i, :len(lst)] = [tau for _, tau in lst]
                    out[i, r:r + len(lst)] = [self._delay_index[d] for d, _ in lst]
                return out
            self._loop_arrays = (
                r, table(owners), table(hits),
                np.zeros(max(max_events, 1)), np.zeros((max(max_events, 1), 2 * nw), np.int8),
                np.zeros(nw, dtype=np.bool_), np.empty(self.buf.size),
                np.empty((2, max(nw, nx, 1))))
        r, RW, RS, EVT, EW, EM, BB, WB = self._loop_arrays
        if EVT.size < max_events:
            EVT, EW = np.zeros(max_events), np.zeros((max_events, 2 * nw), np.int8)
            self._loop_arrays = (r, RW, RS, EVT, EW, EM, BB, WB)
        if not self.loop_replays:
            bp = np.asarray(pending, dtype=float)
            return (bp, np.zeros((0, 2)), np.full(bp.size, -1, dtype=np.int64), RW, RS, EVT,
                    EW, EM, BB, WB)
        # room for every replay the loop can schedule: r per point it passes or crossing
        cap = len(pending) + r * (max_n + max_events + 1) + 1
        BP, BR = np.empty(cap), np.full((cap, 2 * r), np.nan)
        BD = np.full(cap, -1, dtype=np.int64)
        for i, (tb, taus) in enumerate(pending):
            BP[i] = tb
            BR[i, :len(taus)] = [tau for _, tau in taus]
            BR[i, r:r + len(taus)] = [self._delay_index[d] for d, _ in taus]
        return BP, BR, BD, RW, RS, EVT, EW, EM, BB, WB

    @property
    def can_locate(self):
        """Whether :meth:`locate` finds crossings in generated code."""
        return self._nb_locate is not None or self._py_locate is not None

    def locate(self, solver, t_a, t_b, w_a, w_b, crossed, tol):
        """The first crossing of the witnesses ``crossed`` (indices) in the last
        step ``(t_a, t_b]`` of ``solver``, as ``Run._locate`` finds it.

        Returns ``(t, x)`` just past it; the signals (left limits) and the
        witnesses there are left in the context.
        """
        mask = np.zeros(self.n_witnesses, dtype=np.bool_)
        mask[crossed] = True
        xb = np.empty(self.x.size)
        self._n_located += 1
        if self._py_locate is not None and (self._nb_locate is None
                                            or (self._n_located <= PY_LOCATE_CROSSINGS
                                                and not self._nb_locate.signatures)):
            # the python module's (numba's locate compiles in seconds: worth it
            # only for runs with many crossings)
            fn, P, packs = self._py_locate, self.P, []
        else:
            fn, P, packs = self._nb_locate, self._P_loop, self._pack(0)
        try:
            if fn is self._nb_locate:     # loop_generic's, over the plan's passes
                f, wit = self._passes[:2]
                args = (_METHOD_ID[self.method], self.n_witnesses, f, wit,
                        self._frame(self._HZ, _flat(packs)), float(t_a), solver.y_old,
                        solver.k1, float(t_b), w_a, w_b, mask, float(tol),
                        float(self.seg_end), float(self.seg_end_minus), self.buf, self.w, xb)
                compile_once(fn, args, cache_dir())
                t = fn(*args)
            else:
                t = fn(float(t_a), solver.y_old, solver.k1, float(t_b), w_a, w_b, mask,
                       float(tol), float(self.seg_end), float(self.seg_end_minus), self.buf,
                       self.w, xb, P, self.M, *_flat(packs), self._TK, self._HZ)
        except Exception as exc:
            raise self._blame(t_a, exc) from exc
        finally:
            for (block, work), arrays in zip(self._packers, packs):
                block.kernel_unpack(work, arrays)
        return t, xb

    def _frame(self, H, arrays):
        """The frame of the numba passes (see ``codegen._Generator._frame_views``):
        the addresses and sizes of ``[buf, P, M, TK, H, w, MEMO]`` (``H`` the hit
        flags, ``MEMO`` the memo of ``_f``, forgotten here), ``_f``'s store flag (on),
        then of each packed memory array (its address and two dimensions, checked
        against the types the passes were written for)."""
        types = self.source.memory_types
        F = np.empty(FRAME_HEAD + 3 * len(types), dtype=np.int64)
        self._MEMO[0] = np.nan           # (memory may have changed since the last call)
        for j, a in enumerate((self.buf, self._P_loop, self.M, self._TK, H, self.w,
                               self._MEMO)):
            F[2 * j], F[2 * j + 1] = a.ctypes.data, a.size
        F[FRAME_STORE] = 1
        if len(arrays) != len(types):
            raise RuntimeError(f"internal error: {len(arrays)} memory arrays packed, "
                               f"{len(types)} expected by the numba passes")
        for j, (a, (dtype, ndim)) in enumerate(zip(arrays, types)):
            if a.dtype.name != dtype or a.ndim != ndim or not a.flags.c_contiguous:
                raise RuntimeError(f"internal error: memory array {j} is {a.dtype} "
                                   f"{a.shape}, the numba passes read {dtype} of {ndim} "
                                   "dimensions, C-contiguous")
            o = FRAME_HEAD + 3 * j
            F[o], F[o + 1] = a.ctypes.data, a.shape[0]
            F[o + 2] = a.shape[1] if ndim == 2 else 1
        return F

    def flagged_hits(self):
        """``[(block, tick)]``: the sample hits of the point where :meth:`advance`
        returned status 5 (their ``on_update`` is still to come)."""
        return [(name, int(self._TK[j])) for j, name in enumerate(self.plan.sampled)
                if self._HF[j]]

    def _pack(self, room):
        """The memory arrays of the kernels, one tuple per packing block, with room
        for ``room`` more points."""
        return [block.kernel_pack(work, room) for block, work in self._packers]

    # -- the hot passes, generated ------------------------------------------------
    def outputs(self, t):
        try:
            self._g_outputs(t, self.buf, self.P, self.M)
        except Exception as exc:
            raise self._blame(t, exc) from exc

    def _outputs(self, t):
        self._g_outputs(t, self.buf, self.P, self.M)

    def derivatives(self, t):
        try:
            self._g_derivs(t, self.buf, self.dx, self.P, self.M)
        except Exception as exc:
            raise self._blame(t, exc) from exc
        return self.dx

    def rhs_in_place(self, t):
        if t >= self.seg_end:
            t = self.seg_end_minus
        self.n_rhs += 1
        if self._nb_rhs is None:
            try:
                self._g_rhs(float(t), self.x, self.buf, self.dx, self.P, self.M)
            except Exception as exc:
                raise self._blame(t, exc) from exc
            return self.dx
        args = self._rhs_args
        arrays = ()
        if self._packers:
            arrays = _flat(self._pack(0))       # (packed again: a history may grow)
            if args is None or not self._rhs_moving and _other_arrays(arrays,
                                                                      self._rhs_arrays):
                args = self._rhs_frame(arrays)
            else:
                self._rhs_changed = False
        elif args is None:
            args = self._rhs_frame(arrays)
        f, xa, da, fa, ma = args
        try:
            if self._rhs_moving:
                self._rhs_with(f, float(t), xa, da, ma, self._rhs_F, FRAME_HEAD, *arrays)
            else:
                self._rhs_at(f, float(t), xa, da, fa, ma)
        except Exception as exc:
            raise self._blame(t, exc) from exc
        if self._nan_errors and not math.isfinite(self._sum(self.buf)):
            # (numba's _f stores every signal) a NaN may stand for a method's error
            self._methods_again(t, restore=True)
        return self.dx

    def _rhs_frame(self, arrays):
        """numba's RHS: its frame (:meth:`_frame`, the memory arrays ``arrays`` checked)
        and the addresses ``loop_generic.rhs_at`` takes: of ``_f``, of :attr:`x`, of
        :attr:`dx`, of the frame and of ``_f``'s memo. Made at the first call and again
        where a packed array is another one than the last call's (a history grew).
        Where that happens at two calls in a row, the packers make new arrays at every
        call: from then on ``loop_generic.rhs_with`` writes their addresses into the
        frame at each call, in compiled code (an address read in Python costs
        microseconds)."""
        if self._rhs_args is not None:
            self._rhs_moving = self._rhs_changed       # (the last call's changed too)
        self._rhs_changed = self._rhs_args is not None
        self._rhs_arrays = arrays
        self._rhs_F = self._frame(self._HZ, arrays)
        self._rhs_args = (self._nb_rhs, self.x.ctypes.data, self.dx.ctypes.data,
                          self._rhs_F.ctypes.data, self._MEMO.ctypes.data)
        return self._rhs_args

    def check_finite(self, t):
        """As :meth:`Context.check_finite`; where numba's kernels write NaN for their
        methods' errors (``Source.nan_errors``), a non-finite value is first
        evaluated again through the blocks' methods, which raise the error
        (located at its block) where one stands behind it."""
        if self._nan_errors and not math.isfinite(self._sum(self.buf)):
            self._methods_again(t)
        super().check_finite(t)

    def _methods_again(self, t, restore=False):
        """The output pass at ``t`` through the blocks' methods, on the current states
        and modes: an error a kernel's NaN stood for is raised, located (the
        signals are put back with ``restore``)."""
        kept = self.buf.copy() if restore else None
        try:
            Context._outputs(self, t)
        except Exception as exc:
            raise self._blame(t, exc) from exc
        if restore:
            self.buf[:] = kept

    def outputs_left(self, t, y):
        self.x[:] = y
        if t >= self.seg_end:
            t = self.seg_end_minus
        self.outputs(t)

    def witnesses(self, t):
        try:
            self._g_witness(t, self.buf, self.w, self.P, self.M)
        except Exception as exc:
            from .runtime import located_error
            raise located_error(exc, None, t, "witness") from exc
        return self.w


def _other_arrays(arrays, last):
    """Whether ``arrays`` are not the very arrays ``last`` (another object anywhere)."""
    if len(arrays) != len(last):
        return True
    for a, b in zip(arrays, last):
        if a is not b:
            return True
    return False


def _flat(packs):
    """The packed memory arrays of every block in one tuple (the arguments ``A0, A1, ...``)."""
    return tuple(a for arrays in packs for a in arrays)


_SOURCES = weakref.WeakKeyDictionary()


def _generated(plan, ctx, dialect, zero_crossings, method):
    """The generated module of ``plan`` (made once per plan and settings, then reused).

    What the source and ``P`` depend on is the plan (its blocks, configured
    once), the dialect, the mode locking, the start time and the method (numba:
    only whether there is one; its module is the same for every fixed-step
    method). An adaptive run on numba takes the fixed-step module where numba
    has compiled it already (its ``_f`` is the RHS), else a module of ``_f`` alone
    (the loop's other passes are not compiled for it).
    """
    if dialect == "numba" and method is None:
        try:
            loop = _generated(plan, ctx, dialect, zero_crossings, "rk4")
        except Unsupported:
            loop = None
        if loop is not None and is_cached(loop):
            return loop
    per_plan = _SOURCES.setdefault(plan, {})
    key = (dialect, bool(zero_crossings),
           method if dialect == "python" else method is not None, float(ctx.t0))
    got = per_plan.get(key)
    if got is None:
        try:
            got = generate(plan, ctx, dialect, locked=zero_crossings, method=method)
        except Unsupported as exc:
            got = exc
        per_plan[key] = got
    if isinstance(got, Unsupported):
        raise got
    return got


def _key(text):
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def is_cached(src):
    """Whether numba's compilation of the module ``src`` is in the disk cache."""
    folder = cache_dir()
    return os.path.exists(os.path.join(folder, f"plan_{_key(src.text)}.py")) and \
        _in_cache(src, "_f")


def _in_cache(src, function):
    """Whether numba's compilation of ``function`` of the module ``src`` is on disk."""
    import glob

    if src.dialect != "numba":
        return False
    return bool(glob.glob(os.path.join(numba_index_dir(),
                                       f"plan_{_key(src.text)}.{function}-*.nbi")))


def numba_index_dir():
    """Where numba keeps its compilations of the modules in :func:`cache_dir`:
    ``__pycache__`` beside them, or under ``$NUMBA_CACHE_DIR`` where that is set
    (numba's ``UserProvidedCacheLocator``: a folder named after the modules' folder
    and the SHA-1 of its absolute path)."""
    folder = os.path.abspath(cache_dir())
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user:
        digest = hashlib.sha1(folder.encode()).hexdigest()
        return os.path.join(user, f"{os.path.basename(folder)}_{digest}")
    return os.path.join(folder, "__pycache__")


_EMPTY = np.zeros(0)

_METHOD_ID = {"euler": 0, "heun": 1, "rk4": 2}
"""``loop_generic``'s number of each fixed-step method."""
_LOADED = {}


def _load(src):
    """The namespace of the generated module (python: exec'd; numba: imported from the cache)."""
    key = _key(src.text)
    if src.dialect == "python":
        code = _LOADED.get(key)
        if code is None:
            code = compile(src.text, f"<blocksim plan {key}>", "exec")
            _LOADED[key] = code
        ns = {"__name__": f"blocksim_plan_{key}", **parameter_globals(src.params.tolist())}
        exec(code, ns)   # the generated module: no diagram text reaches it (see codegen)
        return ns
    mod = _LOADED.get(("numba", key))
    if mod is None:
        mod = _import_cached(src.text, key)
        _LOADED[("numba", key)] = mod
    return vars(mod)


def _import_cached(text, key):
    """Import the numba module from the cache directory (written once, atomically)."""
    import importlib.util

    from ..atomic import atomic_write

    folder = cache_dir()
    os.makedirs(folder, exist_ok=True)
    path = os.path.join(folder, f"plan_{key}.py")
    if not os.path.exists(path):
        atomic_write(path, lambda f: f.write(text))
    name = f"blocksim_plan_{key}"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def report(plan, method=None, zero_crossings=True):
    """What the generated back ends make of ``plan`` (for ``blocksim check``).

    Parameters
    ----------
    plan : Plan
    method : {"euler", "heun", "rk4"}, optional
        The fixed-step method whose loop would be generated.
    zero_crossings : bool

    Returns
    -------
    dict
        ``"python"`` and ``"numba"`` -> ``{"ok": bool, "why": str or None,
        "fallbacks": {block: reason}, "loop": str or None, "crossing": str or
        None, "events": str or None}``; ``loop`` is None when the fixed-step
        loop is generated, else why not; ``crossing`` None when that loop
        passes sample hits and breakpoints itself, else why it stops at each;
        ``events`` None when it handles its located crossings itself
        (inside ``advance``), else why not.
    """
    out = {}
    for dialect in ("python", "numba"):
        ctx = plan.new_context(plan_t0(plan), zero_crossings=zero_crossings)
        try:
            src = generate(plan, ctx, dialect, locked=zero_crossings, method=method)
        except Unsupported as exc:
            out[dialect] = {"ok": False, "why": str(exc), "fallbacks": {}, "loop": None,
                            "crossing": None, "events": None}
            continue
        out[dialect] = {"ok": True, "why": None, "fallbacks": src.fallbacks,
                        "loop": None if src.has_advance else src.no_advance,
                        "crossing": src.no_crossing, "events": src.no_loop_events}
    if out["numba"]["ok"] and not numba_available():
        out["numba"].update(ok=False, why=f"numba is not installed: {_PIP_FAST}")
    return out


def plan_t0(plan):
    """The start time of the plan's diagram (its simulation section, else 0)."""
    t0 = plan.diagram.simulation.get("t0", 0.0)
    return float(t0) if isinstance(t0, (int, float)) else 0.0


def new_context(plan, t0, zero_crossings, dialects, method=None):
    """A context of ``plan``: generated in the first dialect that works, else interpreted.

    Returns
    -------
    (Context, dict)
        The context and the reasons the dialects tried did not apply
        (dialect -> message).
    """
    why = {}
    for dialect in dialects:
        try:
            plan.check_configuration()
            return GeneratedContext(plan, t0, zero_crossings, dialect, method), why
        except Unsupported as exc:
            why[dialect.rstrip("?")] = str(exc)
    return plan.new_context(t0, zero_crossings=zero_crossings), why
