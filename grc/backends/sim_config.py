"""Settings of the sim backend (scenario section ``backend.sim``). No pymunk here."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SimSettings:
    """Placeholder: the sim backend's settings; the sim issue fills these in."""

    spacing: float = 0.01
