"""`bench list`: every shipped scenario and backend, in aligned columns, with no engine's banner."""
import subprocess
import sys

from trhbench import spec
from trhbench.backends import registry


def test_columns_stay_aligned_and_no_engine_prints_into_the_listing():
    out = subprocess.run([sys.executable, "-m", "trhbench.cli", "list"], capture_output=True, text=True,
                         check=True).stdout.splitlines()
    scenarios = out[1:out.index("backends:")]
    backends = out[out.index("backends:") + 1:]
    assert len(scenarios) == len(spec.shipped()) and len(backends) == len(registry.BACKENDS)
    ids = [spec.load(p).id for p in spec.shipped()]
    # the id column starts at one place in every row, however long the longest scenario name (grasp_cube_underwater)
    assert len({line.index(i) for line, i in zip(scenarios, ids)}) == 1
    versions = [line[2:].split(maxsplit=1) for line in backends]
    assert [v[0] for v in versions] == list(registry.BACKENDS)
    assert len({line.index(v[1]) for line, v in zip(backends, versions)}) == 1
    assert not any(line.startswith("[") for line in out), "an engine's import banner leaked into the listing"
