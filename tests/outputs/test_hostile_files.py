"""Issue 32: `report`, `view` and `compare` take any file the reader accepts; the reader rejects what
the writer could not have written; publishing never overwrites what it did not write.

Each test reproduces one observation of the issue (named in its docstring) and checks the fix.
"""
import copy
import json
import os
from pathlib import Path

import pytest

from trhbench import cli
from trhbench.outputs import publish
from trhbench.run import results
from helpers import TINY

CUBE = TINY.replace("tiny-v1", "cube-v1") + ('[[obstacles]]\nsize = [0.02, 0.04, 0.02]\n'
                                             'position = [0.05, 0, -0.03]\n')


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A finished run: a free and a contact scenario on analytic and lagrangian (unsupported on contact)."""
    folder = tmp_path_factory.mktemp("hostile")
    (folder / "tiny.toml").write_text(TINY)
    (folder / "cube.toml").write_text(CUBE)
    out = folder / "run"
    assert cli.main(["run", "--scenario", str(folder / "tiny.toml"), "--scenario", str(folder / "cube.toml"),
                     "--backend", "analytic", "--backend", "lagrangian", "--out", str(out)]) == 0
    return out


def doc_of(run_dir) -> dict:
    return json.loads((Path(run_dir) / "results.json").read_text())


def written(tmp_path, doc, text=None) -> Path:
    folder = tmp_path / f"d{len(list(tmp_path.iterdir()))}"
    folder.mkdir()
    (folder / "results.json").write_text(text if text is not None else json.dumps(doc))
    return folder


def ok_record(doc) -> dict:
    return next(r for r in doc["records"] if r["status"] == "ok")


def first_ref(doc) -> dict:
    return next(iter(doc["references"].values()))


# Values the writer may write (finite numbers, nulls) that no plot can show as they are.
RECORD_MUTATIONS = {
    "wall_s 1e308": lambda r: r["metrics"].update(wall_s=1e308, realtime_factor=1e-308),
    "realtime_factor 1e308": lambda r: r["metrics"].update(realtime_factor=1e308),
    "error 1e308": lambda r: r["metrics"].update(tip_angle_error_pct=1e308, traj_rms_error_pct=-1e308),
    "nulls in a series": lambda r: r["series"].update(tip_angle_deg=[None] * len(r["series"]["t_s"])),
    "huge series": lambda r: r["series"].update(t_s=[1e308] * len(r["series"]["t_s"])),
    "huge shape": lambda r: r["shape"].update(x_m=[1e308] * len(r["shape"]["x_m"])),
    "nulls in a shape": lambda r: r["shape"].update(z_m=[None] * len(r["shape"]["z_m"])),
    "huge frames": lambda r: r["frames"].update(x_m=[[1e308] * len(f) for f in r["frames"]["x_m"]]),
    "a string extra metric": lambda r: r["metrics"].update(particles="many"),
    "failed without a message": lambda r: r.update(status="failed", message=""),
}
REFERENCE_MUTATIONS = {
    "null reference tip angle": lambda ref: ref.update(tip_angle_deg=None, contact_force_n=None),
    "huge reference": lambda ref: ref.update(tip_angle_deg=1e308, contact_force_n=1e308),
    "no dynamic reference": lambda ref: ref.update(dynamic=None),
    "huge dynamic reference": lambda ref: (ref.get("dynamic") or {}).update(
        tip_angle_deg=[1e308] * len((ref.get("dynamic") or {}).get("t_s", []))),
    "no reference at all": lambda ref: ref.clear(),
}


def hostile_records(doc) -> dict:
    """doc with one more copy of each ok record per record mutation (backend `mutN`), each mutated."""
    for i, (name, mutate) in enumerate(RECORD_MUTATIONS.items()):
        for r in [r for r in doc["records"] if r["status"] == "ok" and r["backend"] == "analytic"]:
            copy_ = copy.deepcopy(r)
            copy_["backend"] = f"mut{i}"
            mutate(copy_)
            doc["records"].append(copy_)
    return doc


# each group's mutations go to the references of the two scenarios, in turn
REFERENCE_GROUPS = [["null reference tip angle", "huge reference"], ["no dynamic reference", "huge dynamic reference"],
                    ["no reference at all", "null reference tip angle"], ["huge reference", "no reference at all"]]


@pytest.mark.parametrize("group", ["records", *range(len(REFERENCE_GROUPS))])
def test_report_view_and_compare_take_any_readable_file(run, tmp_path, capsys, group):
    """wall_s of 1e308 or inf ("Axis limits cannot be NaN or Inf"), a null reference tip angle (which
    the harness writes for a NaN reference) and the like crashed `report`, `view` and `compare`."""
    doc = doc_of(run)
    if group == "records":
        hostile_records(doc)
    else:
        for ref, name in zip(doc["references"].values(), REFERENCE_GROUPS[group]):
            REFERENCE_MUTATIONS[name](ref)
    folder = written(tmp_path, doc)
    results.read(folder)  # the reader accepts it
    assert cli.main(["report", str(folder)]) == 0
    assert "## Notes" not in (folder / "report.md").read_text()  # every plot drawn, the odd values as gaps
    assert cli.main(["view", str(folder), "--html", str(folder / "view.html")]) == 0
    assert cli.main(["compare", str(run), str(folder)]) in (0, 1)
    assert cli.main(["compare", str(folder), str(run)]) in (0, 1)
    assert "Traceback" not in capsys.readouterr().err


def test_an_overflowing_number_reads_as_null(run, tmp_path, capsys):
    """A wall_s of 1e400 (inf once read) crashed the plots."""
    doc = doc_of(run)
    ok_record(doc)["metrics"]["wall_s"] = 12345.678
    folder = written(tmp_path, None, json.dumps(doc).replace("12345.678", "1e400"))
    assert results.read(folder)["records"][[r["status"] for r in doc["records"]].index("ok")]["metrics"]["wall_s"] is None
    assert cli.main(["report", str(folder)]) == 0


def test_a_figure_that_cannot_be_drawn_is_a_note_in_the_report(run, tmp_path, monkeypatch, capsys):
    """report.md was written before the plots crashed, and said nothing of them."""
    from trhbench.outputs import plots

    def broken(*args, **kwargs):
        raise ValueError("Axis limits cannot be NaN or Inf")

    monkeypatch.setattr(plots, "error_rtf_figure", broken)
    folder = written(tmp_path, doc_of(run))
    assert cli.main(["report", str(folder)]) == 0
    text = (folder / "report.md").read_text()
    assert "## Notes" in text and "error_vs_rtf.png not drawn: ValueError: Axis limits" in text
    assert (folder / "plots" / "shape_tiny.png").exists()


REJECTED = {
    "metric as a list": (lambda d: ok_record(d)["metrics"].update(tip_angle_deg=[1, 2]), ".metrics.tip_angle_deg"),
    "message as an int": (lambda d: d["records"][0].update(message=3), ".message"),
    "shape as a string": (lambda d: ok_record(d).update(shape="round"), ".shape"),
    "reference without x_m": (lambda d: [r["shape"].pop("x_m") for r in d["references"].values() if r.get("shape")],
                              ".shape.x_m: missing"),
    "series of strings": (lambda d: ok_record(d)["series"].update(t_s=["a"]), ".series.t_s"),
    "frames ragged": (lambda d: ok_record(d)["frames"]["x_m"].pop(), ".frames"),
    "notes of numbers": (lambda d: d["records"][0].update(notes=[1]), ".notes"),
    "text metric as a number": (lambda d: ok_record(d)["metrics"].update(not_settled=3), ".metrics.not_settled"),
    "dynamic of one list": (lambda d: [r["dynamic"].update(t_s=[0.0]) for r in d["references"].values()
                                       if "t_s" in (r.get("dynamic") or {})], ".dynamic"),
}


@pytest.mark.parametrize("name", list(REJECTED))
def test_the_reader_rejects_what_the_writer_could_not_have_written(run, tmp_path, capsys, name):
    """A metric given as a list, `message` as an int, `shape` as a string or a reference without
    `x_m` passed validation and crashed the outputs."""
    mutate, field = REJECTED[name]
    doc = doc_of(run)
    mutate(doc)
    folder = written(tmp_path, doc)
    for args in (["report", str(folder)], ["view", str(folder), "--html", str(tmp_path / "v.html")],
                 ["compare", str(run), str(folder)]):
        assert cli.main(args) == 2
        err = capsys.readouterr().err
        assert field in err and "results.json" in err and "Traceback" not in err, err
        assert len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("kind", ["fifo", "device", "large"])
def test_results_are_read_only_from_a_regular_file_of_bounded_size(tmp_path, capsys, monkeypatch, kind):
    """Under `ulimit -v` a /dev/zero results.json gave a MemoryError traceback; a FIFO hung forever."""
    folder = tmp_path / "run"
    folder.mkdir()
    target = folder / "results.json"
    if kind == "fifo":
        os.mkfifo(target)
    elif kind == "device":
        target.symlink_to("/dev/zero")
    else:
        monkeypatch.setattr(results, "MAX_RESULTS_BYTES", 1000)
        target.write_text(" " * 2000)
    assert cli.main(["report", str(folder)]) == 2
    err = capsys.readouterr().err
    assert str(target) in err and ("not a regular file" in err or "larger than" in err), err


# --- publishing ------------------------------------------------------------------------------


@pytest.fixture
def quick_report(run, monkeypatch):
    """`bench report` without drawing plots or the viewer again (the run's plots are drawn once)."""
    from trhbench.cli import report
    from trhbench.outputs import plots

    if not (run / "plots").is_dir():
        assert cli.main(["report", str(run)]) == 0
    monkeypatch.setattr(plots, "write_all", lambda doc, run_dir, notes=None: [])
    monkeypatch.setattr(report, "_viewer_pages", lambda doc: {"viewer_cube.html": "<html></html>"})


def test_publishing_into_another_run_is_refused(run, tmp_path, capsys, quick_report):
    """`bench report B --publish A` returned 0 and replaced A/results.json (14 records -> 3), left
    A/results.csv stale, replaced a user's README.md, deleted a user's plot and a viewer page."""
    target = tmp_path / "other"
    assert cli.main(["run", "--scenario", str(run.parent / "tiny.toml"), "--backend", "analytic", "--out",
                     str(target)]) == 0
    (target / "plots").mkdir()
    (target / "plots" / "shape_tiny.png").write_bytes(b"its own report's")
    (target / "README.md").write_text("my notes")
    (target / "plots" / "mine.png").write_bytes(b"png")
    (target / "viewer_mine.html").write_text("<html>")
    before = {p: p.read_bytes() for p in target.rglob("*") if p.is_file() and p.name != ".trhbench.lock"}
    assert cli.main(["report", str(run), "--publish", str(target)]) == 2
    err = capsys.readouterr().err
    assert "holds files that no publish wrote" in err and "--force" in err
    assert {p: p.read_bytes() for p in before} == before
    assert cli.main(["report", str(run), "--publish", str(target), "--force"]) == 0
    assert (target / "plots" / "mine.png").read_bytes() == b"png" and (target / "viewer_mine.html").exists()
    assert (target / "results.csv").read_text() == (run / "results.csv").read_text()


def test_publishing_a_run_into_itself_is_refused(run, tmp_path, capsys, quick_report):
    """`bench report X --publish X` deleted X/plots, then crashed with FileNotFoundError."""
    folder = written(tmp_path, doc_of(run))
    assert cli.main(["report", str(folder), "--publish", str(folder)]) == 2
    assert "is the run directory itself" in capsys.readouterr().err
    assert not (folder / "plots").exists() and not (folder / "report.md").exists()


def test_republishing_replaces_only_its_own_files(run, tmp_path, capsys, quick_report):
    out = tmp_path / "pub"
    assert cli.main(["report", str(run), "--publish", str(out)]) == 0
    listed = json.loads((out / publish.LISTING).read_text())["files"]
    assert "results.json" in listed and any(f.startswith("plots/") for f in listed)
    (out / "plots" / "validation_x.png").write_bytes(b"theirs")
    (out / "validation.md").write_text("theirs")
    (out / "plots" / "shape_gone.png").write_bytes(b"old")  # as if an earlier publish had a scenario more
    (out / publish.LISTING).write_text(json.dumps({"files": listed + ["plots/shape_gone.png"]}))
    assert cli.main(["report", str(run), "--publish", str(out)]) == 0
    assert (out / "plots" / "validation_x.png").read_bytes() == b"theirs" and (out / "validation.md").exists()
    assert not (out / "plots" / "shape_gone.png").exists()


def test_an_earlier_publish_without_a_listing_is_recognised(run, tmp_path, quick_report):
    """results/ of the checkout was published before listings existed: it stays publishable."""
    out = tmp_path / "pub"
    assert cli.main(["report", str(run), "--publish", str(out)]) == 0
    (out / publish.LISTING).unlink()
    (out / "results.csv").unlink()  # publishes before listings wrote no CSV
    assert cli.main(["report", str(run), "--publish", str(out)]) == 0


def test_published_json_is_strict_and_tables_escape_html(run, tmp_path):
    """Publishing wrote `Infinity` into results.json and manifest.json; the .md tables carried raw
    `<script>` from messages and settings (index.html was escaped)."""
    doc = doc_of(run)
    doc["manifest"]["cpu_count"] = float("inf")
    doc["records"][0].update(status="failed", message="<script>alert(1)</script>")
    doc["records"][0]["settings"]["note"] = "<b>bold</b>"
    out = tmp_path / "pub"
    publish.publish(doc, run, out)
    for name in ("results.json", "manifest.json"):
        json.loads((out / name).read_text(), parse_constant=lambda c: pytest.fail(f"{name}: {c}"))
    tables = "".join(p.read_text() for p in out.glob("*.md"))
    assert "<script>" not in tables and "&lt;script&gt;" in tables and "<b>" not in tables
    page = (out / "index.html").read_text()
    assert "<script>alert" not in page and "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert "&amp;lt;" not in page  # escaped once, not twice
