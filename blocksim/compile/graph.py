"""The port graph: direct-feedthrough dependencies, algebraic loops, sorted order.

Nodes are ports written ``block.port``. A wire gives an edge from an output
port to an input port; a direct-feedthrough pair of a block gives an edge from
its input port to its output port. An output can be computed once every node
before it is: a topological order of this graph is the evaluation order, and
its strongly connected components are the algebraic loops.
"""

from __future__ import annotations

import itertools

from ..errors import AlgebraicLoopError
from ..model import PortRef

__all__ = ["port_graph", "algebraic_loops", "loop_components", "check_loops",
           "output_dependencies", "MAX_CYCLES"]

MAX_CYCLES = 20
"""Most cycles spelled out per strongly connected component."""


def port_graph(diagram, drivers):
    """The directed port graph as a :class:`networkx.DiGraph`.

    Node attributes: ``kind`` (``"in"`` or ``"out"``), ``block``, ``port``.
    """
    import networkx as nx

    g = nx.DiGraph()
    for name in sorted(diagram.blocks):
        block = diagram.blocks[name]
        for p in block.inputs:
            g.add_node(f"{name}.{p}", kind="in", block=name, port=p)
        for p in block.outputs:
            g.add_node(f"{name}.{p}", kind="out", block=name, port=p)
        for i, o in sorted(block.feedthrough()):
            g.add_edge(f"{name}.{i}", f"{name}.{o}")
    for dst, src in sorted(drivers.items()):
        g.add_edge(str(src), str(dst))
    return g


def algebraic_loops(g):
    """Every algebraic loop of port graph ``g``, deterministically ordered.

    Returns
    -------
    list of list of str
        One list per cycle (at most :data:`MAX_CYCLES` per strongly connected
        component), rotated to start at its smallest output port.
    """
    import networkx as nx

    cycles = []
    for comp in nx.strongly_connected_components(g):
        if len(comp) < 2:
            continue
        sub = g.subgraph(comp)
        found = []
        for cyc in itertools.islice(nx.simple_cycles(sub), MAX_CYCLES):
            outs = [k for k, n in enumerate(cyc) if g.nodes[n]["kind"] == "out"]
            k = min(outs, key=lambda j: cyc[j])
            found.append(cyc[k:] + cyc[:k])
        cycles.extend(sorted(found))
    return sorted(cycles, key=lambda c: (c[0], len(c), c))


def loop_components(g):
    """The output ports of every strongly connected component that is a loop.

    Parameters
    ----------
    g : networkx.DiGraph
        A port graph from :func:`port_graph`.

    Returns
    -------
    list of list of PortRef
        One sorted list per algebraic loop (a component with a cycle),
        ordered by its smallest port.
    """
    import networkx as nx

    comps = []
    for comp in nx.strongly_connected_components(g):
        if len(comp) < 2:
            continue
        outs = sorted(PortRef(g.nodes[n]["block"], g.nodes[n]["port"]) for n in comp
                      if g.nodes[n]["kind"] == "out")
        comps.append(outs)
    return sorted(comps)


def check_loops(diagram, drivers, solve=False):
    """Raise :class:`AlgebraicLoopError` listing every loop; return the graph.

    Parameters
    ----------
    diagram : Diagram
    drivers : dict of PortRef to PortRef
    solve : bool
        The loops will be solved at run time (``algebraic_loops: solve``):
        do not raise.

    Returns
    -------
    networkx.DiGraph
        The port graph.
    """
    g = port_graph(diagram, drivers)
    if solve:
        return g
    loops = algebraic_loops(g)
    if loops:
        names = list(dict.fromkeys(node.rsplit(".", 1)[0] for c in loops for node in c))
        where = {n: diagram.block_location(n) for n in names}
        located = [(n, diagram.blocks[n].type_name, _at(where[n])) for n in names if where[n]]
        first = where[names[0]] if located and where[names[0]] else {"file": diagram.source}
        raise AlgebraicLoopError(loops, located, **first)
    return g


def _at(where):
    """``file:line:column`` of a location."""
    text = str(where["file"])
    for key in ("line", "column"):
        if where.get(key) is not None:
            text += f":{where[key]}"
    return text


def output_dependencies(diagram, drivers):
    """For each output port, the output ports it needs computed first.

    Returns
    -------
    dict of PortRef to list of PortRef
        Output port -> sources of its block's inputs that feed it directly.
    """
    deps = {}
    for name in sorted(diagram.blocks):
        block = diagram.blocks[name]
        ft = block.feedthrough()
        for o in block.outputs:
            deps[PortRef(name, o)] = sorted({drivers[PortRef(name, i)]
                                             for i in block.inputs if (i, o) in ft})
    return deps
