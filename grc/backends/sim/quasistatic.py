"""Quasi-static linear foam: the lattice solved for equilibrium at each pose (``model: quasistatic``).

The same lattice as the pymunk foam, no dynamics: pure numpy, no pymunk (a scenario that
selects it runs where pymunk is not installed).
"""

from __future__ import annotations

import numpy as np

from grc.backends.sim.lattice import ANCHOR_K_PER_MM2, K_SHEAR, K_STRUCTURAL, Foam, check_displacement
from grc.backends.sim.settings import SimSettings
from grc.core.errors import BackendError
from grc.core.geometry import nearest_on_boundary, points_in_polygon, transform_points


class QuasiStaticFoam:
    """Quasi-static linear foam: the same lattice, solved for equilibrium at each pose.

    The springs are linearized at rest (a block's stiffness matrix ``K``: axial spring
    stiffness plus the anchors), so a block's displacement ``u`` for contact forces
    ``f`` is ``K^-1 f`` with ``K^-1`` precomputed per block. Frictionless contact: each
    particle the robot reaches gets one constraint ``n . u >= g`` (stay a contact radius
    outside the robot along the normal ``n`` of the surface point nearest its rest
    position); an active-set loop finds the constraints that push (``lambda >= 0``) and
    adds any particle still inside. Path-independent: the foam's shape depends on the
    robot's pose only, so it cannot plough, fold, tunnel or explode; the price is no
    dynamics and no friction.

    The price of linearizing (``bench/bench_quasistatic.py``, the paper's planned path):
    the springs push along their rest directions, so where neighbours move past each
    other by about a spacing (one-sided passes deeper than ~1.5 spacings, passage 3) the
    block bulges out round the robot's edges instead of compressing. States with more
    than 900 mm^2 of overlap lose 0.81 of it as outline area, against 0.95 for the same
    lattice un-linearized and solved to equilibrium and 0.90 for pymunk; shallow ones
    (50-300 mm^2) 1.22, against 1.20 and 1.11 (pymunk stops settling short of
    equilibrium). So the outline area tracks the overlap with correlation 0.983
    (un-linearized 0.996, pymunk 0.996) and the camera, which follows the outline
    (0.998), with 0.980 (pymunk 0.995; ``bench/bench_sim.py``); on paper.yaml one-step
    GRC costs 0.539 of open loop against pymunk's 0.513 (on pymunk's poses of run 0: this
    model 0.546, pymunk 0.520, the un-linearized lattice 0.507). And a covered particle
    leaves by the surface point nearest its rest position, which beside the robot's
    trailing edge can be a higher-energy equilibrium than the one reached by sliding
    round the corner (the block's corner particle in passage 3).
    """

    MAX_ITERATIONS = 30

    def __init__(self, settings: SimSettings, foam: Foam, spacing: float, radius: float, dt: float, body: np.ndarray):
        self.s, self.foam, self.radius, self.spacing, self.dt, self.body = settings, foam, radius, spacing, dt, body
        self.kinv: list[np.ndarray] = []
        area = spacing**2
        for b, sl in enumerate(foam.slices):
            rest = foam.rest[sl]
            n = len(rest)
            k = np.zeros((n, 2, n, 2))
            k[np.arange(n), :, np.arange(n), :] = ANCHOR_K_PER_MM2 * area * foam.stiffness[b] * np.eye(2)
            for pairs, ks in ((foam.structural, K_STRUCTURAL), (foam.shear, K_SHEAR)):
                mine = pairs[(pairs[:, 0] >= sl.start) & (pairs[:, 0] < sl.stop)] - sl.start
                if not len(mine):
                    continue
                i, j = mine[:, 0], mine[:, 1]
                e = rest[j] - rest[i]
                axial = np.einsum("mi,mj->mij", e, e) / np.einsum("mi,mi->m", e, e)[:, None, None]
                blocks = ks * foam.stiffness[b] * axial
                for a, c, sign in ((i, i, 1.0), (j, j, 1.0), (i, j, -1.0), (j, i, -1.0)):
                    np.add.at(k, (a, slice(None), c, slice(None)), sign * blocks)
            self.kinv.append(np.linalg.inv(k.reshape(2 * n, 2 * n)))
        # Each block's rest bounding box, in plain floats: a block whose box misses the
        # robot's reach has no particle to solve (eight numpy tests per move cost more).
        self.boxes = [(float(r[:, 0].min()), float(r[:, 1].min()), float(r[:, 0].max()), float(r[:, 1].max()))
                      if len(r) else None for r in (foam.rest[sl] for sl in foam.slices)]
        self.u = np.zeros_like(foam.rest)
        self.robot = np.zeros(3)

    def reset(self, start: np.ndarray) -> float:
        self.u = np.zeros_like(self.foam.rest)
        self.robot = np.asarray(start, dtype=float).copy()
        self._solve()
        return 0.0

    def pose(self) -> np.ndarray:
        return self.robot.copy()

    def positions(self) -> np.ndarray:
        return self.foam.rest + self.u

    def move(self, goal: np.ndarray, turn: float, steps: int) -> float:
        """Put the robot at ``goal`` (mm) turned by ``turn``; solve. Returns the time the
        motion takes at the bounded speed (``steps`` physics steps), s."""
        self.robot = np.array([goal[0], goal[1], self.robot[2] + turn])
        self._solve()
        check_displacement(self.positions(), self.foam, self.s.max_displacement)
        return steps * self.dt

    def _solve(self) -> None:
        foam, r = self.foam, self.radius
        body = transform_points(self.robot, self.body)
        lo, hi = body.min(axis=0) - r - self.spacing, body.max(axis=0) + r + self.spacing
        (lx, ly), (hx, hy) = lo.tolist(), hi.tolist()
        self.u = np.zeros_like(foam.rest)
        for b, sl in enumerate(foam.slices):
            box = self.boxes[b]
            if box is None or box[2] < lx or box[3] < ly or box[0] > hx or box[1] > hy:
                continue  # no rest position within reach: nothing to solve
            rest = foam.rest[sl]
            near = np.flatnonzero(np.all((rest >= lo) & (rest <= hi), axis=1))
            if len(near):
                self.u[sl] = self._solve_block(b, rest, near, body)

    def _solve_block(self, b: int, rest: np.ndarray, near: np.ndarray, body: np.ndarray) -> np.ndarray:
        """The displacements ``(n, 2)`` mm of block ``b`` (rest positions ``rest``) with
        the robot outline ``body``; ``near`` (ascending) are the particles it can reach.

        The constraints are rows over ``near``: ``on`` marks the active ones, ``con``
        holds ``[nx, ny, g]`` (``n . u >= g``), in particle order.
        """
        r, kinv = self.radius, self.kinv[b]
        dist, q = nearest_on_boundary(rest[near], body)
        inside = points_in_polygon(rest[near], body)
        on = inside | (dist < r)
        con = self._constraints(rest[near], q, dist, inside)
        u = np.zeros_like(rest)
        for _ in range(self.MAX_ITERATIONS):
            if not on.any():
                return u
            rows = np.flatnonzero(on)
            idx = near[rows]
            n, g = con[rows, :2], con[rows, 2]
            dofs = np.stack([2 * idx, 2 * idx + 1], axis=1).reshape(-1)
            sub = kinv[np.ix_(dofs, dofs)].reshape(len(idx), 2, len(idx), 2)
            m = np.einsum("ai,aibj,bj->ab", n, sub, n)
            lam = np.linalg.solve(m, g)
            pulling = lam < -1e-9
            if np.any(pulling):
                on[rows[pulling]] = False  # pulling, not pushing: release them
                continue
            force = np.zeros(2 * len(rest))
            force[dofs] = (n * lam[:, None]).reshape(-1)
            u = (kinv @ force).reshape(-1, 2)
            # Any particle still within a contact radius of the robot gets (or updates)
            # its constraint from where it is now.
            pos = rest[near] + u[near]
            d, q = nearest_on_boundary(pos, body)
            ins = points_in_polygon(pos, body)
            bad = ins | (d < r - 1e-3)
            if not bad.any():
                return u
            fresh = self._constraints(pos[bad], q[bad], d[bad], ins[bad])
            nx, ny, where = fresh[:, 0], fresh[:, 1], rest[near[bad]]
            # n . (rest + u - q) >= r, linear in u: n . u >= r - n . (rest - q)
            fresh[:, 2] = r - (nx * (where[:, 0] - q[bad, 0]) + ny * (where[:, 1] - q[bad, 1]))
            con[bad] = fresh
            on[bad] = True
        raise BackendError(
            f"the quasi-static contact solve did not converge in block {self.foam.names[b]!r} "
            f"after {self.MAX_ITERATIONS} iterations"
        )

    def _constraints(self, points: np.ndarray, q: np.ndarray, d: np.ndarray, inside: np.ndarray) -> np.ndarray:
        """``(k, 3)`` rows ``[nx, ny, g]``: the outward normal at surface points ``q`` for
        ``points`` (at distances ``d``, inside the robot or not) and the normal displacement
        ``g`` each needs (mm); a point on the surface gets ``[0, 0, 0]``."""
        on_surface = d < 1e-9
        safe = np.where(on_surface, 1.0, d)[:, None]
        n = np.where(inside[:, None], (q - points) / safe, (points - q) / safe)
        sigma = np.where(inside, -d, d)  # signed distance of the point outside the surface
        out = np.column_stack([n, self.radius - sigma])
        out[on_surface] = 0.0
        return out
