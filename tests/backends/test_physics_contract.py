"""The shipped physics contract (trhbench.testing.contract) over the registry: each case a backend's
class claims in `contract`, one test per case, skipped where the engine is not installed.

A built-in backend without a well-formed contract fails `test_every_backend_has_an_entry`.
"""
from __future__ import annotations

import pytest

from trhbench.backends import registry
from trhbench.testing import contract


def _class(name: str):
    """The backend class registered as `name`, or None where its module does not import."""
    try:
        return registry.load_class(name)
    except Exception:  # listed as unavailable by `bench list`; it claims no case
        return None


def cases(check: str):
    """pytest params (backend, case) for one check, skipping backends that are not installed."""
    out = []
    for name in registry.BACKENDS:
        cls = _class(name)
        for i, case in enumerate(contract.cases(cls, check) if cls else []):
            lacking = registry.missing(name)
            marks = [pytest.mark.skip(reason=f"not installed: {', '.join(lacking)}")] if lacking else []
            if "xfail" in case:
                marks.append(pytest.mark.xfail(strict=True, reason=case["xfail"]))
            out.append(pytest.param(name, case, id=f"{name}-{i}", marks=marks))
    return out


def test_every_backend_has_an_entry():
    for name in registry.BUILTIN:  # a check without a key would pass by having no case
        problems = contract.declaration_problems(registry.load_class(name))
        assert not problems, f"{name}: " + "; ".join(problems)


@pytest.mark.parametrize("name, case", cases("arc"))
def test_uniform_moment_gives_the_circular_arc(name, case):
    contract.check_case(registry.load_class(name), "arc", case, name)


@pytest.mark.parametrize("name, case", cases("propped"))
def test_propped_cantilever_reaction(name, case):
    contract.check_case(registry.load_class(name), "propped", case, name)


@pytest.mark.parametrize("name, case", cases("propped_friction"))
def test_propped_reaction_on_a_frictional_knife_edge(name, case):
    contract.check_case(registry.load_class(name), "propped_friction", case, name)


@pytest.mark.parametrize("name, case", cases("unshipped"))
def test_unshipped_spec_gives_finite_output(name, case):
    contract.check_case(registry.load_class(name), "unshipped", case, name)
