"""The sim backend: glued foam as anchored spring lattices, seen by a rendered top-down camera.

The foam
--------
Each deformable block of the *real* world is a lattice of particles filling the block's
polygon inset by the contact radius, so the particles' contact circles reach the block's
outline. Grid neighbours are joined by structural springs, diagonal ones by shear
springs; every particle is tied to its rest position by a zero-length anchor spring (the
glue to the acrylic sheet), so blocks compress but do not shift, and recover once the
robot leaves. A material's ``stiffness`` and ``damping`` multiply the calibrated foam
(module constants). Rigid obstacles have no physics (the robot is held by the PR2 and
would not stop): they are drawn, and the overlap is reported as
``Frame.truth["rigid_penetration_mm2"]``.

Two solvers for that lattice (``SimSettings.model``):

- ``pymunk`` (default, the design card's choice): particles with mass, damped springs,
  the robot a kinematic body of convex pieces with rounded corners. ``move_to`` drives
  it along the straight line in ``(x, y, theta)`` at a bounded speed, one step at a time,
  then lets the foam settle. Particles collide with the robot only. pymunk runs in mm
  and s, single-threaded (threaded spaces are not deterministic), blocks the robot does
  not touch asleep. The glue (``reseat``) keeps particles from being ploughed along
  ahead of a face. Guards stop the backend with ``BackendError`` naming the reason (the
  executor logs the run as aborted): a body faster than ``max_particle_speed`` (an
  explosion), a particle further than ``max_displacement`` from rest, a fold left in a
  block the robot has left, a particle centre inside the robot (tunnelling: the lattice
  was crushed, one-sided penetration well beyond 2 cm).
- ``quasistatic``: the same lattice linearized at rest and solved for equilibrium at each
  pose with frictionless contact (an active set over the particles the robot reaches).
  Path-independent: it cannot plough, fold, tunnel or explode, and it is faster; it has
  no dynamics and no friction.

The reached pose is the command plus the seeded actuator error (``actuator_noise_std``,
``actuator_bias``); ``move_to`` returns it and ``Frame.pose`` reports it.

The camera
----------
Ideal: pixel ``(u, v) = px_per_m * (x, y)``, pixel centres at integer coordinates. It sees
the background, rigid obstacles (the background colour at half brightness), each foam
block filled inside its *deformed outline* (the block's true polygon, resampled, each
point displaced like its nearest boundary particles, so the undeformed frame shows
exactly the real blocks), then the robot on top, occluding; then seeded Gaussian noise
(``camera.noise_std`` grey levels). Polygons are drawn inset by half a pixel, because
``cv2.fillPoly`` also fills the pixels an edge crosses: foam pixels x mm^2 per pixel
equal the foam area (within 0.6 %).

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
from dataclasses import dataclass

import cv2
import numpy as np
import pymunk
import pymunk.batch

from grc.core.frame import Frame
from grc.backends.sim.settings import SimSettings
from grc.core.frame import Calibration
from grc.core.settings import FieldError, with_overrides
from grc.core.errors import BackendError
from grc.core.geometry import points_in_polygon, polygon_area, round_corners, sample_polygon, transform_points, wrap_angle

MM_PER_M = 1000.0

# The calibrated foam, in pymunk's units: mm, s, and a mass unit (call it grams). Stable
# for 5-10 mm lattices with 4 iterations at ``stable_dt``. The prototype's shear springs
# were 16,000 (Poisson ratio 1/3): the foam then bulged out beside the robot, the camera
# saw 17 % less area lost than the overlap, and open-loop runs of the paper scenario
# crushed the lattice in passage 3 in 3 of 5 seeds (a particle tunnelled into the robot).
# At 8,000 (Poisson ratio 0.2, nearer real foam) 0 of 5 crush and the camera sees 4-10 %
# less. The anchors set how far a dent spreads: sqrt(K_STRUCTURAL / ANCHOR_K_PER_MM2)
# = 28 mm.
MASS_PER_MM2 = 0.01  # particle mass per mm^2 of foam it stands for
K_STRUCTURAL = 32_000.0  # grid-neighbour spring stiffness
K_SHEAR = 8_000.0  # diagonal-neighbour spring stiffness (see above)
SPRING_DAMPING = 100.0  # damping of both (required: undamped lattices ring and explode)
ANCHOR_K_PER_MM2 = 40.0  # zero-length glue spring to the rest position, per mm^2
ANCHOR_DAMPING_PER_MM2 = 1.2
SPACE_DAMPING = 1e-6  # velocity fraction kept after one second of free motion

_ROBOT, _CONTACT = 1, 2  # collision categories: particles collide with the robot only
_OUTLINE_NEIGHBOURS = 3  # boundary particles an outline point follows (inverse-distance)


# --------------------------------------------------------------------------------------
# Geometry helpers (pure numpy, millimetres)


def _ccw(polygon: np.ndarray) -> np.ndarray:
    """The polygon with counter-clockwise winding."""
    p = np.asarray(polygon, dtype=float)
    signed = np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(p[:, 1], np.roll(p[:, 0], -1))
    return p if signed >= 0 else p[::-1].copy()


def _area(p: np.ndarray) -> float:
    """Unsigned shoelace area of an ``(k, 2)`` polygon (``polygon_area`` without ``np.roll``)."""
    x, y = p[:, 0], p[:, 1]
    return 0.5 * abs(float(x[:-1] @ y[1:] - y[:-1] @ x[1:] + x[-1] * y[0] - y[-1] * x[0]))


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def _nearest_on_boundary(points: np.ndarray, polygon: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance from ``points (n, 2)`` to the polygon's boundary and the nearest boundary points."""
    a = polygon
    e = np.roll(polygon, -1, axis=0) - a
    rel = points[:, None, :] - a[None, :, :]
    t = np.clip(np.einsum("nkd,kd->nk", rel, e) / np.einsum("kd,kd->k", e, e), 0.0, 1.0)
    near = a[None] + t[..., None] * e[None]
    d = np.linalg.norm(points[:, None, :] - near, axis=-1)
    k = np.argmin(d, axis=1)
    idx = np.arange(len(points))
    return d[idx, k], near[idx, k]


def _side(a: np.ndarray, b: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Cross product of ``b - a`` with ``pts - a``: > 0 where points lie left of a->b."""
    return (b[0] - a[0]) * (pts[:, 1] - a[1]) - (b[1] - a[1]) * (pts[:, 0] - a[0])


def _triangulate(polygon: np.ndarray) -> list[tuple[int, int, int]]:
    """Ear-clipping triangulation of a simple counter-clockwise polygon (vertex indices)."""
    idx = list(range(len(polygon)))
    tris: list[tuple[int, int, int]] = []
    guard = 0
    while len(idx) > 3 and guard < 10 * len(polygon) ** 2:
        guard += 1
        for k in range(len(idx)):
            i, j, m = idx[k - 1], idx[k], idx[(k + 1) % len(idx)]
            a, b, c = polygon[i], polygon[j], polygon[m]
            if _cross(a, b, c) <= 1e-12:
                continue  # reflex or degenerate: not an ear
            others = [q for q in idx if q not in (i, j, m)]
            if others:
                pts = polygon[others]
                inside = (_side(a, b, pts) >= -1e-12) & (_side(b, c, pts) >= -1e-12) & (_side(c, a, pts) >= -1e-12)
                if inside.any():
                    continue
            tris.append((i, j, m))
            del idx[k]
            break
        else:
            break
    if len(idx) == 3:
        tris.append((idx[0], idx[1], idx[2]))
    return tris


def _is_convex(polygon: np.ndarray) -> bool:
    n = len(polygon)
    return all(_cross(polygon[i - 1], polygon[i], polygon[(i + 1) % n]) >= -1e-9 for i in range(n))


def convex_pieces(polygon) -> list[np.ndarray]:
    """Split a simple polygon into few convex pieces (Hertel-Mehlhorn on an ear clipping).

    The pieces tile the polygon exactly; each is counter-clockwise.

    >>> L = [[0, 0], [2, 0], [2, 2], [1, 2], [1, 1], [0, 1]]
    >>> pieces = convex_pieces(L)
    >>> len(pieces), round(sum(polygon_area(p) for p in pieces), 9)
    (2, 3.0)
    """
    poly = _ccw(np.asarray(polygon, dtype=float))
    pieces = [list(t) for t in _triangulate(poly)]
    merged = True
    while merged:
        merged = False
        for a in range(len(pieces)):
            for b in range(a + 1, len(pieces)):
                joined = _join(pieces[a], pieces[b])
                if joined is not None and _is_convex(poly[joined]):
                    pieces[a] = joined
                    del pieces[b]
                    merged = True
                    break
            if merged:
                break
    return [poly[p] for p in pieces]


def _join(p: list[int], q: list[int]) -> list[int] | None:
    """Merge two counter-clockwise index cycles sharing an edge, or None."""
    for k in range(len(p)):
        u, v = p[k], p[(k + 1) % len(p)]
        for m in range(len(q)):
            if q[m] == v and q[(m + 1) % len(q)] == u:
                pr = p[k + 1 :] + p[: k + 1]  # v ... u
                qr = q[m + 1 :] + q[: m + 1]  # u ... v
                return pr + qr[1:-1]
    return None


def _clip(subject: np.ndarray, convex: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman: ``subject`` (any simple polygon) clipped by a convex CCW polygon.

    The result's shoelace area is the exact overlap area (a concave subject may leave
    zero-width bridges, which add no area).

    >>> square = np.array([[0, 0], [2, 0], [2, 2], [0, 2]], dtype=float)
    >>> polygon_area(_clip(square, square + 1))
    1.0
    >>> L = np.array([[0, 0], [2, 0], [2, 2], [1, 2], [1, 1], [0, 1]], dtype=float)
    >>> polygon_area(_clip(L, square + 0.5)), polygon_area(_clip(_resample(L, 0.01), square + 0.5))
    (1.75, 1.75)
    """
    subject = np.asarray(subject, dtype=float)
    if len(subject) > 24:
        return _clip_many(subject, convex)
    out = [(float(x), float(y)) for x, y in subject]
    n = len(convex)
    for i in range(n):
        if not out:
            break
        ax, ay = float(convex[i][0]), float(convex[i][1])
        ex, ey = float(convex[(i + 1) % n][0]) - ax, float(convex[(i + 1) % n][1]) - ay
        inp, out = out, []
        p = inp[-1]
        sp = ex * (p[1] - ay) - ey * (p[0] - ax)
        for q in inp:
            sq = ex * (q[1] - ay) - ey * (q[0] - ax)
            if (sq >= 0) != (sp >= 0):
                t = sp / (sp - sq)
                out.append((p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])))
            if sq >= 0:
                out.append(q)
            p, sp = q, sq
    return np.array(out, dtype=float).reshape(-1, 2)


def _clip_many(subject: np.ndarray, convex: np.ndarray) -> np.ndarray:
    """``_clip`` vectorized over the subject's vertices (long outlines)."""
    out = subject
    n = len(convex)
    for i in range(n):
        if len(out) == 0:
            break
        a, b = convex[i], convex[(i + 1) % n]
        e = b - a
        side = e[0] * (out[:, 1] - a[1]) - e[1] * (out[:, 0] - a[0])  # >= 0: inside
        before = np.arange(-1, len(out) - 1)
        prev_side, prev = side[before], out[before]
        inside = side >= 0
        crosses = inside != (prev_side >= 0)
        t = np.zeros(len(out))
        t[crosses] = prev_side[crosses] / (prev_side[crosses] - side[crosses])
        # Per vertex, in order: the crossing into or out of the half-plane, then the vertex.
        points = np.empty((2 * len(out), 2))
        points[0::2] = prev + t[:, None] * (out - prev)
        points[1::2] = out
        keep = np.empty(2 * len(out), dtype=bool)
        keep[0::2] = crosses
        keep[1::2] = inside
        out = points[keep]
    return out


def _overlap_area(subject: np.ndarray, pieces: list[np.ndarray]) -> tuple[float, list[np.ndarray]]:
    """Area of ``subject`` inside the union of disjoint convex ``pieces``, and the overlaps."""
    total, parts = 0.0, []
    if len(subject) < 3:
        return total, parts
    lo, hi = subject.min(axis=0), subject.max(axis=0)
    for piece in pieces:
        if np.any(piece.min(axis=0) > hi) or np.any(piece.max(axis=0) < lo):
            continue
        part = _clip(subject, piece)
        if len(part) >= 3:
            total += _area(part)
            parts.append(part)
    return total, parts


def _inset(polygon: np.ndarray, d: float) -> np.ndarray:
    """A counter-clockwise polygon with every edge moved inward by ``d`` (vertices along
    the bisectors; sharp corners clamped). Drawing the inset polygon with
    ``cv2.fillPoly``, which fills every pixel an edge touches, leaves the pixel count
    equal to the area (a 85 x 80 mm block: 6966 px without, 6800 with, at 1 px/mm).

    >>> _inset(np.array([[0, 0], [4, 0], [4, 2], [0, 2]], dtype=float), 0.5).tolist()
    [[0.5, 0.5], [3.5, 0.5], [3.5, 1.5], [0.5, 1.5]]
    """
    e = np.empty_like(polygon)
    e[:-1] = polygon[1:] - polygon[:-1]
    e[-1] = polygon[0] - polygon[-1]
    length = np.sqrt(e[:, 0] ** 2 + e[:, 1] ** 2)
    length[length == 0] = 1.0
    n = np.empty_like(e)  # inward (left) unit normals
    n[:, 0] = -e[:, 1] / length
    n[:, 1] = e[:, 0] / length
    before = np.empty_like(n)
    before[1:] = n[:-1]
    before[0] = n[-1]
    cos = n[:, 0] * before[:, 0] + n[:, 1] * before[:, 1]
    return polygon + (n + before) * (d / np.maximum(1.0 + cos, 0.2))[:, None]


def _resample(polygon: np.ndarray, step: float) -> np.ndarray:
    """The polygon's outline with a vertex at least every ``step``."""
    out = []
    for a, b in zip(polygon, np.roll(polygon, -1, axis=0)):
        n = max(1, int(math.ceil(np.linalg.norm(b - a) / step)))
        out.append(a + (np.arange(n)[:, None] / n) * (b - a))
    return np.concatenate(out)


# --------------------------------------------------------------------------------------
# The foam lattice


@dataclass(frozen=True, eq=False)
class BlockLattice:
    """One block's lattice, millimetres.

    ``rest``: ``(n, 2)`` particle rest positions. ``boundary``: ``(n,)`` particles missing
    a grid neighbour. ``structural``, ``shear``: ``(m, 2)`` particle index pairs.
    ``triangles``: ``(t, 3)`` index triples, counter-clockwise at rest (fold detection).
    """

    rest: np.ndarray
    boundary: np.ndarray
    structural: np.ndarray
    shear: np.ndarray
    triangles: np.ndarray


def build_lattice(polygon_mm, spacing: float, radius: float) -> BlockLattice:
    """Fill a block polygon (mm) with a lattice of ``spacing`` inset by ``radius`` (mm).

    A grid over the inset bounding box, its pitch stretched so rectangles are filled
    exactly; grid points up to 0.6 pitch outside the inset polygon are pulled onto
    it (jittered blocks keep no gap), and neighbours on the grid are connected.

    >>> lat = build_lattice([[0, 0], [80, 0], [80, 80], [0, 80]], 10.0, 4.5)
    >>> lat.rest.shape, float(lat.rest.min()), float(lat.rest.max()), len(lat.structural), len(lat.shear)
    ((64, 2), 4.5, 75.5, 112, 98)
    """
    poly = _ccw(np.asarray(polygon_mm, dtype=float))
    lo, hi = poly.min(axis=0) + radius, poly.max(axis=0) - radius
    axes = []
    for d in range(2):
        span = hi[d] - lo[d]
        if span <= 0:
            axes.append(np.array([(lo[d] + hi[d]) / 2]))
        else:
            axes.append(np.linspace(lo[d], hi[d], max(1, int(round(span / spacing))) + 1))
    gx, gy = np.meshgrid(axes[0], axes[1])  # (ny, nx)
    pts = np.stack([gx.ravel(), gy.ravel()], axis=-1)
    ij = np.stack(np.meshgrid(np.arange(len(axes[0])), np.arange(len(axes[1]))), axis=-1).reshape(-1, 2)
    inside = points_in_polygon(pts, poly)
    dist, near = _nearest_on_boundary(pts, poly)
    depth = np.where(inside, dist, -dist) - radius  # signed distance to the inset outline
    keep = inside & (dist > 1e-6 * spacing) & (depth > -0.6 * spacing)
    if not keep.any():
        # A sliver thinner than two contact radii: one particle at its deepest grid point.
        keep = np.zeros(len(pts), dtype=bool)
        keep[np.argmax(np.where(inside, dist, -np.inf))] = True
    pull = keep & (depth < -1e-9)
    pts = pts.copy()
    moving = np.flatnonzero(pull)
    for _ in range(8):  # near a concave vertex one pull can land close to the other edge
        if not len(moving):
            break
        d, q = _nearest_on_boundary(pts[moving], poly)
        short = d < radius - 1e-9
        moving, d, q = moving[short], d[short], q[short]
        pts[moving] = q + radius * (pts[moving] - q) / d[:, None]
    # A pulled point that lands on top of another particle is dropped.
    for i in np.flatnonzero(pull):
        others = keep.copy()
        others[i] = False
        if others.any() and np.min(np.linalg.norm(pts[others] - pts[i], axis=1)) < 0.3 * spacing:
            keep[i] = False
    rest = pts[keep]
    ij = ij[keep]
    index = {(int(i), int(j)): k for k, (i, j) in enumerate(ij)}

    def pairs(offsets):
        out = []
        for (i, j), k in index.items():
            for di, dj in offsets:
                m = index.get((i + di, j + dj))
                if m is not None:
                    out.append((k, m))
        return np.array(out, dtype=np.int64).reshape(-1, 2)

    structural = pairs([(1, 0), (0, 1)])
    shear = pairs([(1, 1), (1, -1)])
    full = [(1, 0), (-1, 0), (0, 1), (0, -1)]
    boundary = np.array([any((i + di, j + dj) not in index for di, dj in full) for i, j in ij], dtype=bool)
    tris = []
    for (i, j), a in index.items():
        b, c, d = index.get((i + 1, j)), index.get((i + 1, j + 1)), index.get((i, j + 1))
        corners = [q for q in (a, b, c, d) if q is not None]
        if len(corners) == 4:
            tris += [(a, b, c), (a, c, d)]
        elif len(corners) == 3:
            tris.append(tuple(corners))
    tris_arr = np.array(tris, dtype=np.int64).reshape(-1, 3)
    if len(tris_arr):
        area = _signed_areas(rest, tris_arr)
        flip = area < 0
        tris_arr[flip] = tris_arr[flip][:, ::-1]
        tris_arr = tris_arr[np.abs(area) > 1e-6 * spacing**2]
    return BlockLattice(rest, boundary, structural, shear, tris_arr)


def _signed_areas(points: np.ndarray, tris: np.ndarray) -> np.ndarray:
    a, b, c = points[tris[:, 0]], points[tris[:, 1]], points[tris[:, 2]]
    return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


@dataclass(frozen=True, eq=False)
class _Foam:
    """All blocks' lattices concatenated (global particle indices), plus render data."""

    names: tuple[str, ...]
    polygons: tuple[np.ndarray, ...]  # true block polygons, mm, CCW
    rest: np.ndarray  # (n, 2)
    block: np.ndarray  # (n,) block index
    structural: np.ndarray
    shear: np.ndarray
    triangles: np.ndarray
    rest_area: np.ndarray  # (t,) rest triangle areas
    stiffness: np.ndarray  # (n_blocks,) material multipliers
    damping: np.ndarray
    outline_rest: tuple[np.ndarray, ...]  # per block (q, 2)
    outline_idx: tuple[np.ndarray, ...]  # per block (q, k) global particle indices
    outline_w: tuple[np.ndarray, ...]  # per block (q, k) weights summing to 1
    area: np.ndarray  # (n_blocks,) true polygon areas, mm^2
    slices: tuple[slice, ...]  # each block's particles in the global arrays


def _build_foam(world, spacing_mm: float, radius_mm: float) -> _Foam:
    names, polys, rests, blocks, st, sh, tr, stiff, damp = [], [], [], [], [], [], [], [], []
    o_rest, o_idx, o_w, areas, slices = [], [], [], [], []
    offset = 0
    for bi, block in enumerate(world.deformable_blocks()):
        material = world.material_of(block)
        poly = _ccw(np.asarray(block.polygon, dtype=float) * MM_PER_M)
        lat = build_lattice(poly, spacing_mm, radius_mm)
        names.append(block.name)
        polys.append(poly)
        rests.append(lat.rest)
        blocks.append(np.full(len(lat.rest), bi))
        st.append(lat.structural + offset)
        sh.append(lat.shear + offset)
        tr.append(lat.triangles + offset)
        stiff.append(material.stiffness)
        damp.append(material.damping)
        outline = _resample(poly, min(2.0, spacing_mm / 2))
        edge = np.flatnonzero(lat.boundary) if lat.boundary.any() else np.arange(len(lat.rest))
        d = np.linalg.norm(outline[:, None, :] - lat.rest[edge][None], axis=-1)
        k = min(_OUTLINE_NEIGHBOURS, len(edge))
        nearest = np.argsort(d, axis=1, kind="stable")[:, :k]
        w = 1.0 / (np.take_along_axis(d, nearest, axis=1) ** 2 + 1e-9)
        o_rest.append(outline)
        o_idx.append(edge[nearest] + offset)
        o_w.append(w / w.sum(axis=1, keepdims=True))
        areas.append(polygon_area(poly))
        slices.append(slice(offset, offset + len(lat.rest)))
        offset += len(lat.rest)
    cat = lambda xs, shape: np.concatenate(xs) if xs else np.zeros(shape)  # noqa: E731
    rest = cat(rests, (0, 2))
    triangles = cat(tr, (0, 3)).astype(np.int64)
    return _Foam(
        names=tuple(names),
        polygons=tuple(polys),
        rest=rest,
        block=cat(blocks, (0,)).astype(np.int64),
        structural=cat(st, (0, 2)).astype(np.int64),
        shear=cat(sh, (0, 2)).astype(np.int64),
        triangles=triangles,
        rest_area=_signed_areas(rest, triangles) if len(triangles) else np.zeros(0),
        stiffness=np.array(stiff, dtype=float),
        damping=np.array(damp, dtype=float),
        outline_rest=tuple(o_rest),
        outline_idx=tuple(o_idx),
        outline_w=tuple(o_w),
        area=np.array(areas, dtype=float),
        slices=tuple(slices),
    )


# --------------------------------------------------------------------------------------
# Foam engines: the same lattice, two ways of solving it


class _PymunkFoam:
    """Dynamic foam: pymunk particles and damped springs; the robot a kinematic body.

    Raises ``BackendError`` (without the time; the backend adds it) when a guard fires.
    """

    def __init__(self, settings: SimSettings, foam: _Foam, spacing: float, radius: float, dt: float,
                 body: np.ndarray, pieces: list[np.ndarray]):
        self.s, self.foam, self.spacing, self.radius, self.dt = settings, foam, spacing, radius, dt
        self.body, self.pieces = body, pieces
        self.reach = float(np.max(np.linalg.norm(body, axis=1)))
        self.speed_limit = settings.max_particle_speed * MM_PER_M
        self.space: pymunk.Space | None = None

    # ---------------------------------------------------------------- build

    def reset(self, start: np.ndarray) -> float:
        """Build the space at rest with the robot at ``start`` (mm, mm, rad); settle.
        Returns the simulated time spent, s."""
        s, foam = self.s, self.foam
        space = pymunk.Space()  # single-threaded: Space(threaded=True) is not deterministic
        space.iterations = s.iterations
        space.gravity = (0.0, 0.0)
        space.damping = SPACE_DAMPING
        if s.sleeping:
            space.sleep_time_threshold = s.sleep_time
            space.idle_speed_threshold = s.settle_speed * MM_PER_M
        area = self.spacing**2
        bodies = []
        for p in foam.rest:
            body = pymunk.Body(MASS_PER_MM2 * area, math.inf)  # particles never spin
            body.position = (float(p[0]), float(p[1]))
            shape = pymunk.Circle(body, self.radius)
            shape.filter = pymunk.ShapeFilter(categories=_CONTACT, mask=_ROBOT)
            shape.friction = s.friction
            shape.elasticity = 0.0
            space.add(body, shape)
            bodies.append(body)
        k_anchor = ANCHOR_K_PER_MM2 * area * foam.stiffness[foam.block]
        c_anchor = ANCHOR_DAMPING_PER_MM2 * area * foam.damping[foam.block]
        for i, body in enumerate(bodies):
            rest = (float(foam.rest[i, 0]), float(foam.rest[i, 1]))
            anchor = pymunk.DampedSpring(body, space.static_body, (0, 0), rest, 0.0, float(k_anchor[i]), float(c_anchor[i]))
            space.add(anchor)
        for pairs, k in ((foam.structural, K_STRUCTURAL), (foam.shear, K_SHEAR)):
            for i, j in pairs:
                b = foam.block[i]
                length = float(np.linalg.norm(foam.rest[i] - foam.rest[j]))
                space.add(pymunk.DampedSpring(bodies[i], bodies[j], (0, 0), (0, 0), length,
                                              k * foam.stiffness[b], SPRING_DAMPING * foam.damping[b]))
        robot = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        robot.position = (float(start[0]), float(start[1]))
        robot.angle = float(start[2])
        space.add(robot)
        for piece in self.pieces:
            shape = pymunk.Poly(robot, [tuple(map(float, v)) for v in piece])
            shape.filter = pymunk.ShapeFilter(categories=_ROBOT, mask=_CONTACT)
            shape.friction = 1.0  # the pair's friction is the product: settings.friction
            shape.elasticity = 0.0
            space.add(shape)
        self.space, self.robot, self.bodies = space, robot, bodies
        self.index = {body.id: i for i, body in enumerate(bodies)}
        self.ids: tuple[bytes, np.ndarray] | None = None
        self.buffer = pymunk.batch.Buffer()
        if s.sleeping:
            # Every block starts asleep, one sleep group per block; contact wakes it.
            for sl in foam.slices:
                members = bodies[sl]
                if members:
                    members[0].sleep()
                    for m in members[1:]:
                        m.sleep_with_group(members[0])
        return self._settle() * self.dt

    # ---------------------------------------------------------------- state

    def pose(self) -> np.ndarray:
        """Robot pose ``[x mm, y mm, theta rad]`` (theta continuous, not wrapped)."""
        return np.array([self.robot.position.x, self.robot.position.y, self.robot.angle])

    def positions(self) -> np.ndarray:
        """Particle positions ``(n, 2)``, mm, in lattice order (batch read, mapped by id)."""
        buf = self.buffer
        buf.clear()
        fields = pymunk.batch.BodyFields.BODY_ID | pymunk.batch.BodyFields.POSITION
        pymunk.batch.get_space_bodies(self.space, fields, buf)
        ids = bytes(memoryview(buf.int_buf()))
        xy = np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(-1, 2)
        if self.ids is None or self.ids[0] != ids:  # the order changes when blocks sleep or wake
            order = memoryview(buf.int_buf()).cast("P").tolist()
            rows = np.array([self.index.get(i, -1) for i in order], dtype=np.int64)
            self.ids = (ids, rows)
        rows = self.ids[1]
        out = np.empty_like(self.foam.rest)
        mine = rows >= 0
        out[rows[mine]] = xy[mine]
        return out

    # ---------------------------------------------------------------- motion

    def move(self, goal: np.ndarray, turn: float, steps: int) -> float:
        """Drive the robot by ``turn`` (rad) to ``goal`` (mm) in ``steps`` physics steps,
        then settle. Returns the simulated time spent, s."""
        s, body = self.s, self.robot
        start = np.array([body.position.x, body.position.y])
        velocity = (goal - start) / (steps * self.dt)
        spin = turn / (steps * self.dt)
        angle0 = body.angle
        travel = max(float(np.linalg.norm(velocity)), abs(spin) * self.reach) * self.dt  # mm per step
        every = max(1, int(0.5 * self.spacing / max(travel, 1e-9)))
        for k in range(steps):
            body.velocity = (float(velocity[0]), float(velocity[1]))
            body.angular_velocity = spin
            self._step()
            if s.reseat and (k + 1) % every == 0 and k + 1 < steps:
                self._reseat()
        body.velocity = (0.0, 0.0)
        body.angular_velocity = 0.0
        body.position = (float(goal[0]), float(goal[1]))  # exact: no drift from integration
        body.angle = angle0 + turn
        self.space.reindex_shapes_for_body(body)
        settle = 0
        if s.reseat:
            self._reseat()
        settle += self._settle()
        if s.reseat and self._reseat():
            settle += self._settle()
        self._check()
        return (steps + settle) * self.dt

    def _step(self) -> float:
        """One physics step; returns the fastest body's speed, mm/s (explosion guard)."""
        self.space.step(self.dt)
        buf = self.buffer
        buf.clear()
        pymunk.batch.get_space_bodies(self.space, pymunk.batch.BodyFields.VELOCITY, buf)
        v = np.frombuffer(buf.float_buf(), dtype=np.float64)
        speed = float(np.sqrt(np.max(v[0::2] ** 2 + v[1::2] ** 2))) if len(v) else 0.0
        if not speed < self.speed_limit:  # also catches NaN
            raise BackendError(
                f"the simulation exploded: a body moved at {speed / MM_PER_M:.3g} m/s "
                f"(max_particle_speed {self.s.max_particle_speed} m/s)"
            )
        return speed

    def _settle(self) -> int:
        """Step until every body is slower than ``settle_speed``, for at most
        ``settle_time``. Returns the steps taken."""
        settled = self.s.settle_speed * MM_PER_M
        limit = int(math.ceil(self.s.settle_time / self.dt))
        for k in range(limit):
            if self._step() < settled:
                return k + 1
        return limit

    def _reseat(self) -> int:
        """The glue (``SimSettings.reseat``); returns how many particles were put back.

        A particle whose rest position the robot covers belongs at the robot surface
        point nearest that rest position, one contact radius out. Physics can carry it
        elsewhere: ahead of a face that moves along a wall it penetrates (ploughing).
        One further than half a spacing from that place is put there, at rest. A
        particle whose centre the robot swallowed (pulled in round a corner by the
        lattice) is pushed out to the nearest surface point.
        """
        foam, r = self.foam, self.radius
        body = transform_points(self.pose(), self.body)
        lo, hi = body.min(axis=0) - r, body.max(axis=0) + r
        pos = self.positions()
        moves: list[tuple[int, np.ndarray]] = []
        cand = np.flatnonzero(np.all((foam.rest >= lo) & (foam.rest <= hi), axis=1))
        if len(cand):
            rest = foam.rest[cand]
            dist, near = _nearest_on_boundary(rest, body)
            inside = points_in_polygon(rest, body)
            covered = (inside | (dist < r)) & (dist > 1e-9)
            cand, rest, dist, near, inside = cand[covered], rest[covered], dist[covered], near[covered], inside[covered]
            outward = np.where(inside[:, None], near - rest, rest - near) / dist[:, None] if len(cand) else rest
            target = near + r * outward
            astray = np.linalg.norm(pos[cand] - target, axis=1) > 0.5 * self.spacing
            moves += list(zip(cand[astray], target[astray]))
        now = np.flatnonzero(np.all((pos >= lo) & (pos <= hi), axis=1))
        if len(now):
            swallowed = now[points_in_polygon(pos[now], body)]
            if len(swallowed):
                d, q = _nearest_on_boundary(pos[swallowed], body)
                out = (q - pos[swallowed]) / np.maximum(d, 1e-9)[:, None]
                moves += list(zip(swallowed, q + r * out))
        for i, p in moves:
            b = self.bodies[i]
            b.position = (float(p[0]), float(p[1]))
            b.velocity = (0.0, 0.0)
        return len(moves)

    # ---------------------------------------------------------------- guards

    def _check(self) -> None:
        """Displacement, fold and tunnelling guards after a move (see ``SimSettings``)."""
        s, foam = self.s, self.foam
        if not len(foam.rest):
            return
        pos = self.positions()
        if not np.all(np.isfinite(pos)):
            raise BackendError("the simulation exploded: particle positions are not finite")
        _check_displacement(pos, foam, s.max_displacement)
        body = transform_points(self.pose(), self.body)
        if s.fold_check and len(foam.triangles):
            inverted = _signed_areas(pos, foam.triangles) <= 0.0
            if inverted.any():
                folded = set(foam.block[foam.triangles[inverted, 0]].tolist()) - self._touched(pos, body)
                if folded:
                    names = ", ".join(foam.names[b] for b in sorted(folded))
                    raise BackendError(
                        f"the foam stayed folded in block(s) {names} after the robot left "
                        f"({int(inverted.sum())} lattice triangles inverted): the push was too deep"
                    )
        lo, hi = body.min(axis=0), body.max(axis=0)
        near = np.flatnonzero(np.all((pos >= lo) & (pos <= hi), axis=1))
        if len(near):
            inside = points_in_polygon(pos[near], body)
            if inside.any():
                i = near[np.flatnonzero(inside)[0]]
                raise BackendError(
                    f"a particle of block {foam.names[foam.block[i]]!r} tunnelled into the robot "
                    "(the lattice is crushed: the push is too deep for the pymunk foam; "
                    "backend.sim.model: quasistatic cannot tunnel)"
                )

    def _touched(self, pos: np.ndarray, body: np.ndarray) -> set[int]:
        """Blocks with a particle in contact with (or inside) the robot outline ``body``."""
        reach = self.radius + 1.0
        lo, hi = body.min(axis=0) - reach, body.max(axis=0) + reach
        near = np.flatnonzero(np.all((pos >= lo) & (pos <= hi), axis=1))
        if not len(near):
            return set()
        dist, _ = _nearest_on_boundary(pos[near], body)
        touching = (dist < reach) | points_in_polygon(pos[near], body)
        return set(self.foam.block[near[touching]].tolist())


def _check_displacement(pos: np.ndarray, foam: _Foam, limit_m: float) -> None:
    disp = np.linalg.norm(pos - foam.rest, axis=1)
    worst = int(np.argmax(disp))
    if disp[worst] > limit_m * MM_PER_M:
        raise BackendError(
            f"foam particle of block {foam.names[foam.block[worst]]!r} is {disp[worst]:.1f} mm from rest "
            f"(max_displacement {limit_m * MM_PER_M:.0f} mm): the push is too deep or the sim exploded"
        )


class _QuasiStaticFoam:
    """Quasi-static linear foam: the same lattice, solved for equilibrium at each pose.

    The springs are linearized at rest (a block's stiffness matrix ``K``: axial spring
    stiffness plus the anchors), so a block's displacement ``u`` for contact forces
    ``f`` is ``K^-1 f`` with ``K^-1`` precomputed per block. Frictionless contact: each
    particle the robot reaches gets one constraint ``n . u >= g`` (stay a contact radius
    outside the robot along the normal ``n`` of the surface point nearest its rest
    position); an active-set loop finds the constraints that push (``lambda >= 0``) and
    adds any particle still inside. Path-independent: the foam's shape depends on the
    robot's pose only, so it cannot plough, fold, tunnel or explode; the price is no
    dynamics and no friction.
    """

    MAX_ITERATIONS = 30

    def __init__(self, settings: SimSettings, foam: _Foam, spacing: float, radius: float, dt: float, body: np.ndarray):
        self.s, self.foam, self.radius, self.spacing, self.dt, self.body = settings, foam, radius, spacing, dt, body
        self.kinv: list[np.ndarray] = []
        area = spacing**2
        for b, sl in enumerate(foam.slices):
            rest = foam.rest[sl]
            n = len(rest)
            k = np.zeros((n, 2, n, 2))
            k[np.arange(n), :, np.arange(n), :] = ANCHOR_K_PER_MM2 * area * foam.stiffness[b] * np.eye(2)
            for pairs, ks in ((foam.structural, K_STRUCTURAL), (foam.shear, K_SHEAR)):
                mine = pairs[(pairs[:, 0] >= sl.start) & (pairs[:, 0] < sl.stop)] - sl.start
                if not len(mine):
                    continue
                i, j = mine[:, 0], mine[:, 1]
                e = rest[j] - rest[i]
                axial = np.einsum("mi,mj->mij", e, e) / np.einsum("mi,mi->m", e, e)[:, None, None]
                blocks = ks * foam.stiffness[b] * axial
                for a, c, sign in ((i, i, 1.0), (j, j, 1.0), (i, j, -1.0), (j, i, -1.0)):
                    np.add.at(k, (a, slice(None), c, slice(None)), sign * blocks)
            self.kinv.append(np.linalg.inv(k.reshape(2 * n, 2 * n)))
        self.u = np.zeros_like(foam.rest)
        self.robot = np.zeros(3)

    def reset(self, start: np.ndarray) -> float:
        self.u = np.zeros_like(self.foam.rest)
        self.robot = np.asarray(start, dtype=float).copy()
        self._solve()
        return 0.0

    def pose(self) -> np.ndarray:
        return self.robot.copy()

    def positions(self) -> np.ndarray:
        return self.foam.rest + self.u

    def move(self, goal: np.ndarray, turn: float, steps: int) -> float:
        """Put the robot at ``goal`` (mm) turned by ``turn``; solve. Returns the time the
        motion takes at the bounded speed (``steps`` physics steps), s."""
        self.robot = np.array([goal[0], goal[1], self.robot[2] + turn])
        self._solve()
        _check_displacement(self.positions(), self.foam, self.s.max_displacement)
        return steps * self.dt

    def _solve(self) -> None:
        foam, r = self.foam, self.radius
        body = transform_points(self.robot, self.body)
        lo, hi = body.min(axis=0) - r - self.spacing, body.max(axis=0) + r + self.spacing
        self.u = np.zeros_like(foam.rest)
        for b, sl in enumerate(foam.slices):
            rest = foam.rest[sl]
            near = np.flatnonzero(np.all((rest >= lo) & (rest <= hi), axis=1))
            if len(near):
                self.u[sl] = self._solve_block(b, rest, near, body)

    def _solve_block(self, b: int, rest: np.ndarray, near: np.ndarray, body: np.ndarray) -> np.ndarray:
        r, kinv = self.radius, self.kinv[b]
        normals: dict[int, np.ndarray] = {}  # particle -> (nx, ny, g): n . u >= g
        dist, q = _nearest_on_boundary(rest[near], body)
        inside = points_in_polygon(rest[near], body)
        for i, d, qi, ins in zip(near, dist, q, inside):
            if ins or d < r:
                normals[int(i)] = self._constraint(rest[i], qi, d, ins)
        u = np.zeros_like(rest)
        for _ in range(self.MAX_ITERATIONS):
            if not normals:
                return u
            idx = np.array(sorted(normals))
            con = np.array([normals[i] for i in idx])
            n, g = con[:, :2], con[:, 2]
            dofs = np.stack([2 * idx, 2 * idx + 1], axis=1).reshape(-1)
            sub = kinv[np.ix_(dofs, dofs)].reshape(len(idx), 2, len(idx), 2)
            m = np.einsum("ai,aibj,bj->ab", n, sub, n)
            lam = np.linalg.solve(m, g)
            if np.any(lam < -1e-9):
                for i in idx[lam < -1e-9]:
                    del normals[int(i)]  # pulling, not pushing: release it
                continue
            force = np.zeros(2 * len(rest))
            force[dofs] = (n * lam[:, None]).reshape(-1)
            u = (kinv @ force).reshape(-1, 2)
            # Any particle still within a contact radius of the robot gets (or updates)
            # its constraint from where it is now.
            pos = rest[near] + u[near]
            d, q = _nearest_on_boundary(pos, body)
            ins = points_in_polygon(pos, body)
            bad = ins | (d < r - 1e-3)
            if not bad.any():
                return u
            for i, di, qi, inside_now in zip(near[bad], d[bad], q[bad], ins[bad]):
                nx, ny, _ = self._constraint(pos[near == i][0], qi, di, inside_now)
                # n . (rest + u - q) >= r, linear in u: n . u >= r - n . (rest - q)
                gap = r - (nx * (rest[i, 0] - qi[0]) + ny * (rest[i, 1] - qi[1]))
                normals[int(i)] = np.array([nx, ny, gap])
        raise BackendError(
            f"the quasi-static contact solve did not converge in block {self.foam.names[b]!r} "
            f"after {self.MAX_ITERATIONS} iterations"
        )

    def _constraint(self, point: np.ndarray, q: np.ndarray, d: float, inside: bool) -> np.ndarray:
        """``[nx, ny, g]``: outward normal at surface point ``q`` for ``point`` (at
        distance ``d``, inside or not) and the normal displacement ``g`` it needs."""
        if d < 1e-9:
            return np.array([0.0, 0.0, 0.0])
        n = (q - point) / d if inside else (point - q) / d
        sigma = -d if inside else d  # signed distance of the point outside the surface
        return np.array([n[0], n[1], self.radius - sigma])


# --------------------------------------------------------------------------------------
# The backend


class SimBackend:
    """A simulated test bed for ``scenario.real`` (see the module docstring).

    ``options`` override fields of ``scenario.backend.sim`` (e.g. ``spacing=0.005``).
    """

    name = "sim"

    def __init__(self, scenario, **options):
        try:
            settings = with_overrides(scenario.backend.of("sim"), options, "backend.sim")
        except FieldError as e:
            raise BackendError(f"sim settings: {e}") from None
        s = self.settings = settings
        self.scenario = scenario
        world, camera = scenario.real, scenario.camera
        self._camera = camera
        self.calibration = Calibration.scaled(camera.px_per_mm * MM_PER_M, (world.width, world.height))
        self._px_per_mm = camera.px_per_mm
        self._spacing = s.spacing * MM_PER_M
        self._radius = s.radius * MM_PER_M
        foam = self._foam = _build_foam(world, self._spacing, self._radius)
        self.dt = s.step(
            float(foam.stiffness.max()) if len(foam.stiffness) else 1.0,
            float(foam.damping.max()) if len(foam.damping) else 1.0,
        )
        footprint = np.asarray(scenario.robot.footprint, dtype=float)
        self._footprint_mm = _ccw(footprint * MM_PER_M)
        rounded = round_corners(footprint, s.robot_corner_radius) if s.robot_corner_radius > 0 else footprint
        self._body_mm = _ccw(rounded * MM_PER_M)  # the physical (and drawn) outline
        self._body_pieces = convex_pieces(self._body_mm)
        self._truth_pieces = convex_pieces(self._footprint_mm)
        self._truth_samples = np.concatenate([sample_polygon(self._footprint_mm, 3.0), self._footprint_mm])
        reach = float(np.max(np.linalg.norm(self._body_mm, axis=1)))
        self._max_speed = s.max_speed * MM_PER_M
        self._max_turn = min(s.max_turn_rate, self._max_speed / max(reach, 1e-9))
        self._rigid = tuple(_ccw(np.asarray(b.polygon) * MM_PER_M) for b in world.rigid_blocks())
        w, h = self.calibration.image_size
        self._shape = (h, w, 3)
        self._background = np.empty(self._shape, dtype=np.uint8)
        self._background[:] = camera.background_bgr
        self._drawn: tuple | None = None
        if s.model == "quasistatic":
            self._engine = _QuasiStaticFoam(s, foam, self._spacing, self._radius, self.dt, self._body_mm)
        else:
            self._engine = _PymunkFoam(s, foam, self._spacing, self._radius, self.dt, self._body_mm, self._body_pieces)
        self._ready = False
        self._closed = False
        self._rng: np.random.Generator | None = None
        self._noise: tuple[np.ndarray, np.ndarray] | None = None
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
        if self._camera.noise_std > 0:
            bank = np.rint(self._rng.normal(0.0, self._camera.noise_std, size=2 * int(np.prod(self._shape))))
            # Split into saturating uint8 parts: image + up - down clips like the sensor.
            self._noise = (np.clip(bank, 0, 255).astype(np.uint8), np.clip(-bank, 0, 255).astype(np.uint8))
        else:
            self._noise = None
        return self.capture()

    def capture(self) -> Frame:
        """The current camera frame, the reached pose, and the geometric truth."""
        self._check_ready()
        pos = self._engine.positions()
        outlines = self._outlines(pos)
        image = self._render(outlines)
        return Frame(image=image, pose=self._pose.copy(), t=self._t, truth=self._truth(pos, outlines))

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
        if isinstance(self._engine, _PymunkFoam):
            self._engine.space = None

    # ---------------------------------------------------------------- plumbing

    def _guarded(self, call, *args) -> None:
        """Run an engine call, advance the clock; a guard's error stops the backend."""
        try:
            self._t += call(*args)
        except BackendError as e:
            self._ready = False  # the state is no longer trustworthy; reset() rebuilds it
            raise BackendError(f"sim: {e} (t = {self._t:.3f} s)") from None

    def _check_open(self) -> None:
        if self._closed:
            raise BackendError("sim: the backend is closed")

    def _check_ready(self) -> None:
        self._check_open()
        if not self._ready:
            raise BackendError("sim: call reset(seed) first (or again after a failure)")

    # ---------------------------------------------------------------- camera

    def _outlines(self, pos: np.ndarray) -> list[np.ndarray | None]:
        """Each block's deformed outline, mm; ``None`` for a block exactly at rest."""
        foam = self._foam
        u = pos - foam.rest
        return [
            rest + np.einsum("qk,qkd->qd", w, u[idx]) if u[sl].any() else None
            for rest, idx, w, sl in zip(foam.outline_rest, foam.outline_idx, foam.outline_w, foam.slices)
        ]

    def _render(self, outlines: list[np.ndarray | None]) -> np.ndarray:
        cam = self._camera
        image = self._background.copy()
        scale = self._px_per_mm * 16.0  # cv2 fixed point, shift = 4

        half = 0.5 / self._px_per_mm  # cv2.fillPoly also fills the pixels an edge crosses
        to_px = lambda poly: np.rint(poly * scale).astype(np.int32)  # noqa: E731
        if self._drawn is None:  # what does not deform, inset once
            self._drawn = (
                [to_px(_inset(p, half)) for p in self._rigid],
                [to_px(_inset(p, half)) for p in self._foam.outline_rest],
                _inset(self._body_mm, half),  # insetting commutes with moving the robot
            )
        rigid, rest, body = self._drawn
        colour = lambda c: tuple(int(v) for v in c)  # noqa: E731
        if rigid:
            cv2.fillPoly(image, rigid, colour([c // 2 for c in cam.background_bgr]), lineType=cv2.LINE_8, shift=4)
        foam = [r if o is None else to_px(_inset(o, half)) for o, r in zip(outlines, rest)]
        for poly in foam:  # one call per block: overlapping blocks must not cancel out
            cv2.fillPoly(image, [poly], colour(cam.foam_bgr), lineType=cv2.LINE_8, shift=4)
        robot = to_px(transform_points(self._engine.pose(), body))
        cv2.fillPoly(image, [robot], colour(cam.robot_bgr), lineType=cv2.LINE_8, shift=4)
        if self._noise is None:
            return image
        # A window at a random offset into the reset's noise bank: fresh noise per frame
        # without drawing h * w * 3 normals each time (5 ms at 420 x 580).
        up, down = self._noise
        n = image.size
        start = int(self._rng.integers(0, len(up) - n + 1))
        flat = image.reshape(-1, 1)
        cv2.add(flat, up[start : start + n].reshape(-1, 1), dst=flat)
        cv2.subtract(flat, down[start : start + n].reshape(-1, 1), dst=flat)
        return image

    # ---------------------------------------------------------------- truth

    def _truth(self, pos: np.ndarray, outlines: list[np.ndarray | None]) -> dict[str, float]:
        """Validation-only geometry (module docstring): areas mm^2, lengths m."""
        foam = self._foam
        pose = self._engine.pose()
        pieces = [transform_points(pose, p) for p in self._truth_pieces]
        samples = transform_points(pose, self._truth_samples)
        lo, hi = samples.min(axis=0), samples.max(axis=0)
        penetration = compressed = depth = 0.0
        for b, (poly, outline) in enumerate(zip(foam.polygons, outlines)):
            if outline is not None:
                compressed += foam.area[b] - _area(outline)
            if np.any(poly.max(axis=0) < lo) or np.any(poly.min(axis=0) > hi):
                continue
            area, overlaps = _overlap_area(poly, pieces)
            if not overlaps:
                continue
            penetration += area
            candidates = np.concatenate([samples] + overlaps)
            plo, phi = poly.min(axis=0), poly.max(axis=0)
            candidates = candidates[np.all((candidates >= plo) & (candidates <= phi), axis=1)]
            inside = points_in_polygon(candidates, poly)
            if inside.any():
                depth = max(depth, float(_nearest_on_boundary(candidates[inside], poly)[0].max()))
        rigid = sum(_overlap_area(poly, pieces)[0] for poly in self._rigid)
        disp = np.linalg.norm(pos - foam.rest, axis=1) if len(pos) else np.zeros(1)
        inverted = np.count_nonzero(_signed_areas(pos, foam.triangles) <= 0.0) if len(foam.triangles) else 0
        return {
            "penetration_mm2": float(penetration),
            "peak_penetration_m": depth / MM_PER_M,
            "max_displacement_m": float(disp.max()) / MM_PER_M,
            "compressed_mm2": float(compressed),
            "rigid_penetration_mm2": float(rigid),
            "inverted_triangles": float(inverted),
        }
