"""Perturbations: how the real environment differs from the planner's model. Pure numpy.

The paper (section IV) narrowed and offset the passages and slightly altered the shape
of every foam block, so that open-loop execution costs far more than planned while the
topology stays the same. Each perturbation here is a small frozen dataclass; they are
applied in the order the scenario lists them, and seeded ones draw from their own
``numpy.random.Generator``, so the real world is reproducible.

- ``offset``: translate blocks by ``by`` metres.
- ``grow``: move one side of a block outwards by ``by`` metres (negative shrinks). The
  side is the set of vertices at the block's extreme in that direction.
- ``narrow``: narrow the gap between two blocks by ``by`` metres and shift its centre by
  ``shift`` metres (along the axis of the gap, towards the second block when positive).
- ``jitter``: alter block shapes: subdivide each edge and move every vertex by a seeded
  uniform offset of at most ``amplitude`` metres per axis.
- ``stiffness``: scale the physical stiffness of blocks by ``factor`` (sim only).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal, Union

import numpy as np

from grc.core.settings import FieldError, require
from grc.core.world import Block, World

Side = Literal["left", "right", "bottom", "top"]
_SIDE_AXIS = {"left": (0, -1.0), "right": (0, 1.0), "bottom": (1, -1.0), "top": (1, 1.0)}


@dataclass(frozen=True)
class Offset:
    """Translate blocks (``op: offset``).

    Attributes
    ----------
    blocks : list of str
        Names of the blocks to move.
    by : tuple of float
        Translation ``[dx, dy]``, metres.
    """

    blocks: tuple[str, ...]
    by: tuple[float, float]


@dataclass(frozen=True)
class Grow:
    """Move one side of a block outwards (``op: grow``).

    Attributes
    ----------
    block : str
        Name of the block.
    side : {"left", "right", "bottom", "top"}
        Which side: the vertices at the block's extreme in that direction.
    by : float
        Distance the side moves outwards, metres (negative shrinks).
    """

    block: str
    side: Side
    by: float


@dataclass(frozen=True)
class Narrow:
    """Narrow the gap between two blocks and shift its centre (``op: narrow``).

    Attributes
    ----------
    between : tuple of str
        The two blocks either side of the gap.
    by : float
        How much narrower the gap gets, metres.
    shift : float
        Shift of the gap's centre along its axis, metres, towards the second block when positive.
    """

    between: tuple[str, str]
    by: float
    shift: float = 0.0

    def __post_init__(self):
        require(self.between[0] != self.between[1], "between", "needs two different blocks")


@dataclass(frozen=True)
class Jitter:
    """Alter block shapes with seeded noise (``op: jitter``).

    Attributes
    ----------
    blocks : list of str
        Names of the blocks to alter.
    amplitude : float
        Largest vertex offset per axis, metres (>= 0).
    seed : int
        Seed of the offsets (the real world is reproducible).
    vertices_per_edge : int
        Each edge is subdivided into this many segments before the offsets, count (>= 1).
    """

    blocks: tuple[str, ...]
    amplitude: float
    seed: int = 0
    vertices_per_edge: int = 3

    def __post_init__(self):
        require(self.amplitude >= 0, "amplitude", f"must be >= 0, got {self.amplitude}")
        require(self.vertices_per_edge >= 1, "vertices_per_edge", "must be >= 1")


@dataclass(frozen=True)
class Stiffness:
    """Scale the physical stiffness of blocks (``op: stiffness``, sim only).

    Attributes
    ----------
    blocks : list of str
        Names of the blocks.
    factor : float
        Multiple of the block material's stiffness, dimensionless (> 0).
    """

    blocks: tuple[str, ...]
    factor: float

    def __post_init__(self):
        require(self.factor > 0, "factor", f"must be > 0, got {self.factor}")


Perturbation = Union[Offset, Grow, Narrow, Jitter, Stiffness]
OPS: dict[str, type] = {
    "offset": Offset,
    "grow": Grow,
    "narrow": Narrow,
    "jitter": Jitter,
    "stiffness": Stiffness,
}


def block_names(p: Perturbation) -> tuple[str, ...]:
    """The blocks a perturbation refers to (for validation).

    Parameters
    ----------
    p : Offset, Grow, Narrow, Jitter or Stiffness
        One perturbation.

    Returns
    -------
    tuple of str
        Block names: ``(p.block,)`` for ``Grow``, ``p.between`` for ``Narrow``, ``p.blocks`` otherwise.
    """
    if isinstance(p, Grow):
        return (p.block,)
    if isinstance(p, Narrow):
        return p.between
    return p.blocks


def grow_side(polygon: np.ndarray, side: Side, by: float, tol: float = 1e-9) -> np.ndarray:
    """Move the vertices at the polygon's extreme ``side`` outwards by ``by``.

    Only the coordinate along the side's axis changes (x for left/right, y for bottom/top); the other
    vertices stay, so a slanted neighbouring edge tilts.

    Parameters
    ----------
    polygon : ndarray of float, shape (k, 2)
        Block vertices, world frame, metres. Not modified.
    side : {"left", "right", "bottom", "top"}
        Which extreme: smallest x, largest x, smallest y, largest y.
    by : float
        Outward distance, metres (negative moves the side inwards).
    tol : float
        Vertices within ``tol`` metres of the extreme count as on the side.

    Returns
    -------
    ndarray, shape (k, 2)
        A copy with the side's vertices moved, metres.

    Examples
    --------
    >>> grow_side(np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]]), "right", 0.5)[:, 0].tolist()
    [0.0, 1.5, 1.5, 0.0]
    """
    axis, sign = _SIDE_AXIS[side]
    coords = polygon[:, axis] * sign
    moved = polygon.copy()
    moved[coords >= coords.max() - tol, axis] += sign * by
    return moved


def gap_axis(a: np.ndarray, b: np.ndarray) -> tuple[int, float]:
    """Axis and direction from block ``a`` across the gap to ``b``.

    The axis is the one along which the bounding boxes are farthest apart (their separation may be
    negative when they overlap on both axes).

    Parameters
    ----------
    a, b : ndarray, shape (k, 2)
        The two blocks' vertices, world frame, metres.

    Returns
    -------
    axis : int
        0 for x, 1 for y.
    direction : float
        +1.0 when ``b`` lies on the positive side of ``a`` along ``axis``, -1.0 otherwise (dimensionless).
    """
    (alo, ahi), (blo, bhi) = (a.min(0), a.max(0)), (b.min(0), b.max(0))
    gaps = np.array([max(blo[i] - ahi[i], alo[i] - bhi[i]) for i in (0, 1)])
    axis = int(np.argmax(gaps))
    return axis, (1.0 if blo[axis] >= ahi[axis] else -1.0)


def subdivide(polygon: np.ndarray, per_edge: int) -> np.ndarray:
    """Insert ``per_edge - 1`` evenly spaced vertices on every edge.

    Parameters
    ----------
    polygon : ndarray, shape (k, 2)
        Vertices in order, any unit (metres for blocks); the closing edge is subdivided too.
    per_edge : int
        Segments per edge, >= 1 (1 returns the vertices unchanged).

    Returns
    -------
    ndarray, shape (k * per_edge, 2)
        Each original vertex followed by its edge's inserted vertices, same unit.
    """
    t = np.arange(per_edge)[None, :, None] / per_edge
    edges = np.roll(polygon, -1, axis=0) - polygon
    return (polygon[:, None, :] + t * edges[:, None, :]).reshape(-1, 2)


def apply(world: World, perturbations: tuple[Perturbation, ...]) -> World:
    """The real world: ``world`` with ``perturbations`` applied in order.

    ``Jitter`` draws from a fresh ``numpy.random.default_rng(seed)`` per perturbation, over its blocks in
    the order listed. ``Stiffness`` gives each block a derived material ``"<material>*<block>"``.

    Parameters
    ----------
    world : World
        The model world (metres). Not modified.
    perturbations : tuple of Offset, Grow, Narrow, Jitter or Stiffness
        Applied in order; every block name must exist in ``world`` (``KeyError`` otherwise).

    Returns
    -------
    World
        Same size, cell and block order, with the perturbed polygons (metres) and materials.
    """
    blocks = {b.name: b for b in world.blocks}
    materials = dict(world.materials)

    def set_polygon(name: str, polygon: np.ndarray) -> None:
        blocks[name] = replace(blocks[name], polygon=polygon)

    for p in perturbations:
        if isinstance(p, Offset):
            for name in p.blocks:
                set_polygon(name, blocks[name].polygon + np.asarray(p.by))
        elif isinstance(p, Grow):
            set_polygon(p.block, grow_side(blocks[p.block].polygon, p.side, p.by))
        elif isinstance(p, Narrow):
            a, b = (blocks[n].polygon for n in p.between)
            axis, direction = gap_axis(a, b)
            sides = {(0, 1.0): ("right", "left"), (0, -1.0): ("left", "right"),
                     (1, 1.0): ("top", "bottom"), (1, -1.0): ("bottom", "top")}[(axis, direction)]
            set_polygon(p.between[0], grow_side(a, sides[0], p.by / 2 + p.shift))
            set_polygon(p.between[1], grow_side(b, sides[1], p.by / 2 - p.shift))
        elif isinstance(p, Jitter):
            rng = np.random.default_rng(p.seed)
            for name in p.blocks:
                poly = subdivide(blocks[name].polygon, p.vertices_per_edge)
                set_polygon(name, poly + rng.uniform(-p.amplitude, p.amplitude, poly.shape))
        elif isinstance(p, Stiffness):
            for name in p.blocks:
                base = blocks[name].material
                derived = f"{base}*{name}"
                m = materials.get(derived, materials[base])
                try:  # the product may leave the moduli a Material allows
                    materials[derived] = replace(m, stiffness=m.stiffness * p.factor)
                except FieldError as err:
                    raise FieldError("perturbations", f"op stiffness x {p.factor:g} on block {name!r}: {err}") from None
                blocks[name] = replace(blocks[name], material=derived)
    return World(world.width, world.height, world.cell, tuple(blocks[b.name] for b in world.blocks), materials)


def moved_blocks(model: World, real: World) -> list[Block]:
    """Blocks whose shape differs between the model and the real world.

    Parameters
    ----------
    model : World
        The planner's world.
    real : World
        The model with perturbations applied (:func:`apply`): the same blocks in the same order.

    Returns
    -------
    list of Block
        The ``real`` blocks whose polygon differs (vertex count, or coordinates beyond ``np.allclose``'s
        tolerance, metres). A changed material alone (``Stiffness``) does not count.
    """
    return [r for m, r in zip(model.blocks, real.blocks)
            if m.polygon.shape != r.polygon.shape or not np.allclose(m.polygon, r.polygon)]
