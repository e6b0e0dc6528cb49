"""Planar geometry for SE(2) poses and polygon footprints. Pure numpy.

Conventions used everywhere in grc:

- A pose is an array ``[x, y, theta]``: metres, metres, radians; theta counter-clockwise
  from the world x axis. Arrays of poses have shape ``(..., 3)``.
- A polygon is an ``(k, 2)`` array of vertices in metres, in order (either winding).
- A grid is indexed ``grid[iy, ix]``; cell ``(ix, iy)`` covers
  ``[ix*cell, (ix+1)*cell) x [iy*cell, (iy+1)*cell)`` and its centre is
  ``((ix + 0.5) * cell, (iy + 0.5) * cell)``.

One concept (plane geometry of poses and polygons: transforms, areas, containment,
clipping, convex pieces, triangulation, rasterized coverage), shared by the planner, the
sim and the logs, so there is one copy of each algorithm; most of its ~700 lines are
numpydoc and doctests.
"""

from __future__ import annotations

import numpy as np

TAU = 2.0 * np.pi


def wrap_angle(theta):
    """Wrap angles to ``[-pi, pi)``.

    Parameters
    ----------
    theta : float or array_like, any shape
        Angles, radians.

    Returns
    -------
    ndarray of float, same shape as ``theta``
        ``theta`` plus a multiple of ``2 pi``, radians, in ``[-pi, pi)`` (``pi`` maps to ``-pi``).
        A numpy float for a scalar input.

    Examples
    --------
    >>> float(wrap_angle(3 * np.pi / 2))
    -1.5707963267948966
    """
    return (np.asarray(theta, dtype=float) + np.pi) % TAU - np.pi


def _following(a: np.ndarray) -> np.ndarray:
    """``np.roll(a, -1, axis=0)`` (each vertex's successor), at a third of its cost."""
    return np.concatenate((a[1:], a[:1]))


def rotation(theta: float) -> np.ndarray:
    """2x2 rotation matrix for a counter-clockwise angle.

    Parameters
    ----------
    theta : float
        Angle, radians, counter-clockwise positive.

    Returns
    -------
    ndarray, shape (2, 2)
        ``[[cos, -sin], [sin, cos]]`` (dimensionless): ``rotation(theta) @ v`` rotates the column vector ``v``.
    """
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def transform_points(pose, points) -> np.ndarray:
    """Map robot-frame points to the world frame at ``pose``.

    Parameters
    ----------
    pose : array_like, shape (3,)
        Robot pose ``[x, y, theta]`` in the world frame: metres, metres, radians.
    points : array_like, shape (n, 2)
        Points in the robot frame, metres (any shape ``(..., 2)`` works).

    Returns
    -------
    ndarray, shape (n, 2)
        The points in the world frame, metres: rotated by ``theta``, then translated by ``(x, y)``.

    Examples
    --------
    >>> transform_points([1.0, 0.0, np.pi / 2], [[1.0, 0.0]]).round(12)
    array([[1., 1.]])
    """
    pose = np.asarray(pose, dtype=float)
    points = np.asarray(points, dtype=float)
    return points @ rotation(pose[2]).T + pose[:2]


def footprint_jacobian(pose, points) -> np.ndarray:
    """Jacobian of world points with respect to the pose.

    ``jac[i]`` is the ``(2, 3)`` matrix ``d p_i / d(x, y, theta)`` of the world point ``p_i`` of robot-frame
    point ``points[i]``: the first two columns are the identity, the third is the point rotated by
    ``theta + 90`` degrees (its world-frame offset from the robot's reference point, turned a quarter turn
    counter-clockwise).

    Parameters
    ----------
    pose : array_like, shape (3,)
        Robot pose ``[x, y, theta]`` in the world frame: metres, metres, radians (only ``theta`` is used).
    points : array_like, shape (n, 2)
        Points in the robot frame, metres.

    Returns
    -------
    ndarray, shape (n, 2, 3)
        Columns 0 and 1 are dimensionless (metres per metre); column 2 is metres per radian.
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
    """Unsigned area of a simple polygon (shoelace).

    Parameters
    ----------
    polygon : array_like, shape (k, 2)
        Vertices in order, either winding, any unit (``k >= 1``).

    Returns
    -------
    float
        Area, in the square of the vertices' unit (m^2 for metres, mm^2 for millimetres), >= 0.

    Examples
    --------
    >>> polygon_area([[0, 0], [2, 0], [2, 1], [0, 1]])
    2.0
    """
    p = np.asarray(polygon, dtype=float)
    x, y = p[:, 0], p[:, 1]
    # The wrap-around term by hand, not np.roll: this runs per contact piece per frame.
    return 0.5 * abs(float(x[:-1] @ y[1:] - y[:-1] @ x[1:] + x[-1] * y[0] - y[-1] * x[0]))


def points_in_polygon(points, polygon) -> np.ndarray:
    """Even-odd test of points against a polygon.

    Points exactly on an edge follow the half-open rule of the crossing test, so two
    polygons sharing an edge never both claim a point on it.

    Parameters
    ----------
    points : array_like, shape (..., 2)
        Query points, in the polygon's unit.
    polygon : array_like, shape (k, 2)
        Vertices in order, either winding.

    Returns
    -------
    ndarray of bool, shape (...)
        True where the point is inside (an odd number of edge crossings to its right).

    Examples
    --------
    >>> points_in_polygon([[0.5, 0.5], [1.5, 0.5]], [[0, 0], [1, 0], [1, 1], [0, 1]])
    array([ True, False])
    """
    pts = np.asarray(points, dtype=float)
    poly = np.asarray(polygon, dtype=float)
    x = pts[..., 0][..., None]
    y = pts[..., 1][..., None]
    x0, y0 = poly[:, 0], poly[:, 1]
    x1, y1 = _following(x0), _following(y0)
    straddles = (y0 <= y) != (y1 <= y)
    # Only edges that do not straddle the point's row divide by zero or overflow (a nearly
    # level edge far from it); ``straddles`` masks them out.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        x_cross = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    crossings = straddles & (x < x_cross)
    return (np.count_nonzero(crossings, axis=-1) % 2).astype(bool)


# --------------------------------------------------------------------------------------
# Polygon operations for the sim's contact and camera geometry (any unit; the sim uses
# millimetres). Polygons are ``(k, 2)`` arrays; "counter-clockwise" is a positive
# shoelace sum.


def counter_clockwise(polygon) -> np.ndarray:
    """The polygon with counter-clockwise winding (a float copy only if reversed).

    Parameters
    ----------
    polygon : array_like, shape (k, 2)
        Vertices in order, either winding.

    >>> counter_clockwise([[0, 0], [0, 1], [1, 0]]).tolist()
    [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]
    """
    p = np.asarray(polygon, dtype=float)
    signed = np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(p[:, 1], np.roll(p[:, 0], -1))
    return p if signed >= 0 else p[::-1].copy()


def triangle_areas(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Signed areas of index triangles, positive when counter-clockwise.

    Parameters
    ----------
    points : ndarray, shape (n, 2)
        Vertex positions.
    triangles : ndarray of int, shape (t, 3)
        Vertex indices of each triangle.

    Returns
    -------
    ndarray, shape (t,)
        Half the cross product of the two edges from the first vertex (square units).

    >>> triangle_areas(np.array([[0.0, 0], [1, 0], [0, 1]]), np.array([[0, 1, 2], [0, 2, 1]])).tolist()
    [0.5, -0.5]
    """
    a, b, c = points[triangles[:, 0]], points[triangles[:, 1]], points[triangles[:, 2]]
    return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


def nearest_on_boundary(points: np.ndarray, polygon: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance from each point to a polygon's boundary, and the nearest boundary point.

    Parameters
    ----------
    points : ndarray, shape (n, 2)
        Query points.
    polygon : ndarray, shape (k, 2)
        The closed polygon (either winding); its edges are the segments between
        consecutive vertices and from the last back to the first.

    Returns
    -------
    distance : ndarray, shape (n,)
        Unsigned distance to the nearest edge (the unit of the inputs).
    nearest : ndarray, shape (n, 2)
        The nearest boundary point of each query point.

    >>> d, q = nearest_on_boundary(np.array([[0.5, 0.2]]), rect_polygon(0, 0, 1, 1))
    >>> round(float(d[0]), 12), q.round(12).tolist()
    (0.2, [[0.5, 0.0]])
    """
    a = polygon
    e = _following(polygon) - a
    rel = points[:, None, :] - a[None, :, :]
    t = np.clip(np.einsum("nkd,kd->nk", rel, e) / np.einsum("kd,kd->k", e, e), 0.0, 1.0)
    near = a[None] + t[..., None] * e[None]
    d = np.linalg.norm(points[:, None, :] - near, axis=-1)
    k = np.argmin(d, axis=1)
    idx = np.arange(len(points))
    return d[idx, k], near[idx, k]


def is_convex(polygon: np.ndarray, tol: float = 1e-9) -> bool:
    """Whether a counter-clockwise polygon turns left (or goes straight) at every vertex.

    Parameters
    ----------
    polygon : ndarray, shape (k, 2)
        Counter-clockwise vertices.
    tol : float
        Cross products down to ``-tol`` (square units) count as straight.

    >>> is_convex(rect_polygon(0, 0, 2, 1)), is_convex(np.array([[0.0, 0], [2, 0], [1, 0.2], [1, 1]]))
    (True, False)
    """
    o = np.roll(polygon, 1, axis=0)
    b = np.roll(polygon, -1, axis=0)
    a = polygon
    cross = (a[:, 0] - o[:, 0]) * (b[:, 1] - o[:, 1]) - (a[:, 1] - o[:, 1]) * (b[:, 0] - o[:, 0])
    return bool(np.all(cross >= -tol))


def merge_convex(polygon: np.ndarray, triangles) -> list[np.ndarray]:
    """Merge a triangulation into few convex pieces (Hertel-Mehlhorn).

    Repeatedly joins two pieces that share an edge when the union stays convex. The
    pieces tile the polygon exactly and keep its winding.

    Parameters
    ----------
    polygon : ndarray, shape (k, 2)
        A simple counter-clockwise polygon.
    triangles : sequence of (int, int, int)
        A triangulation of it by vertex index, each counter-clockwise (ear clipping).

    Returns
    -------
    list of ndarray, each shape (m, 2)
        The convex pieces' vertices.

    >>> L = np.array([[0, 0], [2, 0], [2, 2], [1, 2], [1, 1], [0, 1]], dtype=float)
    >>> tris = [(5, 0, 1), (5, 1, 4), (4, 1, 2), (4, 2, 3)]
    >>> pieces = merge_convex(L, tris)
    >>> len(pieces), sum(polygon_area(p) for p in pieces)
    (2, 3.0)
    """
    pieces = [list(t) for t in triangles]
    merged = True
    while merged:
        merged = False
        for a in range(len(pieces)):
            for b in range(a + 1, len(pieces)):
                joined = _join_cycles(pieces[a], pieces[b])
                if joined is not None and is_convex(polygon[joined]):
                    pieces[a] = joined
                    del pieces[b]
                    merged = True
                    break
            if merged:
                break
    return [polygon[p] for p in pieces]


def _join_cycles(p: list[int], q: list[int]) -> list[int] | None:
    """Merge two counter-clockwise index cycles sharing an edge, or None."""
    for k in range(len(p)):
        u, v = p[k], p[(k + 1) % len(p)]
        for m in range(len(q)):
            if q[m] == v and q[(m + 1) % len(q)] == u:
                pr = p[k + 1 :] + p[: k + 1]  # v ... u
                qr = q[m + 1 :] + q[: m + 1]  # u ... v
                return pr + qr[1:-1]
    return None


def clip_convex(subject: np.ndarray, convex: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman: ``subject`` (any simple polygon) clipped by a convex polygon.

    The result's shoelace area is the exact overlap area (a concave subject may leave
    zero-width bridges, which add no area).

    Parameters
    ----------
    subject : ndarray, shape (k, 2)
        The polygon to clip, either winding.
    convex : ndarray, shape (m, 2)
        The clipping polygon, convex and counter-clockwise.

    Returns
    -------
    ndarray, shape (j, 2)
        The clipped polygon (``j`` may be 0).

    >>> square = rect_polygon(0, 0, 2, 2)
    >>> polygon_area(clip_convex(square, square + 1))
    1.0
    >>> L = np.array([[0, 0], [2, 0], [2, 2], [1, 2], [1, 1], [0, 1]], dtype=float)
    >>> polygon_area(clip_convex(L, square + 0.5)), polygon_area(clip_convex(resample_polygon(L, 0.01), square + 0.5))
    (1.75, 1.75)
    """
    subject = np.asarray(subject, dtype=float)
    if len(subject) > 24:
        return _clip_convex_many(subject, convex)
    # Short subjects: plain floats beat numpy's per-call overhead.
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


def _clip_convex_many(subject: np.ndarray, convex: np.ndarray) -> np.ndarray:
    """``clip_convex`` vectorized over the subject's vertices (long outlines)."""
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


def overlap_area(subject: np.ndarray, pieces: list[np.ndarray]) -> tuple[float, list[np.ndarray]]:
    """Area of ``subject`` inside the union of disjoint convex ``pieces``, and the overlaps.

    Parameters
    ----------
    subject : ndarray, shape (k, 2)
        Any simple polygon.
    pieces : list of ndarray
        Disjoint convex counter-clockwise polygons (``merge_convex``).

    Returns
    -------
    area : float
        The overlap area (square units).
    parts : list of ndarray
        The non-empty clipped polygons, one per overlapping piece.

    >>> overlap_area(rect_polygon(0, 0, 2, 2), [rect_polygon(1, 1, 2, 2), rect_polygon(-1, -1, 1.5, 1.5)])[0]
    1.25
    """
    total, parts = 0.0, []
    if len(subject) < 3:
        return total, parts
    lo, hi = subject.min(axis=0), subject.max(axis=0)
    for piece in pieces:
        if np.any(piece.min(axis=0) > hi) or np.any(piece.max(axis=0) < lo):
            continue
        part = clip_convex(subject, piece)
        if len(part) >= 3:
            total += polygon_area(part)
            parts.append(part)
    return total, parts


def inset_polygon(polygon: np.ndarray, d: float) -> np.ndarray:
    """A counter-clockwise polygon with every edge moved inward by ``d``.

    Vertices move along the bisectors; sharp corners are clamped (a corner moves at most
    ``d / 0.2``). Drawing the inset polygon with ``cv2.fillPoly``, which fills every pixel
    an edge touches, leaves the pixel count equal to the area (a 85 x 80 mm block: 6966
    px without, 6800 with, at 1 px/mm).

    Parameters
    ----------
    polygon : ndarray, shape (k, 2)
        Counter-clockwise vertices.
    d : float
        Inward offset (the polygon's unit); negative grows it.

    >>> inset_polygon(rect_polygon(0, 0, 4, 2), 0.5).tolist()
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


def resample_polygon(polygon: np.ndarray, step: float) -> np.ndarray:
    """The polygon's outline with a vertex at least every ``step``.

    Parameters
    ----------
    polygon : ndarray, shape (k, 2)
        Vertices in order; the original vertices are kept.
    step : float
        Longest edge of the result (the polygon's unit).

    >>> resample_polygon(rect_polygon(0, 0, 2, 1), 1.0).tolist()
    [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 1.0], [0.0, 1.0]]
    """
    out = []
    for a, b in zip(polygon, np.roll(polygon, -1, axis=0)):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        out.append(a + (np.arange(n)[:, None] / n) * (b - a))
    return np.concatenate(out)


def rect_polygon(x0: float, y0: float, width: float, height: float) -> np.ndarray:
    """Counter-clockwise rectangle ``[x0, x0+width] x [y0, y0+height]`` as a polygon.

    Parameters
    ----------
    x0, y0 : float
        Lower-left corner, any unit (the caller's: metres in the core, millimetres in the sim).
    width, height : float
        Side lengths along x and y, same unit; positive for counter-clockwise winding.

    Returns
    -------
    ndarray, shape (4, 2)
        Vertices from ``(x0, y0)``: lower-left, lower-right, upper-right, upper-left.
    """
    return np.array(
        [[x0, y0], [x0 + width, y0], [x0 + width, y0 + height], [x0, y0 + height]], dtype=float
    )


def coverage(polygon, shape: tuple[int, int], cell: float, origin=(0.0, 0.0), samples: int = 8) -> np.ndarray:
    """Fraction of each grid cell covered by a polygon.

    Area-weighted, so a rotated footprint has no holes (snapping cell centres alone
    leaves holes near 45 degrees): each cell is cut into ``samples`` horizontal strips,
    and on each strip's centre line the covered length is exact (scanline intervals of
    the even-odd rule). Parts of the polygon outside the grid are ignored.

    Parameters
    ----------
    polygon : array_like, shape (k, 2)
        Vertices in the world frame, either winding, in the unit of ``cell`` (metres in grc).
    shape : tuple of int
        Grid shape ``(ny, nx)``, cells.
    cell : float
        Side of a square cell, metres (the polygon's unit).
    origin : array_like, shape (2,)
        World position ``(x, y)`` of the grid's corner ``(0, 0)``, metres.
    samples : int
        Horizontal strips per cell (>= 1): the resolution in y; x is exact.

    Returns
    -------
    ndarray of float, shape ``shape``
        ``out[iy, ix]``: covered fraction of cell ``(ix, iy)``, dimensionless, in ``[0, 1]``.

    Examples
    --------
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
    x1, y1 = _following(x0), _following(y0)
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

    Parameters
    ----------
    polygon : array_like, shape (k, 2)
        Vertices in order, either winding, any unit (metres for the perception core,
        millimetres in the sim).
    spacing : float
        Distance between samples, the polygon's unit (> 0).

    Returns
    -------
    ndarray, shape (n, 2)
        Boundary points first (every vertex, and each edge split into ``ceil(length / spacing)`` equal
        steps, so at most ``spacing`` apart), then the interior grid points (spacing ``spacing`` from
        ``spacing / 2`` past the bounding box's lower corner, kept by :func:`points_in_polygon`), in the
        polygon's unit and frame.

    Examples
    --------
    >>> sample_polygon(rect_polygon(0, 0, 2, 1), 1.0).tolist()
    [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.5], [1.5, 0.5]]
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
    """Replace each convex or reflex corner by a rounded curve of about ``radius``.

    The physics needs rounded robot corners: sharp ones snag foam particles.

    Each corner is cut back by ``r = min(radius, half of each adjacent edge)`` along both of its edges,
    and the two cut points are joined by a quadratic Bezier curve with the corner as its control point
    (tangent to both edges; a close, short stand-in for a circular arc, exactly the arc's end points
    for a right-angle corner of radius ``r``).

    Parameters
    ----------
    polygon : array_like, shape (k, 2)
        Vertices in order, either winding, any unit (the sim passes the robot footprint in metres).
    radius : float
        Cut-back distance along each edge at every corner, the polygon's unit (metres for the sim), >= 0.
    points_per_corner : int
        Points on each corner's curve, its two ends included (>= 2 for a curve).

    Returns
    -------
    ndarray, shape (k * points_per_corner, 2)
        The rounded outline, same unit and winding; where ``r`` reaches half an edge, the end of one
        corner's curve repeats as the start of the next.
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

