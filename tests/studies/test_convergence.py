"""Convergence studies: the one observed-order formula, the tables built from records, the one doc
splice, the bare-step timing and a declared study run end to end on the analytic backend."""
from pathlib import Path

import pytest

from trhbench.studies import convergence, sweep
from trhbench.studies.convergence import Context, Table

SHORT = 'id = "short-v1"\n[actuator]\npressure = "30 kPa"\n[simulation]\nduration = "0.1 s"\noutput_interval = "0.05 s"\n'


def record(n, dt, error_pct, angle=90.0, status="ok", force=None):
    """A synthetic record of a chain backend: n_links a count, dt a step."""
    return {"scenario": "s-v1", "spec_hash": "h", "backend": "pymunk", "status": status, "message": "boom",
            "quick": False, "settings": {"n_links": n, "dt": dt, "iterations": 10},
            "metrics": {"tip_angle_error_pct": error_pct, "tip_angle_deg": angle, "tip_angle_ref_deg": 90.0,
                        "contact_force_n": force, "wall_s": 0.5, "steps": 1000, "realtime_factor": 2.0}}


def test_local_and_fitted_orders_recover_known_powers():
    n = [5, 10, 20, 40]
    assert sweep.local_orders(n, [3.0 * v**-2.0 for v in n]) == pytest.approx([2.0, 2.0, 2.0])
    assert sweep.fitted_order(n, [-3.0 * v**-2.0 for v in n]) == pytest.approx(2.0)  # the sign of an error is no matter
    dt = [8e-3, 4e-3, 2e-3]  # a step: finer when smaller, error ~ dt^1
    assert sweep.local_orders(dt, [0.5 * v for v in dt], larger_finer=False) == pytest.approx([1.0, 1.0])
    assert sweep.local_orders([5, 10, 20], [1.0, 0.0, None]) == [None, None]
    assert sweep.fitted_order([5, 10], [1.0, 0.0]) is None  # one usable point


def test_a_table_gives_each_lines_orders_and_its_least_squares_fit():
    table = Table("t", ("pymunk",), ("s",), ("n_links", "dt", "tip_angle_error_pct", "order:tip_angle_error_pct"),
                  {"dt": [2e-3, 1e-3], "n_links": [5, 10, 20]}, order="n_links")
    records = [record(n, dt, -40 * n**-2.0 * dt / 1e-3) for dt in (2e-3, 1e-3) for n in (5, 10, 20)]
    text = convergence.markdown(table, records, Context(Path("."), "bench"))
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in text.splitlines() if line[:3].strip("| ").isdigit()]
    assert [r[3] for r in rows] == ["", "2.00", "2.00"] * 2  # each dt its own line, its first row without an order
    assert "order of |tip err [%]| in `n_links`: s-v1 x pymunk (dt=0.002): 2.00; s-v1 x pymunk (dt=0.001): 2.00." in text


def test_self_consistency_against_the_finest_and_failed_rows_say_why():
    table = Table("t", ("pymunk",), ("s",), ("dt", "self:tip_angle", "change:tip_angle_deg"), {"dt": [4e-3, 2e-3, 1e-3]},
                  order="dt")
    records = [record(20, 4e-3, 0, angle=99.0), record(20, 2e-3, 0, status="failed"), record(20, 1e-3, 0, angle=90.0)]
    cells = [[convergence.cell(c, table, records, i) for c in table.columns] for i in range(3)]
    assert cells[0][1] == "10" and cells[2][1] == "(finest)"  # 100 |99 - 90| / 90, against the last ok row
    assert cells[2][2] == "9.09"  # 100 |90 / 99 - 1|, the failed row skipped on the line
    assert "failed: boom" in convergence.markdown(table, records, Context(Path("."), "bench"))


def test_refinement_stops_once_the_change_is_below_the_tolerance(monkeypatch, tmp_path):
    forces = {10: 1.0, 20: 1.1, 40: 1.104, 80: 1.1041}
    ran = []

    def run_cases(cases, **_):
        ran.extend(c.settings["n_links"] for c in cases)
        return [record(c.settings["n_links"], 1e-3, 0.0, force=forces[c.settings["n_links"]]) for c in cases]

    monkeypatch.setattr(convergence.runner, "run_cases", run_cases)
    table = Table("t", ("pymunk",), ("fold_inflation",), ("n_links",), [{"n_links": n} for n in forces],
                  order="n_links", stop=("contact_force_n", 0.5))
    table.run(Context(tmp_path, "bench", verbose=False))
    assert ran == [10, 20, 40]  # 10 % then 0.36 %: converged, 80 not run


def test_splice_replaces_only_the_marked_block_and_appends_a_new_one(tmp_path):
    doc = tmp_path / "doc.md"
    doc.write_text("# Title\n\nSee `<!-- t -->` and `<!-- /t -->` below.\n\n<!-- t -->\n\nold table\n\n<!-- /t -->\n\n"
                   "Hand-written prose.\n")
    convergence.splice(doc, "t", "new table\n")
    convergence.splice(doc, "t", "new table")  # idempotent
    convergence.splice(doc, "u", "another")
    assert doc.read_text() == ("# Title\n\nSee `<!-- t -->` and `<!-- /t -->` below.\n\n<!-- t -->\n\nnew table\n\n"
                               "<!-- /t -->\n\nHand-written prose.\n\n<!-- u -->\n\nanother\n\n<!-- /u -->\n")


def test_the_base_backend_offers_no_bare_step():
    r = convergence.adapter_vs_bare("fold_inflation", "analytic", {"points": 5}, repeats=1)
    assert r["bare"] is None and r["steps"] >= 0


def test_mujoco_bare_step_is_mj_step_from_the_initial_state_with_the_loads_frozen():
    pytest.importorskip("mujoco")
    from trhbench.run.simulate import Session

    with Session("fold_inflation", "mujoco_chain", quick=True) as run:
        run.step_to(0.1, observe=False)
        d, m = run.backend.data, run.backend.model
        held = d.qfrc_applied.copy()
        step = run.backend.bare_step()
        step()
        assert d.time == pytest.approx(m.opt.timestep)  # reset, then one step
        assert (d.qfrc_applied == held).all()
    r = convergence.adapter_vs_bare("fold_inflation", "mujoco_chain", {"n_links": 5}, repeats=1)
    assert r["bare"] > 0 and r["adapter"] > 0 and r["steps"] == 1000


def test_a_declared_study_runs_its_cases_and_writes_its_block(tmp_path, capsys):
    doc = tmp_path / "doc.md"
    doc.write_text("# Doc\n\n<!-- points -->\nstale\n<!-- /points -->\n")
    parts = [Table("points", ("analytic",), (SHORT,), ("points", "tip_angle_error_pct", "tip_angle_ref_deg",
                                                       "steps_per_s"), {"points": [5, 9]}),
             convergence.Block("note", lambda ctx: f"quick={ctx.quick}")]
    assert convergence.main(doc, parts, ["--only", "points"]) == 0
    text = doc.read_text()
    assert "stale" not in text and "| 9 |" in text and "errors as metrics/registry.py defines them" in text
    assert "note" not in text
    assert convergence.main(doc, parts, ["--quick"]) == 0  # printed, the doc untouched
    assert doc.read_text() == text and "quick=True" in capsys.readouterr().out


def test_inline_scenarios_become_files_and_two_with_one_id_are_refused(tmp_path):
    path = convergence.scenario_file(SHORT, tmp_path)
    assert convergence.scenario_file({"id": "short-v1", "actuator": {"pressure": "30 kPa"},
                                      "simulation": {"duration": "0.1 s", "output_interval": "0.05 s"}}, tmp_path) == path
    assert convergence.scenario_file("fold_inflation", tmp_path) == "fold_inflation"
    with pytest.raises(ValueError, match="short-v1"):
        convergence.scenario_file(SHORT.replace("30 kPa", "40 kPa"), tmp_path)
