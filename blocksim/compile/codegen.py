"""Source of the generated module of a plan: the python and numba back ends.

The module holds the plan's hot passes as straight-line code over scalar
locals (one local per state, signal and derivative element):

``outputs(t, buf, P, M, A)``
    Every signal at ``t`` from the states in ``buf``, written into ``buf``.
``rhs(t, y, buf, dx, P, M, A)``
    ``dx/dt`` at the state ``y``, written into ``dx`` (the context's own).
``derivs(t, buf, dx, P, M, A)``
    ``dx/dt`` with the signals already current in ``buf``.
``witness(t, buf, w, P, M, A)``
    The witness functions with the signals current, written into ``w``.

and, for the fixed-step methods, ``advance`` (see :mod:`.fixed_loop`).
``P`` is the float vector of the run's parameters (fused matrix entries and
the values kernels asked for: they never enter the source as text, so one
source, and one numba compilation, serves every parameter set of a
structure); ``M`` the int8 vector of the blocks' locked modes (the
``work.m`` arrays of the blocks are views of it); ``A`` stands for the
memory arrays of the numba kernels (:meth:`Block.kernel_pack`), passed as
separate arguments ``A0, A1, ...``.

Fused linear operations become one sum of products per row. A block writes
its own lines through :meth:`Block.kernel` and a :class:`KernelWriter`; a
block without a kernel is called through its Python methods on the
context's views (python back end only: numba needs a kernel for every
block, see :attr:`Source.fallbacks`).

Only this module writes source, from the plan's layout, the kernels'
templates and the validated expression trees of :mod:`blocksim.expr`; no
text of a diagram file reaches it.
"""

from __future__ import annotations

import numpy as np

from ..model import PortRef

__all__ = ["Unsupported", "KernelWriter", "Source", "generate", "UNROLL_LIMIT"]

UNROLL_LIMIT = 4000
"""Most nonzero entries of a fused product written out as products (numba)."""

PY_UNROLL_LIMIT = 64
"""The same for plain Python: past it numpy's product of the interpreted context
is faster than scalar code, and the plan stays interpreted."""

DIALECTS = ("python", "numba")


class Unsupported(Exception):
    """The plan (or a block) cannot be generated; the message says why."""


class KernelWriter:
    """What a block's :meth:`~blocksim.blocks.base.Block.kernel` writes with.

    Attributes
    ----------
    what : {"output", "derivative", "witness", "step"}
        The pass being written (``"step"``: what ``on_step`` does at an
        accepted point, numba loop only).
    dialect : {"python", "numba"}
    t0 : float
        Start time of the run, s.
    locked : bool
        Modes are locked between accepted points (zero crossings on); with
        False, blocks with ``memoryless_modes`` choose their branch at every
        evaluation (what ``output_unlocked`` does).
    t : str
        The source of the time.
    """

    t = "t"

    def __init__(self, gen, fn, name, what):
        self._gen, self._fn, self._name, self.what = gen, fn, name, what
        self.locked = gen.locked
        self.dialect = gen.dialect
        self.t0 = gen.ctx.t0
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
        return f"x{self._gen.plan.state_slices[self._name].start + i}"

    def dx(self, i=0):
        """Name of the derivative of the block's state ``i`` (assign it)."""
        k = self._gen.plan.state_slices[self._name].start + i
        self._fn.dx_written.add(k)
        return f"d{k}"

    def w(self, i=0):
        """Target of the block's witness ``i`` (assign it)."""
        return f"w[{self._gen.witness_start[self._name] + i}]"

    def mode(self, i=0):
        """Source of the block's locked mode ``i`` (an int: -1, 0, +1)."""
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

    def line(self, text):
        """Append one statement."""
        self.lines.append(text)

    def local(self, stem):
        """A fresh local name for an intermediate value."""
        return self._gen.fresh(stem)

    def fail(self, reason):
        """Raise :class:`Unsupported` (the block falls back to its methods)."""
        raise Unsupported(reason)


class _Function:
    """Lines of one generated function and the locals it defines or needs."""

    def __init__(self, gen):
        self.defined = set()      # signals computed in this function
        self.needed = set()       # signals read from buf at the top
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
    """

    def __init__(self, text, params, fallbacks, dialect, n_modes, mode_start,
                 no_advance=None, packers=()):
        self.text, self.params, self.fallbacks = text, params, fallbacks
        self.dialect, self.n_modes, self.mode_start = dialect, n_modes, mode_start
        self.no_advance = no_advance
        self.has_advance = no_advance is None
        self.packers = list(packers)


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
        self.mode_start, k = {}, 0
        for name in plan.called:
            work = ctx.works.get(name)
            m = getattr(work, "m", None)
            if isinstance(m, np.ndarray) and m.dtype == np.int8 and m.ndim == 1:
                self.mode_start[name] = k
                k += m.size
        self.n_modes = k
        self.fallbacks = {}
        # numba: the memory arrays of blocks with a compiled form of their memory
        self.memory_start, self.packers, k = {}, [], 0
        if dialect == "numba":
            for name in plan.called:
                b = self.blocks[name]
                if b.has_hook("kernel_pack"):
                    n = len(b.kernel_pack(ctx.works[name], 0))
                    self.memory_start[name] = k
                    self.packers.append(name)
                    k += n
        self.n_memory = k

    def param(self, v):
        self.params.append(v)
        return f"P[{len(self.params) - 1}]"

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
            return k.lines
        fn.defined, fn.needed, fn.dx_written = mark[0], mark[1], mark[2]
        del self.params[mark[3]:]
        self.fallbacks[name] = why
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
                if what == "output" and b.constant_output:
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
        if self.dialect == "numba" and not self.ns:
            raise Unsupported("no continuous states (nothing worth compiling)")
        if self.dialect == "numba" and self.fallbacks:
            names = ", ".join(sorted(self.fallbacks))
            raise Unsupported(f"no numba kernel for {names}")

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
        ``on_step``) and ``DXA`` (the context's derivative vector) are bound
        by the python back end when it loads the module.
        """
        plan, block = self.plan, self.blocks[name]
        lines = []
        for p in block.inputs:
            sl = plan.signal_slices[plan.drivers[PortRef(name, p)]]
            for k in range(sl.start, sl.stop):
                if k in fn.defined:
                    lines.append(f"buf[{self.ns + k}] = s{k}")
        i = self.fallback_index(name)
        if what == "output":
            lines.append(f"O{i}(t, X{i}, U{i}, Y{i}, K{i})")
            for p in block.outputs:
                sl = plan.signal_slices[PortRef(name, p)]
                for k in range(sl.start, sl.stop):
                    lines.append(f"s{k} = buf.item({self.ns + k})")
                    fn.defined.add(k)
        elif what == "derivative":
            lines.append(f"D{i}(t, X{i}, U{i}, DX{i}, K{i})")
            sl = plan.state_slices[name]
            for k in range(sl.start, sl.stop):      # DXA: the context's dx
                lines.append(f"d{k} = DXA.item({k})")
                fn.dx_written.add(k)
        else:
            lines.append(f"G{i}(t, X{i}, U{i}, K{i}, WV{i})")
        return lines

    def _output_pass(self, fn):
        plan = self.plan
        lines = []
        for idx, st in enumerate(plan.stages):
            if st.kind == "linear":
                op, r0, _ = plan.batch_ops[idx]
                lines += self._linear_rows(fn, op, r0, lambda k: _def(fn, k))
                continue
            b = self.blocks[st.block]
            if b.constant_output:
                continue          # computed once by the context, read from buf
            kern = self._kernel(fn, st.block, "output")
            lines += kern if kern is not None else self._call(fn, st.block, "output")
        return lines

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
            lines.append("_b = buf.tolist()")
        if load_x:
            lines.append(f"{names} = _b[:{ns}]" if states == "buf"
                         else f"{names} = {states}.tolist()")
        return lines + [f"s{k} = _b[{ns + k}]" for k in need]

    def function(self, kind):
        """Source lines of generated function ``kind``."""
        ns = self.ns
        fn = _Function(self)
        head = []
        if kind == "outputs":
            body = self._output_pass(fn)
            tail = [f"buf[{ns + k}] = s{k}" for k in sorted(fn.defined)]
            sig = "outputs(t, buf, P, M, A)"
        elif kind == "rhs":
            body = self._output_pass(fn) + self._deriv_pass(fn)
            if self.fallbacks and ns:
                head.append(f"buf[:{ns}] = y")
            tail = [f"dx[{k}] = d{k}" for k in sorted(fn.dx_written)]
            sig = "rhs(t, y, buf, dx, P, M, A)"
        elif kind == "derivs":
            body = self._deriv_pass(fn)
            tail = [f"dx[{k}] = d{k}" for k in sorted(fn.dx_written)]
            sig = "derivs(t, buf, dx, P, M, A)"
        else:
            body = self._witness_pass(fn)
            tail = []
            sig = "witness(t, buf, w, P, M, A)"
        head += self._load(fn, "y" if kind == "rhs" else "buf")
        # (numba's witness is called from its loop only)
        return self._def(sig, head + body + tail + ["return 0"], internal=kind == "witness")

    # -- the fixed-step loop --------------------------------------------------------
    def _tuple(self, items):
        return "(" + ", ".join(items) + ("," if len(items) == 1 else "") + ")"

    def _state_function(self):
        """``_f(t, X, P, M, A, buf, store)``: the derivative tuple at the state tuple ``X``.

        With ``store`` the states and every signal are also written into
        ``buf`` (an accepted point: one pass gives the outputs and ``k1``).
        """
        ns = self.ns
        fn = _Function(self)
        body = self._output_pass(fn) + self._deriv_pass(fn)
        head = [", ".join(f"x{i}" for i in range(ns)) + ("," if ns == 1 else "") + " = X"]
        if self.fallbacks:
            head.append(f"buf[:{ns}] = X")
        head += self._load(fn)
        store = ["if store:"]
        if not self.fallbacks:
            store += [f"    buf[{i}] = x{i}" for i in range(ns)]
        store += [f"    buf[{ns + k}] = s{k}" for k in sorted(fn.defined)]
        ret = [f"return {self._tuple([f'd{i}' for i in range(ns)])}"]
        return self._def("_f(t, X, P, M, A, buf, store)", head + body + store + ret,
                         internal=True)

    def _wrappers(self):
        """numba: ``rhs`` over ``_f``."""
        r = range(self.ns)
        from_y = self._tuple([f"y[{i}]" for i in r])
        store = [f"dx[{i}] = d[{i}]" for i in r]
        return self._def("rhs(t, y, buf, dx, P, M, A)",
                         [f"d = _f(t, {from_y}, P, M, A, buf, False)"] + store + ["return 0"])

    def _def(self, sig, lines, internal=False):
        """A function ``def sig:`` of ``lines`` (jitted, cached, numpy's float
        semantics in the numba dialect; ``internal``: called from compiled code
        only, so numba builds no Python entry point for it)."""
        deco = []
        if self.dialect == "numba":
            extra = ", no_cpython_wrapper=True" if internal else ""
            deco = [f"@njit(cache=True, error_model='numpy'{extra})"]
        return deco + [f"def {sig}:"] + ["    " + ln for ln in lines]

    def _step_lines(self, method):
        """Statements computing ``xn`` (the state tuple at ``t + h``) from ``x``, ``k1``."""
        ns = self.ns
        r = range(ns)
        if method == "euler":
            return [f"xn = {self._tuple([f'k1[{i}] * h + x[{i}]' for i in r])}"]
        if method == "heun":
            k2 = self._tuple([f"k1[{i}] * h + x[{i}]" for i in r])
            return [f"k2 = _f(t + h, {k2}, P, M, A, buf, False)",
                    "xn = " + self._tuple([f"(k1[{i}] + k2[{i}]) * (0.5 * h) + x[{i}]"
                                           for i in r])]
        def stage(k, h):
            return self._tuple([f"{k}[{i}] * {h} + x[{i}]" for i in r])
        return [f"k2 = _f(t + hh, {stage('k1', 'hh')}, P, M, A, buf, False)",
                f"k3 = _f(t + hh, {stage('k2', 'hh')}, P, M, A, buf, False)",
                f"k4 = _f(t + h, {stage('k3', 'h')}, P, M, A, buf, False)",
                "h6 = h / 6.0",
                "xn = " + self._tuple([f"(k1[{i}] + 2.0 * k2[{i}] + 2.0 * k3[{i}] + k4[{i}]) * h6"
                                       f" + x[{i}]" for i in r])]

    def _step_function(self):
        """numba: ``_step(t, buf, P, M, A)``, the ``on_step`` kernels at an accepted point."""
        fn = _Function(self)
        body = []
        for name in self.ctx.on_step_blocks:
            kern = self._kernel(fn, name, "step")
            if kern is None:
                raise Unsupported(f"block {name!r} has step memory and no numba kernel")
            body += kern
        return self._def("_step(t, buf, P, M, A)", self._load(fn) + body
                         + ["return 0"], internal=True)

    def _hook_lines(self):
        """Python dialect: the ``on_step`` hooks of the accepted step (fallback calls)."""
        lines = []
        for name in self.ctx.on_step_blocks:
            i = self.plan.called.index(name)
            lines.append(f"H{i}(t, X{i}, U{i}, K{i})")
        return lines

    def advance(self, method):
        """``advance``: plain fixed steps of ``method`` up to a segment's last one.

        Returns ``(t, n, steps, row, k_out, status)``; status 1: the next step
        is the segment's last (or past ``max_n``: 0), 2: an output time falls
        inside the next step, 3: a witness changed activity, 4: a non-finite
        value. The step of status 2-4 is not accepted: the driver takes it.
        """
        ns = self.ns
        nw = self.ctx.n_witnesses
        numba = self.dialect == "numba"
        hooks = ["_step(t, buf, P, M, A)"] if numba and self.ctx.on_step_blocks \
            else self._hook_lines()
        r = range(ns)
        load = (["x = " + self._tuple([f"y_arr[{i}]" for i in r]),
                 "k1 = " + self._tuple([f"k1_arr[{i}]" for i in r])] if numba else
                ["x = tuple(y_arr.tolist())", "k1 = tuple(k1_arr.tolist())",
                 "M = M.tolist()"])      # (modes change only between calls: Python ints)
        finite = (["tot = 0.0", "for i in range(buf.size):", "    tot += buf[i]"] if numba
                  else ["tot = _sum(buf)"])
        cross = ([f"for i in range({nw}):",
                  "    if (w[i] > 0.0) != (wp[i] > 0.0):",
                  "        status = 3",
                  "if status == 3:",
                  "    break"] if nw else [])
        log = (["if every or (k_out < n_out and abs(out_t[k_out] - tn) <= snap):",
                "    LT[row] = tn if every else out_t[k_out]"]
               + (["    for j in range(LI.size):", "        LD[row, j] = buf[LI[j]]"] if numba
                  else ["    LD[row] = buf[LI]"])
               + ["    row += 1", "    if not every:", "        k_out += 1"])
        body = (load + ["steps = 0", "status = 0", "n_out = out_t.size",
                        "while steps < max_n:",
                        "    tg = grid0 + n * dt",
                        "    if tg >= t_bound - snap:",
                        "        status = 1",
                        "        break",
                        "    if not every and k_out < n_out and out_t[k_out] < tg - snap:",
                        "        status = 2",
                        "        break",
                        "    h = tg - t",
                        "    hh = 0.5 * h"]
                + ["    " + ln for ln in self._step_lines(method)]
                + ["    tn = tg",
                   "    k1n = _f(tn, xn, P, M, A, buf, True)"]
                + (["    witness(tn, buf, w, P, M, A)"] if nw else [])
                + ["    " + ln for ln in cross + finite]
                + ["    if not math.isfinite(tot):",
                   "        status = 4",
                   "        break",
                   "    t = tn",
                   "    n += 1",
                   "    x = xn",
                   "    steps += 1"]
                + ["    " + ln for ln in hooks + log]
                + ([f"    for i in range({nw}):", "        wp[i] = w[i]"] if nw else [])
                + ["    k1 = k1n"]
                + [f"y_arr[{i}] = x[{i}]" for i in r] + [f"k1_arr[{i}] = k1[{i}]" for i in r]
                + ["return t, n, steps, row, k_out, status"])
        sig = ("advance(t, n, t_bound, dt, grid0, snap, max_n, y_arr, k1_arr, buf, w, wp, P, "
               "M, A, out_t, k_out, every, LT, LD, LI, row)")
        return self._def(sig, body)

    def module(self, method=None):
        self.probe()
        parts = [f'"""Generated by blocksim for one plan ({self.dialect} back end)."""',
                 "import math"]
        jit = self.dialect == "numba"
        if jit:
            parts.append("from numba import njit")
        else:
            parts += ["import numpy as np", "_sum = np.add.reduce"]
        # the helpers of emitted expressions (blocksim.expr.emit_runtime)
        parts += ["from blocksim.expr.emit_runtime import runtime_namespace as _rtn",
                  f"globals().update(_rtn(jit={jit}))"]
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
        if self.dialect == "numba" and self.ns:
            # Only what runs many times is compiled (numba takes about a second
            # per function): the fixed-step loop and what it calls, and the RHS
            # (an adaptive solver's, or the steps onto breakpoints and the
            # location of crossings). The python module serves the rest.
            parts += self._state_function() + [""] + self.function("witness") + [""] \
                + self._wrappers() + [""]
            if method is not None:
                try:
                    if self.ctx.on_step_blocks:
                        parts += self._step_function() + [""]
                    parts += self.advance(method) + [""]
                    self.has_advance = True
                except Unsupported as exc:
                    self.no_advance = str(exc)
        else:
            for kind in ("outputs", "rhs", "derivs", "witness"):
                parts += self.function(kind) + [""]
            if method is not None and self.ns:
                try:
                    loop = [self._state_function(), self.advance(method)]
                except Unsupported as exc:
                    self.no_advance = str(exc)
                else:
                    for part in loop:
                        parts += part + [""]
                    self.has_advance = True
        no_advance = None if self.has_advance else self.no_advance
        # The memory arrays are separate arguments A0, A1, ...: numba types an
        # array argument in well under a microsecond, a tuple of them in tens.
        args = "P, M" + "".join(f", A{j}" for j in range(self.n_memory))
        text = "\n".join(parts).replace("P, M, A)", args + ")").replace("P, M, A,", args + ",")
        return Source(text + "\n", np.array(self.params, dtype=float),
                      dict(self.fallbacks), self.dialect, self.n_modes, self.mode_start,
                      no_advance, self.packers)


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
