"""Camera calibration: a homography from point correspondences or from ArUco markers at
known places, and plane polygons rasterized through it."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import cv2
import numpy as np

from grc.core.errors import PerceptionError
from grc.core.frame import Calibration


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
    """Rasterize plane polygons into an image mask.

    For ``calibrate(..., foam_region=...)``: the model world's foam blocks say where
    foam is expected, which identifies the foam colour whatever it is.

    Parameters
    ----------
    polygons : sequence of ndarray, each shape (k, 2)
        Polygons on the plane, metres (e.g. the model's foam blocks), either winding.
    calibration : Calibration
        Plane -> image homography and the image size ``(w, h)``, pixels.

    Returns
    -------
    ndarray of bool, shape (h, w)
        True on pixels inside any polygon; pixels on the outline are included (``cv2.fillPoly``, vertices
        at 1/16-pixel precision, integer pixel coordinates at pixel centres). Parts outside the image are
        clipped; overlapping polygons are simply unioned.
    """
    w, h = calibration.image_size
    out = np.zeros((h, w), dtype=np.uint8)
    shift = 4
    pts = [np.rint(calibration.to_pixels(np.asarray(p, dtype=float)) * (1 << shift)).astype(np.int32) for p in polygons]
    if pts:
        cv2.fillPoly(out, pts, 1, lineType=cv2.LINE_8, shift=shift)
    return out.view(bool)
