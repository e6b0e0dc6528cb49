"""Planar geometry for SE(2) poses and polygon footprints. Pure numpy.

Conventions used everywhere in grc:

- A pose is an array ``[x, y, theta]``: metres, metres, radians; theta counter-clockwise
  from the world x axis. Arrays of poses have shape ``(..., 3)``.
- A polygon is an ``(k, 2)`` array of vertices in metres, in order (either winding).
- A grid is indexed ``grid[iy, ix]``; cell ``(ix, iy)`` covers
  ``[ix*cell, (ix+1)*cell) x [iy*cell, (iy+1)*cell)`` and its centre is
  ``((ix + 0.5) * cell, (iy + 0.5) * cell)``.
"""

from __future__ import annotations

import numpy as np

TAU = 2.0 * np.pi


def wrap_angle(theta):
    """Wrap angles to ``[-pi, pi)``.

    >>> float(wrap_angle(3 * np.pi / 2))
    -1.5707963267948966
    """
    return (np.asarray(theta, dtype=float) + np.pi) % TAU - np.pi


def rotation(theta: float) -> np.ndarray:
    """2x2 rotation matrix for a counter-clockwise angle in radians."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def transform_points(pose, points) -> np.ndarray:
    """Map robot-frame points ``(n, 2)`` to the world frame at ``pose``.

    >>> transform_points([1.0, 0.0, np.pi / 2], [[1.0, 0.0]]).round(12)
    array([[1., 1.]])
    """
    pose = np.asarray(pose, dtype=float)
    points = np.asarray(points, dtype=float)
    return points @ rotation(pose[2]).T + pose[:2]


def footprint_jacobian(pose, points) -> np.ndarray:
    """Jacobian of world points with respect to the pose, shape ``(n, 2, 3)``.

    Row ``i`` is ``d p_i / d(x, y, theta)`` for robot-frame point ``points[i]``: the
    first two columns are the identity, the third is the point rotated by 90 degrees.
    """
    pose = np.asarray(pose, dtype=float)
    points = np.asarray(points, dtype=float)
    c, s = np.cos(pose[2]), np.sin(pose[2])
    px, py = points[:, 0], points[:, 1]
    jac = np.zeros((len(points), 2, 3))
    jac[:, 0, 0] = 1.0
    jac[:, 1, 1] = 1.0
    jac[:, 0, 2] = -s * px - c * py
    jac[:, 1, 2] = c * px - s * py
    return jac


def polygon_area(polygon) -> float:
    """Unsigned area of a simple polygon (shoelace), in the square of its unit.

    >>> polygon_area([[0, 0], [2, 0], [2, 1], [0, 1]])
    2.0
    """
    p = np.asarray(polygon, dtype=float)
    x, y = p[:, 0], p[:, 1]
    return float(abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) / 2.0)


def points_in_polygon(points, polygon) -> np.ndarray:
    """Even-odd test of points ``(..., 2)`` against a polygon; boolean array ``(...)``.

    Points exactly on an edge follow the half-open rule of the crossing test, so two
    polygons sharing an edge never both claim a point on it.

    >>> points_in_polygon([[0.5, 0.5], [1.5, 0.5]], [[0, 0], [1, 0], [1, 1], [0, 1]])
    array([ True, False])
    """
    pts = np.asarray(points, dtype=float)
    poly = np.asarray(polygon, dtype=float)
    x = pts[..., 0][..., None]
    y = pts[..., 1][..., None]
    x0, y0 = poly[:, 0], poly[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    straddles = (y0 <= y) != (y1 <= y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    crossings = straddles & (x < x_cross)
    return (np.count_nonzero(crossings, axis=-1) % 2).astype(bool)


def rect_polygon(x0: float, y0: float, width: float, height: float) -> np.ndarray:
    """Counter-clockwise rectangle ``[x0, x0+width] x [y0, y0+height]`` as a polygon."""
    return np.array(
        [[x0, y0], [x0 + width, y0], [x0 + width, y0 + height], [x0, y0 + height]], dtype=float
    )


def coverage(polygon, shape: tuple[int, int], cell: float, origin=(0.0, 0.0), samples: int = 8) -> np.ndarray:
    """Fraction of each grid cell covered by a polygon, in ``[0, 1]``, shape ``shape``.

    Area-weighted, so a rotated footprint has no holes (snapping cell centres alone
    leaves holes near 45 degrees): each cell is cut into ``samples`` horizontal strips,
    and on each strip's centre line the covered length is exact (scanline intervals of
    the even-odd rule). ``origin`` is the world position of the grid's corner ``(0, 0)``.

    >>> coverage(rect_polygon(0, 0, 1.5, 1), (1, 2), 1.0, samples=4).tolist()
    [[1.0, 0.5]]
    """
    ny, nx = shape
    poly = (np.asarray(polygon, dtype=float) - np.asarray(origin, dtype=float)) / cell
    out = np.zeros(shape)
    # Work only on the cells under the polygon's bounding box: blocks and footprints are
    # small next to the map.
    (cx0, cy0), (cx1, cy1) = np.floor(poly.min(axis=0)), np.ceil(poly.max(axis=0))
    ix0, iy0 = int(max(cx0, 0)), int(max(cy0, 0))
    ix1, iy1 = int(min(cx1, nx)), int(min(cy1, ny))
    if ix1 <= ix0 or iy1 <= iy0:
        return out
    ys = iy0 + (np.arange((iy1 - iy0) * samples) + 0.5) / samples
    x0, y0 = poly[:, 0], poly[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    straddles = (y0 <= ys[:, None]) != (y1 <= ys[:, None])
    with np.errstate(divide="ignore", invalid="ignore"):
        crossings = np.where(straddles, x0 + (ys[:, None] - y0) * (x1 - x0) / (y1 - y0), np.inf)
    crossings.sort(axis=1)
    pairs = int(straddles.sum(axis=1).max()) // 2
    if pairs == 0:
        return out
    starts = crossings[:, 0 : 2 * pairs : 2, None]
    ends = crossings[:, 1 : 2 * pairs : 2, None]
    lo = np.arange(ix0, ix1, dtype=float)
    with np.errstate(invalid="ignore"):
        # Unused pairs are (inf, inf): min(inf, hi) - max(inf, lo) = -inf, clipped to 0.
        covered = np.clip(np.minimum(ends, lo + 1) - np.maximum(starts, lo), 0.0, None)
    covered = np.nan_to_num(covered, nan=0.0).sum(axis=1)
    out[iy0:iy1, ix0:ix1] = covered.reshape(iy1 - iy0, samples, ix1 - ix0).mean(axis=1)
    return out


def sample_polygon(polygon, spacing: float) -> np.ndarray:
    """Points covering a polygon: its boundary every ``spacing`` and its interior on a grid.

    Used as the footprint sample points ``p_i`` at which the cost gradient is taken.
    """
    poly = np.asarray(polygon, dtype=float)
    edges = np.roll(poly, -1, axis=0) - poly
    boundary = []
    for start, edge in zip(poly, edges):
        n = max(1, int(np.ceil(np.linalg.norm(edge) / spacing)))
        t = np.arange(n)[:, None] / n
        boundary.append(start + t * edge)
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    xs = np.arange(lo[0] + spacing / 2, hi[0], spacing)
    ys = np.arange(lo[1] + spacing / 2, hi[1], spacing)
    gx, gy = np.meshgrid(xs, ys)
    grid = np.stack([gx.ravel(), gy.ravel()], axis=-1)
    interior = grid[points_in_polygon(grid, poly)]
    return np.concatenate(boundary + [interior], axis=0)


def round_corners(polygon, radius: float, points_per_corner: int = 4) -> np.ndarray:
    """Replace each convex or reflex corner by a circular arc of ``radius`` (metres).

    The physics needs rounded robot corners: sharp ones snag foam particles.
    """
    poly = np.asarray(polygon, dtype=float)
    out = []
    k = len(poly)
    for i in range(k):
        prev, cur, nxt = poly[i - 1], poly[i], poly[(i + 1) % k]
        a = prev - cur
        b = nxt - cur
        la, lb = np.linalg.norm(a), np.linalg.norm(b)
        r = min(radius, la / 2, lb / 2)
        ua, ub = a / la, b / lb
        p0, p1 = cur + ua * r, cur + ub * r
        # Quadratic Bezier through the corner: a smooth, short approximation of an arc.
        t = np.linspace(0.0, 1.0, points_per_corner)[:, None]
        out.append((1 - t) ** 2 * p0 + 2 * (1 - t) * t * cur + t**2 * p1)
    return np.concatenate(out, axis=0)


# Ear clipping for display (Foxglove fills, sim outlines); one copy for all of grc.
def triangulate(polygon) -> np.ndarray:
    """Ear-clipping triangulation of a simple polygon, ``(k, 2)`` -> ``(k - 2, 3)`` indices.

    Parameters
    ----------
    polygon : array_like
        ``(k, 2)`` vertices, either orientation. Collinear vertices yield no triangle; a
        self-intersecting polygon stops early (fewer triangles) rather than failing.

    Returns
    -------
    ndarray
        ``(t, 3)`` int vertex indices, each triangle counter-clockwise; ``t <= k - 2``.
        For a simple polygon without collinear vertices the triangles tile it exactly.

    >>> ell = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]])
    >>> triangulate(ell).shape
    (4, 3)
    >>> sum(polygon_area(ell[t]) for t in triangulate(ell))
    3.0
    """
    p = np.asarray(polygon, dtype=float).reshape(-1, 2)
    if len(p) < 3:
        return np.zeros((0, 3), dtype=int)
    x, y = p[:, 0], p[:, 1]
    signed = float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))
    idx = list(range(len(p))) if signed >= 0 else list(range(len(p)))[::-1]

    def cross(o: np.ndarray, a: np.ndarray, b: np.ndarray):
        return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])

    tris: list[tuple[int, int, int]] = []
    while len(idx) > 3:
        m = len(idx)
        for k in range(m):
            i0, i1, i2 = idx[k - 1], idx[k], idx[(k + 1) % m]
            a, b, c = p[i0], p[i1], p[i2]
            if cross(a, b, c) <= 0:
                continue  # reflex or collinear corner
            others = p[[j for j in idx if j not in (i0, i1, i2)]]
            if len(others) and np.any(
                (cross(a, b, others) >= 0) & (cross(b, c, others) >= 0) & (cross(c, a, others) >= 0)
            ):
                continue  # another vertex inside or on this ear
            tris.append((i0, i1, i2))
            del idx[k]
            break
        else:
            break  # no ear left: degenerate remainder
    if len(idx) == 3 and cross(p[idx[0]], p[idx[1]], p[idx[2]]) > 0:
        tris.append((idx[0], idx[1], idx[2]))
    return np.asarray(tris, dtype=int).reshape(-1, 3)

