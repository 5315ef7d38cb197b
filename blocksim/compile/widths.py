"""Width resolution: give every port a width, or say which one cannot have one.

Widths are solved over the whole graph, feedback loops included:

1. Widths flow from the blocks whose widths their parameters fix, along the
   wires, until nothing changes; each block's
   :meth:`~blocksim.blocks.base.Block.output_widths` is its transfer rule.
2. What is left unknown sits on loops that nothing fixes (two Integrators
   and a scalar Gain: the harmonic oscillator) or downstream of them. The
   first such loop (in file order) is given width 1 at its first output, the
   widths flow again, and every block touched is checked: its transfer rule
   and its declared input widths must agree with the widths found. If width
   1 does not fit, the next output of the loop is tried; when none fits the
   error names the loop and the remedy.
3. Every block checks its final widths in ``configure``; an error in a block
   whose width came from an assumed 1 says so.
"""

from __future__ import annotations

from ..blocks.base import UNEXPECTED_ERRORS
from ..errors import BlocksimError, DiagramError
from ..model import PortRef

__all__ = ["resolve_widths", "REMEDY"]

REMEDY = ("fix the width of one block of the loop, e.g. a matrix gain (K: [[-1]] is width 1), "
          "an Integrator x0 with one value per element, or width: on a Function")
"""How a user fixes the width of a loop, quoted by the errors."""


def _unexpected(exc, what, name, where):
    """A block's unforeseen exception as a located :class:`DiagramError`."""
    from ..errors import excerpt

    return DiagramError(f"{what} failed ({type(exc).__name__}: {excerpt(str(exc), 120)})",
                        block=name, **where)


def resolve_widths(diagram, drivers):
    """Solve the port widths of the whole diagram and configure every block.

    Parameters
    ----------
    diagram : Diagram
    drivers : dict of PortRef to PortRef
        Source of every input port (from :meth:`Diagram.validate`).

    Returns
    -------
    dict of PortRef to int
        Width of every output port.

    Raises
    ------
    DiagramError
        A width mismatch on an input; a loop on which width 1 does not fit
        and nothing fixes another width (the message names the loop and the
        remedy); an output whose width nothing fixes.
    """
    solver = _WidthSolver(diagram, drivers)
    solver.propagate(solver.out_w)
    solver.assume_loops()
    return solver.finish()


class _WidthSolver:
    """The width bookkeeping of one diagram (see the module docstring)."""

    def __init__(self, diagram, drivers):
        self.diagram = diagram
        self.drivers = drivers
        self.names = list(diagram.blocks)              # file order
        self.out_w: dict[PortRef, int | None] = {}
        self.outputs = [PortRef(n, p) for n in self.names for p in diagram.blocks[n].outputs]
        # (loop as block names, blocks whose widths came from the assumption)
        self.assumed: list[tuple[list[str], set[str]]] = []
        self._consumers = None

    # -- propagation --------------------------------------------------------
    def inputs_of(self, name, out_w):
        block = self.diagram.blocks[name]
        return {p: out_w.get(self.drivers[PortRef(name, p)]) for p in block.inputs}

    def consumers(self):
        """Output port -> names of the blocks it drives (built once)."""
        if self._consumers is None:
            self._consumers = {}
            for dst, src in self.drivers.items():
                self._consumers.setdefault(src, []).append(dst.block)
        return self._consumers

    def propagate(self, out_w, seeds=None):
        """Apply the blocks' transfer rules until nothing changes (in place).

        A worklist: every block (``seeds``: only these) once in file order,
        then again each block whose input just got a width, so the cost is
        proportional to what changes, not to the diagram times the passes.
        Returns the output ports that got a width, in order.
        """
        from collections import deque

        new = []
        consumers = self.consumers()
        queue = deque(self.names if seeds is None else seeds)
        queued = set(queue)
        blocks = self.diagram.blocks
        while queue:
            name = queue.popleft()
            queued.discard(name)
            block = blocks[name]
            try:
                outs = block.output_widths(self.inputs_of(name, out_w))
            except BlocksimError as err:
                raise err.located(block=name, **self.where(name))
            except UNEXPECTED_ERRORS as exc:
                raise _unexpected(exc, "width rule", name, self.where(name)) from exc
            for port, w in outs.items():
                ref = PortRef(name, port)
                if w is not None and out_w.get(ref) is None:
                    out_w[ref] = self.checked_width(name, port, w)
                    new.append(ref)
                    for nxt in consumers.get(ref, ()):
                        if nxt not in queued:
                            queued.add(nxt)
                            queue.append(nxt)
        return new

    def checked_width(self, name, port, w):
        """``int(w)``, refused past the budget ``max_width`` of :mod:`blocksim.limits`."""
        from .. import limits
        from ..errors import LimitError

        w = int(w)
        limit = limits.current().max_width
        if w > limit:
            raise LimitError(f"output width {w} is more than the limit max_width = {limit} "
                             f"(raise it with --limit max_width=N)", limit="max_width",
                             needed=w, allowed=limit, block=name, port=port,
                             **self.where(name))
        return w

    def check_dense(self, name, block, ins, outs):
        """Refuse a linear block whose dense matrices (inputs x outputs) pass the budget.

        A linear block builds its ``D`` (and ``B``, ``C``) densely when it is
        configured; a scalar gain on a signal of width 10^6 would ask for
        10^12 entries. The budget is ``max_total_elements``.
        """
        from .. import limits
        from ..errors import LimitError

        if not block.has_hook("linear_model"):
            return
        entries = max(1, sum(ins.values())) * max(1, sum(outs.values()))
        limit = limits.current().max_total_elements
        if entries > limit:
            raise LimitError(f"this linear block's matrices would have {entries} entries "
                             f"(inputs of width {sum(ins.values())} x outputs of width "
                             f"{sum(outs.values())}), more than the limit max_total_elements "
                             f"= {limit}", limit="max_total_elements", needed=entries,
                             allowed=limit, block=name, **self.where(name))

    def check_total(self):
        """Refuse signals wider in all than ``max_signal_elements`` (:mod:`blocksim.limits`)."""
        from .. import limits
        from ..errors import LimitError

        total = sum(w for w in self.out_w.values() if w)
        limit = limits.current().max_signal_elements
        if total > limit:
            raise LimitError(f"the signals of the diagram have {total} elements in all, more "
                             f"than the limit max_signal_elements = {limit} (raise it with "
                             f"--limit max_signal_elements=N)", limit="max_signal_elements",
                             needed=total, allowed=limit)

    def conflicts(self, out_w, names):
        """Blocks of ``names`` whose rules or declared inputs disagree with ``out_w``."""
        bad = set()
        for name in names:
            block = self.diagram.blocks[name]
            ins = self.inputs_of(name, out_w)
            for port, want in block.expected_input_widths().items():
                if want is not None and ins[port] is not None and ins[port] != want:
                    bad.add(name)
            if any(w is None for w in ins.values()):
                continue
            try:
                outs = block.output_widths(ins)
            except BlocksimError:
                bad.add(name)
                continue
            for port, w in outs.items():
                have = out_w.get(PortRef(name, port))
                if w is not None and have is not None and int(w) != have:
                    bad.add(name)
        return bad

    # -- loops nothing fixes ------------------------------------------------
    def unknown_graph(self):
        """Dependencies among the unknown outputs, as a networkx DiGraph."""
        import networkx as nx

        g = nx.DiGraph()
        unknown = [ref for ref in self.outputs if self.out_w.get(ref) is None]
        g.add_nodes_from(unknown)
        for ref in unknown:
            for p in self.diagram.blocks[ref.block].inputs:
                src = self.drivers[PortRef(ref.block, p)]
                if self.out_w.get(src) is None:
                    g.add_edge(src, ref)
        return g

    def assume_loops(self):
        """Give width 1 to the loops nothing fixes, one loop at a time.

        The unknown outputs fall apart into weakly connected parts that cannot
        influence each other; each part is re-examined only after an
        assumption inside it, and the loop taken next is, over all parts, the
        root loop with the first output in file order (as if the whole graph
        were examined each time). When only roots that are not loops remain,
        the first of them in file order is the error.
        """
        import heapq

        import networkx as nx

        rank = {ref: k for k, ref in enumerate(self.outputs)}
        g0 = self.unknown_graph()
        if not g0:
            return
        parts = [sorted(c, key=rank.get) for c in nx.weakly_connected_components(g0)]
        heap, stuck = [], []

        def examine(idx):
            left = [r for r in parts[idx] if self.out_w.get(r) is None]
            if not left:
                return
            g = g0.subgraph(left)
            cond = nx.condensation(g)
            roots = [cond.nodes[c]["members"] for c in cond if cond.in_degree(c) == 0]
            cyclic = [m for m in roots if len(m) > 1 or g.has_edge(*(2 * list(m)))]
            if not cyclic:
                stuck.append(min((r for m in roots for r in m), key=rank.get))
                return
            members = min(cyclic, key=lambda m: min(rank[r] for r in m))
            heapq.heappush(heap, (min(rank[r] for r in members), idx, members, g))

        for idx in range(len(parts)):
            examine(idx)
        consumers = self.consumers()
        while heap:
            _, idx, members, g = heapq.heappop(heap)
            sub = g.subgraph(members)
            candidates = sorted(members, key=rank.get)
            for ref in candidates:
                trial = dict(self.out_w)
                trial[ref] = 1
                try:
                    new = [ref] + self.propagate(trial, seeds=consumers.get(ref, ()))
                except BlocksimError:
                    continue
                touched = {r.block for r in new}
                touched |= {b for r in new for b in consumers.get(r, ())}
                if self.conflicts(trial, touched) - self.conflicts(self.out_w, touched):
                    continue
                self.out_w = trial
                self.assumed.append((self.loop_names(sub, ref), touched))
                break
            else:
                ref = candidates[0]
                loop = " -> ".join(self.loop_names(sub, ref))
                raise DiagramError(f"cannot determine the width of this output: nothing fixes "
                                   f"the width of the loop {loop}, and width 1 does not fit it; "
                                   f"{REMEDY}", block=ref.block, port=ref.port,
                                   **self.where(ref.block))
            examine(idx)
        if stuck:
            ref = min(stuck, key=rank.get)
            raise DiagramError("cannot determine the width of this output: connect a "
                               "source of known width, or give the block a width",
                               block=ref.block, port=ref.port, **self.where(ref.block))

    @staticmethod
    def loop_names(sub, ref):
        """Block names of the shortest cycle of ``sub`` through ``ref``, closed."""
        import networkx as nx

        best = None
        for nxt in sub.successors(ref):
            path = [ref] if nxt == ref else [ref] + nx.shortest_path(sub, nxt, ref)
            if best is None or len(path) < len(best):
                best = path
        names = [r.block for r in best]
        if names[-1] != names[0] or len(names) == 1:
            names.append(names[0])
        return names

    # -- final checks ---------------------------------------------------------
    def note(self, name):
        """Why a block's width is 1, for an error about it (or ``""``)."""
        for loop, touched in self.assumed:
            if name in touched:
                return (f" (width 1 was assumed for the loop {' -> '.join(loop)}, which nothing "
                        f"fixes; {REMEDY})")
        return ""

    def finish(self):
        diagram, out_w = self.diagram, self.out_w
        self.check_total()
        for name in self.names:
            for port in diagram.blocks[name].outputs:
                if out_w.get(PortRef(name, port)) is None:  # pragma: no cover - assume_loops
                    raise DiagramError("cannot determine the width of this output: connect a "
                                       "source of known width", block=name, port=port,
                                       **self.where(name))
        for name in self.names:
            block = diagram.blocks[name]
            ins = self.inputs_of(name, out_w)
            for port, want in block.expected_input_widths().items():
                if want is not None and ins[port] != want:
                    src = self.drivers[PortRef(name, port)]
                    raise DiagramError(f"width mismatch: expects width {want}, but {src} has "
                                       f"width {ins[port]}{self.note(name)}", block=name,
                                       port=port, **self.where(name))
            outs = {p: out_w[PortRef(name, p)] for p in block.outputs}
            self.check_dense(name, block, ins, outs)
            try:
                try:
                    block.configure(ins, outs)
                except UNEXPECTED_ERRORS as exc:
                    raise _unexpected(exc, "configuration", name, {}) from exc
            except BlocksimError as err:
                if self.note(name):
                    err.message += self.note(name)
                    err.args = (err.message,)
                raise err.located(block=name, **self.where(name))
        return out_w

    def where(self, name):
        return self.diagram.block_location(name)
