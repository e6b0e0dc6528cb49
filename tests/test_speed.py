"""The speed-ups of one execution change no result: each faster form is checked against
the form it replaced (kept here as the reference), on hostile inputs as well as typical
ones."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings as hsettings, strategies as st
from hypothesis.extra.numpy import arrays

from grc.backends.sim.camera import split_noise
from grc.core.perception.segmentation import _flat_pixels, _median_u8


@given(arrays(np.float64, st.integers(1, 300), elements=st.integers(-1000, 1000).map(float)))
def test_split_noise_is_the_saturating_clip(bank):
    up, down = split_noise(bank)
    assert up.dtype == down.dtype == np.uint8
    np.testing.assert_array_equal(up, np.clip(bank, 0, 255).astype(np.uint8))
    np.testing.assert_array_equal(down, np.clip(-bank, 0, 255).astype(np.uint8))


def test_split_noise_of_a_seeded_bank_matches_the_clip():
    bank = np.rint(np.random.default_rng(3).normal(0.0, 90.0, size=60_000))  # saturates both ways
    up, down = split_noise(bank)
    np.testing.assert_array_equal(up, np.clip(bank, 0, 255).astype(np.uint8))
    np.testing.assert_array_equal(down, np.clip(-bank, 0, 255).astype(np.uint8))


@given(arrays(np.uint8, st.tuples(st.integers(1, 9), st.integers(1, 9)), elements=st.integers(0, 255)))
def test_histogram_median_is_numpys(values):
    assert _median_u8(values) == float(np.median(values))


def _flat_pixels_reference(image):
    spread = cv2.morphologyEx(image, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)).max(axis=2)
    return spread <= 3 * float(np.median(spread)) + 1


@hsettings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 40), st.integers(2, 40), st.sampled_from([0, 2, 8, 60]))
def test_flat_pixels_are_the_reference(seed, h, w, noise):
    rng = np.random.default_rng(seed)
    image = np.zeros((h, w, 3), np.uint8)
    image[:] = rng.integers(0, 256, 3)
    image[h // 3 :, : w // 2] = rng.integers(0, 256, 3)
    image = np.clip(image + rng.normal(0, noise, image.shape), 0, 255).astype(np.uint8)
    np.testing.assert_array_equal(_flat_pixels(image), _flat_pixels_reference(image))


@hsettings(max_examples=40, deadline=None)
@given(st.binary(max_size=5000), st.integers(1, 4))
def test_reused_zstd_writes_zstandards_bytes(data, repeat):
    import zstandard

    import grc.logs.writer  # noqa: F401 - installs the reused compressor
    import mcap.writer

    for _ in range(repeat):  # reuse: the compressor keeps no state between frames
        assert mcap.writer.zstandard.compress(data * repeat) == zstandard.compress(data * repeat)


# ---------------------------------------------------------------- caches across executions

QUICK = str(__import__("pathlib").Path(__file__).resolve().parents[1] / "scenarios" / "quick.yaml")


def _quick():
    from grc.backends import load_scenario
    from grc.plan import plan_scenario

    scenario = load_scenario(QUICK)
    return scenario, plan_scenario(scenario)


def _execute(scenario, plan, spec, seed):
    from grc.backends import make_backend
    from grc.run.loop import execute

    backend = make_backend("sim", scenario)
    try:
        out = execute(scenario, plan, spec, backend, seed)
    finally:
        backend.close()
    out.pop("wall_s"), out.pop("timing")
    return out


def test_executions_are_the_same_with_and_without_the_caches(monkeypatch):
    from grc.backends.sim import backend as sim_backend
    from grc.backends.sim import camera
    from grc.run import loop

    scenario, plan = _quick()
    specs = scenario.controllers[:2]
    monkeypatch.setattr(loop, "CALIBRATIONS", loop.CalibrationCache())
    cached = [_execute(scenario, plan, spec, 7) for spec in specs]
    assert (loop.CALIBRATIONS.hits, loop.CALIBRATIONS.misses) == (1, 1)  # the second controller hit
    monkeypatch.setattr(loop, "CALIBRATIONS", loop.CalibrationCache(size=0))
    monkeypatch.setattr(camera, "NOISE_BANKS", camera.NoiseBanks(size=0))
    monkeypatch.setattr(sim_backend, "FOAMS", sim_backend.FoamCache(size=0))
    fresh = [_execute(scenario, plan, spec, 7) for spec in specs]
    assert cached == fresh


def _references(seed: int):
    from grc.backends import make_backend

    scenario, _ = _quick()
    backend = make_backend("sim", scenario)
    frames = [backend.reset(seed)] + [backend.capture() for _ in range(scenario.camera.noise_floor_frames - 1)]
    backend.close()
    return scenario, backend.calibration, frames


def test_calibration_cache_hits_only_on_equal_inputs_and_its_models_are_read_only():
    import pytest

    from grc.core import perception
    from grc.run.loop import CalibrationCache

    scenario, calibration, frames = _references(1)
    cache = CalibrationCache(size=2)
    model, sdf = cache.calibrate(frames, calibration, scenario)
    again, sdf_again = cache.calibrate([f.image.copy() for f in frames], calibration, scenario)
    assert (again, sdf_again) == (model, sdf) and (cache.hits, cache.misses) == (1, 1)
    with pytest.raises(ValueError):
        model.reference.mask[0, 0] = True  # shared between executions: nobody writes
    fresh = perception.calibrate(frames, calibration, scenario.perception, foam_region=perception.polygon_mask(
        [b.polygon for b in scenario.model.deformable_blocks()], calibration))
    np.testing.assert_array_equal(fresh.reference.mask, model.reference.mask)
    np.testing.assert_array_equal(fresh.segmentation.transform, model.segmentation.transform)
    assert fresh.reference.area_mm2 == model.reference.area_mm2

    changed = [f.image.copy() for f in frames]
    changed[-1][0, 0, 0] ^= 1  # one grey level of one pixel of one frame: another model
    assert cache.calibrate(changed, calibration, scenario)[0] is not model
    other = dataclasses.replace(scenario, perception=perception.PerceptionSettings(influence=0.02))
    assert cache.calibrate(frames, calibration, other)[0] is not model
    assert cache.misses == 3 and len(cache._models) == 2  # the oldest was evicted
    assert cache.calibrate(frames, calibration, scenario)[0] is not model


def test_calibration_cache_refuses_a_bad_reference_every_time():
    import pytest

    from grc.core.errors import PerceptionError
    from grc.run.loop import CalibrationCache

    scenario, calibration, frames = _references(2)
    blank = [np.full_like(f.image, 128) for f in frames]  # one colour: no foam to find
    cache = CalibrationCache()
    for _ in range(2):
        with pytest.raises(PerceptionError):
            cache.calibrate(blank, calibration, scenario)
    assert len(cache._models) == 0


@given(st.integers(0, 2**63 - 1), st.sampled_from([0.5, 4.0, 300.0]), st.integers(5, 3000))
def test_a_cached_noise_bank_is_the_drawn_one_and_the_generator_goes_on_alike(seed, std, n):
    from grc.backends.sim.camera import NoiseBanks

    banks = NoiseBanks(size=1)
    first = np.random.default_rng(seed)
    up, down = banks.draw(first, std, n)
    second = np.random.default_rng(seed)
    up2, down2 = banks.draw(second, std, n)  # a hit
    plain = np.random.default_rng(seed)
    expected = split_noise(np.rint(plain.normal(0.0, std, size=n)))
    for got in ((up, down), (up2, down2)):
        np.testing.assert_array_equal(got[0], expected[0])
        np.testing.assert_array_equal(got[1], expected[1])
    assert first.integers(0, 2**62) == second.integers(0, 2**62) == plain.integers(0, 2**62)
    assert not up2.flags.writeable
    other = banks.draw(np.random.default_rng(seed + 1), std, n)  # another state: drawn afresh
    assert other[0] is not up


def _bilinear_reference(values, at):
    h, w = values.shape
    c = np.clip(at[..., 0], 0, w - 1)
    r = np.clip(at[..., 1], 0, h - 1)
    c0 = np.minimum(c.astype(np.intp), max(w - 2, 0))
    r0 = np.minimum(r.astype(np.intp), max(h - 2, 0))
    fc, fr = c - c0, r - r0
    c1, r1 = np.minimum(c0 + 1, w - 1), np.minimum(r0 + 1, h - 1)
    top = values[r0, c0] * (1 - fc) + values[r0, c1] * fc
    bottom = values[r1, c0] * (1 - fc) + values[r1, c1] * fc
    return top * (1 - fr) + bottom * fr


@hsettings(max_examples=80, deadline=None)
@given(st.integers(1, 9), st.integers(1, 9), st.integers(0, 2**32 - 1), st.integers(1, 40))
def test_flat_bilinear_is_the_two_dimensional_one(h, w, seed, n):
    from grc.core.frame import Calibration
    from grc.core.perception.sdf import Field

    rng = np.random.default_rng(seed)
    values = rng.normal(0.0, 0.01, (h, w)).astype(np.float32)
    field = Field(values, (3, 4), 0.05, Calibration.scaled(1000.0, (0.1, 0.1)))
    at = rng.uniform(-3.0, max(h, w) + 3.0, (n, 5, 2))  # clamped beyond every edge too
    at[0, 0] = [w - 1, h - 1]  # exactly on the last pixel centre
    assert field._bilinear(at).tobytes() == _bilinear_reference(values, at).tobytes()


@hsettings(max_examples=80, deadline=None)
@given(st.integers(1, 30), st.integers(1, 30), st.integers(0, 2**32 - 1), st.floats(0.0, 1.0))
def test_foam_read_test_is_the_two_dimensional_one(h, w, seed, density):
    from grc.core.perception.gradient import _reads_foam

    rng = np.random.default_rng(seed)
    mask = rng.random((h, w)) < density * 0.05
    px = rng.uniform(-5.0, max(h, w) + 5.0, (int(rng.integers(1, 20)), 2))
    base = np.floor(px).astype(np.intp)
    steps = np.arange(-1, 3)
    cols = np.clip(base[:, 0, None] + steps, 0, w - 1)
    rows = np.clip(base[:, 1, None] + steps, 0, h - 1)
    np.testing.assert_array_equal(_reads_foam(mask, px), mask[rows[:, :, None], cols[:, None, :]].any(axis=(1, 2)))


@given(arrays(np.float64, st.tuples(st.integers(1, 4), st.integers(1, 50)), elements=st.integers(0, 6).map(float)))
def test_nearest_centre_is_argmin_ties_included(d):
    from grc.core.perception.segmentation import _nearest

    np.testing.assert_array_equal(_nearest(d), d.argmin(axis=0))  # small integers: many ties


@given(st.lists(st.one_of(st.floats(allow_nan=False, allow_infinity=False), st.integers(-5, 5)), min_size=3, max_size=3),
       st.integers(0, 2**62))
def test_pose_message_of_a_float_list_is_that_of_its_array(pose, ns):
    from grc.logs.foxglove import pose_in_frame

    floats = [float(v) for v in pose]
    assert pose_in_frame(floats, ns) == pose_in_frame(np.asarray(pose, dtype=float), ns) == pose_in_frame(pose, ns)


# ---------------------------------------------------------------- exact distance transforms


@hsettings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.tuples(st.integers(2, 120), st.integers(2, 120)), st.integers(0, 6),
       st.sampled_from([cv2.DIST_MASK_3, cv2.DIST_MASK_5, cv2.DIST_MASK_PRECISE]))
def test_distance_transform_is_the_same_on_any_thread_count_and_exact(seed, shape, count, code):
    from grc.core.perception.sdf import distance_transform

    image = np.where(_blobs(seed, shape, count, False), 0, 1).astype(np.uint8)
    threads, ipp = cv2.getNumThreads(), cv2.ipp.useIPP()
    try:
        cv2.setNumThreads(1)
        one = distance_transform(image, code)
        cv2.setNumThreads(4)
        four = distance_transform(image, code)
    finally:
        cv2.setNumThreads(threads)
    assert one.tobytes() == four.tobytes()
    assert cv2.ipp.useIPP() == ipp  # the flag is left as it was
    if code == cv2.DIST_MASK_PRECISE and (image == 0).any():
        zy, zx = np.nonzero(image == 0)
        yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]]
        d2 = np.min((yy[..., None] - zy) ** 2 + (xx[..., None] - zx) ** 2, axis=-1)
        assert one.tobytes() == np.sqrt(d2.astype(np.float64)).astype(np.float32).tobytes()  # correctly rounded


def _blobs(seed: int, shape: tuple[int, int], count: int, full: bool) -> np.ndarray:
    """A foam mask of ``count`` random disks and rectangles (holes in all foam if ``full``)."""
    rng = np.random.default_rng(seed)
    h, w = shape
    mask = np.full(shape, 1 if full else 0, np.uint8)
    for _ in range(count):
        c = (int(rng.integers(-10, w + 10)), int(rng.integers(-10, h + 10)))
        if rng.random() < 0.5:
            cv2.circle(mask, c, int(rng.integers(2, 60)), int(not full), -1)
        else:
            cv2.rectangle(mask, c, (c[0] + int(rng.integers(1, 90)), c[1] + int(rng.integers(1, 90))), int(not full), -1)
    return mask.astype(bool)


@hsettings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    shape=st.tuples(st.integers(20, 260), st.integers(20, 260)),
    count=st.integers(0, 8),
    full=st.booleans(),
    pose=st.tuples(st.floats(-0.03, 0.29), st.floats(-0.03, 0.29), st.floats(-4.0, 4.0)),
    influence=st.sampled_from([0.001, 0.004, 0.01, 0.03]),
    margin=st.sampled_from([0.0, 0.005, 0.03]),
    sdf_mask=st.sampled_from([3, 5, "precise"]),
    px_per_mm=st.sampled_from([0.7, 1.0, 2.0]),
)
def test_the_gradient_of_its_cropped_transforms_is_that_of_the_whole_window(
        seed, shape, count, full, pose, influence, margin, sdf_mask, px_per_mm):
    """Bit for bit: the gradient's distance transforms on the boxes that can push
    (``_gradient_field``) give the gradient the transforms of its whole window give, at
    every pose (off the image too), influence, margin and mask, on foam or holes in it."""
    from grc.core.frame import Calibration
    from grc.core.perception import PerceptionSettings, footprint_samples, gradient
    from grc.core.perception.sdf import _signed_distance

    mask = _blobs(seed, shape, count, full)
    px_per_m = px_per_mm * 1000.0
    calibration = Calibration.scaled(px_per_m, (shape[1] / px_per_m, shape[0] / px_per_m))
    settings = PerceptionSettings(influence=influence, sdf_margin=margin, sdf_mask=sdf_mask)
    points = footprint_samples(np.array([[-0.02, -0.01], [0.025, -0.01], [0.025, 0.03], [-0.02, 0.01]]), settings)

    def whole_window(mask, calibration, px, window, limit, settings, px_per_m):
        return _signed_distance(mask, calibration, window, limit, settings.sdf_mask, px_per_m, True)

    got = gradient.gradient_from_mask(mask, calibration, points, pose, settings, (1.0, 1.0, 0.05))
    cropped = gradient._gradient_field
    gradient._gradient_field = whole_window
    try:
        want = gradient.gradient_from_mask(mask, calibration, points, pose, settings, (1.0, 1.0, 0.05))
    finally:
        gradient._gradient_field = cropped
    assert got.vector.tobytes() == want.vector.tobytes()
    assert (got.active, got.points, got.max_depth, got.residual) == (want.active, want.points, want.max_depth,
                                                                     want.residual)


# ---------------------------------------------------------------- the pymunk build


def _reference_reset(self, start):
    """``PymunkFoam.reset`` as it was: a pymunk object per spring, one ``space.add``."""
    import math

    import pymunk

    from grc.backends.sim import lattice as lt
    from grc.backends.sim import pymunk_foam as pf

    s, foam = self.s, self.foam
    space = pymunk.Space()
    space.iterations = s.iterations
    space.gravity = (0.0, 0.0)
    space.damping = pf.SPACE_DAMPING
    if s.sleeping:
        space.sleep_time_threshold = s.sleep_time
        space.idle_speed_threshold = s.settle_speed * lt.MM_PER_M
    area = self.spacing**2
    mass = lt.MASS_PER_MM2 * area
    particle_filter = pymunk.ShapeFilter(categories=pf._CONTACT, mask=pf._ROBOT)
    bodies, parts = [], []
    for x, y in foam.rest.tolist():
        body = pymunk.Body(mass, math.inf)
        body.position = (x, y)
        shape = pymunk.Circle(body, self.radius)
        shape.filter = particle_filter
        shape.friction = s.friction
        shape.elasticity = 0.0
        parts += (body, shape)
        bodies.append(body)
    k_anchor = (lt.ANCHOR_K_PER_MM2 * area * foam.stiffness[foam.block]).tolist()
    c_anchor = (lt.ANCHOR_DAMPING_PER_MM2 * area * foam.damping[foam.block]).tolist()
    static = space.static_body
    parts += [pymunk.DampedSpring(body, static, (0, 0), rest, 0.0, k, c)
              for body, rest, k, c in zip(bodies, map(tuple, foam.rest.tolist()), k_anchor, c_anchor)]
    for pairs, k in ((foam.structural, lt.K_STRUCTURAL), (foam.shear, lt.K_SHEAR)):
        if not len(pairs):
            continue
        pairs = np.asarray(pairs)
        lengths = [float(np.linalg.norm(foam.rest[i] - foam.rest[j])) for i, j in pairs]
        owner = foam.block[pairs[:, 0]]
        stiffness = (k * foam.stiffness[owner]).tolist()
        damping = (lt.SPRING_DAMPING * foam.damping[owner]).tolist()
        parts += [pymunk.DampedSpring(bodies[i], bodies[j], (0, 0), (0, 0), length, ks, cs)
                  for (i, j), length, ks, cs in zip(pairs.tolist(), lengths, stiffness, damping)]
    space.add(*parts)
    robot = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
    robot.position = (float(start[0]), float(start[1]))
    robot.angle = float(start[2])
    space.add(robot)
    for piece in self.pieces:
        shape = pymunk.Poly(robot, [tuple(map(float, v)) for v in piece])
        shape.filter = pymunk.ShapeFilter(categories=pf._ROBOT, mask=pf._CONTACT)
        shape.friction = 1.0
        shape.elasticity = 0.0
        space.add(shape)
    self.space, self.robot, self.particles = space, robot, _PymunkParticles(bodies, space)
    self.index = {body.id: i for i, body in enumerate(bodies)}
    self.ids = None
    self.buffer = pymunk.batch.Buffer()
    self.speeds = pf.Speeds(space)  # the guard's reader (tested against the batch API below)
    if s.sleeping:
        for sl in foam.slices:
            members = bodies[sl]
            if members:
                members[0].sleep()
                for m in members[1:]:
                    m.sleep_with_group(members[0])
    return self._settle() * self.dt


class _PymunkParticles:
    """``Particles``' interface over pymunk bodies (the reference build's glue, as it was)."""

    def __init__(self, bodies, space):
        self.bodies, self.springs = bodies, len(space.constraints)

    def __len__(self):
        return len(self.bodies)

    def place(self, which, where):
        for i, p in zip(which, where):
            b = self.bodies[i]
            b.position = (p[0], p[1])
            b.velocity = (0.0, 0.0)


def _pushes(backend, plan, seed):
    """Particle positions and reached poses along the quick scenario's planned path."""
    backend.reset(seed)
    out = [backend._engine.positions().tobytes()]
    for state in plan.states[1:]:
        out.append(backend.move_to(state).tobytes())
        out.append(backend._engine.positions().tobytes())
    return out


@pytest.mark.parametrize("name", ["quick", "paper"])
def test_the_chipmunk_built_foam_simulates_as_pymunk_objects_do(monkeypatch, name):
    """Bit for bit: the foam built in chipmunk directly (``Particles``) moves as the build
    with a pymunk object per body, circle and spring did, along the scenario's planned
    path (contacts, sleeping, the glue); a second reset is the first. The paper path's
    deep passage 3 is where the order of the build shows: adding the circles in reverse
    changes the particles from state ~100 on (the quick path does not see it)."""
    from grc.backends import load_scenario, make_backend
    from grc.backends.sim import pymunk_foam
    from grc.plan import plan_scenario

    scenario = load_scenario(str(Path(QUICK).with_name(f"{name}.yaml")))
    plan = plan_scenario(scenario)
    backend = make_backend("sim", scenario)
    fast = _pushes(backend, plan, 3)
    again = _pushes(backend, plan, 3) if name == "quick" else fast  # the old space goes as the new one comes
    n_springs = backend._engine.particles.springs
    backend.close()
    monkeypatch.setattr(pymunk_foam.PymunkFoam, "reset", _reference_reset)
    backend = make_backend("sim", scenario)
    reference = _pushes(backend, plan, 3)
    assert n_springs == backend._engine.particles.springs > 0
    backend.close()
    assert fast == reference and again == reference
    assert len(set(reference[0::2])) > 3  # the foam did move


def test_particles_leave_the_space_before_it_goes():
    """Deleting ``Particles`` takes its springs, circles and bodies out of the space
    (which it keeps alive), then frees them: the space steps on, empty, and its own
    free meets nothing that is gone."""
    import gc

    import pymunk

    from grc.backends.sim.pymunk_foam import BuildPlan, Particles, _ffi, _lib

    def count(each, callback, space):
        found = []
        each(space._space, callback, _ffi.new_handle(found))
        return len(found)

    def contents(space):
        return (count(_lib.cpSpaceEachBody, _lib.ext_cpSpaceBodyIteratorFunc, space),
                count(_lib.cpSpaceEachShape, _lib.ext_cpSpaceShapeIteratorFunc, space),
                count(_lib.cpSpaceEachConstraint, _lib.ext_cpSpaceConstraintIteratorFunc, space))

    space = pymunk.Space()
    plan = BuildPlan(1.0, [(0.0, 0.0), (3.0, 0.0), (0.0, 3.0)], [0, 1, 2], [1, 2, -1],
                     [(0.0, 0.0), (0.0, 0.0), (5.0, 5.0)], [1.0, 1.0, 0.0], [1.0] * 3, [0.1] * 3)
    particles = Particles(space, plan, 0.5, pymunk.ShapeFilter(), 0.5)
    assert len(particles) == 3 and particles.springs == 3
    assert contents(space)[1:] == (3, 3)
    for _ in range(3):
        space.step(0.01)
    buf = pymunk.batch.Buffer()
    pymunk.batch.get_space_bodies(space, pymunk.batch.BodyFields.BODY_ID | pymunk.batch.BodyFields.POSITION, buf)
    ids = sorted(memoryview(buf.int_buf()).cast("P").tolist())
    assert [i for i in ids if i <= 3] == [1, 2, 3] == list(particles.ids())  # index + 1 (and the static body)
    particles.place([2], [[7.0, 8.0]])
    space.step(0.01)
    del particles
    gc.collect()
    assert contents(space)[1:] == (0, 0) and contents(space)[0] <= 1
    space.step(0.01)  # nothing dangles
    del space
    gc.collect()


def test_a_cached_foam_is_the_built_one_read_only_and_only_for_equal_inputs():
    import pytest

    from grc.backends.sim.backend import FoamCache
    from grc.backends.sim.lattice import build_foam
    scenario, _ = _quick()
    world = scenario.real
    cache = FoamCache(size=2)
    foam = cache.get(world, 10.0, 2.5)
    assert cache.get(pickle_copy(world), 10.0, 2.5) is foam and (cache.hits, cache.misses) == (1, 1)
    fresh = build_foam(world, 10.0, 2.5)
    for f in dataclasses.fields(fresh):
        got, want = getattr(foam, f.name), getattr(fresh, f.name)
        for g, w in zip(got, want) if isinstance(want, tuple) else [(got, want)]:
            if isinstance(w, np.ndarray):
                assert g.dtype == w.dtype and g.tobytes() == w.tobytes()
            else:
                assert g == w
    with pytest.raises(ValueError):
        foam.rest[0, 0] = 1.0  # shared between backends: nobody writes
    with pytest.raises(ValueError):
        foam.outline_w[0][0, 0] = 1.0
    assert cache.get(world, 7.5, 2.5) is not foam  # another spacing
    assert cache.get(world, 10.0, 2.0) is not foam  # another radius
    first = world.deformable_blocks()[0]
    shifted = dataclasses.replace(first, polygon=np.asarray(first.polygon) + [0.001, 0.0])
    moved = world.with_blocks([shifted if b is first else b for b in world.blocks])
    other = cache.get(moved, 10.0, 2.5)
    assert other is not foam and not np.array_equal(other.rest, foam.rest)
    assert cache.misses == 4 and len(cache._foams) == 2  # the oldest were evicted


def pickle_copy(value):
    """An equal object that is not the same one."""
    import pickle

    return pickle.loads(pickle.dumps(value))


@given(arrays(np.float64, st.integers(0, 40).map(lambda n: 2 * n),
              elements=st.floats(allow_nan=True, allow_infinity=True, width=64)))
def test_fastest_speed_is_the_guards_expression(v):
    from grc.backends.sim.pymunk_foam import fastest_speed

    with np.errstate(over="ignore", invalid="ignore"):  # huge speeds overflow to inf: still a speed
        want = float(np.sqrt(np.max(v[0::2] ** 2 + v[1::2] ** 2))) if len(v) else 0.0
        got = fastest_speed(v)
    assert (np.isnan(got) and np.isnan(want)) or got == want


def test_the_speed_reader_reads_what_the_batch_api_reads():
    import pymunk
    import pymunk.batch

    from grc.backends.sim.pymunk_foam import Speeds

    space = pymunk.Space()
    rng = np.random.default_rng(5)
    for _ in range(50):
        body = pymunk.Body(1.0, float("inf"))
        body.velocity = tuple(rng.normal(0, 100, 2))
        space.add(body)
    speeds = Speeds(space)
    for _ in range(3):  # reused: no stale values are kept
        space.step(0.01)
        buf = pymunk.batch.Buffer()
        pymunk.batch.get_space_bodies(space, pymunk.batch.BodyFields.VELOCITY, buf)
        assert speeds.velocities().tobytes() == bytes(buf.float_buf()) and len(speeds.velocities()) == 100
