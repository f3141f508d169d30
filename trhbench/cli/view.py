"""`bench view DIR`: every backend's finger of one scenario side by side in meshcat, animated.

Live (the default): a meshcat server on 127.0.0.1 that serves until Ctrl-C. `--html FILE` writes
the same scene as one self-contained HTML page instead (works offline in any browser).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from trhbench.outputs import plots
from trhbench.run import results


def add_parser(sub) -> None:
    p = sub.add_parser("view", help="animated 3-D view of a run's fingers (meshcat)")
    p.add_argument("dir", metavar="DIR")
    p.add_argument("--scenario", metavar="NAME", help="scenario id or name (default: the run's first)")
    p.add_argument("--html", metavar="FILE", help="write a self-contained HTML page instead of serving")
    p.add_argument("--port", type=int, metavar="N", help="web port on 127.0.0.1, 1-65535 (default: first free from 7000)")


def pick_scenario(doc: dict, wanted: str | None) -> str:
    """The scenario id matching `wanted` (an id or a name without version), default the first."""
    ids = plots.scenario_order(doc)
    if not ids:
        raise ValueError("the run has no records")
    if wanted is None:
        return ids[0]
    for sid in ids:
        if wanted in (sid, sid.rsplit("-v", 1)[0]):
            return sid
    raise ValueError(f"no scenario {wanted!r} in the run; it has {', '.join(ids)}")


def write_html(doc: dict, scenario: str, path: Path) -> Path:
    """Write the scene of `scenario` as a self-contained HTML file."""
    from trhbench.outputs import viewer

    results.atomic_write(path, viewer.static_html(doc, scenario))
    path.chmod(0o644)  # atomic_write's temporary file is private; a page is meant to be shared
    return path


def port_free(port: int) -> bool:
    """Whether 127.0.0.1:port can be bound now (meshcat falls back to another port when it cannot)."""
    import socket

    with socket.socket() as sock:
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def serve(doc: dict, scenario: str, port: int | None) -> int:
    """Serve the scene live until Ctrl-C."""
    from trhbench.outputs import viewer

    with viewer.Server(port) as server:
        lanes = viewer.draw(server.vis, doc, scenario)
        try:  # from the URL on: a Ctrl-C may come as soon as the line is out
            print(f"{scenario}: {', '.join(f'{lane.backend} ({lane.detail})' for lane in lanes)}")
            print(f"open {server.web_url} (serving on 127.0.0.1 only; Ctrl-C stops)", flush=True)
            while server.proc.poll() is None:
                time.sleep(0.5)
        except KeyboardInterrupt:
            print("stopped", file=sys.stderr)
            return 0
    print("the meshcat server exited", file=sys.stderr)
    return 1


def check_port(port: int | None) -> None:
    """A TCP port (ValueError otherwise): meshcat would otherwise pick another one and print the wrong URL."""
    if port is not None and not 1 <= port <= 65535:
        raise ValueError(f"--port {port}: expected a TCP port 1-65535")


def main(args) -> int:
    try:
        check_port(args.port)
    except ValueError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    try:
        doc = results.read(args.dir)
        scenario = pick_scenario(doc, args.scenario)
    except (OSError, ValueError) as exc:
        print(f"{args.dir}: {exc}", file=sys.stderr)
        return 2
    try:
        if args.html:
            path = write_html(doc, scenario, Path(args.html))
            print(f"wrote {path} ({scenario})", file=sys.stderr)
            return 0
        if args.port is not None and not port_free(args.port):
            print(f"--port {args.port}: already in use on 127.0.0.1", file=sys.stderr)
            return 2
        return serve(doc, scenario, args.port)
    except ModuleNotFoundError as exc:
        print(f"bench view needs {exc.name}: pip install 'trhbench[viewer]'", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f"viewer: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:  # --html at a directory or in one that cannot be written
        print(f"--html {args.html}: cannot write: {exc.strerror or exc}", file=sys.stderr)
        return 2
