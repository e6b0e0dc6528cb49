"""The foam lattice: glued foam blocks as particle lattices, and the calibrated material.

Each deformable block of the *real* world is a lattice of particles filling the block's
polygon inset by the contact radius, so the particles' contact circles reach the block's
outline. Grid neighbours are joined by structural springs, diagonal ones by shear
springs; every particle is tied to its rest position by a zero-length anchor spring (the
glue to the acrylic sheet), so blocks compress but do not shift, and recover once the
robot leaves. A material's ``stiffness`` and ``damping`` multiply the calibrated foam
(the constants below). Both lattice engines (``pymunk_foam``, ``quasistatic``) solve this
lattice; the camera draws each block's outline following its boundary particles. No
pymunk here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grc.core.errors import BackendError
from grc.core.geometry import (
    counter_clockwise,
    nearest_on_boundary,
    points_in_polygon,
    resample_polygon,
    triangle_areas,
)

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

_OUTLINE_NEIGHBOURS = 3  # boundary particles an outline point follows (inverse-distance)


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
    poly = counter_clockwise(np.asarray(polygon_mm, dtype=float))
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
    dist, near = nearest_on_boundary(pts, poly)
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
        d, q = nearest_on_boundary(pts[moving], poly)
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
        area = triangle_areas(rest, tris_arr)
        flip = area < 0
        tris_arr[flip] = tris_arr[flip][:, ::-1]
        tris_arr = tris_arr[np.abs(area) > 1e-6 * spacing**2]
    return BlockLattice(rest, boundary, structural, shear, tris_arr)



@dataclass(frozen=True, eq=False)
class Foam:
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


def build_foam(world, spacing_mm: float, radius_mm: float) -> Foam:
    """Every deformable block of ``world`` as one lattice, with its outline render data.

    Parameters
    ----------
    world : grc.core.world.World
        The real world (metres); its deformable blocks are filled, rigid ones skipped.
    spacing_mm, radius_mm : float
        Lattice spacing and particle contact radius, mm.

    Each block's outline is its true polygon resampled every ``min(2, spacing / 2)`` mm,
    each point following its ``_OUTLINE_NEIGHBOURS`` nearest boundary particles with
    inverse-square-distance weights (so the undeformed outline is the block exactly).
    """
    names, polys, rests, blocks, st, sh, tr, stiff, damp = [], [], [], [], [], [], [], [], []
    o_rest, o_idx, o_w, areas, slices = [], [], [], [], []
    offset = 0
    for bi, block in enumerate(world.deformable_blocks()):
        material = world.material_of(block)
        poly = counter_clockwise(np.asarray(block.polygon, dtype=float) * MM_PER_M)
        lat = build_lattice(poly, spacing_mm, radius_mm)
        names.append(block.name)
        polys.append(poly)
        rests.append(lat.rest)
        blocks.append(np.full(len(lat.rest), bi))
        st.append(lat.structural + offset)
        sh.append(lat.shear + offset)
        tr.append(lat.triangles + offset)
        stiff.append(material.stiffness * material.youngs_modulus / 30e3)  # E / the calibrated 30 kPa
        damp.append(material.damping)
        outline = resample_polygon(poly, min(2.0, spacing_mm / 2))
        edge = np.flatnonzero(lat.boundary) if lat.boundary.any() else np.arange(len(lat.rest))
        d = np.linalg.norm(outline[:, None, :] - lat.rest[edge][None], axis=-1)
        k = min(_OUTLINE_NEIGHBOURS, len(edge))
        nearest = np.argsort(d, axis=1, kind="stable")[:, :k]
        w = 1.0 / (np.take_along_axis(d, nearest, axis=1) ** 2 + 1e-9)
        o_rest.append(outline)
        o_idx.append(edge[nearest] + offset)
        o_w.append(w / w.sum(axis=1, keepdims=True))
        # The np.roll shoelace the logs pinned by tests/test_golden.py were made with
        # (polygon_area now sums without np.roll; the last bits differ).
        # TODO(backends): polygon_area(poly) at the next golden regeneration.
        areas.append(float(abs(np.dot(poly[:, 0], np.roll(poly[:, 1], -1)) - np.dot(poly[:, 1], np.roll(poly[:, 0], -1))) / 2.0))
        slices.append(slice(offset, offset + len(lat.rest)))
        offset += len(lat.rest)
    cat = lambda xs, shape: np.concatenate(xs) if xs else np.zeros(shape)  # noqa: E731
    rest = cat(rests, (0, 2))
    triangles = cat(tr, (0, 3)).astype(np.int64)
    return Foam(
        names=tuple(names),
        polygons=tuple(polys),
        rest=rest,
        block=cat(blocks, (0,)).astype(np.int64),
        structural=cat(st, (0, 2)).astype(np.int64),
        shear=cat(sh, (0, 2)).astype(np.int64),
        triangles=triangles,
        rest_area=triangle_areas(rest, triangles) if len(triangles) else np.zeros(0),
        stiffness=np.array(stiff, dtype=float),
        damping=np.array(damp, dtype=float),
        outline_rest=tuple(o_rest),
        outline_idx=tuple(o_idx),
        outline_w=tuple(o_w),
        area=np.array(areas, dtype=float),
        slices=tuple(slices),
    )


def check_displacement(pos: np.ndarray, foam: Foam, limit_m: float) -> None:
    """Raise ``BackendError`` naming the block if a particle is further than ``limit_m``
    (m) from rest; ``pos`` is ``(n, 2)`` mm."""
    disp = np.linalg.norm(pos - foam.rest, axis=1)
    worst = int(np.argmax(disp))
    if disp[worst] > limit_m * MM_PER_M:
        raise BackendError(
            f"foam particle of block {foam.names[foam.block[worst]]!r} is {disp[worst]:.1f} mm from rest "
            f"(max_displacement {limit_m * MM_PER_M:.0f} mm): the push is too deep or the sim exploded"
        )

