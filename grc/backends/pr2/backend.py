"""The PR2 backend: drives a real PR2 (or the simulated PR2 of ``grc.backends.pr2.simulator``) over rosbridge.

The robot is reached through a rosbridge v2 WebSocket server with roslibpy (pure Python;
no local ROS install; ROS 1 and ROS 2 robots alike). roslibpy is imported only when a
``PR2Backend`` is made; the plane <-> gripper mapping lives in ``mapping``.

What flows where
----------------
- Command: each target pose ``[x, y, theta]`` becomes the tool-frame pose that holds the
  body there (``PlaneMapping``) and is published once as ``geometry_msgs/PoseStamped`` in
  the base frame on ``command_topic`` (the PR2 Cartesian controller's ``command_pose``).
- Measured pose: the chain ``base_frame -> tool_frame`` composed from ``/tf`` and
  ``/tf_static`` (``tf2_msgs/TFMessage``), read back on the plane.
- Liveness: ``/joint_states`` must keep arriving (when configured).
- Camera: ``sensor_msgs/CompressedImage`` frames, decoded with OpenCV on ``capture``.

Safety: every wait has a timeout; ``move_to`` refuses targets outside the workspace or
further than ``max_step`` from the measured pose before it publishes anything; a move that
does not arrive in time, a robot error, a cost spike or an interrupt (Ctrl-C) makes the
backend command the measured pose (hold) before raising; a lost connection is never
silently re-established (roslibpy's reconnect is turned off, and nothing is queued for a
later reconnect); ``close`` holds the arm and is also run at interpreter exit.

A move is "reached" when a measured pose received at least ``settle_time`` after the
command is within tolerance of the target; frames for ``capture`` must have arrived after
the last move was reached, so a frame never shows the scene from before the move.
"""

from __future__ import annotations

import atexit
import functools
import logging
import math
import threading
import time
import weakref
from dataclasses import dataclass
from typing import Any

import numpy as np

from grc.backends import backend_settings
from grc.backends.pr2.mapping import PlaneMapping, PlaneReading, calibrate, pose_error, reset_path
from grc.backends.pr2.messages import (
    COMPRESSED_IMAGE,
    JOINT_STATE,
    POSE_STAMPED,
    TF_MESSAGE,
    decode_image,
    pose_stamped,
    stamp_seconds,
)
from grc.backends.pr2.settings import PR2Settings
from grc.backends.pr2.tf import TFBuffer
from grc.core.errors import BackendError
from grc.core.frame import Calibration, Frame

LOG = logging.getLogger(__name__)

# roslibpy's asyncio transport: its event loop can be started again after a backend is
# closed (Twisted's reactor cannot be restarted), so one process can make many backends.
TRANSPORT = "asyncio"

_POLL = 0.05  # s, longest single wait on the condition variable


@dataclass(frozen=True)
class _Compressed:
    """A camera message as received: not decoded until ``capture`` needs it."""

    number: int
    format: str
    data: Any
    received: float
    stamp: float | None


def _close_at_exit(ref: "weakref.ref[PR2Backend]") -> None:
    backend = ref()
    if backend is not None:
        backend.close()


# ------------------------------------------------------------------ the backend


class PR2Backend:
    """The ``Backend`` contract on a PR2 through rosbridge (module docstring).

    ``options`` override fields of ``scenario.backend.pr2`` (e.g. ``port=9091``). The
    constructor connects, subscribes, waits for the first TF and camera frame (all within
    ``connection_timeout``) and sets ``calibration``; every failure is a ``BackendError``
    naming what is missing. Use as a context manager or call ``close``.

    ``seed`` (set by ``reset``) is recorded only: a real robot is not reseeded.
    """

    name = "pr2"

    def __init__(self, scenario, **options):
        margin = getattr(scenario.camera, "margin", 0.0)
        if margin:
            # A rendered camera's view can be widened; a real one sees what its mount
            # shows, which backend.pr2.calibration measures: refuse rather than ignore.
            raise BackendError(f"pr2: camera.margin ({margin:g} m) is a setting of the sim's rendered camera; "
                               "the PR2's camera view is set by where it is mounted (backend.pr2.calibration): "
                               "remove camera.margin")
        settings = backend_settings(scenario, "pr2", options)
        self.settings: PR2Settings = settings
        self.scenario = scenario
        self.mapping = PlaneMapping(settings)
        world = scenario.real
        self.workspace = tuple(settings.workspace or (0.0, 0.0, float(world.width), float(world.height)))
        self.url = f"ws://{settings.host}:{settings.port}"
        self.seed: int | None = None
        self._cond = threading.Condition()
        self._tf = TFBuffer()
        self._tf_messages = 0
        self._frame: _Compressed | None = None
        self._frames = 0
        self._returned = 0  # number of the newest frame capture() returned
        self._decoded: tuple[int, np.ndarray] | None = None
        self._joints: tuple[float, list, list] | None = None
        self._joint_messages = 0
        self._errors: list[tuple[float, str, str]] = []
        self._lost: str | None = None
        self._disconnected = False
        self._closing = False
        self._closed = False
        self._seq = 0
        self._t0 = time.monotonic()
        self._settled_at = 0.0
        self._ros = None
        self._subscriptions: list = []
        self._command = None
        self._exit_hook = functools.partial(_close_at_exit, weakref.ref(self))
        atexit.register(self._exit_hook)
        try:
            self._connect()
            self._wait_first_messages()
            self.calibration: Calibration = self._calibrate()
        except BaseException:
            self._closed = True
            self._shutdown()
            raise
        LOG.info("pr2: connected to %s; tool at %s on the plane", self.url, self._reading().pose.round(4).tolist())

    # ---------------------------------------------------------------- contract

    def reset(self, seed: int) -> Frame:
        """Bring the body to the scenario start (lifted over the foam, by safe moves) and
        return a fresh frame. ``seed`` is recorded (and passed to ``reset_service`` if set)."""
        self._check_open()
        s = self.settings
        self.seed = int(seed)
        start = np.asarray(self.scenario.start, dtype=float)
        current = self._reading()
        distance, angle = pose_error(current.pose, start)
        if distance > s.position_tolerance or angle > s.angle_tolerance or abs(current.lift) > s.position_tolerance:
            waypoints = reset_path(current, start, s)
            for pose, _ in waypoints:
                self._check_workspace(pose, "reset")
            LOG.info("pr2: reset: %d moves to the start %s", len(waypoints), start.tolist())
            for pose, lift in waypoints:
                self._move(pose, lift)
        if s.reset_service:
            self._call_reset_service(self.seed)
        self._settled_at = time.monotonic()
        self._t0 = self._settled_at
        return self.capture()

    def capture(self) -> Frame:
        """The newest camera frame and the measured pose. The frame arrived after the last
        move ended and was not returned before (so repeated captures see fresh sensor
        noise); waits for one at most ``stale_frame_timeout``."""
        self._check_open()
        s = self.settings
        deadline = time.monotonic() + s.stale_frame_timeout
        with self._cond:
            while True:
                self._raise_if_lost("waiting for a camera frame")
                now = time.monotonic()
                f = self._frame
                if (f is not None and f.number > self._returned and f.received > self._settled_at
                        and now - f.received <= s.stale_frame_timeout):
                    break
                if now >= deadline:
                    raise BackendError(self._stale_frame_reason(now))
                self._cond.wait(min(_POLL, deadline - now))
        image = self._decode(f)
        reading = self._reading()
        self._returned = f.number
        return Frame(image=image, pose=reading.pose, t=time.monotonic() - self._t0)

    def move_to(self, pose) -> np.ndarray:
        """Command ``pose`` (checked against the workspace and ``max_step`` first), wait
        until the measured pose is within tolerance, and return it."""
        self._check_open()
        target = np.asarray(pose, dtype=float)
        if target.shape != (3,) or not np.all(np.isfinite(target)):
            raise BackendError(f"move_to needs a finite [x, y, theta], got {np.asarray(pose).tolist()!r}")
        self._check_workspace(target, "move_to")
        return self._move(target, 0.0).pose

    def check_cost(self, cost_mm2: float) -> None:
        """Raise ``BackendError`` (holding the arm first) if one step's measured cost, mm^2,
        exceeds ``max_cost_mm2``: a spike means the body is crushing something unexpected."""
        limit = self.settings.max_cost_mm2
        if limit is not None and float(cost_mm2) > limit:
            self._hold("cost spike")
            raise BackendError(
                f"cost spike: {float(cost_mm2):.1f} mm^2 at one step exceeds backend.pr2.max_cost_mm2 = "
                f"{limit:g} mm^2; the arm is holding its measured pose"
            )

    def close(self) -> None:
        """Hold the arm at its measured pose, unsubscribe, disconnect. Idempotent; also run
        at interpreter exit."""
        if self._closed:
            return
        self._closed = True
        try:
            self._hold("close")
        finally:
            self._shutdown()

    def __enter__(self) -> "PR2Backend":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def diagnostics(self) -> dict[str, Any]:
        """Counters and ages for logs: messages received, the newest joint state, errors."""
        now = time.monotonic()
        with self._cond:
            joints = self._joints
            return {
                "url": self.url,
                "tf_messages": self._tf_messages,
                "frames": self._frames,
                "joint_states": self._joint_messages,
                "frame_age_s": None if self._frame is None else now - self._frame.received,
                "joint_names": [] if joints is None else list(joints[1]),
                "joint_positions": [] if joints is None else list(joints[2]),
                "errors": [m for _, _, m in self._errors],
                "lost": self._lost,
            }

    # ---------------------------------------------------------------- connection

    def _connect(self) -> None:
        try:
            import roslibpy
            from roslibpy.core import RosTimeoutError
        except ImportError:
            raise BackendError("the pr2 backend needs roslibpy: pip install 'grc[pr2]'") from None
        s = self.settings
        try:
            ros = roslibpy.Ros(s.host, s.port, transport=TRANSPORT)
        except RuntimeError as e:  # another transport already owns this process
            raise BackendError(f"cannot start roslibpy: {e}") from None
        self._ros = ros
        try:
            ros.run(timeout=s.connection_timeout)
        except RosTimeoutError:
            # Stop roslibpy retrying, and close a connection that comes up too late.
            ros.factory.maxRetries = 0
            ros.factory.on_ready(lambda proto: proto.send_close())
            raise BackendError(
                f"cannot reach rosbridge at {self.url} within {s.connection_timeout:g} s (is it running? "
                f"`grc serve-sim SCENARIO --port {s.port}` starts a simulated PR2)"
            ) from None
        ros.factory.maxRetries = 0  # a lost connection ends the run: never reconnect behind our back
        ros.on("close", self._on_close)
        ros.factory.on_ready(self._read_status_messages)

        def topic(name: str, kind: str, callback, **kw):
            t = roslibpy.Topic(ros, name, kind, reconnect_on_close=False, **kw)
            t.subscribe(callback)
            self._subscriptions.append(t)

        topic(s.tf_topic, TF_MESSAGE, functools.partial(self._on_tf, static=False))
        if s.tf_static_topic:
            topic(s.tf_static_topic, TF_MESSAGE, functools.partial(self._on_tf, static=True))
        if s.joint_states_topic:
            topic(s.joint_states_topic, JOINT_STATE, self._on_joints, throttle_rate=50)
        topic(s.camera_topic, COMPRESSED_IMAGE, self._on_image, queue_length=1)
        self._command = roslibpy.Topic(ros, s.command_topic, POSE_STAMPED, reconnect_on_close=False)
        self._command.advertise()

    def _read_status_messages(self, proto) -> None:
        # roslibpy has no handler for rosbridge "status" messages (it logs and drops them);
        # read them, so an error the robot reports reaches the user.
        handlers = getattr(proto, "_message_handlers", None)
        if isinstance(handlers, dict):
            handlers["status"] = self._on_status

    def _wait_first_messages(self) -> None:
        s = self.settings
        deadline = time.monotonic() + s.connection_timeout
        with self._cond:
            while True:
                self._raise_if_lost("waiting for the first messages")
                missing = []
                if self._tf.lookup(s.base_frame, s.tool_frame) is None:
                    frames = ", ".join(self._tf.frames()) or "none"
                    missing.append(f"no TF from {s.base_frame} to {s.tool_frame} on {s.tf_topic} (frames seen: {frames})")
                if self._frame is None:
                    missing.append(f"no camera frame on {s.camera_topic}")
                if s.joint_states_topic and self._joints is None:
                    missing.append(f"no joint states on {s.joint_states_topic}")
                if not missing:
                    return
                now = time.monotonic()
                if now >= deadline:
                    raise BackendError(
                        f"connected to rosbridge at {self.url}, but within {s.connection_timeout:g} s: " + "; ".join(missing)
                    )
                self._cond.wait(min(_POLL, deadline - now))

    def _calibrate(self) -> Calibration:
        with self._cond:
            first = self._frame
        try:
            image = self._decode(first, check_size=False)
        except BackendError as e:
            raise BackendError(f"calibration: {e}") from None
        return calibrate(image, self.settings, self.scenario)

    def _shutdown(self) -> None:
        """Unsubscribe, unadvertise and disconnect; never raises, never blocks for long."""
        atexit.unregister(self._exit_hook)
        ros, self._ros = self._ros, None
        if ros is None:
            return
        with self._cond:
            self._closing = True
        connected = self._lost is None and ros.is_connected
        if connected:
            for t in self._subscriptions:
                try:
                    t.unsubscribe()
                except Exception as e:  # noqa: BLE001 - best effort while shutting down
                    LOG.debug("pr2: unsubscribe %s: %s", t.name, e)
            if self._command is not None:
                try:
                    self._command.unadvertise()
                except Exception as e:  # noqa: BLE001
                    LOG.debug("pr2: unadvertise: %s", e)
        try:
            ros.factory.maxRetries = 0
            if connected:
                ros.close(timeout=2)
                # Wait (briefly) for the close handshake, so the hold command and the
                # unsubscribes are on the wire before the process may exit.
                deadline = time.monotonic() + 2.0
                with self._cond:
                    while not self._disconnected and time.monotonic() < deadline:
                        self._cond.wait(_POLL)
        except Exception as e:  # noqa: BLE001
            LOG.warning("pr2: closing the rosbridge connection: %s", e)
        self._subscriptions = []
        self._command = None

    # ---------------------------------------------------------------- callbacks (roslibpy's thread)

    def _on_close(self, _proto=None) -> None:
        with self._cond:
            self._disconnected = True
            if not self._closing and self._lost is None:
                self._lost = f"lost the connection to rosbridge at {self.url}"
                LOG.error("pr2: %s", self._lost)
            self._cond.notify_all()

    def _on_status(self, message) -> None:
        level = str(message.get("level", "error"))
        text = str(message.get("msg", ""))
        ident = str(message.get("id", ""))
        getattr(LOG, "error" if level == "error" else "warning" if level == "warning" else "info")(
            "pr2: rosbridge %s: %s (id %s)", level, text, ident or "-"
        )
        if level == "error":
            with self._cond:
                self._errors.append((time.monotonic(), ident, text))
                del self._errors[:-100]
                self._cond.notify_all()

    def _on_tf(self, message, static: bool) -> None:
        now = time.monotonic()
        with self._cond:
            if self._tf.update(message, now, static):
                self._tf_messages += 1
                self._cond.notify_all()

    def _on_joints(self, message) -> None:
        now = time.monotonic()
        names = message.get("name", []) if isinstance(message, dict) else []
        positions = message.get("position", []) if isinstance(message, dict) else []
        with self._cond:
            self._joints = (now, names, positions)
            self._joint_messages += 1
            self._cond.notify_all()

    def _on_image(self, message) -> None:
        now = time.monotonic()
        if not isinstance(message, dict) or "data" not in message:
            return
        stamp = stamp_seconds((message.get("header") or {}).get("stamp"))
        with self._cond:
            self._frames += 1
            self._frame = _Compressed(self._frames, str(message.get("format", "")), message["data"], now, stamp)
            self._cond.notify_all()

    # ---------------------------------------------------------------- moving

    def _check_open(self) -> None:
        if self._closed:
            raise BackendError("the pr2 backend is closed")
        with self._cond:
            self._raise_if_lost("")

    def _raise_if_lost(self, doing: str) -> None:
        if self._lost is not None:
            where = f" while {doing}" if doing else ""
            raise BackendError(f"{self._lost}{where}; the arm holds its last command (no reconnect)")

    def _reading(self, max_age: float | None = None) -> PlaneReading:
        """The measured pose on the plane; raises if missing or older than ``max_age``."""
        s = self.settings
        max_age = s.stale_pose_timeout if max_age is None else max_age
        with self._cond:
            found = self._tf.lookup(s.base_frame, s.tool_frame)
            frames = ", ".join(self._tf.frames()) or "none"
        if found is None:
            raise BackendError(f"no TF from {s.base_frame} to {s.tool_frame} (frames seen: {frames})")
        matrix, received = found
        age = time.monotonic() - received
        if age > max_age:
            with self._cond:
                last_error = self._errors[-1][2] if self._errors else ""
            raise BackendError(
                f"the robot stopped reporting its pose: the newest TF {s.base_frame} -> {s.tool_frame} is "
                f"{age:.2f} s old (stale after {max_age:g} s)"
                + (f"; the robot's last error: {last_error}" if last_error else "")
            )
        return self.mapping.read_matrix(matrix)

    def _check_workspace(self, pose: np.ndarray, what: str) -> None:
        x0, y0, x1, y1 = self.workspace
        x, y = float(pose[0]), float(pose[1])
        eps = 1e-9
        if not (x0 - eps <= x <= x1 + eps and y0 - eps <= y <= y1 + eps):
            raise BackendError(
                f"{what}: refused the target [{x:.4f}, {y:.4f}] outside the workspace "
                f"[{x0:g}, {y0:g}, {x1:g}, {y1:g}] m; nothing was sent"
            )

    def _check_step(self, pose: np.ndarray, lift: float, current: PlaneReading) -> None:
        s = self.settings
        distance, angle = pose_error(pose, current.pose)
        distance = math.hypot(distance, lift - current.lift)
        if distance > s.max_step[0] or angle > s.max_step[1]:
            raise BackendError(
                f"refused a move of {distance * 1e3:.1f} mm / {angle:.3f} rad from the measured pose "
                f"{current.pose.round(4).tolist()} (max_step {s.max_step[0] * 1e3:g} mm / {s.max_step[1]:g} rad); "
                "nothing was sent"
            )

    def _check_alive(self) -> None:
        s = self.settings
        if not s.joint_states_topic:
            return
        with self._cond:
            joints = self._joints
        age = math.inf if joints is None else time.monotonic() - joints[0]
        if age > s.stale_pose_timeout:
            raise BackendError(
                f"the robot stopped publishing joint states on {s.joint_states_topic} "
                f"({age:.2f} s since the last, stale after {s.stale_pose_timeout:g} s); nothing was sent"
            )

    def _publish(self, base_tool: np.ndarray) -> float:
        s = self.settings
        with self._cond:
            self._raise_if_lost("sending a command")
        if self._ros is None or not self._ros.is_connected:
            raise BackendError(f"not connected to rosbridge at {self.url}; nothing was sent")
        self._seq += 1
        sent = time.monotonic()
        self._command.publish(pose_stamped(base_tool, s.base_frame, time.time(), self._seq, s.ros_version))
        return sent

    def _move(self, pose: np.ndarray, lift: float) -> PlaneReading:
        """One checked move of the body to ``pose`` held ``lift`` m above the plane."""
        current = self._reading()
        self._check_step(pose, lift, current)
        self._check_alive()
        try:
            sent = self._publish(self.mapping.tool_matrix(pose, lift))
            reading = self._wait_reached(pose, lift, sent)
        except BackendError:
            raise
        except BaseException:  # KeyboardInterrupt, SystemExit: stop the arm, then let it through
            self._hold("interrupted")
            raise
        self._settled_at = time.monotonic()
        LOG.debug("pr2: reached %s (lift %.3f m) in %.2f s", reading.pose.round(4).tolist(), reading.lift,
                  self._settled_at - sent)
        return reading

    def _wait_reached(self, pose: np.ndarray, lift: float, sent: float) -> PlaneReading:
        s = self.settings
        deadline = sent + s.move_timeout
        judge_after = sent + s.settle_time
        last: PlaneReading | None = None
        last_received = None
        with self._cond:
            while True:
                self._raise_if_lost("moving")
                errors = [m for t, ident, m in self._errors if t >= sent and (not ident or s.command_topic in ident)]
                if errors:
                    break
                found = self._tf.lookup(s.base_frame, s.tool_frame)
                if found is not None and found[1] >= judge_after:
                    last = self.mapping.read_matrix(found[0])
                    last_received = found[1]
                    distance, angle = pose_error(last.pose, pose)
                    distance = math.hypot(distance, last.lift - lift)
                    if distance <= s.position_tolerance and angle <= s.angle_tolerance:
                        return last
                now = time.monotonic()
                if now >= deadline:
                    break
                self._cond.wait(min(_POLL, deadline - now))
        self._hold("move failed")
        if errors:
            raise BackendError(f"the robot refused the move to {pose.round(4).tolist()}: {errors[-1]}")
        if last is None:
            raise BackendError(
                f"no fresh TF {s.base_frame} -> {s.tool_frame} within move_timeout = {s.move_timeout:g} s "
                f"of commanding {pose.round(4).tolist()}: the robot stopped reporting its pose"
            )
        distance, angle = pose_error(last.pose, pose)
        raise BackendError(
            f"the arm did not reach {pose.round(4).tolist()} within move_timeout = {s.move_timeout:g} s: "
            f"measured {last.pose.round(4).tolist()} ({distance * 1e3:.1f} mm, {angle:.3f} rad off; "
            f"tolerance {s.position_tolerance * 1e3:g} mm, {s.angle_tolerance:g} rad) "
            f"{time.monotonic() - last_received:.2f} s ago; holding there"
        )

    def _hold(self, why: str) -> None:
        """Command the measured tool pose (if connected and known). Never raises."""
        s = self.settings
        try:
            if self._ros is None or self._lost is not None or not self._ros.is_connected:
                return
            with self._cond:
                found = self._tf.lookup(s.base_frame, s.tool_frame)
            if found is None:
                return
            self._publish(found[0])
            LOG.info("pr2: holding the measured pose (%s)", why)
        except Exception as e:  # noqa: BLE001 - holding is best effort, the caller raises anyway
            LOG.warning("pr2: could not send the hold command (%s): %s", why, e)

    def _call_reset_service(self, seed: int) -> None:
        import roslibpy
        from roslibpy.core import RosTimeoutError, ServiceException

        s = self.settings
        if self._ros is None or not self._ros.is_connected:
            raise BackendError(f"not connected to rosbridge at {self.url}")
        service = roslibpy.Service(self._ros, s.reset_service, "grc_sim/Reset", reconnect_on_close=False)
        try:
            service.call(roslibpy.ServiceRequest({"seed": int(seed)}), timeout=s.move_timeout)
        except RosTimeoutError:
            raise BackendError(f"reset: no answer from {s.reset_service} within {s.move_timeout:g} s") from None
        except ServiceException as e:
            raise BackendError(f"reset: {s.reset_service} failed: {e.args[0] if e.args else e}") from None

    # ---------------------------------------------------------------- frames

    def _stale_frame_reason(self, now: float) -> str:
        s = self.settings
        f = self._frame
        if f is None:
            return f"camera frames stopped: none received on {s.camera_topic}"
        if f.number <= self._returned and f.received > self._settled_at:
            return (
                f"camera frames stopped: no new frame on {s.camera_topic} for {now - f.received:.2f} s "
                f"(stale after {s.stale_frame_timeout:g} s)"
            )
        if f.received <= self._settled_at:
            return (
                f"camera frames stopped: no frame on {s.camera_topic} since the last move ended "
                f"{now - self._settled_at:.2f} s ago (stale after {s.stale_frame_timeout:g} s)"
            )
        return (
            f"camera frames stopped: the newest frame on {s.camera_topic} arrived {now - f.received:.2f} s ago "
            f"(stale after {s.stale_frame_timeout:g} s)"
        )

    def _decode(self, f: _Compressed, check_size: bool = True) -> np.ndarray:
        cached = self._decoded
        if cached is not None and cached[0] == f.number:
            return cached[1].copy()
        try:
            image = decode_image(f.data)
        except ValueError as e:
            raise BackendError(f"camera frame {f.number} ({f.format or 'unknown format'}) on "
                               f"{self.settings.camera_topic}: {e}") from None
        if check_size:
            w, h = self.calibration.image_size
            if image.shape[:2] != (h, w):
                raise BackendError(
                    f"camera frame {f.number} is {image.shape[1]} x {image.shape[0]} px, the calibration is for "
                    f"{w} x {h} px"
                )
        self._decoded = (f.number, image)
        return image.copy()
