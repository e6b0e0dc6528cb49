"""Settings of the sim backend (scenario section ``backend.sim``). No pymunk here.

All values are SI: metres, seconds, radians. The sim converts to millimetres inside.
The defaults are the calibrated foam of ``bench/bench_sim.py`` (10 mm lattice): see the
field docs for why each value is what it is.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from grc.core.settings import require

# The default physics step of the calibrated foam (unit multipliers) at a 10 mm lattice,
# seconds. Particle mass scales with spacing^2 while the lattice springs and their
# damping do not (that keeps the material the same at every spacing), so the damping
# rate per particle grows as 1/spacing^2 and the stable step shrinks as spacing^2.
# Largest stable step found by ``bench/bench_sim.py --dt-search`` (a 15 mm push and
# release): 9 ms at 10 mm, 5 ms at 7.5 mm, 2 ms at 5 mm.
DEFAULT_DT_AT_10MM = 0.008
# How slow and fine the motion may be: below these one move takes millions of physics
# steps (a 5 mm move at 1 mm/s is 250 xpbd substeps of 20 ms; at 0.1 ms substeps with
# the default speed, 500).
MIN_SPEED = 1e-3  # m/s
MIN_TURN_RATE = 1e-2  # rad/s
MIN_XPBD_SUBSTEP = 1e-4  # s
MIN_XPBD_TRAVEL = 1e-5  # m
MAX_XPBD_SETTLE_STEPS = 1000
# A block thinner than this flung a vertex (1e-9 m: its triangles' mass and stiffness vanish); 1 mm runs.
MIN_XPBD_BLOCK_HEIGHT = 1e-3  # m


def stable_dt(spacing: float, stiffness: float = 1.0, damping: float = 1.0) -> float:
    """Default physics step (s) for lattice ``spacing`` (m) and the stiffest and most
    damped materials' multipliers: 8 ms at 10 mm, scaling as ``spacing^2``, divided by
    ``sqrt(stiffness)`` or ``damping`` when above 1.

    >>> round(stable_dt(0.01), 6), round(stable_dt(0.005), 6), round(stable_dt(0.01, stiffness=4.0), 6)
    (0.008, 0.002, 0.004)
    """
    return DEFAULT_DT_AT_10MM * (spacing / 0.01) ** 2 / max(1.0, stiffness**0.5, damping)


@dataclass(frozen=True)
class SimSettings:
    """The physics and actuation of the simulated test bed.

    Lattice and time
    ----------------
    ``model``: how the foam lattice is solved. ``pymunk``: dynamics (mass, damped
    springs, contacts), the design card's choice. ``quasistatic``: the linearized lattice
    solved for equilibrium at each pose with frictionless contact; path-independent, so
    it cannot plough, fold, tunnel or explode, and its physics costs a fifth of pymunk's
    (an execution of the paper path 0.6-0.75 of the time), but its linear springs read deep
    one-sided passes low (camera-versus-overlap correlation 0.980 on the paper path,
    pymunk 0.995; one-step GRC 0.539 of open loop on paper.yaml, pymunk 0.513: see
    ``quasistatic.QuasiStaticFoam``). ``xpbd``: a
    crushable triangle-mesh foam (below) that survives what the lattices cannot (a 10 mm
    gap for the 80 mm robot, 32.5 mm a side in scenarios/deep.yaml: 40 of 40 executions complete;
    0 of 40 paper executions (4 controllers x 10) with gap C1-C2 at 40 or at 10 mm
    aborted, against 9 and 10 of 10 with pymunk, issue 13). It is not the default: on the paper
    scenario (10 executions per controller, the bonded glue) it reproduces claims 1, 2
    and 4 (cost vs open loop 0.779 [0.766, 0.787] zero-step, 0.579 [0.575, 0.584]
    one-step, 0.809 damped; pymunk 0.689, 0.512, 0.713) but not 3: one-step's commanded
    path oscillates more than zero-step's, +8.9 mm [4.1, 14.1] (pymunk +7.1 mm [-0.3,
    15.1], inconclusive). Both models show the same: one-step's corrections are larger
    (5.3 against 3.4 mm a step) and change direction less often (33 against 45 times a
    path), so its lateral path varies more in passages 1 and 2 and less in 3; pymunk's
    zero-step runs vary more from run to run (standard deviation 13.9 against 8.6 mm),
    which widens its interval across 0. Its camera cost follows the foam's
    (``compressed_mm2``) with correlation 0.998 on the paper path (pymunk 0.998),
    0.9997 on deep.yaml's, 0.9987 on the quick scenario's gap path and 0.998 on its
    planned path, where a deep push shifts block L up to 16 mm past the map's edge,
    inside the camera's 20 mm margin (``camera.margin: 0``: 0.940 and 0.961 there).
    pymunk's lattice is crushed by one-sided penetrations along a wall well beyond 2 cm: open-loop
    runs of the paper scenario (2.5 cm in passage 3) complete at the defaults (15 of 15
    seeds) but not at 7.5 or 5 mm, nor with dt 7.5 ms (1 of 5 aborted) or without
    ``reseat`` (2 of 5 aborted). See bench/bench_sim.py.
    ``spacing``: foam lattice spacing, m. 10 mm: finer lattices do not track the
    overlap cost better (camera/overlap ratio 1.33 / 1.26 / 1.27 at 10 / 7.5 / 5 mm on
    the paper's planned path, 0.94 / 0.96 / 0.96 open loop in the real world), cost 2.5
    and 12 times as much per move, and crush sooner.
    ``dt``: physics step, s; ``None`` picks ``stable_dt(spacing, stiffest material)``,
    further capped so the robot moves at most half a contact radius per step.
    ``iterations``: contact/constraint solver iterations; 4 is stable at 5-10 mm (the
    prototype: 1-2 explode at 5 mm; 8 or 16 do not stop the crushing above).

    Motion (the PR2 holding the robot rigidly)
    ------------------------------------------
    ``max_speed``: fastest speed of any footprint point while moving, m/s.
    ``max_turn_rate``: rad/s; the turn is slowed further so no point exceeds ``max_speed``
    (for the paper's L that bound, 1.4 rad/s, is the one that acts).
    ``settle_time``: after a move the foam settles for at most this long, s ...
    ``settle_speed``: ... or until every particle is slower than this, m/s. The foam is
    then within 0.4-0.7 mm of equilibrium (slow overdamped modes); 0.5 mm/s gets 0.16 mm
    for 35 % more time. Crushed contact chatters and always takes ``settle_time``.
    ``actuator_noise_std``: ``[x, y, theta]`` standard deviations (m, m, rad) of the
    error between the commanded and the reached pose, drawn from the reset's seed.
    ``actuator_bias``: ``[x, y, theta]`` constant error added to every reached pose.

    Contact geometry
    ----------------
    ``contact_radius``: radius of each particle's contact circle, m; ``None`` is 0.45
    spacing (4.5 mm at 10 mm). The lattice is inset by it, so the foam's contact surface
    is the block's outline (without the inset a 70 mm gap would shrink by two radii).
    Larger than half a spacing, boundary particles sit deep under a face that meets
    them edge-on and are ploughed.
    ``robot_corner_radius``: the robot's corners are rounded by this, m; sharp corners
    snag particles and fold the lattice. Must exceed half the gap between neighbouring
    contact circles, or a corner can slip between two particles.
    ``friction``: robot-foam Coulomb friction coefficient. 0: with friction the robot
    drags the wall it slides along (17 mm particle displacement at 5 mm penetration
    with 0.5) and the foam folds sooner.
    ``reseat``: the glue keeps a particle whose rest position the robot covers at the
    robot surface nearest that rest position; a particle carried along ahead of a face
    (ploughed) is put back there, and one whose centre the robot swallowed is pushed
    out. Without it a 1 cm one-sided pass along a wall drags particles 19 mm (with it
    13 mm), and 2 of 5 open-loop paper runs abort.

    Speed and guards
    ----------------
    ``sleeping``: let blocks the robot does not touch sleep (each block sleeps alone:
    its anchor springs tie it to the static body, which joins no sleep group); no less
    accurate than staying awake.
    ``sleep_time``: a block idle (slower than ``settle_speed``) this long sleeps, s.
    ``max_particle_speed``: a particle faster than this means the simulation exploded,
    m/s; the backend stops with ``BackendError``. Particles snapping round a robot
    corner reach 2-3 m/s; an explosion passes 20 m/s within a few steps.
    ``max_displacement``: a particle further than this from its rest position, m, means
    the foam tore or exploded: ``BackendError``.
    ``fold_check``: raise ``BackendError`` when the foam stays folded: a lattice
    triangle inverted in a block the robot no longer touches (its dent would never
    recover). Triangles inverted under the robot (one-sided passes along a wall of 1 cm
    and more) are counted in ``Frame.truth["inverted_triangles"]``; they unfold when the
    robot leaves (measured: dents under 0.1 mm after 1.5 and 2 cm passes).

    The xpbd model (``model: xpbd``, ``grc.backends.sim.xpbd``)
    -----------------------------------------------------------
    A crushable triangle-mesh foam (XPBD, fixed-corotated, plane stress) that takes its
    material from ``materials.<name>`` (``youngs_modulus`` Pa x ``stiffness``,
    ``poisson_ratio``, ``damping``, ``friction``, ``table_friction``, ``glue``). Of the
    fields above it uses the motion fields and the actuator error; ``spacing``, ``dt``,
    ``iterations``, the contact geometry, ``sleeping`` and the lattice guards are the
    lattice's. Its own:
    ``xpbd_spacing``: mesh size, m (10 mm: 5 mm needs more iterations and inverts).
    ``xpbd_substep``: XPBD substep, s (20 ms; the foam's inertia is mass-scaled to it).
    ``xpbd_max_travel``: largest travel of any robot point per substep, m (1 mm, under
    a fifth of an element, so contact inside every iteration cannot be jumped).
    ``xpbd_iterations``: solver iterations per substep (3).
    ``xpbd_settle_steps``: substeps with the robot still after each move (5).
    ``xpbd_block_height``: the foam blocks' height, m (50 mm, >= 1 mm; sets the triangles'
    volume, so the force per mm of intrusion).
    ``xpbd_max_displacement``: a vertex further than this from rest stops the run, m
    (0.2: foam carried ahead of a flat front goes up to 150 mm in a 10 mm gap drag).
    ``xpbd_max_tunnel``: a vertex deeper than this inside the robot after a move stops
    the run, m (contact keeps vertices on the robot's surface; 5 mm is half an element).
    ``xpbd_fold_check``: stop the run when a triangle stays inverted in a block the
    robot does not touch (transient inversions round a robot corner heal in 5
    substeps; the count is ``Frame.truth["inverted_triangles"]``).
    """

    model: Literal["pymunk", "quasistatic", "xpbd"] = "pymunk"
    spacing: float = 0.01
    dt: float | None = None
    iterations: int = 4
    max_speed: float = 0.1
    max_turn_rate: float = 1.5
    settle_time: float = 0.2
    settle_speed: float = 0.002
    actuator_noise_std: tuple[float, float, float] = (0.0005, 0.0005, 0.002)
    actuator_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    contact_radius: float | None = None
    robot_corner_radius: float = 0.003
    friction: float = 0.0
    reseat: bool = True
    sleeping: bool = True
    sleep_time: float = 0.05
    max_particle_speed: float = 10.0
    max_displacement: float = 0.04
    fold_check: bool = True
    xpbd_spacing: float = 0.01
    xpbd_substep: float = 0.02
    xpbd_max_travel: float = 0.001
    xpbd_iterations: int = 3
    xpbd_settle_steps: int = 5
    xpbd_block_height: float = 0.05
    xpbd_max_displacement: float = 0.2
    xpbd_max_tunnel: float = 0.005
    xpbd_fold_check: bool = True

    def __post_init__(self) -> None:
        require(0.002 <= self.spacing <= 0.05, "spacing", f"must be in [0.002, 0.05] m, got {self.spacing}")
        if self.dt is not None:
            require(0.0 < self.dt <= 0.05, "dt", f"must be in (0, 0.05] s, got {self.dt}")
            require(
                self.max_speed * self.dt <= 0.5 * self.radius,
                "dt",
                f"the robot would move {self.max_speed * self.dt * 1e3:.2f} mm per step, more than half "
                f"the contact radius ({self.radius * 1e3:.2f} mm): lower dt or max_speed",
            )
        require(1 <= self.iterations <= 100, "iterations", f"must be in [1, 100], got {self.iterations}")
        # Lower bounds: a move is simulated to its end, and the execution timeout is
        # checked between moves, so 1e-9 m/s (or rad/s) hung a run in its first move.
        require(self.max_speed >= MIN_SPEED, "max_speed", f"must be >= {MIN_SPEED} m/s, got {self.max_speed}")
        require(self.max_turn_rate >= MIN_TURN_RATE, "max_turn_rate",
                f"must be >= {MIN_TURN_RATE} rad/s, got {self.max_turn_rate}")
        require(self.settle_time >= 0.0, "settle_time", f"must be >= 0 s, got {self.settle_time}")
        require(self.settle_speed > 0.0, "settle_speed", f"must be > 0 m/s, got {self.settle_speed}")
        require(
            all(v >= 0.0 for v in self.actuator_noise_std),
            "actuator_noise_std",
            f"must be >= 0, got {list(self.actuator_noise_std)}",
        )
        if self.contact_radius is not None:
            require(
                0.0 < self.contact_radius < self.spacing,
                "contact_radius",
                f"must be in (0, spacing) = (0, {self.spacing}) m, got {self.contact_radius}",
            )
        require(
            self.robot_corner_radius >= 0.0, "robot_corner_radius", f"must be >= 0 m, got {self.robot_corner_radius}"
        )
        gap = self.spacing - 2.0 * self.radius
        require(
            gap < 2.0 * self.robot_corner_radius,
            "robot_corner_radius",
            f"the {gap * 1e3:.1f} mm gap between contact circles (spacing - 2 contact_radius) must be "
            f"narrower than the rounded corner ({2e3 * self.robot_corner_radius:.1f} mm across), or "
            "corners slip between particles",
        )
        require(self.friction >= 0.0, "friction", f"must be >= 0, got {self.friction}")
        require(self.sleep_time > 0.0, "sleep_time", f"must be > 0 s, got {self.sleep_time}")
        require(
            self.max_particle_speed > 2.0 * self.max_speed,
            "max_particle_speed",
            f"must exceed twice max_speed ({2 * self.max_speed} m/s), got {self.max_particle_speed}",
        )
        require(self.max_displacement > 0.0, "max_displacement", f"must be > 0 m, got {self.max_displacement}")
        require(
            0.002 <= self.xpbd_spacing <= 0.05, "xpbd_spacing", f"must be in [0.002, 0.05] m, got {self.xpbd_spacing}"
        )
        # (as above: 1e-9 s or m, or 1e9 settle steps, hung the first move)
        require(MIN_XPBD_SUBSTEP <= self.xpbd_substep <= 0.1, "xpbd_substep",
                f"must be in [{MIN_XPBD_SUBSTEP}, 0.1] s, got {self.xpbd_substep}")
        require(
            MIN_XPBD_TRAVEL <= self.xpbd_max_travel <= 0.5 * self.xpbd_spacing,
            "xpbd_max_travel",
            f"must be in [{MIN_XPBD_TRAVEL}, xpbd_spacing / 2] m, got {self.xpbd_max_travel}",
        )
        require(1 <= self.xpbd_iterations <= 100, "xpbd_iterations", f"must be in [1, 100], got {self.xpbd_iterations}")
        require(0 <= self.xpbd_settle_steps <= MAX_XPBD_SETTLE_STEPS, "xpbd_settle_steps",
                f"must be in [0, {MAX_XPBD_SETTLE_STEPS}], got {self.xpbd_settle_steps}")
        require(self.xpbd_block_height >= MIN_XPBD_BLOCK_HEIGHT, "xpbd_block_height",
                f"must be >= {MIN_XPBD_BLOCK_HEIGHT} m, got {self.xpbd_block_height}")
        for name in ("xpbd_max_displacement", "xpbd_max_tunnel"):
            require(getattr(self, name) > 0.0, name, f"must be > 0 m, got {getattr(self, name)}")

    @property
    def radius(self) -> float:
        """The contact radius in use, m."""
        return 0.45 * self.spacing if self.contact_radius is None else self.contact_radius

    def step(self, stiffness: float = 1.0, damping: float = 1.0) -> float:
        """The physics step to use, s: ``dt`` if set, else ``stable_dt`` for the stiffest
        and most damped materials' multipliers, capped so the robot moves at most half a
        contact radius per step."""
        if self.dt is not None:
            return self.dt
        return min(stable_dt(self.spacing, stiffness, damping), 0.5 * self.radius / self.max_speed)
