"""The scenario's ``perception:`` section (``PerceptionSettings``) and the constants the
perception modules share."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2

from grc.core.settings import require

_DIST_MASKS = {3: cv2.DIST_MASK_3, 5: cv2.DIST_MASK_5, "precise": cv2.DIST_MASK_PRECISE}


# Longest length setting accepted, metres: far beyond any camera-watched test bed.
MAX_LENGTH_M = 10.0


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
        # Lengths become pixel counts: bound them (a camera sees metres, not 1e308 m).
        for name in ("influence", "sample_spacing", "sdf_margin"):
            require(getattr(self, name) <= MAX_LENGTH_M, name,
                    f"must be <= {MAX_LENGTH_M:g} metres, got {getattr(self, name)}")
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
