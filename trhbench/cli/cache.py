"""`bench cache`: the reference cache: where it is, `--verify` each entry, `--clear` it."""
from __future__ import annotations

import re
import sys

from trhbench import reference
from trhbench.run import runner


def add_parser(sub) -> None:
    p = sub.add_parser("cache", help="the reference cache: its place, --verify its entries, --clear it")
    p.add_argument("--verify", action="store_true", help="check every entry (exit 1 if any is invalid)")
    p.add_argument("--clear", action="store_true", help="remove every entry (they are computed again when needed)")


ENTRY = re.compile(r"v(\d+)-([0-9a-f]{16})\.json")


def verify(folder) -> tuple[int, list[str]]:
    """(valid entries, one line per invalid or stale one) of the cache folder."""
    valid, bad = 0, []
    for path in sorted(p for p in folder.iterdir() if not p.name.startswith(".")) if folder.is_dir() else []:
        match = ENTRY.fullmatch(path.name)
        if match is None:
            bad.append(f"{path}: not a cache entry's name (v<VERSION>-<spec hash>.json)")
        elif int(match.group(1)) != reference.VERSION:
            bad.append(f"{path}: of reference version {match.group(1)} (now {reference.VERSION}): never read")
        else:
            ref, why = runner.read_cached(path, match.group(2))
            valid += ref is not None
            bad += [] if ref is not None else [f"{path}: {why or 'unreadable'}"]
    return valid, bad


def clear(folder) -> int:
    """Remove every file of the cache folder (entries and interrupted writes); returns how many."""
    removed = 0
    for path in folder.iterdir() if folder.is_dir() else []:
        if path.is_file() or path.is_symlink():
            path.unlink()
            removed += 1
    return removed


def main(args) -> int:
    folder = runner.cache_dir()
    if args.clear:
        print(f"removed {clear(folder)} file(s) from {folder}", file=sys.stderr)
        return 0
    valid, bad = verify(folder)
    for line in bad[:50]:
        print(line)
    if len(bad) > 50:
        print(f"... and {len(bad) - 50} more")
    print(f"{folder}: {valid} valid entr{'y' if valid == 1 else 'ies'}, {len(bad)} invalid or stale"
          + ("; `bench cache --clear` removes them, and a run computes what it needs again" if bad else ""),
          file=sys.stderr)
    return 1 if args.verify and bad else 0
