"""Meta-tests: the public API documents exactly the keywords it accepts."""

import importlib
import inspect
import re

import blocksim
from blocksim.solvers.driver import Options

simulate_module = importlib.import_module("blocksim.simulate")


def documented_parameters(func):
    doc = inspect.getdoc(func)
    section = doc.split("Parameters\n----------\n", 1)[1].split("Returns\n-------", 1)[0]
    names = set()
    for line in section.splitlines():
        m = re.match(r"^(\w+(?:, \w+)*) :", line)
        if m:
            names.update(n.strip() for n in m.group(1).split(","))
    return names


def test_simulate_documents_every_option_and_only_those():
    documented = documented_parameters(blocksim.simulate) - {"diagram"}
    accepted = set(simulate_module._OPTION_NAMES) | {"fuse"}
    assert documented == accepted


def test_every_option_is_a_field_of_options():
    fields = set(Options.__dataclass_fields__)
    assert set(simulate_module._OPTION_NAMES) == fields


def test_public_names_exist_and_have_docstrings():
    for name in blocksim.__all__:
        obj = getattr(blocksim, name)
        assert inspect.getdoc(obj), name
