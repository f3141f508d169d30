"""Backends that misbehave on purpose, loaded into the registry through TRHBENCH_BACKENDS."""
import ctypes
import time

import numpy as np

from trhbench.backends.base import Backend, Observation, Unsupported


class Straight(Backend):
    """A finger that never moves; `fail_at` subclasses break at t >= 0.1 s."""

    def advance(self, t_s):
        self.steps += 1
        if t_s >= 0.1:
            self.fail()

    def fail(self):
        pass

    def observe(self):
        s = np.linspace(0, self.scenario.finger.length, 11)
        return Observation(s, s.copy(), self.z(s))

    def z(self, s):
        return 0 * s


class Crash(Straight):
    def fail(self):
        ctypes.string_at(0)  # a segmentation fault, as a broken engine would give


class Hang(Straight):
    def fail(self):
        time.sleep(3600)


class Nan(Straight):
    def z(self, s):
        return s * np.nan if self.steps else 0 * s


class Raises(Straight):
    def fail(self):
        raise RuntimeError("solver diverged")


class NeedsMissing(Straight):
    requires = ("no_such_engine_xyz",)


class CannotDoIt(Straight):
    def build(self):
        raise Unsupported("no fluid model")


class Hog(Straight):
    """Allocates 16 GiB at t >= 0.1 s: a model sized past any memory limit."""

    def fail(self):
        self.held = np.ones(2**31)


class ReportsLimit(Straight):
    """Fails with the address-space limit its process runs under, so a test can read it."""

    def fail(self):
        import resource

        raise RuntimeError(f"RLIMIT_AS={resource.getrlimit(resource.RLIMIT_AS)[0]}")
