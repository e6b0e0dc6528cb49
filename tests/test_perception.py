"""Perception on synthetic frames drawn with OpenCV: calibration, segmentation, area cost
and noise floor, signed distance, configuration-space gradient."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings as hsettings, strategies as st

from grc.core.frame import Frame
from grc.core.frame import Calibration
from grc.core.settings import FieldError, from_mapping
from grc.core.geometry import footprint_jacobian, points_in_polygon, rect_polygon, transform_points
from grc.core.perception import (
    PerceptionError,
    PerceptionSettings,
    calibrate,
    calibration_from_aruco,
    config_gradient,
    fit_segmentation,
    footprint_samples,
    gradient_from_mask,
    homography_from_points,
    observe,
    observe_window,
    polygon_mask,
    segment,
    signed_distance,
)

SIM = {"foam": (60, 150, 235), "robot": (90, 80, 70), "background": (225, 225, 225)}
OTHER = {"foam": (200, 90, 30), "robot": (180, 180, 180), "background": (40, 45, 50)}
PX_PER_M = 1000.0
SIZE = (0.30, 0.20)  # plane metres: 300 x 200 px at 1 px/mm
SETTINGS = PerceptionSettings()
ROBOT = rect_polygon(-0.015, -0.008, 0.030, 0.016)  # 30 x 16 mm, origin at its centre
POINTS = footprint_samples(ROBOT, SETTINGS)
METRIC = (1.0, 1.0, 0.05)


def cal(px_per_m: float = PX_PER_M) -> Calibration:
    return Calibration.scaled(px_per_m, SIZE)


def px_rect(c: Calibration, x0: float, y0: float, x1: float, y1: float) -> tuple[tuple[int, int], tuple[int, int]]:
    """Corners for cv2.rectangle filling the pixels whose centres lie in [x0, x1) x [y0, y1)."""
    s = c.px_per_m
    return (int(np.ceil(x0 * s)), int(np.ceil(y0 * s))), (int(np.ceil(x1 * s)) - 1, int(np.ceil(y1 * s)) - 1)


def draw(c: Calibration, foam_rects, robot=None, notches=(), palette=SIM) -> np.ndarray:
    """Noise-free frame: background, foam rectangles minus notches, robot on top."""
    w, h = c.image_size
    img = np.empty((h, w, 3), np.uint8)
    img[:] = palette["background"]
    for r in foam_rects:
        cv2.rectangle(img, *px_rect(c, *r), palette["foam"], -1)
    for r in notches:
        cv2.rectangle(img, *px_rect(c, *r), palette["background"], -1)
    if robot is not None:
        img[footprint_pixels(c, robot, (h, w))] = palette["robot"]
    return img


def footprint_pixels(c: Calibration, pose, shape) -> np.ndarray:
    """Pixels whose centre lies inside the footprint at ``pose`` (cv2.fillPoly would add
    its outline: one extra row and column on the right and bottom)."""
    v, u = np.mgrid[0 : shape[0], 0 : shape[1]]
    return points_in_polygon(np.stack([u, v], axis=-1), c.to_pixels(transform_points(pose, ROBOT)))


def noisy(img: np.ndarray, rng: np.random.Generator, std: float = 4.0) -> np.ndarray:
    return np.clip(img + rng.normal(0.0, std, img.shape), 0, 255).astype(np.uint8)


def truth(img: np.ndarray, palette=SIM) -> np.ndarray:
    return np.all(img == palette["foam"], axis=2)


BLOCK = (0.100, 0.050, 0.200, 0.150)
START = np.array([0.040, 0.040, 0.0])


@pytest.fixture(scope="module")
def block_model():
    rng = np.random.default_rng(1)
    c = cal()
    refs = [Frame(noisy(draw(c, [BLOCK], START), rng), START, 0.0) for _ in range(5)]
    return calibrate(refs, c, SETTINGS, foam_bgr=SIM["foam"])


def overlap(mask: np.ndarray, c: Calibration, pose) -> int:
    """Foam pixels under the footprint at ``pose``."""
    return int(np.count_nonzero(footprint_pixels(c, pose, mask.shape) & mask))


def disk_mask(shape, centre_px, radius_px) -> tuple[np.ndarray, np.ndarray]:
    """Pixels whose centre is inside the disk, and the analytic signed distance (px)."""
    v, u = np.mgrid[0 : shape[0], 0 : shape[1]]
    dist = np.hypot(u - centre_px[0], v - centre_px[1]) - radius_px
    return dist < 0, dist


# ------------------------------------------------------------------ settings


def test_settings_defaults_and_mapping():
    s = from_mapping(PerceptionSettings, {"influence": 0.02, "jacobian": "transpose", "sdf_mask": 5})
    assert (s.influence, s.jacobian, s.sdf_mask) == (0.02, "transpose", 5)
    assert PerceptionSettings().jacobian == "pinv"


@pytest.mark.parametrize(
    "key, value",
    [
        ("influence", 0.0),
        ("sample_spacing", -1.0),
        ("jacobian", "inverse"),
        ("split", 1.0),
        ("blur", 4),
        ("colour_modes", 5),
        ("sdf_mask", 7),
        ("observe_margin", 0.02),
    ],
)
def test_settings_refuse_bad_values(key, value):
    with pytest.raises(FieldError) as err:
        from_mapping(PerceptionSettings, {key: value}, "perception")
    assert err.value.field == f"perception.{key}"


# ---------------------------------------------------------------- calibration


def test_homography_from_points_recovers_perspective():
    true = np.array([[900.0, 40.0, 20.0], [-30.0, 1100.0, 15.0], [0.3, -0.2, 1.0]])
    plane = np.array([[0, 0], [0.3, 0], [0.3, 0.2], [0, 0.2], [0.1, 0.05], [0.2, 0.15]])
    pixels = Calibration(true, (400, 300)).to_pixels(plane)
    got = homography_from_points(plane, pixels, (400, 300))
    np.testing.assert_allclose(got.homography, true, rtol=1e-6, atol=1e-6)
    with pytest.raises(PerceptionError):
        homography_from_points(plane[:3], pixels[:3], (400, 300))


def test_aruco_calibration_recovers_known_homography():
    scale, side = 2000.0, 80  # plane image px per metre; marker side, px (40 mm)
    board = np.full((400, 600), 255, np.uint8)  # 0.30 x 0.20 m plane
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    corners = {}
    for marker, (c0, r0) in enumerate([(20, 20), (500, 20), (500, 300), (20, 300)]):
        board[r0 : r0 + side, c0 : c0 + side] = cv2.aruco.generateImageMarker(dictionary, marker, side)
        edge = np.array([[-0.5, -0.5], [side - 0.5, -0.5], [side - 0.5, side - 0.5], [-0.5, side - 0.5]])
        corners[marker] = (edge + [c0, r0]) / scale
    warp = np.array([[1.1, 0.08, 30.0], [-0.05, 1.05, 25.0], [1e-4, 5e-5, 1.0]])  # board px -> camera px
    image = cv2.warpPerspective(board, warp, (760, 520), flags=cv2.INTER_LINEAR, borderValue=255)
    image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    expected = Calibration(warp @ np.diag([scale, scale, 1.0]), (760, 520))
    got = calibration_from_aruco(image, corners)
    assert got.image_size == (760, 520)
    grid = np.stack(np.meshgrid(np.linspace(0, 0.3, 7), np.linspace(0, 0.2, 5)), axis=-1).reshape(-1, 2)
    err = np.linalg.norm(got.to_pixels(grid) - expected.to_pixels(grid), axis=1)
    assert err.max() < 0.5, err.max()
    with pytest.raises(PerceptionError, match="known markers"):
        calibration_from_aruco(image, {40: corners[0], 41: corners[1]})


# ---------------------------------------------------------------- segmentation


def test_segmentation_matches_drawn_foam(block_model):
    c = cal()
    img = draw(c, [BLOCK, (0.02, 0.12, 0.06, 0.18)], robot=[0.12, 0.06, 0.4])
    mask = segment(noisy(img, np.random.default_rng(2)), block_model.segmentation)
    assert np.count_nonzero(mask != truth(img)) == 0
    np.testing.assert_allclose(block_model.segmentation.foam_bgr, SIM["foam"], atol=1.0)


def test_segmentation_survives_colour_change():
    """Other colours, identified only by where the (offset) model says foam is."""
    c = cal()
    rng = np.random.default_rng(3)
    blocks = [BLOCK, (0.02, 0.12, 0.06, 0.18)]
    refs = [noisy(draw(c, blocks, START, palette=OTHER), rng) for _ in range(3)]
    model_blocks = [rect_polygon(x0 + 0.004, y0 - 0.003, x1 - x0, y1 - y0) for x0, y0, x1, y1 in blocks]
    by_region = fit_segmentation(refs, SETTINGS, foam_region=polygon_mask(model_blocks, c))
    by_hint = fit_segmentation(refs, SETTINGS, foam_bgr=(170, 110, 60))  # approximate only
    img = draw(c, blocks, robot=[0.15, 0.1, 1.0], notches=[(0.10, 0.08, 0.13, 0.12)], palette=OTHER)
    frame = noisy(img, rng)
    for model in (by_region, by_hint):
        np.testing.assert_allclose(model.foam_bgr, OTHER["foam"], atol=1.0)
        assert np.count_nonzero(segment(frame, model) != truth(img, OTHER)) == 0
    # A classifier calibrated on the sim's colours does not transfer: calibration matters.
    sim_model = fit_segmentation([noisy(draw(c, blocks, START), rng)], SETTINGS, foam_bgr=SIM["foam"])
    assert np.count_nonzero(segment(frame, sim_model) != truth(img, OTHER)) > 1000


def test_segmentation_refuses_foam_only_and_no_hint():
    c = cal()
    only_foam = np.full((200, 300, 3), SIM["foam"], np.uint8)
    with pytest.raises(PerceptionError, match="no colour mode"):
        fit_segmentation([noisy(only_foam, np.random.default_rng(4))], SETTINGS, foam_bgr=SIM["foam"])
    with pytest.raises(PerceptionError, match="foam_bgr"):
        fit_segmentation([draw(c, [BLOCK])], SETTINGS)


# ------------------------------------------------------------ area and noise


@pytest.mark.parametrize("px_per_m", [1000.0, 2000.0])
def test_area_cost_equals_drawn_compression(px_per_m):
    """A notch cut from the block and the robot in it, partly over foam."""
    c = cal(px_per_m)
    rng = np.random.default_rng(5)
    model = calibrate([noisy(draw(c, [BLOCK], START), rng) for _ in range(5)], c, SETTINGS, foam_bgr=SIM["foam"])
    notch = (0.100, 0.080, 0.125, 0.120)  # 25 x 40 mm = 1000 mm^2
    # Edges half way between pixel centres, so the drawn robot is exactly its polygon.
    robot = [0.1165, 0.1005, np.pi / 2]  # 16 x 30 mm, x 108.5..124.5, y 85.5..115.5: in the notch
    robot_over = [0.1245, 0.1005, np.pi / 2]  # x 116.5..132.5: 8 x 30 mm over foam beyond it
    for pose, expected in [(robot, 1000.0), (robot_over, 1000.0 + 8 * 30)]:
        img = draw(c, [BLOCK], pose, notches=[notch])
        drawn = (np.count_nonzero(truth(draw(c, [BLOCK], START))) - np.count_nonzero(truth(img))) / px_per_m**2 * 1e6
        view = observe(Frame(noisy(img, rng), np.asarray(pose), 1.0), model)
        assert view.cost_mm2 == pytest.approx(drawn, rel=0.01)
        # The plane geometry, up to one pixel column along the 30 mm edge (pixel centres).
        assert abs(view.cost_mm2 - expected) <= 30 * 1e3 / px_per_m + 1e-6
        assert view.lost_mm2 - view.gained_mm2 == pytest.approx(view.raw_cost_mm2, abs=1e-6)


def test_noise_floor_keeps_unchanged_frames_at_zero():
    """Low contrast and anti-aliased edges: boundary pixels flicker under noise 4."""
    c = cal()
    rng = np.random.default_rng(6)
    palette = {"foam": (150, 150, 150), "robot": (60, 60, 60), "background": (185, 185, 185)}

    def scene():
        img = np.full((200, 300, 3), palette["background"], np.uint8)
        cv2.circle(img, (2403, 1603), 900, palette["foam"], -1, cv2.LINE_AA, shift=4)  # r = 56 px
        cv2.circle(img, (650, 650), 200, palette["robot"], -1, cv2.LINE_AA, shift=4)
        return noisy(img, rng, 4.0)

    refs = [scene() for _ in range(5)]
    model = calibrate(refs, c, SETTINGS, foam_bgr=palette["foam"])
    assert model.reference.dead_band_mm2 > 0
    views = [observe(scene(), model) for _ in range(20)]
    assert any(v.raw_cost_mm2 != 0 for v in views)  # the noise is there...
    assert all(v.cost_mm2 == 0 for v in views)  # ...and the dead band removes it
    assert all(abs(v.raw_cost_mm2) <= model.reference.dead_band_mm2 for v in views)


def test_windowed_observe_of_a_noise_free_change_is_exact():
    """Noise-free reference and frame: a notch inside the window costs what the whole frame says."""
    c = cal()
    model = calibrate([draw(c, [BLOCK], START)] * 3, c, SETTINGS, foam_bgr=SIM["foam"])
    pose = np.array([0.1165, 0.1005, np.pi / 2])
    img = draw(c, [BLOCK], pose, notches=[(0.100, 0.080, 0.125, 0.120)])
    full = observe(img, model)
    box = observe_window(c, ROBOT, [pose], SETTINGS.influence + SETTINGS.sdf_margin)
    part = observe(img, model, box)
    assert full.cost_mm2 > 900
    assert part.cost_mm2 == pytest.approx(full.cost_mm2, abs=1e-9)
    assert part.lost_mm2 == pytest.approx(full.lost_mm2) and part.gained_mm2 == pytest.approx(full.gained_mm2)
    assert np.array_equal(part.mask, full.mask)
    # The window holds the footprint plus the margin, clipped to the image.
    u0, v0, u1, v1 = box
    assert 0 <= u0 < u1 <= c.image_size[0] and 0 <= v0 < v1 <= c.image_size[1]


def test_windowed_observe_ignores_changes_outside_the_window(block_model):
    """What lies outside the window is the mean reference, whatever the frame shows there."""
    c = cal()
    rng = np.random.default_rng(9)
    img = noisy(draw(c, [BLOCK], START, notches=[(0.170, 0.060, 0.200, 0.140)]), rng)  # far from START
    box = observe_window(c, ROBOT, [START], 0.04)
    assert box[2] < 170  # the notch (x >= 170 mm) is outside
    full, part = observe(img, block_model), observe(img, block_model, box)
    assert full.cost_mm2 > 2000
    assert abs(part.raw_cost_mm2) < 50  # only the noise in the window
    assert np.array_equal(part.mask[:, 170:], block_model.reference.mask[:, 170:])  # the reference stands in


@given(u0=st.integers(-20, 320), v0=st.integers(-20, 220), du=st.integers(-5, 340), dv=st.integers(-5, 240))
@hsettings(max_examples=40, deadline=None)
def test_windowed_observe_of_the_reference_scene_is_its_mean(block_model, u0, v0, du, dv):
    """Any window, even empty or off the image: segmenting the reference mask's own pixels
    back gives a cost of at most the window's flicker, and the whole-image window is the
    whole-frame observe."""
    c = cal()
    img = draw(c, [BLOCK], START)
    part = observe(img, block_model, (u0, v0, u0 + du, v0 + dv))
    assert np.isfinite(part.cost_mm2) and part.mask.shape == block_model.reference.mask.shape
    whole = observe(img, block_model, (0, 0, 300, 200))
    assert whole.raw_cost_mm2 == pytest.approx(observe(img, block_model).raw_cost_mm2, abs=1e-6)
    assert abs(part.raw_cost_mm2) <= abs(whole.raw_cost_mm2) + block_model.reference.flicker_std_mm2 * 5 + 1e-6


def test_observe_refuses_mismatched_frame(block_model):
    with pytest.raises(PerceptionError, match="calibration"):
        observe(np.zeros((100, 100, 3), np.uint8), block_model)


# ------------------------------------------------------------- signed distance


def test_sdf_disk_within_a_pixel_of_analytic():
    c = cal()
    mask, dist = disk_mask((200, 300), (140.3, 95.7), 52.4)
    field = signed_distance(mask, c)
    err = field.values * PX_PER_M - dist
    assert np.abs(err).max() < 1.0
    grad = field.gradient()[(np.abs(dist) > 3) & (np.abs(dist) < 30)]
    np.testing.assert_allclose(np.linalg.norm(grad, axis=-1), 1.0, atol=0.15)


def test_sdf_drawn_disk_and_bar():
    c = cal()
    disk = np.zeros((200, 300), np.uint8)
    cv2.circle(disk, (150, 100), 50, 1, -1)
    v, u = np.mgrid[0:200, 0:300]
    field = signed_distance(disk.view(bool), c)
    assert np.abs(field.values * PX_PER_M - (np.hypot(u - 150, v - 100) - 50.5)).max() < 1.0
    bar = np.zeros((200, 300), np.uint8)
    bar[90:110, 40:260] = 1  # pixel centres 40..259 x 90..109: edges at 39.5, 259.5, 89.5, 109.5
    dx = np.maximum(np.maximum(39.5 - u, u - 259.5), 0)
    dy = np.maximum(np.maximum(89.5 - v, v - 109.5), 0)
    inside = np.minimum(np.minimum(u - 39.5, 259.5 - u), np.minimum(v - 89.5, 109.5 - v))
    analytic = np.where(bar > 0, -inside, np.hypot(dx, dy))
    assert np.abs(signed_distance(bar.view(bool), c).values * PX_PER_M - analytic).max() < 1.0


@hsettings(max_examples=30, deadline=None)
@given(
    cx=st.floats(40, 260), cy=st.floats(40, 160), r=st.floats(3, 35), sdf_mask=st.sampled_from([3, 5, "precise"])
)
def test_sdf_sign_is_negative_exactly_on_foam(cx, cy, r, sdf_mask):
    mask, _ = disk_mask((200, 300), (cx, cy), r)
    values = signed_distance(mask, cal(), sdf_mask=sdf_mask).values
    assert np.all((values < 0) == mask)
    assert np.all(np.abs(values) >= 0.4 / PX_PER_M)  # the 3x3 chamfer step is 0.955 px


def test_sdf_of_empty_mask_is_limited():
    field = signed_distance(np.zeros((50, 60), bool), cal())
    assert np.all(field.values == field.limit) and field.limit > 0


# ----------------------------------------------------------------- the gradient


DISK = disk_mask((200, 300), (150.0, 100.0), 40.0)[0]


@pytest.mark.parametrize("jacobian", ["pinv", "transpose"])
@pytest.mark.parametrize("pose", [[0.105, 0.100, 0.0], [0.150, 0.146, 0.3], [0.185, 0.080, 1.2], [0.120, 0.130, -0.7]])
def test_gradient_pushes_footprint_out_of_foam(pose, jacobian):
    c = cal()
    s = PerceptionSettings(jacobian=jacobian)
    g = gradient_from_mask(DISK, c, POINTS, pose, s, METRIC)
    before = overlap(DISK, c, pose)
    assert before > 0 and g.active > 0 and g.max_depth > 0
    for step in (0.25, 0.5, 1.0):
        assert overlap(DISK, c, np.asarray(pose) + step * g.vector) < before


def test_gradient_zero_in_free_space(block_model):
    view = observe(draw(cal(), [BLOCK], START), block_model)
    g = config_gradient(view, POINTS, [0.04, 0.15, 0.5], SETTINGS, METRIC)
    np.testing.assert_array_equal(g.vector, np.zeros(3))
    assert (g.active, g.max_depth, g.points) == (0, 0.0, len(POINTS))


def test_gradient_in_a_passage_centres_the_robot():
    """Two blocks 36 mm apart, the 30 mm wide robot in the gap: pushed to the middle."""
    c = cal()
    img = draw(c, [(0.05, 0.05, 0.142, 0.15), (0.178, 0.05, 0.25, 0.15)])
    mask = truth(img)
    centred = gradient_from_mask(mask, c, POINTS, [0.1595, 0.1, 0.0], SETTINGS, METRIC)
    assert np.abs(centred.vector[0]) < 1e-4 and centred.active > 0
    assert np.abs(centred.vector[2]) < 1e-3
    off = gradient_from_mask(mask, c, POINTS, [0.153, 0.1, 0.0], SETTINGS, METRIC)
    assert off.vector[0] > 1e-3  # toward the middle (+x)
    assert abs(off.vector[1]) < 1e-4  # along the passage: nothing to resolve


def test_gradient_outside_image_is_zero():
    g = gradient_from_mask(DISK, cal(), POINTS, [-1.0, -1.0, 0.0], SETTINGS)
    assert g.points == 0 and not g.vector.any()


@hsettings(max_examples=25, deadline=None)
@given(
    du=st.integers(-40, 40),
    dv=st.integers(-30, 30),
    x=st.floats(0.100, 0.200),
    y=st.floats(0.060, 0.140),
    theta=st.floats(-np.pi, np.pi),
    jacobian=st.sampled_from(["pinv", "transpose"]),
)
def test_gradient_of_translated_scene_is_the_same(du, dv, x, y, theta, jacobian):
    c = Calibration.scaled(PX_PER_M, (0.4, 0.3))
    s = PerceptionSettings(jacobian=jacobian)
    base = np.zeros((300, 400), bool)
    base[100:200, 100:300] = disk_mask((100, 200), (100.0, 50.0), 45.0)[0]
    moved = np.roll(base, (dv, du), axis=(0, 1))
    pose = np.array([x + 0.05, y + 0.05, theta])
    g0 = gradient_from_mask(base, c, POINTS, pose, s, METRIC)
    g1 = gradient_from_mask(moved, c, POINTS, pose + [du / PX_PER_M, dv / PX_PER_M, 0], s, METRIC)
    np.testing.assert_allclose(g1.vector, g0.vector, atol=1e-6)  # float32 SDF
    assert (g1.active, g1.max_depth) == (g0.active, pytest.approx(g0.max_depth, abs=1e-7))


@hsettings(max_examples=25, deadline=None)
@given(x=st.floats(0.100, 0.200), y=st.floats(0.060, 0.140), theta=st.floats(-np.pi, np.pi))
def test_gradient_rotates_with_the_scene(x, y, theta):
    """Rotating the image a quarter turn rotates the gradient: checks every sign, theta too.

    ``np.rot90`` maps pixel ``(u, v)`` to ``(v, W - 1 - u)``: plane ``(x, y) -> (y, c - x)``,
    a -90 degree rotation."""
    c = cal()
    mask = DISK.copy()
    mask[60:90, 175:235] = True  # something asymmetric
    rotated = np.ascontiguousarray(np.rot90(mask))
    c_rot = Calibration.scaled(PX_PER_M, (SIZE[1], SIZE[0]))
    offset = (mask.shape[1] - 1) / PX_PER_M
    pose = np.array([x, y, theta])
    pose_rot = np.array([y, offset - x, theta - np.pi / 2])
    g = gradient_from_mask(mask, c, POINTS, pose, SETTINGS, METRIC)
    g_rot = gradient_from_mask(rotated, c_rot, POINTS, pose_rot, SETTINGS, METRIC)
    np.testing.assert_allclose(g_rot.vector, [g.vector[1], -g.vector[0], g.vector[2]], atol=1e-6)  # float32 SDF
    assert g_rot.active == g.active


@hsettings(max_examples=30, deadline=None)
@given(
    cx=st.floats(110, 190),
    cy=st.floats(70, 130),
    r=st.floats(15, 40),
    angle=st.floats(-np.pi, np.pi),
    depth=st.floats(0.2, 0.9),
    theta=st.floats(-np.pi, np.pi),
)
def test_small_step_along_gradient_reduces_overlap(cx, cy, r, angle, depth, theta):
    c = cal()
    mask = disk_mask((200, 300), (cx, cy), r)[0]
    reach = r + 8.0 - depth * 16.0  # robot centre from the disk centre, px
    pose = np.array([(cx + reach * np.cos(angle)) / PX_PER_M, (cy + reach * np.sin(angle)) / PX_PER_M, theta])
    before = overlap(mask, c, pose)
    g = gradient_from_mask(mask, c, POINTS, pose, SETTINGS, METRIC)
    after = overlap(mask, c, pose + 0.5 * g.vector)
    assert after <= before
    if before >= 20:
        assert after < before


def test_metric_weighs_rotation():
    """Pushes a rigid motion can resolve are resolved the same under any metric; an
    under-determined push (one point) is resolved with less rotation the dearer it is."""
    c = cal()
    mask = np.zeros((200, 300), bool)
    mask[:, 150:] = True  # foam for x >= 0.1495 m
    front = np.c_[np.full(5, 0.015), np.linspace(-0.008, 0.008, 5)]  # the robot's front edge
    pose = [0.1445, 0.1, 0.0]  # front edge at x = 0.1595: 10 mm deep
    turns = []
    for length in (0.01, 0.05, 1.0):
        g = gradient_from_mask(mask, c, front, pose, SETTINGS, (1.0, 1.0, length))
        np.testing.assert_allclose(g.vector, [-0.010 - SETTINGS.influence, 0.0, 0.0], atol=1e-6)
        assert g.residual < 1e-6 and g.max_depth == pytest.approx(0.010, abs=1e-6)
        corner = gradient_from_mask(mask, c, front[-1:], pose, SETTINGS, (1.0, 1.0, length))
        assert corner.residual < 1e-9
        turns.append(abs(corner.vector[2]))
    assert turns[0] > turns[1] > turns[2] > 0


@pytest.mark.parametrize("pose", [[0.090, 0.100, 0.0], [0.100, 0.100, 0.2], [0.125, 0.100, 0.0], [0.150, 0.120, 2.0]])
def test_window_sdf_agrees_with_full_frame(pose):
    """The gradient's SDF window (and skipping depths when no foam is read) changes nothing."""
    c = cal()
    world = transform_points(pose, POINTS)
    s, grad, _ = signed_distance(DISK, c).sample(world)
    active = s < SETTINGS.influence
    push = (SETTINGS.influence - s[active])[:, None] * grad[active] / np.linalg.norm(grad[active], axis=1)[:, None]
    g = gradient_from_mask(DISK, c, POINTS, pose, SETTINGS, METRIC)
    assert g.active == np.count_nonzero(active) > 0
    assert g.max_depth == pytest.approx(max(0.0, -s.min()), abs=1e-7)
    expected, *_ = np.linalg.lstsq(
        (footprint_jacobian(pose, POINTS[active]) / METRIC).reshape(-1, 3), push.reshape(-1), rcond=None
    )
    np.testing.assert_allclose(g.vector, expected / METRIC, atol=1e-6)
