"""The ROS messages the PR2 backend and the simulated PR2 exchange, as rosbridge JSON:
type names, headers and stamps (ROS 1 and ROS 2), poses, compressed images. Pure
functions; OpenCV is imported only to decode an image.
"""

from __future__ import annotations

import base64
import math
from typing import Any

import numpy as np

from grc.backends.pr2.tf import finite_vector, matrix_to_quat, transform

POSE_STAMPED = "geometry_msgs/PoseStamped"
TF_MESSAGE = "tf2_msgs/TFMessage"
JOINT_STATE = "sensor_msgs/JointState"
COMPRESSED_IMAGE = "sensor_msgs/CompressedImage"


def stamp_seconds(stamp: Any) -> float | None:
    """Seconds of a ROS 1 (``secs``/``nsecs``) or ROS 2 (``sec``/``nanosec``) stamp.

    >>> stamp_seconds({"secs": 2, "nsecs": 500000000}), stamp_seconds({"sec": 1, "nanosec": 0})
    (2.5, 1.0)
    """
    if not isinstance(stamp, dict):
        return None
    secs = stamp.get("secs", stamp.get("sec"))
    nsecs = stamp.get("nsecs", stamp.get("nanosec", 0))
    if not isinstance(secs, (int, float)) or not isinstance(nsecs, (int, float)):
        return None
    return float(secs) + float(nsecs) * 1e-9


def header(frame_id: str, t: float, seq: int, ros_version: int = 1) -> dict:
    """A ``std_msgs/Header`` for time ``t`` (s since the epoch) in the given ROS flavour."""
    secs = int(math.floor(t))
    nsecs = min(int(round((t - secs) * 1e9)), 999_999_999)
    if ros_version == 2:
        return {"stamp": {"sec": secs, "nanosec": nsecs}, "frame_id": frame_id}
    return {"seq": int(seq), "stamp": {"secs": secs, "nsecs": nsecs}, "frame_id": frame_id}


def pose_stamped(base_tool: np.ndarray, frame_id: str, t: float, seq: int, ros_version: int = 1) -> dict:
    """A ``geometry_msgs/PoseStamped`` of the transform ``base_tool`` (4, 4)."""
    p = base_tool[:3, 3]
    q = matrix_to_quat(base_tool[:3, :3])
    return {
        "header": header(frame_id, t, seq, ros_version),
        "pose": {
            "position": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])},
            "orientation": {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])},
        },
    }


def pose_matrix(pose: Any) -> np.ndarray:
    """``(4, 4)`` of a ``geometry_msgs/Pose`` (``position``, ``orientation``). Raises ValueError."""
    if not isinstance(pose, dict):
        raise ValueError("pose must be a mapping with position and orientation")
    position = finite_vector(pose.get("position"), "xyz")
    q = finite_vector(pose.get("orientation"), "xyzw")
    if np.linalg.norm(q) < 1e-9:
        raise ValueError("orientation is a zero quaternion")
    return transform(position, q)


def image_bytes(data: Any) -> bytes:
    """The bytes of a ``uint8[]`` field as rosbridge sends it: base64 text or a list of ints."""
    if isinstance(data, str):
        return base64.b64decode(data, validate=False)
    if isinstance(data, (list, tuple)):
        return bytes(data)
    raise ValueError(f"image data must be base64 text or a list of bytes, got {type(data).__name__}")


def decode_image(data: Any) -> np.ndarray:
    """Decode a ``sensor_msgs/CompressedImage`` ``data`` field to ``(h, w, 3)`` uint8 BGR."""
    import cv2

    raw = np.frombuffer(image_bytes(data), dtype=np.uint8)
    image = cv2.imdecode(raw, cv2.IMREAD_COLOR) if raw.size else None
    if image is None:
        raise ValueError("not a JPEG or PNG image OpenCV can decode")
    return image
