"""The planner's cost space: footprint overlap with foam at every lattice state.

Lattice state ``(ix, iy, k)`` is the pose ``(ix * cell, iy * cell, 2 pi k / K)``: the
robot's reference point sits on a grid *vertex* (so the paper's start, cell (42, 5), is
x = 0.21 m, the map's centre line). The cost of a state is the area of overlap between
the footprint and foam, weighted by each block's sensitivity, in mm^2 — the same
meaning as the executed cost (foam area compressed), so both share one plot. Footprint
coverage is area-weighted (sub-sampled per cell), so rotated footprints have no holes.

The whole volume is one correlation per heading (OpenCV's DFT-based ``filter2D``); a
state is invalid (``inf``) when its footprint leaves the map or touches a rigid cell.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from grc.core.geometry import TAU, coverage, transform_points, wrap_angle
from grc.core.world import MaterialGrids, World, rasterize


@dataclass(frozen=True)
class Footprints:
    """Per-heading footprint kernels: ``kernels[k]`` is ``(2R+1, 2R+1)`` coverage in [0, 1];
    entry ``[R + a, R + b]`` is cell ``(ix + b, iy + a)`` of a robot at state ``(ix, iy, k)``.
    ``extents[k]`` is the footprint's exact box at heading ``k`` about the reference point,
    ``[min x, min y, max x, max y]`` metres: the sampled coverage misses a corner that pokes
    less than a strip into a cell, so leaving the map is judged on it."""

    kernels: np.ndarray
    radius: int
    extents: np.ndarray


def footprint_kernels(footprint: np.ndarray, cell: float, headings: int, samples: int = 8) -> Footprints:
    """Rasterize the footprint at each of ``headings`` headings, area-weighted.

    Cached per (footprint, cell, headings, samples): a Pareto sweep or an experiment plans
    one robot many times, and the kernels are a third of the cost volume's time.

    Parameters
    ----------
    footprint : ndarray, shape (k, 2)
        Footprint polygon in the robot frame, metres, about the robot's reference point.
    cell : float
        Grid cell side, metres.
    headings : int
        Number of lattice headings ``K``; kernel ``k`` is the footprint at ``theta = 2 pi k / K`` radians
        (counter-clockwise).
    samples : int
        Strips per cell of the area-weighted coverage (:func:`grc.core.geometry.coverage`), >= 1.

    Returns
    -------
    Footprints
        ``kernels`` of shape ``(K, 2R + 1, 2R + 1)``, covered fraction per cell (dimensionless, in
        ``[0, 1]``, read-only: shared through the cache), and ``radius`` ``R = ceil(reach / cell) + 1``
        cells, ``reach`` being the footprint's farthest vertex from the reference point. The reference
        point sits on the kernel's grid vertex ``(R, R)``, the corner of entry ``[R, R]`` nearest ``[0, 0]``.
    """
    fp = np.ascontiguousarray(footprint, dtype=float)
    return _footprint_kernels(fp.tobytes(), fp.shape, float(cell), int(headings), int(samples))


@functools.lru_cache(maxsize=16)
def _footprint_kernels(key: bytes, shape: tuple[int, ...], cell: float, headings: int, samples: int) -> Footprints:
    footprint = np.frombuffer(key, dtype=float).reshape(shape)
    reach = float(np.max(np.linalg.norm(footprint, axis=1)))
    radius = int(np.ceil(reach / cell)) + 1
    size = 2 * radius + 1
    kernels = np.empty((headings, size, size))
    extents = np.empty((headings, 4))
    for k in range(headings):
        poly = transform_points([radius * cell, radius * cell, TAU * k / headings], footprint)
        kernels[k] = coverage(poly, (size, size), cell, samples=samples)
        about = transform_points([0.0, 0.0, TAU * k / headings], footprint)
        extents[k] = np.r_[about.min(axis=0), about.max(axis=0)]
    kernels.flags.writeable = extents.flags.writeable = False  # shared by every caller of the cache
    return Footprints(kernels, radius, extents)


@dataclass(frozen=True, eq=False)
class CostVolume:
    """Cost of every lattice state, ``cost[k, iy, ix]`` in mm^2, ``inf`` where invalid."""

    cost: np.ndarray
    cell: float
    headings: int

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.cost.shape

    def poses(self, indices) -> np.ndarray:
        """Lattice indices ``(n, 3)`` as ``(ix, iy, k)`` to poses ``(n, 3)`` in metres/radians."""
        idx = np.asarray(indices, dtype=float).reshape(-1, 3)
        return np.c_[idx[:, 0] * self.cell, idx[:, 1] * self.cell, wrap_angle(TAU * idx[:, 2] / self.headings)]

    def nearest(self, pose) -> tuple[int, int, int]:
        """The lattice state nearest a pose."""
        x, y, theta = np.asarray(pose, dtype=float)
        k = int(round(theta / TAU * self.headings)) % self.headings
        return (int(round(x / self.cell)), int(round(y / self.cell)), k)

    def at(self, indices) -> np.ndarray:
        """Cost of lattice states ``(n, 3)``."""
        idx = np.asarray(indices, dtype=int).reshape(-1, 3)
        return self.cost[idx[:, 2], idx[:, 1], idx[:, 0]]


_EDGE = 1e-9  # metres: a footprint this close outside the map's edge is on it (round-off)


def _correlate(image: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """Same-size correlation with zero padding; anchor at the kernel's centre."""
    return cv2.filter2D(image, cv2.CV_64F, kernel, borderType=cv2.BORDER_CONSTANT)


def cost_volume(world: World, footprint: np.ndarray, headings: int, grids: MaterialGrids | None = None,
                kernels: Footprints | None = None) -> CostVolume:
    """The cost of every state of the ``(headings, ny + 1, nx + 1)`` vertex lattice of ``world``.

    A state is invalid when any cell the footprint's kernel touches at all (coverage > 0) lies outside the
    map or on a rigid cell. Overlaps below ``1e-6`` sensitivity-weighted cell areas are set to exactly 0
    (DFT round-off), so free space costs 0.

    Parameters
    ----------
    world : World
        The map (``(ny, nx)`` cells of ``world.cell`` metres) and its blocks.
    footprint : ndarray, shape (k, 2)
        Footprint polygon in the robot frame, metres. Unused when ``kernels`` is given.
    headings : int
        Number of lattice headings ``K`` (heading ``k`` is ``2 pi k / K`` radians).
    grids : MaterialGrids, optional
        ``world`` rasterized, ``(ny, nx)``; default ``rasterize(world)``.
    kernels : Footprints, optional
        Per-heading footprint kernels; default ``footprint_kernels(footprint, world.cell, headings)``.
        Must be built for ``world.cell`` and ``headings`` (not checked).

    Returns
    -------
    CostVolume
        ``cost[k, iy, ix]``, shape ``(K, ny + 1, nx + 1)``, for the pose ``(ix * cell, iy * cell, 2 pi k / K)``:
        footprint overlap with foam weighted by each block's sensitivity, mm^2 (sensitivity 1), >= 0,
        ``inf`` where invalid.
    """
    grids = grids if grids is not None else rasterize(world)
    kernels = kernels if kernels is not None else footprint_kernels(footprint, world.cell, headings)
    ny, nx = world.shape
    r = kernels.radius
    cell_mm2 = (world.cell * 1e3) ** 2
    # Zero-pad by the kernel radius. With the anchor at the kernel centre, output pixel
    # (iy + r, ix + r) sums kernel[r + a, r + b] times padded cell (iy + r + a, ix + r + b),
    # i.e. grid cell (ix + b, iy + a): the state's footprint. Vertex states run to ny and
    # nx inclusive, hence one more padded row and column.
    sens = np.zeros((ny + 2 * r + 1, nx + 2 * r + 1))
    sens[r : r + ny, r : r + nx] = grids.sensitivity
    crop = (slice(r, r + ny + 1), slice(r, r + nx + 1))
    rigid = None
    if grids.rigid.any():
        rigid = np.zeros(sens.shape, dtype=np.uint8)
        rigid[r : r + ny, r : r + nx] = grids.rigid
    iy, ix = np.arange(ny + 1)[:, None], np.arange(nx + 1)[None, :]
    out = np.empty((headings, ny + 1, nx + 1))
    for k in range(headings):
        kernel = kernels.kernels[k]
        overlap = _correlate(sens, kernel)[crop]
        # The DFT leaves up to ~1e-7 cells of round-off in free space, which would break
        # exact cost ties in the planner; free space must cost exactly 0.
        overlap[overlap < 1e-6] = 0.0
        # Leaving the map: the footprint's exact box (not the kernel's support: the sampled
        # coverage misses a corner poking less than a strip out), within round-off.
        x0, y0, x1, y1 = kernels.extents[k]
        x, y = ix * world.cell, iy * world.cell
        invalid = ((x + x0 < -_EDGE) | (y + y0 < -_EDGE)
                   | (x + x1 > nx * world.cell + _EDGE) | (y + y1 > ny * world.cell + _EDGE))
        if rigid is not None:
            # Touching a rigid cell is a binary dilation by the footprint's support.
            support = (kernel > 0).astype(np.uint8)
            invalid = invalid | (cv2.dilate(rigid, support, borderType=cv2.BORDER_CONSTANT, borderValue=0)[crop] > 0)
        overlap *= cell_mm2
        overlap[invalid] = np.inf
        out[k] = overlap
    return CostVolume(out, world.cell, headings)


def state_cost(world: World, footprint: np.ndarray, pose, samples: int = 16) -> float:
    """Overlap cost of one pose (any pose, not only lattice states), mm^2. For checks.

    Unlike :func:`cost_volume` it has no invalid states: rigid cells add nothing (they carry no
    sensitivity) and the part of the footprint off the map is ignored, so the result is always finite.

    Parameters
    ----------
    world : World
        The map and its blocks; rasterized here with ``samples``.
    footprint : ndarray, shape (k, 2)
        Footprint polygon in the robot frame, metres.
    pose : array_like, shape (3,)
        ``[x, y, theta]`` in the world frame: metres, metres, radians.
    samples : int
        Strips per cell for both the footprint's and the world's coverage, >= 1.

    Returns
    -------
    float
        Footprint overlap with foam weighted by each block's sensitivity, mm^2 (sensitivity 1), >= 0.
    """
    cov = coverage(transform_points(pose, footprint), world.shape, world.cell, samples=samples)
    return float((cov * rasterize(world, samples=samples).sensitivity).sum() * (world.cell * 1e3) ** 2)


def observed_grids(mask: np.ndarray, homography: np.ndarray, model: MaterialGrids, cell: float,
                   hidden: np.ndarray | None = None, sub: int = 5) -> MaterialGrids:
    """The model's material grids with the foam the camera sees: an updated model world.

    Each cell's foam fraction is the fraction of the camera's foam mask over it (the
    mask resampled onto ``sub x sub`` points per cell through the homography, bilinear,
    then averaged); its sensitivity is that fraction times the model's sensitivity per
    unit of foam there (where the model has no foam, the model's mean over its foam, 1
    if it has none). Rigid cells are the model's (a camera cannot tell rigid from
    foam), and so are the ``hidden`` cells (under the robot, where the camera sees no
    foam whatever is there).

    Parameters
    ----------
    mask : ndarray, shape (h, w), bool
        The current frame's foam mask.
    homography : ndarray, shape (3, 3)
        Plane (metres) -> image pixels (``Calibration.homography``).
    model : MaterialGrids
        The model world rasterized (``rasterize(scenario.model)``), ``(ny, nx)``.
    cell : float
        Metres per grid cell.
    hidden : ndarray, shape (ny, nx), bool, optional
        Cells whose model values are kept.
    sub : int
        Samples per cell and axis, >= 1.

    Returns
    -------
    MaterialGrids
        Same shape as ``model``; cost volumes built on it cost the camera's foam.
    """
    ny, nx = model.foam.shape
    step = cell / sub
    # Grid sample (i, j) sits at the plane point ((i + 0.5) step, (j + 0.5) step).
    to_plane = np.array([[step, 0.0, 0.5 * step], [0.0, step, 0.5 * step], [0.0, 0.0, 1.0]])
    warp = np.asarray(homography, dtype=float) @ to_plane
    image = mask.view(np.uint8) * np.float32(1.0)
    fine = cv2.warpPerspective(image, warp, (nx * sub, ny * sub), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    foam = fine.reshape(ny, sub, nx, sub).mean(axis=(1, 3), dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = np.where(model.foam > 0, model.sensitivity / np.where(model.foam > 0, model.foam, 1.0), np.nan)
    mean = float(model.sensitivity.sum() / model.foam.sum()) if model.foam.sum() > 0 else 1.0
    unit = np.where(np.isfinite(unit), unit, mean)
    foam = np.where(model.rigid, 0.0, np.clip(foam, 0.0, 1.0))
    sensitivity = foam * unit
    if hidden is not None:
        foam = np.where(hidden, model.foam, foam)
        sensitivity = np.where(hidden, model.sensitivity, sensitivity)
    return MaterialGrids(sensitivity, foam, model.rigid.copy())
