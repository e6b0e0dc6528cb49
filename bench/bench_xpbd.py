"""Benchmark of the XPBD foam engine (a script, not a test): physics seconds per paper path.

    python bench/bench_xpbd.py                 # uses the numba cache (warm start)
    python bench/bench_xpbd.py --fresh-cache   # a new, empty numba cache: cold compile
    python bench/bench_xpbd.py --world model   # the model world instead of the real one
    python bench/bench_xpbd.py --physics       # also the physics figures (push, stiffness, gap)
    python bench/bench_xpbd.py --backend       # also through the SimBackend: xpbd vs pymunk

Builds the paper scenario's eight real foam blocks (E = 30 kPa x the material's
``stiffness``), executes the planner's path open loop (no camera, no controller, no
actuator noise: physics only), and prints, in CPU seconds (``process_time``, one core):
the import and first-call cost (numba compile or cache load), the first execution of
the path, and the best of the following executions; plus per execution the largest
reaction force, displacement, peak displaced area, inverted triangles and vertices
inside the robot. ``--backend`` compares with pymunk side by side.

``--physics`` adds the figures the tests check, with numbers: a full-width push of the
80 mm edge 10..50 mm into an 80 x 80 mm block pinned along its far edge (reaction,
displaced area, smallest triangle, recovery residual), with and without glue; the
small-strain modulus of a slender column against E; and the 80 mm robot dragged
through a 10 mm gap between two glued 80 x 80 mm blocks.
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
    from grc.plan import plan_scenario

    return np.asarray(plan_scenario(scenario).states, dtype=float)


def build(scenario, world):
    """An ``XpbdFoam`` for the world's deformable blocks and the scenario's robot."""
    from grc.backends.sim.xpbd import FoamMaterial, XpbdFoam

    blocks = world.deformable_blocks()
    polygons = [np.asarray(b.polygon, dtype=float) * MM_PER_M for b in blocks]
    materials = [FoamMaterial(youngs_modulus=30e3 * world.material_of(b).stiffness) for b in blocks]
    robot = np.asarray(scenario.robot.footprint, dtype=float) * MM_PER_M
    return XpbdFoam(polygons, materials, robot)


def execute(engine, states: np.ndarray) -> dict:
    """Reset at ``states[0]``, move through the rest; CPU seconds and extremes."""
    from grc.backends.sim.xpbd.mesh import inside

    start = states[0]
    t0 = time.process_time()
    engine.reset(np.array([start[0] * MM_PER_M, start[1] * MM_PER_M, start[2]]))
    reset_s = time.process_time() - t0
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
    return {"physics_s": physics, "total_s": total, "reset_s": reset_s, "force_n": force, "disp_mm": disp, "area_mm2": area,
            "inverted": inverted, "inside": swallowed}


ROBOT_MM = np.array([[-0.055, -0.020], [0.025, -0.020], [0.025, 0.060], [-0.015, 0.060], [-0.015, 0.020],
                     [-0.055, 0.020]]) * MM_PER_M


def penetration(engine) -> float:
    """Deepest vertex inside the robot, mm."""
    from grc.backends.sim.xpbd.mesh import boundary_distance, inside

    x, robot = engine.positions(), engine.robot_polygon()
    ins = inside(x, robot)
    return float(boundary_distance(x[ins], robot).max()) if ins.any() else 0.0


def push_figures(glue: float) -> None:
    from grc.backends.sim.xpbd import FoamMaterial, XpbdFoam

    block = np.array([[-40.0, -100.0], [40.0, -100.0], [40.0, -20.0], [-40.0, -20.0]])
    engine = XpbdFoam([block], FoamMaterial(glue=glue), ROBOT_MM)
    engine.pin(np.abs(engine.rest[:, 1] + 100.0) < 1e-9)
    engine.reset(np.array([15.0, 0.0, 0.0]))
    rest_area = float(np.median(engine.signed_areas()))
    print(f"  glue {glue}: depth mm -> reaction N / displaced area mm^2 / smallest triangle (x median rest) "
          f"/ penetration mm")
    for depth in range(5, 55, 5):
        engine.move(np.array([15.0, -float(depth)]), 0.0, 1)
        if depth % 10 == 0:
            print(f"    {depth:2d}: {engine.reaction_force()[1]:6.1f} / {engine.displaced_area():6.0f} / "
                  f"{engine.signed_areas().min() / rest_area:5.3f} / {penetration(engine):.4f}")
    for y in range(45, -25, -5):
        engine.move(np.array([15.0, -float(y)]), 0.0, 1)
    for n in (20, 100):
        engine.settle(n if n == 20 else 80)
        left = float(np.linalg.norm(engine.positions() - engine.rest, axis=1).max())
        print(f"    withdrawn, {n} settle substeps: residual {left:.3f} mm")


def stiffness_figures() -> None:
    from grc.backends.sim.xpbd import FoamMaterial, XpbdFoam

    cases = [(30e3, 0.3, 40.0, 160.0, 0.0), (30e3, 0.0, 40.0, 160.0, 0.0), (30e3, 0.45, 40.0, 160.0, 0.0),
             (100e3, 0.3, 40.0, 160.0, 0.0), (30e3, 0.3, 200.0, 40.0, 10.0), (30e3, 0.45, 200.0, 40.0, 10.0)]
    for e_pa, nu, w, length, friction in cases:
        strain = 0.01
        block = np.array([[0.0, 0.0], [w, 0.0], [w, length], [0.0, length]])
        plate = np.array([[-100.0, 0.0], [w + 100.0, 0.0], [w + 100.0, 30.0], [-100.0, 30.0]])
        material = FoamMaterial(youngs_modulus=e_pa, poisson_ratio=nu, glue=0.0, friction=friction, table_friction=0.0)
        engine = XpbdFoam([block], material, plate)
        engine.pin(engine.rest[:, 1] < 1e-9)
        engine.reset(np.array([0.0, length, 0.0]))
        engine.move(np.array([0.0, length * (1 - strain)]), 0.0, 1)
        engine.settle(400)
        measured = engine.reaction_force()[1] / (strain * w * 1e-3 * 50e-3)
        if friction == 0.0:
            print(f"  E {e_pa / 1e3:5.0f} kPa, nu {nu:4.2f}: {w:.0f} x {length:.0f} mm column, frictionless plate, 1 %: "
                  f"modulus {measured / 1e3:6.2f} kPa ({100 * (measured / e_pa - 1):+.1f} % against E)")
        else:
            target = e_pa / (1 - nu**2)
            print(f"  E {e_pa / 1e3:5.0f} kPa, nu {nu:4.2f}: {w:.0f} x {length:.0f} mm slab, bonded plate, 1 %: "
                  f"modulus {measured / 1e3:6.2f} kPa ({100 * (measured / target - 1):+.1f} % against E/(1-nu^2))")


def gap_figures() -> None:
    from grc.backends.sim.xpbd import FoamMaterial, XpbdFoam
    from grc.backends.sim.xpbd.mesh import inside

    a = np.array([[-85.0, 0.0], [-5.0, 0.0], [-5.0, 80.0], [-85.0, 80.0]])
    engine = XpbdFoam([a, a + [90.0, 0.0]], FoamMaterial(), ROBOT_MM)
    engine.reset(np.array([15.0, -70.0, 0.0]))
    t = time.process_time()
    inverted = overlap = 0
    pen = disp = 0.0
    areas = []
    for y in np.arange(-65.0, 155.0, 5.0):
        engine.move(np.array([15.0, y]), 0.0, 1)
        o = engine.outlines()
        inverted = max(inverted, int((engine.signed_areas() <= 0).sum()))
        overlap = max(overlap, int(inside(o[0], o[1]).sum() + inside(o[1], o[0]).sum()))
        pen = max(pen, penetration(engine))
        disp = max(disp, float(np.linalg.norm(engine.positions() - engine.rest, axis=1).max()))
        areas.append((y, engine.displaced_area()))
    took = time.process_time() - t
    print(f"  gap: {len(areas)} moves of 5 mm in {took:.3f} s CPU; inverted {inverted}, max penetration {pen:.4f} mm, "
          f"boundary vertices inside the other block {overlap}, max displacement {disp:.0f} mm")
    print("  displaced area along the gap (robot y mm: mm^2): "
          + " · ".join(f"{y:.0f}: {a:.0f}" for y, a in areas if y % 40 == 0))
    for n in (200, 400):
        engine.settle(200)
        left = float(np.linalg.norm(engine.positions() - engine.rest, axis=1).max())
        print(f"  after {n} settle substeps: residual {left:.3f} mm")


def backend_physics(scenario, states: np.ndarray, models: tuple[str, ...], repeat: int) -> dict[str, list[float]]:
    """CPU seconds of ``move_to`` summed over the path (the backend's physics: engine,
    guards, the rigid-path check; no camera), per execution through ``SimBackend``, the
    models alternating execution by execution (the machine's load then hits them alike)."""
    from grc.backends.sim.backend import SimBackend

    backends = {m: SimBackend(scenario, model=m) for m in models}
    out: dict[str, list[float]] = {m: [] for m in models}
    for seed in range(repeat + 1):
        for model, backend in backends.items():
            backend.reset(seed)
            t = time.process_time()
            for state in states[1:]:
                backend.move_to(state)
            out[model].append(time.process_time() - t)
    return {m: ts[1:] for m, ts in out.items()}  # the first pays the numba cache load


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fresh-cache", action="store_true", help="compile into a new, empty numba cache")
    parser.add_argument("--world", choices=("real", "model"), default="real")
    parser.add_argument("--repeat", type=int, default=5, help="warm executions after the first")
    parser.add_argument("--physics", action="store_true", help="also print the physics figures")
    parser.add_argument("--backend", action="store_true", help="also time move_to through the SimBackend")
    args = parser.parse_args()
    if args.fresh_cache:
        os.environ["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="xpbd-numba-")
    t = time.process_time()
    from grc.backends.sim.xpbd import XpbdFoam  # noqa: F401 - the import is timed
    from grc.backends import load_scenario as load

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
    print(f"first execution: reset {first['reset_s']:.2f} s (numba compile, or cache load), "
          f"then physics {first['physics_s']:.3f} s for the path; total {first['total_s']:.2f} s")
    runs = [execute(engine, states) for _ in range(args.repeat)]
    best = min(runs, key=lambda r: r["physics_s"])
    print(f"warm executions: physics best {best['physics_s']:.3f} s, "
          f"median {float(np.median([r['physics_s'] for r in runs])):.3f} s per paper path "
          f"(target <= 0.3 s)")
    print(f"per execution: peak reaction {best['force_n']:.1f} N, max displacement {best['disp_mm']:.1f} mm, "
          f"peak displaced area {best['area_mm2']:.0f} mm^2, inverted triangles {best['inverted']}, "
          f"vertices inside the robot {best['inside']}")
    if args.backend:
        models = ("xpbd", "pymunk", "quasistatic")
        runs = backend_physics(scenario, states, models, args.repeat)
        for model in models:
            print(f"SimBackend model {model}: move_to CPU s per paper path: best {min(runs[model]):.3f}, "
                  f"median {float(np.median(runs[model])):.3f} ({len(runs[model])} executions, warm, alternating)")
        ratio = np.array(runs["xpbd"]) / np.array(runs["pymunk"])
        print(f"xpbd / pymunk, execution by execution: median {float(np.median(ratio)):.3f}")
    if args.physics:
        print("\nfull-width push into an 80 x 80 mm block, far edge pinned:")
        push_figures(1.0)
        push_figures(0.0)
        print("\nsmall-strain stiffness (plane stress, far edge pinned, no glue):")
        stiffness_figures()
        print("\n80 mm robot through a 10 mm gap between two glued blocks:")
        gap_figures()


if __name__ == "__main__":
    main()
