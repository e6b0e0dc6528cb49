"""Round 5 of the adversarial tests: the xpbd foam model's material values as a researcher
would set them, the earliest Ctrl-C, a second Ctrl-C inside a callback, and a log cut
inside its first chunk."""

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from grc.cli.main import main

# ---------------------------------------------------------------- material values out of range


def _run_quick(tmp_path, *sets, model="xpbd"):
    out = tmp_path / "logs"
    args = ["run", "quick", "--out", str(out), "--runs", "1", "--controller", "open-loop", "--quiet",
            "--workers", "1", "--camera-every", "0", "--set", f"backend.sim.model={model}"]
    for s in sets:
        args += ["--set", s]
    return CliRunner().invoke(main, args), out


@pytest.mark.parametrize("assignment, field", [
    # stiffness x E = inf: the pymunk lattice's step was 0 s, every execution aborted
    # with "ZeroDivisionError: float division by zero" (exit 1, logs written)
    ("materials.foam={stiffness: 1.0e+200, youngs_modulus: 1.0e+200}", "materials.foam.youngs_modulus"),
    # xpbd at 1e307 Pa: its numbers left floating point's range, a complete run with
    # another cost than at 1e30 (where the cost does not depend on E)
    ("materials.foam.youngs_modulus=1.0e+307", "materials.foam.youngs_modulus"),
    # at 5e-324 Pa: "a mesh vertex belongs to no triangle" and a RuntimeWarning on stderr
    ("materials.foam.youngs_modulus=5.0e-324", "materials.foam.youngs_modulus"),
    ("materials.foam.stiffness=1.0e-30", "materials.foam.youngs_modulus"),
    ("materials.foam.damping=1.0e+30", "materials.foam.damping"),
    # xpbd flung a vertex 258-319 mm at glue 3e4, 1e6, 1e8; a block 1e-9 m high likewise
    ("materials.foam.glue=3.0e+4", "materials.foam.glue"),
    ("backend.sim.xpbd_block_height=1.0e-9", "backend.sim.xpbd_block_height"),
])
def test_a_modulus_or_damping_no_foam_has_is_refused_naming_the_field(tmp_path, assignment, field):
    r, out = _run_quick(tmp_path, assignment)
    assert r.exit_code == 2, r.output
    assert field in r.output and "Traceback" not in r.output and len(r.output.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize("assignment", ["materials.foam.youngs_modulus=1.0e+30", "materials.foam.damping=1.0e+30"])
def test_the_pymunk_lattice_never_hangs_on_a_stiff_or_damped_material(assignment):
    """E = 1e30 Pa (or damping 1e30) made the lattice's step 1e-15 s: one move of
    quick.yaml never ended, and the execution timeout is checked between moves."""
    r = CliRunner().invoke(main, ["scenarios", "show", "quick", "--set", "backend.sim.model=pymunk",
                                  "--set", assignment])  # validation only: without the check, a run hangs
    assert r.exit_code == 2 and "Traceback" not in r.output, r.output


def test_a_stiffness_perturbation_past_the_range_names_the_perturbation(tmp_path):
    r, out = _run_quick(tmp_path, "perturbations[2].factor=1.0e+300")
    assert r.exit_code == 2, r.output
    assert "perturbations: op stiffness" in r.output and "'R'" in r.output and len(r.output.strip().splitlines()) == 1
    assert not out.exists()


def test_the_moduli_and_dampings_the_range_keeps_still_load():
    from grc.core.world import MAX_DAMPING, MAX_MODULUS, MIN_MODULUS, Material

    for kw in ({"youngs_modulus": MIN_MODULUS}, {"youngs_modulus": MAX_MODULUS}, {"damping": MAX_DAMPING},
               {"stiffness": 2.0, "youngs_modulus": MAX_MODULUS / 2}, {"youngs_modulus": 30e3}):
        Material(**kw)


@pytest.mark.parametrize("field, value", [
    ("max_speed", "1.0e-9"), ("max_turn_rate", "1.0e-9"), ("xpbd_substep", "1.0e-9"),
    ("xpbd_max_travel", "1.0e-9"), ("xpbd_settle_steps", "1000000000"),
])
def test_motion_so_slow_or_fine_that_one_move_never_ends_is_refused(field, value):
    """Each of these, set with --set, hung ``grc run quick`` in its first move (killed
    after 120 s): a move is simulated to its end, the execution timeout is checked
    between moves. Validation only here: without the bound the run hangs."""
    r = CliRunner().invoke(main, ["scenarios", "show", "quick", "--set", "backend.sim.model=xpbd",
                                  "--set", f"backend.sim.{field}={value}"])
    assert r.exit_code == 2 and f"backend.sim.{field}" in r.output and "Traceback" not in r.output, r.output
    assert len(r.output.strip().splitlines()) == 1


def test_the_slowest_motion_the_bounds_keep_still_loads():
    from grc.backends.sim import settings as ss

    ss.SimSettings(max_speed=ss.MIN_SPEED, max_turn_rate=ss.MIN_TURN_RATE, xpbd_substep=ss.MIN_XPBD_SUBSTEP,
                   xpbd_max_travel=ss.MIN_XPBD_TRAVEL, xpbd_settle_steps=ss.MAX_XPBD_SETTLE_STEPS)


# ---------------------------------------------------------------- Ctrl-C while grc loads


def test_the_console_script_starts_at_the_early_sigint_entry_point():
    import tomllib
    from pathlib import Path

    project = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())["project"]
    assert project["scripts"]["grc"] == "grc.cli.entry:main"


def test_a_ctrl_c_while_grc_imports_its_commands_is_one_line_and_130():
    """A Ctrl-C in the first ~0.3 s of ``grc run`` (while ``grc.cli.main`` imported
    click and the commands) printed Python's traceback and exited 1 or died of SIGINT.
    Here it lands exactly there: as ``grc.cli.main`` imports click."""
    import subprocess
    import sys

    code = (
        "import builtins, os, signal, sys\n"
        "real = builtins.__import__\n"
        "def imp(name, *a, **k):\n"
        "    if name == 'click':\n"
        "        os.kill(os.getpid(), signal.SIGINT)\n"
        "    return real(name, *a, **k)\n"
        "builtins.__import__ = imp\n"
        "sys.argv = ['grc', 'scenarios', 'list']\n"
        "from grc.cli.entry import main\n"
        "sys.exit(main())\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 130 and p.stderr.strip() == "interrupted", (p.returncode, p.stderr)
    assert p.stdout == ""


def test_a_command_gets_python_s_sigint_handling_back(tmp_path):
    """Once a command starts, Ctrl-C is ``KeyboardInterrupt`` again (the run's own
    handling, "interrupted: complete logs are kept", needs it)."""
    import signal

    from grc.cli import entry

    seen = []
    previous = signal.getsignal(signal.SIGINT)
    try:
        entry.install()
        assert signal.getsignal(signal.SIGINT) is entry._early_sigint
        r = CliRunner().invoke(main, ["scenarios", "list"])
        seen.append(signal.getsignal(signal.SIGINT))
    finally:
        signal.signal(signal.SIGINT, previous)
    assert r.exit_code == 0, r.output
    assert seen == [signal.default_int_handler]


# ---------------------------------------------------------------- a second Ctrl-C in a callback


def _ctypes_callback_raising(exc):
    import ctypes

    def callback():
        raise exc

    return ctypes.CFUNCTYPE(None)(callback)


def test_a_second_ctrl_c_inside_a_c_callback_is_not_printed_and_still_stops(capfd):
    """The run's second Ctrl-C raises wherever Python is; inside a C callback (ctypes,
    cffi, numba cfunc) it cannot propagate: Python printed "Exception ignored on calling
    ctypes callback function ... KeyboardInterrupt" and the run went on."""
    import sys

    from grc.run import stop

    with stop.on_sigint():
        _ctypes_callback_raising(KeyboardInterrupt)()
        assert stop.requested()
        with pytest.raises(KeyboardInterrupt):
            stop.check()
        sys.stderr.flush()
    assert "Exception ignored" not in capfd.readouterr().err


def test_other_exceptions_in_callbacks_still_reach_the_previous_hook(monkeypatch):
    import sys

    from grc.run import stop

    seen = []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: seen.append(type(u.exc_value)))
    with stop.on_sigint():
        _ctypes_callback_raising(ValueError("x"))()
        assert not stop.requested()
    assert seen == [ValueError]
    _ctypes_callback_raising(KeyboardInterrupt)()  # outside a run: Python's (here the previous) hook again
    assert seen == [ValueError, KeyboardInterrupt]


# ---------------------------------------------------------------- foam on foam, the start on foam


def _quick_data():
    import yaml

    from grc.scenario.load import resolve_path

    return yaml.safe_load(resolve_path("quick").read_text())


def _run_data(tmp_path, data):
    import yaml

    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / "logs"
    r = CliRunner().invoke(main, ["run", str(path), "--out", str(out), "--runs", "1", "--quiet", "--workers", "1",
                                  "--controller", "open-loop", "--set", "backend.sim.model=xpbd"])
    return r, out


@pytest.mark.parametrize("block, needle", [
    # Over the robot's start: the xpbd reset flung a vertex 258 mm (abort), or, with another
    # seed, the run completed on foam pushed aside before its reference frames.
    ({"name": "S", "rect": [0.100, 0.010, 0.040, 0.040]}, "start: the robot at"),
    # Round the whole robot: "a vertex of block 2 is 3163.5 mm from rest" at t = 0.
    ({"name": "S", "rect": [0.050, 0.000, 0.140, 0.080]}, "overlaps foam block 'S'"),
    # Over block L: pushed apart at reset, a silent run.
    ({"name": "O", "rect": [0.050, 0.100, 0.140, 0.040]}, "blocks: blocks 'L' and 'O' overlap"),
    # L twice: "the camera sees 8940 mm^2 of foam where the model has 4845 mm^2: segmentation failed".
    ({"name": "L2", "rect": [0.000, 0.090, 0.075, 0.060]}, "blocks 'L' and 'L2' overlap by 4500 mm^2"),
])
def test_foam_over_the_start_or_over_other_foam_is_refused_naming_it(tmp_path, block, needle):
    data = _quick_data()
    data["blocks"].append(block)
    r, out = _run_data(tmp_path, data)
    assert r.exit_code == 2 and needle in r.output and "Traceback" not in r.output, r.output
    assert len(r.output.strip().splitlines()) == 1 and not out.exists()


def test_a_perturbation_that_pushes_a_block_into_another_is_refused():
    from grc.backends import scenario_from_data

    data = _quick_data()
    data["perturbations"] = [{"op": "offset", "blocks": ["L"], "by": [0.1, 0.0]}]
    with pytest.raises(Exception) as err:
        scenario_from_data(data)
    assert "perturbations: blocks 'L' and 'R' after the perturbations overlap" in str(err.value)


def test_blocks_that_only_touch_and_a_start_flush_with_foam_still_load():
    from grc.backends import scenario_from_data

    data = _quick_data()
    data["perturbations"] = []
    data["blocks"].append({"name": "M", "rect": [0.075, 0.090, 0.020, 0.060]})  # flush with L's right side
    data["blocks"].append({"name": "F", "rect": [0.145, 0.030, 0.020, 0.020]})  # flush with the robot's right side
    data["start"] = [0.120, 0.030, 0.0]  # the robot at x 0.065-0.145, its top edge at y = 0.090, L's lower edge
    scenario_from_data(data)


# ---------------------------------------------------------------- a log cut inside its first chunk


def test_recover_says_a_log_cut_inside_its_first_chunk_cannot_be_decoded(tmp_path):
    """A ``.part`` cut inside the chunk that holds its first messages (schemas, channels,
    ``/grc/meta``; a copy cut short, a full disk) said "no message was written before it
    ended", which is not what happened. Nothing can be recovered from it (a zstd block
    decodes only whole, and its first message is the one cut): it says so."""
    from test_logs import write_run

    from grc.logs import mcapio

    whole = tmp_path / "run-000.mcap"
    write_run(whole, n_steps=3)
    data = whole.read_bytes()
    first = mcapio.complete_prefix(data[:60])  # the header record ends here; the first chunk follows
    cut = tmp_path / "cut" / "run-000.mcap.part"
    cut.parent.mkdir()
    cut.write_bytes(data[: first + 2000])
    r = CliRunner().invoke(main, ["logs", "recover", str(cut)])
    assert r.exit_code == 2, r.output
    assert "nothing to recover (it ends 2000 bytes into the" in r.output and "cannot be decoded" in r.output
    assert len(r.output.strip().splitlines()) == 1
    assert sorted(p.name for p in cut.parent.iterdir()) == ["run-000.mcap.part"]


def _rect_overlap(a, b):
    """Exact overlap area of two ``[x0, y0, w, h]`` rectangles."""
    w = min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0])
    h = min(a[1] + a[3], b[1] + b[3]) - max(a[1], b[1])
    return max(w, 0.0) * max(h, 0.0)


_coord = st.floats(0.0, 0.1, allow_nan=False).map(lambda v: round(v, 4))
_size = st.floats(0.001, 0.1, allow_nan=False).map(lambda v: round(v, 4))
_rect = st.tuples(_coord, _coord, _size, _size)


@settings(max_examples=60, deadline=None)
@given(a=_rect, b=_rect)
def test_two_blocks_are_refused_exactly_when_they_overlap(a, b):
    """The overlap check against the exact area of two rectangles (touching, nested,
    crossing, apart); the L-shaped paper robot, concave, against a rectangle too."""
    import importlib

    from grc.core.geometry import rect_polygon
    from grc.core.settings import FieldError
    from grc.core.world import Block, Material, World

    load = importlib.import_module("grc.scenario.load")
    world = World(0.3, 0.3, 0.005, (Block("A", rect_polygon(*a), "foam"), Block("B", rect_polygon(*b), "foam")),
                  {"foam": Material()})
    area = _rect_overlap(a, b)
    try:
        load._check_apart(world, "blocks", "")
        refused = False
    except FieldError:
        refused = True
    assert refused == (area > load.OVERLAP_TOLERANCE + 1e-12) or abs(area - load.OVERLAP_TOLERANCE) < 1e-9
    # the robot: the paper's L, an 8 cm square less its top-right 4 cm quadrant, at b's corner
    footprint = np.array([[-0.055, -0.02], [0.025, -0.02], [0.025, 0.06], [-0.015, 0.06], [-0.015, 0.02],
                          [-0.055, 0.02]])
    start = np.array([b[0], b[1], 0.0])
    pieces = [(start[0] - 0.055, start[1] - 0.02, 0.08, 0.04), (start[0] - 0.015, start[1] + 0.02, 0.04, 0.04)]
    area = sum(_rect_overlap(a, p) for p in pieces)
    one = World(0.3, 0.3, 0.005, (Block("A", rect_polygon(*a), "foam"),), {"foam": Material()})
    try:
        load._check_clear_start(start, footprint, one, "")
        refused = False
    except FieldError:
        refused = True
    assert refused == (area > load.OVERLAP_TOLERANCE + 1e-12) or abs(area - load.OVERLAP_TOLERANCE) < 1e-9


# ---------------------------------------------------------------- the engine's limit hit mid-move


def test_a_vertex_flung_past_the_engines_own_limit_mid_move_is_named_as_the_guards_name_it(tmp_path):
    """The engine's displacement limit (10x ``xpbd_max_displacement``) fires inside a
    move, before the backend's guards: the abort said "a vertex of block 5 is 9978.3 mm
    from rest (max_displacement 2000 mm)" (deep.yaml at xpbd_spacing 0.002), a block
    index and a limit the user never set. Reproduced with a 0.1 mm limit on quick."""
    from grc.logs import reader

    r, out = _run_quick(tmp_path, "backend.sim.xpbd_max_displacement=0.0001")
    assert r.exit_code == 1, r.output
    reason = reader.read_summary(next(out.rglob("run-000.mcap")))["reason"]
    assert "xpbd_max_displacement" in reason and ("block 'L'" in reason or "block 'R'" in reason), reason


# ---------------------------------------------------------------- a robot too thin for the camera


def _robot(width, length=0.08):
    return f"robot.footprint=[[{-length / 2}, {-width / 2}], [{length / 2}, {-width / 2}], " \
           f"[{length / 2}, {width / 2}], [{-length / 2}, {width / 2}]]"


@pytest.mark.parametrize("width, length", [(0.0004, 0.08), (0.0015, 0.08), (0.001, 0.001)])
def test_a_robot_too_thin_for_the_camera_is_refused(tmp_path, width, length):
    """An 80 x 0.4 mm robot (or 1.5 mm, or a 1 mm square) at 1 px/mm has no flat pixel:
    the camera never learnt its colour and read it as foam, -79 mm^2 a state of cost
    without touching any foam, a complete run of garbage."""
    r, out = _run_quick(tmp_path, _robot(width, length))
    assert r.exit_code == 2 and "robot.footprint" in r.output and "pixels across" in r.output, r.output
    assert len(r.output.strip().splitlines()) == 1 and not out.exists()


def test_a_robot_a_few_pixels_across_or_a_finer_camera_still_loads():
    for sets in ([_robot(0.003)], [_robot(0.0015), "camera.px_per_mm=4.0"]):
        args = ["scenarios", "show", "quick"] + [a for s in sets for a in ("--set", s)]
        r = CliRunner().invoke(main, args)
        assert r.exit_code == 0, r.output


def test_foam_too_thin_for_the_camera_is_refused_naming_the_block(tmp_path):
    """A 75 x 1 mm block at 1 px/mm is sub-pixel to the camera: its pixel noise read as
    cost (a 200 x 1 mm block: -230 mm^2 at the first state, before any contact)."""
    r, out = _run_quick(tmp_path, "blocks[0].rect=[0.0, 0.09, 0.075, 0.001]")
    assert r.exit_code == 2 and "blocks" in r.output and "'L'" in r.output and "pixels across" in r.output, r.output
    assert len(r.output.strip().splitlines()) == 1 and not out.exists()


def test_foam_a_few_pixels_across_or_under_a_finer_camera_still_loads():
    for sets in (["blocks[0].rect=[0.0, 0.09, 0.075, 0.003]"],
                 ["blocks[0].rect=[0.0, 0.09, 0.075, 0.001]", "camera.px_per_mm=4.0"]):
        r = CliRunner().invoke(main, ["scenarios", "show", "quick"] + [a for s in sets for a in ("--set", s)])
        assert r.exit_code == 0, r.output


def test_a_vertex_given_twice_is_named_as_such(tmp_path):
    """A block with a vertex repeated was refused as "its edges cross", which it has not."""
    r, out = _run_quick(tmp_path, "blocks[0]={name: L, polygon: [[0.0, 0.09], [0.075, 0.09], [0.075, 0.09], "
                                  "[0.075, 0.15], [0.0, 0.15]]}")
    assert r.exit_code == 2 and "blocks[0]" in r.output and "repeats vertex 1" in r.output, r.output
    assert "edges cross" not in r.output and not out.exists()
