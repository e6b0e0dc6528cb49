"""Benchmark of the sim backend (a script, not a test): speed and fidelity per spacing.

    python bench/bench_sim.py               # 10 and 7.5 mm, both models (about a minute)
    python bench/bench_sim.py --full        # also 5 mm (pymunk at 5 mm takes minutes)
    python bench/bench_sim.py --dt-search   # the largest stable physics step per spacing
    python bench/bench_sim.py --breakdown [--root DIR] [--repeat N]
                                            # one execution of the paper path at the
                                            # defaults: reset, physics, camera (CPU s);
                                            # --root runs another checkout's grc (side
                                            # by side against a baseline)

For each foam model and lattice spacing it executes the paper scenario's planned path
open loop twice: in the *model* world (the contact the planner expected) and in the
*real* world (narrowed, offset passages: up to 2.5 cm one-sided penetration in passage
3). It reports CPU time per ``move_to`` and per ``capture``, the whole execution, whether
it completed, and the fidelity of the camera: the foam area lost in the frames (the
simple pixel measure a test would use) against the geometric overlap of the footprint
with the undeformed foam (ratio of sums and correlation per state), plus the residual
dent after a 15 mm push is released.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if "--root" in sys.argv:  # import grc from another checkout (before sys.path is used)
    ROOT = Path(sys.argv[sys.argv.index("--root") + 1]).resolve()
sys.path.insert(0, str(ROOT))

from grc.backends.sim.backend import SimBackend  # noqa: E402
from grc.core.errors import BackendError  # noqa: E402
from grc.backends import load_scenario as load  # noqa: E402


def planned_states(scenario) -> np.ndarray:
    """The planner's path for the paper scenario, or a fixed path through its rows."""
    try:
        from grc.plan import plan_scenario

        return np.asarray(plan_scenario(scenario).states, dtype=float)
    except Exception as e:  # noqa: BLE001 - the bench must run while the planner changes
        print(f"(planner unavailable: {e}; using a fixed path)")
        way = [(0.21, 0.025), (0.31, 0.03), (0.31, 0.19), (0.235, 0.19), (0.235, 0.36), (0.336, 0.36), (0.336, 0.52)]
        states = [np.array(way[0])]
        for a, b in zip(way[:-1], way[1:]):
            n = int(np.ceil(np.hypot(b[0] - a[0], b[1] - a[1]) / 0.005))
            states += [np.array(a) + (np.array(b) - a) * k / n for k in range(1, n + 1)]
        return np.c_[np.array(states), np.zeros(len(states))]


def foam_area(image: np.ndarray, colour) -> int:
    return int((np.abs(image.astype(np.int32) - np.array(colour)).sum(axis=2) < 40).sum())


def execute(scenario, states, **options) -> dict:
    backend = SimBackend(scenario, **options)
    colour = scenario.camera.foam_bgr
    started = time.process_time()
    reference = foam_area(backend.reset(0).image, colour)
    reset_s = time.process_time() - started
    move_s = capture_s = 0.0
    loss, truth, status = [], [], "complete"
    for state in states[1:]:
        t = time.process_time()
        try:
            backend.move_to(state)
        except BackendError as e:
            status = f"aborted at state {len(loss) + 1}: {str(e)[:70]}"
            break
        move_s += time.process_time() - t
        t = time.process_time()
        frame = backend.capture()
        capture_s += time.process_time() - t
        loss.append(reference - foam_area(frame.image, colour))
        truth.append(frame.truth["penetration_mm2"])
    n = max(len(loss), 1)
    loss_a, truth_a = np.array(loss, dtype=float), np.array(truth)
    deep = truth_a > 50
    return {
        "states": len(loss),
        "status": status,
        "move_ms": 1e3 * move_s / n,
        "capture_ms": 1e3 * capture_s / n,
        "total_s": reset_s + move_s + capture_s,
        "ratio": loss_a[deep].sum() / truth_a[deep].sum() if deep.any() else float("nan"),
        "corr": float(np.corrcoef(loss_a, truth_a)[0, 1]) if len(loss) > 2 and truth_a.std() > 0 else float("nan"),
    }


def breakdown(scenario, states, repeat: int) -> None:
    """CPU seconds of one execution of ``states`` (open loop, real world, defaults), split
    into reset, physics (``move_to``) and camera (``capture``: render and truth), best of
    ``repeat``; and the camera's foam loss against the geometric truth over the states."""
    best: dict[str, float] = {}
    for r in range(repeat):
        backend = SimBackend(scenario)
        colour = scenario.camera.foam_bgr
        t = time.process_time()
        reference = foam_area(backend.reset(r).image, colour)
        times = {"reset": time.process_time() - t, "physics": 0.0, "camera": 0.0}
        loss, truth = [], []
        for state in states[1:]:
            t = time.process_time()
            backend.move_to(state)
            times["physics"] += time.process_time() - t
            t = time.process_time()
            frame = backend.capture()
            times["camera"] += time.process_time() - t
            loss.append(reference - foam_area(frame.image, colour))
            truth.append(frame.truth["penetration_mm2"])
        backend.close()
        times["total"] = sum(times.values())
        best = {k: min(v, best.get(k, np.inf)) for k, v in times.items()}
        corr = float(np.corrcoef(loss, truth)[0, 1])
        print(f"  seed {r}: " + "  ".join(f"{k} {v:.3f}" for k, v in times.items()) +
              f"  corr(camera, truth) {corr:.4f}  sum ratio {np.sum(loss) / np.sum(truth):.3f}", flush=True)
    print(f"best of {repeat} (CPU s): " + "  ".join(f"{k} {v:.3f}" for k, v in best.items()))


def residual_dent(scenario, **options) -> float:
    """Push the robot's top edge 15 mm into block B1's lower face (B1 alone), withdraw:
    the largest displacement left, mm."""
    scenario = replace(scenario, real=scenario.real.with_blocks([scenario.real.block("B1")]))
    backend = SimBackend(scenario, actuator_noise_std=(0.0, 0.0, 0.0), **options)
    backend.reset(0)
    x = 0.08
    poly = scenario.real.block("B1").polygon
    face = max(float(p[1]) for p in poly if p[1] < 0.29 and x - 0.03 <= p[0] <= x + 0.05)
    touch = face - 0.060
    for y in np.r_[np.arange(touch - 0.01, touch + 0.015, 0.005), touch + 0.015]:
        backend.move_to(np.array([x, y, 0.0]))
    for y in np.arange(touch + 0.01, touch - 0.03, -0.005):
        backend.move_to(np.array([x, y, 0.0]))
    return backend.capture().truth["max_displacement_m"] * 1e3


def dt_search(scenario) -> None:
    """Largest stable step per spacing (no guard fires, the dent recovers), unit materials."""
    print("\nlargest stable dt (15 mm push and release, 4 iterations):")
    for spacing, candidates in ((0.01, (0.012, 0.011, 0.010, 0.009, 0.008)),
                                (0.0075, (0.0075, 0.0065, 0.0056, 0.005, 0.0045)),
                                (0.005, (0.004, 0.0033, 0.0028, 0.0025, 0.002))):
        for dt in candidates:
            try:
                dent = residual_dent(scenario, spacing=spacing, dt=dt, max_speed=0.4 * spacing * 0.45 / dt)
            except BackendError:
                continue
            if dent < 1.0:
                print(f"  spacing {spacing * 1e3:4.1f} mm: dt {dt * 1e3:.2f} ms (dent {dent:.2f} mm)")
                break
        else:
            print(f"  spacing {spacing * 1e3:4.1f} mm: none of {candidates} stable")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="also run the 5 mm lattice")
    parser.add_argument("--dt-search", action="store_true", help="search the largest stable dt")
    parser.add_argument("--breakdown", action="store_true", help="time one execution at the defaults")
    parser.add_argument("--root", help="a grc checkout to import instead of this one (with --breakdown)")
    parser.add_argument("--repeat", type=int, default=3, help="executions with --breakdown (seeds 0..N-1)")
    args = parser.parse_args()
    paper = load(ROOT / "scenarios" / "paper.yaml")
    if args.dt_search:
        dt_search(paper)
        return
    states = planned_states(paper)
    if args.breakdown:
        print(f"grc from {ROOT}; paper scenario, planned path of {len(states)} states, open loop, real world")
        breakdown(paper, states, args.repeat)
        return
    print(f"paper scenario, planned path of {len(states)} states, CPU time (process_time)")
    spacings = (0.01, 0.0075, 0.005) if args.full else (0.01, 0.0075)
    header = (f"{'model':>11} {'mm':>4} {'world':>5} {'states':>6} {'move ms':>7} {'capt ms':>7} {'total s':>7} "
              f"{'ratio':>6} {'corr':>6} status")
    print(header)
    for model in ("pymunk", "quasistatic"):
        for spacing in spacings:
            for world, scenario in (("model", replace(paper, real=paper.model)), ("real", paper)):
                r = execute(scenario, states, model=model, spacing=spacing)
                print(f"{model:>11} {spacing * 1e3:4.1f} {world:>5} {r['states']:6d} {r['move_ms']:7.2f} "
                      f"{r['capture_ms']:7.2f} {r['total_s']:7.2f} {r['ratio']:6.3f} {r['corr']:6.3f} {r['status']}",
                      flush=True)
            dent = residual_dent(paper, model=model, spacing=spacing)
            print(f"{'':>11} {'':>4} residual dent after a 15 mm push: {dent:.3f} mm", flush=True)


if __name__ == "__main__":
    main()
