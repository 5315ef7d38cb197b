"""Safe, bounded, located YAML: the reader under the diagram loader.

Diagram files are composed here into plain mappings (:class:`YMap`), lists
(:class:`YList`), strings, numbers, booleans and nulls only: no tags, no
Python objects. Scalars follow the YAML 1.2 core schema (``yes``/``no`` are
strings, ``1e-3`` is a number; see :func:`resolve_plain`). Aliases are
expanded by reference and counted, so a "billion laughs" file is refused at
once; the file size (:data:`MAX_FILE_BYTES`), the total number of nodes
(:data:`MAX_NODES`) and the nesting depth (:data:`MAX_DEPTH`) are limited.
Every mapping and list remembers the ``file``/``line``/``column`` of its
items, and every error is a located :class:`~blocksim.errors.DiagramError`.

This module knows nothing of diagrams: :mod:`blocksim.format.loader` turns
what it reads into a :class:`~blocksim.model.Diagram`, and
:mod:`blocksim.format.writer` uses its scalar patterns to quote strings that
would read back as numbers.
"""

from __future__ import annotations

import os
import re

import yaml

from ..errors import DiagramError, excerpt, location_fields

__all__ = [
    "MAX_FILE_BYTES",
    "MAX_NODES",
    "MAX_DEPTH",
    "PARSER",
    "YMap",
    "YList",
    "FLOAT_PATTERN",
    "OCTAL_PATTERN",
    "INF_PATTERN",
    "NAN_PATTERN",
    "resolve_plain",
    "read_yaml",
    "decode",
    "parse_yaml",
    "parse_value",
    "describe_value",
]

#: Largest diagram file read, in bytes.
MAX_FILE_BYTES = 10 * 1024 * 1024
#: Most YAML nodes in one file, counting every alias expansion.
MAX_NODES = 100_000
#: Deepest nesting of YAML mappings and lists.
MAX_DEPTH = 64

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
#: Plain scalars read as an octal integer (``0o17``), a float (``1e-3``,
#: ``.5``), an infinity (``-.inf``) and a NaN (``.nan``).
OCTAL_PATTERN = re.compile(r"0o[0-7]+\Z")
FLOAT_PATTERN = re.compile(r"[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?\Z")
INF_PATTERN = re.compile(r"([-+]?)\.(?:inf|Inf|INF)\Z")
NAN_PATTERN = re.compile(r"\.(?:nan|NaN|NAN)\Z")


def resolve_plain(text):
    """Value of a plain (unquoted) YAML scalar under the YAML 1.2 core schema."""
    if _NULL.match(text):
        return None
    if text in _BOOL:
        return _BOOL[text]
    if _INT.match(text):
        # beyond Python's int-to-str digit limit, and far beyond a float:
        # read as a float (an infinity), which the checks of values refuse
        return int(text) if len(text) <= 4000 else float(text)
    if _HEX.match(text):
        return int(text[2:], 16) if len(text) <= 300 else float("inf")
    if OCTAL_PATTERN.match(text):
        return int(text[2:], 8) if len(text) <= 400 else float("inf")
    if FLOAT_PATTERN.match(text):
        return float(text)
    m = INF_PATTERN.match(text)
    if m:
        return float(m.group(1) + "inf")
    if NAN_PATTERN.match(text):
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
        raise DiagramError(f"!!{kind} scalar {excerpt(text)} is not a valid {kind}",
                           **location_fields(where))
    return float(value) if kind == "float" else value


#: The PyYAML parser that tokenizes the text: libyaml's when PyYAML has it.
PARSER = getattr(yaml, "CSafeLoader", None) or yaml.SafeLoader


def read_yaml(path, *, require_version=None):
    """Read and parse one diagram file into :class:`YMap` (the top mapping).

    Only a regular file is read (a FIFO or a device is refused before
    reading), at most ``max_file_bytes`` (:mod:`blocksim.limits`).

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    require_version : collection of str, optional
        The keys a diagram may have. When given, a file with no line starting
        with ``blocksim:`` is read only if it is a YAML mapping of these keys
        alone; anything else is refused without quoting any of it (a
        subsystem path naming a file that is not a diagram, such as
        ``/etc/passwd``: its content stays out of the message).

    Raises
    ------
    DiagramError
        Missing file, a directory, unreadable, too large, not UTF-8 text,
        malformed YAML, too many nodes or too deep, not a single mapping.
    """
    from .. import limits as _limits
    from ..files import read_capped

    fname = os.fspath(path)
    where = {"file": fname}
    if "\x00" in fname:
        raise DiagramError("file name contains a NUL byte", file=excerpt(fname))
    if os.path.isdir(fname):
        raise DiagramError("is a directory, expected a YAML diagram file", **where)
    if not os.path.lexists(fname):
        raise DiagramError("no such file (expected a YAML diagram file)", **where)
    lim = _limits.current().max_file_bytes
    # MAX_FILE_BYTES stays the default; a limit set through blocksim.limits wins
    limit = MAX_FILE_BYTES if lim == _limits.DEFAULTS.max_file_bytes else lim
    try:
        data = read_capped(fname, limit, "diagram file", refuse_larger=False)
    except DiagramError as err:
        raise DiagramError(err.message, **where) from None
    if len(data) > limit:
        size = (f"{limit // (1024 * 1024)} MB" if limit % (1024 * 1024) == 0
                else f"{limit} bytes")
        raise DiagramError(f"file is larger than {size}; a diagram file is expected to be "
                           f"small text (limit max_file_bytes)", **where)
    if require_version is not None and not _VERSION_LINE.search(data):
        try:
            doc = parse_yaml(decode(data, fname), fname)
        except DiagramError:
            doc = None
        if doc is None or not all(k in require_version for k in doc):
            raise DiagramError("not a blocksim diagram file: it has no line 'blocksim: 1' "
                               "(its content is not shown)", **where)
        return doc
    return parse_yaml(decode(data, fname), fname)


_VERSION_LINE = re.compile(rb"(?m)^(?:\xef\xbb\xbf)?[ \t{]*[\"']?blocksim[\"']?[ \t]*:")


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
    root = _compose_text(text, fname)
    if root is _NOTHING or root is None:
        raise DiagramError("empty file: expected a mapping that starts with 'blocksim: 1'",
                           file=fname, line=1, column=1)
    if not isinstance(root, YMap):
        raise DiagramError(f"expected a mapping at the top level (keys such as 'blocksim', "
                           f"'blocks', 'connections'), got {describe_value(root)}",
                           file=fname, line=1, column=1)
    return root


def parse_value(text, fname="<string>"):
    """One YAML value of any kind, read under the same rules as a diagram file.

    For a value outside a file (the command line's ``--set k=[1, 2e-3]``):
    the YAML 1.2 core schema, no tags, bounded. Empty text is ``None``.

    Raises
    ------
    DiagramError
        Malformed or refused YAML.
    """
    root = _compose_text(text, fname)
    return None if root is _NOTHING else root


def _compose_text(text, fname):
    """:func:`_compose` with PyYAML's errors turned into located DiagramErrors."""
    try:
        return _compose(text, fname)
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


_NOTHING = object()


def describe_value(value):
    """``a mapping``, ``the number 2``, ``the string 'x'``...: a value in a message."""
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, bool):
        return f"the boolean {value}"
    if value is None:
        return "null"
    if isinstance(value, (int, float)):
        return f"the number {excerpt(value)}"
    return f"the string {excerpt(value)}"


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
    parser = PARSER(text)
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
            raise DiagramError(f"tag {tag.replace(_Y, '!!')} does not fit here",
                               **location_fields(where))
        shown = tag.replace(_Y, "!!")
        raise DiagramError(f"YAML tag {excerpt(shown)} is not allowed: diagram files are plain YAML "
                           f"(mappings, lists, strings, numbers, booleans, null); write "
                           f"expressions as strings", **location_fields(where))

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
                                       "mappings (usually an alias like *base)",
                                       **location_fields(where))
            frame.merges.extend(items)
            return
        if key in c:
            first = c.key_where[key]
            raise DiagramError(f"duplicate key {excerpt(key)} (first at line {first['line']})",
                               **location_fields(frame.key_where))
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

