"""JSON Schema (draft 2020-12) of the YAML diagram format.

The schema is generated from the loader's key tables
(:data:`~blocksim.format.loader.FILE_KEYS` and friends) and from the block
registry (every block type with its parameters, their kinds, defaults and
documentation), and shipped as ``blocksim/format/schema.json`` for editors'
YAML language servers::

    # yaml-language-server: $schema=/path/to/blocksim/format/schema.json

A test regenerates it and compares it with the shipped file. After adding a
block type or a parameter, refresh the file with::

    python -m blocksim.format.schema --write

The schema checks structure (keys, types, block types and their parameter
names); the loader checks everything else (expressions, port names, wiring)
and gives located messages.
"""

from __future__ import annotations

import json
import os
import sys

from ..blocks.base import block_types
from ..blocks.catalog import summary_line
from . import loader as _loader
from . import params as _params

__all__ = ["SCHEMA_PATH", "schema", "generate", "write", "main"]

#: The shipped schema file.
SCHEMA_PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "schema.json")

_NAME = r"^[A-Za-z][A-Za-z0-9_]*$"
_LOCAL = r"^[A-Za-z_][A-Za-z0-9_]*$"
_DOTTED = r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$"
# a block name, an instance of an array of blocks (lag[3], stage[2].H), or the
# declaration of an array (lag[i in 1..N]); see blocksim.format.arrays
_BLOCK_KEY = (r"^([A-Za-z_][A-Za-z0-9_]*(\[[0-9]+\])?(\.[A-Za-z_][A-Za-z0-9_]*(\[[0-9]+\])?)*"
              r"|[A-Za-z_][A-Za-z0-9_]*\s*\[\s*[A-Za-z_][A-Za-z0-9_]*\s+in\s+.+\.\..+\]\s*)$")
# a reference: dotted names, subscripts (expressions) allowed: lag[i+1].in
_REF = r"[A-Za-z_](?:[A-Za-z0-9_.]|\[[^\[\]]*\])*"
_PORT = rf"^\s*{_REF}\s*$"
_CONNECTION = (rf"^\s*{_REF}\s*->\s*{_REF}(\s*,\s*{_REF})*"
               r"(\s+for\s+[A-Za-z_][A-Za-z0-9_]*\s+in\s+.+\.\..+)?\s*$")


def _ref(name):
    return {"$ref": f"#/$defs/{name}"}


def _nullable_object(properties=None, additional=None, description=None, pattern=None):
    s = {"type": ["object", "null"]}
    if description:
        s["description"] = description
    if pattern:
        s["propertyNames"] = {"pattern": pattern}
    if properties is not None:
        s["properties"] = properties
    if additional is not None:
        s["additionalProperties"] = additional
    return s


def _kind_schema(kind):
    """Schema of a block parameter value of ``kind``."""
    if kind == "number":
        return _ref("number")
    if kind == "int":
        return _ref("integer")
    if kind == "bool":
        return _ref("boolean")
    if kind == "vector":
        return _ref("vector")
    if kind == "matrix":
        return _ref("matrix")
    if kind in ("str", "path"):
        return {"type": "string"}
    if kind in _params.MAPPING_KINDS:
        return _ref("constants")
    if kind == "expr":
        return {"type": "string", "description": "runtime expression, evaluated by the block "
                                                  "during the run (never at load)"}
    return _ref("any_value")


def _json_default(value):
    value = _params.to_plain(value)
    if isinstance(value, tuple):
        value = list(value)
    try:
        text = json.dumps(value, allow_nan=False)
    except (TypeError, ValueError):
        return None
    return json.loads(text)


def _block_def(name, cls):
    props = {"type": {"const": name}}
    required = ["type"]
    for p in cls.parameters:
        s = dict(_kind_schema(p.kind))
        desc = p.doc + (f" (kind: {p.kind})" if p.kind else "")
        s["description"] = desc.strip()
        if p.required:
            required.append(p.name)
        else:
            default = _json_default(p.default)
            if default is not None or p.default is None:
                s["default"] = default
        props[p.name] = s
    return {"type": "object", "description": summary_line(cls), "properties": props,
            "required": required, "additionalProperties": False}


def _simulation():
    props = {}
    for key, (kind, doc) in _loader.SIMULATION_KEYS.items():
        if kind == "str":
            props[key] = {"enum": list(_loader.STR_CHOICES[key][0]), "description": doc}
        else:
            props[key] = {**_ref(kind), "description": doc}
    return _nullable_object(props, False, "default options of the run")


def _sections(keys):
    """Schemas of the diagram sections named in ``keys`` (a loader key table)."""
    table = {
        "blocksim": {"const": _loader.FORMAT_VERSION},
        "name": {"type": "string"},
        "description": {"type": "string"},
        "parameters": _ref("parameters"),
        "simulation": _ref("simulation"),
        "blocks": _ref("blocks"),
        "connections": _ref("connections"),
        "signals": _ref("signals"),
        "variants": _ref("variants"),
        "inports": _ref("inports"),
        "outports": _ref("outports"),
    }
    missing = [k for k in keys if k not in table]
    if missing:
        raise RuntimeError(f"schema.py has no schema for diagram key(s) {missing}")
    out = {}
    for key, doc in keys.items():
        s = dict(table[key])
        s["description"] = doc
        out[key] = s
    return out


def generate():
    """Build the schema from the loader's tables and the block registry."""
    types = block_types()
    blocks_defs = {name: _block_def(name, cls) for name, cls in types.items()}
    dispatch = [{"if": {"properties": {"type": {"const": name}}, "required": ["type"]},
                 "then": _ref(f"block_types/{name}")} for name in types]
    expression = {"type": "string", "description":
                  "load-time expression over the parameters, e.g. '2*k' or "
                  "'polymul([1, 1], [tau, 1])'; a leading '=' is allowed"}
    defs = {
        "expression": expression,
        "number": {"anyOf": [{"type": "number"}, _ref("expression")]},
        "integer": {"anyOf": [{"type": "integer"}, _ref("expression")]},
        "boolean": {"anyOf": [{"type": "boolean"}, _ref("expression")]},
        "vector": {"anyOf": [{"type": "number"}, _ref("expression"),
                             {"type": "array", "items": _ref("number")}]},
        "matrix": {"anyOf": [{"type": "number"}, _ref("expression"),
                             {"type": "array", "items": {"anyOf": [
                                 {"type": "number"}, _ref("expression"),
                                 {"type": "array", "items": _ref("number")}]}}]},
        "any_value": {"type": ["number", "boolean", "string", "array", "object", "null"],
                      "description": "a number, a list, a mapping, or a string (literal "
                                     "unless it starts with '=', then an expression)"},
        "constants": {"type": ["object", "null"], "propertyNames": {"pattern": _NAME},
                      "additionalProperties": _ref("parameter_value"),
                      "description": "name -> number, array or expression"},
        "parameter_value": {"anyOf": [{"type": "number"}, {"type": "boolean"},
                                      {"type": "null"}, _ref("expression"),
                                      {"type": "array", "items": _ref("parameter_value")}]},
        "parameters": _nullable_object(None, _ref("parameter_value"),
                                       "ordered name -> value; strings are expressions over "
                                       "the parameters above; null: must be given", _NAME),
        "simulation": _simulation(),
        "port": {"type": "string", "pattern": _PORT, "description": "'block.port'"},
        "connections": {"type": ["array", "null"], "items": {
            "type": "string", "pattern": _CONNECTION,
            "description": "'src.port -> dst.port' or 'src.port -> a.in, b.in', "
                           "optionally followed by 'for i in 1..N'"}},
        "signals": _nullable_object(None, _ref("port"), "signal name (or array "
                                    "'y[i in 1..N]') -> output port", _BLOCK_KEY),
        "variants": _nullable_object(None, {
            "type": "object",
            "properties": {
                "description": {"type": "string",
                                "description": _loader.VARIANT_KEYS["description"]},
                "parameters": _nullable_object(None, _ref("parameter_value"),
                                               _loader.VARIANT_KEYS["parameters"], _NAME),
                "simulation": {**_ref("simulation"),
                               "description": _loader.VARIANT_KEYS["simulation"]},
            },
            "additionalProperties": False,
        }, "named overrides chosen at run time; several compose in order", _LOCAL),
        "inports": _nullable_object(None, {"anyOf": [_ref("port"), {
            "type": "array", "items": _ref("port")}]},
            "inport name -> internal input port(s)", _LOCAL),
        "outports": _nullable_object(None, _ref("port"),
                                     "outport name -> internal output port", _LOCAL),
        "blocks": _nullable_object(None, _ref("block"), "block name (or array "
                                   "'name[i in 1..N]') -> entry", _BLOCK_KEY),
        "block": {
            "type": "object",
            "if": {"required": ["subsystem"]},
            "then": _ref("subsystem_block"),
            "else": {"required": ["type"],
                     "properties": {"type": {"enum": list(types),
                                             "description": _loader.BLOCK_KEYS["type"]}},
                     "allOf": dispatch},
        },
        "subsystem_block": {
            "type": "object",
            "properties": {
                "subsystem": {"anyOf": [{"type": "string"}, _ref("inline_diagram")],
                              "description": _loader.SUBSYSTEM_KEYS["subsystem"]},
                "parameters": _nullable_object(None, _ref("parameter_value"),
                                               _loader.SUBSYSTEM_KEYS["parameters"], _NAME),
            },
            "required": ["subsystem"],
            "additionalProperties": False,
        },
        "inline_diagram": {"type": "object", "properties": _sections(_loader.INLINE_KEYS),
                           "additionalProperties": False},
        "block_types": blocks_defs,
    }
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": f"urn:blocksim:diagram:{_loader.FORMAT_VERSION}",
        "title": f"blocksim diagram file, format version {_loader.FORMAT_VERSION}",
        "description": "See docs/format.md. Generated by blocksim.format.schema; do not edit.",
        "type": "object",
        "required": ["blocksim"],
        "properties": _sections(_loader.FILE_KEYS),
        "additionalProperties": False,
        "$defs": defs,
    }


def schema():
    """The shipped schema, as a dict."""
    with open(SCHEMA_PATH, encoding="utf-8") as f:
        return json.load(f)


def dumps(data=None):
    """The schema as the JSON text of the shipped file."""
    return json.dumps(generate() if data is None else data, indent=2, allow_nan=False) + "\n"


def write(path=SCHEMA_PATH):
    """Regenerate the schema file."""
    text = dumps()
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)
    return path


def main(argv=None):
    """``python -m blocksim.format.schema [--write]``: print or refresh the schema."""
    argv = sys.argv[1:] if argv is None else argv
    if argv == ["--write"]:
        print(f"wrote {write()}")
        return 0
    if argv:
        print("usage: python -m blocksim.format.schema [--write]", file=sys.stderr)
        return 2
    sys.stdout.write(dumps())
    return 0


if __name__ == "__main__":
    sys.exit(main())
