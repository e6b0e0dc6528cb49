"""The sim backend: a foam engine, seen by a rendered top-down camera.

``SimBackend`` composes the parts, each in its own module:

- ``lattice``: each deformable block of the *real* world as an anchored spring lattice
  (the calibrated foam);
- a foam engine chosen by ``backend.sim.model`` from ``ENGINES``: ``pymunk`` (default,
  ``pymunk_foam``: dynamics), ``quasistatic`` (``quasistatic``: equilibrium per pose,
  no pymunk) or ``xpbd`` (``xpbd_foam`` over the ``xpbd`` package: a crushable
  triangle-mesh foam);
- ``camera``: the frame the controller sees.

Rigid obstacles have no physics (the robot is held by the PR2 and would not stop): they
are drawn, and the overlap is reported as ``Frame.truth["rigid_penetration_mm2"]``. A move
whose straight-line path makes the footprint overlap a rigid obstacle by more than
``RIGID_TOLERANCE_MM2`` raises ``BackendError`` naming the obstacle before the robot
moves (the held body would stop at the wall, the PR2 fault): a robot that drives into a
wall never reports success. So does a target further off the map than the robot is
large (bounded work per move: the longest move crosses the map).

The reached pose is the command plus the seeded actuator error (``actuator_noise_std``,
``actuator_bias``); ``move_to`` returns it and ``Frame.pose`` reports it.

The engine contract
-------------------
An engine works in millimetres and seconds of simulated time:
``reset(start_pose_mm) -> s``, ``pose() -> [x mm, y mm, theta rad]``,
``positions() -> (n, 2) mm``, ``move(goal_mm, turn_rad, steps) -> s``; it raises
``BackendError`` (without the time; the backend adds it) when a guard fires. Its
``Mesh`` says what the camera and the truth read: rest positions, triangles (fold
counting), the block of each vertex, and one ``camera.Outline`` per deformable block
(weighted particles, ``lattice_mesh``, or an ordered boundary loop, ``loop_mesh``). A new
model plugs in as one entry of ``ENGINES``: a function from ``EngineInputs`` to
``(engine, Mesh)`` that imports its heavy modules inside (see the comment there).

What the cost means
-------------------
The cost a camera measures is the visible foam area lost against the reference frame:
the area the foam was compressed by (``Frame.truth["compressed_mm2"]``: blocks' area
minus their deformed outlines' area) plus foam hidden under the robot (little: the
outline wraps round the robot). It tracks ``penetration_mm2``, the overlap of the
footprint with the undeformed foam, which is the planner's cost, per state with
correlation 0.95-0.997 (bench/bench_sim.py), but not one to one: a dent spreads over
about a lattice spacing, so grazing contact reads high (the paper's planned path in the
model world: 1.33 x), and some intruded foam bulges out beside the robot, so deep passes
read low (the same path open loop in the real world: 0.94 x; 5-10 mm passes along a
wall: 0.8 x). The reference frame includes the robot at its start pose: foam it covers
there reappears later as negative cost.

``Frame.truth`` (validation only; the controller and the cost never read it):
``penetration_mm2``; ``peak_penetration_m``, the deepest footprint point's distance to
the undeformed block's outline (at most half the block's thickness);
``max_displacement_m`` of any particle; ``compressed_mm2``; ``rigid_penetration_mm2``;
``inverted_triangles`` (lattice triangles turned over: folds under the robot).
"""

from __future__ import annotations

import math
import pickle
from dataclasses import dataclass, fields
from typing import Any, Callable

import numpy as np

from grc.backends import backend_settings
from grc.backends.sim.camera import Camera, LoopOutline, Outline, ParticleOutline, rest_outline
from grc.backends.sim.lattice import MM_PER_M, Foam, build_foam
from grc.backends.sim.settings import SimSettings
from grc.core.errors import BackendError
from grc.core.frame import Calibration, Frame
from grc.core.geometry import (
    counter_clockwise,
    merge_convex,
    nearest_on_boundary,
    overlap_area,
    points_in_polygon,
    polygon_area,
    round_corners,
    sample_polygon,
    transform_points,
    triangle_areas,
    triangulate,
    wrap_angle,
)
from grc.core.recent import Recent

RIGID_TOLERANCE_MM2 = 1.0  # footprint overlap with a rigid obstacle tolerated (grazing), mm^2
RIGID_SAMPLE_MM = 2.0  # the path is checked at least every 2 mm of any footprint point's travel

# --------------------------------------------------------------------------------------
# The robot body's convex pieces


def convex_pieces(polygon) -> list[np.ndarray]:
    """Split a simple polygon into few convex counter-clockwise pieces that tile it.

    >>> L = [[0, 0], [2, 0], [2, 2], [1, 2], [1, 1], [0, 1]]
    >>> pieces = convex_pieces(L)
    >>> len(pieces), round(sum(polygon_area(p) for p in pieces), 9)
    (2, 3.0)
    """
    poly = counter_clockwise(np.asarray(polygon, dtype=float))
    return merge_convex(poly, [tuple(t) for t in triangulate(poly)])


# --------------------------------------------------------------------------------------
# The lattice, built once per world in a process


class FoamCache:
    """Lattices (``lattice.build_foam``) by the world and sizes they are built from: the
    newest ``size`` of them.

    Every execution makes its own backend, and building the paper's lattice is ~16 ms
    of each; the key is the pickled world (every field of it) with the spacing and
    radius, so a hit is the foam ``build_foam`` would build. Its arrays are made
    read-only, so no backend can change another's.
    """

    def __init__(self, size: int = 4):
        self._foams: Recent[Foam] = Recent(size)

    @property
    def hits(self) -> int:
        return self._foams.hits

    @property
    def misses(self) -> int:
        return self._foams.misses

    def get(self, world, spacing_mm: float, radius_mm: float) -> Foam:
        """``build_foam(world, spacing_mm, radius_mm)``, reused while the inputs are equal."""
        key = pickle.dumps((world, float(spacing_mm), float(radius_mm)), protocol=pickle.HIGHEST_PROTOCOL)
        found = self._foams.get(key)
        if found is not None:
            return found
        foam = build_foam(world, spacing_mm, radius_mm)
        for f in fields(foam):
            value = getattr(foam, f.name)
            for array in value if isinstance(value, tuple) else (value,):
                if isinstance(array, np.ndarray):
                    array.flags.writeable = False
        self._foams.put(key, foam)
        return foam


# This process's lattices (each process of a pool has its own).
FOAMS = FoamCache()


# --------------------------------------------------------------------------------------
# Engines by name


@dataclass(frozen=True, eq=False)
class EngineInputs:
    """What an engine is built from (millimetres, seconds)."""

    settings: SimSettings
    world: Any  # the real world (metres)
    foam: Foam  # the lattice of the world's deformable blocks
    spacing: float  # lattice spacing, mm
    radius: float  # particle contact radius, mm
    dt: float  # physics step, s
    body: np.ndarray  # the robot's (rounded) outline in its frame, counter-clockwise, mm
    pieces: list[np.ndarray]  # its convex pieces


@dataclass(frozen=True, eq=False)
class Mesh:
    """What an engine's ``positions()`` index: ``rest`` ``(n, 2)`` mm, ``triangles``
    ``(t, 3)`` counter-clockwise at rest, ``block`` ``(n,)`` block index, and one outline
    per deformable block (in ``world.deformable_blocks()`` order)."""

    rest: np.ndarray
    triangles: np.ndarray
    block: np.ndarray
    outlines: tuple[Outline, ...]


def lattice_mesh(foam: Foam) -> Mesh:
    """The ``Mesh`` of the lattice engines: outlines follow weighted boundary particles."""
    outlines = tuple(
        ParticleOutline(r, i, w, sl) for r, i, w, sl in zip(foam.outline_rest, foam.outline_idx, foam.outline_w, foam.slices)
    )
    return Mesh(foam.rest, foam.triangles, foam.block, outlines)


def loop_mesh(rest: np.ndarray, triangles: np.ndarray, block: np.ndarray, loops) -> Mesh:
    """The ``Mesh`` of a mesh engine: each block's outline is its ordered boundary loop
    (counter-clockwise vertex indices), drawn where those vertices are.

    Parameters
    ----------
    rest : ndarray, shape (n, 2)
        Vertex rest positions, mm.
    triangles : ndarray of int, shape (t, 3)
        Counter-clockwise at rest.
    block : ndarray of int, shape (n,)
        The block of each vertex (``world.deformable_blocks()`` order).
    loops : sequence of ndarray of int
        Per block, its boundary vertices in counter-clockwise order.
    """
    return Mesh(rest, triangles, block, tuple(LoopOutline(np.asarray(loop, dtype=np.int64)) for loop in loops))


def _pymunk(x: EngineInputs):
    from grc.backends.sim.pymunk_foam import PymunkFoam

    return PymunkFoam(x.settings, x.foam, x.spacing, x.radius, x.dt, x.body, x.pieces), lattice_mesh(x.foam)


def _quasistatic(x: EngineInputs):
    from grc.backends.sim.quasistatic import QuasiStaticFoam

    return QuasiStaticFoam(x.settings, x.foam, x.spacing, x.radius, x.dt, x.body), lattice_mesh(x.foam)


def _xpbd(x: EngineInputs):
    from grc.backends.sim.xpbd_foam import build_engine

    return build_engine(x)


# ``backend.sim.model`` -> factory; each imports its engine module only when chosen.
ENGINES: dict[str, Callable[[EngineInputs], tuple[Any, Mesh]]] = {
    "pymunk": _pymunk,
    "quasistatic": _quasistatic,
    "xpbd": _xpbd,
}


# --------------------------------------------------------------------------------------
# What the camera sees


def camera_view(px_per_mm: float, plane_size: tuple[float, float], margin_px: int) -> Calibration:
    """The sim camera's calibration: the map plus ``margin_px`` pixels on every side.

    Pixel ``(u, v) = px_per_m * (x, y) + margin_px``. The margin is whole pixels
    (``CameraSpec.margin_px``) so the map's pixels are exactly those at margin 0,
    shifted (cv2 rasterizes a polygon moved by whole pixels alike); at margin 0 this is
    ``Calibration.scaled``.

    Parameters
    ----------
    px_per_mm : float
        Resolution, pixels per mm.
    plane_size : (float, float)
        The map's ``(width, height)``, metres.
    margin_px : int
        The view past the map's edges on every side, pixels (>= 0).

    Returns
    -------
    Calibration
        Plane metres -> pixels; ``image_size`` is the map's plus ``2 * margin_px`` each way.

    >>> cal = camera_view(1.0, (0.24, 0.26), 10)
    >>> cal.image_size, cal.to_pixels([0.0, 0.0]).tolist(), cal.to_pixels([0.24, 0.26]).tolist()
    ((260, 280), [10.0, 10.0], [250.0, 270.0])
    """
    scaled = Calibration.scaled(px_per_mm * MM_PER_M, plane_size)
    if margin_px == 0:
        return scaled
    h = scaled.homography.copy()
    h[0, 2] = h[1, 2] = float(margin_px)
    w, ht = scaled.image_size
    return Calibration(h, (w + 2 * int(margin_px), ht + 2 * int(margin_px)))


# --------------------------------------------------------------------------------------
# The backend


class SimBackend:
    """A simulated test bed for ``scenario.real`` (see the module docstring).

    ``options`` override fields of ``scenario.backend.sim`` (e.g. ``spacing=0.005``).
    """

    name = "sim"

    def __init__(self, scenario, **options):
        settings = backend_settings(scenario, "sim", options)
        s = self.settings = settings
        self.scenario = scenario
        world, camera = scenario.real, scenario.camera
        margin_px = camera.margin_px
        self.calibration = camera_view(camera.px_per_mm, (world.width, world.height), margin_px)
        spacing, radius = s.spacing * MM_PER_M, s.radius * MM_PER_M
        foam = self._foam = FOAMS.get(world, spacing, radius)
        self.dt = s.step(
            float(foam.stiffness.max()) if len(foam.stiffness) else 1.0,
            float(foam.damping.max()) if len(foam.damping) else 1.0,
        )
        footprint = np.asarray(scenario.robot.footprint, dtype=float)
        footprint_mm = counter_clockwise(footprint * MM_PER_M)
        rounded = round_corners(footprint, s.robot_corner_radius) if s.robot_corner_radius > 0 else footprint
        body_mm = counter_clockwise(rounded * MM_PER_M)  # the physical (and drawn) outline
        self._truth_pieces = convex_pieces(footprint_mm)
        self._truth_samples = np.concatenate([sample_polygon(footprint_mm, 3.0), footprint_mm])
        reach = self._reach = float(np.max(np.linalg.norm(body_mm, axis=1)))
        self._max_speed = s.max_speed * MM_PER_M
        self._max_turn = min(s.max_turn_rate, self._max_speed / max(reach, 1e-9))
        rigid = list(world.rigid_blocks())
        self._rigid = tuple(counter_clockwise(np.asarray(b.polygon) * MM_PER_M) for b in rigid)
        self._rigid_names = tuple(b.name for b in rigid)
        try:
            factory = ENGINES[s.model]
        except KeyError:
            raise BackendError(f"sim: unknown model {s.model!r} (known: {', '.join(ENGINES)})") from None
        inputs = EngineInputs(s, world, foam, spacing, radius, self.dt, body_mm, convex_pieces(body_mm))
        self._engine, self._mesh = factory(inputs)
        self._camera = Camera(
            camera,
            self.calibration.image_size,
            self._rigid,
            [rest_outline(o, self._mesh.rest) for o in self._mesh.outlines],
            body_mm,
            margin_px=margin_px,
        )
        self._outline_cache: list[tuple[np.ndarray, np.ndarray | None] | None] = [None] * len(self._mesh.outlines)
        self._stats_cache: list[tuple | None] = [None] * len(self._mesh.outlines)
        self._block_lo = np.array([p.min(axis=0) for p in foam.polygons]).reshape(-1, 2)
        self._block_hi = np.array([p.max(axis=0) for p in foam.polygons]).reshape(-1, 2)
        self._block_boxes = [tuple(map(tuple, box)) for box in zip(self._block_lo.tolist(), self._block_hi.tolist())]
        self._total_cache: tuple[list, tuple[float, float, int]] | None = None
        blocks = np.arange(len(self._mesh.outlines))
        self._block_vertices = [np.flatnonzero(self._mesh.block == b) for b in blocks]
        owner = self._mesh.block[self._mesh.triangles[:, 0]] if len(self._mesh.triangles) else np.zeros(0, int)
        self._block_triangles = [self._mesh.triangles[owner == b] for b in blocks]
        self._ready = False
        self._closed = False
        self._rng: np.random.Generator | None = None
        self._pose = np.asarray(scenario.start, dtype=float).copy()
        self._t = 0.0

    # ---------------------------------------------------------------- contract

    def reset(self, seed: int) -> Frame:
        """Rebuild the foam at rest with the robot at the start pose, reseed every random
        source from ``seed`` (one ``numpy.random.Generator``), return the first frame."""
        self._check_open()
        self._rng = np.random.default_rng(seed)
        start = np.asarray(self.scenario.start, dtype=float)
        self._t = 0.0
        self._ready = True
        self._guarded(self._engine.reset, np.array([start[0] * MM_PER_M, start[1] * MM_PER_M, start[2]]))
        self._pose = start.copy()
        self._camera.reset(self._rng)
        self._outline_cache = [None] * len(self._mesh.outlines)
        self._stats_cache = [None] * len(self._mesh.outlines)
        self._total_cache = None
        return self.capture()

    def capture(self) -> Frame:
        """The current camera frame, the reached pose, and the geometric truth."""
        self._check_ready()
        pos = self._engine.positions()
        outlines = self._outlines(pos)
        robot = self._engine.pose()
        image = self._camera.render(outlines, robot, self._rng)
        return Frame(image=image, pose=self._pose.copy(), t=self._t, truth=self._truth(pos, outlines, robot))

    def move_to(self, pose) -> np.ndarray:
        """Drive the robot to ``pose`` (``[x, y, theta]``, m and rad) plus the actuator
        error, along the straight line in ``(x, y, theta)`` at the bounded speed; let the
        foam settle; return the pose reached (which ``Frame.pose`` reports from now on)."""
        self._check_ready()
        pose = np.asarray(pose, dtype=float)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise BackendError(f"sim: move_to needs a finite [x, y, theta], got {np.asarray(pose).tolist()!r}")
        s = self.settings
        error = np.asarray(s.actuator_bias) + self._rng.normal(0.0, 1.0, 3) * np.asarray(s.actuator_noise_std)
        target = pose + error
        current = self._engine.pose()
        goal = target[:2] * MM_PER_M
        turn = float(wrap_angle(target[2] - current[2]))
        self._check_path(current, goal, turn)
        duration = max(float(np.linalg.norm(goal - current[:2])) / self._max_speed, abs(turn) / self._max_turn)
        steps = max(1, int(math.ceil(duration / self.dt - 1e-9)))
        self._guarded(self._engine.move, goal, turn, steps)
        reached = self._engine.pose()
        theta = target[2] + float(wrap_angle(reached[2] - target[2]))  # in the command's branch
        self._pose = np.array([reached[0] / MM_PER_M, reached[1] / MM_PER_M, theta])
        return self._pose.copy()

    def close(self) -> None:
        """Release the simulation. Idempotent."""
        self._ready = False
        self._closed = True
        if hasattr(self._engine, "space"):
            self._engine.space = None

    # ---------------------------------------------------------------- plumbing

    def _guarded(self, call, *args) -> None:
        """Run an engine call, advance the clock; a guard's error stops the backend."""
        try:
            self._t += call(*args)
        except BackendError as e:
            self._ready = False  # the state is no longer trustworthy; reset() rebuilds it
            raise BackendError(f"sim: {e} (t = {self._t:.3f} s)") from None

    def _check_path(self, current: np.ndarray, goal: np.ndarray, turn: float) -> None:
        """Refuse (``BackendError``, backend stopped) a move off the map or into a rigid
        obstacle, sampled along the straight line in ``(x, y, theta)``; mm, rad."""
        world = self.scenario.real
        w, h, margin = world.width * MM_PER_M, world.height * MM_PER_M, self._reach
        if not (-margin <= goal[0] <= w + margin and -margin <= goal[1] <= h + margin):
            self._ready = False
            raise BackendError(
                f"sim: move_to target ({goal[0] / MM_PER_M:.4g}, {goal[1] / MM_PER_M:.4g}) m is off the "
                f"{world.width:g} x {world.height:g} m map"
            )
        if not self._rigid:
            return
        travel = max(float(np.linalg.norm(goal - current[:2])), abs(turn) * self._reach)
        n = max(1, int(math.ceil(travel / RIGID_SAMPLE_MM)))
        for t in np.arange(1, n + 1) / n:
            pose = np.array([*(current[:2] + t * (goal - current[:2])), current[2] + t * turn])
            pieces = [transform_points(pose, p) for p in self._truth_pieces]
            for name, poly in zip(self._rigid_names, self._rigid):
                area = overlap_area(poly, pieces)[0]
                if area > RIGID_TOLERANCE_MM2:
                    self._ready = False
                    where = [round(pose[0] / MM_PER_M, 4), round(pose[1] / MM_PER_M, 4), round(float(pose[2]), 3)]
                    raise BackendError(
                        f"sim: the robot drove into the rigid obstacle {name!r} ({area:.0f} mm^2 overlap at "
                        f"{where}): a held body cannot pass a rigid block (t = {self._t:.3f} s)"
                    )

    def _check_open(self) -> None:
        if self._closed:
            raise BackendError("sim: the backend is closed")

    def _check_ready(self) -> None:
        self._check_open()
        if not self._ready:
            raise BackendError("sim: call reset(seed) first (or again after a failure)")

    def _outlines(self, pos: np.ndarray) -> list[np.ndarray | None]:
        """Each block's deformed outline, mm; ``None`` for a block exactly at rest. A block
        whose vertices did not move since the last call (asleep) gets the same array back,
        which the camera then does not redraw."""
        rest, cache = self._mesh.rest, self._outline_cache
        out = []
        for b, o in enumerate(self._mesh.outlines):
            key = o.key(pos)
            if cache[b] is None or not np.array_equal(cache[b][0], key):
                cache[b] = (key, o.deformed(pos, rest))
            out.append(cache[b][1])
        return out

    # ---------------------------------------------------------------- truth

    def _truth(self, pos: np.ndarray, outlines: list[np.ndarray | None], pose: np.ndarray) -> dict[str, float]:
        """Validation-only geometry (module docstring): areas mm^2, lengths m; ``pose`` is
        the engine's ``[x mm, y mm, theta rad]``."""
        foam = self._foam
        pieces = [transform_points(pose, p) for p in self._truth_pieces]
        samples = transform_points(pose, self._truth_samples)
        (lo_x, lo_y), (hi_x, hi_y) = samples.min(axis=0).tolist(), samples.max(axis=0).tolist()
        penetration = depth = 0.0
        # The blocks whose bounding box meets the footprint's, in plain floats: eight
        # numpy reductions per frame cost more than the test.
        near = [b for b, ((bx0, by0), (bx1, by1)) in enumerate(self._block_boxes)
                if not (bx1 < lo_x or by1 < lo_y or bx0 > hi_x or by0 > hi_y)]
        for b in near:
            poly = foam.polygons[b]
            area, overlaps = overlap_area(poly, pieces)
            if not overlaps:
                continue
            penetration += area
            candidates = np.concatenate([samples] + overlaps)
            plo, phi = self._block_lo[b], self._block_hi[b]
            candidates = candidates[np.all((candidates >= plo) & (candidates <= phi), axis=1)]
            inside = points_in_polygon(candidates, poly)
            if inside.any():
                depth = max(depth, float(nearest_on_boundary(candidates[inside], poly)[0].max()))
        rigid = sum(overlap_area(poly, pieces)[0] for poly in self._rigid)
        compressed, disp, inverted = self._stats_total(pos, outlines)
        return {
            "penetration_mm2": float(penetration),
            "peak_penetration_m": depth / MM_PER_M,
            "max_displacement_m": float(disp) / MM_PER_M,
            "compressed_mm2": float(compressed),
            "rigid_penetration_mm2": float(rigid),
            "inverted_triangles": float(inverted),
        }

    def _stats_total(self, pos: np.ndarray, outlines: list[np.ndarray | None]) -> tuple[float, float, int]:
        """``_block_stats`` summed over the blocks (area lost, largest displacement,
        inverted triangles), in block order; reused while no block's outline changed."""
        entries = self._outline_cache
        last = self._total_cache
        if last is not None and all(a is b for a, b in zip(last[0], entries)):
            return last[1]
        compressed, disp, inverted = 0.0, 0.0, 0
        for stats in self._block_stats(pos, outlines):
            compressed += stats[0]
            disp = max(disp, stats[1])
            inverted += stats[2]
        self._total_cache = (list(entries), (compressed, disp, inverted))
        return compressed, disp, inverted

    def _block_stats(self, pos: np.ndarray, outlines: list[np.ndarray | None]) -> list[tuple[float, float, int]]:
        """Per block: area lost (mm^2), largest vertex displacement (mm), inverted
        triangles; recomputed only for blocks whose outline changed (``_outlines``)."""
        mesh, out = self._mesh, []
        for b, (outline, entry) in enumerate(zip(outlines, self._outline_cache)):
            cached = self._stats_cache[b]
            if cached is None or cached[0] is not entry:
                vertices, triangles = self._block_vertices[b], self._block_triangles[b]
                if outline is None:  # exactly at rest
                    stats = (0.0, 0.0, 0)
                else:
                    disp = np.linalg.norm(pos[vertices] - mesh.rest[vertices], axis=1)
                    flipped = np.count_nonzero(triangle_areas(pos, triangles) <= 0.0) if len(triangles) else 0
                    stats = (self._foam.area[b] - polygon_area(outline), float(disp.max()) if len(disp) else 0.0,
                             int(flipped))
                cached = self._stats_cache[b] = (entry, stats)
            out.append(cached[1])
        return out
