"""Triangle meshes of foam blocks (pure numpy + OpenCV's Delaunay), millimetres.

A block polygon becomes: its outline resampled at about the mesh spacing (these
vertices, in order, are the block's *boundary loop*, the deformed outline the camera
draws), plus an interior grid at the spacing, kept where it lies more than half a
spacing inside the outline (no slivers against the boundary), triangulated by
``cv2.Subdiv2D`` (Delaunay). Triangles whose centroid falls outside the polygon are
dropped, so concave blocks are not bridged. Every boundary-loop edge is checked to be a
mesh edge: the outline the camera draws is then exactly the mesh's outer boundary.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from grc.core.errors import BackendError


def ccw(polygon) -> np.ndarray:
    """The polygon ``(k, 2)`` as float, counter-clockwise.

    >>> ccw([[0, 0], [0, 1], [1, 0]]).tolist()
    [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]
    """
    p = np.asarray(polygon, dtype=float)
    return p if signed_area(p) >= 0 else p[::-1].copy()


def signed_area(polygon: np.ndarray) -> float:
    """Shoelace area of a polygon ``(k, 2)``, positive when counter-clockwise, mm^2.

    >>> signed_area(np.array([[0, 0], [2, 0], [2, 1], [0, 1]], dtype=float))
    2.0
    """
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def triangle_areas(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Signed areas ``(t,)`` of triangles ``(t, 3)`` over ``points (n, 2)``; > 0 counter-clockwise.

    >>> triangle_areas(np.array([[0., 0.], [1., 0.], [0., 1.]]), np.array([[0, 1, 2], [0, 2, 1]])).tolist()
    [0.5, -0.5]
    """
    a, b, c = points[triangles[:, 0]], points[triangles[:, 1]], points[triangles[:, 2]]
    return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


def inside(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Crossing-number test: which of ``points (n, 2)`` lie inside ``polygon (k, 2)``.

    >>> inside(np.array([[0.5, 0.5], [1.5, 0.5]]), np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)).tolist()
    [True, False]
    """
    px, py = points[:, 0:1], points[:, 1:2]
    a, b = polygon, np.roll(polygon, -1, axis=0)
    ax, ay, bx, by = a[:, 0], a[:, 1], b[:, 0], b[:, 1]
    straddle = (ay > py) != (by > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        cross_x = ax + (py - ay) * (bx - ax) / (by - ay)
    return np.count_nonzero(straddle & (px < cross_x), axis=1) % 2 == 1


def boundary_distance(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Distance ``(n,)`` from each of ``points (n, 2)`` to the outline of ``polygon (k, 2)``, mm.

    >>> boundary_distance(np.array([[0.5, 0.25]]), np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)).tolist()
    [0.25]
    """
    a = polygon
    e = np.roll(polygon, -1, axis=0) - a
    rel = points[:, None, :] - a[None]
    t = np.clip(np.einsum("nkd,kd->nk", rel, e) / np.maximum(np.einsum("kd,kd->k", e, e), 1e-300), 0.0, 1.0)
    return np.linalg.norm(rel - t[..., None] * e[None], axis=-1).min(axis=1)


def resample(polygon: np.ndarray, step: float) -> np.ndarray:
    """The outline with each edge split into equal pieces no longer than ``step``; the
    polygon's own vertices are kept (block corners stay corners).

    >>> resample(np.array([[0, 0], [20, 0], [20, 10], [0, 10]], dtype=float), 10.0).shape
    (6, 2)
    """
    out = []
    for a, b in zip(polygon, np.roll(polygon, -1, axis=0)):
        n = max(1, math.ceil(float(np.linalg.norm(b - a)) / step - 1e-9))
        out.append(a + (np.arange(n)[:, None] / n) * (b - a))
    return np.concatenate(out)


@dataclass(frozen=True, eq=False)
class BlockMesh:
    """One block's mesh, millimetres.

    ``rest``: ``(n, 2)`` vertex rest positions. ``triangles``: ``(t, 3)`` vertex indices,
    counter-clockwise at rest. ``loop``: ``(k,)`` the boundary vertices in
    counter-clockwise order (the first ``k`` rows of ``rest``). ``skin``: ``(k, 3)`` per
    boundary edge ``loop[j] -> loop[j + 1]`` the triangle on it, as ``(a, b, c)`` with
    ``a -> b`` that edge and ``c`` the third vertex (self-contact tests against these).
    """

    rest: np.ndarray
    triangles: np.ndarray
    loop: np.ndarray
    skin: np.ndarray


def mesh_block(polygon, spacing: float = 10.0) -> BlockMesh:
    """Triangulate a simple block polygon (mm) into a mesh of about ``spacing`` (mm).

    The interior grid pitch is stretched per axis so that the bounding box holds a
    whole number of cells (a rectangle's grid lines meet its resampled outline).

    >>> m = mesh_block([[0, 0], [80, 0], [80, 80], [0, 80]], 10.0)
    >>> len(m.rest), len(m.loop), len(m.triangles), float(triangle_areas(m.rest, m.triangles).sum())
    (81, 32, 128, 6400.0)
    """
    poly = ccw(polygon)
    if len(poly) < 3 or signed_area(poly) <= 0:
        raise BackendError(f"xpbd mesh: a block polygon needs 3 or more vertices and an area, got {poly.tolist()!r}")
    outline = resample(poly, spacing)
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    axes = [np.linspace(lo[d], hi[d], max(1, round((hi[d] - lo[d]) / spacing)) + 1) for d in range(2)]
    gx, gy = np.meshgrid(axes[0], axes[1])
    grid = np.stack([gx.ravel(), gy.ravel()], axis=-1)
    pitch = min(float(np.diff(a).min()) if len(a) > 1 else spacing for a in axes)
    # Half a pitch from the outline: nearer grid points would make slivers with it.
    keep = inside(grid, poly) & (boundary_distance(grid, poly) > 0.5 * pitch)
    rest = np.concatenate([outline, grid[keep]])
    triangles = _delaunay(rest, lo, hi)
    centroids = rest[triangles].mean(axis=1)
    area = triangle_areas(rest, triangles)
    triangles = triangles[inside(centroids, poly) & (np.abs(area) > 1e-6 * spacing**2)]
    flip = triangle_areas(rest, triangles) < 0
    triangles[flip] = triangles[flip][:, ::-1]
    loop = np.arange(len(outline))
    return BlockMesh(rest=rest, triangles=triangles, loop=loop, skin=_skin(loop, triangles))


def _delaunay(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Delaunay triangles ``(t, 3)`` (indices into ``points``) via ``cv2.Subdiv2D``."""
    pad = 1.0 + 0.1 * float(np.max(hi - lo))
    x0, y0 = math.floor(lo[0] - pad), math.floor(lo[1] - pad)
    rect = (x0, y0, math.ceil(hi[0] + pad) - x0, math.ceil(hi[1] + pad) - y0)
    subdiv = cv2.Subdiv2D(rect)
    # Subdiv2D keeps float32 coordinates and reports triangles as coordinates (with its
    # virtual outer vertices): map corners back to input points by their float32 values.
    for p in points:
        subdiv.insert((float(p[0]), float(p[1])))
    tris = np.asarray(subdiv.getTriangleList(), dtype=np.float64).reshape(-1, 3, 2)
    key = {(float(np.float32(p[0])), float(np.float32(p[1]))): i for i, p in enumerate(points)}
    if len(key) != len(points):
        raise BackendError("xpbd mesh: two mesh vertices coincide (a block polygon with duplicate points?)")
    out = []
    for tri in tris:
        idx = [key.get((float(np.float32(c[0])), float(np.float32(c[1]))), -1) for c in tri]
        if min(idx) >= 0:
            out.append(idx)
    return np.array(out, dtype=np.int64).reshape(-1, 3)


def _skin(loop: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """The triangle on each boundary-loop edge, ``(k, 3)`` rows ``(a, b, c)`` (module
    docstring of ``BlockMesh``). Every boundary-loop edge must be a mesh edge, or the
    drawn outline would cut through the mesh: ``BackendError``."""
    third = {}
    for a, b, c in triangles.tolist():
        third[(a, b)], third[(b, c)], third[(c, a)] = c, a, b
    edges = [(int(a), int(b)) for a, b in zip(loop, np.roll(loop, -1))]
    missing = [e for e in edges if e not in third]
    if missing:
        raise BackendError(f"xpbd mesh: {len(missing)} boundary edges are not mesh edges (first {missing[0]})")
    return np.array([(a, b, third[(a, b)]) for a, b in edges], dtype=np.int64).reshape(-1, 3)


@dataclass(frozen=True, eq=False)
class Mesh:
    """All blocks' meshes concatenated (global vertex indices), millimetres.

    ``rest`` ``(n, 2)``; ``triangles`` ``(t, 3)``; ``block`` ``(n,)`` block index per
    vertex; ``tri_block`` ``(t,)``; ``loops``: per block the boundary loop (global
    indices, counter-clockwise); ``loop_ptr`` ``(b + 1,)`` and ``loop_idx``: the loops
    as one CSR array; ``vertex_ptr`` / ``tri_ptr`` ``(b + 1,)``: each block's range of
    vertices and triangles.
    """

    rest: np.ndarray
    triangles: np.ndarray
    block: np.ndarray
    tri_block: np.ndarray
    loops: tuple[np.ndarray, ...]
    loop_ptr: np.ndarray
    loop_idx: np.ndarray
    vertex_ptr: np.ndarray
    tri_ptr: np.ndarray
    skin: np.ndarray


def build_mesh(polygons, spacing: float = 10.0) -> Mesh:
    """Mesh every block polygon (mm) and concatenate.

    >>> m = build_mesh([[[0, 0], [80, 0], [80, 80], [0, 80]], [[90, 0], [170, 0], [170, 80], [90, 80]]])
    >>> m.rest.shape, m.vertex_ptr.tolist(), int(m.loops[1][0])
    ((162, 2), [0, 81, 162], 81)
    """
    meshes = [mesh_block(p, spacing) for p in polygons]
    vptr = np.cumsum([0] + [len(m.rest) for m in meshes]).astype(np.int64)
    tptr = np.cumsum([0] + [len(m.triangles) for m in meshes]).astype(np.int64)
    loops = tuple((m.loop + vptr[b]).astype(np.int64) for b, m in enumerate(meshes))
    cat = lambda xs, shape, dtype: np.concatenate(xs).astype(dtype) if xs else np.zeros(shape, dtype)
    return Mesh(
        rest=cat([m.rest for m in meshes], (0, 2), np.float64),
        triangles=cat([m.triangles + vptr[b] for b, m in enumerate(meshes)], (0, 3), np.int64),
        block=cat([np.full(len(m.rest), b) for b, m in enumerate(meshes)], (0,), np.int64),
        tri_block=cat([np.full(len(m.triangles), b) for b, m in enumerate(meshes)], (0,), np.int64),
        loops=loops,
        loop_ptr=np.cumsum([0] + [len(lp) for lp in loops]).astype(np.int64),
        loop_idx=cat(list(loops), (0,), np.int64),
        vertex_ptr=vptr,
        tri_ptr=tptr,
        skin=cat([m.skin + vptr[b] for b, m in enumerate(meshes)], (0, 3), np.int64),
    )
