import json
import os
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
    # the run took every core by default, and the page says its timings include their contention
    assert doc["manifest"]["workers"] == len(os.sched_getaffinity(0))
    assert ("cases ran at a time" in page) == (doc["manifest"]["workers"] > 1)
    assert ("cases ran at a time" in (out / "README.md").read_text()) == (doc["manifest"]["workers"] > 1)


def test_markdown_blocks_become_tables_and_paragraphs():
    """The summary is two captioned tables: each caption a paragraph, each table its own header
    row, and no |---| separator left as text (the page once rendered the second table's header as
    a body row of the first)."""
    text = "**Rest state** (static)\n\n| a | b |\n|---|---|\n| 1 | &lt;x&gt; |\n\n**Motion**\n\n| c |\n|---|\n| 2 |"
    page = publish.markdown_html(text)
    assert page.count("<table>") == 2 and page.count("<th>") == 3 and "---" not in page
    assert "<p><strong>Rest state</strong> (static)</p>" in page and "<p><strong>Motion</strong></p>" in page
    assert "<td>&lt;x&gt;</td>" in page  # escaped once, as the Markdown cell was


def _browser():
    import shutil

    return next((shutil.which(b) for b in ("chromium", "chromium-browser", "google-chrome") if shutil.which(b)), None)


def test_the_published_page_renders_in_a_browser_with_each_scenario_led_by_its_plot(tmp_path):
    """index.html as a headless browser parses it: the summary's two captions and tables, every
    scenario's heading followed first by its shape plot, then its table."""
    import pytest

    browser = _browser()
    if browser is None:
        pytest.skip("no headless browser (scripts/system-deps.sh installs Debian chromium)")
    run = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "trhbench.cli", "run", "--backend", "analytic", "--scenario", "grasp_cube",
                           "--scenario", "fold_inflation", "--out", str(run)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert subprocess.run([sys.executable, "-m", "trhbench.cli", "report", str(run)], capture_output=True).returncode == 0
    out = tmp_path / "results"
    publish.publish(results.read(run), run, out)
    dom = subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", "--dump-dom",
                          (out / "index.html").as_uri()], capture_output=True, text=True, timeout=60).stdout
    summary = dom.split("<h2>Summary</h2>", 1)[1].split("<h2", 1)[0]
    assert "<strong>Rest state</strong>" in summary and "<strong>Motion</strong>" in summary
    assert summary.count("<table>") == 2 and "|---|" not in dom
    for name in ("fold_inflation", "grasp_cube"):
        section = dom.split(f"<h2 id=\"{name}\">", 1)[1].split("<h2", 1)[0]
        assert section.index(f"alt=\"shape_{name}\"") < section.index("<table>"), name
