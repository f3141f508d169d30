import json
import subprocess
import sys


def bench(*args):
    return subprocess.run([sys.executable, "-m", "trhbench.cli", *args], capture_output=True, text=True)


def test_export_writes_each_format(tmp_path):
    for fmt, name in (("abaqus", "a.inp"), ("calculix", "c.inp"), ("sofa", "scene.py")):
        proc = bench("export", "grasp_cube", "--format", fmt, "--out", str(tmp_path / name))
        assert proc.returncode == 0, proc.stderr
        assert (tmp_path / name).stat().st_size > 0
    assert "*CONTACT PAIR" in (tmp_path / "c.inp").read_text().upper()


def test_import_adds_a_scored_external_row(tmp_path):
    csv = tmp_path / "ext.csv"
    csv.write_text("pressure_pa,tip_angle_deg,contact_force_n\n20000,60,\n40000,100.0,0.25\n")
    proc = bench("import", str(csv), "--tool", "sofa", "--scenario", "grasp_cube", "--into", str(tmp_path / "run"))
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((tmp_path / "run" / "results.json").read_text())
    rec = doc["records"][0]
    assert rec["backend"] == "external:sofa" and rec["settings"]["sha256"]
    ref = doc["references"][f"grasp_cube-v1@{rec['spec_hash']}"]  # one reference per (id, spec_hash)
    assert rec["metrics"]["tip_angle_error_pct"] == 100 * (100.0 - ref["tip_angle_deg"]) / ref["tip_angle_deg"]
    assert rec["metrics"]["contact_force_ref_n"] == ref["contact_force_n"]


def test_import_of_a_bad_csv_is_a_clean_error(tmp_path):
    csv = tmp_path / "bad.csv"
    csv.write_text("pressure,angle\n1,2\n")
    proc = bench("import", str(csv), "--tool", "other", "--scenario", "grasp_cube", "--into", str(tmp_path / "run"))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "bad.csv" in proc.stderr
