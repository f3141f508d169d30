"""Issue 21: runs never lose or corrupt data, and every bad input is exit 2 with one line.

Each test reproduces one observation of the issue (named in its docstring) and checks the fix.
"""
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from helpers import TINY, one_line, pythonpath, started_with_a_record
from trhbench import cli, spec
from trhbench.outputs import compare, plots
from trhbench.run import results

ENV = dict(os.environ, PYTHONPATH=pythonpath(__file__),
           TRHBENCH_BACKENDS="hang=fake_backends:Hang,straight=fake_backends:Straight")


def bench(*args, timeout=180):
    return subprocess.run([sys.executable, "-m", "trhbench.cli", *args], capture_output=True, text=True,
                          env=ENV, timeout=timeout)


@pytest.fixture(scope="module")
def done(tiny, tmp_path_factory):
    """A finished run: tiny x analytic and lagrangian (--backend analytic given twice)."""
    out = tmp_path_factory.mktemp("done") / "run"
    assert cli.main(["run", "--scenario", tiny, "--backend", "analytic", "--backend", "lagrangian",
                     "--backend", "analytic", "--timeout", "30", "--out", str(out)]) == 0
    return out


def run_doc(run_dir) -> dict:
    return json.loads((Path(run_dir) / "results.json").read_text(), parse_constant=lambda c: pytest.fail(c))


# --- data loss --------------------------------------------------------------------------------


def test_duplicate_backend_arguments_run_once(done):
    """Duplicate --backend arguments ran duplicate cases."""
    assert [r["backend"] for r in run_doc(done)["records"]] == ["analytic", "lagrangian"]


def test_a_new_run_refuses_a_directory_holding_a_run(done, tiny, capsys):
    """`bench run --out DIR` on a run directory replaced its results.json without a word."""
    before = run_doc(done)["records"]
    assert cli.main(["run", "--scenario", tiny, "--backend", "analytic", "--out", str(done)]) == 2
    assert "--force" in one_line(capsys.readouterr().err)
    assert run_doc(done)["records"] == before


def test_force_replaces_the_run_and_its_stale_report_and_plots(tiny, tmp_path):
    """A stale report.md and plots/ stayed beside the new results.json."""
    out = tmp_path / "run"
    assert cli.main(["run", "--scenario", tiny, "--backend", "analytic", "--backend", "lagrangian", "--out", str(out)]) == 0
    assert cli.main(["report", str(out)]) == 0
    assert (out / "report.md").exists() and (out / "plots").is_dir()
    (out / "notes.txt").write_text("mine")
    assert cli.main(["run", "--scenario", tiny, "--backend", "analytic", "--out", str(out), "--force"]) == 0
    assert not (out / "report.md").exists() and not (out / "plots").exists()
    assert [r["backend"] for r in run_doc(out)["records"]] == ["analytic"]
    assert (out / "notes.txt").read_text() == "mine"  # only the run's own files are replaced


def test_resume_with_fewer_cases_keeps_every_finished_record(tiny, tmp_path, capsys):
    """`--resume DIR` with fewer --backend arguments removed the other records for good."""
    out = tmp_path / "run"
    assert cli.main(["run", "--scenario", tiny, "--backend", "analytic", "--backend", "lagrangian", "--out", str(out)]) == 0
    assert cli.main(["run", "--scenario", tiny, "--backend", "analytic", "--resume", str(out)]) == 0
    assert "1 other finished case(s) there are kept" in capsys.readouterr().err
    doc = run_doc(out)
    assert [r["backend"] for r in doc["records"]] == ["analytic"]
    assert [r["backend"] for r in doc["other_records"]] == ["lagrangian"]
    assert cli.main(["run", "--scenario", tiny, "--backend", "analytic", "--backend", "lagrangian",
                     "--resume", str(out)]) == 0
    assert "resume: 2 of 2 cases already" in capsys.readouterr().err  # the kept record is reused
    assert "other_records" not in run_doc(out)


@pytest.mark.parametrize("gap_s", [0.05, 0.005])
def test_two_sigints_in_quick_succession_leave_a_results_json(tiny, tmp_path, gap_s):
    """Two SIGINTs 50 ms apart left no results.json."""
    out = tmp_path / "run"
    proc = started_with_a_record(["run", "--scenario", tiny, "--backend", "straight", "--backend", "hang",
                                  "--workers", "2", "--timeout", "60"], out, env=ENV)
    proc.send_signal(signal.SIGINT)
    time.sleep(gap_s)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    doc = run_doc(out)
    assert doc["manifest"]["complete"] is False and [r["backend"] for r in doc["records"]] == ["straight"]
    assert not list(out.glob(".results.json.*")), "no temporary file left behind"


def test_report_says_a_run_is_partial(tmp_path, done, capsys):
    """`bench report` on an interrupted run (complete: false) did not say the run is partial."""
    doc = run_doc(done)
    doc["manifest"].update(complete=False, cases_total=5, cases_done=2)
    (tmp_path / "results.json").write_text(json.dumps(doc))
    assert cli.main(["report", str(tmp_path)]) == 0
    assert "Partial run" in capsys.readouterr().out and "Partial run" in (tmp_path / "report.md").read_text()


# --- outputs that could be wrong or unsafe ------------------------------------------------------


def test_ids_read_back_cannot_escape_the_run_directory(tmp_path, done, capsys):
    """A scenario id containing `/..` made `bench report` overwrite a PNG outside the run directory."""
    doc = run_doc(done)
    for r in doc["records"]:
        r["scenario"] = "x/../../../escaped-v1"
    run = tmp_path / "a" / "b" / "run"
    run.mkdir(parents=True)
    (run / "results.json").write_text(json.dumps(doc))
    assert cli.main(["report", str(run)]) == 2
    assert "scenario" in one_line(capsys.readouterr().err)
    assert not list(tmp_path.rglob("*.png"))


@pytest.mark.parametrize("text, field", [("[]", "JSON object"), ("{\"schema_version\": 1, \"records\": [{}]}", "scenario"),
                                         (None, "backend")])
def test_report_on_malformed_results_is_one_line(tmp_path, done, capsys, text, field):
    """`bench report` on a `[]` file or a record without `backend` gave a traceback."""
    if text is None:
        doc = run_doc(done)
        del doc["records"][0]["backend"]
        text = json.dumps(doc)
    (tmp_path / "results.json").write_text(text)
    assert cli.main(["report", str(tmp_path)]) == 2
    assert field in one_line(capsys.readouterr().err)


def test_results_are_strict_json(tmp_path, done):
    """`bench import` wrote NaN and Infinity into results.json (not valid JSON)."""
    doc = run_doc(done)
    doc["records"][0]["metrics"]["tip_angle_deg"] = math.nan
    doc["records"][0]["series"]["tip_angle_deg"][0] = math.inf
    results.write(tmp_path, doc["records"], doc["references"])
    text = (tmp_path / "results.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    record = run_doc(tmp_path)["records"][0]
    assert record["metrics"]["tip_angle_deg"] is None and record["series"]["tip_angle_deg"][0] is None
    assert any("non-finite values written as null" in n and "metrics.tip_angle_deg" in n for n in record["notes"])


def test_one_reference_per_id_and_spec_hash(tmp_path, tiny):
    """Two scenarios with one id (a shipped file and an edited copy) shared a single reference entry."""
    edited = tmp_path / "edited.toml"
    edited.write_text(TINY.replace("20 kPa", "30 kPa"))
    out = tmp_path / "run"
    assert cli.main(["run", "--scenario", tiny, "--scenario", str(edited), "--backend", "analytic", "--out", str(out)]) == 0
    doc = run_doc(out)
    hashes = [spec.load(tiny).spec_hash, spec.load(edited).spec_hash]
    assert sorted(doc["references"]) == sorted(f"tiny-v1@{h}" for h in hashes)
    assert plots.scenario_order(doc) == [f"tiny-v1@{h}" for h in hashes]
    refs = [plots.reference_of(doc, label)["tip_angle_deg"] for label in plots.scenario_order(doc)]
    assert refs[0] < refs[1]  # 20 kPa curls less than 30 kPa: each scored against its own
    assert cli.main(["report", str(out)]) == 0
    assert {p.name for p in (out / "plots").glob("shape_*.png")} == {f"shape_tiny_{h}.png" for h in hashes}


def _doc(*cases):
    return {"records": [{"scenario": s, "spec_hash": h, "backend": b, "status": "ok", "settings": {},
                         "metrics": {"tip_angle_error_pct": 1.0}} for s, h, b in cases]}


def test_compare_keys_cases_by_id_and_spec_hash():
    """`bench compare` compared a case whose physics changed without warning, and never reported new cases."""
    old = _doc(("a-v1", "1" * 16, "analytic"), ("gone-v1", "3" * 16, "analytic"))
    new = _doc(("a-v1", "2" * 16, "analytic"), ("fresh-v1", "4" * 16, "analytic"))
    rows = compare.compare(old, new)
    assert [(r.case, r.metric, r.regressed) for r in rows] == [
        ("a-v1 x analytic", "spec_hash", False), ("gone-v1 x analytic", "status", True),
        ("fresh-v1 x analytic", "status", False)]
    assert rows[2].new == "added (ok)"
    assert "physics changed" in compare.physics_changes(rows)[0]


def test_compare_cli_warns_on_physics_changes(tmp_path, done):
    doc = run_doc(done)
    doc["records"][0]["spec_hash"] = "f" * 16
    (tmp_path / "results.json").write_text(json.dumps(doc))
    proc = bench("compare", str(done), str(tmp_path))
    assert "the physics changed" in proc.stderr and "spec_hash" in proc.stdout


# --- importer --------------------------------------------------------------------------------


IMPORT_BAD = {
    "nan angle": ("pressure_pa,tip_angle_deg,contact_force_n\n20000,nan,\n", "finite"),
    "inf angle": ("pressure_pa,tip_angle_deg,contact_force_n\n20000,inf,\n", "finite"),
    "decreasing times": ("t_s,pressure_pa,tip_angle_deg,contact_force_n\n0.1,10000,5,\n0.05,20000,9,\n", "increase"),
    "negative force": ("pressure_pa,tip_angle_deg,contact_force_n\n20000,5,-1\n", ">= 0"),
}


@pytest.mark.parametrize("name", list(IMPORT_BAD))
def test_import_range_checks(tmp_path, tiny, capsys, name):
    """`bench import` accepted NaN/inf angles, decreasing times and negative forces."""
    text, words = IMPORT_BAD[name]
    (tmp_path / "x.csv").write_text(text)
    assert cli.main(["import", str(tmp_path / "x.csv"), "--tool", "other", "--scenario", tiny,
                     "--into", str(tmp_path / "run")]) == 2
    assert words in one_line(capsys.readouterr().err)
    assert not (tmp_path / "run" / "results.json").exists()


def test_import_of_a_non_utf8_csv_is_one_line(tmp_path, tiny, capsys):
    """A non-UTF-8 CSV gave a traceback."""
    (tmp_path / "x.csv").write_bytes("pressure_pa,tip_angle_deg,contact_force_n\n20000,5,\n# \xe9t\xe9\n".encode("latin-1"))
    assert cli.main(["import", str(tmp_path / "x.csv"), "--tool", "other", "--scenario", tiny,
                     "--into", str(tmp_path / "run")]) == 2
    assert "UTF-8" in one_line(capsys.readouterr().err)


# --- export, view and the command line ---------------------------------------------------------


def test_export_refuses_to_overwrite_without_force(tmp_path, tiny, capsys):
    """`bench export --out` overwrote an existing file (SOFA: also its sibling mesh files)."""
    deck = tmp_path / "finger.inp"
    deck.write_text("mine")
    assert cli.main(["export", tiny, "--out", str(deck)]) == 2
    assert "--force" in one_line(capsys.readouterr().err) and deck.read_text() == "mine"
    assert cli.main(["export", tiny, "--out", str(deck), "--force"]) == 0 and deck.read_text() != "mine"
    capsys.readouterr()
    mesh = tmp_path / "scene_finger.vtk"
    mesh.write_text("mine")
    assert cli.main(["export", tiny, "--format", "sofa", "--out", str(tmp_path / "scene.py")]) == 2
    assert "scene_finger.vtk" in one_line(capsys.readouterr().err) and mesh.read_text() == "mine"


def test_export_to_a_directory_is_one_line(tmp_path, tiny, capsys):
    """`export --out` to a directory gave a traceback."""
    assert cli.main(["export", tiny, "--out", str(tmp_path)]) == 2
    assert "directory" in one_line(capsys.readouterr().err)


def test_view_port_is_validated(done, capsys):
    """`bench view --port 99999` printed that port but listened on another."""
    for port in ("99999", "0", "-1"):
        assert cli.main(["view", str(done), "--port", port]) == 2
        assert "1-65535" in one_line(capsys.readouterr().err)


@pytest.mark.parametrize("value", ["0", "-5", "nan", "inf"])
def test_timeout_must_be_finite_and_positive(tiny, tmp_path, capsys, value):
    """`--timeout 0`, `-5`, `nan` or `inf` were accepted."""
    assert cli.main(["run", "--scenario", tiny, "--backend", "analytic", "--timeout", value,
                     "--out", str(tmp_path / "run")]) == 2
    assert "--timeout" in one_line(capsys.readouterr().err)
    assert not (tmp_path / "run").exists()


def test_out_at_an_existing_file_is_one_line(tiny, tmp_path, capsys):
    """`--out` pointing at an existing file gave FileExistsError."""
    (tmp_path / "file").write_text("x")
    assert cli.main(["run", "--scenario", tiny, "--backend", "analytic", "--out", str(tmp_path / "file")]) == 2
    assert "not a directory" in one_line(capsys.readouterr().err)


def test_out_in_a_read_only_directory_is_one_line(tiny, tmp_path, capsys):
    """`--out` at a read-only directory gave an OSError traceback."""
    if os.geteuid() == 0:
        target = Path("/proc/trhbench-run")  # unwritable even for root
    else:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        target = ro / "run"
    assert cli.main(["run", "--scenario", tiny, "--backend", "analytic", "--out", str(target)]) == 2
    assert "cannot write" in one_line(capsys.readouterr().err)


def test_deeply_nested_toml_is_one_line(tmp_path, capsys):
    """Deeply nested TOML gave a RecursionError traceback."""
    path = tmp_path / "deep.toml"
    path.write_text(TINY + "x = " + "[" * 50_000 + "]" * 50_000 + "\n")
    assert cli.main(["run", "--scenario", str(path), "--backend", "analytic", "--out", str(tmp_path / "run")]) == 2
    assert "nested too deeply" in one_line(capsys.readouterr().err)


@pytest.mark.parametrize("body, words", [("grid = 3\n", "grid = 3"), ("[grid]\nanalytic = 3\n", "grid.analytic"),
                                         ("[grid.analytic]\npoints = 5\n", "grid.analytic.points"),
                                         ("timeout = 0\n[grid.analytic]\npoints = [5, 9]\n", "timeout")])
def test_malformed_sweep_file_is_one_line(tmp_path, tiny, capsys, body, words):
    """A sweep file with `grid = 3` gave a TypeError traceback."""
    path = tmp_path / "sweep.toml"
    path.write_text(f'scenarios = ["{tiny}"]\n' + body)
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "run")]) == 2
    assert words in one_line(capsys.readouterr().err)


# --- overflow-sized physics --------------------------------------------------------------------


@pytest.mark.parametrize("table, field", [
    ("[finger]\nlength = 1e308\n", "finger.length"), ("[finger]\nlength = \"1e120 m\"\n", "finger.length"),
    ("[finger]\nthickness = \"1e-120 m\"\n", "finger.thickness"),
    ("[environment]\ngravity = [0, 0, -1e300]\n", "environment.gravity"),
])
def test_overflow_sized_inputs_are_rejected_at_validation(tmp_path, capsys, table, field):
    """`length = 1e308` (or "1e120 m"), `thickness = "1e-120 m"` passed validation, then overflowed in model.py."""
    path = tmp_path / "big.toml"
    path.write_text(TINY.replace("[actuator]", table + "[actuator]"))
    assert cli.main(["run", "--scenario", str(path), "--backend", "analytic", "--out", str(tmp_path / "run")]) == 2
    line = one_line(capsys.readouterr().err)
    assert line.startswith(str(path)) and field in line and "within" in line or "size <=" in line


def test_a_schedule_of_400000_knots_is_rejected_at_validation(tmp_path, capsys):
    """A pressure schedule of 400 000 knots was silent after 60 s, with no run directory."""
    n = 400_000
    times = ", ".join(f"{i * 1e-6:.6f}" for i in range(n))
    path = tmp_path / "knots.toml"
    path.write_text(TINY.replace('pressure = "20 kPa"', f"pressure = {{times = [{times}], values = [{', '.join(['1000'] * n)}]}}"))
    started = time.monotonic()
    assert cli.main(["run", "--scenario", str(path), "--backend", "analytic", "--out", str(tmp_path / "run")]) == 2
    line = one_line(capsys.readouterr().err)
    assert "actuator.pressure" in line and "at most 10000 knots" in line and len(line) < 400
    assert time.monotonic() - started < 30


# --- far-away obstacles ------------------------------------------------------------------------


FAR = TINY + "[[obstacles]]\nsize = [0.02, 0.02, 0.02]\nposition = [1e6, 0, 0]\n"


def test_far_obstacles_are_framed_out_of_plots_and_viewer(tmp_path):
    """An obstacle 10^6 m away gave a blank viewer page and a collapsed shape plot."""
    from trhbench.outputs import viewer

    path = tmp_path / "far.toml"
    path.write_text(FAR)
    scenario = spec.load(path)
    assert plots.framed_box(scenario.obstacles[0].size, scenario.obstacles[0].position, 0.1) is None
    record = {"scenario": scenario.id, "spec_hash": scenario.spec_hash, "spec_source": str(path), "backend": "analytic",
              "status": "ok", "metrics": {}, "shape": {"x_m": [0, 0.05, 0.1], "z_m": [0, -0.01, -0.03]},
              "frames": {"t_s": [0.1], "x_m": [[0, 0.05, 0.1]], "z_m": [[0, -0.01, -0.03]]}}
    fig = plots.shape_figure(scenario.id, [record], {}, {"analytic": "#000000"}, scenario)
    ax = fig.axes[0]
    assert max(abs(v) for v in (*ax.get_xlim(), *ax.get_ylim())) < 1e3  # mm: the finger fills the frame
    assert any("not drawn" in t.get_text() for t in ax.texts)
    geo = viewer.geometry([record])
    assert geo.obstacles == () and geo.far == 1
    lanes = viewer.make_lanes([record], geo)
    assert lanes[0].y_m == 0.0 and viewer._lane_pitch(geo) < 1.0
    _, corners = viewer._bounds(lanes, geo, None)
    assert float(abs(corners).max()) < 1.0


def test_a_floor_a_million_metres_wide_is_cut_to_the_frame():
    size, pos = plots.framed_box((2e6, 2e6, 0.01), (0, 0, -0.1), 0.1)
    assert max(size) <= 2 * (plots.FRAME_LENGTHS + 1) * 0.1 and abs(pos[2] + 0.1) < 1e-12


def test_backend_colours_never_repeat():
    """Colours are derived from the registry order: a 13th backend needs no edit in plots.py."""
    names = [f"b{i}" for i in range(40)]
    colours = plots.palette(names)
    assert len(set(colours.values())) == len(names)
    assert all(len(c) == 7 and c.startswith("#") for c in colours.values())
