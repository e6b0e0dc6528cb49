"""Test doubles shared by the run tests (registered as backends by name)."""

from __future__ import annotations


class Exploding:
    """A backend that fails on its third move."""

    name = "exploding"

    def __init__(self, scenario, **options):
        from grc.backends.sim.backend import SimBackend

        self.inner = SimBackend(scenario)
        self.calibration = self.inner.calibration
        self.moves = 0

    def reset(self, seed):
        return self.inner.reset(seed)

    def capture(self):
        return self.inner.capture()

    def move_to(self, pose):
        from grc.core.errors import BackendError

        self.moves += 1
        if self.moves == 3:
            raise BackendError("actuator fault (test)")
        return self.inner.move_to(pose)

    def close(self):
        self.inner.close()
