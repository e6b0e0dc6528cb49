"""The XPBD foam (grc.backends.sim.xpbd): mesh invariants, range, recovery, physics, contract.

Geometry in mm. The standard push: one 80 x 80 mm block below the robot, its far edge
pinned (the research notes' test), the L robot's 80 mm flat edge pushed in.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from grc.backends.sim.xpbd import (
    FoamMaterial,
    XpbdFoam,
    XpbdSettings,
    build_mesh,
    contact,
    mesh_block,
)
from grc.backends.sim.xpbd.mesh import (
    boundary_distance,
    inside,
    signed_area,
    triangle_areas,
)
from grc.core.errors import BackendError

ROBOT = np.array([[-0.055, -0.020], [0.025, -0.020], [0.025, 0.060], [-0.015, 0.060], [-0.015, 0.020],
                  [-0.055, 0.020]]) * 1000.0
E_PA = 30e3
HEIGHT = 50.0
# The robot at (15, 0, 0) has its 80 mm flat edge at y = -20 over x in [-40, 40].
PUSH_BLOCK = np.array([[-40.0, -100.0], [40.0, -100.0], [40.0, -20.0], [-40.0, -20.0]])
PUSH_START = np.array([15.0, 0.0, 0.0])
PENETRATION_TOL = 0.01  # mm: vertices are put 1e-3 mm outside the robot
BONDED = 1.0  # glue: a block bonded over its footprint, k = 3 mu / H (solver.base_shear_stiffness)
# The glue before round 5: a third of the bonded foundation, its force not capped.
SOFT_LINEAR = FoamMaterial(glue=1.0 / 3.0, glue_strain=np.inf)
UNCAPPED = FoamMaterial(glue_strain=np.inf)  # bonded, the force growing without bound
FEW = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def penetration(engine: XpbdFoam) -> float:
    """Deepest vertex inside the robot polygon, mm (0 if none)."""
    x, robot = engine.positions(), engine.robot_polygon()
    ins = inside(x, robot)
    return float(boundary_distance(x[ins], robot).max()) if ins.any() else 0.0


def block_overlap(engine: XpbdFoam) -> float:
    """Deepest boundary vertex of one block inside another block's outline, mm."""
    outlines, worst = engine.outlines(), 0.0
    for a, oa in enumerate(outlines):
        for b, ob in enumerate(outlines):
            if a != b:
                ins = inside(oa, ob)
                if ins.any():
                    worst = max(worst, float(boundary_distance(oa[ins], ob).max()))
    return worst


def _left_of(u: np.ndarray, v: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Twice the signed area of each triangle ``(u, v, p)``: > 0 where ``p`` is left of ``u -> v``."""
    return (v[:, 0] - u[:, 0]) * (p[1] - u[:, 1]) - (v[:, 1] - u[:, 1]) * (p[0] - u[:, 0])


def self_overlap(engine: XpbdFoam) -> float:
    """Deepest boundary vertex inside a triangle of its own block that is not one of its
    own (the surface folded over itself), mm: its distance to the nearest boundary edge
    not its own; 0 if none."""
    x, worst = engine.positions(), 0.0
    for b, loop in enumerate(engine.boundary_loops):
        tris = engine.triangles[engine.mesh.tri_block == b]
        a, c, d = x[tris[:, 0]], x[tris[:, 1]], x[tris[:, 2]]
        for k, i in enumerate(loop):
            p = x[i]
            foreign = (~np.any(tris == i, axis=1) & (_left_of(a, c, p) > 0) & (_left_of(c, d, p) > 0)
                       & (_left_of(d, a, p) > 0))
            if foreign.any():
                # The outline without vertex i's two edges: the polyline from loop[k + 1] round to loop[k - 1].
                rest_of_loop = x[np.roll(loop, -(k + 1))[:-1]]
                e0, e1 = rest_of_loop[:-1], rest_of_loop[1:]
                t = np.clip(np.einsum("kd,kd->k", p - e0, e1 - e0) / np.einsum("kd,kd->k", e1 - e0, e1 - e0), 0, 1)
                worst = max(worst, float(np.linalg.norm(e0 + t[:, None] * (e1 - e0) - p, axis=1).min()))
    return worst


def residual(engine: XpbdFoam) -> float:
    """Largest vertex distance from rest, mm."""
    return float(np.linalg.norm(engine.positions() - engine.rest, axis=1).max())


def assert_sound(engine: XpbdFoam) -> None:
    """Finite, no inverted triangle, nothing inside the robot."""
    x = engine.positions()
    assert np.all(np.isfinite(x))
    assert engine.signed_areas().min() > 0.0
    assert penetration(engine) < PENETRATION_TOL


def push_engine(material: FoamMaterial | None = None, x: float = 15.0) -> XpbdFoam:
    """The standard push block, far edge pinned, robot reset at ``(x, 0, 0)``."""
    engine = XpbdFoam([PUSH_BLOCK], material or FoamMaterial(), ROBOT)
    engine.pin(np.abs(engine.rest[:, 1] + 100.0) < 1e-9)
    engine.reset(np.array([x, 0.0, 0.0]))
    return engine


# --------------------------------------------------------------------------- mesh


@FEW
@given(w=st.floats(30, 200), h=st.floats(30, 200), jitter=st.lists(st.floats(-2, 2), min_size=8, max_size=8))
def test_mesh_fills_the_polygon_with_ccw_triangles(w, h, jitter):
    j = np.array(jitter).reshape(4, 2)
    poly = np.array([[0, 0], [w, 0], [w, h], [0, h]]) + j
    m = mesh_block(poly, 10.0)
    areas = triangle_areas(m.rest, m.triangles)
    assert areas.min() > 0.05 * 100.0  # no slivers: a tenth of half a 10 mm cell
    assert np.isclose(areas.sum(), signed_area(poly), rtol=1e-9)
    assert np.isclose(signed_area(m.rest[m.loop]), signed_area(poly), rtol=1e-9)  # the loop is the outline, CCW
    assert boundary_distance(m.rest[len(m.loop):], poly).min() > 4.0  # interior vertices well inside
    used = np.zeros(len(m.rest), dtype=bool)
    used[m.triangles.ravel()] = True
    assert used.all()
    # The skin: per boundary edge loop[j] -> loop[j + 1], the mesh triangle on it (a, b, c).
    assert m.skin[:, :2].tolist() == np.stack([m.loop, np.roll(m.loop, -1)], axis=1).tolist()
    triangles = {tuple(np.roll(t, r).tolist()) for t in m.triangles for r in range(3)}
    assert all(tuple(row) in triangles for row in m.skin.tolist())


def test_mesh_of_a_concave_block_keeps_triangles_inside():
    poly = np.array([[0, 0], [80, 0], [80, 80], [40, 80], [40, 40], [0, 40]], dtype=float)
    m = mesh_block(poly, 10.0)
    assert inside(m.rest[m.triangles].mean(axis=1), poly).all()
    assert np.isclose(triangle_areas(m.rest, m.triangles).sum(), signed_area(poly))


def test_build_mesh_concatenates_blocks_with_global_indices():
    a = np.array([[0, 0], [80, 0], [80, 80], [0, 80]], dtype=float)
    m = build_mesh([a, a + [90, 0]], 10.0)
    assert m.vertex_ptr.tolist() == [0, 81, 162]
    assert set(m.block[m.triangles[m.tri_block == 1]].ravel().tolist()) == {1}
    assert np.allclose(m.rest[m.loops[1]], m.rest[m.loops[0]] + [90, 0])


# --------------------------------------------------------------------------- range


@pytest.fixture(scope="module")
def push_series():
    """Push the flat edge 5..50 mm into the pinned block, settling at each depth (the
    reaction 5 substeps after a move is below equilibrium, the more so the deeper: 79
    against 102 N at 50 mm), then withdraw and settle."""
    engine = push_engine()
    rows = []
    for depth in range(5, 55, 5):
        engine.move(np.array([15.0, -float(depth)]), 0.0, 1)
        engine.settle(200)
        rows.append({"depth": depth, "force": float(engine.reaction_force()[1]), "area": engine.displaced_area(),
                     "min_area": float(engine.signed_areas().min()), "penetration": penetration(engine),
                     "finite": bool(np.all(np.isfinite(engine.positions())))})
    for y in range(45, -25, -5):
        engine.move(np.array([15.0, -float(y)]), 0.0, 1)
    engine.settle(100)
    return rows, residual(engine)


def test_push_to_50mm_is_stable(push_series):
    rows, _ = push_series
    for r in rows:
        assert r["finite"], r
        assert r["min_area"] > 0.0, r
        assert r["penetration"] < PENETRATION_TOL, r


def test_reaction_and_displaced_area_grow_with_depth(push_series):
    rows, _ = push_series
    force = [r["force"] for r in rows]
    area = [r["area"] for r in rows]
    assert np.all(np.diff(force) > 0), force
    assert np.all(np.diff(area) > 0), area
    # The footprint sets the displaced area: 80 mm x depth, less what bulges back.
    for r in rows:
        assert 0.7 * 80 * r["depth"] < r["area"] < 80 * r["depth"], r


def test_push_recovers_once_the_robot_leaves(push_series):
    _, left = push_series
    assert left < 1.0


@FEW
@given(depth=st.floats(10, 50), offset=st.floats(-40, 40))
def test_any_push_up_to_50mm_is_stable_and_recovers(depth, offset):
    """Full-width and corner pushes (the robot's edge offset sideways)."""
    engine = push_engine(x=15.0 + offset)
    steps = np.r_[np.arange(5.0, depth, 5.0), depth]
    for d in steps:
        engine.move(np.array([15.0 + offset, -d]), 0.0, 1)
        assert_sound(engine)
    assert engine.reaction_force()[1] > 0
    engine.move(np.array([15.0 + offset, 20.0]), 0.0, 1)
    engine.settle(100)
    assert residual(engine) < 1.0


@pytest.mark.parametrize("depth", [2.0, 4.0, 6.0, 12.0])
def test_a_corner_cannot_slip_between_surface_vertices(depth):
    """A diamond's corner pushed into the block's face midway between two surface
    vertices (10 mm apart): the face is dented ahead of it (no tunnelling), even at
    depths where no vertex is inside the robot yet."""
    diamond = np.array([[0.0, -20.0], [20.0, 0.0], [0.0, 20.0], [-20.0, 0.0]])
    engine = XpbdFoam([PUSH_BLOCK], FoamMaterial(), diamond)
    engine.pin(np.abs(engine.rest[:, 1] + 100.0) < 1e-9)
    engine.reset(np.array([5.0, 5.0, 0.0]))
    for y in np.r_[np.arange(0.0, -depth, -1.0), -depth]:
        engine.move(np.array([5.0, y]), 0.0, 1)
    corner = np.array([[5.0, -20.0 - depth]])
    outline = engine.outlines()[0]
    assert not inside(corner, outline)[0] or boundary_distance(corner, outline)[0] < 0.1
    assert engine.reaction_force()[1] > 0.1  # N
    assert_sound(engine)


def drag_through_gap(settings: XpbdSettings | None = None) -> tuple[list[dict], float]:
    """The 80 mm robot dragged through a 10 mm gap between two 80 x 80 mm glued blocks:
    per move the soundness figures, then the residual once settled."""
    a = np.array([[-85.0, 0.0], [-5.0, 0.0], [-5.0, 80.0], [-85.0, 80.0]])
    engine = XpbdFoam([a, a + [90.0, 0.0]], FoamMaterial(), ROBOT, settings or XpbdSettings())
    engine.reset(np.array([15.0, -70.0, 0.0]))  # the L centred on the gap, below the blocks
    rows = []
    for y in np.arange(-65.0, 155.0, 5.0):
        engine.move(np.array([15.0, y]), 0.0, 1)
        rows.append({"y": y, "min_area": float(engine.signed_areas().min()), "penetration": penetration(engine),
                     "overlap": block_overlap(engine), "area": engine.displaced_area(),
                     "self_overlap": self_overlap(engine), "finite": bool(np.all(np.isfinite(engine.positions())))})
    engine.settle(400)
    return rows, residual(engine)


@pytest.fixture(scope="module")
def gap_run():
    return drag_through_gap()


def test_gap_drag_survives(gap_run):
    rows, _ = gap_run
    for r in rows:
        assert r["finite"], r
        assert r["min_area"] > 0.0, r
        assert r["penetration"] < PENETRATION_TOL, r
        assert r["overlap"] < 0.5, r  # blocks touch, they do not pass through each other
    assert max(r["area"] for r in rows) > 1000.0  # the robot really crushed foam on its way


def test_gap_recovers(gap_run):
    _, left = gap_run
    assert left < 1.0


def test_the_gap_drag_does_not_fold_the_surface_into_its_block(gap_run):
    """With the capped bonded glue no boundary vertex of the gap drag ends inside its own
    block (measured 0 mm, with or without self-contact); the glue before (a third of it,
    linear) left them up to 2.7 mm inside (5 of 44 moves), 3.6 mm without self-contact."""
    rows, _ = gap_run
    assert max(r["self_overlap"] for r in rows) < 1.0


def test_self_contact_keeps_a_wandering_surface_out_of_its_block():
    """Random walks through the gap (``random_gap_walk``, seeds 0-4): with self-contact
    no boundary vertex ends a move 1 mm inside its own block (measured 0.19 mm at most);
    testing the skin triangles only, the folds the robot's corners make go up to 6.2 mm
    (a vertex carried past a skin triangle into the interior within one iteration);
    without self-contact more moves end with the outline crossing itself."""
    walks = lambda settings: [d for seed in range(5) for d in random_gap_walk(seed, settings, depths=True)[1]]  # noqa: E731
    on, skin_only, off = (walks(XpbdSettings(**kw)) for kw in ({}, {"deep_self_contact": False},
                                                                 {"self_contact": False}))
    assert max(on) < 1.0
    assert max(skin_only) > 3.0
    assert sum(d > 0 for d in on) < sum(d > 0 for d in off)


def run_deep_self_contact(engine: XpbdFoam, x: np.ndarray) -> int:
    """One pass of ``contact.self_contact_deep`` over block 0 at positions ``x`` (changed
    in place); the corrections made."""
    mesh = engine.mesh
    return contact.self_contact_deep(x, engine._w, mesh.loop_ptr, mesh.loop_idx, mesh.triangles, mesh.tri_ptr,
                                     np.array([0]), 10.0)


def test_deep_self_contact_pushes_a_vertex_out_of_the_interior():
    """A boundary vertex planted 15 mm deep in its block (inside an interior triangle, no
    skin triangle near) is pushed out through the nearest boundary edge not its own by
    one pass; the block at rest, and jittered by up to 2 mm, is left alone."""
    engine = XpbdFoam([PUSH_BLOCK], FoamMaterial(), ROBOT)
    x = engine.rest.copy()
    assert run_deep_self_contact(engine, x) == 0 and np.array_equal(x, engine.rest)
    jittered = engine.rest + np.random.default_rng(5).uniform(-2.0, 2.0, engine.rest.shape)
    before = jittered.copy()
    assert run_deep_self_contact(engine, jittered) == 0 and np.array_equal(jittered, before)
    loop = engine.boundary_loops[0]
    i = int(loop[np.argmin(np.linalg.norm(engine.rest[loop] - [0.0, -20.0], axis=1))])  # mid top face
    x[i] = [3.0, -57.0]  # 37 mm below the top face, 43 above the bottom, 37 from a side
    engine._x = x
    assert self_overlap(engine) > 15.0
    assert run_deep_self_contact(engine, x) == 1
    assert np.all(np.isfinite(x))
    assert self_overlap(engine) < 0.01  # at the surface (the edge moved in by its share)


def run_self_contact(engine: XpbdFoam, x: np.ndarray, work: int = 100) -> int:
    """One self-contact pass over block 0 of ``engine`` at positions ``x`` (changed in
    place), with scratch space for loops of ``work`` edges; the corrections made."""
    mesh = engine.mesh
    return contact.self_contact(x, engine._w, mesh.loop_ptr, mesh.loop_idx, mesh.skin, np.array([0]), 10.0,
                                contact.self_contact_work(work))


@pytest.mark.parametrize("work", [1, 100])
def test_self_contact_pushes_a_folded_vertex_back_out(work):
    """A boundary vertex planted inside the skin triangle of a boundary edge three edges
    away (3.3 mm deep) is pushed most of the way back out by one pass (its own stretched
    triangles then hold other boundary vertices, which push back: iterations finish it);
    at rest nothing is touched. Scratch space too small for the block (``work = 1``)
    gives the same result (the kernel allocates what it lacks)."""
    engine = XpbdFoam([PUSH_BLOCK], FoamMaterial(), ROBOT)
    mesh = engine.mesh
    x = engine.rest.copy()
    assert run_self_contact(engine, x, work) == 0
    assert np.array_equal(x, engine.rest)
    i, (a, b, c) = mesh.loops[0][3], mesh.skin[6]
    x[i] = (x[a] + x[b] + x[c]) / 3.0
    engine._x = x
    before = self_overlap(engine)
    assert before > 3.0
    assert run_self_contact(engine, x, work) >= 1
    assert np.all(np.isfinite(x))
    assert self_overlap(engine) < 0.2 * before
    again = engine.rest.copy()
    again[i] = (again[a] + again[b] + again[c]) / 3.0
    run_self_contact(engine, again, 100)
    assert np.array_equal(again, x)


@FEW
@given(jitter=st.floats(0.0, 2.0), seed=st.integers(0, 2**16))
def test_self_contact_leaves_an_unfolded_block_alone(jitter, seed):
    """Every vertex moved up to 2 mm (a fifth of an element: nothing folds): no correction."""
    engine = XpbdFoam([PUSH_BLOCK], FoamMaterial(), ROBOT)
    x = engine.rest + np.random.default_rng(seed).uniform(-jitter, jitter, engine.rest.shape)
    before = x.copy()
    assert run_self_contact(engine, x) == 0
    assert np.array_equal(x, before)


@FEW
@given(steps=st.lists(st.tuples(st.floats(-5, 5), st.floats(-1, 6), st.floats(-0.15, 0.15)), min_size=20,
                      max_size=45))
def test_a_wandering_turning_robot_in_the_gap_keeps_the_foam_sound(steps):
    """Random moves through the 10 mm gap, the robot up to 8 mm off centre (its sides
    up to 43 mm into the blocks) and turned up to 0.2 rad: sound after every move;
    it then turns straight, leaves, and the foam recovers."""
    a = np.array([[-85.0, 0.0], [-5.0, 0.0], [-5.0, 80.0], [-85.0, 80.0]])
    engine = XpbdFoam([a, a + [90.0, 0.0]], FoamMaterial(), ROBOT)
    pose = np.array([15.0, -60.0, 0.0])
    engine.reset(pose)
    for dx, dy, dth in steps:
        goal = pose + [dx, dy, dth]
        goal[0], goal[2] = np.clip(goal[0], 7.0, 23.0), np.clip(goal[2], -0.2, 0.2)
        engine.move(goal[:2], goal[2] - pose[2], 1)
        pose = engine.pose()
        assert_sound(engine)
        assert block_overlap(engine) < 0.5
    while abs(pose[2]) > 1e-9:
        engine.move(pose[:2], float(np.clip(-pose[2], -0.05, 0.05)), 1)
        pose = engine.pose()
    engine.move(np.array([15.0, pose[1]]), 0.0, 1)
    for y in np.arange(pose[1] + 5.0, 200.0, 5.0):
        engine.move(np.array([15.0, y]), 0.0, 1)
        assert_sound(engine)
    engine.settle(400)
    assert residual(engine) < 1.0


def random_gap_walk(seed: int, settings: XpbdSettings, material: FoamMaterial = FoamMaterial(),
                    depths: bool = False):
    """45 random moves through the 10 mm gap, up to 10 mm off centre and turned up to
    0.3 rad; then straight, out of the gap, settled. Returns ``(faults, per-move
    self-overlaps)`` (those only with ``depths``), where ``faults`` lists what made the
    walk fold or fling (``walk_faults``), empty when it stayed sound."""
    rng = np.random.default_rng(seed)
    a = np.array([[-85.0, 0.0], [-5.0, 0.0], [-5.0, 80.0], [-85.0, 80.0]])
    engine = XpbdFoam([a, a + [90.0, 0.0]], material, ROBOT, settings)
    pose = np.array([15.0, -60.0, 0.0])
    faults: list[str] = []
    overlaps: list[float] = []

    def moved(goal, turn) -> bool:
        try:
            engine.move(goal, turn, 1)
        except BackendError as e:  # flung past max_displacement, or not finite
            faults.append(str(e))
            return False
        faults.extend(walk_faults(engine))
        if depths:
            overlaps.append(self_overlap(engine))
        return True

    engine.reset(pose)
    for _ in range(45):
        goal = pose + [rng.uniform(-5, 5), rng.uniform(-1, 6), rng.uniform(-0.15, 0.15)]
        goal[0], goal[2] = np.clip(goal[0], 5.0, 25.0), np.clip(goal[2], -0.3, 0.3)
        if not moved(goal[:2], goal[2] - pose[2]):
            return faults, overlaps
        pose = engine.pose()
    while abs(pose[2]) > 1e-9:
        if not moved(pose[:2], float(np.clip(-pose[2], -0.05, 0.05))):
            return faults, overlaps
        pose = engine.pose()
    for y in np.r_[pose[1], np.arange(pose[1] + 5.0, 200.0, 5.0)]:
        if not moved(np.array([15.0, y]), 0.0):
            return faults, overlaps
    engine.settle(400)
    if residual(engine) >= 1.0:
        faults.append(f"{residual(engine):.1f} mm from rest once settled")
    return faults, overlaps


def walk_faults(engine: XpbdFoam) -> list[str]:
    """What is unsound after a move: a triangle inverted (a fold), a vertex inside the
    robot, one block 0.5 mm or more inside another."""
    faults = []
    if engine.signed_areas().min() <= 0.0:
        faults.append(f"{int((engine.signed_areas() <= 0).sum())} triangles inverted")
    if penetration(engine) >= PENETRATION_TOL:
        faults.append(f"{penetration(engine):.2f} mm inside the robot")
    if block_overlap(engine) >= 0.5:
        faults.append(f"blocks {block_overlap(engine):.1f} mm into each other")
    return faults


@pytest.mark.parametrize("seeds", [range(0, 10), range(10, 20), range(20, 30), range(30, 40)])
def test_random_walks_through_the_gap_neither_fold_nor_fling(seeds):
    """The glue's robustness criterion: of 40 random walks through the 10 mm gap none
    folds or flings a vertex: after every move no triangle inverted, nothing inside the
    robot, no block 0.5 mm into the other, no vertex past ``max_displacement`` (200 mm,
    the engine stops), and < 1 mm from rest once the robot has left and the foam
    settled. Measured 0 of 240 (seeds 0-239); with the bonded glue not capped
    (``glue_strain = inf``) 24 of 40 fail, with the glue before (a third, linear) 0 of 160."""
    failed = {seed: f for seed in seeds if (f := random_gap_walk(seed, XpbdSettings())[0])}
    assert not failed


def test_the_uncapped_bonded_glue_folds_and_flings_random_walks():
    """Why the glue's force is capped: bonded and linear, 24 of 40 walks fold or fling,
    also with 8 untangling passes and self-contact past the skin: seed 1 (6 triangles
    inverted, 28 mm left folded once settled), 2 (2 inverted in passing), 3 (a vertex
    flung 844 mm)."""
    for seed in (1, 2, 3):
        assert random_gap_walk(seed, XpbdSettings(), UNCAPPED)[0], seed
        assert not random_gap_walk(seed, XpbdSettings())[0], seed


def test_self_contact_undoes_the_fold_a_random_walk_left():
    """With the glue before (a third of the bonded one, linear), of 120 such walks (seeds
    1000-1119) one stayed folded without self-contact (seed 1091: 53 mm left, the
    outline crossing itself) and none with it (a triangle inverted in passing, healed)."""
    settled = lambda faults: not any("once settled" in f for f in faults)  # noqa: E731
    assert settled(random_gap_walk(1091, XpbdSettings(max_untangle=2), SOFT_LINEAR)[0])
    assert not settled(random_gap_walk(1091, XpbdSettings(max_untangle=2, self_contact=False), SOFT_LINEAR)[0])


def test_squeezed_neighbours_touch_without_interpenetrating():
    """Pushing block A 60 mm sideways into its neighbour 10 mm away: A's far face
    reaches B and moves it; no boundary vertex ends inside the other block."""
    a = np.array([[0.0, 0.0], [80.0, 0.0], [80.0, 80.0], [0.0, 80.0]])
    engine = XpbdFoam([a, a + [90.0, 0.0]], FoamMaterial(), ROBOT)
    # Turned by +90 degrees the 80 mm flat edge faces +x at x = pose_x + 20, over y 0..80.
    engine.reset(np.array([-20.0, 55.0, np.pi / 2]))
    for push in range(5, 65, 5):
        engine.move(np.array([-20.0 + push, 55.0]), 0.0, 1)
        assert_sound(engine)
        assert block_overlap(engine) < 0.5
    b = engine.block == 1
    moved = np.linalg.norm(engine.positions()[b] - engine.rest[b], axis=1).max()
    assert moved > 5.0  # B was pushed by A, not passed through
    assert engine.positions()[engine.boundary_loops[0], 0].max() > 90.0  # A's far face is past B's rest face


def test_rotation_in_contact_is_resisted_and_stable():
    """Turn the robot +-0.3 rad while 20 mm deep: sound throughout, and the torque the
    foam puts on the robot falls as the robot turns up (it resists the turn)."""
    engine = push_engine()
    for d in (5.0, 10.0, 15.0, 20.0):
        engine.move(np.array([15.0, -d]), 0.0, 1)
    torque = {}
    for turn in [0.05] * 6 + [-0.05] * 12:
        engine.move(np.array([15.0, -20.0]), turn, 1)
        assert_sound(engine)
        torque[round(float(engine.pose()[2]), 2)] = engine.reaction_torque()
    assert np.isclose(engine.pose()[2], -0.3)
    assert torque[0.3] < torque[-0.3]


def test_plowing_carries_the_foam_ahead_of_a_flat_front():
    """The flat 80 mm edge (robot turned by pi) driven 100 mm into a 200 x 120 mm block
    with table friction: the foam ahead is carried, never left behind the front, and
    no vertex jumps ahead of the robot."""
    block = np.array([[-100.0, 0.0], [100.0, 0.0], [100.0, 120.0], [-100.0, 120.0]])
    engine = XpbdFoam([block], FoamMaterial(table_friction=0.5), ROBOT)
    engine.reset(np.array([-15.0, -20.0, np.pi]))  # front at y = 0 over x in [-40, 40]
    centre = np.abs(engine.rest[:, 0]) < 25.0
    prev = engine.positions()
    for front in range(5, 105, 5):
        engine.move(np.array([-15.0, -20.0 + front]), 0.0, 1)
        assert_sound(engine)
        x = engine.positions()
        caught = centre & (engine.rest[:, 1] <= front)
        assert np.all(x[caught, 1] >= front - PENETRATION_TOL)  # carried ahead of the front
        # Nothing outruns the robot: at most a vertex beside its corner bulging 1.2 mm
        # ahead of it (measured 6.17 mm in a 5 mm move).
        assert np.max(x[:, 1] - prev[:, 1]) < 5.0 + 1.5
        prev = x
    assert residual(engine) > 80.0  # plowed, not left in place


def carried_by_a_flat_front(table_friction: float) -> tuple[float, float]:
    """An unglued 120 x 120 mm block pushed 60 mm by the robot's flat 80 mm front: the
    mean advance of its far end (rest y > 90 mm), mm, and the reaction, N."""
    block = np.array([[-60.0, 0.0], [60.0, 0.0], [60.0, 120.0], [-60.0, 120.0]])
    engine = XpbdFoam([block], FoamMaterial(glue=0.0, table_friction=table_friction), ROBOT)
    engine.reset(np.array([-15.0, -20.0, np.pi]))  # front at y = 0 over x in [-40, 40]
    for front in range(5, 65, 5):
        engine.move(np.array([-15.0, -20.0 + front]), 0.0, 1)
        assert_sound(engine)
    far = engine.rest[:, 1] > 90.0
    return float((engine.positions() - engine.rest)[far, 1].mean()), float(-engine.reaction_force()[1])


def test_more_table_friction_carries_less_foam_ahead_of_a_flat_front():
    """Unglued foam: the more table friction, the less of it is carried ahead and the
    harder it pushes back (measured 27.8 / 21.5 / 0.25 mm, 60 / 67 / 94 N at mu 0 / 100 /
    1000). On the foam's real weight (30 kg/m^3, 50 mm high: 0.05 N for a whole 80 x 80
    mm block at mu = 0.5) friction moves nothing visible: 0.04 mm less carried."""
    (c0, f0), (c1, f1), (c2, f2) = (carried_by_a_flat_front(mu) for mu in (0.0, 100.0, 1000.0))
    assert c0 > c1 + 3.0 > c2 + 3.0
    assert f0 < f1 < f2
    real, _ = carried_by_a_flat_front(0.5)
    assert 0.0 <= c0 - real < 0.1


# --------------------------------------------------------------------------- physics


def column_modulus(width: float, length: float, e_pa: float, nu: float, friction: float, strain: float = 0.01) -> float:
    """Compress a ``width x length`` block (no glue, its ``y = 0`` edge pinned) by
    ``strain`` with a plate (the robot: a wide rectangle), on a frictionless table; settle; Pa from
    ``force / (strain * width * height)``."""
    block = np.array([[0.0, 0.0], [width, 0.0], [width, length], [0.0, length]])
    plate = np.array([[-100.0, 0.0], [width + 100.0, 0.0], [width + 100.0, 30.0], [-100.0, 30.0]])
    # No table friction either: at 1 % strain a 10 kPa column carries 0.2 N, and static
    # friction on its real weight can hold up to 0.05 N of that (uniaxial stress needs none).
    material = FoamMaterial(youngs_modulus=e_pa, poisson_ratio=nu, glue=0.0, friction=friction, table_friction=0.0)
    engine = XpbdFoam([block], material, plate)
    engine.pin(engine.rest[:, 1] < 1e-9)
    engine.reset(np.array([0.0, length, 0.0]))
    engine.move(np.array([0.0, length * (1.0 - strain)]), 0.0, 1)
    engine.settle(400)
    force_n = engine.reaction_force()[1]
    return force_n / (strain * width * 1e-3 * HEIGHT * 1e-3)


@FEW
@given(e_pa=st.floats(10e3, 100e3), nu=st.floats(0.0, 0.45))
def test_small_strain_stiffness_of_a_slender_column_is_e(e_pa, nu):
    """Plane stress with free lateral sides and a frictionless plate: uniaxial stress,
    the 2-D modulus is exactly E (4 mu (mu + lam) / (2 mu + lam) = E for the plane-stress
    lam). 40 x 160 mm: the pinned far edge restrains the sides only near it. 1 % strain;
    tolerance 4 % (hypothesis found 3.45 % at E = 10 kPa, nu = 0.44: the
    linear triangles stiffen (lock) as nu nears 0.5)."""
    assert column_modulus(40.0, 160.0, e_pa, nu, friction=0.0) == pytest.approx(e_pa, rel=0.04)


@pytest.mark.parametrize("nu", [0.3, 0.45])
def test_small_strain_stiffness_of_a_laterally_held_slab_is_e_over_1_minus_nu2(nu):
    """A wide, short slab (200 x 40 mm) between a bonded plate (friction 10) and a pinned
    edge cannot expand sideways except near its free ends: the modulus tends to
    ``2 mu + lam = E / (1 - nu^2)``; the free ends make it lower, never below E.
    Tolerance: within 7 % below ``E / (1 - nu^2)``, and above the slender value."""
    held = column_modulus(200.0, 40.0, E_PA, nu, friction=10.0)
    target = E_PA / (1.0 - nu**2)
    assert 0.93 * target < held < 1.005 * target
    assert held > 1.02 * column_modulus(40.0, 160.0, E_PA, nu, friction=0.0)


def test_push_without_glue_matches_the_small_strain_estimate():
    """10 mm (12.5 %) full-width push, no glue: force ~ E strain width height (15 N), 10 %."""
    engine = push_engine(FoamMaterial(glue=0.0))
    engine.move(np.array([15.0, -5.0]), 0.0, 1)
    engine.move(np.array([15.0, -10.0]), 0.0, 1)
    engine.settle(200)
    assert engine.reaction_force()[1] == pytest.approx(E_PA * 0.125 * 0.08 * 0.05, rel=0.10)


def test_energy_is_zero_and_stays_zero_at_rest():
    engine = push_engine(FoamMaterial(), x=15.0)
    engine.move(np.array([15.0, 30.0]), 0.0, 1)  # off the block (it touched at the start)
    engine.settle(300)
    assert engine.energy() < 1e-15  # J
    assert residual(engine) < 1e-9


def test_energy_does_not_grow_while_the_robot_holds_still():
    engine = push_engine()
    for d in (10.0, 20.0, 30.0):
        engine.move(np.array([15.0, -d]), 0.0, 1)
    energies = []
    for _ in range(50):
        engine.settle(40)
        energies.append(engine.energy())
    energies = np.array(energies)
    assert energies[0] > 0.1  # J: a 30 mm push stores real energy
    # 2,000 substeps held still: the energy falls to its constrained minimum and stays
    # there, no drift. Gauss-Seidel wobble below 5e-5 of it: a vertex at the robot's
    # corner, past the glue's reach (so the glue no longer stiffens it), chatters 0.035
    # mm between the corner and the edge contact (measured 2.3e-5 of the energy, period
    # 120 substeps; 5e-8 with the glue uncapped).
    assert energies[1:].max() <= energies[0]
    assert np.ptp(energies[5:]) < 5e-5 * energies[0]
    assert energies[-20:].max() <= energies[-40:-20].max()
    engine.move(np.array([15.0, 20.0]), 0.0, 1)
    engine.settle(200)
    assert engine.energy() < 1e-3 * energies[-1]


# --------------------------------------------------------------------------- contract


def test_engine_contract_and_determinism():
    engines = [XpbdFoam([PUSH_BLOCK], FoamMaterial(), ROBOT) for _ in range(2)]
    for engine in engines:
        t = engine.reset(PUSH_START)
        assert t >= 0.0
        spent = engine.move(np.array([20.0, -12.0]), 0.2, 7)
        assert spent > 0.0
        assert engine.pose() == pytest.approx([20.0, -12.0, 0.2])
        assert engine.positions().shape == engine.rest.shape
        assert len(engine.boundary_loops) == 1 and engine.triangles.shape[1] == 3
        assert set(np.unique(engine.block).tolist()) == {0}
    assert np.array_equal(engines[0].positions(), engines[1].positions())
    # positions() is a copy: changing it changes nothing
    p = engines[0].positions()
    p[:] = 0.0
    assert not np.array_equal(engines[0].positions(), p)


def test_far_blocks_are_not_simulated():
    far = PUSH_BLOCK + [1000.0, 0.0]
    engine = XpbdFoam([PUSH_BLOCK, far], FoamMaterial(), ROBOT)
    engine.reset(PUSH_START)
    engine.move(np.array([15.0, -20.0]), 0.0, 1)
    b = engine.block == 1
    assert np.array_equal(engine.positions()[b], engine.rest[b])
    assert residual(engine) > 10.0


def test_bad_input_is_a_backend_error():
    with pytest.raises(BackendError):
        XpbdFoam([PUSH_BLOCK], FoamMaterial(poisson_ratio=0.5), ROBOT)
    with pytest.raises(BackendError):
        XpbdFoam([PUSH_BLOCK], FoamMaterial(glue_strain=0.0), ROBOT)
    with pytest.raises(BackendError):
        XpbdFoam([PUSH_BLOCK, PUSH_BLOCK + 200], [FoamMaterial()], ROBOT)
    with pytest.raises(BackendError):
        XpbdFoam([PUSH_BLOCK], FoamMaterial(), ROBOT, XpbdSettings(j_min=0.0))
    with pytest.raises(BackendError):
        XpbdFoam([PUSH_BLOCK], FoamMaterial(), ROBOT, XpbdSettings(max_untangle=-1))
    engine = XpbdFoam([PUSH_BLOCK], FoamMaterial(), ROBOT)
    with pytest.raises(BackendError):
        engine.reset(np.array([0.0, 0.0]))
    engine.reset(PUSH_START)
    with pytest.raises(BackendError):
        engine.move(np.array([np.nan, 0.0]), 0.0, 1)


def test_health_reports_the_planted_faults_of_awake_blocks_only():
    """``health()``: a vertex planted inside the robot is the deepest, with its depth; a
    swapped pair of vertices inverts their triangles; a NaN makes it not finite; a
    block asleep is not looked at."""
    engine = push_engine()
    engine.move(np.array([15.0, -10.0]), 0.0, 1)
    h = engine.health()
    assert h.finite and h.worst >= 0 and h.displacement > 5.0 and h.inverted.tolist() == [0]
    assert h.depth < PENETRATION_TOL
    i = int(np.argmin(np.linalg.norm(engine.rest - [15.0, -25.0], axis=1)))  # 5 mm in from the flat edge (y = -30)
    engine._x[i] = [15.0, -25.0]
    h = engine.health()
    assert h.deepest == i and h.depth == pytest.approx(5.0, abs=1e-9)
    a, b, _ = engine.triangles[0]
    engine._x[a], engine._x[b] = engine._x[b].copy(), engine._x[a].copy()
    assert engine.health().inverted[0] >= 1
    engine._x[a, 0] = np.nan
    assert not engine.health().finite
    engine._awake[:] = False
    h = engine.health()
    assert h.worst == -1 and h.deepest == -1 and h.inverted.tolist() == [0] and not h.finite


def test_the_bonded_glue_needs_untangling_to_the_end():
    """With two untangling passes (the fixed number before round 5) the capped bonded
    glue folds 1 of 240 random walks (seed 180: a triangle inverted in passing); passes
    until the floor and the contacts find nothing (``max_untangle = 8``) keep all 240
    sound."""
    assert random_gap_walk(180, XpbdSettings(max_untangle=2))[0]
    assert not random_gap_walk(180, XpbdSettings())[0]


def rigidly_moved_energy(shift: np.ndarray, turn: float) -> tuple[float, XpbdFoam]:
    """A bonded 80 x 80 mm block (``glue = 1``), every vertex moved rigidly (turned by ``turn`` rad about
    the centroid, then shifted by ``shift`` mm): its energy, J (the triangles store none)."""
    engine = XpbdFoam([PUSH_BLOCK], FoamMaterial(glue=BONDED), ROBOT)
    centre = engine.rest.mean(axis=0)
    c, s_ = np.cos(turn), np.sin(turn)
    p = engine.rest - centre
    engine._x = centre + shift + p @ np.array([[c, s_], [-s_, c]])
    return engine.energy(), engine


@pytest.mark.parametrize("shift", [0.5, 2.0, 5.0, 10.0, 15.0, 40.0])
def test_a_rigid_shift_of_a_glued_block_costs_the_base_shear_of_its_footprint(shift):
    """Closed form of the glue (``solver.base_shear_stiffness``): a rigid shift ``d`` of a
    block bonded over its footprint ``A`` stores ``k A d^2 / 2``, ``k = 3 mu / H``, up to
    the reach ``r = glue_strain H / 3`` (10 mm), and beyond it ``k A r (d - r / 2)``: the
    force stays ``k A r`` (the base's shear plateau)."""
    energy, _ = rigidly_moved_energy(np.array([shift, 0.0]), 0.0)
    mu = E_PA / (2 * 1.3) * 1e-3  # kg / (mm s^2)
    k, r = 3 * mu / HEIGHT, 0.6 * HEIGHT / 3
    expected = 0.5 * k * 6400.0 * shift**2 if shift <= r else k * 6400.0 * r * (shift - 0.5 * r)
    assert energy == pytest.approx(expected * 1e-6, rel=1e-9)


def glue_pull(shift: float, strain: float) -> float:
    """How far one substep pulls a bonded 80 x 80 mm block back after a rigid shift of
    ``shift`` mm (at rest, the robot away: only the glue acts), mm."""
    engine = XpbdFoam([PUSH_BLOCK], FoamMaterial(glue_strain=strain), ROBOT)
    engine.reset(np.array([15.0, 300.0, 0.0]))
    engine._x = engine.rest + [shift, 0.0]
    engine._awake[:] = True
    engine.settle(1)
    return shift - float((engine.positions() - engine.rest)[:, 0].mean())


def test_the_glue_pulls_no_harder_beyond_its_reach():
    """The glue's force grows with the shift up to the reach (``glue_strain H / 3``, 10
    mm) and stays there: the pull of one substep at 5 mm is half that at 10 mm, at 20 and
    40 mm the same as at 10; uncapped it keeps growing (4x at 40 mm)."""
    at = {d: glue_pull(d, 0.6) for d in (5.0, 10.0, 20.0, 40.0)}
    assert at[5.0] == pytest.approx(0.5 * at[10.0], rel=0.02)
    assert at[20.0] == pytest.approx(at[10.0], rel=0.02) and at[40.0] == pytest.approx(at[10.0], rel=0.02)
    assert glue_pull(40.0, np.inf) == pytest.approx(4.0 * at[10.0], rel=0.02)


def test_a_rigid_turn_of_a_glued_block_costs_the_base_shear_of_its_polar_moment():
    """A turn ``theta`` about the centroid stores ``k J theta^2 / 2`` (small angle), ``J =
    A (a^2 + b^2) / 12`` of the 80 x 80 mm footprint; the vertices' lumped areas carry
    the polar moment to within 10 %."""
    theta = 0.01
    energy, _ = rigidly_moved_energy(np.zeros(2), theta)
    mu = E_PA / (2 * 1.3) * 1e-3
    polar = 6400.0 * (80.0**2 + 80.0**2) / 12.0
    assert energy == pytest.approx(0.5 * (3 * mu / HEIGHT) * polar * theta**2 * 1e-6, rel=0.10)


def decay_length(nu: float, height: float) -> float:
    """A glued 40 x 300 mm strip pushed 2 mm at its end by a frictionless plate, settled:
    the length over which the displacement along it falls by e, fitted over 20..140 mm
    from the plate, mm."""
    strip = np.array([[0.0, 0.0], [40.0, 0.0], [40.0, 300.0], [0.0, 300.0]])
    plate = np.array([[-100.0, -30.0], [140.0, -30.0], [140.0, 0.0], [-100.0, 0.0]])
    material = FoamMaterial(poisson_ratio=nu, friction=0.0, table_friction=0.0, glue=BONDED)
    engine = XpbdFoam([strip], material, plate, XpbdSettings(height=height))
    engine.reset(np.zeros(3))
    engine.move(np.array([0.0, 2.0]), 0.0, 1)
    engine.settle(400)
    y, u = engine.rest[:, 1], (engine.positions() - engine.rest)[:, 1]
    fit = (y >= 20.0) & (y <= 140.0)
    return -1.0 / np.polyfit(y[fit], np.log(np.maximum(u[fit], 1e-12)), 1)[0]


@pytest.mark.parametrize("nu, height", [(0.0, 50.0), (0.3, 50.0), (0.45, 50.0), (0.3, 30.0)])
def test_a_push_into_a_glued_strip_decays_over_the_base_shear_length(nu, height):
    """Closed form of the bonded block: a slender strip (uniaxial stress, modulus E) on a
    foundation ``k = 3 mu / H`` carries a push at its end as ``exp(-y / l)`` (``E H u'' =
    k u``), ``l = sqrt(E H / k) = H sqrt(2 (1 + nu) / 3)``: 41, 47, 49 mm at H = 50 mm
    (measured within 1 %). Tolerance 5 %."""
    expected = height * np.sqrt(2.0 * (1.0 + nu) / 3.0)
    assert decay_length(nu, height) == pytest.approx(expected, rel=0.05)
