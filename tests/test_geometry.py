import numpy as np
from hypothesis import given, settings, strategies as st

from grc.core.geometry import (
    coverage, footprint_jacobian, points_in_polygon, polygon_area, rect_polygon, round_corners,
    sample_polygon, transform_points, wrap_angle,
)
from grc.scenario import PAPER_FOOTPRINT

FOOTPRINT = np.array(PAPER_FOOTPRINT)
poses = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-10, 10))


@given(st.floats(-100, 100))
def test_wrap_angle_range_and_equivalence(theta):
    w = float(wrap_angle(theta))
    assert -np.pi <= w < np.pi
    assert np.isclose(np.cos(w), np.cos(theta), atol=1e-9) and np.isclose(np.sin(w), np.sin(theta), atol=1e-9)


@given(poses)
def test_transform_preserves_distances(pose):
    a = transform_points(pose, FOOTPRINT)
    d0 = np.linalg.norm(FOOTPRINT[:, None] - FOOTPRINT[None], axis=-1)
    d1 = np.linalg.norm(a[:, None] - a[None], axis=-1)
    assert np.allclose(d0, d1, atol=1e-12)


@given(poses)
def test_footprint_jacobian_matches_finite_differences(pose):
    pose = np.asarray(pose)
    jac = footprint_jacobian(pose, FOOTPRINT)
    eps = 1e-6
    for j in range(3):
        dp = np.zeros(3)
        dp[j] = eps
        num = (transform_points(pose + dp, FOOTPRINT) - transform_points(pose - dp, FOOTPRINT)) / (2 * eps)
        assert np.allclose(jac[:, :, j], num, atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.08, 0.3), st.floats(0.08, 0.3), st.floats(-np.pi, np.pi))
def test_coverage_sums_to_polygon_area(x, y, theta):
    poly = transform_points([x, y, theta], FOOTPRINT)
    cov = coverage(poly, (80, 80), 0.005, samples=8)
    assert cov.min() >= 0 and cov.max() <= 1
    # Exact along strips, sampled across them: the error is far below one cell.
    assert abs(cov.sum() * 0.005**2 - polygon_area(FOOTPRINT)) < 0.02 * 0.005**2 * 80


def test_coverage_has_no_holes_at_45_degrees():
    poly = transform_points([0.1, 0.1, np.pi / 4], FOOTPRINT)
    cov = coverage(poly, (40, 40), 0.005)
    inside = points_in_polygon(np.stack(np.meshgrid((np.arange(40) + 0.5) * 0.005, (np.arange(40) + 0.5) * 0.005), -1), poly)
    assert (cov[inside] > 0.3).all()


def test_points_in_polygon_l_shape_notch_is_outside():
    assert not points_in_polygon([[-0.04, 0.04]], FOOTPRINT)[0]  # the removed quadrant
    assert points_in_polygon([[0.0, 0.04], [-0.04, 0.0]], FOOTPRINT).all()


def test_sample_polygon_points_lie_in_or_on_polygon():
    pts = sample_polygon(FOOTPRINT, 0.005)
    grown = rect_polygon(-0.0551, -0.0201, 0.0802, 0.0802)
    assert points_in_polygon(pts, grown).all()
    assert not points_in_polygon(pts, rect_polygon(-0.054, 0.021, 0.038, 0.038)).any()
    assert len(pts) > 100


def test_round_corners_stays_close_and_shrinks_area_a_little():
    rounded = round_corners(FOOTPRINT, 0.003)
    assert polygon_area(FOOTPRINT) > polygon_area(rounded) > polygon_area(FOOTPRINT) - 6 * 0.003**2
