"""Kills, concurrent writers, resume, disk faults and remote executors (issue 12)."""

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from grc import logs
from grc.backends import load_scenario
from grc.backends.sim.settings import SimSettings
from grc.cli.main import main
from grc.run import experiment, folder, workers

ROOT = Path(__file__).resolve().parent.parent
QUICK = str(ROOT / "scenarios" / "quick.yaml")


def grc(*args):
    return CliRunner().invoke(main, list(args))


def one_line_error(r, code):
    assert r.exit_code == code, r.output
    errors = [line for line in r.output.splitlines() if line.lower().startswith(("grc: error", "error:"))]
    assert "Traceback" not in r.output and len(errors) == 1 and len(errors[0]) < 400, r.output


def test_a_second_writer_is_refused_naming_the_pid(tmp_path):
    exp = tmp_path / "quick"
    exp.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        start = folder.process_start(holder.pid)  # the holder as it writes itself: PID, host, start time
        (exp / folder.LOCK_NAME).write_text(f"{holder.pid} {os.uname().nodename} {start}\n")
        r = grc("run", QUICK, "--out", str(tmp_path), "--runs", "1", "--controller", "open-loop", "--workers", "1")
        one_line_error(r, 1)
        assert f"PID {holder.pid}" in r.output
        assert sorted(p.name for p in exp.iterdir()) == [folder.LOCK_NAME]  # nothing written
    finally:
        holder.kill()
        holder.wait()


def test_a_stale_lock_of_a_dead_process_is_taken_over(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    exp = tmp_path / "quick"
    exp.mkdir()
    (exp / folder.LOCK_NAME).write_text(f"{dead.pid} {os.uname().nodename}\n")
    r = grc("run", QUICK, "--out", str(tmp_path), "--runs", "1", "--controller", "open-loop", "--workers", "1",
            "--camera-every", "0")
    assert r.exit_code == 0, r.output
    assert not (exp / folder.LOCK_NAME).exists() and (exp / "open-loop" / "run-000.mcap").exists()


def test_lock_is_exclusive_within_one_process(tmp_path):
    with folder.Lock(tmp_path):
        with pytest.raises(Exception, match=f"PID {os.getpid()}"):
            folder.Lock(tmp_path).acquire()
    assert not (tmp_path / folder.LOCK_NAME).exists()


def _children(pid: int) -> set[int]:
    out = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.add(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _survivors_of_a_kill(proc: subprocess.Popen, kids: set[int], wait: float) -> list[int]:
    """SIGKILL ``proc``; the ``kids`` still alive ``wait`` seconds later."""
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    deadline = time.monotonic() + wait
    while time.monotonic() < deadline and any(_alive(k) for k in kids):
        time.sleep(0.1)
    return [k for k in kids if _alive(k)]


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_sigkill_of_the_parent_takes_the_pool_workers_and_resource_tracker_with_it(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "grc", "run", QUICK, "--out", str(out), "--runs", "4",
                             "--workers", "2", "--camera-every", "1"], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    kids: set[int] = set()
    while time.monotonic() < deadline and not list(out.glob("quick/*/run-*.mcap*")):
        kids |= _children(proc.pid)
        time.sleep(0.05)
    kids |= _children(proc.pid)
    assert len(kids) >= 2, kids  # the workers (and the resource tracker)
    assert _survivors_of_a_kill(proc, kids, wait=30) == []
    # and the next resume finishes it
    r = grc("run", QUICK, "--out", str(out), "--resume", "--workers", "1")
    assert r.exit_code == 0, r.output
    assert len(list(out.glob("quick/*/run-*.mcap"))) == 16 and not list(out.rglob("run-*.mcap.part"))




def test_resume_reruns_aborted_executions_and_keeps_the_aborted_log(tmp_path, monkeypatch):
    from grc import backends

    monkeypatch.setitem(backends.REGISTRY, "exploding", backends.Registration("fakes:Exploding", SimSettings))
    s = load_scenario(QUICK)
    exp_dir, tasks = experiment.prepare(s, tmp_path, s.controllers[:1], 1, None)
    bad = experiment.run_experiment(s, exp_dir, tasks, experiment.Options(backend="exploding", camera_every=0),
                                    base_seed=s.seed)
    assert bad.aborted == 1
    aborted_bytes = tasks[0].path.read_bytes()
    assert experiment.pending(tasks) == tasks  # aborted is not complete
    good = experiment.run_experiment(s, exp_dir, tasks, experiment.Options(camera_every=0), base_seed=s.seed)
    assert good.completed == 1 and good.skipped == 0
    assert logs.read_summary(tasks[0].path)["status"] == "complete"
    kept = tasks[0].path.with_name("aborted-run-000-1.mcap")
    assert good.kept_aborted == [kept] and kept.read_bytes() == aborted_bytes
    assert sorted(p.name for p in tasks[0].path.parent.glob("run-*.mcap")) == ["run-000.mcap"]


def test_resume_reuses_the_options_it_was_started_with(tmp_path):
    args = ["--out", str(tmp_path), "--controller", "open-loop", "--workers", "1", "--camera-every", "0"]
    r = grc("run", QUICK, "--runs", "3", "--seed", "5", *args)
    assert r.exit_code == 0, r.output
    started = json.loads((tmp_path / "quick" / "options.json").read_text())
    assert started["runs"] == 3 and started["seed"] == 5 and started["controllers"] == ["open-loop"]
    (tmp_path / "quick" / "open-loop" / "run-002.mcap").unlink()
    r = grc("run", QUICK, "--out", str(tmp_path), "--resume", "--workers", "1")
    assert r.exit_code == 0, r.output
    assert "2 already complete" in r.output and (tmp_path / "quick" / "open-loop" / "run-002.mcap").exists()
    assert not (tmp_path / "quick" / "grc-one-step").exists()
    r = grc("run", QUICK, "--out", str(tmp_path), "--resume", "--runs", "7")
    one_line_error(r, 2)
    assert "started with 3" in r.output


def test_a_full_disk_at_the_provenance_write_leaves_no_part_file(tmp_path, monkeypatch):
    real_fsync = os.fsync

    def fsync(fd):
        if os.readlink(f"/proc/self/fd/{fd}").endswith("provenance.json.part"):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_fsync(fd)

    monkeypatch.setattr(folder.os, "fsync", fsync)
    r = grc("run", QUICK, "--out", str(tmp_path), "--runs", "1", "--controller", "open-loop", "--workers", "1")
    one_line_error(r, 1)
    assert "No space left" in r.output and "provenance.json" in r.output
    assert not list(tmp_path.rglob("*.part")) and not list(tmp_path.rglob("grc.lock"))


def test_write_atomic_leaves_the_old_file_on_error(tmp_path, monkeypatch):
    target = tmp_path / "a.json"
    folder.write_atomic(target, "old")
    monkeypatch.setattr(folder.os, "replace", lambda *a: (_ for _ in ()).throw(OSError(errno.EROFS, "Read-only")))
    with pytest.raises(Exception, match="Read-only"):
        folder.write_atomic(target, "new")
    assert target.read_text() == "old" and not list(tmp_path.glob("*.part"))


@pytest.mark.parametrize("command", ["run", "plan"])
def test_read_only_output_is_one_line_exit_1_without_leftovers(tmp_path, monkeypatch, command):
    ro = tmp_path / "ro"
    ro.mkdir()
    if os.geteuid() == 0:  # root ignores permission bits: refuse writes under ro as a read-only mount would
        real_open, real_mkdir = os.open, Path.mkdir

        def guarded_open(path, flags, *a, **k):
            if str(path).startswith(str(ro)) and flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT):
                raise PermissionError(errno.EROFS, "Read-only file system", str(path))
            return real_open(path, flags, *a, **k)

        def guarded_mkdir(self, *a, **k):
            if str(self).startswith(str(ro)) and not self.exists():
                raise PermissionError(errno.EROFS, "Read-only file system", str(self))
            return real_mkdir(self, *a, **k)

        monkeypatch.setattr(os, "open", guarded_open)
        monkeypatch.setattr(Path, "mkdir", guarded_mkdir)
        import builtins

        real_builtin_open = builtins.open

        def guarded_builtin_open(file, mode="r", *a, **k):
            if str(file).startswith(str(ro)) and any(c in mode for c in "wax+"):
                raise PermissionError(errno.EROFS, "Read-only file system", str(file))
            return real_builtin_open(file, mode, *a, **k)

        monkeypatch.setattr(builtins, "open", guarded_builtin_open)
    else:
        ro.chmod(0o500)
    args = (["run", QUICK, "--out", str(ro / "logs"), "--runs", "1", "--controller", "open-loop", "--workers", "1"]
            if command == "run" else ["plan", QUICK, "--out", str(ro / "plan.json")])
    r = grc(*args)
    ro.chmod(0o700)
    one_line_error(r, 1)
    assert "Read-only" in r.output or "Permission" in r.output
    assert list(ro.iterdir()) == []


def test_out_that_is_a_file_is_exit_2(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    r = grc("run", QUICK, "--out", str(blocker / "logs"), "--runs", "1", "--controller", "open-loop")
    one_line_error(r, 2)
    assert blocker.read_text() == "x"


def test_unreachable_dask_scheduler_is_one_line_exit_2(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setattr(workers, "SCHEDULER_TIMEOUT_S", 2)
    r = grc("run", QUICK, "--out", str(tmp_path / "o"), "--runs", "1", "--controller", "open-loop",
            "--executor", "dask", "--scheduler", "tcp://127.0.0.1:9")
    one_line_error(r, 2)
    assert "tcp://127.0.0.1:9" in r.output and not (tmp_path / "o").exists()


def test_dask_executions_return_their_logs_to_the_client(tmp_path, monkeypatch):
    """A remote worker's filesystem is not ours: the log bytes come back and are written here."""
    s = load_scenario(QUICK)
    exp_dir, tasks = experiment.prepare(s, tmp_path / "client", s.controllers[:1], 1, None)
    plan = experiment.plan_scenario(s)
    summary, data = workers.execute_returning_log(s, plan, tasks[0], experiment.Options(camera_every=0))
    assert not tasks[0].path.exists()  # the worker wrote nothing under the client's --out
    assert summary["status"] == "complete" and data[:8] == b"\x89MCAP0\r\n"

    class Remote:
        returns_logs = True

    assert experiment._finish(Remote(), (summary, data), tasks[0]) == summary
    assert logs.read_summary(tasks[0].path)["status"] == "complete"


def test_a_dask_scheduler_address_gets_the_logs_into_out(tmp_path, monkeypatch):
    """Workers of a --scheduler cluster run in their own folder; a relative --out still
    means the client's folder (the worker returns the bytes)."""
    distributed = pytest.importorskip("distributed")
    elsewhere, client = tmp_path / "worker-cwd", tmp_path / "client-cwd"
    elsewhere.mkdir()
    client.mkdir()
    monkeypatch.chdir(elsewhere)  # the workers start here
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        monkeypatch.chdir(client)
        r = grc("run", QUICK, "--out", "out", "--runs", "1", "--controller", "open-loop", "--camera-every", "0",
                "--executor", "dask", "--scheduler", cluster.scheduler_address)
    assert r.exit_code == 0, r.output
    assert logs.read_summary(client / "out" / "quick" / "open-loop" / "run-000.mcap")["status"] == "complete"
    assert not list(elsewhere.rglob("run-*.mcap"))


def test_resume_never_overwrites_a_damaged_log(tmp_path):
    """A final-named log that cannot be read (a disk error, a stray edit) is moved aside
    as damaged-run-NNN-K.mcap before the execution runs again: nothing is overwritten."""
    out = tmp_path / "out"
    args = ["run", str(QUICK), "--runs", "1", "--controller", "open-loop", "--out", str(out), "--quiet",
            "--workers", "1"]
    assert CliRunner().invoke(main, args).exit_code == 0
    log = out / "quick" / "open-loop" / "run-000.mcap"
    damaged = b"\x89MCAP0\r\n" + b"\0" * 64  # a magic and nothing readable
    log.write_bytes(damaged)
    r = CliRunner().invoke(main, [*args, "--resume"])
    assert r.exit_code == 0, r.output
    kept = out / "quick" / "open-loop" / "damaged-run-000-1.mcap"
    assert kept.read_bytes() == damaged
    assert logs.read_summary(log)["status"] == "complete"


def test_a_killed_runs_partial_logs_are_kept_aside_not_deleted(tmp_path):
    (tmp_path / "open-loop").mkdir()
    part = tmp_path / "open-loop" / "run-001.mcap.part"
    part.write_bytes(b"partial log")
    kept = folder.discard_partial(tmp_path)
    assert kept == [tmp_path / "open-loop" / "interrupted-run-001-1.mcap.part"]
    assert kept[0].read_bytes() == b"partial log" and not part.exists()


def test_a_damaged_options_record_is_refused_not_guessed(tmp_path):
    (tmp_path / folder.OPTIONS_NAME).write_text("garbage{")
    with pytest.raises(Exception, match="damaged"):
        folder.Started.load(tmp_path)
    (tmp_path / folder.OPTIONS_NAME).write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(Exception, match="damaged"):
        folder.Started.load(tmp_path)


@pytest.mark.parametrize("noise", [128.0, 1000.0])
def test_a_camera_that_cannot_see_the_foam_aborts_instead_of_reporting_zero_cost(tmp_path, noise):
    """Saturating noise once gave cost 0 under a huge dead band, reported complete."""
    r = CliRunner().invoke(main, ["run", QUICK, "--runs", "1", "--controller", "open-loop", "--workers", "1",
                                  "--set", f"camera.noise_std={noise}", "--out", str(tmp_path), "--quiet"])
    assert r.exit_code == 1
    summary = logs.read_summary(tmp_path / "quick" / "open-loop" / "run-000.mcap")
    assert summary["status"] == "aborted" and "segmentation failed" in summary["reason"]


def test_a_camera_coarser_than_the_map_cells_is_refused(tmp_path):
    r = CliRunner().invoke(main, ["run", QUICK, "--set", "camera.px_per_mm=0.05", "--out", str(tmp_path)])
    assert r.exit_code == 2 and "at least 0.2 px/mm" in r.output and not any(tmp_path.iterdir())


def test_sigterm_closes_the_experiment_folder(tmp_path):
    """SIGTERM (a scheduler stopping the job) stops between states like Ctrl-C: the lock
    is released, provenance says interrupted, and --resume finishes the run."""
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "grc", "run", QUICK, "--runs", "20", "--workers", "1", "--out", str(out), "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not list(out.glob("quick/*/run-*.mcap")):
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "resume with" in err and not (out / "quick" / "grc.lock").exists()
    assert json.loads((out / "quick" / "provenance.json").read_text())["status"] == "interrupted"
