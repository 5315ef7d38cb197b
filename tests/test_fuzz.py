"""Fuzzing: random mutations of the shipped and documented diagrams end only in clean errors.

A small, fixed budget of examples runs in the suite (derandomized, so a
failure is reproducible and CI stays fast); ``python bench/fuzz_diagrams.py
-n 5000`` runs a long campaign with the same property. Counterexamples the
fuzzer found are kept below as plain regression cases.
"""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings

import fuzz_mutations as fm

DOCS = fm.shipped_documents()


@settings(max_examples=30, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                 HealthCheck.data_too_large])
@given(fm.mutated(DOCS))
def test_mutated_shipped_diagrams_fail_only_cleanly(tmp_path, case):
    name, text = case
    fm.check_one(text, tmp_path)


def test_the_docs_examples_are_fuzzed_too():
    pages = {name.split("[")[0] for name in DOCS if name.endswith("]")}
    assert {"docs/format.md", "docs/tutorial.md"} <= pages, sorted(DOCS)
    assert sum(name.endswith("]") for name in DOCS) >= 10


#: Shrunk counterexamples of earlier fuzz campaigns: (shipped file, change).
REGRESSIONS = [
    ("diagrams/examples/linear_feedback.yaml", "  amp: {type: Gain, K: -1}",
     "  amp: {type: Gain, K: [[1, 2], [3]]}"),
    ("diagrams/examples/linear_feedback.yaml", "  add: {type: Sum, signs: \"++\"}",
     "  add: {type: Sum, signs: {a: 1}}"),
    ("diagrams/examples/linear_feedback.yaml", "blocksim: 1", "blocksim: .nan"),
    ("diagrams/examples/linear_feedback.yaml", "  tau: 3 ", "  tau: " + "9" * 5000 + " "),
    ("diagrams/examples/bouncing_ball.yaml", "rtol: 1.0e-9", "rtol: 1e-300"),
]


@pytest.mark.parametrize("source, old, new", REGRESSIONS)
def test_fuzz_regressions(tmp_path, source, old, new):
    path = fm.os.path.join(fm.ROOT, source)
    with open(path, encoding="utf-8") as f:
        text = f.read()
    assert old in text
    assert fm.check_one(text.replace(old, new, 1), tmp_path) is not None
