"""Benchmark of one perception cycle: segmentation, area cost, SDF and gradient at one pose.

Run as a script: ``python bench/bench_perception.py`` (``--reps N``); with
``--execution scenarios/paper.yaml`` it times whole sim executions instead, split by the
loop's timers; adding ``--parts`` splits logged executions by the loop's parts outside
the physics (``PARTS``, CPU time), so two versions compare run with each one's python. Not part of
the test run. Prints the median (and 90th percentile) time of each stage and of the
whole cycle at 1 and 2 px/mm, then the accuracy and speed of the three
distance-transform masks on an analytic disk.

The frame is paper-sized (0.42 x 0.58 m) with the paper's foam blocks: three rows of
rectangles at y = 85-165, 250-330 and 415-495 mm with 70-90 mm gaps, drawn in the sim's
colours with Gaussian noise (std 4). The L-shaped robot is pressed into block A2 (the foam
cleared round it), and the gradient is taken one step ahead (one-step lookahead).
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

import cv2
import numpy as np

from grc.core.frame import Calibration
from grc.core.control import ControllerSpec, initial_state, step
from grc.core.geometry import points_in_polygon, transform_points
from grc.core.perception import (
    PerceptionSettings,
    calibrate,
    config_gradient,
    footprint_samples,
    observe,
    segment,
    signed_distance,
)

PLANE = (0.42, 0.58)
# (x0, y0, x1, y1), metres: the paper's three rows.
BLOCKS = [
    (0.000, 0.085, 0.080, 0.165), (0.150, 0.085, 0.250, 0.165), (0.340, 0.085, 0.420, 0.165),
    (0.000, 0.250, 0.175, 0.330), (0.245, 0.250, 0.420, 0.330),
    (0.000, 0.415, 0.080, 0.495), (0.170, 0.415, 0.270, 0.495), (0.340, 0.415, 0.420, 0.495),
]  # fmt: skip
FOOTPRINT = np.array(
    [[-0.055, -0.020], [0.025, -0.020], [0.025, 0.060], [-0.015, 0.060], [-0.015, 0.020], [-0.055, 0.020]]
)
FOAM, ROBOT, BACKGROUND = (60, 150, 235), (90, 80, 70), (225, 225, 225)
START = np.array([0.210, 0.025, 0.0])
PRESSED = np.array([0.175, 0.070, 0.15])  # the robot 45 mm into block A2, foam pushed back
AHEAD = PRESSED + [0.0, 0.005, 0.0]  # Q_n, one 5 mm step ahead
METRIC = (1.0, 1.0, 0.05)


def render(cal: Calibration, pose: np.ndarray, rng: np.random.Generator, pressed: bool) -> np.ndarray:
    """A noisy frame: foam blocks, then the robot on top; ``pressed`` clears the foam
    from a 3 mm band round the robot, as if it had pushed the foam back."""
    w, h = cal.image_size
    img = np.empty((h, w, 3), np.uint8)
    img[:] = BACKGROUND
    s = cal.px_per_m
    for x0, y0, x1, y1 in BLOCKS:
        img[int(np.ceil(y0 * s)) : int(np.ceil(y1 * s)), int(np.ceil(x0 * s)) : int(np.ceil(x1 * s))] = FOAM
    v, u = np.mgrid[0:h, 0:w]
    robot = points_in_polygon(np.stack([u, v], axis=-1), cal.to_pixels(transform_points(pose, FOOTPRINT)))
    if pressed:
        r = int(round(0.003 * s))
        band = cv2.dilate(robot.view(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
        img[band.view(bool)] = BACKGROUND
    img[robot] = ROBOT
    return np.clip(img + rng.normal(0.0, 4.0, img.shape), 0, 255).astype(np.uint8)


def timed(fn, reps: int) -> np.ndarray:
    fn()
    out = np.empty(reps)
    for i in range(reps):
        t0 = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t0
    return out * 1e3


def cycle_bench(px_per_mm: float, reps: int) -> None:
    cal = Calibration.scaled(px_per_mm * 1000.0, PLANE)
    settings = PerceptionSettings()
    rng = np.random.default_rng(0)
    model = calibrate([render(cal, START, rng, False) for _ in range(5)], cal, settings, foam_bgr=FOAM)
    frame = render(cal, PRESSED, rng, True)
    points = footprint_samples(FOOTPRINT, settings)
    view = observe(frame, model)
    g = config_gradient(view, points, AHEAD, settings, METRIC)

    spec = ControllerSpec(name="grc-one-step", kind="grc", lookahead=1)
    path = np.array([PRESSED - [0.0, 0.005, 0.0], PRESSED, AHEAD, AHEAD + [0.0, 0.005, 0.0]])
    state = initial_state(spec, 3)

    def cycle():
        v = observe(frame, model)
        grad = config_gradient(v, points, AHEAD, settings, METRIC)
        return step(spec, path, 2, grad.vector, AHEAD, state)

    stages = {
        "segment": timed(lambda: segment(frame, model.segmentation), reps),
        "observe (segment + area)": timed(lambda: observe(frame, model), reps),
        "gradient (window SDF + push)": timed(lambda: config_gradient(view, points, AHEAD, settings, METRIC), reps),
        "controller step": timed(lambda: step(spec, path, 2, g.vector, AHEAD, state), reps),
        "cycle (all of the above)": timed(cycle, reps),
        "full-frame SDF, for scale": timed(lambda: signed_distance(view.mask, cal), max(10, reps // 5)),
    }
    w, h = cal.image_size
    print(f"\n{px_per_mm:g} px/mm, {w}x{h} px, {len(points)} sample points, {reps} reps")
    for name, t in stages.items():
        print(f"  {name:30s} median {np.median(t):6.2f} ms   p90 {np.percentile(t, 90):6.2f} ms")
    print(
        f"  cost {view.cost_mm2:.0f} mm^2 (dead band {model.reference.dead_band_mm2:.1f}); gradient "
        f"[{g.vector[0] * 1e3:.2f} mm, {g.vector[1] * 1e3:.2f} mm, {np.degrees(g.vector[2]):.2f} deg], "
        f"{g.active} active, depth {g.max_depth * 1e3:.1f} mm"
    )


def mask_bench(reps: int) -> None:
    """Error of each distance-transform mask against an analytic disk, and full-frame speed."""
    h, w = 580, 420
    v, u = np.mgrid[0:h, 0:w]
    dist = np.hypot(u - 210.3, v - 290.7) - 120.4
    mask = dist < 0
    cal = Calibration.scaled(1000.0, PLANE)
    print("\ndistance transform masks (1 px/mm, disk r = 120.4 px; errors in px)")
    for code in (3, 5, "precise"):
        field = signed_distance(mask, cal, sdf_mask=code)
        err = np.abs(field.values * 1000.0 - dist)
        near = np.abs(dist) < 20
        t = timed(lambda: signed_distance(mask, cal, sdf_mask=code), reps)
        print(
            f"  {str(code):8s} max error {err.max():5.2f} (within 20 px: {err[near].max():4.2f})   "
            f"full frame median {np.median(t):5.2f} ms"
        )


def execution_bench(scenario_path: str, controller: str, executions: int) -> None:
    """Wall time of whole sim executions of a scenario, split by the loop's timers
    (the loop's own ``timing``), without logging. Imports the sim backend."""
    from grc.backends import load_scenario, make_backend
    from grc.plan import plan_scenario
    from grc.run.loop import execute

    scenario = load_scenario(scenario_path)
    plan = plan_scenario(scenario)
    spec = next(c for c in scenario.controllers if c.name == controller)
    rows = []
    profile = cProfile.Profile(timer=time.process_time)
    for i in range(executions):
        backend = make_backend("sim", scenario)
        try:
            profile.enable()
            rows.append(execute(scenario, plan, spec, backend, scenario.seed + i))
        finally:
            profile.disable()
            backend.close()
    print_cpu(pstats.Stats(profile), executions)
    parts = rows[0]["timing"].keys()
    print(f"\n{scenario.name} / {controller}, {executions} executions of {len(plan.states) - 1} states (median s)")
    for part in parts:
        print(f"  {part:12s} {np.median([r['timing'][part] for r in rows]):6.3f}")
    print(f"  {'wall':12s} {np.median([r['wall_s'] for r in rows]):6.3f}")
    print(f"  costs {[round(r['total_cost']) for r in rows]}")


def print_cpu(stats: pstats.Stats, executions: int) -> None:
    """CPU seconds (process time: what a loaded machine does not inflate, profiler overhead
    included) per execution in each perception call of the loop."""

    def cum(name: str, where: str) -> float:
        return sum(v[3] for k, v in stats.stats.items() if k[2] == name and where in k[0]) / executions

    parts = {"calibrate": cum("calibrate", "perception"), "observe": cum("observe", "perception"),
             "gradient": cum("_gradients", "loop.py"), "penetration": cum("_penetration", "loop.py"),
             "undeformed sdf": cum("signed_distance", "perception")}
    print("\nCPU s per execution (profiled): " + ", ".join(f"{k} {v:.3f}" for k, v in parts.items())
          + f"; perception {sum(parts.values()):.3f}; execute {cum('execute', 'loop.py'):.3f}")


# The loop's parts outside the physics engine, each a function some call of the loop
# reaches through its module attribute: (label, module, attribute). An attribute a
# version of grc lacks is skipped, so one script times any version (run it with that
# version's python).
PARTS = (
    ("physics: engine moves", "grc.backends.sim.pymunk_foam", "PymunkFoam.move"),
    ("camera: engine reset (physics)", "grc.backends.sim.pymunk_foam", "PymunkFoam.reset"),
    ("camera: noise bank (reset)", "grc.backends.sim.camera", "Camera.reset"),
    ("camera: render", "grc.backends.sim.camera", "Camera.render"),
    ("camera: truth", "grc.backends.sim.backend", "SimBackend._truth"),
    ("perception: calibrate", "grc.core.perception", "calibrate"),
    ("perception: calibration key", "grc.core.perception", "calibration_key"),
    ("perception: observe", "grc.core.perception", "observe"),
    ("perception: gradient", "grc.core.perception", "config_gradient"),
    ("perception: penetration", "grc.run.loop", "_penetration"),
    ("control: step", "grc.core.control", "step"),
    ("logging: per state", "grc.run.loop", "_log_step"),
    ("logging: start", "grc.run.loop", "_log_start"),
    ("logging: summary, close", "grc.logs.writer", "RunWriter.close"),
)


def _wrap(totals: dict[str, list[float]], label: str, module: str, attribute: str) -> bool:
    """Time every call of ``module.attribute`` (``Class.method`` allowed) into ``totals[label]``:
    CPU seconds of the process (OpenCV's threads included), which a shared machine's load
    inflates less than wall seconds."""
    import importlib

    try:
        owner = importlib.import_module(module)
        *path, name = attribute.split(".")
        for part in path:
            owner = getattr(owner, part)
        inner = getattr(owner, name)
    except (ImportError, AttributeError):
        return False

    def timed_call(*a, **k):
        t0 = time.process_time()
        try:
            return inner(*a, **k)
        finally:
            totals[label][-1] += time.process_time() - t0

    setattr(owner, name, timed_call)
    return True


def parts_bench(scenario_path: str, controller: str, executions: int) -> None:
    """CPU seconds per execution in each part of ``PARTS`` (wrapped, not profiled), for
    executions logged to a temporary folder as ``grc run`` logs them: the breakdown to
    compare two versions of grc by (run it with each one's python, alternately)."""
    import tempfile
    from pathlib import Path

    from grc.backends import load_scenario, make_backend
    from grc.logs import RunWriter
    from grc.plan import plan_scenario
    from grc.run import loop

    scenario = load_scenario(scenario_path)
    plan = plan_scenario(scenario)
    spec = next(c for c in scenario.controllers if c.name == controller)
    totals: dict[str, list[float]] = {label: [] for label, *_ in PARTS}
    present = [label for label, module, attribute in PARTS if _wrap(totals, label, module, attribute)]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(executions):
            for label in present:
                totals[label].append(0.0)
            backend = make_backend("sim", scenario)
            try:
                with RunWriter(Path(tmp) / f"run-{i:03d}.mcap") as writer:
                    writer.meta(loop._meta(scenario, spec, "sim", scenario.seed + i, i))
                    rows.append(loop.execute(scenario, plan, spec, backend, scenario.seed + i, writer=writer, run=i))
            finally:
                backend.close()
    print(f"\n{scenario.name} / {controller}: median CPU ms per execution over {executions} "
          f"({len(plan.states) - 1} states; timers: the loop's wall ms)")
    for label in present:
        print(f"  {label:34s} {np.median(totals[label]) * 1e3:8.1f}")
    for part in rows[0]["timing"]:
        print(f"  {'timer: ' + part:34s} {np.median([r['timing'][part] for r in rows]) * 1e3:8.1f}")
    print(f"  {'wall':34s} {np.median([r['wall_s'] for r in rows]) * 1e3:8.1f}")
    print(f"  costs {[round(r['total_cost']) for r in rows]}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=200)
    parser.add_argument("--execution", metavar="SCENARIO", help="also time whole sim executions of SCENARIO")
    parser.add_argument("--controller", default="grc-one-step")
    parser.add_argument("--executions", type=int, default=3)
    parser.add_argument("--parts", action="store_true",
                        help="with --execution: CPU ms per part of the loop (logged executions, no profiler)")
    args = parser.parse_args()
    print(f"OpenCV {cv2.__version__}, {cv2.getNumThreads()} threads")
    if args.execution and args.parts:
        parts_bench(args.execution, args.controller, args.executions)
        return
    if args.execution:
        execution_bench(args.execution, args.controller, args.executions)
        return
    for px_per_mm in (1.0, 2.0):
        cycle_bench(px_per_mm, args.reps)
    mask_bench(max(10, args.reps // 10))


if __name__ == "__main__":
    main()
