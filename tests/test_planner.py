"""Lattice A*: exact optimum against an independent Dijkstra, path validity, errors, front."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.sparse.csgraph import dijkstra

from grc.backends import load_scenario
from grc.core.errors import PlanningError
from grc.core.planner import LatticePath, lattice_distance, pareto_sweep, plan_lattice

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

MOVES = np.array(
    [(dx, dy, dk) for dk in (-1, 0, 1) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if (dx, dy, dk) != (0, 0, 0)]
)


# --------------------------------------------------------------------------- reference


def explicit_graph(cost, w, heading_weight, length_scale=None):
    """The lattice as a sparse matrix, built independently of the planner.

    Edge u -> v weighs ``(1 - w) * length + w * cost[v]``; parallel edges (K <= 2, where
    different heading steps land on the same heading) keep the lightest. With
    ``length_scale`` set, the weight is instead ``cost[v] * length_scale + length``,
    which (for integer costs) orders paths lexicographically by (cost, length).
    """
    K, ny, nx = cost.shape
    k, iy, ix = np.meshgrid(np.arange(K), np.arange(ny), np.arange(nx), indexing="ij")
    k, iy, ix = k.ravel(), iy.ravel(), ix.ravel()
    flat = cost.ravel()
    rows, cols, weights = [], [], []
    for dx, dy, dk in MOVES:
        x2, y2, k2 = ix + dx, iy + dy, (k + dk) % K
        ok = (x2 >= 0) & (x2 < nx) & (y2 >= 0) & (y2 < ny)
        u = ((k * ny + iy) * nx + ix)[ok]
        v = ((k2 * ny + y2) * nx + x2)[ok]
        keep = np.isfinite(flat[u]) & np.isfinite(flat[v]) & (u != v)
        u, v = u[keep], v[keep]
        length = math.sqrt(dx * dx + dy * dy + (heading_weight * dk) ** 2)
        if length_scale is None:
            wt = (1 - w) * length + w * flat[v]
        else:
            wt = flat[v] * length_scale + length
        rows.append(u)
        cols.append(v)
        weights.append(wt)
    u, v, wt = np.concatenate(rows), np.concatenate(cols), np.concatenate(weights)
    order = np.lexsort((wt, v, u))  # lightest first within each (u, v)
    u, v, wt = u[order], v[order], wt[order]
    first = np.ones(len(u), bool)
    first[1:] = (u[1:] != u[:-1]) | (v[1:] != v[:-1])
    graph = sp.csr_matrix((wt[first], (u[first], v[first])), shape=(flat.size, flat.size))
    assert graph.nnz == int(first.sum())  # explicit zero-weight edges are kept
    return graph


def flat_index(cost, state):
    K, ny, nx = cost.shape
    ix, iy, k = state
    return (k * ny + iy) * nx + ix


def reference_value(cost, start, goal, w, heading_weight):
    """Optimal value by scipy's Dijkstra (start cost included), inf if unreachable."""
    graph = explicit_graph(cost, w, heading_weight)
    dist = dijkstra(graph, indices=flat_index(cost, start))
    return dist[flat_index(cost, goal)] + w * cost[start[2], start[1], start[0]]


def check_path(path: LatticePath, cost, start, goal, w, heading_weight):
    """The path is a valid lattice path and its figures are its own."""
    K = cost.shape[0]
    idx = path.indices
    assert idx.ndim == 2 and idx.shape[1] == 3
    assert tuple(idx[0]) == tuple(start) and tuple(idx[-1]) == tuple(goal)
    costs = cost[idx[:, 2], idx[:, 1], idx[:, 0]]
    assert np.isfinite(costs).all()
    np.testing.assert_array_equal(path.state_costs, costs)
    d = np.diff(idx, axis=0)
    dk = d[:, 2] % K
    assert (np.abs(d[:, :2]) <= 1).all()
    assert np.isin(dk, [0, 1 % K, (K - 1) % K]).all()
    assert ((d[:, 0] != 0) | (d[:, 1] != 0) | (dk != 0)).all(), "a move must change the state"
    length = sum(math.sqrt(a * a + b * b + (heading_weight * (c != 0)) ** 2) for a, b, c in zip(d[:, 0], d[:, 1], dk))
    total = float(costs.sum())
    assert path.length == pytest.approx(length, rel=1e-12, abs=1e-12)
    assert path.cost == pytest.approx(total, rel=1e-12, abs=1e-12)
    assert path.value == pytest.approx((1 - w) * length + w * total, rel=1e-12, abs=1e-12)
    assert path.w == w and path.heading_weight == heading_weight
    assert 1 <= path.expanded <= cost.size


# --------------------------------------------------------------------------- strategies


cell_cost = st.one_of(
    st.just(0.0),
    st.just(np.inf),
    st.integers(0, 5).map(float),
    st.floats(0.0, 200.0, allow_nan=False, allow_infinity=False),
)


@st.composite
def problems(draw, integer_costs=False):
    K = draw(st.sampled_from([1, 2, 3, 4, 8]))
    ny = draw(st.integers(1, 6))
    nx = draw(st.integers(1, 6))
    elements = st.one_of(st.integers(0, 5).map(float), st.just(np.inf)) if integer_costs else cell_cost
    cost = draw(arrays(np.float64, (K, ny, nx), elements=elements))
    start = (draw(st.integers(0, nx - 1)), draw(st.integers(0, ny - 1)), draw(st.integers(0, K - 1)))
    goal = (draw(st.integers(0, nx - 1)), draw(st.integers(0, ny - 1)), draw(st.integers(0, K - 1)))
    # Mostly valid endpoints: invalid ones have their own test.
    for ix, iy, k in (start, goal):
        if draw(st.integers(0, 9)) > 0 and not np.isfinite(cost[k, iy, ix]):
            cost[k, iy, ix] = float(draw(st.integers(0, 5))) if integer_costs else draw(st.floats(0.0, 50.0))
    w = draw(st.one_of(st.sampled_from([0.0, 0.5, 1.0]), st.floats(0.0, 1.0)))
    heading_weight = draw(st.one_of(st.sampled_from([1.0, 0.0, 0.5, 2.0]), st.floats(0.0, 3.0)))
    return cost, start, goal, w, heading_weight


def endpoints_valid(cost, start, goal):
    return all(np.isfinite(cost[k, iy, ix]) for ix, iy, k in (start, goal))


# --------------------------------------------------------------------------- optimality


@SETTINGS
@given(problems())
def test_optimal_value_matches_dijkstra(problem):
    cost, start, goal, w, hw = problem
    if not endpoints_valid(cost, start, goal):
        with pytest.raises(PlanningError, match="invalid"):
            plan_lattice(cost, start, goal, w, hw)
        return
    ref = reference_value(cost, start, goal, w, hw)
    if not np.isfinite(ref):
        with pytest.raises(PlanningError, match="unreachable"):
            plan_lattice(cost, start, goal, w, hw)
        return
    path = plan_lattice(cost, start, goal, w, hw)
    check_path(path, cost, start, goal, w, hw)
    assert path.value == pytest.approx(ref, rel=1e-9, abs=1e-9)


@SETTINGS
@given(problems(integer_costs=True))
def test_pure_cost_breaks_ties_by_length(problem):
    """At w = 1 the path has minimum cost and, among those, minimum length."""
    cost, start, goal, _, hw = problem
    hw = min(hw, 2.0)
    if not endpoints_valid(cost, start, goal):
        return
    scale = 1024.0  # a power of two above any path length on these maps: exact products
    dist = dijkstra(explicit_graph(cost, 1.0, hw, length_scale=scale), indices=flat_index(cost, start))
    d = dist[flat_index(cost, goal)]
    if not np.isfinite(d):
        return
    best_cost = math.floor(d / scale)
    best_length = d - best_cost * scale
    path = plan_lattice(cost, start, goal, 1.0, hw)
    check_path(path, cost, start, goal, 1.0, hw)
    assert path.cost - cost[start[2], start[1], start[0]] == best_cost
    assert path.length == pytest.approx(best_length, rel=1e-9, abs=1e-9)


@SETTINGS
@given(
    st.integers(1, 16),
    st.tuples(st.integers(-20, 20), st.integers(-20, 20), st.integers(-40, 40)),
    st.tuples(st.integers(-20, 20), st.integers(-20, 20), st.integers(-40, 40)),
    st.sampled_from(list(map(tuple, MOVES))),
    st.floats(0.0, 3.0),
)
def test_heuristic_is_consistent(K, a, goal, move, hw):
    """|h(a) - h(b)| <= length(a -> b) for every move: the heuristic is consistent."""
    b = (a[0] + move[0], a[1] + move[1], a[2] + move[2])
    step = math.sqrt(move[0] ** 2 + move[1] ** 2 + (hw * move[2]) ** 2)
    ha, hb = lattice_distance(a, goal, K, hw), lattice_distance(b, goal, K, hw)
    assert abs(ha - hb) <= step + 1e-12
    assert lattice_distance(a, a, K, hw) == 0.0


def test_heading_wraps():
    """Turning from heading 1 to K-1 goes through 0: two steps, not K-2."""
    cost = np.zeros((16, 1, 1))
    path = plan_lattice(cost, (0, 0, 1), (0, 0, 15), 0.0, heading_weight=2.0)
    assert path.indices[:, 2].tolist() == [1, 0, 15]
    assert path.length == 4.0


def test_free_space_is_straight_at_every_weight():
    cost = np.zeros((4, 5, 12))
    for w in (0.0, 0.3, 1.0):
        path = plan_lattice(cost, (0, 2, 0), (11, 2, 0), w)
        assert path.length == 11.0 and path.cost == 0.0 and len(path.indices) == 12


def test_cost_trades_against_length():
    """A wall of cost with a gap at the side: detour when cost weighs, cross when not."""
    cost = np.zeros((1, 9, 9))
    cost[0, 4, :8] = 10.0
    short = plan_lattice(cost, (0, 0, 0), (0, 8, 0), 0.0)
    cheap = plan_lattice(cost, (0, 0, 0), (0, 8, 0), 0.9)
    assert short.length == 8.0 and short.cost == 10.0
    assert cheap.cost == 0.0 and cheap.length > short.length
    assert cheap.value < 0.1 * short.length + 0.9 * short.cost


def test_start_cost_is_included():
    cost = np.zeros((1, 1, 3))
    cost[0, 0, 0] = 7.0
    path = plan_lattice(cost, (0, 0, 0), (2, 0, 0), 0.5)
    assert path.cost == 7.0 and path.value == 0.5 * 2.0 + 0.5 * 7.0


def test_start_equals_goal():
    cost = np.full((4, 3, 3), 2.0)
    path = plan_lattice(cost, (1, 1, 2), (1, 1, 2), 0.5)
    assert path.indices.tolist() == [[1, 1, 2]]
    assert path.length == 0.0 and path.cost == 2.0 and path.value == 1.0


def test_deterministic_and_read_only():
    rng = np.random.default_rng(3)
    cost = np.round(rng.random((8, 20, 20)) * 3)  # many exact ties
    a = plan_lattice(cost, (0, 0, 0), (19, 19, 4), 0.5)
    b = plan_lattice(cost, (0, 0, 0), (19, 19, 4), 0.5)
    np.testing.assert_array_equal(a.indices, b.indices)
    assert a.expanded == b.expanded
    with pytest.raises(ValueError):
        a.indices[0, 0] = 5
    with pytest.raises(ValueError):
        a.state_costs[0] = 5.0


def test_heading_index_is_taken_modulo_k():
    cost = np.zeros((4, 2, 2))
    path = plan_lattice(cost, (0, 0, 4), (1, 1, -1), 0.0)
    assert tuple(path.indices[0]) == (0, 0, 0) and tuple(path.indices[-1]) == (1, 1, 3)


# --------------------------------------------------------------------------- errors


def test_unreachable_goal_raises():
    cost = np.zeros((4, 5, 5))
    cost[:, 2, :] = np.inf
    with pytest.raises(PlanningError, match="unreachable"):
        plan_lattice(cost, (0, 0, 0), (0, 4, 0), 0.5)


@pytest.mark.parametrize(
    ("start", "goal", "match"),
    [
        ((1, 1, 0), (3, 3, 0), "start .* invalid"),
        ((0, 0, 0), (2, 2, 1), "goal .* invalid"),
        ((5, 0, 0), (0, 0, 0), "start .* outside"),
        ((0, 0, 0), (0, -1, 0), "goal .* outside"),
        ((0, 0), (0, 0, 0), "start must be a state"),
    ],
)
def test_bad_endpoints_raise(start, goal, match):
    cost = np.zeros((4, 4, 4))
    cost[0, 1, 1] = np.inf
    cost[1, 2, 2] = np.inf
    with pytest.raises(PlanningError, match=match):
        plan_lattice(cost, start, goal, 0.5)


@pytest.mark.parametrize(
    ("cost", "kwargs", "match"),
    [
        (np.zeros((4, 4)), {}, "shape"),
        (np.zeros((0, 4, 4)), {}, "shape"),
        (np.full((1, 4, 4), -1.0), {}, ">= 0"),
        (np.full((1, 4, 4), np.nan), {}, ">= 0"),
        (np.zeros((1, 4, 4)), {"w": 1.5}, r"\[0, 1\]"),
        (np.zeros((1, 4, 4)), {"w": float("nan")}, r"\[0, 1\]"),
        (np.zeros((1, 4, 4)), {"heading_weight": -1.0}, "heading_weight"),
        (np.zeros((1, 4, 4)), {"heading_weight": np.inf}, "heading_weight"),
    ],
)
def test_bad_input_raises(cost, kwargs, match):
    args = {"w": 0.5, **kwargs}
    with pytest.raises(PlanningError, match=match):
        plan_lattice(cost, (0, 0, 0), (1, 1, 0), **args)


def test_import_does_not_load_numba():
    code = "import sys, grc.core.planner; assert 'numba' not in sys.modules, 'numba imported eagerly'"
    subprocess.run([sys.executable, "-c", code], check=True)


# --------------------------------------------------------------------------- Pareto front


def dominates(q, p, tol=1e-9):
    return (
        q.length <= p.length + tol
        and q.cost <= p.cost + tol
        and (q.length < p.length - tol or q.cost < p.cost - tol)
    )


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(problems(), st.integers(2, 11))
def test_pareto_sweep_is_a_front(problem, n):
    cost, start, goal, _, hw = problem
    if not endpoints_valid(cost, start, goal) or not np.isfinite(reference_value(cost, start, goal, 0.0, hw)):
        return
    ws = np.linspace(0.0, 1.0, n)
    front = pareto_sweep(cost, start, goal, ws, hw)
    plans = [plan_lattice(cost, start, goal, w, hw) for w in ws]
    assert 1 <= len(front) <= n
    for p in front:
        check_path(p, cost, start, goal, p.w, hw)
        assert not any(dominates(q, p) for q in front if q is not p)
    points = [(p.length, p.cost) for p in front]
    assert points == sorted(points)
    assert len({(round(a, 6), round(b, 6)) for a, b in points}) == len(points), "distinct points"
    # Every plan of the sweep is on the front or dominated by it.
    for p in plans:
        assert any(dominates(q, p) or (abs(q.length - p.length) < 1e-9 and abs(q.cost - p.cost) < 1e-9) for q in front)
    # The ends of the front are the shortest and the cheapest paths.
    assert front[0].length == pytest.approx(min(p.length for p in plans), rel=1e-9)
    assert front[-1].cost == pytest.approx(min(p.cost for p in plans), rel=1e-9, abs=1e-9)


def test_pareto_sweep_two_routes():
    cost = np.zeros((1, 9, 9))
    cost[0, 4, :8] = 10.0
    front = pareto_sweep(cost, (0, 0, 0), (0, 8, 0), np.linspace(0, 1, 21))
    assert [p.cost for p in front] == [10.0, 0.0]
    assert front[0].w == 0.0 and front[0].length == 8.0


def test_pareto_sweep_needs_weights():
    with pytest.raises(PlanningError, match="no weights"):
        pareto_sweep(np.zeros((1, 2, 2)), (0, 0, 0), (1, 1, 0), [])


def test_paper_scenario_plan_is_the_optimum():
    """`grc plan scenarios/paper.yaml` returns the optimum of the full 159k-state lattice."""
    from pathlib import Path

    from grc import plan as plans

    s = load_scenario(Path(__file__).resolve().parent.parent / "scenarios" / "paper.yaml")
    plan = plans.plan_scenario(s)
    volume = plans.model_cost_volume(s)
    start, goal = plans.lattice_endpoints(s, volume)
    best = reference_value(volume.cost, start, goal, s.planner.w, s.planner.heading_weight)
    assert plan.value == pytest.approx(best, rel=1e-9)
