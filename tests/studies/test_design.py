"""`trhbench.studies.design`: the supply pressure for a target grasp force on the static reference, and
the engines' answers beside it."""
from __future__ import annotations

import pytest

from trhbench.cli import main
from trhbench.physics.actuation import Actuation
from trhbench.studies import design as d
from trhbench.studies.calibrate import load_raw

TARGET_N = 0.2


@pytest.fixture(scope="module")
def deep():
    """0.2 N on the cube at 10 m in sea water, pneumatic, verified on a fast engine."""
    return d.design("grasp_cube", "contact_force_n", TARGET_N, depth=10.0, medium="sea_water", backends=["mujoco_chain"])


def test_reference_pressure_gives_the_target(deep):
    assert deep.reference["value"] == pytest.approx(TARGET_N, abs=max(deep.reference["error"], 1e-3 * TARGET_N))
    raw, source = load_raw("grasp_cube")
    offset = Actuation(d.at_pressure(d.design_data(raw, 10.0, "sea_water"), source, deep.pressure_pa)).pressure_offset
    assert deep.pressure_pa > -offset  # an air line must first beat the water column at 10 m


def test_engine_answer_beside_the_reference(deep):
    (row,) = deep.engines
    assert row["status"] == "ok" and row["at_reference_pressure"] > 0
    if row.get("pressure_pa") is not None:  # its secant converged: the engine meets the target there
        assert row["converged"]
    assert any("static reference" in line for line in d.summary_lines(deep))


def test_a_liquid_line_needs_less_supply_at_depth(deep):
    hydraulic = d.design("grasp_cube", "contact_force_n", TARGET_N, depth=10.0, medium="sea_water", supply="hydraulic")
    assert hydraulic.pressure_pa < deep.pressure_pa


def test_bad_targets_are_one_line_errors(capsys):
    assert main(["design", "grasp_cube", "--force", "-1"]) == 2
    assert main(["design", "grasp_cube", "--force", "0.2", "--backend", "nonesuch"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "expected" in err[0] and "nonesuch" in err[1]
