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


def cases():
    """pytest params (check, backend, case) for every check of the contract (contract.CHECKS: the arc under
    a uniform moment, the propped cantilever's reaction, on a frictional knife edge, an unshipped spec),
    skipping backends that are not installed."""
    out = []
    for name in registry.BACKENDS:
        cls = _class(name)
        for check, i, case in contract.each_case(cls) if cls else []:
            lacking = registry.missing(name)
            marks = [pytest.mark.skip(reason=f"not installed: {', '.join(lacking)}")] if lacking else []
            if "xfail" in case:
                marks.append(pytest.mark.xfail(strict=True, reason=case["xfail"]))
            out.append(pytest.param(check, name, case, id=f"{check}-{name}-{i}", marks=marks))
    return out


def test_every_backend_has_an_entry():
    for name in registry.BUILTIN:  # a check without a key would pass by having no case
        problems = contract.declaration_problems(registry.load_class(name))
        assert not problems, f"{name}: " + "; ".join(problems)


@pytest.mark.parametrize("check, name, case", cases())
def test_backend_meets_its_contract_case(check, name, case):
    contract.check_case(registry.load_class(name), check, case, name)
