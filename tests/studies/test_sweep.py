"""Settings sweeps: grid parsing, the analysis (observed order, Pareto front, cheapest setting,
self-consistency where no reference applies) and the files `bench sweep` writes."""
import json

import pytest

from trhbench import cli
from trhbench.cli.common import UsageError
from trhbench.cli.sweep import parse_grid
from trhbench.studies import sweep

SHORT = 'id = "short-v1"\n[actuator]\npressure = "30 kPa"\n[simulation]\nduration = "0.1 s"\noutput_interval = "0.05 s"\n'
# gravity along y (across the finger's plane): the planar reference does not apply
NO_REFERENCE = SHORT.replace('id = "short-v1"', 'id = "sideways-v1"') + '[environment]\ngravity = [0, -9.81, 0]\n'


def test_grid_values_parse_as_toml_lists_or_comma_lists():
    grid = parse_grid(["analytic.points=5,9,17", "lagrangian.rtol=[1e-4, 1e-6]", "pymunk.dt=2 ms,1 ms"])
    assert grid == {"analytic": {"points": [5, 9, 17]}, "lagrangian": {"rtol": [1e-4, 1e-6]},
                    "pymunk": {"dt": ["2 ms", "1 ms"]}}
    with pytest.raises(UsageError, match="BACKEND.KEY=VALUE"):
        parse_grid(["nosuch.points=1,2"])


def test_plan_expands_the_grid_first_key_slowest():
    plan = sweep.Plan(["a.toml"], ["pymunk"], grid={"pymunk": {"n_links": [5, 10], "dt": [1e-3, 5e-4]}},
                      fixed={"pymunk": {"iterations": 20}})
    got = [c.settings for c in plan.cases()]
    assert got == [{"iterations": 20, "n_links": 5, "dt": 1e-3}, {"iterations": 20, "n_links": 5, "dt": 5e-4},
                   {"iterations": 20, "n_links": 10, "dt": 1e-3}, {"iterations": 20, "n_links": 10, "dt": 5e-4}]


@pytest.mark.parametrize("text, pct", [("2%", 2.0), ("0.5 %", 0.5), (3, 3.0)])
def test_target_error_is_in_percent(text, pct):
    assert sweep.parse_target(text) == pct


def record(n, dt, error_pct, rtf, angle=None, ref=90.0):
    """A synthetic ok record of the pymunk backend (n_links is a count, dt a step)."""
    return {"scenario": "s-v1", "spec_hash": "h", "backend": "pymunk", "status": "ok", "message": "",
            "settings": {"n_links": n, "dt": dt},
            "metrics": {"tip_angle_error_pct": error_pct, "tip_angle_ref_deg": ref, "realtime_factor": rtf,
                        "tip_angle_deg": angle, "wall_s": 1.0 / rtf, "setup_s": 0.0}, "shape": None}


def test_observed_order_recovers_a_known_power_law():
    # error = 40 n^-2 (dt / 1 ms): second order in the link length, first order in the step
    rows = [record(n, dt, 40 * n**-2.0 * dt / 1e-3, rtf=100 / n) for n in (4, 8, 16, 32) for dt in (1e-3, 1e-4, 1e-5)]
    grid = {"pymunk": {"n_links": [4, 8, 16, 32], "dt": [1e-3, 1e-4, 1e-5]}}
    doc = sweep.analyse(rows, sweep.Plan(["s"], ["pymunk"], grid=grid))
    curves = {c["setting"]: c for c in doc["groups"][0]["convergence"]}
    assert curves["n_links"]["held"] == {"dt": 1e-5} and curves["n_links"]["order_p"] == pytest.approx(2.0, abs=1e-9)
    assert curves["n_links"]["local_orders"] == pytest.approx([2.0, 2.0, 2.0])
    assert curves["dt"]["held"] == {"n_links": 32} and curves["dt"]["finer"] == "smaller"
    assert curves["dt"]["order_p"] == pytest.approx(1.0, abs=1e-9)
    assert doc["groups"][0]["resolution_setting"] == "n_links"


def test_pareto_front_and_cheapest_setting_by_hand():
    # (error %, RTF): (5, 10) (2, 5) (3, 4) (1, 1): (3, 4) is beaten by (2, 5); the rest are optimal
    rows = [record(4, 1e-3, 5, 10), record(8, 1e-3, 2, 5), record(16, 1e-3, 3, 4), record(32, 1e-3, 1, 1)]
    plan = sweep.Plan(["s"], ["pymunk"], grid={"pymunk": {"n_links": [4, 8, 16, 32]}}, target_error_pct=2.5)
    group = sweep.analyse(rows, plan)["groups"][0]
    assert [c["pareto"] for c in group["cases"]] == [True, True, False, True]
    assert group["cheapest"]["reached"] and group["cheapest"]["swept"] == {"n_links": 8}
    plan.target_error_pct = 0.5
    assert sweep.analyse(rows, plan)["groups"][0]["cheapest"] == {"reached": False, "target_error_pct": 0.5,
                                                                  "best_error_pct": 1}


def test_without_a_reference_accuracy_is_self_consistency_against_the_finest():
    rows = [record(n, 1e-3, None, rtf=100 / n, angle=100 + 50 / n, ref=None) for n in (5, 10, 20)]
    group = sweep.analyse(rows, sweep.Plan(["s"], ["pymunk"], grid={"pymunk": {"n_links": [5, 10, 20]}},
                                           target_error_pct=100))["groups"][0]
    assert group["accuracy"] == "self-consistency" and "finest setting (n_links=20)" in group["accuracy_label"]
    finest = 100 + 50 / 20
    assert group["cases"][2]["is_reference"] and group["cases"][2]["error_pct"] is None
    assert [c["error_pct"] for c in group["cases"][:2]] == pytest.approx([100 * 7.5 / finest, 100 * 2.5 / finest])
    assert group["cheapest"]["swept"] == {"n_links": 5}, "the finest case, error 0 by construction, is not a candidate"


def write_sweep_file(tmp_path):
    (tmp_path / "short.toml").write_text(SHORT)
    path = tmp_path / "grid.toml"
    path.write_text('scenarios = ["short.toml"]\ntarget_error = "40 %"\n'
                    '[grid.analytic]\npoints = [5, 9]\n[grid.lagrangian]\nrtol = [1e-3, 1e-6]\n')
    return path


def test_bench_sweep_writes_json_markdown_and_plots(tmp_path, capsys):
    path = write_sweep_file(tmp_path)
    assert cli.main(["sweep", str(path), "--workers", "2", "--out", str(tmp_path / "a")]) == 0
    doc = json.loads((tmp_path / "a" / "sweep.json").read_text())
    assert [(g["backend"], len(g["cases"]), g["accuracy"]) for g in doc["groups"]] == [
        ("analytic", 2, "reference"), ("lagrangian", 2, "reference")]
    assert doc["target_error_pct"] == 40 and all(g["cheapest"] is not None for g in doc["groups"])
    text = (tmp_path / "a" / "sweep.md").read_text()
    assert "## short-v1 x lagrangian" in text and "observed order p" in text
    plots = sorted(p.name for p in (tmp_path / "a" / "plots").iterdir())
    assert plots == ["short-v1__analytic_convergence.png", "short-v1__analytic_front.png",
                     "short-v1__lagrangian_convergence.png", "short-v1__lagrangian_front.png"]
    assert (tmp_path / "a" / "plots" / plots[0]).read_bytes()[:4] == b"\x89PNG"
    err = capsys.readouterr().err
    assert "failed 0, ETA" in err, "plain progress lines when stderr is not a terminal"


def test_bench_run_sweep_file_runs_the_same_cases(tmp_path):
    path = write_sweep_file(tmp_path)
    assert cli.main(["run", "--sweep", str(path), "--out", str(tmp_path / "b")]) == 0
    records = json.loads((tmp_path / "b" / "results.json").read_text())["records"]
    assert [(r["backend"], r["settings"]) for r in records] == [
        ("analytic", {"points": 5}), ("analytic", {"points": 9}),
        ("lagrangian", {"points": 41, "rtol": 1e-3}), ("lagrangian", {"points": 41, "rtol": 1e-6})]
    assert (tmp_path / "b" / "sweep.json").exists()


def test_invalid_grid_values_are_rejected_before_running(tmp_path, capsys):
    (tmp_path / "short.toml").write_text(SHORT)
    code = cli.main(["sweep", "--scenario", str(tmp_path / "short.toml"), "--grid", "analytic.points=1,5",
                     "--out", str(tmp_path / "c")])
    assert code == 2 and "points" in capsys.readouterr().err
    assert not (tmp_path / "c" / "results.json").exists()


# 3-D engines that can take gravity across the finger's plane, and their resolution setting
OUT_OF_PLANE = (("mujoco_rod", "n_elements"), ("pyelastica", "n_elements"), ("mujoco_chain", "n_links"))


def test_self_consistency_end_to_end_on_an_engine(tmp_path):
    (tmp_path / "side.toml").write_text(NO_REFERENCE)
    for backend, key in OUT_OF_PLANE:
        out = tmp_path / backend
        if cli.main(["sweep", "--scenario", str(tmp_path / "side.toml"), "--grid", f"{backend}.{key}=4,8,16",
                     "--quick", "--workers", "2", "--out", str(out)]) != 0:
            continue
        group = json.loads((out / "sweep.json").read_text())["groups"][0]
        if any(c["status"] != "ok" for c in group["cases"]):
            continue  # not installed, or cannot do this scenario: try the next engine
        assert group["accuracy"] == "self-consistency", "gravity across the plane: no analytic reference"
        assert [c["is_reference"] for c in group["cases"]] == [False, False, True]
        assert all(c["error_pct"] >= 0 for c in group["cases"][:2])
        assert "self-consistency" in (out / "sweep.md").read_text()
        return
    pytest.skip("no installed engine runs the out-of-plane gravity case")


def test_trajectory_metric_judges_the_step_against_the_dynamic_reference(tmp_path):
    """lagrangian at a loose and a tight tolerance: both scored against the dynamic reference; the
    tolerance barely matters (the model's own constant-curvature error dominates), so both errors
    are the same to a few percent and clearly above zero."""
    (tmp_path / "short.toml").write_text(SHORT)
    code = cli.main(["sweep", "--scenario", str(tmp_path / "short.toml"), "--grid", "lagrangian.rtol=1e-4,1e-8",
                     "--metric", "trajectory", "--out", str(tmp_path / "t")])
    assert code == 0
    (group,) = json.loads((tmp_path / "t" / "sweep.json").read_text())["groups"]
    assert group["accuracy"] == "reference"
    errors = [c["error_pct"] for c in group["cases"]]
    assert all(e is not None and e > 0 for e in errors)
    assert errors[0] == pytest.approx(errors[1], rel=0.05)


def test_sweep_tables_escape_html_from_messages_and_settings():
    from trhbench.studies import sweep

    case = {"is_reference": False, "error_pct": None, "realtime_factor": None, "wall_s": None, "pareto": False,
            "status": "failed", "message": "<script>alert(1)</script> | x", "swept": {"n": "<b>"}}
    group = {"scenario": "s", "backend": "b", "accuracy_label": "a", "cases": [case], "convergence": [],
             "resolution_setting": None, "cheapest": None}
    text = "\n".join(sweep._group_markdown(group))
    assert "<script>" not in text and "&lt;script&gt;" in text and "<b>" not in text
