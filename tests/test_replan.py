"""Early detection, the camera's world, splicing and re-planning (grc.core.replan,
grc.core.cost.observed_grids, grc.plan.replan, and the loop's grc_replan)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra import numpy as hnp

from grc.backends import load_scenario, make_backend
from grc.core.control import ControllerSpec, unwrap_path
from grc.core.cost import observed_grids
from grc.core.errors import PlanningError
from grc.core.frame import Calibration
from grc.core.geometry import polygon_area, rect_polygon, transform_points
from grc.core.perception import polygon_mask
from grc.core.replan import DetectorState, detect, footprint_grid, predicted_costs, splice
from grc.core.world import MaterialGrids, rasterize
from grc.plan import plan_scenario, replan
from grc.run.loop import execute
from grc.scenario import PAPER_FOOTPRINT

ROOT = Path(__file__).resolve().parent.parent
FOOTPRINT = np.array(PAPER_FOOTPRINT)
CAL = Calibration.scaled(1000.0, (0.30, 0.20))
SPACING = 0.002
GRID = footprint_grid(FOOTPRINT, SPACING)


# ------------------------------------------------------------------ prediction


def test_footprint_grid_stands_for_the_footprint_area():
    assert len(GRID) * SPACING**2 == pytest.approx(polygon_area(FOOTPRINT), rel=0.02)


def test_predicted_cost_of_all_foam_is_the_footprint_area_and_of_none_zero():
    full = np.ones((200, 300), bool)
    states = [[0.15, 0.10, 0.0], [0.15, 0.10, 1.0], [0.12, 0.08, -2.5]]
    assert predicted_costs(full, CAL, GRID, states, SPACING) == pytest.approx(polygon_area(FOOTPRINT) * 1e6, rel=0.02)
    assert np.all(predicted_costs(~full, CAL, GRID, states, SPACING) == 0)
    # Off the image: no foam seen.
    assert predicted_costs(full, CAL, GRID, [[5.0, 5.0, 0.0]], SPACING)[0] == 0
    assert predicted_costs(full, CAL, GRID, np.zeros((0, 3)), SPACING).shape == (0,)


@given(x=st.floats(0.08, 0.22), y=st.floats(0.07, 0.13), theta=st.floats(-3.1, 3.1),
       bx=st.floats(0.0, 0.25), by=st.floats(0.0, 0.15))
@settings(max_examples=40, deadline=None)
def test_predicted_cost_tracks_the_overlap_and_grows_with_the_foam(x, y, theta, bx, by):
    block = rect_polygon(bx, by, 0.05, 0.05)
    small = polygon_mask([block], CAL)
    big = small | polygon_mask([rect_polygon(0.0, 0.0, 0.1, 0.2)], CAL)
    a = predicted_costs(small, CAL, GRID, [[x, y, theta]], SPACING)[0]
    b = predicted_costs(big, CAL, GRID, [[x, y, theta]], SPACING)[0]
    assert 0 <= a <= b  # more foam never predicts less
    # Against the footprint's pixels on the foam mask (pixel centres inside the footprint).
    v, u = np.mgrid[0:200, 0:300]
    from grc.core.geometry import points_in_polygon

    inside = points_in_polygon(np.stack([u, v], -1).astype(float), CAL.to_pixels(transform_points([x, y, theta], FOOTPRINT)))
    exact = np.count_nonzero(inside & small)
    assert abs(a - exact) <= 0.15 * exact + 160  # a 2 mm grid on 1 mm pixels: edge rows differ


# ------------------------------------------------------------------- detection


KW = {"factor": 2.0, "margin": 100.0, "persist": 3}


def test_predicted_excess_fires_on_the_persist_th_cycle_and_resets():
    state = DetectorState()
    fired = []
    for _ in range(4):
        d, state = detect([500.0, 0.0], [0.0, 0.0], [0.0], [0.0], state, **KW)
        fired.append((d.fired, d.reason))
    assert fired == [(False, ""), (False, ""), (True, "predicted"), (False, "")]
    # One quiet cycle breaks the streak.
    state = DetectorState()
    for p in (500.0, 500.0, 0.0, 500.0, 500.0):
        d, state = detect([p], [0.0], [0.0], [0.0], state, **KW)
        assert not d.fired


def test_measured_excess_fires_with_its_reason_and_respects_since():
    measured = [0.0, 900.0, 900.0, 900.0]
    d, _ = detect([0.0], [0.0], measured, [0.0] * 4, DetectorState(), **KW)
    assert (d.fired, d.reason) == (True, "measured")
    d, _ = detect([0.0], [0.0], measured, [0.0] * 4, DetectorState(0, since=2), **KW)
    assert not d.fired  # two states since the re-plan: not yet persistent


@given(
    planned=hnp.arrays(float, 4, elements=st.floats(0, 5000)),
    extra=hnp.arrays(float, 4, elements=st.floats(0, 5000)),
    streak=st.integers(0, 5),
    persist=st.integers(1, 4),
)
@settings(max_examples=100, deadline=None)
def test_detection_invariants(planned, extra, streak, persist):
    kw = {"factor": 1.5, "margin": 200.0, "persist": persist}
    state = DetectorState(streak)
    quiet = planned * 1.5 + 200.0 * np.linspace(0, 1, 4)  # at or below the threshold
    d, s = detect(quiet, planned, [0.0], [0.0], state, **kw)
    assert not d.fired and s.streak == 0  # within the thresholds: never fires, streak reset
    loud = planned * 1.5 + 200.0 + 1.0 + extra
    d, s = detect(loud, planned, [0.0], [0.0], state, **kw)
    assert d.exceeding == 4 and d.fired == (streak + 1 >= persist)
    assert s.streak == (0 if d.fired else streak + 1)
    assert d.predicted_cost == pytest.approx(loud.sum()) and d.planned_cost == pytest.approx(planned.sum())
    # Raising the prediction never turns a detection off.
    d2, _ = detect(loud + 1000.0, planned, [0.0], [0.0], state, **kw)
    assert d2.fired >= d.fired
    # An unknown (non-finite) prediction exceeds.
    d3, _ = detect([np.nan], [0.0], [0.0], [0.0], DetectorState(persist - 1), **kw)
    assert d3.fired


def test_detection_refuses_bad_input():
    with pytest.raises(ValueError):
        detect([1.0, 2.0], [1.0], [0.0], [0.0], DetectorState(), **KW)
    with pytest.raises(ValueError):
        detect([1.0], [1.0], [0.0], [0.0], DetectorState(), factor=0.0, margin=0.0, persist=1)


# -------------------------------------------------------------------- splicing


@given(n=st.integers(0, 5), m=st.integers(1, 6), turn=st.floats(-20, 20), seed=st.integers(0, 1000))
@settings(max_examples=60, deadline=None)
def test_splice_keeps_the_executed_prefix_and_follows_the_new_plan(n, m, turn, seed):
    rng = np.random.default_rng(seed)
    path = unwrap_path(rng.normal(size=(6, 3)))
    costs = rng.uniform(0, 100, 6)
    new = rng.normal(size=(m, 3))
    new[:, 2] += turn
    new_costs = rng.uniform(0, 100, m)
    p, c = splice(path, costs, n, new, new_costs)
    assert p.shape == (n + m, 3) and c.shape == (n + m,)
    assert np.array_equal(p[: n + 1], path[: n + 1]) and np.array_equal(c[: n + 1], costs[: n + 1])
    assert np.allclose(p[n + 1 :, :2], new[1:, :2]) and np.array_equal(c[n + 1 :], new_costs[1:])
    # Same headings modulo 2 pi, continuous across the join (the controller works in R^3).
    assert np.allclose(np.cos(p[n + 1 :, 2] - new[1:, 2]), 1.0)
    assert np.all(np.abs(np.diff(p[n:, 2])) <= np.pi + 1e-9)


def test_splice_refuses_out_of_range():
    with pytest.raises(ValueError):
        splice(np.zeros((3, 3)), np.zeros(3), 3, np.zeros((2, 3)), np.zeros(2))
    with pytest.raises(ValueError):
        splice(np.zeros((3, 3)), np.zeros(3), 1, np.zeros((0, 3)), np.zeros(0))


# ------------------------------------------------------- the camera's world


@pytest.fixture(scope="module")
def paper():
    return load_scenario(ROOT / "scenarios" / "paper.yaml")


def test_observed_grids_of_the_model_foam_are_the_model(paper):
    cal = Calibration.scaled(1000.0, (paper.model.width, paper.model.height))
    model = rasterize(paper.model)
    mask = polygon_mask([b.polygon for b in paper.model.blocks], cal)
    seen = observed_grids(mask, cal.homography, model, paper.model.cell)
    assert seen.foam.shape == model.foam.shape
    assert np.abs(seen.foam - model.foam).max() <= 0.25  # fillPoly's outline row: boundary cells only
    assert seen.foam.sum() == pytest.approx(model.foam.sum(), rel=0.03)
    assert np.array_equal(seen.rigid, model.rigid)


def test_observed_grids_follow_the_camera_and_keep_hidden_and_rigid_cells():
    model = MaterialGrids(np.full((4, 6), 2.0), np.ones((4, 6)), np.zeros((4, 6), bool))
    model.rigid[0, 0] = True
    cal = Calibration.scaled(1000.0, (0.03, 0.02))  # 5 mm cells, 30 x 20 px
    empty = np.zeros((20, 30), bool)
    hidden = np.zeros((4, 6), bool)
    hidden[2, 3] = True
    seen = observed_grids(empty, cal.homography, model, 0.005, hidden)
    assert seen.foam[2, 3] == 1.0 and seen.sensitivity[2, 3] == 2.0  # under the robot: the model
    assert seen.foam.sum() == 1.0 and seen.rigid[0, 0]
    full = observed_grids(~empty, cal.homography, model, 0.005)
    assert np.allclose(full.sensitivity[1:-1, 1:-1], 2.0)  # the model's material where foam is seen
    assert full.foam[0, 0] == 0.0  # a rigid cell holds no foam


def test_replan_on_the_model_from_the_start_is_the_plan(paper):
    plan = plan_scenario(paper)
    again = replan(paper, rasterize(paper.model), paper.start)
    assert np.allclose(again.states, plan.states) and again.cost == pytest.approx(plan.cost)
    assert {"cost_volume_s", "search_s"} <= set(again.stats)


def test_replan_refuses_a_goal_walled_off(paper):
    model = rasterize(paper.model)
    rigid = model.rigid.copy()
    rigid[60, :] = True  # a rigid wall across the map
    with pytest.raises(PlanningError):
        replan(paper, MaterialGrids(model.sensitivity, model.foam, rigid), paper.start)


# ------------------------------------------------------------------- the loop


class Recorder:
    """A writer that keeps steps and re-plans."""

    def __init__(self):
        self.steps, self.replans = [], []

    def step(self, message):
        self.steps.append(message.message() if hasattr(message, "message") else message)

    def replan(self, record):
        self.replans.append(record.message())

    def __getattr__(self, name):
        return lambda *a, **k: None


@pytest.fixture(scope="module")
def blocked_runs():
    scenario = load_scenario(ROOT / "scenarios" / "replan-blocked.yaml")
    plan = plan_scenario(scenario)
    out = {}
    for kind in ("grc", "grc_replan"):
        spec = ControllerSpec(name=kind, kind=kind, lookahead=1)
        backend = make_backend("sim", scenario)
        writer = Recorder()
        try:
            summary = execute(scenario, plan, spec, backend, scenario.seed, writer=writer)
        finally:
            backend.close()
        out[kind] = (summary, writer)
    return plan, out


def test_replan_takes_the_open_gap_when_the_planned_one_closes(blocked_runs):
    plan, runs = blocked_runs
    grc, rep = runs["grc"], runs["grc_replan"]
    assert grc[0]["status"] == rep[0]["status"] == "complete"
    assert len(rep[1].replans) >= 1 and not grc[1].replans
    first = rep[1].replans[0]
    assert set(first) == {"n", "reason", "predicted_cost", "planned_cost", "states", "planning_s"}
    assert first["reason"] in ("predicted", "measured") and first["predicted_cost"] > first["planned_cost"]
    # The spliced plan is what the loop then follows (the logged planned states), and the
    # robot crosses the row of foam (y 0.15-0.23) in the right gap (x > 0.28), not the left.
    planned = np.array([s["planned"] for s in rep[1].steps])
    assert np.allclose(planned[first["n"], :2], first["states"][1][:2])  # steps[i] is state i + 1
    reached = np.array([s["reached"] for s in rep[1].steps])
    row = (reached[:, 1] > 0.16) & (reached[:, 1] < 0.22)
    assert row.any() and np.all(reached[row, 0] > 0.26)
    assert rep[0]["planned_states"] == len(rep[1].steps) and rep[0]["steps"] == len(rep[1].steps)
    assert rep[0]["total_cost"] <= 0.5 * grc[0]["total_cost"]


def test_a_real_writer_logs_a_replanning_execution(tmp_path):
    """Through RunWriter (with or without its /grc/replan channel) the log completes."""
    from types import SimpleNamespace

    from grc import logs
    from grc.run.loop import execute_logged

    scenario = load_scenario(ROOT / "scenarios" / "replan-blocked.yaml")
    plan = plan_scenario(scenario)
    spec = ControllerSpec(name="grc-replan", kind="grc_replan", lookahead=0)
    path = tmp_path / "run-000.mcap"
    task = SimpleNamespace(controller=spec, path=path, seed=3, run=0)
    options = SimpleNamespace(backend="sim", backend_options={}, camera_every=0, timeout=None)
    summary = execute_logged(scenario, plan, task, options)
    assert summary["status"] == "complete"
    run = logs.read_run(path)
    assert run.complete and logs.read_meta(path)["controller"]["kind"] == "grc_replan"
    assert len(logs.read_topic(path, "/grc/step")) == summary["steps"] == summary["planned_states"]
