"""End to end: `grc run` on the quick scenario, read back through the MCAP logs."""

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from grc.backends import load_scenario
from grc.backends.sim.settings import SimSettings
from grc.cli.main import main
from grc import logs
from grc.run import experiment
from grc.logs.channels import GRC_TOPICS

ROOT = Path(__file__).resolve().parent.parent
QUICK = str(ROOT / "scenarios" / "quick.yaml")
CONTROLLERS = ["open-loop", "grc-one-step"]


def run_cli(*args):
    return CliRunner().invoke(main, ["run", QUICK, *args], catch_exceptions=False)


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def quick_logs(tmp_path_factory):
    out = tmp_path_factory.mktemp("logs")
    r = run_cli("--out", str(out), "--runs", "2", "--workers", "1", "--camera-every", "5",
                *sum((["--controller", c] for c in CONTROLLERS), []))
    assert r.exit_code == 0, r.output
    return out, r


def test_run_writes_one_complete_log_per_execution(quick_logs):
    out, r = quick_logs
    files = sorted((out / "quick").glob("*/run-*.mcap"))
    assert [f.relative_to(out).as_posix() for f in files] == [
        f"quick/{c}/run-{i:03d}.mcap" for c in sorted(CONTROLLERS) for i in range(2)]
    assert not list(out.rglob("*.part"))
    for name in ("scenario.yaml", "plan.json", "provenance.json"):
        assert (out / "quick" / name).exists()
    assert "vs open loop" in r.output


def test_logs_hold_the_contract(quick_logs):
    out, _ = quick_logs
    path = out / "quick" / "grc-one-step" / "run-000.mcap"
    run = logs.read_run(path)
    assert run.meta["controller"]["name"] == "grc-one-step"
    assert run.meta["controller"]["lookahead"] == 1 and run.meta["controller"]["metric"][2] > 0
    assert run.meta["scenario_sha256"] == load_scenario(QUICK).sha256
    n_states = len(run.plan["states"]) - 1
    assert run.summary["status"] == "complete"
    assert [s["n"] for s in run.steps] == list(range(1, run.summary["steps"] + 1))
    assert run.summary["steps"] == n_states
    last = run.steps[-1]
    assert last["cumulative"] == pytest.approx(sum(s["cost"] for s in run.steps))
    assert run.summary["total_cost"] == pytest.approx(last["cumulative"])
    assert run.counts[GRC_TOPICS[0]] == 1
    assert any(k.startswith("penetration") for k in run.truth[0]) or run.truth[0]


def test_dataframe_reader_and_plain_mcap_reader(quick_logs):
    out, _ = quick_logs
    df = logs.read(out / "quick")
    assert set(df["controller"]) == set(CONTROLLERS)
    assert set(df["run"]) == {0, 1}
    assert df.groupby(["controller", "run"])["n"].min().eq(1).all()
    from mcap.reader import make_reader

    with open(out / "quick" / "open-loop" / "run-000.mcap", "rb") as f:
        topics = {c.topic for _, c, _ in make_reader(f).iter_messages()}
    assert set(GRC_TOPICS) - {"/grc/truth", "/grc/replan"} <= topics


def test_open_loop_follows_the_plan_and_grc_corrects(quick_logs):
    out, _ = quick_logs
    df = logs.read(out / "quick")
    ol = df[df.controller == "open-loop"]
    assert np.allclose(ol[["target_x", "target_y"]].to_numpy(), ol[["planned_x", "planned_y"]].to_numpy())
    grc = df[df.controller == "grc-one-step"]
    assert (grc["correction"] > 0).any()


def test_rerun_resumes_without_touching_complete_logs(quick_logs, tmp_path):
    out, _ = quick_logs
    files = sorted((out / "quick").glob("*/run-*.mcap"))
    before = {f: (digest(f), f.stat().st_mtime_ns) for f in files}
    victim = files[0]
    victim_steps = logs.read_run(victim).steps
    victim.unlink()
    r = run_cli("--out", str(out), "--runs", "2", "--workers", "1", "--camera-every", "5",
                *sum((["--controller", c] for c in CONTROLLERS), []))
    assert r.exit_code == 0, r.output
    assert "3 already complete" in r.output
    for f, (d, m) in before.items():
        if f != victim:
            assert (digest(f), f.stat().st_mtime_ns) == (d, m)
    assert victim.exists()
    # Same seed, same numbers: the re-made log equals the deleted one in every step.
    remade = logs.read_run(victim).steps
    assert remade == victim_steps


def test_same_command_gives_the_same_numbers(tmp_path, quick_logs):
    out, _ = quick_logs
    r = run_cli("--out", str(tmp_path), "--runs", "1", "--workers", "1", "--controller", "grc-one-step",
                "--camera-every", "0")
    assert r.exit_code == 0, r.output
    a = logs.read_run(out / "quick" / "grc-one-step" / "run-000.mcap")
    b = logs.read_run(tmp_path / "quick" / "grc-one-step" / "run-000.mcap")
    assert a.steps == b.steps


def test_workers_do_not_change_results(tmp_path, quick_logs):
    out, _ = quick_logs
    r = run_cli("--out", str(tmp_path), "--runs", "2", "--workers", "2", "--controller", "open-loop",
                "--camera-every", "0")
    assert r.exit_code == 0, r.output
    for i in range(2):
        a = logs.read_run(out / "quick" / "open-loop" / f"run-{i:03d}.mcap")
        b = logs.read_run(tmp_path / "quick" / "open-loop" / f"run-{i:03d}.mcap")
        assert [s["cost"] for s in a.steps] == [s["cost"] for s in b.steps]
        assert [s["reached"] for s in a.steps] == [s["reached"] for s in b.steps]


def test_other_seed_into_same_folder_is_refused(quick_logs):
    out, _ = quick_logs
    r = CliRunner().invoke(main, ["run", QUICK, "--out", str(out), "--seed", "999", "--runs", "1"])
    assert r.exit_code == 2 and "base seed" in r.output


def test_unknown_controller_is_usage_error(tmp_path):
    r = CliRunner().invoke(main, ["run", QUICK, "--out", str(tmp_path), "--controller", "pid"])
    assert r.exit_code == 2 and "pid" in r.output
    assert not any(tmp_path.iterdir())




def test_failing_execution_is_logged_aborted_and_others_go_on(tmp_path, monkeypatch):
    from grc import backends

    monkeypatch.setitem(backends.REGISTRY, "exploding", backends.Registration("fakes:Exploding", SimSettings))
    s = load_scenario(QUICK)
    exp_dir, tasks = experiment.prepare(s, tmp_path, s.controllers[:2], 1, None)
    outcome = experiment.run_experiment(s, exp_dir, tasks, experiment.Options(backend="exploding", camera_every=0),
                                        base_seed=s.seed)
    assert outcome.aborted == 2 and outcome.completed == 0
    summary = logs.read_summary(tasks[0].path)
    assert summary["status"] == "aborted" and "actuator fault" in summary["reason"] and summary["steps"] == 2


def test_sigkill_leaves_complete_logs_readable_and_resume_finishes(tmp_path):
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "grc", "run", QUICK, "--out", str(out), "--runs", "3", "--workers", "1",
           "--controller", "open-loop", "--controller", "grc-zero-step", "--camera-every", "1"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(out.glob("quick/*/run-*.mcap"))) < 2:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    done = sorted(out.glob("quick/*/run-*.mcap"))
    assert len(done) >= 2
    kept = {f: digest(f) for f in done}
    for f in done:
        assert logs.read_summary(f) is not None
    r = CliRunner().invoke(main, ["run", QUICK, "--out", str(out), "--runs", "3", "--workers", "1", "--resume",
                                  "--controller", "open-loop", "--controller", "grc-zero-step", "--camera-every", "1"])
    assert r.exit_code == 0, r.output
    assert len(list(out.glob("quick/*/run-*.mcap"))) == 6 and not list(out.rglob("run-*.mcap.part"))
    for f, d in kept.items():
        assert digest(f) == d


def test_dask_executor_gives_identical_runs(tmp_path, quick_logs):
    pytest.importorskip("distributed")
    out, _ = quick_logs
    s = load_scenario(QUICK)
    open_loop = tuple(c for c in s.controllers if c.name == "open-loop")
    exp_dir, tasks = experiment.prepare(s, tmp_path, open_loop, 2, None)
    pool = experiment.make_executor("dask", 2)
    try:
        outcome = experiment.run_experiment(s, exp_dir, tasks, experiment.Options(camera_every=5), base_seed=s.seed,
                                            executor=pool)
    finally:
        pool.shutdown()
    assert outcome.completed == 2 and outcome.aborted == 0
    for i in range(2):
        a = logs.read_run(out / "quick" / "open-loop" / f"run-{i:03d}.mcap")
        b = logs.read_run(tmp_path / "quick" / "open-loop" / f"run-{i:03d}.mcap")
        assert a.steps == b.steps and a.summary["total_cost"] == b.summary["total_cost"]


def test_execution_timeout_aborts_with_reason(tmp_path):
    r = run_cli("--out", str(tmp_path), "--runs", "1", "--workers", "1", "--controller", "open-loop",
                "--timeout", "1e-6", "--camera-every", "0")
    assert r.exit_code == 1
    summary = logs.read_summary(tmp_path / "quick" / "open-loop" / "run-000.mcap")
    assert summary["status"] == "aborted" and summary["reason"].startswith("timeout")
    assert "aborted:" in r.output


def test_every_logged_message_validates_against_its_schema(quick_logs):
    pytest.importorskip("jsonschema")
    from grc.logs.channels import CHANNELS

    out, _ = quick_logs
    path = out / "quick" / "grc-one-step" / "run-001.mcap"
    seen = 0
    for spec in CHANNELS:
        messages = logs.read_topic(path, spec.topic)
        assert messages or spec.topic in ("/grc/truth", "/grc/replan"), f"nothing on {spec.topic}"
        for m in messages[:20]:
            logs.validate(spec.topic, m)
            seen += 1
    assert seen > 50


@pytest.mark.parametrize("workers", ["1", "2"])
def test_ctrl_c_discards_the_current_file_and_says_how_to_resume(tmp_path, workers):
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "grc", "run", QUICK, "--out", str(out), "--runs", "3", "--workers", workers,
           "--controller", "open-loop", "--controller", "grc-zero-step", "--camera-every", "1"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not list(out.glob("quick/*/run-*.mcap")):
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal does: the whole process group
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "--resume" in err and "Traceback" not in err
    assert not list(out.rglob("run-*.mcap.part")) and not (out / "quick" / "grc.lock").exists()
    for f in out.glob("quick/*/run-*.mcap"):
        assert logs.read_summary(f)["status"] == "complete"
    if workers == "2":
        return
    # The printed hint resumes what was started (3 runs of 2 controllers; quick.yaml says 2 runs).
    hint = err.split("resume with: ", 1)[1].split()
    assert hint[:2] == ["grc", "run"]
    r = CliRunner().invoke(main, hint[1:], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in out.glob("quick/*/run-*.mcap")) == sorted(
        [f"run-{i:03d}.mcap" for i in range(3)] * 2)


def test_common_random_numbers_run_r_has_one_seed_for_every_controller(quick_logs):
    out, _ = quick_logs
    seeds = {(c, i): logs.read_meta(out / "quick" / c / f"run-{i:03d}.mcap")["seed"] for c in CONTROLLERS
             for i in range(2)}
    s = load_scenario(QUICK)
    for i in range(2):
        assert {seeds[(c, i)] for c in CONTROLLERS} == {experiment.run_seed(s.seed, i)}
    assert seeds[(CONTROLLERS[0], 0)] != seeds[(CONTROLLERS[0], 1)]
    assert experiment.run_seed(s.seed, 0) != experiment.run_seed(s.seed + 1, 0)


def test_tasks_go_run_by_run_so_a_stopped_experiment_holds_whole_pairs(tmp_path):
    s = load_scenario(ROOT / "scenarios" / "quick.yaml")
    tasks = experiment.tasks_for(s, tmp_path, s.controllers, 3, s.seed)
    names = [c.name for c in s.controllers]
    assert [(t.run, t.controller.name) for t in tasks] == [(r, n) for r in range(3) for n in names]
    assert len({t.seed for t in tasks[: len(names)]}) == 1  # one run: one seed for every controller
