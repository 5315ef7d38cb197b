"""The diagram model: named blocks, connections between ports, named signals.

A :class:`Diagram` is what the YAML loader produces and what Python users
build by hand; both paths give equal objects. It is flat: subsystems are
expanded by the loader into dotted block names (``plant.H``). The model knows
nothing of solvers; :func:`blocksim.compile.compile_diagram` turns a valid
diagram into an executable plan.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .blocks.base import Block, get_block_type
from . import limits as _limits
from .errors import (BlocksimError, DiagramError, LimitError, did_you_mean, listing,
                     location_fields, natural_key)

__all__ = ["PortRef", "Connection", "Diagram"]


class PortRef(NamedTuple):
    """A port of a block, written ``block.port``.

    A named tuple ``(block, port)``: hashed, compared and ordered as the tuple
    (in C: the compiler keys its maps of 10^5 ports by these).
    """

    block: str
    port: str

    def __str__(self):
        return f"{self.block}.{self.port}"


@dataclass(frozen=True)
class Connection:
    """A wire from an output port to an input port.

    ``where`` (file, line, column of its source text) is ignored by equality.
    """

    src: PortRef
    dst: PortRef
    where: dict = field(default_factory=dict, compare=False, repr=False)

    def __str__(self):
        return f"{self.src} -> {self.dst}"


class Diagram:
    """A block diagram.

    Parameters
    ----------
    name : str
        Diagram name (used in messages and file names).
    description : str
        Free text.
    simulation : dict, optional
        Default options for :func:`blocksim.simulate` (``t_final``,
        ``solver``, ``dt``, ``rtol``, ``atol``, ``max_step``,
        ``output_interval``, ``output_times``).
    source : str, optional
        File the diagram was loaded from (for error locations).

    Attributes
    ----------
    name, description, source : str
        As given.
    simulation : dict
        As given (a copy).
    blocks : dict of str to Block
        Block name -> instance, in the order added.
    connections : list of Connection
        The wires, in the order added.
    signals : dict of str to PortRef
        Signal name -> the output port it names.
    where : dict of tuple to dict
        ``("block", name)``, ``("signal", name)`` or ``("simulation", key)``
        -> location of its definition (``file``, ``line``, ``column``), for
        messages.
    inports : dict of str to list of PortRef
        The diagram's interface when used as a subsystem: inport name -> the
        input ports it feeds (one or several). See :meth:`add_inport`.
    outports : dict of str to PortRef
        Outport name -> the output port it exposes. See :meth:`add_outport`.
    parameters : dict of str to object
        Resolved parameters of the file, name -> plain number or (nested)
        list, after variants and overrides; ``{}`` for a diagram built in
        Python. Informational: the blocks already hold their values.
    variants : dict of str to str
        Every variant the file defines: name -> description.
    applied_variants : tuple of str
        The variants applied when loading, in order.
    groups : dict of str to dict
        The subsystem tree, in file order: subsystem path (``"plant"``,
        ``"plant.act"``) -> ``{"parent"`` (path or ``None``), ``"name"``,
        ``"source"`` (file, or ``None`` for an inline diagram), ``"blocks"``
        (flat names of the blocks directly inside), ``"inports"`` (name ->
        list of flat input ports), ``"outports"`` (name -> flat output
        port), ``"parameters"`` (resolved), ``"where"``}; for drawing
        clusters.

    The last four describe where a loaded diagram came from; they take no
    part in ``==`` (two files giving the same blocks and wires are equal).

    Examples
    --------
    >>> import blocksim
    >>> d = blocksim.Diagram("lag")
    >>> _ = d.add("r", "Step", time=0.0)
    >>> _ = d.add("g", "TransferFunction", num=[1], den=[1, 1])
    >>> _ = d.connect("r.out", "g.in")
    >>> d.name_signal("y", "g.out")
    >>> res = blocksim.simulate(d, t_final=5.0)
    """

    def __init__(self, name="diagram", description="", simulation=None, source=None):
        self.name = name
        self.description = description
        self.simulation = dict(simulation or {})
        self.source = source
        self.blocks: dict[str, Block] = {}
        self.connections: list[Connection] = []
        self.signals: dict[str, PortRef] = {}
        self.where: dict[tuple, dict] = {}
        self.inports: dict[str, list[PortRef]] = {}
        self.outports: dict[str, PortRef] = {}
        self.parameters: dict[str, object] = {}
        self.variants: dict[str, str] = {}
        self.applied_variants: tuple[str, ...] = ()
        self.groups: dict[str, dict] = {}
        self._param_elements = 0  # numbers in all block parameters (blocksim.limits)
        #: Remarks of the loader that ``blocksim check`` prints (hidden parameters).
        self.notes: list[str] = []

    # -- building -----------------------------------------------------------
    def add(self, name, block, *, where=None, **params):
        """Add a block.

        Parameters
        ----------
        name : str
            Unique block name; dots separate subsystem levels.
        block : str or Block
            A registered type name (then ``params`` are its parameters) or a
            block instance.
        where : dict, optional
            ``file``, ``line``, ``column`` of the definition, for errors.
        **params
            The block type's parameters (see ``blocksim blocks TYPE``).

        Returns
        -------
        Block
            The block instance.
        """
        where = where or {}
        if not isinstance(name, str) or not name or name.startswith(".") or name.endswith("."):
            raise DiagramError(f"invalid block name {name!r}", **location_fields(where))
        if name in self.blocks:
            raise DiagramError("duplicate block name", block=name, **location_fields(where))
        lim = _limits.current()
        if len(self.blocks) >= lim.max_blocks:
            raise LimitError(f"more than {lim.max_blocks} blocks (limit max_blocks)",
                             limit="max_blocks", needed=len(self.blocks) + 1,
                             allowed=lim.max_blocks, block=name, **location_fields(where))
        try:
            if isinstance(block, Block):
                if params:
                    raise DiagramError("parameters given with a block instance")
                owner = block.owner
                if owner is not None and owner is not self:
                    raise DiagramError(
                        f"this block instance is already in diagram {owner.name!r}: its "
                        "widths and states are configured for that diagram; add "
                        "block.copy() instead")
                inst = block
            else:
                inst = get_block_type(block)(**params)
        except BlocksimError as err:
            raise err.located(block=name, **location_fields(where))
        total = getattr(self, "_param_elements", 0) + getattr(inst, "param_elements", 0)
        if total > lim.max_total_elements:
            raise LimitError(f"the block parameters of the diagram hold more than "
                             f"{lim.max_total_elements} numbers in all (limit "
                             f"max_total_elements)", limit="max_total_elements", needed=total,
                             allowed=lim.max_total_elements, block=name,
                             **location_fields(where))
        self._param_elements = total
        inst.owner = self
        self.blocks[name] = inst
        self.where[("block", name)] = where
        return inst

    def connect(self, src, dst, *, where=None):
        """Wire output port ``src`` to input port ``dst`` (``"block.port"``).

        A reference without a port (``"gain"``) means the block's only port.

        Parameters
        ----------
        src : str or PortRef
            The driving output port.
        dst : str or PortRef
            The driven input port.
        where : dict, optional
            ``file``, ``line``, ``column`` of the definition, for errors.

        Returns
        -------
        Connection
        """
        conn = Connection(self.port_ref(src, "output", where),
                          self.port_ref(dst, "input", where), where or {})
        self.connections.append(conn)
        return conn

    def name_signal(self, name, port, *, where=None):
        """Give the output port ``port`` the signal name ``name`` (logged by name).

        Parameters
        ----------
        name : str
            Signal name, unique in the diagram.
        port : str or PortRef
            The output port (``"block.port"``).
        where : dict, optional
            ``file``, ``line``, ``column`` of the definition, for errors.
        """
        where = where or {}
        if name in self.signals:
            raise DiagramError(f"duplicate signal name {name!r}", **location_fields(where))
        self.signals[name] = self.port_ref(port, "output", where)
        self.where[("signal", name)] = where

    def add_inport(self, name, ports, *, where=None):
        """Expose input port(s) as the inport ``name`` of the diagram's interface.

        Parameters
        ----------
        name : str
            Inport name, unique among the inports.
        ports : str or PortRef or sequence of them
            The input port(s) the inport feeds (``"block.port"``).
        where : dict, optional
            Location of the definition, for errors.

        Returns
        -------
        list of PortRef
        """
        where = where or {}
        if name in self.inports:
            raise DiagramError(f"duplicate inport name {name!r}", **location_fields(where))
        if isinstance(ports, (str, PortRef)):
            ports = [ports]
        refs = [self.port_ref(p, "input", where) for p in ports]
        self.inports[name] = refs
        self.where[("inport", name)] = where
        return refs

    def add_outport(self, name, port, *, where=None):
        """Expose the output port ``port`` as the outport ``name`` of the interface.

        Parameters
        ----------
        name : str
            Outport name, unique among the outports.
        port : str or PortRef
            The output port (``"block.port"``).
        where : dict, optional
            ``file``, ``line``, ``column`` of the definition, for errors.

        Returns
        -------
        PortRef
        """
        where = where or {}
        if name in self.outports:
            raise DiagramError(f"duplicate outport name {name!r}", **location_fields(where))
        ref = self.port_ref(port, "output", where)
        self.outports[name] = ref
        self.where[("outport", name)] = where
        return ref

    def block_location(self, name):
        """``file``, ``line``, ``column`` of block ``name`` in its file (the known ones).

        Parameters
        ----------
        name : str
            A block of this diagram.

        Returns
        -------
        dict
            Error fields (:func:`~blocksim.errors.location_fields`); empty for
            a block added from Python.
        """
        return location_fields(self.where.get(("block", name), {}))

    def port_ref(self, text, kind, where=None):
        """The :class:`PortRef` a reference names, checked against the blocks.

        Parameters
        ----------
        text : str or PortRef
            ``"block.port"``, or ``"block"`` for a block's only port.
        kind : {"input", "output"}
            Which ports of the block ``text`` may name.
        where : dict, optional
            Location of the reference, for errors.

        Raises
        ------
        DiagramError
            Unknown block or port, or a bare block name of a block with
            several ports of ``kind``; the message lists what exists.
        """
        if isinstance(text, PortRef):
            text = str(text)
        where = where or {}
        if not isinstance(text, str) or not text.strip():
            raise DiagramError(f"expected 'block.port', got {text!r}", **location_fields(where))
        text = text.strip()
        if text in self.blocks:
            return self._default_port(text, kind, where)
        block, dot, port = text.rpartition(".")
        if not dot:
            raise DiagramError(f"unknown block {text!r}" + did_you_mean(text, self.blocks),
                               **location_fields(where))
        if block not in self.blocks:
            raise DiagramError(f"unknown block {block!r} in {text!r}"
                               + did_you_mean(block, self.blocks), **location_fields(where))
        ports = self._ports(block, kind)
        if port not in ports:
            raise DiagramError(
                f"unknown {kind} port {port!r} (it has {listing(ports)})"
                + self._suggest_port(block, port, ports, kind), block=block, port=port,
                **location_fields(where))
        return PortRef(block, port)

    def _suggest_port(self, block, port, ports, kind):
        """Did-you-mean for a port; ``in`` on ``in1 ... inN``: the first free one."""
        numbered = sorted((p for p in ports if p.startswith(port) and p[len(port):].isdigit()),
                          key=natural_key)
        if numbered:
            taken = ({str(c.dst.port) for c in self.connections if c.dst.block == block}
                     if kind == "input" else set())
            free = [p for p in numbered if p not in taken]
            return f"; did you mean {(free or numbered)[0]!r}?"
        return did_you_mean(port, ports)

    def _ports(self, block, kind):
        b = self.blocks[block]
        return b.outputs if kind == "output" else b.inputs

    def _default_port(self, block, kind, where):
        ports = list(self._ports(block, kind))
        if len(ports) != 1:
            raise DiagramError(f"has {len(ports)} {kind} ports ({listing(ports)}): name one",
                               block=block, **location_fields(where))
        return PortRef(block, ports[0])

    # -- checking -----------------------------------------------------------
    def driver_of(self):
        """Map each connected input :class:`PortRef` to its source port.

        Raises
        ------
        DiagramError
            Two sources drive one input.
        """
        drivers = {}
        for c in self.connections:
            if c.dst in drivers:
                raise DiagramError(
                    f"input has two sources: {drivers[c.dst]} and {c.src}",
                    block=c.dst.block, port=c.dst.port, **location_fields(c.where))
            drivers[c.dst] = c.src
        return drivers

    def validate(self):
        """Check the wiring: every input driven exactly once.

        Widths and algebraic loops are checked by the compiler.

        Raises
        ------
        DiagramError
            Naming the block and port at fault.
        """
        drivers = self.driver_of()
        for name in sorted(self.blocks):
            for port in self.blocks[name].inputs:
                if PortRef(name, port) not in drivers:
                    raise DiagramError("input is not connected", block=name, port=port,
                                       **self.block_location(name))
        return drivers

    def signal_name(self, ref):
        """Signal name of output port ``ref``: its alias, else ``block.port``.

        Parameters
        ----------
        ref : PortRef
            An output port.

        Returns
        -------
        str
        """
        for name, r in self.signals.items():
            if r == ref:
                return name
        return str(ref)

    # -- comparison -----------------------------------------------------------
    def to_dict(self):
        """A plain description (types, parameters, wires, signals, interface) for comparison."""
        return {
            "name": self.name,
            "description": self.description,
            "simulation": dict(self.simulation),
            "blocks": {n: {"type": b.type_name, "params": {k: _plain(v) for k, v in b.params.items()}}
                       for n, b in sorted(self.blocks.items())},
            "connections": sorted((str(c.src), str(c.dst)) for c in self.connections),
            "signals": {k: str(v) for k, v in sorted(self.signals.items())},
            "inports": {k: [str(r) for r in v] for k, v in sorted(self.inports.items())},
            "outports": {k: str(v) for k, v in sorted(self.outports.items())},
        }

    def __eq__(self, other):
        return isinstance(other, Diagram) and self.to_dict() == other.to_dict()

    def __repr__(self):
        return (f"<Diagram {self.name!r}: {len(self.blocks)} blocks, "
                f"{len(self.connections)} connections>")


def _plain(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value

