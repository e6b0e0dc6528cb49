"""Settings of the PR2 backend (scenario section ``backend.pr2``) and the plane <-> gripper
mapping both the backend and the simulated PR2 use. Pure numpy: no roslibpy, no OpenCV.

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

Quaternions are ``(x, y, z, w)`` as in ``geometry_msgs/Quaternion``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from grc.core.settings import require

_S = math.sqrt(0.5)


# ------------------------------------------------------------------ rotations


def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrix ``(3, 3)`` of quaternion ``(x, y, z, w)`` (normalised first).

    >>> quat_to_matrix([0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)]).round(12) + 0.0
    array([[ 0., -1.,  0.],
           [ 1.,  0.,  0.],
           [ 0.,  0.,  1.]])
    """
    x, y, z, w = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(r) -> np.ndarray:
    """Unit quaternion ``(x, y, z, w)`` with ``w >= 0`` of rotation matrix ``r`` (3, 3)."""
    r = np.asarray(r, dtype=float)
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s, (r[1, 0] - r[0, 1]) / s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def transform(position, quaternion) -> np.ndarray:
    """Homogeneous ``(4, 4)`` transform from a translation ``(3,)`` and a quaternion."""
    t = np.eye(4)
    t[:3, :3] = quat_to_matrix(quaternion)
    t[:3, 3] = np.asarray(position, dtype=float)
    return t


def invert(t) -> np.ndarray:
    """Inverse of a rigid ``(4, 4)`` transform."""
    inv = np.eye(4)
    inv[:3, :3] = t[:3, :3].T
    inv[:3, 3] = -t[:3, :3].T @ t[:3, 3]
    return inv


def _yaw(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _wrap(theta: float) -> float:
    return (theta + math.pi) % (2.0 * math.pi) - math.pi


# ------------------------------------------------------------------ settings


@dataclass(frozen=True)
class PR2Settings:
    """How grc drives a PR2 (or the simulated PR2, ``grc.backends.pr2.simulator``) through rosbridge.

    Connection
    ----------
    ``host``, ``port``: the rosbridge WebSocket server (rosbridge v2 protocol).
    ``connection_timeout``: seconds to connect and receive the first TF and camera frame.
    ``ros_version``: 1 or 2, the header flavour of the messages grc sends (ROS 1:
    ``seq`` and ``stamp {secs, nsecs}``; ROS 2: ``stamp {sec, nanosec}``). Both are read.

    Command
    -------
    ``command_mode``: only ``"cartesian"``: each target is one ``geometry_msgs/PoseStamped``
    of the tool frame in ``base_frame`` on ``command_topic`` (the PR2 Cartesian controller's
    ``command_pose``). Joint-space ``"trajectory"`` control is not implemented (it needs the
    arm's inverse kinematics) and is refused.

    Measured pose
    -------------
    ``tf_topic``, ``tf_static_topic``: ``tf2_msgs/TFMessage`` topics; the chain from
    ``base_frame`` to ``tool_frame`` is composed from them. ``joint_states_topic``:
    ``sensor_msgs/JointState``, watched for liveness ("" to ignore). ``stale_pose_timeout``:
    a measured pose (or joint state) older than this, s, means the robot stopped reporting.

    Camera
    ------
    ``camera_topic``: ``sensor_msgs/CompressedImage`` (JPEG or PNG) of the top-down camera.
    ``stale_frame_timeout``: s; ``capture`` refuses when no new frame arrives within it.
    ``calibration``: ``"ideal"`` (pixel = ``camera.px_per_mm`` x plane mm, the image
    covering the map, as the sim renders), ``"homography"`` (``homography``: the 3x3
    plane-metres -> pixels matrix, row-major, 9 numbers), or ``"aruco"`` (estimated from
    the first frame: ``aruco_markers`` maps marker id -> its 4 corners on the plane, metres,
    in ArUco order; ``aruco_dictionary`` a ``cv2.aruco`` name; ``aruco_min_markers``).

    Plane <-> robot (see the module docstring)
    ------------------------------------------
    ``plane_origin``: the plane frame's origin in ``base_frame``, m. ``plane_rotation``:
    its orientation, quaternion (x, y, z, w). The default turns the plane 180 degrees about
    base x, so plane y points right and plane z down: the frame of an unmirrored top-down
    image (u right, v down). ``grasp_offset``: the tool frame's origin in the body frame,
    m (default 3 cm above the plane, whose z points down). ``grasp_rotation``: the tool
    frame's orientation in the body frame (default: the gripper's x axis, along the
    fingers, points down at the plane). Measure all four on the real set-up.

    Safety
    ------
    ``workspace``: ``[x0, y0, x1, y1]``, plane metres, the rectangle the body's reference
    point must stay in; ``None`` = the scenario's map. ``max_step``: ``[metres, radians]``,
    the largest move from the measured pose a single ``move_to`` may command (position
    includes any lift). Both are checked before anything is published.
    ``position_tolerance`` (m) and ``angle_tolerance`` (rad): a move is reached when the
    measured pose is this close, judged only on poses received at least ``settle_time`` s
    after the command; ``move_timeout``: s to get there. ``max_cost_mm2``: the largest
    per-step cost ``check_cost`` accepts (``None``: no limit).

    Reset
    -----
    ``reset_lift``: m; ``reset`` lifts the body this far off the plane, carries it to above
    the start and lowers it, so it never drags through the foam (0: a planar move).
    ``reset_service``: a service ``reset(seed)`` calls with ``{"seed": seed}`` once the body
    is at the start, to restore a *simulated* test bed (the simulated PR2 offers
    ``/grc_sim/reset``); "" on a real robot, whose foam a person restores.
    """

    host: str = "127.0.0.1"
    port: int = 9090
    connection_timeout: float = 5.0
    ros_version: int = 1
    command_mode: str = "cartesian"
    command_topic: str = "/r_cart/command_pose"
    base_frame: str = "base_link"
    tool_frame: str = "r_gripper_tool_frame"
    tf_topic: str = "/tf"
    tf_static_topic: str = "/tf_static"
    joint_states_topic: str = "/joint_states"
    stale_pose_timeout: float = 1.0
    camera_topic: str = "/grc_camera/image/compressed"
    stale_frame_timeout: float = 2.0
    calibration: str = "ideal"
    homography: tuple[float, ...] | None = None
    aruco_markers: dict = field(default_factory=dict)
    aruco_dictionary: str = "DICT_4X4_50"
    aruco_min_markers: int = 2
    plane_origin: tuple[float, float, float] = (0.35, 0.10, 0.75)
    plane_rotation: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    grasp_offset: tuple[float, float, float] = (0.0, 0.0, -0.03)
    grasp_rotation: tuple[float, float, float, float] = (0.0, -_S, 0.0, _S)
    workspace: tuple[float, float, float, float] | None = None
    max_step: tuple[float, float] = (0.03, 0.6)
    position_tolerance: float = 0.003
    angle_tolerance: float = 0.02
    settle_time: float = 0.1
    move_timeout: float = 10.0
    max_cost_mm2: float | None = None
    reset_lift: float = 0.05
    reset_service: str = ""

    def __post_init__(self) -> None:
        require(bool(self.host), "host", "must not be empty")
        require(0 <= self.port <= 65535, "port", f"must be in 0..65535, got {self.port}")
        require(self.ros_version in (1, 2), "ros_version", f"must be 1 or 2, got {self.ros_version}")
        require(
            self.command_mode == "cartesian",
            "command_mode",
            f"only 'cartesian' is implemented, got {self.command_mode!r} ('trajectory', the arm's "
            "follow_joint_trajectory action, would need the PR2 arm's inverse kinematics)",
        )
        for name in ("command_topic", "tf_topic", "camera_topic", "base_frame", "tool_frame"):
            require(bool(getattr(self, name)), name, "must not be empty")
        for name in ("command_topic", "tf_topic", "tf_static_topic", "joint_states_topic", "camera_topic",
                     "reset_service"):
            value = getattr(self, name)
            require(value == "" or value.startswith("/"), name, f"must be an absolute name (start with '/'), got {value!r}")
        require(self.base_frame.strip("/") != self.tool_frame.strip("/"), "tool_frame", "must differ from base_frame")
        for name in ("connection_timeout", "stale_pose_timeout", "stale_frame_timeout", "move_timeout"):
            value = getattr(self, name)
            require(0 < value <= 600, name, f"must be in (0, 600] s, got {value}")
        require(0 <= self.settle_time < self.move_timeout, "settle_time", "must be >= 0 and less than move_timeout")
        require(self.calibration in ("ideal", "homography", "aruco"), "calibration",
                f"must be 'ideal', 'homography' or 'aruco', got {self.calibration!r}")
        if self.calibration == "homography":
            require(self.homography is not None and len(self.homography) == 9, "homography",
                    "calibration 'homography' needs 9 numbers (the 3x3 matrix, row-major)")
            require(abs(np.linalg.det(np.reshape(self.homography, (3, 3)))) > 1e-12, "homography", "is singular")
        require(self.homography is None or self.calibration == "homography", "homography",
                f"is given but calibration is {self.calibration!r} (set calibration: homography)")
        if self.calibration == "aruco":
            require(len(self.aruco_markers) >= max(1, self.aruco_min_markers), "aruco_markers",
                    f"calibration 'aruco' needs at least aruco_min_markers = {self.aruco_min_markers} markers")
            for key, corners in self.aruco_markers.items():
                require(isinstance(key, int), "aruco_markers", f"marker ids must be integers, got {key!r}")
                shape = np.shape(corners)
                require(shape == (4, 2), f"aruco_markers.{key}", f"must be 4 corners [x, y] in metres, got shape {shape}")
        require(self.aruco_dictionary.startswith("DICT_"), "aruco_dictionary",
                f"must name a cv2.aruco dictionary such as 'DICT_4X4_50', got {self.aruco_dictionary!r}")
        require(self.aruco_min_markers >= 1, "aruco_min_markers", "must be >= 1")
        for name in ("plane_rotation", "grasp_rotation"):
            norm = float(np.linalg.norm(getattr(self, name)))
            require(abs(norm - 1.0) < 1e-3, name, f"must be a unit quaternion (x, y, z, w), its norm is {norm:.6g}")
        normal_z = quat_to_matrix(self.plane_rotation)[2, 2]
        require(abs(normal_z) >= math.cos(math.radians(30)), "plane_rotation",
                f"the plane must be within 30 degrees of horizontal in the base frame "
                f"(its normal is {math.degrees(math.acos(min(1.0, abs(normal_z)))):.1f} degrees off vertical)")
        if self.workspace is not None:
            x0, y0, x1, y1 = self.workspace
            require(x0 < x1 and y0 < y1, "workspace", "must be [x0, y0, x1, y1] with x0 < x1 and y0 < y1")
        require(self.max_step[0] > 0 and self.max_step[1] > 0, "max_step", "both limits must be > 0")
        require(self.position_tolerance > 0, "position_tolerance", "must be > 0 m")
        require(self.angle_tolerance > 0, "angle_tolerance", "must be > 0 rad")
        require(self.position_tolerance < self.max_step[0], "position_tolerance", "must be below max_step[0]")
        require(self.angle_tolerance < self.max_step[1], "angle_tolerance", "must be below max_step[1]")
        if self.max_cost_mm2 is not None:
            require(self.max_cost_mm2 > 0, "max_cost_mm2", "must be > 0 mm^2")
        require(0 <= self.reset_lift <= 0.3, "reset_lift", f"must be in [0, 0.3] m, got {self.reset_lift}")


# ------------------------------------------------------------------ the mapping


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
        t[:3, :3] = _yaw(theta)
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
    return float(math.hypot(a[0] - b[0], a[1] - b[1])), abs(_wrap(float(a[2]) - float(b[2])))
