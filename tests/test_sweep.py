"""--set overrides (grc run / plan) and grc sweep (issue 14, HELPERS.md interface 5)."""

import json
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner

from grc import logs
from grc.backends import SETTINGS, load_scenario
from grc.cli.main import main
from grc.core.errors import ScenarioError
from grc.run import sweep as sw
from grc.scenario import load as load_with

ROOT = Path(__file__).resolve().parent.parent
QUICK = str(ROOT / "scenarios" / "quick.yaml")


def grc(*args):
    return CliRunner().invoke(main, list(args))


def test_overrides_apply_and_are_recorded_only_when_given():
    plain = load_scenario(QUICK)
    assert "overrides" not in plain.resolved
    s = load_with(QUICK, SETTINGS, {"perception.influence": 0.005, "experiment.runs": 3,
                                    "experiment.controllers[2].alpha": 1.0, "perturbations[0].by": 0.002})
    assert s.perception.influence == 0.005 and s.runs == 3 and s.controllers[2].alpha == 1.0
    assert s.resolved["perturbations"][0]["by"] == 0.002
    assert s.resolved["overrides"] == {"perception.influence": 0.005, "experiment.runs": 3,
                                       "experiment.controllers[2].alpha": 1.0, "perturbations[0].by": 0.002}
    assert s.sha256 != plain.sha256
    # the resolved scenario (as scenario.yaml holds it) loads to the same scenario
    again = load_with.__globals__["from_data"](yaml.safe_load(yaml.safe_dump(s.resolved)), SETTINGS, "again")
    assert again.sha256 == s.sha256


@pytest.mark.parametrize("key,value,field", [
    ("perception.influnce", 0.1, "perception.influnce"),
    ("experiment.controllers[9].alpha", 1.0, "experiment.controllers[9]"),
    ("experiment.runs", "many", "experiment.runs"),
    ("experiment.runs", 10**9, "experiment.runs"),
    ("map.cell.x", 1, "map.cell"),
    ("name", "a/b", "name"),
])
def test_bad_overrides_name_the_path(key, value, field):
    with pytest.raises(ScenarioError) as e:
        load_with(QUICK, SETTINGS, {key: value})
    assert e.value.field.startswith(field), e.value


def test_run_and_plan_take_set_and_refuse_bad_keys(tmp_path):
    r = grc("plan", QUICK, "--set", "planner.w=0.9", "--out", str(tmp_path / "p.json"))
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "p.json").read_text())["w"] == 0.9
    for bad in ("perception.nope=1", "experiment..runs=1", "runs"):
        r = grc("run", QUICK, "--set", bad, "--out", str(tmp_path / "o"))
        assert r.exit_code == 2 and "Traceback" not in r.output, r.output
        assert not (tmp_path / "o").exists()
    r = grc("run", QUICK, "--set", "experiment.runs=1", "--controller", "open-loop", "--workers", "1",
            "--camera-every", "0", "--out", str(tmp_path / "o"))
    assert r.exit_code == 0, r.output
    assert len(list((tmp_path / "o" / "quick" / "open-loop").glob("run-*.mcap"))) == 1
    meta = logs.read_meta(tmp_path / "o" / "quick" / "open-loop" / "run-000.mcap")
    assert meta["scenario"]["overrides"] == {"experiment.runs": 1}
    assert yaml.safe_load((tmp_path / "o" / "quick" / "scenario.yaml").read_text())["overrides"] == {"experiment.runs": 1}


def test_grid_parsing_and_point_names():
    grid = sw.parse_grid(("perception.influence=0.001,0.01", "perturbations[0].by=[0, 0.01],0.002"))
    pts = sw.points(grid)
    assert len(pts) == 4
    assert pts[0].values == {"perception.influence": 0.001, "perturbations[0].by": [0, 0.01]}
    names = [p.name for p in pts]
    assert len(set(names)) == 4
    from grc.scenario.limits import FOLDER_NAME

    assert all(FOLDER_NAME.fullmatch(n) for n in names), names
    assert names[0].startswith("perception.influence-0.001_")


def test_sweep_runs_every_point_writes_sweep_json_and_resumes(tmp_path):
    out = tmp_path / "sw"
    args = ["sweep", QUICK, "--set", "perception.influence=0.002,0.01", "--runs", "1", "--controller", "open-loop",
            "--controller", "grc-one-step", "--workers", "1", "--camera-every", "0", "--out", str(out)]
    r = grc(*args)
    assert r.exit_code == 0, r.output
    record = json.loads((out / "sweep.json").read_text())
    assert record.pop("options") == {"runs": 1, "controllers": ["open-loop", "grc-one-step"], "seed": None,
                                     "backend": None, "camera_every": 0, "timeout": 600.0}
    assert record == {"scenario": "quick", "keys": ["perception.influence"], "runs": 1, "points": [
        {"name": "perception.influence-0.002", "values": {"perception.influence": 0.002},
         "experiment": "perception.influence-0.002/quick"},
        {"name": "perception.influence-0.01", "values": {"perception.influence": 0.01},
         "experiment": "perception.influence-0.01/quick"}]}
    for p in record["points"]:
        exp = out / p["experiment"]
        assert {f.name for f in exp.iterdir()} >= {"scenario.yaml", "plan.json", "provenance.json", "options.json"}
        run = logs.read_run(exp / "grc-one-step" / "run-000.mcap")
        assert run.meta["scenario"]["perception"]["influence"] == p["values"]["perception.influence"]
        assert run.summary["status"] == "complete"
    a, b = (logs.read_summary(out / p["experiment"] / "grc-one-step" / "run-000.mcap")["total_cost"]
            for p in record["points"])
    assert a != b  # the swept value changes the outcome
    victim = out / record["points"][1]["experiment"] / "open-loop" / "run-000.mcap"
    victim.unlink()
    r = grc("sweep", QUICK, "--out", str(out), "--resume", "--workers", "1")
    assert r.exit_code == 0, r.output
    assert "3 already complete" in r.output and victim.exists()


def test_sweep_validates_every_point_before_writing(tmp_path):
    r = grc("sweep", QUICK, "--set", "planner.w=0.5,2.0", "--out", str(tmp_path / "sw"))
    assert r.exit_code == 2 and "planner.w" in r.output and "Traceback" not in r.output
    assert not (tmp_path / "sw").exists()
    r = grc("sweep", QUICK, "--out", str(tmp_path / "sw"))
    assert r.exit_code == 2 and not (tmp_path / "sw").exists()


def test_progress_lines_without_a_terminal(tmp_path):
    r = grc("run", QUICK, "--runs", "1", "--workers", "1", "--camera-every", "0", "--out", str(tmp_path))
    assert r.exit_code == 0, r.output
    lines = [line for line in r.output.splitlines() if line.startswith("progress:")]
    assert lines[-1].startswith("progress: 4/4 executions (100%)") and 2 <= len(lines) <= 11


def test_a_sweep_never_overwrites_another_sweeps_record(tmp_path):
    out = tmp_path / "sw"
    base = ["sweep", "quick", "--runs", "1", "--controller", "open-loop", "--out", str(out), "--quiet"]
    assert grc(*base, "--set", "perception.influence=0.002,0.01").exit_code == 0
    before = (out / "sweep.json").read_text()
    r = grc(*base, "--set", "camera.noise_std=1.0,2.0")
    assert r.exit_code == 2 and "holds another sweep" in r.output
    assert (out / "sweep.json").read_text() == before
    assert grc(*base, "--set", "perception.influence=0.002,0.01").exit_code == 0  # the same grid: a rerun


def test_resume_reapplies_the_overrides_the_experiment_was_started_with(tmp_path):
    base = ["run", "quick", "--runs", "1", "--controller", "open-loop", "--out", str(tmp_path), "--quiet"]
    assert grc(*base, "--set", "perception.influence=0.005").exit_code == 0
    log = tmp_path / "quick" / "open-loop" / "run-000.mcap"
    before = log.read_bytes()
    r = grc("run", "quick", "--out", str(tmp_path), "--resume", "--quiet")
    assert r.exit_code == 0, r.output
    assert "1 already complete" in r.output and log.read_bytes() == before
