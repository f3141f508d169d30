"""Contract over the registry: every available backend on every shipped scenario (quick settings)
gives a row with the declared fields, finite metrics when ok, and a reason when not ok.

Adding a backend adds its cases here without a new test (dm_control's suite_test pattern).
"""
import json
import math
import subprocess
import sys

import pytest

pytestmark = pytest.mark.timeout(900)  # the fixture runs every backend on every shipped scenario (about 2 min quiet)

from trhbench import spec
from trhbench.backends import registry
from trhbench.metrics import METRIC_NAMES, METRICS

AVAILABLE = [name for name in registry.BACKENDS if not registry.missing(name)]


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("quick")
    args = [sys.executable, "-m", "trhbench.cli", "run", "--all", "--quick", "--timeout", "240", "--out", str(out)]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads((out / "results.json").read_text())


def cases(doc, backend):
    return [r for r in doc["records"] if r["backend"] == backend]


@pytest.mark.parametrize("backend", AVAILABLE)
def test_backend_gives_a_row_per_shipped_scenario(quick_run, backend):
    rows = cases(quick_run, backend)
    assert sorted(r["scenario"] for r in rows) == sorted(spec.load(p).id for p in spec.shipped())
    for r in rows:
        assert r["status"] in ("ok", "unsupported"), f"{r['scenario']}: {r['status']}: {r['message']}"
        assert r["backend_version"], "every row records the engine version"
        if r["status"] == "unsupported":
            assert r["message"], "unsupported rows say why"


@pytest.mark.parametrize("backend", AVAILABLE)
def test_ok_rows_have_finite_declared_metrics(quick_run, backend):
    for r in cases(quick_run, backend):
        if r["status"] != "ok":
            continue
        assert {n for n in METRIC_NAMES if METRICS[n].applies is None} <= set(r["metrics"])  # scoped: grasps only
        settled = not r["metrics"]["not_settled"]  # a final window not at rest has no final-state readings
        for key in ("tip_angle_deg",) * settled + ("final_tip_amplitude_deg", "wall_s", "setup_s", "sim_time_s",
                                                   "realtime_factor"):
            assert math.isfinite(r["metrics"][key]), key
        assert r["metrics"]["steps"] > 0
        if r["scenario"].startswith("grasp_cube") and r["metrics"]["contact_force_n"] is None:
            assert any("contact force" in n for n in r["notes"]), "a missing contact force is explained"  # or not settled
        n = len(r["series"]["t_s"])
        assert all(len(v) == n for v in r["series"].values())
        assert len(r["frames"]["t_s"]) == len(r["frames"]["x_m"]) <= 60
