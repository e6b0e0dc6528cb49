"""Scenarios: YAML files -> validated ``Scenario`` values.

(The loader is being written; the dataclasses below are the contract.)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from grc.backends.pr2_config import PR2Settings
from grc.backends.sim_config import SimSettings
from grc.world import World


@dataclass(frozen=True)
class CameraSpec:
    """The top-down tracking camera.

    ``px_per_mm``: resolution on the plane. ``noise_std``: Gaussian pixel noise, grey
    levels (0-255) per channel. Colours are BGR, as OpenCV stores them.
    ``noise_floor_frames``: frames of the undeformed scene taken before execution to
    calibrate segmentation and the noise floor of the area measurement.
    """

    px_per_mm: float = 1.0
    noise_std: float = 4.0
    foam_bgr: tuple[int, int, int] = (60, 150, 235)
    robot_bgr: tuple[int, int, int] = (90, 80, 70)
    background_bgr: tuple[int, int, int] = (225, 225, 225)
    noise_floor_frames: int = 5


@dataclass(frozen=True)
class BackendSpec:
    """Which backend executes, and each backend's own settings."""

    name: str = "sim"
    sim: SimSettings = field(default_factory=SimSettings)
    pr2: PR2Settings = field(default_factory=PR2Settings)


@dataclass(frozen=True, eq=False)
class Robot:
    """The held rigid body: ``footprint`` polygon ``(k, 2)`` in metres, robot frame; its
    origin is the reference point whose pose the path gives."""

    footprint: np.ndarray


@dataclass(frozen=True)
class PlannerSettings:
    """Lattice A* settings: ``headings`` per turn; Pareto weight ``w`` in [0, 1] between
    path length (w = 0) and accumulated state cost (w = 1); ``heading_weight``: the length
    of one heading step, in cells, in the edge metric."""

    headings: int = 16
    w: float = 0.5
    heading_weight: float = 1.0


@dataclass(frozen=True)
class Passage:
    """A named region ``(x0, y0, x1, y1)`` in metres; path states inside it belong to it."""

    name: str
    region: tuple[float, float, float, float]

    def contains(self, xy) -> np.ndarray:
        xy = np.asarray(xy, dtype=float)
        x0, y0, x1, y1 = self.region
        return (xy[..., 0] >= x0) & (xy[..., 0] <= x1) & (xy[..., 1] >= y0) & (xy[..., 1] <= y1)


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated scenario. ``model`` is what the planner sees; ``real`` is the model
    with the perturbations applied, what the backend executes in. ``resolved`` is the
    plain-data scenario with every default filled in (logged in ``/grc/meta``)."""

    name: str
    source: str
    sha256: str
    resolved: dict[str, Any]
    model: World
    real: World
    robot: Robot
    start: np.ndarray
    goal: np.ndarray
    planner: PlannerSettings
    camera: CameraSpec
    perception: Any
    backend: BackendSpec
    controllers: tuple[Any, ...]
    runs: int
    seed: int
    passages: tuple[Passage, ...]
