"""``camera.margin``: the sim camera sees past the map's edges, consistently.

The image is the map plus ``margin_px`` whole pixels on every side; the calibration
carries the offset, so everything that reads a frame through it (perception, SDF,
gradient, cost, the logged camera transform, the report's figures) agrees with margin 0
inside the map, and foam a push moves past the map's edge stays in view.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from grc.backends import load_scenario, make_backend
from grc.backends.check import check_backend
from grc.backends.sim.backend import SimBackend, camera_view
from grc.backends.sim.camera import Camera
from grc.cli.main import main
from grc.core import perception
from grc.core.errors import BackendError, ScenarioError
from grc.core.frame import Calibration
from grc.core.geometry import rect_polygon
from grc.core.perception import PerceptionSettings
from grc.scenario import CameraSpec

ROOT = Path(__file__).resolve().parents[1]
QUICK = ROOT / "scenarios" / "quick.yaml"
QUIET = CameraSpec(noise_std=0.0)


def _with_margin(scenario, margin: float, **camera):
    """``scenario`` whose camera has ``margin`` (and ``camera`` fields) changed."""
    return replace(scenario, camera=replace(scenario.camera, margin=margin, **camera))


def _foam_pixels(image: np.ndarray, bgr=QUIET.foam_bgr) -> int:
    return int((np.abs(image.astype(np.int32) - np.array(bgr)).sum(axis=2) < 40).sum())


# --------------------------------------------------------------------------- calibration


def test_margin_zero_is_the_map_camera_bit_for_bit():
    plain = Calibration.scaled(1000.0, (0.24, 0.26))
    view = camera_view(1.0, (0.24, 0.26), 0)
    assert view.image_size == plain.image_size
    assert np.array_equal(view.homography, plain.homography)


@settings(max_examples=60, deadline=None)
@given(px_per_mm=st.sampled_from([0.5, 1.0, 2.0, 3.0]), margin_px=st.integers(0, 60),
       x=st.floats(-0.05, 0.3), y=st.floats(-0.05, 0.3))
def test_a_margin_shifts_every_plane_point_by_whole_pixels(px_per_mm, margin_px, x, y):
    plain = camera_view(px_per_mm, (0.24, 0.26), 0)
    view = camera_view(px_per_mm, (0.24, 0.26), margin_px)
    assert view.image_size == (plain.image_size[0] + 2 * margin_px, plain.image_size[1] + 2 * margin_px)
    np.testing.assert_allclose(view.to_pixels([x, y]) - plain.to_pixels([x, y]), [margin_px, margin_px], atol=1e-9)
    np.testing.assert_allclose(view.to_plane(view.to_pixels([x, y])), [x, y], atol=1e-12)
    assert view.px_per_m == pytest.approx(plain.px_per_m, rel=1e-12)


@pytest.mark.parametrize("margin, px_per_mm, expected", [(0.0, 1.0, 0), (0.02, 1.0, 20), (0.0104, 1.0, 10),
                                                         (0.0106, 1.0, 11), (0.02, 2.5, 50), (0.0001, 1.0, 0)])
def test_margin_px_rounds_the_margin_to_whole_pixels(margin, px_per_mm, expected):
    assert CameraSpec(px_per_mm=px_per_mm, margin=margin).margin_px == expected


# --------------------------------------------------------------------------- the camera


def _camera(margin_px: int, map_mm=(240, 260)) -> Camera:
    size = camera_view(QUIET.px_per_mm, (map_mm[0] / 1000, map_mm[1] / 1000), margin_px).image_size
    return Camera(QUIET, size, [], [rect_polygon(0.0, 90.0, 75.0, 60.0)], rect_polygon(-5, -5, 10, 10), margin_px)


FAR = np.array([1e4, 1e4, 0.0])  # the robot parked out of every image


@pytest.mark.parametrize("shift", [-6.0, -12.0, -17.3, -19.0])
def test_foam_shifted_past_the_maps_edge_stays_visible_with_a_margin(shift):
    """Block L (x = 0..75 mm, on the map's edge) shifted rigidly left: with a 20 mm margin
    its pixel area is conserved (whole-pixel shifts exactly, others within the inset's
    rounding); at margin 0 the part past x = 0 is lost from view, which the cost would
    read as compressed foam."""
    rng = np.random.default_rng(0)
    block = rect_polygon(0.0, 90.0, 75.0, 60.0)
    moved = block + [shift, 0.0]
    seen = {}
    for margin_px in (0, 20):
        cam = _camera(margin_px)
        cam.reset(rng)
        rest = _foam_pixels(cam.render([None], FAR, rng, full=True))
        shifted = _foam_pixels(cam.render([moved], FAR, rng, full=True))
        seen[margin_px] = rest, shifted
    rest, shifted = seen[20]
    assert rest == pytest.approx(75 * 60, rel=0.01)
    if float(shift).is_integer():
        assert shifted == rest
    assert abs(shifted - rest) <= 60  # one column of the block's height: the sub-pixel rounding
    rest0, shifted0 = seen[0]
    assert rest0 == rest  # the map's pixels are those at margin 0
    assert rest0 - shifted0 == pytest.approx(-shift * 60, abs=70)  # lost past the edge


@settings(max_examples=25, deadline=None)
@given(dx=st.floats(-19.0, 19.0), dy=st.floats(-19.0, 19.0))
def test_any_rigid_shift_within_the_margin_conserves_the_foam_pixels(dx, dy):
    rng = np.random.default_rng(1)
    cam = _camera(20)
    cam.reset(rng)
    rest = _foam_pixels(cam.render([None], FAR, rng, full=True))
    moved = rect_polygon(0.0, 90.0, 75.0, 60.0) + [dx, dy]
    shifted = _foam_pixels(cam.render([moved], FAR, rng, full=True))
    assert abs(shifted - rest) <= 75 + 60  # at most a row and a column from the rounding


def test_the_maps_pixels_are_those_at_margin_zero_through_a_push():
    """Noiseless, the margin image cropped to the map equals the margin-0 image at rest
    and while the robot pushes foam (same physics: the camera draws nothing random)."""
    scenario = load_scenario(QUICK)
    a = SimBackend(_with_margin(scenario, 0.0, noise_std=0.0))
    b = SimBackend(_with_margin(scenario, 0.015, noise_std=0.0))
    m = 15
    assert b.calibration.image_size == (a.calibration.image_size[0] + 2 * m, a.calibration.image_size[1] + 2 * m)
    fa, fb = a.reset(3), b.reset(3)
    assert np.array_equal(fb.image[m:-m, m:-m], fa.image)
    assert (fb.image[:m] == QUIET.background_bgr).all()  # the table round the map
    for y in np.arange(0.03, 0.17, 0.005):  # the quick gap, open loop (tests/test_deep.py)
        fa_pose, fb_pose = a.move_to([0.12, y, 0.0]), b.move_to([0.12, y, 0.0])
        assert np.array_equal(fa_pose, fb_pose)
        fa, fb = a.capture(), b.capture()
        assert fa.truth == fb.truth
        diff = np.any(fb.image[m:-m, m:-m] != fa.image, axis=2)
        assert diff.sum() <= 3  # cv2's clipping at the margin-0 image's edge (camera._update)
    a.close()
    b.close()


def test_a_margin_leaves_the_runs_other_random_draws_and_so_the_physics_alone():
    """With camera noise on, the margin's bigger noise bank does not shift the run's
    generator: the actuator noise, the poses reached and the foam are those at margin 0
    (common random numbers pair margin 0 with a margin state by state)."""
    scenario = load_scenario(QUICK)
    a, b = SimBackend(scenario), SimBackend(_with_margin(scenario, 0.02))
    a.reset(3), b.reset(3)
    for y in np.arange(0.03, 0.12, 0.005):
        assert np.array_equal(a.move_to([0.12, y, 0.0]), b.move_to([0.12, y, 0.0]))
        fa, fb = a.capture(), b.capture()
        assert fa.truth == fb.truth
        assert not np.array_equal(fb.image[20:-20, 20:-20], fa.image)  # fresh noise in a wider window
    assert a._rng.bit_generator.state == b._rng.bit_generator.state


def test_check_backend_passes_with_a_margin():
    scenario = _with_margin(load_scenario(QUICK), 0.02)
    assert check_backend(SimBackend(scenario), scenario) == []


# --------------------------------------------------------------------------- perception


def _l_mask(calibration: Calibration) -> np.ndarray:
    """A known shape: an L of foam in the map's interior, rasterized through ``calibration``."""
    l_shape = np.array([[0.06, 0.09], [0.16, 0.09], [0.16, 0.12], [0.10, 0.12], [0.10, 0.17], [0.06, 0.17]])
    return perception.polygon_mask([l_shape], calibration)


def test_sdf_and_gradient_at_a_world_point_do_not_depend_on_the_margin():
    plain, wide = camera_view(1.0, (0.24, 0.26), 0), camera_view(1.0, (0.24, 0.26), 25)
    ma, mb = _l_mask(plain), _l_mask(wide)
    assert ma.sum() == mb.sum() > 0 and np.array_equal(mb[25:-25, 25:-25], ma)
    fa, fb = (perception.signed_distance(m, c, limit=0.05) for m, c in ((ma, plain), (mb, wide)))
    rng = np.random.default_rng(4)
    points = np.c_[rng.uniform(0.03, 0.21, 400), rng.uniform(0.05, 0.21, 400)]
    sa, ga, va = fa.sample(points)
    sb, gb, vb = fb.sample(points)
    assert va.all() and vb.all()
    np.testing.assert_allclose(sb, sa, rtol=0, atol=1e-12)  # metres; the pixel's fraction rounds alike
    np.testing.assert_allclose(gb, ga, rtol=0, atol=1e-9)
    assert sa.min() < -0.01 and sa.max() > 0.03  # inside and outside the shape
    # ... and the configuration-space gradient the controller uses
    settings_ = PerceptionSettings()
    footprint = perception.footprint_samples(rect_polygon(-0.04, -0.02, 0.08, 0.04), settings_)
    for pose in ([0.12, 0.13, 0.3], [0.09, 0.08, -0.2], [0.2, 0.15, 1.0]):
        a = perception.gradient_from_mask(ma, plain, footprint, pose, settings_)
        b = perception.gradient_from_mask(mb, wide, footprint, pose, settings_)
        np.testing.assert_allclose(b.vector, a.vector, rtol=1e-9, atol=1e-12)
        assert a.active == b.active > 0 and a.points == b.points


def test_foam_on_the_maps_edge_has_a_boundary_there_with_a_margin():
    """What the margin changes: at margin 0 the image's edge is no boundary (foam touching
    it is taken to go on); with a margin the table beyond it is seen, so just outside the
    map's edge the SDF is positive (outside foam)."""
    block = [rect_polygon(0.0, 0.09, 0.075, 0.06)]
    plain, wide = camera_view(1.0, (0.24, 0.26), 0), camera_view(1.0, (0.24, 0.26), 20)
    sb, _, vb = perception.signed_distance(perception.polygon_mask(block, wide), wide, limit=0.05).sample(
        [[-0.005, 0.12], [0.002, 0.12]])
    assert vb.all() and sb[0] > 0 > sb[1]
    _, _, va = perception.signed_distance(perception.polygon_mask(block, plain), plain, limit=0.05).sample(
        [[-0.005, 0.12]])
    assert not va[0]  # margin 0: no pixel there


# --------------------------------------------------------------------------- validation


def _scenario_file(tmp_path: Path, **camera) -> Path:
    data = yaml.safe_load(QUICK.read_text())
    data["camera"] = {**data["camera"], **camera}
    out = tmp_path / "margin.yaml"
    out.write_text(yaml.safe_dump(data))
    return out


@pytest.mark.parametrize("text", ["-0.01", ".nan", ".inf", "-.inf", "1.0e+6", "'wide'", "true", "[0.01]"])
@pytest.mark.parametrize("command", [["run"], ["scenarios", "validate"]])
def test_bad_margins_are_one_line_exit_2_and_nothing_written(tmp_path, text, command):
    path = _scenario_file(tmp_path, margin=yaml.safe_load(text))
    out = tmp_path / "out"
    r = CliRunner().invoke(main, [*command, str(path), *(["--out", str(out)] if command == ["run"] else [])])
    assert r.exit_code == 2, r.output
    assert "Traceback" not in r.output
    assert "camera.margin" in r.output and str(path) in r.output, r.output
    assert r.output.strip().count("\n") == 0, r.output
    assert not out.exists()


def test_a_margin_past_the_pixel_budget_names_the_margin(tmp_path):
    r = CliRunner().invoke(main, ["run", str(QUICK), "--set", "camera.margin=3", "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "camera.margin" in r.output and "MAX_CAMERA_PIXELS" in r.output, r.output
    assert not (tmp_path / "o").exists()


def test_an_unset_margin_is_the_sims_default_and_recorded_as_such(tmp_path):
    """Unset, the margin is the sim's 20 mm and the resolved scenario records 0.02, so a
    scenario file without a margin and one with 0.02 are one scenario (one sha256), and
    an experiment folder begun at another default (margin 0 before) is not resumed into;
    0 images exactly the map and is another scenario."""
    plain = load_scenario(QUICK)
    zero = load_scenario(_scenario_file(tmp_path, margin=0.0))
    wide = load_scenario(_scenario_file(tmp_path, margin=0.02))
    assert plain.camera.margin is None and plain.resolved["camera"]["margin"] == 0.02
    assert plain.camera.view_margin == CameraSpec.DEFAULT_MARGIN == 0.02 and plain.camera.margin_px == 20
    assert zero.resolved["camera"]["margin"] == 0.0 and zero.camera.margin_px == 0
    assert wide.resolved == plain.resolved and wide.sha256 == plain.sha256 != zero.sha256
    assert SimBackend(plain).calibration.image_size == SimBackend(wide).calibration.image_size == (280, 300)
    assert SimBackend(zero).calibration.image_size == (240, 260)


def test_a_scenario_for_the_pr2_with_a_margin_is_refused_at_load(tmp_path):
    path = _scenario_file(tmp_path, margin=0.02)
    data = yaml.safe_load(path.read_text())
    data["backend"] = {"name": "pr2"}
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    r = CliRunner().invoke(main, ["run", str(path), "--out", str(out)])
    assert r.exit_code == 2 and "camera.margin" in r.output and "real camera" in r.output, r.output
    assert not out.exists()
    data["camera"]["margin"] = 0.0  # no margin: the PR2 scenario loads
    path.write_text(yaml.safe_dump(data))
    assert load_scenario(path).backend.name == "pr2"
    del data["camera"]["margin"]  # nor does the sim's default margin stop it
    path.write_text(yaml.safe_dump(data))
    assert load_scenario(path).backend.name == "pr2"


def test_the_pr2_backend_refuses_a_margin_before_connecting():
    """The backend built directly (the Python API, past the command line's check): its
    constructor refuses before connecting."""
    scenario = _with_margin(load_scenario(QUICK), 0.02)
    with pytest.raises(BackendError, match=r"camera\.margin"):
        make_backend("pr2", scenario, port=1, connection_timeout=0.2)
    with pytest.raises(BackendError, match="cannot reach rosbridge"):  # unset: the sim's default is no refusal
        make_backend("pr2", load_scenario(QUICK), port=1, connection_timeout=0.2)


# --------------------------------------------------------------------------- end to end


def test_run_with_a_margin_logs_bigger_frames_with_a_consistent_transform_and_reports(tmp_path):
    from grc import logs
    from grc.logs import channels as ch
    from grc.report.experiment import _decode_image

    out = tmp_path / "logs"
    r = CliRunner().invoke(main, ["run", str(QUICK), "--set", "camera.margin=0.02", "--runs", "1",
                                  "--controller", "grc-one-step", "--out", str(out), "--quiet"])
    assert r.exit_code == 0, r.output
    [run] = sorted(out.rglob("run-*.mcap"))
    log = logs.read_run(run)
    assert log.summary["status"] == "complete"
    assert log.meta["scenario"]["camera"]["margin"] == 0.02
    frames = logs.read_topic(run, ch.CAMERA)
    assert frames
    image = _decode_image(logs.image_bytes(frames[0]))
    assert image.shape == (260 + 40, 240 + 40, 3)
    [tf] = logs.read_topic(run, ch.TRANSFORM)[:1]
    [cal] = logs.read_topic(run, ch.CAMERA_CALIBRATION)[:1]
    assert (cal["width"], cal["height"]) == (280, 300)
    # The logged pinhole camera maps a world point to the pixel the sim drew it at.
    f, cx, cy = cal["K"][0], cal["K"][2], cal["K"][5]
    t = tf["translation"]
    assert tf["rotation"] == {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
    for x, y in ([0.0, 0.0], [0.24, 0.26], [0.075, 0.12]):
        u = cx + f * (x - t["x"]) / (0.0 - t["z"])
        v = cy + f * (y - t["y"]) / (0.0 - t["z"])
        assert (u, v) == pytest.approx((1000 * x + 20 + 0.0, 1000 * y + 20 + 0.0), abs=1e-6)
    # ... and the frame's foam lies where the calibration puts the real blocks.
    scenario = _with_margin(load_scenario(QUICK), 0.02)
    expected = perception.polygon_mask([b.polygon for b in scenario.real.blocks], camera_view(1.0, (0.24, 0.26), 20))
    foam = np.abs(image[..., ::-1].astype(np.int32) - np.array(QUIET.foam_bgr)).sum(axis=2) < 40  # RGB -> BGR
    iou = lambda a, b: (a & b).sum() / (a | b).sum()  # noqa: E731
    aligned = iou(foam, expected)
    assert aligned > 0.85  # measured 0.92: the dents, and the outline pixels polygon_mask includes
    for du, dv in ((6, 0), (-6, 0), (0, 6), (0, -6)):
        assert iou(foam, np.roll(expected, (dv, du), axis=(0, 1))) < aligned - 0.05
    report = tmp_path / "report"
    r = CliRunner().invoke(main, ["report", str(out), "--out", str(report)])
    assert r.exit_code == 0, r.output
    assert (report / "fig2_passages.png").stat().st_size > 1000


# --------------------------------------------------------------------------- what it is for


def test_with_a_margin_the_xpbd_camera_cost_follows_the_compressed_foam():
    """The quick gap open loop with xpbd: block L's far side shifts up to 18 mm past the
    map's edge (tests/test_deep.py). At margin 0 the camera reads that as cost
    (correlation with ``compressed_mm2`` 0.86, under 0.95); with a 20 mm margin it sees
    the foam and follows ``compressed_mm2`` (measured 0.998; 0.991 at 10 mm)."""
    from test_deep import CORRELATION_PATH, camera_and_truth

    scenario = load_scenario(QUICK)
    r = {}
    for margin in (0.0, 0.02):
        cam, compressed, _ = camera_and_truth(_with_margin(scenario, margin), CORRELATION_PATH)
        assert compressed.max() > 300
        r[margin] = np.corrcoef(cam, compressed)[0, 1]
    assert r[0.0] < 0.95 and r[0.02] >= 0.99, r


@pytest.mark.parametrize("command", [["run"], ["sweep"]])
def test_backend_pr2_chosen_on_the_command_line_with_a_margin_is_exit_2_and_nothing_written(tmp_path, command):
    """``--backend pr2`` is chosen after loading: the margin is refused before anything
    is written, as the loader refuses it in a PR2 scenario (it was an aborted log per
    execution, exit 1)."""
    out = tmp_path / "out"
    margin = "camera.margin=0.01,0.02" if command == ["sweep"] else "camera.margin=0.02"
    r = CliRunner().invoke(main, [*command, str(QUICK), "--backend", "pr2", "--set", margin, "--runs", "1",
                                  "--out", str(out)])
    assert r.exit_code == 2, r.output
    assert "camera.margin" in r.output and str(QUICK) in r.output and "real camera" in r.output, r.output
    assert not out.exists()


def test_an_unset_or_zero_margin_fits_the_pr2():
    from grc.backends import check_backend_fits

    check_backend_fits(load_scenario(QUICK), "pr2")  # the sim's default margin is not the PR2's
    check_backend_fits(_with_margin(load_scenario(QUICK), 0.0), "pr2")
    check_backend_fits(_with_margin(load_scenario(QUICK), 0.02), "sim")
    with pytest.raises(ScenarioError, match=r"camera\.margin"):
        check_backend_fits(_with_margin(load_scenario(QUICK), 0.02), "pr2")
