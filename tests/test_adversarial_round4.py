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
