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

The text is read by :mod:`blocksim.format.yamlsafe` (safe, bounded YAML
whose every value keeps its line and column); this module checks it against
the format and builds the diagram. Every error names ``file:line:column``,
the block and the port or parameter concerned.

Subsystems (``subsystem: file.yaml`` or an inline diagram) are flattened into
dotted block names (``plant.H``); their inports and outports are resolved by
rewiring, so no pass-through blocks exist at run time. The tree of subsystems
is kept on the diagram as ``diagram.groups`` (see :func:`load_file`).
"""

from __future__ import annotations

import os
import re

from ..blocks.base import get_block_type
from ..errors import (BlocksimError, DiagramError, ParameterError, did_you_mean, excerpt, listing,
                      location_fields)
from ..model import Diagram
from . import arrays as _arrays
from . import params as _params
from . import scoping as _scoping
from .expansion import count_instances
from .yamlsafe import YList, YMap, describe_value, parse_yaml, read_yaml

__all__ = [
    "FORMAT_VERSION",
    "FILE_KEYS",
    "INLINE_KEYS",
    "SIMULATION_KEYS",
    "BLOCK_KEYS",
    "SUBSYSTEM_KEYS",
    "VARIANT_KEYS",
    "SOLVER_NAMES",
    "MAX_SUBSYSTEM_DEPTH",
    "BLOCK_NAME",
    "load_file",
    "load_string",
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
    "zero_crossings": ("bool", "locate the switching instants of discontinuous blocks "
                               "(default true)"),
    "backend": ("str", "who evaluates the plan: auto (default), interpreted, python or numba"),
    "algebraic_loops": ("str", "'error' (default): reject algebraic loops; 'solve': solve "
                               "each loop at every evaluation"),
    "loop_rtol": ("number", "relative tolerance of the Newton loops (>= 0, default 1e-10)"),
    "loop_atol": ("number", "absolute tolerance of the Newton loops (>= 0, default 1e-12)"),
    "loop_max_iter": ("number", "most Newton iterations per loop evaluation (integer >= 1, "
                                "default 50)"),
    "output_times": ("vector", "log exactly at these times, s (within [t0, t_final]; "
                               "instead of output_interval)"),
}
_POSITIVE = ("t_final", "dt", "rtol", "atol", "max_step", "output_interval", "loop_max_iter")
_NON_NEGATIVE = ("loop_rtol", "loop_atol")
_INTEGER = ("loop_max_iter",)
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
#: The values a ``str`` simulation key may take, and what they are called.
def _backend_names():
    from ..compile.backends import BACKENDS
    return tuple(BACKENDS)


STR_CHOICES = {"solver": (SOLVER_NAMES, "a solver name", "solver"),
               "backend": (_backend_names(), "a back end name", "back end"),
               "algebraic_loops": (("error", "solve"), "'error' or 'solve'", "mode")}

#: Deepest nesting of subsystems.
MAX_SUBSYSTEM_DEPTH = 32

#: A block name as written in a file: names joined by dots (``plant.H``), each
#: possibly an instance of an array of blocks (``lag[3]``, ``stage[2].H``).
BLOCK_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\[[0-9]+\])?"
                        r"(\.[A-Za-z_][A-Za-z0-9_]*(\[[0-9]+\])?)*\Z")
_LOCAL_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_LOCAL_BLOCK = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\[[0-9]+\])?\Z")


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
        Flat; subsystem blocks carry dotted names. Its ``parameters``
        (resolved), ``variants`` (every variant the file defines),
        ``applied_variants``, ``groups`` (the subsystem tree) and the file's
        own ``inports``/``outports`` are filled in (see
        :class:`~blocksim.model.Diagram`).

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

    def __init__(self, path, inports, outports, where, port_where):
        self.path = path
        self.inports = inports      # name -> list of flat input refs
        self.outports = outports    # name -> flat output ref
        self.where = where
        self.port_where = port_where  # ("inport" | "outport", name) -> where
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
        self.arrays = {}      # array base name -> range of its indices
        self.subs = {}        # local block name -> _Interface

    def w(self, where):
        return where or {"file": self.file}


def _check_keys(mapping, allowed, what, file):
    for key in mapping:
        if key not in allowed:
            raise DiagramError(f"unknown key {excerpt(key)} in {what} (expected one of "
                               f"{', '.join(allowed)})" + did_you_mean(key, allowed),
                               **location_fields(mapping.key_where.get(key, {"file": file})))


def _expect(value, types, where, what, expected):
    if not isinstance(value, types) or (isinstance(value, bool) and bool not in _flat(types)):
        raise DiagramError(f"{what}: expected {expected}, got {describe_value(value)}",
                           **location_fields(where))
    return value


def _flat(types):
    return types if isinstance(types, tuple) else (types,)


def _mapping(parent, key, what, file):
    """``parent[key]`` as a YMap (``{}`` when absent or null)."""
    if key not in parent or parent[key] is None:
        return YMap(parent.key_where.get(key, {"file": file}))
    value = parent[key]
    if not isinstance(value, YMap):
        raise DiagramError(f"{what}: expected a mapping, got {describe_value(value)}",
                           **location_fields(parent.value_where[key]))
    return value


def _list(parent, key, what, file):
    if key not in parent or parent[key] is None:
        return YList(parent.key_where.get(key, {"file": file}))
    value = parent[key]
    if not isinstance(value, YList):
        raise DiagramError(f"{what}: expected a list, got {describe_value(value)}",
                           **location_fields(parent.value_where[key]))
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
        self.budget = _arrays.Budget()  # instances of arrays of blocks in this load
        self.tally = _params.ElementTally()   # numbers in the parameters of this load
        self.notes = []                 # remarks for 'blocksim check' (diagram.notes)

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
                    f"no variant {excerpt(v)} in this file"
                    + (did_you_mean(v, defined)
                       or (f" (it defines {', '.join(repr(n) for n in defined)})" if defined
                           else " (it defines no variants)")), file=file)
            entry = defined[v]
            for pname, value in entry["parameters"].items():
                scope.override(pname, value, entry["parameters"].value_where[pname],
                               origin=f"variant {excerpt(v)}")
            sim_layers.append(entry["simulation"])
        for pname, value in (overrides or {}).items():
            evaluated = not isinstance(value, str)
            scope.override(pname, value, {"file": file}, origin="override",
                           evaluated=evaluated)
        if _is_path(file):
            self.files.append(os.path.realpath(file))
        env = scope.resolve(self.tally)
        d.simulation = self._simulation(doc, file, env, sim_layers)
        for key in d.simulation:
            d.where[("simulation", key)] = self.sim_where[key]
        ctx = _Context(file, self.base_dir, "", scope, None)
        # every subsystem file read once, the instances counted before expanding
        _, self.subfiles = count_instances(doc, file, self.base_dir)
        self._body(doc, ctx)
        # The file's own interface (meaningful when it is used as a subsystem);
        # resolved before the check that inports of subsystems are driven, as
        # when the file is loaded as a subsystem.
        iface = self._interface(doc, ctx, "", doc.where)
        self._check_driven(ctx)
        for pname, refs in iface.inports.items():
            d.add_inport(pname, refs, where=iface.port_where["inport", pname])
        for pname, ref in iface.outports.items():
            d.add_outport(pname, ref, where=iface.port_where["outport", pname])
        d.parameters = {k: _params.to_plain(v) for k, v in env.items()}
        d.variants = {k: v["description"] for k, v in defined.items()}
        d.applied_variants = variants
        d.groups = self.groups
        d.notes = self.notes
        return d

    def _check_version(self, doc, file):
        if "blocksim" not in doc:
            raise DiagramError("missing the format version: the file must start with "
                               "'blocksim: 1'", file=file, line=doc.where.get("line", 1),
                               column=doc.where.get("column", 1))
        v = doc["blocksim"]
        where = doc.value_where["blocksim"]
        if not _is_number(v) or not abs(v) <= 1e308 or v != int(v):  # NaN, inf, huge
            raise DiagramError(f"format version: expected the integer {FORMAT_VERSION}, "
                               f"got {describe_value(v)}", **location_fields(where))
        if v != FORMAT_VERSION:
            raise DiagramError(f"unsupported format version {excerpt(v)}: this blocksim reads "
                               f"version {FORMAT_VERSION} (did you mean 'blocksim: "
                               f"{FORMAT_VERSION}'?)", **location_fields(where))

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
                raise ParameterError(f"parameter {excerpt(pname)}: expected a number, a list or an "
                                     f"expression string, got a mapping",
                                     **location_fields(section.value_where[pname]))
        return scope

    def _variants(self, doc, file, scope):
        section = _mapping(doc, "variants", "'variants'", file)
        out = {}
        for vname, entry in section.items():
            where = section.value_where[vname]
            if not isinstance(entry, YMap):
                raise DiagramError(f"variant {excerpt(vname)}: expected a mapping with 'parameters' "
                                   f"and/or 'simulation', got {describe_value(entry)}",
                                   **location_fields(where))
            _check_keys(entry, VARIANT_KEYS, f"variant {excerpt(vname)}", file)
            desc = self._text(entry, "description", file, "")
            pars = _mapping(entry, "parameters", f"variant {excerpt(vname)}: 'parameters'", file)
            for pname in pars:
                if pname not in scope.defs:
                    raise ParameterError(
                        f"variant {excerpt(vname)} sets unknown parameter {excerpt(pname)}"
                        + (did_you_mean(pname, scope.defs) or
                           " (variants can only change parameters declared in 'parameters:')"),
                        **location_fields(pars.key_where[pname]))
            sim = _mapping(entry, "simulation", f"variant {excerpt(vname)}: 'simulation'", file)
            _check_keys(sim, SIMULATION_KEYS, f"variant {excerpt(vname)}: 'simulation'", file)
            out[vname] = {"description": desc, "parameters": pars, "simulation": sim}
        return out

    def _simulation(self, doc, file, env, layers):
        section = _mapping(doc, "simulation", "'simulation'", file)
        _check_keys(section, SIMULATION_KEYS, "'simulation'", file)
        sim, self.sim_where = {}, {}
        for layer in [section] + list(layers):
            for key, value in layer.items():
                where = layer.value_where[key]
                if value is None:
                    sim.pop(key, None)
                    continue
                sim[key] = self._sim_value(key, value, env, where)
                self.sim_where[key] = where
                # a layer giving one way of choosing the output times drops the other
                other = {"output_interval": "output_times",
                         "output_times": "output_interval"}.get(key)
                if other and layer is not section:
                    sim.pop(other, None)
        if "output_times" in sim and "output_interval" in sim:
            raise DiagramError("simulation: give output_times or output_interval, not both",
                               **location_fields(self.sim_where["output_times"]))
        if "t_final" in sim and sim["t_final"] <= sim.get("t0", 0.0):
            raise DiagramError(f"simulation: t_final ({sim['t_final']}) must be greater than "
                               f"t0 ({sim.get('t0', 0.0)})", file=file)
        return {k: sim[k] for k in SIMULATION_KEYS if k in sim}

    def _sim_value(self, key, value, env, where):
        kind = SIMULATION_KEYS[key][0]
        if kind == "bool":
            if not isinstance(value, bool):
                raise DiagramError(f"simulation '{key}': expected true or false, got "
                                   f"{describe_value(value)}", **location_fields(where))
            return value
        if kind == "vector":
            return self._sim_times(key, value, env, where)
        if kind == "str":
            choices, expected, noun = STR_CHOICES[key]
            _expect(value, str, where, f"simulation '{key}'", expected)
            if value not in choices:
                raise DiagramError(f"simulation '{key}': unknown {noun} {excerpt(value)} (choose from "
                                   f"{', '.join(choices)})" + did_you_mean(value, choices),
                                   **location_fields(where))
            return value
        if isinstance(value, str):
            value = _params.evaluate_expression(value, env, where, what=f"simulation {excerpt(key)}")
            value = _params.to_plain(value)
        if not _is_number(value) or not abs(value) <= 1.7976931348623157e308:  # NaN, inf, huge
            raise DiagramError(f"simulation '{key}': expected a finite number, got "
                               f"{describe_value(value)}", **location_fields(where))
        if key in _POSITIVE and not value > 0:
            raise DiagramError(f"simulation '{key}': must be > 0, got {excerpt(value)}",
                               **location_fields(where))
        if key in _NON_NEGATIVE and not value >= 0:
            raise DiagramError(f"simulation '{key}': must be >= 0, got {excerpt(value)}",
                               **location_fields(where))
        if key in _INTEGER:
            if value != int(value):
                raise DiagramError(f"simulation '{key}': expected an integer, got {excerpt(value)}",
                                   **location_fields(where))
            return int(value)
        return float(value)

    def _sim_times(self, key, value, env, where):
        """A list of times: a YAML list (elements may be expressions) or one expression."""
        if isinstance(value, str):
            value = _params.to_plain(
                _params.evaluate_expression(value, env, where, what=f"simulation {excerpt(key)}"))
        elif isinstance(value, list):
            marks = getattr(value, "item_where", None)
            value = [_params.to_plain(_params.evaluate_expression(
                v, env, marks[i] if marks else where, what=f"simulation {excerpt(key)}"))
                if isinstance(v, str) else v for i, v in enumerate(value)]
        if _is_number(value):
            value = [value]
        if (not isinstance(value, (list, tuple)) or not value
                or not all(_is_number(v) and v == v and abs(v) != float("inf")
                           for v in value)):
            raise DiagramError(f"simulation '{key}': expected a non-empty list of finite "
                               f"times, got {describe_value(value)}", **location_fields(where))
        return [float(v) for v in value]

    # -- a diagram body (file or subsystem) -----------------------------------
    def _body(self, doc, ctx):
        file = ctx.file
        blocks = _mapping(doc, "blocks", "'blocks'", file)
        for bname, entry in blocks.items():
            array = _arrays.parse_array_key(bname)
            if array is None:
                self._block(bname, entry, blocks, ctx)
                continue
            kw = blocks.key_where[bname]
            what = f"array {excerpt(ctx.prefix + array.base)}"
            if array.var in ("t",) or not _params.NAME_PATTERN.match(array.var):
                raise DiagramError(f"{what}: invalid index name {excerpt(array.var)}",
                                   **location_fields(kw))
            indices = _arrays.index_range(array.first, array.last, ctx.scope.values, kw,
                                          what=what, budget=self.budget)
            ctx.arrays[array.base] = indices
            for k in indices:
                self._block(f"{array.base}[{k}]", entry, blocks, ctx, key=bname,
                            index={array.var: k})
        connections = _list(doc, "connections", "'connections'", file)
        for i, item in enumerate(connections):
            where, style = connections.item_where[i], connections.item_style[i]
            pattern = _arrays.split_pattern(item) if isinstance(item, str) else None
            if pattern is None:
                self._connection(item, where, style, ctx)
                continue
            text, rng = pattern
            indices = _arrays.index_range(rng.first, rng.last, ctx.scope.values, where,
                                          what=f"connection pattern {excerpt(item)}",
                                          budget=self.budget)
            for k in indices:
                env = {**ctx.scope.values, rng.var: k}
                self._connection(_arrays.expand_subscripts(text, env, where), where,
                                 (style[0], False), ctx)
        signals = _mapping(doc, "signals", "'signals'", file)
        for key, ref in signals.items():
            where = signals.value_where[key]
            kw = signals.key_where[key]
            array = _arrays.parse_array_key(key)
            named = [(key, ref)]
            if array is not None:       # y[i in 1..N]: lag[i].out
                _expect(ref, str, where, f"signal {excerpt(key)}", "'block.port' (an output port)")
                rng = _arrays.index_range(array.first, array.last, ctx.scope.values, kw,
                                          what=f"signal array {excerpt(array.base)}",
                                          budget=self.budget)
                named = [(f"{array.base}[{k}]", _arrays.expand_subscripts(
                    ref, {**ctx.scope.values, array.var: k}, where)) for k in rng]
            for sname, ref in named:
                if not isinstance(sname, str) or not _LOCAL_BLOCK.match(sname) and not (
                        ctx.prefix == "" and BLOCK_NAME.match(sname)):
                    raise DiagramError(f"invalid signal name {excerpt(sname)}: expected a name like "
                                       f"'y' or 'error_1'", **location_fields(kw))
                _expect(ref, str, where, f"signal {excerpt(sname)}", "'block.port' (an output port)")
                src = self._source(ref, where, ctx)
                self.diagram.name_signal(ctx.prefix + sname, src, where=where)

    def _check_driven(self, ctx):
        for name, iface in ctx.subs.items():
            for port in iface.inports:
                if port not in iface.driven and iface.inports[port]:
                    raise DiagramError(f"inport {excerpt(port)} of subsystem {excerpt(name)} is not connected "
                                       f"(connect it: '... -> {name}.{port}')",
                                       block=ctx.prefix + name, **location_fields(iface.where))

    def _block(self, bname, entry, blocks, ctx, key=None, index=None):
        yaml_key = bname if key is None else key
        kw = blocks.key_where[yaml_key]
        ok = _LOCAL_BLOCK.match(bname) or (ctx.prefix == "" and BLOCK_NAME.match(bname))
        if not ok:
            raise DiagramError(f"invalid block name {excerpt(bname)}: expected letters, digits and "
                               f"'_', not starting with a digit (like 'plant' or 'pi_1'), "
                               f"or an array such as 'lag[i in 1..N]'", **location_fields(kw))
        where = blocks.value_where[yaml_key]
        env = ctx.scope.values if not index else {**ctx.scope.values, **index}
        flat = ctx.prefix + bname
        if not isinstance(entry, YMap):
            raise DiagramError(f"expected a mapping such as {{type: Gain, K: 2}} or "
                               f"{{subsystem: file.yaml}}, got {describe_value(entry)}",
                               block=flat, **location_fields(where))
        if "subsystem" in entry:
            if "type" in entry:
                raise DiagramError("give either 'type' or 'subsystem', not both", block=flat,
                                   **location_fields(entry.key_where["type"]))
            self._subsystem(bname, entry, kw, ctx, env)
            return
        if "type" not in entry:
            raise DiagramError("missing 'type' (a block type such as Gain) or 'subsystem' "
                               "(a file or an inline diagram)", block=flat, **location_fields(kw))
        tname = entry["type"]
        tw = entry.value_where["type"]
        if not isinstance(tname, str):
            raise DiagramError(f"'type': expected a block type name, got {describe_value(tname)}",
                               block=flat, **location_fields(tw))
        if tname.endswith((".yaml", ".yml")):
            raise DiagramError(f"unknown block type {excerpt(tname)}: to use a file as a block write "
                               f"'subsystem: {tname}'", block=flat, **location_fields(tw))
        try:
            cls = get_block_type(tname)
        except BlocksimError as err:
            raise err.located(block=flat, **location_fields(tw))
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
                    f"unknown parameter {excerpt(key)} of {tname} (it has: {listing})"
                    + did_you_mean(key, declared) + hint,
                    block=flat, param=key, **location_fields(entry.key_where[key]))
            values[key] = _params.block_value(value, declared[key].kind, env, vw,
                                              block=flat, param=key, base_dir=ctx.base_dir)
        consts, notes = _scoping.scope_constants(cls, values, env)
        if consts is not None:
            values[next(p.name for p in cls.parameters
                        if p.kind in _params.MAPPING_KINDS)] = consts
        for note in notes:
            self.notes.append(f"note: block '{flat}': {note}")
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

    def _subsystem(self, bname, entry, kw, ctx, env=None):
        flat = ctx.prefix + bname
        _check_keys(entry, SUBSYSTEM_KEYS, f"subsystem block {excerpt(flat)}", ctx.file)
        if ctx.depth >= MAX_SUBSYSTEM_DEPTH:
            raise DiagramError(f"subsystems nested more than {MAX_SUBSYSTEM_DEPTH} deep",
                               block=flat, **location_fields(kw))
        spec = entry["subsystem"]
        sw = entry.value_where["subsystem"]
        if isinstance(spec, str):
            path = _params.resolve_path(spec, ctx.base_dir)
            real = self.subfiles.realpath(path)
            if real in self.files:
                raise DiagramError(f"subsystem file {spec!r} includes itself (a cycle of "
                                   f"subsystem files)", block=flat, **location_fields(sw))
            try:
                body = self.subfiles.read(path)
            except DiagramError as err:
                if err.line is None:
                    raise DiagramError(f"subsystem file {spec!r}: {err.message}",
                                       block=flat, **location_fields(sw)) from None
                raise
            _check_keys(body, FILE_KEYS, "the diagram file", path)
            self._check_version(body, path)
            child_file, child_dir, source = path, os.path.dirname(path), path
        elif isinstance(spec, YMap):
            _check_keys(spec, INLINE_KEYS, f"inline subsystem {excerpt(flat)}", ctx.file)
            body, child_file, child_dir, source, real = spec, ctx.file, ctx.base_dir, None, None
        else:
            raise DiagramError(f"'subsystem': expected a file name or an inline diagram "
                               f"(a mapping with blocks, connections, inports, outports), got "
                               f"{describe_value(spec)}", block=flat, **location_fields(sw))
        label = f"subsystem {excerpt(flat)}"
        scope = self._scope(body, child_file, label)
        if source is not None:
            self._variants(body, child_file, scope)   # checked, not applied
            sim = _mapping(body, "simulation", "'simulation'", child_file)
            _check_keys(sim, SIMULATION_KEYS, "'simulation'", child_file)
        bindings = _mapping(entry, "parameters", f"subsystem block {excerpt(flat)}: 'parameters'",
                            ctx.file)
        for pname, value in bindings.items():
            pw = bindings.value_where[pname]
            if pname not in scope.defs:
                where_defined = f"file {source!r}" if source else "inline diagram"
                known = ", ".join(repr(n) for n in scope.defs) or "none"
                raise ParameterError(
                    f"subsystem block passes unknown parameter {excerpt(pname)}: the {where_defined} "
                    f"declares no such parameter (it has: {known})"
                    + did_you_mean(pname, scope.defs),
                    block=flat, param=pname, **location_fields(bindings.key_where[pname]))
            try:
                penv = ctx.scope.values if env is None else env
                if pname in scope.strings and isinstance(value, str):
                    val = _params.string_value(value, penv, pw, name=pname)
                else:
                    val = _params.parameter_value(value, penv, pw, name=pname, what="")
            except BlocksimError as err:
                raise err.located(block=flat, param=pname)
            scope.override(pname, val, pw, origin=f"block {excerpt(flat)}", evaluated=True)
        scope.resolve(self.tally)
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
        inports, outports, port_where = {}, {}, {}
        section = _mapping(body, "inports", "'inports'", file)
        for pname, targets in section.items():
            kw = section.key_where[pname]
            vw = section.value_where[pname]
            if not _LOCAL_NAME.match(pname):
                raise DiagramError(f"invalid inport name {excerpt(pname)}", **location_fields(kw))
            if isinstance(targets, str):
                targets, marks = [targets], [vw]
            elif isinstance(targets, YList):
                marks = targets.item_where
            else:
                raise DiagramError(f"inport {excerpt(pname)}: expected an input port 'block.port' or "
                                   f"a list of them, got {describe_value(targets)}",
                                   **location_fields(vw))
            refs = []
            for t, m in zip(targets, marks):
                _expect(t, str, m, f"inport {excerpt(pname)}", "'block.port' (an input port)")
                for ref in self._resolve(t.strip(), m, ctx, "input"):
                    refs.append(str(self.diagram.port_ref(ref, "input", m)))
            inports[pname] = refs
            port_where["inport", pname] = vw
        section = _mapping(body, "outports", "'outports'", file)
        for pname, src in section.items():
            kw = section.key_where[pname]
            vw = section.value_where[pname]
            if not _LOCAL_NAME.match(pname):
                raise DiagramError(f"invalid outport name {excerpt(pname)}", **location_fields(kw))
            _expect(src, str, vw, f"outport {excerpt(pname)}", "'block.port' (an output port)")
            ref = self._source(src.strip(), vw, ctx)
            outports[pname] = str(self.diagram.port_ref(ref, "output", vw))
            port_where["outport", pname] = vw
        return _Interface(flat, inports, outports, where, port_where)

    # -- references -------------------------------------------------------------
    def _split(self, text, where, ctx, kind):
        """``(local block, port or None)`` of a reference in this scope."""
        if text in ctx.local or text in ctx.subs:
            return text, None
        block, dot, port = text.rpartition(".")
        if not dot or not block or not port:
            names = list(ctx.local) + list(ctx.subs)
            raise DiagramError(f"unknown block {excerpt(text)}: expected '{kind} port' as "
                               f"'block.port'" + did_you_mean(text, names),
                               **location_fields(where))
        if block not in ctx.local and block not in ctx.subs:
            names = list(ctx.local) + list(ctx.subs)
            base = block.partition("[")[0]
            if base in ctx.arrays:
                r = ctx.arrays[base]
                raise DiagramError(f"unknown block {excerpt(block)} in {excerpt(text)}: the array {excerpt(base)} "
                                   + (f"has the instances {base}[{r.start}] ... "
                                      f"{base}[{r.stop - 1}]" if len(r) else "is empty"),
                                   **location_fields(where))
            raise DiagramError(f"unknown block {excerpt(block)} in {excerpt(text)}"
                               + (did_you_mean(block, names) or
                                  (f" (blocks here: {', '.join(names)})" if names else "")),
                               **location_fields(where))
        return block, port

    def _resolve(self, text, where, ctx, kind):
        """Flat references (``"plant.H.out"``) that a reference in this scope names.

        ``kind`` is ``"output"`` (one reference: a block's output port or a
        subsystem's outport) or ``"input"`` (a block's input port, or every
        input port a subsystem's inport feeds; the inport is marked driven).
        """
        text = _arrays.expand_subscripts(text, ctx.scope.values, where)
        block, port = self._split(text, where, ctx, "an " + kind)
        if block in ctx.local:
            return [ctx.local[block] + ("" if port is None else "." + port)]
        iface = ctx.subs[block]
        ports = iface.inports if kind == "input" else iface.outports
        side = "inport" if kind == "input" else "outport"
        if port is None:
            if len(ports) != 1:
                raise DiagramError(f"subsystem has {len(ports)} {side}s ({listing(ports)}): "
                                   f"name one", block=ctx.prefix + block,
                                   **location_fields(where))
            port = next(iter(ports))
        if port not in ports:
            raise DiagramError(f"subsystem has no {side} {excerpt(port)} (it has {listing(ports)})"
                               + did_you_mean(port, ports), block=ctx.prefix + block,
                               port=port, **location_fields(where))
        if kind == "input":
            iface.driven.add(port)
            return [str(r) for r in ports[port]]
        return [ports[port]]

    def _source(self, text, where, ctx):
        """The one flat output reference of a reference."""
        (ref,) = self._resolve(text, where, ctx, "output")
        return ref

    def _connection(self, item, where, style, ctx):
        if not isinstance(item, str):
            raise DiagramError(f"connection: expected a string 'src.port -> dst.port', got "
                               f"{describe_value(item)}", **location_fields(where))
        parts = item.split("->")
        if len(parts) != 2:
            raise DiagramError(f"connection {excerpt(item)}: expected exactly one '->' as in "
                               f"'src.port -> dst.port' or 'src.port -> a.in, b.in'",
                               **location_fields(where))
        left, right = parts
        src_text = left.strip()
        if not src_text or "," in src_text:
            raise DiagramError(f"connection {excerpt(item)}: expected one source port before '->'",
                               **location_fields(where))
        sw = _sub_where(where, style, item, left)
        src = self._source(src_text, sw, ctx)
        offset = len(left) + 2
        pieces = right.split(",")
        for piece in pieces:
            text = piece.strip()
            pw = _sub_where(where, style, item, piece, offset)
            offset += len(piece) + 1
            if not text:
                raise DiagramError(f"connection {excerpt(item)}: empty destination (expected "
                                   f"'block.port' after '->' and after each ',')",
                                   **location_fields(pw))
            for dst in self._resolve(text, pw, ctx, "input"):
                try:
                    self.diagram.connect(src, dst, where=where)
                except BlocksimError as err:
                    # Point at the side of the arrow the model complains about.
                    if err.block is not None:
                        if err.port is not None:
                            at = pw if f"{err.block}.{err.port}" == dst else sw
                        else:
                            at = sw if err.block == _block_of(self.diagram, src) else pw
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


def _block_of(diagram, ref):
    return ref if ref in diagram.blocks else ref.rpartition(".")[0]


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
