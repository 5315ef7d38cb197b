"""Run-time context of a plan: the buffers, block memories and the hot path.

The context holds everything that changes during a run (Drake's Context):
the buffer ``[states | signals]``, the derivative vector, every block's
``work`` memory and the sample-hit tick counters. Its :meth:`Context.rhs` is
what solvers integrate; :meth:`Context.major` is called at every accepted
time point. No array is allocated per call.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import BlocksimError, NonFiniteError, SimulationError
from ..model import PortRef

__all__ = ["Context", "located_error"]


class Context:
    """Mutable state of one run of a :class:`~blocksim.compile.plan.Plan`.

    Attributes
    ----------
    t0 : float
        Start time, s.
    buf : ndarray, shape (n_states + n_signals,)
        States followed by signals; ``x`` and ``s`` are views of it.
    dx : ndarray, shape (n_states,)
        Derivative written by :meth:`rhs`.
    seg_end : float
        Next breakpoint: evaluations at or past it see the left limit.
    """

    def __init__(self, plan, t0, zero_crossings=True):
        self.plan = plan
        self.t0 = float(t0)
        #: ``[(signal name, PortRef)]`` logged (the plan's choice).
        self.logged = plan.logged
        #: Block name -> the object the context calls (the diagram's blocks).
        self.blocks = plan.diagram.blocks
        self._allocate()
        self.works = {n: self.blocks[n].start(self.t0) for n in plan.called}
        self._build(zero_crossings)

    def _allocate(self):
        """The buffer ``[states | signals]``, the derivative and every block's views."""
        plan = self.plan
        ns = plan.n_states
        self.buf = np.zeros(ns + plan.n_signals)
        self.x = self.buf[:ns]
        self.s = self.buf[ns:]
        self.dx = np.zeros(ns)
        self._dx_rows = self.dx      # the derivatives as the fused product writes them
        self.x[:] = plan.x0
        self._views = {}
        for name in plan.called:
            b = self.blocks[name]
            sx = plan.state_slices[name]
            u = tuple(self.s[plan.signal_slices[plan.drivers[PortRef(name, p)]]]
                      for p in b.inputs)
            y = tuple(self.s[plan.signal_slices[PortRef(name, p)]] for p in b.outputs)
            self._views[name] = (self.x[sx], u, y, self.dx[sx])

    def block_arguments(self, name):
        """What the context passes block ``name`` (one it calls, ``plan.called``).

        Returns
        -------
        x : ndarray, shape (n_states of the block,)
            View of its states in :attr:`x`.
        u : tuple of ndarray
            Views of the signals driving its input ports, in declaration order.
        y : tuple of ndarray
            Views of its output ports' signals, in declaration order.
        dx : ndarray
            View of its derivatives in :attr:`dx`.
        work : object
            Its run-time memory (modes included), from ``start``.
        """
        x, u, y, dx = self._views[name]
        return x, u, y, dx, self.works[name]

    def _bind(self, op, out):
        """The callable computing ``out[:] = op @ buf`` (see :class:`LinearOp`)."""
        return op.bind(self.buf, out)

    def _witness_array(self, n):
        """``(w, views)``: the witness vector and one slice of it per moded block."""
        w = np.zeros(n)
        return w, {name: w[sl] for name, sl in self.witness_slices.items()}

    def _build(self, zero_crossings):
        """The output, derivative and witness passes over the allocated views."""
        plan = self.plan
        self.seg_end = np.inf
        self.seg_end_minus = np.inf
        self.ticks = {}
        for n in plan.sampled:
            self.ticks[n] = self.blocks[n].first_tick(self.t0)
        self.n_rhs = 0
        self._sum = np.add.reduce
        blocks = self.blocks

        # Output pass: one callable per stage; constant blocks run once, here.
        self._steps = []
        self._stage_block = []
        constants = []
        #: Step index -> the blocks of a loop stage (for sample hits at events).
        self._loop_members = {}
        #: The Newton solvers of the loop stages (their ``last`` solutions).
        self.loop_solvers = []

        def block_step(name):
            b = blocks[name]
            x, u, y, _ = self._views[name]
            fn = b.output_unlocked if not zero_crossings and b.unlocked_outputs() else b.output
            return (fn, x, u, y, self.works[name])

        for idx, st in enumerate(plan.stages):
            if st.kind == "linear":
                op, r0, r1 = plan.batch_ops[idx]
                self._steps.append((self._bind(op, self.s[..., r0:r1]), None, None, None, None))
                self._stage_block.append(None)
                continue
            if st.kind == "loop":
                self._steps.append((self._loop_step(st, plan.loop_ops[idx], block_step),
                                    None, None, None, None))
                self._loop_members[len(self._stage_block)] = sorted({p.block for p in st.ports})
                self._stage_block.append(None)
                continue
            b = blocks[st.block]
            step = block_step(st.block)
            if b.constant_output:
                constants.append((st.block, step))
                continue
            self._steps.append(step)
            self._stage_block.append(st.block)
        self._guard("output", lambda: [fn(self.t0, *args) for _, (fn, *args) in constants],
                    [n for n, _ in constants])

        # Derivative pass: the fused states in one product, then the others.
        nf = plan.n_fused_states
        self._deriv_linear = self._bind(plan.deriv_op, self._dx_rows[..., :nf])
        self._dsteps, self._dblocks = [], []
        for name in plan.called:
            if blocks[name].n_states == 0:
                continue
            x, u, _, dx = self._views[name]
            self._dsteps.append((blocks[name].derivative, x, u, dx, self.works[name]))
            self._dblocks.append(name)

        self._on_step = [(n, blocks[n]) for n in plan.called if blocks[n].has_hook("on_step")]
        #: Blocks with an ``on_step`` hook, in call order.
        self.on_step_blocks = [n for n, _ in self._on_step]

        # Blocks with modes: witness functions and mode updates (zero crossings).
        self._moded = [n for n in plan.called if blocks[n].has_hook("update_mode")
                       or blocks[n].n_witnesses]
        self.witness_slices, k = {}, 0
        self._wsteps = []
        for name in self._moded:
            nw = int(blocks[name].n_witnesses)
            self.witness_slices[name] = slice(k, k + nw)
            k += nw
        self.w, wviews = self._witness_array(k)
        self.n_witnesses = self.w.size
        self.witness_directions = np.zeros(self.n_witnesses, dtype=int)
        self.witness_owner = np.empty(self.n_witnesses, dtype=object)
        #: False where a crossing is a block's rule on the step (``Block.witness_exact``).
        self.witness_exact = np.ones(self.n_witnesses, dtype=bool)
        for name in self._moded:
            b, sl = blocks[name], self.witness_slices[name]
            if sl.stop > sl.start:
                x, u, _, _ = self._views[name]
                self._wsteps.append((b.witness, x, u, self.works[name], wviews[name]))
                self._own_witnesses(name, sl, b.witness_directions, b.witness_exact)
        self.has_modes = bool(self._moded)
        #: Blocks whose state an event reset at the last mode update (cleared by the driver).
        self.resets = set()

    def _own_witnesses(self, name, sl, directions, exact=None):
        """Record the owner, logged directions and exactness of witnesses ``sl`` of
        block ``name``."""
        self.witness_owner[sl] = name
        if directions is not None:
            self.witness_directions[sl] = directions
        if exact is not None:
            self.witness_exact[sl] = exact

    # -- what the driver asks of the run (one run here; a batch in BatchContext) ----
    def breakpoint_sources(self, t0, t_final):
        """``[(t, block)]``: every block breakpoint in ``(t0, t_final]``, sorted."""
        return self.plan.breakpoint_sources(t0, t_final)

    @property
    def delay_reach(self):
        """Block -> ``[(delay, tau)]`` of the transport delays its outputs reach."""
        return self.plan.delay_reach

    @property
    def max_step(self):
        """Largest step the blocks tolerate (s), or None."""
        return self.plan.max_step

    def max_step_after(self, t, rtol, atol):
        """The least step bound of the blocks after an accepted point ``t`` (s)."""
        bound = math.inf
        for name in self.plan.step_bounded:
            bound = min(bound, self.blocks[name].max_step_after(t, self.works[name], rtol,
                                                                atol))
        return bound

    def log_index(self, log_states):
        """Buffer positions of the logged signals (in :attr:`logged` order), then states."""
        plan = self.plan
        index = [plan.n_states + i for _, ref in self.logged
                 for i in range(plan.signal_slices[ref].start, plan.signal_slices[ref].stop)]
        if log_states:
            index += list(range(plan.n_states))
        return index

    def _loop_step(self, st, spec, block_step):
        """The output-pass callable of loop stage ``st`` (see :meth:`Plan._loop_op`)."""
        from .loops import NewtonLoop

        seg = self.s[spec["r0"]:spec["r1"]]
        if st.method == "linear solve":
            return spec["op"].bind(self.buf, seg)
        opts = self.plan.loop_options
        solver = NewtonLoop(st.ports, seg, self.buf, spec["op"], spec["d_loop"],
                            [(n, block_step(n)) for n in spec["blocks"]],
                            spec["inputs"], spec["outputs"],
                            opts["loop_rtol"], opts["loop_atol"], opts["loop_max_iter"])
        self.loop_solvers.append(solver)
        return solver

    # -- the hot path -------------------------------------------------------------
    def outputs(self, t):
        """Compute every signal at time ``t`` from the current states."""
        for fn, x, u, y, w in self._steps:
            fn(t, x, u, y, w)

    #: The output pass without the blame wrapper (a back end replaces both).
    _outputs = outputs

    def derivatives(self, t):
        """Write ``dx/dt`` into :attr:`dx` (signals must be current)."""
        try:
            self._deriv_linear()
            for fn, x, u, dx, w in self._dsteps:
                fn(t, x, u, dx, w)
        except Exception as exc:
            raise self._blame(t, exc) from exc
        return self.dx

    def rhs(self, t, y):
        """``dx/dt`` at ``(t, y)``: the function a solver integrates.

        Returns :attr:`dx` itself (overwritten by the next call).
        """
        self.x[:] = y
        return self.rhs_in_place(t)

    def rhs_in_place(self, t):
        """``dx/dt`` at ``t`` and the state already written into :attr:`x`."""
        if t >= self.seg_end:
            t = self.seg_end_minus
        self.n_rhs += 1
        try:
            for fn, x, u, y, w in self._steps:
                fn(t, x, u, y, w)
            self._deriv_linear()
            for fn, x, u, dx, w in self._dsteps:
                fn(t, x, u, dx, w)
        except Exception as exc:  # a block failed: say which one
            raise self._blame(t, exc) from exc
        return self.dx

    def set_segment(self, t_end):
        """Declare the next breakpoint ``t_end``."""
        self.seg_end = t_end
        self.seg_end_minus = np.nextafter(t_end, -np.inf)

    # -- accepted points ------------------------------------------------------------
    def due_hits(self, t, tol, ticks=None):
        """``[(block, tick)]`` of discrete blocks with a sample hit at ``t``.

        ``ticks``: the counters to read (default: the context's own).
        """
        hits = []
        blocks = self.blocks
        ticks = self.ticks if ticks is None else ticks
        for name in self.plan.sampled:
            period, offset = blocks[name].sample_time
            k = ticks[name]
            if offset + k * period <= t + tol:
                hits.append((name, k))
        return hits

    def next_hit(self, after, tol):
        """Earliest sample-hit time strictly after ``after`` (``inf`` if none)."""
        blocks = self.blocks
        best = np.inf
        for name in self.plan.sampled:
            period, offset = blocks[name].sample_time
            k = self.ticks[name]
            t = offset + k * period
            while t <= after + tol:
                k += 1
                t = offset + k * period
            best = min(best, t)
        return best

    def major(self, t, y, hits=(), breakpoint=False, modes=False, fresh=False):
        """Make every signal current at an accepted time point.

        Runs sample hits (``on_sample`` in sorted order before the block's
        output, ``on_update`` after all outputs), mode updates and
        ``on_step`` hooks. At a ``breakpoint`` the ``on_step`` hooks are
        called twice at ``t``: first with the left limits of the signals (the
        outputs just before the jump, before any sample hit or mode change),
        then with the values at ``t``; a block with memory of accepted steps
        thus sees the jump itself.

        Parameters
        ----------
        modes : bool
            Let every block with modes choose its mode (``update_mode``, in
            evaluation order, just before its output).
        fresh : bool
            The signals already hold the outputs at ``t`` for the states
            ``y`` (no breakpoint, no hit, no mode update): skip that pass.

        Returns
        -------
        bool
            Whether a mode update reset a state (the solver must restart).
        """
        self.x[:] = y
        if breakpoint and self._on_step:
            t_left = np.nextafter(t, -np.inf)
            if not fresh:
                try:
                    self.outputs(t_left)
                except Exception as exc:
                    raise self._blame(t_left, exc) from exc
            self._call_on_step(t)
            fresh = False
        reset = False
        try:
            if hits or (modes and self._moded):
                reset = self._outputs_at_event(t, hits, modes)
            elif not fresh:
                self._outputs(t)
        except Exception as exc:
            raise self._blame(t, exc) from exc
        self._close_point(t, hits)
        return reset

    def finish_major(self, t, hits, modes):
        """The rest of :meth:`major` at a breakpoint ``t`` whose left limits,
        ``on_step`` and sample hits (``on_sample``, the outputs) are done: the
        modes, ``on_step`` again, ``on_update``. Returns whether a state was reset."""
        reset = False
        if modes and self._moded:
            try:
                reset = self._settle_modes(t)
            except Exception as exc:
                raise self._blame(t, exc) from exc
        self._close_point(t, hits)
        return reset

    def _close_point(self, t, hits):
        """The end of an accepted point: ``on_step``, then the hits' ``on_update``."""
        if self._on_step:
            self._call_on_step(t)
        if hits:
            self._update(t, hits)

    def outputs_left(self, t, y):
        """Outputs for states ``y`` at ``t`` as seen from inside the segment.

        At or past the segment end this is the left limit (no jump of a
        source at the breakpoint is seen). Hooks are not called.
        """
        self.x[:] = y
        if t >= self.seg_end:
            t = self.seg_end_minus
        try:
            for fn, x, u, yv, w in self._steps:
                fn(t, x, u, yv, w)
        except Exception as exc:
            raise self._blame(t, exc) from exc

    def witnesses(self, t):
        """Evaluate every witness function into :attr:`w` (signals current)."""
        try:
            for fn, x, u, work, w in self._wsteps:
                fn(t, x, u, work, w)
        except Exception as exc:
            raise located_error(exc, None, t, "witness") from exc
        return self.w

    def _update(self, t, hits):
        """``on_update`` of the blocks with a sample hit, then advance their ticks."""
        name = None
        try:
            blocks = self.blocks
            for name, tick in hits:
                blocks[name].on_update(t, tick, self._views[name][1], self.works[name])
                self.ticks[name] = tick + 1
        except Exception as exc:
            raise located_error(exc, name, t, "step hook") from exc

    def _call_on_step(self, t):
        name = None
        try:
            for name, b in self._on_step:
                x, u, _, _ = self._views[name]
                b.on_step(t, x, u, self.works[name])
        except Exception as exc:
            raise located_error(exc, name, t, "step hook") from exc

    def _outputs_at_event(self, t, hits, modes):
        """The output pass with sample hits, then mode updates to a fixed point.

        Sample hits run in sorted order just before each block's output. Then
        every block with modes chooses its mode from its inputs, all current,
        and the outputs are computed again, until no signal changes (a mode
        change downstream of another one needs a second round).
        """
        blocks = self.blocks
        pending = dict(hits)
        for k, ((fn, x, u, y, w), name) in enumerate(zip(self._steps, self._stage_block)):
            for n in self._loop_members.get(k, (name,)):
                if n in pending:
                    self._hook(blocks[n].on_sample, n, t, pending.pop(n))
            fn(t, x, u, y, w)
        for name, tick in pending.items():
            self._hook(blocks[name].on_sample, name, t, tick)
        if not (modes and self._moded):
            return False
        return self._settle_modes(t)

    def _settle_modes(self, t):
        """Every block with modes chooses its mode, the outputs follow, until
        no signal changes. Returns whether a state was reset."""
        blocks = self.blocks
        reset = False
        for _ in range(len(self._moded) + 1):
            before = self.buf.copy()
            for name in self._moded:
                r = self._mode(blocks[name], name, t)
                if r == "reset":
                    self._note_reset(name)
                reset |= bool(r)
            self.outputs(t)
            if _same(self.buf, before):
                break
        return reset

    def _note_reset(self, name):
        self.resets.add(name)

    def _hook(self, fn, name, t, tick):
        try:
            fn(t, tick, self._views[name][1], self.works[name])
        except Exception as exc:
            raise located_error(exc, name, t, "sample hit") from exc

    def _mode(self, block, name, t):
        x, u, _, _ = self._views[name]
        try:
            return block.update_mode(t, x, u, self.works[name])
        except Exception as exc:
            raise located_error(exc, name, t, "mode update") from exc

    # -- diagnosis ----------------------------------------------------------------
    def check_finite(self, t):
        """Raise :class:`NonFiniteError` naming where a NaN/Inf first appears."""
        # One reduction: a NaN or Inf anywhere makes the sum non-finite (an
        # overflowing sum of finite values only costs the precise search).
        if math.isfinite(self._sum(self.buf)):
            return
        if np.isfinite(self.buf).all():
            return
        plan = self.plan
        from .blame import origin

        ref = origin(plan, self.s, self.x)  # the same block on the fused and unfused paths
        if ref is not None:
            vals = self.s[plan.signal_slices[ref]]
            sx = self.x[plan.state_slices[ref.block]]
            also = " (its state is non-finite too)" if not np.isfinite(sx).all() else ""
            raise NonFiniteError(f"non-finite value {_bad(vals)} at t = {t:.10g}{also}",
                                 block=ref.block, port=ref.port, time=t)
        for name, sl in plan.state_slices.items():
            if not np.isfinite(self.x[sl]).all():
                raise NonFiniteError(f"non-finite state {_bad(self.x[sl])} at t = {t:.10g}",
                                     block=name, port="state", time=t)

    def _guard(self, what, fn, names):
        try:
            fn()
        except BlocksimError:
            raise
        except Exception as exc:
            who = names[0] if len(names) == 1 else None
            raise SimulationError(f"{what} failed: {exc}", block=who, time=self.t0) from exc

    def _blame(self, t, exc):
        """Re-run the passes one block at a time to find the one that raised."""
        if isinstance(exc, BlocksimError) and exc.block is not None:
            return exc
        for steps, names, what in ((self._steps, self._stage_block, "output"),
                                   (self._dsteps, self._dblocks, "derivative")):
            for (fn, *args), name in zip(steps, names):
                try:
                    fn(t, *args)
                except Exception:
                    return located_error(exc, name, t, what)
        return located_error(exc, None, t, "evaluation")


def located_error(exc, block, t, what):
    """``exc`` as a located error: BlocksimErrors keep their class and message."""
    if isinstance(exc, BlocksimError):
        if isinstance(exc, SimulationError) and exc.time is None:
            exc.time = t
        return exc.located(block=block)
    return SimulationError(f"{what} failed at t = {t:.10g}: {type(exc).__name__}: {exc}",
                           block=block, time=t)


def _same(a, b):
    """Equal arrays, NaN equal to NaN (``np.array_equal(a, b, equal_nan=True)``)."""
    eq = a == b
    if eq.all():
        return True
    return bool(np.all(eq | (np.isnan(a) & np.isnan(b))))


def _bad(vals):
    bad = vals[~np.isfinite(vals)]
    return str(bad[0]) if bad.size else "?"
