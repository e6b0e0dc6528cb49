"""The environment: foam blocks and rigid obstacles on a rectangular map. Pure numpy.

The planner sees the *model* world; the backend executes in the *real* world, which
is the model with perturbations applied (``grc.core.perturb``). Both are ``World`` values.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from grc.core.geometry import coverage


@dataclass(frozen=True)
class Material:
    """How a block behaves.

    ``sensitivity``: the planner's cost weight per mm^2 of footprint overlap (>= 0).
    ``deformability``: in ``[0, 1]``; 0 is rigid (impassable, no cost), above 0 the
    block deforms and costs ``sensitivity`` per mm^2 of overlap.
    ``youngs_modulus``: the foam's Young's modulus E, Pa (> 0; 30 kPa: the soft
    polyurethane foam of the test bed, the value the sim's lattice is calibrated to).
    ``stiffness``: a dimensionless multiplier (> 0) on ``youngs_modulus``: the block's
    modulus is ``stiffness * youngs_modulus`` Pa. It stays a multiplier so the
    ``stiffness`` perturbation (``factor``) and the shipped scenarios keep their meaning
    while E is stated in Pa; the pymunk and quasistatic lattices scale their springs by
    ``stiffness * youngs_modulus / 30 kPa``, the xpbd model uses E itself.
    ``poisson_ratio``: nu, in ``[0, 0.5)`` (xpbd; 0.3 for open-cell foam).
    ``damping``: dimensionless multiple (> 0) of the calibrated damping: the lattice
    springs' damping; xpbd removes ``0.1 * damping`` of each vertex's velocity per
    substep (capped at 0.9).
    ``friction``: robot-foam Coulomb coefficient (>= 0, xpbd; the pymunk lattice takes
    ``backend.sim.friction``, 0, because friction folds it).
    ``table_friction``: foam-table Coulomb coefficient (>= 0, xpbd; physically tiny).
    ``glue``: stiffness of the glue holding the block to the table, in units of
    ``mu / block height`` per unit footprint (>= 0, xpbd; 0: not glued, free to slide).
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
    """Rasterize ``world`` by area-weighted coverage (``samples^2`` points per cell)."""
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
