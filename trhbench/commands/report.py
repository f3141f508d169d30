"""`bench report DIR`: the Markdown comparison table of a run, printed and written to DIR/report.md."""
from __future__ import annotations

import sys
from pathlib import Path

from trhbench import plots, results
from trhbench.report import markdown


def add_parser(sub) -> None:
    p = sub.add_parser("report", help="comparison tables of a run directory")
    p.add_argument("dir", metavar="DIR")
    p.add_argument("--publish", nargs="?", const="results", metavar="OUT",
                   help="also publish tables, plots, data, manifest, HTML report and viewer into OUT "
                        "(default results/) and embed the summary in README.md")


def main(args) -> int:
    try:
        doc = results.read(args.dir)
    except (OSError, ValueError) as exc:
        print(f"{args.dir}: cannot read results: {exc}", file=sys.stderr)
        return 2
    text = markdown(doc)
    out = Path(args.dir) / "report.md"
    results.atomic_write(out, text + "\n")
    written = plots.write_all(doc, Path(args.dir))
    print(text)
    print(f"\nwrote {out} and {len(written)} plots in {Path(args.dir) / 'plots'}", file=sys.stderr)
    if args.publish:
        files = _publish(doc, Path(args.dir), Path(args.publish))
        print(f"published {len(files)} files into {args.publish}/", file=sys.stderr)
    return 0


def _publish(doc: dict, run_dir: Path, out: Path) -> list[Path]:
    from trhbench import publish

    viewers = []
    try:
        from trhbench import viewer

        # one page (about 5 MB with every backend): the scenario with obstacles shows the most;
        # `bench view DIR --scenario NAME --html FILE` makes the others
        scenarios = plots.scenario_order(doc)
        with_contact = [s for s in scenarios if plots.reference_of(doc, s).get("contact") not in (None, "none")]
        scenario = (with_contact or scenarios)[0]
        for old in out.glob("viewer_*.html"):
            old.unlink()
        path = out / f"viewer_{plots.file_stem(scenario)}.html"
        results.atomic_write(path, viewer.static_html(doc, scenario))
        viewers.append(path)
    except ImportError as exc:  # meshcat missing: the tables and plots are still published
        print(f"no viewer pages: {exc}", file=sys.stderr)
    readme = _checkout_readme()
    if readme is None or out.resolve() != readme.parent / "results":
        readme = None  # only the checkout's own results/ is summarised in its README
    return publish.publish(doc, run_dir, out, readme) + viewers


def _checkout_readme() -> Path | None:
    """README.md of the trhbench checkout this code runs from; None for an installed wheel."""
    root = Path(__file__).resolve().parents[2]
    if (root / "pyproject.toml").is_file() and (root / "trhbench" / "cli.py").is_file():
        return root / "README.md"
    return None
