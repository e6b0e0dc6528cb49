import numpy as np
import pytest

from grc.core import perturb
from grc.core.geometry import polygon_area, rect_polygon
from grc.core.world import Block, Material, World


def row() -> World:
    blocks = (Block("L", rect_polygon(0.0, 0.1, 0.08, 0.05), "foam"), Block("R", rect_polygon(0.15, 0.1, 0.08, 0.05), "foam"))
    return World(0.23, 0.3, 0.005, blocks, {"foam": Material()})


def gap(world: World) -> tuple[float, float]:
    return world.block("L").polygon[:, 0].max(), world.block("R").polygon[:, 0].min()


def test_narrow_shrinks_gap_and_shifts_centre():
    real = perturb.apply(row(), (perturb.Narrow(("L", "R"), by=0.01, shift=0.004),))
    lo, hi = gap(real)
    assert hi - lo == pytest.approx(0.07 - 0.01)
    assert (lo + hi) / 2 == pytest.approx(0.115 + 0.004)


def test_narrow_is_symmetric_in_block_order():
    a = perturb.apply(row(), (perturb.Narrow(("L", "R"), by=0.01, shift=0.004),))
    b = perturb.apply(row(), (perturb.Narrow(("R", "L"), by=0.01, shift=-0.004),))
    assert np.allclose(gap(a), gap(b))


def test_offset_and_grow():
    real = perturb.apply(row(), (perturb.Offset(("L",), (0.0, 0.01)), perturb.Grow("R", "top", 0.02)))
    assert real.block("L").polygon[:, 1].min() == pytest.approx(0.11)
    assert real.block("R").polygon[:, 1].max() == pytest.approx(0.17)


def test_jitter_is_seeded_bounded_and_keeps_the_model():
    model = row()
    p = (perturb.Jitter(("L", "R"), amplitude=0.002, seed=5),)
    a, b = perturb.apply(model, p), perturb.apply(model, p)
    assert all(np.array_equal(x.polygon, y.polygon) for x, y in zip(a.blocks, b.blocks))
    c = perturb.apply(model, (perturb.Jitter(("L", "R"), amplitude=0.002, seed=6),))
    assert not np.array_equal(a.blocks[0].polygon, c.blocks[0].polygon)
    assert len(a.blocks[0].polygon) == 12
    base = perturb.subdivide(model.blocks[0].polygon, 3)
    assert np.abs(a.blocks[0].polygon - base).max() <= 0.002
    assert polygon_area(a.blocks[0].polygon) == pytest.approx(0.08 * 0.05, rel=0.1)
    assert np.array_equal(model.blocks[0].polygon, rect_polygon(0.0, 0.1, 0.08, 0.05))  # model untouched
    assert [b.name for b in perturb.moved_blocks(model, a)] == ["L", "R"]


def test_stiffness_derives_a_material_per_block():
    real = perturb.apply(row(), (perturb.Stiffness(("R",), 1.5), perturb.Stiffness(("R",), 2.0)))
    assert real.material_of(real.block("R")).stiffness == pytest.approx(3.0)
    assert real.material_of(real.block("L")).stiffness == 1.0
