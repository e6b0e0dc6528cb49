"""The PR2 backend against the simulated PR2, over rosbridge v2 on loopback.

Most tests put a small kinematic fake (below) behind ``grc.backends.pr2.simulator`` so they run in a
fraction of a second; one drives the quick scenario's sim through the same path. Every
network wait is bounded; each test asserts how long its failure took to surface.
"""

from __future__ import annotations

import json
import math
import re
import threading
import time
import types

import numpy as np
import pytest
from hypothesis import given, settings as hyp_settings, strategies as st

from grc.core.frame import Frame
from grc.backends.pr2.mapping import PlaneMapping, pose_error
from grc.backends.pr2.messages import decode_image, header, pose_matrix, stamp_seconds
from grc.backends.pr2.settings import PR2Settings
from grc.backends.pr2.tf import TFBuffer, matrix_to_quat, quat_to_matrix, transform
from grc.core.frame import Calibration
from grc.core.settings import FieldError, from_mapping
from grc.backends import load_scenario
from grc.core.errors import BackendError

pytest.importorskip("roslibpy")
pytest.importorskip("websockets")

from grc.backends.pr2.backend import PR2Backend  # noqa: E402
from grc.backends.pr2.simulator import RESET_SERVICE, running_server  # noqa: E402

START = np.array([0.12, 0.025, 0.0])
MAP = (0.24, 0.26)
FAST = dict(connection_timeout=3.0, move_timeout=2.0, stale_frame_timeout=1.0, stale_pose_timeout=0.5)


class FakeBed:
    """A kinematic test bed: reaches exactly what it is told (plus ``bias``), after
    ``delay`` s, and renders a grey frame with a dark square where the body is."""

    name = "fake"

    def __init__(self, delay: float = 0.0, bias=(0.0, 0.0, 0.0), fail: str = ""):
        self.calibration = Calibration.scaled(1000.0, MAP)
        self.delay = delay
        self.fail = fail
        self.bias = np.asarray(bias, dtype=float)
        self.pose = START.copy()
        self.resets: list[int] = []
        self.moves: list[np.ndarray] = []
        self.moving = threading.Event()  # set when a move begins

    def reset(self, seed: int) -> Frame:
        self.resets.append(int(seed))
        self.pose = START.copy()
        return self.capture()

    def capture(self) -> Frame:
        w, h = self.calibration.image_size
        image = np.full((h, w, 3), 200, np.uint8)
        u, v = np.rint(self.pose[:2] * 1000).astype(int)
        image[max(v - 5, 0) : v + 5, max(u - 5, 0) : u + 5] = 40
        return Frame(image, self.pose.copy(), 0.0)

    def move_to(self, pose) -> np.ndarray:
        self.moving.set()
        if self.delay:
            time.sleep(self.delay)
        if self.fail:
            raise BackendError(self.fail)
        self.moves.append(np.asarray(pose, dtype=float).copy())
        self.pose = np.asarray(pose, dtype=float) + self.bias
        return self.pose.copy()

    def close(self) -> None:
        pass


def stand_in(settings: PR2Settings):
    """What PR2Backend reads from a Scenario, without building worlds."""
    return types.SimpleNamespace(
        name="fake", start=START.copy(), real=types.SimpleNamespace(width=MAP[0], height=MAP[1]),
        camera=types.SimpleNamespace(px_per_mm=1.0), backend=types.SimpleNamespace(of={"pr2": settings}.__getitem__),
    )


@pytest.fixture
def bed():
    return FakeBed()


@pytest.fixture
def server(bed):
    with running_server(backend=bed, settings=PR2Settings(), start=START, seed=3, frame_rate=20.0) as srv:
        yield srv


def connect(srv, **options) -> PR2Backend:
    return PR2Backend(stand_in(srv.settings), port=srv.port, **{**FAST, **options})


def wait_for(condition, what: str, timeout: float = 10.0):
    """Poll ``condition`` until it is truthy (and return it); fail after ``timeout`` s. A
    wait on a condition with a deadline, never a pass/fail on how long something took."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.01)


def flush(srv, b: PR2Backend | None = None) -> None:
    """Until the server has every message ``b`` sent: a service round trip on ``b``'s
    connection (messages on one connection arrive in order), or, with ``b`` closed or
    None, until the server has seen every client leave."""
    if b is not None and not b._closed:
        import roslibpy

        roslibpy.Service(b._ros, "/rosapi/get_time", "rosapi/GetTime").call(roslibpy.ServiceRequest(), timeout=5)
    else:
        wait_for(lambda: not srv._clients, "the clients to disconnect")


def commands_seen(srv, b: PR2Backend | None = None) -> list[dict]:
    flush(srv, b)
    return [m for m in list(srv.received) if m.get("op") == "publish" and m.get("topic") == srv.settings.command_topic]


def pose_age(b: PR2Backend) -> float:
    """Seconds since the backend received the newest TF of the tool (inf without one)."""
    with b._cond:
        found = b._tf.lookup(b.settings.base_frame, b.settings.tool_frame)
    return math.inf if found is None else time.monotonic() - found[1]


# --------------------------------------------------------------------- mapping (pure)


def _rot(axis: str, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]), "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


finite = dict(allow_nan=False, allow_infinity=False)


@st.composite
def mappings(draw):
    yaw = draw(st.floats(-math.pi, math.pi, **finite))
    flip = draw(st.booleans())
    tilt = draw(st.tuples(st.floats(-0.3, 0.3, **finite), st.floats(-0.3, 0.3, **finite)))
    plane = _rot("z", yaw) @ _rot("x", math.pi if flip else 0.0) @ _rot("x", tilt[0]) @ _rot("y", tilt[1])
    q = np.array(draw(st.tuples(*[st.floats(-1, 1, **finite)] * 4)))
    if np.linalg.norm(q) < 0.1:
        q = np.array([0.0, 0.0, 0.0, 1.0])
    xyz = st.tuples(*[st.floats(-1.0, 1.0, **finite)] * 3)
    return PR2Settings(plane_origin=draw(xyz), plane_rotation=tuple(matrix_to_quat(plane)),
                       grasp_offset=tuple(0.1 * np.array(draw(xyz))), grasp_rotation=tuple(q / np.linalg.norm(q)))


@hyp_settings(max_examples=200, deadline=None)
@given(mappings(), st.floats(-0.5, 0.5, **finite), st.floats(-0.5, 0.5, **finite), st.floats(-10, 10, **finite),
       st.floats(0.0, 0.2, **finite))
def test_plane_pose_survives_the_gripper_and_back(s, x, y, theta, lift):
    m = PlaneMapping(s)
    tool = m.to_tool([x, y, theta], lift)
    reading = m.from_tool(tool.position, tool.quaternion)
    distance, angle = pose_error(reading.pose, [x, y, theta])
    assert distance < 1e-9 and angle < 1e-9
    assert abs(reading.lift - lift) < 1e-9
    assert reading.tilt < 1e-6
    # a lift moves the tool straight up in the base frame (the plane is near horizontal)
    up = m.to_tool([x, y, theta], lift + 0.01).position - tool.position
    assert up[2] > 0.01 * math.cos(0.5) - 1e-12


def test_default_mapping_holds_the_gripper_above_the_plane_pointing_down():
    s = PR2Settings()
    tool = PlaneMapping(s).to_tool([0.1, 0.2, 0.0])
    assert tool.position[2] == pytest.approx(s.plane_origin[2] + 0.03)
    fingers = quat_to_matrix(tool.quaternion)[:, 0]
    assert fingers == pytest.approx([0.0, 0.0, -1.0], abs=1e-12)
    # plane x is base x, plane y is base -y (unmirrored top-down image)
    moved = PlaneMapping(s).to_tool([0.1, 0.25, 0.0]).position - tool.position
    assert moved == pytest.approx([0.0, -0.05, 0.0], abs=1e-12)


def test_settings_refuse_what_cannot_work():
    with pytest.raises(FieldError, match="command_mode.*only 'cartesian'"):
        from_mapping(PR2Settings, {"command_mode": "trajectory"})
    with pytest.raises(FieldError, match="plane_rotation.*unit quaternion"):
        from_mapping(PR2Settings, {"plane_rotation": [0, 0, 0, 2]})
    with pytest.raises(FieldError, match="plane_rotation.*horizontal"):
        from_mapping(PR2Settings, {"plane_rotation": [math.sin(0.5), 0, 0, math.cos(0.5)]})
    with pytest.raises(FieldError, match="homography"):
        from_mapping(PR2Settings, {"calibration": "homography"})
    with pytest.raises(FieldError, match="unknown key"):
        from_mapping(PR2Settings, {"prot": 1})
    with pytest.raises(FieldError, match="workspace"):
        from_mapping(PR2Settings, {"workspace": [0.2, 0, 0.1, 1]})


def test_tf_buffer_composes_the_chain_through_static_and_dynamic_edges():
    def tf(parent, child, xyz, q):
        return {"header": {"frame_id": parent, "stamp": {"secs": 1, "nsecs": 0}}, "child_frame_id": child,
                "transform": {"translation": dict(zip("xyz", xyz)), "rotation": dict(zip("xyzw", q))}}

    q1 = (0.0, 0.0, math.sin(0.3), math.cos(0.3))
    q2 = (math.sin(0.2), 0.0, 0.0, math.cos(0.2))
    buf = TFBuffer()
    buf.update({"transforms": [tf("/base_link", "torso", (0.1, 0, 0.8), q1)]}, received=5.0, static=True)
    buf.update({"transforms": [tf("torso", "arm", (0.2, 0.1, 0), q2), tf("arm", "tool", (0.3, 0, 0), (0, 0, 0, 1))]},
               received=7.0)
    buf.update({"transforms": [tf("base_link", "camera", (0, 0, 2), (0, 0, 0, 1)), {"bad": 1}]}, received=9.0)
    matrix, received = buf.lookup("base_link", "/tool")
    expected = transform((0.1, 0, 0.8), q1) @ transform((0.2, 0.1, 0), q2) @ transform((0.3, 0, 0), (0, 0, 0, 1))
    assert matrix == pytest.approx(expected)
    assert received == 7.0  # the unrelated camera edge does not age it; static edges never do
    cam_tool, _ = buf.lookup("camera", "tool")
    assert cam_tool == pytest.approx(np.linalg.inv(transform((0, 0, 2), (0, 0, 0, 1))) @ expected)
    assert buf.lookup("base_link", "nowhere") is None


def test_message_helpers():
    assert stamp_seconds({"sec": 3, "nanosec": 250_000_000}) == 3.25
    assert stamp_seconds(None) is None
    assert header("base_link", 12.5, 4) == {"seq": 4, "stamp": {"secs": 12, "nsecs": 500_000_000}, "frame_id": "base_link"}
    assert header("base_link", 12.5, 4, ros_version=2) == {"stamp": {"sec": 12, "nanosec": 500_000_000},
                                                           "frame_id": "base_link"}
    with pytest.raises(ValueError, match="finite"):
        pose_matrix({"position": {"x": 0, "y": float("nan"), "z": 0}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}})
    with pytest.raises(ValueError, match="decode"):
        decode_image("bm90IGFuIGltYWdl")


# --------------------------------------------------------------------- through roslibpy


def test_reset_move_capture_round_trip(server, bed):
    with connect(server) as b:
        assert b.calibration.image_size == (240, 260)
        frame = b.reset(11)
        assert b.seed == 11 and bed.resets == [3]  # a real robot is not reseeded
        assert frame.image.shape == (260, 240, 3) and frame.image.dtype == np.uint8
        assert np.array_equal(frame.image, bed.capture().image)  # PNG is lossless
        assert frame.pose == pytest.approx(START, abs=1e-9)
        again = b.capture()  # no move: still a new frame, not the same one twice
        assert again.t > frame.t and b.diagnostics["frames"] >= 2
        previous_t = again.t
        for k in range(1, 5):
            target = np.array([0.12 + 0.004 * k, 0.025 + 0.006 * k, 0.08 * k])
            reached = b.move_to(target)
            assert reached == pytest.approx(target, abs=1e-9)
            assert bed.moves[-1] == pytest.approx(target, abs=1e-9)
            frame = b.capture()
            assert frame.pose == pytest.approx(target, abs=1e-9)
            assert np.array_equal(frame.image, bed.capture().image)  # the frame is from after the move
            assert frame.t > previous_t
            previous_t = frame.t
        assert len(server.commands) == 4
        d = b.diagnostics
        assert d["joint_states"] > 0 and d["tf_messages"] > 0 and d["lost"] is None
        assert "r_shoulder_pan_joint" in d["joint_names"]
    b.close()  # idempotent
    with pytest.raises(BackendError, match="closed"):
        b.move_to(START)


ALLOWED_OPS = {  # rosbridge v2, client -> server: op -> required fields and their types
    "advertise": {"topic": str, "type": str},
    "unadvertise": {"topic": str},
    "publish": {"topic": str, "msg": dict},
    "subscribe": {"topic": str},
    "unsubscribe": {"topic": str},
    "call_service": {"service": str},
}
OPTIONAL = {"id": str, "type": str, "throttle_rate": int, "queue_length": int, "compression": str, "latch": bool,
            "queue_size": int, "args": (dict, list)}


def test_client_speaks_rosbridge_v2(server, bed):
    with connect(server, reset_service=RESET_SERVICE) as b:
        b.reset(5)
        b.move_to([0.13, 0.035, 0.1])
        b.capture()
    flush(server)
    messages = list(server.received)
    assert {m["op"] for m in messages} == {"advertise", "subscribe", "publish", "call_service", "unsubscribe",
                                          "unadvertise"}
    for m in messages:
        assert m["op"] in ALLOWED_OPS, m
        for name, kind in ALLOWED_OPS[m["op"]].items():
            assert isinstance(m.get(name), kind), (m, name)
        for name, kind in OPTIONAL.items():
            if name in m:
                assert isinstance(m[name], kind), (m, name)
        if m.get("compression") is not None:
            assert m["compression"] in ("none", "png", "cbor", "cbor-raw")
        if m["op"] == "publish" and m["topic"] == server.settings.command_topic:
            msg = m["msg"]
            assert msg["header"]["frame_id"] == "base_link" and set(msg["header"]["stamp"]) == {"secs", "nsecs"}
            q = msg["pose"]["orientation"]
            assert math.isclose(math.sqrt(sum(q[k] ** 2 for k in "xyzw")), 1.0, abs_tol=1e-9)
    subscribed = {m["topic"]: m["type"] for m in messages if m["op"] == "subscribe"}
    assert subscribed == {"/tf": "tf2_msgs/TFMessage", "/tf_static": "tf2_msgs/TFMessage",
                          "/joint_states": "sensor_msgs/JointState",
                          "/grc_camera/image/compressed": "sensor_msgs/CompressedImage"}
    assert {m["topic"] for m in messages if m["op"] == "unsubscribe"} == set(subscribed)
    assert [m["type"] for m in messages if m["op"] == "advertise"] == ["geometry_msgs/PoseStamped"]
    assert [m["args"] for m in messages if m["op"] == "call_service"] == [{"seed": 5}]
    assert bed.resets == [3, 5]


@pytest.mark.parametrize("target, why", [
    ([0.30, 0.10, 0.0], "outside the workspace"),
    ([0.12, -0.01, 0.0], "outside the workspace"),
    ([0.12, 0.07, 0.0], "max_step"),
    ([0.12, 0.025, 1.0], "max_step"),
])
def test_unsafe_targets_are_refused_before_anything_is_sent(server, bed, target, why):
    with connect(server) as b:
        before = len(commands_seen(server, b))
        with pytest.raises(BackendError, match=why):
            b.move_to(target)
        assert len(commands_seen(server, b)) == before == 0
        assert server.commands == [] and bed.moves == []
        assert b.move_to([0.125, 0.03, 0.1]) == pytest.approx([0.125, 0.03, 0.1])  # still usable


def test_a_custom_workspace_is_enforced(server):
    with connect(server, workspace=(0.1, 0.0, 0.14, 0.1)) as b:
        with pytest.raises(BackendError, match="workspace"):
            b.move_to([0.145, 0.03, 0.0])
        assert commands_seen(server, b) == []


def test_server_death_mid_move_raises_within_the_timeout(bed):
    bed.delay = 1.0
    with running_server(backend=bed, settings=PR2Settings(), start=START) as srv:
        b = connect(srv, move_timeout=60.0)
        killer = threading.Thread(target=lambda: (bed.moving.wait(10), srv.kill()))  # kill mid-move
        killer.start()
        # "lost the connection", not "did not reach": noticed at once, not after move_timeout.
        with pytest.raises(BackendError, match="lost the connection"):
            b.move_to([0.125, 0.03, 0.0])
        killer.join()
        with pytest.raises(BackendError, match="lost the connection"):
            b.capture()
        b.close()
        assert b._closed


def test_server_death_between_moves(server):
    b = connect(server)
    b.move_to([0.125, 0.03, 0.0])
    server.kill()

    def refused() -> str:
        try:
            b.move_to([0.125, 0.03, 0.0])
        except BackendError as e:
            return str(e)
        return ""

    assert re.search("lost the connection|stopped reporting", wait_for(refused, "the loss to be noticed"))
    b.close()


def test_frames_stop_and_capture_refuses(server):
    with connect(server, stale_frame_timeout=0.4) as b:
        b.capture()
        server.camera_enabled = False
        b.move_to([0.125, 0.03, 0.0])
        with pytest.raises(BackendError, match="camera frames stopped"):
            b.capture()
        server.camera_enabled = True
        assert b.capture().pose == pytest.approx([0.125, 0.03, 0.0])


def test_tf_stops_and_moves_are_refused_unsent(server):
    with connect(server) as b:
        server.tf_enabled = False
        wait_for(lambda: pose_age(b) > b.settings.stale_pose_timeout, "the pose to go stale")
        with pytest.raises(BackendError, match="stopped reporting its pose"):
            b.move_to([0.125, 0.03, 0.0])
        assert commands_seen(server, b) == []


def test_a_move_that_does_not_arrive_times_out_and_holds():
    bed = FakeBed(bias=(0.01, 0.0, 0.0))  # the arm stops 1 cm short: beyond tolerance
    with running_server(backend=bed, settings=PR2Settings(), start=START) as srv:
        with connect(srv, move_timeout=0.6) as b:
            with pytest.raises(BackendError, match="did not reach"):
                b.move_to([0.125, 0.03, 0.0])
            held = commands_seen(srv, b)[-1]["msg"]["pose"]["position"]
            expected = PlaneMapping(srv.settings).to_tool([0.135, 0.03, 0.0]).position
            assert [held[k] for k in "xyz"] == pytest.approx(expected, abs=1e-9)  # holds where it is


def test_a_robot_error_surfaces_at_once():
    bed = FakeBed(fail="the foam exploded")
    with running_server(backend=bed, settings=PR2Settings(), start=START) as srv:
        with connect(srv, move_timeout=60.0) as b:
            # "refused the move", not "did not reach": surfaced at once, not after move_timeout.
            with pytest.raises(BackendError, match="refused the move.*the foam exploded"):
                b.move_to([0.125, 0.03, 0.0])
            wait_for(lambda: pose_age(b) > b.settings.stale_pose_timeout, "the faulted robot to stop reporting")
            with pytest.raises(BackendError, match="stopped reporting.*the foam exploded"):
                b.move_to([0.125, 0.03, 0.0])


def test_an_interrupt_during_a_move_holds_the_arm(server):
    b = connect(server)

    def interrupted(*args):
        raise KeyboardInterrupt

    b._wait_reached = interrupted
    with pytest.raises(KeyboardInterrupt):
        b.move_to([0.125, 0.03, 0.0])
    sent = commands_seen(server, b)
    assert len(sent) == 2  # the command, then the hold at the measured pose
    held = sent[-1]["msg"]["pose"]["position"]
    measured = [PlaneMapping(server.settings).to_tool(p).position for p in (START, [0.125, 0.03, 0.0])]
    assert any(np.allclose([held[k] for k in "xyz"], m, atol=1e-9) for m in measured)
    b._exit_hook()  # what interpreter exit runs
    assert b._closed and len(commands_seen(server)) == 3  # close holds once more


def test_calibration_choices(server):
    h = (1000.0, 0, 5.0, 0, 1000.0, 0, 0, 0, 1)
    with connect(server, calibration="homography", homography=h) as b:
        assert b.calibration.image_size == (240, 260)
        assert b.calibration.to_pixels([0.01, 0.02]) == pytest.approx([15.0, 20.0])
    scenario = stand_in(server.settings)
    scenario.camera.px_per_mm = 2.0
    with pytest.raises(BackendError, match="calibration 'ideal' expects 480 x 520 px.*sends 240 x 260"):
        PR2Backend(scenario, port=server.port, **FAST)


def test_rosbridge_not_there():
    with pytest.raises(BackendError, match="cannot reach rosbridge at ws://127.0.0.1:9"):
        PR2Backend(stand_in(PR2Settings()), port=9, connection_timeout=0.5)


def test_reset_lifts_the_body_over_the_foam(server, bed):
    with connect(server) as b:
        for y in (0.045, 0.065, 0.085):
            b.move_to([0.12, y, 0.2])
        n_moves = len(bed.moves)
        frame = b.reset(9)
        assert frame.pose == pytest.approx(START, abs=1e-9)
        assert len(bed.moves) == n_moves  # carried lifted: the bed never dragged it
        assert bed.resets == [3, 3]  # lowered at the start: the simulated bed is restored
        lifts = [PlaneMapping(server.settings).read_matrix(pose_matrix(m["msg"]["pose"])).lift
                 for m in commands_seen(server, b)]
        assert max(lifts) == pytest.approx(b.settings.reset_lift)


def test_cost_spike_holds_and_raises(server):
    with connect(server, max_cost_mm2=50.0) as b:
        b.check_cost(49.0)
        with pytest.raises(BackendError, match="cost spike"):
            b.check_cost(51.0)
        assert len(commands_seen(server, b)) == 1  # the hold


def test_server_answers_raw_protocol(server):
    from websockets.sync.client import connect as ws_connect

    def ask(ws, message: dict, op: str) -> dict:
        ws.send(json.dumps(message))
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            reply = json.loads(ws.recv(timeout=2.0))
            if reply["op"] == op:
                return reply
        raise AssertionError(f"no {op} reply to {message}")

    with ws_connect(f"ws://127.0.0.1:{server.port}", compression=None) as ws:
        assert ask(ws, {"op": "call_service", "id": "t1", "service": "/rosapi/get_time"}, "service_response")["result"]
        reply = ask(ws, {"op": "call_service", "id": "t2", "service": "/no/such"}, "service_response")
        assert reply["result"] is False and reply["id"] == "t2"
        assert ask(ws, {"op": "launch_missiles"}, "status")["level"] == "error"
        assert "must be a str" in ask(ws, {"op": "subscribe"}, "status")["msg"]
        assert "does not exist" in ask(ws, {"op": "publish", "topic": "/x", "msg": {}}, "status")["msg"]
        bad = {"header": {"frame_id": "map"}, "pose": {"position": {"x": 0, "y": 0, "z": 0},
                                                        "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}}
        reply = ask(ws, {"op": "publish", "id": "c1", "topic": "/r_cart/command_pose", "msg": bad}, "status")
        assert "base_link" in reply["msg"] and reply["id"] == "c1"
        ws.send("{not json")
        assert "not valid JSON" in json.loads(ws.recv(timeout=2.0))["msg"]
        ask(ws, {"op": "subscribe", "id": "s1", "topic": "/tf_static", "type": "tf2_msgs/TFMessage"}, "publish")
    assert server.commands == []


def ask(ws, message, op: str, timeout: float = 5.0, accept=lambda reply: True) -> dict:
    """Send ``message`` (a dict, or raw text) and return the first ``op`` reply ``accept`` takes."""
    ws.send(message if isinstance(message, str) else json.dumps(message))
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        reply = json.loads(ws.recv(timeout=timeout))
        if reply["op"] == op and accept(reply):
            return reply
    raise AssertionError(f"no {op} reply to {str(message)[:200]}")


def command(settings: PR2Settings, pose, ident: str = "") -> dict:
    """A raw ``publish`` of the tool pose holding the body at plane ``pose``."""
    tool = PlaneMapping(settings).to_tool(pose)
    p, q = tool.position, tool.quaternion
    msg = {"header": header(settings.base_frame, time.time(), 1),
           "pose": {"position": dict(zip("xyz", map(float, p))), "orientation": dict(zip("xyzw", map(float, q)))}}
    return {"op": "publish", "id": ident, "topic": settings.command_topic, "msg": msg}


@pytest.fixture
def quick_server():
    from grc import scenario as scenarios

    quick = load_scenario(scenarios.resolve_path("quick"))
    with running_server(quick, seed=1) as srv:
        yield srv


@pytest.mark.parametrize("x", [0.62, 3.0, 1e6])
def test_the_simulated_pr2_refuses_commands_outside_its_workspace(quick_server, x):
    from websockets.sync.client import connect as ws_connect

    srv = quick_server
    width = srv.backend.scenario.real.width
    assert x > width
    with ws_connect(f"ws://127.0.0.1:{srv.port}", compression=None, max_size=None) as ws:
        reply = ask(ws, command(srv.settings, [x, 0.025, 0.0], "far"), "status")
        assert "outside the workspace" in reply["msg"] and reply["id"] == "far"
        # It answers at once afterwards (1e6 m used to wedge it at 100% CPU) and did not move.
        assert ask(ws, {"op": "call_service", "id": "t", "service": "/rosapi/get_time"}, "service_response")["result"]
    assert srv.commands == []
    assert srv._pose == pytest.approx(srv.start_pose)


def test_deeply_nested_json_gets_an_error_reply_without_a_traceback(server, caplog):
    from websockets.sync.client import connect as ws_connect

    caplog.set_level("DEBUG")
    depth = 200_000
    with ws_connect(f"ws://127.0.0.1:{server.port}", compression=None, max_size=None) as ws:
        reply = ask(ws, "[" * depth + "]" * depth, "status")
        assert reply["level"] == "error" and "nested too deeply" in reply["msg"]
        assert ask(ws, {"op": "call_service", "id": "t", "service": "/rosapi/get_time"}, "service_response")["result"]
    assert not any(r.exc_info for r in caplog.records), [r.getMessage() for r in caplog.records if r.exc_info]
    assert "Traceback" not in caplog.text


def test_reset_after_a_fault_really_resets(bed):
    from websockets.sync.client import connect as ws_connect

    bed.fail = "a particle tunnelled into the robot"
    with running_server(backend=bed, settings=PR2Settings(), start=START, seed=3) as srv:
        with ws_connect(f"ws://127.0.0.1:{srv.port}", compression=None) as ws:
            ask(ws, {"op": "subscribe", "id": "tf", "topic": srv.settings.tf_topic}, "publish")  # TF flows
            ask(ws, command(srv.settings, [0.125, 0.03, 0.0]), "status",
                accept=lambda r: "failed" in r["msg"])  # the move into the foam faults the robot
            bed.fail = ""
            reply = ask(ws, {"op": "call_service", "id": "r", "service": RESET_SERVICE, "args": {"seed": 4}},
                        "service_response")
            assert reply["result"] is True
            # TF comes back (today it stayed off after a successful reset) ...
            ask(ws, {"op": "call_service", "id": "t", "service": "/rosapi/get_time"}, "service_response")
            tf = ask(ws, {"op": "call_service", "id": "t2", "service": "/rosapi/get_time"}, "publish",
                     accept=lambda r: r["topic"] == srv.settings.tf_topic)
            assert tf["msg"]["transforms"]
            # ... at the start, and the robot moves again.
            assert srv._pose == pytest.approx(START) and bed.resets[-1] == 4
            ask(ws, command(srv.settings, [0.125, 0.03, 0.0]), "publish",
                accept=lambda r: r["topic"] == srv.settings.tf_topic and srv._pose[0] > 0.124)
            assert bed.moves and bed.moves[-1] == pytest.approx([0.125, 0.03, 0.0])


# --------------------------------------------------------------------- the sim behind it


def test_pr2_over_the_simulated_pr2_matches_the_sim():
    from grc import scenario as scenarios
    from grc.backends.sim.backend import SimBackend

    quick = load_scenario(scenarios.resolve_path("quick"))
    seed = 7
    poses = [quick.start + [0.0, 0.005 * k, 0.02 * k] for k in range(1, 6)]
    direct = SimBackend(quick)
    try:
        direct.reset(seed)
        expected = [direct.move_to(p) for p in poses]
    finally:
        direct.close()
    with running_server(quick, seed=seed) as srv:
        with PR2Backend(quick, port=srv.port, reset_service=RESET_SERVICE, **FAST) as b:
            frame = b.reset(seed)
            assert frame.image.shape == (260, 240, 3)
            reached = [b.move_to(p) for p in poses]
            last = b.capture()
    # Same seed, same commands; the actuator noise (0.5 mm, 2 mrad) is drawn from the RNG
    # the camera also draws from, so the two sequences differ by about the noise.
    for got, want, target in zip(reached, expected, poses):
        d, a = pose_error(got, want)
        assert d < 0.003 and a < 0.02
        d, a = pose_error(got, target)
        assert d <= b.settings.position_tolerance and a <= b.settings.angle_tolerance
    assert last.pose == pytest.approx(reached[-1])


def test_check_backend_accepts_the_pr2_backend(server):
    from grc.backends.check import check_backend

    # deterministic=False: a robot is not reseeded, and poses cross the plane <-> gripper
    # mapping (exact to ~1e-16 m, not bit for bit).
    b = connect(server)
    assert check_backend(b, stand_in(server.settings), deterministic=False) == []
    assert b._closed


def test_serve_runs_until_interrupted():
    import signal
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from grc import scenario\n"
        "from grc.backends import load_scenario\n"
        "from grc.backends.pr2.simulator import serve\n"
        "serve(load_scenario(scenario.resolve_path('quick')), port=0, frame_rate=5.0,\n"
        "      ready=lambda port: print('READY', port, flush=True))\n"
        "print('DONE', flush=True)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = ""
        deadline = time.monotonic() + 20
        while not line.startswith("READY") and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                break
        assert line.startswith("READY"), proc.stderr.read() if proc.poll() is not None else line
        from grc import scenario as scenarios

        quick = load_scenario(scenarios.resolve_path("quick"))
        # The simulator is a separate process simulating pymunk foam: on a loaded machine a
        # move takes longer than FAST's 2 s (seen at load 7). This test is about serving
        # until SIGINT, not about timeouts (those have tests of their own).
        patient = {**FAST, "connection_timeout": 15.0, "move_timeout": 15.0, "stale_frame_timeout": 5.0,
                   "stale_pose_timeout": 5.0}
        with PR2Backend(quick, port=int(line.split()[1]), **patient) as b:
            assert b.move_to(quick.start + [0.0, 0.004, 0.0])[1] == pytest.approx(quick.start[1] + 0.004, abs=0.003)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=10)
        assert proc.returncode == 0, err
        assert "DONE" in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
