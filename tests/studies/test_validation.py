"""`bench validate` and its tables (trhbench.studies.families, trhbench.studies.validation), issue 28."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from trhbench import spec
from trhbench.studies import families, validation
from helpers import pythonpath

ENV = dict(os.environ, PYTHONPATH=pythonpath(__file__), TRHBENCH_BACKENDS="crash=fake_backends:Crash")


def bench(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "trhbench.cli", *args], capture_output=True, text=True, env=ENV,
                          timeout=timeout)


@pytest.mark.parametrize("family", list(families.FAMILIES))
def test_every_family_draws_valid_scenarios_the_same_for_any_n(family):
    five, two = families.draw(family, 3, 5), families.draw(family, 3, 2)
    assert [s.spec_hash for s in five[:2]] == [s.spec_hash for s in two]
    assert len({s.spec_hash for s in five}) == 5
    again = spec.from_dict(__import__("tomllib").loads(spec.dump_toml(families.draw_data(family, 3, 1)[0])))
    assert again.spec_hash == five[0].spec_hash  # the files bench validate writes are the drawn scenarios


def test_draws_cover_the_documented_ranges():
    values = [families.sample(families.FAMILIES["narrow_support"].ranges, np.random.default_rng([9, i]))
              for i in range(200)]
    for name, (unit, lo, hi) in families.FAMILIES["narrow_support"].ranges.items():
        v = np.array([d[name] for d in values])
        assert lo <= v.min() and v.max() <= hi
        assert v.max() - v.min() > 0.8 * (hi - lo) or "log-uniform" in unit


def _record(scenario, backend, status="ok", **metrics):
    return {"scenario": scenario, "backend": backend, "status": status, "message": "why" if status != "ok" else "",
            "metrics": metrics}


def test_summary_statistics_counts_and_blow_ups(monkeypatch):
    monkeypatch.setattr(validation, "claim", lambda b, f, m: 1.0 if m == "tip_angle_error_pct" else None)
    tips = [0.1, -0.2, 0.3, 0.4, -0.5, 0.6, 0.7, 0.8, 0.9, 12.0]  # the last: twelve times the claim
    recs = [_record(f"free_bending_1_{i}-v1", "x", tip_angle_error_pct=t) for i, t in enumerate(tips)]
    recs += [_record("free_bending_1_10-v1", "x", "unsupported"), _record("free_bending_1_11-v1", "x", "failed"),
             _record("free_bending_1_12-v1", "x", tip_angle_error_pct=None, tip_angle_error_deg=0.01),
             _record("free_bending_1_13-v1", "x", tip_angle_error_pct=None, not_settled="tip ±2 deg"),
             _record("grasp_cube-v1", "x", tip_angle_error_pct=50.0)]  # not a family's: left out
    row = validation.summarise(recs)["free_bending"]["x"]
    st = row["stats"]["tip_angle_error_pct"]
    assert (row["cases"], row["ok"], row["unsupported"], row["failed"], row["not_settled"]) == (14, 12, 1, 1, 1)
    assert st["n"] == 10 and st["median"] == pytest.approx(0.55) and st["max"] == 12.0
    assert st["p90"] == pytest.approx(np.percentile(np.abs(tips), 90))
    assert validation.verdict(row, "tip_angle_error_pct") == "misses"
    assert validation.blow_ups(validation.summarise(recs)) == [
        "free_bending x tip_angle_error_pct: 12 > 10 x 1 (free_bending_1_9-v1)"]


def test_the_tables_keep_the_families_and_the_registrys_order_whatever_order_records_were_merged_in():
    # records merged from several runs: a later run's backend and family first
    recs = [_record("tip_on_face_2_0-v1", "pymunk", tip_angle_error_pct=0.1),
            _record("free_bending_2_0-v1", "calculix", tip_angle_error_pct=0.2),
            _record("free_bending_2_0-v1", "zz_plugin", tip_angle_error_pct=0.2),
            _record("free_bending_2_0-v1", "analytic", tip_angle_error_pct=0.0),
            _record("narrow_support_2_0-v1", "pymunk", tip_angle_error_pct=0.1)]
    summary = validation.summarise(recs)
    assert list(summary) == ["free_bending", "narrow_support", "tip_on_face"]
    assert list(summary["free_bending"]) == ["analytic", "calculix", "zz_plugin"]


def test_bench_validate_writes_tables_scenarios_and_resumes(tmp_path):
    out = tmp_path / "v"
    proc = bench("validate", "--family", "free_bending", "--n", "2", "--backend", "analytic", "--backend", "crash",
                 "--out", str(out), "--timeout", "60")
    assert proc.returncode == 0, proc.stderr
    text = (out / "validation.md").read_text()
    assert "## free_bending" in text and "| analytic | 2 | 2 | 0 | 0 | 0 |" in text
    assert "| crash | 2 | 0 | 0 | 2 |" in text  # a crashing backend is a row, the run goes on
    assert (out / "plots" / "validation_free_bending.png").stat().st_size > 1000
    assert sorted(p.name for p in (out / "scenarios").iterdir()) == ["free_bending_1_0.toml", "free_bending_1_1.toml"]
    spec.load(out / "scenarios" / "free_bending_1_0.toml")
    again = bench("validate", "--family", "free_bending", "--n", "2", "--backend", "analytic", "--resume", str(out))
    assert again.returncode == 0 and "resume: 2 of 2 cases already" in again.stderr
    refused = bench("validate", "--family", "free_bending", "--n", "2", "--backend", "analytic", "--out", str(out))
    assert refused.returncode == 2 and "--force" in refused.stderr


@pytest.mark.parametrize("args, words", [(["--family", "nope"], "--family nope: expected one of"),
                                         (["--n", "0"], "--n 0: expected at least 1"),
                                         (["--backend", "nope"], "unknown backend nope")])
def test_bad_validate_arguments_are_usage_errors(tmp_path, args, words):
    proc = bench("validate", *args, "--out", str(tmp_path / "v"))
    assert proc.returncode == 2 and words in proc.stderr and "Traceback" not in proc.stderr


def test_a_backend_rerun_at_new_settings_replaces_its_rows():
    from trhbench.cli.validate import latest_records

    def rec(backend, settings):
        return {"scenario": "free_bending_1_0-v1", "backend": backend, "settings": settings}

    doc = {"records": [rec("pymunk", {"n_links": 30})],
           "other_records": [rec("pymunk", {"n_links": 20}), rec("mujoco_rod", {"impratio": 1e4}), rec("mujoco_rod", {})]}
    assert latest_records(doc) == [rec("pymunk", {"n_links": 30}), rec("mujoco_rod", {"impratio": 1e4})]
