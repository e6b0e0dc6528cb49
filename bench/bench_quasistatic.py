"""Where the quasi-static foam and the pymunk foam differ (a script, not a test).

    python bench/bench_quasistatic.py                    # the paper's planned path, open loop
    python bench/bench_quasistatic.py --replay LOG.mcap  # the poses a logged execution reached
                                                         # (repeatable: sums per log)

Drives the *same* poses (noise-free actuation) through each foam model and reads, per
state, the geometric truth ``penetration_mm2`` (footprint over the undeformed foam) and
``compressed_mm2`` (the foam area the deformed outlines lost: what the camera measures,
less foam under the robot), plus the camera's loss (foam pixels of the reference frame
minus this frame's). Models:

- ``pymunk``: the default dynamics;
- ``pymunk-settled``: the same, settled until slower than 0.2 mm/s for up to 2 s (the
  default stops at 2 mm/s or 0.2 s, short of equilibrium);
- ``quasistatic``: the lattice linearized at rest, equilibrium per pose;
- ``exact`` (``--exact``): the referee, the *un-linearized* lattice (springs act along
  where they point, not where they pointed at rest) minimised to equilibrium against the
  robot (frictionless penalty contact) from quasistatic's solution and from the previous
  state's, the lower energy kept. Slow (L-BFGS per state); it shows what linearization
  costs at the same contact.

Prints the correlations (camera vs penetration, compressed vs penetration, camera vs
compressed), the sum ratios compressed / penetration by how deep the state is (its
overlap: 50-300, 300-600, 600-900 and over 900 mm^2), and the states where the models
differ most.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from grc.backends import load_scenario as load  # noqa: E402
from grc.backends.sim.backend import SimBackend  # noqa: E402
from grc.backends.sim.lattice import ANCHOR_K_PER_MM2, K_SHEAR, K_STRUCTURAL, MM_PER_M  # noqa: E402
from grc.core.geometry import nearest_on_boundary, points_in_polygon, polygon_area, transform_points  # noqa: E402
from grc.plan import plan_scenario  # noqa: E402

MODELS = {
    "pymunk": {"model": "pymunk"},
    "pymunk-settled": {"model": "pymunk", "settle_speed": 0.0002, "settle_time": 2.0},
    "quasistatic": {"model": "quasistatic"},
}
BINS = ((50, 300), (300, 600), (600, 900), (900, np.inf))  # overlap, mm^2
BIN_LABEL = "50-300/300-600/600-900/>900 mm^2"
CONTACT_K = 2e6  # penalty stiffness of the referee's contact (mass units mm^-1 s^-2): 0.01 mm at 20 N


def foam_area(image: np.ndarray, colour) -> int:
    """Foam pixels of a frame: within a colour distance of the foam colour (bench_sim's measure)."""
    return int((np.abs(image.astype(np.int32) - np.array(colour)).sum(axis=2) < 40).sum())


def replay_poses(path: Path) -> np.ndarray:
    """The ``reached`` poses (m, rad) of a log's ``/grc/step`` messages, in order."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        steps = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=["/grc/step"])]
    return np.array([s["reached"] for s in sorted(steps, key=lambda s: s["n"])], dtype=float)


class Exact:
    """The un-linearized lattice of a quasistatic engine, solved for equilibrium per pose."""

    def __init__(self, backend: SimBackend):
        from scipy.optimize import minimize  # bench only: scipy is a test dependency

        self.minimize = minimize
        eng = self.eng = backend._engine
        foam = self.foam = backend._foam
        self.outlines = backend._mesh.outlines
        self.rest = foam.rest
        pairs, ks = [], []
        for p, k in ((foam.structural, K_STRUCTURAL), (foam.shear, K_SHEAR)):
            pairs.append(p)
            ks.append(k * foam.stiffness[foam.block[p[:, 0]]])
        self.pairs, self.ks = np.concatenate(pairs), np.concatenate(ks)
        self.length = np.linalg.norm(self.rest[self.pairs[:, 1]] - self.rest[self.pairs[:, 0]], axis=1)
        self.ka = ANCHOR_K_PER_MM2 * eng.spacing**2 * foam.stiffness[foam.block]
        self.pos = self.rest.copy()

    def energy(self, x: np.ndarray, body: np.ndarray, free: np.ndarray, pos: np.ndarray):
        p = pos.copy()
        p[free] = x.reshape(-1, 2)
        i, j = self.pairs[:, 0], self.pairs[:, 1]
        d = p[j] - p[i]
        length = np.linalg.norm(d, axis=1)
        stretch = length - self.length
        e = 0.5 * np.sum(self.ks * stretch**2)
        f = (self.ks * stretch / np.maximum(length, 1e-12))[:, None] * d
        g = np.zeros_like(p)
        np.add.at(g, j, f)
        np.add.at(g, i, -f)
        u = p - self.rest
        e += 0.5 * np.sum(self.ka * np.einsum("ij,ij->i", u, u))
        g += self.ka[:, None] * u
        q = p[free]
        dist, near = nearest_on_boundary(q, body)
        inside = points_in_polygon(q, body)
        depth = np.maximum(self.eng.radius - np.where(inside, -dist, dist), 0.0)
        e += 0.5 * CONTACT_K * np.sum(depth**2)
        normal = (q - near) / np.maximum(dist, 1e-12)[:, None] * np.where(inside, -1.0, 1.0)[:, None]
        g[free] += -CONTACT_K * depth[:, None] * normal
        return e, g[free].ravel()

    def solve(self, pose_mm: np.ndarray, start: np.ndarray) -> np.ndarray:
        """Equilibrium positions (mm) at the robot pose, from ``start`` and from the
        previous solution; the lower energy wins."""
        body = transform_points(pose_mm, self.eng.body)
        lo, hi = body.min(axis=0) - 40.0, body.max(axis=0) + 40.0
        touched = {int(b) for b in self.foam.block[np.all((self.rest >= lo) & (self.rest <= hi), axis=1)]}
        free = np.flatnonzero(np.isin(self.foam.block, sorted(touched)))
        best = None
        for guess in (start, self.pos):
            base = guess.copy()
            base[~np.isin(self.foam.block, sorted(touched))] = self.rest[~np.isin(self.foam.block, sorted(touched))]
            r = self.minimize(self.energy, base[free].ravel(), args=(body, free, base), jac=True, method="L-BFGS-B",
                              options={"maxiter": 20000, "gtol": 1e-6})
            if best is None or r.fun < best[0]:
                p = base.copy()
                p[free] = r.x.reshape(-1, 2)
                best = (r.fun, p)
        self.pos = best[1]
        return self.pos

    def compressed(self, pos: np.ndarray) -> float:
        out = 0.0
        for b, o in enumerate(self.outlines):
            d = o.deformed(pos, self.rest)
            if d is not None:
                out += self.foam.area[b] - polygon_area(d)
        return out


def run(scenario, poses: np.ndarray, name: str, exact: bool) -> dict[str, np.ndarray]:
    """Per-state truth and camera loss of ``poses`` (the first is the start) on one model."""
    options = dict(MODELS[name])
    backend = SimBackend(scenario, actuator_noise_std=(0.0, 0.0, 0.0), **options)
    colour = scenario.camera.foam_bgr
    reference = foam_area(backend.reset(0).image, colour)
    referee = Exact(backend) if exact else None
    rows = {"pen": [], "comp": [], "cam": [], "exact": []}
    for pose in poses[1:]:
        backend.move_to(pose)
        frame = backend.capture()
        rows["pen"].append(frame.truth["penetration_mm2"])
        rows["comp"].append(frame.truth["compressed_mm2"])
        rows["cam"].append(reference - foam_area(frame.image, colour))
        if referee is not None:
            pose_mm = np.array([pose[0] * MM_PER_M, pose[1] * MM_PER_M, backend._engine.pose()[2]])
            rows["exact"].append(referee.compressed(referee.solve(pose_mm, backend._engine.positions())))
    return {k: np.array(v, dtype=float) for k, v in rows.items()}


def describe(label: str, r: dict[str, np.ndarray], key: str = "comp") -> None:
    pen, comp = r["pen"], r[key]
    corr = lambda a, b: float(np.corrcoef(a, b)[0, 1])  # noqa: E731
    ratio = lambda m: comp[m].sum() / pen[m].sum() if m.any() else float("nan")  # noqa: E731
    bins = " ".join(f"{ratio((pen > a) & (pen <= b)):.3f}" for a, b in BINS)
    cam = f"corr(camera, pen) {corr(r['cam'], pen):.4f}  corr(camera, compressed) {corr(r['cam'], r['comp']):.4f}  " \
        if key == "comp" else " " * 66
    print(f"  {label:<15} {cam}corr({key}, pen) {corr(comp, pen):.4f}  sum {comp.sum():8.0f}  "
          f"ratio to pen by overlap {BIN_LABEL}: {bins}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--replay", action="append", type=Path, default=[], help="a log whose reached poses to drive")
    ap.add_argument("--exact", action="store_true", help="also solve the un-linearized lattice (slow)")
    ap.add_argument("--models", default="pymunk,pymunk-settled,quasistatic")
    args = ap.parse_args()
    paper = load(ROOT / "scenarios" / "paper.yaml")
    if args.replay:
        start = np.asarray(paper.start, dtype=float)
        jobs = [(p.parent.name + "/" + p.name, np.vstack([start, replay_poses(p)])) for p in args.replay]
    else:
        jobs = [("planned path", np.asarray(plan_scenario(paper).states, dtype=float))]
    names = args.models.split(",")
    for label, poses in jobs:
        print(f"{label}: {len(poses) - 1} states, noise-free actuation")
        results = {}
        for name in names:
            results[name] = run(paper, poses, name, args.exact and name == "quasistatic")
            describe(name, results[name])
            if len(results[name]["exact"]):
                describe("exact lattice", results[name], "exact")
        if "pymunk" in results and "quasistatic" in results:
            gap = results["quasistatic"]["comp"] - results["pymunk"]["comp"]
            worst = np.argsort(-np.abs(gap))[:8]
            print("  largest quasistatic - pymunk compressed gaps (state: pen, pymunk, quasistatic"
                  + (", exact" if args.exact else "") + "):")
            for k in worst:
                extra = f" {results['quasistatic']['exact'][k]:6.0f}" if args.exact else ""
                print(f"    {k + 1:4d}: {results['pymunk']['pen'][k]:6.0f} {results['pymunk']['comp'][k]:6.0f} "
                      f"{results['quasistatic']['comp'][k]:6.0f}{extra}")


if __name__ == "__main__":
    main()
