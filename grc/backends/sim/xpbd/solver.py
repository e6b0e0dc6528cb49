"""The XPBD foam engine: ``XpbdFoam`` (the sim backend's engine contract), mm, kg, s.

``reset(start) -> s``, ``pose() -> [x mm, y mm, theta rad]``, ``positions() -> (n, 2) mm``,
``move(goal mm, turn rad, steps) -> s``, as ``grc.backends.sim``'s ``_PymunkFoam`` and
``_QuasiStaticFoam``; plus ``reaction_force()``, ``energy()``, ``displaced_area()``,
``outlines()``, ``signed_areas()`` for checks and the camera.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from grc.backends.sim.xpbd import constraints as cons
from grc.backends.sim.xpbd import contact
from grc.backends.sim.xpbd.mesh import build_mesh, ccw, signed_area, triangle_areas
from grc.core.errors import BackendError
from grc.core.jit import cached_njit

G_MM = 9810.0  # gravity, mm / s^2


def base_shear_stiffness(mu, height: float):
    """The glue's foundation stiffness per unit footprint, ``3 mu / H`` (kg / (mm^2 s^2)
    for ``mu`` in kg / (mm s^2) and ``H`` in mm): the base shear a block bonded to the
    table over its whole footprint puts up against the mean in-plane displacement of a
    column of foam.

    Derivation (the thin-layer limit). The 2-D mesh carries each column's mean
    displacement ``u_bar`` over the height ``0 <= z <= H``. The column is bonded at
    ``z = 0`` (``u = 0``) and free at the top (``du/dz = 0``); the in-plane force that
    moves it is carried by the foam's in-plane stresses, spread over the height, so
    ``mu d2u/dz2`` is uniform in ``z`` and the profile is the parabola
    ``u(z) = U (2 z / H - z^2 / H^2)``, whose mean is ``u_bar = 2 U / 3``. The shear at the
    base is ``tau = mu du/dz (0) = 2 mu U / H = 3 mu u_bar / H``. So the base holds each
    mm^2 of footprint with ``k = 3 mu / H``; a rigid shift of a whole block (every column
    alike) is held by ``k`` times its footprint, a turn by ``k`` times its polar moment.
    The parabola is the least shear energy any profile with a still base and a free top
    has for a given mean, so ``3 mu / H`` is the softest a bonded block can be; where the
    robot's vertical face moves the column evenly over its height the base layer is
    sheared harder (stiffer), which this leaves out. A push into the end of a slender
    glued strip decays as ``exp(-y / l)``, ``l = sqrt(E H / k) = H sqrt(2 (1 + nu) / 3)``,
    47 mm for ``H = 50`` mm and ``nu = 0.3`` (tested): blocks of 60-100 mm, as on the
    paper's map, are about two decay lengths across, so their far side still moves a
    fifth to a tenth of the dent.

    >>> round(float(base_shear_stiffness(11.538462, 50.0)), 6)
    0.692308
    """
    return 3.0 * mu / height


def glue_reach(strain, height: float):
    """How far (mm) a column's mean displacement goes before the glued base's shear stress
    stops growing: the base shear strain of the bonded profile is ``3 u_bar / H``
    (``base_shear_stiffness``), so ``u_bar = strain H / 3``.

    >>> float(glue_reach(0.6, 50.0))
    10.0
    """
    return np.asarray(strain, dtype=float) * height / 3.0


@dataclass(frozen=True)
class FoamMaterial:
    """One block's foam.

    ``youngs_modulus``: E, Pa (30 kPa: the soft polyurethane foam of the test bed).
    ``poisson_ratio``: nu, 0 <= nu < 0.5. ``damping``: fraction of vertex velocity removed
    per substep (0..1). ``friction``: Coulomb coefficient robot-foam. ``table_friction``:
    Coulomb coefficient foam-table, on the real weight (``density``; package
    docstring). ``glue``: the glue's foundation stiffness as a fraction of a block bonded
    over its footprint (``base_shear_stiffness``, ``3 mu / height`` per mm^2; 1: bonded,
    the default; 0: not glued). ``glue_strain``: the base shear strain past which the
    glue holds no harder (its force is capped at a mean displacement of ``glue_strain
    height / 3``, ``glue_reach``; ``inf``: linear; package docstring). ``density``: the
    real foam's density, kg/m^3 (table friction's normal force; the simulated inertia
    is mass-scaled, see ``XpbdSettings.kh``).
    """

    youngs_modulus: float = 30e3
    poisson_ratio: float = 0.3
    damping: float = 0.1
    friction: float = 0.3
    table_friction: float = 0.5
    glue: float = 1.0
    glue_strain: float = 0.6
    density: float = 30.0


@dataclass(frozen=True)
class XpbdSettings:
    """Solver settings.

    ``spacing``: mesh size, mm. ``height``: block height, mm. ``dt``: substep, s.
    ``max_travel``: largest robot travel per substep (any point of the robot), mm.
    ``iterations``: solver iterations per substep. ``untangle``: extra passes of only
    the det floor and contact after them (opens triangles wrapped round robot
    corners); ``max_untangle``: up to this many while a pass still found a triangle
    below the floor or a vertex deeper than ``SKIN`` in a contact (8: with a fixed two,
    1 of 240 random gap walks folds a triangle in passing). ``settle_steps``: substeps with the
    robot still after each move. ``kh``: mass scaling (see package docstring): a wave
    crosses ``kh`` of an element per substep. ``j_min``: the floor on ``det F``.
    ``corner_depth``: how deep a robot corner may be inside a block and still push its
    boundary edge (under half an element), mm. ``active_margin``: blocks within this of
    the robot's swept disc are simulated, mm. ``rest_tolerance``: a block far from the
    robot whose vertices are all within this of rest (and slower than
    ``rest_tolerance`` per substep) is put exactly at rest and no longer simulated, mm.
    ``max_displacement``: a vertex further from rest than this stops the engine, mm.
    ``self_contact``: keep each block's surface from passing through itself (off: only
    to measure what it does). ``deep_self_contact``: also, once per substep, push a
    boundary vertex out of any triangle of its own block, not only the skin ones
    (package docstring; off: only to measure).
    """

    spacing: float = 10.0
    height: float = 50.0
    dt: float = 0.02
    max_travel: float = 1.0
    iterations: int = 3
    untangle: int = 2
    max_untangle: int = 8
    settle_steps: int = 5
    kh: float = 0.35
    j_min: float = 0.25
    corner_depth: float = 6.0
    active_margin: float = 5.0
    rest_tolerance: float = 0.05
    max_displacement: float = 200.0
    self_contact: bool = True
    deep_self_contact: bool = True


class XpbdFoam:
    """Crushable 2-D foam blocks pushed by a kinematic robot polygon (package docstring).

    Parameters
    ----------
    blocks : sequence of (k, 2) arrays
        Block polygons, mm, world frame (made counter-clockwise).
    materials : FoamMaterial or sequence of FoamMaterial
        One for all blocks, or one per block.
    robot : (k, 2) array
        The robot polygon in its own frame, mm (any simple polygon, e.g. the L shape).
    settings : XpbdSettings

    Attributes
    ----------
    mesh : Mesh
        The concatenated block meshes (``grc.backends.sim.xpbd.mesh.Mesh``).
    rest : (n, 2) array
        Vertex rest positions, mm.
    triangles : (t, 3) int array
        Counter-clockwise at rest.
    block : (n,) int array
        Block index per vertex.
    boundary_loops : tuple of (k,) int arrays
        Per block, its boundary vertices counter-clockwise (the deformed outline is
        ``positions()[loop]``).
    robot : (k, 2) array
        The robot polygon, counter-clockwise, robot frame, mm.
    """

    def __init__(self, blocks: list[np.ndarray] | tuple[np.ndarray, ...], materials, robot: np.ndarray,
                 settings: XpbdSettings = XpbdSettings()):
        s = self.settings = settings
        polygons = [ccw(p) for p in blocks]
        if isinstance(materials, FoamMaterial):
            materials = [materials] * len(polygons)
        self.materials = tuple(materials)
        if len(self.materials) != len(polygons):
            raise BackendError(f"xpbd: {len(polygons)} blocks but {len(self.materials)} materials")
        for m in self.materials:
            if not (m.youngs_modulus > 0 and 0 <= m.poisson_ratio < 0.5 and 0 <= m.damping < 1 and m.friction >= 0
                    and m.table_friction >= 0 and m.glue >= 0 and m.glue_strain > 0 and m.density > 0):
                raise BackendError(f"xpbd: bad material {m} (E > 0, 0 <= nu < 0.5, 0 <= damping < 1, "
                                   "friction, table_friction, glue >= 0, glue_strain > 0, density > 0)")
        if not (s.spacing > 0 and s.height > 0 and s.dt > 0 and s.max_travel > 0 and s.iterations >= 1
                and s.untangle >= 0 and s.max_untangle >= 0 and s.settle_steps >= 0 and s.kh > 0 and 0 < s.j_min < 1 and s.corner_depth >= 0):
            raise BackendError(f"xpbd: bad settings {s}")
        self.polygons = tuple(polygons)
        mesh = self.mesh = build_mesh(polygons, s.spacing)
        self.rest, self.triangles, self.block = mesh.rest, mesh.triangles, mesh.block
        self.boundary_loops = mesh.loops
        self.robot = ccw(robot)
        self._corner_idx = contact.convex_corners(self.robot)
        self._corners = np.ascontiguousarray(self.robot[self._corner_idx])
        self._reach = float(np.max(np.linalg.norm(self.robot, axis=1)))
        self._block_area = np.array([signed_area(p) for p in mesh_outlines(mesh, mesh.rest)])
        self._init_material()
        self._pose = np.zeros(3)
        self._x = self.rest.copy()
        self._xp = self.rest.copy()
        self._v = np.zeros_like(self.rest)
        self._force = np.zeros(3)
        self._awake = np.zeros(len(polygons), dtype=bool)
        self._all_blocks = np.arange(len(polygons), dtype=np.int64)
        self._ranges: dict[tuple[int, ...], tuple[np.ndarray, np.ndarray]] = {}
        self._work = contact.self_contact_work(int(np.diff(mesh.loop_ptr).max(initial=1)))

    def _init_material(self) -> None:
        s, mesh = self.settings, self.mesh
        self._dminv, area = cons.rest_shapes(mesh.rest, mesh.triangles)
        vol = area * s.height
        per_block = np.array([(*cons.lame(m.youngs_modulus, m.poisson_ratio), m.youngs_modulus * 1e-3,
                               m.poisson_ratio, m.damping, m.friction, m.table_friction, m.glue, m.density,
                               m.glue_strain)
                              for m in self.materials]).reshape(-1, 10)
        mu, lam, e, nu = per_block[mesh.tri_block, :4].T
        self._mu, self._lam, self._vol = mu, lam, vol
        self._alpha_d = 1.0 / (2.0 * mu * vol)
        self._alpha_h = np.where(lam > 0, 1.0 / np.maximum(lam * vol, 1e-300), 1e30)
        # Mass scaling: a density at which an elastic wave crosses kh of an element per
        # substep (the real 30 kg/m^3 makes forces 2.5x high and inverts triangles).
        rho = (e / (1.0 - nu**2)) * s.dt**2 / (s.kh**2 * s.spacing**2)
        n = len(mesh.rest)
        mass = np.zeros(n)
        vertex_area = np.zeros(n)
        for k in range(3):
            np.add.at(mass, mesh.triangles[:, k], rho * vol / 3.0)
            np.add.at(vertex_area, mesh.triangles[:, k], area / 3.0)
        if np.any(mass <= 0):
            raise BackendError("xpbd: a mesh vertex belongs to no triangle")
        self._mass = mass
        self._w0 = 1.0 / mass
        self._w = self._w0.copy()
        vb = per_block[mesh.block]
        # Foundation stiffness per mm^2 of footprint, glue x 3 mu / H (glue = 1: bonded,
        # base_shear_stiffness), its force capped at glue_reach (the base's shear plateau).
        k_glue = vb[:, 7] * base_shear_stiffness(vb[:, 0], s.height)
        self._tether_alpha = np.where(k_glue > 0, 1.0 / np.maximum(k_glue * vertex_area, 1e-300), -1.0)
        self._tether_k = np.where(k_glue > 0, k_glue * vertex_area, 0.0)
        self._tether_reach = glue_reach(vb[:, 9], s.height)
        self._friction = vb[:, 5].copy()
        # Coulomb friction on the real weight N = rho_real g height (vertex area), as the
        # displacement its force gives the mass-scaled vertex over a substep:
        # mu N h^2 / m = mu g h^2 (rho_real / rho_sim).
        rho_sim = (vb[:, 2] / (1.0 - vb[:, 3] ** 2)) * s.dt**2 / (s.kh**2 * s.spacing**2)
        self._table_dx = vb[:, 6] * G_MM * s.dt**2 * (1e-9 * vb[:, 8]) / rho_sim
        self._damping = vb[:, 4].copy()

    # ---------------------------------------------------------------- contract

    def reset(self, start: np.ndarray) -> float:
        """Put every block at rest and the robot at ``start`` ``[x mm, y mm, theta rad]``;
        settle (the robot may start touching foam). Returns the simulated time, s."""
        start = np.asarray(start, dtype=float)
        if start.shape != (3,) or not np.all(np.isfinite(start)):
            raise BackendError(f"xpbd: reset needs a finite [x mm, y mm, theta rad], got {start.tolist()!r}")
        self._x = self.rest.copy()
        self._xp = self.rest.copy()
        self._v = np.zeros_like(self.rest)
        self._pose = start.copy()
        self._awake[:] = False
        return self._run(self._pose, self._pose, 0, self.settings.settle_steps)

    def pose(self) -> np.ndarray:
        """Robot pose ``[x mm, y mm, theta rad]`` (theta continuous, not wrapped)."""
        return self._pose.copy()

    def positions(self) -> np.ndarray:
        """Vertex positions ``(n, 2)``, mm, in mesh order."""
        return self._x.copy()

    def move(self, goal: np.ndarray, turn: float, steps: int = 1, duration: float = 0.0) -> float:
        """Drive the robot in a straight line in ``(x, y, theta)`` to ``goal`` (mm) turned
        by ``turn`` (rad), then settle. The move takes at least ``duration`` s (the
        robot's bounded speed: the sim backend passes ``steps`` times its step) and as
        many substeps as keep any robot point under ``max_travel`` per substep; so the
        robot goes at most ``max_travel / dt`` (50 mm/s) and slower when ``duration``
        says so. ``steps`` is the engine contract's and is not used. Returns simulated s."""
        s = self.settings
        start = self._pose.copy()
        end = np.array([float(goal[0]), float(goal[1]), start[2] + float(turn)])
        if not np.all(np.isfinite(end)) or not math.isfinite(duration) or duration < 0.0:
            raise BackendError(f"xpbd: move needs a finite goal, turn and duration >= 0, got "
                               f"{np.asarray(goal).tolist()!r}, {turn!r}, {duration!r}")
        travel = max(float(np.hypot(*(end[:2] - start[:2]))), abs(float(turn)) * self._reach)
        n_move = max(1, math.ceil(travel / s.max_travel - 1e-9), math.ceil(duration / s.dt - 1e-9))
        t = self._run(start, end, n_move, s.settle_steps)
        self._pose = end
        return t

    # ---------------------------------------------------------------- extras

    def settle(self, steps: int) -> float:
        """``steps`` substeps with the robot still; returns simulated s."""
        return self._run(self._pose, self._pose, 0, int(steps))

    def pin(self, vertices) -> None:
        """Hold ``vertices`` (indices or a boolean mask) at their current position (test
        fixtures: a clamped edge). ``reset`` keeps pins."""
        idx = np.arange(len(self.rest))[vertices]
        self._w[idx] = 0.0
        self._v[idx] = 0.0

    def reaction_force(self) -> np.ndarray:
        """Force of the foam on the robot over the last substep ``[fx, fy]``, N."""
        return -1e-3 * self._force[:2] / self.settings.dt**2

    def reaction_torque(self) -> float:
        """Torque of the foam on the robot about its origin over the last substep, N m."""
        return -1e-6 * self._force[2] / self.settings.dt**2

    def energy(self) -> float:
        """Elastic (triangles and glue) plus kinetic energy, J."""
        e_tri = np.zeros(len(self.triangles))
        cons.triangle_energy(self._x, self.triangles, self._dminv, self._vol, self._mu, self._lam, e_tri)
        d = np.linalg.norm(self._x - self.rest, axis=1)
        kinetic = 0.5 * float(self._mass @ (self._v**2).sum(axis=1))
        return 1e-6 * (float(e_tri.sum()) + cons.tether_energy(self._tether_k, self._tether_reach, d) + kinetic)

    def outlines(self) -> list[np.ndarray]:
        """Each block's deformed outline ``(k, 2)``, mm, counter-clockwise."""
        return mesh_outlines(self.mesh, self._x)

    def displaced_area(self) -> float:
        """Foam area lost against rest, summed over blocks: rest outline area minus
        deformed outline area, mm^2 (what the camera's foam pixel count loses)."""
        return float(self._block_area.sum() - sum(signed_area(o) for o in self.outlines()))

    def signed_areas(self) -> np.ndarray:
        """Signed triangle areas ``(t,)`` now, mm^2 (> 0: not inverted)."""
        return triangle_areas(self._x, self.triangles)

    def robot_polygon(self) -> np.ndarray:
        """The robot polygon in the world at the current pose, mm."""
        out = np.empty_like(self.robot)
        contact.transform(self.robot, self._pose, out)
        return out

    # ---------------------------------------------------------------- plumbing

    def _boxes(self) -> np.ndarray:
        """Each block's current bounding box ``(b, 4)``: lo_x, lo_y, hi_x, hi_y, mm."""
        box = np.zeros((len(self.polygons), 4))
        _update_boxes(self._x, self.mesh.loop_ptr, self.mesh.loop_idx, self._all_blocks, box)
        return box

    def _swept_box(self, start: np.ndarray, end: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A box ``(lo, hi)`` round everything the robot covers moving from ``start`` to
        ``end`` (the polygon's boxes at both ends, or its discs when it turns), grown by
        ``active_margin``, mm."""
        m = self.settings.active_margin
        if abs(float(end[2] - start[2])) > 1e-12:
            lo = np.minimum(start[:2], end[:2]) - self._reach - m
            hi = np.maximum(start[:2], end[:2]) + self._reach + m
            return lo, hi
        a, b = np.empty_like(self.robot), np.empty_like(self.robot)
        contact.transform(self.robot, np.asarray(start, float), a)
        contact.transform(self.robot, np.asarray(end, float), b)
        both = np.concatenate([a, b])
        return both.min(axis=0) - m, both.max(axis=0) + m

    def _active(self, start: np.ndarray, end: np.ndarray, box: np.ndarray) -> np.ndarray:
        """Blocks to simulate: near the robot's swept discs, not yet at rest, and any
        block whose box touches one of those (block-block contact)."""
        lo, hi = self._swept_box(start, end)
        near = np.all(box[:, :2] <= hi, axis=1) & np.all(box[:, 2:] >= lo, axis=1)
        active = near | self._awake
        grow = self.settings.active_margin
        touching = _overlaps(box, grow)
        return active | (touching[active].any(axis=0) if active.any() else active)

    def _run(self, start: np.ndarray, end: np.ndarray, n_move: int, n_settle: int) -> float:
        s, mesh = self.settings, self.mesh
        box = self._boxes()
        active = self._active(start, end, box)
        blocks = np.flatnonzero(active).astype(np.int64)
        if len(blocks):
            verts, tris = self._members(blocks)
            ov = _overlaps(box, s.spacing)
            r, c = np.nonzero(np.triu(ov[np.ix_(blocks, blocks)], 1))  # row-major: a < b, ascending
            pairs = np.stack([blocks[r], blocks[c]], axis=1).astype(np.int64)
            force = np.zeros(3)
            _advance(self._x, self._xp, self._v, self._w, self._mass, self.rest, self.triangles, self._dminv,
                     self._alpha_d, self._alpha_h, self._tether_alpha, self._tether_reach, self._friction, self._table_dx,
                     self._damping, verts, tris, blocks,
                     pairs.reshape(-1, 2), mesh.loop_ptr, mesh.loop_idx, mesh.skin, s.self_contact, s.deep_self_contact, mesh.tri_ptr, self.robot,
                     self._corners, np.asarray(start, float), np.asarray(end, float),
                     n_move, n_settle, s.dt, s.iterations, s.untangle, max(s.untangle, s.max_untangle), s.j_min,
                     s.corner_depth,
                     len(self.polygons), s.spacing, self._work, force)
            self._force = force
            extremes = np.zeros((len(blocks), 5))
            _block_extremes(self._x, self._v, self.rest, mesh.vertex_ptr, blocks, extremes)
            self._check(blocks, extremes)
            self._sleep(blocks, end, extremes)
        else:
            self._force = np.zeros(3)
        return (n_move + n_settle) * s.dt

    def _members(self, blocks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The vertex and triangle indices of ``blocks`` (cached per set of blocks)."""
        key = tuple(blocks.tolist())
        if key not in self._ranges:
            mesh = self.mesh
            verts = np.concatenate([np.arange(mesh.vertex_ptr[b], mesh.vertex_ptr[b + 1]) for b in blocks])
            tris = np.concatenate([np.arange(mesh.tri_ptr[b], mesh.tri_ptr[b + 1]) for b in blocks])
            self._ranges[key] = (verts.astype(np.int64), tris.astype(np.int64))
        return self._ranges[key]

    def _sleep(self, blocks: np.ndarray, end: np.ndarray, extremes: np.ndarray) -> None:
        """Blocks away from the robot and back at rest go exactly to rest and sleep
        (``extremes``: ``_block_extremes`` of ``blocks``)."""
        s, mesh = self.settings, self.mesh
        box = self._boxes()
        lo, hi = self._swept_box(end, end)
        far = np.any(box[blocks, :2] > hi, axis=1) | np.any(box[blocks, 2:] < lo, axis=1)
        still = far & (extremes[:, 2] < s.rest_tolerance) & (extremes[:, 3] * s.dt < s.rest_tolerance)
        self._awake[blocks] = ~still
        for b in blocks[still]:
            sl = slice(mesh.vertex_ptr[b], mesh.vertex_ptr[b + 1])
            pinned = self._w[sl] == 0.0
            keep = self._x[sl][pinned]
            self._x[sl] = self.rest[sl]
            self._x[sl][pinned] = keep
            self._v[sl] = 0.0

    def _check(self, blocks: np.ndarray, extremes: np.ndarray) -> None:
        if np.any(extremes[:, 4] > 0.0):
            raise BackendError("xpbd: the simulation exploded (vertex positions are not finite)")
        k = int(np.argmax(extremes[:, 0]))
        if extremes[k, 0] > self.settings.max_displacement:
            raise BackendError(f"xpbd: a vertex of block {int(blocks[k])} is {extremes[k, 0]:.1f} mm "
                               f"from rest (max_displacement {self.settings.max_displacement:.0f} mm)")

    def health(self) -> Health:
        """The state's soundness over the blocks awake after the last move (a sleeping
        block is exactly at rest), for guards; one compiled pass."""
        mesh = self.mesh
        blocks = np.flatnonzero(self._awake).astype(np.int64)
        robot = self.robot_polygon()
        ints = np.full(2, -1, dtype=np.int64)
        values = np.zeros(2)
        inverted = np.zeros(len(self.polygons), dtype=np.int64)
        finite = _health(self._x, self.rest, self.triangles, mesh.vertex_ptr, mesh.tri_ptr, blocks, robot, ints,
                         values, inverted)
        return Health(finite=bool(finite), worst=int(ints[0]), displacement=float(values[0]), deepest=int(ints[1]),
                      depth=float(values[1]), inverted=inverted)


@dataclass(frozen=True)
class Health:
    """``XpbdFoam.health()``: the soundness of the blocks awake after the last move.

    ``finite``: every vertex position is finite. ``worst``: the awake vertex furthest
    from rest (-1: none awake), ``displacement`` its distance, mm. ``deepest``: the
    awake vertex deepest inside the robot polygon (-1: none inside), ``depth`` its
    distance to the robot's outline, mm. ``inverted``: ``(b,)`` per block the number
    of triangles with signed area <= 0 (0 for a sleeping block).
    """

    finite: bool
    worst: int
    displacement: float
    deepest: int
    depth: float
    inverted: np.ndarray


def mesh_outlines(mesh, x: np.ndarray) -> list[np.ndarray]:
    """Each block's outline ``x[loop]`` for positions ``x (n, 2)``."""
    return [x[loop] for loop in mesh.loops]


def _overlaps(box: np.ndarray, grow: float) -> np.ndarray:
    """``(b, b)`` which boxes overlap once grown by ``grow`` (diagonal False).

    >>> _overlaps(np.array([[0., 0., 1., 1.], [1.5, 0., 2., 1.], [5., 5., 6., 6.]]), 0.3).astype(int).tolist()
    [[0, 1, 0], [1, 0, 0], [0, 0, 0]]
    """
    lo, hi = box[:, :2] - grow, box[:, 2:] + grow
    ov = np.all(lo[:, None, :] <= hi[None, :, :], axis=2) & np.all(lo[None, :, :] <= hi[:, None, :], axis=2)
    np.fill_diagonal(ov, False)
    return ov


@cached_njit()
def _advance(x, xp, v, w, mass, rest, tri, dminv, alpha_d, alpha_h, tether_alpha, tether_reach, friction, table_dx, damping,
             verts, tris, blocks, pairs, loop_ptr, loop_idx, skin, self_contact, deep_self_contact, tri_ptr, robot_local, corners_local, pose0, pose1,
             n_move, n_settle, h, iterations, untangle, max_untangle, j_min, corner_depth, n_blocks, cell, work,
             force_out):
    """``n_move`` substeps moving the robot from ``pose0`` to ``pose1`` linearly in
    ``(x, y, theta)``, then ``n_settle`` with it still, over the active ``verts``,
    ``tris``, ``blocks``. Leaves the last substep's contact sum (kg mm) in ``force_out``."""
    inv_h2 = 1.0 / (h * h)
    lam_d = np.zeros(tri.shape[0])
    lam_h = np.zeros(tri.shape[0])
    lam_t = np.zeros((x.shape[0], 2))
    held = np.zeros(x.shape[0], dtype=np.bool_)
    w_free = w.copy()
    robot = np.empty_like(robot_local)
    corners = np.empty_like(corners_local)
    box = np.zeros((n_blocks, 4))
    pose = np.empty(3)
    prev = np.empty(3)
    total = n_move + n_settle
    for step in range(total):
        f1 = min(step + 1, n_move) / n_move if n_move > 0 else 1.0
        f0 = min(step, n_move) / n_move if n_move > 0 else 1.0
        for d in range(3):
            pose[d] = pose0[d] + f1 * (pose1[d] - pose0[d])
            prev[d] = pose0[d] + f0 * (pose1[d] - pose0[d])
        contact.transform(robot_local, pose, robot)
        contact.transform(corners_local, pose, corners)
        for k in range(verts.shape[0]):
            i = verts[k]
            xp[i, 0], xp[i, 1] = x[i, 0], x[i, 1]
            x[i, 0] += h * v[i, 0]
            x[i, 1] += h * v[i, 1]
            lam_t[i, 0], lam_t[i, 1] = 0.0, 0.0
        for k in range(tris.shape[0]):
            lam_d[tris[k]] = 0.0
            lam_h[tris[k]] = 0.0
        force = np.zeros(3)
        for k in range(verts.shape[0]):
            held[verts[k]] = False
        it = 0
        while True:
            if it < iterations:
                cons.project_triangles(x, w, tri, dminv, alpha_d, alpha_h, lam_d, lam_h, tris, inv_h2)
                cons.project_tethers(x, w, rest, tether_alpha, tether_reach, lam_t, verts, inv_h2)
            for k in range(verts.shape[0]):
                i = verts[k]
                w_free[i] = 0.0 if held[i] else w[i]
            unresolved = cons.project_floor(x, w_free, tri, dminv, tris, j_min)
            if it == iterations + untangle - 1:
                contact.table_friction(x, xp, w, verts, table_dx)
            _update_boxes(x, loop_ptr, loop_idx, blocks, box)
            unresolved += contact.block_pairs(x, w, loop_ptr, loop_idx, pairs, box)
            if self_contact:
                unresolved += contact.self_contact(x, w, loop_ptr, loop_idx, skin, blocks, cell, work)
                if deep_self_contact and it == iterations - 1:
                    unresolved += contact.self_contact_deep(x, w, loop_ptr, loop_idx, tri, tri_ptr, blocks, cell)
            unresolved += contact.robot_corners(x, w, mass, corners, loop_ptr, loop_idx, blocks, box, corner_depth,
                                                pose, force, held)
            unresolved += contact.robot_vertices(x, xp, w, mass, verts, robot, pose, prev, friction, force, held)
            it += 1
            # Untangling goes on while the floor or a contact still had to move something
            # (each pass may push a vertex into another constraint), up to max_untangle.
            if it >= iterations + untangle and (unresolved == 0 or it >= iterations + max_untangle):
                break
        for k in range(verts.shape[0]):
            i = verts[k]
            v[i, 0], v[i, 1] = (x[i, 0] - xp[i, 0]) / h, (x[i, 1] - xp[i, 1]) / h
        for k in range(verts.shape[0]):
            i = verts[k]
            v[i, 0] *= 1.0 - damping[i]
            v[i, 1] *= 1.0 - damping[i]
        if step == total - 1:
            for d in range(3):
                force_out[d] = force[d]


@cached_njit()
def _update_boxes(x, loop_ptr, loop_idx, blocks, box):
    for m in range(blocks.shape[0]):
        b = blocks[m]
        lox, loy, hix, hiy = 1e300, 1e300, -1e300, -1e300
        for k in range(loop_ptr[b], loop_ptr[b + 1]):
            i = loop_idx[k]
            lox, loy = min(lox, x[i, 0]), min(loy, x[i, 1])
            hix, hiy = max(hix, x[i, 0]), max(hiy, x[i, 1])
        box[b, 0], box[b, 1], box[b, 2], box[b, 3] = lox, loy, hix, hiy


@cached_njit()
def _block_extremes(x, v, rest, vertex_ptr, blocks, out):
    """Per block of ``blocks`` into ``out (len(blocks), 5)``: the largest distance from
    rest (mm), the vertex with it, the largest coordinate offset from rest (mm), the
    largest velocity coordinate (mm/s), and 1 if a position is not finite."""
    for m in range(blocks.shape[0]):
        b = blocks[m]
        worst, at, off, speed, bad = -1.0, -1, 0.0, 0.0, 0.0
        for i in range(vertex_ptr[b], vertex_ptr[b + 1]):
            dx, dy = x[i, 0] - rest[i, 0], x[i, 1] - rest[i, 1]
            if not (math.isfinite(dx) and math.isfinite(dy)):
                bad = 1.0
                continue
            d = math.sqrt(dx * dx + dy * dy)
            if d > worst:
                worst, at = d, i
            off = max(off, abs(dx), abs(dy))
            speed = max(speed, abs(v[i, 0]), abs(v[i, 1]))
        out[m, 0], out[m, 1], out[m, 2], out[m, 3], out[m, 4] = worst, at, off, speed, bad


@cached_njit()
def _health(x, rest, tri, vertex_ptr, tri_ptr, blocks, robot, ints, values, inverted):
    """``XpbdFoam.health``'s pass: ``ints = [worst, deepest]``, ``values = [displacement,
    depth]``, ``inverted[b]`` counts; returns whether every position is finite."""
    finite = True
    for i in range(x.shape[0]):
        if not (math.isfinite(x[i, 0]) and math.isfinite(x[i, 1])):
            finite = False
    lox, loy, hix, hiy = 1e300, 1e300, -1e300, -1e300
    for e in range(robot.shape[0]):
        lox, loy = min(lox, robot[e, 0]), min(loy, robot[e, 1])
        hix, hiy = max(hix, robot[e, 0]), max(hiy, robot[e, 1])
    values[0], values[1] = 0.0, 0.0
    for m in range(blocks.shape[0]):
        b = blocks[m]
        for i in range(vertex_ptr[b], vertex_ptr[b + 1]):
            px, py = x[i, 0], x[i, 1]
            d = math.sqrt((px - rest[i, 0]) ** 2 + (py - rest[i, 1]) ** 2)
            if ints[0] < 0 or d > values[0]:
                ints[0], values[0] = i, d
            if lox <= px <= hix and loy <= py <= hiy and contact.in_polygon(px, py, robot):
                depth = contact.nearest_on_polygon(px, py, robot)[2]
                if ints[1] < 0 or depth > values[1]:
                    ints[1], values[1] = i, depth
        n = 0
        for t in range(tri_ptr[b], tri_ptr[b + 1]):
            i0, i1, i2 = tri[t, 0], tri[t, 1], tri[t, 2]
            area = ((x[i1, 0] - x[i0, 0]) * (x[i2, 1] - x[i0, 1]) - (x[i1, 1] - x[i0, 1]) * (x[i2, 0] - x[i0, 0]))
            if not area > 0.0:
                n += 1
        inverted[b] = n
    return finite
