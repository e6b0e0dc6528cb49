"""The quasi-static foam's contact solve: the vectorised solve is the per-particle loop it
replaced, bit for bit, and the equilibrium it finds keeps every particle a contact radius
outside the robot."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from grc.backends.sim.backend import SimBackend
from grc.backends.sim.quasistatic import QuasiStaticFoam
from grc.core.errors import BackendError
from grc.core.geometry import nearest_on_boundary, points_in_polygon, transform_points
from test_sim import QUIET, face, make_scenario, passage


def reference_solve_block(eng: QuasiStaticFoam, b: int, rest: np.ndarray, near: np.ndarray, body: np.ndarray):
    """The contact solve as it was written before it was vectorised: one constraint per
    particle in a dict, built and updated one particle at a time (the specification)."""

    def constraint(point, q, d, inside):
        if d < 1e-9:
            return np.array([0.0, 0.0, 0.0])
        n = (q - point) / d if inside else (point - q) / d
        sigma = -d if inside else d
        return np.array([n[0], n[1], eng.radius - sigma])

    r, kinv = eng.radius, eng.kinv[b]
    normals: dict[int, np.ndarray] = {}
    dist, q = nearest_on_boundary(rest[near], body)
    inside = points_in_polygon(rest[near], body)
    for i, d, qi, ins in zip(near, dist, q, inside):
        if ins or d < r:
            normals[int(i)] = constraint(rest[i], qi, d, ins)
    u = np.zeros_like(rest)
    for _ in range(eng.MAX_ITERATIONS):
        if not normals:
            return u
        idx = np.array(sorted(normals))
        con = np.array([normals[i] for i in idx])
        n, g = con[:, :2], con[:, 2]
        dofs = np.stack([2 * idx, 2 * idx + 1], axis=1).reshape(-1)
        sub = kinv[np.ix_(dofs, dofs)].reshape(len(idx), 2, len(idx), 2)
        m = np.einsum("ai,aibj,bj->ab", n, sub, n)
        lam = np.linalg.solve(m, g)
        if np.any(lam < -1e-9):
            for i in idx[lam < -1e-9]:
                del normals[int(i)]
            continue
        force = np.zeros(2 * len(rest))
        force[dofs] = (n * lam[:, None]).reshape(-1)
        u = (kinv @ force).reshape(-1, 2)
        pos = rest[near] + u[near]
        d, q = nearest_on_boundary(pos, body)
        ins = points_in_polygon(pos, body)
        bad = ins | (d < r - 1e-3)
        if not bad.any():
            return u
        for i, di, qi, inside_now in zip(near[bad], d[bad], q[bad], ins[bad]):
            nx, ny, _ = constraint(pos[near == i][0], qi, di, inside_now)
            gap = r - (nx * (rest[i, 0] - qi[0]) + ny * (rest[i, 1] - qi[1]))
            normals[int(i)] = np.array([nx, ny, gap])
    raise BackendError("did not converge")


def reference_positions(eng: QuasiStaticFoam) -> np.ndarray:
    """Every particle's position (mm) by the reference solve, for the engine's robot pose
    (all blocks solved: the bounding-box skip must not change anything)."""
    body = transform_points(eng.robot, eng.body)
    r = eng.radius
    lo, hi = body.min(axis=0) - r - eng.spacing, body.max(axis=0) + r + eng.spacing
    u = np.zeros_like(eng.foam.rest)
    for b, sl in enumerate(eng.foam.slices):
        rest = eng.foam.rest[sl]
        near = np.flatnonzero(np.all((rest >= lo) & (rest <= hi), axis=1))
        if len(near):
            u[sl] = reference_solve_block(eng, b, rest, near, body)
    return eng.foam.rest + u


def _engine(scenario) -> QuasiStaticFoam:
    backend = SimBackend(scenario, model="quasistatic", **QUIET)
    backend.reset(0)
    return backend._engine


PASSAGE = _engine(passage())
FACE = _engine(face())


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    which=st.sampled_from(["passage", "face"]),
    x=st.floats(0.02, 0.22),
    y=st.floats(0.02, 0.24),
    theta=st.floats(-np.pi, np.pi),
)
def test_the_vectorised_contact_solve_is_the_per_particle_loop(which, x, y, theta):
    # Any pose over the blocks, grazing to deep (a push too deep to converge must fail in
    # both): the positions are bit-identical, not merely close.
    eng = PASSAGE if which == "passage" else FACE
    eng.robot = np.array([x * 1e3, y * 1e3, theta])
    try:
        expected = reference_positions(eng)
    except BackendError:
        with pytest.raises(BackendError, match="did not converge"):
            eng._solve()
        return
    eng._solve()
    assert np.array_equal(eng.positions(), expected)


def test_equal_along_a_walk_into_a_face_and_through_a_passage():
    # The hypothesis test's poses are independent; here the engine walks as the backend
    # drives it (turning, through both blocks), and every state matches.
    for scenario, path in (
        (face(), [(0.12, y, 0.0) for y in np.linspace(0.05, 0.10, 11)] + [(0.12, 0.095, 0.3), (0.10, 0.09, 0.6)]),
        (passage(), [(0.135 + 0.01 * np.sin(y * 40), y, 0.1 * np.sin(y * 30)) for y in np.linspace(0.03, 0.2, 25)]),
    ):
        backend = SimBackend(scenario, model="quasistatic", **QUIET)
        backend.reset(0)
        eng = backend._engine
        for pose in path:
            backend.move_to(np.array(pose))
            assert np.array_equal(eng.positions(), reference_positions(eng))


def test_a_solved_block_keeps_every_particle_a_contact_radius_outside_the_robot():
    # The equilibrium's contact: no particle centre nearer the robot than the contact
    # radius (less the solver's 1 um tolerance), none inside, after a deep push.
    scenario = make_scenario({"F": [0.04, 0.12, 0.16, 0.08]}, [0.12, 0.05, 0.0])
    backend = SimBackend(scenario, model="quasistatic", **QUIET)
    backend.reset(0)
    for y in np.linspace(0.05, 0.075, 6):  # the top edge 15 mm into the face
        backend.move_to(np.array([0.12, y, 0.0]))
    eng = backend._engine
    body = transform_points(eng.robot, eng.body)
    pos = eng.positions()
    dist, _ = nearest_on_boundary(pos, body)
    assert not points_in_polygon(pos, body).any()
    assert dist.min() >= eng.radius - 1e-3
    assert np.max(np.linalg.norm(pos - eng.foam.rest, axis=1)) > 10.0  # the push did deform it
