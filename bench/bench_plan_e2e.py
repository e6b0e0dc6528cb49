"""End-to-end planning time of a real scenario: cost volume + lattice A*, after warm-up.

    python bench/bench_plan_e2e.py

Times ``grc.plan.plan_scenario`` on scenarios/paper.yaml (84 x 116 cells of 5 mm, 16
headings) and on the same environment at 2.5 mm cells and 32 headings, next to a plain
heapq A* searching the same cost volume (bench_planner.heapq_astar). Median of repeats;
warm-up first so numba's compilation is excluded and the footprint kernels are cached
("cold kernels" clears that cache before each repeat). Timings are reported, never
asserted.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_planner import heapq_astar  # noqa: E402

from grc.backends import load_scenario, scenario_from_data
from grc import cost, scenario  # noqa: E402
from grc.plan import lattice_endpoints, model_cost_volume, plan_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def finer(s: scenario.Scenario) -> scenario.Scenario:
    data = dict(s.resolved)
    data["map"] = {**data["map"], "cell": data["map"]["cell"] / 2}
    data["planner"] = {**data["planner"], "headings": 2 * data["planner"]["headings"]}
    return scenario_from_data(data, "paper (2x finer)")


def median_ms(fn, reps: int) -> float:
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def main() -> None:
    paper = load_scenario(ROOT / "scenarios" / "paper.yaml")
    for label, s, reps in (("paper", paper, 15), ("paper 2x finer", finer(paper), 5)):
        plan_scenario(s)  # warm-up: numba cache, page faults
        volume = model_cost_volume(s)
        start, goal = lattice_endpoints(s, volume)
        ours = median_ms(lambda: plan_scenario(s), reps)

        def cold():
            cost._footprint_kernels.cache_clear()
            plan_scenario(s)

        cold_ms = median_ms(cold, reps)
        cv = median_ms(lambda: model_cost_volume(s), reps)
        base = median_ms(lambda: heapq_astar(volume.cost, start, goal, s.planner.w, s.planner.heading_weight), 3)
        states = volume.cost.size
        print(f"{label:<16} {states:>9,} states  cost volume {cv:6.1f} ms  end to end {ours:6.1f} ms  "
              f"(cold kernels {cold_ms:6.1f} ms)  heapq search alone {base:7.1f} ms  ratio {(base + cv) / ours:5.1f}x")


if __name__ == "__main__":
    main()
