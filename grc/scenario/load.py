"""Loading scenarios: YAML files -> validated ``Scenario`` values, and where to find them.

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
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from grc.core import perturb
from grc.core.control import ControllerSpec
from grc.core.errors import ScenarioError
from grc.core.geometry import (counter_clockwise, merge_convex, nearest_on_boundary, overlap_area,
                               points_in_polygon, transform_points, triangulate)
from grc.core.perception import PerceptionSettings
from grc.core.settings import FieldError, dataclass_schema, from_mapping, require, to_mapping
from grc.core.world import Block, Material, World, self_intersects
from grc.scenario import limits
from grc.scenario import overrides as _overrides
from grc.scenario.spec import BackendSpec, Robot, Scenario, ScenarioSpec
from grc.scenario.yaml_loader import StrictLoader as _StrictLoader




def parse_yaml(text: str | bytes, source: str) -> Any:
    """Parse YAML safely; any failure becomes a ScenarioError naming ``source``."""
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError as e:
            raise ScenarioError(source, "", f"not a text file (invalid UTF-8 at byte {e.start})") from None
    try:
        limits.check_yaml(text, _StrictLoader)  # depth and alias expansion, before building objects
        return yaml.load(text, Loader=_StrictLoader)  # noqa: S506 - a SafeLoader subclass
    except ValueError as e:
        raise ScenarioError(source, "", str(e)) from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise ScenarioError(source, "", f"not valid YAML{where}: {problem}") from None


def load(path: str | Path, backends: Mapping[str, type], overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Read and validate the scenario file at ``path``.

    ``backends`` maps each backend name to its settings dataclass (the ``backend.<name>``
    sections); ``grc.backends.load_scenario`` passes the registered ones. ``overrides``
    (dotted path -> value, ``grc.scenario.overrides``) edit the data before validation."""
    path = Path(path)
    source = str(path)
    try:
        data = limits.read_bounded(path)
    except OSError as e:
        raise ScenarioError(source, "", f"cannot read: {e.strerror or e}") from None
    except ValueError as e:
        raise ScenarioError(source, "", str(e)) from None
    return from_data(parse_yaml(data, source), backends, source, overrides)


def from_data(data: Any, backends: Mapping[str, type], source: str = "<scenario>",
              overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Validate plain data (as parsed from YAML), with ``overrides`` applied, into a ``Scenario``."""
    try:
        data = _overrides.apply(data, dict(overrides or {}))
    except FieldError as e:
        raise ScenarioError(source, e.field, e.problem) from None
    if not isinstance(data, dict):
        kind = "empty" if data is None else f"a {type(data).__name__}"
        raise ScenarioError(source, "", f"a scenario must be a mapping of sections, this file is {kind}")
    try:
        spec = from_mapping(ScenarioSpec, data)
        limits.check_budget(spec)  # before any world, grid or frame is built
        return build(spec, backends, source)
    except FieldError as e:
        raise ScenarioError(source, e.field, e.problem) from None


def _settings(cls: type, mapping: Any, field_name: str):
    return from_mapping(cls, mapping, field_name)


def build(spec: ScenarioSpec, backends: Mapping[str, type], source: str) -> Scenario:
    """Cross-check a parsed spec and build the model and real worlds. Raises FieldError."""
    materials = {}
    for name, m in spec.materials.items():
        require(isinstance(name, str), "materials", f"material names must be strings, got {name!r}")
        materials[name] = _settings(Material, m, f"materials.{name}")
    names = [b.name for b in spec.blocks]
    for i, b in enumerate(spec.blocks):
        where = f"blocks[{i}]"
        require(b.name not in names[:i], f"{where}.name", f"duplicate block name {b.name!r}")
        require(b.material in materials, f"{where}.material",
                f"unknown material {b.material!r} (defined: {', '.join(materials) or 'none'})")
        _check_block(b.name, b.to_polygon(), spec.map, where, margin=1e-9)
    model = World(spec.map.width, spec.map.height, spec.map.cell,
                  tuple(Block(b.name, b.to_polygon(), b.material) for b in spec.blocks), materials)

    perturbations = []
    for i, raw in enumerate(spec.perturbations):
        where = f"perturbations[{i}]"
        require(isinstance(raw, dict) and "op" in raw, where, f"needs an 'op' ({', '.join(perturb.OPS)})")
        op = raw["op"]
        require(isinstance(op, str) and op in perturb.OPS, f"{where}.op", f"unknown op {op!r} (known: {', '.join(perturb.OPS)})")
        p = from_mapping(perturb.OPS[op], {k: v for k, v in raw.items() if k != "op"}, where)
        for name in perturb.block_names(p):
            require(name in names, where, f"unknown block {name!r}")
        perturbations.append(p)
    real = perturb.apply(model, tuple(perturbations))
    for i, (m, r) in enumerate(zip(model.blocks, real.blocks)):
        # Jitter may push an edge block's outline a little past the map's edge; the grid
        # drops what lies outside a cell, so one cell is the tolerance.
        _check_block(r.name, r.polygon, spec.map, f"perturbations (block {r.name})", margin=spec.map.cell,
                     what="after the perturbations ")

    footprint = np.asarray(spec.robot.footprint, dtype=float)
    # (after the budget check: the test is quadratic in the vertices)
    problem = _not_simple(footprint)
    require(problem is None, "robot.footprint", f"is not a simple polygon ({problem})")
    start, goal = np.asarray(spec.start, dtype=float), np.asarray(spec.goal, dtype=float)
    for label, pose in (("start", start), ("goal", goal)):
        _check_pose(label, pose, footprint, model)
        _check_pose(label, pose, footprint, real)
    _check_visible_robot(footprint, spec.camera.px_per_mm)
    _check_visible_foam(model, spec.camera.px_per_mm, "blocks", "")
    _check_visible_foam(real, spec.camera.px_per_mm, "perturbations", "the real (perturbed) ")
    _check_clear_start(start, footprint, model, "")
    _check_clear_start(start, footprint, real, "the real (perturbed) ")
    _check_apart(model, "blocks", "")
    _check_apart(real, "perturbations", "after the perturbations ")

    controllers = tuple(
        from_mapping(ControllerSpec, c, f"experiment.controllers[{i}]") for i, c in enumerate(spec.experiment.controllers)
    )
    cnames = [c.name for c in controllers]
    for i, c in enumerate(controllers):
        require(c.name not in cnames[:i], f"experiment.controllers[{i}].name", f"duplicate controller {c.name!r}")
    perception = from_mapping(PerceptionSettings, spec.perception, "perception")

    backend = _backend(spec.backend, backends)
    # A backend whose camera is real says so (``RENDERED_CAMERA = False`` on its settings).
    require(not spec.camera.margin or getattr(backends[backend.name], "RENDERED_CAMERA", True), "camera.margin",
            f"is a setting of the sim's rendered camera; backend {backend.name!r} has a real camera (its view is "
            "where it is mounted): remove camera.margin")

    resolved = to_mapping(spec)
    if not resolved["overrides"]:
        del resolved["overrides"]  # recorded only when there are any: plain scenarios keep their sha256
    if resolved["camera"]["margin"] is None:
        # Unset, a rendered camera's margin is the sim's default, recorded as such (so an
        # experiment folder begun at another default is not resumed into); a real
        # camera has none.
        if getattr(backends[backend.name], "RENDERED_CAMERA", True):
            resolved["camera"]["margin"] = spec.camera.view_margin
        else:
            del resolved["camera"]["margin"]
    resolved["backend"] = {"name": backend.name, **{k: to_mapping(v) for k, v in backend.settings.items()}}
    resolved["materials"] = {k: to_mapping(v) for k, v in materials.items()}
    resolved["perturbations"] = [{"op": raw["op"], **to_mapping(p)} for raw, p in zip(spec.perturbations, perturbations)]
    resolved["experiment"]["controllers"] = [to_mapping(c) for c in controllers]
    resolved["perception"] = to_mapping(perception)
    digest = hashlib.sha256(json.dumps(resolved, sort_keys=True).encode()).hexdigest()
    return Scenario(
        name=spec.name, source=source, sha256=digest, resolved=resolved, model=model, real=real,
        robot=Robot(footprint), start=start, goal=goal, planner=spec.planner, camera=spec.camera,
        perception=perception, backend=backend, controllers=controllers, runs=spec.experiment.runs,
        seed=spec.experiment.seed, passages=spec.passages,
    )


def _backend(raw: Any, backends: Mapping[str, type]) -> BackendSpec:
    """The ``backend:`` section: ``name`` and one settings section per registered backend."""
    require(isinstance(raw, dict), "backend", "must be a mapping")
    known = ", ".join(backends)
    name = raw.get("name", "sim")
    require(isinstance(name, str) and name in backends, "backend.name", f"must be one of {known}, got {name!r}")
    for key in raw:
        require(key == "name" or key in backends, f"backend.{key}", f"unknown field (known: name, {known})")
    settings = {k: from_mapping(cls, raw.get(k) or {}, f"backend.{k}") for k, cls in backends.items()}
    return BackendSpec(name=name, settings=settings)


def _not_simple(polygon: np.ndarray) -> str | None:
    """Why ``polygon`` is not a simple polygon (a vertex given twice in a row, or edges
    that cross), or None."""
    p = np.asarray(polygon, dtype=float)
    repeated = np.flatnonzero(np.all(np.abs(p - np.roll(p, -1, axis=0)) <= 1e-12, axis=1))
    if len(repeated):
        k = int(repeated[0])
        return f"repeats vertex {k} {p[k].tolist()} as vertex {(k + 1) % len(p)}"
    return "its edges cross" if self_intersects(p) else None


def _check_block(name: str, polygon: np.ndarray, m: Any, where: str, margin: float, what: str = "") -> None:
    """A block must be a simple polygon inside the map (within ``margin`` metres)."""
    lo, hi = polygon.min(0), polygon.max(0)
    require(lo[0] >= -margin and lo[1] >= -margin and hi[0] <= m.width + margin and hi[1] <= m.height + margin,
            where, f"block {name!r} {what}extends outside the {m.width} x {m.height} m map")
    problem = _not_simple(polygon)
    require(problem is None, where, f"block {name!r} {what}is not a simple polygon ({problem})")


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


# Foam on foam, or the robot's start on foam: the xpbd foam pushes them apart at reset (a
# vertex flung 258 mm, an abort; or a run that completes on foam deformed before its
# reference frames were taken). Outlines that only touch overlap by nothing; 1 mm^2 is
# the tolerance.
OVERLAP_TOLERANCE = 1e-6  # m^2


def _convex_pieces(polygon: np.ndarray) -> list[np.ndarray]:
    p = counter_clockwise(np.asarray(polygon, dtype=float))
    return merge_convex(p, triangulate(p))


def _check_clear_start(start: np.ndarray, footprint: np.ndarray, world: World, what: str) -> None:
    """The robot at ``start`` must not overlap a deformable block of ``world``."""
    pieces = _convex_pieces(transform_points(start, footprint))
    for b in world.deformable_blocks():
        area = overlap_area(np.asarray(b.polygon, dtype=float), pieces)[0]
        require(area <= OVERLAP_TOLERANCE, "start",
                f"the robot at {start.tolist()} overlaps {what}foam block {b.name!r} by {area * 1e6:.0f} mm^2: "
                "the foam would be pushed aside before the reference frames (start it clear of the foam)")


# The camera learns the robot's colour from flat pixels (a 3 x 3 neighbourhood of one
# colour) of the reference frames; a robot with none reads as foam: an 80 x 0.4 mm robot
# measured -79 mm^2 a state without touching foam (80 x 1.5 mm: -80 or 0 by where its
# rows fall; 2 to 10 mm wide: 0 or -1). Foam as thin is sub-pixel noise to the camera
# alike: a 200 x 1 mm block read -230 mm^2 at its first state, before any contact.
MIN_PIXELS_ACROSS = 3.0


def _widest_inside(polygon: np.ndarray, grid: int = 64) -> tuple[float, float]:
    """Half the width of ``polygon``'s thickest part, m, from a ``grid x grid`` lattice
    over it (a point's distance to the outline), and the lattice's step, m."""
    lo, hi = polygon.min(axis=0), polygon.max(axis=0)
    step = float(np.max(hi - lo)) / grid
    xs, ys = np.meshgrid(np.arange(lo[0], hi[0] + step, step), np.arange(lo[1], hi[1] + step, step))
    points = np.column_stack([xs.ravel(), ys.ravel()])
    points = points[points_in_polygon(points, polygon)]
    deepest = max((float(nearest_on_boundary(chunk, polygon)[0].max()) for chunk in np.array_split(
        points, max(1, len(points) // 512)) if len(chunk)), default=0.0)
    return deepest, step


def _check_seen(polygon: np.ndarray, px_per_mm: float, field: str, what: str, why: str) -> None:
    """Some part of ``polygon`` is ``MIN_PIXELS_ACROSS`` camera pixels across (less the
    lattice's half-diagonal, so a coarse lattice never refuses a shape that has one)."""
    radius = 0.5 * MIN_PIXELS_ACROSS * 1e-3 / px_per_mm  # m
    deepest, step = _widest_inside(np.asarray(polygon, dtype=float))
    require(deepest >= radius - step * 0.7072, field,
            f"no part of {what} is {MIN_PIXELS_ACROSS:g} camera pixels across ({2e3 * radius:g} mm at "
            f"camera.px_per_mm {px_per_mm:g}): {why}")


def _check_visible_robot(footprint: np.ndarray, px_per_mm: float) -> None:
    _check_seen(footprint, px_per_mm, "robot.footprint", "the robot",
                "the camera cannot learn its colour and would read it as foam")


def _check_visible_foam(world: World, px_per_mm: float, where: str, what: str) -> None:
    for b in world.deformable_blocks():
        _check_seen(b.polygon, px_per_mm, where, f"{what}foam block {b.name!r}",
                    "the camera would measure its pixel noise as cost")


def _check_apart(world: World, where: str, what: str) -> None:
    """No two blocks of ``world`` overlap (they may touch)."""
    blocks = world.blocks
    boxes = [(np.min(b.polygon, axis=0), np.max(b.polygon, axis=0)) for b in blocks]
    for i, a in enumerate(blocks):
        pieces = None
        for j in range(i + 1, len(blocks)):
            if np.any(boxes[j][0] >= boxes[i][1]) or np.any(boxes[j][1] <= boxes[i][0]):
                continue
            pieces = _convex_pieces(a.polygon) if pieces is None else pieces
            area = overlap_area(np.asarray(blocks[j].polygon, dtype=float), pieces)[0]
            require(area <= OVERLAP_TOLERANCE, where,
                    f"blocks {a.name!r} and {blocks[j].name!r} {what}overlap by {area * 1e6:.0f} mm^2 "
                    "(blocks may touch, not overlap)")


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


def json_schema(backends: Mapping[str, type]) -> dict:
    """A JSON Schema for scenario files, derived from the dataclasses, for editors."""
    schema = dataclass_schema(ScenarioSpec, overrides={
        "experiment.controllers": {"type": "array", "items": dataclass_schema(ControllerSpec)},
        "perception": dataclass_schema(PerceptionSettings),
        "backend": {"type": "object", "additionalProperties": False, "properties": {
            "name": {"enum": list(backends), "default": "sim", "description": "Which backend executes."},
            **{k: dataclass_schema(cls) for k, cls in backends.items()}}},
        "materials": {"type": "object", "additionalProperties": dataclass_schema(Material)},
        "perturbations": {"type": "array", "items": {"oneOf": [
            {**dataclass_schema(cls, extra={"op": {"const": op, "description": f"The perturbation: {op}."}}), "required": ["op"]} for op, cls in perturb.OPS.items()
        ]}},
    })
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "grc scenario"
    return schema
