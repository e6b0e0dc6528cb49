"""The sim backend: settings, lattice geometry, the camera, physics guards, determinism,
and ``check_backend``. Small worlds except one paper-scale smoke test."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from grc.backends import make_backend
from grc.core.frame import Frame
from grc.backends.check import check_backend
from grc.backends.sim.backend import SimBackend, convex_pieces
from grc.backends.sim.lattice import build_lattice
from grc.core.geometry import clip_convex as _clip
from grc.backends.sim.settings import SimSettings, stable_dt
from grc.core.frame import Calibration
from grc.core.settings import FieldError, from_mapping
from grc.core.errors import BackendError
from grc.core.geometry import points_in_polygon, polygon_area, rect_polygon
from grc.backends import load_scenario as load
from grc.scenario import BackendSpec, CameraSpec, Robot
from grc.core.world import Block, Material, World

MODELS = ["pymunk", "quasistatic"]
L_FOOTPRINT = np.array(
    [[-0.055, -0.020], [0.025, -0.020], [0.025, 0.060], [-0.015, 0.060], [-0.015, 0.020], [-0.055, 0.020]]
)
QUIET = dict(actuator_noise_std=(0.0, 0.0, 0.0))  # exact reached poses


def make_scenario(blocks, start, *, size=(0.24, 0.26), noise=0.0, materials=None, **sim):
    """A scenario over ``blocks`` (name -> metre rectangle [x0, y0, w, h] or polygon)."""
    base = load("scenarios/quick.yaml")
    shapes = []
    for name, shape in blocks.items():
        poly = rect_polygon(*shape) if len(shape) == 4 and np.ndim(shape) == 1 else np.asarray(shape, dtype=float)
        shapes.append(Block(name, poly, "rock" if name.startswith("rock") else "foam"))
    materials = materials or {"foam": Material(), "rock": Material(deformability=0.0)}
    world = World(size[0], size[1], 0.005, tuple(shapes), materials)
    return replace(
        base,
        model=world,
        real=world,
        robot=Robot(L_FOOTPRINT.copy()),
        start=np.array(start, dtype=float),
        camera=CameraSpec(noise_std=noise, margin=0.0),  # pixel = map mm: the tests index pixels
        backend=BackendSpec(settings={"sim": SimSettings(**sim)}),
    )


def passage(**sim):
    """Two blocks 70 mm apart (the paper's row B gap); the 80 mm robot bar spans it."""
    return make_scenario(
        {"L": [0.0, 0.09, 0.085, 0.08], "R": [0.155, 0.09, 0.085, 0.08]}, [0.135, 0.025, 0.0], size=(0.24, 0.26), **sim
    )


def face(**sim):
    """One block whose bottom face the robot's top edge pushes into, from below."""
    return make_scenario({"F": [0.04, 0.12, 0.16, 0.08]}, [0.12, 0.05, 0.0], **sim)


def foam_pixels(image: np.ndarray, colour) -> np.ndarray:
    """Pixels within a colour distance of the foam colour (the test's own simple camera measure)."""
    return np.abs(image.astype(np.int32) - np.array(colour)).sum(axis=2) < 40


def walk(backend, x, ys, theta=0.0):
    frames = []
    for y in ys:
        backend.move_to(np.array([x, y, theta]))
        frames.append(backend.capture())
    return frames


# --------------------------------------------------------------------------- settings


def test_settings_defaults_are_valid_and_resolve():
    s = SimSettings()
    assert s.radius == pytest.approx(0.0045)
    assert s.step() == pytest.approx(stable_dt(0.01)) == pytest.approx(0.008)
    # The step shrinks with spacing^2 and is capped so the robot moves <= r/2 per step.
    fine = SimSettings(spacing=0.005)
    assert fine.step() == pytest.approx(0.002)
    assert SimSettings(max_speed=1.0).step() <= 0.5 * s.radius / 1.0 + 1e-12


@pytest.mark.parametrize(
    "values, field",
    [
        ({"spacing": 0.0}, "spacing"),
        ({"spacing": 0.01, "contact_radius": 0.02}, "contact_radius"),
        ({"iterations": 0}, "iterations"),
        ({"dt": 0.02, "max_speed": 0.5}, "dt"),  # 10 mm per step: tunnelling
        ({"contact_radius": 0.001}, "robot_corner_radius"),  # corners slip between particles
        ({"actuator_noise_std": (0.001, -1.0, 0.0)}, "actuator_noise_std"),
        ({"max_particle_speed": 0.1}, "max_particle_speed"),
        ({"model": "fem"}, "model"),
    ],
)
def test_settings_refuse_impossible_values(values, field):
    with pytest.raises(FieldError) as e:
        from_mapping(SimSettings, values, "backend.sim")
    assert e.value.field == f"backend.sim.{field}"


def test_settings_refuse_unknown_keys():
    with pytest.raises(FieldError, match="backend.sim.spacin"):
        from_mapping(SimSettings, {"spacin": 0.01}, "backend.sim")


def test_options_override_settings_and_are_validated():
    backend = SimBackend(face(), spacing=0.0075, model="quasistatic")
    assert backend.settings.spacing == 0.0075 and backend.settings.model == "quasistatic"
    with pytest.raises(BackendError, match="spacing"):
        SimBackend(face(), spacing=-1.0)


# --------------------------------------------------------------------------- geometry


def test_lattice_fills_a_rectangle_inset_by_the_contact_radius():
    lat = build_lattice(rect_polygon(0, 0, 175, 80), 10.0, 4.5)
    assert lat.rest[:, 0].min() == pytest.approx(4.5) and lat.rest[:, 0].max() == pytest.approx(170.5)
    assert lat.rest[:, 1].min() == pytest.approx(4.5) and lat.rest[:, 1].max() == pytest.approx(75.5)
    gaps = np.diff(np.unique(lat.rest[:, 0].round(9)))
    assert gaps.max() <= 10.0 and gaps.min() > 9.0  # the pitch stretches at most to fit


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-2.5, 2.5), min_size=24, max_size=24))
def test_lattice_fills_jittered_blocks(jitter):
    """Every particle lies in the inset polygon; the outer ones on it (no gap the robot
    could enter unseen); the rest triangles are counter-clockwise; all are connected."""
    corners = rect_polygon(0, 0, 100, 80)
    poly = np.array([a + (b - a) * t for a, b in zip(corners, np.roll(corners, -1, 0)) for t in (0, 1 / 3, 2 / 3)])
    poly = poly + np.reshape(jitter, (12, 2))
    lat = build_lattice(poly, 10.0, 4.5)
    assert points_in_polygon(lat.rest, poly).all()
    edges = np.roll(poly, -1, axis=0) - poly
    rel = lat.rest[:, None] - poly[None]
    t = np.clip(np.einsum("nkd,kd->nk", rel, edges) / np.einsum("kd,kd->k", edges, edges), 0, 1)
    dist = np.linalg.norm(rel - t[..., None] * edges, axis=-1).min(axis=1)
    assert dist.min() >= 4.5 - 0.01
    # Outer particles sit within ~0.6 spacing of the outline; hypothesis found a jittered
    # corner at 0.603 spacing (10.53 mm), so the bound is 0.65 spacing.
    assert dist[lat.boundary].max() < 4.5 + 0.65 * 10.0 + 1e-6
    a, b, c = (lat.rest[lat.triangles[:, k]] for k in range(3))
    assert np.all(np.cross(np.c_[b - a, np.zeros(len(a))], np.c_[c - a, np.zeros(len(a))])[:, 2] > 0)
    linked = np.zeros(len(lat.rest), dtype=bool)
    linked[lat.structural.ravel()] = True
    assert linked.all()


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(0.4, 1.0), min_size=5, max_size=12))
def test_convex_pieces_tile_star_polygons(radii):
    angles = np.linspace(0, 2 * np.pi, len(radii), endpoint=False)
    poly = np.c_[np.cos(angles), np.sin(angles)] * np.array(radii)[:, None]
    pieces = convex_pieces(poly)
    assert sum(polygon_area(p) for p in pieces) == pytest.approx(polygon_area(poly), rel=1e-9)
    for p in pieces:
        e = np.roll(p, -1, axis=0) - p
        cross = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
        assert np.all(cross >= -1e-9)


@settings(max_examples=40, deadline=None)
@given(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(0.1, 2.0), st.floats(0, np.pi))
def test_clip_area_is_symmetric_and_bounded(dx, dy, scale, angle):
    a = rect_polygon(0, 0, 2, 1)
    c, s = np.cos(angle), np.sin(angle)
    b = (rect_polygon(-0.5, -0.5, 1, 1) * scale) @ np.array([[c, s], [-s, c]]) + [dx + 1, dy + 0.5]
    ab, ba = _clip(a, b), _clip(b, a)
    area_ab = polygon_area(ab) if len(ab) >= 3 else 0.0
    area_ba = polygon_area(ba) if len(ba) >= 3 else 0.0
    assert area_ab == pytest.approx(area_ba, abs=1e-9)
    assert area_ab <= min(polygon_area(a), polygon_area(b)) + 1e-9


def _star(radii):
    angles = np.linspace(0, 2 * np.pi, len(radii), endpoint=False)
    return np.c_[np.cos(angles), np.sin(angles)] * np.array(radii)[:, None]


radii_lists = st.lists(st.floats(0.4, 1.0), min_size=5, max_size=12)


@settings(max_examples=40, deadline=None)
@given(radii_lists, st.lists(st.tuples(st.floats(-1.2, 1.2), st.floats(-1.2, 1.2)), min_size=1, max_size=20))
def test_nearest_boundary_point_is_on_the_boundary_and_nearest(radii, points):
    from grc.core.geometry import nearest_on_boundary, resample_polygon

    poly = _star(radii)
    pts = np.array(points, dtype=float)
    d, q = nearest_on_boundary(pts, poly)
    assert np.allclose(np.linalg.norm(pts - q, axis=1), d)
    dq, _ = nearest_on_boundary(q, poly)  # q lies on an edge
    assert dq.max() < 1e-9
    ring = resample_polygon(poly, 0.01)  # no boundary point may be nearer
    nearest_sampled = np.linalg.norm(pts[:, None] - ring[None], axis=-1).min(axis=1)
    assert np.all(d <= nearest_sampled + 1e-9)


@settings(max_examples=40, deadline=None)
@given(radii_lists, st.floats(0.01, 0.5))
def test_resampling_keeps_the_polygon(radii, step):
    from grc.core.geometry import resample_polygon

    poly = _star(radii)
    fine = resample_polygon(poly, step)
    assert polygon_area(fine) == pytest.approx(polygon_area(poly), rel=1e-9)
    edges = np.linalg.norm(np.roll(fine, -1, axis=0) - fine, axis=1)
    assert edges.max() <= step + 1e-12
    assert all(np.any(np.all(np.isclose(fine, v), axis=1)) for v in poly)  # the corners stay


@settings(max_examples=40, deadline=None)
@given(st.floats(0.5, 3.0), st.floats(0.5, 3.0), st.floats(0.0, 0.2))
def test_inset_moves_every_edge_in_by_d(w, h, d):
    from grc.core.geometry import inset_polygon

    inner = inset_polygon(rect_polygon(0, 0, w, h), d)
    assert polygon_area(inner) == pytest.approx((w - 2 * d) * (h - 2 * d), rel=1e-9)
    assert points_in_polygon(inner, rect_polygon(-1e-9, -1e-9, w + 2e-9, h + 2e-9)).all()


@settings(max_examples=40, deadline=None)
@given(radii_lists)
def test_convexity_and_winding(radii):
    from grc.core.geometry import counter_clockwise, is_convex, triangle_areas

    poly = _star(radii)
    assert np.array_equal(counter_clockwise(poly), poly)  # a star is counter-clockwise
    assert np.array_equal(counter_clockwise(poly[::-1]), poly[::-1][::-1])
    assert is_convex(_star([1.0] * len(radii)))  # a regular polygon
    i = np.arange(len(poly))
    turns = triangle_areas(poly, np.c_[np.roll(i, 1), i, np.roll(i, -1)])  # at each vertex, > 0: left
    assert is_convex(poly) == bool(np.all(turns >= -0.5e-9))


# --------------------------------------------------------------------------- frames


def test_reference_frame_shows_the_real_blocks_and_the_robot():
    scenario = passage(**QUIET)
    backend = SimBackend(scenario)
    frame = backend.reset(0)
    assert isinstance(frame, Frame) and frame.image.dtype == np.uint8
    assert frame.image.shape == (260, 240, 3)
    assert backend.calibration.image_size == (240, 260)
    assert np.array_equal(backend.calibration.homography, Calibration.scaled(1000.0, (0.24, 0.26)).homography)
    assert frame.pose.tolist() == [0.135, 0.025, 0.0] and frame.t >= 0.0
    assert set(frame.truth) >= {"penetration_mm2", "peak_penetration_m", "max_displacement_m"}
    foam = foam_pixels(frame.image, scenario.camera.foam_bgr).sum()
    assert foam == pytest.approx(2 * 85 * 80, rel=0.01)  # 1 px = 1 mm^2
    robot = (np.abs(frame.image.astype(int) - scenario.camera.robot_bgr).sum(axis=2) < 10).sum()
    assert robot == pytest.approx(polygon_area(L_FOOTPRINT) * 1e6, rel=0.02)
    assert frame.truth["penetration_mm2"] == 0.0


def test_camera_noise_is_gaussian_and_seeded():
    backend = SimBackend(passage(noise=4.0))
    a, b = backend.reset(1).image, backend.capture().image
    background = a[220:, :60].astype(float)  # nothing but background there
    assert background.std() == pytest.approx(4.0, rel=0.15)
    assert background.mean() == pytest.approx(225.0, abs=0.5)
    assert not np.array_equal(a, b)  # fresh noise per frame
    assert np.array_equal(a, backend.reset(1).image)


@pytest.mark.parametrize("model", MODELS)
def test_cached_scene_frames_equal_full_redraws(model):
    """The camera redraws only the rows that changed; every frame must equal a redraw of
    the whole frame, through contact, blocks left behind, a reset and a rigid obstacle."""
    scenario = make_scenario(
        {"L": [0.0, 0.09, 0.085, 0.08], "R": [0.155, 0.09, 0.085, 0.08], "rock": [0.0, 0.20, 0.03, 0.03]},
        [0.135, 0.025, 0.0], size=(0.24, 0.26), noise=3.0, model=model,
    )
    backend = SimBackend(scenario)
    camera = backend._camera
    for seed in (0, 1):
        backend.reset(seed)
        for k in range(9):
            backend.move_to(np.array([0.12 + 0.002 * (k % 3), 0.03 + 0.012 * k, 0.03 * np.sin(k)]))
            pos = backend._engine.positions()
            outlines = backend._outlines(pos)
            pose = backend._engine.pose()
            twin = np.random.default_rng(k)
            full = camera.render(outlines, pose, np.random.default_rng(k), full=True)
            assert np.array_equal(camera.render(outlines, pose, twin), full), (seed, k)


def test_rigid_obstacles_are_drawn_and_touching_one_is_allowed():
    scenario = make_scenario({"rock": [0.11, 0.10, 0.05, 0.05]}, [0.12, 0.03, 0.0], **QUIET)
    backend = SimBackend(scenario)
    frame = backend.reset(0)
    assert (frame.image[120, 130] == [112, 112, 112]).all()
    backend.move_to(np.array([0.12, 0.04, 0.0]))  # the top edge reaches the rock's face
    assert backend.capture().truth["rigid_penetration_mm2"] == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("model", MODELS)
def test_driving_into_a_rigid_obstacle_aborts_naming_it(model):
    # Today's bug: the sim reported 700 mm^2 of rigid overlap and carried on (cost 0).
    scenario = make_scenario({"rock": [0.11, 0.10, 0.05, 0.05]}, [0.12, 0.03, 0.0], model=model, **QUIET)
    backend = SimBackend(scenario)
    backend.reset(0)
    with pytest.raises(BackendError, match=r"rigid obstacle 'rock'"):
        backend.move_to(np.array([0.12, 0.06, 0.0]))  # the top edge would enter the rock by 20 mm
    with pytest.raises(BackendError, match="reset"):
        backend.capture()  # the backend stopped; an execution cannot go on
    assert np.allclose(backend.reset(0).pose, [0.12, 0.03, 0.0])


def test_a_move_through_a_thin_rigid_wall_is_caught_on_the_way():
    # Start and goal are both clear of the 2 mm wall; the straight path crosses it.
    scenario = make_scenario({"rock_wall": [0.02, 0.12, 0.20, 0.002]}, [0.12, 0.03, 0.0], **QUIET)
    backend = SimBackend(scenario)
    backend.reset(0)
    with pytest.raises(BackendError, match=r"rigid obstacle 'rock_wall'"):
        backend.move_to(np.array([0.12, 0.20, 0.0]))


@pytest.mark.parametrize("x", [0.62, 3.0, 1e6])
def test_a_target_off_the_map_is_refused_at_once(x):
    backend = SimBackend(passage(**QUIET))
    backend.reset(0)
    with pytest.raises(BackendError, match="off the"):
        backend.move_to(np.array([x, 0.025, 0.0]))  # 1e6 m would be ~1e10 physics steps


# --------------------------------------------------------------------------- physics


@pytest.mark.parametrize("model", MODELS)
def test_foam_recovers_after_a_push(model):
    """Push 15 mm into a face, withdraw: the dent is gone (< 1 mm)."""
    backend = SimBackend(face(model=model, **QUIET))
    backend.reset(0)
    touch = 0.12 - 0.06  # the robot's top edge meets the face
    frames = walk(backend, 0.12, np.linspace(touch, touch + 0.015, 4))
    pushed = frames[-1].truth
    assert pushed["peak_penetration_m"] == pytest.approx(0.015, abs=1e-6)
    assert pushed["max_displacement_m"] == pytest.approx(0.015, abs=0.002)
    walk(backend, 0.12, np.linspace(touch + 0.01, 0.04, 5))
    assert backend.capture().truth["max_displacement_m"] < 0.001


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("offset", [0.0, 0.005])
def test_camera_area_loss_tracks_truth(model, offset):
    """Through a 70 mm passage with the 80 mm bar: 5/5 mm, then 10/0 mm one-sided.

    The camera's area loss (foam pixels lost against the reference frame, x mm^2 per
    pixel) follows the overlap of the footprint with the undeformed foam: correlation
    > 0.95, ratio 0.75-1.1 (measured 0.80-0.82 here: at a 10 mm lattice a dent cannot
    follow the robot's corners closely, and some foam bulges out beside the robot).
    """
    scenario = passage(model=model, noise=4.0, **QUIET)
    backend = SimBackend(scenario)
    colour = scenario.camera.foam_bgr
    reference = foam_pixels(backend.reset(0).image, colour).sum()
    mm2_per_px = backend.calibration.m2_per_px * 1e6
    frames = walk(backend, 0.135 + offset, np.arange(0.03, 0.215, 0.005))
    loss = np.array([(reference - foam_pixels(f.image, colour).sum()) * mm2_per_px for f in frames])
    truth = np.array([f.truth["penetration_mm2"] for f in frames])
    deep = truth > 50
    assert deep.sum() >= 10
    assert np.corrcoef(loss, truth)[0, 1] > 0.95
    assert 0.75 < loss[deep].sum() / truth[deep].sum() < 1.1
    # No ploughing: no particle moves much further than the robot penetrates.
    peak = max(f.truth["peak_penetration_m"] for f in frames)
    assert max(f.truth["max_displacement_m"] for f in frames) <= peak + 0.003
    walk(backend, 0.135, [0.23, 0.23])  # out of the passage: the foam is back at rest
    assert backend.capture().truth["max_displacement_m"] < 0.001


@pytest.mark.parametrize("model", MODELS)
def test_same_seed_gives_identical_frames_and_poses(model):
    def episode(backend, seed):
        frames = [backend.reset(seed)]
        poses = []
        for y, theta in zip(np.arange(0.03, 0.13, 0.01), np.linspace(0.0, 0.2, 10)):
            poses.append(backend.move_to(np.array([0.13, y, theta])))
            frames.append(backend.capture())
        return [f.image for f in frames], np.array(poses)

    scenario = passage(model=model, noise=4.0)
    one, two = SimBackend(scenario), SimBackend(scenario)
    images_a, poses_a = episode(one, 5)
    images_b, poses_b = episode(two, 5)
    images_c, poses_c = episode(one, 5)
    assert all(np.array_equal(a, b) for a, b in zip(images_a, images_b))
    assert all(np.array_equal(a, c) for a, c in zip(images_a, images_c))
    assert np.array_equal(poses_a, poses_b) and np.array_equal(poses_a, poses_c)
    _, poses_d = episode(one, 6)
    assert not np.array_equal(poses_a, poses_d)


def test_sleeping_costs_no_accuracy():
    """Against a run settled to 1e-5 m/s without sleeping, the default settle tolerance
    leaves < 1 mm (slow overdamped modes); sleeping does not add to it."""

    def final(**sim):
        backend = SimBackend(passage(**sim, **QUIET))
        backend.reset(0)
        walk(backend, 0.135, np.arange(0.03, 0.12, 0.005))
        return backend._engine.positions()

    settled = final(sleeping=False, settle_speed=1e-5, settle_time=3.0)
    asleep, awake = (np.abs(final(sleeping=s) - settled).max() for s in (True, False))
    assert asleep < 1.0 and awake < 1.0  # mm
    assert asleep <= awake + 0.1


def test_actuator_error_is_the_reached_pose():
    backend = SimBackend(face(actuator_noise_std=(0.0, 0.0, 0.0), actuator_bias=(0.002, -0.001, 0.01)))
    backend.reset(0)
    reached = backend.move_to(np.array([0.12, 0.05, 0.0]))
    assert reached == pytest.approx([0.122, 0.049, 0.01], abs=1e-9)
    assert np.array_equal(backend.capture().pose, reached)
    noisy = SimBackend(face(actuator_noise_std=(0.001, 0.001, 0.01)))
    noisy.reset(0)
    errors = np.array([noisy.move_to(np.array([0.12, 0.05, 0.0])) - [0.12, 0.05, 0.0] for _ in range(40)])
    assert errors.std(axis=0) == pytest.approx([0.001, 0.001, 0.01], rel=0.35)


def test_turns_take_the_short_way_and_stay_in_the_commands_branch():
    backend = SimBackend(face(**QUIET))
    backend.reset(0)
    backend.move_to(np.array([0.12, 0.04, np.pi - 0.01]))
    t0 = backend.capture().t
    reached = backend.move_to(np.array([0.12, 0.04, -np.pi + 0.01]))
    assert reached[2] == pytest.approx(-np.pi + 0.01)
    assert backend.capture().t - t0 < 0.2  # a 0.02 rad turn, not a full one


def test_move_to_refuses_bad_poses():
    backend = SimBackend(face())
    backend.reset(0)
    for bad in ([0.1, 0.1], [0.1, np.nan, 0.0]):
        with pytest.raises(BackendError, match="finite"):
            backend.move_to(np.array(bad))


def test_explosion_guard_stops_with_a_reason():
    # A 50 ms step is five times the stable one: the lattice blows up on contact.
    backend = SimBackend(face(dt=0.05, max_speed=0.02, **QUIET))
    backend.reset(0)
    with pytest.raises(BackendError, match="exploded|from rest|tunnelled|folded"):
        walk(backend, 0.12, np.linspace(0.06, 0.08, 5))
    with pytest.raises(BackendError, match="reset"):
        backend.capture()
    backend.reset(0)  # a reset recovers


def test_pushes_beyond_the_limits_are_refused():
    """The robot's 4 cm column driven 7 cm into an 8 cm block: pymunk's lattice parts
    round it (the glue puts covered particles at the side faces) until it is crushed,
    then a guard stops it, quickly. The quasi-static foam parts round it throughout,
    within its displacement limit."""
    backend = SimBackend(face(**QUIET))
    backend.reset(0)
    started = time.process_time()
    with pytest.raises(BackendError, match="sim: "):
        walk(backend, 0.12, np.linspace(0.06, 0.13, 15))
    assert time.process_time() - started < 10.0
    quasi = SimBackend(face(model="quasistatic", **QUIET))
    quasi.reset(0)
    frames = walk(quasi, 0.12, np.linspace(0.06, 0.11, 11))
    assert frames[-1].truth["peak_penetration_m"] > 0.035  # (the block is only 80 mm deep)
    assert frames[-1].truth["max_displacement_m"] < 0.03


def test_close_is_idempotent_and_final():
    backend = SimBackend(face())
    backend.reset(0)
    backend.close()
    backend.close()
    with pytest.raises(BackendError, match="closed"):
        backend.reset(0)


class _ShrinkingMesh:
    """A stand-in mesh engine (the XPBD contract): each block a loop of its outline
    vertices (16 per edge) and a triangle fan from its centre; after every move every block has shrunk to
    ``scale`` of its size about its centre."""

    def __init__(self, polygons, scale):
        rests, loops, tris, blocks, offset = [], [], [], [], 0
        for b, poly in enumerate(polygons):
            ring = np.concatenate([a + np.linspace(0, 1, 16, endpoint=False)[:, None] * (c - a)
                                   for a, c in zip(poly, np.roll(poly, -1, axis=0))])
            n = len(ring)
            rests.append(np.vstack([ring, poly.mean(axis=0)]))  # the loop, then a centre
            loops.append(np.arange(n) + offset)
            tris += [(offset + n, offset + i, offset + (i + 1) % n) for i in range(n)]
            blocks.append(np.full(n + 1, b))
            offset += n + 1
        self.rest, self.block = np.concatenate(rests), np.concatenate(blocks)
        self.triangles, self.boundary_loops = np.array(tris, dtype=np.int64), loops
        centres = np.array([p.mean(axis=0) for p in polygons])[self.block]
        self.shrunk = centres + scale * (self.rest - centres)
        self.x, self.robot = self.rest.copy(), np.zeros(3)

    def reset(self, start):
        self.x, self.robot = self.rest.copy(), np.asarray(start, dtype=float).copy()
        return 0.0

    def pose(self):
        return self.robot.copy()

    def positions(self):
        return self.x.copy()

    def move(self, goal, turn, steps):
        self.robot = np.array([goal[0], goal[1], self.robot[2] + turn])
        self.x = self.shrunk.copy()
        return 0.01 * steps


def test_a_mesh_engine_plugs_in_and_its_boundary_loops_are_drawn(monkeypatch):
    from grc.backends.sim import backend as sim_backend

    def factory(x):
        engine = _ShrinkingMesh(x.foam.polygons, 0.8)
        return engine, sim_backend.loop_mesh(engine.rest, engine.triangles, engine.block, engine.boundary_loops)

    monkeypatch.setitem(sim_backend.ENGINES, "quasistatic", factory)
    scenario = passage(model="quasistatic", **QUIET)
    backend = SimBackend(scenario)
    colour = scenario.camera.foam_bgr
    first = backend.reset(0)
    area = sum(polygon_area(b.polygon) for b in scenario.real.deformable_blocks()) * 1e6  # mm^2
    assert foam_pixels(first.image, colour).sum() == pytest.approx(area, rel=0.01)  # the loops at rest
    backend.move_to(np.array([0.135, 0.02, 0.0]))  # clear of the blocks; the stand-in shrinks them anyway
    frame = backend.capture()
    assert frame.truth["compressed_mm2"] == pytest.approx(0.36 * area, rel=1e-6)
    assert foam_pixels(frame.image, colour).sum() == pytest.approx(0.64 * area, rel=0.01)
    assert frame.truth["inverted_triangles"] == 0.0 and frame.truth["max_displacement_m"] > 0.01


# --------------------------------------------------------------------------- checker


@pytest.mark.parametrize("model", MODELS)
def test_check_backend_passes_the_sim(model):
    scenario = load("scenarios/quick.yaml")
    assert check_backend(make_backend("sim", scenario, model=model), scenario) == []


class _Faulty:
    """A backend breaking the contract in chosen ways."""

    name = "faulty"

    def __init__(self, *, dtype=np.uint8, drift=0.0, random=False, miss=0.0, seeded=True):
        self.calibration = Calibration.scaled(1000.0, (0.24, 0.26))
        self.dtype, self.drift, self.random, self.miss, self.seeded = dtype, drift, random, miss, seeded
        self.pose = np.zeros(3)
        self.calls = 0
        self.seed = 0

    def reset(self, seed):
        self.pose = np.array([0.12, 0.025, 0.0])
        self.calls += 1
        self.seed = seed if self.seeded else 0
        return self.capture()

    def capture(self):
        image = np.zeros((260, 240, 3), dtype=self.dtype)
        image[1, 1] = self.seed % 256  # the seed shows (a noise draw, say)
        if self.random:
            image[0, 0] = self.calls % 256
        return Frame(image, self.pose.copy(), 0.0, {})

    def move_to(self, pose):
        self.pose = np.asarray(pose, dtype=float) + [self.miss, 0.0, 0.0] + self.drift * self.calls
        return self.pose.copy()

    def close(self):
        pass


@pytest.mark.parametrize(
    "fault, message",
    [
        ({"dtype": np.float32}, "dtype must be uint8"),
        ({"random": True}, "not deterministic"),
        ({"miss": 0.02}, "further than"),
        ({"drift": 1e-4}, "not deterministic"),
        ({"seeded": False}, "the seed is ignored"),
    ],
)
def test_check_backend_finds_faults(fault, message):
    scenario = load("scenarios/quick.yaml")
    problems = check_backend(_Faulty(**fault), scenario)
    assert any(message in p for p in problems), problems
    assert check_backend(_Faulty(), scenario) == []
    assert check_backend(_Faulty(seeded=False), scenario, seeded=False) == []  # a noiseless backend
    assert check_backend(object(), scenario)[0].startswith("does not implement")


# --------------------------------------------------------------------------- paper scale


def test_paper_scale_smoke():
    """The paper's real (perturbed) environment, a path through its three rows with
    passes of up to ~1 cm per side and small turns, at the default settings."""
    scenario = load("scenarios/paper.yaml")
    backend = make_backend("sim", scenario)
    way = [(0.21, 0.025), (0.31, 0.03), (0.31, 0.19), (0.235, 0.19), (0.235, 0.36), (0.336, 0.36), (0.336, 0.52)]
    states = [np.array(way[0])]
    for a, b in zip(way[:-1], way[1:]):
        n = int(np.ceil(np.hypot(b[0] - a[0], b[1] - a[1]) / 0.005))
        states += [np.array(a) + (np.array(b) - a) * k / n for k in range(1, n + 1)]
    colour = scenario.camera.foam_bgr
    started = time.process_time()
    reference = foam_pixels(backend.reset(scenario.seed).image, colour).sum()
    loss, truth = [], []
    for k, xy in enumerate(states[1:]):
        backend.move_to(np.array([xy[0], xy[1], 0.05 * np.sin(k / 10)]))
        frame = backend.capture()
        loss.append(reference - foam_pixels(frame.image, colour).sum())
        truth.append(frame.truth["penetration_mm2"])
    cpu = time.process_time() - started
    assert len(states) > 140
    assert cpu < 6.0, f"{len(states)} states took {cpu:.2f} s of CPU"
    assert max(truth) > 300  # the passages were pushed through
    assert np.corrcoef(loss, truth)[0, 1] > 0.95


def test_the_quasistatic_model_runs_without_pymunk():
    # pymunk blocked: the quasi-static engine, the lattice and the camera must not need it.
    code = (
        "import sys; sys.modules['pymunk'] = None\n"
        "import numpy as np\n"
        "from grc.backends import load_scenario\n"
        "from grc.backends.sim.backend import SimBackend\n"
        "sc = load_scenario('scenarios/quick.yaml')\n"
        "b = SimBackend(sc, model='quasistatic')\n"
        "b.reset(0); b.move_to(np.asarray(sc.start) + [0.002, 0, 0])\n"
        "print(b.capture().image.shape, 'pymunk' in sys.modules and sys.modules['pymunk'] is not None)\n"
    )
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().endswith("False")
