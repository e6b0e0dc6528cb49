"""A simulated PR2: a rosbridge v2 server (JSON over WebSocket) in front of any ``Backend``.

It is not a PR2 and not rosbridge: it is a small stand-in that speaks the part of the
rosbridge v2 protocol a rosbridge client (roslibpy, hence ``grc.backends.pr2.backend``) uses, so
the PR2 backend can be exercised end to end without a robot or ROS. By default it serves
the sim backend of a scenario (``grc serve-sim SCENARIO --port 9090``); bound to
127.0.0.1 unless told otherwise.

What it pretends to be
----------------------
- It listens on ``command_topic`` (``geometry_msgs/PoseStamped`` of the tool frame, as a
  PR2 Cartesian controller does), turns each command back into the held body's plane pose
  with the same ``PlaneMapping`` the backend uses, and calls ``backend.move_to`` in a
  worker thread: one move at a time, the newest command waiting replaces older ones.
- It publishes ``/tf`` (``torso_lift_link -> tool frame``; ``base_link -> torso_lift_link``
  on ``/tf_static``, latched), ``/joint_states`` (the PR2 right arm's joint names, zeros,
  ``header.seq`` counting) and the camera (``backend.capture().image`` as PNG or JPEG in a
  ``sensor_msgs/CompressedImage``, base64 in JSON as rosbridge sends ``uint8[]``).
- A backend's move is one blocking call with no intermediate poses, so while it runs the
  simulated PR2 publishes nothing (as if TF and the camera were delayed), then the pose
  reached. A real PR2 reports its pose all along; the backend copes with both.
- Its camera images exactly the map (``camera.margin`` 0 unless the scenario sets one),
  which is what the backend's ``calibration: ideal`` takes a PR2's camera to see.
- Lifting: a command that holds the body more than ``PLANE_TOLERANCE`` above the plane
  lifts it off the foam (the backend is not called; TF follows the commands). A planar
  command while lifted lowers it: back where it was lifted, or at the scenario start,
  where the foam is taken as recovered and the backend is reset (``reset(seed)``). Other
  lowerings, tilts and pushes into the table are refused with an error ``status``.
- ``/grc_sim/reset`` (args ``{"seed": n}``) resets the backend while the body rests at the
  start: the simulated stand-in for a person restoring the test bed. It also clears a
  fault (a backend error), after which TF, joints and the camera resume.
- Like a real arm controller it refuses a planar command outside its workspace
  (``workspace`` of ``backend.pr2``, else the map) with an error ``status`` and does not
  move; one request's work is bounded (the sim backend refuses targets off its map).
  JSON that cannot be parsed, or is nested too deeply, gets an error ``status``.

The protocol half (operations served, statuses, JSON limits) is
``grc.backends.pr2.rosbridge.RosbridgeServer``; this module is the robot behind it.
"""

from __future__ import annotations

import asyncio
import base64
import concurrent.futures
import contextlib
import logging
import math
import time
from dataclasses import dataclass, replace
from typing import Any, Iterator

import numpy as np

from grc.backends.pr2.mapping import PlaneMapping, pose_error
from grc.backends.pr2.rosbridge import Client, Refused, RosbridgeServer
from grc.backends.pr2.messages import COMPRESSED_IMAGE, JOINT_STATE, POSE_STAMPED, TF_MESSAGE, header, pose_matrix
from grc.backends.pr2.settings import PR2Settings
from grc.backends.pr2.tf import invert, matrix_to_quat, transform
from grc.core.errors import BackendError, GrcError

LOG = logging.getLogger(__name__)

TORSO_FRAME = "torso_lift_link"
TORSO_IN_BASE = (-0.05, 0.0, 0.79)  # m: base_link -> torso_lift_link, the torso half-way up
JOINT_NAMES = (
    "torso_lift_joint", "r_shoulder_pan_joint", "r_shoulder_lift_joint", "r_upper_arm_roll_joint",
    "r_elbow_flex_joint", "r_forearm_roll_joint", "r_wrist_flex_joint", "r_wrist_roll_joint", "r_gripper_joint",
)
RESET_SERVICE = "/grc_sim/reset"
PLANE_TOLERANCE = 0.002  # m: a tool pose within this of the plane holds the body on it
TILT_TOLERANCE = 0.05  # rad: the body must be held flat to within this


@dataclass
class _Job:
    kind: str  # "planar", "lifted" or "reset"
    pose: np.ndarray | None = None  # planar: the body's plane pose
    matrix: np.ndarray | None = None  # lifted: T_base_tool
    seed: int | None = None  # reset
    ident: str = ""  # id of the publish / call_service that asked for it
    client: Any = None


class SimPR2(RosbridgeServer):
    """The simulated PR2 (module docstring) around ``backend``.

    ``settings`` give the topic names, frames and the plane <-> gripper mapping (use the
    scenario's ``backend.pr2``, as the client does). ``start``: the scenario's start pose,
    where a lifted body may be lowered. ``seed``: the backend is reset with it now (unless
    ``reset=False``) and when the body is lowered at the start. Rates in Hz.

    Attributes for tests: ``port`` (once started), ``received`` (every client message, as
    parsed), ``commands`` (plane poses commanded on the plane), ``camera_enabled`` and
    ``tf_enabled`` (set False to make frames or TF stop), ``kill()`` (drop every connection
    at once, like a crashed robot).
    """

    def __init__(self, backend, settings: PR2Settings | None = None, *, start=None, seed: int = 0,
                 frame_rate: float = 10.0, tf_rate: float = 30.0, joint_rate: float = 10.0,
                 image_format: str = "png", jpeg_quality: int = 90, reset: bool = True, owns_backend: bool = False):
        for name, rate in (("frame_rate", frame_rate), ("tf_rate", tf_rate), ("joint_rate", joint_rate)):
            if not 0 < rate <= 200:
                raise BackendError(f"simulated PR2: {name} must be in (0, 200] Hz, got {rate}")
        if image_format not in ("png", "jpeg"):
            raise BackendError(f"simulated PR2: image_format must be 'png' or 'jpeg', got {image_format!r}")
        super().__init__()
        self.backend = backend
        self.settings = settings or PR2Settings()
        self.mapping = PlaneMapping(self.settings)
        self.seed = int(seed)
        self.frame_rate, self.tf_rate, self.joint_rate = float(frame_rate), float(tf_rate), float(joint_rate)
        self.image_format, self.jpeg_quality = image_format, int(jpeg_quality)
        self.owns_backend = owns_backend
        self.commands: list[np.ndarray] = []
        self.camera_enabled = True
        self.tf_enabled = True
        s = self.settings
        self.base_frame = s.base_frame.lstrip("/")
        self.tool_frame = s.tool_frame.lstrip("/")
        self._base_torso = transform(TORSO_IN_BASE, (0.0, 0.0, 0.0, 1.0))
        self._torso_base = invert(self._base_torso)
        # Topics the robot offers (publishes) and listens to, with their types.
        self._offers = {s.tf_topic: TF_MESSAGE, s.camera_topic: COMPRESSED_IMAGE}
        if s.tf_static_topic:
            self._offers[s.tf_static_topic] = TF_MESSAGE
        if s.joint_states_topic:
            self._offers[s.joint_states_topic] = JOINT_STATE
        self._listens = {s.command_topic: POSE_STAMPED}
        if s.tf_static_topic:
            self._latched[s.tf_static_topic] = self._static_tf
        self._services = (*self._services, RESET_SERVICE)
        self.workspace = _workspace(s, backend)
        frame = backend.reset(self.seed) if reset else backend.capture()
        self._pose = np.asarray(frame.pose, dtype=float).copy()
        self.start_pose = np.asarray(start if start is not None else self._pose, dtype=float)
        self._lifted: np.ndarray | None = None  # T_base_tool while lifted
        self._lift_origin: np.ndarray | None = None  # plane pose where the body was lifted off
        self._busy = False
        self._pending: _Job | None = None
        self._fault: str | None = None
        self._seq = 0
        self._frame_seq = 0  # touched only by the worker thread
        self._worker = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="simpr2-backend")
        self._finished = False

    # ---------------------------------------------------------------- running

    def _finish(self) -> None:
        if self._finished:
            return
        self._finished = True
        self._worker.shutdown(wait=False, cancel_futures=True)
        if self.owns_backend:
            with contextlib.suppress(Exception):
                self.backend.close()

    # ---------------------------------------------------------------- the robot

    def _robot_tasks(self) -> list:
        return [self._controller(), self._tf_loop(), self._joint_loop(), self._camera_loop()]

    def _on_robot_topic(self, client: Client, topic: str, msg: dict, ident: str) -> None:
        self._command(client, msg, ident)

    async def _robot_service(self, client: Client, service: str, args: Any, ident: str) -> bool:
        if service != RESET_SERVICE:
            return False
        seed = self.seed
        if isinstance(args, dict) and "seed" in args:
            seed = args["seed"]
        elif isinstance(args, list) and args:
            seed = args[0]
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            await self._respond(client, service, ident, False, f"seed must be an integer >= 0, got {seed!r}")
        else:
            self._enqueue(_Job("reset", seed=seed, ident=ident, client=client))
        return True

    def _command(self, client: Client, msg: dict, ident: str) -> None:
        if self._fault is not None:
            raise Refused(f"the simulated PR2 stopped after a fault: {self._fault}")
        frame_id = str((msg.get("header") or {}).get("frame_id", "")).lstrip("/")
        if frame_id != self.base_frame:
            raise Refused(f"command: the pose must be in {self.base_frame}, got frame {frame_id!r}")
        try:
            matrix = pose_matrix(msg.get("pose"))
        except ValueError as e:
            raise Refused(f"command: {e}") from None
        reading = self.mapping.read_matrix(matrix)
        if self.workspace is not None:
            x0, y0, x1, y1 = self.workspace
            x, y = float(reading.pose[0]), float(reading.pose[1])
            if not (x0 <= x <= x1 and y0 <= y <= y1):  # also NaN
                # What a real arm controller does with an unreachable target: refuse, stay.
                raise Refused(f"command: ({x:.4g}, {y:.4g}) m on the plane is outside the workspace "
                               f"[{x0:g}, {y0:g}, {x1:g}, {y1:g}] m; not moving")
        if reading.tilt > TILT_TOLERANCE:
            raise Refused(f"command: the simulated PR2 holds the body flat; this pose tilts it by "
                           f"{math.degrees(reading.tilt):.1f} degrees")
        if reading.lift < -PLANE_TOLERANCE:
            raise Refused(f"command: this pose pushes the body {-reading.lift * 1e3:.1f} mm into the table")
        if reading.lift > PLANE_TOLERANCE:
            self._enqueue(_Job("lifted", matrix=matrix, ident=ident, client=client))
        else:
            self.commands.append(reading.pose.copy())
            self._enqueue(_Job("planar", pose=reading.pose, ident=ident, client=client))

    def _enqueue(self, job: _Job) -> None:
        """Hand a job to the controller; called on the loop. Stops TF at once (busy)."""
        if self._pending is not None and self._pending.kind == "reset":
            # a reset request is answered, never dropped
            asyncio.ensure_future(self._respond(self._pending.client, RESET_SERVICE, self._pending.ident, False,
                                                "superseded by a newer request"))
        self._pending = job
        self._busy = True
        self._wake.set()

    async def _controller(self) -> None:
        loop = asyncio.get_running_loop()
        while not self._stop.is_set():
            await self._wake.wait()
            self._wake.clear()
            while self._pending is not None:
                job, self._pending = self._pending, None
                try:
                    await self._run(job, loop)
                except Refused as e:
                    if job.kind == "reset":
                        await self._respond(job.client, RESET_SERVICE, job.ident, False, str(e))
                    else:
                        await self._status(job.client, "error", str(e), job.ident)
                    continue
                except GrcError as e:
                    self._fault = str(e)
                    await self._status(None, "error", f"the simulated backend failed: {e}", job.ident)
                    if job.kind == "reset":
                        await self._respond(job.client, RESET_SERVICE, job.ident, False, str(e))
                    continue
                finally:
                    if self._pending is None:
                        self._busy = False
                await self._publish_state()
                if job.kind == "reset":
                    await self._respond(job.client, RESET_SERVICE, job.ident, True,
                                        {"success": True, "message": f"test bed reset with seed {job.seed}"})

    async def _run(self, job: _Job, loop) -> None:
        s = self.settings
        if job.kind == "lifted":
            if self._lifted is None:
                self._lift_origin = self._pose.copy()
            self._lifted = job.matrix
            return
        if job.kind == "reset":
            if self._lifted is not None:
                raise Refused("reset: lower the body at the start first")
            d, a = pose_error(self._pose, self.start_pose)
            if d > s.position_tolerance or a > s.angle_tolerance:
                raise Refused(f"reset: the body must rest at the start {self.start_pose.tolist()} "
                               f"(it is {d * 1e3:.1f} mm, {a:.3f} rad away)")
            frame = await loop.run_in_executor(self._worker, self.backend.reset, job.seed)
            self.seed = int(job.seed)
            self._pose = np.asarray(frame.pose, dtype=float).copy()
            self._fault = None  # the test bed is restored: TF, joints and the camera resume
            return
        if self._lifted is not None:  # lowering
            origin = self._lift_origin if self._lift_origin is not None else self._pose
            d0, a0 = pose_error(job.pose, origin)
            d1, a1 = pose_error(job.pose, self.start_pose)
            if d0 <= s.position_tolerance and a0 <= s.angle_tolerance:
                self._lifted = None  # put back where it was; the foam is as it was
            elif d1 <= s.position_tolerance and a1 <= s.angle_tolerance:
                frame = await loop.run_in_executor(self._worker, self.backend.reset, self.seed)
                self._pose = np.asarray(frame.pose, dtype=float).copy()
                self._lifted = None
            else:
                raise Refused(
                    f"command: the simulated PR2 lowers a lifted body only where it was lifted "
                    f"{np.round(origin, 4).tolist()} or at the start {self.start_pose.tolist()}, "
                    f"not at {np.round(job.pose, 4).tolist()}"
                )
            return
        reached = await loop.run_in_executor(self._worker, self.backend.move_to, job.pose)
        self._pose = np.asarray(reached, dtype=float).copy()

    # ---------------------------------------------------------------- what it publishes

    def _tool_matrix(self) -> np.ndarray:
        return self._lifted if self._lifted is not None else self.mapping.tool_matrix(self._pose)

    def _stamped(self, parent: str, child: str, matrix: np.ndarray) -> dict:
        self._seq += 1
        q = matrix_to_quat(matrix[:3, :3])
        p = matrix[:3, 3]
        return {
            "header": header(parent, time.time(), self._seq),
            "child_frame_id": child,
            "transform": {
                "translation": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])},
                "rotation": {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])},
            },
        }

    def _static_tf(self) -> dict:
        return {"transforms": [self._stamped(self.base_frame, TORSO_FRAME, self._base_torso)]}

    def _tf(self) -> dict:
        return {"transforms": [self._stamped(TORSO_FRAME, self.tool_frame, self._torso_base @ self._tool_matrix())]}

    def _joint_state(self) -> dict:
        self._seq += 1
        n = len(JOINT_NAMES)
        return {"header": header("", time.time(), self._seq), "name": list(JOINT_NAMES),
                "position": [0.0] * n, "velocity": [0.0] * n, "effort": [0.0] * n}

    def _live(self) -> bool:
        return not self._busy and self._fault is None

    async def _publish_state(self) -> None:
        if self._live() and self.tf_enabled:
            await self._publish(self.settings.tf_topic, self._tf())
            if self.settings.joint_states_topic:
                await self._publish(self.settings.joint_states_topic, self._joint_state())

    async def _every(self, rate: float, action) -> None:
        period = 1.0 / rate
        next_at = time.monotonic()
        while not self._stop.is_set():
            next_at = max(next_at + period, time.monotonic())
            await asyncio.sleep(next_at - time.monotonic())
            await action()

    async def _tf_loop(self) -> None:
        async def tick():
            if self._live() and self.tf_enabled:
                await self._publish(self.settings.tf_topic, self._tf())

        await self._every(self.tf_rate, tick)

    async def _joint_loop(self) -> None:
        topic = self.settings.joint_states_topic

        async def tick():
            if topic and self._live() and self.tf_enabled:
                await self._publish(topic, self._joint_state())

        await self._every(self.joint_rate, tick)

    async def _camera_loop(self) -> None:
        loop = asyncio.get_running_loop()
        topic = self.settings.camera_topic

        async def tick():
            if not (self.camera_enabled and self._live() and self._subscribed(topic)):
                return
            try:
                msg = await loop.run_in_executor(self._worker, self._encoded_frame)
            except GrcError as e:
                self._fault = str(e)
                await self._status(None, "error", f"the simulated camera failed: {e}")
                return
            if self._live() and self.camera_enabled:  # a move that began meanwhile makes it stale
                await self._publish(topic, msg)

        await self._every(self.frame_rate, tick)

    def _encoded_frame(self) -> dict:
        """Capture and encode one frame (worker thread: never concurrent with a move)."""
        import cv2

        image = self.backend.capture().image
        if self.image_format == "png":
            ok, data = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
        else:
            ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:
            raise BackendError(f"cannot encode a {image.shape} frame as {self.image_format}")
        self._frame_seq += 1
        return {"header": header("grc_camera", time.time(), self._frame_seq), "format": self.image_format,
                "data": base64.b64encode(data.tobytes()).decode("ascii")}


# -------------------------------------------------------------------- entry points


def _workspace(settings: PR2Settings, backend) -> tuple[float, float, float, float] | None:
    """``[x0, y0, x1, y1]`` (plane m) the simulated arm reaches: ``settings.workspace``, or
    the backend's map (as the PR2 backend assumes), or None for an unknown backend."""
    if settings.workspace is not None:
        return tuple(float(v) for v in settings.workspace)
    world = getattr(getattr(backend, "scenario", None), "real", None)
    if world is None:
        return None
    return (0.0, 0.0, float(world.width), float(world.height))


def _make(scenario, backend, settings, start, seed, options) -> SimPR2:
    owns = backend is None
    if scenario is not None:
        settings = settings or scenario.backend.of("pr2")
        start = scenario.start if start is None else start
        seed = scenario.seed if seed is None else seed
        if backend is None:
            from grc.backends import make_backend

            if scenario.camera.margin is None:
                # Its camera images exactly the map, as calibration 'ideal' takes a
                # PR2's camera to (the sim's own default sees 20 mm past it).
                scenario = replace(scenario, camera=replace(scenario.camera, margin=0.0))
            backend = make_backend("sim", scenario)
    if backend is None:
        raise BackendError("simulated PR2: give a scenario or a backend")
    try:
        return SimPR2(backend, settings, start=start, seed=0 if seed is None else seed, owns_backend=owns, **options)
    except BaseException:
        if owns:
            backend.close()
        raise


def serve(scenario, host: str = "127.0.0.1", port: int = 9090, backend=None, *, seed: int | None = None,
          ready=None, **options) -> None:
    """Serve a simulated PR2 for ``scenario`` (its sim backend unless ``backend`` is given)
    until interrupted (Ctrl-C, after which it returns). ``ready(port)`` is called once listening; ``options`` go to
    ``SimPR2`` (``frame_rate``, ``tf_rate``, ``joint_rate``, ``image_format``...)."""
    server = _make(scenario, backend, None, None, seed, options)
    try:
        server.serve_forever(host, port, ready)
    except KeyboardInterrupt:
        LOG.info("simulated PR2 interrupted")


@contextlib.contextmanager
def running_server(scenario=None, *, backend=None, settings: PR2Settings | None = None, start=None,
                   seed: int | None = None, host: str = "127.0.0.1", port: int = 0, **options) -> Iterator[SimPR2]:
    """A simulated PR2 serving in a background thread for the ``with`` block.

    Yields the running ``SimPR2``; its ``port`` is the bound port (``port=0`` picks a free
    one). Give a ``scenario`` (its sim backend, ``backend.pr2`` settings, start and seed)
    and/or a ``backend`` with ``settings`` and ``start``.
    """
    server = _make(scenario, backend, settings, start, seed, options)
    try:
        server.start(host, port)
        yield server
    finally:
        server.stop()
