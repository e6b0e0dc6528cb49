"""What a camera gives: a ``Frame`` (image + measured pose), and the ``Calibration``
mapping the plane (metres) to the image (pixels). Pure numpy.

A top-down camera over a flat test bed is a homography. The sim knows its own exactly;
a real camera estimates one from markers (see ``grc.core.perception``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class Calibration:
    """Homography from plane coordinates (metres) to pixel coordinates (u right, v down).

    ``image_size`` is ``(width, height)`` in pixels.
    """

    homography: np.ndarray
    image_size: tuple[int, int]

    @classmethod
    def scaled(cls, px_per_m: float, plane_size: tuple[float, float]) -> "Calibration":
        """An ideal camera: pixel ``(u, v) = px_per_m * (x, y)``, covering ``plane_size`` metres."""
        h = np.diag([px_per_m, px_per_m, 1.0])
        size = (int(round(plane_size[0] * px_per_m)), int(round(plane_size[1] * px_per_m)))
        return cls(h, size)

    def to_pixels(self, points) -> np.ndarray:
        """Plane points ``(..., 2)`` in metres to pixel coordinates ``(..., 2)``."""
        return _apply(self.homography, points)

    def to_plane(self, pixels) -> np.ndarray:
        """Pixel coordinates ``(..., 2)`` to plane points ``(..., 2)`` in metres."""
        return _apply(self._inverse, pixels)

    @cached_property
    def _inverse(self) -> np.ndarray:
        return np.linalg.inv(self.homography)

    # Cached: the perception loop asks for the scale at every state.
    @cached_property
    def px_per_m(self) -> float:
        """Mean linear scale at the image centre, pixels per metre."""
        centre = self.to_plane(np.array(self.image_size, dtype=float) / 2)
        step = self.to_pixels(np.array([centre, centre + [1e-3, 0.0], centre + [0.0, 1e-3]]))
        return float((np.linalg.norm(step[1] - step[0]) + np.linalg.norm(step[2] - step[0])) / 2e-3)

    @cached_property
    def m2_per_px(self) -> float:
        """Plane area of one pixel near the image centre, square metres."""
        return 1.0 / self.px_per_m**2


def _apply(h: np.ndarray, points) -> np.ndarray:
    pts = np.asarray(points, dtype=float)
    flat = pts.reshape(-1, 2)
    mapped = np.c_[flat, np.ones(len(flat))] @ h.T
    return (mapped[:, :2] / mapped[:, 2:3]).reshape(pts.shape)


@dataclass(frozen=True)
class Frame:
    """One camera frame with the pose measured when it was taken.

    ``image``: ``(h, w, 3)`` uint8, BGR (OpenCV order).
    ``pose``: measured robot pose ``[x, y, theta]`` in metres and radians, world frame.
    ``t``: backend clock in seconds since ``reset``.
    ``truth``: validation-only figures a simulator knows and a camera cannot see (e.g.
    ``penetration_mm2``, the overlap of the robot with the undeformed real foam). The
    controller and the cost measurement never read it.
    """

    image: np.ndarray
    pose: np.ndarray
    t: float
    truth: dict[str, float] = field(default_factory=dict)
