"""``blocksim blocks``: the catalogue of block types from the registry."""

from __future__ import annotations

import re

from .common import EXIT_OK, UsageError, say

__all__ = ["add_parser", "command", "describe_type", "ports_of"]

EPILOG = """\
examples:
  blocksim blocks                    # every type: summary, ports, parameters
  blocksim blocks TransferFunction   # one type with its full documentation
  blocksim blocks --names            # just the type names, one per line
  blocksim blocks --markdown > docs/blocks.md
"""


def add_parser(sub, parents):
    from argparse import RawDescriptionHelpFormatter

    p = sub.add_parser(
        "blocks", parents=parents, help="list the block types and their parameters",
        description="The catalogue of block types: each type's one-line summary, ports, "
                    "parameters and defaults; with TYPE its full documentation.",
        epilog=EPILOG, formatter_class=RawDescriptionHelpFormatter)
    p.add_argument("type", nargs="?", metavar="TYPE", help="a block type (case-insensitive)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--names", action="store_true", help="print only the type names")
    g.add_argument("--markdown", action="store_true", help="the catalogue as Markdown")
    p.set_defaults(command=command)
    return p


_SAMPLE = {"number": 1.0, "vector": [1.0], "matrix": [[1.0]], "int": 1, "str": "t",
           "bool": False, "expr": "t", "any": 1.0}


def _instance(cls):
    """An instance with default (or, for required parameters, sample) values.

    A block refuses values it cannot take with a BlocksimError (a parameter
    missing or of the wrong form); anything else is a defect and propagates.
    """
    from blocksim.blocks.base import REQUIRED
    from blocksim.errors import BlocksimError

    try:
        return cls()
    except BlocksimError:
        pass
    params = {p.name: _SAMPLE.get(p.kind, 1.0) for p in cls.parameters
              if p.default is REQUIRED}
    try:
        return cls(**params)
    except BlocksimError:
        pass
    # Alternatives given as optional parameters (``give A or f``): fill the
    # numeric ones that default to None as well.
    params.update({p.name: _SAMPLE[p.kind] for p in cls.parameters
                   if p.default is None and p.kind in ("number", "vector", "matrix")})
    try:
        return cls(**params)
    except BlocksimError:
        return None


def _matches(port, key):
    """Whether instance port ``port`` is the documented entry ``key`` (``in1 ... inN``)."""
    names = [n for n in re.split(r"\s*(?:,|\.\.\.|\u2026)\s*", key) if n]
    if port in names:
        return True
    stem = re.sub(r"\d+$", "", port)
    return stem != port and any(re.fullmatch(re.escape(stem) + r"(\d+|N|n|k)", n)
                                for n in names)


def ports_of(cls, entry):
    """``(inputs, outputs)``: lists of ``(name, description)`` of a block type.

    Descriptions come from the docstring's ``Ports`` section as the catalogue
    reads it (``entry``, an item of :func:`blocksim.blocks.catalog.catalog`);
    directions from an instance with default (or sample) parameters. When
    no instance can be made, ``inputs`` is ``None`` and ``outputs`` holds
    every documented port.
    """
    described = [(p["name"], p["doc"]) for p in entry["ports"]]
    inst = _instance(cls)
    if inst is None:
        return None, described
    result = []
    for ports in (list(inst.inputs), list(inst.outputs)):
        seen, entries = set(), []
        for port in ports:
            key, text = next(((k, t) for k, t in described if _matches(port, k)), (port, ""))
            if key not in seen:
                seen.add(key)
                entries.append((key, text))
        result.append(entries)
    return tuple(result)


def _default_text(p):
    if p.required:
        return "required"
    return f"default {p.default!r}"


def _brief(name, cls, entry):
    lines = [f"{name} - {entry['summary']}"]
    ins, outs = ports_of(cls, entry)
    if ins is None:
        lines.append("    ports   " + ", ".join(k for k, _ in outs))
    elif ins or outs:
        text = []
        if ins:
            text.append("in: " + ", ".join(k for k, _ in ins))
        if outs:
            text.append("out: " + ", ".join(k for k, _ in outs))
        lines.append("    ports   " + "; ".join(text))
    for k, p in enumerate(cls.parameters):
        head = "    params  " if k == 0 else "            "
        lines.append(f"{head}{p.name} ({_default_text(p)}): {p.doc}".rstrip(": "))
    return lines


def describe_type(name, cls, entry):
    """Full description: docstring, then the parameter table."""
    lines = [name, "=" * len(name), ""]
    lines.extend((entry["doc"] or "(no documentation)").splitlines())
    if cls.parameters:
        lines += ["", "Parameter table", "---------------"]
        w = max(len(p.name) for p in cls.parameters)
        for p in cls.parameters:
            lines.append(f"{p.name:<{w}}  {p.kind:<8}  {_default_text(p):<20}  {p.doc}".rstrip())
    ins, outs = ports_of(cls, entry)
    if (ins or outs) and ins is not None and not entry["ports"]:
        lines += ["", "Ports (default parameters)", "--------------------------"]
        lines += [f"in   {k}" for k, _ in ins] + [f"out  {k}" for k, _ in outs]
    return lines


def _find(name, types):
    from blocksim.errors import did_you_mean

    if name in types:
        return name
    folded = {k.lower(): k for k in types}
    if name.lower() in folded:
        return folded[name.lower()]
    import difflib

    hint = did_you_mean(name, types)
    if not hint:
        close = difflib.get_close_matches(name.lower(), list(folded), n=1, cutoff=0.6)
        close = [folded[c] for c in close] or [k for k in types if name.lower() in k.lower()]
        hint = f"; did you mean {close[0]!r}?" if close else ""
    raise UsageError(f"unknown block type {name!r}{hint} (see: blocksim blocks --names)")


def command(args):
    from blocksim import block_types
    from blocksim.blocks import catalog

    types = block_types()
    if args.type is not None:
        name = _find(args.type, types)
        entry = next(e for e in catalog.catalog() if e["type"] == name)
        if args.markdown:
            say("\n".join(catalog.markdown_section(entry)))
        else:
            for line in describe_type(name, types[name], entry):
                say(line)
        return EXIT_OK
    if args.names:
        for name in types:
            say(name)
    elif args.markdown:
        say(catalog.render_markdown())
    else:
        entries = {e["type"]: e for e in catalog.catalog()}
        for k, (name, cls) in enumerate(types.items()):
            if k:
                say()
            for line in _brief(name, cls, entries[name]):
                say(line)
    return EXIT_OK
