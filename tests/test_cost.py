import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from grc.core.cost import cost_volume, footprint_kernels, state_cost
from grc.core.geometry import polygon_area, rect_polygon, transform_points
from grc.scenario import PAPER_FOOTPRINT
from grc.core.world import Block, Material, World, rasterize

FOOTPRINT = np.array(PAPER_FOOTPRINT)


def two_blocks(rigid_rock: bool = False) -> World:
    blocks = [Block("L", rect_polygon(0.0, 0.10, 0.085, 0.06), "foam"),
              Block("R", rect_polygon(0.155, 0.10, 0.085, 0.06), "soft")]
    materials = {"foam": Material(), "soft": Material(sensitivity=0.5)}
    if rigid_rock:
        blocks.append(Block("rock", rect_polygon(0.10, 0.20, 0.03, 0.02), "rock"))
        materials["rock"] = Material(deformability=0.0)
    return World(0.24, 0.24, 0.005, tuple(blocks), materials)


@pytest.fixture(scope="module")
def world():
    return two_blocks(rigid_rock=True)


@pytest.fixture(scope="module")
def volume(world):
    return cost_volume(world, FOOTPRINT, 16)


def test_kernels_conserve_footprint_area():
    k = footprint_kernels(FOOTPRINT, 0.005, 16)
    areas = k.kernels.sum(axis=(1, 2)) * 0.005**2
    assert np.allclose(areas, polygon_area(FOOTPRINT), rtol=2e-3)


def test_volume_shape_is_vertex_lattice(world, volume):
    ny, nx = world.shape
    assert volume.shape == (16, ny + 1, nx + 1)


def test_free_space_costs_nothing_and_edges_are_invalid(volume):
    assert volume.at([(24, 5, 0)])[0] == 0.0  # clear of foam, inside the map
    assert np.isinf(volume.cost[:, 0, :]).all()  # reference on the bottom edge: footprint leaves
    assert np.isinf(volume.cost[:, :, 0]).all()


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 48), st.integers(0, 48), st.integers(0, 15))
def test_volume_matches_direct_overlap(world, volume, ix, iy, k):
    c = volume.at([(ix, iy, k)])[0]
    pose = volume.poses([(ix, iy, k)])[0]
    corners = transform_points(pose, FOOTPRINT)
    outside = corners.min() < -1e-9 or corners.max() > 0.24 + 1e-9
    if outside:
        assert np.isinf(c)
    elif np.isfinite(c):
        assert c == pytest.approx(state_cost(world, FOOTPRINT, pose, samples=8), abs=0.5)


def test_a_corner_poking_less_than_a_strip_out_of_the_map_is_invalid(volume):
    """State (7, 12, 10): a corner 0.1 mm below the map's edge, less than the kernel's
    0.625 mm coverage strip, so the kernel's support stayed inside and the state was
    valid (the hypothesis test above found it about once in 25 runs)."""
    corners = transform_points(volume.poses([(7, 12, 10)])[0], FOOTPRINT)
    assert -2e-4 < corners.min() < 0
    assert np.isinf(volume.at([(7, 12, 10)])[0])


def test_rigid_obstacle_contact_is_invalid(world, volume):
    rock = world.block("rock").polygon
    centre = rock.mean(axis=0)
    ix, iy = int(round(centre[0] / 0.005)), int(round(centre[1] / 0.005))
    assert np.isinf(volume.cost[:, iy, ix]).all()


def test_sensitivity_weights_cost():
    w = two_blocks()
    v = cost_volume(w, FOOTPRINT, 4)
    # 1 cm into each block sideways at heading 0, reference at y = 0.13 m. Left: only the
    # L's 4 cm wide foot overlaps (10 x 40 mm). Right: foot and 1 cm of the upright
    # (10 x 40 + 10 x 10 mm), at half sensitivity.
    left = v.at([(26, 26, 0)])[0]
    right = v.at([(28, 26, 0)])[0]
    assert left == pytest.approx(400, rel=1e-3) and right == pytest.approx(0.5 * 500, rel=1e-3)


def test_rasterize_area_weighted():
    g = rasterize(two_blocks())
    assert g.foam.sum() * 25 == pytest.approx(2 * 85 * 60, rel=1e-6)
    assert not g.rigid.any()
