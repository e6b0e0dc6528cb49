"""The Backend contract: what the executor needs from a simulated or real test bed.

A backend owns a robot that holds the L-shaped body and a top-down camera over the
foam. The executor sees it only through this contract, so the same control and
perception code drives the sim and the PR2.

- ``reset(seed) -> Frame``: put the environment at rest with the robot at the start
  pose, reseed every random source from ``seed``, and return the first frame.
- ``capture() -> Frame``: the current camera frame and measured pose.
- ``move_to(pose) -> ndarray``: move the robot to ``pose`` (``[x, y, theta]``, metres
  and radians), let the environment settle, and return the measured pose reached.
- ``close()``: release everything; the robot is left holding still.

Backends are found by name (``make_backend``); their modules, and heavy libraries such
as pymunk or roslibpy, are imported only when that backend is made.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from grc.calibration import Calibration
from grc.errors import BackendError

if TYPE_CHECKING:
    from grc.scenario import Scenario


@dataclass(frozen=True)
class Frame:
    """One camera frame with the pose measured when it was taken.

    ``image``: ``(h, w, 3)`` uint8, BGR (OpenCV order).
    ``pose``: measured robot pose ``[x, y, theta]`` in metres and radians, world frame.
    ``t``: backend clock in seconds since ``reset``.
    ``truth``: validation-only figures a simulator knows and a camera cannot see (e.g.
    ``penetration_mm2``, the overlap of the robot with the undeformed real foam). The
    controller and the cost measurement never read it.
    """

    image: np.ndarray
    pose: np.ndarray
    t: float
    truth: dict[str, float] = field(default_factory=dict)


@runtime_checkable
class Backend(Protocol):
    """The contract above. ``calibration`` maps plane metres to image pixels."""

    name: str
    calibration: Calibration

    def reset(self, seed: int) -> Frame: ...

    def capture(self) -> Frame: ...

    def move_to(self, pose: np.ndarray) -> np.ndarray: ...

    def close(self) -> None: ...


# name -> "module:factory"; the factory takes (scenario, **options) and returns a Backend.
REGISTRY: dict[str, str] = {
    "sim": "grc.backends.sim:SimBackend",
    "pr2": "grc.backends.pr2:PR2Backend",
}


def make_backend(name: str, scenario: "Scenario", **options: Any) -> Backend:
    """Instantiate the backend registered as ``name`` for ``scenario``."""
    try:
        target = REGISTRY[name]
    except KeyError:
        raise BackendError(f"unknown backend {name!r} (known: {', '.join(REGISTRY)})") from None
    module_name, attr = target.split(":")
    module = importlib.import_module(module_name)
    return getattr(module, attr)(scenario, **options)
