"""Mutations of the shipped diagrams, for the fuzz tests and ``bench/fuzz_diagrams.py``.

A mutation takes one of ``diagrams/*.yaml``, ``diagrams/examples/*.yaml``, the
tutorial's ``docs/tutorial/*.yaml`` or a whole diagram written in a page of
``docs/`` (a fenced ``yaml`` block that is not marked ``# (fragment)``),
reads it as plain data, and changes a few places chosen at random: a value
replaced by a hostile one (NaN, an infinity, ``null``, a huge integer, a
string, a ragged matrix, a homoglyph name, a tiny or huge time...), a key
deleted or renamed, a list item duplicated. :func:`check_one` writes the
result to a file and loads, compiles and checks it like ``blocksim check``;
the property is that it either passes or raises a
:class:`~blocksim.errors.BlocksimError` with a location, a bounded message and
no Python warning.
"""

from __future__ import annotations

import functools
import glob
import os
import re
import warnings

import yaml
from hypothesis import strategies as st

ROOT = os.path.join(os.path.dirname(__file__), "..")
SHIPPED = sorted(glob.glob(os.path.join(ROOT, "diagrams", "*.yaml"))
                 + glob.glob(os.path.join(ROOT, "diagrams", "examples", "*.yaml"))
                 + glob.glob(os.path.join(ROOT, "docs", "tutorial", "*.yaml")))

#: Replacement values, as YAML text (so integers past a float's range survive).
HOSTILE_VALUES = [
    ".nan", ".inf", "-.inf", "null", "1e400", "-1e400", "9" * 400, "0x" + "f" * 80,
    "1e-300", "1e300", "0", "-1", "-0.0", "true", '""', "abc", '"ｋ"', '"ℯ"', '"1/0"',
    '"zeros(10**7)"', '"int(1e308)*int(1e308)"', "[]", "{}", "[[1, 2], [3]]", "[1, abc]",
    '"' + "x" * 3000 + '"', "{a: 1}", "[.nan]", "[[.inf]]", '"/dev/zero"', '"a\\0b"',
    "1000000000000", "[1, 2, 3]", '"++-"', '"u[5]"', "2.5",
]


#: Pages whose YAML examples are fuzzed too.
PAGES = sorted(glob.glob(os.path.join(ROOT, "docs", "*.md")))

_YAML_FENCE = re.compile(r"^```yaml\n(.*?)^```", re.M | re.S)


@functools.lru_cache(maxsize=None)
def siblings():
    """``{file name: text}`` of the files the documented diagrams include.

    The blocks of the pages that start ``# file: NAME`` and the tutorial's
    files; :func:`check_one` writes them beside each mutant, so that a
    documented diagram using a subsystem loads as it does in its page.
    """
    files = {}
    for path in glob.glob(os.path.join(ROOT, "docs", "tutorial", "*.yaml")):
        with open(path, encoding="utf-8") as f:
            files[os.path.basename(path)] = f.read()
    for page in PAGES:
        with open(page, encoding="utf-8") as f:
            for m in _YAML_FENCE.finditer(f.read()):
                first = m.group(1).split("\n", 1)[0]
                if first.startswith("# file: ") and "/" not in first:
                    files.setdefault(first[len("# file: "):].strip(), m.group(1))
    return files


def shipped_documents():
    """``{name: (path, data)}`` of every shipped and documented diagram.

    Files are read with PyYAML's safe loader; a page's examples are named
    ``docs/page.md[k]`` (the k-th ``yaml`` block), given the ``blocksim: 1``
    header where the page leaves it out.
    """
    docs = {}
    for path in SHIPPED:
        with open(path, encoding="utf-8") as f:
            docs[os.path.relpath(path, ROOT)] = (path, yaml.safe_load(f))
    for page in PAGES:
        with open(page, encoding="utf-8") as f:
            text = f.read()
        for k, m in enumerate(_YAML_FENCE.finditer(text)):
            code = m.group(1)
            if code.startswith("# (fragment)"):
                continue
            data = yaml.safe_load(code)
            if isinstance(data, dict) and "blocks" in data:
                data.setdefault("blocksim", 1)
                docs[f"{os.path.relpath(page, ROOT)}[{k}]"] = (page, data)
    return docs


def _places(node, path=()):
    """Every (path, value) in a nested structure, the root excluded."""
    out = []
    stack = [(node, path)]
    while stack:
        value, here = stack.pop()
        if isinstance(value, dict):
            for k, v in value.items():
                out.append((here + (k,), v))
                stack.append((v, here + (k,)))
        elif isinstance(value, list):
            for i, v in enumerate(value):
                out.append((here + (i,), v))
                stack.append((v, here + (i,)))
    return out


def _parent(doc, path):
    node = doc
    for key in path[:-1]:
        node = node[key]
    return node


class _Raw(str):
    """A value written as its YAML text (see :func:`dump`)."""


def _raw_representer(dumper, value):
    return dumper.represent_scalar("tag:yaml.org,2002:str", "@@RAW@@" + str(value) + "@@")


def dump(doc):
    """YAML text of ``doc`` with :class:`_Raw` values written verbatim."""
    dumper = yaml.SafeDumper
    dumper.add_representer(_Raw, _raw_representer)
    text = yaml.dump(doc, Dumper=dumper, sort_keys=False, allow_unicode=True, width=10**6)
    # the raw marker comes out quoted; put the raw text back unquoted
    return re.sub(r"""['"]?@@RAW@@(.*?)@@['"]?""", lambda m: m.group(1), text)


@st.composite
def mutated(draw, docs):
    """``(source name, YAML text)`` of a shipped diagram with 1 to 3 mutations."""
    import copy

    name = draw(st.sampled_from(sorted(docs)))
    doc = copy.deepcopy(docs[name][1])
    for _ in range(draw(st.integers(1, 3))):
        places = _places(doc)
        if not places:
            break
        path, _ = places[draw(st.integers(0, len(places) - 1))]
        parent = _parent(doc, path)
        key = path[-1]
        action = draw(st.sampled_from(["replace", "replace", "replace", "delete", "rename",
                                       "duplicate"]))
        if action == "replace":
            parent[key] = _Raw(draw(st.sampled_from(HOSTILE_VALUES)))
        elif action == "delete":
            del parent[key]
        elif action == "rename" and isinstance(parent, dict):
            parent[str(key) + draw(st.sampled_from(["x", "_1", "ｋ", ""]))] = parent.pop(key)
        elif action == "duplicate" and isinstance(parent, list):
            parent.insert(key, copy.deepcopy(parent[key]))
    return name, dump(doc)


#: Longest message accepted from a mutated file.
MAX_MESSAGE = 2100


def check_one(text, folder, *, name="mutant.yaml", run=False):
    """Write ``text`` in ``folder`` and check it like ``blocksim check`` does.

    With ``run``, a valid diagram is also simulated (under small budgets:
    ``max_steps`` 200 000, ``max_log_bytes`` 100 MB).

    Returns
    -------
    BlocksimError or None
        The error raised, or ``None`` when the diagram is valid.

    Raises
    ------
    AssertionError
        Anything but a :class:`BlocksimError` with a location (file, or
        block), a message longer than :data:`MAX_MESSAGE`, or a warning.
    """
    import blocksim
    from blocksim.budget import check_run
    from blocksim.errors import BlocksimError
    from blocksim.simulate import simulation_options

    for other, content in siblings().items():
        if other != name and not os.path.exists(os.path.join(folder, other)):
            with open(os.path.join(folder, other), "w", encoding="utf-8") as f:
                f.write(content)
    path = os.path.join(folder, name)
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            d = blocksim.load(path)
            plan = blocksim.compile_diagram(d)
            opts = simulation_options(d)
            check_run(plan, opts)
            plan.breakpoint_sources(opts.t0, opts.t_final)
            if run:
                blocksim.simulate(plan, limits={"max_steps": 200_000,
                                                "max_log_bytes": 100 * 2 ** 20})
        except BlocksimError as err:
            message = str(err)
            assert len(message) <= MAX_MESSAGE, message[:300]
            assert err.file is not None or err.block is not None, message
            return err
    return None
