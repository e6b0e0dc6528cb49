"""The environment: foam blocks and rigid obstacles on a rectangular map. Pure numpy.

The planner sees the *model* world; the backend executes in the *real* world, which
is the model with perturbations applied (``grc.core.perturb``). Both are ``World`` values.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from grc.core.geometry import coverage
from grc.core.settings import require


# The modulus a material may have, Pa: from a gel's to past diamond's (1.2e12). Outside it
# the models compute garbage, not foam (measured on the quick scenario): the xpbd foam's
# cost does not depend on E (mass-scaled inertia, displacement-driven contact) but at
# 1e307 Pa its numbers leave floating point's range (14397 mm^2 against 9437 at 1e30),
# at 5e-324 its compliance 1 / E is inf ("a mesh vertex belongs to no triangle"), and
# the pymunk lattice's step, 8 ms / sqrt(E / 30 kPa), is 1e-15 s at 1e30: a move never ends.
MIN_MODULUS, MAX_MODULUS = 1.0, 1e12
# The largest damping multiple: xpbd's stops growing at 9; the pymunk lattice's
# step is divided by it (8 us at 1000, a move of thousands of steps; 8e-33 s at 1e30).
MAX_DAMPING = 1e3
# The stiffest glue, a multiple of the bonded foundation: xpbd flung a vertex 258-319 mm
# at 3e4, 1e6 and 1e8 (the glue fighting the contact); 1000 and below run.
MAX_GLUE = 1e3


@dataclass(frozen=True)
class Material:
    """How a block behaves (a scenario's ``materials.<name>`` section).

    Attributes
    ----------
    sensitivity : float
        The planner's cost weight per mm^2 of footprint overlap, cost per mm^2 (>= 0).
    deformability : float
        In ``[0, 1]``, dimensionless; 0 is rigid (impassable, no cost), above 0 the
        block deforms and costs ``sensitivity`` per mm^2 of overlap.
    stiffness : float
        Dimensionless multiplier (> 0) on ``youngs_modulus``: the block's modulus is
        ``stiffness * youngs_modulus`` Pa. It stays a multiplier so the ``stiffness``
        perturbation and the shipped scenarios keep their meaning while E is stated in
        Pa; the pymunk and quasistatic lattices scale their springs by
        ``stiffness * youngs_modulus / 30 kPa``, the xpbd model uses E itself.
    damping : float
        Dimensionless multiple (> 0, <= 1000) of the calibrated damping: the lattice springs'
        damping; xpbd removes ``0.1 * damping`` of each vertex's velocity per substep
        (capped at 0.9).
    youngs_modulus : float
        The foam's Young's modulus E, Pa (> 0, and ``stiffness * youngs_modulus`` in
        [1, 1e12] Pa; 30 kPa: the soft polyurethane foam of the
        test bed, the value the sim's lattice is calibrated to).
    poisson_ratio : float
        nu, dimensionless, in ``[0, 0.5)`` (xpbd; 0.3 for open-cell foam).
    friction : float
        Robot-foam Coulomb coefficient, dimensionless (>= 0, xpbd; the pymunk lattice
        takes ``backend.sim.friction``, 0, because friction folds it).
    table_friction : float
        Foam-table Coulomb coefficient, dimensionless (>= 0, xpbd; physically tiny).
    glue : float
        Stiffness of the glue holding the block to the table, as a fraction of a block
        bonded over its footprint (its base shear, ``3 mu / block height`` per unit
        footprint): 1 bonded, 0 not glued, free to slide (in [0, 1000], xpbd).
    """

    sensitivity: float = 1.0
    deformability: float = 1.0
    stiffness: float = 1.0
    damping: float = 1.0
    youngs_modulus: float = 30e3
    poisson_ratio: float = 0.3
    friction: float = 0.3
    table_friction: float = 0.5
    glue: float = 1.0

    def __post_init__(self):
        require(self.sensitivity >= 0, "sensitivity", "must be >= 0")
        require(0 <= self.deformability <= 1, "deformability", "must be in [0, 1] (0 = rigid)")
        require(self.stiffness > 0, "stiffness", "must be > 0")
        require(self.damping > 0, "damping", "must be > 0")
        require(self.youngs_modulus > 0, "youngs_modulus", f"must be > 0 Pa, got {self.youngs_modulus}")
        modulus = self.stiffness * self.youngs_modulus  # what the models use, Pa
        require(MIN_MODULUS <= modulus <= MAX_MODULUS, "youngs_modulus",
                f"stiffness x youngs_modulus must be in [{MIN_MODULUS:g}, {MAX_MODULUS:g}] Pa, got {modulus:g}")
        require(self.damping <= MAX_DAMPING, "damping", f"must be <= {MAX_DAMPING:g}, got {self.damping}")
        require(0 <= self.poisson_ratio < 0.5, "poisson_ratio", f"must be in [0, 0.5), got {self.poisson_ratio}")
        for name in ("friction", "table_friction", "glue"):
            require(getattr(self, name) >= 0, name, f"must be >= 0, got {getattr(self, name)}")
        require(self.glue <= MAX_GLUE, "glue", f"must be <= {MAX_GLUE:g} (a multiple of a bonded base), got {self.glue}")

    @property
    def rigid(self) -> bool:
        return self.deformability == 0.0


@dataclass(frozen=True, eq=False)
class Block:
    """A block of one material: a simple polygon ``(k, 2)`` in metres, world frame."""

    name: str
    polygon: np.ndarray
    material: str


@dataclass(frozen=True, eq=False)
class World:
    """A ``width x height`` metre map rasterized at ``cell`` metres, with its blocks."""

    width: float
    height: float
    cell: float
    blocks: tuple[Block, ...]
    materials: dict[str, Material] = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int]:
        """Grid shape ``(ny, nx)``."""
        return (int(round(self.height / self.cell)), int(round(self.width / self.cell)))

    def block(self, name: str) -> Block:
        for b in self.blocks:
            if b.name == name:
                return b
        raise KeyError(name)

    def material_of(self, block: Block) -> Material:
        return self.materials[block.material]

    def with_blocks(self, blocks) -> "World":
        return replace(self, blocks=tuple(blocks))

    def deformable_blocks(self) -> tuple[Block, ...]:
        return tuple(b for b in self.blocks if not self.material_of(b).rigid)

    def rigid_blocks(self) -> tuple[Block, ...]:
        return tuple(b for b in self.blocks if self.material_of(b).rigid)


@dataclass(frozen=True)
class MaterialGrids:
    """The world rasterized: per cell, area-weighted.

    ``sensitivity``: ``(ny, nx)`` float, sum over deformable blocks of covered fraction
    times sensitivity (cost per mm^2 of overlap in that cell).
    ``foam``: ``(ny, nx)`` float in ``[0, 1]``, covered fraction by deformable blocks.
    ``rigid``: ``(ny, nx)`` bool, cells touched by a rigid obstacle.
    """

    sensitivity: np.ndarray
    foam: np.ndarray
    rigid: np.ndarray


def rasterize(world: World, samples: int = 8) -> MaterialGrids:
    """Rasterize ``world`` onto its grid by area-weighted coverage.

    Each block's covered fraction of every cell comes from ``grc.core.geometry.coverage``
    (``samples`` strips per cell, exact in x). Foam blocks add their coverage to the foam
    layer and ``coverage x sensitivity`` to the cost layer; a rigid block marks every cell
    it touches at all.

    Parameters
    ----------
    world : World
        The environment (map size, cell, blocks and their materials), metres.
    samples : int
        Horizontal strips per cell (>= 1): the y resolution of the coverage.

    Returns
    -------
    MaterialGrids
        ``(ny, nx)`` layers: ``sensitivity`` (cost per mm^2 of overlap, summed over
        overlapping foam blocks), ``foam`` (covered fraction, clipped to [0, 1],
        dimensionless) and ``rigid`` (bool).
    """
    shape = world.shape
    sensitivity = np.zeros(shape)
    foam = np.zeros(shape)
    rigid = np.zeros(shape, dtype=bool)
    for b in world.blocks:
        cov = coverage(b.polygon, shape, world.cell, samples=samples)
        material = world.material_of(b)
        if material.rigid:
            rigid |= cov > 0
        else:
            foam += cov
            sensitivity += cov * material.sensitivity
    return MaterialGrids(sensitivity, np.clip(foam, 0.0, 1.0), rigid)


def self_intersects(polygon, tol: float = 1e-12) -> bool:
    """Whether two non-adjacent edges of the closed ``polygon`` ``(k, 2)`` cross or touch.

    A simple polygon (the only kind the rasterizer, the sim's mesher and the area
    measurement handle correctly) has none. Vectorized over edge pairs, in chunks.

    Parameters
    ----------
    polygon : array_like, shape (k, 2)
        Vertices in order, either winding, any length unit.
    tol : float
        Distance (in the polygon's unit) within which edges count as touching.

    Returns
    -------
    bool
        True if two edges that do not share a vertex cross or touch.

    Examples
    --------
    >>> self_intersects([[0, 0], [1, 0], [1, 1], [0, 1]])
    False
    >>> self_intersects([[0, 0], [1, 1], [1, 0], [0, 1]])  # a bow tie
    True
    """
    p = np.asarray(polygon, dtype=float)
    n = len(p)
    if n < 4:
        return False
    a, b = p, np.roll(p, -1, axis=0)
    idx = np.arange(n)

    def cross(u, v):
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    def on_segment(d, q, s0, s1):
        lo, hi = np.minimum(s0, s1) - tol, np.maximum(s0, s1) + tol
        return (np.abs(d) <= tol) & ((q >= lo) & (q <= hi)).all(-1)

    chunk = max(1, 2_000_000 // n)
    for start in range(0, n, chunk):
        i = idx[start:start + chunk, None]
        A, B = a[i], b[i]  # (c, 1, 2)
        C, D = a[None, :], b[None, :]  # (1, n, 2)
        d1, d2 = cross(B - A, C - A), cross(B - A, D - A)
        d3, d4 = cross(D - C, A - C), cross(D - C, B - C)
        proper = (((d1 > tol) & (d2 < -tol)) | ((d1 < -tol) & (d2 > tol))) & (
            ((d3 > tol) & (d4 < -tol)) | ((d3 < -tol) & (d4 > tol)))
        touch = (on_segment(d1, C, A, B) | on_segment(d2, D, A, B) | on_segment(d3, A, C, D)
                 | on_segment(d4, B, C, D))
        adjacent = (idx[None, :] == i) | (idx[None, :] == (i + 1) % n) | (idx[None, :] == (i - 1) % n)
        if ((proper | touch) & ~adjacent).any():
            return True
    return False
