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
