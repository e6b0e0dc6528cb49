"""The command line: exit codes, clear errors, nothing written on bad input."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from grc.cli.main import main

ROOT = Path(__file__).resolve().parent.parent
QUICK = str(ROOT / "scenarios" / "quick.yaml")
QUICK_TEXT = Path(QUICK).read_bytes()


def invoke(*args):
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


def test_help_is_fast_and_light():
    code = ("import sys, grc.cli.main; heavy = {'pymunk', 'cv2', 'matplotlib', 'pandas', 'numba', 'mcap'} & set(sys.modules);"
            "print(sorted(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"


def test_scenarios_validate_shipped():
    r = invoke("scenarios", "validate", *sorted(str(p) for p in (ROOT / "scenarios").glob("*.yaml")))
    assert r.exit_code == 0 and r.output.count("ok") == len(list((ROOT / "scenarios").glob("*.yaml")))


def test_scenarios_show_fills_defaults():
    r = invoke("scenarios", "show", QUICK)
    assert r.exit_code == 0
    assert "noise_floor_frames" in r.output and "heading_weight" in r.output


def test_scenarios_schema_is_json():
    r = invoke("scenarios", "schema")
    schema = json.loads(r.output)
    assert schema["properties"]["map"]["required"] == ["width", "height", "cell"]


def test_scenarios_list_names_shipped():
    r = invoke("scenarios", "list")
    assert "paper" in r.output and "quick" in r.output


HOSTILE = {
    "broken.yaml": b"name: [unclosed\n",
    "list.yaml": b"- a\n- b\n",
    "unknown.yaml": b"name: x\nmap: {width: 0.2, height: 0.2, cell: 0.005}\nblocks: []\nstart: [0.1, 0.05, 0]\ngoal: [0.1, 0.1, 0]\ncolour: red\n",
    "binary.yaml": bytes(range(256)) * 4,
    "object.yaml": b"name: !!python/object/apply:os.system ['touch /tmp/grc-pwned']\n",
    "bomb.yaml": b"a: &a [x, x, x, x, x, x, x, x, x]\n" + b"".join(
        f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join(['*' + chr(97 + i)] * 9)}]\n".encode() for i in range(8)),
    "deep.yaml": b"[" * 100_000 + b"]" * 100_000,
    "controller.yaml": QUICK_TEXT.replace(b"name: grc-one-step,", b"name: " + b"c" * 300 + b","),
    "op.yaml": QUICK_TEXT.replace(b"op: stiffness", b"op: {x: 1}"),
    "runs.yaml": QUICK_TEXT.replace(b"runs: 2", b"runs: 1000000000"),
    "offmap.yaml": QUICK_TEXT.replace(b"op: stiffness, blocks: [R], factor: 1.2",
                                      b"op: offset, blocks: [R], by: [0.5, 0]"),
}


@pytest.mark.parametrize("name", sorted(HOSTILE))
@pytest.mark.parametrize("command", [["plan"], ["run"], ["scenarios", "validate"], ["scenarios", "show"]])
def test_hostile_scenarios_exit_2_without_traceback_or_output(tmp_path, name, command):
    bad = tmp_path / name
    bad.write_bytes(HOSTILE[name])
    out = tmp_path / "out"
    extra = ["--out", str(out / "plan.json")] if command == ["plan"] else ["--out", str(out)] if command == ["run"] else []
    r = CliRunner().invoke(main, [*command, str(bad), *extra])
    assert r.exit_code == 2, r.output
    assert "Traceback" not in r.output
    assert str(bad) in r.output
    assert len(r.output) < 400 and r.output.count("\n") <= 2, r.output
    assert not out.exists()
    assert not Path("/tmp/grc-pwned").exists()


def test_unknown_key_names_the_field(tmp_path):
    bad = tmp_path / "unknown.yaml"
    bad.write_bytes(HOSTILE["unknown.yaml"])
    r = CliRunner().invoke(main, ["scenarios", "validate", str(bad)])
    assert "colour: unknown key" in r.output


def test_plan_writes_json_with_contract_keys_and_png(tmp_path):
    r = invoke("plan", QUICK, "--out", str(tmp_path / "plan.json"), "--png", str(tmp_path / "plan.png"))
    assert r.exit_code == 0, r.output
    plan = json.loads((tmp_path / "plan.json").read_text())
    assert {"states", "planned_cost", "length", "cost", "value", "w"} <= set(plan)
    assert len(plan["states"]) == len(plan["planned_cost"]) > 2
    assert (tmp_path / "plan.png").stat().st_size > 1000


def test_plan_pareto_front(tmp_path):
    r = invoke("plan", QUICK, "--pareto", "0:1:5", "--out", str(tmp_path / "front.json"))
    assert r.exit_code == 0, r.output
    front = json.loads((tmp_path / "front.json").read_text())
    lengths = [p["length"] for p in front]
    costs = [p["cost"] for p in front]
    assert lengths == sorted(lengths) and costs == sorted(costs, reverse=True)


def test_bad_pareto_is_usage_error():
    r = CliRunner().invoke(main, ["plan", QUICK, "--pareto", "0:2"])
    assert r.exit_code == 2 and "--pareto" in r.output


@pytest.mark.parametrize("kind", ["fifo", "dev-zero", "directory"])
def test_files_that_are_not_regular_are_refused_without_hanging(tmp_path, kind):
    import os

    target = {"fifo": tmp_path / "s.yaml", "dev-zero": Path("/dev/zero"), "directory": tmp_path}[kind]
    if kind == "fifo":
        os.mkfifo(target)
    r = subprocess.run([sys.executable, "-m", "grc", "run", str(target), "--out", str(tmp_path / "out")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and ("regular" in r.stderr or "directory" in r.stderr), r.stderr
    assert not (tmp_path / "out").exists()


def test_scenarios_show_explain_gives_every_key_a_value_and_description():
    r = invoke("scenarios", "show", QUICK, "--explain")
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    assert any(line.startswith("perception.influence = 0.01  # Metres") for line in lines)
    assert any(line.startswith("experiment.controllers[1].lookahead = 0  #") for line in lines)
    assert any(line.startswith("perturbations[0].by = 0.004  # How much narrower") for line in lines)
    assert all("  # " in line for line in lines), [line for line in lines if "  # " not in line]


def test_backend_choices_come_from_the_registry(monkeypatch):
    from grc import backends
    from grc.backends.sim.settings import SimSettings

    monkeypatch.setitem(backends.REGISTRY, "toy", backends.Registration("x:Y", SimSettings))
    r = CliRunner().invoke(main, ["run", QUICK, "--backend", "nope"])
    assert r.exit_code == 2 and "toy" in r.output and "sim" in r.output
