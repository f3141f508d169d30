"""`bench compare OLD NEW`: per case (id, spec_hash, backend) and metric, old, new, ratio; exit 1 on a regression."""
from __future__ import annotations

import math
import sys

from trhbench.outputs import compare
from trhbench.run import results


def _fraction(text: str) -> float:
    """'5%' or 0.05 as a fraction; argparse turns the ValueError into a usage error."""
    text = text.strip()
    value = float(text[:-1]) / 100 if text.endswith("%") else float(text)
    if not math.isfinite(value) or value < 0:
        raise ValueError(text)
    return value


def add_parser(sub) -> None:
    p = sub.add_parser("compare", help="compare two run directories; exit 1 on a regression")
    p.add_argument("old", metavar="OLD")
    p.add_argument("new", metavar="NEW")
    p.add_argument("--threshold", type=_fraction, default=0.05, help="relative change that counts (default 5%%)")
    p.add_argument("--timings", action="store_true", help="also guard wall time, setup time and real-time factor")


def main(args) -> int:
    try:
        old, new = results.read(args.old), results.read(args.new)
    except (OSError, ValueError) as exc:
        print(f"cannot read results: {exc}", file=sys.stderr)
        return 2
    rows = compare.compare(old, new, args.threshold, args.timings)
    print(compare.markdown(rows))
    for line in compare.physics_changes(rows):
        print(line, file=sys.stderr)
    added = sum(r.metric == "status" and str(r.new).startswith("added") for r in rows)
    bad = [r for r in rows if r.regressed]
    tail = f"; {added} case(s) only in {args.new}" if added else ""
    print(f"\n{len(bad)} regression(s) past {args.threshold:.1%}{tail}" if bad else f"\nno regressions{tail}",
          file=sys.stderr)
    return 1 if bad else 0
