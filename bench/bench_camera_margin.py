"""How ``camera.margin`` changes what the camera measures (a script, not a test).

The sim camera images the map plus ``camera.margin`` on every side. A block on the
map's edge pushed at one side shifts its far side past the edge (xpbd: 9-18 mm on the
quick path), where a margin-0 camera sees nothing, so foam pushed out of view reads as
cost. For each margin this executes a scenario's planned path open loop and prints,
per state, the correlation of the camera's cost (reference foam pixels minus foam
pixels now, at 1 px/mm) with ``Frame.truth["compressed_mm2"]`` and with the foam area
inside the image (the mesh's boundary loops clipped to the image's plane box; xpbd
only), plus the ratio of the summed costs.

    python bench/bench_camera_margin.py                         # quick, xpbd, 0 / 10 / 20 / 30 mm
    python bench/bench_camera_margin.py --scenario paper --model pymunk
    python bench/bench_camera_margin.py --margins 0 0.005 0.01
    python bench/bench_camera_margin.py --timing --scenario paper --model pymunk --margins 0 0.02
                                      # CPU s per execution, margins alternating in one process

Reuses the measurement helpers of tests/test_deep.py (``camera_and_truth``,
``clip_to_box``), so the numbers are the ones the tests assert on.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from test_deep import camera_and_truth, clip_to_box  # noqa: E402

from grc.backends import load_scenario  # noqa: E402
from grc.backends.sim.backend import SimBackend  # noqa: E402
from grc.backends.sim.xpbd.mesh import signed_area  # noqa: E402
from grc.plan import plan_scenario  # noqa: E402


def foam_in_view(scenario, states, margin: float, seed: int = 3) -> np.ndarray:
    """Per state, the xpbd foam area lost inside the image's plane box (mm^2): the
    blocks' boundary loops clipped to ``[-margin, map + margin]``."""
    backend = SimBackend(scenario, model="xpbd")
    engine = backend._engine.foam
    pad = scenario.camera.margin_px / scenario.camera.px_per_mm
    lo = np.full(2, -pad)
    hi = np.array([scenario.real.width, scenario.real.height]) * 1e3 + pad
    in_view = lambda x: sum(signed_area(clip_to_box(x[loop], lo, hi)) for loop in engine.boundary_loops)  # noqa: E731
    backend.reset(seed)
    area0, seen = in_view(engine.rest), []
    for state in states:
        backend.move_to(state)
        backend.capture()  # draws the frame's noise window, as camera_and_truth's run does
        seen.append(area0 - in_view(engine.positions()))
    return np.array(seen)


def timing(scenario, margins, model: str, rounds: int, controller: str) -> None:
    """CPU seconds per execution of ``scenario``'s plan with ``controller`` (no log
    written), the margins alternating in this one process (the order flipped every
    round), so every margin sees the same machine load; prints the mean per margin, per
    part (the summary's ``timing``) and the ratio of each to the first margin's."""
    import time

    from grc.run.loop import execute

    plan = plan_scenario(scenario)
    spec = next(c for c in scenario.controllers if c.name == controller)
    variants = [replace(scenario, camera=replace(scenario.camera, margin=m)) for m in margins]
    cpu = {m: [] for m in margins}
    parts: dict[float, dict[str, float]] = {m: {} for m in margins}
    for r in range(rounds):
        order = list(zip(margins, variants))
        for margin, s in order if r % 2 == 0 else order[::-1]:
            t = time.process_time()
            backend = SimBackend(s, model=model)
            summary = execute(s, plan, spec, backend, seed=1000 + r)
            cpu[margin].append(time.process_time() - t)
            backend.close()
            assert summary["status"] == "complete", summary.get("reason")
            for k, v in summary.get("timing", {}).items():
                parts[margin][k] = parts[margin].get(k, 0.0) + v / rounds
    first = margins[0]
    print(f"{scenario.name}, {model}, {controller}: CPU s per execution, {rounds} rounds alternating")
    for m in margins:
        line = ", ".join(f"{k} {v:.3f}" for k, v in parts[m].items())
        print(f"margin {m:g}: {np.mean(cpu[m]):.3f} s (median {np.median(cpu[m]):.3f}); ratio to margin {first:g}: "
              f"{np.mean(cpu[m]) / np.mean(cpu[first]):.3f} (paired median "
              f"{np.median(np.array(cpu[m]) / np.array(cpu[first])):.3f}); wall parts: {line}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="quick")
    ap.add_argument("--model", default="xpbd")
    ap.add_argument("--margins", type=float, nargs="+", default=[0.0, 0.01, 0.02, 0.03])
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--timing", action="store_true", help="time executions instead (see timing)")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--controller", default="grc-one-step")
    args = ap.parse_args()
    scenario = load_scenario(ROOT / "scenarios" / f"{args.scenario}.yaml")
    if args.timing:
        timing(scenario, args.margins, args.model, args.rounds, args.controller)
        return
    states = np.asarray(plan_scenario(scenario).states, dtype=float)[1:]
    print(f"{args.scenario}, {args.model}: the planned path open loop, {len(states)} states, seed {args.seed}")
    print(f"{'margin (m)':>10} {'image (px)':>12} {'r(cam, compressed)':>19} {'r(cam, in view)':>16} "
          f"{'sum cam / sum compressed':>25} {'max compressed':>15}")
    for margin in args.margins:
        s = replace(scenario, camera=replace(scenario.camera, margin=margin))
        cam, compressed, _ = camera_and_truth(s, states, seed=args.seed, model=args.model)
        size = SimBackend(s, model=args.model).calibration.image_size
        r_view = float("nan")
        if args.model == "xpbd":
            r_view = float(np.corrcoef(cam, foam_in_view(s, states, margin, args.seed))[0, 1])
        print(f"{margin:>10g} {f'{size[0]} x {size[1]}':>12} {np.corrcoef(cam, compressed)[0, 1]:>19.4f} "
              f"{r_view:>16.4f} {cam.sum() / compressed.sum():>25.3f} {compressed.max():>15.0f}")


if __name__ == "__main__":
    main()
