"""Settings of the sim backend (scenario section ``backend.sim``). No pymunk here.

All values are SI: metres, seconds, radians. The sim converts to millimetres inside.
The defaults are the calibrated foam of ``bench/bench_sim.py`` (10 mm lattice): see the
field docs for why each value is what it is.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from grc.config import require

# The largest stable step of the calibrated foam (unit multipliers) at a 10 mm lattice,
# seconds. Particle mass scales with spacing^2 while the lattice springs and their
# damping do not (that keeps the material the same at every spacing), so the damping
# rate per particle grows as 1/spacing^2 and the stable step shrinks as spacing^2:
# measured 10 ms at 10 mm, 5.6 ms at 7.5 mm, 2.5 ms at 5 mm (bench/bench_sim.py).
STABLE_DT_AT_10MM = 0.010


def stable_dt(spacing: float, stiffness: float = 1.0, damping: float = 1.0) -> float:
    """Default physics step (s) for lattice ``spacing`` (m) and the stiffest and most
    damped materials' multipliers: 80 % of the largest stable step.

    >>> round(stable_dt(0.01), 6), round(stable_dt(0.005), 6)
    (0.008, 0.002)
    """
    return 0.8 * STABLE_DT_AT_10MM * (spacing / 0.01) ** 2 / max(1.0, stiffness**0.5, damping)


@dataclass(frozen=True)
class SimSettings:
    """The physics and actuation of the simulated test bed.

    Lattice and time
    ----------------
    ``model``: how the foam lattice is solved. ``pymunk``: dynamics (mass, damped
    springs, contacts), the design card's choice. ``quasistatic``: the linearized lattice
    solved for equilibrium at each pose with frictionless contact; path-independent, so
    it cannot plough, fold, tunnel or explode (and it is faster). pymunk's lattice is
    crushed by one-sided wall penetrations beyond about 2 cm, which open-loop execution of
    the paper scenario reaches in passage 3 (bench/bench_sim.py).
    ``spacing``: foam lattice spacing, m. 10 mm keeps the camera's area loss within a
    few per cent of the 5 mm lattice at a third of the cost (bench/bench_sim.py).
    ``dt``: physics step, s; ``None`` picks ``stable_dt(spacing, stiffest material)``,
    further capped so the robot moves at most half a contact radius per step.
    ``iterations``: contact/constraint solver iterations; 4 is stable at 5-10 mm, 1-2
    explode at 5 mm.

    Motion (the PR2 holding the robot rigidly)
    ------------------------------------------
    ``max_speed``: fastest speed of any footprint point while moving, m/s.
    ``max_turn_rate``: rad/s; the turn is slowed further so no point exceeds ``max_speed``.
    ``settle_time``: after a move the foam settles for at most this long, s ...
    ``settle_speed``: ... or until every particle is slower than this, m/s.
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
    (ploughed) is put back there. Without it a 1 cm one-sided pass along a wall drags
    particles 19 mm and the camera over-reads the cost by 12 %; with it, 11 mm and 1 %.

    Speed and guards
    ----------------
    ``sleeping``: let blocks the robot does not touch sleep (each block sleeps alone:
    its anchor springs tie it to the static body, which joins no sleep group).
    ``sleep_time``: a block idle (slower than ``settle_speed``) this long sleeps, s.
    ``max_particle_speed``: a particle faster than this means the simulation exploded,
    m/s; the backend stops with ``BackendError``.
    ``max_displacement``: a particle further than this from its rest position, m, means
    the foam tore or exploded: ``BackendError``.
    ``fold_check``: raise ``BackendError`` when the foam stays folded: a lattice
    triangle inverted in a block the robot no longer touches (its dent would never
    recover). Triangles inverted under the robot (one-sided passes deeper than about
    1.5 cm) are counted in ``Frame.truth["inverted_triangles"]``; they unfold when the
    robot leaves (measured) unless this check fires.
    """

    model: Literal["pymunk", "quasistatic"] = "pymunk"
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
        require(self.max_speed > 0.0, "max_speed", f"must be > 0 m/s, got {self.max_speed}")
        require(self.max_turn_rate > 0.0, "max_turn_rate", f"must be > 0 rad/s, got {self.max_turn_rate}")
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
        require(self.robot_corner_radius >= 0.0, "robot_corner_radius", f"must be >= 0 m, got {self.robot_corner_radius}")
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
