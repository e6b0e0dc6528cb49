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
  around it, which makes the precise transform cheaper than a full-frame 3x3 one; its
  outside distances only within ``influence`` + 5 px of the footprint, its inside ones
  only around the points that read foam (``gradient._gradient_field``: the same
  gradient, bit for bit). The transform is OpenCV's own, never Intel IPP's, whose
  distances change in their last bit with the window and the thread count
  (``sdf.distance_transform``).

Modules: ``settings`` (the ``perception:`` section), ``calibration`` (homography,
markers), ``segmentation``, ``area`` (reference area, noise floor), ``sdf`` (signed
distance fields), ``gradient`` (configuration-space gradient), ``view`` (the per-cycle
API). Every public name is importable from ``grc.core.perception``.
"""

from grc.core.errors import PerceptionError
from grc.core.perception.area import AreaReference, check_reference_area, measure_reference
from grc.core.perception.calibration import calibration_from_aruco, homography_from_points, polygon_mask
from grc.core.perception.gradient import Gradient, footprint_samples, gradient_from_mask
from grc.core.perception.sdf import Field, signed_distance
from grc.core.perception.segmentation import SegmentationModel, fit_segmentation, segment
from grc.core.perception.settings import PerceptionSettings
from grc.core.perception.view import (
    PerceptionModel,
    View,
    calibrate,
    calibration_key,
    config_gradient,
    observe,
    observe_window,
)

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
    "check_reference_area",
    "measure_reference",
    "Field",
    "signed_distance",
    "Gradient",
    "footprint_samples",
    "gradient_from_mask",
    "PerceptionModel",
    "View",
    "calibrate",
    "calibration_key",
    "observe",
    "observe_window",
    "config_gradient",
]
