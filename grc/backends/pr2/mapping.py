"""The plane <-> gripper mapping the PR2 backend and the simulated PR2 both use, the safe
path back to the start, and the plane <-> camera calibration. Pure numpy (OpenCV only for
an ArUco calibration).

Frames
------
``base_link`` is the PR2's base frame (x forward, y left, z up). The *plane frame* is the
scenario's world frame: the test bed's plane, in which poses ``[x, y, theta]`` are given
(metres, radians, theta counter-clockwise about the plane's z axis). Its origin and
rotation in ``base_link`` are ``plane_origin`` and ``plane_rotation``. The *body frame* is
the held L-shaped body at pose ``[x, y, theta]``: the plane frame turned by ``theta`` and
moved to ``(x, y)``. The *tool frame* (``r_gripper_tool_frame``) is fixed in the body
frame by the grasp: ``grasp_offset`` and ``grasp_rotation``. So

    T_base_tool(x, y, theta) = T_base_plane . T_plane_body(x, y, theta) . T_body_tool

and a measured tool pose maps back by the inverse, projected onto the plane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from grc.backends.pr2.settings import PR2Settings
from grc.backends.pr2.tf import invert, matrix_to_quat, transform, yaw_matrix
from grc.core.errors import BackendError, GrcError
from grc.core.frame import Calibration
from grc.core.geometry import wrap_angle


@dataclass(frozen=True)
class PlacedTool:
    """A tool-frame pose in the base frame: ``position`` (3,) m, ``quaternion`` (x, y, z, w)."""

    position: np.ndarray
    quaternion: np.ndarray


@dataclass(frozen=True)
class PlaneReading:
    """A measured tool pose read back on the plane.

    ``pose``: the held body's ``[x, y, theta]``, plane metres and radians (projected).
    ``lift``: how far the body is above the plane, m (along the upward plane normal).
    ``tilt``: angle between the body's and the plane's normals, rad (0 when flat).
    """

    pose: np.ndarray
    lift: float
    tilt: float


class PlaneMapping:
    """The plane <-> gripper mapping of one ``PR2Settings`` (see the module docstring).

    >>> m = PlaneMapping(PR2Settings())
    >>> tool = m.to_tool([0.1, 0.2, 0.3])
    >>> reading = m.from_tool(tool.position, tool.quaternion)
    >>> reading.pose.round(9).tolist(), round(reading.lift, 9), round(reading.tilt, 6)
    ([0.1, 0.2, 0.3], 0.0, 0.0)
    """

    def __init__(self, settings: PR2Settings):
        self.base_plane = transform(settings.plane_origin, settings.plane_rotation)
        self.body_tool = transform(settings.grasp_offset, settings.grasp_rotation)
        self.tool_body = invert(self.body_tool)
        self.plane_base = invert(self.base_plane)
        # +1 if the plane's z axis points up in the base frame, -1 if down.
        self.up_sign = 1.0 if self.base_plane[2, 2] > 0 else -1.0

    def body_in_plane(self, pose, lift: float = 0.0) -> np.ndarray:
        """``T_plane_body`` for ``pose = [x, y, theta]`` raised ``lift`` m off the plane."""
        x, y, theta = (float(v) for v in pose)
        t = np.eye(4)
        t[:3, :3] = yaw_matrix(theta)
        t[:3, 3] = (x, y, self.up_sign * float(lift))
        return t

    def tool_matrix(self, pose, lift: float = 0.0) -> np.ndarray:
        """``T_base_tool`` ``(4, 4)`` holding the body at ``pose``, ``lift`` m above the plane."""
        return self.base_plane @ self.body_in_plane(pose, lift) @ self.body_tool

    def to_tool(self, pose, lift: float = 0.0) -> PlacedTool:
        """The tool-frame pose in the base frame that holds the body at ``pose``."""
        t = self.tool_matrix(pose, lift)
        return PlacedTool(t[:3, 3].copy(), matrix_to_quat(t[:3, :3]))

    def read_matrix(self, base_tool) -> PlaneReading:
        """Read a measured ``T_base_tool`` ``(4, 4)`` back on the plane."""
        body = self.plane_base @ np.asarray(base_tool, dtype=float) @ self.tool_body
        r = body[:3, :3]
        theta = math.atan2(r[1, 0], r[0, 0])
        tilt = math.acos(max(-1.0, min(1.0, r[2, 2])))
        pose = np.array([body[0, 3], body[1, 3], theta])
        return PlaneReading(pose=pose, lift=self.up_sign * float(body[2, 3]), tilt=tilt)

    def from_tool(self, position, quaternion) -> PlaneReading:
        """Read a measured tool pose (position, quaternion in the base frame) on the plane."""
        return self.read_matrix(transform(position, quaternion))


def plane_to_gripper(pose, settings: PR2Settings, lift: float = 0.0) -> PlacedTool:
    """The tool pose in the base frame holding the body at plane ``pose`` (``lift`` m up)."""
    return PlaneMapping(settings).to_tool(pose, lift)


def gripper_to_plane(position, quaternion, settings: PR2Settings) -> PlaneReading:
    """The body's plane pose (and lift, tilt) for a tool pose in the base frame."""
    return PlaneMapping(settings).from_tool(position, quaternion)


def pose_error(a, b) -> tuple[float, float]:
    """``(distance m, |angle| rad)`` between plane poses ``a`` and ``b`` (angle wrapped)."""
    return float(math.hypot(a[0] - b[0], a[1] - b[1])), abs(float(wrap_angle(float(a[2]) - float(b[2]))))


def reset_path(current: PlaneReading, start, settings: PR2Settings) -> list[tuple[np.ndarray, float]]:
    """Waypoints ``(pose, lift)`` from the measured pose to the start: up by
    ``reset_lift``, across, down; each within ``max_step`` less the tolerance.

    Parameters
    ----------
    current : PlaneReading
        The measured pose (plane m, rad) and lift (m).
    start : array_like, shape (3,)
        The scenario's start pose ``[x, y, theta]``, m and rad.
    settings : PR2Settings
        ``reset_lift`` (m), ``max_step`` (m, rad) and the tolerances.
    """
    s = settings
    here = np.asarray(current.pose, dtype=float)
    start = np.asarray(start, dtype=float)
    if s.reset_lift > 0:
        legs = [(here, current.lift, here, s.reset_lift), (here, s.reset_lift, start, s.reset_lift),
                (start, s.reset_lift, start, 0.0)]
    else:
        legs = [(here, current.lift, start, 0.0)]
    step_m = s.max_step[0] - s.position_tolerance
    step_rad = s.max_step[1] - s.angle_tolerance
    waypoints = []
    for p0, l0, p1, l1 in legs:
        distance, _ = pose_error(p0, p1)
        turn = float(wrap_angle(p1[2] - p0[2]))
        n = max(1, math.ceil(max(math.hypot(distance, l1 - l0) / step_m, abs(turn) / step_rad) - 1e-9))
        if distance < 1e-12 and abs(turn) < 1e-12 and abs(l1 - l0) < 1e-12:
            continue
        for k in range(1, n + 1):
            f = k / n
            pose = np.array([p0[0] + f * (p1[0] - p0[0]), p0[1] + f * (p1[1] - p0[1]), p0[2] + f * turn])
            waypoints.append((pose, l0 + f * (l1 - l0)))
    return waypoints


def calibrate(image: np.ndarray, settings: PR2Settings, scenario) -> Calibration:
    """The plane -> pixel calibration for frames like ``image`` (``(h, w, 3)``).

    Parameters
    ----------
    image : ndarray
        The first camera frame (its size; and its ArUco markers for ``aruco``).
    settings : PR2Settings
        ``calibration``: ``ideal`` (the scenario camera's ``px_per_mm`` over the map,
        which the frame size must match), ``homography`` or ``aruco``.
    scenario : Scenario
        Its real world's size (m) and camera.
    """
    s = settings
    h, w = image.shape[:2]
    if s.calibration == "homography":
        return Calibration(np.reshape(np.asarray(s.homography, dtype=float), (3, 3)), (w, h))
    if s.calibration == "aruco":
        import cv2

        from grc.core.perception import calibration_from_aruco

        dictionary = getattr(cv2.aruco, s.aruco_dictionary, None)
        if dictionary is None:
            raise BackendError(f"calibration: cv2.aruco has no dictionary {s.aruco_dictionary!r}")
        corners = {int(k): np.asarray(v, dtype=float) for k, v in s.aruco_markers.items()}
        try:
            return calibration_from_aruco(image, corners, dictionary, s.aruco_min_markers)
        except GrcError as e:
            raise BackendError(f"calibration from the first frame: {e}") from None
    world, camera = scenario.real, scenario.camera
    ideal = Calibration.scaled(camera.px_per_mm * 1000.0, (world.width, world.height))
    if ideal.image_size != (w, h):
        raise BackendError(
            f"calibration 'ideal' expects {ideal.image_size[0]} x {ideal.image_size[1]} px frames "
            f"(the map at camera.px_per_mm = {camera.px_per_mm:g}), the camera sends {w} x {h}: "
            "set backend.pr2.calibration to 'homography' or 'aruco'"
        )
    return ideal
