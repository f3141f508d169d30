"""Shipped test support: the physics contract that any backend, built in or plugin, can be checked on."""
