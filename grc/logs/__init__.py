"""Run logs: one self-contained MCAP file per execution, its writer and its readers.

The contract (channel names, keys, JSON Schemas) lives in ``grc.logs.channels``; this module
is the only place that writes or reads the files. Layout::

    <out>/<scenario>/<controller>/run-NNN.mcap       complete (has /grc/summary)
    <out>/<scenario>/<controller>/run-NNN.mcap.part  being written, or left by a crash

Writing (``RunWriter``) goes to ``run-NNN.mcap.part``, flushed at every step so a killed
writer leaves a prefix that streams; the file is renamed to its final name only once it
holds ``/grc/summary`` and its footer. A final-named file is therefore a complete log.

Reading: ``read`` (one DataFrame row per step, over a file, a stream or a directory
tree), ``summaries`` (one row per run), ``read_run`` / ``read_meta`` / ``read_plan`` /
``read_summary`` / ``read_topic`` (one file or stream). A file with a footer is read
through its index (channels not asked for, such as camera frames, are never
decompressed); a file without one (killed writer) is streamed, keeping every complete
record and dropping a truncated last one. ``recover`` rewrites such a file as a valid
indexed MCAP; ``describe`` summarises a file for ``grc logs show``.

Times: MCAP log time is unix nanoseconds: the writer's start time plus the backend
clock ``t`` (seconds since reset) of the message; messages without a ``t`` take the
latest log time so far. Non-finite floats are written as JSON ``null``.

pandas, jsonschema and cv2 are imported only inside the functions that need them.
"""

from __future__ import annotations

import base64
import io
import json
import math
import os
import re
import struct
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, Union

import numpy as np
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from grc import __version__
from grc.logs import channels as ch
from grc.core.errors import LogError

if TYPE_CHECKING:
    import pandas as pd

Source = Union[str, "os.PathLike[str]", IO[bytes]]

PART_SUFFIX = ".part"
RUN_GLOB = "run-*.mcap"
STATUS_INCOMPLETE = "incomplete"  # the status column of a run without /grc/summary
IMAGE_FORMATS = ("jpeg", "png", "webp")
JPEG_QUALITY = 80
PNG_LEVEL = 1

_MAGIC = bytes([137, 77, 67, 65, 80, 48, 13, 10])
_FOOTER_LEN = 8 + 8 + 4  # summary_start, summary_offset_start, summary_crc
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
_RUN_NAME = re.compile(r"^run-(\d+)\.mcap(\.part)?$")
_AXES = ("x", "y", "theta")
_VECTOR_FIELDS = ("planned", "target", "reached", "gradient", "gradient_at")
BASE_COLUMNS = ("scenario", "controller", "kind", "lookahead", "run", "seed", "file", "status", "passage")

try:  # the errors a damaged (not merely truncated) record can raise while parsing
    from zstandard import ZstdError as _ZstdError
except ImportError:  # pragma: no cover - zstandard ships with mcap's default extras
    _ZstdError = McapError
_CORRUPT = (McapError, struct.error, ValueError, RuntimeError, _ZstdError)


# ---------------------------------------------------------------- paths
def run_path(out: str | os.PathLike[str], scenario: str, controller: str, run: int) -> Path:
    """Final path of one execution's log: ``<out>/<scenario>/<controller>/run-NNN.mcap``.

    Parameters
    ----------
    out : path
        Output folder (``logs`` by default in the CLI).
    scenario, controller : str
        Scenario and controller names; one path component each.
    run : int
        Repetition index (>= 0), zero-padded to three digits.

    >>> run_path("logs", "paper", "grc1", 7).as_posix()
    'logs/paper/grc1/run-007.mcap'
    """
    for label, name in (("scenario", scenario), ("controller", controller)):
        if not isinstance(name, str) or not name or name in (".", "..") or "/" in name or "\\" in name:
            raise LogError(f"invalid {label} name for a log path: {name!r}")
    if isinstance(run, bool) or not isinstance(run, (int, np.integer)) or run < 0:
        raise LogError(f"invalid run index for a log path: {run!r} (an integer >= 0)")
    return Path(out) / scenario / controller / f"run-{int(run):03d}.mcap"


def part_path(path: str | os.PathLike[str]) -> Path:
    """The temporary name a log is written under: ``run-NNN.mcap.part``.

    Parameters
    ----------
    path : path
        A final log path (a ``.part`` path is returned unchanged).
    """
    path = Path(path)
    return path if path.name.endswith(PART_SUFFIX) else path.with_name(path.name + PART_SUFFIX)


def is_complete(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a complete run log: final-named, present, holding a summary.

    Parameters
    ----------
    path : path
        A log path, typically ``run_path(...)``. Unreadable files count as incomplete.
    """
    path = Path(path)
    if path.name.endswith(PART_SUFFIX) or not path.is_file():
        return False
    try:
        return read_summary(path) is not None
    except LogError:
        return False


def completed_runs(out: str | os.PathLike[str]) -> set[Path]:
    """Every complete run log under ``out`` (recursively), for resuming.

    Parameters
    ----------
    out : path
        Output folder. The paths returned are joined onto ``out`` as given, so they
        compare equal to ``run_path(out, ...)``: skip a run when
        ``run_path(out, s, c, r) in completed_runs(out)``.
    """
    out = Path(out)
    if not out.is_dir():
        return set()
    return {p for p in out.rglob(RUN_GLOB) if is_complete(p)}


# ---------------------------------------------------------------- encoding
def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serializable")


def _plain(obj: Any) -> Any:
    """``obj`` as plain JSON values, non-finite floats as None."""
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, (np.ndarray, np.generic)):
        return _plain(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _dumps(obj: Any, topic: str) -> bytes:
    try:
        try:
            text = json.dumps(obj, separators=(",", ":"), allow_nan=False, default=_default)
        except ValueError:  # NaN or inf somewhere: write them as null
            text = json.dumps(_plain(obj), separators=(",", ":"), allow_nan=False, default=_default)
    except (TypeError, ValueError, RecursionError) as err:
        raise LogError(f"{topic}: message is not JSON-serializable: {err}") from None
    return text.encode()


def _stamp(ns: int) -> dict[str, int]:
    """Foxglove ``time`` from unix nanoseconds."""
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _quaternion(theta: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(theta / 2.0), "w": math.cos(theta / 2.0)}


def _identity() -> dict[str, Any]:
    return {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": _quaternion(0.0)}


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


def triangulate(polygon: Any) -> np.ndarray:
    """Ear-clipping triangulation of a simple polygon, ``(k, 2)`` -> ``(k - 2, 3)`` indices.

    Parameters
    ----------
    polygon : array_like
        ``(k, 2)`` vertices, either orientation. Collinear vertices yield no triangle; a
        self-intersecting polygon stops early (fewer triangles) rather than failing.

    >>> triangulate([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]]).shape
    (4, 3)
    """
    p = np.asarray(polygon, dtype=float).reshape(-1, 2)
    if len(p) < 3:
        return np.zeros((0, 3), dtype=int)
    x, y = p[:, 0], p[:, 1]
    signed = float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))
    idx = list(range(len(p))) if signed >= 0 else list(range(len(p)))[::-1]

    def cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> Any:
        return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])

    tris: list[tuple[int, int, int]] = []
    while len(idx) > 3:
        m = len(idx)
        for k in range(m):
            i0, i1, i2 = idx[k - 1], idx[k], idx[(k + 1) % m]
            a, b, c = p[i0], p[i1], p[i2]
            if cross(a, b, c) <= 0:
                continue  # reflex or collinear corner
            others = p[[j for j in idx if j not in (i0, i1, i2)]]
            if len(others) and np.any(
                (cross(a, b, others) >= 0) & (cross(b, c, others) >= 0) & (cross(c, a, others) >= 0)
            ):
                continue  # another vertex inside or on this ear
            tris.append((i0, i1, i2))
            del idx[k]
            break
        else:
            break  # no ear left: degenerate remainder
    if len(idx) == 3 and cross(p[idx[0]], p[idx[1]], p[idx[2]]) > 0:
        tris.append((idx[0], idx[1], idx[2]))
    return np.asarray(tris, dtype=int).reshape(-1, 3)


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
        "type": ch.LINE_LOOP, "pose": _identity(), "thickness": float(thickness),
        "scale_invariant": False, "points": points, "color": rgba, "colors": [], "indices": [],
    }
    triangles = []
    if fill:
        tri = triangulate(pts)
        triangles.append({
            "pose": _identity(), "points": points, "color": {**rgba, "a": rgba["a"] * 0.4},
            "colors": [], "indices": [int(i) for i in tri.ravel()],
        })
    return {
        "timestamp": _stamp(log_ns), "frame_id": frame_id, "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False, "metadata": [],
        "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "lines": [line],
        "triangles": triangles, "texts": [], "models": [],
    }


# ---------------------------------------------------------------- validation
_VALIDATORS: dict[str, Any] = {}


def validate(topic: str, message: Mapping[str, Any]) -> None:
    """Check one decoded message against its channel's JSON Schema; raise ``LogError``.

    Parameters
    ----------
    topic : str
        A channel of ``grc.logs.channels.CHANNELS``.
    message : mapping
        The decoded JSON message.
    """
    import jsonschema  # lazily: validation is for tests and ``validate=True`` writers

    if topic not in ch.BY_TOPIC:
        raise LogError(f"unknown channel {topic!r}")
    validator = _VALIDATORS.get(topic)
    if validator is None:
        schema = ch.BY_TOPIC[topic].schema
        validator = jsonschema.validators.validator_for(schema)(schema)
        _VALIDATORS[topic] = validator
    error = jsonschema.exceptions.best_match(validator.iter_errors(message))
    if error is not None:
        where = "/".join(str(p) for p in error.absolute_path) or "(top level)"
        raise LogError(f"{topic}: {where}: {error.message}")


# ---------------------------------------------------------------- writer
class RunWriter:
    """Writes one execution's log, ``run-NNN.mcap``, through ``run-NNN.mcap.part``.

    Use as a context manager. ``meta`` comes first, ``summary`` last; ``plan``,
    ``grid`` and ``summary`` at most once. ``step`` flushes: write a state's other
    messages (frame, truth, poses, scene) before its step so that one flush puts the
    whole state on disk.

    The rename rule: the ``.part`` file becomes ``run-NNN.mcap`` only when it holds a
    ``/grc/summary`` and its footer. Leaving the ``with`` block

    - normally, with a summary: footer, fsync, rename. Complete.
    - normally, without a summary: footer, fsync, no rename; raises ``LogError`` (a
      bug in the caller: the executor always writes a summary).
    - by an exception, after a summary was written (the executor logged an
      ``aborted`` summary, then re-raised): footer, fsync, rename. An aborted run
      with a summary is a complete log. The exception propagates.
    - by an exception, without a summary: footer (best effort) and close, no rename:
      only ``.part`` is left; it reads (indexed, or streamed if the footer could not be
      written) and ``recover`` can rebuild it. The exception propagates.

    A killed process leaves a ``.part`` whose every flushed state streams.

    Parameters
    ----------
    path : path
        Final path (``run_path(...)``); parent folders are created.
    compression : {"zstd", "lz4", "none"}
        Chunk compression.
    chunk_size : int
        Bytes after which a chunk is closed early; chunks are closed at every step and
        around every camera frame anyway (frames get chunks of their own, so readers
        of the step channels never decompress them).
    start_ns : int, optional
        Unix nanoseconds of backend time 0 (default: now).
    validate : bool
        Validate every message against its JSON Schema before writing (slow).
    fsync_steps : bool
        ``os.fsync`` after every step too (survives power loss, not just a kill).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        compression: str = "zstd",
        chunk_size: int = 64 * 1024,
        start_ns: int | None = None,
        validate: bool = False,
        fsync_steps: bool = False,
    ):
        if compression not in _COMPRESSION:
            raise LogError(f"unknown compression {compression!r}; use one of {', '.join(_COMPRESSION)}")
        self.path = Path(path)
        if self.path.name.endswith(PART_SUFFIX):
            raise LogError(f"{self.path}: give the final name; the writer adds {PART_SUFFIX}")
        self.part_path = part_path(self.path)
        self.start_ns = time.time_ns() if start_ns is None else int(start_ns)
        self._last_ns = self.start_ns
        self._validate = validate
        self._fsync_steps = fsync_steps
        self._counts = {spec.topic: 0 for spec in ch.CHANNELS}
        self._closed = False
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.part_path, "wb")
        except OSError as err:
            raise LogError(f"{self.part_path}: cannot create log file: {err.strerror or err}") from None
        self._mcap = Writer(self._file, chunk_size=chunk_size, compression=_COMPRESSION[compression])
        self._mcap.start(profile="", library=f"grc/{__version__} {LIBRARY_IDENTIFIER}")
        schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        for spec in ch.CHANNELS:
            if spec.schema_name not in schema_ids:
                data = json.dumps(spec.schema, separators=(",", ":")).encode()
                schema_ids[spec.schema_name] = self._mcap.register_schema(spec.schema_name, ch.JSONSCHEMA, data)
            self._channel_ids[spec.topic] = self._mcap.register_channel(
                spec.topic, ch.JSON, schema_ids[spec.schema_name]
            )

    # -- context manager
    def __enter__(self) -> "RunWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.close()
        elif self._counts[ch.SUMMARY]:
            try:
                self.close()
            except (LogError, OSError) as err:
                exc.add_note(f"also, the run log could not be finished: {err}")
        else:
            self._abandon()
        return False

    # -- state
    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far, per topic."""
        return dict(self._counts)

    def _ns(self, t: float | None) -> int:
        if t is None:
            return self._last_ns
        if not math.isfinite(t):
            raise LogError(f"{self.part_path}: message time t={t!r} is not finite")
        return max(0, self.start_ns + round(float(t) * 1e9))

    def _write(self, topic: str, message: Mapping[str, Any], log_ns: int) -> None:
        if self._closed:
            raise LogError(f"{self.part_path}: write to {topic} after close")
        if self._counts[ch.SUMMARY]:
            raise LogError(f"{self.part_path}: write to {topic} after {ch.SUMMARY} (it must be last)")
        if topic != ch.META and not self._counts[ch.META]:
            raise LogError(f"{self.part_path}: write {ch.META} before {topic}")
        spec = ch.BY_TOPIC[topic]
        if spec.once and self._counts[topic]:
            raise LogError(f"{self.part_path}: {topic} is written once per run")
        if not isinstance(message, Mapping):
            raise LogError(f"{topic}: message must be a mapping, got {type(message).__name__}")
        missing = [k for k in ch.required_keys(topic) if k not in message]
        if missing:
            raise LogError(f"{topic}: message lacks required keys {', '.join(missing)}")
        data = _dumps(message, topic)
        if self._validate:
            validate(topic, json.loads(data))
        try:
            self._mcap.add_message(
                self._channel_ids[topic], log_time=log_ns, data=data, publish_time=log_ns,
                sequence=self._counts[topic],
            )
        except OSError as err:
            raise LogError(f"{self.part_path}: cannot write: {err.strerror or err}") from None
        self._counts[topic] += 1
        self._last_ns = max(self._last_ns, log_ns)

    def _flush(self, sync: bool = False) -> None:
        try:
            self._mcap.flush()
            if sync:
                os.fsync(self._file.fileno())
        except OSError as err:
            raise LogError(f"{self.part_path}: cannot write: {err.strerror or err}") from None

    # -- the contract's channels
    def meta(self, meta: Mapping[str, Any]) -> None:
        """``/grc/meta`` (first, once). ``grc_version`` is filled in if absent.

        Parameters
        ----------
        meta : mapping
            ``scenario``, ``scenario_sha256``, ``controller``, ``backend``, ``seed``,
            ``run`` (+ free fields).
        """
        if not isinstance(meta, Mapping):
            raise LogError(f"{ch.META}: message must be a mapping, got {type(meta).__name__}")
        self._write(ch.META, {"grc_version": __version__, **meta}, self.start_ns)
        self._flush()

    def plan(self, plan: Mapping[str, Any]) -> None:
        """``/grc/plan`` (once).

        Parameters
        ----------
        plan : mapping
            ``states``, ``planned_cost``, ``passages``, ``stats`` (+ free fields).
        """
        self._write(ch.PLAN, plan, self._last_ns)
        self._flush()

    def step(self, step: Mapping[str, Any]) -> None:
        """``/grc/step`` for one executed state, logged at its ``t``; then flush.

        Parameters
        ----------
        step : mapping
            The contract's step keys (``n``, ``planned``, ..., ``t``) + free fields.
        """
        self._write(ch.STEP, step, self._ns(_t_of(step)))
        self._flush(sync=self._fsync_steps)

    def truth(self, truth: Mapping[str, Any]) -> None:
        """``/grc/truth`` (sim only), logged at its ``t`` if it has one.

        Parameters
        ----------
        truth : mapping
            ``n`` plus validation figures (``penetration_mm2``, ...).
        """
        self._write(ch.TRUTH, truth, self._ns(_t_of(truth)))

    def summary(self, summary: Mapping[str, Any]) -> None:
        """``/grc/summary`` (last); the file is renamed on ``close``.

        Parameters
        ----------
        summary : mapping
            ``status`` (``complete`` or ``aborted``), ``reason``, ``total_cost``,
            ``steps``, ``wall_s``, ``peak_penetration``, ``oscillation`` (+ free fields).
        """
        self._write(ch.SUMMARY, summary, self._last_ns)
        self._flush()

    # -- Foxglove channels
    def image(self, image: bytes | np.ndarray, fmt: str = "jpeg", t: float | None = None, *,
              frame_id: str = "camera", quality: int | None = None) -> None:
        """A camera frame on ``/grc/camera`` (``foxglove.CompressedImage``), in a chunk
        of its own.

        Parameters
        ----------
        image : bytes or ndarray
            Already-encoded bytes in ``fmt``, or a uint8 BGR array encoded here.
        fmt : {"jpeg", "png", "webp"}
        t : float, optional
            Backend seconds (default: the latest log time).
        frame_id : str
            Camera frame name.
        quality : int, optional
            Passed to ``encode_image`` for arrays.
        """
        if fmt not in IMAGE_FORMATS:
            raise LogError(f"unsupported image format {fmt!r}; use one of {', '.join(IMAGE_FORMATS)}")
        if isinstance(image, np.ndarray):
            image = encode_image(image, fmt, quality)
        elif not isinstance(image, (bytes, bytearray, memoryview)):
            raise LogError(f"image must be encoded bytes or a uint8 array, got {type(image).__name__}")
        ns = self._ns(t)
        message = {
            "timestamp": _stamp(ns), "frame_id": frame_id,
            "data": base64.b64encode(bytes(image)).decode("ascii"), "format": fmt,
        }
        self._flush()
        self._write(ch.CAMERA, message, ns)
        self._flush()

    def poses(self, planned: Any, target: Any = None, reached: Any = None, t: float | None = None, *,
              frame_id: str = "world") -> None:
        """Poses on the three ``foxglove.PoseInFrame`` topics.

        Parameters
        ----------
        planned, target, reached : array_like or None
            Q_n, Q*_n and the measured pose, ``[x, y, theta]`` (m, m, rad); None skips.
        t : float, optional
            Backend seconds.
        frame_id : str
            Frame of reference.
        """
        ns = self._ns(t)
        for topic, pose in zip(ch.POSE_TOPICS, (planned, target, reached)):
            if pose is None:
                continue
            x, y, theta = (float(v) for v in np.asarray(pose, dtype=float).reshape(3))
            message = {
                "timestamp": _stamp(ns), "frame_id": frame_id,
                "pose": {"position": {"x": x, "y": y, "z": 0.0}, "orientation": _quaternion(theta)},
            }
            self._write(topic, message, ns)

    def scene(self, t: float | None = None, *, foam: Mapping[str, Any] | None = None,
              robot: Any = None, entities: Sequence[Mapping[str, Any]] = (),
              deletions: Sequence[Mapping[str, Any]] = (), fill_foam: bool = False,
              frame_id: str = "world") -> None:
        """A ``foxglove.SceneUpdate`` on ``/grc/scene``.

        Parameters
        ----------
        t : float, optional
            Backend seconds.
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
        ns = self._ns(t)
        out = [
            polygon_entity(f"foam/{name}", poly, log_ns=ns, fill=fill_foam, frame_id=frame_id)
            for name, poly in (foam or {}).items()
        ]
        if robot is not None:
            out.append(polygon_entity("robot", robot, log_ns=ns, color=(0.1, 0.4, 1.0, 1.0),
                                      fill=True, frame_id=frame_id))
        out.extend(entities)
        self._write(ch.SCENE, {"deletions": list(deletions), "entities": out}, ns)

    def grid(self, layers: Mapping[str, Any] | Any, cell: float, origin: Sequence[float] = (0.0, 0.0),
             t: float | None = None, *, frame_id: str = "world") -> None:
        """The model grid, once, on ``/grc/grid`` (``foxglove.Grid``).

        Parameters
        ----------
        layers : ndarray or mapping of str to ndarray
            One ``(ny, nx)`` array (field ``value``) or named arrays of one shape; row
            ``iy`` lies at ``y = origin_y + iy * cell`` (y-major). Packed as
            little-endian float32 fields.
        cell : float
            Cell size, metres.
        origin : (float, float)
            The grid's lower-left corner, metres.
        t : float, optional
            Backend seconds.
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
        ns = self._ns(t)
        message = {
            "timestamp": _stamp(ns), "frame_id": frame_id,
            "pose": {"position": {"x": float(origin[0]), "y": float(origin[1]), "z": 0.0},
                     "orientation": _quaternion(0.0)},
            "column_count": int(nx), "cell_size": {"x": float(cell), "y": float(cell)},
            "row_stride": int(nx * 4 * k), "cell_stride": int(4 * k),
            "fields": [{"name": str(n), "offset": 4 * i, "type": ch.FLOAT32} for i, n in enumerate(layers)],
            "data": base64.b64encode(packed.tobytes()).decode("ascii"),
        }
        self._write(ch.GRID, message, ns)
        self._flush()

    # -- ending
    def _finish(self) -> None:
        self._closed = True
        try:
            self._mcap.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()

    def close(self) -> None:
        """Write the footer, fsync, and rename to the final name if a summary was written.

        Raises ``LogError`` (after finishing the ``.part`` file) if there is no summary.
        Closing twice does nothing.
        """
        if self._closed:
            return
        try:
            self._finish()
        except OSError as err:
            raise LogError(f"{self.part_path}: cannot finish log: {err.strerror or err}") from None
        if not self._counts[ch.SUMMARY]:
            raise LogError(
                f"{self.part_path}: closed without {ch.SUMMARY}; left as {PART_SUFFIX} (incomplete run)"
            )
        try:
            os.replace(self.part_path, self.path)
            _fsync_dir(self.path.parent)
        except OSError as err:
            raise LogError(f"{self.path}: cannot rename finished log: {err.strerror or err}") from None

    def _abandon(self) -> None:
        """Close after a failure without a summary: footer if possible, never rename."""
        if self._closed:
            return
        try:
            self._finish()
        except (OSError, ValueError, McapError):
            pass  # the original exception matters; the .part prefix still streams


def _t_of(message: Any) -> float | None:
    """The backend time ``t`` (seconds) of a message, if it carries a numeric one."""
    t = message.get("t") if isinstance(message, Mapping) else None
    if isinstance(t, (int, float, np.integer, np.floating)) and not isinstance(t, bool):
        return float(t)
    return None


def _fsync_dir(path: Path) -> None:
    if os.name != "posix":
        return
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


# ---------------------------------------------------------------- low-level reading
@contextmanager
def _opened(source: Source) -> Iterator[tuple[IO[bytes], str]]:
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        try:
            f = open(path, "rb")
        except OSError as err:
            raise LogError(f"{path}: cannot open log: {err.strerror or err}") from None
        with f:
            yield f, str(path)
    else:
        name = getattr(source, "name", None)
        stream: IO[bytes] = source
        if not (hasattr(stream, "seekable") and stream.seekable()):
            stream = io.BytesIO(stream.read())
        yield stream, str(name) if isinstance(name, (str, os.PathLike)) else "<stream>"


def _has_footer(stream: IO[bytes]) -> bool:
    start = stream.seek(0, io.SEEK_END)
    size = start
    tail_len = 1 + 8 + _FOOTER_LEN + len(_MAGIC)
    if size < len(_MAGIC) + tail_len:
        stream.seek(0)
        return False
    stream.seek(size - tail_len)
    tail = stream.read(tail_len)
    stream.seek(0)
    return (
        tail[-8:] == _MAGIC and tail[0] == Opcode.FOOTER
        and struct.unpack_from("<Q", tail, 1)[0] == _FOOTER_LEN
    )


def _complete_prefix(data: bytes) -> int:
    """Byte length of the longest prefix made of whole records (stops after the footer)."""
    pos = len(_MAGIC)
    size = len(data)
    while pos + 9 <= size:
        opcode, length = struct.unpack_from("<BQ", data, pos)
        end = pos + 9 + length
        if end > size:
            break
        pos = end
        if opcode == Opcode.FOOTER:
            break
    return pos


def _stream_records(stream: IO[bytes], name: str) -> Iterator[Any]:
    """Every whole record of a possibly truncated MCAP, in file order."""
    data = stream.read()
    if data[: len(_MAGIC)] != _MAGIC:
        raise LogError(f"{name}: not an MCAP file (or truncated before its header)")
    end = _complete_prefix(data)
    reader = StreamReader(io.BytesIO(data[:end]))
    try:
        yield from reader.records
    except EndOfFile:
        return  # the whole-record prefix ended (truncated file)
    except _CORRUPT as err:
        raise LogError(f"{name}: damaged record in log: {err}") from None


@dataclass
class _Raw:
    """Messages of one file: (topic, Message) for the asked topics, counts for all."""

    messages: list[tuple[str, Message]]
    counts: dict[str, int]
    schemas: dict[str, str]
    indexed: bool


def _raw(stream: IO[bytes], name: str, topics: Iterable[str] | None) -> _Raw:
    wanted = None if topics is None else set(topics)
    if _has_footer(stream):
        try:
            raw = _raw_indexed(stream, wanted)
        except _CORRUPT as err:
            raise LogError(f"{name}: damaged log: {err}") from None
        if raw is not None:
            return raw
        stream.seek(0)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    counts: dict[str, int] = {}
    messages: list[tuple[str, Message]] = []
    for record in _stream_records(stream, name):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
            counts.setdefault(record.topic, 0)
        elif isinstance(record, Message):
            channel = channels.get(record.channel_id)
            if channel is None:
                raise LogError(f"{name}: message on unknown channel id {record.channel_id}")
            counts[channel.topic] += 1
            if wanted is None or channel.topic in wanted:
                messages.append((channel.topic, record))
    names = {c.topic: (schemas[c.schema_id].name if c.schema_id in schemas else "") for c in channels.values()}
    return _Raw(messages, counts, names, indexed=False)


def _raw_indexed(stream: IO[bytes], wanted: set[str] | None) -> _Raw | None:
    reader = make_reader(stream)
    summary = reader.get_summary()
    if summary is None or not summary.chunk_indexes or summary.statistics is None:
        return None
    counts = {c.topic: 0 for c in summary.channels.values()}
    for cid, count in summary.statistics.channel_message_counts.items():
        counts[summary.channels[cid].topic] = count
    names = {
        c.topic: (summary.schemas[c.schema_id].name if c.schema_id in summary.schemas else "")
        for c in summary.channels.values()
    }
    messages = [
        (channel.topic, message)
        for _, channel, message in reader.iter_messages(topics=wanted, log_time_order=False)
    ]
    return _Raw(messages, counts, names, indexed=True)


def _decode(message: Message, topic: str, name: str) -> Any:
    try:
        return json.loads(message.data)
    except (ValueError, UnicodeDecodeError) as err:
        raise LogError(f"{name}: {topic}: message is not valid JSON: {err}") from None


# ---------------------------------------------------------------- run-level reading
@dataclass(frozen=True)
class RunLog:
    """One execution's log, decoded.

    ``meta``, ``plan``, ``summary``: the contract's once-messages (None if absent).
    ``steps``, ``truth``: in write order. ``counts``: messages per topic in the file
    (every channel, read or not). ``schemas``: topic -> schema name. ``indexed``: read
    through the footer's index (False: streamed, e.g. a killed writer's prefix).
    ``file``: where it was read from.
    """

    meta: dict[str, Any] | None
    plan: dict[str, Any] | None
    steps: list[dict[str, Any]]
    summary: dict[str, Any] | None
    truth: list[dict[str, Any]] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    schemas: dict[str, str] = field(default_factory=dict)
    indexed: bool = True
    file: str | None = None

    @property
    def complete(self) -> bool:
        """Whether the log holds its ``/grc/summary`` (the run ended, either way)."""
        return self.summary is not None

    @property
    def status(self) -> str:
        """``complete``, ``aborted`` or ``incomplete`` (no summary)."""
        return str(self.summary.get("status")) if self.summary else STATUS_INCOMPLETE

    def to_pandas(self) -> "pd.DataFrame":
        """One row per step; the columns of ``read``."""
        return _frame(_step_rows(self))


def _load(source: Source, topics: Iterable[str] | None = ch.GRC_TOPICS) -> RunLog:
    with _opened(source) as (stream, name):
        raw = _raw(stream, name, topics)
    once: dict[str, Any] = {}
    steps: list[dict[str, Any]] = []
    truth: list[dict[str, Any]] = []
    for topic, message in raw.messages:
        if topic not in ch.GRC_TOPICS:
            continue
        obj = _decode(message, topic, name)
        if topic == ch.STEP:
            steps.append(obj)
        elif topic == ch.TRUTH:
            truth.append(obj)
        else:
            once.setdefault(topic, obj)
    return RunLog(
        meta=once.get(ch.META), plan=once.get(ch.PLAN), steps=steps, summary=once.get(ch.SUMMARY),
        truth=truth, counts=raw.counts, schemas=raw.schemas, indexed=raw.indexed, file=name,
    )


def read_run(source: Source) -> RunLog:
    """Read one log: meta, plan, steps, truth, summary (camera frames are not decoded).

    Parameters
    ----------
    source : path or binary stream
        A log file (final or ``.part``, truncated or not) or a stream over one.
    """
    return _load(source)


def read_meta(source: Source) -> dict[str, Any]:
    """``/grc/meta`` of one log; ``LogError`` if it has none.

    Parameters
    ----------
    source : path or binary stream
        One log file or a stream over one.
    """
    meta = _load(source, (ch.META,)).meta
    if meta is None:
        raise LogError(f"{_name(source)}: log has no {ch.META}")
    return meta


def read_plan(source: Source) -> dict[str, Any] | None:
    """``/grc/plan`` of one log, or None.

    Parameters
    ----------
    source : path or binary stream
        One log file or a stream over one.
    """
    return _load(source, (ch.PLAN,)).plan


def read_summary(source: Source) -> dict[str, Any] | None:
    """``/grc/summary`` of one log, or None (the run did not finish writing).

    Parameters
    ----------
    source : path or binary stream
        One log file or a stream over one.
    """
    return _load(source, (ch.SUMMARY,)).summary


def read_topic(source: Source, topic: str) -> list[dict[str, Any]]:
    """Every message on ``topic`` (any channel, Foxglove ones included), decoded, in order.

    Parameters
    ----------
    source : path or binary stream
        One log file or a stream over one.
    topic : str
        Channel topic, e.g. ``channels.CAMERA``.
    """
    with _opened(source) as (stream, name):
        raw = _raw(stream, name, (topic,))
    return [_decode(m, topic, name) for t, m in raw.messages if t == topic]


def _name(source: Source) -> str:
    if isinstance(source, (str, os.PathLike)):
        return str(source)
    return str(getattr(source, "name", "<stream>"))


def _files(source: Source, include_partial: bool) -> list[Source]:
    if not isinstance(source, (str, os.PathLike)):
        return [source]
    path = Path(source)
    if path.is_dir():
        found = list(path.rglob(RUN_GLOB))
        if include_partial:
            found += list(path.rglob(RUN_GLOB + PART_SUFFIX))
        return sorted(found)
    if path.is_file():
        return [path]
    raise LogError(f"{path}: no such log file or folder")


# ---------------------------------------------------------------- DataFrames
def _identity_of(log: RunLog) -> dict[str, Any]:
    meta = log.meta or {}
    controller = meta.get("controller") or {}
    scenario = meta.get("scenario")
    guess = _from_path(log.file)
    scenario_name = scenario.get("name") if isinstance(scenario, Mapping) else scenario
    return {
        "scenario": scenario_name if scenario_name is not None else guess.get("scenario"),
        "controller": controller.get("name", guess.get("controller")),
        "kind": controller.get("kind"),
        "lookahead": controller.get("lookahead"),
        "run": meta.get("run", guess.get("run")),
        "seed": meta.get("seed"),
        "file": log.file,
        "status": log.status,
    }


def _from_path(file: str | None) -> dict[str, Any]:
    if not file:
        return {}
    path = Path(file)
    match = _RUN_NAME.match(path.name)
    if not match:
        return {}
    return {"run": int(match.group(1)), "controller": path.parent.name or None,
            "scenario": path.parent.parent.name or None}


def _is_number(v: Any) -> bool:
    return v is None or (isinstance(v, (int, float)) and not isinstance(v, bool))


def _flatten(key: str, value: Any, out: dict[str, Any]) -> None:
    if key in _VECTOR_FIELDS and value is None:
        value = [None, None, None]
    if isinstance(value, Mapping):
        for k, v in value.items():
            _flatten(f"{key}_{k}", v, out)
    elif isinstance(value, list) and len(value) == 3 and all(_is_number(v) for v in value):
        for axis, v in zip(_AXES, value):
            out[f"{key}_{axis}"] = v
    elif isinstance(value, list):
        out[key] = tuple(value)
    else:
        out[key] = value


def _step_rows(log: RunLog) -> list[dict[str, Any]]:
    ident = _identity_of(log)
    passages = [
        (p.get("name"), p.get("first"), p.get("last"))
        for p in ((log.plan or {}).get("passages") or [])
    ]
    truth = {t.get("n"): t for t in log.truth}
    rows = []
    for step in log.steps:
        n = step.get("n")
        row = dict(ident)
        row["passage"] = next(
            (name for name, first, last in passages
             if isinstance(n, int) and first is not None and last is not None and first <= n <= last),
            None,
        )
        for key, value in step.items():
            if key not in row:
                _flatten(key, value, row)
        for key, value in truth.get(n, {}).items():
            if key not in ("n", "t"):
                _flatten(f"truth_{key}", value, row)
        rows.append(row)
    return rows


def _frame(rows: list[dict[str, Any]], first: Sequence[str] = BASE_COLUMNS) -> "pd.DataFrame":
    import pandas as pd

    columns = list(first)
    seen = set(columns)
    for row in rows:
        for key in row:
            if key not in seen:
                seen.add(key)
                columns.append(key)
    df = pd.DataFrame(rows, columns=columns)
    for column in ("passage", "status", "scenario", "controller", "kind"):
        if column in df:
            df[column] = df[column].astype(object).where(df[column].notna(), None)
    if "lookahead" in df:
        try:  # nullable integers: 0, 1 or <NA>
            df["lookahead"] = pd.array(
                [None if v is None or v != v else int(v) for v in df["lookahead"]], dtype="Int64"
            )
        except (TypeError, ValueError):
            pass  # a non-integer lookahead breaks the contract; show it as it is
    return df


def read(source: Source, *, include_partial: bool = False) -> "pd.DataFrame":
    """One row per logged step, over one log file or stream, or every run log in a folder tree.

    Parameters
    ----------
    source : path or binary stream
        A ``run-NNN.mcap`` file (``.part`` files are read when named), a stream, or a
        folder searched recursively for ``run-*.mcap``.
    include_partial : bool
        Also read ``run-*.mcap.part`` files found in a folder.

    Returns
    -------
    pandas.DataFrame
        Columns ``scenario, controller, kind, lookahead, run, seed, file, status,
        passage`` (``status``: complete, aborted or incomplete; ``passage``: the plan
        passage containing step ``n``, or None), then every step field: scalars as
        they are, ``[x, y, theta]`` vectors as ``<field>_x``, ``<field>_y``,
        ``<field>_theta``, nested objects as ``<field>_<key>``; ``/grc/truth`` fields as
        ``truth_<key>`` joined on ``n``. Rows in file then step order.
    """
    rows: list[dict[str, Any]] = []
    for file in _files(source, include_partial):
        rows.extend(_step_rows(_load(file)))
    return _frame(rows)


SUMMARY_COLUMNS = BASE_COLUMNS[:-1] + (
    "alpha", "backend", "reason", "total_cost", "steps", "wall_s", "peak_penetration",
    "oscillation", "steps_logged", "planned_states",
)


def summaries(source: Source, *, include_partial: bool = False) -> "pd.DataFrame":
    """One row per run log: identity, ``/grc/summary`` fields (missing if absent), counts.

    Parameters
    ----------
    source : path or binary stream
        As for ``read``.
    include_partial : bool
        Also read ``run-*.mcap.part`` files found in a folder.

    Returns
    -------
    pandas.DataFrame
        Columns ``SUMMARY_COLUMNS`` (``steps_logged``: step messages in the file;
        ``planned_states``: states in the plan), then other summary fields.
    """
    rows = []
    for file in _files(source, include_partial):
        log = _load(file, (ch.META, ch.PLAN, ch.SUMMARY))
        row = _identity_of(log)
        controller = (log.meta or {}).get("controller") or {}
        row.update(alpha=controller.get("alpha"), backend=(log.meta or {}).get("backend"))
        for key, value in (log.summary or {}).items():
            if key not in row:
                _flatten(key, value, row)
        row["steps_logged"] = log.counts.get(ch.STEP, 0)
        row["planned_states"] = len((log.plan or {}).get("states") or [])
        rows.append(row)
    return _frame(rows, SUMMARY_COLUMNS)


def describe(source: Source) -> str:
    """A short human summary of one log, for ``grc logs show``.

    Parameters
    ----------
    source : path or binary stream
        One log file (final, ``.part`` or truncated) or a stream over one.
    """
    log = _load(source, None)
    meta = log.meta or {}
    ident = _identity_of(log)
    controller = meta.get("controller") or {}
    summary = log.summary or {}
    sha = str(meta.get("scenario_sha256", ""))[:12]
    lines = [
        f"{log.file}  ({'indexed' if log.indexed else 'streamed: no footer, truncated or still being written'})",
        f"scenario    {ident['scenario']}" + (f"  (sha256 {sha}...)" if sha else ""),
        f"controller  {ident['controller']}  kind {ident['kind']}, lookahead {ident['lookahead']}, "
        f"alpha {controller.get('alpha')}, metric {controller.get('metric')}",
        f"run         {ident['run']}  seed {ident['seed']}  backend {meta.get('backend')}  "
        f"grc {meta.get('grc_version')}",
    ]
    planned = len((log.plan or {}).get("states") or []) - 1
    if log.summary is not None:
        reason = summary.get("reason")
        lines.append(
            f"status      {summary.get('status')}" + (f" ({reason})" if reason else "")
            + f"  steps {summary.get('steps')}/{max(planned, 0)}  total cost {_fmt(summary.get('total_cost'))} mm^2"
            + f"  wall {_fmt(summary.get('wall_s'))} s"
        )
    else:
        last = log.steps[-1] if log.steps else {}
        lines.append(
            f"status      {STATUS_INCOMPLETE} (no summary)  steps {len(log.steps)}/{max(planned, 0)}"
            f"  cumulative cost {_fmt(last.get('cumulative'))} mm^2"
        )
    lines.append("channels")
    width = max((len(t) for t in log.counts), default=0)
    for topic in sorted(log.counts, key=lambda t: (t not in ch.GRC_TOPICS, t)):
        lines.append(f"  {topic:<{width}}  {log.schemas.get(topic, ''):<26} {log.counts[topic]}")
    return "\n".join(lines)


def _fmt(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, (int, float)) and not isinstance(value, bool) else str(value)


# ---------------------------------------------------------------- recovery
def recover(src: str | os.PathLike[str], dst: str | os.PathLike[str] | None = None) -> Path:
    """Rebuild a truncated log (e.g. a killed writer's ``.part``) as a valid indexed MCAP.

    Every whole record is kept (schemas, channels, messages, attachments, metadata); a
    truncated last record is dropped. With no ``dst``: a ``run-NNN.mcap.part`` that
    holds a ``/grc/summary`` (the crash came after the summary, before the rename)
    becomes ``run-NNN.mcap`` and the ``.part`` is removed; anything else is rebuilt in
    place, keeping its name, so a final name still means a complete run.

    Parameters
    ----------
    src : path
        The damaged or truncated log.
    dst : path, optional
        Where to write the rebuilt log (default: the rule above).

    Returns
    -------
    Path
        The file written.
    """
    src = Path(src)
    try:
        with open(src, "rb") as f:
            records = list(_stream_records(f, str(src)))
    except OSError as err:
        raise LogError(f"{src}: cannot open log: {err.strerror or err}") from None
    channels: dict[int, Channel] = {}
    has_summary = False
    for record in records:
        if isinstance(record, Channel):
            channels.setdefault(record.id, record)
        elif isinstance(record, Message) and record.channel_id in channels:
            has_summary = has_summary or channels[record.channel_id].topic == ch.SUMMARY
    if dst is not None:
        target = Path(dst)
    elif src.name.endswith(PART_SUFFIX) and has_summary:
        target = src.with_name(src.name[: -len(PART_SUFFIX)])
    else:
        target = src
    tmp = target.with_name(target.name + ".recovering")
    schema_map: dict[int, int] = {0: 0}
    channel_map: dict[int, int] = {}
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as f:
            writer = Writer(f, chunk_size=64 * 1024, compression=CompressionType.ZSTD)
            writer.start(profile="", library=f"grc/{__version__} recover {LIBRARY_IDENTIFIER}")
            for record in records:
                if isinstance(record, Schema) and record.id not in schema_map:
                    schema_map[record.id] = writer.register_schema(record.name, record.encoding, record.data)
                elif isinstance(record, Channel) and record.id not in channel_map:
                    channel_map[record.id] = writer.register_channel(
                        record.topic, record.message_encoding, schema_map.get(record.schema_id, 0),
                        dict(record.metadata),
                    )
                elif isinstance(record, Message):
                    if record.channel_id not in channel_map:
                        raise LogError(f"{src}: message on unknown channel id {record.channel_id}")
                    image = channels[record.channel_id].topic == ch.CAMERA
                    if image:
                        writer.flush()
                    writer.add_message(channel_map[record.channel_id], record.log_time, record.data,
                                       record.publish_time, record.sequence)
                    if image:
                        writer.flush()
                elif isinstance(record, Attachment):
                    writer.add_attachment(record.create_time, record.log_time, record.name,
                                          record.media_type, record.data)
                elif isinstance(record, Metadata):
                    writer.add_metadata(record.name, dict(record.metadata))
            writer.finish()
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
        if dst is None and target != src:
            src.unlink()
        _fsync_dir(target.parent)
    except (OSError, LogError) as err:
        tmp.unlink(missing_ok=True)
        if isinstance(err, LogError):
            raise
        raise LogError(f"{target}: cannot write recovered log: {err.strerror or err}") from None
    return target
