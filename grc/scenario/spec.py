"""The scenario's dataclasses: the YAML shape (``ScenarioSpec`` and its sections, read
by ``grc.core.settings.from_mapping``) and the validated ``Scenario`` the stages use.
No file I/O here; ``grc.scenario.load`` reads files.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from grc.core.geometry import polygon_area, rect_polygon
from grc.core.perception import PerceptionSettings
from grc.core.settings import require
from grc.core.world import World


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

    def __post_init__(self):
        require(self.px_per_mm > 0, "px_per_mm", f"must be > 0, got {self.px_per_mm}")
        require(self.noise_std >= 0, "noise_std", f"must be >= 0, got {self.noise_std}")
        require(self.noise_floor_frames >= 1, "noise_floor_frames", "must be >= 1")
        for name in ("foam_bgr", "robot_bgr", "background_bgr"):
            require(all(0 <= c <= 255 for c in getattr(self, name)), name, "channels must be in 0..255")


@dataclass(frozen=True)
class BackendSpec:
    """Which backend executes (``name``), and each registered backend's own validated
    settings (``settings[name]``, e.g. ``settings["sim"]`` for the ``backend.sim``
    section). The scenario stage does not know the backends: the loader is given their
    settings classes (``grc.backends.SETTINGS``)."""

    name: str = "sim"
    settings: Mapping[str, Any] = field(default_factory=dict)

    def of(self, backend: str) -> Any:
        """The settings of ``backend`` (its section of the scenario, defaults filled in)."""
        return self.settings[backend]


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

    def __post_init__(self):
        require(self.headings >= 1, "headings", f"must be >= 1, got {self.headings}")
        require(0.0 <= self.w <= 1.0, "w", f"must be in [0, 1], got {self.w}")
        require(self.heading_weight > 0, "heading_weight", "must be > 0")


@dataclass(frozen=True)
class Passage:
    """A named region ``(x0, y0, x1, y1)`` in metres; path states inside it belong to it."""

    name: str
    region: tuple[float, float, float, float]

    def __post_init__(self):
        x0, y0, x1, y1 = self.region
        require(x0 < x1 and y0 < y1, "region", "must be [x0, y0, x1, y1] with x0 < x1 and y0 < y1")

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
    perception: PerceptionSettings
    backend: BackendSpec
    controllers: tuple[Any, ...]
    runs: int
    seed: int
    passages: tuple[Passage, ...]


# The robot of the paper: an 8 cm square with one 4 cm quadrant removed (an L), metres.
PAPER_FOOTPRINT = (
    (-0.055, -0.020), (0.025, -0.020), (0.025, 0.060), (-0.015, 0.060), (-0.015, 0.020), (-0.055, 0.020),
)


# --- The YAML shape. Each section is a dataclass read by grc.core.settings.from_mapping. ---


@dataclass(frozen=True)
class MapSpec:
    """Map size and grid cell, metres."""

    width: float
    height: float
    cell: float

    def __post_init__(self):
        for name in ("width", "height", "cell"):
            require(getattr(self, name) > 0, name, f"must be > 0, got {getattr(self, name)}")
        for name in ("width", "height"):
            cells = getattr(self, name) / self.cell
            require(abs(cells - round(cells)) < 1e-6, name, f"must be a whole number of cells ({cells:g})")


@dataclass(frozen=True)
class MaterialSpec:
    sensitivity: float = 1.0
    deformability: float = 1.0
    stiffness: float = 1.0
    damping: float = 1.0
    youngs_modulus: float = 30e3  # Pa; see grc.core.world.Material for these fields
    poisson_ratio: float = 0.3
    friction: float = 0.3
    table_friction: float = 0.5
    glue: float = 1.0

    def __post_init__(self):
        require(self.sensitivity >= 0, "sensitivity", "must be >= 0")
        require(0 <= self.deformability <= 1, "deformability", "must be in [0, 1] (0 = rigid)")
        require(self.stiffness > 0, "stiffness", "must be > 0")
        require(self.damping > 0, "damping", "must be > 0")
        require(self.youngs_modulus > 0, "youngs_modulus", f"must be > 0 Pa, got {self.youngs_modulus}")
        require(0 <= self.poisson_ratio < 0.5, "poisson_ratio", f"must be in [0, 0.5), got {self.poisson_ratio}")
        for name in ("friction", "table_friction", "glue"):
            require(getattr(self, name) >= 0, name, f"must be >= 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class BlockSpec:
    """A block: ``rect: [x0, y0, width, height]`` or ``polygon: [[x, y], ...]``, metres."""

    name: str
    material: str = "foam"
    rect: tuple[float, float, float, float] | None = None
    polygon: tuple[tuple[float, float], ...] | None = None

    def __post_init__(self):
        require((self.rect is None) != (self.polygon is None), "rect", "give exactly one of rect or polygon")
        if self.rect is not None:
            require(self.rect[2] > 0 and self.rect[3] > 0, "rect", "width and height must be > 0")
        else:
            require(len(self.polygon) >= 3, "polygon", "needs at least 3 vertices")
            require(polygon_area(self.polygon) > 0, "polygon", "has zero area")

    def to_polygon(self) -> np.ndarray:
        return rect_polygon(*self.rect) if self.rect is not None else np.asarray(self.polygon, dtype=float)


@dataclass(frozen=True)
class RobotSpec:
    footprint: tuple[tuple[float, float], ...] = PAPER_FOOTPRINT

    def __post_init__(self):
        require(len(self.footprint) >= 3, "footprint", "needs at least 3 vertices")
        require(polygon_area(self.footprint) > 0, "footprint", "has zero area")


@dataclass(frozen=True)
class ExperimentSpec:
    runs: int = 10
    seed: int = 0
    controllers: tuple[dict, ...] = (
        {"name": "open-loop", "kind": "open_loop"},
        {"name": "grc-zero-step", "kind": "grc", "lookahead": 0},
        {"name": "grc-one-step", "kind": "grc", "lookahead": 1},
    )

    def __post_init__(self):
        require(self.runs >= 1, "runs", f"must be >= 1, got {self.runs}")
        require(self.seed >= 0, "seed", f"must be >= 0, got {self.seed}")
        require(len(self.controllers) >= 1, "controllers", "needs at least one controller")


@dataclass(frozen=True)
class ScenarioSpec:
    """The whole file, as written (before perturbations are applied)."""

    name: str
    map: MapSpec
    blocks: tuple[BlockSpec, ...]
    start: tuple[float, float, float]
    goal: tuple[float, float, float]
    description: str = ""
    materials: dict = field(default_factory=lambda: {"foam": {}})
    robot: RobotSpec = field(default_factory=RobotSpec)
    planner: PlannerSettings = field(default_factory=PlannerSettings)
    perturbations: tuple[dict, ...] = ()
    passages: tuple[Passage, ...] = ()
    camera: CameraSpec = field(default_factory=CameraSpec)
    perception: dict = field(default_factory=dict)
    backend: dict = field(default_factory=dict)
    experiment: ExperimentSpec = field(default_factory=ExperimentSpec)
