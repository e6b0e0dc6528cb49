"""``RunWriter``: one execution's log, written through ``run-NNN.mcap.part`` and renamed
when complete.

Times: MCAP log time is unix nanoseconds: the writer's start time plus the backend
clock ``t`` (seconds since reset) of the message; messages without a ``t`` take the
latest log time so far. Non-finite floats are written as JSON ``null``.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import threading

import mcap.writer
import numpy as np
import zstandard
from mcap.exceptions import McapError
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from grc import __version__
from grc.core.errors import LogError
from grc.logs import channels as ch
from grc.logs import foxglove
from grc.logs.layout import PART_SUFFIX, part_path
from grc.logs.mcapio import fsync_dir
from grc.logs.records import Meta, Plan, Replan, Step, Summary

_RECORD_OF = {ch.META: Meta, ch.PLAN: Plan, ch.STEP: Step, ch.SUMMARY: Summary, ch.REPLAN: Replan}
# Per topic: written at most once, and its required keys (looked up per message otherwise).
_CHECKS = {spec.topic: (spec.once, ch.required_keys(spec.topic)) for spec in ch.CHANNELS}


class _ReusedZstd:
    """What mcap's writer calls as ``zstandard.compress``, with one compressor per thread.

    The writer closes a chunk at every step (a run has ~300), and ``zstandard.compress``
    builds a compressor for each (~60 us; the compression itself ~10 us). A reused
    ``ZstdCompressor()`` at the same default level writes the same bytes
    (tests/test_speed.py).
    """

    def __init__(self) -> None:
        self._local = threading.local()

    def compress(self, data: bytes) -> bytes:
        """``zstandard.compress(data)``, byte for byte."""
        compressor = getattr(self._local, "compressor", None)
        if compressor is None:
            compressor = self._local.compressor = zstandard.ZstdCompressor()
        return compressor.compress(data)


if getattr(mcap.writer, "zstandard", None) is zstandard:  # as mcap imports it; leave any other alone
    mcap.writer.zstandard = _ReusedZstd()
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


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


def _mapping(topic: str, message: Any) -> Any:
    """A record's message (keys in field order), a mapping as it is; ``LogError`` for a
    record of another channel."""
    if isinstance(message, (Meta, Plan, Step, Summary, Replan)):
        expected = _RECORD_OF.get(topic)
        if not isinstance(message, expected or ()):
            raise LogError(f"{topic}: expected a {getattr(expected, '__name__', 'mapping')} record, "
                           f"got {type(message).__name__}")
        return message.message()
    return message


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
        once, required = _CHECKS[topic]
        if once and self._counts[topic]:
            raise LogError(f"{self.part_path}: {topic} is written once per run")
        if not isinstance(message, Mapping):
            raise LogError(f"{topic}: message must be a mapping, got {type(message).__name__}")
        missing = [k for k in required if k not in message]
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
    def meta(self, meta: Meta | Mapping[str, Any]) -> None:
        """``/grc/meta`` (first, once). ``grc_version`` is filled in if absent.

        Parameters
        ----------
        meta : Meta or mapping
            A ``Meta`` record, or a mapping with ``scenario``, ``scenario_sha256``,
            ``controller``, ``backend``, ``seed``, ``run`` (+ free fields).
        """
        meta = _mapping(ch.META, meta)
        if not isinstance(meta, Mapping):
            raise LogError(f"{ch.META}: message must be a mapping, got {type(meta).__name__}")
        self._write(ch.META, {"grc_version": __version__, **meta}, self.start_ns)
        self._flush()

    def plan(self, plan: Plan | Mapping[str, Any]) -> None:
        """``/grc/plan`` (once).

        Parameters
        ----------
        plan : Plan or mapping
            A ``Plan`` record, or ``states``, ``planned_cost``, ``passages``, ``stats``
            (+ free fields).
        """
        self._write(ch.PLAN, _mapping(ch.PLAN, plan), self._last_ns)
        self._flush()

    def step(self, step: Step | Mapping[str, Any]) -> None:
        """``/grc/step`` for one executed state, logged at its ``t``; then flush.

        Parameters
        ----------
        step : Step or mapping
            A ``Step`` record, or the contract's step keys (``n``, ``planned``, ...,
            ``t``) + free fields.
        """
        step = _mapping(ch.STEP, step)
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

    def summary(self, summary: Summary | Mapping[str, Any]) -> None:
        """``/grc/summary`` (last); the file is renamed on ``close``.

        Parameters
        ----------
        summary : Summary or mapping
            A ``Summary`` record, or ``status`` (``complete`` or ``aborted``), ``reason``,
            ``total_cost``, ``steps``, ``wall_s``, ``peak_penetration``, ``oscillation``
            (+ free fields).
        """
        self._write(ch.SUMMARY, _mapping(ch.SUMMARY, summary), self._last_ns)
        self._flush()

    def replan(self, replan: Replan | Mapping[str, Any], t: float | None = None) -> None:
        """``/grc/replan``: one re-plan (re-planning controllers); then flush.

        Parameters
        ----------
        replan : Replan or mapping
            A ``Replan`` record, or ``n``, ``reason``, ``predicted_cost``,
            ``planned_cost``, ``states``, ``planning_s`` (+ free fields).
        t : float, optional
            Backend seconds (default: the latest log time).
        """
        self._write(ch.REPLAN, _mapping(ch.REPLAN, replan), self._ns(t))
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
        if fmt not in foxglove.IMAGE_FORMATS:
            raise LogError(f"unsupported image format {fmt!r}; use one of {', '.join(foxglove.IMAGE_FORMATS)}")
        if isinstance(image, np.ndarray):
            image = foxglove.encode_image(image, fmt, quality)
        elif not isinstance(image, (bytes, bytearray, memoryview)):
            raise LogError(f"image must be encoded bytes or a uint8 array, got {type(image).__name__}")
        ns = self._ns(t)
        message = foxglove.compressed_image(bytes(image), fmt, ns, frame_id)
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
            if pose is not None:
                self._write(topic, foxglove.pose_in_frame(pose, ns, frame_id), ns)

    def scene(self, t: float | None = None, *, foam: Mapping[str, Any] | None = None,
              robot: Any = None, entities: Sequence[Mapping[str, Any]] = (),
              deletions: Sequence[Mapping[str, Any]] = (), fill_foam: bool = False,
              frame_id: str = "world") -> None:
        """A ``foxglove.SceneUpdate`` on ``/grc/scene``.

        Parameters
        ----------
        t : float, optional
            Backend seconds.
        foam, robot, entities, deletions, fill_foam, frame_id
            As ``grc.logs.foxglove.scene_update``, which builds the message.
        """
        ns = self._ns(t)
        message = foxglove.scene_update(ns, foam=foam, robot=robot, entities=entities, deletions=deletions,
                                        fill_foam=fill_foam, frame_id=frame_id)
        self._write(ch.SCENE, message, ns)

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
        ns = self._ns(t)
        message = foxglove.grid(layers, cell, origin, ns, frame_id)
        self._write(ch.GRID, message, ns)
        self._flush()

    def camera_frame(self, calibration: Any, t: float | None = None, *, frame_id: str = "camera",
                     world_frame: str = "world", focal_px: float | None = None) -> None:
        """Tie the camera images to the world: a ``foxglove.FrameTransform`` on ``/grc/tf``
        and a ``foxglove.CameraCalibration`` on ``/grc/camera/calibration`` (see
        ``foxglove.camera_model``), so Foxglove draws image and scene in one frame.

        Parameters
        ----------
        calibration : Calibration
            ``grc.core.frame.Calibration`` (``homography``, ``image_size``) of the camera.
        t : float, optional
            Backend seconds (default: the latest log time).
        frame_id : str
            The camera frame: the ``frame_id`` of the images.
        world_frame : str
            The frame of the scene and poses.
        focal_px : float, optional
            Focal length of the pinhole model, pixels (default: the larger image side).
        """
        ns = self._ns(t)
        translation, rotation, focal = foxglove.camera_model(calibration.homography, calibration.image_size,
                                                             focal_px)
        self._write(ch.TRANSFORM, foxglove.frame_transform(translation, rotation, ns, world_frame, frame_id), ns)
        self._write(ch.CAMERA_CALIBRATION,
                    foxglove.camera_calibration(calibration.image_size, focal, ns, frame_id), ns)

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
            fsync_dir(self.path.parent)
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

