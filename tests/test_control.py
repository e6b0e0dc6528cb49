"""Tests of grc.core.control: examples for each rule, and property tests of the geometry.

The invariants (paper, section II) checked on every step a property test makes:
the target lies on the correction hyperplane H_n; bound 1 holds; the target never
passes the next hyperplane H_{n+1}, and lies on it when back-projected.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from grc.core.settings import FieldError, from_mapping
from grc.core.control import (
    KINDS,
    ControllerSpec,
    ControllerState,
    back_project,
    bound_correction,
    flag_steep_gradient,
    flag_unexpected_cost,
    gradient_query,
    initial_state,
    metric_dot,
    metric_norm,
    reject,
    sanitize_gradient,
    step,
)

FAST = settings(max_examples=80, deadline=None)
DIMS = (2, 3, 6)


def make_spec(kind: str = "grc", **kw) -> ControllerSpec:
    """A valid spec of ``kind``; lookahead defaults to what the kind needs."""
    if "lookahead" not in kw:
        kw["lookahead"] = 1 if kind in ("grc", "grc_damped", "grc_replan") else None
    return ControllerSpec(name=kind, kind=kind, **kw)


def well_scaled(path, *factors) -> bool:
    """Every segment is exactly zero or far above rounding of the coordinates (and of
    ``path * factor`` / ``path + factor``), so transforming the path keeps its shape."""
    size = 1.0 + np.abs(path).max() + max((abs(f) for f in factors), default=0.0)
    lengths = np.abs(np.diff(path, axis=0)).max(axis=1)  # no squares: 1e-180 must not vanish
    return bool(np.all((lengths == 0) | (lengths > 1e-6 * size)))


def unit_normal(d, metric):
    return np.asarray(metric) * d / metric_norm(d, metric)


def assert_invariants(spec, path, n, s):
    """The geometric contract of one step (see the module docstring)."""
    path = np.asarray(path, dtype=float)
    m = spec.metric(path.shape[1])
    q, d = path[n], path[n] - path[n - 1]
    scale = 1.0 + metric_norm(q, m)
    tol = 1e-9 * scale
    assert np.all(np.isfinite(s.target))
    offset = s.target - q
    assert s.correction <= s.limit * (1 + 1e-9) + tol, "bound 1"
    if s.degenerate or spec.kind == "open_loop":
        np.testing.assert_array_equal(s.target, q)
        return
    # On H_n: the offset is metric-orthogonal to the segment.
    assert abs(np.dot(np.asarray(m) * offset, unit_normal(d, m))) <= tol, "on H_n"
    if s.next_state is None:
        assert not s.back_projected
        return
    nxt = path[s.next_state]
    e = nxt - q
    side = np.dot(np.asarray(m) * (s.target - nxt), unit_normal(e, m))
    assert side <= tol * (1 + metric_norm(nxt, m)), "never beyond H_{n+1}"
    if s.back_projected:
        assert abs(side) <= tol * (1 + metric_norm(nxt, m)), "on H_n ∩ H_{n+1}"


# ------------------------------------------------------------------- strategies


@st.composite
def cases(draw, kinds=KINDS, min_states=2, max_states=7):
    """(spec, path, n, gradient, state) with paths that may repeat states."""
    dim = draw(st.sampled_from(DIMS))
    kind = draw(st.sampled_from(kinds))
    spec = make_spec(
        kind,
        alpha=draw(st.floats(0.05, 2.0)),
        gain=draw(st.floats(0.1, 10.0)),
        theta_scale=draw(st.floats(0.01, 2.0)),
        damping=draw(st.floats(0.0, 0.95)),
        window=draw(st.integers(1, 4)),
        smoothness=draw(st.floats(0.0, 10.0)),
    )
    states = draw(st.integers(min_states, max_states))
    coords = st.floats(-5, 5, allow_nan=False, width=64)
    path = draw(hnp.arrays(float, (states, dim), elements=coords))
    n = draw(st.integers(1, states - 1))
    rows = min(spec.window, states - n) if kind == "grc_window" else None
    shape = (draw(st.integers(1, rows)), dim) if rows else (dim,)
    gradient = draw(hnp.arrays(float, shape, elements=st.floats(-50, 50, width=64)))
    previous = draw(hnp.arrays(float, (dim,), elements=st.floats(-1, 1, width=64)))
    return spec, path, n, gradient, ControllerState(previous)


def sharp_turn(rng, dim, alpha=None):
    """A 3-state path turning by 60..170 degrees at Q_1, with a big push into the turn."""
    u = rng.normal(size=dim)
    u /= np.linalg.norm(u)
    w = rng.normal(size=dim)
    w -= np.dot(w, u) * u
    w /= np.linalg.norm(w)
    phi = rng.uniform(np.radians(60), np.radians(170))
    length = rng.uniform(0.05, 1.0)
    q0 = rng.uniform(-3, 3, size=dim)
    q1 = q0 + length * u
    q2 = q1 + length * rng.uniform(0.1, 1.0) * (math.cos(phi) * u + math.sin(phi) * w)
    g = rng.uniform(2, 50) * w + rng.normal(scale=0.3, size=dim)
    return np.array([q0, q1, q2]), g


# ----------------------------------------------------------------- settings


def test_meta_lookahead_is_truthful_for_the_window():
    assert make_spec("grc_window", window=4).to_meta(3)["lookahead"] == 4
    assert make_spec("grc_window", window=4).to_meta(3)["window"] == 4
    assert make_spec("grc", lookahead=0).to_meta(3)["lookahead"] == 0
    assert make_spec("grc_replan", lookahead=1).to_meta(3)["lookahead"] == 1
    assert make_spec("open_loop").to_meta(3)["lookahead"] is None


def test_replan_kind_steps_like_plain_grc():
    rng = np.random.default_rng(3)
    path = np.cumsum(rng.normal(size=(6, 3)), axis=0)
    g = rng.normal(size=3)
    plain, _ = step(make_spec("grc", lookahead=1), path, 2, g, path[2], initial_state(make_spec("grc"), 3))
    replan, _ = step(make_spec("grc_replan", lookahead=1), path, 2, g, path[2], initial_state(make_spec("grc"), 3))
    assert np.array_equal(plain.target, replan.target)


def test_spec_defaults_and_kinds():
    assert make_spec("grc").lookahead == 1
    for kind in KINDS:
        assert make_spec(kind).kind == kind


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"kind": "grc", "lookahead": 2}, "lookahead"),
        ({"kind": "grc", "lookahead": None}, "lookahead"),
        ({"kind": "grc", "lookahead": True}, "lookahead"),
        ({"kind": "grc_damped", "lookahead": -1}, "lookahead"),
        ({"kind": "open_loop", "lookahead": 0}, "lookahead"),
        ({"kind": "grc_window", "lookahead": 1}, "lookahead"),
        ({"kind": "grc_replan", "lookahead": None}, "lookahead"),
        ({"lookahead": 0, "horizon": 0}, "horizon"),
        ({"lookahead": 0, "detect_persist": 1.5}, "detect_persist"),
        ({"lookahead": 0, "detect_factor": 0.0}, "detect_factor"),
        ({"lookahead": 0, "detect_margin_mm2": -1.0}, "detect_margin_mm2"),
        ({"lookahead": 0, "max_replans": -1}, "max_replans"),
        ({"kind": "pid", "lookahead": 0}, "kind"),
        ({"lookahead": 0, "alpha": 0.0}, "alpha"),
        ({"lookahead": 0, "alpha": float("nan")}, "alpha"),
        ({"lookahead": 0, "gain": -1.0}, "gain"),
        ({"lookahead": 0, "theta_scale": 0.0}, "theta_scale"),
        ({"lookahead": 0, "damping": 1.0}, "damping"),
        ({"lookahead": 0, "damping": -0.1}, "damping"),
        ({"lookahead": 0, "window": 0}, "window"),
        ({"lookahead": 0, "smoothness": -1.0}, "smoothness"),
        ({"lookahead": 0, "metric_weights": (1.0,)}, "metric_weights"),
        ({"lookahead": 0, "metric_weights": (1.0, 0.0, 1.0)}, "metric_weights[1]"),
    ],
)
def test_spec_refuses_bad_values(kw, field):
    with pytest.raises(FieldError) as err:
        ControllerSpec(name="c", **kw)
    assert err.value.field == field


def test_spec_refuses_empty_name():
    with pytest.raises(FieldError, match="name"):
        ControllerSpec(name=" ", lookahead=0)


def test_spec_from_yaml_mapping_names_the_field():
    spec = from_mapping(ControllerSpec, {"name": "z", "kind": "grc", "lookahead": 0, "alpha": 1}, "controllers[0]")
    assert spec.alpha == 1.0 and spec.lookahead == 0
    with pytest.raises(FieldError) as err:
        from_mapping(ControllerSpec, {"name": "z", "kind": "grc", "lookahead": 3}, "controllers[0]")
    assert err.value.field == "controllers[0].lookahead"
    with pytest.raises(FieldError, match="unknown key"):
        from_mapping(ControllerSpec, {"name": "z", "lookahed": 0}, "controllers[0]")
    listed = from_mapping(ControllerSpec, {"name": "w", "kind": "grc_window", "metric_weights": [1, 1, 0.2]})
    assert listed.metric(3).tolist() == [1.0, 1.0, 0.2]


def test_metric_defaults_per_dimension_and_meta():
    spec = make_spec(theta_scale=0.1)
    assert spec.metric(2).tolist() == [1.0, 1.0]
    assert spec.metric(3).tolist() == [1.0, 1.0, 0.1]
    assert spec.metric(6).tolist() == [1.0, 1.0, 1.0, 0.1, 0.1, 0.1]
    with pytest.raises(FieldError, match="metric_weights"):
        spec.metric(4)
    with pytest.raises(FieldError, match="2 coordinates"):
        make_spec(metric_weights=(1.0, 1.0, 1.0)).metric(2)
    with pytest.raises(ValueError):
        spec.metric(3)[0] = 2.0  # read-only: the declared metric cannot drift
    meta = spec.to_meta(3)
    assert meta["metric"] == [1.0, 1.0, 0.1]
    assert {"name", "kind", "lookahead", "alpha", "gain", "theta_scale"} <= set(meta)


def test_values_are_frozen():
    spec = make_spec()
    path = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]
    s, state = step(spec, path, 1, [0.0, 1.0, 0.0], path[1], initial_state(spec, 3))
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.target = np.zeros(3)
    with pytest.raises(ValueError):
        s.target[0] = 5.0
    with pytest.raises(ValueError):
        state.correction[0] = 5.0


# ------------------------------------------------------------ metric primitives


@FAST
@given(
    dim=st.sampled_from(DIMS),
    data=st.data(),
)
def test_reject_properties(dim, data):
    vec = hnp.arrays(float, (dim,), elements=st.floats(-100, 100, width=64))
    g, d = data.draw(vec), data.draw(vec)
    m = data.draw(hnp.arrays(float, (dim,), elements=st.floats(0.01, 10)))
    k = data.draw(st.floats(0.01, 100) | st.floats(-100, -0.01))
    assume(metric_norm(d, m) > 1e-6)
    r = reject(g, d, m)
    size = 1 + metric_norm(g, m)
    # Orthogonal to d, and independent of d's orientation and length (so a path's
    # parametrisation direction does not matter to the rejection).
    assert abs(metric_dot(r, d, m)) <= 1e-9 * size * metric_norm(d, m)
    np.testing.assert_allclose(reject(g, -d, m), r, atol=1e-9 * size)
    np.testing.assert_allclose(reject(g, k * d, m), r, atol=1e-9 * size)
    # A projection: idempotent, never longer, linear, and g minus r is along d.
    np.testing.assert_allclose(reject(r, d, m), r, atol=1e-9 * size)
    assert metric_norm(r, m) <= metric_norm(g, m) * (1 + 1e-12) + 1e-12
    np.testing.assert_allclose(reject(k * g, d, m), k * r, atol=1e-9 * size * abs(k))
    assert metric_norm(reject(g - r, d, m), m) <= 1e-9 * size


def test_reject_refuses_zero_segment():
    with pytest.raises(ValueError, match="zero"):
        reject([1.0, 2.0], [0.0, 0.0], [1.0, 1.0])


def test_reject_uses_the_metric():
    # With theta weighted by L, a segment purely in theta still rejects the theta push.
    m = [1.0, 1.0, 0.05]
    np.testing.assert_allclose(reject([0.0, 0.0, 3.0], [0.0, 0.0, 0.2], m), [0.0, 0.0, 0.0])
    # Mixed segment: the metric decides what "orthogonal" means.
    r = reject([0.0, 0.0, 1.0], [1.0, 0.0, 1.0], m)
    assert abs(metric_dot(r, [1.0, 0.0, 1.0], m)) < 1e-15
    assert abs(np.dot(r, [1.0, 0.0, 1.0])) > 1e-3  # not orthogonal in the raw coordinates


def test_bound_correction_and_infinite_scale():
    c, req, bounded = bound_correction([0.3, 0.4], 1.0, [1.0, 1.0])
    np.testing.assert_allclose(c, [0.3, 0.4])
    assert (req, bounded) == (pytest.approx(0.5), False)
    c, req, bounded = bound_correction([0.3, 0.4], 1.0, [1.0, 1.0], scale=math.inf)
    np.testing.assert_allclose(c, [0.6, 0.8])
    assert bounded and req == np.finfo(float).max
    c, req, bounded = bound_correction([0.0, 0.0], 1.0, [1.0, 1.0], scale=math.inf)
    assert not bounded and req == 0.0 and np.all(c == 0)


def test_back_project_parallel_and_backwards_corrections_never_cross():
    m = [1.0, 1.0]
    # Straight continuation: the correction is parallel to H_{n+1}, whatever its size.
    c, bp = back_project([1.0, 0.0], [0.0, 1e6], [2.0, 0.0], m)
    assert not bp and c.tolist() == [0.0, 1e6]
    # Turning left, correcting right: away from H_{n+1}, never crosses.
    c, bp = back_project([1.0, 0.0], [0.0, -0.9], [1.0, 0.5], m)
    assert not bp
    with pytest.raises(ValueError, match="no next hyperplane"):
        back_project([1.0, 0.0], [0.0, 1.0], [1.0, 0.0], m)


# ------------------------------------------------------------------- the step


@given(cases())
@settings(max_examples=400, deadline=None)
def test_step_invariants_hold_for_every_kind(case):
    spec, path, n, g, state = case
    s, new_state = step(spec, path, n, g, g * 0 + 1.0, state)
    assert_invariants(spec, path, n, s)
    np.testing.assert_allclose(new_state.correction, s.target - path[n], atol=1e-12 * (1 + np.abs(path).max()))
    assert s.n == n
    np.testing.assert_array_equal(s.planned, path[n])


@FAST
@given(cases(kinds=("open_loop",)))
def test_open_loop_is_the_identity(case):
    spec, path, n, g, state = case
    g = g.copy()
    g.flat[0] = np.nan  # whatever the sensor says
    s, new_state = step(spec, path, n, g, g, state)
    np.testing.assert_array_equal(s.target, path[n])
    assert s.correction == 0.0 and not s.bounded and not s.back_projected
    assert np.all(new_state.correction == 0)


@FAST
@given(cases(kinds=("grc",)), st.floats(-1e3, 1e3))
def test_zero_or_parallel_gradient_leaves_the_state_unchanged(case, k):
    spec, path, n, _, state = case
    d = path[n] - path[n - 1]
    assume(np.any(d != 0))
    for g in (np.zeros_like(d), k * d):
        s, _ = step(spec, path, n, g, g, state)
        np.testing.assert_allclose(s.target, path[n], atol=1e-9 * (1 + np.abs(path[n]).max()))
        assert not s.back_projected


@FAST
@given(cases(), st.floats(-100, 100))
def test_translation_invariance(case, shift):
    spec, path, n, g, state = case
    offset = shift * np.linspace(1.0, -0.5, path.shape[1])
    assume(well_scaled(path, shift))
    a, sa = step(spec, path, n, g, g, state)
    b, sb = step(spec, path + offset, n, g, g, state)
    tol = 1e-7 * (1 + abs(shift) + np.abs(path).max())
    np.testing.assert_allclose(b.target, a.target + offset, atol=tol)
    np.testing.assert_allclose(sb.correction, sa.correction, atol=tol)
    assert a.degenerate == b.degenerate and a.next_state == b.next_state
    assert math.isclose(a.limit, b.limit, rel_tol=1e-6, abs_tol=tol)


@FAST
@given(cases(), st.floats(0.01, 100))
def test_uniform_metric_scaling_changes_only_the_reported_norms(case, c):
    spec, path, n, g, state = case
    m = spec.metric(path.shape[1])
    scaled = dataclasses.replace(spec, metric_weights=tuple(c * m))
    a, _ = step(spec, path, n, g, g, state)
    b, _ = step(scaled, path, n, g, g, state)
    np.testing.assert_allclose(b.target, a.target, atol=1e-8 * (1 + np.abs(path).max()))
    assert math.isclose(b.limit, c * a.limit, rel_tol=1e-9, abs_tol=1e-12)
    assert math.isclose(b.correction, c * a.correction, rel_tol=1e-6, abs_tol=1e-9 * c)


@FAST
@given(cases(), st.data())
def test_change_of_units_is_consistent_with_the_metric(case, data):
    """Measuring coordinate i in units 1/S_i (q' = S q, g' = S g, m' = m / S) changes nothing."""
    spec, path, n, g, state = case
    dim = path.shape[1]
    s_ = data.draw(hnp.arrays(float, (dim,), elements=st.floats(0.1, 60)))
    assume(well_scaled(path))
    m = spec.metric(dim)
    other = dataclasses.replace(spec, metric_weights=tuple(m / s_))
    a, sa = step(spec, path, n, g, g, state)
    b, _ = step(other, path * s_, n, g * s_, g * s_, ControllerState(state.correction * s_))
    np.testing.assert_allclose(b.target / s_, a.target, atol=1e-7 * (1 + np.abs(path).max()))
    assert math.isclose(b.correction, a.correction, rel_tol=1e-6, abs_tol=1e-9)
    assert (b.bounded, b.back_projected, b.degenerate) == (a.bounded, a.back_projected, a.degenerate)


def test_degrees_with_matching_metric_equal_radians():
    spec = make_spec(theta_scale=0.05, alpha=0.8)
    path = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.2], [0.1, 0.1, 0.5]])
    g = np.array([0.05, 0.3, 0.4])
    a, _ = step(spec, path, 1, g, path[1], initial_state(spec, 3))
    to_deg = np.array([1.0, 1.0, 180 / np.pi])
    deg = dataclasses.replace(spec, metric_weights=(1.0, 1.0, 0.05 * np.pi / 180))
    b, _ = step(deg, path * to_deg, 1, g * to_deg, path[1] * to_deg, initial_state(deg, 3))
    np.testing.assert_allclose(b.target / to_deg, a.target, atol=1e-12)


@FAST
@given(cases())
def test_reversing_the_segment_changes_nothing(case):
    """The step depends on the previous state only through the segment's line and length:
    reflecting Q_{n-1} through Q_n (segment -d) gives the same target."""
    spec, path, n, g, state = case
    assume(spec.kind != "grc_window")  # its later segments are a different path
    flipped = path.copy()
    flipped[n - 1] = 2 * path[n] - path[n - 1]
    a, _ = step(spec, path, n, g, g, state)
    b, _ = step(spec, flipped, n, g, g, state)
    np.testing.assert_allclose(b.target, a.target, atol=1e-8 * (1 + np.abs(path).max()))
    assert (a.bounded, a.back_projected) == (b.bounded, b.back_projected)


@FAST
@given(dim=st.sampled_from(DIMS), seed=st.integers(0, 2**32 - 1), states=st.integers(3, 8))
def test_reversed_straight_path_corrects_each_state_alike(dim, seed, states):
    """On a straight, evenly spaced path, running it backwards corrects every interior
    state exactly as running it forwards (same hyperplanes, same bounds)."""
    rng = np.random.default_rng(seed)
    start, step_vec = rng.normal(size=dim), rng.normal(size=dim)
    path = start + np.arange(states)[:, None] * step_vec
    backwards = path[::-1]
    spec = make_spec(alpha=float(rng.uniform(0.1, 2)))
    for n in range(1, states):
        g = rng.normal(scale=3, size=dim)
        f, _ = step(spec, path, n, g, g, initial_state(spec, dim))
        m = states - 1 - n  # the same state in the reversed path
        if m >= 1:
            r, _ = step(spec, backwards, m, g, g, initial_state(spec, dim))
            np.testing.assert_allclose(r.target, f.target, atol=1e-9 * (1 + np.abs(path).max()))
            assert not f.back_projected and not r.back_projected


# ------------------------------------------------------------- back-projection


def test_back_projection_must_act_on_a_sharp_turn():
    """Going +x, then turning sharply back-left; a big push to the left would put Q*_1
    beyond H_2. The seed authors' always-true check never ran this branch."""
    spec = make_spec(alpha=1.0, theta_scale=0.05)
    path = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.08, 0.03, 0.0]])
    g = np.array([0.0, 5.0, 0.0])
    s, _ = step(spec, path, 1, g, path[1], initial_state(spec, 3))
    assert s.bounded and s.back_projected and s.next_state == 2
    m = spec.metric(3)
    e = path[2] - path[1]
    assert abs(metric_dot(s.target - path[1], path[1] - path[0], m)) < 1e-15  # on H_1
    assert abs(metric_dot(s.target - path[2], e, m)) < 1e-15  # on H_2
    # Worked by hand: H_1 is x = 0.1; H_2: -0.02 (x - 0.08) + 0.03 (y - 0.03) = 0.
    np.testing.assert_allclose(s.target, [0.1, 0.03 + 0.02 * 0.02 / 0.03, 0.0])
    assert s.correction < s.limit


@given(dim=st.sampled_from(DIMS), seed=st.integers(0, 2**32 - 1), kind=st.sampled_from(("grc", "grc_damped", "grc_window")))
@settings(max_examples=40, deadline=None)
def test_back_projection_acts_often_on_random_sharp_turns(dim, seed, kind):
    rng = np.random.default_rng(seed)
    spec = make_spec(kind, alpha=1.0, damping=0.3, window=2, smoothness=0.5)
    acted = 0
    trials = 40
    for _ in range(trials):
        path, g = sharp_turn(rng, dim)
        grad = np.array([g, g]) if kind == "grc_window" else g
        s, _ = step(spec, path, 1, grad, grad, initial_state(spec, dim))
        assert_invariants(spec, path, 1, s)
        acted += s.back_projected
    assert acted >= 0.2 * trials


# ------------------------------------------------------------- degenerate input


def test_repeated_state_gives_no_correction():
    spec = make_spec()
    path = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    s, state = step(spec, path, 2, [0.0, 1.0, 0.0], path[2], initial_state(spec, 3))
    assert s.degenerate and s.limit == 0.0 and s.correction == 0.0
    np.testing.assert_array_equal(s.target, path[2])
    assert np.all(state.correction == 0)


def test_repeated_next_state_checks_the_next_distinct_one():
    spec = make_spec(alpha=1.0)
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.9, 0.2]])
    s, _ = step(spec, path, 1, [0.0, 10.0], path[1], initial_state(spec, 2))
    assert s.next_state == 4 and s.back_projected
    assert_invariants(spec, path, 1, s)
    # Only repeats left: no next hyperplane, as at the end of the path.
    tail = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    s, _ = step(spec, tail, 1, [0.0, 10.0], tail[1], initial_state(spec, 2))
    assert s.next_state is None and not s.back_projected and s.bounded


def test_last_state_has_no_next_hyperplane():
    spec = make_spec(alpha=0.5)
    path = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    s, _ = step(spec, path, 1, [0.0, 0.2, 0.0], path[1], initial_state(spec, 3))
    assert s.next_state is None and not s.back_projected
    np.testing.assert_allclose(s.target, [1.0, 0.2, 0.0])


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("kind", ["grc", "grc_damped"])
def test_non_finite_gradient_is_zeroed_not_propagated(bad, kind):
    spec = make_spec(kind, damping=0.5)
    path = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    prev = ControllerState(np.array([0.0, 0.2, 0.0]))
    s, state = step(spec, path, 1, [bad, 1.0, 0.0], [0.0, 0.0, 0.0], prev)
    assert not s.gradient_valid
    assert np.all(s.gradient == 0)
    assert np.all(np.isfinite(s.target)) and np.all(np.isfinite(state.correction))
    # Plain GRC falls back to the plan; the damped one only keeps its memory term.
    expected = [1.0, 0.0, 0.0] if kind == "grc" else [1.0, 0.1, 0.0]
    np.testing.assert_allclose(s.target, expected)


def test_non_finite_window_rows_are_zeroed_one_by_one():
    g, ok = sanitize_gradient([[1.0, 2.0], [np.nan, 0.0], [3.0, np.inf]])
    assert not ok
    np.testing.assert_array_equal(g, [[1.0, 2.0], [0.0, 0.0], [0.0, 0.0]])
    g, ok = sanitize_gradient([1.0, 2.0])
    assert ok and g.tolist() == [1.0, 2.0]


@pytest.mark.parametrize("kind", ["grc", "grc_damped", "grc_window"])
@pytest.mark.parametrize("magnitude", [1e300, 1.7e308, -1e300])
@pytest.mark.parametrize("gain", [1.0, 1e10])
def test_huge_gradients_are_bounded(kind, magnitude, gain):
    spec = make_spec(kind, gain=gain, alpha=0.5, window=2)
    path = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.1, 0.0]])
    g = np.array([magnitude, magnitude, magnitude])
    grad = np.array([g, g]) if kind == "grc_window" else g
    s, state = step(spec, path, 1, grad, grad * 0, initial_state(spec, 3))
    assert s.gradient_valid and s.bounded and np.isfinite(s.requested)
    assert s.correction == pytest.approx(0.5)
    assert np.all(np.isfinite(s.target)) and np.all(np.isfinite(state.correction))
    assert_invariants(spec, path, 1, s)


@FAST
@given(cases(), st.sampled_from([1e-300, 1e-100, 1e100, 1e300]))
def test_extreme_gradient_magnitudes_keep_the_invariants(case, magnitude):
    spec, path, n, g, state = case
    s, _ = step(spec, path, n, g * magnitude, g, state)
    assert_invariants(spec, path, n, s)
    assert 0.0 <= s.requested <= np.finfo(float).max


def test_tiny_segments_do_not_underflow():
    spec = make_spec(alpha=1.0)
    path = np.array([[0.0, 0.0], [1e-200, 0.0], [2e-200, 0.0]])
    s, _ = step(spec, path, 1, [0.0, 1.0], path[1], initial_state(spec, 2))
    assert not s.degenerate and s.bounded
    assert s.correction == pytest.approx(1e-200)


def test_bad_shapes_and_indices_are_refused():
    spec = make_spec()
    path = np.zeros((3, 3))
    path[:, 0] = [0, 1, 2]
    st0 = initial_state(spec, 3)
    with pytest.raises(ValueError, match="gradient has shape"):
        step(spec, path, 1, [0.0, 1.0], [0.0, 1.0], st0)
    with pytest.raises(ValueError, match="gradient_at"):
        step(spec, path, 1, [0.0, 1.0, 0.0], [0.0, 1.0], st0)
    with pytest.raises(ValueError, match="step index"):
        step(spec, path, 0, [0.0, 1.0, 0.0], [0.0, 1.0, 0.0], st0)
    with pytest.raises(ValueError, match="step index"):
        step(spec, path, 3, [0.0, 1.0, 0.0], [0.0, 1.0, 0.0], st0)
    with pytest.raises(ValueError, match="state.correction"):
        step(spec, path, 1, [0.0, 1.0, 0.0], [0.0, 1.0, 0.0], ControllerState(np.zeros(2)))
    with pytest.raises(ValueError, match="path must have shape"):
        step(spec, path[:1], 1, [0.0, 1.0, 0.0], [0.0, 1.0, 0.0], st0)
    nan_path = path.copy()
    nan_path[1, 1] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        step(spec, nan_path, 1, [0.0, 1.0, 0.0], [0.0, 1.0, 0.0], st0)
    window = make_spec("grc_window", window=2)
    with pytest.raises(ValueError, match="grc_window gradient"):
        step(window, path, 2, np.zeros((2, 3)), np.zeros((2, 3)), st0)  # only Q_2 is left


# ---------------------------------------------------------------- lookahead


def test_gradient_query_follows_the_lookahead():
    path = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.1], [2.0, 0.0, 0.2], [3.0, 0.0, 0.3]])
    pose = np.array([0.02, 0.05, 0.0])  # where the executed Q*_0 put the robot
    np.testing.assert_array_equal(gradient_query(make_spec(lookahead=0), path, 1, pose), pose)
    np.testing.assert_array_equal(gradient_query(make_spec(lookahead=1), path, 1, pose), path[1])
    np.testing.assert_array_equal(gradient_query(make_spec("grc_damped", lookahead=0), path, 2, pose), pose)
    np.testing.assert_array_equal(gradient_query(make_spec("open_loop"), path, 1, pose), pose)
    window = make_spec("grc_window", window=3)
    np.testing.assert_array_equal(gradient_query(window, path, 1, pose), path[1:4])
    np.testing.assert_array_equal(gradient_query(window, path, 3, pose), path[3:4])  # clipped at N
    with pytest.raises(ValueError, match="current_pose"):
        gradient_query(window, path, 1, pose[:2])
    with pytest.raises(ValueError, match="step index"):
        gradient_query(window, path, 4, pose)


def test_query_result_is_a_copy():
    path = np.array([[0.0, 0.0], [1.0, 0.0]])
    q = gradient_query(make_spec(lookahead=1), path, 1, [0.0, 0.0])
    q[0] = 9.0
    assert path[1, 0] == 1.0


# --------------------------------------------------------------------- damping


def run(spec, path, gradients):
    """Execute ``path`` with the given gradient per step; returns the Step list."""
    state = initial_state(spec, path.shape[1])
    steps = []
    for n in range(1, len(path)):
        g = gradients(n)
        s, state = step(spec, path, n, g, path[n], state)
        steps.append(s)
    return steps


def total_variation(steps, metric):
    offsets = [s.target - s.planned for s in steps]
    return sum(metric_norm(b - a, metric) for a, b in zip(offsets, offsets[1:]))


@pytest.mark.parametrize("dim", DIMS)
def test_damping_reduces_oscillation_under_alternating_gradients(dim):
    path = np.zeros((41, dim))
    path[:, 0] = np.linspace(0.0, 2.0, 41)
    lateral = np.zeros(dim)
    lateral[1] = 0.02  # below the bound: the effect is the filter, not bound 1
    alternating = lambda n: lateral * (-1) ** n
    plain = run(make_spec("grc", lookahead=0), path, alternating)
    damped = run(make_spec("grc_damped", lookahead=0, damping=0.5), path, alternating)
    m = make_spec().metric(dim)
    tv_plain, tv_damped = total_variation(plain, m), total_variation(damped, m)
    assert tv_damped < 0.5 * tv_plain
    # The EMA's steady-state amplitude is (1 - beta) / (1 + beta) of the plain one.
    assert damped[-1].correction == pytest.approx(plain[-1].correction / 3, rel=1e-6)
    for s in damped:
        assert_invariants(make_spec("grc_damped", lookahead=0), path, s.n, s)


@FAST
@given(cases(kinds=("grc_damped",)))
def test_zero_damping_is_plain_grc(case):
    spec, path, n, g, state = case
    a, _ = step(dataclasses.replace(spec, damping=0.0), path, n, g, g, state)
    b, _ = step(dataclasses.replace(spec, kind="grc"), path, n, g, g, state)
    np.testing.assert_allclose(a.target, b.target, atol=1e-12 * (1 + np.abs(path).max()))


def test_damped_memory_is_projected_onto_the_new_hyperplane():
    # After a 90 degree turn the previous lateral (+y) correction is along the new
    # segment; carrying it over would push the robot along the path, so it is rejected.
    spec = make_spec("grc_damped", damping=0.9, alpha=1.0)
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    s, _ = step(spec, path, 2, [0.0, 0.0], path[2], ControllerState(np.array([0.0, 0.3])))
    np.testing.assert_allclose(s.target, path[2])


# ---------------------------------------------------------------------- window


@FAST
@given(cases(kinds=("grc_window",)), st.integers(1, 4))
def test_window_without_smoothness_is_one_step_grc(case, k):
    """With lambda = 0 the window decouples, so its first correction is plain GRC with
    one-step lookahead (for k = 1 and any k)."""
    spec, path, n, _, state = case
    spec = dataclasses.replace(spec, smoothness=0.0, window=k)
    rng = np.random.default_rng(n)
    rows = min(k, len(path) - n)
    g = rng.normal(scale=5, size=(rows, path.shape[1]))
    w, _ = step(spec, path, n, g, g, state)
    one = dataclasses.replace(spec, kind="grc", lookahead=1)
    p, _ = step(one, path, n, g[0], g[0], state)
    np.testing.assert_allclose(w.target, p.target, atol=1e-9 * (1 + np.abs(path).max()))
    assert (w.bounded, w.back_projected) == (p.bounded, p.back_projected)


def test_window_of_one_is_a_blend_of_gradient_and_previous_correction():
    # k = 1: c = (t + lambda * rej(c_prev)) / (1 + lambda).
    spec = make_spec("grc_window", window=1, smoothness=3.0, alpha=2.0)
    path = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    s, _ = step(spec, path, 1, [[0.5, 0.4]], [[1.0, 0.0]], ControllerState(np.array([0.3, 0.0])))
    np.testing.assert_allclose(s.target, [1.0, 0.4 / 4])


def test_window_sees_a_push_coming():
    # No push at Q_1 but a strong one at Q_2: with smoothing, the window starts moving
    # at Q_1 already, where one-step GRC does nothing.
    spec = make_spec("grc_window", window=3, smoothness=2.0, alpha=1.0)
    path = np.column_stack([np.linspace(0, 0.4, 5), np.zeros(5)])
    g = np.array([[0.0, 0.0], [0.0, 0.05], [0.0, 0.05]])
    s, _ = step(spec, path, 1, g, path[1:4], initial_state(spec, 2))
    assert s.target[1] > 1e-3
    assert_invariants(spec, path, 1, s)


def test_window_handles_a_repeated_state_inside_it():
    spec = make_spec("grc_window", window=3, smoothness=1.0, alpha=1.0)
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    g = np.array([[0.0, 0.2], [0.0, 5.0], [0.0, 0.2]])
    s, _ = step(spec, path, 1, g, g, initial_state(spec, 2))
    assert np.all(np.isfinite(s.target))
    # c_1 is pinned to 0 at the repeated state, so smoothing pulls c_0 below t_0 = 0.2.
    assert 0.0 < s.target[1] < 0.2
    assert_invariants(spec, path, 1, s)


# --------------------------------------------------------- a whole execution


@pytest.mark.parametrize(
    ("kind", "lookahead"),
    [("open_loop", None), ("grc", 0), ("grc", 1), ("grc_damped", 0), ("grc_damped", 1), ("grc_window", None)],
)
def test_execution_along_a_path_past_an_obstacle(kind, lookahead):
    """Drive the controller through a whole path with a synthetic push field (away from
    a disc): every step keeps the invariants, and closed loop meets less 'cost'."""
    spec = make_spec(kind, alpha=0.8, theta_scale=0.05, lookahead=lookahead)
    t = np.linspace(0, 1, 60)
    path = np.column_stack([t, 0.05 * np.sin(6 * t), 0.3 * t])
    centre, radius = np.array([0.5, 0.08]), 0.1

    def push(pose):
        off = pose[:2] - centre
        dist = np.linalg.norm(off)
        depth = max(radius - dist, 0.0)
        return np.array([*(depth * off / max(dist, 1e-9)), 0.0])

    state = initial_state(spec, 3)
    pose = path[0]
    penetration = 0.0
    for n in range(1, len(path)):
        at = gradient_query(spec, path, n, pose)
        g = np.array([push(p) for p in at]) if at.ndim == 2 else push(at)
        s, state = step(spec, path, n, g, at, state)
        assert_invariants(spec, path, n, s)
        pose = s.target  # a perfect robot reaches its target
        penetration += max(radius - np.linalg.norm(pose[:2] - centre), 0.0)
    open_loop = sum(max(radius - np.linalg.norm(q[:2] - centre), 0.0) for q in path[1:])
    if kind == "open_loop":
        assert penetration == pytest.approx(open_loop)
    else:
        assert penetration < open_loop


# ----------------------------------------------------------- early detection


def test_unexpected_cost_rule():
    measured = [0.0, 10.0, 50.0, 60.0, 70.0, 3.0]
    planned = [0.0, 8.0, 10.0, 10.0, 10.0, 2.0]
    np.testing.assert_array_equal(
        flag_unexpected_cost(measured, planned, factor=2.0, margin=5.0),
        [False, False, True, True, True, False],
    )
    np.testing.assert_array_equal(
        flag_unexpected_cost(measured, planned, factor=2.0, margin=5.0, persist=3),
        [False, False, False, False, True, False],
    )
    # Noise where the plan expects nothing is absorbed by the margin.
    assert not flag_unexpected_cost([0.0, 4.0], [0.0, 0.0], margin=5.0).any()
    # An unknown measurement is not vouched for.
    assert flag_unexpected_cost([np.nan], [1.0]).tolist() == [True]
    with pytest.raises(ValueError):
        flag_unexpected_cost([1.0, 2.0], [1.0])
    with pytest.raises(ValueError):
        flag_unexpected_cost([1.0], [1.0], persist=0)


@FAST
@given(
    st.lists(st.floats(0, 1e4), min_size=1, max_size=30).flatmap(
        lambda xs: st.tuples(st.just(xs), st.lists(st.floats(0, 1e4), min_size=len(xs), max_size=len(xs)))
    ),
    st.integers(1, 5),
)
def test_persistence_only_removes_flags_and_is_causal(costs, persist):
    measured, planned = map(np.array, costs)
    once = flag_unexpected_cost(measured, planned, factor=1.5, margin=1.0)
    kept = flag_unexpected_cost(measured, planned, factor=1.5, margin=1.0, persist=persist)
    assert np.all(kept <= once)
    for n in range(len(measured)):  # a flag at n depends only on states up to n
        prefix = flag_unexpected_cost(measured[: n + 1], planned[: n + 1], factor=1.5, margin=1.0, persist=persist)
        assert prefix[-1] == kept[n]


def test_steep_gradient_flags():
    m = [1.0, 1.0, 0.05]
    g = [[0.0, 0.01, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 4.0], [np.nan, 0.0, 0.0]]
    assert flag_steep_gradient(g, m, 0.1).tolist() == [False, True, True, True]
    assert flag_steep_gradient(g, m, 0.1, persist=2).tolist() == [False, False, True, True]
