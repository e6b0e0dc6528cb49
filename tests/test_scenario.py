from pathlib import Path

import numpy as np
import pytest
import yaml

from grc.core import perturb
from grc.backends import load_scenario, scenario_from_data, scenario_schema
from grc.core.errors import ScenarioError

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = sorted((ROOT / "scenarios").glob("*.yaml"))


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_every_shipped_scenario_validates(path):
    s = load_scenario(path)
    assert s.name == path.stem
    assert len(s.controllers) >= 1 and s.runs >= 1
    assert len(perturb.moved_blocks(s.model, s.real)) >= 1


def test_paper_scenario_facts():
    s = load_scenario(ROOT / "scenarios" / "paper.yaml")
    assert s.model.shape == (116, 84)
    assert len(s.model.blocks) == 8
    assert np.allclose(s.start, [0.21, 0.02, 0]) and np.allclose(s.goal, [0.21, 0.52, 0])
    assert [p.name for p in s.passages] == ["passage 1", "passage 2", "passage 3"]
    assert {c.kind for c in s.controllers} >= {"open_loop", "grc", "grc_damped"}


def test_resolved_scenario_round_trips_and_hash_is_stable():
    s = load_scenario(ROOT / "scenarios" / "quick.yaml")
    again = scenario_from_data(yaml.safe_load(yaml.safe_dump(s.resolved)), "again")
    assert again.sha256 == s.sha256
    assert np.allclose(again.real.blocks[0].polygon, s.real.blocks[0].polygon)


def minimal() -> dict:
    return {
        "name": "t",
        "map": {"width": 0.2, "height": 0.2, "cell": 0.005},
        "blocks": [{"name": "A", "rect": [0.0, 0.08, 0.06, 0.04]}, {"name": "rock", "rect": [0.15, 0.15, 0.02, 0.02], "material": "rigid"}],
        "materials": {"foam": {}, "rigid": {"deformability": 0.0}},
        "start": [0.1, 0.03, 0.0],
        "goal": [0.1, 0.13, 0.0],
    }


def test_minimal_scenario_gets_defaults():
    s = scenario_from_data(minimal())
    assert s.runs == 10 and s.planner.headings == 16 and s.backend.name == "sim"
    assert s.resolved["camera"]["px_per_mm"] == 1.0


def edit(path: str, value):
    data = minimal()
    keys = path.split(".")
    node = data
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node[k]
    last = keys[-1]
    if value is DELETE:
        del node[last]
    elif isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return data


DELETE = object()

BAD = [
    ("map.cell", -0.005, "map.cell", "must be > 0"),
    ("map.width", "wide", "map.width", "expected a number"),
    ("map.colour", "red", "map.colour", "unknown key"),
    ("blocks.0.rect", [0, 0, -1, 1], "blocks[0].rect", "width and height"),
    ("blocks.0.material", "steel", "blocks[0].material", "unknown material"),
    ("blocks.1.name", "A", "blocks[1].name", "duplicate block"),
    ("start", [0.5, 0.03, 0.0], "start", "not inside"),
    ("goal", [0.16, 0.13, 0.0], "goal", "rigid obstacle 'rock'"),
    ("start", [0.1, 0.03], "start", "expected 3 items"),
    ("experiment", {"runs": 0}, "experiment.runs", "must be >= 1"),
    ("experiment", {"controllers": [{"name": "x", "kind": "pid"}]}, "experiment.controllers[0]", ""),
    ("perturbations", [{"op": "melt", "block": "A"}], "perturbations[0].op", "unknown op"),
    ("perturbations", [{"op": "offset", "blocks": ["Z"], "by": [0, 0]}], "perturbations[0]", "unknown block 'Z'"),
    ("planner", {"w": 2}, "planner.w", "must be in [0, 1]"),
    ("camera", {"px_per_mm": 0}, "camera.px_per_mm", "must be > 0"),
    ("name", DELETE, "name", "required"),
]


@pytest.mark.parametrize("path,value,field,message", BAD, ids=[b[2] + ":" + b[3] for b in BAD])
def test_bad_values_name_the_field(path, value, field, message):
    with pytest.raises(ScenarioError) as e:
        scenario_from_data(edit(path, value), "bad.yaml")
    assert e.value.field.startswith(field)
    assert message in e.value.problem
    assert str(e.value).startswith("bad.yaml: ")


HOSTILE = {
    "broken.yaml": b"name: [unclosed\n",
    "list.yaml": b"- 1\n- 2\n",
    "empty.yaml": b"",
    "binary.yaml": bytes(range(256)),
    "object.yaml": b"name: !!python/object/apply:os.system ['echo pwned']\n",
    "dupe.yaml": b"name: a\nname: b\n",
    "scalar.yaml": b"42\n",
}


@pytest.mark.parametrize("name", sorted(HOSTILE))
def test_hostile_files_are_refused(tmp_path, name):
    p = tmp_path / name
    p.write_bytes(HOSTILE[name])
    with pytest.raises(ScenarioError) as e:
        load_scenario(p)
    assert str(p) in str(e.value)


def test_missing_file_is_a_scenario_error(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "nope.yaml")


def test_json_schema_accepts_shipped_scenarios():
    jsonschema = pytest.importorskip("jsonschema")
    schema = scenario_schema()
    for path in SHIPPED:
        jsonschema.validate(yaml.safe_load(path.read_text()), schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({**minimal(), "colour": 1}, schema)
