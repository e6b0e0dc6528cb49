"""Benchmark of the lattice planner on the paper's lattice, against a plain heapq A*.

Run as a script for a table (``python bench/bench_planner.py``; ``--quick`` skips the
cold-compile measurement; ``--replan scenarios/paper.yaml`` times in-loop re-plans
instead), or with pytest-benchmark
(``python -m pytest bench/bench_planner.py --benchmark-only``). Not part of the test run.

The environment is paper-like: a 0.42 x 0.58 m map at 5 mm, three rows of foam blocks
(half-open cell rectangles, all 16 cells high), the L-shaped robot, start (42, 5, 0) and
goal (42, 104, 0). The cost volume comes from ``grc.core.cost.cost_volume``; if that module
is missing it is computed here with ``scipy.signal.fftconvolve``.
"""

from __future__ import annotations

import argparse
import heapq
import math
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from grc.core.planner import _moves, plan_lattice, pareto_sweep

CELL = 0.005
WIDTH, HEIGHT = 0.42, 0.58
# (x0, y0, w, h) in 5 mm cells, half-open: cells x0 <= ix < x0 + w, y0 <= iy < y0 + h.
BLOCKS = [
    (0, 17, 16, 16), (30, 17, 20, 16), (68, 17, 16, 16),  # row A
    (0, 50, 35, 16), (49, 50, 35, 16),  # row B
    (0, 83, 16, 16), (34, 83, 20, 16), (68, 83, 16, 16),  # row C
]
# The L: the square [-0.055, 0.025] x [-0.020, 0.060] minus [-0.055, -0.015] x [0.020, 0.060].
FOOTPRINT = np.array(
    [[-0.055, -0.020], [0.025, -0.020], [0.025, 0.060], [-0.015, 0.060], [-0.015, 0.020], [-0.055, 0.020]]
)
START, GOAL = (42, 5, 0), (42, 104, 0)
WEIGHTS = (0.0, 0.25, 0.5, 0.75, 0.95, 1.0)


# --------------------------------------------------------------------------- cost volume


def paper_volume(refine: int = 1, headings: int = 16) -> tuple[np.ndarray, str]:
    """Cost volume ``(K, ny, nx)`` of the paper-like map at ``CELL / refine``."""
    try:
        from grc.core.cost import cost_volume
        from grc.core.geometry import rect_polygon
        from grc.core.world import Block, Material, World
    except ImportError:
        return _fft_volume(refine, headings), "bench fftconvolve"
    blocks = tuple(
        Block(f"foam{i}", rect_polygon(x0 * CELL, y0 * CELL, w * CELL, h * CELL), "foam")
        for i, (x0, y0, w, h) in enumerate(BLOCKS)
    )
    world = World(WIDTH, HEIGHT, CELL / refine, blocks, {"foam": Material()})
    return np.asarray(cost_volume(world, FOOTPRINT, headings).cost), "grc.core.cost.cost_volume"


def _fft_volume(refine: int, headings: int, sub: int = 5) -> np.ndarray:
    """Fallback: overlap by FFT correlation on a ``sub``-times finer raster; states on vertices."""
    from scipy.signal import fftconvolve

    cell = CELL / refine
    fine = cell / sub
    nx, ny = round(WIDTH / cell), round(HEIGHT / cell)
    foam = np.zeros((ny * sub, nx * sub))
    for x0, y0, w, h in BLOCKS:
        f = refine * sub
        foam[y0 * f : (y0 + h) * f, x0 * f : (x0 + w) * f] = 1.0
    reach = float(np.max(np.linalg.norm(FOOTPRINT, axis=1)))
    r = int(math.ceil(reach / fine)) + 1
    u = (np.arange(-r, r) + 0.5) * fine  # sub-cell centres relative to the robot's vertex
    gx, gy = np.meshgrid(u, u)
    out = np.empty((headings, ny + 1, nx + 1))
    for k in range(headings):
        th = 2 * math.pi * k / headings
        c, s = math.cos(th), math.sin(th)
        bx, by = c * gx + s * gy, -s * gx + c * gy  # into the robot frame
        inside = (bx >= -0.055) & (bx <= 0.025) & (by >= -0.020) & (by <= 0.060)
        inside &= ~((bx < -0.015) & (by > 0.020))
        mask = inside.astype(float)
        # overlap[v] = sum_j foam[v + j] mask[j]: correlation, via convolution with the flip
        corr = fftconvolve(foam, mask[::-1, ::-1], mode="full")
        # full index of vertex (iy, ix) at sub-pixel iy*sub: offset by 2r - 1 - r = r - 1
        iy = np.arange(ny + 1) * sub + r - 1
        ix = np.arange(nx + 1) * sub + r - 1
        padded = np.pad(corr, ((0, sub), (0, sub)))
        area = padded[np.ix_(iy, ix)] * (fine * 1e3) ** 2
        pts = np.array([[c * px - s * py, s * px + c * py] for px, py in FOOTPRINT])
        vx, vy = np.arange(nx + 1) * cell, np.arange(ny + 1) * cell
        eps = 1e-12
        okx = (vx[None, :] + pts[:, 0:1].min() >= -eps) & (vx[None, :] + pts[:, 0:1].max() <= WIDTH + eps)
        oky = (vy[:, None] + pts[:, 1].min() >= -eps) & (vy[:, None] + pts[:, 1].max() <= HEIGHT + eps)
        out[k] = np.where(oky & okx, np.maximum(np.round(area, 6), 0.0), np.inf)
    return out


# --------------------------------------------------------------------------- reference


def heapq_astar(cost: np.ndarray, start, goal, w: float, heading_weight: float = 1.0):
    """Plain-Python A* (heapq, lazy deletion), the same problem as ``plan_lattice``.

    Returns ``(value, expanded)``. Reasonably written: flat lists, precomputed moves.
    """
    K, ny, nx = cost.shape
    c = cost.ravel().tolist()
    mdx, mdy, mdk, mlen = (a.tolist() for a in _moves(K, heading_weight))
    moves = list(zip(mdx, mdy, mdk, [(1 - w) * m for m in mlen]))
    gx, gy, gk = goal
    hs = 1.0 - w
    hsq = [(heading_weight * min(abs(k - gk) % K, K - abs(k - gk) % K)) ** 2 for k in range(K)]
    sqrt, inf = math.sqrt, math.inf
    s0 = (start[2] * ny + start[1]) * nx + start[0]
    g_goal = (gk * ny + gy) * nx + gx
    g = {s0: w * c[s0]}
    closed = bytearray(len(c))
    heap = [(g[s0], s0)]
    expanded = 0
    while heap:
        f, s = heapq.heappop(heap)
        if closed[s]:
            continue
        closed[s] = 1
        expanded += 1
        if s == g_goal:
            return g[s], expanded
        sk, rem = divmod(s, ny * nx)
        sy, sx = divmod(rem, nx)
        gs = g[s]
        for dx, dy, dk, el in moves:
            x, y = sx + dx, sy + dy
            if not (0 <= x < nx and 0 <= y < ny):
                continue
            k = (sk + dk) % K
            t = (k * ny + y) * nx + x
            ct = c[t]
            if closed[t] or ct == inf:
                continue
            gt = gs + el + w * ct
            if gt < g.get(t, inf):
                g[t] = gt
                heapq.heappush(heap, (gt + hs * sqrt((x - gx) ** 2 + (y - gy) ** 2 + hsq[k]), t))
    raise RuntimeError("unreachable")


# --------------------------------------------------------------------------- timing


def best_of(fn, reps: int) -> float:
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def cold_compile_seconds() -> tuple[float, float]:
    """First ``plan_lattice`` call in a fresh process with an empty numba cache: (import numba, first call)."""
    code = (
        "import time, numpy as np\n"
        "t = time.perf_counter(); import numba; t_imp = time.perf_counter() - t\n"
        "from grc.core.planner import plan_lattice\n"
        "c = np.zeros((4, 5, 5)); t = time.perf_counter(); plan_lattice(c, (0, 0, 0), (4, 4, 0), 0.5)\n"
        "print(t_imp, time.perf_counter() - t)\n"
    )
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, NUMBA_CACHE_DIR=tmp)
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    a, b = out.stdout.split()
    return float(a), float(b)


def replan_bench(scenario_path: str, reps: int = 5) -> None:
    """Latency of one in-loop re-plan (``grc.plan.replan``): the camera's world from a sim
    frame of the real world, then cost volume and search from states along the plan to
    the goal. Wall and CPU (process) time, best of ``reps``: CPU time is what a busy
    machine does not inflate."""
    from grc.backends import load_scenario, make_backend
    from grc.core.cost import observed_grids
    from grc.core.world import rasterize
    from grc.plan import plan_scenario, replan, warm_planner

    scenario = load_scenario(scenario_path)
    plan = plan_scenario(scenario)
    warm_planner(scenario)
    backend = make_backend("sim", scenario)
    try:
        frame = backend.reset(0)
        from grc.core import perception

        cal = backend.calibration
        expected = perception.polygon_mask([b.polygon for b in scenario.model.deformable_blocks()], cal)
        model = perception.calibrate([frame], cal, scenario.perception, foam_region=expected)
        mask = perception.observe(frame, model).mask
    finally:
        backend.close()
    model_grids = rasterize(scenario.model)
    print(f"\nre-plan on {scenario.name}'s lattice, the camera's world (best of {reps}; ms)")
    print(f"{'from state':>10} {'grids':>7} {'volume':>7} {'search':>7} {'wall':>7} {'cpu':>7} {'states':>7}")
    for n in np.linspace(0, len(plan.states) - 2, 6).astype(int):
        best = None
        for _ in range(reps):
            w0, c0 = time.perf_counter(), time.process_time()
            grids = observed_grids(mask, cal.homography, model_grids, scenario.model.cell)
            g1 = time.perf_counter()
            new = replan(scenario, grids, plan.states[n])
            row = (g1 - w0, new.stats["cost_volume_s"], new.stats["search_s"], time.perf_counter() - w0,
                   time.process_time() - c0, len(new.states))
            best = row if best is None or row[3] < best[3] else best
        print(f"{n:10d} " + " ".join(f"{v * 1e3:7.1f}" for v in best[:5]) + f" {best[5]:7d}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the cold-compile and heapq-on-fine measurements")
    ap.add_argument("--replan", metavar="SCENARIO", help="only time in-loop re-plans on SCENARIO's lattice")
    args = ap.parse_args(argv)
    if args.replan:
        replan_bench(args.replan)
        return

    t = time.perf_counter()
    cost, source = paper_volume()
    t_vol = time.perf_counter() - t
    K, ny, nx = cost.shape
    print(f"paper lattice {nx} x {ny} x K={K} = {cost.size} states  (volume by {source}, {t_vol * 1e3:.0f} ms)")
    plan_lattice(cost, START, GOAL, 0.5)  # warm-up (loads or compiles the kernel)

    print(f"{'w':>5} {'heapq ms':>9} {'numba ms':>9} {'ratio':>6} {'expanded':>9} {'length':>8} {'cost mm2':>9} {'value':>10}")
    for w in WEIGHTS:
        ref_value, ref_expanded = heapq_astar(cost, START, GOAL, w)
        t_ref = best_of(lambda: heapq_astar(cost, START, GOAL, w), 3)
        p = plan_lattice(cost, START, GOAL, w)
        t_nb = best_of(lambda: plan_lattice(cost, START, GOAL, w), 20)
        assert abs(p.value - ref_value) <= 1e-9 * max(1.0, ref_value), (p.value, ref_value)
        print(
            f"{w:5.2f} {t_ref * 1e3:9.1f} {t_nb * 1e3:9.2f} {t_ref / t_nb:6.1f} {p.expanded:9d}"
            f" {p.length:8.2f} {p.cost:9.1f} {p.value:10.2f}"
        )

    ws = np.linspace(0.0, 1.0, 21)
    t_sweep = best_of(lambda: pareto_sweep(cost, START, GOAL, ws), 3)
    front = pareto_sweep(cost, START, GOAL, ws)
    pts = ", ".join(f"({p.length:.1f}, {p.cost:.0f})" for p in front)
    print(f"pareto sweep 0:1:21: {t_sweep * 1e3:.0f} ms, {len(front)} paths on the front: {pts}")

    t = time.perf_counter()
    fine, _ = paper_volume(refine=2, headings=32)
    t_vol = time.perf_counter() - t
    K2, ny2, nx2 = fine.shape
    s2, g2 = (2 * START[0], 2 * START[1], 0), (2 * GOAL[0], 2 * GOAL[1], 0)
    print(f"finer lattice {nx2} x {ny2} x K={K2} = {fine.size} states  (volume {t_vol * 1e3:.0f} ms)")
    for w in (0.0, 0.5, 1.0):
        p = plan_lattice(fine, s2, g2, w)
        t_nb = best_of(lambda: plan_lattice(fine, s2, g2, w), 5)
        line = f"  w={w:4.2f}: {t_nb * 1e3:7.1f} ms, {p.expanded} expanded, value {p.value:.2f}"
        if not args.quick and w == 0.5:
            t = time.perf_counter()
            ref_value, _ = heapq_astar(fine, s2, g2, w)
            t_ref = time.perf_counter() - t
            assert abs(p.value - ref_value) <= 1e-9 * max(1.0, ref_value)
            line += f"  (heapq {t_ref:.2f} s, ratio {t_ref / t_nb:.0f})"
        print(line)

    if not args.quick:
        t_imp, t_first = cold_compile_seconds()
        print(f"cold numba cache: import numba {t_imp:.2f} s, first plan_lattice call (compile) {t_first:.2f} s")


# --------------------------------------------------------------------------- pytest-benchmark

_VOLUME: dict[int, np.ndarray] = {}


def _paper(refine: int) -> np.ndarray:
    if refine not in _VOLUME:
        _VOLUME[refine] = paper_volume(refine, 16 * refine)[0]
    return _VOLUME[refine]


def test_plan_paper_lattice(benchmark):
    cost = _paper(1)
    plan_lattice(cost, START, GOAL, 0.5)
    benchmark(plan_lattice, cost, START, GOAL, 0.5)


def test_plan_finer_lattice(benchmark):
    cost = _paper(2)
    s2, g2 = (2 * START[0], 2 * START[1], 0), (2 * GOAL[0], 2 * GOAL[1], 0)
    plan_lattice(cost, s2, g2, 0.5)
    benchmark(plan_lattice, cost, s2, g2, 0.5)


def test_heapq_paper_lattice(benchmark):
    cost = _paper(1)
    benchmark.pedantic(heapq_astar, args=(cost, START, GOAL, 0.5), rounds=3)


if __name__ == "__main__":
    main()
