"""Compiled kernels for the backends' per-step Python work (fluid loads, joint-space solves).

Each kernel is written once in loop form; `compiled` returns it compiled with numba, or None where
numba is not installed, and the backend then takes its NumPy path (same equations, tested against
the compiled one in tests/backends/test_kernels.py).
"""
from __future__ import annotations


def compiled(function):
    """`function` compiled with numba (cached on disk: later processes load it), or None without numba."""
    try:
        import numba
    except ImportError:
        return None
    return numba.njit(cache=True)(function)
