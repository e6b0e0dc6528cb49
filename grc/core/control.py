"""Open loop, the Gradient Rejection Controller (GRC) and its variants. Pure numpy.

The seam (see DESIGN.md, "The controller"): the executor asks :func:`gradient_query`
where to take a gradient, measures it there, and calls :func:`step` with the path, the
state index, the gradient and the controller's explicit :class:`ControllerState`. It
gets back a :class:`Step` (what to command and what to log) and the next state. No
hidden state, no I/O, no randomness.

Conventions used in this module:

- A path is an ``(N+1, d)`` array of states ``Q_0..Q_N``, ``d >= 2``; for the planar
  robot ``d = 3`` and a state is ``[x, y, theta]`` in metres, metres, radians. The
  controller works in R^d, not on the circle: every coordinate of the path must be
  continuous (unwrap headings first, :func:`unwrap_path`), and targets may leave
  ``[-pi, pi)``.
- At step ``n`` (``1..N``) the planned segment is ``d_n = Q_n - Q_{n-1}``; the
  correction hyperplane ``H_n`` passes through ``Q_n`` with normal ``d_n``.
- One declared metric: a diagonal weight vector ``m`` (length ``d``, all > 0), and
  ``<a, b> = sum(m_i**2 a_i b_i)``, ``|a| = sqrt(<a, a>)``. For the planar robot
  ``m = [1, 1, L]``: the controller works in ``(x, y, L*theta)``, ``L`` metres per
  radian. Every product, norm, rejection and bound below uses it.
- A *gradient* is the push the cost field gives at a pose: a configuration-space
  direction pointing towards *lower* cost (the negative cost gradient), in the
  path's units (metres, radians for the planar robot) per unit ``gain``. The
  controller adds ``gain`` times its rejection to the planned state.
- A *correction* is ``Q*_n - Q_n``, in the path's units.

Why one module of ~960 lines: it is one concept, the controller family on one set of
conventions (above): the rejection and both bounds, then each variant (lookahead 0/1,
damped, window, re-planning's GRC) as a small step on top; half of it is numpydoc.
Split, each variant would have to restate the conventions it depends on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from grc.core.settings import FieldError, require, to_mapping

KINDS = ("open_loop", "grc", "grc_damped", "grc_window", "grc_replan")
"""Controller kinds, as a scenario's ``controllers[*].kind`` names them."""

_FLOAT_MAX = float(np.finfo(float).max)
# A rejection shorter than this fraction of the gradient is rounding noise (the
# gradient is parallel to the segment to within about 1e-12 rad).
_PARALLEL_RTOL = 1e-12


# --------------------------------------------------------------------------- settings


@dataclass(frozen=True)
class ControllerSpec:
    """One controller of a scenario (``controllers[*]``); built by ``grc.core.settings.from_mapping``.

    Attributes
    ----------
    name : str
        Label of the controller in logs and reports, e.g. ``"grc-1step"``.
    kind : str
        One of :data:`KINDS`.
    lookahead : int or None
        Where the gradient is taken (paper, section III): ``0`` at the current
        (measured) pose, ``1`` at the uncorrected planned next state ``Q_n``. Required
        (0 or 1) for ``grc``, ``grc_damped`` and ``grc_replan`` (the GRC it runs);
        must be ``None`` for ``open_loop`` (no gradient is used) and for ``grc_window``
        (``window`` says how far it looks; its logged ``lookahead`` is ``window``, the
        farthest state it takes a gradient at, ``Q_{n+k-1}``, k states ahead).
    alpha : float
        Bound 1, dimensionless: ``|Q*_n - Q_n| <= alpha |Q_n - Q_{n-1}|`` in the metric.
        Corrections do not accumulate (each corrects the planned ``Q_n``), so alpha
        times the step length is the largest offset from the plan GRC can reach: with
        5 mm lattice steps, 2 allows 10 mm, the size of the paper scenario's offsets
        (alpha 0.5 cut the quick scenario's cost by 15 %, alpha 2 by 34-52 %).
    gain : float
        Scale from gradient to correction (dimensionless when the gradient is a push
        in the path's units): ``Q*_n = Q_n + gain * rejection``.
    theta_scale : float
        ``L``, metres per radian: the weight of every angular coordinate in the default
        metric (``[1, 1, L]`` for ``d = 3``).
    damping : float
        ``grc_damped`` only, dimensionless in ``[0, 1)``: weight ``beta`` of the previous
        applied correction in the exponential moving average (see :func:`step`).
        ``0`` is plain GRC.
    window : int
        ``grc_window`` only: ``k >= 1``, the number of planned states ``Q_n..Q_{n+k-1}``
        whose gradients are optimised together.
    smoothness : float
        ``grc_window`` only, dimensionless ``lambda >= 0``: weight of the change between
        successive corrections against fidelity to each rejected gradient.
    metric_weights : tuple of float or None
        Explicit metric weights, one per coordinate, all > 0 (units: metres per unit of
        the coordinate). ``None`` uses the default of :meth:`metric`.
    horizon : int
        ``grc_replan`` only, ``>= 1``: planned states ``Q_n..Q_{n+h-1}`` whose cost is
        predicted from the camera frame and compared with the plan's (early detection).
    detect_factor : float
        ``grc_replan`` only, > 0, dimensionless: a state *exceeds* when its predicted (or
        measured) cost is above ``detect_factor * planned + detect_margin_mm2``.
    detect_margin_mm2 : float
        ``grc_replan`` only, mm^2 >= 0: the absolute part of that threshold (absorbs the
        camera's noise floor and the grazing contact the plan did not count).
    detect_persist : int
        ``grc_replan`` only, ``>= 1``: consecutive exceeding states (ahead, or measured
        at the last states) that fire a detection.
    max_replans : int
        ``grc_replan`` only, ``>= 0``: most re-plans in one execution.
    """

    name: str
    kind: str = "grc"
    lookahead: int | None = None
    alpha: float = 2.0
    gain: float = 1.0
    theta_scale: float = 0.05
    damping: float = 0.5
    window: int = 3
    smoothness: float = 1.0
    metric_weights: tuple[float, ...] | None = None
    horizon: int = 5
    detect_factor: float = 2.0
    detect_margin_mm2: float = 300.0
    detect_persist: int = 3
    max_replans: int = 3

    def __post_init__(self) -> None:
        require(isinstance(self.name, str) and self.name.strip() != "", "name", "must be a non-empty string")
        require(self.kind in KINDS, "kind", f"must be one of {', '.join(KINDS)}, got {self.kind!r}")
        if self.kind == "open_loop":
            require(self.lookahead is None, "lookahead", "must be null for open_loop (it uses no gradient)")
        elif self.kind == "grc_window":
            require(
                self.lookahead is None,
                "lookahead",
                "must be null for grc_window: the gradients are taken at Q_n..Q_{n+k-1}, set `window` (k)",
            )
        else:
            require(
                self.lookahead in (0, 1) and not isinstance(self.lookahead, bool),
                "lookahead",
                f"must be 0 (gradient at the current pose) or 1 (at the next planned state) for {self.kind}, "
                f"got {self.lookahead!r}",
            )
        _require_number(self.alpha, "alpha", lower=0.0, lower_open=True)
        _require_number(self.gain, "gain", lower=0.0, lower_open=True)
        _require_number(self.theta_scale, "theta_scale", lower=0.0, lower_open=True)
        _require_number(self.damping, "damping", lower=0.0)
        require(self.damping < 1.0, "damping", f"must be below 1 (1 would never follow the gradient), got {self.damping!r}")
        require(
            isinstance(self.window, int) and not isinstance(self.window, bool) and self.window >= 1,
            "window",
            f"must be an integer >= 1, got {self.window!r}",
        )
        _require_number(self.smoothness, "smoothness", lower=0.0)
        for name, lowest in (("horizon", 1), ("detect_persist", 1), ("max_replans", 0)):
            value = getattr(self, name)
            require(
                isinstance(value, int) and not isinstance(value, bool) and value >= lowest,
                name,
                f"must be an integer >= {lowest}, got {value!r}",
            )
        _require_number(self.detect_factor, "detect_factor", lower=0.0, lower_open=True)
        _require_number(self.detect_margin_mm2, "detect_margin_mm2", lower=0.0)
        if self.metric_weights is not None:
            weights = tuple(self.metric_weights)
            require(len(weights) >= 2, "metric_weights", f"needs at least 2 weights, got {len(weights)}")
            for i, w in enumerate(weights):
                _require_number(w, f"metric_weights[{i}]", lower=0.0, lower_open=True)

    def metric(self, dim: int = 3) -> np.ndarray:
        """Diagonal metric weights for a ``dim``-dimensional configuration space.

        Parameters
        ----------
        dim : int
            Number of coordinates of a path state.

        Returns
        -------
        numpy.ndarray
            ``(dim,)`` read-only weights: ``metric_weights`` if set, else ``[1, 1]`` for
            ``(x, y)``, ``[1, 1, L]`` for ``(x, y, theta)`` and ``[1, 1, 1, L, L, L]`` for
            ``(x, y, z, roll, pitch, yaw)``, with ``L = theta_scale``.

        Raises
        ------
        grc.core.settings.FieldError
            ``metric_weights`` has the wrong length, or ``dim`` has no default.

        Examples
        --------
        >>> ControllerSpec("c", lookahead=0, theta_scale=0.1).metric(3)
        array([1. , 1. , 0.1])
        """
        if self.metric_weights is not None:
            require(
                len(self.metric_weights) == dim,
                "metric_weights",
                f"has {len(self.metric_weights)} weights but the path has {dim} coordinates",
            )
            weights = np.array(self.metric_weights, dtype=float)
        elif dim == 2:
            weights = np.ones(2)
        elif dim == 3:
            weights = np.array([1.0, 1.0, self.theta_scale])
        elif dim == 6:
            weights = np.array([1.0, 1.0, 1.0] + [self.theta_scale] * 3)
        else:
            raise FieldError("metric_weights", f"required for a {dim}-dimensional path (defaults exist for 2, 3 and 6)")
        weights.setflags(write=False)
        return weights

    def to_meta(self, dim: int = 3) -> dict:
        """Plain-data settings for ``/grc/meta``: every field plus the ``metric`` used.

        Parameters
        ----------
        dim : int
            Number of coordinates of the executed path.

        Returns
        -------
        dict
            ``name``, ``kind``, ``lookahead`` (``window`` for ``grc_window``), ``alpha``,
            ..., and ``metric`` (a list).
        """
        meta = to_mapping(self)
        meta["metric"] = self.metric(dim).tolist()
        if self.kind == "grc_window":
            meta["lookahead"] = self.window  # truthful: its farthest gradient is k states ahead
        return meta


def _require_number(value, field_name: str, lower: float, lower_open: bool = False) -> None:
    # Values built in code skip from_mapping's type check, so check finiteness here too.
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    require(ok, field_name, f"must be a finite number, got {value!r}")
    if lower_open:
        require(value > lower, field_name, f"must be > {lower:g}, got {value!r}")
    else:
        require(value >= lower, field_name, f"must be >= {lower:g}, got {value!r}")


# ------------------------------------------------------------------------ value types


def _frozen(a) -> np.ndarray:
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class ControllerState:
    """What a controller carries from one step to the next, passed in and out explicitly.

    Attributes
    ----------
    correction : numpy.ndarray
        ``(d,)`` the correction applied at the previous step, ``Q*_{n-1} - Q_{n-1}``, in
        the path's units (metres, radians); zeros before the first step. The damped and
        window variants use it; open loop and plain GRC only pass it on.
    """

    correction: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "correction", _frozen(self.correction))


@dataclass(frozen=True, eq=False)
class Step:
    """The outcome of one controller step ``n``: what to command, and what to log.

    Attributes
    ----------
    n : int
        Index of the planned state this step corrects, ``1..N``.
    planned : numpy.ndarray
        ``(d,)`` the planned state ``Q_n`` (metres, radians).
    target : numpy.ndarray
        ``(d,)`` the commanded state ``Q*_n`` (metres, radians).
    gradient : numpy.ndarray
        The gradient as used, after sanitising (see :func:`sanitize_gradient`): ``(d,)``,
        or ``(j, d)`` for ``grc_window``. Push towards lower cost, path units.
    gradient_at : numpy.ndarray
        Pose(s) the gradient was taken at, as passed in; same shape as ``gradient``.
    correction : float
        Metric norm of ``Q*_n - Q_n`` (metres, for the planar metric).
    requested : float
        Metric norm of the correction before bounds 1 and 2; saturates at the largest
        float instead of overflowing.
    limit : float
        Bound 1's limit ``alpha |Q_n - Q_{n-1}|`` (metric norm).
    bounded : bool
        Bound 1 scaled the correction down.
    back_projected : bool
        Bound 2 moved the target back onto ``H_n`` intersected with the next hyperplane.
    next_state : int or None
        Index of the state whose hyperplane bound 2 checked: ``n + 1``, or the next
        state that differs from ``Q_n`` when states repeat; ``None`` at the end.
    degenerate : bool
        ``Q_n == Q_{n-1}``: no correction hyperplane, so no correction (target ``Q_n``).
    gradient_valid : bool
        False when (a row of) the gradient was not finite and was zeroed.
    """

    n: int
    planned: np.ndarray
    target: np.ndarray
    gradient: np.ndarray
    gradient_at: np.ndarray
    correction: float
    requested: float
    limit: float
    bounded: bool
    back_projected: bool
    next_state: int | None
    degenerate: bool
    gradient_valid: bool

    def __post_init__(self) -> None:
        for name in ("planned", "target", "gradient", "gradient_at"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))


# ----------------------------------------------------------------- metric primitives


def _robust_norm(v: np.ndarray) -> float:
    # Scale by the largest magnitude first so neither 1e300 nor 1e-300 over/underflows.
    peak = float(np.max(np.abs(v))) if v.size else 0.0
    if peak == 0.0 or not math.isfinite(peak):
        return peak
    return peak * float(np.sqrt(np.sum((v / peak) ** 2)))


def metric_dot(a, b, metric) -> float:
    """Metric inner product ``<a, b> = sum(m_i**2 a_i b_i)``.

    Parameters
    ----------
    a, b : array_like
        ``(d,)`` vectors in the path's units.
    metric : array_like
        ``(d,)`` positive weights.

    Returns
    -------
    float

    Examples
    --------
    >>> metric_dot([1.0, 0.0, 2.0], [3.0, 5.0, 1.0], [1.0, 1.0, 0.5])
    3.5
    """
    m = np.asarray(metric, dtype=float)
    return float(np.dot(m * np.asarray(a, dtype=float), m * np.asarray(b, dtype=float)))


def metric_norm(v, metric) -> float:
    """Metric norm ``|v| = sqrt(<v, v>)``, computed without overflow or underflow.

    Parameters
    ----------
    v : array_like
        ``(d,)`` vector in the path's units.
    metric : array_like
        ``(d,)`` positive weights.

    Returns
    -------
    float
        ``inf`` or ``nan`` only if ``v`` holds them.

    Examples
    --------
    >>> metric_norm([3.0, 0.0, 8.0], [1.0, 1.0, 0.5])
    5.0
    >>> metric_norm([3e300, 4e300], [1.0, 1.0])
    5e+300
    """
    return _robust_norm(np.asarray(metric, dtype=float) * np.asarray(v, dtype=float))


def reject(g, d, metric) -> np.ndarray:
    """Rejection of ``g`` from ``d`` in the metric: ``g - (<g, d> / <d, d>) d``.

    The result is metric-orthogonal to ``d`` (it lies in the direction space of the
    correction hyperplane), linear in ``g``, and unchanged when ``d`` is scaled by any
    nonzero factor, including ``-1``. A rejection shorter than ``1e-12 |g|`` is
    rounding noise and returned as zero: ``g`` then counts as parallel to ``d``.

    Parameters
    ----------
    g : array_like
        ``(d,)`` vector to reject (a gradient, or a previous correction).
    d : array_like
        ``(d,)`` nonzero segment ``Q_n - Q_{n-1}``.
    metric : array_like
        ``(d,)`` positive weights.

    Returns
    -------
    numpy.ndarray
        ``(d,)`` the rejection, in the units of ``g``.

    Raises
    ------
    ValueError
        ``d`` is zero (no hyperplane) or not finite.

    Examples
    --------
    >>> reject([1.0, 1.0], [2.0, 0.0], [1.0, 1.0])
    array([0., 1.])
    >>> reject([1.0, 1.0], [-2.0, 0.0], [1.0, 1.0])
    array([0., 1.])
    """
    m = np.asarray(metric, dtype=float)
    g = np.asarray(g, dtype=float)
    d = np.asarray(d, dtype=float)
    unit = _unit_scaled(m * d)
    if unit is None:
        raise ValueError("cannot reject from a zero or non-finite segment: the correction hyperplane is undefined")
    peak = float(np.max(np.abs(g))) if g.size else 0.0
    if peak == 0.0:
        return np.zeros_like(g)
    # Work on g / peak so the metric products cannot overflow; rejection is linear.
    gs = m * (g / peak)
    rs = gs - np.dot(gs, unit) * unit
    if _robust_norm(rs) <= _PARALLEL_RTOL * _robust_norm(gs):
        # What is left of a gradient (nearly) parallel to d is rounding noise of |g|'s
        # size: bound 1 would blow a huge gradient's noise up to a full-size correction
        # in a meaningless direction, so call it parallel.
        return np.zeros_like(g)
    # Orthogonalise twice: the first pass leaves an error along d of order eps |g|,
    # the second brings it down to eps |r|, so scaling r up keeps it on H_n.
    rs = rs - np.dot(rs, unit) * unit
    return peak * (rs / m)


def _unit_scaled(vs: np.ndarray) -> np.ndarray | None:
    """Unit vector along a scaled (Euclidean) vector, or None if it is zero/non-finite."""
    norm = _robust_norm(vs)
    if norm == 0.0 or not math.isfinite(norm):
        return None
    peak = float(np.max(np.abs(vs)))
    # Divide in two stages: vs / norm could underflow for tiny vs.
    return (vs / peak) / (norm / peak)


def sanitize_gradient(gradient) -> tuple[np.ndarray, bool]:
    """Zero a gradient that is not finite, so NaN or inf never reach a target.

    Policy: a ``(d,)`` gradient with any NaN or infinite component is replaced by zeros
    as a whole (its direction is unknown: keeping the finite components would push in a
    direction the sensor never reported), so that step falls back to the planned state.
    For a ``(k, d)`` window each row is judged on its own. Huge finite gradients are
    kept: bound 1 limits what they can do.

    Parameters
    ----------
    gradient : array_like
        ``(d,)`` or ``(k, d)``.

    Returns
    -------
    gradient : numpy.ndarray
        The gradient to use, same shape, all finite.
    valid : bool
        False if anything was zeroed.

    Examples
    --------
    >>> sanitize_gradient([1.0, float("nan"), 2.0])
    (array([0., 0., 0.]), False)
    """
    g = np.array(gradient, dtype=float)
    bad = ~np.all(np.isfinite(g), axis=-1)
    if not np.any(bad):
        return g, True
    g[bad] = 0.0
    return g, False


# --------------------------------------------------------------------------- bounds


def bound_correction(correction, limit: float, metric, *, scale: float = 1.0) -> tuple[np.ndarray, float, bool]:
    """Bound 1: scale ``scale * correction`` down to metric norm ``limit`` if it is longer.

    Parameters
    ----------
    correction : array_like
        ``(d,)`` finite correction direction, path units.
    limit : float
        Largest allowed metric norm, ``alpha |Q_n - Q_{n-1}|``, >= 0.
    metric : array_like
        ``(d,)`` positive weights.
    scale : float
        Factor applied to ``correction`` (>= 0, may be ``inf``): lets a caller pass a
        requested correction too large to hold as a finite vector.

    Returns
    -------
    correction : numpy.ndarray
        ``(d,)`` the bounded correction, never longer than ``limit``.
    requested : float
        Metric norm of ``scale * correction`` before bounding, saturated at the largest
        float.
    bounded : bool
        Whether the correction was scaled down.

    Examples
    --------
    >>> c, requested, bounded = bound_correction([3.0, 4.0], 1.0, [1.0, 1.0])
    >>> c, requested, bounded
    (array([0.6, 0.8]), 5.0, True)
    """
    v = np.asarray(correction, dtype=float)
    norm = metric_norm(v, metric)
    if norm == 0.0 or scale == 0.0:
        return np.zeros_like(v), 0.0, False
    with np.errstate(over="ignore"):
        requested = scale * norm
    if requested <= limit:
        return scale * v, float(requested), False
    return v * (limit / norm), min(float(requested), _FLOAT_MAX), True


def back_project(planned, correction, next_state, metric) -> tuple[np.ndarray, bool]:
    """Bound 2: keep ``Q*_n = Q_n + c`` from passing the next correction hyperplane.

    The next hyperplane ``H_{n+1}`` passes through ``Q_{n+1}`` with normal
    ``e = Q_{n+1} - Q_n``, the direction of travel. ``Q_n`` lies before it
    (``<Q_n - Q_{n+1}, e> = -|e|^2 < 0``); a target *beyond* it
    (``<Q*_n - Q_{n+1}, e> > 0``, i.e. ``<c, e> > |e|^2``) would make the robot reverse
    to reach ``Q*_{n+1}`` on ``H_{n+1}``. Such a target is moved back along ``c`` to
    ``Q_n + t c`` with ``t = |e|^2 / <c, e>`` in ``(0, 1)``, which lies on ``H_{n+1}``
    and, because ``c`` lies in ``H_n``'s direction space, on ``H_n ∩ H_{n+1}``. A
    correction parallel to ``H_{n+1}`` (``<c, e> = 0``) or pointing back from it never
    crosses, whatever its length.

    Parameters
    ----------
    planned : array_like
        ``(d,)`` the planned state ``Q_n``.
    correction : array_like
        ``(d,)`` the correction ``c`` (after bound 1), path units.
    next_state : array_like
        ``(d,)`` the next distinct planned state ``Q_{n+1}``; must differ from ``Q_n``.
    metric : array_like
        ``(d,)`` positive weights.

    Returns
    -------
    correction : numpy.ndarray
        ``(d,)`` the correction, shortened if it crossed.
    back_projected : bool
        Whether it was shortened.

    Examples
    --------
    A right-angle turn: going +x to Q_n = (1, 0), then +y. A correction of 0.8 in +y
    passes the next hyperplane y = 0.5, and comes back onto it:

    >>> back_project([1.0, 0.0], [0.0, 0.8], [1.0, 0.5], [1.0, 1.0])
    (array([0. , 0.5]), True)
    """
    m = np.asarray(metric, dtype=float)
    c = np.asarray(correction, dtype=float)
    es = m * (np.asarray(next_state, dtype=float) - np.asarray(planned, dtype=float))
    peak = float(np.max(np.abs(es)))
    if peak == 0.0:
        raise ValueError("next_state equals planned: there is no next hyperplane")
    # Compare <c, e> with |e|^2 as <c, e/peak> against peak |e/peak|^2, so that short
    # segments (1e-200 m) neither underflow to 0 nor overflow when long.
    unit = es / peak
    crossing = float(np.dot(m * c, unit))
    reach = peak * float(np.dot(unit, unit))
    if crossing <= reach:
        return c.copy(), False
    return c * (reach / crossing), True


# ------------------------------------------------------------------------ the seam


def initial_state(spec: ControllerSpec, dim: int) -> ControllerState:
    """The state before step 1: no previous correction.

    Parameters
    ----------
    spec : ControllerSpec
        The controller (checked to have a metric for ``dim``).
    dim : int
        Number of coordinates of a path state.

    Returns
    -------
    ControllerState
    """
    spec.metric(dim)
    return ControllerState(correction=np.zeros(dim))


def gradient_query(spec: ControllerSpec, path, n: int, current_pose) -> np.ndarray:
    """Where to take the gradient for step ``n``. The controller never computes one.

    Parameters
    ----------
    spec : ControllerSpec
        The controller.
    path : array_like
        ``(N+1, d)`` planned states.
    n : int
        The step about to be made, ``1..N``.
    current_pose : array_like
        ``(d,)`` the measured pose, i.e. where the executed ``Q*_{n-1}`` put the robot.

    Returns
    -------
    numpy.ndarray
        ``(d,)``: the current pose for lookahead 0 (and for open loop, whose gradient
        is only logged, to show what the robot met), ``Q_n`` for lookahead 1; for
        ``grc_window`` ``(j, d)``: ``Q_n..Q_{n+j-1}``, ``j = min(k, N - n + 1)``.
    """
    path = _as_path(path)
    _check_index(path, n)
    pose = np.array(current_pose, dtype=float)
    if pose.shape != (path.shape[1],):
        raise ValueError(f"current_pose has shape {pose.shape}, expected ({path.shape[1]},)")
    if spec.kind == "grc_window":
        return path[n : n + spec.window].copy()
    if spec.lookahead == 1:
        return path[n].copy()
    return pose


def step(
    spec: ControllerSpec,
    path,
    n: int,
    gradient,
    gradient_at,
    state: ControllerState,
) -> tuple[Step, ControllerState]:
    """One controller step: the target ``Q*_n`` for planned state ``Q_n``.

    With ``g`` the sanitised gradient, ``d = Q_n - Q_{n-1}`` and ``rej`` the metric
    rejection (:func:`reject`), the requested correction is, by kind:

    - ``open_loop``: ``0`` (target ``Q_n``).
    - ``grc`` and ``grc_replan``: ``c = gain * rej(g, d)`` (``grc_replan`` changes the
      path it is given, see :func:`splice_plan`; its step is plain GRC's).
    - ``grc_damped``: an exponential moving average of the corrections,
      ``c = (1 - beta) * gain * rej(g, d) + beta * rej(c_prev, d)``, ``beta = damping``,
      ``c_prev`` the correction applied at the previous step (``state``). Rejecting
      ``c_prev`` from ``d`` keeps the target on ``H_n``. Using the *applied* (bounded)
      correction means the memory never winds up beyond what the robot did.
    - ``grc_window``: gradients ``g_0..g_{j-1}`` at ``Q_n..Q_{n+j-1}``, targets
      ``t_i = gain * rej(g_i, d_{n+i})``; corrections ``c_i`` each restricted to its
      hyperplane's direction space (``c_i = 0`` where a segment has zero length)
      minimise ``sum_i |c_i - t_i|^2 + lambda sum_i |c_i - c_{i-1}|^2`` with
      ``c_{-1} = c_prev``, ``lambda = smoothness``; solved as a linear least-squares
      problem over orthonormal bases of the hyperplanes. Only ``c_0`` is applied.

    Then bound 1 (:func:`bound_correction`, limit ``alpha |d|``) and bound 2
    (:func:`back_project`, against the next state that differs from ``Q_n``; none at
    ``n = N``). A zero-length segment gives no correction.

    Parameters
    ----------
    spec : ControllerSpec
        The controller.
    path : array_like
        ``(N+1, d)`` planned states, finite and continuous.
    n : int
        The planned state to correct, ``1..N``.
    gradient : array_like
        ``(d,)``, or ``(j, d)`` with ``1 <= j <= min(k, N - n + 1)`` for ``grc_window``:
        the push(es) measured at ``gradient_at``; see :func:`sanitize_gradient`.
    gradient_at : array_like
        Where the gradient was taken (from :func:`gradient_query`); same shape. Logged.
    state : ControllerState
        From :func:`initial_state` or the previous step.

    Returns
    -------
    step : Step
        Target and log record.
    state : ControllerState
        The state for step ``n + 1``.

    Raises
    ------
    ValueError
        Wrong shapes, ``n`` out of range, or non-finite path states.
    """
    path = _as_path(path)
    _check_index(path, n)
    dim = path.shape[1]
    metric = spec.metric(dim)
    g = np.asarray(gradient, dtype=float)
    at = np.asarray(gradient_at, dtype=float)
    if spec.kind == "grc_window":
        most = min(spec.window, path.shape[0] - n)
        if g.ndim != 2 or g.shape[1] != dim or not 1 <= g.shape[0] <= most:
            raise ValueError(f"grc_window gradient must have shape (j, {dim}) with 1 <= j <= {most}, got {g.shape}")
    elif g.shape != (dim,):
        raise ValueError(f"gradient has shape {g.shape}, expected ({dim},)")
    if at.shape != g.shape:
        raise ValueError(f"gradient_at has shape {at.shape}, expected {g.shape} like the gradient")
    previous = np.asarray(state.correction, dtype=float)
    if previous.shape != (dim,) or not np.all(np.isfinite(previous)):
        raise ValueError(f"state.correction must be finite with shape ({dim},), got {previous!r}")

    g, valid = sanitize_gradient(g)
    planned = path[n]
    segment = planned - path[n - 1]
    if not np.all(np.isfinite(segment)):
        raise ValueError(f"path states {n - 1} and {n} are not finite")
    limit = spec.alpha * metric_norm(segment, metric)
    degenerate = limit == 0.0
    nxt = _next_distinct(path, n)

    correction = np.zeros(dim)
    requested, bounded, back_projected = 0.0, False, False
    if spec.kind != "open_loop" and not degenerate:
        direction, scale = _requested(spec, path, n, g, previous, metric)
        correction, requested, bounded = bound_correction(direction, limit, metric, scale=scale)
        if nxt is not None:
            correction, back_projected = back_project(planned, correction, path[nxt], metric)

    result = Step(
        n=n,
        planned=planned,
        target=planned + correction,
        gradient=g,
        gradient_at=at,
        correction=metric_norm(correction, metric),
        requested=requested,
        limit=float(limit),
        bounded=bool(bounded),
        back_projected=bool(back_projected),
        next_state=nxt,
        degenerate=bool(degenerate),
        gradient_valid=valid,
    )
    return result, ControllerState(correction=correction)


def _requested(spec: ControllerSpec, path, n, g, previous, metric) -> tuple[np.ndarray, float]:
    """The unbounded correction as ``(v, scale)`` with correction ``= scale * v``.

    Every variant is ``K * a + b`` with ``K = gain * peak|g|``, ``a`` the part linear in
    the normalised gradient and ``b`` the part from the previous correction. Keeping
    ``K`` apart lets a 1e300 gradient with a large gain be bounded instead of
    overflowing to inf (and then NaN).
    """
    peak = float(np.max(np.abs(g)))
    unit_g = g / peak if peak > 0.0 else g
    segment = path[n] - path[n - 1]
    if spec.kind in ("grc", "grc_replan"):  # re-planning changes the path, not the step
        a, b = reject(unit_g, segment, metric), np.zeros_like(segment)
    elif spec.kind == "grc_damped":
        beta = spec.damping
        a = (1.0 - beta) * reject(unit_g, segment, metric)
        b = beta * reject(previous, segment, metric)
    elif spec.kind == "grc_window":
        a, b = _window_first(path, n, unit_g, previous, metric, spec.smoothness)
    else:  # pragma: no cover - kinds are validated in ControllerSpec
        raise ValueError(f"unknown controller kind {spec.kind!r}")
    with np.errstate(over="ignore"):
        k = spec.gain * peak  # may be inf: bound_correction copes with an infinite scale
    if k <= 1.0:
        return k * a + b, 1.0
    return a + b / k, k


def _window_first(path, n, unit_g, previous, metric, smoothness) -> tuple[np.ndarray, np.ndarray]:
    """First correction of the window problem, split as (gradient part, previous part).

    In scaled coordinates (``s = m * x``, where the metric is Euclidean) write
    ``c_i = B_i z_i`` with ``B_i`` an orthonormal basis of ``d_{n+i}``'s orthogonal
    complement (empty for a zero segment, forcing ``c_i = 0``). The objective is a
    linear least-squares problem in the stacked ``z``; the fit rows alone give full
    column rank, so the solution is unique. Two right-hand sides give the parts linear
    in the targets and in ``c_prev`` separately.
    """
    j, dim = unit_g.shape
    bases, targets = [], []
    for i in range(j):
        seg = path[n + i] - path[n + i - 1]
        unit = _unit_scaled(metric * seg)
        if unit is None:
            bases.append(np.zeros((dim, 0)))
            targets.append(np.zeros(dim))
            continue
        # Rows 1.. of V^T from the SVD of the 1 x d matrix u^T span u's complement.
        bases.append(np.linalg.svd(unit[None, :])[2][1:].T)
        targets.append(metric * reject(unit_g[i], seg, metric))
    offsets = np.cumsum([0] + [b.shape[1] for b in bases])
    root = math.sqrt(smoothness)
    blocks = 2 * j if smoothness > 0.0 else j
    lhs = np.zeros((blocks * dim, offsets[-1]))
    rhs = np.zeros((blocks * dim, 2))
    for i, basis in enumerate(bases):
        cols = slice(offsets[i], offsets[i + 1])
        lhs[i * dim : (i + 1) * dim, cols] = basis
        rhs[i * dim : (i + 1) * dim, 0] = targets[i]
        if smoothness > 0.0:
            rows = slice((j + i) * dim, (j + i + 1) * dim)
            lhs[rows, cols] = root * basis
            if i == 0:
                rhs[rows, 1] = root * metric * previous
            else:
                lhs[rows, offsets[i - 1] : offsets[i]] = -root * bases[i - 1]
    z = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    first = bases[0] @ z[offsets[0] : offsets[1]]
    return first[:, 0] / metric, first[:, 1] / metric


def _as_path(path) -> np.ndarray:
    p = np.asarray(path, dtype=float)
    if p.ndim != 2 or p.shape[0] < 2 or p.shape[1] < 2:
        raise ValueError(f"path must have shape (N+1, d) with N >= 1 and d >= 2, got {p.shape}")
    return p


def _check_index(path: np.ndarray, n: int) -> None:
    last = path.shape[0] - 1
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= last:
        raise ValueError(f"step index n must be an integer in 1..{last}, got {n!r}")


def _next_distinct(path: np.ndarray, n: int) -> int | None:
    # Repeated states have no hyperplane of their own; bound 2 then guards against the
    # next state that differs, as if the repeats were removed from the path. Usually
    # this loop runs once.
    for m in range(n + 1, path.shape[0]):
        if np.any(path[m] != path[n]):
            if not np.all(np.isfinite(path[m])):
                raise ValueError(f"path state {m} is not finite")
            return m
    return None


# ----------------------------------------------------------------- path preparation


def unwrap_path(path, angular=(2,)) -> np.ndarray:
    """Make angular coordinates continuous along the path (the controller works in R^d).

    Parameters
    ----------
    path : array_like
        ``(N+1, d)`` states.
    angular : sequence of int
        Columns holding angles in radians; ``(2,)`` for ``(x, y, theta)``.

    Returns
    -------
    numpy.ndarray
        A copy whose angular columns change by less than pi between states.

    Examples
    --------
    >>> unwrap_path([[0.0, 0.0, 3.1], [0.1, 0.0, -3.1]])[:, 2].round(4)
    array([3.1   , 3.1832])
    """
    p = np.array(path, dtype=float)
    for col in angular:
        p[:, col] = np.unwrap(p[:, col])
    return p


# ------------------------------------------------------------- early detection


def flag_unexpected_cost(measured, planned, *, factor: float = 2.0, margin: float = 0.0, persist: int = 1) -> np.ndarray:
    """Flag states where execution meets far more cost than the plan predicted.

    Rule: state ``n`` *exceeds* when ``measured[n] > factor * planned[n] + margin``
    (``margin``, in mm², absorbs the noise floor of the area measurement where the plan
    expects no contact); it is *flagged* when it and the ``persist - 1`` states before
    it all exceed. The rule is causal (a flag at ``n`` needs nothing after ``n``), so an
    executor can raise it online, as the basis for re-planning. A measurement that is
    not finite counts as exceeding: an unknown cost is not vouched for.

    Parameters
    ----------
    measured : array_like
        ``(N+1,)`` incremental cost as executed, per state (mm²).
    planned : array_like
        ``(N+1,)`` incremental cost the planner predicted, per state (mm²).
    factor : float
        How many times the planned cost is still expected, > 0.
    margin : float
        Additive tolerance, mm², >= 0.
    persist : int
        Consecutive exceeding states needed to flag, >= 1.

    Returns
    -------
    numpy.ndarray
        ``(N+1,)`` booleans.

    Examples
    --------
    >>> flag_unexpected_cost([0, 5, 30, 40, 2], [0, 4, 5, 5, 1], factor=2, margin=1)
    array([False, False,  True,  True, False])
    >>> flag_unexpected_cost([0, 5, 30, 40, 2], [0, 4, 5, 5, 1], factor=2, margin=1, persist=2)
    array([False, False, False,  True, False])
    """
    measured = np.asarray(measured, dtype=float)
    planned = np.asarray(planned, dtype=float)
    if measured.shape != planned.shape or measured.ndim != 1:
        raise ValueError(f"measured {measured.shape} and planned {planned.shape} must be equal 1-d shapes")
    if not (factor > 0 and margin >= 0 and persist >= 1):
        raise ValueError("need factor > 0, margin >= 0 and persist >= 1")
    with np.errstate(invalid="ignore"):
        exceeds = ~(measured <= factor * planned + margin)
    return _persisting(exceeds, int(persist))


def flag_steep_gradient(gradients, metric, limit: float, *, persist: int = 1) -> np.ndarray:
    """Flag states whose gradient (push) is stronger than ``limit`` in the metric.

    With a lookahead window the gradients at ``Q_n..Q_{n+k-1}`` are known before the
    robot gets there, so a run of strong pushes ahead is an early warning of an
    unexpected high-cost region. Same persistence rule as
    :func:`flag_unexpected_cost`; a non-finite gradient counts as steep.

    Parameters
    ----------
    gradients : array_like
        ``(k, d)`` gradients, path units.
    metric : array_like
        ``(d,)`` positive weights.
    limit : float
        Largest unflagged metric norm, >= 0.
    persist : int
        Consecutive steep states needed to flag, >= 1.

    Returns
    -------
    numpy.ndarray
        ``(k,)`` booleans.
    """
    g = np.asarray(gradients, dtype=float)
    if g.ndim != 2:
        raise ValueError(f"gradients must have shape (k, d), got {g.shape}")
    norms = np.array([metric_norm(row, metric) for row in g])
    with np.errstate(invalid="ignore"):
        steep = ~(norms <= limit)
    return _persisting(steep, int(persist))


def _persisting(exceeds: np.ndarray, persist: int) -> np.ndarray:
    # Run length of consecutive True values ending at each index.
    flagged = exceeds.copy()
    for lag in range(1, persist):
        flagged[lag:] &= exceeds[:-lag]
        flagged[:lag] = False
    return flagged
