"""`bench schema`: the scenario schema as Markdown (the source of scenarios/SCHEMA.md)."""
from __future__ import annotations

from trhbench.spec import schema_markdown


def add_parser(sub) -> None:
    sub.add_parser("schema", help="print the scenario schema (Markdown)")


def main(args) -> int:
    print(schema_markdown())
    return 0
