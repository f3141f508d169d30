"""Simulator backends of the finger; see `registry` for the list (built-ins, `trhbench.backends` entry-point plugins) and `base` for the protocol."""
