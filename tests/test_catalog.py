"""The block catalogue: docs/blocks.md is current, docstrings match declarations."""

from pathlib import Path

import pytest

from blocksim.blocks.base import block_types
from blocksim.blocks.catalog import (REGENERATE, catalog, doc_sections, documented_parameters,
                                     render_markdown)

DOCS = Path(__file__).resolve().parents[1] / "docs" / "blocks.md"
TYPES = block_types()


def test_docs_blocks_md_is_current():
    assert DOCS.exists(), f"docs/blocks.md is missing; generate it with: {REGENERATE}"
    text = DOCS.read_text(encoding="utf-8")
    assert text == render_markdown() + "\n", (
        f"docs/blocks.md is stale (the block registry changed); regenerate it with: "
        f"{REGENERATE}")


def test_catalog_lists_every_type():
    entries = catalog()
    assert [e["type"] for e in entries] == list(TYPES)
    for e in entries:
        assert e["summary"], e["type"]
        assert [p["name"] for p in e["parameters"]] == [p.name for p in TYPES[e["type"]].parameters]
    md = render_markdown()
    for name in TYPES:
        assert f"\n## {name}\n" in md


@pytest.mark.parametrize("name", list(TYPES))
def test_docstring_has_ports_and_parameters_sections(name):
    sections = doc_sections(TYPES[name].__doc__)
    assert sections[""], f"{name}: no summary line"
    for title in ("Ports", "Parameters"):
        assert title in sections, f"{name}: docstring has no {title} section"
        assert sections[title], f"{name}: empty {title} section (write 'None.')"


@pytest.mark.parametrize("name", list(TYPES))
def test_every_param_is_documented_and_every_documented_param_exists(name):
    cls = TYPES[name]
    declared = [p.name for p in cls.parameters]
    for p in cls.parameters:
        assert p.doc.strip(), f"{name}: Param {p.name!r} has an empty doc"
    documented = documented_parameters(cls)
    assert documented is not None, f"{name}: no Parameters section"
    missing = [n for n in declared if n not in documented]
    unknown = [n for n in documented if n not in declared]
    assert not missing, f"{name}: declared but not in the docstring: {missing}"
    assert not unknown, f"{name}: in the docstring but not declared: {unknown}"
    assert len(documented) == len(set(documented)), f"{name}: documented twice"


def test_section_parser():
    class Fake:
        """Summary.

        Ports
        -----
        in : any width.

        Parameters
        ----------
        lower, upper : float
            Limits.
        k : int
            A count
            on two lines.
        """
    assert documented_parameters(Fake) == ["lower", "upper", "k"]

    class NoParams:
        """Summary.

        Parameters
        ----------
        None.
        """
    assert documented_parameters(NoParams) == []
    assert documented_parameters(type("Bare", (), {"__doc__": "Only a line."})) is None
