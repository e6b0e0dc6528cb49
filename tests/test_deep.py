"""The xpbd foam model in the sim backend (``backend.sim.model: xpbd``): wiring, materials
with units, guards, deep pushes through the backend, physics checks. The engine's own
tests are tests/test_xpbd.py."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from grc.cli.main import main

from grc.backends import load_scenario as load
from grc.backends import make_backend
from grc.backends.check import check_backend
from grc.backends.sim.backend import SimBackend
from grc.backends.sim.xpbd.mesh import signed_area
from grc.backends.sim.xpbd_foam import foam_material
from grc.core.errors import BackendError
from grc.core.world import Material
from grc.logs import read_run, summaries

ROOT = Path(__file__).resolve().parents[1]
QUICK = ROOT / "scenarios" / "quick.yaml"
STILL = (0.0, 0.0, 0.0)


def _with_materials(scenario, **fields):
    """``scenario`` with every material of its real world changed by ``fields``."""
    real = scenario.real
    return replace(scenario, real=replace(real, materials={k: replace(m, **fields) for k, m in real.materials.items()}))


def _scenario_file(tmp_path: Path, source: Path, **sim) -> Path:
    data = yaml.safe_load(source.read_text())
    data.setdefault("backend", {"name": "sim"})
    data["backend"]["sim"] = {**data["backend"].get("sim", {}), **sim}
    out = tmp_path / source.name
    out.write_text(yaml.safe_dump(data))
    return out


# --------------------------------------------------------------------------- wiring


def test_check_backend_passes_xpbd():
    scenario = load(QUICK)
    assert check_backend(make_backend("sim", scenario, model="xpbd"), scenario) == []


def test_xpbd_frames_draw_each_block_from_its_boundary_loop():
    scenario = load(QUICK)
    backend = SimBackend(scenario, model="xpbd", actuator_noise_std=STILL)
    first = backend.reset(0)
    assert first.truth["compressed_mm2"] == pytest.approx(0.0, abs=1e-6)
    foam = np.all(np.abs(first.image.astype(int) - scenario.camera.foam_bgr) < 40, axis=2).sum()
    area = sum(backend._foam.area)  # mm^2 at 1 px/mm
    assert foam == pytest.approx(area, rel=0.02)
    for y in np.arange(0.03, 0.12, 0.005):  # into the narrowed, offset gap: a one-sided dent
        backend.move_to([0.12, y, 0.0])
    frame = backend.capture()
    t = frame.truth
    assert t["penetration_mm2"] > 300 and t["compressed_mm2"] > 150
    assert t["inverted_triangles"] == 0 and t["max_displacement_m"] > 0.005
    seen = np.all(np.abs(frame.image.astype(int) - scenario.camera.foam_bgr) < 40, axis=2).sum()
    # The camera loses what the outlines lost, within a pixel row round the dent (here
    # 594 px against 596 mm^2; the default camera margin keeps block L's shifted side in
    # view, at margin 0 it lost 616 px against 472 mm^2).
    assert abs((foam - seen) - t["compressed_mm2"]) < 0.01 * area


def test_quick_scenario_runs_with_xpbd_through_the_cli(tmp_path):
    path = _scenario_file(tmp_path, QUICK, model="xpbd")
    out = tmp_path / "logs"
    r = CliRunner().invoke(main, ["run", str(path), "--runs", "1", "--out", str(out), "--quiet", "--workers", "1",
                                  "--controller", "open-loop", "--controller", "grc-one-step"])
    assert r.exit_code == 0, r.output
    runs = sorted(out.rglob("run-*.mcap"))
    assert len(runs) == 2
    for p in runs:
        log = read_run(p)
        assert log.summary["status"] == "complete", log.summary
        assert log.meta["scenario"]["backend"]["sim"]["model"] == "xpbd"
        assert len(log.steps) == log.summary["steps"] > 10
        assert log.summary["total_cost"] == pytest.approx(sum(s["cost"] for s in log.steps), rel=1e-6)
    table = summaries(out)
    assert len(table) == 2


# --------------------------------------------------------------------------- materials


def test_stiffness_multiplies_youngs_modulus():
    a = foam_material(Material(stiffness=2.0, youngs_modulus=30e3, poisson_ratio=0.2, damping=3.0, friction=0.1))
    assert a.youngs_modulus == 60e3 and a.poisson_ratio == 0.2 and a.friction == 0.1
    assert a.damping == pytest.approx(0.3)
    assert foam_material(Material(damping=50.0)).damping == 0.9  # capped


def _push(scenario, depth_mm: float, **options) -> SimBackend:
    """The quick scenario's robot driven straight up at x = 0.04 into block L's lower face."""
    backend = SimBackend(scenario, model="xpbd", actuator_noise_std=STILL, **options)
    backend.reset(0)
    face = float(np.min(scenario.real.block("L").polygon[:, 1]))
    for y in np.arange(face - 0.065, face - 0.06 + depth_mm / 1e3 + 1e-9, 0.005):
        backend.move_to([0.04, y, 0.0])
    return backend


def test_the_same_modulus_two_ways_is_the_same_foam():
    scenario = load(QUICK)
    a = _push(_with_materials(scenario, stiffness=2.0, youngs_modulus=30e3), 15)
    b = _push(_with_materials(scenario, stiffness=1.0, youngs_modulus=60e3), 15)
    np.testing.assert_array_equal(a._engine.positions(), b._engine.positions())


def test_a_stiffer_foam_pushes_back_harder_and_dents_the_same():
    scenario = load(QUICK)
    soft = _push(_with_materials(scenario, youngs_modulus=30e3), 15)
    hard = _push(_with_materials(scenario, youngs_modulus=90e3), 15)
    f_soft = np.linalg.norm(soft._engine.foam.reaction_force())
    f_hard = np.linalg.norm(hard._engine.foam.reaction_force())
    assert 2.0 < f_hard / f_soft < 4.0  # linear in E (the glue scales with mu too)
    # What the camera measures is set by the footprint, not by E.
    assert hard.capture().truth["compressed_mm2"] == pytest.approx(soft.capture().truth["compressed_mm2"], rel=0.2)


@pytest.mark.parametrize("field, value, message", [
    ("youngs_modulus", 0.0, "youngs_modulus"),
    ("poisson_ratio", 0.5, "poisson_ratio"),
    ("friction", -0.1, "friction"),
    ("glue", -1.0, "glue"),
])
def test_bad_material_fields_are_refused(tmp_path, field, value, message):
    data = yaml.safe_load(QUICK.read_text())
    data["materials"]["foam"][field] = value
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    r = CliRunner().invoke(main, ["scenarios", "validate", str(path)])
    assert r.exit_code == 2 and message in r.output and "Traceback" not in r.output


# --------------------------------------------------------------------------- guards


def test_displacement_guard_names_the_block():
    with pytest.raises(BackendError, match=r"block 'L' is \d+ mm from rest \(xpbd_max_displacement 5 mm\)"):
        _push(load(QUICK), 25, xpbd_max_displacement=0.005)


def test_tunnel_guard_names_the_block():
    backend = _push(load(QUICK), 10)
    engine = backend._engine
    robot_centre = engine.pose()[:2] + np.array([0.0, 10.0])  # inside the L's arm
    i = int(np.argmin(np.linalg.norm(engine.foam.rest - robot_centre, axis=1)))
    engine.foam._x[i] = robot_centre
    with pytest.raises(BackendError, match=r"block 'L' is [\d.]+ mm inside the robot .*tunnelled"):
        engine._check()


def test_fold_guard_fires_only_away_from_the_robot():
    backend = _push(load(QUICK), 10)
    engine = backend._engine
    f = engine.foam
    far = int(np.argmax(f.rest[:, 0] * (f.block == 1)))  # block R's far corner, away from the robot
    tri = np.flatnonzero(np.any(f.triangles == far, axis=1))[0]
    a, b, c = f.triangles[tri]
    f._x[a], f._x[b] = f._x[b].copy(), f._x[a].copy()  # swap two corners: inverted
    assert not f._awake[1]  # a sleeping block is exactly at rest: the guards skip it
    engine._check()
    f._awake[1] = True
    with pytest.raises(BackendError, match=r"stayed folded in block\(s\) 'R'"):
        engine._check()
    engine.settings = replace(engine.settings, xpbd_fold_check=False)
    engine._check()


# --------------------------------------------------------------------------- range


def test_deep_scenario_completes_end_to_end(tmp_path):
    """scenarios/deep.yaml (gap C1-C2 of 15 mm: 32.5 mm crushed a side) completes open
    loop, the deepest controller, and its logs read back."""
    out = tmp_path / "logs"
    r = CliRunner().invoke(main, ["run", str(ROOT / "scenarios" / "deep.yaml"), "--runs", "1", "--out", str(out),
                                  "--quiet", "--workers", "1", "--controller", "open-loop"])
    assert r.exit_code == 0, r.output
    (run,) = sorted(out.rglob("run-*.mcap"))
    log = read_run(run)
    assert log.summary["status"] == "complete", log.summary["reason"]
    assert log.summary["peak_penetration"] > 0.03  # m: it did crush past 30 mm


# --------------------------------------------------------------------------- physics


def camera_and_truth(scenario, states, seed: int = 3, model: str = "xpbd", **options):
    """Per state: the cost the camera measures (reference foam pixels minus foam pixels
    now, mm^2 at 1 px/mm), ``compressed_mm2`` and ``penetration_mm2``."""
    backend = SimBackend(scenario, model=model, **options)
    colour = scenario.camera.foam_bgr
    foam = lambda image: int((np.abs(image.astype(np.int32) - np.array(colour)).sum(axis=2) < 40).sum())  # noqa: E731
    reference = foam(backend.reset(seed).image)
    cam, compressed, pen = [], [], []
    for state in states:
        backend.move_to(state)
        frame = backend.capture()
        cam.append(reference - foam(frame.image))
        compressed.append(frame.truth["compressed_mm2"])
        pen.append(frame.truth["penetration_mm2"])
    return np.array(cam, float), np.array(compressed), np.array(pen)


CORRELATION_PATH = [[0.12, y, 0.0] for y in np.arange(0.03, 0.2, 0.005)]  # the quick gap, open loop


def test_camera_cost_follows_the_foam_per_state():
    """The per-state cost the camera measures follows the foam's deformation on a short
    path (the quick scenario's narrowed gap, open loop) and comes back with it."""
    cam, compressed, pen = camera_and_truth(load(QUICK), CORRELATION_PATH)
    assert compressed.max() > 300 and abs(compressed[-1]) < 20  # it dented and recovered
    # The criterion; measured 0.9987 with the default camera margin (20 mm),
    # 0.940 at margin 0, where block L shifts out of view (the test below).
    assert np.corrcoef(cam, compressed)[0, 1] >= 0.99
    assert np.corrcoef(cam, pen)[0, 1] >= 0.8  # measured 0.93: carried foam is not compressed


def clip_to_box(polygon: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman: the part of ``polygon (k, 2)`` inside the box ``[lo, hi]`` (a
    convex window, so a concave polygon clips correctly by area)."""
    out = np.asarray(polygon, float)
    for d in (0, 1):
        for sign, limit in ((1.0, lo[d]), (-1.0, hi[d])):
            if not len(out):
                return out
            points, out = out, []
            for p, q in zip(points, np.roll(points, -1, axis=0)):
                p_in, q_in = sign * (p[d] - limit) >= 0, sign * (q[d] - limit) >= 0
                if p_in:
                    out.append(p)
                if p_in != q_in:
                    out.append(p + (limit - p[d]) / (q[d] - p[d]) * (q - p))
            out = np.array(out).reshape(-1, 2)
    return out


def test_camera_versus_the_foam_in_view_reaches_099():
    """The camera measures the foam it sees: per state its cost correlates >= 0.99 with
    the area lost inside the image (the blocks' outlines clipped to the map; measured
    0.9993). Against ``compressed_mm2``, which also counts foam outside the image, 0.940:
    block L, whose rest outline reaches the map's edge, pushed 23 mm at its side,
    shifts past it (up to 15.9 mm), where no camera pixel sees it at
    ``camera.margin: 0``, which this test sets (the default 20 mm keeps it in view: the
    test above). The bonded glue's
    force is capped (``FoamMaterial.glue_strain``): beyond a 10 mm mean displacement it
    holds no harder, so a deep push still shifts a block (uncapped: 9.4 mm, 0.977; the
    glue before, a third and linear: 18 mm, 0.86). (Not a fold: the outlines do not
    cross themselves on this path.)"""
    scenario = load(QUICK)
    scenario = replace(scenario, camera=replace(scenario.camera, margin=0.0))  # the map only: see the docstring
    backend = SimBackend(scenario, model="xpbd")
    colour = np.array(scenario.camera.foam_bgr)
    foam = lambda image: int((np.abs(image.astype(np.int32) - colour).sum(axis=2) < 40).sum())
    engine = backend._engine.foam
    lo, hi = np.zeros(2), np.array([scenario.real.width, scenario.real.height]) * 1e3
    in_view = lambda x: sum(signed_area(clip_to_box(x[loop], lo, hi)) for loop in engine.boundary_loops)
    reference, area0 = foam(backend.reset(3).image), in_view(engine.rest)
    cam, seen, compressed, past = [], [], [], 0.0
    for state in CORRELATION_PATH:
        backend.move_to(state)
        frame = backend.capture()
        cam.append(reference - foam(frame.image))
        seen.append(area0 - in_view(engine.positions()))
        compressed.append(frame.truth["compressed_mm2"])
        past = max(past, -float(engine.positions()[engine.boundary_loops[0], 0].min()))
    assert max(seen) > 300  # it dented
    assert np.corrcoef(cam, seen)[0, 1] >= 0.99
    assert np.corrcoef(cam, compressed)[0, 1] < 0.97  # the off-image foam, as the docstring says
    assert past > 5.0  # block L past the map's edge (x = 0)


@pytest.mark.parametrize("name", ["quick", "paper", "deep"])
def test_camera_versus_truth_on_the_planned_paths_reaches_099(name):
    """The issue's criterion: the planner's path open loop, per state, camera cost
    against ``compressed_mm2`` (measured 0.998 quick, 0.998 paper, 0.9997 deep; pymunk
    0.998 on paper). Foam a push shifts past the map's edge (quick's block L, 5 mm on
    this path) stays inside the default camera margin (at ``camera.margin: 0``: 0.961,
    0.998, 0.9988)."""
    from grc.plan import plan_scenario

    scenario = load(ROOT / "scenarios" / f"{name}.yaml")
    states = np.asarray(plan_scenario(scenario).states, dtype=float)[1:]
    cam, compressed, _ = camera_and_truth(scenario, states)
    assert compressed.max() > 500
    assert np.corrcoef(cam, compressed)[0, 1] >= 0.99


def test_energy_does_not_grow_at_rest():
    backend = _push(load(QUICK), 20)
    foam = backend._engine.foam
    pose = backend._engine.pose()
    energies = [foam.energy()]
    for _ in range(30):  # the robot held still: the foam only settles
        backend.move_to([pose[0] / 1e3, pose[1] / 1e3, pose[2]])
        energies.append(foam.energy())
    e = np.array(energies)
    assert e[0] > 0.01  # J: a real dent
    assert np.all(np.diff(e) <= 1e-6 + 1e-3 * e[:-1])
    assert e[-1] <= e[0]


@pytest.mark.parametrize("field, value", [
    ("xpbd_spacing", 0.001), ("xpbd_substep", 0.0), ("xpbd_max_travel", 0.006), ("xpbd_iterations", 0),
    ("xpbd_settle_steps", -1), ("xpbd_max_displacement", 0.0), ("xpbd_max_tunnel", -0.001), ("model", "mujoco"),
])
def test_bad_xpbd_settings_are_refused(tmp_path, field, value):
    path = _scenario_file(tmp_path, QUICK, **{field: value})
    r = CliRunner().invoke(main, ["scenarios", "validate", str(path)])
    assert r.exit_code == 2 and field in r.output and "Traceback" not in r.output


@pytest.mark.parametrize("max_speed", [0.005, 0.02, 0.1])
def test_the_robot_moves_at_the_bounded_speed(max_speed):
    """A 10 mm move takes at least 10 mm / max_speed (plus the settle substeps), and no
    less than the 1 mm per 20 ms substep contact needs (50 mm/s)."""
    backend = SimBackend(load(QUICK), model="xpbd", actuator_noise_std=STILL, max_speed=max_speed)
    backend.reset(0)
    x, y, theta = backend._engine.pose()
    t0 = backend._t
    backend.move_to([x / 1e3, y / 1e3 + 0.01, theta])
    moving = backend._t - t0 - backend.settings.xpbd_settle_steps * backend.settings.xpbd_substep
    assert moving >= 0.01 / max_speed - 1e-9
    assert moving >= 0.01 / 0.05 - 1e-9
    assert moving <= max(0.01 / max_speed, 0.2) + backend.dt + backend.settings.xpbd_substep
