"""Benchmark of the XPBD foam engine (a script, not a test): physics seconds per paper path.

    python bench/bench_xpbd.py                 # uses the numba cache (warm start)
    python bench/bench_xpbd.py --fresh-cache   # a new, empty numba cache: cold compile
    python bench/bench_xpbd.py --world model   # the model world instead of the real one

Builds the paper scenario's eight real foam blocks (E = 30 kPa x the material's
``stiffness``), executes the planner's path open loop (no camera, no controller, no
actuator noise: physics only), and prints, in CPU seconds (``process_time``, one core):
the import and first-call cost (numba compile or cache load), the first execution of
the path, and the best of the following executions; plus per execution the largest
reaction force, displacement, peak displaced area, inverted triangles and vertices
inside the robot. pymunk's engine takes 0.63 s for the same path (deep-foam.md).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

MM_PER_M = 1000.0


def planned_states(scenario) -> np.ndarray:
    """The planner's path for the scenario (as bench/bench_sim.py), metres and radians."""
    from grc.plans import plan_scenario

    return np.asarray(plan_scenario(scenario).states, dtype=float)


def build(scenario, world):
    """An ``XpbdFoam`` for the world's deformable blocks and the scenario's robot."""
    from grc.backends.xpbd import FoamMaterial, XpbdFoam

    blocks = world.deformable_blocks()
    polygons = [np.asarray(b.polygon, dtype=float) * MM_PER_M for b in blocks]
    materials = [FoamMaterial(youngs_modulus=30e3 * world.material_of(b).stiffness) for b in blocks]
    robot = np.asarray(scenario.robot.footprint, dtype=float) * MM_PER_M
    return XpbdFoam(polygons, materials, robot)


def execute(engine, states: np.ndarray) -> dict:
    """Reset at ``states[0]``, move through the rest; CPU seconds and extremes."""
    from grc.backends.xpbd.mesh import inside

    start = states[0]
    t0 = time.process_time()
    engine.reset(np.array([start[0] * MM_PER_M, start[1] * MM_PER_M, start[2]]))
    force = disp = area = 0.0
    inverted = swallowed = 0
    physics = 0.0
    for state in states[1:]:
        current = engine.pose()
        turn = float((state[2] - current[2] + np.pi) % (2 * np.pi) - np.pi)
        t = time.process_time()
        engine.move(state[:2] * MM_PER_M, turn, 1)
        physics += time.process_time() - t
        x = engine.positions()
        force = max(force, float(np.linalg.norm(engine.reaction_force())))
        disp = max(disp, float(np.linalg.norm(x - engine.rest, axis=1).max()))
        area = max(area, engine.displaced_area())
        inverted = max(inverted, int((engine.signed_areas() <= 0).sum()))
        swallowed = max(swallowed, int(inside(x, engine.robot_polygon()).sum()))
    total = time.process_time() - t0
    return {"physics_s": physics, "total_s": total, "force_n": force, "disp_mm": disp, "area_mm2": area,
            "inverted": inverted, "inside": swallowed}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fresh-cache", action="store_true", help="compile into a new, empty numba cache")
    parser.add_argument("--world", choices=("real", "model"), default="real")
    parser.add_argument("--repeat", type=int, default=5, help="warm executions after the first")
    args = parser.parse_args()
    if args.fresh_cache:
        os.environ["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="xpbd-numba-")
    t = time.process_time()
    from grc.backends.xpbd import XpbdFoam  # noqa: F401 - the import is timed
    from grc.scenario import load

    import_s = time.process_time() - t
    scenario = load(ROOT / "scenarios" / "paper.yaml")
    world = scenario.real if args.world == "real" else scenario.model
    states = planned_states(scenario)
    engine = build(scenario, world)
    print(f"paper scenario ({args.world} world), {len(states)} states, {len(engine.rest)} vertices, "
          f"{len(engine.triangles)} triangles; numba cache: "
          f"{os.environ.get('NUMBA_CACHE_DIR', 'next to the package (default)')}")
    print(f"import {import_s:.2f} s CPU")
    first = execute(engine, states)
    print(f"first execution (includes numba compile or cache load): physics {first['physics_s']:.3f} s, "
          f"total {first['total_s']:.3f} s")
    runs = [execute(engine, states) for _ in range(args.repeat)]
    best = min(runs, key=lambda r: r["physics_s"])
    print(f"warm executions: physics best {best['physics_s']:.3f} s, "
          f"median {float(np.median([r['physics_s'] for r in runs])):.3f} s per paper path "
          f"(target <= 0.3 s; pymunk 0.63 s)")
    print(f"per execution: peak reaction {best['force_n']:.1f} N, max displacement {best['disp_mm']:.1f} mm, "
          f"peak displaced area {best['area_mm2']:.0f} mm^2, inverted triangles {best['inverted']}, "
          f"vertices inside the robot {best['inside']}")


if __name__ == "__main__":
    main()
