"""The xpbd foam engine in the sim backend (``backend.sim.model: xpbd``): glue and guards.

``grc.backends.sim.xpbd`` is a self-contained XPBD triangle-mesh foam (its own package,
its own tests). This module builds it from the real world's deformable blocks and their
materials (``grc.core.world.Material``: ``stiffness * youngs_modulus`` Pa,
``poisson_ratio``, ``damping``, ``friction``, ``table_friction``, ``glue``), gives the
backend the ``Mesh`` the camera and the truth read (one ``LoopOutline`` per block: the
deformed outline is the mesh's boundary loop where its vertices are), and guards the
state after every move. The guards fire only for states that are unphysical, each with
a message naming the block:

- positions not finite (the engine's own check: the simulation exploded);
- a vertex further than ``xpbd_max_displacement`` from rest (foam carried or flung
  further than foam goes);
- a vertex deeper than ``xpbd_max_tunnel`` inside the robot (it tunnelled: contact is
  solved inside every iteration, so a sound state has every vertex on the surface);
- with ``xpbd_fold_check``, a triangle inverted in a block the robot does not touch
  (a fold that stays: transient inversions round a robot corner heal within the settle
  substeps while the robot is there).

Only blocks near the robot are simulated (the engine's active set); the others stay
exactly at rest, so their outlines are drawn from the cached rest polygon.
"""

from __future__ import annotations

import numpy as np

from grc.backends.sim.backend import EngineInputs, Mesh
from grc.backends.sim.camera import LoopOutline
from grc.backends.sim.lattice import MM_PER_M
from grc.backends.sim.settings import SimSettings
from grc.backends.sim.xpbd import FoamMaterial, XpbdFoam, XpbdSettings
from grc.core.errors import BackendError
from grc.core.geometry import counter_clockwise, transform_points

XPBD_DAMPING = 0.1  # velocity fraction removed per substep at ``Material.damping`` = 1
MAX_DAMPING = 0.9  # cap: a vertex keeps at least a tenth of its velocity per substep


def foam_material(material) -> FoamMaterial:
    """The xpbd material of a ``grc.core.world.Material`` (units in its docstring)."""
    return FoamMaterial(
        youngs_modulus=material.stiffness * material.youngs_modulus,
        poisson_ratio=material.poisson_ratio,
        damping=min(XPBD_DAMPING * material.damping, MAX_DAMPING),
        friction=material.friction,
        table_friction=material.table_friction,
        glue=material.glue,
    )


def xpbd_settings(s: SimSettings) -> XpbdSettings:
    """The engine's settings (mm, s) from ``backend.sim``'s ``xpbd_*`` fields (m, s). The
    engine's own displacement limit is left far above the backend's, which names the
    block."""
    return XpbdSettings(
        spacing=s.xpbd_spacing * MM_PER_M,
        height=s.xpbd_block_height * MM_PER_M,
        dt=s.xpbd_substep,
        max_travel=s.xpbd_max_travel * MM_PER_M,
        iterations=s.xpbd_iterations,
        settle_steps=s.xpbd_settle_steps,
        max_displacement=10.0 * s.xpbd_max_displacement * MM_PER_M,
    )


class XpbdEngine:
    """The sim backend's engine contract over ``XpbdFoam`` plus the guards (module
    docstring); millimetres, radians, seconds.

    Parameters
    ----------
    settings : SimSettings
    world : grc.core.world.World
        The real world, metres; its deformable blocks become meshes, in
        ``world.deformable_blocks()`` order.
    body : (k, 2) array
        The robot's outline in its frame, counter-clockwise, mm.
    dt : float
        The sim backend's step, s: a move of ``steps`` takes at least ``steps * dt``.
    """

    def __init__(self, settings: SimSettings, world, body: np.ndarray, dt: float = 0.0):
        blocks = world.deformable_blocks()
        self.names = tuple(b.name for b in blocks)
        polygons = [counter_clockwise(np.asarray(b.polygon, dtype=float) * MM_PER_M) for b in blocks]
        materials = [foam_material(world.material_of(b)) for b in blocks]
        self.settings = settings
        self.body = np.asarray(body, dtype=float)
        self.dt = float(dt)
        self.foam = XpbdFoam(polygons, materials, self.body, xpbd_settings(settings))
        self._reach = float(np.max(np.linalg.norm(self.body, axis=1)))

    def reset(self, start: np.ndarray) -> float:
        """Every block at rest, the robot at ``start`` ``[x mm, y mm, theta rad]``; s."""
        t = self.foam.reset(start)
        self._check()
        return t

    def pose(self) -> np.ndarray:
        """``[x mm, y mm, theta rad]``."""
        return self.foam.pose()

    def positions(self) -> np.ndarray:
        """Vertex positions ``(n, 2)``, mm."""
        return self.foam.positions()

    def move(self, goal: np.ndarray, turn: float, steps: int) -> float:
        """Drive to ``goal`` (mm) turning by ``turn`` (rad) in at least ``steps * dt`` s
        (the backend's bounded speed), settle, check; simulated s. The engine takes
        more substeps when ``xpbd_max_travel`` asks for them."""
        try:
            t = self.foam.move(goal, turn, steps, duration=steps * self.dt)
        except BackendError:  # the engine's own limit (10x) hit mid-move: say it as the guards do
            self._check()  # (naming the block and xpbd_max_displacement)
            raise
        self._check()
        return t

    def mesh(self) -> Mesh:
        """What ``positions()`` index, for the camera and the truth."""
        f = self.foam
        return Mesh(f.rest, f.triangles, f.block, tuple(LoopOutline(np.asarray(loop)) for loop in f.boundary_loops))

    # ---------------------------------------------------------------- guards

    def _check(self) -> None:
        """The guards (module docstring) over the blocks not asleep: a sleeping block is
        exactly at rest (one compiled pass: ``XpbdFoam.health``)."""
        s, f = self.settings, self.foam
        h = f.health()
        if not h.finite:
            raise BackendError("xpbd: the simulation exploded (vertex positions are not finite)")
        if h.worst < 0:
            return
        if h.displacement > s.xpbd_max_displacement * MM_PER_M:
            raise BackendError(
                f"xpbd: a vertex of block {self.names[f.block[h.worst]]!r} is {h.displacement:.0f} mm from rest "
                f"(xpbd_max_displacement {s.xpbd_max_displacement * MM_PER_M:.0f} mm): foam carried or flung "
                "further than foam goes"
            )
        if h.deepest >= 0 and h.depth > s.xpbd_max_tunnel * MM_PER_M:
            raise BackendError(
                f"xpbd: a vertex of block {self.names[f.block[h.deepest]]!r} is {h.depth:.1f} mm inside the "
                f"robot (xpbd_max_tunnel {s.xpbd_max_tunnel * MM_PER_M:.0f} mm): it tunnelled"
            )
        if s.xpbd_fold_check and h.inverted.any():
            x = f.positions()
            robot = transform_points(f.pose(), self.body)
            grow = s.xpbd_spacing * MM_PER_M
            touched = self._touched(x, robot.min(axis=0) - grow, robot.max(axis=0) + grow)
            folded = sorted({int(b) for b in np.flatnonzero(h.inverted)} - touched)
            if folded:
                raise BackendError(
                    f"xpbd: the foam stayed folded in block(s) {', '.join(repr(self.names[b]) for b in folded)} "
                    "(triangles inverted where the robot does not touch it): it would never recover"
                )

    def _touched(self, x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> set[int]:
        """Blocks with a vertex inside the box ``[lo, hi]`` (mm) round the robot."""
        near = np.all((x >= lo) & (x <= hi), axis=1)
        return {int(b) for b in np.unique(self.foam.block[near])}


def build_engine(x: EngineInputs) -> tuple[XpbdEngine, Mesh]:
    """The ``ENGINES["xpbd"]`` factory of ``grc.backends.sim.backend``."""
    engine = XpbdEngine(x.settings, x.world, x.body, x.dt)
    return engine, engine.mesh()
