"""Early detection of unexpected cost, and splicing a re-planned path. Pure numpy.

The paper's future work (Section V): a lookahead sees high-cost regions before the
robot enters them, so they can be avoided by re-planning. Here the camera frame in hand
already shows the foam the robot is about to enter, so the cost of the next ``h``
planned states can be *predicted* from it (:func:`predicted_costs`: footprint overlap
with the visible foam, the planner's cost on the camera's foam) and compared with what
the plan expected for the same states. :func:`detect` fires on a persistent excess, or
on the measured-versus-planned flags (``grc.core.control.flag_unexpected_cost``), and
says why. :func:`splice` replaces the rest of a path with a new plan. The world the new
plan is made on comes from the camera too (``grc.core.cost.observed_grids``); the
planner call itself is the plan stage's (``grc.plan.replan``).

Units: costs mm^2 of footprint overlap (the planner's and the camera's meaning), poses
``[x, y, theta]`` metres and radians.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grc.core.control import flag_unexpected_cost
from grc.core.frame import Calibration
from grc.core.geometry import points_in_polygon

__all__ = ["footprint_grid", "predicted_costs", "DetectorState", "Detection", "detect", "splice"]


def footprint_grid(footprint, spacing: float) -> np.ndarray:
    """Robot-frame area samples of a footprint on a square grid.

    Points on a square grid of ``spacing`` metres inside the footprint polygon, each standing for
    ``spacing^2`` of its area.

    Parameters
    ----------
    footprint : array_like, shape (k, 2)
        Footprint polygon in the robot frame, metres, either winding.
    spacing : float
        Grid spacing, metres (> 0).

    Returns
    -------
    ndarray, shape (m, 2)
        Robot-frame points, metres: the grid from ``spacing / 2`` past the footprint's bounding-box lower
        corner, kept where inside (:func:`grc.core.geometry.points_in_polygon`). ``m * spacing^2``
        approximates the footprint's area.

    Examples
    --------
    >>> len(footprint_grid([[0, 0], [0.01, 0], [0.01, 0.01], [0, 0.01]], 0.002))
    25
    """
    poly = np.asarray(footprint, dtype=float)
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    xs = np.arange(lo[0] + spacing / 2, hi[0], spacing)
    ys = np.arange(lo[1] + spacing / 2, hi[1], spacing)
    gx, gy = np.meshgrid(xs, ys)
    grid = np.stack([gx.ravel(), gy.ravel()], axis=-1)
    return grid[points_in_polygon(grid, poly)]


def predicted_costs(mask: np.ndarray, calibration: Calibration, grid: np.ndarray, states, spacing: float) -> np.ndarray:
    """Footprint overlap with the visible foam at each of ``states``, mm^2.

    Parameters
    ----------
    mask : ndarray, shape (h, w), bool
        Foam mask of the current frame (True on foam).
    calibration : Calibration
        Plane -> image.
    grid : ndarray, shape (m, 2)
        Robot-frame area samples, metres (:func:`footprint_grid` with ``spacing``).
    states : array_like, shape (k, 3)
        Poses ``[x, y, theta]`` (metres, radians), e.g. the next ``k`` planned states.
    spacing : float
        Metres: the grid's spacing; each foam sample counts ``spacing^2``.

    Returns
    -------
    ndarray, shape (k,)
        mm^2, >= 0. Samples outside the image count as no foam. Foam hidden under the
        robot is not seen, so states overlapping the robot's current pose read low.
    """
    poses = np.asarray(states, dtype=float).reshape(-1, 3)
    if len(poses) == 0 or len(grid) == 0:
        return np.zeros(len(poses))
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    x = poses[:, None, 0] + c[:, None] * grid[None, :, 0] - s[:, None] * grid[None, :, 1]
    y = poses[:, None, 1] + s[:, None] * grid[None, :, 0] + c[:, None] * grid[None, :, 1]
    h = calibration.homography
    wgt = h[2, 0] * x + h[2, 1] * y + h[2, 2]
    u = np.rint((h[0, 0] * x + h[0, 1] * y + h[0, 2]) / wgt).astype(np.intp)
    v = np.rint((h[1, 0] * x + h[1, 1] * y + h[1, 2]) / wgt).astype(np.intp)
    rows, cols = mask.shape
    inside = (u >= 0) & (u < cols) & (v >= 0) & (v < rows)
    foam = np.zeros(u.shape, dtype=bool)
    foam[inside] = mask[v[inside], u[inside]]
    return foam.sum(axis=1) * (spacing * 1e3) ** 2


@dataclass(frozen=True)
class DetectorState:
    """What detection carries from one cycle to the next.

    Attributes
    ----------
    streak : int
        Consecutive cycles (up to now) whose predicted cost ahead exceeded the plan's.
    since : int
        First state index whose measured cost counts (states before a re-plan belong
        to the old plan); 0 at the start.
    """

    streak: int = 0
    since: int = 0


@dataclass(frozen=True)
class Detection:
    """The outcome of one detection cycle.

    Attributes
    ----------
    fired : bool
        Re-plan now.
    reason : str
        ``"predicted"`` (the visible foam ahead exceeds the plan), ``"measured"`` (the
        cost met exceeds the plan), or ``""`` when not fired.
    predicted_cost : float
        mm^2: the sum of the predicted costs over the horizon.
    planned_cost : float
        mm^2: the plan's cost of the same states.
    exceeding : int
        States of the horizon whose predicted cost exceeds the threshold.
    """

    fired: bool
    reason: str
    predicted_cost: float
    planned_cost: float
    exceeding: int


def detect(
    predicted,
    planned,
    measured,
    measured_planned,
    state: DetectorState,
    *,
    factor: float,
    margin: float,
    persist: int,
) -> tuple[Detection, DetectorState]:
    """Decide whether the cost met or ahead is persistently beyond the plan.

    Rule: a horizon state *exceeds* when ``predicted > factor * planned + margin``; a
    cycle exceeds when any horizon state does; ``persist`` consecutive exceeding cycles
    fire ``"predicted"``. Otherwise the measured costs since ``state.since`` are
    flagged by ``flag_unexpected_cost`` with the same thresholds and persistence; a
    flag at the latest state fires ``"measured"``. A non-finite prediction exceeds.
    Firing resets the streak (the caller re-plans and sets ``since``).

    Parameters
    ----------
    predicted : array_like, shape (k,)
        mm^2, the camera's predicted cost of the next ``k`` planned states.
    planned : array_like, shape (k,)
        mm^2, the plan's cost of the same states.
    measured : array_like, shape (n,)
        mm^2, cost measured at each state so far (index = state).
    measured_planned : array_like, shape (n,)
        mm^2, the plan's cost of those states.
    state : DetectorState
    factor : float
        Relative threshold, > 0.
    margin : float
        Absolute threshold, mm^2, >= 0.
    persist : int
        Consecutive cycles (predicted) or states (measured), >= 1.

    Returns
    -------
    detection : Detection
    state : DetectorState

    Examples
    --------
    >>> d, s = detect([900.0, 50.0], [0.0, 0.0], [0.0], [0.0], DetectorState(), factor=2, margin=100, persist=1)
    >>> d.fired, d.reason, d.exceeding
    (True, 'predicted', 1)
    """
    p = np.asarray(predicted, dtype=float).reshape(-1)
    q = np.asarray(planned, dtype=float).reshape(-1)
    m = np.asarray(measured, dtype=float).reshape(-1)
    mq = np.asarray(measured_planned, dtype=float).reshape(-1)
    if p.shape != q.shape or m.shape != mq.shape:
        raise ValueError(f"shapes differ: predicted {p.shape} vs planned {q.shape}, measured {m.shape} vs {mq.shape}")
    if not (factor > 0 and margin >= 0 and persist >= 1):
        raise ValueError("need factor > 0, margin >= 0 and persist >= 1")
    with np.errstate(invalid="ignore"):
        exceeds = ~(p <= factor * q + margin)
    n_exceed = int(np.count_nonzero(exceeds))
    streak = state.streak + 1 if n_exceed else 0
    total_p, total_q = float(np.nansum(p)), float(np.nansum(q))
    if streak >= persist:
        return Detection(True, "predicted", total_p, total_q, n_exceed), DetectorState(0, state.since)
    recent = slice(max(int(state.since), 0), None)
    if len(m[recent]) and flag_unexpected_cost(m[recent], mq[recent], factor=factor, margin=margin, persist=persist)[-1]:
        return Detection(True, "measured", total_p, total_q, n_exceed), DetectorState(0, state.since)
    return Detection(False, "", total_p, total_q, n_exceed), DetectorState(streak, state.since)


def splice(path, costs, n: int, new_states, new_costs) -> tuple[np.ndarray, np.ndarray]:
    """The path executed up to state ``n``, then a new plan from (near) ``Q_n`` onwards.

    Parameters
    ----------
    path : array_like, shape (N + 1, 3)
        Current path, headings continuous (``control.unwrap_path``).
    costs : array_like, shape (N + 1,)
        Its planned cost per state, mm^2.
    n : int
        The state reached, ``0..N``; states ``0..n`` are kept.
    new_states : array_like, shape (M + 1, 3)
        The new plan, its state 0 the lattice state nearest the robot (dropped: ``Q_n``
        stands for it); headings in any branch.
    new_costs : array_like, shape (M + 1,)
        Its planned cost per state, mm^2.

    Returns
    -------
    path : ndarray, shape (n + M + 1, 3)
        Headings unwrapped continuously from ``Q_n``.
    costs : ndarray, shape (n + M + 1,)

    Examples
    --------
    >>> p, c = splice([[0, 0, 0], [0, 1, 0], [0, 2, 0]], [0, 1, 2], 1, [[0, 1, 6.2], [1, 1, 6.2]], [5, 6])
    >>> p.round(3).tolist(), c.tolist()
    ([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, -0.083]], [0.0, 1.0, 6.0])
    """
    path = np.asarray(path, dtype=float)
    costs = np.asarray(costs, dtype=float)
    new = np.array(new_states, dtype=float).reshape(-1, 3)
    new_c = np.asarray(new_costs, dtype=float).reshape(-1)
    if not 0 <= n < len(path) or len(costs) != len(path) or len(new) != len(new_c) or len(new) < 1:
        raise ValueError(f"cannot splice a {len(new)}-state plan into a {len(path)}-state path at {n}")
    tail = new[1:].copy()
    if len(tail):
        headings = np.unwrap(np.r_[path[n, 2], tail[:, 2]])
        # The first new heading lies within pi of Q_n's; unwrap the rest from there.
        tail[:, 2] = headings[1:]
    return np.vstack([path[: n + 1], tail]), np.r_[costs[: n + 1], new_c[1:]]
