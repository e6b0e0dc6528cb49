"""grc check: baseline statistics, tolerance, the verdicts and exit codes."""

from __future__ import annotations

import json
import re

import pytest
from click.testing import CliRunner
from test_report import CONTROLLERS, write_experiment, cli

from grc.report import baseline as check


@pytest.fixture(scope="module")
def logs_root(tmp_path_factory):
    return tmp_path_factory.mktemp("check")


@pytest.fixture(scope="module")
def reference(logs_root):
    """An experiment and its baseline, written with --update."""
    exp_dir = write_experiment(logs_root / "ref", runs=2, frames=False)
    baseline = logs_root / "baseline" / "quick.json"
    result = CliRunner().invoke(cli(), ["check", str(exp_dir), "--baseline", str(baseline), "--update"])
    assert result.exit_code == 0, result.output
    assert "baseline written" in result.output
    return exp_dir, baseline


def run_check(exp_dir, baseline, *extra):
    return CliRunner().invoke(cli(), ["check", str(exp_dir), "--baseline", str(baseline), *extra])


# ---------------------------------------------------------------- the file
def test_baseline_format(reference):
    _, baseline = reference
    data = json.loads(baseline.read_text())
    assert data["format"] == check.BASELINE_FORMAT and data["scenario"] == "quick"
    assert list(data["controllers"]) == list(CONTROLLERS)
    ol = data["controllers"]["open-loop"]
    base = 10 * 11 + 19
    assert ol["runs"] == 2 and ol["complete"] == 2 and ol["kind"] == "open_loop"
    assert ol["mean_total_cost"] == pytest.approx(3 * base + 1.5)  # runs 0 and 1: + 0.1 x 30 x 0.5
    assert ol["max_total_cost"] == pytest.approx(3 * base + 3.0)
    assert ol["passage_mean_cost"] == {"passage 1": pytest.approx(3 * 110 + 0.55)}
    assert check.read_baseline(baseline) == data


def test_update_then_check_is_clean(reference):
    result = run_check(*reference)
    assert result.exit_code == 0, result.output
    assert "ok" in result.output and "within tolerance" in result.output


# ---------------------------------------------------------------- moves
def test_small_drift_within_tolerance(logs_root, reference):
    exp_dir = write_experiment(logs_root / "drift", runs=2, frames=False, scale={"grc-zero-step": 1.02})
    result = run_check(exp_dir, reference[1])
    assert result.exit_code == 0, result.output


def test_regression_named_with_direction(logs_root, reference):
    exp_dir = write_experiment(logs_root / "worse", runs=2, frames=False, scale={"grc-zero-step": 1.2})
    result = run_check(exp_dir, reference[1])
    assert result.exit_code == 1, result.output
    lines = [line for line in result.output.splitlines() if line.startswith("grc-zero-step")]
    moved = {line.split()[1] for line in lines}
    assert moved == {"mean_total_cost", "max_total_cost", "passage_mean_cost[passage"}  # "[passage 1]" splits
    assert all(line.endswith("regression") and re.search(r"\+19\.\d%", line) for line in lines)
    assert "open-loop" not in result.output.split("check:")[0]
    assert "3 of" in result.output and "--update" in result.output


def test_improvement_also_fails(logs_root, reference):
    exp_dir = write_experiment(logs_root / "better", runs=2, frames=False, scale={"open-loop": 0.5})
    result = run_check(exp_dir, reference[1])
    assert result.exit_code == 1
    assert "improvement" in result.output and re.search(r"-49\.\d%", result.output)
    assert "regression" not in result.output


def test_looser_rtol_accepts(logs_root, reference):
    exp_dir = write_experiment(logs_root / "worse2", runs=2, frames=False, scale={"grc-zero-step": 1.2})
    assert run_check(exp_dir, reference[1], "--rtol", "0.25").exit_code == 0


def test_aborted_run_is_a_completion_regression(logs_root, reference):
    exp_dir = write_experiment(logs_root / "abort", runs=2, frames=False, abort={"grc-one-step": (1, 12)})
    result = run_check(exp_dir, reference[1])
    assert result.exit_code == 1
    line = next(line for line in result.output.splitlines() if line.startswith("grc-one-step  complete"))
    assert line.split()[2:4] == ["2", "1"] and line.endswith("regression")


def test_missing_and_new_controllers(logs_root, reference):
    exp_dir = write_experiment(logs_root / "fewer", ["open-loop", "grc-zero-step"], runs=2, frames=False)
    result = run_check(exp_dir, reference[1])
    assert result.exit_code == 1 and "grc-one-step" in result.output and "missing" in result.output
    baseline = logs_root / "small.json"
    assert run_check(exp_dir, baseline, "--update").exit_code == 0
    result = run_check(reference[0], baseline)
    assert result.exit_code == 1 and "new" in result.output


# ---------------------------------------------------------------- usage
def test_missing_baseline_exits_2(reference, tmp_path):
    result = run_check(reference[0], tmp_path / "none.json")
    assert result.exit_code == 2 and "--update" in result.stderr and "Traceback" not in result.output


@pytest.mark.parametrize("content", ["{not json", json.dumps({"controllers": {}}), json.dumps([1, 2])])
def test_bad_baseline_exits_2(reference, tmp_path, content):
    bad = tmp_path / "bad.json"
    bad.write_text(content)
    result = run_check(reference[0], bad)
    assert result.exit_code == 2 and str(bad) in result.stderr


@pytest.mark.parametrize("update", [False, True])
def test_no_logs_exits_2_and_writes_nothing(reference, tmp_path, update):
    empty = tmp_path / "empty"
    empty.mkdir()
    target = tmp_path / "new.json" if update else reference[1]
    for logdir in (empty, tmp_path / "absent"):
        result = run_check(logdir, target, *(["--update"] if update else []))
        assert result.exit_code == 2, result.output
        assert "no run logs" in result.stderr or "no such folder" in result.stderr
    assert not (tmp_path / "new.json").exists()


def test_negative_rtol_is_usage_error(reference):
    assert run_check(*reference, "--rtol", "-1").exit_code == 2


# ---------------------------------------------------------------- compare, unit
def stats(**controllers):
    return {"format": check.BASELINE_FORMAT, "controllers": controllers}


def entry(mean=100.0, peak=120.0, complete=2, runs=2, passages=None):
    return {"kind": "grc", "runs": runs, "complete": complete, "mean_total_cost": mean, "max_total_cost": peak,
            "passage_mean_cost": passages if passages is not None else {"p": 1.0}}


def test_tolerance_is_atol_plus_rtol_times_baseline():
    base = stats(c=entry(mean=1000.0, passages={"p": 0.0}))
    assert check.compare(stats(c=entry(mean=1049.0, passages={"p": 4.9})), base).ok  # 5 % and 5 mm^2
    moved = check.compare(stats(c=entry(mean=1056.0, passages={"p": 0.0})), base).changes
    assert [(c.statistic, c.verdict) for c in moved] == [("mean_total_cost", "regression")]
    assert moved[0].delta == pytest.approx(56.0) and moved[0].relative == pytest.approx(0.056)
    near_zero = check.compare(stats(c=entry(passages={"p": 6.0})), stats(c=entry(passages={"p": 0.0})))
    assert [c.statistic for c in near_zero.changes] == ["passage_mean_cost[p]"]
    assert near_zero.changes[0].relative is None  # relative to zero: undefined, shown as "-"
    assert check.compare(stats(c=entry(passages={"p": 6.0})), stats(c=entry(passages={"p": 0.0})), atol=10).ok


def test_nulls_counts_and_passages():
    base = stats(c=entry(mean=None, passages={"p": 1.0, "q": 2.0}))
    same = check.compare(stats(c=entry(mean=None, passages={"p": 1.0, "q": 2.0})), base)
    assert same.ok and same.checked == 2 + 2 + 2
    cur = stats(c=entry(mean=50.0, complete=3, runs=3, passages={"p": 1.0, "r": 2.0}))
    got = {(c.statistic, c.verdict) for c in check.compare(cur, base).changes}
    assert got == {("runs", "changed"), ("complete", "improvement"), ("mean_total_cost", "new"),
                   ("passage_mean_cost[q]", "missing"), ("passage_mean_cost[r]", "new")}


def test_format_changes_table():
    comp = check.compare(stats(c=entry(mean=200.0)), stats(c=entry(mean=100.0), d=entry()))
    text = check.format_changes(comp).splitlines()
    assert text[0].split() == ["controller", "statistic", "baseline", "current", "change", "change", "%", "verdict"]
    assert text[2].split() == ["c", "mean_total_cost", "100", "200", "+100", "+100.0%", "regression"]
    assert text[3].split()[:2] == ["d", "controller"] and text[3].endswith("missing")


# ---------------------------------------------------------------- hostile logs and baselines
def test_null_total_in_a_complete_run_fails(logs_root, reference):
    exp_dir = write_experiment(logs_root / "nulltotal", runs=2, frames=False,
                               summary_patch={("grc-zero-step", 0): {"total_cost": None}})
    result = run_check(exp_dir, reference[1])
    assert result.exit_code == 1, result.output
    assert "total_cost is null on a complete run" in result.stderr and "check: ok" not in result.output
    assert "check: failed: 1 problem(s)" in result.output


def test_unreadable_logs_are_counted(logs_root, reference):
    exp_dir = write_experiment(logs_root / "damaged", runs=2, frames=False)
    (exp_dir / "open-loop" / "run-001.mcap").write_bytes(b"garbage")
    result = run_check(exp_dir, reference[1])
    assert result.exit_code == 1
    assert "1 of 6 log(s) could not be read" in result.output and "Traceback" not in result.output
    update = run_check(exp_dir, logs_root / "from-damaged.json", "--update")
    assert update.exit_code == 1 and "baseline not written" in update.output
    assert not (logs_root / "from-damaged.json").exists()


def test_fifo_baseline_does_not_hang(reference, tmp_path):
    import os

    fifo = tmp_path / "baseline.json"
    os.mkfifo(fifo)
    result = run_check(reference[0], fifo)
    assert result.exit_code == 2 and "not a regular file" in result.stderr


def test_huge_baseline_is_refused(reference, tmp_path):
    big = tmp_path / "big.json"
    with open(big, "wb") as f:
        f.truncate(check.MAX_BASELINE_BYTES + 1)
    result = run_check(reference[0], big)
    assert result.exit_code == 2 and "at most" in result.stderr


def test_mixed_scenario_versions_refused_by_check(logs_root, reference):
    exp_dir = write_experiment(logs_root / "mixed", runs=2, frames=False, sha={"grc-one-step": "0" * 64})
    result = run_check(exp_dir, reference[1])
    assert result.exit_code == 2 and "2 versions of the scenario" in result.stderr
