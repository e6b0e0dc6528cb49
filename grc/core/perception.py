"""Perception: camera frames -> foam mask, visible-area cost, signed distance field, and
the configuration-space gradient the controller follows. numpy + OpenCV only; no I/O.

Everything the controller and the cost measurement know comes from here, and the same
code serves the sim and a real camera: nothing below knows the sim's colours.

Conventions
-----------
- Pixels: ``(u, v)`` = ``calibration.to_pixels((x, y))``; integer coordinates are pixel
  *centres* (OpenCV's convention), and ``mask[v, u]`` is pixel ``(u, v)``.
- Masks are ``(h, w)`` bool arrays, True on foam.
- Signed distance ``s``: metres to the foam boundary, **positive outside the foam,
  negative inside**. The boundary lies half a pixel beyond the last foam pixel centre,
  so the first pixel either side of it has ``|s| = 0.5 px``.
- A gradient returned by ``config_gradient`` is a displacement ``[dx, dy, dtheta]``
  (metres, metres, radians) along which cost **decreases**: it moves the footprint out
  of the foam and out of the influence band.

Segmentation
------------
Calibrated on the reference frames, never on fixed colours: the colours of flat
(non-edge) pixels are clustered into ``colour_modes`` modes, the foam mode is found by
a hint (where the model says foam is, or an approximate colour), and each other mode
gets a Fisher discriminant against the foam with its threshold half way (``split``),
so a pixel half covered by foam is foam half the time. Per frame that is one 3x4
``cv2.transform`` and one ``cv2.inRange``.

Cost and dead band
------------------
The cost of a frame is ``reference_area - visible_area`` in mm^2 (DESIGN, "Cost
semantics"), where ``reference_area`` is the *mean* visible foam area over the
reference frames of the undeformed scene. It is reported signed (negative means more
foam visible than in the reference: bulging foam, or drift beyond the noise floor).
Against the reference mask it splits into ``lost - gained`` (foam pixels that
disappeared minus foam pixels that appeared); that signed difference is exactly
``count(reference) - count(now)``, so pixels flickering on the boundary cancel. The
unsigned alternative ``lost + gained`` (the symmetric difference) would count every
flicker as cost and grow with the boundary length, so it is only reported as a
diagnostic. Any ``|cost|`` at or below the dead band ``noise_floor_factor`` times the
noise floor (the larger of the frame-to-frame standard deviation of the reference
area and the standard deviation predicted from per-pixel flicker, which is steadier
with few frames) is reported as 0; above it the cost is reported whole (a hard dead
band, so real compression is not biased down by the band).

Defaults, and why
-----------------
- ``jacobian="pinv"``: the least-squares rigid displacement (in the controller's metric)
  that resolves the pushes. It is a displacement in metres and radians, so the
  controller's bound ``alpha |Q_n - Q_{n-1}|`` means what it says, and it does not grow
  with the number of sample points in contact (the transpose's generalized force does,
  and weights long contact edges and long lever arms more). The seed authors used it.
  A rigid body cannot move every point by its own push, so the fit resolves them on
  average (deep points stay partly in; ``Gradient.residual`` says by how much).
  ``"transpose"`` is offered: the generalized force ``J^T push`` scaled by the step
  that best resolves the pushes along it (Buss's optimal transpose step).
- ``sdf_mask="precise"``: OpenCV's exact Euclidean transform. Against an analytic disk
  it is within 0.5 px everywhere; the 5x5 chamfer mask is off by up to 0.8 px within
  20 px of the boundary and the 3x3 by up to 1.4 px (``bench/bench_perception.py``).
  The gradient needs the SDF only near the footprint, so it is computed on a window
  around it, which makes the precise transform cheaper than a full-frame 3x3 one.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from grc.core.frame import Frame
from grc.core.frame import Calibration
from grc.core.settings import require
from grc.core.errors import PerceptionError
from grc.core.geometry import footprint_jacobian, sample_polygon, transform_points

__all__ = [
    "PerceptionError",
    "PerceptionSettings",
    "homography_from_points",
    "calibration_from_aruco",
    "polygon_mask",
    "SegmentationModel",
    "fit_segmentation",
    "segment",
    "AreaReference",
    "measure_reference",
    "Field",
    "signed_distance",
    "Gradient",
    "footprint_samples",
    "gradient_from_mask",
    "PerceptionModel",
    "View",
    "calibrate",
    "observe",
    "observe_window",
    "config_gradient",
]

_DIST_MASKS = {3: cv2.DIST_MASK_3, 5: cv2.DIST_MASK_5, "precise": cv2.DIST_MASK_PRECISE}
# Discriminant channels are written as uint8 ``_MID + _SCALE * p``, ``p`` = signed
# position relative to the threshold in units of the mode separation: foam is <= _MID.
_MID = 128.0
_SCALE = 100.0
_MIN_GRADIENT = 0.1  # |grad s| below this (per metre / per metre) has no usable direction
_STENCIL = np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])




# ---------------------------------------------------------------------- settings


@dataclass(frozen=True)
class PerceptionSettings:
    """The scenario's ``perception:`` section.

    Attributes
    ----------
    influence : float
        Metres. Sample points whose signed distance is below this are pushed; a point
        on the boundary is pushed by ``influence``, one ``d`` deep by ``influence + d``.
    sample_spacing : float
        Metres between footprint sample points (boundary and interior grid).
    jacobian : {"pinv", "transpose"}
        How the pushes map into configuration space (module docstring, "Defaults").
    rcond : float
        Relative singular-value cutoff of the pseudo-inverse, in ``(0, 1)``.
    damping : float
        Tikhonov damping of the pseudo-inverse, dimensionless (relative to one point's
        translational stiffness); 0 is the plain pseudo-inverse. Damps rotations fitted
        to small differences between nearby pushes.
    sdf_mask : {3, 5, "precise"}
        ``cv2.distanceTransform`` mask: 3x3 or 5x5 chamfer, or exact Euclidean.
    sdf_margin : float
        Metres. The gradient's SDF is computed on a window reaching
        ``influence + sdf_margin`` beyond the footprint; penetration deeper than that
        saturates (it reads as that depth, with no direction).
    colour_modes : int
        Colour modes looked for in the reference frames, foam included (2 to 4):
        background, robot, rigid obstacles... Extra modes are harmless; a mode that
        falls within ``min_separation`` of the foam is merged into it.
    split : float
        Where the foam/other threshold lies between the foam colour mode (0) and the
        other mode (1), in ``(0, 1)``; 0.5 classifies a pixel half covered by foam as
        half the time foam, so boundaries are unbiased.
    min_separation : float
        Mahalanobis distance (pooled standard deviations) below which a colour mode is
        taken to be foam too (> 0).
    noise_floor_factor : float
        The dead band is this many noise-floor standard deviations (>= 0).
    min_dead_band_mm2 : float
        Lower bound of the dead band, mm^2 (>= 0).
    blur : int
        Gaussian blur kernel (odd, >= 3) applied before segmentation; 0 for none.
    observe_margin : float or None
        Metres. When set, each frame is segmented only in a window reaching this far
        (at least ``influence + sdf_margin``) beyond the footprint at the robot's pose
        and the next gradient's query poses; outside it the reference stands in
        (``observe``). Exact in the sim, where foam away from the robot does not move;
        None (the default) segments the whole frame, as a real camera's drift or a
        foam block moving as a whole needs.
    """

    influence: float = 0.01
    sample_spacing: float = 0.005
    jacobian: Literal["pinv", "transpose"] = "pinv"
    rcond: float = 1e-3
    damping: float = 0.0
    sdf_mask: Literal[3, 5, "precise"] = "precise"
    sdf_margin: float = 0.03
    colour_modes: int = 4
    split: float = 0.5
    min_separation: float = 4.0
    noise_floor_factor: float = 4.0
    min_dead_band_mm2: float = 0.0
    blur: int = 0
    observe_margin: float | None = None

    def __post_init__(self) -> None:
        require(self.influence > 0, "influence", f"must be > 0 metres, got {self.influence}")
        require(self.sample_spacing > 0, "sample_spacing", f"must be > 0 metres, got {self.sample_spacing}")
        require(self.jacobian in ("pinv", "transpose"), "jacobian", f"must be 'pinv' or 'transpose', got {self.jacobian!r}")
        require(0 < self.rcond < 1, "rcond", f"must be in (0, 1), got {self.rcond}")
        require(self.damping >= 0, "damping", f"must be >= 0, got {self.damping}")
        require(self.sdf_mask in _DIST_MASKS, "sdf_mask", f"must be 3, 5 or 'precise', got {self.sdf_mask!r}")
        require(self.sdf_margin >= 0, "sdf_margin", f"must be >= 0 metres, got {self.sdf_margin}")
        require(
            isinstance(self.colour_modes, int) and 2 <= self.colour_modes <= 4,
            "colour_modes",
            f"must be an integer from 2 to 4, got {self.colour_modes!r}",
        )
        require(0 < self.split < 1, "split", f"must be in (0, 1), got {self.split}")
        require(self.min_separation > 0, "min_separation", f"must be > 0, got {self.min_separation}")
        require(self.noise_floor_factor >= 0, "noise_floor_factor", f"must be >= 0, got {self.noise_floor_factor}")
        require(self.min_dead_band_mm2 >= 0, "min_dead_band_mm2", f"must be >= 0 mm^2, got {self.min_dead_band_mm2}")
        require(
            self.observe_margin is None or self.observe_margin >= self.influence + self.sdf_margin,
            "observe_margin",
            f"must be null or >= influence + sdf_margin ({self.influence + self.sdf_margin:g} m), "
            f"got {self.observe_margin}",
        )
        require(
            self.blur == 0 or (self.blur >= 3 and self.blur % 2 == 1),
            "blur",
            f"must be 0 (none) or an odd kernel size >= 3, got {self.blur}",
        )


# ------------------------------------------------------------------- calibration


def homography_from_points(plane_pts, pixel_pts, image_size: tuple[int, int], ransac_px: float | None = None) -> Calibration:
    """Fit the plane -> image homography to point correspondences.

    Parameters
    ----------
    plane_pts : array_like, shape (n, 2)
        Points on the plane, metres; ``n >= 4``, not all collinear.
    pixel_pts : array_like, shape (n, 2)
        The same points in the image, pixels (integer = pixel centre).
    image_size : tuple of int
        ``(width, height)`` of the images the calibration is for, pixels.
    ransac_px : float, optional
        Reprojection threshold in pixels for RANSAC; None fits all points by least
        squares.

    Returns
    -------
    Calibration
        Homography normalised to ``H[2, 2] = 1``.

    Raises
    ------
    PerceptionError
        Too few or degenerate correspondences.

    Examples
    --------
    >>> plane = [[0, 0], [0.1, 0], [0.1, 0.2], [0, 0.2]]
    >>> pixels = [[10, 20], [110, 20], [110, 220], [10, 220]]
    >>> homography_from_points(plane, pixels, (200, 300)).to_pixels([0.05, 0.1]).round(3)
    array([ 60., 120.])
    """
    plane = np.asarray(plane_pts, dtype=np.float64).reshape(-1, 2)
    pixels = np.asarray(pixel_pts, dtype=np.float64).reshape(-1, 2)
    if len(plane) != len(pixels):
        raise PerceptionError(f"homography: {len(plane)} plane points but {len(pixels)} pixel points")
    if len(plane) < 4:
        raise PerceptionError(f"homography: need at least 4 correspondences, got {len(plane)}")
    method, threshold = (cv2.RANSAC, float(ransac_px)) if ransac_px is not None else (0, 3.0)
    h, _ = cv2.findHomography(plane, pixels, method, threshold)
    if h is None or not np.all(np.isfinite(h)) or abs(h[2, 2]) < 1e-12:
        raise PerceptionError("homography: the correspondences are degenerate (collinear or repeated points)")
    return Calibration(h / h[2, 2], (int(image_size[0]), int(image_size[1])))


def calibration_from_aruco(
    image: np.ndarray,
    marker_plane_corners: Mapping[int, np.ndarray],
    dictionary: int = cv2.aruco.DICT_4X4_50,
    min_markers: int = 2,
) -> Calibration:
    """Calibrate a camera from ArUco markers lying at known places on the plane.

    Parameters
    ----------
    image : ndarray, shape (h, w, 3) or (h, w), uint8
        A frame showing the markers.
    marker_plane_corners : mapping of int to array_like, shape (4, 2)
        For each marker id, its four corners on the plane in metres, in ArUco order:
        the printed marker's top-left, top-right, bottom-right, bottom-left corner.
    dictionary : int
        A ``cv2.aruco.DICT_*`` constant.
    min_markers : int
        Fewest known markers that must be detected.

    Returns
    -------
    Calibration
        Least-squares homography over every detected corner, sized to ``image``.

    Raises
    ------
    PerceptionError
        Fewer than ``min_markers`` of the known markers were detected.
    """
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(dictionary), params)
    corners, ids, _ = detector.detectMarkers(grey)
    found = [] if ids is None else [int(i) for i in np.ravel(ids)]
    known = [(k, c) for k, c in zip(found, corners) if k in marker_plane_corners]
    if len(known) < min_markers:
        raise PerceptionError(
            f"aruco: detected {len(known)} of the known markers {sorted(marker_plane_corners)} "
            f"(found ids {sorted(found)}), need {min_markers}"
        )
    plane = np.concatenate([np.asarray(marker_plane_corners[k], dtype=float).reshape(4, 2) for k, _ in known])
    pixels = np.concatenate([np.asarray(c, dtype=float).reshape(4, 2) for _, c in known])
    return homography_from_points(plane, pixels, (grey.shape[1], grey.shape[0]))


def polygon_mask(polygons: Sequence[np.ndarray], calibration: Calibration) -> np.ndarray:
    """Rasterize plane polygons (metres) into an image mask, ``(h, w)`` bool
    (``cv2.fillPoly``: pixels on the outline are included).

    For ``calibrate(..., foam_region=...)``: the model world's foam blocks say where
    foam is expected, which identifies the foam colour whatever it is.
    """
    w, h = calibration.image_size
    out = np.zeros((h, w), dtype=np.uint8)
    shift = 4
    pts = [np.rint(calibration.to_pixels(np.asarray(p, dtype=float)) * (1 << shift)).astype(np.int32) for p in polygons]
    if pts:
        cv2.fillPoly(out, pts, 1, lineType=cv2.LINE_8, shift=shift)
    return out.view(bool)


# ------------------------------------------------------------------ segmentation


@dataclass(frozen=True, eq=False)
class SegmentationModel:
    """A foam/not-foam pixel classifier calibrated on reference frames.

    For each other colour mode ``k``, a Fisher discriminant between the foam mode and
    mode ``k`` with its threshold ``split`` of the way from the foam to mode ``k``; a
    pixel is foam when it is on the foam side of every one.

    Attributes
    ----------
    foam_bgr : ndarray, shape (3,)
        Mean foam colour, BGR grey levels.
    foam_cov : ndarray, shape (3, 3)
        Foam colour covariance, grey levels squared.
    modes_bgr : ndarray, shape (k, 3)
        The other colour modes' means (background, robot, ...), ``1 <= k <= 3``.
    separations : ndarray, shape (k,)
        Mahalanobis distance from the foam mode to each other mode (pooled standard
        deviations): how safely the classes part.
    transform : ndarray, shape (3, 4), float32
        Affine BGR -> discriminant map for ``cv2.transform``; foam where every output
        channel is ``<= 128``. Unused channels are constant 0.
    blur : int
        Gaussian kernel applied before classifying; 0 for none.
    """

    foam_bgr: np.ndarray
    foam_cov: np.ndarray
    modes_bgr: np.ndarray
    separations: np.ndarray
    transform: np.ndarray
    blur: int = 0


def segment(image: np.ndarray, model: SegmentationModel) -> np.ndarray:
    """Foam mask of one frame.

    Parameters
    ----------
    image : ndarray, shape (h, w, 3), uint8
        BGR frame.
    model : SegmentationModel

    Returns
    -------
    ndarray, shape (h, w), bool
        True on foam.
    """
    if model.blur:
        image = cv2.GaussianBlur(image, (model.blur, model.blur), 0)
    channels = cv2.transform(image, model.transform)
    mask = cv2.inRange(channels, (0, 0, 0), (_MID, _MID, _MID))
    np.bitwise_and(mask, 1, out=mask)
    return mask.view(bool)


def _images(frames) -> list[np.ndarray]:
    images = [f.image if isinstance(f, Frame) else np.asarray(f) for f in frames]
    if not images:
        raise PerceptionError("calibration needs at least one reference frame")
    shape = images[0].shape
    for img in images:
        if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
            raise PerceptionError(f"frames must be (h, w, 3) uint8 BGR, got {img.shape} {img.dtype}")
        if img.shape != shape:
            raise PerceptionError(f"reference frames differ in shape: {img.shape} vs {shape}")
    return images


def _flat_pixels(image: np.ndarray) -> np.ndarray:
    """Pixels whose 3x3 neighbourhood is flat: not on an edge between two colours.

    Edge pixels mix two colours; left in, they can form colour modes of their own."""
    spread = cv2.morphologyEx(image, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)).max(axis=2)
    return spread <= 3 * float(np.median(spread)) + 1


def _sample_pixels(images, region: np.ndarray | None, blur: int, max_samples: int = 20_000):
    """Colour samples ``(n, 3)`` from flat pixels of all frames, and whether each is in ``region``.

    20,000 samples estimate four colour modes well and keep k-means at ~70 ms: it runs
    once per execution, before the first state.
    """
    colours, inside = [], []
    per_frame = max(1, max_samples // len(images))
    for img in images:
        if blur:
            img = cv2.GaussianBlur(img, (blur, blur), 0)
        keep = np.flatnonzero(_flat_pixels(img))
        keep = keep[:: max(1, len(keep) // per_frame)]
        colours.append(img.reshape(-1, 3)[keep].astype(np.float64))
        if region is not None:
            inside.append(region.reshape(-1)[keep])
    return np.concatenate(colours), (np.concatenate(inside) if region is not None else None)


def _kmeans(x: np.ndarray, seed: np.ndarray, k: int, iterations: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic k-means: the first centre at ``seed``, the rest by farthest point."""
    centres = [np.asarray(seed, dtype=float)]
    nearest = ((x - centres[0]) ** 2).sum(axis=1)
    for _ in range(1, k):
        centres.append(x[int(np.argmax(nearest))])
        nearest = np.minimum(nearest, ((x - centres[-1]) ** 2).sum(axis=1))
    c = np.array(centres)
    xt = np.ascontiguousarray(x.T)
    labels = np.zeros(len(x), dtype=np.intp)
    for _ in range(iterations):
        labels = _sq_dist(xt, c).argmin(axis=0)
        counts = np.bincount(labels, minlength=k)
        sums = np.stack([np.bincount(labels, weights=x[:, j], minlength=k) for j in range(3)], axis=1)
        new = np.where(counts[:, None] > 0, sums / np.maximum(counts, 1)[:, None], c)
        if np.allclose(new, c, atol=1e-3):
            break
        c = new
    return c, labels


def _sq_dist(xt: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Squared distances ``(k, n)`` from points ``xt`` (3, n) to centres ``c`` (k, 3).

    Channel by channel on contiguous rows: the same sums in the same order as
    ``((x[:, None] - c[None]) ** 2).sum(axis=2)`` (bit-identical labels), ~10x faster.
    """
    out = np.empty((len(c), xt.shape[1]))
    for i, ci in enumerate(c):
        d = xt[0] - ci[0]
        np.multiply(d, d, out=out[i])
        for ch in (1, 2):
            d = xt[ch] - ci[ch]
            out[i] += d * d
    return out


def _robust_stats(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and covariance (regularised by 1 grey level^2) after trimming beyond 3.5 sigma."""
    mean = x.mean(axis=0)
    cov = np.cov(x, rowvar=False) + np.eye(3) if len(x) > 3 else np.eye(3)
    d2 = np.einsum("ni,ij,nj->n", x - mean, np.linalg.inv(cov), x - mean)
    kept = x[d2 <= 3.5**2]
    if len(kept) > 3:
        mean = kept.mean(axis=0)
        cov = np.cov(kept, rowvar=False) + np.eye(3)
    return mean, cov


def fit_segmentation(
    frames,
    settings: PerceptionSettings,
    *,
    foam_bgr=None,
    foam_region: np.ndarray | None = None,
) -> SegmentationModel:
    """Calibrate the foam classifier on reference frames of the undeformed scene.

    The colours of flat (non-edge) pixels are clustered into ``settings.colour_modes``
    modes; the foam mode is identified by a hint, and its statistics then come from
    the data, so the classifier follows the camera's actual colours. A colour absent
    from the reference frames is judged by the same discriminants and may read as
    foam: the reference frames must show all the camera will see, the robot included.

    Parameters
    ----------
    frames : sequence of Frame or ndarray
        Reference frames (BGR uint8), all one shape.
    settings : PerceptionSettings
    foam_bgr : array_like, shape (3,), optional
        Approximate foam colour: the mode nearest it is foam.
    foam_region : ndarray, shape (h, w), bool, optional
        Where foam is expected (e.g. ``polygon_mask`` of the model's blocks): the mode
        covering most of it is foam. Takes precedence over ``foam_bgr``.

    Returns
    -------
    SegmentationModel

    Raises
    ------
    PerceptionError
        No hint, or no colour mode other than foam.
    """
    images = _images(frames)
    if foam_bgr is None and foam_region is None:
        raise PerceptionError("segmentation: give foam_bgr (approximate foam colour) or foam_region (expected foam mask)")
    region = None
    if foam_region is not None:
        region = np.asarray(foam_region, dtype=bool)
        if region.shape != images[0].shape[:2]:
            raise PerceptionError(f"foam_region is {region.shape}, frames are {images[0].shape[:2]}")
    x, inside = _sample_pixels(images, region, settings.blur)
    if inside is not None and not inside.any():
        raise PerceptionError("segmentation: foam_region covers no usable pixel")
    seed = np.median(x[inside], axis=0) if inside is not None else np.asarray(foam_bgr, dtype=float)
    centres, labels = _kmeans(x, seed, settings.colour_modes)
    if inside is not None:
        foam = int(np.argmax(np.bincount(labels[inside], minlength=len(centres))))
    else:
        foam = int(np.argmin(((centres - seed) ** 2).sum(axis=1)))

    stats = {k: _robust_stats(x[labels == k]) for k in range(len(centres)) if np.count_nonzero(labels == k) > 0}
    foam_members = labels == foam
    while True:  # merge modes too close to the foam (k-means split the foam) into it
        mu_f, cov_f = _robust_stats(x[foam_members])
        others: dict[int, float] = {}
        merged = False
        for k, (mu_k, cov_k) in stats.items():
            if k == foam or np.any(foam_members & (labels == k)):
                continue
            delta = mu_k - mu_f
            sep = float(np.sqrt(delta @ np.linalg.solve((cov_f + cov_k) / 2, delta)))
            if sep < settings.min_separation:
                foam_members = foam_members | (labels == k)
                merged = True
            else:
                others[k] = sep
        if not merged:
            break
    if not others:
        raise PerceptionError(
            f"segmentation: no colour mode differs from the foam by {settings.min_separation} standard deviations; "
            "the reference frames show foam only, or the foam colour is not separable"
        )

    rows = np.zeros((3, 4))
    modes, seps = [], []
    for row, (k, sep) in enumerate(sorted(others.items(), key=lambda kv: kv[1])):
        mu_k, cov_k = stats[k]
        w = np.linalg.solve((cov_f + cov_k) / 2, mu_k - mu_f)
        a, b = w @ mu_f, w @ mu_k
        t = a + settings.split * (b - a)
        rows[row, :3] = _SCALE * w / (b - a)
        rows[row, 3] = _MID - _SCALE * t / (b - a)
        modes.append(mu_k)
        seps.append(sep)
    return SegmentationModel(
        foam_bgr=mu_f,
        foam_cov=cov_f,
        modes_bgr=np.array(modes),
        separations=np.array(seps),
        transform=rows.astype(np.float32),
        blur=settings.blur,
    )


# ----------------------------------------------------------------- area and noise


@dataclass(frozen=True, eq=False)
class AreaReference:
    """The undeformed scene's visible foam, measured over the reference frames.

    Attributes
    ----------
    mask : ndarray, shape (h, w), bool
        Reference foam mask: pixels foam in at least half the reference frames.
    area_mm2 : float
        Mean visible foam area over the reference frames, mm^2.
    frame_std_mm2 : float
        Sample standard deviation of the visible area over the frames, mm^2 (0 for one
        frame).
    flicker_std_mm2 : float
        Standard deviation of the area predicted from pixels that flip between frames
        (independent pixels), mm^2.
    dead_band_mm2 : float
        ``|cost|`` at or below this is reported as 0, mm^2.
    pixel_mm2 : float
        Plane area of one pixel (at the image centre), mm^2.
    frames : int
        Number of reference frames.
    frequency : ndarray, shape (h, w), float32, optional
        Fraction of the reference frames in which each pixel was foam (its sum is the
        mean foam pixel count): the reference outside a window (``observe``).
    """

    mask: np.ndarray
    area_mm2: float
    frame_std_mm2: float
    flicker_std_mm2: float
    dead_band_mm2: float
    pixel_mm2: float
    frames: int
    frequency: np.ndarray | None = None

    @property
    def noise_floor_mm2(self) -> float:
        """Standard deviation of the visible area of an unchanged scene, mm^2."""
        return max(self.frame_std_mm2, self.flicker_std_mm2)


def measure_reference(masks: Sequence[np.ndarray], calibration: Calibration, settings: PerceptionSettings) -> AreaReference:
    """Reference area, noise floor and dead band from the reference frames' foam masks.

    Parameters
    ----------
    masks : sequence of ndarray, shape (h, w), bool
        Foam masks of the reference frames.
    calibration : Calibration
    settings : PerceptionSettings

    Returns
    -------
    AreaReference
    """
    n = len(masks)
    pixel_mm2 = calibration.m2_per_px * 1e6
    counts = np.array([cv2.countNonZero(m.view(np.uint8)) for m in masks], dtype=float)
    votes = np.zeros(masks[0].shape, dtype=np.uint16)
    for m in masks:
        votes += m
    frame_std = float(counts.std(ddof=1)) * pixel_mm2 if n > 1 else 0.0
    flicker_std = 0.0
    if n > 1:
        hist = np.bincount(votes.ravel(), minlength=n + 1).astype(float)
        p = np.arange(n + 1) / n
        flicker_std = float(np.sqrt(np.sum(hist * p * (1 - p)) * n / (n - 1))) * pixel_mm2
    band = max(settings.noise_floor_factor * max(frame_std, flicker_std), settings.min_dead_band_mm2)
    return AreaReference(
        mask=(2 * votes >= n),
        area_mm2=float(counts.mean()) * pixel_mm2,
        frame_std_mm2=frame_std,
        flicker_std_mm2=flicker_std,
        dead_band_mm2=band,
        pixel_mm2=pixel_mm2,
        frames=n,
        frequency=(votes / np.float32(n)).astype(np.float32),
    )


# -------------------------------------------------------------- signed distance


@dataclass(frozen=True, eq=False)
class Field:
    """Signed distance to the foam boundary over a pixel window of the image.

    Attributes
    ----------
    values : ndarray, shape (h, w), float32
        Metres; positive outside the foam, negative inside. ``values[r, c]`` is image
        pixel ``(u, v) = (c + origin[0], r + origin[1])``. Distances are pixel distances
        at the calibration's central scale (exact for an ideal top-down camera).
    origin : tuple of int
        ``(u0, v0)``, the image pixel of ``values[0, 0]``.
    limit : float
        Metres; ``|values|`` is clipped here (beyond it the window cannot tell).
    calibration : Calibration
    """

    values: np.ndarray
    origin: tuple[int, int]
    limit: float
    calibration: Calibration

    def sample(self, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Bilinear signed distance and its plane gradient at plane points.

        Parameters
        ----------
        points : array_like, shape (n, 2)
            Plane points, metres.

        Returns
        -------
        s : ndarray, shape (n,)
            Signed distance, metres (positive outside foam).
        grad : ndarray, shape (n, 2)
            ``ds/d(x, y)`` in the plane frame (metres per metre), by central differences
            one pixel either side; about unit length away from ridges.
        valid : ndarray, shape (n,), bool
            Whether the point lies inside the window (others read as ``limit``, no
            gradient).
        """
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        return self._sample(pts, _project(self.calibration.homography, pts))

    def values_at(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Bilinear signed distance only (no gradient) at plane points: ``sample``'s
        ``s`` and ``valid``, bit for bit, at a fifth of its work.

        Parameters
        ----------
        points : array_like, shape (n, 2)
            Plane points, metres.

        Returns
        -------
        s : ndarray, shape (n,)
            Signed distance, metres (``limit`` outside the window).
        valid : ndarray, shape (n,), bool
        """
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        local, valid = self._local(_project(self.calibration.homography, pts))
        s1 = self._bilinear(local[:, None, :])
        return np.where(valid, s1[:, 0], self.limit), valid

    def _local(self, px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h, w = self.values.shape
        local = px - np.asarray(self.origin, dtype=float)
        valid = (local[:, 0] >= -0.5) & (local[:, 0] <= w - 0.5) & (local[:, 1] >= -0.5) & (local[:, 1] <= h - 0.5)
        return local, valid

    def _bilinear(self, at: np.ndarray) -> np.ndarray:
        """Bilinear values at window pixel positions ``at`` (..., 2), clamped to the window."""
        h, w = self.values.shape
        c = np.clip(at[..., 0], 0, w - 1)
        r = np.clip(at[..., 1], 0, h - 1)
        c0 = np.minimum(c.astype(np.intp), max(w - 2, 0))  # c >= 0: truncation is floor
        r0 = np.minimum(r.astype(np.intp), max(h - 2, 0))
        fc, fr = c - c0, r - r0
        c1, r1 = np.minimum(c0 + 1, w - 1), np.minimum(r0 + 1, h - 1)
        v = self.values
        top = v[r0, c0] * (1 - fc) + v[r0, c1] * fc
        bottom = v[r1, c0] * (1 - fc) + v[r1, c1] * fc
        return top * (1 - fr) + bottom * fr

    def _sample(self, pts: np.ndarray, px: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        local, valid = self._local(px)
        s5 = self._bilinear(local[:, None, :] + _STENCIL)  # (n, 5): centre, +u, -u, +v, -v
        s = np.where(valid, s5[:, 0], self.limit)
        d_uv = np.stack([(s5[:, 1] - s5[:, 2]) / 2, (s5[:, 3] - s5[:, 4]) / 2], axis=1)  # per pixel
        grad = np.einsum("nij,ni->nj", _pixel_jacobian(self.calibration.homography, pts), d_uv)
        grad[~valid] = 0.0
        return s, grad, valid

    def gradient(self) -> np.ndarray:
        """Plane gradient of the whole window, ``(h, w, 2)``: ``ds/dx, ds/dy`` per metre."""
        h, w = self.values.shape
        cols, rows = np.meshgrid(np.arange(w) + self.origin[0], np.arange(h) + self.origin[1])
        plane = self.calibration.to_plane(np.stack([cols, rows], axis=-1).reshape(-1, 2).astype(float))
        _, grad, _ = self.sample(plane)
        return grad.reshape(h, w, 2)


def _project(h: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Plane points ``(n, 2)`` to pixels through homography ``h`` (``Calibration.to_pixels``
    without its generality, for the per-cycle path)."""
    xyw = points @ h[:, :2].T + h[:, 2]
    return xyw[:, :2] / xyw[:, 2:3]


def _pixel_jacobian(h: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``d(u, v)/d(x, y)`` of the homography at plane points, ``(n, 2, 2)``."""
    xyw = points @ h[:, :2].T + h[:, 2]
    wgt = xyw[:, 2:3]
    uv = xyw[:, :2] / wgt
    jac = np.empty((len(points), 2, 2))
    jac[:, 0, :] = (h[0, :2] - uv[:, 0:1] * h[2, :2]) / wgt
    jac[:, 1, :] = (h[1, :2] - uv[:, 1:2] * h[2, :2]) / wgt
    return jac


def signed_distance(
    mask: np.ndarray,
    calibration: Calibration,
    *,
    window: tuple[int, int, int, int] | None = None,
    limit: float | None = None,
    sdf_mask: Literal[3, 5, "precise"] = "precise",
) -> Field:
    """Signed distance field of a foam mask, metres, positive outside the foam.

    Two ``cv2.distanceTransform`` passes: the foam pixels' distance to the nearest
    non-foam pixel and the non-foam pixels' distance to the nearest foam pixel; their
    difference, moved half a pixel toward zero so the zero level lies on the boundary
    between the pixels. Only ``window`` is transformed: outside it nothing is known, so
    distances are exact up to each pixel's distance from the window's edge (the image's
    own edge is not a boundary: foam touching it is taken to go on).

    Parameters
    ----------
    mask : ndarray, shape (h, w), bool
        Foam mask.
    calibration : Calibration
        Converts pixels to metres (central scale).
    window : tuple of int, optional
        ``(u0, v0, u1, v1)``, pixel columns ``u0:u1`` and rows ``v0:v1``; the whole
        image by default.
    limit : float, optional
        Metres at which ``|s|`` is clipped; the window's diagonal by default.
    sdf_mask : {3, 5, "precise"}
        Distance transform mask (see ``PerceptionSettings.sdf_mask``).

    Returns
    -------
    Field
    """
    hgt, wid = mask.shape
    return _signed_distance(
        mask, calibration, window if window is not None else (0, 0, wid, hgt), limit, sdf_mask, calibration.px_per_m
    )


def _signed_distance(mask, calibration, window, limit, sdf_mask, px_per_m, inside_needed=True) -> Field:
    """``signed_distance`` with the scale given; without ``inside_needed`` the foam
    pixels' depths are not computed (they read +0.5 px, not negative): only for callers
    that read no foam pixel."""
    u0, v0, u1, v1 = window
    m = mask.view(np.uint8)[v0:v1, u0:u1]
    code = _DIST_MASKS[sdf_mask]
    values = cv2.distanceTransform(cv2.compare(m, 0, cv2.CMP_EQ), cv2.DIST_L2, code, dstType=cv2.CV_32F)
    if inside_needed:
        values -= cv2.distanceTransform(m, cv2.DIST_L2, code, dstType=cv2.CV_32F)
    scale = 1.0 / px_per_m
    if limit is None:
        limit = float(np.hypot(u1 - u0, v1 - v0)) * scale
    # Half a pixel toward zero: outside pixels read >= 1 px, foam pixels <= -1 px.
    values -= np.float32(0.5)
    cv2.add(values, 1.0, dst=values, mask=m)
    values *= np.float32(scale)
    np.clip(values, -limit, limit, out=values)
    return Field(values=values, origin=(int(u0), int(v0)), limit=float(limit), calibration=calibration)


# ------------------------------------------------------------------- the gradient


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
    """Robot-frame sample points ``(n, 2)`` of a footprint polygon, every ``sample_spacing``."""
    return sample_polygon(footprint, settings.sample_spacing)


def _touches_foam(mask: np.ndarray, px: np.ndarray) -> bool:
    """Whether sampling at pixel positions ``px`` (bilinear, one pixel either side)
    reads any foam pixel: if not, the foam's depths need not be computed."""
    h, w = mask.shape
    base = np.floor(px).astype(np.intp)
    steps = np.arange(-1, 3)
    cols = np.clip(base[:, 0, None] + steps, 0, w - 1)  # (n, 4)
    rows = np.clip(base[:, 1, None] + steps, 0, h - 1)
    return bool(mask[rows[:, :, None], cols[:, None, :]].any())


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
    step). The SDF is computed on a window around the footprint only.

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
    sdf = _signed_distance(
        mask, calibration, (u0, v0, u1, v1), reach, settings.sdf_mask, px_per_m, _touches_foam(mask, px)
    )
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


# ------------------------------------------------------------ the per-cycle API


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
