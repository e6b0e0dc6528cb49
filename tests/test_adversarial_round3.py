"""Round 3 of the adversarial tests: hostile paths, devices, kills and damage against
this round's new mechanisms (the flock writer lock, report/plan --force, --resume's
whole-log check)."""

import os
import stat

import pytest
from click.testing import CliRunner
from test_logs_hostile import _records as _record_offsets

from grc.cli.main import main
from grc.core.errors import GrcError
from grc.run import folder

# ---------------------------------------------------------------- the writer lock


@pytest.mark.parametrize("link", ["symlink", "dangling", "hardlink"])
def test_a_lock_file_that_links_to_a_users_file_never_writes_that_file(tmp_path, link):
    """grc.lock as a symlink (or hard link) to a user's file: the lock opened it through
    the link and truncated the user's file to 'PID HOST START'."""
    exp = tmp_path / "exp"
    exp.mkdir()
    precious = tmp_path / "precious.txt"
    if link != "dangling":
        precious.write_text("my notes\n")
    if link == "hardlink":
        os.link(precious, exp / folder.LOCK_NAME)
    else:
        os.symlink(precious, exp / folder.LOCK_NAME)
    with pytest.raises(GrcError) as err:
        folder.Lock(exp).acquire()
    assert folder.LOCK_NAME in str(err.value) and err.value.exit_code == 2
    if link == "dangling":
        assert not precious.exists()  # not created through the link
    else:
        assert precious.read_text() == "my notes\n"


# ---------------------------------------------------------------- --out FILE --force onto what is not a file


def _fifo(path):
    os.mkfifo(path)
    return path


def test_write_atomic_never_replaces_a_fifo_or_device_even_when_forced(tmp_path):
    """``grc plan --out /dev/stdout --force`` (or any device / FIFO) replaced the node
    itself with a regular file (as root: /dev/null gone for everyone)."""
    node = _fifo(tmp_path / "pipe")
    with pytest.raises(GrcError) as err:
        folder.write_atomic(node, "{}")
    assert err.value.exit_code == 2 and "pipe" in str(err.value)
    assert stat.S_ISFIFO(os.lstat(node).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe"]


def test_plan_out_and_png_forced_onto_a_fifo_refuse_and_keep_it(tmp_path):
    for flag in ("--out", "--png"):
        node = _fifo(tmp_path / f"pipe{flag}")
        r = CliRunner().invoke(main, ["plan", "quick", flag, str(node), "--force"])
        assert r.exit_code == 2, r.output
        assert "Traceback" not in r.output and len(r.output.strip().splitlines()) == 1
        assert stat.S_ISFIFO(os.lstat(node).st_mode)


def test_plan_png_with_an_unknown_format_is_bad_input_before_anything_is_written(tmp_path):
    """``grc plan --png p.bogus --out p.json``: a matplotlib ValueError traceback (exit 1),
    after p.json had been written."""
    r = CliRunner().invoke(main, ["plan", "quick", "--out", str(tmp_path / "p.json"),
                                  "--png", str(tmp_path / "p.bogus")])
    assert r.exit_code == 2, r.output
    assert "--png" in r.output and len(r.output.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_plan_png_on_a_full_disk_is_one_line_and_leaves_nothing(tmp_path, monkeypatch):
    """A full disk (ENOSPC from savefig) was a PIL traceback."""
    import errno

    from matplotlib.figure import Figure

    def full(self, fname, *a, **k):
        if isinstance(fname, (str, os.PathLike)):
            open(fname, "wb").close()  # as a real full disk does: the file exists, then the write fails
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Figure, "savefig", full)
    r = CliRunner().invoke(main, ["plan", "quick", "--png", str(tmp_path / "p.png")])
    assert r.exit_code == 1, r.output
    assert "Traceback" not in r.output and "No space left" in r.output.strip().splitlines()[-1]
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- a flipped byte in a finished log


@pytest.fixture(scope="module")
def finished_log(tmp_path_factory):
    from test_logs import write_run

    path = tmp_path_factory.mktemp("flip") / "run-000.mcap"
    write_run(path, n_steps=12, chunk_size=2048)
    return path.read_bytes()


def _same_or_refused(read, data, reference):
    import io
    import json

    from grc.core.errors import LogError

    def key(r):
        return json.dumps([r.meta, r.plan, r.steps, r.summary, r.truth, r.replans], sort_keys=True, default=str)

    try:
        got = read(io.BytesIO(data))
    except LogError:
        return True
    return key(got) == key(reference)


def _flips(data):
    """Where one flipped bit does the most harm, for every record: its opcode, its length
    (a middle and the top byte: a huge or an overflowing length) and its first fields
    (ids, a topic's first characters, a chunk's sizes)."""
    for pos, _ in _record_offsets(data):
        yield from ((pos, 0), (pos, 7), (pos + 5, 7), (pos + 8, 7))
        yield from ((off, 0) for off in range(pos + 9, min(pos + 25, len(data)), 4))


@pytest.mark.parametrize("reader", ["read_whole", "read_run"])
def test_a_flipped_bit_in_any_record_is_refused_or_harmless(finished_log, reader):
    """A flipped bit in a chunk index (opcode 8 -> 9) or a channel record of the summary
    section (outside every chunk CRC) made the indexed reader skip a chunk, or file its
    messages under another topic, silently: read_whole (what --resume trusts as complete)
    and read_run (what the report reads) returned a log missing steps or truth. A
    flipped length or id raised OverflowError / MemoryError / KeyError (a traceback in
    --resume and the report) instead of LogError."""
    from grc.logs import reader as logs_reader

    read = getattr(logs_reader, reader)
    data = finished_log
    reference = read(io_bytes(data))
    bad = []
    for off, bit in _flips(data):
        flipped = bytearray(data)
        flipped[off] ^= 1 << bit
        try:
            if not _same_or_refused(read, bytes(flipped), reference):
                bad.append((off, bit, "different"))
        except Exception as err:  # noqa: BLE001 - any other exception is the defect
            bad.append((off, bit, type(err).__name__))
    assert bad == []


def io_bytes(data):
    import io

    return io.BytesIO(data)


# ---------------------------------------------------------------- a report killed half-way


def _dead_pid():
    import subprocess
    import sys

    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_a_report_killed_half_way_leaves_no_stage_that_outlives_the_next_report(tmp_path):
    """SIGKILL of ``grc report --out D`` left ``D/.D.XXXX.writing`` (half a report) behind,
    and every later kill added one: the user's folder filled with hidden half-reports.
    The next report removes the stages of writers that are gone; a live writer's stays."""
    import subprocess
    import sys

    from grc.report.staging import staged_folder

    out = tmp_path / "rep"
    out.mkdir()
    (out / "mine.txt").write_text("user file")
    killed = subprocess.Popen([sys.executable, "-c", (
        "import sys, time\n"
        "from grc.report.staging import staged_folder\n"
        "with staged_folder(sys.argv[1], replace=True) as stage:\n"
        "    (stage / 'index.html').write_text('half')\n"
        "    print('staged', flush=True)\n"
        "    time.sleep(60)\n"), str(out)], stdout=subprocess.PIPE, text=True)
    assert killed.stdout.readline().strip() == "staged"
    live = subprocess.Popen([sys.executable, "-c", (
        "import sys, time\n"
        "from grc.report.staging import staged_folder\n"
        "with staged_folder(sys.argv[1], replace=True) as stage:\n"
        "    print('staged', flush=True)\n"
        "    time.sleep(60)\n"), str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert live.stdout.readline().strip() == "staged"
        killed.kill()
        killed.wait()
        assert len([p for p in out.iterdir() if p.name.endswith(".writing")]) == 2
        with staged_folder(out, replace=True) as stage:
            (stage / "index.html").write_text("whole")
        left = sorted(p.name for p in out.iterdir())
        assert "mine.txt" in left and (out / "index.html").read_text() == "whole"
        assert len([n for n in left if n.endswith(".writing")]) == 1  # the live writer's, not the killed one's
    finally:
        live.kill()
        live.wait()
        killed.kill()


# ---------------------------------------------------------------- one-line usage errors


@pytest.mark.parametrize("args, where", [
    (["run", "--out"], "grc run"), (["plan", "quick", "--out"], "grc plan"), (["report", "--out"], "grc report"),
    (["sweep", "quick", "--set"], "grc sweep"), (["logs", "recover", "x.mcap", "--out"], "grc logs recover"),
    (["check", "d", "--baseline"], "grc check")])
def test_an_option_missing_its_value_names_the_command(args, where):
    """'Option --out requires an argument' came without the command ('Error: Option ...'),
    unlike every other usage error ('Error: grc run: ...')."""
    r = CliRunner().invoke(main, args, prog_name="grc")
    assert r.exit_code == 2
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"Error: {where}: "), lines


# ---------------------------------------------------------------- sweep values given twice


@pytest.mark.parametrize("axis", ["start=[0.12, 0.025, 0],[0.12, 0.025, 0.0]", "k={a: 1},{a: 1.0}",
                                  "k=[[1, 2]],[[1.0, 2e0]]", "k=0,-0.0"])
def test_a_sweep_value_given_twice_inside_a_list_or_mapping_is_refused(axis):
    """1 vs 1.0 was refused, but [0, 1] vs [0.0, 1] (a start pose, a rect) and
    {a: 1} vs {a: 1.0} were not: the same point ran twice under two names."""
    from grc.core.settings import FieldError
    from grc.run.sweep import parse_grid

    with pytest.raises(FieldError, match="given twice"):
        parse_grid((axis,))


def test_sweep_values_that_differ_are_kept():
    from grc.run.sweep import parse_grid

    grid = parse_grid(("k=[1, 2],[2, 1],[1, true],{a: 1},{b: 1},1,true",))
    assert len(grid["k"]) == 7


def test_report_force_over_a_folder_named_like_a_report_file_moves_nothing(tmp_path):
    """--force into a folder where a report file's name is a user's folder (summary.md/):
    the files sorted before it were already moved in (claims.csv replaced, index.html
    written) when the move failed; the error said the report was not written."""
    from grc.core.errors import ReportInputError
    from grc.report.staging import staged_folder

    out = tmp_path / "rep"
    (out / "summary.md").mkdir(parents=True)
    (out / "summary.md" / "mine.txt").write_text("user file")
    (out / "claims.csv").write_text("old report")
    with pytest.raises(ReportInputError, match="summary.md"):
        with staged_folder(out, replace=True) as stage:
            for name in ("claims.csv", "index.html", "summary.md", "zz.csv"):
                (stage / name).write_text("new")
    assert (out / "claims.csv").read_text() == "old report"
    assert sorted(p.name for p in out.iterdir()) == ["claims.csv", "summary.md"]
    assert (out / "summary.md" / "mine.txt").read_text() == "user file"


def test_a_report_onto_a_full_disk_is_a_failure_not_bad_input(tmp_path, monkeypatch):
    """A full disk while placing the report was ReportInputError (exit 2, 'bad input');
    a full or read-only disk is exit 1 (OutputError), as for grc run and grc plan."""
    import errno

    from grc.core.errors import OutputError
    from grc.report import staging

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(staging, "_place", full)
    with pytest.raises(OutputError, match="No space left") as err:
        with staging.staged_folder(tmp_path / "rep", replace=False) as stage:
            (stage / "index.html").write_text("x")
    assert err.value.exit_code == 1
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- run options that are not numbers


@pytest.mark.parametrize("value", ["nan", "inf", "1e309"])
@pytest.mark.parametrize("command", ["run", "sweep"])
def test_a_timeout_that_is_not_a_finite_number_is_refused_before_anything_is_written(tmp_path, command, value):
    """--timeout nan passed click's FloatRange (NaN compares False with the bound), ran,
    and wrote '"timeout": NaN' into options.json (not JSON); inf wrote 'Infinity'."""
    args = [command, "quick", "--out", str(tmp_path / "out"), "--runs", "1", "--timeout", value]
    if command == "sweep":
        args += ["--set", "perception.influence=0.001,0.002"]
    r = CliRunner().invoke(main, args, prog_name="grc")
    assert r.exit_code == 2, r.output
    assert "--timeout" in r.output and len(r.output.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------- grc plan's numbers


@pytest.mark.parametrize("args", [["-w", "nan"], ["--pareto", "0:1:100000000"], ["--pareto", "0:1:1e9"]])
def test_plan_refuses_a_nan_weight_and_an_unbounded_pareto_sweep(tmp_path, args):
    """-w nan passed FloatRange(0, 1) and failed later as a PlanningError (exit 1, after
    the scenario was planned); --pareto 0:1:100000000 planned 10^8 times with no output
    (hours): the count is bounded like every other work a command line can ask for."""
    r = CliRunner().invoke(main, ["plan", "quick", "--out", str(tmp_path / "p.json"), *args], prog_name="grc")
    assert r.exit_code == 2, r.output
    assert len(r.output.strip().splitlines()) == 1 and args[0] in r.output
    assert list(tmp_path.iterdir()) == []


def test_a_lock_released_between_open_and_check_is_taken_not_refused(tmp_path, monkeypatch):
    """The holder unlinks grc.lock as it releases; a contender that opened the file just
    before sees 0 links. That is a lock to take again, not 'a hard link' to refuse."""
    exp = tmp_path / "exp"
    exp.mkdir()
    (exp / folder.LOCK_NAME).write_text("")
    real_open, calls = os.open, []

    def open_then_released(path, flags, *mode):
        fd = real_open(path, flags, *mode)
        if not calls and str(path).endswith(folder.LOCK_NAME):
            calls.append(path)
            os.unlink(path)  # the holder's release, right after our open
        return fd

    monkeypatch.setattr(folder.os, "open", open_then_released)
    with folder.Lock(exp) as lock:
        assert lock.held and calls
        assert folder.Holder.parse((exp / folder.LOCK_NAME).read_text()).pid == os.getpid()


def test_write_atomic_never_writes_through_a_link_at_its_temporary_name(tmp_path):
    """``plan.json.part`` as a symlink to a user's file: write_atomic opened it with
    open(..., 'wb'), following the link, and truncated the user's file."""
    precious = tmp_path / "precious.txt"
    precious.write_text("my notes\n")
    os.symlink(precious, tmp_path / "plan.json.part")
    try:
        folder.write_atomic(tmp_path / "plan.json", "{}")
    except GrcError:
        pass
    assert precious.read_text() == "my notes\n"
    assert (tmp_path / "plan.json.part").is_symlink()  # not ours to remove either


def test_plan_png_never_writes_through_or_removes_a_file_at_its_temporary_name(tmp_path):
    """``grc plan --png p.png`` drew into ``.p.png.writing`` with savefig(path), through a
    symlink there (the user's file overwritten by a PNG), and removed that name after."""
    precious = tmp_path / "precious.txt"
    precious.write_text("my notes\n")
    os.symlink(precious, tmp_path / ".p.png.writing")
    r = CliRunner().invoke(main, ["plan", "quick", "--png", str(tmp_path / "p.png")], prog_name="grc")
    assert "Traceback" not in r.output
    assert precious.read_text() == "my notes\n"
    assert (tmp_path / ".p.png.writing").is_symlink()
    assert r.exit_code == 0 and (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"  # drawn beside it
    assert sorted(p.name for p in tmp_path.iterdir()) == [".p.png.writing", "p.png", "precious.txt"]
