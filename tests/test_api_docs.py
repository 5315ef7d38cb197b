"""Meta-tests: the public API documents exactly the keywords it accepts.

python-control's idea: every parameter of every public function, class
constructor and public method of a public class appears in the numpydoc
``Parameters`` section of its docstring, and every documented parameter
exists. A ``**kwargs`` parameter is documented either as ``**kwargs`` or by
the keywords it accepts (``simulate``'s options, checked exactly below).
"""

import importlib
import inspect
import re

import pytest

import blocksim
import blocksim.testing
from blocksim.blocks.catalog import doc_sections, section_entries
from blocksim.solvers.driver import Options

simulate_module = importlib.import_module("blocksim.simulate")

#: Public modules whose ``__all__`` is the public API checked here.
PUBLIC_MODULES = (blocksim, blocksim.testing)

#: Callables whose docstrings live in modules owned elsewhere and are not yet
#: complete; each is expected to fail (strict), so fixing one fails the test
#: until it is removed from this set.
KNOWN_INCOMPLETE: set = set()


def documented_parameters(obj):
    """Names in the ``Parameters`` section of ``obj``'s docstring, or None."""
    sections = doc_sections(inspect.getdoc(obj))
    if "Parameters" not in sections:
        return None
    names = []
    for head, _ in section_entries(sections["Parameters"]):
        # Entries are ``name : type`` (or ``a, b : type``); other lines at the
        # margin are prose closing the section.
        if re.fullmatch(r"\*{0,2}\w+(, \*{0,2}\w+)*", head):
            names.extend(n.strip().lstrip("*") for n in head.split(","))
    return names


def _signature_parameters(obj, is_method):
    params = list(inspect.signature(obj).parameters.values())
    if is_method and params and params[0].name in ("self", "cls"):
        params = params[1:]
    return params


def public_callables():
    """``(qualified name, object, is_method)`` of the whole public API."""
    out = []
    for module in PUBLIC_MODULES:
        for name in module.__all__:
            obj = getattr(module, name)
            if not callable(obj):
                continue
            if inspect.isclass(obj):
                # The constructor, where the class defines it (the class docstring
                # documents it, numpydoc style); then the public methods it defines.
                if "__init__" in vars(obj):
                    out.append((name, obj, False))
                for attr, member in vars(obj).items():
                    if attr.startswith("_") or not inspect.isfunction(member):
                        continue
                    out.append((f"{name}.{attr}", member, True))
            else:
                out.append((name, obj, False))
    seen, unique = set(), []
    for item in out:
        if item[0] not in seen:
            seen.add(item[0])
            unique.append(item)
    return unique


def _cases():
    for name, obj, is_method in public_callables():
        marks = ([pytest.mark.xfail(strict=True, reason="docstring owned elsewhere, not yet "
                                    "complete")] if name in KNOWN_INCOMPLETE else [])
        yield pytest.param(obj, is_method, id=name, marks=marks)


@pytest.mark.parametrize("obj, is_method", list(_cases()))
def test_every_parameter_is_documented_and_every_documented_one_exists(obj, is_method):
    params = _signature_parameters(obj, is_method)
    documented = documented_parameters(obj)
    if not params:
        assert not documented, f"documents parameters it does not take: {documented}"
        return
    assert documented is not None, (
        f"no Parameters section; the signature takes {[p.name for p in params]}")
    names = {p.name for p in params}
    extra = [d for d in documented if d not in names]
    var_kw = [p.name for p in params if p.kind is p.VAR_KEYWORD]
    missing = [p.name for p in params if p.name not in documented
               and not (p.kind is p.VAR_KEYWORD and extra)]
    assert not missing, f"not documented: {missing}"
    if not var_kw:
        assert not extra, f"documented but not in the signature: {extra}"
    assert len(documented) == len(set(documented)), f"documented twice: {documented}"


def test_the_meta_test_sees_the_api():
    names = {name for name, _, _ in public_callables()}
    assert {"simulate", "load", "compile_diagram", "Diagram.add", "Block.output",
            "BlockHarness", "BlockHarness.run_discrete", "SimulationError"} <= names
    assert KNOWN_INCOMPLETE <= names, KNOWN_INCOMPLETE - names


def test_the_checker_catches_an_undocumented_and_a_stale_parameter():
    def f(a, b=1):
        """Do.

        Parameters
        ----------
        a : int
            A.
        c : int
            Stale.
        """
    with pytest.raises(AssertionError, match=r"not documented: \['b'\]"):
        test_every_parameter_is_documented_and_every_documented_one_exists(f, False)
    f.__doc__ = f.__doc__.replace("c : int", "b : int")
    test_every_parameter_is_documented_and_every_documented_one_exists(f, False)


def test_simulate_documents_every_option_and_only_those():
    documented = set(documented_parameters(blocksim.simulate)) - {"diagram"}
    accepted = (set(simulate_module._OPTION_NAMES) | set(simulate_module._LOOP_NAMES)
                | {"fuse", "limits"})
    assert documented == accepted


def test_every_option_is_a_field_of_options():
    fields = set(Options.__dataclass_fields__)
    assert set(simulate_module._OPTION_NAMES) == fields


def test_public_names_exist_and_have_docstrings():
    for module in PUBLIC_MODULES:
        for name in module.__all__:
            obj = getattr(module, name)
            assert inspect.getdoc(obj), name


@pytest.mark.parametrize("module", ["blocksim.errors", "blocksim.blocks.base",
                                    "blocksim.blocks.catalog", "blocksim.expr",
                                    "blocksim.expr.validate", "blocksim.testing",
                                    "blocksim.limits"])
def test_docstring_examples_hold(module):
    import doctest

    result = doctest.testmod(importlib.import_module(module))
    assert result.attempted > 0 and result.failed == 0, result
