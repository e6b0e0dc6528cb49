"""Round 4 of the adversarial tests: concurrent reports, baselines of the wrong types, a
read-only install, and the surfaces least tested so far (sweeps, --set, recover)."""

import json
import threading

import pytest
from click.testing import CliRunner

from grc.cli.main import main
from grc.core.errors import GrcError

# ---------------------------------------------------------------- two reports into one folder


def test_two_reports_moving_into_one_folder_at_once_never_mix_their_files(tmp_path, monkeypatch):
    """Two ``grc report --force`` into one folder: report B moved all its files in while
    report A was half-way through moving its own, and the folder ended with B's first
    file beside A's others."""
    from grc.report import staging

    out = tmp_path / "report"
    out.mkdir()
    names = ["a.txt", "b.txt", "c.txt", "index.html"]
    real = staging._place
    a_half, b_done = threading.Event(), threading.Event()

    def place(stage, target, files):
        if threading.current_thread().name == "A":  # a slow mover: half, then wait for B
            real(stage, target, files[:1])
            a_half.set()
            b_done.wait(1.0)  # without a lock B finishes meanwhile; with one it cannot start
            real(stage, target, files[1:])
        else:
            real(stage, target, files)
            b_done.set()

    monkeypatch.setattr(staging, "_place", place)
    errors = []

    def report(who):
        try:
            if who == "B":
                a_half.wait(5)
            with staging.staged_folder(out, replace=True) as stage:
                for name in names:
                    (stage / name).write_text(who)
        except Exception as err:  # noqa: BLE001 - surfaced by the assertion below
            errors.append(err)

    threads = [threading.Thread(target=report, args=(w,), name=w) for w in "AB"]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    assert not errors
    contents = {(out / n).read_text() for n in names}
    assert len(contents) == 1, f"files of both reports: {sorted((n, (out / n).read_text()) for n in names)}"


def test_a_report_refused_after_waiting_for_a_stuck_mover_says_so_in_one_line(tmp_path, monkeypatch):
    """A holder that never lets go (a stopped process) is not waited for forever."""
    import fcntl
    import os

    from grc.report import staging

    out = tmp_path / "report"
    fd = os.open(tmp_path, os.O_RDONLY | os.O_DIRECTORY)
    fcntl.flock(fd, fcntl.LOCK_EX)
    monkeypatch.setattr(staging, "PLACE_WAIT_S", 0.05)
    try:
        with pytest.raises(GrcError) as err:
            with staging.staged_folder(out, replace=True) as stage:
                (stage / "index.html").write_text("x")
    finally:
        os.close(fd)
    assert err.value.exit_code == 2 and "another grc report" in str(err.value) and "\n" not in str(err.value)
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == []


# ---------------------------------------------------------------- baselines of the wrong types


def _baseline(tmp_path, edit):
    data = {
        "format": "grc-baseline/1", "scenario": "quick", "units": {"cost": "mm^2"},
        "controllers": {"open-loop": {"kind": "open_loop", "runs": 2, "complete": 2, "mean_total_cost": 10.0,
                                      "max_total_cost": 11.0, "passage_mean_cost": {"passage 1": 9.0}}}}
    edit(data)
    path = tmp_path / "base.json"
    path.write_text(json.dumps(data))
    return path


def _stats(data):
    return data["controllers"]["open-loop"]


@pytest.mark.parametrize("field, edit", [
    ("controllers.open-loop.kind", lambda d: _stats(d).update(kind=3)),
    ("controllers.open-loop.kind", lambda d: _stats(d).update(kind=["grc"])),
    ("controllers.open-loop.runs", lambda d: _stats(d).update(runs=2.5)),
    ("controllers.open-loop.runs", lambda d: _stats(d).update(runs=-1)),
    ("controllers.open-loop.complete", lambda d: _stats(d).update(complete=True)),
    ("controllers.open-loop.complete", lambda d: _stats(d).update(complete=3)),
    ("scenario", lambda d: d.update(scenario=7)),
    ("units", lambda d: d.update(units="mm^2")),
])
def test_a_baseline_field_of_the_wrong_type_is_refused_naming_it(tmp_path, field, edit):
    """``"kind": 3`` (and a fractional or negative count, a bool, a numeric scenario)
    was taken as a baseline and the check went on."""
    path = _baseline(tmp_path, edit)
    r = CliRunner().invoke(main, ["check", str(tmp_path / "logs"), "--baseline", str(path)])
    assert r.exit_code == 2, r.output
    assert field in r.output and str(path) in r.output and "Traceback" not in r.output
    assert len(r.output.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["base.json"]


def test_a_well_typed_baseline_still_reads(tmp_path):
    from grc.report import baseline

    assert baseline.read_baseline(_baseline(tmp_path, lambda d: None))["scenario"] == "quick"


# ---------------------------------------------------------------- a read-only install


def test_a_kernel_compiles_where_numba_has_nowhere_to_cache(monkeypatch):
    """A read-only install with a read-only HOME and no NUMBA_CACHE_DIR: numba's
    ``cache=True`` raised 'no locator available' and ``grc run`` died with a traceback."""
    from numba.core import caching

    from grc.core import jit

    monkeypatch.setattr(caching.CacheImpl, "_locator_classes", [])  # what a read-only install leaves numba

    def twice(x):
        return 2 * x

    assert jit.compiled(twice)()(21) == 42


def test_the_xpbd_kernels_load_where_numba_has_nowhere_to_cache():
    """The xpbd foam's kernels too (they were ``numba.njit(cache=True)`` at import, so
    ``backend.sim.model: xpbd`` died with 'no locator available' in a read-only install).
    A fresh interpreter: the modules must be imported, not found already loaded."""
    import subprocess
    import sys

    code = (
        "from numba.core import caching\n"
        "caching.CacheImpl._locator_classes = []\n"
        "import numpy as np\n"
        "from grc.backends.sim.xpbd import contact, constraints, solver\n"
        "square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])\n"
        "print(contact.in_polygon(0.5, 0.5, square), contact.in_polygon(2.0, 0.5, square))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["True", "False"]


def _read_only_runner(tmp_path):
    """A command prefix that runs with ``site`` (and HOME) read-only: a read-only bind
    mount as root (root ignores file modes), the file modes otherwise; None if neither."""
    import os
    import shutil
    import subprocess

    if os.geteuid() != 0:
        return []
    if shutil.which("unshare") is None or subprocess.run(["unshare", "--mount", "true"],
                                                         capture_output=True).returncode != 0:
        return None
    mounts = " && ".join(f"mount --bind {d} {d} && mount -o remount,bind,ro {d}"
                         for d in (tmp_path / "site", tmp_path / "home"))
    return ["unshare", "--mount", "sh", "-c", mounts + ' && exec "$0" "$@"']


def test_grc_run_works_from_a_read_only_install_without_a_numba_cache(tmp_path):
    """The same, end to end: ``grc run quick`` from an install and a HOME that cannot be
    written (the package copied as pip lays it out), NUMBA_CACHE_DIR unset."""
    import os
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    prefix = _read_only_runner(tmp_path)
    if prefix is None:
        pytest.skip("root without mount namespaces: cannot make a folder read-only")
    root = Path(__file__).resolve().parents[1]
    skip = shutil.ignore_patterns("__pycache__", "*.pyc")  # the layout pip installs, without any cache
    shutil.copytree(root / "grc", tmp_path / "site" / "grc", ignore=skip)
    for src, dst in (("cli", "cli"), ("scenarios", "scenarios")):
        shutil.copytree(root / src, tmp_path / "site" / "grc" / dst, ignore=skip)
    (tmp_path / "home").mkdir()
    for d in ("site", "home"):
        subprocess.run(["chmod", "-R", "a-w", str(tmp_path / d)], check=True)
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME")}
    env.update(HOME=str(tmp_path / "home"), PYTHONPATH=str(tmp_path / "site"))
    try:
        r = subprocess.run(prefix + [sys.executable, "-m", "grc", "run", "quick", "--runs", "1", "--controller",
                                     "open-loop", "--out", str(tmp_path / "logs"), "--quiet"],
                           env=env, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    finally:
        subprocess.run(["chmod", "-R", "u+w", str(tmp_path / "site"), str(tmp_path / "home")])
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert (tmp_path / "logs" / "quick" / "open-loop" / "run-000.mcap").is_file()
    assert not list((tmp_path / "site").rglob("*.nbi"))  # nothing was cached in the install


# ---------------------------------------------------------------- --set


def _show(*args):
    return CliRunner().invoke(main, ["scenarios", "show", *args])


@pytest.mark.parametrize("assignment", ["overrides=5", "overrides.x=1", "overrides[0]=1"])
def test_set_refuses_to_write_the_record_of_the_overrides(assignment):
    """``--set overrides=5`` crashed with a TypeError traceback; ``--set overrides.x=1``
    was taken and forged the record (``{x: 1, overrides.x: 1}``), which ``--resume``
    replays as ``--set x=1`` and then refuses as an unknown key."""
    r = _show("quick", "--set", assignment)
    assert r.exit_code == 2 and "overrides" in r.output and "record" in r.output, r.output
    assert r.exception is None or isinstance(r.exception, SystemExit)


def test_set_on_a_file_whose_own_overrides_is_not_a_mapping_names_the_field(tmp_path):
    from pathlib import Path

    src = (Path(__file__).resolve().parents[1] / "scenarios" / "quick.yaml").read_text()
    path = tmp_path / "q.yaml"
    path.write_text(src + "\noverrides: 5\n")
    r = _show(str(path), "--set", "perception.influence=0.004")
    assert r.exit_code == 2 and f"{path}: overrides: expected a mapping" in r.output, r.output
    assert not isinstance(r.exception, TypeError)


def test_set_an_item_of_an_absent_list_says_it_is_absent():
    """``--set perception[0]=1`` (no perception in the file) said 'no such item (the list
    has 0)': a list grc made up itself."""
    r = _show("quick", "--set", "perception[0]=1")
    assert r.exit_code == 2 and "perception: is not in the scenario" in r.output, r.output


def test_an_error_about_a_huge_value_is_one_short_line(tmp_path):
    """A 30,000-item list given to a number field was echoed whole: a 90 kB error line."""
    value = "[" + ", ".join(["1"] * 30000) + "]"
    r = _show("quick", "--set", f"perception.influence={value}")
    assert r.exit_code == 2 and "perception.influence" in r.output and "characters left out" in r.output
    assert len(r.output.strip().splitlines()) == 1 and len(r.output) < 1200


def test_an_error_naming_a_file_with_a_line_break_stays_one_line(tmp_path):
    r = CliRunner().invoke(main, ["report", str(tmp_path / "no\nsuch")])
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1 and "no\\nsuch" in r.output, r.output


# ---------------------------------------------------------------- Ctrl-C while workers start


def test_a_ctrl_c_that_reaches_a_starting_worker_is_a_stop_not_a_dead_pool():
    """A terminal's Ctrl-C reaches the pool's workers too; one still importing grc died of
    it (a KeyboardInterrupt traceback per worker) and the run said 'a worker process died
    (killed, or out of memory)'. Started under ``stop.held`` the worker keeps it until
    its initializer has installed the cooperative handler, and then it is a stop."""
    import os
    import signal

    from grc.run import stop, workers

    pool = workers.make_executor("process", 2)  # (one worker runs inline: no pool)
    try:
        with stop.held():
            future = pool.submit(stop.requested)
            for pid in list(pool._processes):  # at once: the worker has not even imported grc yet
                os.kill(pid, signal.SIGINT)
        assert future.result(timeout=60) is True
    finally:
        pool.shutdown(wait=True)


def test_run_jobs_submits_to_a_pool_with_sigint_held():
    """run_jobs is where a process pool starts its workers (in ``submit``)."""
    import signal
    from concurrent.futures import Future
    from types import SimpleNamespace

    from grc.run import experiment

    seen = []

    class Pool:
        def submit(self, fn, *args):
            seen.append(signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, []))
            f = Future()
            f.set_result({"status": "complete"})
            return f

    jobs = [SimpleNamespace(scenario=None, plan=None, task=SimpleNamespace(path=None)) for _ in range(3)]
    experiment.run_jobs(jobs, None, Pool(), lambda job, summary: None)
    assert seen == [True, True, True]
    assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, [])  # and let go after


# ---------------------------------------------------------------- sweeps


def test_a_huge_sweep_grid_is_refused_before_it_is_built():
    """Three axes of 1,000 values: points() built the 10^9-point product (the memory
    filled, no answer) before any limit was checked."""
    from grc.core.settings import FieldError
    from grc.run import sweep

    axes = tuple(f"experiment.controllers[{i}].alpha=" + ",".join(str(v) for v in range(1, 31)) for i in range(3))
    with pytest.raises(FieldError) as err:
        sweep.parse_grid(axes)
    assert "27,000 points (30 x 30 x 30)" in str(err.value) and "MAX_SWEEP_POINTS" in str(err.value)


RECORD = {"scenario": "quick", "keys": ["perception.influence"], "runs": 1,
          "points": [{"name": "p", "values": {"perception.influence": 0.005}, "experiment": "p/quick"}]}


@pytest.mark.parametrize("edit, needle", [
    ({"name": "../escape", "experiment": "../escape/quick"}, "points[0].name"),
    ({"name": "/tmp/escape"}, "points[0].name"),
    ({"name": ".."}, "points[0].name"),
    ({"name": ""}, "points[0].name"),
    ({"runs": -3}, "runs"),
    ({"runs": True}, "runs"),
    ({"runs": 2.5}, "runs"),
    ({"twin": True}, "share a name"),
])
def test_resume_refuses_a_sweep_record_that_would_leave_the_folder_or_run_nothing(tmp_path, edit, needle):
    """A sweep.json point named ``../escape`` made ``grc sweep --resume`` run that point
    into ``OUT/../escape`` (outside the sweep folder); ``"runs": -3`` resumed nothing and
    exited 0."""
    record = json.loads(json.dumps(RECORD))
    point = record["points"][0]
    if "runs" in edit:
        record["runs"] = edit["runs"]
    elif "twin" in edit:
        record["points"].append(dict(point, values={"perception.influence": 0.006}))
    else:
        point.update(edit)
    out = tmp_path / "sw"
    out.mkdir()
    (out / "sweep.json").write_text(json.dumps(record))
    r = CliRunner().invoke(main, ["sweep", "quick", "--out", str(out), "--resume", "--quiet"])
    assert r.exit_code == 2 and needle in r.output and "Traceback" not in r.output, r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sw"]
    assert sorted(p.name for p in out.iterdir()) == ["sweep.json"]


@pytest.fixture(scope="module")
def started_experiment(tmp_path_factory):
    """A small experiment folder of logs, with the options.json grc run writes."""
    from test_report import write_experiment

    exp = write_experiment(tmp_path_factory.mktemp("started"), runs=2, frames=False)
    names = sorted(p.name for p in exp.iterdir() if p.is_dir())
    (exp / "options.json").write_text(json.dumps({"runs": 2, "controllers": names, "seed": 0, "camera_every": 1,
                                                  "timeout": None, "backend": "sim", "backend_options": {}}))
    return exp


@pytest.mark.parametrize("damage", ["none", "controller folder", "one log", "unfinished log"])
def test_a_report_says_when_executions_the_folder_started_have_no_log(started_experiment, tmp_path, damage):
    """A sweep point (or any experiment) whose open-loop folder was deleted, or whose log
    was deleted or left as .part by a kill, was reported with exit 0 and no warning: the
    point's ratio column was just blank."""
    import shutil

    from grc import report

    exp = tmp_path / "quick"
    shutil.copytree(started_experiment, exp)
    victim = sorted(p.name for p in exp.iterdir() if p.is_dir())[0]
    if damage == "controller folder":
        shutil.rmtree(exp / victim)
    elif damage == "one log":
        (exp / victim / "run-001.mcap").unlink()
    elif damage == "unfinished log":
        (exp / victim / "run-001.mcap").rename(exp / victim / "run-001.mcap.part")
    warnings = report.load(exp).warnings
    if damage == "none":
        assert not warnings
        return
    lost = 2 if damage == "controller folder" else 1
    assert any(w.startswith(f"{victim}: {lost} of 2 executions") for w in warnings), warnings
    if damage == "one log":
        r = CliRunner().invoke(main, ["check", str(exp), "--baseline", str(tmp_path / "b.json"), "--update"])
        assert r.exit_code == 1 and f"{victim}: 1 of 2" in r.output and not (tmp_path / "b.json").exists()


def test_a_second_ctrl_c_in_a_worker_only_asks_again_for_the_stop():
    """In a worker the second SIGINT raised KeyboardInterrupt wherever it landed
    (unpickling its next task): the worker died with a traceback and broke the pool."""
    import os
    import signal

    from grc.run import stop

    previous = signal.getsignal(signal.SIGINT)
    try:
        stop.install()
        os.kill(os.getpid(), signal.SIGINT)
        try:
            os.kill(os.getpid(), signal.SIGINT)  # raised here, before
        except KeyboardInterrupt:
            pytest.fail("the second SIGINT raised KeyboardInterrupt in the worker")
        assert stop.requested()
    finally:
        signal.signal(signal.SIGINT, previous)
        stop.clear()


def test_closing_a_pool_whose_manager_thread_is_gone_leaves_no_worker(monkeypatch):
    """When the pool's manager thread has died (a worker killed under it), shutdown tells
    no idle worker to exit; it waited for work forever and grc's exit joined it: the
    command hung after Ctrl-C (reproduced with two SIGINTs 10 ms apart into grc sweep)."""
    import os

    from grc.run import workers

    pool = workers.make_executor("process", 2)
    pool.submit(os.getpid).result(timeout=60)  # the workers are up, idle
    processes = list(pool._processes.values())
    real = pool.shutdown
    monkeypatch.setattr(pool, "shutdown", lambda **kw: None)  # nobody tells them to exit
    try:
        workers.close(pool, grace_s=0.2)
        assert not any(p.is_alive() for p in processes)
    finally:
        for p in processes:
            if p.is_alive():
                p.kill()
        real(wait=True)


def test_ctrl_c_before_a_run_starts_is_exit_130_not_a_failure(monkeypatch):
    """Ctrl-C while grc loads or plans (before the run's own handler) printed click's
    'Aborted!' with exit 1, a failure; an interrupted run is 130."""
    from grc.cli import main as cli_main

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli_main, "load_scenario", interrupted)
    r = CliRunner().invoke(main, ["scenarios", "show", "quick"])
    assert r.exit_code == 130 and "interrupted" in r.output and "Aborted" not in r.output, r.output


def test_resume_with_another_grid_is_refused_not_ignored(tmp_path):
    """``grc sweep S --set K=OTHER --out X --resume`` resumed X's recorded grid, ignored
    the --set and reported success: the user believed the other values done."""
    from grc.run import sweep

    out = tmp_path / "sw"
    out.mkdir()
    text = json.dumps(RECORD)
    (out / "sweep.json").write_text(text)
    r = CliRunner().invoke(main, ["sweep", "quick", "--out", str(out), "--resume", "--quiet",
                                  "--set", "perception.influence=0.004"])
    assert r.exit_code == 2 and "not the one recorded" in r.output, r.output
    assert sorted(p.name for p in out.iterdir()) == ["sweep.json"] and (out / "sweep.json").read_text() == text
    recorded, _ = sweep.recorded_grid(out)
    assert sweep.same_points(sweep.points(sweep.parse_grid(("perception.influence=5e-3",))), recorded)


# ---------------------------------------------------------------- recover


@pytest.mark.parametrize("where", ["name too long", "file in the way"])
def test_recover_to_a_path_that_cannot_be_is_bad_input(tmp_path, where):
    """``grc logs recover X --out <300 characters>.mcap`` (or under a file) was exit 1, a
    failure, for what is bad input."""
    from test_report import write_experiment

    exp = write_experiment(tmp_path / "e", controllers=["open-loop"], runs=1, frames=False)
    log = next(exp.rglob("run-000.mcap"))
    part = tmp_path / "run-000.mcap.part"
    part.write_bytes(log.read_bytes()[: log.stat().st_size // 2])
    (tmp_path / "file").write_text("x")
    out = tmp_path / ("a" * 300 + ".mcap") if where == "name too long" else tmp_path / "file" / "r.mcap"
    r = CliRunner().invoke(main, ["logs", "recover", str(part), "--out", str(out)])
    assert r.exit_code == 2 and "cannot write recovered log" in r.output, r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["e", "file", "run-000.mcap.part"]


def test_resume_runs_a_point_the_sweep_never_reached_with_the_sweeps_options(tmp_path):
    """A sweep killed before it reached a point: --resume ran that point with all the
    scenario's controllers (not the --controller given) and with the first point's run
    count (sweep.json's runs), not the point's own ``experiment.runs``."""
    out = tmp_path / "sw"
    out.mkdir()
    record = {"scenario": "quick", "keys": ["experiment.runs"], "runs": 1,
              "points": [{"name": "experiment.runs-2", "values": {"experiment.runs": 2},
                          "experiment": "experiment.runs-2/quick"}],
              "options": {"runs": None, "controllers": ["open-loop"], "seed": None, "backend": None,
                          "camera_every": 0, "timeout": 600.0}}
    (out / "sweep.json").write_text(json.dumps(record))
    r = CliRunner().invoke(main, ["sweep", "quick", "--out", str(out), "--resume", "--quiet", "--workers", "1"])
    assert r.exit_code == 0, r.output
    exp = out / "experiment.runs-2" / "quick"
    assert sorted(p.name for p in exp.iterdir() if p.is_dir()) == ["open-loop"]
    assert sorted(p.name for p in (exp / "open-loop").iterdir()) == ["run-000.mcap", "run-001.mcap"]
    r = CliRunner().invoke(main, ["sweep", "quick", "--out", str(out), "--resume", "--runs", "3"])
    assert r.exit_code == 2 and "--runs 3 (started with the scenario's)" in r.output, r.output


@pytest.mark.parametrize("field", ["perception.influence", "camera.px_per_mm", "experiment.runs", "start"])
def test_an_integer_past_floats_range_is_refused_naming_the_field(field):
    """``--set perception.influence=1000...0`` (400 zeros) crashed with 'OverflowError:
    int too large to convert to float'."""
    huge = "1" + "0" * 400
    value = f"[0, 0, {huge}]" if field == "start" else huge
    r = _show("quick", "--set", f"{field}={value}")
    assert r.exit_code == 2 and field in r.output and not isinstance(r.exception, OverflowError), r.output
    assert len(r.output.strip().splitlines()) == 1


# ---------------------------------------------------------------- check --update


@pytest.mark.parametrize("trap", ["link at the temporary name", "fifo"])
def test_check_update_never_writes_through_a_link_or_over_a_fifo(tmp_path, trap):
    """``grc check --update``: a symlink at BASELINE.part made it overwrite the file the
    link named (the user's), and a FIFO at BASELINE was replaced by a regular file."""
    import os
    import stat

    from grc.core.errors import BaselineError
    from grc.report import baseline

    precious = tmp_path / "precious.txt"
    precious.write_text("mine\n")
    target = tmp_path / "base.json"
    if trap == "fifo":
        os.mkfifo(target)
    else:
        os.symlink(precious, tmp_path / "base.json.part")
    with pytest.raises(BaselineError) as err:
        baseline.write_baseline(target, {"format": baseline.BASELINE_FORMAT, "controllers": {}})
    assert err.value.exit_code == 2 and str(target) in str(err.value)
    assert precious.read_text() == "mine\n"
    if trap == "fifo":
        assert stat.S_ISFIFO(os.lstat(target).st_mode)
    else:
        assert (tmp_path / "base.json.part").is_symlink() and not os.path.lexists(target)


def test_a_sweep_over_the_scenario_name_records_each_points_own_folder(tmp_path):
    """``--set name=qa,qb``: sweep.json gave every point the first point's scenario
    folder (name-qb/qa), so ``grc report`` skipped every point but the first."""
    out = tmp_path / "sw"
    r = CliRunner().invoke(main, ["sweep", "quick", "--set", "name=qa,qb", "--runs", "1", "--controller", "open-loop",
                                  "--camera-every", "0", "--workers", "1", "--quiet", "--out", str(out)])
    assert r.exit_code == 0, r.output
    record = json.loads((out / "sweep.json").read_text())
    assert [p["experiment"] for p in record["points"]] == ["name-qa/qa", "name-qb/qb"]
    assert all((out / p["experiment"] / "open-loop" / "run-000.mcap").is_file() for p in record["points"])
