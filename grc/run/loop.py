"""One execution: the sense -> correct -> move -> measure loop, logged as it goes.

The loop sees only what a real robot would: camera frames and the measured pose. At
state n it segments the newest frame, asks the controller where to take the gradient
(the current pose for zero-step lookahead, the planned ``Q_n`` for one-step), computes
the configuration-space gradient there from the frame's foam mask, lets the controller
correct ``Q_n`` into ``Q*_n``, moves, and measures the incremental cost on the frame
taken after the move (reference visible foam area minus visible area, mm^2). That frame
is the next state's sensing frame.

``grc_replan`` (``_Replanning``) adds, after each measured state, early detection on
that frame (``grc.core.replan.detect``: the camera's predicted cost of the next
``horizon`` planned states against the plan's, or the measured costs against it); on a
detection it builds the camera's world (``grc.core.cost.observed_grids``), re-plans
from the reached pose to the goal (``grc.plan.replan``), splices the new plan into the
path (``grc.core.replan.splice``) and logs a ``/grc/replan`` message; GRC then follows
the spliced path. Its time counts as ``control``.

Derived measures, all from the camera and the measured pose:

- ``lateral`` (m): signed offset of the reached position from the planned one,
  perpendicular to the planned direction of travel (positive to the left);
  ``commanded_lateral`` the same for the commanded target ``Q*_n``.
- ``penetration`` (m): deepest point of the footprint at the reached pose inside the
  *undeformed* foam (the reference frame's mask): how far the robot pushed in.
- ``oscillation`` (m): total variation of ``lateral`` over the execution,
  sum of ``|lateral_n - lateral_{n-1}|``.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from grc import __version__
from grc.core import control
from grc.core import perception
from grc.core import replan as replan_core
from grc.run import stop
from grc.backends import Backend
from grc.core.frame import Frame
from grc.core.errors import BackendError, GrcError
from grc.core.geometry import transform_points, wrap_angle
from grc.core.recent import Recent
from grc.logs import records
from grc.plan import Plan
from grc.scenario import Scenario

TIMERS = ("physics", "camera", "perception", "control", "logging")


@dataclass
class Timings:
    """Wall seconds spent per part of the loop."""

    seconds: dict[str, float] = field(default_factory=lambda: dict.fromkeys(TIMERS, 0.0))

    def add(self, part: str, since: float) -> float:
        now = time.perf_counter()
        self.seconds[part] += now - since
        return now


def path_normals(path: np.ndarray) -> np.ndarray:
    """Unit left normals ``(N + 1, 2)`` of the planned direction of travel at each state.

    The direction is the central difference of the planned positions (one-sided at the
    ends); a state where the path only turns on the spot has a zero normal.

    >>> path_normals(np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.]]))[1].tolist()
    [-0.0, 1.0]
    """
    xy = path[:, :2]
    tangent = np.gradient(xy, axis=0) if len(xy) > 1 else np.zeros_like(xy)
    norm = np.linalg.norm(tangent, axis=1, keepdims=True)
    unit = np.divide(tangent, norm, out=np.zeros_like(tangent), where=norm > 0)
    return np.c_[-unit[:, 1], unit[:, 0]]


def total_variation(values: np.ndarray) -> float:
    """Sum of absolute consecutive differences.

    >>> total_variation(np.array([0.0, 1.0, -1.0, -1.0]))
    3.0
    """
    return float(np.abs(np.diff(values)).sum()) if len(values) > 1 else 0.0


def execute(scenario: Scenario, plan: Plan, spec: control.ControllerSpec, backend: Backend, seed: int, *,
            writer=None, run: int = 0, camera_every: int = 10, timeout: float | None = None) -> dict[str, Any]:
    """Execute ``plan`` with controller ``spec`` on ``backend``; return the summary.

    Every state is written to ``writer`` (a ``grc.logs.RunWriter``) as it happens. A
    failure (backend error, non-finite measurement) ends the execution with status
    ``aborted`` and its reason; it never raises for those. ``timeout`` (wall seconds)
    aborts an execution that runs too long, e.g. a robot that stalls between moves.
    """
    wall0 = time.perf_counter()
    timings = Timings()
    path = control.unwrap_path(plan.states)
    n_states = len(path) - 1
    metric = spec.metric(3)
    settings = scenario.perception
    footprint = scenario.robot.footprint
    samples = perception.footprint_samples(footprint, settings)
    normals = path_normals(path)
    # A real robot may refuse to go on past a cost spike (grc.backends.pr2.backend: max_cost_mm2).
    check_cost = getattr(backend, "check_cost", None)
    steps = 0
    cumulative = 0.0
    peak = 0.0
    laterals: list[float] = []
    status, reason = "complete", ""
    try:
        t = time.perf_counter()
        frame = backend.reset(seed)
        references = [frame] + [backend.capture() for _ in range(scenario.camera.noise_floor_frames - 1)]
        t = timings.add("camera", t)
        model, undeformed = CALIBRATIONS.calibrate(references, backend.calibration, scenario)
        t = timings.add("perception", t)
        if writer is not None:
            _log_start(writer, scenario, plan, frame, backend)
            t = timings.add("logging", t)
        state = control.initial_state(spec, 3)
        current = np.asarray(frame.pose, dtype=float)
        laterals.append(float((current[:2] - path[0, :2]) @ normals[0]))
        view = perception.observe(frame, model)
        t = timings.add("perception", t)
        replanning = _Replanning.start(scenario, spec) if spec.kind == "grc_replan" else None
        n = 0
        while n < n_states:
            n += 1
            stop.check()  # Ctrl-C stops here, between states, never inside the physics
            if timeout is not None and time.perf_counter() - wall0 > timeout:
                raise BackendError(f"timeout: {timeout:g} s passed before state {n} of {n_states}")
            query = control.gradient_query(spec, path, n, current)
            gradient = _gradients(view, samples, query, settings, metric)
            t = timings.add("perception", t)
            step, state = control.step(spec, path, n, gradient, query, state)
            t = timings.add("control", t)
            reached = np.asarray(backend.move_to(step.target), dtype=float)
            t = timings.add("physics", t)
            frame = backend.capture()
            t = timings.add("camera", t)
            view = perception.observe(frame, model, _observe_box(spec, path, n, reached, footprint, backend, settings))
            cost = float(view.cost_mm2)
            if not np.isfinite(cost) or not np.all(np.isfinite(reached)):
                raise BackendError(f"non-finite measurement at state {n}: cost {cost}, pose {reached.tolist()}")
            depth = _penetration(undeformed, footprint, reached)
            t = timings.add("perception", t)
            current = reached
            steps = n
            cumulative += cost
            peak = max(peak, depth)
            lateral = float((reached[:2] - path[n, :2]) @ normals[n])
            commanded = float((step.target[:2] - path[n, :2]) @ normals[n])
            laterals.append(lateral)
            if writer is not None:
                record = _step_record(n, path, plan, step, reached, view, frame.t, cumulative=cumulative,
                                      lateral=lateral, commanded=commanded, penetration=depth)
                _log_step(writer, record, frame, camera_every, footprint)
                t = timings.add("logging", t)
            if check_cost is not None:
                check_cost(cost)  # after logging: the state that spiked is in the log
            if replanning is not None and n < n_states:
                replanned = replanning.after_step(n, cost, view, reached, path, plan, backend.calibration, writer)
                t = timings.add("control", t)
                if replanned is not None:
                    path, plan = replanned
                    n_states, normals = len(path) - 1, path_normals(path)
    except GrcError as e:
        status, reason = "aborted", str(e)
    except (ValueError, FloatingPointError, ArithmeticError) as e:
        status, reason = "aborted", f"{type(e).__name__}: {e}"
    summary = _summary(status, reason, n_states, seed, run, total_cost=cumulative, steps=steps,
                       wall_s=time.perf_counter() - wall0, peak_penetration=peak,
                       oscillation=total_variation(np.asarray(laterals)), timing=dict(timings.seconds))
    if writer is not None:
        writer.summary(summary)
    return summary.message()


class CalibrationCache:
    """Perception models, and the undeformed foam's SDF, by the digest of what they are
    made from (``perception.calibration_key``): the newest ``size`` of them.

    With common random numbers, run ``r`` of every controller calibrates on the same
    reference frames, so an experiment calibrates once per run, not once per execution
    (~50 ms each). The key covers every input, so a hit is the model ``calibrate`` would
    make; its arrays are made read-only, so no execution can change another's. Tasks
    reach a worker controller by controller (``grc.run.experiment.tasks_for``): ``size``
    must reach the runs per controller for the later controllers to hit.
    """

    def __init__(self, size: int = 16):
        self._models: Recent[tuple[perception.PerceptionModel, perception.Field]] = Recent(size)

    @property
    def hits(self) -> int:
        return self._models.hits

    @property
    def misses(self) -> int:
        return self._models.misses

    def calibrate(self, references, calibration, scenario: Scenario
                  ) -> tuple[perception.PerceptionModel, perception.Field]:
        """The model of ``references`` (``perception.calibrate`` on the model world's foam,
        checked against its area) and the SDF of its reference mask."""
        settings = scenario.perception
        expected = perception.polygon_mask([b.polygon for b in scenario.model.deformable_blocks()], calibration)
        key = perception.calibration_key(references, calibration, settings, foam_region=expected)
        found = self._models.get(key)
        if found is not None:
            return found
        model = perception.calibrate(references, calibration, settings, foam_region=expected)
        perception.check_reference_area(model.reference, float(expected.sum()) * model.reference.pixel_mm2)
        undeformed = perception.signed_distance(model.reference.mask, calibration)
        for array in (model.reference.mask, model.reference.frequency, model.segmentation.foam_bgr,
                      model.segmentation.foam_cov, model.segmentation.modes_bgr, model.segmentation.separations,
                      model.segmentation.transform, undeformed.values):
            if isinstance(array, np.ndarray):
                array.flags.writeable = False
        self._models.put(key, (model, undeformed))
        return model, undeformed


# This process's calibrations (each process of a pool has its own).
CALIBRATIONS = CalibrationCache()


def _summary(status: str, reason: str, planned_states: int, seed: int, run: int, *, total_cost: float = 0.0,
             steps: int = 0, wall_s: float = 0.0, peak_penetration: float = 0.0, oscillation: float = 0.0,
             timing: dict[str, float] | None = None) -> records.Summary:
    """The ``/grc/summary`` record."""
    return records.Summary(status=status, reason=reason, total_cost=total_cost, steps=steps,
                           planned_states=planned_states, wall_s=wall_s, peak_penetration=peak_penetration,
                           oscillation=oscillation,
                           timing=timing if timing is not None else dict.fromkeys(TIMERS, 0.0), seed=seed, run=run)


def _gradients(view, samples, query, settings, metric) -> np.ndarray:
    """Gradient at one query pose ``(3,)``, or one per pose for a window ``(k, 3)``."""
    q = np.asarray(query, dtype=float)
    if q.ndim == 1:
        return perception.config_gradient(view, samples, q, settings, metric).vector
    return np.array([perception.config_gradient(view, samples, p, settings, metric).vector for p in q])


@dataclass
class _Replanning:
    """``grc_replan``'s loop state: detection from each new frame, re-plan on a detection
    (grc.core.replan for the pure parts, grc.plan.replan for the planner)."""

    scenario: Scenario
    spec: control.ControllerSpec
    grid: np.ndarray
    spacing: float
    model_grids: Any
    measured: list[float]
    detector: replan_core.DetectorState = field(default_factory=replan_core.DetectorState)
    count: int = 0

    @classmethod
    def start(cls, scenario: Scenario, spec: control.ControllerSpec) -> "_Replanning":
        from grc.core.world import rasterize
        from grc.plan import warm_planner

        warm_planner(scenario)  # the compiled search loads now, not inside the first re-plan
        spacing = min(scenario.perception.sample_spacing, scenario.model.cell) / 2
        return cls(scenario, spec, replan_core.footprint_grid(scenario.robot.footprint, spacing), spacing,
                   rasterize(scenario.model), [0.0])  # state 0 costs nothing: the reference

    def after_step(self, n: int, cost: float, view, reached: np.ndarray, path: np.ndarray, plan: Plan,
                   calibration, writer) -> tuple[np.ndarray, Plan] | None:
        """Detect on the frame after step ``n``; on a detection re-plan from ``reached``,
        log it and return the spliced ``(path, plan)``."""
        from grc.core.cost import observed_grids
        from grc.core.geometry import coverage
        from grc.plan import replan

        self.measured.append(cost)
        spec = self.spec
        ahead = slice(n + 1, n + 1 + spec.horizon)
        predicted = replan_core.predicted_costs(view.mask, calibration, self.grid, path[ahead], self.spacing)
        detection, self.detector = replan_core.detect(
            predicted, plan.planned_cost[ahead], self.measured[: n + 1], plan.planned_cost[: n + 1], self.detector,
            factor=spec.detect_factor, margin=spec.detect_margin_mm2, persist=spec.detect_persist)
        if not detection.fired or self.count >= spec.max_replans:
            return None
        t0 = time.perf_counter()
        world = self.scenario.model
        hidden = coverage(transform_points(reached, self.scenario.robot.footprint), world.shape, world.cell) > 0
        grids = observed_grids(view.mask, calibration.homography, self.model_grids, world.cell, hidden)
        try:
            new = replan(self.scenario, grids, reached)
        except GrcError:
            return None  # no way to the goal on the camera's world: go on with the plan
        planning_s = time.perf_counter() - t0
        states, costs = replan_core.splice(path, plan.planned_cost, n, control.unwrap_path(new.states),
                                           new.planned_cost)
        self.count += 1
        self.detector = replan_core.DetectorState(0, n + 1)
        self.measured = self.measured[: n + 1]
        if writer is not None:
            _log_replan(writer, records.Replan(n=n, reason=detection.reason, predicted_cost=detection.predicted_cost,
                                       planned_cost=detection.planned_cost,
                                       states=tuple(map(tuple, new.states.tolist())), planning_s=planning_s))
        return states, dataclasses.replace(plan, states=states, planned_cost=costs)


def _log_replan(writer, record: records.Replan) -> None:
    """One ``/grc/replan`` message, where there is a writer."""
    if writer is not None:
        writer.replan(record)


def _observe_box(spec: control.ControllerSpec, path: np.ndarray, n: int, reached: np.ndarray, footprint,
                 backend: Backend, settings: perception.PerceptionSettings) -> tuple[int, int, int, int] | None:
    """The pixel box to segment after step ``n`` (``PerceptionSettings.observe_margin``):
    the footprint at the reached pose and at the next step's gradient query poses."""
    if settings.observe_margin is None:
        return None
    ahead = max(spec.window if spec.kind == "grc_window" else 1, 1)
    poses = np.vstack([reached[None, :], path[n + 1 : n + 1 + ahead]])
    return perception.observe_window(backend.calibration, footprint, poses, settings.observe_margin)


def _penetration(undeformed, footprint: np.ndarray, pose: np.ndarray) -> float:
    """Deepest footprint vertex or edge sample inside the undeformed foam, metres."""
    edge = np.linspace(0.0, 1.0, 9)[:-1, None]
    corners = transform_points(pose, footprint)
    outline = (corners[:, None, :] + edge[None] * (np.roll(corners, -1, axis=0) - corners)[:, None, :]).reshape(-1, 2)
    s, valid = undeformed.values_at(outline)
    return float(max(0.0, -s[valid].min())) if valid.any() else 0.0


def _meta(scenario: Scenario, spec: control.ControllerSpec, backend_name: str, seed: int, run: int) -> records.Meta:
    """The ``/grc/meta`` record of one execution."""
    return records.Meta(scenario=scenario.resolved, scenario_sha256=scenario.sha256, scenario_name=scenario.name,
                        controller=spec.to_meta(3), backend=backend_name, seed=seed, run=run,
                        grc_version=__version__, units=dict(records.UNITS))


def _log_start(writer, scenario: Scenario, plan: Plan, frame: Frame, backend: Backend) -> None:
    writer.plan(records.Plan(states=plan.states.tolist(), planned_cost=plan.planned_cost.tolist(),
                             passages=plan.passages, stats=plan.stats, length=plan.length, cost=plan.cost,
                             value=plan.value, w=plan.w))
    from grc.core.world import rasterize

    grids = rasterize(scenario.model)
    writer.grid({"foam": grids.foam, "sensitivity": grids.sensitivity}, scenario.model.cell, t=frame.t)
    writer.camera_frame(backend.calibration, t=frame.t)
    writer.scene(frame.t, foam={b.name: b.polygon for b in scenario.real.blocks},
                 robot=transform_points(frame.pose, scenario.robot.footprint))
    writer.image(frame.image, "jpeg", frame.t)


def _step_record(n: int, path: np.ndarray, plan: Plan, step: control.Step, reached: np.ndarray,
                 view: perception.View, t: float, *, cumulative: float, lateral: float, commanded: float,
                 penetration: float) -> records.Step:
    """The ``/grc/step`` record of state ``n`` (units and signs: ``grc.logs.records.Step``)."""
    planned_cost = float(plan.planned_cost[n]) if n < len(plan.planned_cost) else 0.0
    return records.Step(
        n=n, planned=path[n].tolist(), target=step.target.tolist(), reached=reached.tolist(),
        gradient=step.gradient.tolist(), gradient_at=step.gradient_at.tolist(), correction=float(step.correction),
        bounded=bool(step.bounded), back_projected=bool(step.back_projected), cost=float(view.cost_mm2),
        cumulative=cumulative, planned_cost=planned_cost, t=float(t), lateral=lateral, commanded_lateral=commanded,
        penetration=penetration, heading_error=float(wrap_angle(reached[2] - path[n, 2])),
        visible_area=float(view.area_mm2), raw_cost=float(view.raw_cost_mm2),
        gradient_valid=bool(step.gradient_valid), degenerate=bool(step.degenerate),
    )


def _log_step(writer, record: records.Step, frame: Frame, camera_every: int, footprint: np.ndarray) -> None:
    """Write state ``record.n``: truth, a camera frame and scene every ``camera_every``, poses, then the step."""
    if frame.truth:
        writer.truth({"n": record.n, **frame.truth})
    if camera_every and record.n % camera_every == 0:
        writer.image(frame.image, "jpeg", frame.t)
        writer.scene(frame.t, robot=transform_points(record.reached, footprint))
    writer.poses(record.planned, record.target, record.reached, frame.t)
    writer.step(record)


def execute_logged(scenario: Scenario, plan: Plan, task, options) -> dict[str, Any]:
    """Make the backend, run one execution into ``task.path`` and return its summary.

    The log is written under a temporary name and renamed when complete; an execution
    that fails inside the loop still gets a complete log with status ``aborted``.
    """
    from grc.backends import make_backend
    from grc.logs import RunWriter

    spec = task.controller
    try:
        backend = make_backend(options.backend, scenario, **options.backend_options)
    except GrcError as e:
        backend, error = None, e
    with RunWriter(task.path) as writer:
        writer.meta(_meta(scenario, spec, options.backend, task.seed, task.run))
        if backend is None:
            summary = _summary("aborted", f"backend: {error}", len(plan.states) - 1, task.seed, task.run)
            writer.summary(summary)
            return summary.message()
        try:
            return execute(scenario, plan, spec, backend, task.seed, writer=writer, run=task.run,
                           camera_every=options.camera_every, timeout=options.timeout)
        finally:
            backend.close()

