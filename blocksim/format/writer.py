"""Write a :class:`~blocksim.model.Diagram` as a YAML diagram file.

The model is flat, so the writer writes the *flat* form: one ``blocks:``
entry per block (subsystem blocks keep their dotted names, ``plant.H``), no
``parameters:`` section (every value is written as the number or list the
block holds), connections grouped by source (``src.port -> a.in, b.in``),
the named signals and the diagram's own ``inports``/``outports``. Loading the written file gives a diagram equal
(``==``) to the one written.

Only parameters that differ from the block type's default are written.
Arrays of blocks (``lag[i in 1..N]``) and connection patterns come out
expanded: one entry per instance (``lag[1]``, ...) and one connection per
wire; the diagram parameters a block expression uses are in its
``constants`` (see :mod:`blocksim.format.scoping`).

>>> import blocksim
>>> from blocksim.format.writer import dump
>>> d = blocksim.Diagram("lag")
>>> _ = d.add("g", "TransferFunction", num=[1], den=[0.5, 1])
>>> print(dump(d), end="")
blocksim: 1
name: lag
blocks:
  g:
    type: TransferFunction
    num: [1]
    den: [0.5, 1]
"""

from __future__ import annotations

import os

import numpy as np
import yaml

from ..atomic import atomic_write
from ..blocks.base import block_types
from ..errors import DiagramError
from ..model import PortRef
from . import loader as _loader
from . import params as _params
from .yamlsafe import FLOAT_PATTERN, INF_PATTERN, NAN_PATTERN, OCTAL_PATTERN

__all__ = ["dump", "write"]


class _Dumper(yaml.SafeDumper):
    """SafeDumper that also quotes strings the loader would read as numbers.

    The loader uses the YAML 1.2 core schema (``1e-3`` and ``0o17`` are
    numbers); the stock resolver (YAML 1.1) knows ``yes``/``on``. A string
    either would read as a non-string is written quoted, so the file means
    the same to both.
    """

    def increase_indent(self, flow=False, indentless=False):
        # Indent lists under their key (the stock dumper puts "- " flush left).
        return super().increase_indent(flow, False)


_Dumper.add_implicit_resolver(
    "tag:yaml.org,2002:float", FLOAT_PATTERN, list("-+.0123456789"))
_Dumper.add_implicit_resolver("tag:yaml.org,2002:int", OCTAL_PATTERN, ["0"])
_Dumper.add_implicit_resolver("tag:yaml.org,2002:float", INF_PATTERN, list("-+."))
_Dumper.add_implicit_resolver("tag:yaml.org,2002:float", NAN_PATTERN, ["."])


def _is_scalar(v):
    return v is None or isinstance(v, (bool, int, float, str))


def _represent_list(dumper, data):
    # Rows of numbers inline ([1, 2]); strings (connections) one per line.
    flow = all(v is None or isinstance(v, (bool, int, float)) for v in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


def _represent_str(dumper, data):
    if "\n" in data:
        return dumper.represent_scalar("tag:yaml.org,2002:str", data, style="|")
    return dumper.represent_scalar("tag:yaml.org,2002:str", data)


def _represent_dict(dumper, data):
    return dumper.represent_mapping("tag:yaml.org,2002:map", data.items(), flow_style=False)


_Dumper.add_representer(list, _represent_list)
_Dumper.add_representer(str, _represent_str)
_Dumper.add_representer(dict, _represent_dict)


def _same(a, b):
    try:
        return bool(a == b) and type(a) is type(b) or (
            _is_number(a) and _is_number(b) and a == b)
    except (ValueError, TypeError):
        return False


def _is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _value(value, kind, block, param, base_dir):
    """A parameter value as plain YAML data, or an error if it has none."""
    value = _params.to_plain(value)
    eq_rule = kind not in _params.NUMERIC_KINDS and kind not in _params.LITERAL_KINDS \
        and kind not in _params.MAPPING_KINDS

    def check(v):
        if isinstance(v, list):
            for item in v:
                check(item)
        elif isinstance(v, dict):
            for k, item in v.items():
                if not isinstance(k, str):
                    raise DiagramError(f"cannot write the mapping key {k!r} (keys are names)",
                                       block=block, param=param)
                check(item)
        elif not _is_scalar(v) or v is None and kind in _params.NUMERIC_KINDS:
            raise DiagramError(f"cannot write a {type(v).__name__} value in a diagram file "
                               f"(parameters are numbers, lists of numbers or strings)",
                               block=block, param=param)
        elif isinstance(v, str) and eq_rule and v.lstrip().startswith("="):
            raise DiagramError(f"cannot write the literal string {v!r}: in this parameter "
                               f"a string starting with '=' is an expression",
                               block=block, param=param)

    check(value)
    if isinstance(value, str) and kind in _params.PATH_KINDS and base_dir is not None \
            and os.path.isabs(value):
        return os.path.relpath(value, base_dir)
    return value


def to_data(diagram, *, base_dir=None):
    """The plain mapping :func:`dump` writes (for tools that emit YAML themselves)."""
    types = block_types()
    data = {"blocksim": _loader.FORMAT_VERSION, "name": diagram.name}
    if diagram.description:
        data["description"] = diagram.description
    sim = {}
    for key, value in (diagram.simulation or {}).items():
        if key not in _loader.SIMULATION_KEYS:
            raise DiagramError(f"simulation option {key!r} cannot be written in a diagram "
                               f"file (it has {', '.join(_loader.SIMULATION_KEYS)})")
        sim[key] = _params.to_plain(value)
    if sim:
        data["simulation"] = {k: sim[k] for k in _loader.SIMULATION_KEYS if k in sim}
    blocks = {}
    for name, block in diagram.blocks.items():
        if not _loader.BLOCK_NAME.match(name):
            raise DiagramError("cannot write this block name: a diagram file needs names "
                               "of letters, digits and '_' (dots between subsystem levels)",
                               block=name)
        tname = block.type_name
        if types.get(tname) is not type(block):
            raise DiagramError(f"block type {tname!r} is not registered, so a file naming it "
                               f"could not be loaded", block=name)
        entry = {"type": tname}
        for p in type(block).parameters:
            value = block.params.get(p.name, p.default)
            if not p.required and _same(_params.to_plain(value), _params.to_plain(p.default)):
                continue
            entry[p.name] = _value(value, p.kind, name, p.name, base_dir)
        blocks[name] = entry
    if blocks:
        data["blocks"] = blocks
    order, fan = [], {}
    for c in diagram.connections:
        src = str(c.src)
        if src not in fan:
            fan[src] = []
            order.append(src)
        fan[src].append(str(c.dst))
    if order:
        data["connections"] = [f"{s} -> {', '.join(fan[s])}" for s in order]
    if diagram.signals:
        for sname in diagram.signals:
            if not _loader.BLOCK_NAME.match(sname):
                raise DiagramError(f"cannot write signal name {sname!r}: a diagram file needs "
                                   f"names of letters, digits and '_'")
        data["signals"] = {k: str(v) for k, v in diagram.signals.items()}
    for section, ports in (("inports", diagram.inports), ("outports", diagram.outports)):
        if ports:
            data[section] = {k: _port_text(v) for k, v in ports.items()}
    return data


def _port_text(refs):
    """``"block.port"``, or a list of them for an inport feeding several ports."""
    if isinstance(refs, (str, PortRef)):
        return str(refs)
    return str(refs[0]) if len(refs) == 1 else [str(r) for r in refs]  # [] stays a list


def dump(diagram, *, base_dir=None):
    """The diagram as YAML text in the flat form of the format.

    Parameters
    ----------
    diagram : Diagram
    base_dir : str, optional
        Directory the file will live in: absolute ``path`` parameters are
        written relative to it.

    Raises
    ------
    DiagramError
        Something the format cannot hold: an unregistered block class, a
        name with spaces, a Python object as a parameter value.
    """
    data = to_data(diagram, base_dir=base_dir)
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, allow_unicode=True,
                     default_flow_style=False, width=100)


def write(diagram, path):
    """Write the diagram to ``path`` (atomically: a complete file or none).

    The file gets the permissions :func:`open` would give it (``0o666`` less
    the umask).
    """
    path = os.fspath(path)
    text = dump(diagram, base_dir=os.path.dirname(os.path.abspath(path)))
    atomic_write(path, lambda f: f.write(text), text=True)


# numpy arrays never reach the dumper (to_plain), but be safe for direct use.
_Dumper.add_representer(np.ndarray, lambda d, a: _represent_list(d, a.tolist()))
