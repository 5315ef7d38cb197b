"""Load a YAML diagram file into a validated, flat :class:`~blocksim.model.Diagram`.

The format is described in ``docs/format.md``; this module is its reference
implementation. In short::

    blocksim: 1
    name: lag
    parameters: {tau: 0.5}
    simulation: {t_final: 5}
    blocks:
      r: {type: Step, time: 0}
      g: {type: TransferFunction, num: [1], den: "[tau, 1]"}
    connections:
      - r.out -> g.in
    signals:
      y: g.out

Reading is safe and bounded: YAML is parsed into plain mappings, lists,
strings, numbers, booleans and nulls only (no tags, no Python objects), with
the YAML 1.2 core schema (``yes``/``no`` are strings, ``1e-3`` is a number).
Aliases are expanded by reference and counted, so a "billion laughs" file is
refused at once; nesting depth, file size and the total number of nodes are
limited. Every value keeps its line and column, and every error names
``file:line:column``, the block and the port or parameter concerned.

Subsystems (``subsystem: file.yaml`` or an inline diagram) are flattened into
dotted block names (``plant.H``); their inports and outports are resolved by
rewiring, so no pass-through blocks exist at run time. The tree of subsystems
is kept on the diagram as ``diagram.groups`` (see :func:`load_file`).
"""

from __future__ import annotations

import os
import re

import yaml

from ..blocks.base import did_you_mean, get_block_type
from ..errors import BlocksimError, DiagramError, ParameterError
from ..model import Diagram
from . import params as _params

__all__ = [
    "FORMAT_VERSION",
    "FILE_KEYS",
    "INLINE_KEYS",
    "SIMULATION_KEYS",
    "BLOCK_KEYS",
    "SUBSYSTEM_KEYS",
    "VARIANT_KEYS",
    "SOLVER_NAMES",
    "MAX_FILE_BYTES",
    "MAX_NODES",
    "MAX_DEPTH",
    "MAX_SUBSYSTEM_DEPTH",
    "load_file",
    "load_string",
    "read_yaml",
]

#: The format version this loader reads (the ``blocksim:`` key).
FORMAT_VERSION = 1

# -- key tables (the JSON schema is generated from these) ---------------------
#: Top-level keys of a diagram file, with a one-line description.
FILE_KEYS = {
    "blocksim": "format version; must be 1",
    "name": "diagram name (messages, file names)",
    "description": "free text",
    "parameters": "ordered name -> value or expression; each sees the ones above it",
    "simulation": "default options of the run",
    "blocks": "block name -> {type: BlockType, parameters...} or {subsystem: ...}",
    "connections": "list of 'src.port -> dst.port[, dst2.port ...]'",
    "signals": "signal name -> 'block.port' (an output port)",
    "variants": "variant name -> {description, parameters, simulation} overrides",
    "inports": "(subsystems) inport name -> internal input port(s)",
    "outports": "(subsystems) outport name -> internal output port",
}
#: Keys of an inline subsystem diagram (``subsystem: {...}``).
INLINE_KEYS = {k: v for k, v in FILE_KEYS.items()
               if k not in ("blocksim", "simulation", "variants")}
#: ``simulation:`` keys -> (kind, description). Numbers may be expressions.
SIMULATION_KEYS = {
    "t_final": ("number", "end time, s"),
    "t0": ("number", "start time, s"),
    "solver": ("str", "solver name"),
    "dt": ("number", "step of the fixed-step solvers, s (> 0)"),
    "rtol": ("number", "relative tolerance of the adaptive solvers (> 0)"),
    "atol": ("number", "absolute tolerance of the adaptive solvers (> 0)"),
    "max_step": ("number", "largest adaptive step, s (> 0)"),
    "output_interval": ("number", "log every output_interval s (> 0)"),
}
_POSITIVE = ("t_final", "dt", "rtol", "atol", "max_step", "output_interval")
#: Keys of a block entry besides the block's own parameters.
BLOCK_KEYS = {"type": "registered block type name"}
#: Keys of a subsystem block entry.
SUBSYSTEM_KEYS = {
    "subsystem": "a YAML file (relative to this file) or an inline diagram",
    "parameters": "child parameter name -> value or expression over this file's parameters",
}
#: Keys of a variant.
VARIANT_KEYS = {
    "description": "free text",
    "parameters": "parameter name -> new value or expression",
    "simulation": "simulation settings to change",
}


def _solver_names():
    from ..solvers import SOLVERS
    return tuple(SOLVERS)


SOLVER_NAMES = _solver_names()

# -- limits ---------------------------------------------------------------------
#: Largest diagram file read, in bytes.
MAX_FILE_BYTES = 10 * 1024 * 1024
#: Most YAML nodes in one file, counting every alias expansion.
MAX_NODES = 100_000
#: Deepest nesting of YAML mappings and lists.
MAX_DEPTH = 64
#: Deepest nesting of subsystems.
MAX_SUBSYSTEM_DEPTH = 32

_BLOCK_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*\Z")
_LOCAL_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def _loc(where):
    return {k: where[k] for k in ("file", "line", "column") if where and where.get(k) is not None}


# =============================================================================
# Safe, bounded, located YAML
# =============================================================================

class YMap(dict):
    """A YAML mapping that remembers where its keys and values are.

    Attributes
    ----------
    where : dict
        ``file``/``line``/``column`` (1-based) of the mapping.
    key_where, value_where : dict of str to dict
        Location of each key and of its value.
    value_style : dict of str to tuple
        ``(quoted, single_line)`` of scalar values.
    """

    def __init__(self, where):
        super().__init__()
        self.where = where
        self.key_where = {}
        self.value_where = {}
        self.value_style = {}


class YList(list):
    """A YAML sequence that remembers where its items are."""

    def __init__(self, where):
        super().__init__()
        self.where = where
        self.item_where = []
        self.item_style = []


_Y = "tag:yaml.org,2002:"
_CORE_TAGS = {_Y + t for t in ("str", "int", "float", "bool", "null", "seq", "map")}
_NULL = re.compile(r"(?:~|null|Null|NULL|)\Z")
_BOOL = {"true": True, "True": True, "TRUE": True,
         "false": False, "False": False, "FALSE": False}
_INT = re.compile(r"[-+]?[0-9]+\Z")
_HEX = re.compile(r"0x[0-9a-fA-F]+\Z")
_OCT = re.compile(r"0o[0-7]+\Z")
_FLOAT = re.compile(r"[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?\Z")
_INF = re.compile(r"([-+]?)\.(?:inf|Inf|INF)\Z")
_NAN = re.compile(r"\.(?:nan|NaN|NAN)\Z")


def resolve_plain(text):
    """Value of a plain (unquoted) YAML scalar under the YAML 1.2 core schema."""
    if _NULL.match(text):
        return None
    if text in _BOOL:
        return _BOOL[text]
    if _INT.match(text):
        return int(text)
    if _HEX.match(text):
        return int(text[2:], 16)
    if _OCT.match(text):
        return int(text[2:], 8)
    if _FLOAT.match(text):
        return float(text)
    m = _INF.match(text)
    if m:
        return float(m.group(1) + "inf")
    if _NAN.match(text):
        return float("nan")
    return text


def _tagged(text, tag, where):
    """Value of a scalar with an explicit core tag (``!!str 12``)."""
    kind = tag[len(_Y):]
    if kind == "str":
        return text
    value = resolve_plain(text)
    ok = {"int": lambda v: isinstance(v, int) and not isinstance(v, bool),
          "float": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
          "bool": lambda v: isinstance(v, bool),
          "null": lambda v: v is None}.get(kind)
    if ok is None or not ok(value):
        raise DiagramError(f"!!{kind} scalar {text!r} is not a valid {kind}", **_loc(where))
    return float(value) if kind == "float" else value


_Parser = getattr(yaml, "CSafeLoader", None) or yaml.SafeLoader


def read_yaml(path):
    """Read and parse one diagram file into :class:`YMap` (the top mapping).

    Raises
    ------
    DiagramError
        Missing file, a directory, unreadable, too large, not UTF-8 text,
        malformed YAML, too many nodes or too deep, not a single mapping.
    """
    fname = os.fspath(path)
    where = {"file": fname}
    if os.path.isdir(fname):
        raise DiagramError("is a directory, expected a YAML diagram file", **where)
    try:
        with open(fname, "rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise DiagramError("no such file (expected a YAML diagram file)", **where) from None
    except OSError as exc:
        raise DiagramError(f"cannot read the file: {exc.strerror or exc}", **where) from None
    if len(data) > MAX_FILE_BYTES:
        raise DiagramError(f"file is larger than {MAX_FILE_BYTES // (1024 * 1024)} MB; "
                           f"a diagram file is expected to be small text", **where)
    return parse_yaml(decode(data, fname), fname)


def decode(data, fname):
    """UTF-8 text of ``data`` (BOM allowed), or a located error."""
    def pos(index):
        line = data.count(b"\n", 0, index) + 1
        col = index - (data.rfind(b"\n", 0, index) + 1) + 1
        return {"file": fname, "line": line, "column": col}

    nul = data.find(b"\x00")
    if nul >= 0:
        raise DiagramError("binary data (a NUL byte), expected a UTF-8 YAML text file",
                           **pos(nul))
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DiagramError(f"not UTF-8 text (byte 0x{data[exc.start]:02x}); a diagram file "
                           f"must be UTF-8 encoded YAML", **pos(exc.start)) from None
    return text


def parse_yaml(text, fname="<string>"):
    """Compose YAML text into located plain values; see :func:`read_yaml`."""
    if not text.strip() or all(not ln.strip() or ln.lstrip().startswith("#")
                               for ln in text.splitlines()):
        raise DiagramError("empty file: expected a mapping that starts with 'blocksim: 1'",
                           file=fname, line=1, column=1)
    try:
        root = _compose(text, fname)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = {"file": fname}
        if mark is not None:
            where.update(line=mark.line + 1, column=mark.column + 1)
        problem = " ".join(p for p in (exc.context, exc.problem) if p)
        if "nesting depth" in problem:
            # PyYAML >= 6.0.4 has its own flow-nesting limit, hit while scanning
            # ahead before the composer sees MAX_DEPTH levels.
            raise DiagramError(f"nested too deeply (more than {MAX_DEPTH} levels of "
                               f"mappings and lists)", **where) from None
        raise DiagramError(f"malformed YAML: {problem or exc}", **where) from None
    except yaml.reader.ReaderError as exc:
        index = max(int(getattr(exc, "position", 0) or 0), 0)
        line = text.count("\n", 0, index) + 1
        column = index - (text.rfind("\n", 0, index) + 1) + 1
        char = exc.character
        code = ord(char) if isinstance(char, str) and len(char) == 1 else char
        shown = f"U+{code:04X}" if isinstance(code, int) else repr(code)
        raise DiagramError(f"character {shown} is not allowed in YAML ({exc.reason}); a diagram "
                           f"file is UTF-8 text", file=fname, line=line, column=column) from None
    except yaml.YAMLError as exc:
        raise DiagramError(f"malformed YAML: {exc}", file=fname) from None
    if root is _NOTHING or root is None:
        raise DiagramError("empty file: expected a mapping that starts with 'blocksim: 1'",
                           file=fname, line=1, column=1)
    if not isinstance(root, YMap):
        raise DiagramError(f"expected a mapping at the top level (keys such as 'blocksim', "
                           f"'blocks', 'connections'), got {_kind(root)}",
                           file=fname, line=1, column=1)
    return root


_NOTHING = object()


def _kind(value):
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, bool):
        return f"the boolean {value}"
    if value is None:
        return "null"
    if isinstance(value, (int, float)):
        return f"the number {value!r}"
    return f"the string {value!r}"


class _Frame:
    __slots__ = ("container", "anchor", "size", "key", "key_where", "merges", "explicit")

    def __init__(self, container, anchor):
        self.container = container
        self.anchor = anchor
        self.size = 1
        self.key = _NOTHING
        self.key_where = None
        self.merges = []
        self.explicit = set()


def _compose(text, fname):
    """Event-driven composer: located plain values, counted and depth-limited."""
    parser = _Parser(text)
    anchors = {}
    stack = []
    total = 0
    documents = 0
    root = _NOTHING

    def at(mark):
        return {"file": fname, "line": mark.line + 1, "column": mark.column + 1}

    def check_tag(tag, where, expected):
        if tag is None or tag == "!" or tag == _Y + expected:
            return
        if tag in _CORE_TAGS:
            raise DiagramError(f"tag {tag.replace(_Y, '!!')} does not fit here", **_loc(where))
        shown = tag.replace(_Y, "!!")
        raise DiagramError(f"YAML tag {shown!r} is not allowed: diagram files are plain YAML "
                           f"(mappings, lists, strings, numbers, booleans, null); write "
                           f"expressions as strings", **_loc(where))

    def add(value, size, where, style=(False, True)):
        nonlocal root
        if not stack:
            root = value
            return
        frame = stack[-1]
        frame.size += size
        c = frame.container
        if isinstance(c, YList):
            c.append(value)
            c.item_where.append(where)
            c.item_style.append(style)
            return
        if frame.key is _NOTHING:
            raise AssertionError("key handled by caller")
        key = frame.key
        frame.key = _NOTHING
        if key == "<<":
            items = value if isinstance(value, YList) else [value]
            for m in items:
                if not isinstance(m, YMap):
                    raise DiagramError("a merge key '<<' needs a mapping or a list of "
                                       "mappings (usually an alias like *base)", **_loc(where))
            frame.merges.extend(items)
            return
        if key in c:
            first = c.key_where[key]
            raise DiagramError(f"duplicate key {key!r} (first at line {first['line']})",
                               **_loc(frame.key_where))
        frame.explicit.add(key)
        c[key] = value
        c.key_where[key] = frame.key_where
        c.value_where[key] = where
        c.value_style[key] = style

    try:
        while True:
            ev = parser.get_event()
            if ev is None:
                break
            cls = type(ev)
            if cls is yaml.StreamEndEvent:
                break
            if cls is yaml.DocumentStartEvent:
                documents += 1
                if documents > 1:
                    raise DiagramError("more than one YAML document ('---'): a diagram file "
                                       "holds exactly one", **at(ev.start_mark))
                continue
            if cls in (yaml.StreamStartEvent, yaml.DocumentEndEvent):
                continue
            where = at(ev.start_mark)
            if cls in (yaml.ScalarEvent, yaml.SequenceStartEvent, yaml.MappingStartEvent,
                       yaml.AliasEvent):
                total += 1
                if total > MAX_NODES:
                    raise DiagramError(f"too many YAML nodes (more than {MAX_NODES}, each alias "
                                       f"counted as the nodes it repeats): refusing the file",
                                       **where)
            key_slot = bool(stack) and isinstance(stack[-1].container, YMap) \
                and stack[-1].key is _NOTHING
            if cls is yaml.ScalarEvent:
                if key_slot:
                    if ev.tag not in (None, "!", _Y + "str"):
                        check_tag(ev.tag, where, "str")
                    stack[-1].key = ev.value
                    stack[-1].key_where = where
                    continue
                quoted = bool(ev.style) and ev.style in "'\""
                single = ev.start_mark.line == ev.end_mark.line
                if ev.tag is None or ev.tag == "!":
                    plain = ev.implicit[0] and not ev.style and ev.tag is None
                    value = resolve_plain(ev.value) if plain else ev.value
                elif ev.tag in _CORE_TAGS and ev.tag not in (_Y + "seq", _Y + "map"):
                    value = _tagged(ev.value, ev.tag, where)
                else:
                    check_tag(ev.tag, where, "str")
                    value = ev.value
                if ev.anchor is not None:
                    anchors[ev.anchor] = (value, 1, (quoted, single))
                add(value, 1, where, (quoted, single))
            elif cls is yaml.AliasEvent:
                if ev.anchor not in anchors:
                    raise DiagramError(f"unknown alias *{ev.anchor} (an alias must follow its "
                                       f"anchor &{ev.anchor}, outside it)", **where)
                value, size, style = anchors[ev.anchor]
                total += size - 1
                if total > MAX_NODES:
                    raise DiagramError(f"alias *{ev.anchor} expands the document past "
                                       f"{MAX_NODES} YAML nodes (nested aliases, an 'alias "
                                       f"bomb'?): refusing the file", **where)
                if key_slot:
                    raise DiagramError("an alias cannot be a mapping key", **where)
                add(value, size, where, style)
            elif cls in (yaml.SequenceStartEvent, yaml.MappingStartEvent):
                if key_slot:
                    raise DiagramError("a mapping key must be a plain name, not a "
                                       + ("list" if cls is yaml.SequenceStartEvent
                                          else "mapping"), **where)
                is_seq = cls is yaml.SequenceStartEvent
                check_tag(ev.tag, where, "seq" if is_seq else "map")
                if len(stack) >= MAX_DEPTH:
                    raise DiagramError(f"nested too deeply (more than {MAX_DEPTH} levels of "
                                       f"mappings and lists)", **where)
                stack.append(_Frame(YList(where) if is_seq else YMap(where), ev.anchor))
            elif cls in (yaml.SequenceEndEvent, yaml.MappingEndEvent):
                frame = stack.pop()
                c = frame.container
                for m in frame.merges:
                    for k, v in m.items():
                        if k not in c:
                            c[k] = v
                            c.key_where[k] = m.key_where[k]
                            c.value_where[k] = m.value_where[k]
                            c.value_style[k] = m.value_style[k]
                if frame.anchor is not None:
                    anchors[frame.anchor] = (c, frame.size, (False, False))
                add(c, frame.size, c.where, (False, False))
    finally:
        parser.dispose()
    return root


# =============================================================================
# From located values to a Diagram
# =============================================================================

def load_file(path, *, variants=(), overrides=None):
    """Load a diagram file.

    Parameters
    ----------
    path : str or os.PathLike
        The YAML file.
    variants : sequence of str
        Names of variants of the file, applied in order (later wins where
        two set the same parameter or simulation setting).
    overrides : dict, optional
        Parameter name -> value (a number, a list, or an expression string),
        applied after the variants.

    Returns
    -------
    Diagram
        Flat; subsystem blocks carry dotted names. Besides the model's
        attributes the loader sets:

        ``parameters`` : dict
            Resolved top-level parameters (plain lists and numbers).
        ``variants`` : dict
            Variant name -> description, every variant the file defines.
        ``applied_variants`` : tuple of str
            The variants applied, in order.
        ``groups`` : dict
            Subsystem path (``"plant"``, ``"plant.act"``) -> ``{"parent"``
            (path or ``None``), ``"name"``, ``"source"`` (file or ``None``
            for an inline diagram), ``"blocks"`` (flat names of the blocks
            directly inside), ``"inports"`` (name -> list of flat input
            ports), ``"outports"`` (name -> flat output port),
            ``"parameters"`` (resolved), ``"where"``}, in file order; for
            drawing clusters.

    Raises
    ------
    DiagramError
        Anything wrong in the file, located (``file:line:column``).
    """
    fname = os.fspath(path)
    doc = read_yaml(fname)
    return _Loader(fname).load(doc, variants, overrides)


def load_string(text, *, source="<string>", base_dir=None, variants=(), overrides=None):
    """Load a diagram from YAML text; see :func:`load_file`.

    ``base_dir`` (default: the directory of ``source`` if it is a path, else
    the working directory) is where relative file names are resolved.
    """
    doc = parse_yaml(text, source)
    return _Loader(source, base_dir=base_dir).load(doc, variants, overrides)


class _Interface:
    """What a subsystem exposes to its parent: flat ports of its inports/outports."""

    def __init__(self, path, inports, outports, where):
        self.path = path
        self.inports = inports      # name -> list of flat input refs
        self.outports = outports    # name -> flat output ref
        self.where = where
        self.driven = set()


class _Context:
    """One diagram body being expanded: a file or an inline subsystem."""

    def __init__(self, file, base_dir, prefix, scope, group, depth=0):
        self.depth = depth
        self.file = file
        self.base_dir = base_dir
        self.prefix = prefix
        self.scope = scope
        self.group = group
        self.local = {}       # local block name -> flat name (regular blocks)
        self.subs = {}        # local block name -> _Interface

    def w(self, where):
        return where or {"file": self.file}


def _check_keys(mapping, allowed, what, file):
    for key in mapping:
        if key not in allowed:
            raise DiagramError(f"unknown key {key!r} in {what} (expected one of "
                               f"{', '.join(allowed)})" + did_you_mean(key, allowed),
                               **_loc(mapping.key_where.get(key, {"file": file})))


def _expect(value, types, where, what, expected):
    if not isinstance(value, types) or (isinstance(value, bool) and bool not in _flat(types)):
        raise DiagramError(f"{what}: expected {expected}, got {_kind(value)}", **_loc(where))
    return value


def _flat(types):
    return types if isinstance(types, tuple) else (types,)


def _mapping(parent, key, what, file):
    """``parent[key]`` as a YMap (``{}`` when absent or null)."""
    if key not in parent or parent[key] is None:
        return YMap(parent.key_where.get(key, {"file": file}))
    value = parent[key]
    if not isinstance(value, YMap):
        raise DiagramError(f"{what}: expected a mapping, got {_kind(value)}",
                           **_loc(parent.value_where[key]))
    return value


def _list(parent, key, what, file):
    if key not in parent or parent[key] is None:
        return YList(parent.key_where.get(key, {"file": file}))
    value = parent[key]
    if not isinstance(value, YList):
        raise DiagramError(f"{what}: expected a list, got {_kind(value)}",
                           **_loc(parent.value_where[key]))
    return value


def _is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


class _Loader:
    def __init__(self, source, base_dir=None):
        self.source = source
        if base_dir is None:
            base_dir = os.path.dirname(os.path.abspath(source)) if _is_path(source) \
                else os.getcwd()
        self.base_dir = base_dir
        self.diagram = None
        self.groups = {}
        self.files = []  # stack of real paths being expanded (cycle check)

    # -- top level -----------------------------------------------------------
    def load(self, doc, variants, overrides):
        file = self.source
        _check_keys(doc, FILE_KEYS, "the diagram file", file)
        self._check_version(doc, file)
        if isinstance(variants, str):
            variants = (variants,)
        variants = tuple(variants or ())
        name = self._text(doc, "name", file, default=_default_name(file))
        description = self._text(doc, "description", file, default="")
        d = Diagram(name, description, source=file)
        self.diagram = d
        scope = self._scope(doc, file, "file")
        defined = self._variants(doc, file, scope)
        sim_layers = []
        for v in variants:
            if not isinstance(v, str) or v not in defined:
                raise DiagramError(
                    f"no variant {v!r} in this file"
                    + (did_you_mean(v, defined)
                       or (f" (it defines {', '.join(repr(n) for n in defined)})" if defined
                           else " (it defines no variants)")), file=file)
            entry = defined[v]
            for pname, value in entry["parameters"].items():
                scope.override(pname, value, entry["parameters"].value_where[pname],
                               origin=f"variant {v!r}")
            sim_layers.append(entry["simulation"])
        for pname, value in (overrides or {}).items():
            evaluated = not isinstance(value, str)
            scope.override(pname, value, {"file": file}, origin="override",
                           evaluated=evaluated)
        if _is_path(file):
            self.files.append(os.path.realpath(file))
        env = scope.resolve()
        d.simulation = self._simulation(doc, file, env, sim_layers)
        ctx = _Context(file, self.base_dir, "", scope, None)
        self._body(doc, ctx)
        self._check_driven(ctx)
        if "inports" in doc or "outports" in doc:
            # A subsystem file loaded on its own: check its interface (not wired).
            self._interface(doc, ctx, "", doc.where)
        d.parameters = {k: _params.to_plain(v) for k, v in env.items()}
        d.variants = {k: v["description"] for k, v in defined.items()}
        d.applied_variants = variants
        d.groups = self.groups
        return d

    def _check_version(self, doc, file):
        if "blocksim" not in doc:
            raise DiagramError("missing the format version: the file must start with "
                               "'blocksim: 1'", file=file, line=doc.where.get("line", 1),
                               column=doc.where.get("column", 1))
        v = doc["blocksim"]
        where = doc.value_where["blocksim"]
        if not _is_number(v) or v != int(v):
            raise DiagramError(f"format version: expected the integer {FORMAT_VERSION}, "
                               f"got {_kind(v)}", **_loc(where))
        if v != FORMAT_VERSION:
            raise DiagramError(f"unsupported format version {v!r}: this blocksim reads "
                               f"version {FORMAT_VERSION} (did you mean 'blocksim: "
                               f"{FORMAT_VERSION}'?)", **_loc(where))

    def _text(self, doc, key, file, default):
        if key not in doc or doc[key] is None:
            return default
        return _expect(doc[key], str, doc.value_where[key], f"'{key}'", "a string")

    def _scope(self, doc, file, label):
        scope = _params.Scope(label)
        section = _mapping(doc, "parameters", "'parameters'", file)
        for pname, value in section.items():
            scope.define(pname, value, section.value_where[pname], section.key_where[pname])
            if isinstance(value, YMap):
                raise ParameterError(f"parameter {pname!r}: expected a number, a list or an "
                                     f"expression string, got a mapping",
                                     **_loc(section.value_where[pname]))
        return scope

    def _variants(self, doc, file, scope):
        section = _mapping(doc, "variants", "'variants'", file)
        out = {}
        for vname, entry in section.items():
            where = section.value_where[vname]
            if not isinstance(entry, YMap):
                raise DiagramError(f"variant {vname!r}: expected a mapping with 'parameters' "
                                   f"and/or 'simulation', got {_kind(entry)}", **_loc(where))
            _check_keys(entry, VARIANT_KEYS, f"variant {vname!r}", file)
            desc = self._text(entry, "description", file, "")
            pars = _mapping(entry, "parameters", f"variant {vname!r}: 'parameters'", file)
            for pname in pars:
                if pname not in scope.defs:
                    raise ParameterError(
                        f"variant {vname!r} sets unknown parameter {pname!r}"
                        + (did_you_mean(pname, scope.defs) or
                           " (variants can only change parameters declared in 'parameters:')"),
                        **_loc(pars.key_where[pname]))
            sim = _mapping(entry, "simulation", f"variant {vname!r}: 'simulation'", file)
            _check_keys(sim, SIMULATION_KEYS, f"variant {vname!r}: 'simulation'", file)
            out[vname] = {"description": desc, "parameters": pars, "simulation": sim}
        return out

    def _simulation(self, doc, file, env, layers):
        section = _mapping(doc, "simulation", "'simulation'", file)
        _check_keys(section, SIMULATION_KEYS, "'simulation'", file)
        sim = {}
        for layer in [section] + list(layers):
            for key, value in layer.items():
                where = layer.value_where[key]
                if value is None:
                    sim.pop(key, None)
                    continue
                sim[key] = self._sim_value(key, value, env, where)
        if "t_final" in sim and sim["t_final"] <= sim.get("t0", 0.0):
            raise DiagramError(f"simulation: t_final ({sim['t_final']}) must be greater than "
                               f"t0 ({sim.get('t0', 0.0)})", file=file)
        return {k: sim[k] for k in SIMULATION_KEYS if k in sim}

    def _sim_value(self, key, value, env, where):
        kind = SIMULATION_KEYS[key][0]
        if kind == "str":
            _expect(value, str, where, f"simulation '{key}'", "a solver name")
            if value not in SOLVER_NAMES:
                raise DiagramError(f"simulation 'solver': unknown solver {value!r} (choose from "
                                   f"{', '.join(SOLVER_NAMES)})" + did_you_mean(value, SOLVER_NAMES),
                                   **_loc(where))
            return value
        if isinstance(value, str):
            value = _params.evaluate_expression(value, env, where, what=f"simulation {key!r}")
            value = _params.to_plain(value)
        if not _is_number(value) or value != value or value in (float("inf"), float("-inf")):
            raise DiagramError(f"simulation '{key}': expected a finite number, got "
                               f"{_kind(value)}", **_loc(where))
        if key in _POSITIVE and not value > 0:
            raise DiagramError(f"simulation '{key}': must be > 0, got {value!r}", **_loc(where))
        return float(value)

    # -- a diagram body (file or subsystem) -----------------------------------
    def _body(self, doc, ctx):
        file = ctx.file
        blocks = _mapping(doc, "blocks", "'blocks'", file)
        for bname, entry in blocks.items():
            self._block(bname, entry, blocks, ctx)
        connections = _list(doc, "connections", "'connections'", file)
        for i, item in enumerate(connections):
            self._connection(item, connections.item_where[i], connections.item_style[i], ctx)
        signals = _mapping(doc, "signals", "'signals'", file)
        for sname, ref in signals.items():
            where = signals.value_where[sname]
            kw = signals.key_where[sname]
            if not isinstance(sname, str) or not _LOCAL_NAME.match(sname) and not (
                    ctx.prefix == "" and _BLOCK_NAME.match(sname)):
                raise DiagramError(f"invalid signal name {sname!r}: expected a name like "
                                   f"'y' or 'error_1'", **_loc(kw))
            _expect(ref, str, where, f"signal {sname!r}", "'block.port' (an output port)")
            src = self._source(ref, where, ctx)
            self.diagram.name_signal(ctx.prefix + sname, src, where=where)

    def _check_driven(self, ctx):
        for name, iface in ctx.subs.items():
            for port in iface.inports:
                if port not in iface.driven and iface.inports[port]:
                    raise DiagramError(f"inport {port!r} of subsystem {name!r} is not connected "
                                       f"(connect it: '... -> {name}.{port}')",
                                       block=ctx.prefix + name, **_loc(iface.where))

    def _block(self, bname, entry, blocks, ctx):
        kw = blocks.key_where[bname]
        ok = _LOCAL_NAME.match(bname) or (ctx.prefix == "" and _BLOCK_NAME.match(bname))
        if not ok:
            raise DiagramError(f"invalid block name {bname!r}: expected letters, digits and "
                               f"'_', not starting with a digit (like 'plant' or 'pi_1')",
                               **_loc(kw))
        where = blocks.value_where[bname]
        flat = ctx.prefix + bname
        if not isinstance(entry, YMap):
            raise DiagramError(f"expected a mapping such as {{type: Gain, K: 2}} or "
                               f"{{subsystem: file.yaml}}, got {_kind(entry)}",
                               block=flat, **_loc(where))
        if "subsystem" in entry:
            if "type" in entry:
                raise DiagramError("give either 'type' or 'subsystem', not both", block=flat,
                                   **_loc(entry.key_where["type"]))
            self._subsystem(bname, entry, kw, ctx)
            return
        if "type" not in entry:
            raise DiagramError("missing 'type' (a block type such as Gain) or 'subsystem' "
                               "(a file or an inline diagram)", block=flat, **_loc(kw))
        tname = entry["type"]
        tw = entry.value_where["type"]
        if not isinstance(tname, str):
            raise DiagramError(f"'type': expected a block type name, got {_kind(tname)}",
                               block=flat, **_loc(tw))
        if tname.endswith((".yaml", ".yml")):
            raise DiagramError(f"unknown block type {tname!r}: to use a file as a block write "
                               f"'subsystem: {tname}'", block=flat, **_loc(tw))
        try:
            cls = get_block_type(tname)
        except BlocksimError as err:
            raise err.located(block=flat, **_loc(tw))
        declared = {p.name: p for p in cls.parameters}
        values = {}
        for key, value in entry.items():
            if key == "type":
                continue
            vw = entry.value_where[key]
            if key not in declared:
                hint = ""
                if key in SUBSYSTEM_KEYS:
                    hint = " ('parameters' and 'subsystem' belong to subsystem blocks)"
                listing = ", ".join(declared) or "none"
                raise ParameterError(
                    f"unknown parameter {key!r} of {tname} (it has: {listing})"
                    + did_you_mean(key, declared) + hint,
                    block=flat, param=key, **_loc(entry.key_where[key]))
            values[key] = _params.block_value(value, declared[key].kind, ctx.scope.values, vw,
                                              block=flat, param=key, base_dir=ctx.base_dir)
        try:
            self.diagram.add(flat, tname, where=kw, **values)
        except BlocksimError as err:
            if err.param is not None and err.param in entry.value_where and err.line == kw.get(
                    "line") and err.column == kw.get("column"):
                pw = entry.value_where[err.param]
                err.line, err.column = pw.get("line"), pw.get("column")
            raise
        ctx.local[bname] = flat
        if ctx.group is not None:
            self.groups[ctx.group]["blocks"].append(flat)

    def _subsystem(self, bname, entry, kw, ctx):
        flat = ctx.prefix + bname
        _check_keys(entry, SUBSYSTEM_KEYS, f"subsystem block {flat!r}", ctx.file)
        if ctx.depth >= MAX_SUBSYSTEM_DEPTH:
            raise DiagramError(f"subsystems nested more than {MAX_SUBSYSTEM_DEPTH} deep",
                               block=flat, **_loc(kw))
        spec = entry["subsystem"]
        sw = entry.value_where["subsystem"]
        if isinstance(spec, str):
            path = _params.resolve_path(spec, ctx.base_dir)
            real = os.path.realpath(path)
            if real in self.files:
                raise DiagramError(f"subsystem file {spec!r} includes itself (a cycle of "
                                   f"subsystem files)", block=flat, **_loc(sw))
            try:
                body = read_yaml(path)
            except DiagramError as err:
                if err.line is None:
                    raise DiagramError(f"subsystem file {spec!r}: {err.message}",
                                       block=flat, **_loc(sw)) from None
                raise
            _check_keys(body, FILE_KEYS, "the diagram file", path)
            self._check_version(body, path)
            child_file, child_dir, source = path, os.path.dirname(path), path
        elif isinstance(spec, YMap):
            _check_keys(spec, INLINE_KEYS, f"inline subsystem {flat!r}", ctx.file)
            body, child_file, child_dir, source, real = spec, ctx.file, ctx.base_dir, None, None
        else:
            raise DiagramError(f"'subsystem': expected a file name or an inline diagram "
                               f"(a mapping with blocks, connections, inports, outports), got "
                               f"{_kind(spec)}", block=flat, **_loc(sw))
        label = f"subsystem {flat!r}"
        scope = self._scope(body, child_file, label)
        if source is not None:
            self._variants(body, child_file, scope)   # checked, not applied
            sim = _mapping(body, "simulation", "'simulation'", child_file)
            _check_keys(sim, SIMULATION_KEYS, "'simulation'", child_file)
        bindings = _mapping(entry, "parameters", f"subsystem block {flat!r}: 'parameters'",
                            ctx.file)
        for pname, value in bindings.items():
            pw = bindings.value_where[pname]
            if pname not in scope.defs:
                where_defined = f"file {source!r}" if source else "inline diagram"
                known = ", ".join(repr(n) for n in scope.defs) or "none"
                raise ParameterError(
                    f"subsystem block passes unknown parameter {pname!r}: the {where_defined} "
                    f"declares no such parameter (it has: {known})"
                    + did_you_mean(pname, scope.defs),
                    block=flat, param=pname, **_loc(bindings.key_where[pname]))
            try:
                val = _params.parameter_value(value, ctx.scope.values, pw, name=pname, what="")
            except BlocksimError as err:
                raise err.located(block=flat, param=pname)
            scope.override(pname, val, pw, origin=f"block {flat!r}", evaluated=True)
        scope.resolve()
        name = self._text(body, "name", child_file, default=bname)
        self._text(body, "description", child_file, default="")
        self.groups[flat] = {"parent": ctx.group, "name": name, "source": source,
                             "blocks": [], "inports": {}, "outports": {},
                             "parameters": {k: _params.to_plain(v)
                                            for k, v in scope.values.items()},
                             "where": kw}
        child = _Context(child_file, child_dir, flat + ".", scope, flat, ctx.depth + 1)
        if real is not None:
            self.files.append(real)
        try:
            self._body(body, child)
            iface = self._interface(body, child, flat, kw)
            self._check_driven(child)
        finally:
            if real is not None:
                self.files.pop()
        self.groups[flat]["inports"] = {k: [str(r) for r in v] for k, v in iface.inports.items()}
        self.groups[flat]["outports"] = dict(iface.outports)
        ctx.subs[bname] = iface

    def _interface(self, body, ctx, flat, where):
        file = ctx.file
        inports, outports = {}, {}
        section = _mapping(body, "inports", "'inports'", file)
        for pname, targets in section.items():
            kw = section.key_where[pname]
            vw = section.value_where[pname]
            if not _LOCAL_NAME.match(pname):
                raise DiagramError(f"invalid inport name {pname!r}", **_loc(kw))
            if isinstance(targets, str):
                targets, marks = [targets], [vw]
            elif isinstance(targets, YList):
                marks = targets.item_where
            else:
                raise DiagramError(f"inport {pname!r}: expected an input port 'block.port' or "
                                   f"a list of them, got {_kind(targets)}", **_loc(vw))
            refs = []
            for t, m in zip(targets, marks):
                _expect(t, str, m, f"inport {pname!r}", "'block.port' (an input port)")
                for ref, rw in self._destination(t.strip(), m, ctx):
                    refs.append(_check_port(self.diagram, ref, "input", rw))
            inports[pname] = refs
        section = _mapping(body, "outports", "'outports'", file)
        for pname, src in section.items():
            kw = section.key_where[pname]
            vw = section.value_where[pname]
            if not _LOCAL_NAME.match(pname):
                raise DiagramError(f"invalid outport name {pname!r}", **_loc(kw))
            _expect(src, str, vw, f"outport {pname!r}", "'block.port' (an output port)")
            ref = self._source(src.strip(), vw, ctx)
            outports[pname] = _check_port(self.diagram, ref, "output", vw)
        return _Interface(flat, inports, outports, where)

    # -- references -------------------------------------------------------------
    def _split(self, text, where, ctx, kind):
        """``(local block, port or None)`` of a reference in this scope."""
        if text in ctx.local or text in ctx.subs:
            return text, None
        block, dot, port = text.rpartition(".")
        if not dot or not block or not port:
            names = list(ctx.local) + list(ctx.subs)
            raise DiagramError(f"unknown block {text!r}: expected '{kind} port' as "
                               f"'block.port'" + did_you_mean(text, names), **_loc(where))
        if block not in ctx.local and block not in ctx.subs:
            names = list(ctx.local) + list(ctx.subs)
            raise DiagramError(f"unknown block {block!r} in {text!r}"
                               + (did_you_mean(block, names) or
                                  (f" (blocks here: {', '.join(names)})" if names else "")),
                               **_loc(where))
        return block, port

    def _source(self, text, where, ctx):
        """Flat output reference (``"plant.H.out"``) of a reference."""
        block, port = self._split(text, where, ctx, "an output")
        if block in ctx.local:
            return ctx.local[block] + ("" if port is None else "." + port)
        iface = ctx.subs[block]
        if port is None:
            if len(iface.outports) != 1:
                raise DiagramError(f"subsystem has {len(iface.outports)} outports "
                                   f"({_listing(iface.outports)}): name one",
                                   block=ctx.prefix + block, **_loc(where))
            port = next(iter(iface.outports))
        if port not in iface.outports:
            raise DiagramError(f"subsystem has no outport {port!r} (it has "
                               f"{_listing(iface.outports)})" + did_you_mean(port, iface.outports),
                               block=ctx.prefix + block, port=port, **_loc(where))
        return iface.outports[port]

    def _destination(self, text, where, ctx):
        """List of ``(flat input reference, where)`` of a reference."""
        block, port = self._split(text, where, ctx, "an input")
        if block in ctx.local:
            return [(ctx.local[block] + ("" if port is None else "." + port), where)]
        iface = ctx.subs[block]
        if port is None:
            if len(iface.inports) != 1:
                raise DiagramError(f"subsystem has {len(iface.inports)} inports "
                                   f"({_listing(iface.inports)}): name one",
                                   block=ctx.prefix + block, **_loc(where))
            port = next(iter(iface.inports))
        if port not in iface.inports:
            raise DiagramError(f"subsystem has no inport {port!r} (it has "
                               f"{_listing(iface.inports)})" + did_you_mean(port, iface.inports),
                               block=ctx.prefix + block, port=port, **_loc(where))
        iface.driven.add(port)
        return [(str(r), where) for r in iface.inports[port]]

    def _connection(self, item, where, style, ctx):
        if not isinstance(item, str):
            raise DiagramError(f"connection: expected a string 'src.port -> dst.port', got "
                               f"{_kind(item)}", **_loc(where))
        parts = item.split("->")
        if len(parts) != 2:
            raise DiagramError(f"connection {item!r}: expected exactly one '->' as in "
                               f"'src.port -> dst.port' or 'src.port -> a.in, b.in'",
                               **_loc(where))
        left, right = parts
        src_text = left.strip()
        if not src_text or "," in src_text:
            raise DiagramError(f"connection {item!r}: expected one source port before '->'",
                               **_loc(where))
        sw = _sub_where(where, style, item, left)
        src = self._source(src_text, sw, ctx)
        offset = len(left) + 2
        pieces = right.split(",")
        for piece in pieces:
            text = piece.strip()
            pw = _sub_where(where, style, item, piece, offset)
            offset += len(piece) + 1
            if not text:
                raise DiagramError(f"connection {item!r}: empty destination (expected "
                                   f"'block.port' after '->' and after each ',')", **_loc(pw))
            for dst, dw in self._destination(text, pw, ctx):
                try:
                    self.diagram.connect(src, dst, where=where)
                except BlocksimError as err:
                    # Point at the side of the arrow the model complains about.
                    if err.block is not None:
                        if err.port is not None:
                            at = dw if f"{err.block}.{err.port}" == dst else sw
                        else:
                            at = sw if err.block == _block_of(self.diagram, src) else dw
                        if at.get("file") == where.get("file"):
                            err.line, err.column = at.get("line"), at.get("column")
                    raise


def _sub_where(where, style, item, piece, offset=0):
    """Location of the text ``piece`` (found from ``offset``) inside a scalar."""
    quoted, single = style
    if not single or not where or where.get("column") is None:
        return where
    lead = len(piece) - len(piece.lstrip())
    col = where["column"] + (1 if quoted else 0) + offset + lead
    return {**where, "column": col}


def _check_port(diagram, ref, kind, where):
    """``ref`` as ``block.port`` after checking it names a port of ``kind``.

    Uses the model's own reference parser, so the messages are the model's.
    """
    return str(diagram._ref(ref, kind, where))  # noqa: SLF001


def _block_of(diagram, ref):
    return ref if ref in diagram.blocks else ref.rpartition(".")[0]


def _listing(names):
    return ", ".join(repr(n) for n in names) or "none"


def _is_path(source):
    return isinstance(source, (str, os.PathLike)) and not str(source).startswith("<")


def _default_name(file):
    if not _is_path(file):
        return "diagram"
    base = os.path.basename(os.fspath(file))
    for ext in (".yaml", ".yml"):
        if base.endswith(ext):
            base = base[: -len(ext)]
    return base or "diagram"
