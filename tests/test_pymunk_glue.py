"""The pymunk foam's glue: the compiled ``reseat_moves`` against a numpy reference.

The reference is the glue as it was written before it was compiled (numpy over
``grc.core.geometry``); the compiled pass must give the same particles and the same
positions to the bit, or the sim's logs would change.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings, strategies as st

from grc.backends.sim.pymunk_foam import _reseat_kernel, reseat_moves
from grc.core.geometry import nearest_on_boundary, points_in_polygon, rect_polygon, transform_points


def reference_moves(rest, pos, body, r, tolerance):
    """The numpy glue (``PymunkFoam._reseat`` before it was compiled)."""
    lo, hi = body.min(axis=0) - r, body.max(axis=0) + r
    moves = []
    cand = np.flatnonzero(np.all((rest >= lo) & (rest <= hi), axis=1))
    if len(cand):
        rc = rest[cand]
        dist, near = nearest_on_boundary(rc, body)
        inside = points_in_polygon(rc, body)
        covered = (inside | (dist < r)) & (dist > 1e-9)
        cand, rc, dist, near, inside = cand[covered], rc[covered], dist[covered], near[covered], inside[covered]
        outward = np.where(inside[:, None], near - rc, rc - near) / dist[:, None] if len(cand) else rc
        target = near + r * outward
        astray = np.linalg.norm(pos[cand] - target, axis=1) > tolerance
        moves += list(zip(cand[astray], target[astray]))
    now = np.flatnonzero(np.all((pos >= lo) & (pos <= hi), axis=1))
    if len(now):
        swallowed = now[points_in_polygon(pos[now], body)]
        if len(swallowed):
            d, q = nearest_on_boundary(pos[swallowed], body)
            out = (q - pos[swallowed]) / np.maximum(d, 1e-9)[:, None]
            moves += list(zip(swallowed, q + r * out))
    return [int(i) for i, _ in moves], np.array([p for _, p in moves]).reshape(-1, 2)


def l_shape(scale: float) -> np.ndarray:
    """A non-convex robot outline (an L), mm."""
    return scale * np.array([[0, 0], [4, 0], [4, 1], [1, 1], [1, 3], [0, 3]], dtype=float)


def lattice(spacing: float, n: int) -> np.ndarray:
    g = np.arange(n) * spacing
    return np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)


poses = st.tuples(st.floats(-20, 120), st.floats(-20, 120), st.floats(-np.pi, np.pi))


@settings(max_examples=150, deadline=None)
@given(pose=poses, scale=st.floats(5, 30), jitter=st.floats(0, 8), seed=st.integers(0, 2**16))
def test_compiled_glue_matches_numpy_to_the_bit(pose, scale, jitter, seed):
    rest = lattice(10.0, 11)
    pos = rest + np.random.default_rng(seed).normal(0, jitter, rest.shape)
    body = transform_points(np.array(pose), l_shape(scale))
    want_i, want_p = reference_moves(rest, pos, body, 4.5, 5.0)
    got_i, got_p = _reseat_kernel()(rest, pos, body, 4.5, 5.0)
    assert got_i.tolist() == want_i
    assert np.array_equal(got_p, want_p)  # bit for bit: the sim's logs depend on it


def test_plain_python_copy_agrees_with_the_compiled_one():
    rest = lattice(10.0, 6)
    pos = rest + 3.0
    body = rect_polygon(12.0, 12.0, 40.0, 30.0)
    a, b = reseat_moves(rest, pos, body, 4.5, 5.0), _reseat_kernel()(rest, pos, body, 4.5, 5.0)
    assert len(a[0]) > 0
    assert a[0].tolist() == b[0].tolist() and np.array_equal(a[1], b[1])


def test_covered_particles_go_one_radius_outside_and_swallowed_ones_come_out():
    rest = np.array([[10.0, 10.0], [50.0, 50.0], [20.0, 1.0]])
    pos = rest.copy()
    pos[1] = [25.0, 5.0]  # carried far from rest, now inside the robot
    body = rect_polygon(0.0, 0.0, 30.0, 20.0)
    which, where = _reseat_kernel()(rest, pos, body, 4.5, 5.0)
    # Particle 0's rest position is covered, 10 mm from the bottom and the left face: the
    # first edge (the bottom) wins the tie, and it goes 4.5 mm below it.
    # Particle 2 sits 1 mm in from the bottom face: 5.5 mm from its place, so it moves too.
    # Then every centre inside the robot is pushed out through its nearest face: 0 and 2
    # again (to the same places), and 1, carried in from an uncovered rest position.
    assert which.tolist() == [0, 2, 0, 1, 2]
    assert np.allclose(where, [[10.0, -4.5], [20.0, -4.5], [10.0, -4.5], [25.0, -4.5], [20.0, -4.5]])
