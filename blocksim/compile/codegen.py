"""Source of the generated module of a plan: the python and numba back ends.

The module holds the plan's hot passes as straight-line code over scalar
locals (one local per state, signal and derivative element):

``outputs(t, buf, P, M)``
    Every signal at ``t`` from the states in ``buf``, written into ``buf``.
``rhs(t, y, buf, dx, P, M)``
    ``dx/dt`` at the state ``y``, written into ``dx`` (the context's own).
``derivs(t, buf, dx, P, M)``
    ``dx/dt`` with the signals already current in ``buf``.
``witness(t, buf, w, P, M)``
    The witness functions with the signals current, written into ``w``.

and, for the fixed-step methods, ``_f`` (the derivative at a state, every
signal on the way; sample hits flagged in ``HF`` taken first), ``_upd`` (the
hits' ``on_update``), ``advance`` (the loop, through sample hits and
breakpoints: :meth:`_Generator.advance`) and ``locate`` (a crossing inside the
last step: :meth:`_Generator.locate`). The python module's loop keeps
``buf`` and the witnesses in lists of floats while it runs (where no block
is called through its methods), writing them back into the context's arrays
however it ends.

numba compiles only what runs many times, and of that only what depends on
the plan: its passes ``_f(t, x, d, fa)``, ``witness``, ``_step`` (the
``on_step`` kernels), ``_modes`` (the mode choice) and ``_upd``, each
``g(t, fa)``, are numba ``cfunc`` s over addresses: ``fa`` is the address of
the int64 frame of the arrays they read (``GeneratedContext._frame``).
The fixed-step loop and the location of crossings, the same for every plan,
are :mod:`blocksim.compile.loop_generic`'s, compiled once and cached beside
the package; they take the passes as arguments. The RHS of an adaptive
solver is the same ``_f``, called through its address
(``loop_generic.rhs_at``): the fixed-step module serves it where it is compiled
already, else a module of ``_f`` alone; the python module serves the driver's
other calls.

``P`` is the float vector of the run's parameters (fused matrix entries and
the values kernels asked for: they never enter the source as text, so one
source, and one numba compilation, serves every parameter set of a
structure; the python module reads ``P[k]`` as its global ``p<k>``, bound
when it is loaded); ``M`` the int8 vector of the blocks' locked modes (the
``work.m`` arrays of the blocks are views of it); ``A0, A1, ...`` are the
memory arrays of the numba kernels (:meth:`Block.kernel_pack`), which the
passes view through the frame.

Fused linear operations become one sum of products per row. A block writes
its own lines through :meth:`Block.kernel` and a :class:`KernelWriter`; a
block without a kernel is called through its Python methods on the
context's views (python back end only: numba needs a kernel for every
block, see :attr:`Source.fallbacks`). A kernel may stand for its method's
exception with a NaN output (:meth:`KernelWriter.error_as_nan`): the numba
loop then hands every step with a non-finite signal at a stage to the
driver, whose evaluation through the python module (where the method is
called) raises it, and the context evaluates the methods again where numba's
RHS or a point has a non-finite value (see
:meth:`~blocksim.compile.backends.GeneratedContext.check_finite`).

Only this module writes source, from the plan's layout, the kernels'
templates and the validated expression trees of :mod:`blocksim.expr`; no
text of a diagram file reaches it.
"""

from __future__ import annotations

import re

import numpy as np

from ..model import PortRef
from . import loop_kernels

__all__ = ["Unsupported", "KernelWriter", "Source", "generate", "parameter_globals",
           "FRAME_HEAD", "FRAME_STORE", "UNROLL_LIMIT"]

UNROLL_LIMIT = 4000
"""Most nonzero entries of a fused product written out as products (numba)."""

PY_UNROLL_LIMIT = 64
"""The same for plain Python: past it numpy's product of the interpreted context
is faster than scalar code, and the plan stays interpreted."""

DIALECTS = ("python", "numba")

_ASSIGN = re.compile(r"^([A-Za-z_]\w*) = (.+)$")
_NAME = re.compile(r"[A-Za-z_]\w*")

PARAM_PREFIX = "p"
"""The python module's name of ``P[k]`` is ``p<k>``, a global bound when the module is
loaded (:func:`parameter_globals`): no value enters the source."""


def parameter_globals(params):
    """``{"p<k>": P[k]}``: the globals a python module of parameters ``params`` reads."""
    return {f"{PARAM_PREFIX}{k}": v for k, v in enumerate(params)}


class Unsupported(Exception):
    """The plan (or a block) cannot be generated; the message says why."""


class KernelWriter:
    """What a block's :meth:`~blocksim.blocks.base.Block.kernel` writes with.

    Attributes
    ----------
    what : {"output", "derivative", "witness", "mode", "step", "sample", "update"}
        The pass being written (``"mode"``: what ``update_mode`` does, assigning
        ``mode(i)``, for the loop's own crossings; numba loop only: ``"step"``,
        what ``on_step`` does at an accepted point; ``"sample"`` and
        ``"update"``, what ``on_sample`` and ``on_update`` do at a sample hit).
    dialect : {"python", "numba"}
    t0 : float
        Start time of the run, s.
    locked : bool
        Modes are locked between accepted points (zero crossings on); with
        False, blocks with ``memoryless_modes`` choose their branch at every
        evaluation (what ``output_unlocked`` does).
    t : str
        The source of the time.
    tick : str or None
        The source of the number of the block's sample hit (an int; discrete
        blocks).
    """

    t = "t"

    def __init__(self, gen, fn, name, what):
        self._gen, self._fn, self._name, self.what = gen, fn, name, what
        self.locked = gen.locked
        self.dialect = gen.dialect
        self.t0 = gen.ctx.t0
        j = gen.sample_index.get(name)
        self.tick = None if j is None else f"TK[{j}]"
        self.lines = []

    def u(self, port, i=0):
        """Source of element ``i`` of input ``port`` (a float)."""
        gen = self._gen
        src = gen.plan.drivers[PortRef(self._name, port)]
        return self._fn.signal(gen.plan.signal_slices[src].start + i)

    def y(self, port, i=0):
        """Name of element ``i`` of output ``port`` (assign it)."""
        k = self._gen.plan.signal_slices[PortRef(self._name, port)].start + i
        self._fn.defined.add(k)
        return f"s{k}"

    def x(self, i=0):
        """Source of the block's state ``i``."""
        k = self._gen.plan.state_slices[self._name].start + i
        self._fn.x_read.add(k)
        return f"x{k}"

    def dx(self, i=0):
        """Name of the derivative of the block's state ``i`` (assign it)."""
        k = self._gen.plan.state_slices[self._name].start + i
        self._fn.dx_written.add(k)
        return f"d{k}"

    def w(self, i=0):
        """Target of the block's witness ``i`` (assign it)."""
        return f"w[{self._gen.witness_start[self._name] + i}]"

    def mode(self, i=0):
        """Source of the block's locked mode ``i`` (an int: -1, 0, +1; assign it
        in the ``"mode"`` pass)."""
        return f"M[{self._gen.mode_start[self._name] + i}]"

    def param(self, value):
        """Source of a per-run float parameter (a scalar, or ``[...]`` one per element).

        The value goes into the parameter vector ``P``, never into the source.
        """
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 0:
            return self._gen.param(float(arr))
        return [self._gen.param(float(v)) for v in arr.reshape(-1)]

    def memory(self, i):
        """Source of the block's ``i``-th memory array (from :meth:`Block.kernel_pack`)."""
        start = self._gen.memory_start.get(self._name)
        if start is None:
            raise Unsupported("the block's memory is not packed in this dialect")
        return f"A{start + i}"

    def block(self):
        """python dialect: the source of the block object itself (its methods)."""
        return self._python_global("B")

    def work(self):
        """python dialect: the source of the block's per-run memory (:meth:`Block.start`)."""
        return self._python_global("K")

    def _python_global(self, stem):
        if self.dialect != "python":
            raise Unsupported("the block's Python objects are not reachable from numba")
        return f"{stem}{self._gen.fallback_index(self._name)}"

    def line(self, text):
        """Append one statement."""
        self.lines.append(text)

    def local(self, stem):
        """A fresh local name for an intermediate value."""
        return self._gen.fresh(stem)

    def fail(self, reason):
        """Raise :class:`Unsupported` (the block falls back to its methods)."""
        raise Unsupported(reason)

    def error_as_nan(self):
        """Declare that the kernel writes NaN where the block's method raises.

        The numba kernel of a method that raises (an input outside a table)
        writes NaN into the output instead; the block is listed in
        :attr:`Source.nan_errors`. The numba loop then stops at a stage with a
        non-finite signal too (not only at a point: its status 4), and the
        driver takes that step through the python module, whose call of the
        method raises its error; numba's RHS, and a point with a non-finite
        signal, are evaluated again through the methods by the context
        before a non-finite value is reported. The run thus fails with the
        method's error, located at the block, as the interpreted run does.
        """
        self._gen.nan_errors.add(self._name)


class _Function:
    """Lines of one generated function and the locals it defines or needs.

    ``lists`` (python dialect): the function's ``buf`` is the loop's list of
    floats (True), the context's array (False) or either (``"either"``).
    """

    def __init__(self, gen, lists=False):
        self.lists = lists
        self.defined = set()      # signals computed in this function
        self.needed = set()       # signals read from buf at the top
        self.x_read = set()       # states read
        self.dx_written = set()

    def signal(self, k):
        if k not in self.defined:
            self.needed.add(k)
        return f"s{k}"


class Source:
    """The generated module of a plan.

    Attributes
    ----------
    text : str
        The module's source.
    params : ndarray
        The parameter vector ``P`` of this run.
    fallbacks : dict of str to str
        Block -> why it is called through its Python methods.
    nan_errors : list of str
        Blocks whose kernels write NaN where their methods raise
        (:meth:`KernelWriter.error_as_nan`).
    dialect : {"python", "numba"}
    n_modes : int
        Length of the mode vector ``M``.
    mode_start : dict of str to int
        Moded block -> the offset of its modes in ``M``.
    has_advance : bool
        Whether the module has the fixed-step loop ``advance``.
    no_advance : str or None
        Why not (None when it has).
    packers : list of str
        Blocks whose memory the numba kernels read as arrays (``A``).
    no_crossing : str or None
        Why ``advance`` stops at every sample hit and breakpoint (None: it
        passes them itself).
    loop_replays : bool
        ``advance`` schedules the replays of the points it passes through the
        transport delays itself (no delay reaches another one), so it runs to
        ``t_final`` instead of in windows of the shortest delay.
    loop_events : bool
        ``advance`` handles its crossings itself (``no_loop_events``: why
        not): located, or with location off (numba) the switches at its
        accepted points.
    ticks : ndarray of int64, shape (n_sampled, 2)
        ``advance``'s argument ``TI``: per sampled block, the indices in
        ``params`` of its offset and period.
    """

    def __init__(self, text, params, fallbacks, dialect, n_modes, mode_start,
                 no_advance=None, packers=(), no_crossing=None, loop_replays=False,
                 no_loop_events="no fixed-step loop", ticks=None, nan_errors=()):
        self.text, self.params, self.fallbacks = text, params, fallbacks
        self.nan_errors = sorted(nan_errors)
        self.dialect, self.n_modes, self.mode_start = dialect, n_modes, mode_start
        self.no_advance = no_advance
        self.has_advance = no_advance is None
        self.packers = list(packers)
        self.no_crossing = no_crossing
        self.loop_replays = self.has_advance and loop_replays
        self.no_loop_events = no_loop_events if self.has_advance else no_advance
        self.loop_events = self.no_loop_events is None
        self.ticks = np.zeros((0, 2), dtype=np.int64) if ticks is None else ticks


class _Generator:
    def __init__(self, plan, ctx, dialect, locked):
        if dialect not in DIALECTS:
            raise ValueError(f"dialect must be one of {DIALECTS}")
        self.plan, self.ctx, self.dialect, self.locked = plan, ctx, dialect, locked
        self.blocks = plan.diagram.blocks
        self.ns = plan.n_states
        self.params = []
        self.n_fresh = 0
        self.witness_start = {n: sl.start for n, sl in ctx.witness_slices.items()}
        #: sampled block -> its index in the tick vector ``TK`` (``plan.sampled`` order)
        self.sample_index = {n: j for j, n in enumerate(plan.sampled)}
        self._ticks = None
        self.no_crossing = None
        #: python dialect: the loop keeps ``buf`` and the witnesses in lists (set
        #: once the fallbacks are known, see :meth:`module`)
        self.lists = False
        self.mode_start, k = {}, 0
        for name in plan.called:
            work = ctx.works.get(name)
            m = getattr(work, "m", None)
            if isinstance(m, np.ndarray) and m.dtype == np.int8 and m.ndim == 1:
                self.mode_start[name] = k
                k += m.size
        self.n_modes = k
        self.fallbacks = {}
        self.nan_errors = set()
        self._memo = None
        #: numba: the signals ``_f`` keeps in ``MEMO[1:]`` (see :meth:`memo_blocks`)
        self.memo_signals = []
        # numba: the memory arrays of blocks with a compiled form of their memory
        self.memory_start, self.packers, k = {}, [], 0
        #: numba: ``(dtype name, ndim)`` of each memory array (the frame's views)
        self.memory_types = []
        if dialect == "numba":
            for name in plan.called:
                b = self.blocks[name]
                if b.has_hook("kernel_pack"):
                    arrays = b.kernel_pack(ctx.works[name], 0)
                    self.memory_start[name] = k
                    self.packers.append(name)
                    k += len(arrays)
                    for a in arrays:
                        self.memory_types.append(_memory_type(name, a))

    def param(self, v):
        """Source of the run's parameter ``v``: ``P[k]`` (numba), or the name ``p<k>``
        (python: a global of the module, bound to ``P[k]`` when it is loaded, which
        CPython reads several times faster than an item of a list)."""
        self.params.append(v)
        k = len(self.params) - 1
        return f"P[{k}]" if self.dialect == "numba" else f"{PARAM_PREFIX}{k}"

    def fresh(self, stem):
        self.n_fresh += 1
        return f"_{stem}{self.n_fresh}"

    # -- kernels ------------------------------------------------------------------
    def _kernel(self, fn, name, what):
        """The lines of block ``name`` for pass ``what``, or None (no kernel)."""
        if name in self.fallbacks:
            return None
        block = self.blocks[name]
        k = KernelWriter(self, fn, name, what)
        mark = (set(fn.defined), set(fn.needed), set(fn.dx_written), len(self.params))
        try:
            ok = block.kernel(k)
        except Unsupported as exc:
            ok, why = False, str(exc)
        else:
            why = "no kernel"
        if ok:
            # a signal the kernel asked for and did not write into a line is not read
            # (so the function does not load it from buf)
            asked = fn.needed - mark[1]
            if asked:
                used = set(_NAME.findall("\n".join(k.lines)))
                fn.needed = mark[1] | {j for j in asked if f"s{j}" in used}
            return k.lines
        fn.defined, fn.needed, fn.dx_written = mark[0], mark[1], mark[2]
        del self.params[mark[3]:]
        self.fallbacks[name] = why
        self.nan_errors.discard(name)
        return None

    def probe(self):
        """Find the fallback blocks (dry-run every pass of every called block)."""
        if self.plan.loops:
            raise Unsupported("an algebraic loop is solved at run time (Newton)")
        limit = UNROLL_LIMIT if self.dialect == "numba" else PY_UNROLL_LIMIT
        ops = [self.plan.batch_ops[i][0] for i, st in enumerate(self.plan.stages)
               if st.kind == "linear"] + [self.plan.deriv_op]
        big = max((op.nnz for op in ops), default=0)
        if big > limit:
            raise Unsupported(f"a fused product has {big} entries (more than {limit}: "
                              f"numpy's product is faster than {self.dialect} scalar code)")
        saved = list(self.params)
        for name in self.plan.called:
            b = self.blocks[name]
            for what in ("output", "derivative", "witness", "step"):
                if what == "output" and _constant(b):
                    continue      # computed once by the context
                if what == "derivative" and b.n_states == 0:
                    continue
                if what == "witness" and not b.n_witnesses:
                    continue
                if what == "step" and (self.dialect != "numba" or not b.has_hook("on_step")):
                    continue
                if self._kernel(_Function(self), name, what) is None:
                    break
        self.params = saved
        self.no_crossing = self._crossing_problem()
        self.loop_replays = self.no_crossing is None and self._replays_in_loop()
        self.no_loop_events = self._loop_events_problem()
        self.params = saved
        if self.dialect == "numba" and not self.ns:
            raise Unsupported("no continuous states (nothing worth compiling)")
        if self.dialect == "numba" and self.fallbacks:
            names = ", ".join(sorted(self.fallbacks))
            raise Unsupported(f"no numba kernel for {names}")

    def _crossing_problem(self):
        """Why the loop cannot pass sample hits and breakpoints itself (None: it can).

        At a breakpoint the driver lets every block with modes choose its mode;
        the loop skips that where it changes nothing (no witness changed
        activity, :attr:`~blocksim.blocks.base.Block.modes_follow_witnesses`)
        and hands the point back otherwise. numba also needs the sample-hit
        kernels of the discrete blocks.
        """
        for name in self.ctx.witness_slices:        # (every block with modes)
            if not self.blocks[name].modes_follow_witnesses:
                return f"block {name!r} chooses its mode at every breakpoint"
        if self.dialect != "numba":
            return None
        for name in self.plan.sampled:
            for what, hook in (("sample", "on_sample"), ("update", "on_update")):
                if self.blocks[name].has_hook(hook):
                    try:
                        self._hit_lines(_Function(self), name, what)
                    except Unsupported as exc:
                        return f"no numba {what} kernel for {name!r} ({exc})"
        return None

    def _replays_in_loop(self):
        """Whether the loop can schedule the replays of the points it passes itself:
        no transport delay's output reaches another delay (every replay is the last)."""
        reach = self.plan.delay_reach
        delays = {d for lst in reach.values() for d, _ in lst}
        return not any(reach.get(d) for d in delays)

    def _loop_events_problem(self):
        """Why the loop cannot handle a crossing itself (None: it can).

        It can where it schedules the replays itself and every block with
        modes has a ``"mode"`` kernel (what ``update_mode`` does, writing
        ``M``); then at a crossing the loop locates it, switches the modes and
        goes on, as the driver's ``Run._event`` does. With location off
        (numba), it switches at the accepted point past it, as
        ``Run._unlocated`` does; the python loop hands those back.
        """
        if not self.ctx.n_witnesses:
            return "no witnesses"
        if not self.locked and self.dialect != "numba":
            return "zero-crossing location is off (the python loop hands each switch back)"
        if not self.loop_replays:
            return "the loop does not schedule the replays through the delays"
        saved = list(self.params)
        try:
            self._mode_lines()
        except Unsupported as exc:
            return str(exc)
        finally:
            self.params = saved
        return None

    def _mode_lines(self):
        """Lines where every block with modes chooses its mode from its inputs,
        current in ``buf`` (the ``"mode"`` kernels, what ``update_mode`` does), in
        the context's order: the body of ``_modes``, which the loop calls (a
        function of its own: numba's compile time grows faster than the lines
        of one big function)."""
        fn = _Function(self, lists=self.lists)
        body = []
        for name in self.ctx.witness_slices:        # (every block with modes, in order)
            if name in self.fallbacks or name not in self.mode_start:
                raise Unsupported(f"block {name!r} has no mode kernel")
            block = self.blocks[name]
            k = KernelWriter(self, fn, name, "mode")
            mark = len(self.params)
            try:
                ok = block.kernel(k)
            except Unsupported:
                ok = False
            if not ok:
                del self.params[mark:]
                raise Unsupported(f"block {name!r} has no mode kernel")
            body += k.lines
        # (the states, where a kernel reads them, are in buf too: the accepted point's)
        load = self._load(fn)
        if fn.x_read:
            if self.dialect == "numba":
                load += [f"x{j} = buf[{j}]" for j in sorted(fn.x_read)]
            else:
                load = ([] if fn.needed else [f"_b = {_listed(fn)}"]) + load \
                    + [f"x{j} = _b[{j}]" for j in sorted(fn.x_read)]
        return load + body

    def _hit_lines(self, fn, name, what):
        """Lines of block ``name``'s sample hit (``what``: "sample" or "update").

        numba: the block's kernel (Unsupported without one); python: a call
        of its method (globals ``S<i>``, ``UP<i>``) after flushing its inputs.
        """
        block = self.blocks[name]
        if self.dialect == "numba":
            k = KernelWriter(self, fn, name, what)
            if not block.kernel(k):
                raise Unsupported("no kernel")
            return k.lines
        i, j = self.fallback_index(name), self.sample_index[name]
        hook = "S" if what == "sample" else "UP"
        return self._flush_inputs(fn, name) + [f"{hook}{i}(t, int(TK[{j}]), U{i}, K{i})"]

    def _flush_inputs(self, fn, name):
        """Lines writing the inputs of block ``name`` computed in ``fn`` into ``buf``
        (before a call of its methods, which read its views of ``buf``).

        Where ``buf`` is the loop's list (``fn.lists``), every input element goes
        into the context's array ``BUF`` the views belong to: those computed in
        ``fn`` from their locals, the others from the list.
        """
        plan = self.plan
        lines = []
        for p in self.blocks[name].inputs:
            sl = plan.signal_slices[plan.drivers[PortRef(name, p)]]
            for k in range(sl.start, sl.stop):
                j = self.ns + k
                if fn.lists is True:
                    lines.append(f"BUF[{j}] = " + (f"s{k}" if k in fn.defined else f"buf[{j}]"))
                elif k in fn.defined:
                    lines.append(f"buf[{j}] = s{k}")
        return lines

    # -- passes -------------------------------------------------------------------
    def _linear_rows(self, fn, op, r0, out_name):
        """``out_name(row) = sum P[k] * column`` for every row of a fused op."""
        lines = []
        m = op.dense
        rows = op.shape[0]
        if m is not None:
            entries = [[(op.c0 + c, m[r, c]) for c in np.flatnonzero(m[r])] for r in range(rows)]
        elif op.csr is not None:
            csr = op.csr
            entries = [list(zip(csr.indices[csr.indptr[r]:csr.indptr[r + 1]].tolist(),
                                csr.data[csr.indptr[r]:csr.indptr[r + 1]].tolist()))
                       for r in range(rows)]
        else:
            entries = [[] for _ in range(rows)]
        for r in range(rows):
            terms = []
            for c, v in entries[r]:
                src = f"x{c}" if c < self.ns else fn.signal(c - self.ns)
                terms.append(f"{self.param(float(v))}*{src}")
            lines.append(f"{out_name(r0 + r)} = {' + '.join(terms) if terms else '0.0'}")
        return lines

    def fallback_index(self, name):
        """Number of block ``name`` among the called blocks (names its globals)."""
        return self.plan.called.index(name)

    def _call(self, fn, name, what):
        """A fallback call of block ``name``'s method: flush its inputs, call, read back.

        The globals ``O<i>``, ``D<i>``, ``G<i>`` (the block's output,
        derivative and witness methods) and ``X<i>``, ``U<i>``, ``Y<i>``,
        ``DX<i>``, ``K<i>``, ``WV<i>`` (its views and work), ``H<i>`` (its
        ``on_step``), ``DXA`` (the context's derivative vector) and ``LOC``
        are bound by the python back end when it loads the module. An
        exception of the output or derivative method is located there, at
        the block (``LOC``: as the interpreted context's blame locates it),
        as the evaluation inside the fixed-step loop cannot be repeated.
        """
        plan, block = self.plan, self.blocks[name]
        assert fn.lists is False, "a plan with fallbacks keeps its signals in the array"
        lines = self._flush_inputs(fn, name)
        i = self.fallback_index(name)

        def located(call):
            return ["try:", f"    {call}", "except Exception as _e:",
                    f"    raise LOC(_e, {i}, t, {what!r}) from _e"]
        if what == "output":
            lines += located(f"O{i}(t, X{i}, U{i}, Y{i}, K{i})")
            for p in block.outputs:
                sl = plan.signal_slices[PortRef(name, p)]
                for k in range(sl.start, sl.stop):
                    lines.append(f"s{k} = buf.item({self.ns + k})")
                    fn.defined.add(k)
        elif what == "derivative":
            lines += located(f"D{i}(t, X{i}, U{i}, DX{i}, K{i})")
            sl = plan.state_slices[name]
            for k in range(sl.start, sl.stop):      # DXA: the context's dx
                lines.append(f"d{k} = DXA.item({k})")
                fn.dx_written.add(k)
        else:
            lines.append(f"G{i}(t, X{i}, U{i}, K{i}, WV{i})")
        return lines

    def _output_pass(self, fn, hits=False, memo=None):
        """The output pass; with ``hits`` each sampled block's ``on_sample`` runs
        just before its output where its flag ``HF[j]`` is set (as
        :meth:`Context.major` does at a sample hit). With ``memo`` (a list), the
        lines of the blocks of :meth:`memo_blocks` go there instead, and their
        signals into ``self.memo_signals``."""
        plan = self.plan
        lines = []
        memoized = self.memo_blocks() if memo is not None else ()
        pending = dict(self.sample_index) if hits else {}
        for idx, st in enumerate(plan.stages):
            if st.kind == "linear":
                op, r0, _ = plan.batch_ops[idx]
                lines += self._linear_rows(fn, op, r0, lambda k: _def(fn, k))
                continue
            if st.block in pending:
                lines += self._sample_lines(fn, st.block, pending.pop(st.block))
            b = self.blocks[st.block]
            if _constant(b):
                continue          # computed once by the context, read from buf
            before = (set(fn.defined), set(fn.needed))
            kern = self._kernel(fn, st.block, "output")
            if kern is None:
                lines += self._call(fn, st.block, "output")
                continue
            if st.block in memoized:
                if fn.needed != before[1] or len(st.ports) < len(b.outputs):
                    raise RuntimeError(f"internal error: block {st.block!r} declares "
                                       "outputs_of_time and its kernel reads a signal")
                memo += kern
                self.memo_signals += sorted(fn.defined - before[0])
                continue
            if len(st.ports) < len(b.outputs):
                kern = self._stage_lines(fn, kern, st.ports, before)
            lines += kern
        for name, j in pending.items():
            lines += self._sample_lines(fn, name, j)
        return lines

    def memo_blocks(self):
        """numba: the blocks whose outputs ``_f`` keeps per stage time (a memo).

        Those declaring :attr:`Block.outputs_of_time` with a kernel, no sample
        hits, modes, states or feedthrough. Besides the time, their values
        depend on their memory only, so the memo is forgotten wherever memory
        may change: in ``_step`` and ``_upd`` and at each call of the loop from
        Python (the frame's ``MEMO[0]``, the time of the values kept, is then
        NaN). Within a rk4 step the two midpoint stages share a time, and the
        last stage and the accepted point another: half the evaluations.
        """
        if self.dialect != "numba":
            return set()
        if self._memo is None:
            self._memo = set()
            for name in self.plan.called:
                b = self.blocks[name]
                if type(b).outputs_of_time and name not in self.sample_index \
                        and name not in self.mode_start and not b.n_states \
                        and not b.feedthrough() and not _constant(b) \
                        and name not in self.fallbacks:
                    self._memo.add(name)
        return self._memo

    def _stage_lines(self, fn, lines, ports, before):
        """The lines of a block's output kernel that compute ``ports`` only.

        A block whose outputs fall into several stages (its feedthrough differs
        per port) is written once per stage; its kernel writes every output,
        each stage keeps what its own ports need (backward liveness over the
        kernel's assignments). What is dropped would be computed again in its
        own stage, so the values do not change; the dropped reads of signals
        not current yet leave ``fn.needed``. Kernels with other statements than
        plain assignments are kept whole.
        """
        parsed = [_ASSIGN.match(ln) for ln in lines]
        if not all(parsed):
            return lines
        defined0, needed0 = before
        sl = self.plan.signal_slices
        live = {f"s{k}" for p in ports for k in range(sl[p].start, sl[p].stop)}
        kept = []
        for m in reversed(parsed):
            target, expr = m.group(1), m.group(2)
            if target not in live:
                continue
            kept.append(m.group(0))
            live.discard(target)
            live.update(_NAME.findall(expr))
        kept.reverse()
        used = set(_NAME.findall("\n".join(kept)))
        fn.defined = defined0 | {k for k in fn.defined - defined0 if f"s{k}" in used}
        fn.needed = needed0 | {k for k in fn.needed - needed0 if f"s{k}" in used}
        return kept

    def _sample_lines(self, fn, name, j):
        if not self.blocks[name].has_hook("on_sample"):
            return []
        return [f"if HF[{j}]:"] + ["    " + ln for ln in self._hit_lines(fn, name, "sample")]

    def _deriv_pass(self, fn):
        plan = self.plan
        lines = self._linear_rows(fn, plan.deriv_op, 0, lambda k: _dx(fn, k))
        for name in plan.called:
            if self.blocks[name].n_states == 0:
                continue
            kern = self._kernel(fn, name, "derivative")
            lines += kern if kern is not None else self._call(fn, name, "derivative")
        return lines

    def _witness_pass(self, fn):
        lines = []
        for name in self.ctx.witness_slices:
            if not self.blocks[name].n_witnesses:
                continue
            kern = self._kernel(fn, name, "witness")
            lines += kern if kern is not None else self._call(fn, name, "witness")
        return lines

    def _load(self, fn, states=None):
        """Lines loading the states (from ``buf`` or ``y``; None: given otherwise) and
        the signals ``fn`` reads.

        Plain Python reads ``buf`` once as a list of floats (numpy scalars are
        several times slower in arithmetic).
        """
        ns = self.ns
        need = sorted(fn.needed)
        load_x = states is not None and ns > 0
        names = ", ".join(f"x{i}" for i in range(ns)) + ("," if ns == 1 else "")
        if self.dialect == "numba":
            return ([f"x{i} = {states}[{i}]" for i in range(ns) if load_x]
                    + [f"s{k} = buf[{ns + k}]" for k in need])
        lines = []
        if need or (load_x and states == "buf"):
            lines.append(f"_b = {_listed(fn)}")
        if load_x:
            lines.append(f"{names} = _b[:{ns}]" if states == "buf"
                         else f"{names} = {states}.tolist()")
        return lines + [f"s{k} = _b[{ns + k}]" for k in need]

    def function(self, kind):
        """Source lines of generated function ``kind``."""
        ns = self.ns
        fn = _Function(self, lists="either" if kind == "witness" and self.lists else False)
        head = []
        if kind == "outputs":
            body = self._output_pass(fn)
            tail = [f"buf[{ns + k}] = s{k}" for k in sorted(fn.defined)]
            sig = "outputs(t, buf, P, M)"
        elif kind == "rhs":
            body = self._output_pass(fn) + self._deriv_pass(fn)
            if self.fallbacks and ns:
                head.append(f"buf[:{ns}] = y")
            tail = [f"dx[{k}] = d{k}" for k in sorted(fn.dx_written)]
            sig = "rhs(t, y, buf, dx, P, M)"
        elif kind == "derivs":
            body = self._deriv_pass(fn)
            tail = [f"dx[{k}] = d{k}" for k in sorted(fn.dx_written)]
            sig = "derivs(t, buf, dx, P, M)"
        else:
            body = self._witness_pass(fn)
            tail = []
            sig = "witness(t, buf, w, P, M)"
            if self.dialect == "numba":
                return self._pass("witness", self._load(fn, "buf") + body)
        head += self._load(fn, "y" if kind == "rhs" else "buf")
        # (numba's witness is called from its loop only)
        return self._def(sig, head + body + tail + ["return 0"], internal=kind == "witness")

    # -- the fixed-step loop --------------------------------------------------------
    #: Longest tuple display written at once: CPython builds longer ones through a
    #: list (past 30 items), which numba's bytecode front end can fail on.
    TUPLE_CHUNK = 24

    def _tuple(self, items):
        n = self.TUPLE_CHUNK
        if len(items) > n:
            return " + ".join(self._tuple(items[i:i + n]) for i in range(0, len(items), n))
        return "(" + ", ".join(items) + ("," if len(items) == 1 else "") + ")"

    def _state_function(self):
        """``_f``: the derivative at the state ``X``, every signal on the way.

        python: ``_f(t, X, P, M, buf, store, TK, HF)`` returns the
        derivative tuple of the state tuple ``X``; numba: the pass ``_f(t, xa,
        da, fa)`` (a ``cfunc``: the addresses of the state, the derivative and
        the frame) writes it into the array at ``da`` from the array at ``xa``
        (a loop over arrays compiles much faster than tuples); the fixed-step
        loop and the adaptive solver's RHS (``loop_generic.rhs_at``, through
        its address) both call it. With ``store`` (numba: the frame's
        :data:`FRAME_STORE`) the states and every signal are also written into
        ``buf`` (an accepted point: one pass gives the outputs and ``k1``). Where
        the loop passes sample hits, the blocks flagged in ``HF`` sample first (as
        :meth:`Context.major` does at a hit); the stages pass no flags.
        """
        ns = self.ns
        numba = self.dialect == "numba"
        fn = _Function(self, lists=self.lists)
        hits = self.no_crossing is None and bool(self.sample_index)
        memo = [] if numba else None
        body = self._output_pass(fn, hits, memo)
        if memo:
            # the values at the time MEMO[0] again, else evaluated and kept
            kept = self.memo_signals
            body = (["if t == MEMO[0]:"]
                    + [f"    s{k} = MEMO[{j + 1}]" for j, k in enumerate(kept)]
                    + ["else:"] + ["    " + ln for ln in memo] + ["    MEMO[0] = t"]
                    + [f"    MEMO[{j + 1}] = s{k}" for j, k in enumerate(kept)]
                    + body)
        body += self._deriv_pass(fn)
        if numba:      # (the frame's views are added below, those the lines use)
            head = ([f"X = carray(frame_pointer(xa), ({ns},), np.float64)",
                     f"D = carray(frame_pointer(da), ({ns},), np.float64)"]
                    + [f"x{i} = X[{i}]" for i in range(ns)])
        else:
            head = [", ".join(f"x{i}" for i in range(ns)) + ("," if ns == 1 else "") + " = X"]
        if self.fallbacks:
            head.append(f"buf[:{ns}] = X")
        head += self._load(fn)
        store = ([] if self.fallbacks else [f"buf[{i}] = x{i}" for i in range(ns)]) \
            + [f"buf[{ns + k}] = s{k}" for k in sorted(fn.defined)]
        if numba:
            # (the store flag is read from the frame at run time: as an argument it
            # would be a literal at each call, and numba would compile _f twice)
            store = [f"if F[{FRAME_STORE}] != 0:"] + ["    " + ln for ln in store] \
                if store else []
            ret = [f"D[{i}] = d{i}" for i in range(ns)] + ["return 0"]
            lines = head + body + store + ret
            return self._def("_f(t, xa, da, fa)", self._frame_views(lines) + lines,
                             cfunc=_F_SIG)
        else:
            store = ["if store:"] + ["    " + ln for ln in store]
            ret = [f"return {self._tuple([f'd{i}' for i in range(ns)])}"]
            sig = "_f(t, X, P, M, buf, store, TK, HF)"
        return self._def(sig, head + body + store + ret, internal=True)

    def _frame_views(self, body):
        """The first lines of a numba pass of ``body``: the arrays it names, views of the
        frame at ``fa`` (only those: numba types and lowers every view it is given,
        and a plan packing 33 memory arrays gave each pass 41)."""
        used = set(_NAME.findall("\n".join(body)))
        lines = []
        for j, (a, dtype) in enumerate((("buf", "float64"), ("P", "float64"), ("M", "int8"),
                                        ("TK", "int64"), ("HF", "int8"), ("w", "float64"),
                                        ("MEMO", "float64"))):
            if a in used:
                lines.append(f"{a} = carray(frame_pointer(F[{2 * j}]), (F[{2 * j + 1}],), "
                             f"np.{dtype})")
        for j, (dtype, ndim) in enumerate(self.memory_types):
            if f"A{j}" in used:
                o = FRAME_HEAD + 3 * j
                shape = f"(F[{o + 1}],)" if ndim == 1 else f"(F[{o + 1}], F[{o + 2}])"
                lines.append(f"A{j} = carray(frame_pointer(F[{o}]), {shape}, np.{dtype})")
        if not lines:
            return []
        return [f"F = carray(frame_pointer(fa), ({FRAME_HEAD + 3 * len(self.memory_types)},), "
                "np.int64)"] + lines

    def _update_function(self):
        """``_upd(t, buf, P, M, TK, HF)``: ``on_update`` of the flagged blocks
        (signals current in ``buf``), then their ticks advance."""
        fn = _Function(self, lists=self.lists)
        body = []
        for name, j in self.sample_index.items():
            lines = self._hit_lines(fn, name, "update") \
                if self.blocks[name].has_hook("on_update") else []
            body += [f"if HF[{j}]:"] + ["    " + ln for ln in lines] + [f"    TK[{j}] += 1"]
        if self.dialect == "numba":
            return self._pass("_upd", self._forget() + self._load(fn) + body)
        return self._def("_upd(t, buf, P, M, TK, HF)", self._load(fn) + body + ["return 0"],
                         internal=True)

    def _pass(self, name, lines):
        """numba: the pass ``name(t, fa)`` of ``lines`` over its frame (a ``cfunc``)."""
        return self._def(f"{name}(t, fa)", self._frame_views(lines) + lines + ["return 0"],
                         cfunc=_PASS_SIG)

    def _def(self, sig, lines, internal=False, cfunc=None):
        """A function ``def sig:`` of ``lines`` (jitted, cached, numpy's float
        semantics in the numba dialect; ``internal``: called from compiled code
        only, so numba builds no Python entry point for it; ``cfunc``: a numba
        ``cfunc`` of that signature, which the loop of
        :mod:`~blocksim.compile.loop_generic` takes as an argument)."""
        deco = []
        if cfunc is not None:
            deco = [f"@cfunc({cfunc!r}, cache=True, error_model='numpy')"]
        elif self.dialect == "numba":
            extra = ", no_cpython_wrapper=True" if internal else ""
            deco = [f"@njit(cache=True, error_model='numpy'{extra})"]
        return deco + [f"def {sig}:"] + ["    " + ln for ln in lines]

    def _step_lines(self, method):
        """Statements computing ``xn`` (the state at ``t + h``) from ``x`` and ``k1``,
        over tuples (the python loop; numba's is ``loop_generic._stages``, the
        same arithmetic element by element).

        The last stage is evaluated at ``tl`` (``t + h``, or the left limit
        of a breakpoint the step ends on).
        """
        ns = self.ns
        r = range(ns)
        if ns == 0 or method == "euler":
            # (euler has no stages; without states no stage would integrate anything)
            return [f"xn = {self._tuple([f'k1[{i}] * h + x[{i}]' for i in r])}"]
        f = "P, M, buf, False, TK, HZ"
        if method == "heun":
            k2 = self._tuple([f"k1[{i}] * h + x[{i}]" for i in r])
            return [f"k2 = _f(tl, {k2}, {f})",
                    "xn = " + self._tuple([f"(k1[{i}] + k2[{i}]) * (0.5 * h) + x[{i}]"
                                           for i in r])]

        def tup(k, h):
            return self._tuple([f"{k}[{i}] * {h} + x[{i}]" for i in r])
        return [f"k2 = _f(t + hh, {tup('k1', 'hh')}, {f})",
                f"k3 = _f(t + hh, {tup('k2', 'hh')}, {f})",
                f"k4 = _f(tl, {tup('k3', 'h')}, {f})",
                "h6 = h / 6.0",
                "xn = " + self._tuple([f"(k1[{i}] + 2.0 * k2[{i}] + 2.0 * k3[{i}] + k4[{i}]) * h6"
                                       f" + x[{i}]" for i in r])]

    def _step_function(self):
        """numba: the pass ``_step(t, fa)``, the ``on_step`` kernels at an accepted point."""
        fn = _Function(self)
        body = []
        for name in self.ctx.on_step_blocks:
            kern = self._kernel(fn, name, "step")
            if kern is None:
                raise Unsupported(f"block {name!r} has step memory and no numba kernel")
            body += kern
        return self._pass("_step", self._forget() + self._load(fn) + body)

    def _forget(self):
        """numba: the line forgetting ``_f``'s memo (memory changes after it)."""
        return ["MEMO[0] = math.nan"] if self.memo_blocks() else []

    def _hook_lines(self):
        """Python dialect: the ``on_step`` hooks of the accepted step (calls of the
        blocks' methods; where the loop keeps its signals in a list, the block's
        states and inputs go into the array its views belong to first)."""
        lines = []
        plan = self.plan
        for name in self.ctx.on_step_blocks:
            i = self.plan.called.index(name)
            if self.lists:
                sx = plan.state_slices[name]
                lines += [f"BUF[{j}] = buf[{j}]" for j in range(sx.start, sx.stop)]
                lines += self._flush_inputs(_Function(self, lists=True), name)
            lines.append(f"H{i}(t, X{i}, U{i}, K{i})")
        return lines

    def _next_boundary(self):
        """Lines setting ``se``, the next point the loop must land on, and ``sm``
        (its left limit): a sample hit, a pending breakpoint ``BP[ib]`` or ``t_stop``
        (``loop_kernels.next_stop``, with the hits' times indexed by ``TI``: the
        table :meth:`module` makes first)."""
        lines = (["se = next_stop(t_stop, P, TK, TI, BP, ib, nbp)"] if self.no_crossing is None
                 else ["se = t_stop"])
        return lines + ["sm = math.nextafter(se, -math.inf)"]

    def _tick_table(self):
        """``TI``: per sampled block ``j``, the indices in ``P`` of its offset and period
        (its next hit at ``P[TI[j, 0]] + TK[j] * P[TI[j, 1]]``, as ``Context.due_hits``
        computes it; both values entered once)."""
        if self._ticks is None:
            rows = []
            for name in self.plan.sampled:
                period, offset = self.blocks[name].sample_time
                rows.append((len(self.params), len(self.params) + 1))
                self.param(float(offset))
                self.param(float(period))
            self._ticks = np.array(rows, dtype=np.int64).reshape(-1, 2)
        return self._ticks

    def advance(self, method, events=False):
        """``advance`` of the python module: plain fixed steps of ``method``, through
        sample hits and breakpoints (numba's, the same for every plan, is
        :func:`blocksim.compile.loop_generic.advance`).

        With ``events``, the loop also handles its located crossings itself
        (:meth:`_event_lines`; at most ``EVT.size`` of them, then it hands the
        next back: status 3).

        Steps land on the grid and on every sample hit and pending breakpoint
        ``BP`` before ``t_stop``. At such a point the loop does what the
        driver does there (the left limits and ``on_step``, the sample hits
        before each output, ``on_step`` again, ``on_update``) and records its
        time in ``BT``; the driver replays it through the transport delays
        afterwards, so ``t_stop`` is at most the first such point plus the
        shortest delay. Where the plan cannot (:attr:`Source.no_crossing`) or
        ``t_stop`` is the segment's end, the loop stops before the step onto
        it.

        Returns ``(t, n, steps, row, k_out, status, nb)``; status 1: the next
        step reaches ``t_stop`` (or past ``max_n``: 0), 2: an output time falls
        inside the next step, 3: a witness changed activity, 4: a non-finite
        value (the step of 2-4 is not accepted: the driver takes it); 5: the
        step onto a breakpoint is accepted and its sample hits taken, but a
        witness changed activity there or a value is non-finite: the driver
        finishes that point (modes, ``on_step``, ``on_update``); 8: with location
        off, the step is accepted and ``on_step`` called, and only then a witness
        changed activity: the driver counts the switch and finishes the point.
        ``nb``: the breakpoints passed, in ``BT[:nb]``.
        """
        ns = self.ns
        nw = self.ctx.n_witnesses
        cross = self.no_crossing is None
        events = events and self.no_loop_events is None
        hooks = self._hook_lines()
        r = range(ns)
        # (modes change only at the loop's own crossings: Python ints, written
        # back into the context's array MA at the end)
        load = (["x = tuple(y_arr.tolist())", "k1 = tuple(k1_arr.tolist())"]
                + (["MA = M"] if events else [])
                + ["M = M.tolist()",
                   # Python floats throughout (numpy scalars are several times slower)
                   "t, t_stop, dt, grid0, snap = float(t), float(t_stop), float(dt), "
                   "float(grid0), float(snap)"])
        ev = "P, M, buf, True, TK, {flags}"
        accept = ["x = xn"]
        take_k1 = ["k1 = k1n"]
        store = ([f"y_arr[{i}] = x[{i}]" for i in r] + [f"k1_arr[{i}] = k1[{i}]" for i in r]
                 + (["MA[:] = M"] if events else []))
        finite = "math.isfinite(sum(buf))" if self.lists else "math.isfinite(_sum(buf))"
        if self.lists:
            load += ["LIL = LI.tolist()", "take = itemgetter(*LIL) if LIL else _nothing"]
        log = (["if every or (k_out < n_out and abs(out_t[k_out] - t) <= snap):",
                "    LT[row] = t if every else out_t[k_out]",
                "    LD[row] = take(buf)" if self.lists else "    LD[row] = buf[LI]",
                "    row += 1", "    if not every:", "        k_out += 1"])
        keep_w = [f"for i in range({nw}):", "    wp[i] = w[i]"] if nw else []

        def call_f(t, flags, state="xn"):
            return f"k1n = _f({t}, {state}, {ev.format(flags=flags)})"

        def changed(status):
            if not nw:
                return []
            return ([f"for i in range({nw}):",
                     "    if (w[i] > 0.0) != (wp[i] > 0.0):",
                     f"        status = {status}"])

        replays = self.loop_replays

        def replay(table, row):
            # the replays of one origin (table[row]: its delays' taus, NaN for none,
            # then their numbers) into the pending breakpoints BP[ib:nbp], as
            # _Breakpoints.discontinuity schedules them (up to t_final)
            return [f"nbp, full = replays({table}, {row}, t, tfin, BP, BD, BR, ib, nbp)",
                    "if full:", "    status = 7"]

        passing = (["while ib < nbp and BP[ib] <= t + snap:"]
                   + (["    " + ln for ln in replay("BR", "ib")] if replays else [])
                   + ["    ib += 1"])
        hit_replays = []
        if replays and self.sample_index:
            hit_replays = (["for j in range(HF.size):", "    if HF[j]:"]
                           + ["        " + ln for ln in replay("RS", "j")])
        # te is a breakpoint: after the left limits (as the driver's
        # outputs_left), what Context.major does there
        boundary = (hooks
                    + ["hit_flags(HF, P, TK, TI, t, snap)"]
                    + [call_f("t", "HF", "x")]         # (x: the state accepted)
                    + (["witness(t, buf, w, P, M)"] if nw else [])
                    + changed(5)
                    + [f"if not {finite}:", "    status = 5",
                       "if status == 5:",
                       "    n = int(math.floor((t - grid0 + snap) / dt)) + 1",
                       "    break"]
                    + hooks
                    + (["_upd(t, buf, P, M, TK, HF)"] if self.sample_index else [])
                    + hit_replays
                    + ["BT[nb] = t",
                       "nb += 1"]
                    + passing
                    + ["n = int(math.floor((t - grid0 + snap) / dt)) + 1"]
                    + self._next_boundary()) if cross else ["pass"]
        crossing = (self._event_lines(hooks, log, keep_w, finite) if events
                    else ["    " + ln for ln in changed(3)]
                    + (["    if status == 3:", "        break"] if nw else []))
        # location off, each switch handed back: one that shows at the accepted point
        # only after on_step (a rate limiter's witnesses read its last point) is
        # handed back accepted (status 8), as the driver's Run._unlocated sees it
        after_hooks = ((["witness(t, buf, w, P, M)"] + changed(8)
                        + ["if status == 8:", "    break"])
                       if not events and not self.locked and hooks and nw else [])
        body = (load + ["steps = 0", "status = 0", "n_out = out_t.size", "nb = 0", "ib = 0",
                        "nbp = nbp0", "nev = 0"]
                + (["loc = 0", "la = lb = fa = fb = width = 0.0", "side = since = lit = 0",
                    "sg = WB[0]"] if events else [])
                + self._next_boundary())
        loop = (["while steps < max_n:",
                 "    if status == 7:",
                 "        break"]
                + (["    if loc == 0:"] if events else ["    if True:"])
                + ["        tg = grid0 + n * dt",
                   "        bound = False",
                   "        if tg >= se - snap:",
                   "            if se >= t_stop - snap:",
                   "                status = 1",
                   "                break",
                   "            te = se",
                   "            bound = True",
                   "        else:",
                   "            te = tg",
                   "        if not every and k_out < n_out and out_t[k_out] < te - snap:",
                   "            status = 2",
                   "            break"]
                + (self._query_lines() if events else [])
                + ["    h = te - t",
                   "    hh = 0.5 * h",
                   "    tl = t + h",
                   "    if bound and tl >= se:",
                   "        tl = sm"]
                + ["    " + ln for ln in self._step_lines(method)]
                + ["    " + call_f("sm if bound else te", "HZ")]
                + (["    witness(te, buf, w, P, M)"] if nw else [])
                + crossing
                + [f"    if not {finite}:",
                   "        status = 4",
                   "        break",
                   "    t = te"]
                + ["    " + ln for ln in accept]
                + ["    steps += 1",
                   "    if bound:"]
                + ["        " + ln for ln in boundary]
                + ["    else:",
                   "        n += 1"]
                + ["        " + ln for ln in hooks + after_hooks]
                + ["    " + ln for ln in log + keep_w + take_k1])
        body += self._listed_loop(loop, ["buf", "w", "wp"]) + store \
            + ["return t, n, steps, row, k_out, status, nb, nev, ib, nbp"]
        sig = ("advance(t, n, t_stop, dt, grid0, snap, max_n, y_arr, k1_arr, buf, w, wp, P, "
               "M, out_t, k_out, every, LT, LD, LI, row, TK, HF, BP, BT, WK, HZ, nbp0, tfin, "
               "BR, BD, RW, RS, EVT, EW, EM, BB, WB, TI)")
        return self._def(sig, body)

    def _listed_loop(self, lines, arrays):
        """``lines`` over Python lists of the ``arrays`` (python dialect, no fallback:
        :attr:`lists`), written back into the arrays however the lines end; else
        ``lines`` as they are."""
        if not self.lists:
            return lines
        kept = ", ".join(a.upper() for a in arrays)
        names = ", ".join(arrays)
        return ([f"{kept} = {names}",
                 f"{names} = " + ", ".join(f"{a}.tolist()" for a in arrays),
                 "try:"]
                + ["    " + ln for ln in lines]
                + ["finally:"]
                + [f"    {a.upper()}[:] = {a}" for a in arrays])

    def _query_lines(self):
        """The head of a pass of the loop that locates a crossing (``loc`` 1: the
        next Illinois point of the bracket ``(la, lb]``, as ``locate`` takes it;
        ``loc`` 2: the bracket's end ``lb``, where the crossing is taken)."""
        return ["    else:",
                "        bound = False",
                "        if loc == 1:",
                "            te, since, width = illinois_point(la, lb, fa, fb, since, width, "
                "snap)",
                "        else:",
                "            te = lb"]

    def _event_lines(self, hooks, log, keep_w, finite):
        """The loop's own crossings (inside the while loop, after a pass's witnesses).

        As the driver's ``Run._event`` with the generated ``locate``: a witness
        changing activity in a step starts a location (``loc`` 1): each later
        pass takes the step from the accepted point again to the next point of
        the bracket, with the same arithmetic as ``locate`` (no second copy of
        the stages); at the bracket's end
        (``loc`` 2) the point is accepted and the loop does what
        ``Context.major`` does there (the left limits and ``on_step``, the
        outputs, the modes chosen until the signals settle, ``on_step``
        again), logs it, schedules its replays through the delays and
        restarts the fixed steps from it. ``EVT[e]`` gets the time and
        ``EW[e]`` the witnesses' activity before (``[:nw]``) and at it
        (``[nw:]``); the driver records the events after the loop. The step
        is handed back (status 3) when the crossing falls on the next
        breakpoint (within ``snap``) or ``EVT`` is full; a step onto a
        breakpoint with a crossing inside is cut at the crossing, and the
        breakpoint stays pending. The location's arithmetic is
        :mod:`~blocksim.compile.loop_kernels`' (in both dialects).
        """
        nw = self.ctx.n_witnesses
        n_moded = len(self.ctx.witness_slices)
        same = ["eq = buf == BB",
                "same = bool(eq.all()) or bool(np.all(eq | (np.isnan(buf) & "
                "np.isnan(BB))))"]
        keep = ["BB[:] = buf"]
        settle_f = "k1 = _f(t, x, P, M, buf, True, TK, HZ)"
        accept = ["x = xn"]
        # modes and outputs until the signals settle (Context._settle_modes), one
        # call site of _f; the last gives k1. (The pass onto the point computed its
        # outputs with the old modes: they stand for the left limits there, which
        # differ from them by the time's last bit only.)
        settle = (["it = 0", "while True:"]
                  + ["    " + ln for ln in keep]
                  + ["    _modes(t, buf, P, M)"]
                  + ["    " + settle_f, "    it += 1"]
                  + ["    " + ln for ln in same]
                  + ["    if same or it == " + str(n_moded + 1) + ":", "        break"])
        locating = ["if loc == 1:",
                    f"    g = masked_max(EM, sg, w, {nw})",
                    f"    hit = masked_changed(EM, w, wp, {nw})",
                    "    la, lb, fa, fb, side, since, width = illinois_update(",
                    "        hit, g, te, la, lb, fa, fb, side, since, width)",
                    "    lit += 1",
                    "    if lb - la <= snap or lit >= 200:",
                    "        loc = 2",
                    "    continue"]
        taking = (["if loc == 2:",
                   "    loc = 0",
                   "    if lb >= se - snap:",
                   "        status = 3",
                   "        break",
                   f"    record_event(EW, nev, w, wp, {nw})",
                   "    EVT[nev] = te",
                   "    nev += 1",
                   "    steps += 1",
                   "    t = te"]
                  + ["    " + ln for ln in accept + hooks + settle + hooks]
                  + [f"    if not {finite}:",
                     "        status = 6",
                     "        break"]
                  + ["    " + ln for ln in log]
                  + ["    witness(t, buf, w, P, M)"]
                  + ["    " + ln for ln in keep_w]
                  + [f"    nbp, full = event_replays(EW, nev - 1, {nw}, RW, t, tfin, BP, BD, BR, "
                     "ib, nbp)",
                     "    if full:",
                     "        status = 7"]
                  + ["    n = int(math.floor((t - grid0 + snap) / dt)) + 1"]
                  + ["    " + ln for ln in self._next_boundary()]
                  + ["    continue"])
        start = [f"if any_changed(w, wp, {nw}):",
                 "    if nev >= EVT.size:",
                 "        status = 3",
                 "        break",
                 f"    fa, fb = start_location(EM, sg, w, wp, {nw})",
                 "    la = t",
                 "    lb = te",
                 "    side = 0",
                 "    since = 0",
                 "    lit = 0",
                 "    width = lb - la",
                 "    loc = 2 if lb - la <= snap else 1",
                 "    continue"]
        return ["    " + ln for ln in locating + taking + start]

    def locate(self, method):
        """``locate``: the driver's location of a crossing (``Run._locate``) in
        generated code, on the last fixed step taken again shorter.

        ``locate(ta, xa, k1a, tb, wa, wb, mask, tol, se, sm, buf, w, xb, P, M,
        A, TK, HZ)``: Illinois on ``g``, the largest of the crossing witnesses
        (``mask``) signed to rise through 0, with a bisection whenever three
        iterations did not halve the bracket, until it is shorter than
        ``tol``. Returns the bracket's right end; ``xb`` gets the state there,
        ``buf`` and ``w`` its signals (left limits) and witnesses. The same
        arithmetic as the driver's, step for step (numba's is ``loop_generic.locate``).
        """
        nw = self.ctx.n_witnesses
        restep = (["t = ta", "h = tq - t", "hh = 0.5 * h", "tl = t + h",
                   "if tl >= se:", "    tl = sm"] + self._step_lines(method))

        def copy(src, out):
            return [f"{out} = {src}"]

        def dense(tq, out):
            # the step from (ta, xa) taken again to tq, into out
            return [f"tq = {tq}"] + restep + copy("xn", out)

        def g_of(wv):
            return [f"g = masked_max(mask, sg, {wv}, {nw})"]

        def at(tq, xv):     # outputs_left and the witnesses at tq
            return ["tc_l = tq_l = " + tq, "if tq_l >= se:", "    tc_l = sm",
                    f"_f(tc_l, {xv}, P, M, buf, True, TK, HZ)",
                    "witness(tq_l, buf, w, P, M)"]

        head = ["x = tuple(xa.tolist())", "k1 = tuple(k1a.tolist())",
                "M = M.tolist() if hasattr(M, 'tolist') else M",   # (the loop's list)
                "ta, tb, tol, se, sm = float(ta), float(tb), float(tol), float(se), "
                "float(sm)", "mask = mask.tolist()", "wa = wa.tolist()",
                "wb = wb.tolist()", f"sg = [0.0] * {nw}"]
        body = (head
                + [f"for i in range({nw}):",
                   "    sg[i] = -1.0 if wa[i] > 0.0 else 1.0",
                   "a = ta", "b = tb"]
                + g_of("wa") + ["fa = g"] + g_of("wb") + ["fb = g"]
                + dense("tb", "xbt")
                + ["side = 0", "since = 0", "width = b - a",
                   "for _it in range(200):",
                   "    if b - a <= tol:",
                   "        break",
                   "    tc, since, width = illinois_point(a, b, fa, fb, since, width, tol)"]
                + ["    " + ln for ln in dense("tc", "xc") + at("tc", "xc") + g_of("w")]
                + [f"    hit = masked_changed(mask, w, wa, {nw})",
                   "    if hit:"]
                + ["        " + ln for ln in copy("xc", "xbt")]
                + ["    a, b, fa, fb, side, since, width = illinois_update(",
                   "        hit, g, tc, a, b, fa, fb, side, since, width)"]
                + at("b", "xbt") + ["xb[:] = xbt", "return b"])
        body = body[:len(head)] + self._listed_loop(body[len(head):], ["buf", "w"])
        return self._def("locate(ta, xa, k1a, tb, wa, wb, mask, tol, se, sm, buf, w, xb, "
                         "P, M, TK, HZ)", body)

    def module(self, method=None):
        self.probe()
        # plain Python keeps the loop's signals in a list where no block's
        # methods read them from the array in between (no fallback)
        self.lists = self.dialect == "python" and not self.fallbacks
        self._tick_table()      # (first: no kernel's failure takes its entries back)
        parts = [f'"""Generated by blocksim for one plan ({self.dialect} back end)."""',
                 "import math"]
        jit = self.dialect == "numba"
        if jit:
            parts += ["import numpy as np", "from numba import carray, cfunc, njit",
                      "from blocksim.compile.loop_jit import frame_pointer"]
        else:
            parts += ["from operator import itemgetter", "import numpy as np",
                      "_sum = np.add.reduce", "", "", "def _nothing(b):", "    return 0.0", ""]
        # the helpers of emitted expressions (blocksim.expr.emit_runtime)
        parts += ["from blocksim.expr.emit_runtime import runtime_namespace as _rtn",
                  f"globals().update(_rtn(jit={jit}))"]
        if not jit:      # (the python loop's plan-independent pieces; numba's loop is
            #            loop_generic's)
            parts.append("from blocksim.compile.loop_kernels import "
                         + ", ".join(loop_kernels.__all__))
        helpers = {}
        for name in self.plan.called:
            if name not in self.fallbacks:
                helpers.update(type(self.blocks[name]).kernel_functions)
        for alias, where in sorted(helpers.items()):
            module, func = where.split(":")
            parts.append(f"from {module} import {func} as _{alias}_src")
            parts.append(f"{alias} = njit(cache=True, no_cpython_wrapper=True)(_{alias}_src)"
                         if self.dialect == "numba" else f"{alias} = _{alias}_src")
        parts.append("")
        self.has_advance = False
        self.no_advance = "no fixed-step method" if method is None else "no continuous states"
        if self.dialect == "numba":
            # Only what runs many times is compiled, and of it only what depends on
            # the plan: its passes, cfuncs compiled when the module is imported. ``_f``
            # is also an adaptive solver's RHS (loop_generic.rhs_at); with a method,
            # the loop's other passes too (the same for every method; an adaptive run
            # takes this module where it is compiled already, see backends). The
            # python module serves the rest. (numba plans have states: probe.)
            parts += self._state_function() + [""]
            if method is not None:
                try:
                    step = self._step_function() if self.ctx.on_step_blocks else None
                    upd = self._update_function() \
                        if self.no_crossing is None and self.sample_index else None
                    modes = self._pass("_modes", self._mode_lines()) \
                        if self.no_loop_events is None else None
                    self.has_advance = True
                except Unsupported as exc:
                    self.no_advance = str(exc)
            if self.has_advance:
                parts += self.function("witness") + [""]
                for name, part in (("_step", step), ("_upd", upd), ("_modes", modes)):
                    parts += (part or self._pass(name, [])) + [""]
        else:
            for kind in ("outputs", "rhs", "derivs", "witness"):
                parts += self.function(kind) + [""]
            if method is not None and self.ns:
                try:
                    loop = [self._state_function(), self._update_functions(),
                            self._advance(method)]
                except Unsupported as exc:
                    self.no_advance = str(exc)
                else:
                    for part in loop:
                        parts += part + [""]
                    self.has_advance = True
                    if self.ctx.n_witnesses:
                        parts += self.locate(method) + [""]
        no_advance = None if self.has_advance else self.no_advance
        text = "\n".join(parts)
        src = Source(text + "\n", np.array(self.params, dtype=float),
                     dict(self.fallbacks), self.dialect, self.n_modes, self.mode_start,
                     no_advance, self.packers,
                     self.no_crossing if self.has_advance else no_advance,
                     self.loop_replays, self.no_loop_events, self._ticks, self.nan_errors)
        src.memory_types = list(self.memory_types)
        #: numba: the length of the frame's MEMO (its time, then the values kept)
        src.memo_size = 1 + len(self.memo_signals)
        # (numba: what loop_generic's loop is told of the plan)
        if self.no_loop_events is not None:
            events = 0 if self.locked or not self.ctx.n_witnesses else 3
        else:
            events = 1 if self.locked else 2
        src.loop_flags = (self.ctx.n_witnesses, events,
                          int(self.no_crossing is None), int(bool(self.ctx.on_step_blocks)),
                          int(self.no_crossing is None and bool(self.sample_index)),
                          int(bool(self.loop_replays)), len(self.ctx.witness_slices) + 1,
                          int(bool(self.nan_errors)))
        return src

    def _advance(self, method):
        """The python loop ``advance``, handling its own crossings where it can,
        after the ``_modes`` it calls then."""
        events = self.no_loop_events is None
        modes = (self._def("_modes(t, buf, P, M)", self._mode_lines() + ["return 0"],
                           internal=True) + [""]) if events else []
        return modes + self.advance(method, events=events)

    def _update_functions(self):
        """``_upd`` where the loop passes sample hits."""
        if self.no_crossing is not None or not self.sample_index:
            return []
        return self._update_function() + [""]


FRAME_STORE = 14
"""The entry of a numba pass's frame that says whether ``_f`` writes the signals into
``buf`` (1, where ``GeneratedContext._frame`` makes it; the fixed-step loop sets 0 for
the stages of a step, whose signals nothing reads)."""

FRAME_HEAD = 15
"""Entries of a numba pass's frame before its memory arrays: the addresses and sizes of
``buf, P, M, TK, HF, w, MEMO``, then :data:`FRAME_STORE` (``GeneratedContext._frame``
writes it)."""

_F_SIG = "int64(float64, uint64, uint64, uint64)"
"""numba's ``_f(t, x, d, frame)``: the addresses of the state, the derivative and the frame."""

_PASS_SIG = "int64(float64, uint64)"
"""numba's other passes, ``g(t, frame)``."""
"""Entries of a frame before its memory arrays (see ``GeneratedContext._frame``)."""


def _memory_type(name, a):
    """``(dtype name, ndim)`` of a memory array of block ``name``, which numba's ``_f``
    views through its address: C-contiguous, one or two dimensions."""
    a = np.asarray(a)
    if a.ndim not in (1, 2) or not a.flags.c_contiguous:
        raise Unsupported(f"block {name!r} packs a memory array that is not a C-contiguous "
                          f"vector or matrix (shape {a.shape})")
    return a.dtype.name, a.ndim


def _listed(fn):
    """Source of ``buf`` as a list of floats in a python function ``fn``."""
    if fn.lists == "either":
        return "buf if buf.__class__ is list else buf.tolist()"
    return "buf" if fn.lists else "buf.tolist()"


def _constant(block):
    """Whether the module leaves ``block``'s outputs to the context (computed once a run).

    Only blocks constant by their type (a Constant): one constant by its values
    (a Sine of amplitude 0) is computed like any other, so that the source, and
    numba's cache, depend on the plan's structure and not on parameter values.
    """
    return bool(type(block).constant_output)


def _def(fn, k):
    fn.defined.add(k)
    return f"s{k}"


def _dx(fn, k):
    fn.dx_written.add(k)
    return f"d{k}"


def generate(plan, ctx, dialect="python", locked=True, method=None):
    """The generated module of ``plan`` for the run-time context ``ctx``.

    Parameters
    ----------
    plan : Plan
    ctx : Context
        A fresh context of the plan (its witness layout and the blocks' mode
        arrays fix the layout of ``w`` and ``M``).
    dialect : {"python", "numba"}
    locked : bool
        Modes locked between accepted points (zero crossings on).
    method : {"euler", "heun", "rk4"}, optional
        Also generate ``advance``, the fixed-step loop of this method.

    Returns
    -------
    Source

    Raises
    ------
    Unsupported
        The plan cannot be generated in this dialect (the message says why).
    """
    return _Generator(plan, ctx, dialect, locked).module(method)
