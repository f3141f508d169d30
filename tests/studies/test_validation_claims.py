"""Each fast engine meets its declared validation claims on draws it was not measured on (issue 28).

The claims (`Backend.validation_claims`, on the 90th percentile) were measured on seed 1; here a
few cases of seed 2 per family: their median must lie within the claim and none beyond ten times
it (a blow-up is a defect, never an outlier). A case not at rest in its final window has no
final-state errors and is left out here, as in the tables' `not settled` count. The full
distribution is `bench validate`'s.
"""
from __future__ import annotations

import numpy as np
import pytest

from trhbench import reference
from trhbench.backends import registry
from trhbench.metrics import registry as metrics
from trhbench.reference import Reference
from trhbench.run.simulate import simulate
from trhbench.studies import families, validation

SEED, N = 2, 2
BACKENDS = ("mujoco_chain", "pymunk", "exudyn_beam")
_REFS: dict = {}


def _reference(sc):
    if sc.spec_hash not in _REFS:
        data = reference.static(sc)
        if "motion" in sc.id:
            data["dynamic"] = reference.dynamic(sc)
        _REFS[sc.spec_hash] = Reference(data)
    return _REFS[sc.spec_hash]


def _claimed():
    for backend in BACKENDS:
        claims = registry.load_class(backend).validation_claims
        for family in families.FAMILIES:
            if family in claims:
                yield backend, family


@pytest.mark.parametrize("backend, family", list(_claimed()))
def test_the_claim_holds_on_unseen_draws(backend, family):
    claims = registry.load_class(backend).validation_claims[family]
    errors = {m: [] for m in claims}
    for sc in families.draw(family, SEED, N):
        trace = simulate(sc, backend)
        timing = {"wall_s": trace.wall_s, "setup_s": trace.setup_s, "sim_time_s": sc.simulation.duration,
                  "steps": trace.steps, "engine_s": None}
        m = metrics.compute(sc, trace.frames, timing, _reference(sc))
        for name in claims:  # a case not at rest in its final window has no final-state errors (counted apart)
            if m[name] is not None:
                errors[name].append(abs(m[name]))
    for name, bound in claims.items():
        assert errors[name], f"no {name} on {family}"
        assert np.median(errors[name]) <= bound, (name, errors[name], bound)
        assert max(errors[name]) <= validation.BLOW_UP * bound, (name, errors[name], bound)
