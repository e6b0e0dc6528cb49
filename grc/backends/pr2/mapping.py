"""The plane <-> gripper mapping the PR2 backend and the simulated PR2 both use. Pure numpy.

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
