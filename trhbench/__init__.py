"""trhbench: one soft textile finger through several physics simulators, scored against the seed's analytic model."""

__version__ = "0.1.0"  # also the distribution's version (pyproject.toml reads it)
