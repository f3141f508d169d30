"""drake_fem against independent values: the arc M L / EI approached under mesh refinement (linear
tets lock), the contact force read from Drake's contact results, the mesh kept in order.

The propped reaction and the unshipped spec are in DrakeFem.contract (tests/backends/test_physics_contract.py).
"""
from __future__ import annotations

import numpy as np
import pytest

from trhbench.testing.scenarios import make
from trhbench.backends import registry
from trhbench.backends.base import unsupported_reason
from trhbench.backends.contract_cases import BOX_13
from trhbench.reference import model
from trhbench.run.simulate import simulate
from trhbench.testing.contract import prop_reaction, scenario

pytestmark = pytest.mark.skipif(bool(registry.missing("drake_fem")),
                                reason=f"not installed: {', '.join(registry.missing('drake_fem'))} "
                                       "(pip install -e '.[drake]' -c constraints.txt)")


def arc_ratio(shape, dt=1e-2) -> float:
    """Settled tip angle over M L / EI under 5 mN*m, gravity off, on `shape` = (nx, ny, nz) hexahedra."""
    sc = scenario(moment="5 mN*m", duration=0.6, interval=0.1, zeta=1.0)
    settings = dict(zip(("elements_length", "elements_width", "elements_thickness"), shape), dt=dt)
    last = simulate(sc, "drake_fem", settings).final
    return last["tip_angle_rad"] / model.uniform_moment_tip_angle(sc, sc.simulation.duration)


def test_arc_converges_toward_the_elastica_under_refinement():
    # measured at dt 10 ms: 0.284 on 20x1x2, 0.551 on 40x1x4 (locking halves under refinement of h)
    coarse, fine = arc_ratio((20, 1, 2)), arc_ratio((40, 1, 4))
    assert 0.25 < coarse < 0.32
    assert 0.50 < fine < 0.60
    assert 1 - fine < 0.65 * (1 - coarse), "the element error shrinks under refinement"


def test_propped_tip_force_is_read_from_the_contact_results():
    sc = scenario(moment="5 mN*m", duration=0.6, interval=0.1, zeta=1.0, box=BOX_13)
    trace = simulate(sc, "drake_fem", {"elements_length": 10, "elements_thickness": 1})
    force = np.asarray(trace.final["contact_force_n"])
    assert force[2] == pytest.approx(-prop_reaction(sc, sc.finger.length), rel=0.05)  # measured -2.2 %
    assert any("deformable contact results" in n for n in trace.notes)


def test_no_obstacles_reports_no_force_and_keeps_the_mesh():
    sc = scenario(moment="5 mN*m", duration=0.1, interval=0.05)
    trace = simulate(sc, "drake_fem", {"elements_length": 4, "elements_thickness": 1})
    assert trace.final["contact_force_n"] is None
    assert len(trace.final["s_m"]) == 5  # one station per node plane: the .vtk's vertex order survived
    assert trace.final["tip_angle_rad"] > 0


def test_fluid_loads_are_refused_with_the_reason():
    sc = make('[actuator]\nmodel = "constant_moment"\nmoment = "1 mN*m"\n[environment]\nmedium = "fresh_water"\n')
    reason = unsupported_reason(registry.load_class("drake_fem"), sc)
    assert "drag" in reason and "ForceDensityField" in reason
