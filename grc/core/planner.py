"""Exact A* over the (x, y, heading) lattice with a Pareto weight between length and cost.

Pure compute: numpy in, numpy out. The search kernel is compiled with numba on first
use (``cache=True`` keeps the machine code on disk beside this file); importing this
module neither imports numba nor compiles anything.

The problem
-----------
A cost volume ``cost[k, iy, ix]`` (float64, mm^2, ``>= 0``; ``inf`` marks an invalid
state) gives the cost of the robot at lattice state ``(ix, iy, k)``: cell ``(ix, iy)``,
heading ``2*pi*k/K``. Headings wrap (``k = K`` is ``k = 0``).

- Moves: 26-connected, ``dx, dy, dk`` each in ``{-1, 0, 1}``, not all zero; ``dk`` wraps.
- Metric: a move has length ``sqrt(dx^2 + dy^2 + (heading_weight * dk)^2)`` in cells;
  ``heading_weight`` is the length of one heading step in cells.
- Value of a path ``s_0 .. s_n``: ``(1 - w) * length + w * sum_{i=0..n} cost(s_i)``;
  the start's cost is included (a constant for a given start), ``w`` in ``[0, 1]``.
- Heuristic: ``(1 - w) * lattice_distance(s, goal)``, the metric with heading wrap.
  It is consistent (the metric is a true metric, each move's length is at least the
  distance it covers), so the first time the goal leaves the open list it is optimal.

Ties. The search is deterministic. At ``w = 1`` (pure cost, plain Dijkstra on the
value) it is run lexicographically on (cost, length): among the minimum-cost paths it
returns a shortest one, guided by the length heuristic, so the pure-cost end of a
Pareto sweep is not a wandering path through free space. Exact ties in cost (e.g.
sums of zeros) are the common case there; ties that differ by rounding are not merged.
For ``w < 1`` ties in the open list are broken towards the state nearer the goal.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from grc.core.errors import PlanningError
from grc.core.jit import compiled

__all__ = ["LatticePath", "lattice_distance", "plan_lattice", "pareto_sweep"]


@dataclass(frozen=True, eq=False)
class LatticePath:
    """An optimal lattice path and its figures. Arrays are read-only.

    Compare paths by their fields (``np.array_equal(a.indices, b.indices)``); the
    dataclass does not define ``==`` because its fields are arrays.
    """

    indices: np.ndarray
    """``(n, 3)`` int64: ``(ix, iy, k)`` per state, from start to goal inclusive."""
    value: float
    """``(1 - w) * length + w * cost``: the objective the search minimized."""
    length: float
    """Path length in cells, in the lattice metric (heading steps weighted)."""
    cost: float
    """Sum of the state costs in mm^2, start and goal included."""
    state_costs: np.ndarray
    """``(n,)`` float64: cost of each state in mm^2, ``state_costs[0]`` is the start's."""
    expanded: int
    """Number of states the search expanded (closed)."""
    w: float
    """The Pareto weight in ``[0, 1]``: 0 is shortest path, 1 is cheapest path."""
    heading_weight: float = 1.0
    """Length of one heading step in cells, as used in the metric."""


def lattice_distance(a, b, n_headings: int, heading_weight: float = 1.0) -> float:
    """Distance between two lattice states in the planner's metric, headings wrapped.

    Parameters
    ----------
    a, b : tuple of int
        States ``(ix, iy, k)``.
    n_headings : int
        Number of headings ``K``; heading differences wrap modulo ``K``.
    heading_weight : float
        Length of one heading step in cells.

    Returns
    -------
    float
        ``sqrt(dx^2 + dy^2 + (heading_weight * min(|dk|, K - |dk|))^2)`` in cells.

    >>> lattice_distance((0, 0, 0), (3, 4, 0), 16)
    5.0
    >>> lattice_distance((0, 0, 1), (0, 0, 15), 16, heading_weight=2.0)
    4.0
    """
    dk = abs(int(a[2]) - int(b[2])) % n_headings
    dk = min(dk, n_headings - dk)
    dx, dy = int(a[0]) - int(b[0]), int(a[1]) - int(b[1])
    return math.sqrt(dx * dx + dy * dy + (heading_weight * dk) ** 2)


def plan_lattice(
    cost: np.ndarray,
    start: tuple[int, int, int],
    goal: tuple[int, int, int],
    w: float,
    heading_weight: float = 1.0,
) -> LatticePath:
    """Exact minimum of ``(1 - w) * length + w * cost`` from start to goal (A*).

    Parameters
    ----------
    cost : numpy.ndarray
        ``(K, ny, nx)`` cost volume in mm^2, values ``>= 0`` or ``inf`` (invalid state).
    start, goal : tuple of int
        States ``(ix, iy, k)``; ``k`` is taken modulo ``K``.
    w : float
        Pareto weight in ``[0, 1]``: 0 minimizes length only, 1 cost only.
    heading_weight : float
        Length of one heading step in cells (``>= 0``), the metric's heading scale.

    Returns
    -------
    LatticePath
        The optimal path; ``value`` is recomputed from the returned states.

    Raises
    ------
    PlanningError
        If the volume or a parameter is malformed, start or goal is outside the lattice
        or an invalid state, or the goal is unreachable from the start.
    """
    volume = _check_volume(cost)
    w = _check_weight(w)
    heading_weight = _check_heading_weight(heading_weight)
    s, g = _check_endpoints(volume, start, goal)
    return _plan(volume, s, g, w, heading_weight)


def pareto_sweep(
    cost: np.ndarray,
    start: tuple[int, int, int],
    goal: tuple[int, int, int],
    ws: Sequence[float],
    heading_weight: float = 1.0,
) -> list[LatticePath]:
    """Plan for each weight and keep the distinct, non-dominated paths (length vs cost).

    A path is dominated when another is no longer and no costlier, and strictly better
    in one of the two (to a relative tolerance of 1e-9, so that rounding does not make
    two equal paths look different). Paths with equal length and cost are kept once,
    from the smallest weight that found them.

    Parameters
    ----------
    cost : numpy.ndarray
        ``(K, ny, nx)`` cost volume, as for ``plan_lattice``.
    start, goal : tuple of int
        States ``(ix, iy, k)``.
    ws : sequence of float
        Weights in ``[0, 1]``, e.g. ``numpy.linspace(0, 1, 21)``.
    heading_weight : float
        Length of one heading step in cells.

    Returns
    -------
    list of LatticePath
        The front, ordered by increasing length (so decreasing cost); each path's ``w``
        is the smallest weight of the sweep that produced it.

    Raises
    ------
    PlanningError
        As ``plan_lattice``, or when ``ws`` is empty.
    """
    volume = _check_volume(cost)
    heading_weight = _check_heading_weight(heading_weight)
    weights = sorted(_check_weight(w) for w in ws)
    if not weights:
        raise PlanningError("pareto sweep: no weights given")
    s, g = _check_endpoints(volume, start, goal)

    paths: list[LatticePath] = []
    for w in weights:
        p = _plan(volume, s, g, w, heading_weight)
        if not any(_same_point(p, q) for q in paths):
            paths.append(p)
    front = [p for p in paths if not any(_dominates(q, p) for q in paths if q is not p)]
    front.sort(key=lambda p: (p.length, p.cost, p.w))
    return front


# --------------------------------------------------------------------------- checks


def _check_volume(cost) -> np.ndarray:
    volume = np.asarray(cost)
    if volume.ndim != 3 or 0 in volume.shape:
        raise PlanningError(f"cost volume must have shape (K, ny, nx) with K, ny, nx >= 1, got {volume.shape}")
    if not np.issubdtype(volume.dtype, np.floating) and not np.issubdtype(volume.dtype, np.integer):
        raise PlanningError(f"cost volume must be numeric, got dtype {volume.dtype}")
    volume = np.ascontiguousarray(volume, dtype=np.float64)
    if volume.size >= 2**31:
        raise PlanningError(f"cost volume too large for the planner: {volume.size} states")
    if not (volume >= 0.0).all():  # catches NaN as well as negative costs
        bad = np.argwhere(~(volume >= 0.0))[0]
        raise PlanningError(
            f"cost volume must be >= 0 or inf; found {volume[tuple(bad)]} at (k, iy, ix) = {tuple(int(i) for i in bad)}"
        )
    return volume


def _check_weight(w) -> float:
    w = float(w)
    if not 0.0 <= w <= 1.0:
        raise PlanningError(f"Pareto weight w must be in [0, 1], got {w}")
    return w


def _check_heading_weight(heading_weight) -> float:
    hw = float(heading_weight)
    if not (math.isfinite(hw) and hw >= 0.0):
        raise PlanningError(f"heading_weight must be finite and >= 0, got {heading_weight}")
    return hw


def _check_endpoints(volume: np.ndarray, start, goal) -> tuple[tuple[int, int, int], tuple[int, int, int]]:
    K, ny, nx = volume.shape
    out = []
    for name, state in (("start", start), ("goal", goal)):
        try:
            ix, iy, k = (int(v) for v in state)
        except (TypeError, ValueError):
            raise PlanningError(f"{name} must be a state (ix, iy, k) of integers, got {state!r}") from None
        if not (0 <= ix < nx and 0 <= iy < ny):
            raise PlanningError(f"{name} (ix, iy) = ({ix}, {iy}) is outside the {nx} x {ny} lattice")
        k %= K
        c = volume[k, iy, ix]
        if not math.isfinite(c):
            raise PlanningError(
                f"{name} state (ix, iy, k) = ({ix}, {iy}, {k}) is invalid: the footprint leaves the map "
                "or touches a rigid obstacle there"
            )
        out.append((ix, iy, k))
    return out[0], out[1]


# --------------------------------------------------------------------------- search


def _moves(n_headings: int, heading_weight: float):
    """Distinct moves of the lattice as arrays ``(dx, dy, dk, length)``.

    With ``K = 1`` a heading step returns to the same heading, and with ``K = 2`` the
    steps -1 and +1 reach the same heading: those duplicates (never shorter than the
    move they duplicate) are dropped.
    """
    if n_headings == 1:
        dks = (0,)
    elif n_headings == 2:
        dks = (0, 1)
    else:
        dks = (-1, 0, 1)
    rows = [(dx, dy, dk) for dk in dks for dy in (-1, 0, 1) for dx in (-1, 0, 1) if (dx, dy, dk) != (0, 0, 0)]
    m = np.array(rows, dtype=np.int64)
    length = np.sqrt(m[:, 0] ** 2 + m[:, 1] ** 2 + (heading_weight * m[:, 2]) ** 2).astype(np.float64)
    return m[:, 0].copy(), m[:, 1].copy(), m[:, 2].copy(), length


def _plan(volume: np.ndarray, start, goal, w: float, heading_weight: float) -> LatticePath:
    K, ny, nx = volume.shape
    flat = volume.reshape(-1)
    mdx, mdy, mdk, mlen = _moves(K, heading_weight)
    ks = np.arange(K)
    dk = np.abs(ks - goal[2]) % K
    heading_sq = (heading_weight * np.minimum(dk, K - dk)) ** 2
    s = (start[2] * ny + start[1]) * nx + start[0]
    g = (goal[2] * ny + goal[1]) * nx + goal[0]
    path, expanded = _search_kernel()(
        flat, K, ny, nx, s, g, w, mdx, mdy, mdk, mlen, heading_sq.astype(np.float64), w == 1.0
    )
    if path.size == 0:
        raise PlanningError(
            f"goal (ix, iy, k) = {goal} is unreachable from start {start}: "
            f"every path crosses an invalid state ({expanded} states searched)"
        )
    k, rem = np.divmod(path, ny * nx)
    iy, ix = np.divmod(rem, nx)
    indices = np.stack([ix, iy, k], axis=1).astype(np.int64)
    state_costs = flat[path].copy()
    length = _path_length(indices, K, heading_weight)
    total = float(math.fsum(state_costs))
    indices.setflags(write=False)
    state_costs.setflags(write=False)
    return LatticePath(
        indices=indices,
        value=(1.0 - w) * length + w * total,
        length=length,
        cost=total,
        state_costs=state_costs,
        expanded=int(expanded),
        w=w,
        heading_weight=heading_weight,
    )


def _path_length(indices: np.ndarray, n_headings: int, heading_weight: float) -> float:
    d = np.diff(indices, axis=0)
    turned = (d[:, 2] % n_headings) != 0
    return float(math.fsum(np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2 + (heading_weight * turned) ** 2)))


def _tol(a: float, b: float) -> float:
    return 1e-9 * max(1.0, abs(a), abs(b))


def _same_point(p: LatticePath, q: LatticePath) -> bool:
    return abs(p.length - q.length) <= _tol(p.length, q.length) and abs(p.cost - q.cost) <= _tol(p.cost, q.cost)


def _dominates(q: LatticePath, p: LatticePath) -> bool:
    """Whether ``q`` is no worse than ``p`` in length and cost and better in one."""
    tl, tc = _tol(p.length, q.length), _tol(p.cost, q.cost)
    no_worse = q.length <= p.length + tl and q.cost <= p.cost + tc
    better = q.length < p.length - tl or q.cost < p.cost - tc
    return no_worse and better


def _astar(c, K, ny, nx, start, goal, w, mdx, mdy, mdk, mlen, heading_sq, lexicographic):
    """A* on flat state indices ``(k * ny + iy) * nx + ix`` with an indexed binary heap.

    Returns ``(path, expanded)``: ``path`` holds the flat indices start..goal, empty if
    the goal is unreachable. Heap order is by ``(key1, key2)`` lexicographically:
    ``w < 1``: ``(g + (1 - w) * d, d)``, ``d`` the metric distance to the goal;
    ``w = 1``: ``(g, length + d)``, a lexicographic A* on (cost, length), whose
    heuristic ``(0, d)`` is consistent too. Written as plain Python (numba compiles it).
    """
    n = c.size
    plane = ny * nx
    n_moves = mdx.size
    gy = (goal // nx) % ny
    gx = goal % nx
    h_scale = 1.0 - w
    edge = h_scale * mlen

    g = np.empty(n, np.float64)  # value so far (start's cost included)
    ln = np.empty(n, np.float64)  # length so far (tie-break)
    parent = np.empty(n, np.int32)
    status = np.zeros(n, np.uint8)  # 0 unseen, 1 open, 2 closed
    pos = np.empty(n, np.int32)  # heap position of an open state
    heap = np.empty(n, np.int32)
    hk1 = np.empty(n, np.float64)
    hk2 = np.empty(n, np.float64)
    size = 0

    g[start] = w * c[start]
    ln[start] = 0.0
    parent[start] = -1
    dx0 = float((start % nx) - gx)
    dy0 = float(((start // nx) % ny) - gy)
    d0 = np.sqrt(dx0 * dx0 + dy0 * dy0 + heading_sq[start // plane])
    status[start] = 1
    heap[0] = start
    pos[start] = 0
    if lexicographic:
        hk1[0] = g[start]
        hk2[0] = d0
    else:
        hk1[0] = g[start] + h_scale * d0
        hk2[0] = d0
    size = 1
    expanded = 0
    found = False

    while size > 0:
        # pop the minimum
        s = heap[0]
        size -= 1
        if size > 0:
            last = heap[size]
            l1 = hk1[size]
            l2 = hk2[size]
            i = 0
            while True:
                child = 2 * i + 1
                if child >= size:
                    break
                r = child + 1
                if r < size and (hk1[r] < hk1[child] or (hk1[r] == hk1[child] and hk2[r] < hk2[child])):
                    child = r
                if hk1[child] < l1 or (hk1[child] == l1 and hk2[child] < l2):
                    q = heap[child]
                    heap[i] = q
                    hk1[i] = hk1[child]
                    hk2[i] = hk2[child]
                    pos[q] = i
                    i = child
                else:
                    break
            heap[i] = last
            hk1[i] = l1
            hk2[i] = l2
            pos[last] = i
        status[s] = 2
        expanded += 1
        if s == goal:
            found = True
            break

        sk = s // plane
        sy = (s // nx) % ny
        sx = s % nx
        gs = g[s]
        ls = ln[s]
        for j in range(n_moves):
            x = sx + mdx[j]
            if x < 0 or x >= nx:
                continue
            y = sy + mdy[j]
            if y < 0 or y >= ny:
                continue
            k = sk + mdk[j]
            if k < 0:
                k += K
            elif k >= K:
                k -= K
            t = (k * ny + y) * nx + x
            st = status[t]
            if st == 2:
                continue
            ct = c[t]
            if not ct < np.inf:
                continue
            gt = gs + edge[j] + w * ct
            lt = ls + mlen[j]
            if st == 1 and not (gt < g[t] or (gt == g[t] and lt < ln[t])):
                continue
            g[t] = gt
            ln[t] = lt
            parent[t] = s
            fx = float(x - gx)
            fy = float(y - gy)
            d = np.sqrt(fx * fx + fy * fy + heading_sq[k])
            if lexicographic:
                k1 = gt
                k2 = lt + d
            else:
                k1 = gt + h_scale * d
                k2 = d
            if st == 0:
                status[t] = 1
                i = size
                size += 1
            else:
                i = pos[t]
            # sift up
            while i > 0:
                p = (i - 1) >> 1
                if k1 < hk1[p] or (k1 == hk1[p] and k2 < hk2[p]):
                    q = heap[p]
                    heap[i] = q
                    hk1[i] = hk1[p]
                    hk2[i] = hk2[p]
                    pos[q] = i
                    i = p
                else:
                    break
            heap[i] = t
            hk1[i] = k1
            hk2[i] = k2
            pos[t] = i

    if not found:
        return np.empty(0, np.int64), expanded
    count = 0
    s = goal
    while s != -1:
        count += 1
        s = parent[s]
    path = np.empty(count, np.int64)
    s = goal
    for i in range(count - 1, -1, -1):
        path[i] = s
        s = parent[s]
    return path, expanded


_search_kernel = compiled(_astar)  # the search, compiled on first use
