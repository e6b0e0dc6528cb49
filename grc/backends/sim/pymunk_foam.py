"""Dynamic foam: the lattice as pymunk particles and damped springs (``model: pymunk``).

The design card's choice: particles with mass, damped springs, the robot a kinematic
body of convex pieces with rounded corners. ``move`` drives it along the straight line in
``(x, y, theta)`` at a bounded speed, one step at a time, then lets the foam settle.
Particles collide with the robot only. pymunk runs in mm and s, single-threaded
(threaded spaces are not deterministic), blocks the robot does not touch asleep. The glue
(``reseat``) keeps particles from being ploughed along ahead of a face. Guards stop the
backend with ``BackendError`` naming the reason (the executor logs the run as aborted): a
body faster than ``max_particle_speed`` (an explosion), a particle further than
``max_displacement`` from rest, a fold left in a block the robot has left, a particle
centre inside the robot (tunnelling: the lattice was crushed, one-sided penetration well
beyond 2 cm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk
import pymunk.batch
# chipmunk's own functions, as pymunk calls them (for the foam: see ``Particles``)
from pymunk._chipmunk_cffi import ffi as _ffi, lib as _lib

from grc.backends.sim.lattice import (
    ANCHOR_DAMPING_PER_MM2,
    ANCHOR_K_PER_MM2,
    K_SHEAR,
    K_STRUCTURAL,
    MASS_PER_MM2,
    MM_PER_M,
    SPRING_DAMPING,
    Foam,
    check_displacement,
)
from grc.backends.sim.settings import SimSettings
from grc.core.errors import BackendError
from grc.core.geometry import nearest_on_boundary, points_in_polygon, transform_points, triangle_areas
from grc.core.jit import compiled

SPACE_DAMPING = 1e-6  # velocity fraction kept after one second of free motion
_ROBOT, _CONTACT = 1, 2  # collision categories: particles collide with the robot only
# An exploding body stays fast (the space damping keeps ~90 % of a speed per 8 ms step)
# and a NaN stays NaN, so the guard looking every 4th step catches it at most 3 steps late.
GUARD_EVERY = 4


class PymunkFoam:
    """Dynamic foam: pymunk particles and damped springs; the robot a kinematic body.

    Raises ``BackendError`` (without the time; the backend adds it) when a guard fires.
    """

    def __init__(self, settings: SimSettings, foam: Foam, spacing: float, radius: float, dt: float,
                 body: np.ndarray, pieces: list[np.ndarray]):
        self.s, self.foam, self.spacing, self.radius, self.dt = settings, foam, spacing, radius, dt
        self.body, self.pieces = body, pieces
        self.reach = float(np.max(np.linalg.norm(body, axis=1)))
        self.speed_limit = settings.max_particle_speed * MM_PER_M
        self.space: pymunk.Space | None = None

    # ---------------------------------------------------------------- build

    def reset(self, start: np.ndarray) -> float:
        """Build the space at rest with the robot at ``start`` (mm, mm, rad); settle.
        Returns the simulated time spent, s.

        The numbers come from the foam's ``BuildPlan`` (made once per foam), the foam's
        bodies, circles and springs are made in chipmunk directly (``Particles``): the C
        calls of a build with a pymunk object each, in the same order, so the space is
        the same to the bit (tests/test_speed.py builds both), in a third of the time."""
        s, foam = self.s, self.foam
        space = pymunk.Space()  # single-threaded: Space(threaded=True) is not deterministic
        space.iterations = s.iterations
        space.gravity = (0.0, 0.0)
        space.damping = SPACE_DAMPING
        if s.sleeping:
            space.sleep_time_threshold = s.sleep_time
            space.idle_speed_threshold = s.settle_speed * MM_PER_M
        plan = _build_plan(foam, self.spacing)
        particle_filter = pymunk.ShapeFilter(categories=_CONTACT, mask=_ROBOT)
        # The particles, their circles and the springs in chipmunk directly (``Particles``):
        # the C calls a pymunk object each made, in the order pymunk's add made them.
        self.particles = Particles(space, plan, self.radius, particle_filter, s.friction)
        robot = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        robot.position = (float(start[0]), float(start[1]))
        robot.angle = float(start[2])
        space.add(robot)
        for piece in self.pieces:
            shape = pymunk.Poly(robot, [tuple(map(float, v)) for v in piece])
            shape.filter = pymunk.ShapeFilter(categories=_ROBOT, mask=_CONTACT)
            shape.friction = 1.0  # the pair's friction is the product: settings.friction
            shape.elasticity = 0.0
            space.add(shape)
        self.space, self.robot = space, robot
        self.index = {body_id: i for i, body_id in enumerate(self.particles.ids())}
        self.ids: tuple[bytes, np.ndarray] | None = None
        self.buffer = batch_buffer()
        self.speeds = Speeds(space)
        if s.sleeping:
            # Every block starts asleep, one sleep group per block; contact wakes it.
            for sl in foam.slices:
                self.particles.sleep(sl)
        return self._settle() * self.dt

    # ---------------------------------------------------------------- state

    def pose(self) -> np.ndarray:
        """Robot pose ``[x mm, y mm, theta rad]`` (theta continuous, not wrapped)."""
        return np.array([self.robot.position.x, self.robot.position.y, self.robot.angle])

    def positions(self) -> np.ndarray:
        """Particle positions ``(n, 2)``, mm, in lattice order (batch read, mapped by id)."""
        buf = self.buffer
        buf.clear()
        fields = pymunk.batch.BodyFields.BODY_ID | pymunk.batch.BodyFields.POSITION
        pymunk.batch.get_space_bodies(self.space, fields, buf)
        ids = bytes(memoryview(buf.int_buf()))
        xy = np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(-1, 2)
        if self.ids is None or self.ids[0] != ids:  # the order changes when blocks sleep or wake
            order = memoryview(buf.int_buf()).cast("P").tolist()
            n = len(self.particles)
            rows = np.array([self.index.get(i, -1) for i in order], dtype=np.int64)
            mine = np.flatnonzero(rows >= 0)
            if len(mine) != n:
                raise BackendError(f"the space holds {len(mine)} of the {n} foam particles")
            take = np.empty(n, dtype=np.int64)
            take[rows[mine]] = mine  # lattice index -> row of the batch buffer
            self.ids = (ids, take)
        return xy[self.ids[1]]

    # ---------------------------------------------------------------- motion

    def move(self, goal: np.ndarray, turn: float, steps: int) -> float:
        """Drive the robot by ``turn`` (rad) to ``goal`` (mm) in ``steps`` physics steps,
        then settle. Returns the simulated time spent, s."""
        s, body = self.s, self.robot
        start = np.array([body.position.x, body.position.y])
        velocity = (goal - start) / (steps * self.dt)
        spin = turn / (steps * self.dt)
        angle0 = body.angle
        travel = max(float(np.linalg.norm(velocity)), abs(spin) * self.reach) * self.dt  # mm per step
        every = max(1, int(0.5 * self.spacing / max(travel, 1e-9)))
        # A kinematic body keeps its velocity (no forces, no damping act on it), so it is
        # set once per move.
        body.velocity = (float(velocity[0]), float(velocity[1]))
        body.angular_velocity = spin
        for k in range(steps):
            # The explosion guard reads every body's velocity, a fifth of a step's cost:
            # while driving it looks every GUARD_EVERY steps and at the last one, and
            # every settle step looks anyway (it needs the speed to stop).
            self._step(guard=(k + 1) % GUARD_EVERY == 0 or k + 1 == steps)
            if s.reseat and (k + 1) % every == 0 and k + 1 < steps:
                self._reseat()
        body.velocity = (0.0, 0.0)
        body.angular_velocity = 0.0
        body.position = (float(goal[0]), float(goal[1]))  # exact: no drift from integration
        body.angle = angle0 + turn
        self.space.reindex_shapes_for_body(body)
        settle = 0
        if s.reseat:
            self._reseat()
        settle += self._settle()
        if s.reseat and self._reseat():
            settle += self._settle()
        self._check()
        return (steps + settle) * self.dt

    def _step(self, guard: bool = True) -> float:
        """One physics step; returns the fastest body's speed, mm/s (explosion guard), or
        0 unread when ``guard`` is false."""
        self.space.step(self.dt)
        if not guard:
            return 0.0
        speed = self.speeds.fastest()
        if not speed < self.speed_limit:  # also catches NaN
            raise BackendError(
                f"the simulation exploded: a body moved at {speed / MM_PER_M:.3g} m/s "
                f"(max_particle_speed {self.s.max_particle_speed} m/s)"
            )
        return speed

    def _settle(self) -> int:
        """Step until every body is slower than ``settle_speed``, for at most
        ``settle_time``. Returns the steps taken."""
        settled = self.s.settle_speed * MM_PER_M
        limit = int(math.ceil(self.s.settle_time / self.dt))
        for k in range(limit):
            if self._step() < settled:
                return k + 1
        return limit

    def _reseat(self) -> int:
        """The glue (``SimSettings.reseat``); returns how many particles were put back.

        A particle whose rest position the robot covers belongs at the robot surface
        point nearest that rest position, one contact radius out. Physics can carry it
        elsewhere: ahead of a face that moves along a wall it penetrates (ploughing).
        One further than half a spacing from that place is put there, at rest. A
        particle whose centre the robot swallowed (pulled in round a corner by the
        lattice) is pushed out to the nearest surface point. The geometry is one compiled
        pass (``reseat_moves``): it runs every half spacing of travel, ~400 times a path.
        """
        body = transform_points(self.pose(), self.body)
        which, where = _reseat_kernel()(self.foam.rest, self.positions(), body, self.radius, 0.5 * self.spacing)
        self.particles.place(which.tolist(), where.tolist())
        return len(which)

    # ---------------------------------------------------------------- guards

    def _check(self) -> None:
        """Displacement, fold and tunnelling guards after a move (see ``SimSettings``)."""
        s, foam = self.s, self.foam
        if not len(foam.rest):
            return
        pos = self.positions()
        if not np.all(np.isfinite(pos)):
            raise BackendError("the simulation exploded: particle positions are not finite")
        check_displacement(pos, foam, s.max_displacement)
        body = transform_points(self.pose(), self.body)
        if s.fold_check and len(foam.triangles):
            inverted = triangle_areas(pos, foam.triangles) <= 0.0
            if inverted.any():
                folded = set(foam.block[foam.triangles[inverted, 0]].tolist()) - self._touched(pos, body)
                if folded:
                    names = ", ".join(foam.names[b] for b in sorted(folded))
                    raise BackendError(
                        f"the foam stayed folded in block(s) {names} after the robot left "
                        f"({int(inverted.sum())} lattice triangles inverted): the push was too deep"
                    )
        lo, hi = body.min(axis=0), body.max(axis=0)
        near = np.flatnonzero(np.all((pos >= lo) & (pos <= hi), axis=1))
        if len(near):
            inside = points_in_polygon(pos[near], body)
            if inside.any():
                i = near[np.flatnonzero(inside)[0]]
                raise BackendError(
                    f"a particle of block {foam.names[foam.block[i]]!r} tunnelled into the robot "
                    "(the lattice is crushed: the push is too deep for the pymunk foam; "
                    "backend.sim.model: quasistatic cannot tunnel)"
                )

    def _touched(self, pos: np.ndarray, body: np.ndarray) -> set[int]:
        """Blocks with a particle in contact with (or inside) the robot outline ``body``."""
        reach = self.radius + 1.0
        lo, hi = body.min(axis=0) - reach, body.max(axis=0) + reach
        near = np.flatnonzero(np.all((pos >= lo) & (pos <= hi), axis=1))
        if not len(near):
            return set()
        dist, _ = nearest_on_boundary(pos[near], body)
        touching = (dist < reach) | points_in_polygon(pos[near], body)
        return set(self.foam.block[near[touching]].tolist())



# ---------------------------------------------------------------------- the glue's geometry


def reseat_moves(rest: np.ndarray, pos: np.ndarray, body: np.ndarray, radius: float,
                 tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """The glue's moves: which particles go where (``PymunkFoam._reseat``), in order.

    Parameters
    ----------
    rest, pos : ndarray, shape (n, 2)
        Particles' rest and current positions, mm.
    body : ndarray, shape (k, 2)
        The robot's outline in the world, mm.
    radius : float
        Contact radius, mm: a particle sits this far outside the surface.
    tolerance : float
        A covered particle nearer than this (mm) to its place is left alone.

    Returns
    -------
    which : ndarray of int, shape (m,)
        Particle indices; a later entry for the same particle wins.
    where : ndarray, shape (m, 2)
        Their new positions, mm.
    """

    # Inner functions: numba inlines them, and the module keeps one plain-Python copy.
    def _nearest(px: float, py: float, poly: np.ndarray) -> tuple[float, float, float]:
        """Distance from ``(px, py)`` to the closed polygon's boundary and the nearest point:
        the same arithmetic, in the same order, as ``grc.core.geometry.nearest_on_boundary``
        (first edge wins a tie), so compiled and numpy agree to the bit."""
        best, bx, by = np.inf, 0.0, 0.0
        k = len(poly)
        for j in range(k):
            ax, ay = poly[j, 0], poly[j, 1]
            ex, ey = poly[(j + 1) % k, 0] - ax, poly[(j + 1) % k, 1] - ay
            t = ((px - ax) * ex + (py - ay) * ey) / (ex * ex + ey * ey)
            t = min(max(t, 0.0), 1.0)
            nx, ny = ax + t * ex, ay + t * ey
            d = np.sqrt((px - nx) ** 2 + (py - ny) ** 2)
            if d < best:
                best, bx, by = d, nx, ny
        return best, bx, by

    def _inside(px: float, py: float, poly: np.ndarray) -> bool:
        """Even-odd crossing test, the arithmetic of ``grc.core.geometry.points_in_polygon``."""
        k, odd = len(poly), False
        for j in range(k):
            x0, y0 = poly[j, 0], poly[j, 1]
            x1, y1 = poly[(j + 1) % k, 0], poly[(j + 1) % k, 1]
            if (y0 <= py) != (y1 <= py) and px < x0 + (py - y0) * (x1 - x0) / (y1 - y0):
                odd = not odd
        return odd

    lox, loy = body[:, 0].min() - radius, body[:, 1].min() - radius
    hix, hiy = body[:, 0].max() + radius, body[:, 1].max() + radius
    n = len(rest)
    which = np.empty(2 * n, dtype=np.int64)
    where = np.empty((2 * n, 2))
    m = 0
    for i in range(n):  # covered rest positions: the particle belongs on the surface
        rx, ry = rest[i, 0], rest[i, 1]
        if not (lox <= rx <= hix and loy <= ry <= hiy):
            continue
        d, qx, qy = _nearest(rx, ry, body)
        inside = _inside(rx, ry, body)
        if not ((inside or d < radius) and d > 1e-9):
            continue
        ox, oy = ((qx - rx) / d, (qy - ry) / d) if inside else ((rx - qx) / d, (ry - qy) / d)
        tx, ty = qx + radius * ox, qy + radius * oy
        if np.sqrt((pos[i, 0] - tx) ** 2 + (pos[i, 1] - ty) ** 2) > tolerance:
            which[m], where[m, 0], where[m, 1] = i, tx, ty
            m += 1
    for i in range(n):  # swallowed centres: pushed out to the nearest surface point
        px, py = pos[i, 0], pos[i, 1]
        if not (lox <= px <= hix and loy <= py <= hiy) or not _inside(px, py, body):
            continue
        d, qx, qy = _nearest(px, py, body)
        d = max(d, 1e-9)
        which[m], where[m, 0], where[m, 1] = i, qx + radius * ((qx - px) / d), qy + radius * ((qy - py) / d)
        m += 1
    return which[:m], where[:m]


_reseat_kernel = compiled(reseat_moves)  # the glue, compiled on first use


# ---------------------------------------------------------------------- the build


@dataclass(frozen=True, eq=False)
class BuildPlan:
    """What ``PymunkFoam.reset`` builds, as plain Python numbers in build order: the
    particles, then one entry per damped spring (anchors to the static body, structural,
    shear). The same for every reset of a foam, so it is made once per foam."""

    mass: float  # every particle's, kg-like units of the lattice (``MASS_PER_MM2`` x cell)
    positions: list[tuple[float, float]]  # rest positions, mm
    spring_a: list[int]  # first body of each spring: particle index
    spring_b: list[int]  # second body: a particle index, or -1 for the static body
    anchors: list[tuple[float, float]]  # the spring's anchor on its second body, mm
    rest_length: list[float]  # mm
    stiffness: list[float]
    damping: list[float]


_PLANS: dict[int, tuple[Foam, float, BuildPlan]] = {}  # by id(foam); the foam is kept alive


def _build_plan(foam: Foam, spacing: float) -> BuildPlan:
    """``foam``'s ``BuildPlan`` at lattice ``spacing`` (mm), made at its first reset.

    A backend builds its foam once and resets it once per execution; the numbers here
    (a rest length per pair by ``np.linalg.norm``, the per-block stiffness) are the
    same every time, so they are computed once (~10 ms a reset)."""
    found = _PLANS.get(id(foam))
    if found is not None and found[0] is foam and found[1] == spacing:
        return found[2]
    area = spacing**2
    rest = foam.rest.tolist()
    a, b, anchors, lengths, stiffness, damping = [], [], [], [], [], []
    n = len(rest)
    a += range(n)
    b += [-1] * n
    anchors += map(tuple, rest)
    lengths += [0.0] * n
    stiffness += (ANCHOR_K_PER_MM2 * area * foam.stiffness[foam.block]).tolist()
    damping += (ANCHOR_DAMPING_PER_MM2 * area * foam.damping[foam.block]).tolist()
    for pairs, k in ((foam.structural, K_STRUCTURAL), (foam.shear, K_SHEAR)):
        if not len(pairs):
            continue
        pairs = np.asarray(pairs)
        # One norm per pair, as before: the vectorised norm rounds differently (the 1-D
        # norm is a BLAS dot), and rest lengths an ulp off would change every log.
        lengths += [float(np.linalg.norm(foam.rest[i] - foam.rest[j])) for i, j in pairs]
        owner = foam.block[pairs[:, 0]]
        stiffness += (k * foam.stiffness[owner]).tolist()
        damping += (SPRING_DAMPING * foam.damping[owner]).tolist()
        a += pairs[:, 0].tolist()
        b += pairs[:, 1].tolist()
        anchors += [(0.0, 0.0)] * len(pairs)
    plan = BuildPlan(MASS_PER_MM2 * area, [tuple(p) for p in rest], a, b, anchors, lengths, stiffness, damping)
    _PLANS.clear()  # one foam at a time is the common case; keep the newest
    _PLANS[id(foam)] = (foam, spacing, plan)
    return plan


class Particles:
    """The foam's particles, their contact circles and its damped springs, made in
    chipmunk directly: the C calls a ``pymunk.Body``, ``pymunk.Circle`` and
    ``pymunk.DampedSpring`` each made (``cpBodyNew``, ``cpCircleShapeNew``,
    ``cpDampedSpringNew`` and their setters) and ``Space.add`` made, in the same order,
    without a Python object each. The ~770 bodies, ~770 circles and ~3,400 springs of the
    paper's foam are written a few hundred times a path and never read back one by one;
    their wrappers were most of a reset's cost, and (reference cycles) of the garbage
    collector's.

    A particle's body carries ``index + 1`` as its user data: the ``BODY_ID`` the batch
    reads return (``PymunkFoam.positions``). It holds the space, so the space outlives
    them: on deletion the springs, circles and bodies leave the space, then are freed
    (pymunk's free of the space would otherwise meet them).

    Parameters
    ----------
    space : pymunk.Space
    plan : BuildPlan
    radius : float
        Contact radius, mm.
    shape_filter : pymunk.ShapeFilter
    friction : float
    """

    def __init__(self, space: pymunk.Space, plan: BuildPlan, radius: float, shape_filter, friction: float):
        self.space = space
        self._bodies: list = []
        self._shapes: list = []
        self._springs: list = []
        cp_space = space._space
        body_new, set_data, set_position = _lib.cpBodyNew, _lib.cpBodySetUserData, _lib.cpBodySetPosition
        circle_new, set_filter = _lib.cpCircleShapeNew, _lib.cpShapeSetFilter
        set_friction, set_elasticity = _lib.cpShapeSetFriction, _lib.cpShapeSetElasticity
        cast, origin = _ffi.cast, (0.0, 0.0)
        for i, xy in enumerate(plan.positions):
            body = body_new(plan.mass, math.inf)  # particles never spin
            set_data(body, cast("void *", i + 1))
            set_position(body, xy)
            shape = circle_new(body, radius, origin)
            set_filter(shape, shape_filter)
            set_friction(shape, friction)
            set_elasticity(shape, 0.0)
            self._bodies.append(body)
            self._shapes.append(shape)
        static = space.static_body._body  # made (and added) before the particles are added
        for body in self._bodies:
            _lib.cpSpaceAddBody(cp_space, body)
        for shape in self._shapes:
            _lib.cpSpaceAddShape(cp_space, shape)
        # The springs after the circles: anchors, structural, shear.
        ends = [*self._bodies, static]  # index -1: the static body
        spring_new, add = _lib.cpDampedSpringNew, _lib.cpSpaceAddConstraint
        for i, j, anchor, length, k, c in zip(plan.spring_a, plan.spring_b, plan.anchors, plan.rest_length,
                                              plan.stiffness, plan.damping):
            spring = spring_new(ends[i], ends[j], origin, anchor, length, k, c)
            add(cp_space, spring)
            self._springs.append(spring)

    def __len__(self) -> int:
        return len(self._bodies)

    @property
    def springs(self) -> int:
        """How many springs."""
        return len(self._springs)

    def ids(self) -> range:
        """The particles' body ids, in lattice order (the batch reads' ``BODY_ID``)."""
        return range(1, len(self._bodies) + 1)

    def place(self, which: list[int], where: list[list[float]]) -> None:
        """Put particles ``which`` at ``where`` (mm), at rest (a later entry wins)."""
        bodies, set_position, set_velocity = self._bodies, _lib.cpBodySetPosition, _lib.cpBodySetVelocity
        rest = (0.0, 0.0)
        for i, p in zip(which, where):
            set_position(bodies[i], (p[0], p[1]))
            set_velocity(bodies[i], rest)

    def sleep(self, members: slice) -> None:
        """Put the particles ``members`` to sleep as one group (``Body.sleep_with_group``)."""
        group = self._bodies[members]
        if group:
            _lib.cpBodySleep(group[0])
            for body in group[1:]:
                _lib.cpBodySleepWithGroup(body, group[0])

    def __del__(self) -> None:
        lib, null = _lib, _ffi.NULL
        for spring in self._springs:
            cp_space = lib.cpConstraintGetSpace(spring)
            if cp_space != null:
                lib.cpSpaceRemoveConstraint(cp_space, spring)
            lib.cpConstraintFree(spring)
        for shape in self._shapes:
            cp_space = lib.cpShapeGetSpace(shape)
            if cp_space != null:
                lib.cpSpaceRemoveShape(cp_space, shape)
            lib.cpShapeFree(shape)
        for body in self._bodies:
            cp_space = lib.cpBodyGetSpace(body)
            if cp_space != null:
                lib.cpSpaceRemoveBody(cp_space, body)
            lib.cpBodyFree(body)
        self._springs, self._shapes, self._bodies = [], [], []


def batch_buffer() -> pymunk.batch.Buffer:
    """A ``pymunk.batch.Buffer`` whose C arrays are freed with it.

    pymunk 7.4's ``Buffer`` makes its two arrays with ``pmFloatArrayNew`` and
    ``pmIntArrayNew`` and never frees them (no ``__del__``, no ``ffi.gc``): every buffer
    dropped leaks the arrays at their grown size, ~37 KB a reset for the paper's foam
    (a position read and a velocity read of ~770 bodies), ~370 MB over a 10,000-execution
    sweep. The arrays are handed to ``ffi.gc`` with pymunk's own free functions, which
    free the data (a batch read may have reallocated it) and the struct."""
    buf = pymunk.batch.Buffer()
    buf._float_arr = _ffi.gc(buf._float_arr, _lib.pmFloatArrayFree)
    buf._int_arr = _ffi.gc(buf._int_arr, _lib.pmIntArrayFree)
    return buf


class Speeds:
    """The fastest body's speed in a space (mm/s), read after each guarded step: one
    batch read of every body's velocity (``pymunk.batch.get_space_bodies`` with
    ``VELOCITY``, its C iterator called directly with a request made once), then
    ``sqrt(max(vx^2 + vy^2))``: ~2.5 us a read less, ~3,000 reads a path."""

    def __init__(self, space: pymunk.Space):
        self._cp_space = space._space
        self._buffer = batch_buffer()
        self._request = _ffi.new("pmBatchedData *")
        self._request.fields = pymunk.batch.BodyFields.VELOCITY.value
        self._request.floatArray = self._buffer._float_arr
        self._request.intArray = self._buffer._int_arr
        self._iterator = _ffi.addressof(_lib, "pmSpaceBodyGetIteratorFuncBatched")

    def velocities(self) -> np.ndarray:
        """Every body's ``(vx, vy)``, flat, in the space's body order (mm/s): a view of
        the reader's C array, valid until the next read and while the reader lives."""
        floats = self._buffer._float_arr
        floats.num = self._buffer._int_arr.num = 0
        _lib.cpSpaceEachBody(self._cp_space, self._iterator, self._request)
        return np.frombuffer(_ffi.buffer(floats.arr, 8 * floats.num), dtype=np.float64)

    def fastest(self) -> float:
        """The largest speed, mm/s (NaN if a velocity is NaN; 0 without bodies)."""
        return fastest_speed(self.velocities())


def fastest_speed(v: np.ndarray) -> float:
    """``float(np.sqrt(np.max(v[0::2] ** 2 + v[1::2] ** 2)))`` of flat ``(vx, vy)`` pairs
    (0 when empty): the same operations (a square is one product, a square root is
    correctly rounded either way) on one temporary fewer.

    >>> fastest_speed(np.array([3.0, 4.0, 0.0, -1.0]))
    5.0
    """
    if not len(v):
        return 0.0
    sq = v * v
    return math.sqrt(float((sq[0::2] + sq[1::2]).max()))
