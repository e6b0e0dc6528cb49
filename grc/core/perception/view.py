"""The per-cycle API: ``calibrate`` once on the undeformed scene, ``observe`` each frame,
``config_gradient`` at the controller's query pose."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from grc.core.errors import PerceptionError
from grc.core.frame import Calibration, Frame
from grc.core.geometry import transform_points
from grc.core.perception.area import AreaReference, measure_reference
from grc.core.perception.gradient import Gradient, gradient_from_mask
from grc.core.perception.sdf import Field, _project, signed_distance
from grc.core.perception.segmentation import SegmentationModel, _images, fit_segmentation, segment
from grc.core.perception.settings import PerceptionSettings


@dataclass(frozen=True, eq=False)
class PerceptionModel:
    """What ``calibrate`` learns from the undeformed scene: calibration, the foam
    classifier and the reference area."""

    calibration: Calibration
    segmentation: SegmentationModel
    reference: AreaReference


@dataclass(frozen=True, eq=False)
class View:
    """One frame as perception sees it.

    Attributes
    ----------
    mask : ndarray, shape (h, w), bool
        Foam mask.
    area_mm2 : float
        Visible foam area, mm^2.
    raw_cost_mm2 : float
        Reference area minus visible area, mm^2, signed, before the dead band.
    cost_mm2 : float
        ``raw_cost_mm2``, or 0 when ``|raw_cost_mm2| <= dead_band_mm2``: the
        incremental cost of DESIGN's "Cost semantics".
    lost_mm2 : float
        Area foam in the reference mask and not now, mm^2.
    gained_mm2 : float
        Area foam now and not in the reference mask, mm^2.
    calibration : Calibration
    """

    mask: np.ndarray
    area_mm2: float
    raw_cost_mm2: float
    cost_mm2: float
    lost_mm2: float
    gained_mm2: float
    calibration: Calibration

    def sdf(self, sdf_mask: Literal[3, 5, "precise"] = "precise") -> Field:
        """The whole frame's signed distance field (for display; the gradient computes
        its own window)."""
        return signed_distance(self.mask, self.calibration, sdf_mask=sdf_mask)


def calibrate(
    reference_frames,
    calibration: Calibration,
    settings: PerceptionSettings,
    *,
    foam_bgr=None,
    foam_region: np.ndarray | None = None,
) -> PerceptionModel:
    """Learn segmentation, reference area and noise floor from the undeformed scene.

    Parameters
    ----------
    reference_frames : sequence of Frame or ndarray
        Frames of the undeformed scene (``CameraSpec.noise_floor_frames`` of them), BGR
        uint8, sized ``calibration.image_size``.
    calibration : Calibration
    settings : PerceptionSettings
    foam_bgr, foam_region
        How to recognise the foam colour mode; see ``fit_segmentation``.

    Returns
    -------
    PerceptionModel
    """
    images = _images(reference_frames)
    _check_size(images[0], calibration)
    seg = fit_segmentation(images, settings, foam_bgr=foam_bgr, foam_region=foam_region)
    reference = measure_reference([segment(img, seg) for img in images], calibration, settings)
    return PerceptionModel(calibration, seg, reference)


def calibration_key(
    reference_frames,
    calibration: Calibration,
    settings: PerceptionSettings,
    *,
    foam_bgr=None,
    foam_region: np.ndarray | None = None,
) -> bytes:
    """Digest of everything ``calibrate`` reads: equal keys, equal models.

    For reusing a calibration: with common random numbers, run ``r`` of every controller
    sees the same reference frames.

    Parameters
    ----------
    reference_frames, calibration, settings, foam_bgr, foam_region
        As for ``calibrate``.

    Returns
    -------
    bytes
        A 32-byte SHA-256 digest of the frames' pixels and shapes, the homography and
        image size, the settings and the foam hint.
    """
    h = hashlib.sha256()  # 2x faster than BLAKE2b here (SHA extensions): ~2 ms for 5 frames

    def add(array) -> None:
        a = np.ascontiguousarray(array)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.data if a.size else b"")

    images = _images(reference_frames)
    h.update(len(images).to_bytes(4, "little"))
    for img in images:
        add(img)
    add(np.asarray(calibration.homography, dtype=np.float64))
    h.update(repr(tuple(int(v) for v in calibration.image_size)).encode())
    h.update(repr(settings).encode())
    for hint in (foam_bgr, foam_region):
        h.update(b"-" if hint is None else b"+")
        if hint is not None:
            add(np.asarray(hint))
    return h.digest()


def _check_size(image: np.ndarray, calibration: Calibration) -> None:
    w, h = calibration.image_size
    if image.shape[:2] != (h, w):
        raise PerceptionError(f"frame is {image.shape[1]}x{image.shape[0]} px, calibration is for {w}x{h} px")


def observe(frame: Frame | np.ndarray, model: PerceptionModel, window: tuple[int, int, int, int] | None = None) -> View:
    """Segment one frame and measure its visible-area cost against the reference.

    With ``window``, only that pixel box is segmented; outside it the scene is taken to
    be the reference (the mask is the reference mask there, and the area counts the
    reference frames' *mean* foam there, so the cost is the window's change against
    the mean reference: no bias from the majority-vote mask). Exact when nothing
    outside the window changes, as in the sim away from the robot; on a real camera
    it also drops the noise outside the window (``PerceptionSettings.observe_margin``).

    Parameters
    ----------
    frame : Frame or ndarray
        The frame, or its BGR uint8 image.
    model : PerceptionModel
    window : tuple of int, optional
        ``(u0, v0, u1, v1)``: pixel columns ``u0:u1``, rows ``v0:v1`` (``observe_window``).

    Returns
    -------
    View
    """
    image = frame.image if isinstance(frame, Frame) else frame
    _check_size(image, model.calibration)
    ref = model.reference
    if window is not None and ref.frequency is not None:
        return _observe_window(image, model, window)
    mask = segment(image, model.segmentation)
    m8 = mask.view(np.uint8)
    count = cv2.countNonZero(m8)
    both = cv2.countNonZero(cv2.bitwise_and(m8, ref.mask.view(np.uint8)))
    ref_count = cv2.countNonZero(ref.mask.view(np.uint8))
    area = count * ref.pixel_mm2
    raw = ref.area_mm2 - area
    cost = raw if abs(raw) > ref.dead_band_mm2 else 0.0
    return View(
        mask=mask,
        area_mm2=area,
        raw_cost_mm2=raw,
        cost_mm2=cost,
        lost_mm2=(ref_count - both) * ref.pixel_mm2,
        gained_mm2=(count - both) * ref.pixel_mm2,
        calibration=model.calibration,
    )


def _observe_window(image: np.ndarray, model: PerceptionModel, window: tuple[int, int, int, int]) -> View:
    ref = model.reference
    h, w = ref.mask.shape
    u0, v0 = max(int(window[0]), 0), max(int(window[1]), 0)
    u1, v1 = min(int(window[2]), w), min(int(window[3]), h)
    mask = ref.mask.copy()
    if u1 <= u0 or v1 <= v0:
        inside = np.zeros((0, 0), dtype=np.uint8)
        ref_in = inside
        expected = 0.0
    else:
        inside = segment(np.ascontiguousarray(image[v0:v1, u0:u1]), model.segmentation)
        mask[v0:v1, u0:u1] = inside
        inside = inside.view(np.uint8)
        ref_in = ref.mask[v0:v1, u0:u1].view(np.uint8)
        expected = float(ref.frequency[v0:v1, u0:u1].sum(dtype=np.float64))
    count_in = cv2.countNonZero(inside) if inside.size else 0
    both_in = cv2.countNonZero(cv2.bitwise_and(inside, ref_in)) if inside.size else 0
    ref_count_in = cv2.countNonZero(ref_in) if inside.size else 0
    raw = (expected - count_in) * ref.pixel_mm2
    cost = raw if abs(raw) > ref.dead_band_mm2 else 0.0
    return View(
        mask=mask,
        area_mm2=ref.area_mm2 - raw,
        raw_cost_mm2=raw,
        cost_mm2=cost,
        lost_mm2=(ref_count_in - both_in) * ref.pixel_mm2,
        gained_mm2=(count_in - both_in) * ref.pixel_mm2,
        calibration=model.calibration,
    )


def observe_window(calibration: Calibration, footprint, poses, margin: float) -> tuple[int, int, int, int]:
    """Pixel box ``(u0, v0, u1, v1)`` holding the footprint at every pose plus ``margin``.

    Parameters
    ----------
    calibration : Calibration
    footprint : array_like, shape (m, 2)
        Robot-frame polygon, metres.
    poses : array_like, shape (k, 3)
        Poses ``[x, y, theta]`` (metres, radians): where the robot is and where the
        gradient will be taken.
    margin : float
        Metres beyond the footprint's extent (at least the gradient's reach,
        ``influence + sdf_margin``, so the gradient sees only segmented pixels).

    Returns
    -------
    tuple of int
        Clipped to the image.
    """
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    fp = np.asarray(footprint, dtype=float)
    pts = np.concatenate([transform_points(p, fp) for p in poses])
    px = _project(calibration.homography, pts)
    pad = int(np.ceil(margin * calibration.px_per_m)) + 2
    w, h = calibration.image_size
    u0 = max(int(np.floor(px[:, 0].min())) - pad, 0)
    v0 = max(int(np.floor(px[:, 1].min())) - pad, 0)
    u1 = min(int(np.ceil(px[:, 0].max())) + pad + 1, w)
    v1 = min(int(np.ceil(px[:, 1].max())) + pad + 1, h)
    return (u0, v0, u1, v1)


def config_gradient(view: View, footprint_points, pose, settings: PerceptionSettings, metric=(1.0, 1.0, 1.0)) -> Gradient:
    """Configuration-space gradient at ``pose`` from a ``View``; see ``gradient_from_mask``.

    Parameters
    ----------
    view : View
    footprint_points : array_like, shape (n, 2)
        Robot-frame sample points, metres.
    pose : array_like, shape (3,)
        Query pose: ``Q_{n-1}`` (zero-step lookahead) or ``Q_n`` (one-step).
    settings : PerceptionSettings
    metric : array_like, shape (3,)
        ``[1, 1, L]``.

    Returns
    -------
    Gradient
    """
    return gradient_from_mask(view.mask, view.calibration, footprint_points, pose, settings, metric)
