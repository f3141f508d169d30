import json
import subprocess
import sys

from trhbench.outputs import publish
from trhbench.run import results


def test_publish_writes_tables_data_html_and_readme_summary(tmp_path):
    run = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "trhbench.cli", "run", "--backend", "analytic", "--backend",
                           "lagrangian", "--scenario", "grasp_cube", "--scenario", "fold_inflation", "--out", str(run)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    doc = results.read(run)
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{publish.README_START}\nPLACEHOLDER-TEXT\n{publish.README_END}\nend\n")
    out = tmp_path / "results"
    publish.publish(doc, run, out, readme)
    for name in ("README.md", "summary.md", "fold_inflation.md", "grasp_cube.md", "manifest.json", "index.html"):
        assert (out / name).stat().st_size > 0, name
    assert json.loads((out / "results.json").read_text())["records"] == doc["records"]
    lag = next(r for r in doc["records"] if r["backend"] == "lagrangian" and r["scenario"].startswith("fold"))
    summary = (out / "summary.md").read_text()
    assert f"{lag['metrics']['tip_angle_error_pct']:+.2f}" in summary and "unsupported" in summary
    text = readme.read_text()
    assert text.startswith("intro\n") and text.endswith("end\n") and "PLACEHOLDER-TEXT" not in text and summary.strip() in text
    page = (out / "index.html").read_text()
    assert "<table>" in page and "http://" not in page and "https://" not in page
