"""`bench list`: shipped scenarios and registered backends with availability and version."""
from __future__ import annotations

from trhbench import spec
from trhbench.backends import registry
from trhbench.run import simulate


def add_parser(sub) -> None:
    p = sub.add_parser("list", help="scenarios and backends")
    p.add_argument("--settings", action="store_true", help="also list each backend's settings")


def main(args) -> int:
    print("scenarios:")
    scenarios = [simulate.load(path) for path in spec.shipped()]
    name_w, id_w = (max((len(getattr(s, key)) for s in scenarios), default=0) for key in ("name", "id"))
    for s in scenarios:
        print(f"  {s.name:<{name_w}}  {s.id:<{id_w}}  {s.title}")
    print("backends:")
    width = max(map(len, registry.BACKENDS), default=0)
    for name in registry.BACKENDS:
        missing = registry.missing(name)
        if missing:
            print(f"  {name:<{width}}  unavailable (missing {', '.join(missing)})")
            continue
        cls = registry.load_class(name)
        try:
            version = cls.version()
        except Exception as exc:  # a broken engine install is reported, not fatal
            version = f"version unknown ({type(exc).__name__})"
        print(f"  {name:<{width}}  {version}")
        if args.settings:
            for key, field in cls.settings_schema.items():
                print(f"      {key} = {field.show_default()}  ({field.expected()}) {field.doc}")
    return 0
