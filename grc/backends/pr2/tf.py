"""Rigid transforms and the TF tree: quaternions ``(x, y, z, w)`` as in
``geometry_msgs/Quaternion``, homogeneous ``(4, 4)`` matrices, and ``TFBuffer``, the newest
transform of every frame edge received on ``/tf`` and ``/tf_static``. Pure numpy.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

LOG = logging.getLogger(__name__)

_MAX_TF_DEPTH = 64  # longest frame chain followed (the PR2's arm chain is about 12)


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


def yaw_matrix(theta: float) -> np.ndarray:
    """``(3, 3)`` rotation by ``theta`` rad about z."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# ------------------------------------------------------------------ TF messages


def finite_vector(d: Any, keys: str) -> list[float]:
    """The finite numbers ``d[k]`` for each key ``k`` of ``keys``. Raises ValueError."""
    if not isinstance(d, dict):
        raise ValueError(f"expected a mapping with {', '.join(keys)}, got {type(d).__name__}")
    out = []
    for k in keys:
        v = d.get(k)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"field {k!r} must be a finite number, got {v!r}")
        out.append(float(v))
    return out


def transform_matrix(tf: Any) -> np.ndarray:
    """``(4, 4)`` of a ``geometry_msgs/Transform`` (``translation``, ``rotation``). Raises ValueError."""
    if not isinstance(tf, dict):
        raise ValueError("transform must be a mapping with translation and rotation")
    q = finite_vector(tf.get("rotation"), "xyzw")
    if np.linalg.norm(q) < 1e-9:
        raise ValueError("rotation is a zero quaternion")
    return transform(finite_vector(tf.get("translation"), "xyz"), q)


class TFBuffer:
    """The newest transform of every parent -> child edge, composed on demand.

    Frame names are compared without a leading ``/`` (ROS 1 tf allowed one). Each
    dynamic edge remembers when it was received (``time.monotonic()``); static edges never
    go stale. Not thread-safe: the backend guards it with its lock.
    """

    def __init__(self):
        self._edges: dict[str, tuple[str, np.ndarray, float | None]] = {}

    @staticmethod
    def _name(frame: str) -> str:
        return frame.lstrip("/")

    def update(self, message: Any, received: float, static: bool = False) -> int:
        """Add the transforms of a ``tf2_msgs/TFMessage``; returns how many were valid."""
        count = 0
        transforms = message.get("transforms") if isinstance(message, dict) else None
        for t in transforms if isinstance(transforms, list) else []:
            try:
                parent = self._name(t["header"]["frame_id"])
                child = self._name(t["child_frame_id"])
                matrix = transform_matrix(t["transform"])
            except (KeyError, TypeError, ValueError) as e:
                LOG.debug("skipping a malformed transform: %s", e)
                continue
            if parent and child and parent != child:
                self._edges[child] = (parent, matrix, None if static else received)
                count += 1
        return count

    def _to_root(self, frame: str) -> tuple[list[str], np.ndarray, float]:
        """Ancestors of ``frame`` (itself first), ``T_root_frame`` and its oldest receipt."""
        chain, t, oldest = [frame], np.eye(4), math.inf
        while frame in self._edges and len(chain) <= _MAX_TF_DEPTH:
            parent, matrix, received = self._edges[frame]
            if parent in chain:
                break  # a cycle: stop at the repeated frame
            t = matrix @ t
            if received is not None:
                oldest = min(oldest, received)
            chain.append(parent)
            frame = parent
        return chain, t, oldest

    def lookup(self, parent: str, child: str) -> tuple[np.ndarray, float] | None:
        """``(T_parent_child, oldest receipt of a dynamic edge used)`` or None if unconnected."""
        parent, child = self._name(parent), self._name(child)
        up_child, t_root_child, old_child = self._to_root(child)
        up_parent, t_root_parent, old_parent = self._to_root(parent)
        if up_child[-1] != up_parent[-1]:
            return None
        # Compose through the lowest common ancestor so unrelated edges do not age the pose.
        common = next(f for f in up_child if f in up_parent)
        t_c, old_c = self._partial(child, common)
        t_p, old_p = self._partial(parent, common)
        return np.linalg.inv(t_p) @ t_c, min(old_c, old_p)

    def _partial(self, frame: str, ancestor: str) -> tuple[np.ndarray, float]:
        t, oldest = np.eye(4), math.inf
        for _ in range(_MAX_TF_DEPTH):
            if frame == ancestor:
                break
            parent, matrix, received = self._edges[frame]
            t = matrix @ t
            if received is not None:
                oldest = min(oldest, received)
            frame = parent
        return t, oldest

    def frames(self) -> list[str]:
        """Every frame name seen, sorted."""
        return sorted(set(self._edges) | {p for p, _, _ in self._edges.values()})
