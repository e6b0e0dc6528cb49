"""Scenarios: YAML files -> validated ``Scenario`` values.

A scenario describes, in metres and radians, the environment *model* the planner sees,
the *perturbations* that make the real environment, the robot, start and goal, the
planner, camera, perception and backend settings, and the experiment (controllers,
repetitions, base seed). ``load`` refuses anything wrong with a ``ScenarioError`` that
names the file and the field path; YAML is read with the safe loader only (no tags that
construct objects) and duplicate keys are refused.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from grc import perturb
from grc.backends.pr2_config import PR2Settings
from grc.backends.sim_config import SimSettings
from grc.config import FieldError, from_mapping, require, to_mapping
from grc.errors import ScenarioError
from grc.geometry import points_in_polygon, polygon_area, rect_polygon, transform_points
from grc.world import Block, Material, World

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
    """Which backend executes, and each backend's own settings."""

    name: str = "sim"
    sim: SimSettings = field(default_factory=SimSettings)
    pr2: PR2Settings = field(default_factory=PR2Settings)

    def __post_init__(self):
        require(self.name in ("sim", "pr2"), "name", f"must be 'sim' or 'pr2', got {self.name!r}")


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
    perception: Any
    backend: BackendSpec
    controllers: tuple[Any, ...]
    runs: int
    seed: int
    passages: tuple[Passage, ...]


# The robot of the paper: an 8 cm square with one 4 cm quadrant removed (an L), metres.
PAPER_FOOTPRINT = (
    (-0.055, -0.020), (0.025, -0.020), (0.025, 0.060), (-0.015, 0.060), (-0.015, 0.020), (-0.055, 0.020),
)


# --- The YAML shape. Each section is a dataclass read by grc.config.from_mapping. ---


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

    def __post_init__(self):
        require(self.sensitivity >= 0, "sensitivity", "must be >= 0")
        require(0 <= self.deformability <= 1, "deformability", "must be in [0, 1] (0 = rigid)")
        require(self.stiffness > 0, "stiffness", "must be > 0")
        require(self.damping > 0, "damping", "must be > 0")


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
    backend: BackendSpec = field(default_factory=BackendSpec)
    experiment: ExperimentSpec = field(default_factory=ExperimentSpec)


class _StrictLoader(yaml.SafeLoader):
    """Safe YAML loading that also refuses duplicate keys (safe_load keeps the last silently)."""


def _mapping_without_duplicates(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False):
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", key_node.start_mark)
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping_without_duplicates)


def parse_yaml(text: str | bytes, source: str) -> Any:
    """Parse YAML safely; any failure becomes a ScenarioError naming ``source``."""
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError as e:
            raise ScenarioError(source, "", f"not a text file (invalid UTF-8 at byte {e.start})") from None
    try:
        return yaml.load(text, Loader=_StrictLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise ScenarioError(source, "", f"not valid YAML{where}: {problem}") from None


def load(path: str | Path) -> Scenario:
    """Read and validate the scenario file at ``path``."""
    path = Path(path)
    source = str(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ScenarioError(source, "", f"cannot read: {e.strerror or e}") from None
    return from_data(parse_yaml(data, source), source)


def from_data(data: Any, source: str = "<scenario>") -> Scenario:
    """Validate plain data (as parsed from YAML) into a ``Scenario``."""
    if not isinstance(data, dict):
        kind = "empty" if data is None else f"a {type(data).__name__}"
        raise ScenarioError(source, "", f"a scenario must be a mapping of sections, this file is {kind}")
    try:
        spec = from_mapping(ScenarioSpec, data)
        return build(spec, source)
    except FieldError as e:
        raise ScenarioError(source, e.field, e.problem) from None


def _settings(cls: type, mapping: Any, field_name: str):
    return from_mapping(cls, mapping, field_name)


def build(spec: ScenarioSpec, source: str) -> Scenario:
    """Cross-check a parsed spec and build the model and real worlds. Raises FieldError."""
    from grc.control import ControllerSpec
    from grc.perception import PerceptionSettings

    materials = {}
    for name, m in spec.materials.items():
        require(isinstance(name, str), "materials", f"material names must be strings, got {name!r}")
        materials[name] = Material(**vars(_settings(MaterialSpec, m, f"materials.{name}")))
    names = [b.name for b in spec.blocks]
    for i, b in enumerate(spec.blocks):
        where = f"blocks[{i}]"
        require(b.name not in names[:i], f"{where}.name", f"duplicate block name {b.name!r}")
        require(b.material in materials, f"{where}.material",
                f"unknown material {b.material!r} (defined: {', '.join(materials) or 'none'})")
        poly = b.to_polygon()
        lo, hi = poly.min(0), poly.max(0)
        tol = 1e-9
        require(lo[0] >= -tol and lo[1] >= -tol and hi[0] <= spec.map.width + tol and hi[1] <= spec.map.height + tol,
                where, f"block {b.name!r} extends outside the {spec.map.width} x {spec.map.height} m map")
    model = World(spec.map.width, spec.map.height, spec.map.cell,
                  tuple(Block(b.name, b.to_polygon(), b.material) for b in spec.blocks), materials)

    perturbations = []
    for i, raw in enumerate(spec.perturbations):
        where = f"perturbations[{i}]"
        require(isinstance(raw, dict) and "op" in raw, where, f"needs an 'op' ({', '.join(perturb.OPS)})")
        op = raw["op"]
        require(op in perturb.OPS, f"{where}.op", f"unknown op {op!r} (known: {', '.join(perturb.OPS)})")
        p = from_mapping(perturb.OPS[op], {k: v for k, v in raw.items() if k != "op"}, where)
        for name in perturb.block_names(p):
            require(name in names, where, f"unknown block {name!r}")
        perturbations.append(p)
    real = perturb.apply(model, tuple(perturbations))

    footprint = np.asarray(spec.robot.footprint, dtype=float)
    start, goal = np.asarray(spec.start, dtype=float), np.asarray(spec.goal, dtype=float)
    for label, pose in (("start", start), ("goal", goal)):
        _check_pose(label, pose, footprint, model)
        _check_pose(label, pose, footprint, real)

    controllers = tuple(
        from_mapping(ControllerSpec, c, f"experiment.controllers[{i}]") for i, c in enumerate(spec.experiment.controllers)
    )
    cnames = [c.name for c in controllers]
    for i, c in enumerate(controllers):
        require(c.name not in cnames[:i], f"experiment.controllers[{i}].name", f"duplicate controller {c.name!r}")
    perception = from_mapping(PerceptionSettings, spec.perception, "perception")

    resolved = to_mapping(spec)
    resolved["materials"] = {k: to_mapping(v) for k, v in materials.items()}
    resolved["perturbations"] = [{"op": raw["op"], **to_mapping(p)} for raw, p in zip(spec.perturbations, perturbations)]
    resolved["experiment"]["controllers"] = [to_mapping(c) for c in controllers]
    resolved["perception"] = to_mapping(perception)
    digest = hashlib.sha256(json.dumps(resolved, sort_keys=True).encode()).hexdigest()
    return Scenario(
        name=spec.name, source=source, sha256=digest, resolved=resolved, model=model, real=real,
        robot=Robot(footprint), start=start, goal=goal, planner=spec.planner, camera=spec.camera,
        perception=perception, backend=spec.backend, controllers=controllers, runs=spec.experiment.runs,
        seed=spec.experiment.seed, passages=spec.passages,
    )


def _check_pose(label: str, pose: np.ndarray, footprint: np.ndarray, world: World) -> None:
    """The robot at ``pose`` must lie inside the map and clear of rigid obstacles."""
    corners = transform_points(pose, footprint)
    tol = 1e-9  # a footprint flush with the map's edge is inside
    inside = ((corners >= -tol).all() and (corners[:, 0] <= world.width + tol).all()
              and (corners[:, 1] <= world.height + tol).all())
    require(bool(inside), label, f"the robot at {pose.tolist()} is not inside the {world.width} x {world.height} m map")
    for b in world.rigid_blocks():
        hit = points_in_polygon(corners, b.polygon).any() or points_in_polygon(b.polygon, corners).any()
        require(not hit, label, f"the robot at {pose.tolist()} touches the rigid obstacle {b.name!r}")


# --- Finding scenarios. ---

def shipped_dir() -> Path:
    """The scenarios shipped with grc: package data ``grc.scenarios`` (the repository's
    top-level scenarios/ folder, installed inside the package)."""
    return Path(str(resources.files("grc.scenarios")))


def scenario_dirs() -> list[Path]:
    """Where scenario names are looked up: ./scenarios, then the ones shipped with grc."""
    dirs = [Path.cwd() / "scenarios", shipped_dir()]
    return [d for i, d in enumerate(dirs) if d.is_dir() and d.resolve() not in {x.resolve() for x in dirs[:i]}]


def resolve_path(name_or_path: str | Path) -> Path:
    """A path as given if it exists, else a shipped scenario by name (``paper`` -> paper.yaml)."""
    p = Path(name_or_path)
    if p.exists():
        return p
    for d in scenario_dirs():
        for candidate in (d / p.name, d / f"{p.name}.yaml"):
            if candidate.exists():
                return candidate
    return p


def available() -> list[Path]:
    """Every scenario file on the search path."""
    return sorted({f.name: f for d in reversed(scenario_dirs()) for f in d.glob("*.yaml")}.values())


def json_schema() -> dict:
    """A JSON Schema for scenario files, derived from the dataclasses, for editors."""
    from grc.control import ControllerSpec
    from grc.perception import PerceptionSettings
    from grc.schema import dataclass_schema

    schema = dataclass_schema(ScenarioSpec, overrides={
        "experiment.controllers": {"type": "array", "items": dataclass_schema(ControllerSpec)},
        "perception": dataclass_schema(PerceptionSettings),
        "materials": {"type": "object", "additionalProperties": dataclass_schema(MaterialSpec)},
        "perturbations": {"type": "array", "items": {"oneOf": [
            {**dataclass_schema(cls, extra={"op": {"const": op}}), "required": ["op"]} for op, cls in perturb.OPS.items()
        ]}},
    })
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "grc scenario"
    return schema
