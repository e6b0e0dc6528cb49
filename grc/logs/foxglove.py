"""Foxglove's well-known messages, built as plain dicts: images, poses, scene entities, grids.

Pure functions from numbers to the JSON the writer logs on the Foxglove channels of
``grc.logs.channels`` (schemas there). Times are unix nanoseconds; lengths metres;
angles radians; the planar world lies in z = 0 of frame ``world``; camera images are in
frame ``camera``, tied to ``world`` by a ``foxglove.FrameTransform`` and described by a
``foxglove.CameraCalibration`` (``camera_model``), so Foxglove draws the scene over the
image. ``docs/foxglove/grc-layout.json`` is a Foxglove layout that opens a run: the 3D
scene and poses, the camera image, cost and cumulative cost, the summary.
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
    if isinstance(pose, list) and len(pose) == 3 and all(type(v) is float for v in pose):
        x, y, theta = pose  # the loop's poses, already floats: no array round trip
    else:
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


def camera_model(homography: Any, image_size: Sequence[int], focal_px: float | None = None
                 ) -> tuple[np.ndarray, np.ndarray, float]:
    """A pinhole camera that sees the plane z = 0 as the homography does, at the image centre.

    The camera frame is Foxglove's: origin at the optical centre, +x right in the image,
    +y down, +z into the image. Its x axis lies along the world direction of image +x;
    if image +y is 90 degrees counter-clockwise of image +x on the plane (the sim's
    ``u, v = px_per_m * (x, y)``), the camera looks along world +z from below the plane,
    otherwise along -z from above. It sits at the depth ``focal_px * metres-per-pixel``
    so one pixel at the plane is the homography's scale at the image centre (exact for
    a scaled camera; the affine approximation at the centre for a tilted one).

    Parameters
    ----------
    homography : array_like
        ``(3, 3)`` plane (metres) -> pixels (u right, v down).
    image_size : (int, int)
        ``(width, height)`` in pixels.
    focal_px : float, optional
        Focal length in pixels (default: the larger image side).

    Returns
    -------
    translation : ndarray
        ``(3,)`` camera origin in the world, metres.
    rotation : ndarray
        ``(4,)`` quaternion ``(x, y, z, w)`` of the camera frame in the world.
    focal : float
        The focal length used, pixels.

    >>> t, q, f = camera_model(np.diag([1000.0, 1000.0, 1.0]), (600, 400))
    >>> t.round(6).tolist(), q.tolist(), f
    ([0.3, 0.2, -0.6], [0.0, 0.0, 0.0, 1.0], 600.0)
    """
    inverse = np.linalg.inv(np.asarray(homography, dtype=float))
    width, height = (float(v) for v in image_size)
    pixels = np.array([[width / 2, height / 2, 1.0], [width / 2 + 1, height / 2, 1.0], [width / 2, height / 2 + 1, 1.0]])
    plane = pixels @ inverse.T
    plane = plane[:, :2] / plane[:, 2:3]
    centre, ex, ey = plane[0], plane[1] - plane[0], plane[2] - plane[0]
    metres_per_px = (np.linalg.norm(ex) + np.linalg.norm(ey)) / 2
    focal = float(focal_px) if focal_px is not None else max(width, height)
    depth = focal * metres_per_px
    phi = math.atan2(ex[1], ex[0])
    if ex[0] * ey[1] - ex[1] * ey[0] > 0:  # image y left of image x: looking up along +z
        rotation = np.array([0.0, 0.0, math.sin(phi / 2), math.cos(phi / 2)])
        z = -depth
    else:  # Rz(phi) Rx(pi): looking down along -z
        rotation = np.array([math.cos(phi / 2), math.sin(phi / 2), 0.0, 0.0])
        z = depth
    return np.array([centre[0], centre[1], z]), rotation, focal


def frame_transform(translation: Any, rotation: Any, log_ns: int, parent: str = "world",
                    child: str = "camera") -> dict[str, Any]:
    """A ``foxglove.FrameTransform``: the pose of frame ``child`` in frame ``parent``.

    Parameters
    ----------
    translation : array_like
        ``(3,)`` child origin in the parent frame, metres.
    rotation : array_like
        ``(4,)`` quaternion ``(x, y, z, w)`` of the child frame in the parent frame.
    log_ns : int
        Timestamp, unix nanoseconds.
    parent, child : str
        Frame ids.
    """
    tx, ty, tz = (float(v) for v in translation)
    qx, qy, qz, qw = (float(v) for v in rotation)
    return {"timestamp": stamp(log_ns), "parent_frame_id": parent, "child_frame_id": child,
            "translation": {"x": tx, "y": ty, "z": tz}, "rotation": {"x": qx, "y": qy, "z": qz, "w": qw}}


def camera_calibration(image_size: Sequence[int], focal_px: float, log_ns: int,
                       frame_id: str = "camera") -> dict[str, Any]:
    """A ``foxglove.CameraCalibration`` of an ideal pinhole camera (no distortion).

    Parameters
    ----------
    image_size : (int, int)
        ``(width, height)`` in pixels.
    focal_px : float
        Focal length, pixels; the principal point is the image centre.
    log_ns : int
        Timestamp, unix nanoseconds.
    frame_id : str
        The camera frame (as the images' ``frame_id``).
    """
    width, height = (int(v) for v in image_size)
    f, cx, cy = float(focal_px), width / 2, height / 2
    return {
        "timestamp": stamp(log_ns), "frame_id": frame_id, "width": width, "height": height,
        "distortion_model": "plumb_bob", "D": [0.0] * 5,
        "K": [f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0],
        "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "P": [f, 0.0, cx, 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    }
