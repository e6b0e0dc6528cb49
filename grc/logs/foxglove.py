"""Foxglove's well-known messages, built as plain dicts: images, poses, scene entities, grids.

Pure functions from numbers to the JSON the writer logs on the Foxglove channels of
``grc.logs.channels`` (schemas there). Times are unix nanoseconds; lengths metres;
angles radians; the planar world lies in z = 0 of frame ``world``.
"""

from __future__ import annotations

import base64
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from grc.core.errors import LogError
from grc.core.geometry import triangulate
from grc.logs import channels as ch

IMAGE_FORMATS = ("jpeg", "png", "webp")
JPEG_QUALITY = 80
PNG_LEVEL = 1


def stamp(ns: int) -> dict[str, int]:
    """Foxglove ``time`` from unix nanoseconds."""
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def quaternion(theta: float) -> dict[str, float]:
    """Foxglove quaternion of a rotation by ``theta`` radians about +z."""
    return {"x": 0.0, "y": 0.0, "z": math.sin(theta / 2.0), "w": math.cos(theta / 2.0)}


def identity() -> dict[str, Any]:
    """The identity ``foxglove.Pose``."""
    return {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": quaternion(0.0)}


def encode_image(image: np.ndarray, fmt: str = "jpeg", quality: int | None = None) -> bytes:
    """Compress a camera frame for ``/grc/camera``.

    Parameters
    ----------
    image : ndarray
        ``(h, w, 3)`` BGR or ``(h, w)`` grey, uint8 (OpenCV order).
    fmt : {"jpeg", "png", "webp"}
    quality : int, optional
        JPEG/WebP quality 0-100 (default 80) or PNG compression level 0-9 (default 1).

    Returns
    -------
    bytes
        The encoded image.
    """
    import cv2  # lazily: only runs that log frames need OpenCV here

    arr = np.asarray(image)
    if arr.dtype != np.uint8 or arr.ndim not in (2, 3):
        raise LogError(f"camera frame must be (h, w[, 3]) uint8, got {arr.shape} {arr.dtype}")
    if fmt == "jpeg":
        params = [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY if quality is None else int(quality)]
    elif fmt == "png":
        params = [cv2.IMWRITE_PNG_COMPRESSION, PNG_LEVEL if quality is None else int(quality)]
    elif fmt == "webp":
        params = [cv2.IMWRITE_WEBP_QUALITY, JPEG_QUALITY if quality is None else int(quality)]
    else:
        raise LogError(f"unsupported image format {fmt!r}; use one of {', '.join(IMAGE_FORMATS)}")
    ok, buf = cv2.imencode("." + fmt, arr, params)
    if not ok:
        raise LogError(f"OpenCV could not encode a {arr.shape} frame as {fmt}")
    return buf.tobytes()


def image_bytes(message: Mapping[str, Any]) -> bytes:
    """The encoded image bytes of a decoded ``foxglove.CompressedImage`` message.

    Parameters
    ----------
    message : mapping
        A decoded ``/grc/camera`` message (``read_topic(path, channels.CAMERA)``).
    """
    return base64.b64decode(message["data"])



def polygon_entity(
    entity_id: str,
    polygon: Any,
    *,
    log_ns: int = 0,
    color: tuple[float, float, float, float] = (1.0, 0.55, 0.1, 1.0),
    fill: bool = False,
    thickness: float = 0.002,
    frame_id: str = "world",
) -> dict[str, Any]:
    """A ``foxglove.SceneEntity``: a closed outline (LINE_LOOP), optionally filled.

    Parameters
    ----------
    entity_id : str
        Entity id; a later entity with the same id on the topic replaces it.
    polygon : array_like
        ``(k, 2)`` vertices in metres, in ``frame_id`` (z = 0).
    log_ns : int
        Entity timestamp, unix nanoseconds.
    color : tuple
        RGBA in ``[0, 1]``; the fill uses the same colour at 40 % alpha.
    fill : bool
        Also emit a TriangleListPrimitive (ear-clipped) for the interior.
    thickness : float
        Outline width in metres.
    frame_id : str
        Frame of reference.
    """
    pts = np.asarray(polygon, dtype=float).reshape(-1, 2)
    points = [{"x": float(px), "y": float(py), "z": 0.0} for px, py in pts]
    rgba = dict(zip("rgba", map(float, color)))
    line = {
        "type": ch.LINE_LOOP, "pose": identity(), "thickness": float(thickness),
        "scale_invariant": False, "points": points, "color": rgba, "colors": [], "indices": [],
    }
    triangles = []
    if fill:
        tri = triangulate(pts)
        triangles.append({
            "pose": identity(), "points": points, "color": {**rgba, "a": rgba["a"] * 0.4},
            "colors": [], "indices": [int(i) for i in tri.ravel()],
        })
    return {
        "timestamp": stamp(log_ns), "frame_id": frame_id, "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False, "metadata": [],
        "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "lines": [line],
        "triangles": triangles, "texts": [], "models": [],
    }



def compressed_image(data: bytes, fmt: str, log_ns: int, frame_id: str = "camera") -> dict[str, Any]:
    """A ``foxglove.CompressedImage`` of already-encoded bytes.

    Parameters
    ----------
    data : bytes
        The encoded image in ``fmt``.
    fmt : {"jpeg", "png", "webp"}
    log_ns : int
        Timestamp, unix nanoseconds.
    frame_id : str
        Camera frame name.
    """
    return {"timestamp": stamp(log_ns), "frame_id": frame_id,
            "data": base64.b64encode(bytes(data)).decode("ascii"), "format": fmt}


def pose_in_frame(pose: Any, log_ns: int, frame_id: str = "world") -> dict[str, Any]:
    """A ``foxglove.PoseInFrame`` of a planar pose.

    Parameters
    ----------
    pose : array_like
        ``[x, y, theta]`` (m, m, rad); z = 0, rotation about +z.
    log_ns : int
        Timestamp, unix nanoseconds.
    frame_id : str
        Frame of reference.
    """
    x, y, theta = (float(v) for v in np.asarray(pose, dtype=float).reshape(3))
    return {"timestamp": stamp(log_ns), "frame_id": frame_id,
            "pose": {"position": {"x": x, "y": y, "z": 0.0}, "orientation": quaternion(theta)}}


def grid(layers: Mapping[str, Any] | Any, cell: float, origin: Sequence[float], log_ns: int,
         frame_id: str = "world") -> dict[str, Any]:
    """A ``foxglove.Grid`` of float32 layers.

    Parameters
    ----------
    layers : ndarray or mapping of str to ndarray
        One ``(ny, nx)`` array (field ``value``) or named arrays of one shape; row ``iy``
        lies at ``y = origin_y + iy * cell`` (y-major). Packed as little-endian float32.
    cell : float
        Cell size, metres.
    origin : (float, float)
        The grid's lower-left corner, metres.
    log_ns : int
        Timestamp, unix nanoseconds.
    frame_id : str
        Frame of reference.
    """
    if not isinstance(layers, Mapping):
        layers = {"value": layers}
    arrays = [np.asarray(a, dtype="<f4") for a in layers.values()]
    shapes = {a.shape for a in arrays}
    if not arrays or len(shapes) != 1 or arrays[0].ndim != 2:
        raise LogError(f"{ch.GRID}: layers must be 2-D arrays of one shape, got {sorted(shapes)}")
    ny, nx = arrays[0].shape
    k = len(arrays)
    packed = np.ascontiguousarray(np.stack(arrays, axis=-1), dtype="<f4")
    return {
        "timestamp": stamp(log_ns), "frame_id": frame_id,
        "pose": {"position": {"x": float(origin[0]), "y": float(origin[1]), "z": 0.0},
                 "orientation": quaternion(0.0)},
        "column_count": int(nx), "cell_size": {"x": float(cell), "y": float(cell)},
        "row_stride": int(nx * 4 * k), "cell_stride": int(4 * k),
        "fields": [{"name": str(n), "offset": 4 * i, "type": ch.FLOAT32} for i, n in enumerate(layers)],
        "data": base64.b64encode(packed.tobytes()).decode("ascii"),
    }


def scene_update(log_ns: int, *, foam: Mapping[str, Any] | None = None, robot: Any = None,
                 entities: Sequence[Mapping[str, Any]] = (), deletions: Sequence[Mapping[str, Any]] = (),
                 fill_foam: bool = False, frame_id: str = "world") -> dict[str, Any]:
    """A ``foxglove.SceneUpdate``: foam outlines, the robot footprint, extra entities.

    Parameters
    ----------
    log_ns : int
        Timestamp, unix nanoseconds.
    foam : mapping of str to array_like, optional
        Foam outlines ``(k, 2)`` in metres by name; entity ids ``foam/<name>``.
    robot : array_like, optional
        The robot footprint ``(k, 2)`` in world metres (already placed at its pose);
        entity id ``robot``, filled.
    entities, deletions : sequence of mapping
        Extra ready-made SceneEntity / SceneEntityDeletion dicts.
    fill_foam : bool
        Fill the foam outlines too (ear clipping; costs time on long contours).
    frame_id : str
        Frame of reference of the polygons.
    """
    out = [
        polygon_entity(f"foam/{name}", poly, log_ns=log_ns, fill=fill_foam, frame_id=frame_id)
        for name, poly in (foam or {}).items()
    ]
    if robot is not None:
        out.append(polygon_entity("robot", robot, log_ns=log_ns, color=(0.1, 0.4, 1.0, 1.0),
                                  fill=True, frame_id=frame_id))
    out.extend(entities)
    return {"deletions": list(deletions), "entities": out}
