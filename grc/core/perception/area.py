"""The reference foam area, its noise floor and dead band (``grc.core.perception``,
"Cost and dead band")."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from grc.core.errors import PerceptionError
from grc.core.frame import Calibration
from grc.core.perception.settings import PerceptionSettings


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


# The real foam differs from the model by its perturbations (a few percent of the area);
# a reference that sees half or twice the model's foam has not segmented the foam at all
# (saturating noise, a camera too coarse, the wrong colours), and every cost it measured
# would be wrong, often exactly 0 under a huge dead band.
REFERENCE_AREA_TOLERANCE = 0.5


def check_reference_area(reference: AreaReference, expected_mm2: float,
                         tolerance: float = REFERENCE_AREA_TOLERANCE) -> None:
    """Refuse a reference whose visible foam area is far from the model's.

    Parameters
    ----------
    reference : AreaReference
        The measured undeformed scene.
    expected_mm2 : float
        The model world's foam area in view, mm^2 (0: nothing to compare with).
    tolerance : float
        Allowed relative difference, dimensionless.

    Raises
    ------
    PerceptionError
        When ``|seen - expected| > tolerance * expected``.

    Examples
    --------
    >>> ref = AreaReference(np.zeros((1, 1), bool), 900.0, 0.0, 0.0, 0.0, 1.0, 5)
    >>> check_reference_area(ref, 1000.0)
    >>> check_reference_area(ref, 3000.0)
    Traceback (most recent call last):
    ...
    grc.core.errors.PerceptionError: the camera sees 900 mm^2 of foam where the model has 3000 mm^2: segmentation failed (noise, resolution or colours)
    """
    if expected_mm2 > 0 and abs(reference.area_mm2 - expected_mm2) > tolerance * expected_mm2:
        raise PerceptionError(f"the camera sees {reference.area_mm2:.0f} mm^2 of foam where the model has "
                              f"{expected_mm2:.0f} mm^2: segmentation failed (noise, resolution or colours)")

