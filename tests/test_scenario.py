from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, strategies as st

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


# --- What a scenario may cost: every refusal names the field and the limit, before allocating.

def quick() -> dict:
    return yaml.safe_load((ROOT / "scenarios" / "quick.yaml").read_text())


def with_(path: str, value) -> dict:
    data = quick()
    node = data
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node[k]
    node[int(keys[-1]) if isinstance(node, list) else keys[-1]] = value
    return data


BOWTIE = [[0.0, 0.0], [0.04, 0.02], [0.04, 0.0], [0.0, 0.01]]
TOO_COSTLY = [
    ("map.width", 1e308, "map.width", "too many"),
    ("map", {"width": 100.0, "height": 100.0, "cell": 0.001}, "map.cell", "MAX_COST_VOLUME"),
    ("planner.headings", 1_000_000, "map.cell", "cost volume"),
    ("planner.headings", 720, "planner.headings", "MAX_HEADINGS"),
    ("perturbations.1.vertices_per_edge", 100_000_000, "perturbations[1].vertices_per_edge", "MAX_VERTICES"),
    ("perturbations.1.vertices_per_edge", 1e8, "perturbations[1].vertices_per_edge", "expected an integer"),
    ("camera.px_per_mm", 1000, "camera.px_per_mm", "MAX_CAMERA_PIXELS"),
    ("camera.noise_floor_frames", 10**6, "camera.noise_floor_frames", "MAX_NOISE_FLOOR_FRAMES"),
    ("experiment.runs", 10**9, "experiment.runs", "MAX_RUNS"),
    ("name", "x" * 300, "name", "1 to 64 characters"),
    ("name", "a\0b", "name", "letters, digits"),
    ("name", "../etc", "name", "letters, digits"),
    ("experiment.controllers.0.name", "c" * 300, "experiment.controllers[0].name", "1 to 64"),
    ("experiment.controllers.0.name", "a/b", "experiment.controllers[0].name", "folder"),
    ("blocks.0.name", "L\nR", "blocks[0].name", "control characters"),
    ("perturbations.0.op", {"x": 1}, "perturbations[0].op", "unknown op"),
    ("robot", {"footprint": BOWTIE}, "robot.footprint", "not a simple polygon"),
    ("blocks.0", {"name": "L", "polygon": [[p[0], p[1] + 0.09] for p in BOWTIE]}, "blocks[0]", "not a simple polygon"),
    ("perturbations", [{"op": "offset", "blocks": ["L"], "by": [1.0, 0.0]}], "perturbations", "outside the"),
    ("perturbations", [{"op": "grow", "block": "R", "side": "right", "by": 0.05}], "perturbations", "outside the"),
]


@pytest.mark.parametrize("path,value,field,message", TOO_COSTLY, ids=[f"{t[0]}={str(t[1])[:12]}" for t in TOO_COSTLY])
def test_costly_or_malformed_scenarios_are_refused_naming_field_and_limit(path, value, field, message):
    with pytest.raises(ScenarioError) as e:
        scenario_from_data(with_(path, value), "bad.yaml")
    assert e.value.field.startswith(field), e.value
    assert message in e.value.problem
    assert len(str(e.value)) < 300


def test_the_shipped_scenarios_are_far_inside_the_limits():
    from grc.scenario import limits

    s = load_scenario(ROOT / "scenarios" / "paper.yaml")
    ny, nx = s.model.shape
    assert ny * nx * s.planner.headings * 20 < limits.MAX_COST_VOLUME
    assert (ROOT / "scenarios" / "paper.yaml").stat().st_size * 100 < limits.MAX_FILE_BYTES
    assert max(len(b.polygon) for b in s.real.blocks) * 100 < limits.MAX_VERTICES


BOMB = b"a: &a [x, x, x, x, x, x, x, x, x]\n" + b"".join(
    f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join(['*' + chr(97 + i)] * 9)}]\n".encode() for i in range(8)) + b"name: *i\n"


@pytest.mark.parametrize("content,message", [
    (BOMB, "MAX_NODES"),
    (b"name: " + b"[" * 100_000 + b"]" * 100_000 + b"\n", "MAX_DEPTH"),
    (b"- " * 5_000 + b"x\n", "MAX_DEPTH"),
    (b"#" * (2 << 20), "MAX_FILE_BYTES"),
], ids=["alias-bomb", "deep-flow", "deep-block", "huge"])
def test_hostile_yaml_structure_is_refused_in_one_short_line(tmp_path, content, message):
    p = tmp_path / "bad.yaml"
    p.write_bytes(content)
    with pytest.raises(ScenarioError) as e:
        load_scenario(p)
    assert message in str(e.value) and len(str(e.value)) < 300 and "\n" not in str(e.value)


def test_only_regular_files_are_read(tmp_path):
    import os

    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)  # nobody writes: reading it would hang forever
    for p in (fifo, Path("/dev/zero"), tmp_path):
        with pytest.raises(ScenarioError, match="regular|directory"):
            load_scenario(p)


@pytest.mark.parametrize("polygon,expected", [
    ([[0, 0], [1, 0], [1, 1], [0, 1]], False),
    ([[0, 0], [1, 1], [1, 0], [0, 1]], True),
    ([[0, 0], [2, 0], [2, 2], [1, 0], [0, 2]], True),  # a vertex on a non-adjacent edge
    ([[0, 0], [0.5, 0], [1, 0], [1, 1], [0, 1]], False),  # collinear neighbours
])
def test_self_intersection(polygon, expected):
    from grc.core.world import self_intersects

    assert self_intersects(polygon) is expected


@given(st.integers(3, 40), st.floats(0.0, 0.45), st.integers(0, 2**31))
def test_star_shaped_polygons_are_simple(n, wobble, seed):
    from grc.core.world import self_intersects

    rng = np.random.default_rng(seed)
    # Angles around the origin with every gap < pi: the origin is inside, the polygon is star-shaped.
    angles = 2 * np.pi * (np.arange(n) + rng.uniform(0, 0.5, n)) / n
    r = 1.0 + rng.uniform(-wobble, wobble, n)
    assert not self_intersects(np.c_[r * np.cos(angles), r * np.sin(angles)])


def _properties(node, path=""):
    if isinstance(node, dict):
        for k, v in (node.get("properties") or {}).items():
            yield f"{path}.{k}", v
            yield from _properties(v, f"{path}.{k}")
        for key in ("items", "additionalProperties"):
            if isinstance(node.get(key), dict):
                yield from _properties(node[key], f"{path}[]")
        for key in ("oneOf", "anyOf"):
            for option in node.get(key) or []:
                yield from _properties(option, path)


def test_every_schema_property_has_a_description():
    props = list(_properties(scenario_schema()))
    assert len(props) > 120
    missing = [p for p, v in props if not (isinstance(v, dict) and str(v.get("description", "")).strip())]
    assert missing == []


def test_field_docs_come_from_the_attributes_section():
    import dataclasses

    from grc.core.settings import field_docs
    from grc.core.world import Material

    docs = field_docs(Material)
    assert set(docs) == {f.name for f in dataclasses.fields(Material)}
    assert "mm^2" in docs["sensitivity"]


def test_scientific_notation_is_a_number_as_yaml_1_2_reads_it(tmp_path):
    """PyYAML (YAML 1.1) reads 1e-3 as a string; scenarios and --set read YAML 1.2 floats."""
    from grc.scenario import parse_yaml
    from grc.scenario.overrides import parse_value

    assert parse_yaml("cell: 5e-3\nruns: 10\nname: 1e5x\n", "t.yaml") == {"cell": 0.005, "runs": 10, "name": "1e5x"}
    assert parse_value("1e-9", "map.cell") == 1e-9 and parse_value("1E+2", "k") == 100.0
