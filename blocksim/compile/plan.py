"""The compiled plan: a validated diagram laid out over flat arrays.

Compilation checks the wiring, resolves widths, rejects algebraic loops,
orders the outputs, assigns every state and signal a fixed slice of one
buffer ``[states | signals]`` and, when ``fuse`` is on, folds the linear
blocks into matrix products over that buffer (dense when small, sparse when
large). It computes nothing in time; :class:`~blocksim.compile.runtime.Context`
runs the plan.
"""

from __future__ import annotations

import numpy as np

from ..blocks.base import port_offsets
from ..errors import BlocksimError, DiagramError, OptionError, SimulationError, natural_key
from ..model import PortRef
from .graph import check_loops, loop_components, output_dependencies
from .schedule import schedule
from .widths import resolve_widths

__all__ = ["Plan", "compile_diagram", "structure_key", "LOOP_MODES", "LOOP_DEFAULTS"]

LOOP_MODES = ("error", "solve")
"""Values of the ``algebraic_loops`` option."""

LOOP_DEFAULTS = {"algebraic_loops": "error", "loop_rtol": 1e-10, "loop_atol": 1e-12,
                 "loop_max_iter": 50}
"""Defaults of the options that say how algebraic loops are handled."""


def compile_diagram(diagram, *, fuse=True, algebraic_loops=None, loop_rtol=None,
                    loop_atol=None, loop_max_iter=None):
    """Compile ``diagram`` into a :class:`Plan`.

    Parameters
    ----------
    diagram : Diagram
    fuse : bool
        Fold linear blocks into fused matrix products (default). With
        ``False`` every block is evaluated by its own methods (the reference
        path the fused one is tested against).
    algebraic_loops : {"error", "solve"}, optional
        ``"error"`` (default) rejects a diagram with an algebraic loop,
        naming every cycle. ``"solve"`` makes each loop (strongly connected
        component of the port graph) one stage solved at every evaluation:
        by a linear solve when all its blocks are fused linear blocks,
        otherwise by Newton's method.
    loop_rtol, loop_atol : float, optional
        Newton stops when every residual entry ``|y - F(y)|`` is at most
        ``loop_rtol * |F(y)| + loop_atol`` (defaults 1e-10 and 1e-12).
    loop_max_iter : int, optional
        Most Newton iterations per evaluation (default 50).

    Options not given come from ``diagram.simulation``, then the defaults.

    Raises
    ------
    DiagramError, AlgebraicLoopError
        Before anything runs (a loop solved linearly whose ``I - D`` is
        singular is a DiagramError naming the loop).
    OptionError
        An option is invalid.
    """
    return Plan(diagram, fuse=fuse, algebraic_loops=algebraic_loops, loop_rtol=loop_rtol,
                loop_atol=loop_atol, loop_max_iter=loop_max_iter)


def structure_key(block):
    """What a configured block is in its plan: what two runs of it must share.

    Type, port widths, number of states, sample time, fused or not, number
    of witnesses, constant output, transport delay or not, feedthrough.
    """
    sample = None if block.sample_time is None else tuple(map(float, block.sample_time))
    return (type(block).__name__, tuple(block.inputs.items()), tuple(block.outputs.items()),
            int(block.n_states), sample, block.linear_model() is None,
            int(block.n_witnesses), bool(block.constant_output),
            block.transport_delay is None, frozenset(block.feedthrough()))


def _loop_options(diagram, given):
    """The loop options: given, else the diagram's simulation section, else defaults."""
    out = {}
    for key, default in LOOP_DEFAULTS.items():
        v = given.get(key)
        if v is None:
            v = diagram.simulation.get(key)
        out[key] = default if v is None else v
    mode = out["algebraic_loops"]
    if mode not in LOOP_MODES:
        raise OptionError(f"algebraic_loops must be 'error' or 'solve', got {mode!r}",
                          param="algebraic_loops")
    for key in ("loop_rtol", "loop_atol"):
        v = out[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not v >= 0 \
                or not np.isfinite(v):
            raise OptionError(f"{key} must be a finite number >= 0, got {v!r}", param=key)
        out[key] = float(v)
    v = out["loop_max_iter"]
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer)) or v != int(v) \
            or v < 1:
        raise OptionError(f"loop_max_iter must be an integer >= 1, got {v!r}",
                          param="loop_max_iter")
    out["loop_max_iter"] = int(v)
    return out


class Plan:
    """Executable layout of a diagram. See :func:`compile_diagram`.

    Attributes
    ----------
    diagram : Diagram
    stages : list of Stage
        The evaluation order.
    state_slices : dict of str to slice
        Block name -> its states in the state vector.
    signal_slices : dict of PortRef to slice
        Output port -> its entries in the signal vector.
    n_states, n_signals : int
    x0 : ndarray, shape (n_states,)
    fused : list of str
        Blocks evaluated through the fused linear operations.
    loops : list of list of PortRef
        The output ports of every algebraic loop solved at run time (empty
        unless ``algebraic_loops`` is ``"solve"``).
    loop_options : dict
        ``algebraic_loops``, ``loop_rtol``, ``loop_atol``, ``loop_max_iter``.
    logged : list of (str, PortRef)
        Signal name and port of every logged signal: the named signals in
        declaration order, then the inputs of scope blocks; every output
        port (in natural order: ``g2`` before ``g10``) when there are neither.
    """

    def __init__(self, diagram, *, fuse=True, algebraic_loops=None, loop_rtol=None,
                 loop_atol=None, loop_max_iter=None):
        self.diagram = diagram
        self.fuse = fuse
        self.loop_options = _loop_options(diagram, {
            "algebraic_loops": algebraic_loops, "loop_rtol": loop_rtol,
            "loop_atol": loop_atol, "loop_max_iter": loop_max_iter})
        solve = self.loop_options["algebraic_loops"] == "solve"
        self.drivers = diagram.validate()
        self.widths = resolve_widths(diagram, self.drivers)
        self.graph = check_loops(diagram, self.drivers, solve=solve)
        self.loops = loop_components(self.graph) if solve else []
        blocks = diagram.blocks
        models = {}
        if fuse:
            for name in sorted(blocks):
                m = blocks[name].linear_model()
                if m is not None:
                    models[name] = m
        self.models = models
        self.fused = sorted(models, key=natural_key)
        deps = output_dependencies(diagram, self.drivers)
        self.stages = schedule(deps, lambda ref: ref.block in models, self.loops)
        for st in self.stages:
            if st.kind == "loop":
                # Fused ports first: they are one contiguous range of rows.
                st.ports.sort(key=lambda ref: (ref.block not in models, ref))
                linear = all(ref.block in models for ref in st.ports)
                st.method = "linear solve" if linear else "Newton"

        # State layout: fused blocks first (one contiguous range), then others,
        # each in natural order of the names (g2 before g10).
        order = self.fused + [n for n in sorted(blocks, key=natural_key) if n not in models]
        self.state_slices, k = {}, 0
        for name in order:
            n = blocks[name].n_states
            self.state_slices[name] = slice(k, k + n)
            k += n
        self.n_states = k
        self.n_fused_states = sum(blocks[n].n_states for n in self.fused)
        self.x0 = np.zeros(k)
        for name in order:
            x0 = np.asarray(blocks[name].x0, dtype=float).reshape(-1)
            if x0.size != blocks[name].n_states:
                raise SimulationError(f"x0 has {x0.size} elements for "
                                      f"{blocks[name].n_states} states", block=name)
            self.x0[self.state_slices[name]] = x0

        # Signal layout in evaluation order.
        self.signal_slices, k = {}, 0
        for st in self.stages:
            for ref in st.ports:
                if ref not in self.signal_slices:
                    w = self.widths[ref]
                    self.signal_slices[ref] = slice(k, k + w)
                    k += w
        self.n_signals = k

        self._build_linear_ops()
        self.logged = self._logged_signals()
        self.sampled = sorted((n for n, b in blocks.items() if b.sample_time is not None),
                              key=natural_key)
        steps = [blocks[n].max_step for n in sorted(blocks) if blocks[n].max_step]
        self.max_step = min(steps) if steps else None
        # Blocks the run-time context calls one by one (the fused ones it never calls).
        self.called = [n for n in sorted(blocks) if n not in models]
        self._with_breakpoints = [n for n in sorted(blocks) if blocks[n].has_hook("breakpoints")]
        self.delay_reach = self._delay_reach()
        self.step_bounded = [n for n in self.called if blocks[n].has_hook("max_step_after")]
        self._structure = {n: structure_key(b) for n, b in blocks.items()}

    # -- fused linear algebra ---------------------------------------------------
    def _cols_of_input(self, name, port):
        src = self.drivers[PortRef(name, port)]
        sl = self.signal_slices[src]
        return np.arange(sl.start, sl.stop) + self.n_states

    def _block_matrices(self, name):
        """Global column indices of a fused block's states and inputs."""
        block = self.diagram.blocks[name]
        sx = self.state_slices[name]
        xcols = np.arange(sx.start, sx.stop)
        ucols = (np.concatenate([self._cols_of_input(name, p) for p in block.inputs])
                 if block.inputs else np.zeros(0, dtype=int))
        return self.models[name], xcols, ucols

    def _build_linear_ops(self):
        from .linear_ops import LinearOp

        nbuf = self.n_states + self.n_signals
        # Derivative of the fused states: dx = A x + B u.
        rows, cols, vals = [], [], []

        def put(mat, r, c):
            rr, cc = np.nonzero(mat)
            rows.append(r[rr])
            cols.append(c[cc])
            vals.append(mat[rr, cc])

        for name in self.fused:
            m, xcols, ucols = self._block_matrices(name)
            if m.A.size:
                put(m.A, xcols, xcols)
            if m.B.size and ucols.size:
                put(m.B, xcols, ucols)
        self.deriv_op = LinearOp.from_triplets(*_triplets(rows, cols, vals),
                                               (self.n_fused_states, nbuf))

        # Each linear batch: y = (I - D_int)^-1 (C x + D_ext s).
        self.batch_ops = {}
        self.loop_ops = {}
        for idx, st in enumerate(self.stages):
            if st.kind == "loop":
                self.loop_ops[idx] = self._loop_op(st)
                continue
            if st.kind != "linear":
                continue
            total, internal, r0, r1 = self._batch_parts(st.ports)
            term = total
            if not isinstance(total, np.ndarray) and _nnz(internal):
                from .fusion import close_batch
                # row by row in topological order: linear for a chain of blocks
                total, term = close_batch(total, internal), None
            # D_int is nilpotent (no algebraic loop): the Neumann series ends.
            for _ in range(r1 - r0 if term is not None else 0):
                if _nnz(internal) == 0 or _nnz(term) == 0:
                    break
                term = internal @ term
                if not isinstance(term, np.ndarray):
                    term.eliminate_zeros()
                total = total + term
            self.batch_ops[idx] = (LinearOp(total), r0, r1)

    def linear_ops_for(self, diagram):
        """The fused operations of another run of this plan's diagram.

        Parameters
        ----------
        diagram : Diagram
            The same diagram with other parameter values, its blocks
            configured with this plan's widths
            (:func:`~blocksim.compile.batch.configure_like`).

        Returns
        -------
        (LinearOp, dict)
            The derivative operation and the output batches, laid out as
            :attr:`deriv_op` and :attr:`batch_ops`.
        """
        import copy

        other = copy.copy(self)
        other.diagram = diagram
        other.models = {n: diagram.blocks[n].linear_model() for n in self.fused}
        other._build_linear_ops()
        return other.deriv_op, other.batch_ops

    def _port_rows(self, ports):
        """Triplets of ``[C | D]`` over the buffer for fused output ``ports``.

        The ports' signals must be contiguous; rows count from the first one.
        """
        r0 = self.signal_slices[ports[0]].start
        r1 = self.signal_slices[ports[-1]].stop
        rows, cols, vals = [], [], []

        def put(mat, r, c):
            rr, cc = np.nonzero(mat)
            rows.append(r[rr])
            cols.append(c[cc])
            vals.append(mat[rr, cc])

        for ref in ports:
            m, xcols, ucols = self._block_matrices(ref.block)
            block = self.diagram.blocks[ref.block]
            off = port_offsets(block.outputs)[ref.port]
            sl = self.signal_slices[ref]
            r = np.arange(sl.start, sl.stop) - r0
            Cp, Dp = m.C[off[0]:off[1]], m.D[off[0]:off[1]]
            if Cp.size:
                put(Cp, r, xcols)
            if Dp.size and ucols.size:
                put(Dp, r, ucols)
        return (*_triplets(rows, cols, vals), r0, r1)

    def _batch_parts(self, ports):
        """``(D_ext-and-C, D_int, r0, r1)`` of fused ``ports``: ``y = D_int y + total @ buf``."""
        from .linear_ops import assemble

        nbuf = self.n_states + self.n_signals
        r, c, v, r0, r1 = self._port_rows(ports)
        nb = r1 - r0
        lo = self.n_states + r0
        inside = (c >= lo) & (c < lo + nb)
        total = assemble(r[~inside], c[~inside], v[~inside], (nb, nbuf))
        # The same representation for both factors (dense only when small).
        internal = assemble(r[inside], c[inside] - lo, v[inside], (nb, nb),
                            dense=isinstance(total, np.ndarray))
        return total, internal, r0, r1

    def _loop_op(self, st):
        """What the run time needs to solve loop stage ``st``.

        A linear loop is solved exactly, ``y = (I - D_int)^-1 (C x + D_ext s)``,
        the inverse taken here (a singular ``I - D_int`` is refused). A Newton
        loop gets the fused rows of its ports (``op``: ``C x + D u`` over the
        whole buffer, the loop's own signals included; ``d_loop``, shape
        ``(nf, r1 - r0)``: their exact coefficients on the loop's signals),
        its other blocks in sorted order and, for each of them, the positions
        in the loop's signals of its inputs and of its outputs (``inputs``,
        ``outputs``: sorted int arrays counted from signal ``r0``).
        """
        from .linear_ops import LinearOp, assemble

        models = self.models
        ports = st.ports
        r0 = self.signal_slices[ports[0]].start
        r1 = self.signal_slices[ports[-1]].stop
        fused = [p for p in ports if p.block in models]
        if st.method == "linear solve":
            total, internal, _, _ = self._batch_parts(ports)
            nb = r1 - r0
            dense = internal if isinstance(internal, np.ndarray) else internal.toarray()
            m = np.eye(nb) - dense
            cond = np.linalg.cond(m) if nb else 1.0
            if not np.isfinite(cond) or cond > 1e12:
                raise DiagramError(
                    f"algebraic loop [{', '.join(map(str, ports))}] is singular: I - D of its "
                    f"linear blocks has no inverse (condition number {cond:.3g}); the loop "
                    f"gain is 1", file=self.diagram.source)
            inv = np.linalg.inv(m)
            if isinstance(total, np.ndarray):
                sol = inv @ total
            else:
                import scipy.sparse as sp
                sol = (sp.csr_matrix(inv) @ total).tocsr()
            return {"op": LinearOp(sol), "r0": r0, "r1": r1, "blocks": []}
        nf = 0
        op = None
        nb = r1 - r0
        d_loop = np.zeros((0, nb))
        if fused:
            nbuf = self.n_states + self.n_signals
            r, c, v, f0, f1 = self._port_rows(fused)
            nf = f1 - f0
            op = LinearOp(assemble(r, c, v, (nf, nbuf)))
            lo = self.n_states + r0
            inside = (c >= lo) & (c < lo + nb)
            d_loop = assemble(r[inside], c[inside] - lo, v[inside], (nf, nb), dense=True)
        blocks = sorted({p.block for p in ports if p.block not in models})
        return {"op": op, "nf": nf, "r0": r0, "r1": r1, "blocks": blocks, "d_loop": d_loop,
                "inputs": [self._loop_positions(self._input_ports(b), r0, r1) for b in blocks],
                "outputs": [self._loop_positions([p for p in ports if p.block == b], r0, r1)
                            for b in blocks]}

    def _input_ports(self, name):
        """The output ports driving block ``name``'s inputs, in declaration order."""
        return [self.drivers[PortRef(name, p)] for p in self.diagram.blocks[name].inputs]

    def _loop_positions(self, refs, r0, r1):
        """Positions (sorted, unique, from signal ``r0``) of ``refs``' entries in ``[r0, r1)``."""
        idx = [np.arange(self.signal_slices[ref].start, self.signal_slices[ref].stop)
               for ref in refs]
        idx = np.unique(np.concatenate(idx)) if idx else np.zeros(0, dtype=int)
        return (idx[(idx >= r0) & (idx < r1)] - r0).astype(np.int64)

    # -- logging ---------------------------------------------------------------
    def _logged_signals(self):
        """Named signals and scope inputs; every output when nothing is named."""
        d = self.diagram
        chosen = dict(d.signals)
        for name in sorted(d.blocks):
            if d.blocks[name].logs_inputs:
                for p in d.blocks[name].inputs:
                    src = self.drivers[PortRef(name, p)]
                    label = d.signal_name(src)
                    chosen.setdefault(label, src)
        if not chosen:
            for ref in sorted(self.signal_slices,
                              key=lambda r: (natural_key(r.block), natural_key(r.port))):
                chosen[str(ref)] = ref
        # Named signals in the order they were declared, then scope inputs.
        return list(chosen.items())

    # -- description -------------------------------------------------------------
    def evaluation_order(self):
        """The stages as readable strings, in order."""
        return [st.describe() for st in self.stages]

    def state_names(self):
        """``block[i]`` for every state, in state-vector order."""
        names = [""] * self.n_states
        for name, sl in self.state_slices.items():
            for i, k in enumerate(range(sl.start, sl.stop)):
                names[k] = f"{name}[{i}]" if sl.stop - sl.start > 1 else name
        return names

    def breakpoints(self, t0, t_final):
        """Sorted, unique discontinuity times of all blocks in ``(t0, t_final]``."""
        return sorted({t for t, _ in self.breakpoint_sources(t0, t_final)})

    def breakpoint_sources(self, t0, t_final, diagram=None, counted=0):
        """``[(t, block)]``: every block breakpoint in ``(t0, t_final]``, sorted.

        ``diagram`` is another run of this plan's diagram (an ensemble's), by
        default the plan's own; ``counted`` breakpoints already taken count
        towards the ``max_breakpoints`` budget.
        """
        from .. import limits
        from ..budget import take_breakpoints

        diagram = self.diagram if diagram is None else diagram
        out = []
        limit = limits.current().max_breakpoints
        for name in self._with_breakpoints:
            try:
                times = take_breakpoints(name, iter(diagram.blocks[name].breakpoints(
                    t0, t_final)), limit, counted + len(out))
            except BlocksimError as err:
                raise err.located(block=name, **diagram.block_location(name))
            for t in times:
                t = float(t)
                if t0 < t <= t_final:
                    out.append((t, name))
        return sorted(out)

    def _delay_reach(self):
        """Block -> ``[(delay, tau)]`` of the transport delays its outputs reach.

        A discontinuity of a block's output at ``t`` reappears at ``t + tau``
        on the output of every transport delay downstream of it (through any
        path, states included): the driver makes those times breakpoints.
        """
        import networkx as nx

        blocks = self.diagram.blocks
        delays = sorted(n for n, b in blocks.items() if b.transport_delay)
        reach = {}
        if not delays:
            return reach
        g = nx.DiGraph()
        g.add_nodes_from(blocks)
        g.add_edges_from((src.block, dst.block) for dst, src in self.drivers.items())
        for d in delays:
            for b in nx.ancestors(g, d):
                reach.setdefault(b, []).append((d, float(blocks[d].transport_delay)))
        return {b: sorted(v) for b, v in sorted(reach.items())}

    def new_context(self, t0=0.0, zero_crossings=True):
        """Fresh run-time state (buffers, block memories) starting at ``t0``.

        With ``zero_crossings`` off, blocks whose mode is a function of their
        inputs alone (``Block.memoryless_modes``), or that define their own
        rule (``Block.unlocked_outputs``), choose it at every evaluation
        instead of at located crossings.
        """
        from .runtime import Context

        self.check_configuration()
        return Context(self, t0, zero_crossings=zero_crossings)

    def check_configuration(self):
        """Raise :class:`DiagramError` if a block was configured again since compiling.

        A block instance configured by another compilation (other widths)
        would no longer match this plan's layout.
        """
        for name, block in self.diagram.blocks.items():
            if structure_key(block) != self._structure.get(name):
                raise DiagramError("this block was configured again (its diagram was changed "
                                   "or compiled with other widths) since the plan was "
                                   "compiled: compile the diagram again", block=name)


def _triplets(rows, cols, vals):
    if rows:
        return np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    return np.zeros(0, dtype=int), np.zeros(0, dtype=int), np.zeros(0)


def _nnz(m):
    return int(np.count_nonzero(m)) if isinstance(m, np.ndarray) else m.nnz
