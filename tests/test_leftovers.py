"""The leftovers of issue 12 (hostile conditions): each test fails on the main before the fix.

Overwrites without asking, damaged logs counted complete on resume, non-finite check
tolerances and baselines, a lock held by a reused PID, options silently ignored,
duplicate sweep values, empty recoveries, three-line usage errors.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner
from test_report import write_experiment

from grc.cli.main import main

ROOT = Path(__file__).resolve().parent.parent
QUICK = str(ROOT / "scenarios" / "quick.yaml")


def grc(*args: str, **kw):
    return CliRunner().invoke(main, [str(a) for a in args], prog_name="grc", **kw)


def one_line_refusal(result, *needles: str) -> None:
    """Exit 2, one line of output, naming each needle, no traceback."""
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1, result.output
    assert "Traceback" not in result.output
    for needle in needles:
        assert needle in lines[0], lines[0]


@pytest.fixture(scope="module")
def small_experiment(tmp_path_factory) -> Path:
    return write_experiment(tmp_path_factory.mktemp("exp"), runs=2, frames=False)


# ---------------------------------------------------------------- 1: --out never overwrites unasked


def test_report_out_refuses_existing_report_files_unless_force(small_experiment, tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "index.html").write_text("my own page")
    (out / "notes.txt").write_text("keep me")
    r = grc("report", small_experiment, "--out", out)
    one_line_refusal(r, str(out / "index.html"), "--force")
    assert (out / "index.html").read_text() == "my own page"
    assert sorted(p.name for p in out.iterdir()) == ["index.html", "notes.txt"]
    r = grc("report", small_experiment, "--out", out, "--force")
    assert r.exit_code == 0, r.output
    assert "grc report" in (out / "index.html").read_text()
    assert (out / "notes.txt").read_text() == "keep me"  # --force replaces the report's files only
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging folder left


def test_report_into_a_new_or_empty_folder_and_the_default_folder_need_no_force(small_experiment, tmp_path):
    r = grc("report", small_experiment, "--out", tmp_path / "new")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "new" / "summary.csv").is_file()
    (tmp_path / "empty").mkdir()
    assert grc("report", small_experiment, "--out", tmp_path / "empty").exit_code == 0
    for _ in range(2):  # <logdir>/report is grc's own: regenerated on every report
        assert grc("report", small_experiment).exit_code == 0
    r = grc("report", small_experiment, "--out", tmp_path / "new")
    assert r.exit_code == 2  # a report written with --out is the user's: not replaced unasked


def test_report_that_fails_half_way_writes_nothing(small_experiment, tmp_path, monkeypatch):
    from grc.report import site

    def broken(*args, **kwargs):
        raise RuntimeError("disk fell off")

    monkeypatch.setattr(site, "corrections_figure", broken)  # the last figure, after three are written
    out = tmp_path / "half"
    with pytest.raises(RuntimeError):
        site.write_report(small_experiment, out)
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []  # the staging folder is gone too
    out.mkdir()
    (out / "index.html").write_text("old")
    with pytest.raises(RuntimeError):
        site.write_report(small_experiment, out, force=True)
    assert [p.name for p in out.iterdir()] == ["index.html"] and (out / "index.html").read_text() == "old"


def test_plan_out_and_png_refuse_existing_files_unless_force(tmp_path):
    out, png = tmp_path / "plan.json", tmp_path / "plan.png"
    out.write_text("precious")
    png.write_bytes(b"precious")
    one_line_refusal(grc("plan", QUICK, "--out", out), str(out), "--force")
    one_line_refusal(grc("plan", QUICK, "--png", png), str(png), "--force")
    assert out.read_text() == "precious" and png.read_bytes() == b"precious"
    r = grc("plan", QUICK, "--out", out, "--png", png, "--force")
    assert r.exit_code == 0, r.output
    assert "states" in json.loads(out.read_text())
    assert png.read_bytes().startswith(b"\x89PNG")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.json", "plan.png"]


# ---------------------------------------------------------------- 2: --resume reads each log whole


def flip_byte_in_last_camera_chunk(path: Path) -> bytes:
    """Flip one byte in the middle of the last chunk holding camera frames; return the new bytes."""
    from mcap.reader import make_reader

    from grc.logs.channels import CAMERA

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    topics = {c.id: c.topic for c in summary.channels.values()}
    chunk = [c for c in summary.chunk_indexes if any(topics[i] == CAMERA for i in c.message_index_offsets)][-1]
    data = bytearray(path.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    return bytes(data)


def test_resume_reruns_a_log_with_a_corrupt_image_chunk_and_keeps_it_as_damaged(tmp_path):
    from grc import logs

    args = ["run", QUICK, "--out", tmp_path, "--runs", "2", "--controller", "open-loop", "--workers", "1",
            "--camera-every", "5", "-q"]
    assert grc(*args).exit_code == 0
    log = tmp_path / "quick" / "open-loop" / "run-001.mcap"
    damaged = flip_byte_in_last_camera_chunk(log)
    assert logs.read_summary(log)["status"] == "complete"  # the summary still reads: it looked complete
    r = grc(*args, "--resume")
    assert r.exit_code == 0, r.output
    assert "1 executed, 1 kept" in r.output
    kept = tmp_path / "quick" / "open-loop" / "damaged-run-001-1.mcap"
    assert kept.read_bytes() == damaged  # the user's bytes, kept for `grc logs recover`
    from grc.logs.reader import read_whole

    assert read_whole(log).summary["status"] == "complete"  # the re-run reads back whole
    again = grc(*args, "--resume")
    assert "0 executed, 2 kept" in again.output


# ---------------------------------------------------------------- 5: a lock held by a reused PID


@pytest.fixture
def other_process():
    """A live process that is not grc (what a PID is reused by after a crash or a reboot)."""
    p = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        yield p.pid
    finally:
        p.kill()
        p.wait()


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_lock_of_a_live_pid_that_is_another_process_is_taken_over(tmp_path, other_process):
    from grc.run import folder

    host = socket.gethostname()
    lock = tmp_path / folder.LOCK_NAME
    start = folder.process_start(other_process)
    assert start is not None and start != folder.process_start(os.getpid())
    for text in (f"{other_process} {host} 1\n",  # same PID, another start time: the PID was reused
                 f"{other_process} {host}\n"):   # a lock without a start time whose PID is not grc
        lock.write_text(text)
        with folder.Lock(tmp_path):
            holder = folder.Holder.parse(lock.read_text())
            assert (holder.pid, holder.host, holder.start) == (os.getpid(), host, folder.process_start(os.getpid()))
        assert not lock.exists()
    lock.write_text(f"{other_process} {host} {start}\n")  # exactly the process that wrote it: a live holder
    with pytest.raises(folder.BusyError, match=f"PID {other_process}"):
        folder.Lock(tmp_path).acquire()
    assert lock.read_text() == f"{other_process} {host} {start}\n"
    (tmp_path / "x").mkdir()
    with folder.Lock(tmp_path / "x"):  # a live grc holder...
        with pytest.raises(folder.BusyError, match=f"PID {os.getpid()}"):  # ...is refused, as before
            folder.Lock(tmp_path / "x").acquire()


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_run_takes_over_a_lock_left_before_a_reboot(tmp_path, other_process):
    exp = tmp_path / "quick"
    exp.mkdir()
    (exp / "grc.lock").write_text(f"{other_process} {socket.gethostname()}\n")
    r = grc("run", QUICK, "--out", tmp_path, "--runs", "1", "--controller", "open-loop", "--workers", "1", "-q")
    assert r.exit_code == 0, r.output
    assert not (exp / "grc.lock").exists()


# ---------------------------------------------------------------- 3, 4: grc check and non-finite numbers


@pytest.fixture(scope="module")
def checked(small_experiment, tmp_path_factory):
    baseline = tmp_path_factory.mktemp("baseline") / "b.json"
    r = grc("check", small_experiment, "--baseline", baseline, "--update")
    assert r.exit_code == 0, r.output
    return small_experiment, baseline


@pytest.mark.parametrize("flag", ["--rtol", "--atol"])
@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "-1", "-0.5"])
def test_check_refuses_tolerances_that_are_not_finite_and_non_negative(checked, flag, value):
    exp, baseline = checked
    r = grc("check", exp, "--baseline", baseline, flag, value)
    assert r.exit_code == 2 and "Traceback" not in r.output
    assert flag in r.output and "finite" in r.output


def test_check_compare_refuses_non_finite_tolerances_from_python_too(checked):
    from grc.report import baseline as check

    data = check.read_baseline(checked[1])
    for rtol, atol in ((float("nan"), 5.0), (0.05, float("inf"))):
        with pytest.raises(check.BaselineError, match="finite"):
            check.compare(data, data, rtol, atol)


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
@pytest.mark.parametrize("where", ["mean_total_cost", "max_total_cost", "passage", "complete"])
def test_check_refuses_a_baseline_holding_nan_or_inf(checked, tmp_path, bad, where):
    exp, baseline = checked
    data = json.loads(baseline.read_text())
    stats = data["controllers"]["open-loop"]
    if where == "passage":
        stats["passage_mean_cost"]["passage 1"] = bad
    else:
        stats[where] = bad
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))  # json writes NaN / Infinity, and reads them back
    r = grc("check", exp, "--baseline", path)
    one_line_refusal(r, str(path), "open-loop", "finite")
    assert "improvement" not in r.output


def test_compare_never_passes_or_improves_on_nan_on_either_side(checked):
    from grc.report import baseline as check

    data = check.read_baseline(checked[1])
    for side in ("baseline", "current"):
        moved = json.loads(json.dumps(data))
        moved["controllers"]["open-loop"]["mean_total_cost"] = float("nan")
        base, cur = (moved, data) if side == "baseline" else (data, moved)
        comparison = check.compare(cur, base)
        assert not comparison.ok
        assert [(c.statistic, c.verdict) for c in comparison.changes] == [("mean_total_cost", "changed")]


# ---------------------------------------------------------------- 9: click usage errors are one line


def _commands(group, prefix=()):
    import click

    for name, cmd in sorted(group.commands.items()):
        if isinstance(cmd, click.Group):
            yield from _commands(cmd, prefix + (name,))
        else:
            yield prefix + (name,)


ALL_COMMANDS = list(_commands(main))


@pytest.mark.parametrize("command", [" ".join(c) for c in ALL_COMMANDS])
def test_an_unknown_option_is_one_line_for_every_command(command):
    r = grc(*command.split(), "--no-such-option")
    one_line_refusal(r, f"grc {command}: No such option", "--no-such-option")
    assert r.output.startswith("Error: ")


@pytest.mark.parametrize("args, message", [
    (["--bogus"], "grc: No such option '--bogus'"),
    (["nosuch"], "grc: No such command 'nosuch'"),
    (["scenarios", "nosuch"], "grc scenarios: No such command 'nosuch'"),
    (["scenarios", "show"], "grc scenarios show: Missing argument 'FILE'"),
    (["check", "somewhere"], "Missing option '--baseline'"),
    (["run", QUICK, "--runs", "0"], "Invalid value for '--runs': 0 is not in the range x>=1"),
    (["report", ".", "--format", "gif"], "unknown figure format gif"),
    (["run", QUICK, "--set", "no equals sign"], "--set"),
    (["plan", QUICK, "-w", "2"], "Invalid value for '-w'"),
])
def test_usage_errors_are_one_line_and_keep_the_message(args, message):
    r = grc(*args)
    one_line_refusal(r, message)
    assert r.output.startswith("Error: ") and "Usage:" not in r.output and "--help" not in r.output


def test_grc_alone_still_shows_the_help(tmp_path):
    r = grc()
    assert "Commands:" in r.output and "run" in r.output
    p = subprocess.run([sys.executable, "-m", "grc", "run", "--bogus"], capture_output=True, text=True, cwd=tmp_path)
    assert p.returncode == 2 and p.stdout == ""
    assert len(p.stderr.splitlines()) == 1 and p.stderr.startswith("Error: grc run: No such option '--bogus'")


# ---------------------------------------------------------------- 6: --scheduler without --executor dask


@pytest.mark.parametrize("command", [["run", QUICK], ["sweep", QUICK, "--set", "perception.influence=0.005"]])
@pytest.mark.parametrize("executor", [[], ["--executor", "process"]])
def test_scheduler_without_the_dask_executor_is_refused(tmp_path, command, executor):
    r = grc(*command, "--out", tmp_path / "out", "--runs", "1", "--controller", "open-loop", "--workers", "1",
            "--scheduler", "tcp://127.0.0.1:1", *executor)
    one_line_refusal(r, "--scheduler", "--executor dask")
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------- 7: duplicate sweep values


@pytest.mark.parametrize("values", ["1,1", "0.005,5e-3", "0.001,0.002,0.001", "[1, 2],[1,2]", "0.004, 0.004"])
def test_sweep_refuses_a_value_given_twice_naming_the_key(tmp_path, values):
    r = grc("sweep", QUICK, "--out", tmp_path / "sw", "--set", f"perception.influence={values}", "--runs", "1",
            "--controller", "open-loop", "--workers", "1")
    one_line_refusal(r, "perception.influence", "twice")
    assert not (tmp_path / "sw").exists()


def test_sweep_grid_keeps_distinct_values_that_merely_look_alike():
    from grc.run import sweep

    grid = sweep.parse_grid(("a.b=1,true,'1',1.5",))
    assert [v for _, v in grid["a.b"]] == [1, True, "1", 1.5]


# ---------------------------------------------------------------- 8: recover of nothing, recover of not-MCAP


def _unfinished_mcap(channels: bool) -> bytes:
    """What a writer killed before its first message leaves: magic and header (and its
    schemas and channels, when it wrote them unchunked)."""
    import io

    from mcap.writer import Writer

    buf = io.BytesIO()
    w = Writer(buf, use_chunking=False)
    w.start(profile="", library="test")
    if channels:
        sid = w.register_schema("grc.Meta", "jsonschema", b"{}")
        w.register_channel("/grc/meta", "json", sid)
    return buf.getvalue()  # never finished: no footer


@pytest.mark.parametrize("content", ["header", "channels"])
def test_recover_of_a_part_without_messages_says_nothing_to_recover_and_writes_nothing(tmp_path, content):
    part = tmp_path / "run-000.mcap.part"
    data = _unfinished_mcap(content == "channels")
    part.write_bytes(data)
    r = grc("logs", "recover", part)
    one_line_refusal(r, str(part), "nothing to recover")
    assert [p.name for p in tmp_path.iterdir()] == ["run-000.mcap.part"] and part.read_bytes() == data


@pytest.mark.parametrize("data", [b"", b"hello, this is not a log\n", b"\x89MCA", b"PK\x03\x04" + bytes(200)])
def test_recover_of_a_file_that_is_not_mcap_is_bad_input(tmp_path, data):
    src = tmp_path / "x.mcap"
    src.write_bytes(data)
    r = grc("logs", "recover", src)
    one_line_refusal(r, str(src), "not an MCAP file")
    assert [p.name for p in tmp_path.iterdir()] == ["x.mcap"]



# ---------------------------------------------------------------- 10: one summary-against-steps check

from hypothesis import given, settings as hsettings, strategies as st  # noqa: E402

_step_cost = st.one_of(st.floats(0.0, 1e4, allow_nan=False), st.none())
_summary_total = st.one_of(st.floats(0.0, 1e5, allow_nan=False), st.none(), st.just("x"))


@hsettings(max_examples=80, deadline=None)
@given(ns=st.lists(st.integers(1, 8), max_size=8), costs=st.lists(_step_cost, min_size=8, max_size=8),
       total=_summary_total, declared=st.one_of(st.integers(0, 9), st.none()),
       status=st.sampled_from(["complete", "aborted"]), consistent=st.booleans())
def test_report_and_logs_make_the_same_check(ns, costs, total, declared, status, consistent):
    """``grc.report.verify_totals`` (DataFrames) and ``grc.logs.verify`` (a RunLog) say the same."""
    import dataclasses
    import math

    from grc import logs, report

    if consistent:  # a log as the writer makes it, so the empty answer is tested too
        ns, costs = list(range(1, len(ns) + 1)), [c or 0.0 for c in costs]
        total, declared = math.fsum(costs[: len(ns)]), len(ns)
    running, steps = 0.0, []
    for n, c in zip(ns, costs):
        running += c or 0.0
        steps.append({"n": n, "cost": c, "cumulative": running})
    summary = {"status": status, "total_cost": total, "steps": declared}
    log = logs.RunLog(meta={"run": 0}, plan=None, steps=steps, summary=summary, file="f.mcap")
    from_log = [p.removeprefix("f.mcap: ") for p in logs.verify(log)]
    frame = log.to_pandas() if steps else __import__("pandas").DataFrame({"n": [], "cost": [], "cumulative": []})
    assert report.verify_totals(frame, summary) == from_log
    if consistent:
        assert from_log == []
    no_summary = dataclasses.replace(log, summary=None)
    assert report.verify_totals(frame, None) == [p.removeprefix("f.mcap: ") for p in logs.verify(no_summary)]


def test_the_report_has_no_summary_check_of_its_own():
    import inspect

    from grc.report import metrics

    source = inspect.getsource(metrics.verify_totals)
    assert "check_summary" in source and "fsum" not in source and "nansum" not in source


# ---------------------------------------------------------------- 11: --set of one nested key keeps its siblings


def test_set_of_one_backend_key_keeps_the_scenarios_other_backend_keys(tmp_path):
    """Not a defect: ``--set`` edits the scenario's data at the leaf (grc.scenario.overrides),
    and ``with_overrides`` (backend options) merges over the scenario's settings."""
    import yaml

    from grc.backends import backend_settings
    from grc.cli.main import load_scenario

    data = yaml.safe_load(Path(QUICK).read_text())
    data.setdefault("backend", {}).setdefault("sim", {}).update({"iterations": 6, "friction": 0.3})
    path = tmp_path / "q.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    s = load_scenario(str(path), {"backend.sim.settle_time": 0.1})
    sim = s.backend.of("sim")
    assert (sim.iterations, sim.friction, sim.settle_time) == (6, 0.3, 0.1)
    shown = grc("scenarios", "show", path, "--set", "backend.sim.settle_time=0.1")
    resolved = yaml.safe_load(shown.output)["backend"]["sim"]
    assert (resolved["iterations"], resolved["friction"], resolved["settle_time"]) == (6, 0.3, 0.1)
    merged = backend_settings(s, "sim", {"max_speed": 0.05})  # what make_backend(**options) builds
    assert (merged.iterations, merged.friction, merged.settle_time, merged.max_speed) == (6, 0.3, 0.1, 0.05)


def test_backend_settings_are_flat_so_the_top_level_merge_keeps_everything():
    """``with_overrides`` merges field by field; a nested settings dataclass would lose the
    siblings of an overridden nested key, so none may appear without a deep merge."""
    import dataclasses
    import typing

    from grc.backends import SETTINGS

    def dataclass_inside(tp) -> bool:
        return dataclasses.is_dataclass(tp) or any(dataclass_inside(a) for a in typing.get_args(tp))

    nested = [(name, field) for name, cls in SETTINGS.items()
              for field, tp in typing.get_type_hints(cls).items() if dataclass_inside(tp)]
    assert len(SETTINGS) >= 2 and nested == []


def test_sweep_report_out_refuses_existing_report_files_unless_force(tmp_path):
    root = tmp_path / "sw"
    points = []
    for v in (0.002, 0.01):
        name = f"perception.influence-{v}"
        write_experiment(root / name, runs=2, frames=False)
        points.append({"name": name, "values": {"perception.influence": v}, "experiment": f"{name}/quick"})
    (root / "sweep.json").write_text(json.dumps({"scenario": "quick", "keys": ["perception.influence"], "runs": 2,
                                                 "points": points}))
    out = tmp_path / "mine"
    out.mkdir()
    (out / "index.html").write_text("my own page")
    one_line_refusal(grc("report", root, "--out", out), str(out / "index.html"), "--force")
    assert [p.name for p in out.iterdir()] == ["index.html"] and (out / "index.html").read_text() == "my own page"
    r = grc("report", root, "--out", out, "--force")
    assert r.exit_code == 0, r.output
    assert (out / "sweep.csv").is_file() and "sweep" in (out / "index.html").read_text()
    assert grc("report", root).exit_code == 0 and grc("report", root).exit_code == 0  # <root>/report: regenerated
    assert not [p for p in tmp_path.rglob(".*.writing")]
