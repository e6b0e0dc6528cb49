"""Foxglove (issue 14): the camera frame is tied to the world, and the shipped layout
names only what a run logs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_logs import run_file  # noqa: F401 - the fixture

from grc import logs
from grc.core.frame import Calibration
from grc.logs import channels as ch
from grc.logs import foxglove


# ---------------------------------------------------------------- Foxglove: the camera in the world
def _rotation(q):
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


@settings(max_examples=50, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(100.0, 5000.0), st.booleans(),
       st.tuples(st.floats(-300, 300), st.floats(-300, 300)))
def test_camera_model_projects_the_plane_as_the_homography_does(angle, scale, mirrored, offset):
    """Pinhole (K, and the camera pose of /grc/tf) maps world plane points to the homography's pixels."""
    c, s_ = np.cos(angle), np.sin(angle)
    linear = scale * np.array([[c, -s_], [s_, c]]) @ np.diag([1.0, -1.0 if mirrored else 1.0])
    homography = np.eye(3)
    homography[:2, :2], homography[:2, 2] = linear, offset
    calibration = Calibration(homography, (640, 480))
    translation, rotation, focal = foxglove.camera_model(homography, calibration.image_size)
    cal = foxglove.camera_calibration(calibration.image_size, focal, 0)
    k = np.array(cal["K"]).reshape(3, 3)
    assert np.linalg.norm(rotation) == pytest.approx(1.0)
    pixels = np.array([[100.0, 50.0], [320.0, 240.0], [600.0, 470.0]])
    world = calibration.to_plane(pixels)
    camera = (np.c_[world, np.zeros(len(world))] - translation) @ _rotation(rotation)  # R^T (p - t)
    assert np.all(camera[:, 2] > 0)  # the plane is in front of the camera
    projected = (camera / camera[:, 2:3]) @ k.T
    np.testing.assert_allclose(projected[:, :2], pixels, atol=1e-6)


def test_camera_frame_is_logged_in_the_world(run_file):
    path, _ = run_file
    (tf,) = logs.read_topic(path, ch.TRANSFORM)
    (cal,) = logs.read_topic(path, ch.CAMERA_CALIBRATION)
    images = logs.read_topic(path, ch.CAMERA)
    assert tf["parent_frame_id"] == "world" and tf["child_frame_id"] == images[0]["frame_id"] == cal["frame_id"]
    assert tf["translation"] == pytest.approx({"x": 0.08, "y": 0.06, "z": -0.16})  # under the bed centre
    assert (cal["width"], cal["height"]) == (16, 12)
    scene = logs.read_topic(path, ch.SCENE)
    assert {e["frame_id"] for m in scene for e in m["entities"]} == {tf["parent_frame_id"]}


def _panels(node):
    if isinstance(node, str):
        return [node]
    return _panels(node["first"]) + _panels(node["second"])


def test_foxglove_layout_names_only_logged_channels():
    """docs/foxglove/grc-layout.json: a well-formed layout whose every topic and plotted field exists."""
    layout = json.loads((Path(__file__).parents[1] / "docs" / "foxglove" / "grc-layout.json").read_text())
    panels = _panels(layout["layout"])
    assert sorted(panels) == sorted(layout["configById"])
    assert {p.split("!")[0] for p in panels} == {"3D", "Image", "Plot", "RawMessages"}
    config = layout["configById"]
    topics = set()
    for panel in config.values():
        topics |= set(panel.get("topics", {}))
        topics |= {v for k, v in panel.get("imageMode", {}).items() if k.endswith("Topic")}
        if "topicPath" in panel:
            topics.add(panel["topicPath"])
    plotted = [p["value"].split(".", 1) for p in config["Plot!grc-cost"]["paths"]]
    topics |= {t for t, _ in plotted}
    assert topics <= set(ch.BY_TOPIC), topics - set(ch.BY_TOPIC)
    step_fields = set(ch.STEP_SCHEMA["properties"])
    assert {f for _, f in plotted} <= step_fields and {"cost", "cumulative"} <= {f for _, f in plotted}
    assert config["Image!grc-camera"]["imageMode"] == {"imageTopic": ch.CAMERA, "calibrationTopic": ch.CAMERA_CALIBRATION}
    assert config["RawMessages!grc-summary"]["topicPath"] == ch.SUMMARY
    assert {ch.SCENE, *ch.POSE_TOPICS} <= set(config["3D!grc-scene"]["topics"])
