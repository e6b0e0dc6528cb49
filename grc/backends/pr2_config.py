"""Settings of the PR2 backend (scenario section ``backend.pr2``). No roslibpy here."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PR2Settings:
    """Placeholder: the PR2 backend's settings; the PR2 issue fills these in."""

    host: str = "127.0.0.1"
    port: int = 9090
