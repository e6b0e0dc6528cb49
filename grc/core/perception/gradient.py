"""The configuration-space gradient: footprint sample points pushed out of the foam's
influence band, mapped through the footprint Jacobian."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from grc.core.frame import Calibration
from grc.core.geometry import footprint_jacobian, sample_polygon, transform_points
from grc.core.perception.sdf import Field, _project, distance_transform, finish_field
from grc.core.perception.settings import _DIST_MASKS, PerceptionSettings

_MIN_GRADIENT = 0.1  # |grad s| below this (per metre / per metre) has no usable direction


@dataclass(frozen=True, eq=False)
class Gradient:
    """The configuration-space gradient at one pose, with diagnostics.

    Attributes
    ----------
    vector : ndarray, shape (3,)
        ``[dx, dy, dtheta]`` in metres, metres, radians, world frame: the displacement
        along which cost decreases (moves the footprint out of the foam's influence
        band). Zero when no sample point is within ``influence`` of foam.
    pose : ndarray, shape (3,)
        The query pose ``[x, y, theta]`` it was taken at.
    active : int
        Sample points with signed distance below ``influence`` that pushed.
    points : int
        Sample points inside the image.
    max_depth : float
        Metres, >= 0: peak penetration, the largest ``-s`` over the sample points (0
        when none is inside foam; saturates at ``influence + sdf_margin``).
    residual : float
        Metres: RMS of the pushes the displacement leaves unresolved (0 if none).
    """

    vector: np.ndarray
    pose: np.ndarray
    active: int
    points: int
    max_depth: float
    residual: float


def footprint_samples(footprint, settings: PerceptionSettings) -> np.ndarray:
    """Robot-frame sample points of a footprint polygon, every ``sample_spacing``.

    Parameters
    ----------
    footprint : array_like, shape (k, 2)
        Footprint polygon in the robot frame, metres, either winding.
    settings : PerceptionSettings
        Only ``sample_spacing`` (metres) is used.

    Returns
    -------
    ndarray, shape (n, 2)
        Robot-frame points, metres: the boundary at most ``sample_spacing`` apart, then an interior grid
        (:func:`grc.core.geometry.sample_polygon`).
    """
    return sample_polygon(footprint, settings.sample_spacing)


def _reads_foam(mask: np.ndarray, px: np.ndarray) -> np.ndarray:
    """Per point ``(n,)``: whether sampling at pixel position ``px`` (bilinear, one pixel
    either side: the 4 x 4 pixels from ``floor(px) - 1``, clamped to the image) reads a
    foam pixel. Only those points need the foam's depths."""
    h, w = mask.shape
    base = np.floor(px).astype(np.intp)
    steps = np.arange(-1, 3)
    cols = np.clip(base[:, 0, None] + steps, 0, w - 1)  # (n, 4)
    rows = np.clip(base[:, 1, None] + steps, 0, h - 1)
    flat = (rows * w)[:, :, None] + cols[:, None, :]  # (n, 4, 4): 1-d takes, 3x the 2-d index
    return np.take(mask.reshape(-1), flat.reshape(len(px), 16)).any(axis=1)


def _pads(settings: PerceptionSettings, px_per_m: float) -> tuple[int, int]:
    """Pixels the outside and the inside distance transforms reach beyond the points that
    need them (``_gradient_field``).

    A point is pushed only where ``s < influence``; its 4 x 4 pixels then lie within
    ``influence + 0.5 + 3 sqrt(2)`` px of foam (the triangle inequality from a corner
    that reads below ``influence``), so outside distances are needed exactly only up to
    ``influence + 5`` px; inside ones up to the clip, ``influence + sdf_margin``. The
    chamfer masks may find the nearest pixel up to 5 % further than they read (their
    axial step is 0.955 px); the factor 1.1 and 3 px cover that and the 4 x 4 reach.
    """
    out = int(np.ceil(1.1 * (settings.influence * px_per_m + 5.0))) + 3
    inside = int(np.ceil(1.1 * (settings.influence + settings.sdf_margin) * px_per_m)) + 3
    return out, inside


def _box(px: np.ndarray, pad: int, within: tuple[int, int, int, int]) -> tuple[int, int, int, int]:
    """Pixel box ``(u0, v0, u1, v1)`` of positions ``px`` grown by ``pad``, inside ``within``."""
    return (max(int(np.floor(px[:, 0].min())) - pad, within[0]), max(int(np.floor(px[:, 1].min())) - pad, within[1]),
            min(int(np.ceil(px[:, 0].max())) + pad + 1, within[2]), min(int(np.ceil(px[:, 1].max())) + pad + 1, within[3]))


def _gradient_field(mask: np.ndarray, calibration: Calibration, px: np.ndarray, window: tuple[int, int, int, int],
                    limit: float, settings: PerceptionSettings, px_per_m: float) -> Field:
    """The signed distance field the gradient samples at pixel positions ``px``: over
    ``window`` (the points' box grown by the clip ``limit``), equal at every pixel a
    pushed point reads to the one ``signed_distance`` computes on all of ``window``, so
    the gradient is the same bit for bit, for half the transforms' work.

    Dropping pixels from a distance transform's domain never shortens a distance, and
    leaves one whose nearest pixel stays in as it was (``distance_transform`` rounds a
    distance by the distance only). So the outside transform runs on the points' box
    grown by the outside pad (a point it reads differently reads ``>= influence`` either
    way, and pushes nothing), the inside one on the box of the points that read foam at
    all, grown by the inside pad (``_pads``), and not at all if none does. What no point
    reads: the window outside the outside box holds ``limit``, foam outside the inside
    box +0.5 px. Laid into the whole window, the field is sampled from the window's
    origin, so the sample positions round as they did.
    """
    pad_out, pad_in = _pads(settings, px_per_m)
    u0, v0, u1, v1 = _box(px, pad_out, window)
    whole = np.full((window[3] - window[1], window[2] - window[0]), np.float32(limit), dtype=np.float32)
    if u1 <= u0 or v1 <= v0:  # every point beyond the window: none is valid
        return Field(values=whole, origin=(int(window[0]), int(window[1])), limit=float(limit), calibration=calibration)
    code = _DIST_MASKS[settings.sdf_mask]
    m = mask.view(np.uint8)
    values = distance_transform(cv2.compare(m[v0:v1, u0:u1], 0, cv2.CMP_EQ), code)
    reads = _reads_foam(mask, px)
    if reads.any():
        a0, b0, a1, b1 = _box(px[reads], pad_in, window)
        c0, d0, c1, d1 = max(a0, u0), max(b0, v0), min(a1, u1), min(b1, v1)
        if c1 > c0 and d1 > d0:
            inside = distance_transform(m[b0:b1, a0:a1], code)
            values[d0 - v0 : d1 - v0, c0 - u0 : c1 - u0] -= inside[d0 - b0 : d1 - b0, c0 - a0 : c1 - a0]
    part = finish_field(values, m[v0:v1, u0:u1], (u0, v0), limit, px_per_m, calibration)
    whole[v0 - window[1] : v1 - window[1], u0 - window[0] : u1 - window[0]] = part.values
    return Field(values=whole, origin=(int(window[0]), int(window[1])), limit=part.limit, calibration=calibration)


def _solve(a: np.ndarray, b: np.ndarray, settings: PerceptionSettings, n_active: int) -> np.ndarray:
    """Metric-space displacement ``z`` from stacked point Jacobians ``a`` (2m, 3) and pushes ``b`` (2m,)."""
    if settings.jacobian == "transpose":
        t = a.T @ b
        at = a @ t
        denom = float(at @ at)
        return t * (float(b @ at) / denom) if denom > 0 else np.zeros(3)
    u, sv, vt = np.linalg.svd(a, full_matrices=False)
    keep = sv > settings.rcond * sv[0]
    gain = np.where(keep, sv / (sv**2 + settings.damping**2 * n_active), 0.0)
    return vt.T @ (gain * (u.T @ b))


def gradient_from_mask(
    mask: np.ndarray,
    calibration: Calibration,
    footprint_points,
    pose,
    settings: PerceptionSettings,
    metric=(1.0, 1.0, 1.0),
) -> Gradient:
    """Configuration-space gradient of the foam cost at ``pose``, from a foam mask.

    At each footprint sample point ``p_i`` (world position at ``pose``) with signed
    distance ``s_i < influence``, the plane push ``(influence - s_i) grad s_i / |grad s_i|``
    points out of the foam. The pushes are mapped into configuration space through the
    footprint Jacobian ``J_i = dp_i/d(x, y, theta)``, in the metric space
    ``z = (x, y, L theta)``: pseudo-inverse (least-squares displacement resolving the
    pushes, minimum metric norm) or transpose (generalized force, scaled by its best
    step). The SDF is computed on a window around the footprint only (``_gradient_field``).

    Parameters
    ----------
    mask : ndarray, shape (h, w), bool
        Foam mask.
    calibration : Calibration
    footprint_points : array_like, shape (n, 2)
        Robot-frame sample points, metres (``footprint_samples``).
    pose : array_like, shape (3,)
        Query pose ``[x, y, theta]``.
    settings : PerceptionSettings
    metric : array_like, shape (3,)
        Positive weights ``[1, 1, L]``, L in metres per radian, as the controller's.

    Returns
    -------
    Gradient
    """
    pose = np.asarray(pose, dtype=float)
    local = np.asarray(footprint_points, dtype=float).reshape(-1, 2)
    weights = np.asarray(metric, dtype=float)
    if weights.shape != (3,) or np.any(weights <= 0):
        raise ValueError(f"metric must be three positive weights [1, 1, L], got {metric!r}")
    world = transform_points(pose, local)
    hgt, wid = mask.shape
    reach = settings.influence + settings.sdf_margin
    px_per_m = calibration.px_per_m
    px = _project(calibration.homography, world)
    pad = int(np.ceil(reach * px_per_m)) + 2
    u0 = max(int(np.floor(px[:, 0].min())) - pad, 0)
    v0 = max(int(np.floor(px[:, 1].min())) - pad, 0)
    u1 = min(int(np.ceil(px[:, 0].max())) + pad + 1, wid)
    v1 = min(int(np.ceil(px[:, 1].max())) + pad + 1, hgt)
    if u1 - u0 < 2 or v1 - v0 < 2:
        return Gradient(np.zeros(3), pose, 0, 0, 0.0, 0.0)
    sdf = _gradient_field(mask, calibration, px, (u0, v0, u1, v1), reach, settings, px_per_m)
    s, grad, valid = sdf._sample(world, px)
    n_valid = int(np.count_nonzero(valid))
    depth = float(max(0.0, -s[valid].min())) if n_valid else 0.0
    norm = np.hypot(grad[:, 0], grad[:, 1])
    active = valid & (s < settings.influence) & (norm > _MIN_GRADIENT)
    m = int(np.count_nonzero(active))
    if m == 0:
        return Gradient(np.zeros(3), pose, 0, n_valid, depth, 0.0)
    push = (settings.influence - s[active])[:, None] * grad[active] / norm[active, None]
    jac = footprint_jacobian(pose, local[active]) / weights  # d p_i / d z, (m, 2, 3)
    a = jac.reshape(-1, 3)
    b = push.reshape(-1)
    z = _solve(a, b, settings, m)
    residual = float(np.sqrt(np.sum((a @ z - b) ** 2) / m))
    return Gradient(z / weights, pose, m, n_valid, depth, residual)
