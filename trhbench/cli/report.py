"""`bench report DIR`: the Markdown comparison table of a run, printed and written to DIR/report.md."""
from __future__ import annotations

import sys
from pathlib import Path

from trhbench.outputs import plots
from trhbench.run import results
from trhbench.outputs.report import markdown
from trhbench.run import execution


def add_parser(sub) -> None:
    p = sub.add_parser("report", help="comparison tables of a run directory")
    p.add_argument("dir", metavar="DIR")
    p.add_argument("--publish", nargs="?", const="results", metavar="OUT",
                   help="also publish tables, plots, data, manifest, HTML report and viewer into OUT "
                        "(default results/) and embed the summary in README.md; OUT may hold only what "
                        "an earlier publish wrote, unless --force")
    p.add_argument("--force", action="store_true",
                   help="with --publish: replace files in OUT that no publish wrote (nothing else is touched)")


def main(args) -> int:
    from trhbench.outputs import publish

    try:
        doc = results.read(args.dir)
    except (OSError, ValueError) as exc:
        print(f"{args.dir}: cannot read results: {exc}", file=sys.stderr)
        return 2
    run_dir, out = Path(args.dir), Path(args.publish) if args.publish else None
    try:
        execution.lock_run_dir(run_dir, "DIR")
        pages = {}
        if out is not None:
            execution.lock_run_dir(out, "--publish")
            pages = _viewer_pages(doc)
            publish.check_target(run_dir, out, publish.planned_files(doc, run_dir, pages), args.force)
    except (execution.RunDirError, publish.PublishError) as exc:
        print(str(exc), file=sys.stderr)
        return 2
    notes: list[str] = []
    written = plots.write_all(doc, run_dir, notes)  # first, so that report.md says which plots are missing
    text = markdown(doc, notes)
    results.atomic_write(run_dir / "report.md", text + "\n")
    print(text)
    print(f"\nwrote {run_dir / 'report.md'} and {len(written)} plots in {run_dir / 'plots'}", file=sys.stderr)
    if out is not None:
        files = publish.publish(doc, run_dir, out, _readme_for(out), pages, force=args.force)
        print(f"published {len(files)} files into {args.publish}/", file=sys.stderr)
    return 0


def _viewer_pages(doc: dict) -> dict[str, str]:
    """The viewer page to publish, name -> HTML ({} without meshcat)."""
    try:
        from trhbench.outputs import viewer

        # one page (about 5 MB with every backend): the scenario with obstacles shows the most;
        # `bench view DIR --scenario NAME --html FILE` makes the others
        scenarios = plots.scenario_order(doc)
        with_contact = [s for s in scenarios if plots.reference_of(doc, s).get("contact") not in (None, "none")]
        scenario = (with_contact or scenarios)[0]
        return {f"viewer_{plots.file_stem(scenario)}.html": viewer.static_html(doc, scenario)}
    except ImportError as exc:  # meshcat missing: the tables and plots are still published
        print(f"no viewer pages: {exc}", file=sys.stderr)
        return {}


def _readme_for(out: Path) -> Path | None:
    """The checkout's README.md when publishing into its own results/ (the only one it summarises)."""
    readme = _checkout_readme()
    return readme if readme is not None and out.resolve() == readme.parent / "results" else None


def _checkout_readme() -> Path | None:
    """README.md of the trhbench checkout this code runs from; None for an installed wheel."""
    root = Path(__file__).resolve().parents[2]
    if (root / "pyproject.toml").is_file() and (root / "trhbench" / "cli.py").is_file():
        return root / "README.md"
    return None
