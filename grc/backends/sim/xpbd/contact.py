"""Contact of the XPBD foam (numba kernels), millimetres; run inside every iteration.

- Robot polygon vs vertices: a vertex inside the (kinematic, possibly non-convex)
  robot polygon is moved to the nearest point of its outline, with Coulomb friction
  against the robot's own motion over the substep (Macklin et al. 2014's position-level
  friction: static when the tangential slip is below ``mu`` times the normal
  correction, else the slip is cut by that much).
- Robot convex corners vs block boundary edges: a corner inside a block, within
  ``depth`` of its outline, pushes the nearest boundary edge out of the way, so a
  corner cannot slip between two surface vertices (vertex tests alone would miss it).
- Self-contact: a boundary vertex inside one of its own block's skin triangles (the
  triangle on a boundary edge, not one of its own) has passed through that edge (the
  surface folding over itself where it wraps a robot corner, or where foam carried
  ahead of a flat front tucks under): it is pushed back out through the edge, shared by
  inverse mass like block-block contact. Checked every iteration. A vertex that still
  gets past a skin triangle (one crushed thin, crossed within one iteration) is inside
  some other triangle of its block: ``self_contact_deep`` (once per substep) pushes it
  out through the nearest boundary edge not its own.
- Table friction: Coulomb friction of each vertex with the table at position level
  (static and kinetic), in the last iteration before the contacts (so they keep the
  last word); see the package docstring for why it is small.
- Block vs block: a boundary vertex of one block inside another block's outline is
  pushed out through the nearest edge, the correction shared by inverse mass between
  the vertex and the edge's two vertices, so squeezed neighbours touch instead of
  interpenetrating.

Polygons and loops are counter-clockwise, so an edge ``a -> b`` has its outward
normal on its right: ``(e_y, -e_x) / |e|``.
"""

from __future__ import annotations

import math

import numpy as np

from grc.core.jit import cached_njit

# Vertices are put this far outside the robot (mm): a vertex left exactly on an edge
# would test inside or outside by round-off.
SKIN = 1e-3
# Self-contact's grid: at most GRID x GRID cells per block (a block 640 mm across at 10 mm).
GRID = 64
MAX_CELLS = GRID * GRID


def self_contact_work(longest_loop: int) -> np.ndarray:
    """Scratch space for ``self_contact``: cell counts and fill pointers, triangle boxes
    for loops up to ``longest_loop`` edges, and room for each skin triangle in 16 cells
    (more is allocated when needed)."""
    return np.zeros(2 * (MAX_CELLS + 1) + 4 * longest_loop + 16 * longest_loop, dtype=np.int64)


@cached_njit()
def transform(local, pose, out):
    """``out = R(pose[2]) local + pose[:2]`` for ``local (k, 2)``."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    for i in range(local.shape[0]):
        out[i, 0] = c * local[i, 0] - s * local[i, 1] + pose[0]
        out[i, 1] = s * local[i, 0] + c * local[i, 1] + pose[1]


@cached_njit()
def in_polygon(px, py, poly):
    """Crossing-number point-in-polygon for ``poly (k, 2)``."""
    k = poly.shape[0]
    inside = False
    j = k - 1
    for i in range(k):
        ay, by = poly[j, 1], poly[i, 1]
        if (ay > py) != (by > py):
            xc = poly[j, 0] + (py - ay) * (poly[i, 0] - poly[j, 0]) / (by - ay)
            if px < xc:
                inside = not inside
        j = i
    return inside


@cached_njit()
def in_loop(px, py, x, idx, start, stop):
    """Point-in-polygon for the loop ``x[idx[start:stop]]``."""
    inside = False
    j = idx[stop - 1]
    for k in range(start, stop):
        i = idx[k]
        ay, by = x[j, 1], x[i, 1]
        if (ay > py) != (by > py):
            xc = x[j, 0] + (py - ay) * (x[i, 0] - x[j, 0]) / (by - ay)
            if px < xc:
                inside = not inside
        j = i
    return inside


@cached_njit()
def nearest_on_polygon(px, py, poly):
    """Nearest outline point of ``poly (k, 2)`` to ``(px, py)``: ``(qx, qy, dist, edge)``
    (edge ``e`` runs from vertex ``e`` to ``e + 1``)."""
    k = poly.shape[0]
    best, bx, by, be = 1e300, 0.0, 0.0, 0
    for e in range(k):
        ax, ay = poly[e, 0], poly[e, 1]
        ex, ey = poly[(e + 1) % k, 0] - ax, poly[(e + 1) % k, 1] - ay
        ll = ex * ex + ey * ey
        t = ((px - ax) * ex + (py - ay) * ey) / ll if ll > 0.0 else 0.0
        t = min(1.0, max(0.0, t))
        qx, qy = ax + t * ex, ay + t * ey
        d2 = (px - qx) ** 2 + (py - qy) ** 2
        if d2 < best:
            best, bx, by, be = d2, qx, qy, e
    return bx, by, math.sqrt(best), be


@cached_njit()
def nearest_on_loop(px, py, x, idx, start, stop):
    """Nearest edge of the loop ``x[idx[start:stop]]``: ``(dist, t, k)``: the edge from
    ``idx[k]`` to the next loop vertex, ``t`` in [0, 1] along it."""
    best, bt, bk = 1e300, 0.0, start
    for k in range(start, stop):
        i = idx[k]
        j = idx[k + 1] if k + 1 < stop else idx[start]
        ax, ay = x[i, 0], x[i, 1]
        ex, ey = x[j, 0] - ax, x[j, 1] - ay
        ll = ex * ex + ey * ey
        t = ((px - ax) * ex + (py - ay) * ey) / ll if ll > 0.0 else 0.0
        t = min(1.0, max(0.0, t))
        d2 = (px - ax - t * ex) ** 2 + (py - ay - t * ey) ** 2
        if d2 < best:
            best, bt, bk = d2, t, k
    return math.sqrt(best), bt, bk


@cached_njit()
def robot_vertices(x, xp, w, mass, active, robot, pose, pose_prev, friction, force, held):
    """Push active vertices out of the robot polygon ``robot (k, 2)`` (world, at
    ``pose``), with Coulomb friction ``friction[i]`` against the robot's motion since
    ``pose_prev``; sets ``held[i] = True`` for each vertex moved. Adds ``mass *
    correction`` to ``force[0:2]`` (kg mm; the caller divides by ``h^2``) and its moment
    about the robot's origin to ``force[2]``. Returns how many were deeper than ``SKIN``."""
    unresolved = 0
    lox, loy, hix, hiy = 1e300, 1e300, -1e300, -1e300
    for e in range(robot.shape[0]):
        lox, loy = min(lox, robot[e, 0]), min(loy, robot[e, 1])
        hix, hiy = max(hix, robot[e, 0]), max(hiy, robot[e, 1])
    k = robot.shape[0]
    c1, s1 = math.cos(pose[2]), math.sin(pose[2])
    c0, s0 = math.cos(pose_prev[2]), math.sin(pose_prev[2])
    for n in range(active.shape[0]):
        i = active[n]
        px, py = x[i, 0], x[i, 1]
        if w[i] == 0.0 or px < lox or px > hix or py < loy or py > hiy:
            continue
        if not in_polygon(px, py, robot):
            continue
        qx, qy, dn, e = nearest_on_polygon(px, py, robot)
        if dn > SKIN:
            unresolved += 1
        ex, ey = robot[(e + 1) % k, 0] - robot[e, 0], robot[(e + 1) % k, 1] - robot[e, 1]
        le = math.sqrt(ex * ex + ey * ey)
        nx, ny = ey / le, -ex / le
        qx, qy = qx + SKIN * nx, qy + SKIN * ny
        x[i, 0], x[i, 1] = qx, qy
        # Where the robot's material point now at q was at the start of the substep.
        lx = c1 * (qx - pose[0]) + s1 * (qy - pose[1])
        ly = -s1 * (qx - pose[0]) + c1 * (qy - pose[1])
        q0x = c0 * lx - s0 * ly + pose_prev[0]
        q0y = s0 * lx + c0 * ly + pose_prev[1]
        rx = (qx - xp[i, 0]) - (qx - q0x)
        ry = (qy - xp[i, 1]) - (qy - q0y)
        rn = rx * nx + ry * ny
        tx, ty = rx - rn * nx, ry - rn * ny
        lt = math.sqrt(tx * tx + ty * ty)
        if lt > 0.0:
            cut = 1.0 if lt <= friction[i] * dn else friction[i] * dn / lt
            x[i, 0] -= cut * tx
            x[i, 1] -= cut * ty
        dx, dy = x[i, 0] - px, x[i, 1] - py
        x[i, 0], x[i, 1] = px, py
        _shift(x, mass, i, dx, dy, qx, qy, pose, force)
        held[i] = True
    return unresolved


@cached_njit()
def robot_corners(x, w, mass, corners, loop_ptr, loop_idx, blocks, box, depth, pose, force, held):
    """Convex robot ``corners (c, 2)`` (world) push the nearest boundary edge of any
    active block (``blocks``) they are inside, when within ``depth`` of it (and mark
    the edge's vertices ``held``). ``box``
    ``(b, 4)``: each block's current ``lo_x, lo_y, hi_x, hi_y``. Returns how many
    corners were deeper than ``SKIN``."""
    unresolved = 0
    for c in range(corners.shape[0]):
        px, py = corners[c, 0], corners[c, 1]
        for m in range(blocks.shape[0]):
            b = blocks[m]
            if px < box[b, 0] or px > box[b, 2] or py < box[b, 1] or py > box[b, 3]:
                continue
            s0, s1 = loop_ptr[b], loop_ptr[b + 1]
            if not in_loop(px, py, x, loop_idx, s0, s1):
                continue
            d, t, k = nearest_on_loop(px, py, x, loop_idx, s0, s1)
            if d > depth:
                continue
            ia = loop_idx[k]
            ib = loop_idx[k + 1] if k + 1 < s1 else loop_idx[s0]
            ex, ey = x[ib, 0] - x[ia, 0], x[ib, 1] - x[ia, 1]
            le = math.sqrt(ex * ex + ey * ey)
            if le <= 0.0:
                continue
            nx, ny = ey / le, -ex / le
            s = nx * (px - x[ia, 0] - t * ex) + ny * (py - x[ia, 1] - t * ey)  # < 0 inside
            if s >= 0.0:
                continue
            den = w[ia] * (1.0 - t) ** 2 + w[ib] * t * t
            if den <= 0.0:
                continue
            g = s / den
            _shift(x, mass, ia, w[ia] * (1.0 - t) * g * nx, w[ia] * (1.0 - t) * g * ny, px, py, pose, force)
            _shift(x, mass, ib, w[ib] * t * g * nx, w[ib] * t * g * ny, px, py, pose, force)
            held[ia] = True
            held[ib] = True
            if s < -SKIN:
                unresolved += 1
    return unresolved


@cached_njit()
def _shift(x, mass, i, dx, dy, px, py, pose, force):
    """Move vertex ``i`` by ``(dx, dy)`` on behalf of the robot touching it at ``(px, py)``."""
    x[i, 0] += dx
    x[i, 1] += dy
    force[0] += mass[i] * dx
    force[1] += mass[i] * dy
    force[2] += mass[i] * ((px - pose[0]) * dy - (py - pose[1]) * dx)


@cached_njit()
def _separate(x, w, i, ia, ib, t, s, nx, ny):
    """Move vertex ``i`` and the edge ``ia``-``ib`` (at ``t`` along it) apart along the
    edge normal ``(nx, ny)`` by the signed gap ``s`` (< 0: overlapping), split by inverse
    masses ``w``; False (nothing moved) when every one is pinned."""
    den = w[i] + w[ia] * (1.0 - t) ** 2 + w[ib] * t * t
    if den <= 0.0:
        return False
    g = -s / den
    x[i, 0] += w[i] * g * nx
    x[i, 1] += w[i] * g * ny
    x[ia, 0] -= w[ia] * (1.0 - t) * g * nx
    x[ia, 1] -= w[ia] * (1.0 - t) * g * ny
    x[ib, 0] -= w[ib] * t * g * nx
    x[ib, 1] -= w[ib] * t * g * ny
    return True


@cached_njit()
def block_pairs(x, w, loop_ptr, loop_idx, pairs, box):
    """Block-vs-block contact for each ``pairs (p, 2)`` of blocks: boundary vertices of
    either inside the other's outline are pushed out through the nearest edge. Returns
    how many were deeper than ``SKIN``."""
    unresolved = 0
    for p in range(pairs.shape[0]):
        for side in range(2):
            a, b = pairs[p, side], pairs[p, 1 - side]
            s0, s1 = loop_ptr[b], loop_ptr[b + 1]
            for k in range(loop_ptr[a], loop_ptr[a + 1]):
                i = loop_idx[k]
                px, py = x[i, 0], x[i, 1]
                if px < box[b, 0] or px > box[b, 2] or py < box[b, 1] or py > box[b, 3]:
                    continue
                if not in_loop(px, py, x, loop_idx, s0, s1):
                    continue
                _, t, e = nearest_on_loop(px, py, x, loop_idx, s0, s1)
                ia = loop_idx[e]
                ib = loop_idx[e + 1] if e + 1 < s1 else loop_idx[s0]
                ex, ey = x[ib, 0] - x[ia, 0], x[ib, 1] - x[ia, 1]
                le = math.sqrt(ex * ex + ey * ey)
                if le <= 0.0:
                    continue
                nx, ny = ey / le, -ex / le
                s = nx * (px - x[ia, 0] - t * ex) + ny * (py - x[ia, 1] - t * ey)
                if s >= 0.0:
                    continue
                if _separate(x, w, i, ia, ib, t, s, nx, ny) and s < -SKIN:
                    unresolved += 1
    return unresolved


@cached_njit()
def _bin_triangles(x, tris, start, n, lox, loy, cw, ch, nx_c, ny_c, count, fill, boxes, spare):
    """Counting sort of triangles ``tris[start:start + n]`` into the cells of an ``nx_c x
    ny_c`` grid (origin ``lox, loy``, cells ``cw x ch`` mm) that their boxes cover. Fills
    ``count`` (prefix sums: cell ``q``'s members are ``members[count[q]:count[q + 1]]``)
    and returns ``members``, the triangles' row indices in ``tris``: in ``spare`` when it
    has room. ``fill`` and ``boxes`` (``(>= n, 4)``) are scratch."""
    cells = nx_c * ny_c
    count[:cells + 1] = 0
    for e in range(n):
        ia, ib, ic = tris[start + e, 0], tris[start + e, 1], tris[start + e, 2]
        c0 = int((min(x[ia, 0], x[ib, 0], x[ic, 0]) - lox) / cw)
        c1 = int((max(x[ia, 0], x[ib, 0], x[ic, 0]) - lox) / cw)
        r0 = int((min(x[ia, 1], x[ib, 1], x[ic, 1]) - loy) / ch)
        r1 = int((max(x[ia, 1], x[ib, 1], x[ic, 1]) - loy) / ch)
        boxes[e, 0], boxes[e, 1], boxes[e, 2], boxes[e, 3] = c0, min(c1, nx_c - 1), r0, min(r1, ny_c - 1)
        for r in range(r0, boxes[e, 3] + 1):
            for c in range(c0, boxes[e, 1] + 1):
                count[r * nx_c + c + 1] += 1
    for q in range(cells):
        count[q + 1] += count[q]
    fill[:cells] = count[:cells]
    members = spare if count[cells] <= spare.shape[0] else np.empty(count[cells], dtype=np.int64)
    for e in range(n):
        for r in range(boxes[e, 2], boxes[e, 3] + 1):
            for c in range(boxes[e, 0], boxes[e, 1] + 1):
                members[fill[r * nx_c + c]] = start + e
                fill[r * nx_c + c] += 1
    return members


@cached_njit()
def self_contact(x, w, loop_ptr, loop_idx, skin, blocks, cell, work):
    """Self-contact of each of ``blocks`` (module docstring): every boundary vertex
    against its block's ``skin`` triangles ``(a, b, c)`` (rows ``loop_ptr[b]:loop_ptr[b +
    1]``, ``a -> b`` the boundary edge); a vertex inside one is pushed out through
    ``a -> b`` to ``SKIN`` outside it. The triangles are binned per block in a grid of
    ``cell`` mm (by their boxes), so each vertex tests only its cell's few. ``work``:
    a scratch ``int64`` array (``self_contact_work``), so the solver's hot loop does not
    allocate. Returns the number of corrections of vertices deeper than ``SKIN``
    (one put ``SKIN`` outside and nudged back in by round-off is not counted)."""
    fixed = 0
    n_max = (work.shape[0] - 2 * (MAX_CELLS + 1)) // 20
    count = work[:MAX_CELLS + 1]
    fill = work[MAX_CELLS + 1:2 * (MAX_CELLS + 1)]
    boxes = work[2 * (MAX_CELLS + 1):2 * (MAX_CELLS + 1) + 4 * n_max].reshape(n_max, 4)
    spare = work[2 * (MAX_CELLS + 1) + 4 * n_max:]
    for m in range(blocks.shape[0]):
        blk = blocks[m]
        s0, s1 = loop_ptr[blk], loop_ptr[blk + 1]
        n = s1 - s0
        lox, loy, hix, hiy = 1e300, 1e300, -1e300, -1e300
        for k in range(s0, s1):
            i = loop_idx[k]
            lox, loy = min(lox, x[i, 0]), min(loy, x[i, 1])
            hix, hiy = max(hix, x[i, 0]), max(hiy, x[i, 1])
        for e in range(s0, s1):  # third vertices are interior or boundary: inside the loop's box
            ic = skin[e, 2]
            lox, loy = min(lox, x[ic, 0]), min(loy, x[ic, 1])
            hix, hiy = max(hix, x[ic, 0]), max(hiy, x[ic, 1])
        nx_c = min(GRID, int((hix - lox) / cell) + 1)
        ny_c = min(GRID, int((hiy - loy) / cell) + 1)
        cw, ch = (hix - lox) / nx_c + 1e-9, (hiy - loy) / ny_c + 1e-9
        # Counting sort of the skin triangles into the cells their boxes cover.
        if n > n_max:
            boxes = np.empty((n, 4), dtype=np.int64)
        members = _bin_triangles(x, skin, s0, n, lox, loy, cw, ch, nx_c, ny_c, count, fill, boxes, spare)
        for k in range(s0, s1):
            i = loop_idx[k]
            if w[i] == 0.0:
                continue
            px, py = x[i, 0], x[i, 1]
            c = min(nx_c - 1, max(0, int((px - lox) / cw)))
            r = min(ny_c - 1, max(0, int((py - loy) / ch)))
            q = r * nx_c + c
            for j in range(count[q], count[q + 1]):
                e = members[j]
                ia, ib, ic = skin[e, 0], skin[e, 1], skin[e, 2]
                if i == ia or i == ib or i == ic:
                    continue
                ax, ay, bx, by, cx, cy = x[ia, 0], x[ia, 1], x[ib, 0], x[ib, 1], x[ic, 0], x[ic, 1]
                # Inside the counter-clockwise triangle: left of all three edges.
                ex, ey = bx - ax, by - ay
                if ex * (py - ay) - ey * (px - ax) <= 0.0:
                    continue
                if (cx - bx) * (py - by) - (cy - by) * (px - bx) <= 0.0:
                    continue
                if (ax - cx) * (py - cy) - (ay - cy) * (px - cx) <= 0.0:
                    continue
                le = math.sqrt(ex * ex + ey * ey)
                if le <= 0.0:
                    continue
                nx, ny = ey / le, -ex / le  # outward
                t = min(1.0, max(0.0, ((px - ax) * ex + (py - ay) * ey) / (le * le)))
                s = nx * (px - ax - t * ex) + ny * (py - ay - t * ey) - SKIN  # < 0 inside
                if not _separate(x, w, i, ia, ib, t, s, nx, ny):
                    continue
                px, py = x[i, 0], x[i, 1]
                if s < -2.0 * SKIN:
                    fixed += 1
    return fixed


@cached_njit()
def table_friction(x, xp, w, active, limit):
    """Coulomb friction with the table at position level (Macklin et al. 2014's
    contact friction, the table as the contact): a vertex that moved less than
    ``limit[i]`` (mm) over the substep is put back (static), one that moved more has
    its slip cut by that much (kinetic). ``limit = mu N h^2 / m``: the friction force's
    displacement over the substep, for the normal load ``N`` and the simulated mass
    ``m`` of the vertex."""
    for k in range(active.shape[0]):
        i = active[k]
        if w[i] == 0.0 or limit[i] <= 0.0:
            continue
        dx, dy = x[i, 0] - xp[i, 0], x[i, 1] - xp[i, 1]
        slip = math.sqrt(dx * dx + dy * dy)
        keep = max(0.0, slip - limit[i]) / slip if slip > 0.0 else 0.0
        x[i, 0] = xp[i, 0] + keep * dx
        x[i, 1] = xp[i, 1] + keep * dy


def convex_corners(polygon: np.ndarray) -> np.ndarray:
    """Indices of the convex vertices of a counter-clockwise polygon ``(k, 2)``.

    >>> L = np.array([[0, 0], [2, 0], [2, 2], [1, 2], [1, 1], [0, 1]], dtype=float)
    >>> convex_corners(L).tolist()
    [0, 1, 2, 3, 5]
    """
    a, b, c = np.roll(polygon, 1, axis=0), polygon, np.roll(polygon, -1, axis=0)
    cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - b[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - b[:, 0])
    return np.flatnonzero(cross > 0)


@cached_njit()
def self_contact_deep(x, w, loop_ptr, loop_idx, tri, tri_ptr, blocks, cell):
    """Self-contact past the skin: a boundary vertex of one of ``blocks`` inside any
    triangle of its own block that is not one of its own (it crossed the skin, or a skin
    triangle crushed thin, within one iteration) is pushed out through the nearest
    boundary edge not its own, to ``SKIN`` outside it, shared by inverse mass. The
    block's triangles ``tri[tri_ptr[b]:tri_ptr[b + 1]]`` are binned in a grid of
    ``cell`` mm. Returns the number of corrections of vertices deeper than ``SKIN``."""
    fixed = 0
    for m in range(blocks.shape[0]):
        blk = blocks[m]
        s0, s1 = loop_ptr[blk], loop_ptr[blk + 1]
        t0, t1 = tri_ptr[blk], tri_ptr[blk + 1]
        nt = t1 - t0
        lox, loy, hix, hiy = 1e300, 1e300, -1e300, -1e300
        for t in range(t0, t1):
            for q in range(3):
                i = tri[t, q]
                lox, loy = min(lox, x[i, 0]), min(loy, x[i, 1])
                hix, hiy = max(hix, x[i, 0]), max(hiy, x[i, 1])
        nx_c = min(GRID, int((hix - lox) / cell) + 1)
        ny_c = min(GRID, int((hiy - loy) / cell) + 1)
        cw, ch = (hix - lox) / nx_c + 1e-9, (hiy - loy) / ny_c + 1e-9
        cells = nx_c * ny_c
        count, fill = np.empty(cells + 1, dtype=np.int64), np.empty(cells, dtype=np.int64)
        members = _bin_triangles(x, tri, t0, nt, lox, loy, cw, ch, nx_c, ny_c, count, fill,
                                 np.empty((nt, 4), dtype=np.int64), np.empty(0, dtype=np.int64))
        for k in range(s0, s1):
            i = loop_idx[k]
            if w[i] == 0.0:
                continue
            px, py = x[i, 0], x[i, 1]
            c = min(nx_c - 1, max(0, int((px - lox) / cw)))
            r = min(ny_c - 1, max(0, int((py - loy) / ch)))
            q = r * nx_c + c
            inside = False
            for j in range(count[q], count[q + 1]):
                t = members[j]
                ia, ib, ic = tri[t, 0], tri[t, 1], tri[t, 2]
                if i == ia or i == ib or i == ic:
                    continue
                ax, ay, bx, by, cx, cy = x[ia, 0], x[ia, 1], x[ib, 0], x[ib, 1], x[ic, 0], x[ic, 1]
                if (bx - ax) * (py - ay) - (by - ay) * (px - ax) <= 0.0:
                    continue
                if (cx - bx) * (py - by) - (cy - by) * (px - bx) <= 0.0:
                    continue
                if (ax - cx) * (py - cy) - (ay - cy) * (px - cx) <= 0.0:
                    continue
                inside = True
                break
            if not inside:
                continue
            # The nearest boundary edge not one of i's own two.
            best, bt, be = 1e300, 0.0, -1
            for e in range(s0, s1):
                ia = loop_idx[e]
                ib = loop_idx[e + 1] if e + 1 < s1 else loop_idx[s0]
                if ia == i or ib == i:
                    continue
                ex, ey = x[ib, 0] - x[ia, 0], x[ib, 1] - x[ia, 1]
                ll = ex * ex + ey * ey
                tt = min(1.0, max(0.0, ((px - x[ia, 0]) * ex + (py - x[ia, 1]) * ey) / ll)) if ll > 0.0 else 0.0
                d2 = (px - x[ia, 0] - tt * ex) ** 2 + (py - x[ia, 1] - tt * ey) ** 2
                if d2 < best:
                    best, bt, be = d2, tt, e
            if be < 0:
                continue
            ia = loop_idx[be]
            ib = loop_idx[be + 1] if be + 1 < s1 else loop_idx[s0]
            ex, ey = x[ib, 0] - x[ia, 0], x[ib, 1] - x[ia, 1]
            le = math.sqrt(ex * ex + ey * ey)
            if le <= 0.0:
                continue
            nx, ny = ey / le, -ex / le
            s = nx * (px - x[ia, 0] - bt * ex) + ny * (py - x[ia, 1] - bt * ey) - SKIN
            if s >= 0.0:
                continue
            if _separate(x, w, i, ia, ib, bt, s, nx, ny) and s < -2.0 * SKIN:
                fixed += 1
    return fixed
