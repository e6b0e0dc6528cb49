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
        self.u = np.zeros_like(foam.rest)
        for b, sl in enumerate(foam.slices):
            rest = foam.rest[sl]
            near = np.flatnonzero(np.all((rest >= lo) & (rest <= hi), axis=1))
            if len(near):
                self.u[sl] = self._solve_block(b, rest, near, body)

    def _solve_block(self, b: int, rest: np.ndarray, near: np.ndarray, body: np.ndarray) -> np.ndarray:
        r, kinv = self.radius, self.kinv[b]
        normals: dict[int, np.ndarray] = {}  # particle -> (nx, ny, g): n . u >= g
        dist, q = nearest_on_boundary(rest[near], body)
        inside = points_in_polygon(rest[near], body)
        for i, d, qi, ins in zip(near, dist, q, inside):
            if ins or d < r:
                normals[int(i)] = self._constraint(rest[i], qi, d, ins)
        u = np.zeros_like(rest)
        for _ in range(self.MAX_ITERATIONS):
            if not normals:
                return u
            idx = np.array(sorted(normals))
            con = np.array([normals[i] for i in idx])
            n, g = con[:, :2], con[:, 2]
            dofs = np.stack([2 * idx, 2 * idx + 1], axis=1).reshape(-1)
            sub = kinv[np.ix_(dofs, dofs)].reshape(len(idx), 2, len(idx), 2)
            m = np.einsum("ai,aibj,bj->ab", n, sub, n)
            lam = np.linalg.solve(m, g)
            if np.any(lam < -1e-9):
                for i in idx[lam < -1e-9]:
                    del normals[int(i)]  # pulling, not pushing: release it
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
            for i, di, qi, inside_now in zip(near[bad], d[bad], q[bad], ins[bad]):
                nx, ny, _ = self._constraint(pos[near == i][0], qi, di, inside_now)
                # n . (rest + u - q) >= r, linear in u: n . u >= r - n . (rest - q)
                gap = r - (nx * (rest[i, 0] - qi[0]) + ny * (rest[i, 1] - qi[1]))
                normals[int(i)] = np.array([nx, ny, gap])
        raise BackendError(
            f"the quasi-static contact solve did not converge in block {self.foam.names[b]!r} "
            f"after {self.MAX_ITERATIONS} iterations"
        )

    def _constraint(self, point: np.ndarray, q: np.ndarray, d: float, inside: bool) -> np.ndarray:
        """``[nx, ny, g]``: outward normal at surface point ``q`` for ``point`` (at
        distance ``d``, inside or not) and the normal displacement ``g`` it needs."""
        if d < 1e-9:
            return np.array([0.0, 0.0, 0.0])
        n = (q - point) / d if inside else (point - q) / d
        sigma = -d if inside else d  # signed distance of the point outside the surface
        return np.array([n[0], n[1], self.radius - sigma])

