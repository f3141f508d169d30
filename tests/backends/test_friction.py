"""Friction that holds (issue 29): the sliding scenario's closed form |T/N| = mu, a held contact
that does not drift, and the metrics that say so."""
from __future__ import annotations

import numpy as np
import pytest

from trhbench import reference, spec
from trhbench.metrics import registry
from trhbench.reference import Reference
from trhbench.run.simulate import simulate


def scored(sc, trace):
    ref = Reference(reference.static(sc))
    timing = {"wall_s": 1.0, "setup_s": 0.0, "sim_time_s": 1.0, "steps": 1, "engine_s": 1.0}
    return registry.compute(sc, trace.frames, timing, ref)


def test_the_slide_reference_ends_sliding_at_the_coulomb_limit():
    sc = spec.load("friction_slide")
    (c,) = reference.static(sc)["contacts"]
    assert c["state"] == "slip"
    assert abs(c["tangential_force"][0]) == pytest.approx(sc.obstacles[0].friction * c["normal_force_n"], rel=1e-9)


def test_a_point_load_ramping_to_the_end_leaves_the_last_frame_as_the_final_window():
    assert registry._last_change(spec.load("friction_slide")) == pytest.approx(1.5)  # the load's ramp, not the moment's 0.3 s


@pytest.mark.parametrize("backend", ["pymunk", "mujoco_rod", "pybullet_chain", "mujoco_chain"])
def test_engines_slide_at_mu(backend):
    sc = spec.load("friction_slide")
    m = scored(sc, simulate(sc, backend))
    assert m["not_settled"] is None
    assert m["contact_friction_ratio"] == pytest.approx(0.3, rel=0.02)
    assert abs(m["friction_ratio_error_pct"]) < 2


@pytest.mark.parametrize("backend", ["pybullet_chain", "mujoco_chain"])
def test_chains_grasp_slides_back_and_holds_at_the_reference_force(backend):
    # the reference's tip slides back while the pressure rises and holds at |T/N| = mu = 0.5; pybullet's
    # lagged friction once held it early (+53 %, |T/N| = 0.09), MuJoCo's contact solve in M (implicitfast)
    # held it at +26 % (results/friction_creep.md, docs/backends/mujoco.md, issue 29)
    sc = spec.load("grasp_cube_friction")
    m = scored(sc, simulate(sc, backend))
    assert abs(m["contact_force_error_pct"]) < 5
    assert m["contact_friction_ratio"] == pytest.approx(0.5, rel=0.01)


def test_the_ratio_error_is_left_out_where_the_reference_sticks():
    sc = spec.load("grasp_cube_friction")
    assert reference.static(sc)["contacts"][0]["state"] == "stick"
    m = scored(sc, simulate(sc, "pymunk"))
    assert m["contact_friction_ratio"] is not None and m["friction_ratio_error_pct"] is None


def test_pyelasticas_anchored_friction_sticks():
    # from 0.5 s the tip load rises; the contact sticks until about 0.06 N (t ~ 1.0 s). Anchored, the
    # tip moves by the stick spring's T / k (< 1 um); the former tanh law let it creep 0.3 mm by 0.9 s
    # (benchmarks/friction_creep.py has the held grasp: +78 % force after 5 s)
    import dataclasses

    sc = spec.load("friction_slide")
    sc = dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation, duration=0.9))
    x = {round(f["t_s"], 2): f["x_m"][-1] for f in simulate(sc, "pyelastica", quick=True).frames}
    assert abs(x[0.9] - x[0.5]) < 5e-6


def test_an_engine_whose_friction_does_not_hold_says_so_on_frictional_rows_only():
    from trhbench.backends import registry

    assert registry.load_class("mujoco_chain").friction_caveat
    frictional = simulate(spec.load("grasp_cube_friction"), "mujoco_chain", quick=True)
    frictionless = simulate(spec.load("grasp_cube"), "mujoco_chain", quick=True)
    assert any(n.startswith("held friction: ") for n in frictional.notes)
    assert not any(n.startswith("held friction: ") for n in frictionless.notes)
