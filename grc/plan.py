"""Plan a scenario: model world -> cost volume -> lattice A* -> ``Plan`` in metres.

The plan is made once per scenario, on the *model* (what the planner believes), and
executed on the real world by every controller.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from grc.core.cost import CostVolume, cost_volume
from grc.core.world import MaterialGrids
from grc.core.errors import PlanningError
from grc.core.geometry import wrap_angle
from grc.core.planner import LatticePath, pareto_sweep, plan_lattice
from grc.scenario import Passage, Scenario


@dataclass(frozen=True, eq=False)
class Plan:
    """A planned path.

    ``states``: ``(N + 1, 3)`` poses, metres and radians, ``states[0]`` the start.
    ``planned_cost``: ``(N + 1,)`` model cost of each state, mm^2 of footprint overlap.
    ``length``: lattice length in cells (the planner's edge metric); ``cost``: sum of
    ``planned_cost``; ``value``: ``(1 - w) * length + w * cost``, what A* minimised.
    ``passages``: ``[{"name", "first", "last"}]`` state index spans inside each passage.
    """

    states: np.ndarray
    planned_cost: np.ndarray
    length: float
    cost: float
    value: float
    w: float
    passages: list[dict[str, Any]]
    stats: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "states": self.states.tolist(),
            "planned_cost": self.planned_cost.tolist(),
            "length": self.length,
            "cost": self.cost,
            "value": self.value,
            "w": self.w,
            "passages": self.passages,
            "stats": self.stats,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> "Plan":
        return cls(np.asarray(data["states"], dtype=float), np.asarray(data["planned_cost"], dtype=float),
                   float(data["length"]), float(data["cost"]), float(data["value"]), float(data["w"]),
                   list(data.get("passages", [])), dict(data.get("stats", {})))


def passage_spans(states: np.ndarray, passages: Sequence[Passage]) -> list[dict[str, Any]]:
    """For each passage, the first and last state index whose position lies inside it."""
    spans = []
    for p in passages:
        inside = np.flatnonzero(p.contains(states[:, :2]))
        if len(inside):
            spans.append({"name": p.name, "first": int(inside[0]), "last": int(inside[-1])})
    return spans


def model_cost_volume(scenario: Scenario) -> CostVolume:
    return cost_volume(scenario.model, scenario.robot.footprint, scenario.planner.headings)


def lattice_endpoints(scenario: Scenario, volume: CostVolume) -> tuple[tuple[int, int, int], tuple[int, int, int]]:
    """Start and goal snapped to the lattice; refuses poses more than half a cell off it."""
    ends = []
    for label, pose in (("start", scenario.start), ("goal", scenario.goal)):
        idx = volume.nearest(pose)
        snapped = volume.poses([idx])[0]
        off = np.abs(np.r_[snapped[:2] - pose[:2], wrap_angle(snapped[2] - pose[2])])
        if off[0] > volume.cell / 2 + 1e-9 or off[1] > volume.cell / 2 + 1e-9:
            raise PlanningError(f"{label} {pose.tolist()} is off the lattice")
        if not np.isfinite(volume.at([idx])[0]):
            raise PlanningError(f"{label} {pose.tolist()}: the robot there leaves the map or touches a rigid obstacle")
        ends.append(idx)
    return ends[0], ends[1]


def to_plan(path: LatticePath, volume: CostVolume, scenario: Scenario, stats: dict[str, Any]) -> Plan:
    states = volume.poses(path.indices)
    stats = {**stats, "states": len(states), "expanded": int(path.expanded), "lattice": list(volume.shape)}
    return Plan(states, np.asarray(path.state_costs, dtype=float), float(path.length), float(path.cost),
                float(path.value), float(path.w), passage_spans(states, scenario.passages), stats)


def plan_scenario(scenario: Scenario, w: float | None = None) -> Plan:
    """Plan ``scenario`` on its model with Pareto weight ``w`` (default: the scenario's)."""
    w = scenario.planner.w if w is None else w
    t0 = time.perf_counter()
    volume = model_cost_volume(scenario)
    t1 = time.perf_counter()
    start, goal = lattice_endpoints(scenario, volume)
    path = plan_lattice(volume.cost, start, goal, w, scenario.planner.heading_weight)
    t2 = time.perf_counter()
    return to_plan(path, volume, scenario, {"cost_volume_s": t1 - t0, "search_s": t2 - t1})


def pareto_front(scenario: Scenario, ws: Sequence[float]) -> list[Plan]:
    """The distinct non-dominated paths (length vs cost) over a sweep of ``ws``."""
    volume = model_cost_volume(scenario)
    start, goal = lattice_endpoints(scenario, volume)
    paths = pareto_sweep(volume.cost, start, goal, ws, scenario.planner.heading_weight)
    return [to_plan(p, volume, scenario, {}) for p in paths]


MAX_PARETO_WEIGHTS = 1001  # weights of one --pareto sweep (0:1:1001 is a step of 0.001)


def parse_sweep(text: str) -> list[float]:
    """``"0:1:21"`` -> 21 evenly spaced weights from 0 to 1 inclusive.

    >>> parse_sweep("0:1:5")
    [0.0, 0.25, 0.5, 0.75, 1.0]
    """
    parts = text.split(":")
    if len(parts) != 3:
        raise ValueError("expected START:STOP:COUNT, e.g. 0:1:21")
    lo, hi, n = float(parts[0]), float(parts[1]), int(parts[2])
    if not (0 <= lo <= 1 and 0 <= hi <= 1) or n < 1:
        raise ValueError("weights must lie in [0, 1] and COUNT must be >= 1")
    if n > MAX_PARETO_WEIGHTS:  # each is a whole plan (about a second): 10^8 of them never end
        raise ValueError(f"COUNT {n} is more than {MAX_PARETO_WEIGHTS} weights (grc.plan.MAX_PARETO_WEIGHTS)")
    return [float(v) for v in np.linspace(lo, hi, n)]


def replan(scenario: Scenario, grids: MaterialGrids, pose, w: float | None = None) -> Plan:
    """Plan from ``pose`` to the scenario's goal on an updated model world.

    ``grids`` is the model world as the robot now believes it (e.g.
    ``grc.core.cost.observed_grids`` of a camera frame); the start is the lattice state
    nearest ``pose`` (the robot is rarely on the lattice mid-execution). Same planner,
    weights and lattice as :func:`plan_scenario`; ``stats`` has ``cost_volume_s`` and
    ``search_s``.

    Raises
    ------
    PlanningError
        The start (the robot's own footprint touching a rigid cell or leaving the map) or
        the goal is invalid, or the goal is unreachable.
    """
    w = scenario.planner.w if w is None else w
    t0 = time.perf_counter()
    volume = cost_volume(scenario.model, scenario.robot.footprint, scenario.planner.headings, grids=grids)
    t1 = time.perf_counter()
    start = volume.nearest(pose)
    ny, nx = volume.shape[1:]
    start = (min(max(start[0], 0), nx - 1), min(max(start[1], 0), ny - 1), start[2])
    goal = volume.nearest(scenario.goal)
    path = plan_lattice(volume.cost, start, goal, w, scenario.planner.heading_weight)
    t2 = time.perf_counter()
    return to_plan(path, volume, scenario, {"cost_volume_s": t1 - t0, "search_s": t2 - t1})


def warm_planner(scenario: Scenario) -> None:
    """Load the compiled search kernel now (a tiny search), so that the first re-plan of
    an execution is not charged the seconds it takes."""
    plan_lattice(np.zeros((scenario.planner.headings, 2, 2)), (0, 0, 0), (1, 1, 0), 0.5, 1.0)
