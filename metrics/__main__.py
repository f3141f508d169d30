"""`python -m trhbench.metrics [PATH]`: write docs/metrics.md (or PATH) from the registry."""
import sys
from pathlib import Path

from trhbench.metrics.registry import markdown

Path(sys.argv[1] if len(sys.argv) > 1 else "docs/metrics.md").write_text(markdown(), encoding="utf-8")
