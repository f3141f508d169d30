"""Shipped test support: the physics contract that any backend, built in or plugin, can be checked on.

`check_backend(cls)` runs every case its class claims in `contract` (trhbench.testing.contract).
"""

__all__ = ["check_backend"]


def __getattr__(name: str):
    """check_backend, imported on first use: `testing.scenarios` alone stays free of the engines' run loop."""
    if name == "check_backend":
        from trhbench.testing.contract import check_backend

        return check_backend
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
