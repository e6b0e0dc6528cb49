"""The scenario's dataclasses: the YAML shape (``ScenarioSpec`` and its sections, read
by ``grc.core.settings.from_mapping``) and the validated ``Scenario`` the stages use.
No file I/O here; ``grc.scenario.load`` reads files.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from grc.core.geometry import polygon_area, rect_polygon
from grc.core.perception import PerceptionSettings
from grc.core.settings import require
from grc.core.world import World


@dataclass(frozen=True)
class CameraSpec:
    """The top-down tracking camera (the scenario's ``camera:`` section).

    Attributes
    ----------
    px_per_mm : float
        Resolution on the plane, pixels per mm (> 0).
    noise_std : float
        Gaussian pixel noise, grey levels (0-255) per channel (>= 0).
    foam_bgr : tuple of int
        Colour of the foam, BGR (as OpenCV stores it), 0-255 per channel.
    robot_bgr : tuple of int
        Colour of the robot, BGR, 0-255 per channel.
    background_bgr : tuple of int
        Colour of the background, BGR, 0-255 per channel.
    noise_floor_frames : int
        Frames of the undeformed scene taken before each execution to calibrate the
        segmentation and the noise floor of the area measurement, count (>= 1).
    margin : float or None
        The sim camera's view past the map on every side, metres (>= 0, finite; rounded
        to whole pixels). Foam a push shifts past the map's edge stays in view, as a
        real camera sees the table round the blocks. ``None`` (the default): the sim's
        ``DEFAULT_MARGIN``, 20 mm, more than the deformable foam shifts past an edge
        (xpbd: up to 18 mm on scenarios/quick.yaml, whose blocks touch the map's edge);
        0 images exactly the map. Sim only: a real camera's view is where it is mounted
        (``backend.pr2.calibration``), and the PR2 backend refuses a margin other than 0.
    """

    px_per_mm: float = 1.0
    noise_std: float = 4.0
    foam_bgr: tuple[int, int, int] = (60, 150, 235)
    robot_bgr: tuple[int, int, int] = (90, 80, 70)
    background_bgr: tuple[int, int, int] = (225, 225, 225)
    noise_floor_frames: int = 5
    margin: float | None = None

    DEFAULT_MARGIN: ClassVar[float] = 0.02

    def __post_init__(self):
        require(self.px_per_mm > 0, "px_per_mm", f"must be > 0, got {self.px_per_mm}")
        require(self.noise_std >= 0, "noise_std", f"must be >= 0, got {self.noise_std}")
        require(self.noise_floor_frames >= 1, "noise_floor_frames", "must be >= 1")
        # (NaN fails ">= 0"; infinity is refused by name before the budget multiplies it)
        require(self.margin is None or (self.margin >= 0 and math.isfinite(self.margin)), "margin",
                f"must be a finite number of metres >= 0, got {self.margin}")
        for name in ("foam_bgr", "robot_bgr", "background_bgr"):
            require(all(0 <= c <= 255 for c in getattr(self, name)), name, "channels must be in 0..255")

    @property
    def view_margin(self) -> float:
        """The sim camera's margin, metres: ``margin``, or ``DEFAULT_MARGIN`` when unset."""
        return self.DEFAULT_MARGIN if self.margin is None else self.margin

    @property
    def margin_px(self) -> int:
        """``view_margin`` in whole pixels, as the sim camera draws it (the one rounding
        rule: the backend's calibration and the pixel budget both read it here)."""
        return int(round(self.view_margin * 1000.0 * self.px_per_mm))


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
    """Lattice A* settings (the scenario's ``planner:`` section).

    Attributes
    ----------
    headings : int
        Discrete headings per full turn, count (>= 1).
    w : float
        Pareto weight in [0, 1], dimensionless, between path length (w = 0) and
        accumulated state cost (w = 1).
    heading_weight : float
        The length of one heading step in the edge metric, cells (> 0).
    """

    headings: int = 16
    w: float = 0.5
    heading_weight: float = 1.0

    def __post_init__(self):
        require(self.headings >= 1, "headings", f"must be >= 1, got {self.headings}")
        require(0.0 <= self.w <= 1.0, "w", f"must be in [0, 1], got {self.w}")
        require(self.heading_weight > 0, "heading_weight", "must be > 0")


@dataclass(frozen=True)
class Passage:
    """A named region of the map; path states inside it belong to it (for reports).

    Attributes
    ----------
    name : str
        Label of the passage in reports, e.g. ``passage 1``.
    region : tuple of float
        ``[x0, y0, x1, y1]``, metres, world frame, with x0 < x1 and y0 < y1.
    """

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
    """Map size and grid cell (the scenario's ``map:`` section).

    Attributes
    ----------
    width : float
        Map width along x, metres; a whole number of cells.
    height : float
        Map height along y, metres; a whole number of cells.
    cell : float
        Grid cell edge, metres (the planner's lattice step).
    """

    width: float
    height: float
    cell: float

    def __post_init__(self):
        for name in ("width", "height", "cell"):
            require(getattr(self, name) > 0, name, f"must be > 0, got {getattr(self, name)}")
        for name in ("width", "height"):
            cells = getattr(self, name) / self.cell
            require(cells < 1e9, name, f"is {cells:.3g} cells; too many (see grc.scenario.limits)")
            require(abs(cells - round(cells)) < 1e-6, name, f"must be a whole number of cells ({cells:g})")


@dataclass(frozen=True)
class BlockSpec:
    """A block of one material: a rectangle or a simple polygon.

    Attributes
    ----------
    name : str
        Unique label of the block (perturbations refer to it).
    material : str
        Name of a material of the ``materials`` section.
    rect : tuple of float or None
        ``[x0, y0, width, height]``, metres, world frame (give rect or polygon).
    polygon : list of [x, y] or None
        Vertices of a simple polygon, metres, world frame (give rect or polygon).
    """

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
    """The held rigid body (the scenario's ``robot:`` section).

    Attributes
    ----------
    footprint : list of [x, y]
        Vertices of a simple polygon, metres, robot frame; its origin is the reference
        point whose pose the path gives (default: the paper's L).
    """

    footprint: tuple[tuple[float, float], ...] = PAPER_FOOTPRINT

    def __post_init__(self):
        require(len(self.footprint) >= 3, "footprint", "needs at least 3 vertices")
        require(polygon_area(self.footprint) > 0, "footprint", "has zero area")


@dataclass(frozen=True)
class ExperimentSpec:
    """The experiment (the scenario's ``experiment:`` section).

    Attributes
    ----------
    runs : int
        Executions per controller, count (>= 1).
    seed : int
        Base seed; run r of every controller uses the seed derived from (seed, r).
    controllers : list of mapping
        The controllers to compare, each a ``ControllerSpec`` mapping (name, kind, ...).
    """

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
    """The whole file, as written (before perturbations are applied).

    Attributes
    ----------
    name : str
        Scenario name: letters, digits and . _ + -; names the experiment folder.
    map : mapping
        Map size and grid cell, metres.
    blocks : list of mapping
        The foam blocks and rigid obstacles of the planner's model.
    start : tuple of float
        Start pose ``[x, y, theta]``, metres and radians, world frame.
    goal : tuple of float
        Goal pose ``[x, y, theta]``, metres and radians, world frame.
    description : str
        Free text shown by ``grc scenarios list``.
    materials : mapping
        Material name -> its properties (sensitivity, deformability, stiffness, damping).
    robot : mapping
        The held rigid body (its footprint polygon, metres).
    planner : mapping
        Lattice A* settings.
    perturbations : list of mapping
        How the real environment differs from the model, applied in order (``op`` names each).
    passages : list of mapping
        Named regions of the map (metres) that reports break costs down by.
    camera : mapping
        The top-down tracking camera.
    perception : mapping
        Segmentation, signed distance and gradient settings (``PerceptionSettings``).
    backend : mapping
        Which backend executes (``name``) and each backend's own section.
    experiment : mapping
        Runs, base seed and controllers.
    overrides : mapping
        The ``--set`` overrides (dotted path -> value) this resolved scenario was made
        with; recorded by grc, not applied again when the file is read.
    """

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
    overrides: dict = field(default_factory=dict)
