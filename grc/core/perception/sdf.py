"""Signed distance fields of foam masks over pixel windows, sampled bilinearly with their
plane gradients."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from grc.core.frame import Calibration
from grc.core.perception.settings import _DIST_MASKS

_STENCIL = np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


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
        if w >= 2 and h >= 2:  # the neighbours are +1 and +w in the flat array: 1-d takes, 3x faster
            flat = self.values.reshape(-1)
            i00 = r0 * w + c0
            i10 = i00 + w
            top = flat.take(i00) * (1 - fc) + flat.take(i00 + 1) * fc
            bottom = flat.take(i10) * (1 - fc) + flat.take(i10 + 1) * fc
            return top * (1 - fr) + bottom * fr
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


def distance_transform(image: np.ndarray, code: int) -> np.ndarray:
    """``cv2.distanceTransform(image, cv2.DIST_L2, code)`` in float32 pixels, by OpenCV's
    own code, never Intel IPP's.

    OpenCV's x86 wheels route the exact transform (``DIST_MASK_PRECISE``) to IPP, whose
    distances are not correctly rounded and change in their last bit with the image's
    size, a pixel's place in it and the number of OpenCV threads (the machine's cores):
    the same scene gave other logs on one thread than on two. OpenCV's own exact
    transform squares integer distances and rounds their square roots correctly, so a
    pixel's distance depends on the distance only, and sooner here (0.21 ms against
    0.24 ms for 170 x 170 px). The flag is per thread; it is set back after the call.

    Parameters
    ----------
    image : ndarray, shape (h, w), uint8
        Distances are from each non-zero pixel to the nearest zero pixel.
    code : int
        ``cv2.DIST_MASK_3``, ``cv2.DIST_MASK_5`` or ``cv2.DIST_MASK_PRECISE``.

    Returns
    -------
    ndarray, shape (h, w), float32
    """
    ipp = cv2.ipp.useIPP()
    cv2.ipp.setUseIPP(False)
    try:
        return cv2.distanceTransform(image, cv2.DIST_L2, code, dstType=cv2.CV_32F)
    finally:
        cv2.ipp.setUseIPP(ipp)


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
    values = distance_transform(cv2.compare(m, 0, cv2.CMP_EQ), code)
    if inside_needed:
        values -= distance_transform(m, code)
    if limit is None:
        limit = float(np.hypot(u1 - u0, v1 - v0)) * (1.0 / px_per_m)
    return finish_field(values, m, (u0, v0), limit, px_per_m, calibration)


def finish_field(values: np.ndarray, m: np.ndarray, origin: tuple[int, int], limit: float, px_per_m: float,
                 calibration: Calibration) -> Field:
    """The ``Field`` of outside-minus-inside distances.

    Parameters
    ----------
    values : ndarray, shape (h, w), float32
        Pixels to the nearest foam pixel minus pixels to the nearest non-foam pixel
        (``distance_transform``); changed in place.
    m : ndarray, shape (h, w), uint8
        The foam mask they are of.
    origin : tuple of int
        The image pixel ``(u0, v0)`` of ``values[0, 0]``.
    limit : float
        Metres at which ``|s|`` is clipped.
    px_per_m : float
        Pixels per metre.
    calibration : Calibration

    Returns
    -------
    Field
    """
    scale = 1.0 / px_per_m
    # Half a pixel toward zero: outside pixels read >= 1 px, foam pixels <= -1 px.
    values -= np.float32(0.5)
    cv2.add(values, 1.0, dst=values, mask=m)
    values *= np.float32(scale)
    np.clip(values, -limit, limit, out=values)
    return Field(values=values, origin=(int(origin[0]), int(origin[1])), limit=float(limit), calibration=calibration)
