"""Settings of the PR2 backend (scenario section ``backend.pr2``). Pure numpy: no roslibpy,
no OpenCV. The frames they name are described in ``grc.backends.pr2.mapping``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from grc.backends.pr2.tf import quat_to_matrix
from grc.core.settings import require

_S = math.sqrt(0.5)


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

    # The camera is real: its view is where it is mounted, so the sim camera's
    # ``camera.margin`` cannot apply (the scenario loader refuses one; see CameraSpec).
    RENDERED_CAMERA: ClassVar[bool] = False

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
