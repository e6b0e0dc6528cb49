"""The run-log contract: writer, readers, truncation and recovery, schemas."""

from __future__ import annotations

import base64
import io
import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from grc.logs import channels as ch
from grc import logs
from grc.core.errors import LogError
from grc.core.frame import Calibration
from grc.core.geometry import triangulate

START_NS = 1_700_000_000_000_000_000
SCENARIO = {"name": "quick", "world": {"width": 0.6, "height": 0.4}}
ROBOT = np.array([[0, 0], [0.06, 0], [0.06, 0.02], [0.02, 0.02], [0.02, 0.05], [0, 0.05]])


def make_meta(controller="grc1", run=0, kind="grc", lookahead=1):
    return {
        "scenario": SCENARIO,
        "scenario_sha256": "ab" * 32,
        "controller": {"name": controller, "kind": kind, "lookahead": lookahead, "alpha": 0.5,
                       "metric": [1.0, 1.0, 0.05], "damping": 0.0},
        "backend": "sim",
        "seed": 100 + run,
        "run": run,
    }


def make_plan(n_steps=5):
    states = [[0.05 * i, 0.1, 0.01 * i] for i in range(n_steps + 1)]
    return {
        "states": states,
        "planned_cost": [float(i % 3) for i in range(n_steps + 1)],
        "passages": [{"name": "gap", "first": 2, "last": 3}],
        "stats": {"length": 0.25, "expansions": 1234},
    }


def make_step(n, scale=1.0):
    q = [0.05 * n, 0.1, 0.01 * n]
    return {
        "n": n, "planned": q, "target": [q[0], q[1] + 0.001 * n, q[2]],
        "reached": [q[0], q[1] + 0.0009 * n, q[2] + 0.001],
        "gradient": None if n == 1 else [0.1 * n, -0.2, 0.03],
        "gradient_at": None if n == 1 else q,
        "correction": 0.001 * n, "bounded": n == 4, "back_projected": n == 2,
        "cost": scale * n, "cumulative": scale * n * (n + 1) / 2, "planned_cost": float(n % 3),
        "t": 0.5 * n, "penetration": 2.0 * n, "timing": {"sense": 0.001, "move": 0.002},
    }


def make_summary(n_steps=5, status="complete", scale=1.0):
    return {
        "status": status, "reason": None if status == "complete" else "backend failed",
        "total_cost": scale * n_steps * (n_steps + 1) / 2, "steps": n_steps, "wall_s": 1.25,
        "peak_penetration": 10.0, "oscillation": 0.0,
    }


def make_replan(n):
    return {"n": n, "reason": "unexpected cost 12 mm^2 ahead", "predicted_cost": 12.0,
            "planned_cost": 1.0, "states": [[0.15, 0.1, 0.0], [0.2, 0.12, 0.0]], "planning_s": 0.01}


def frame(n, shape=(12, 16)):
    img = np.zeros((*shape, 3), np.uint8)
    img[:, : n + 1] = (40, 120, 230)
    return img


def write_run(path, *, controller="grc1", run=0, n_steps=5, summary=True, scale=1.0, images=True,
              **writer_options):
    """Write a synthetic run the way the executor does; return the dicts written."""
    written = {"meta": make_meta(controller, run), "plan": make_plan(n_steps), "steps": [],
               "truth": [], "images": []}
    with logs.RunWriter(path, start_ns=START_NS, validate=True, **writer_options) as w:
        w.meta(written["meta"])
        w.plan(written["plan"])
        w.grid({"foam": np.eye(3, 4), "rigid": np.zeros((3, 4), bool)}, 0.01, origin=(0.1, 0.2))
        w.camera_frame(Calibration.scaled(100.0, (0.16, 0.12)), t=0.0)
        for n in range(1, n_steps + 1):
            step = make_step(n, scale)
            if images:
                jpeg = logs.encode_image(frame(n))
                w.image(jpeg, "jpeg", t=step["t"])
                written["images"].append(jpeg)
            truth = {"n": n, "penetration_mm2": 2.0 * n, "t": step["t"]}
            w.truth(truth)
            w.poses(step["planned"], step["target"], step["reached"], t=step["t"])
            w.scene(t=step["t"], foam={"b1": [[0.2, 0.0], [0.3, 0.0], [0.3, 0.4], [0.2, 0.4]]},
                    robot=ROBOT + step["reached"][:2])
            w.step(step)
            written["truth"].append(truth)
            written["steps"].append(step)
            if n == 3:
                written["replan"] = make_replan(n)
                w.replan(written["replan"], t=step["t"])
        if summary:
            written["summary"] = make_summary(n_steps, scale=scale)
            w.summary(written["summary"])
    return written


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    path = logs.run_path(tmp_path_factory.mktemp("logs"), "quick", "grc1", 3)
    written = write_run(path, run=3)
    return path, written


# ---------------------------------------------------------------- round trip
def test_round_trip_values(run_file):
    path, written = run_file
    assert path.exists() and not logs.part_path(path).exists()
    log = logs.read_run(path)
    assert log.indexed and log.complete and log.status == "complete"
    assert log.meta == {**written["meta"], "grc_version": logs.__version__}
    assert log.plan == written["plan"]
    assert log.steps == written["steps"]
    assert log.truth == written["truth"]
    assert log.replans == [written["replan"]]
    assert log.summary == written["summary"]
    assert logs.read_meta(path) == log.meta
    assert logs.read_plan(path) == written["plan"]
    assert logs.read_summary(path) == written["summary"]
    assert log.counts[ch.STEP] == 5 and log.counts[ch.CAMERA] == 5 and log.counts[ch.GRID] == 1
    assert log.schemas[ch.CAMERA] == "foxglove.CompressedImage"


def test_round_trip_foxglove_channels(run_file):
    path, written = run_file
    images = logs.read_topic(path, ch.CAMERA)
    assert [logs.image_bytes(m) for m in images] == written["images"]
    assert {m["format"] for m in images} == {"jpeg"}
    first_ns = START_NS + 500_000_000
    assert images[0]["timestamp"] == {"sec": first_ns // 10**9, "nsec": first_ns % 10**9}

    for topic, key in zip(ch.POSE_TOPICS, ("planned", "target", "reached")):
        poses = logs.read_topic(path, topic)
        for msg, step in zip(poses, written["steps"], strict=True):
            p, q = msg["pose"]["position"], msg["pose"]["orientation"]
            theta = 2 * math.atan2(q["z"], q["w"])
            assert [p["x"], p["y"], theta] == pytest.approx(step[key])

    (grid,) = logs.read_topic(path, ch.GRID)
    assert [f["name"] for f in grid["fields"]] == ["foam", "rigid"]
    cells = np.frombuffer(base64.b64decode(grid["data"]), "<f4").reshape(3, 4, 2)
    np.testing.assert_array_equal(cells[..., 0], np.eye(3, 4))
    assert grid["row_stride"] == 4 * 2 * 4 and grid["column_count"] == 4

    scenes = logs.read_topic(path, ch.SCENE)
    ids = [e["id"] for e in scenes[-1]["entities"]]
    assert ids == ["foam/b1", "robot"]
    robot = scenes[-1]["entities"][1]
    assert len(robot["triangles"][0]["indices"]) == 3 * (len(ROBOT) - 2)


def test_log_times_follow_backend_clock(run_file):
    path, _ = run_file
    with open(path, "rb") as f:
        times = [(c.topic, m.log_time) for _, c, m in make_reader(f).iter_messages(log_time_order=False)]
    steps = [t for topic, t in times if topic == ch.STEP]
    assert steps == [START_NS + round(0.5 * n * 1e9) for n in range(1, 6)]
    assert times[0] == (ch.META, START_NS)
    assert times[-1][0] == ch.SUMMARY and times[-1][1] == steps[-1]


def test_streams_round_trip_through_bytesio(run_file):
    path, written = run_file
    data = path.read_bytes()
    assert logs.read_run(io.BytesIO(data)).steps == written["steps"]
    df = logs.read(io.BytesIO(data))
    assert len(df) == 5 and df["file"].iloc[0] == "<stream>"


def test_numpy_and_nan_are_written_as_plain_json(tmp_path):
    path = tmp_path / "run-000.mcap"
    with logs.RunWriter(path) as w:
        w.meta({**make_meta(), "seed": np.int64(5), "extra": np.arange(3)})
        step = {**make_step(1), "planned": np.array([0.1, 0.2, 0.3]), "cost": float("nan")}
        w.step(step)
        w.summary(make_summary(1))
    log = logs.read_run(path)
    assert log.meta["seed"] == 5 and log.meta["extra"] == [0, 1, 2]
    assert log.steps[0]["planned"] == [0.1, 0.2, 0.3] and log.steps[0]["cost"] is None


# ---------------------------------------------------------------- DataFrames
def test_dataframe_columns_and_values(run_file):
    path, written = run_file
    df = logs.read(path)
    assert list(df.columns[: len(logs.BASE_COLUMNS)]) == list(logs.BASE_COLUMNS)
    for field in ("planned", "target", "reached", "gradient", "gradient_at"):
        for axis in ("x", "y", "theta"):
            assert f"{field}_{axis}" in df.columns
    for col in ("n", "cost", "cumulative", "planned_cost", "correction", "bounded",
                "back_projected", "t", "penetration", "timing_sense", "truth_penetration_mm2"):
        assert col in df.columns
    assert len(df) == 5
    row = df.iloc[1]
    step = written["steps"][1]
    assert (row.scenario, row.controller, row.kind, row.run, row.seed) == ("quick", "grc1", "grc", 3, 103)
    assert row.lookahead == 1 and row.status == "complete" and row.file == str(path)
    assert (row.planned_x, row.planned_y, row.planned_theta) == tuple(step["planned"])
    assert row.gradient_x == step["gradient"][0]
    assert math.isnan(df.iloc[0].gradient_x)  # n = 1 logged no gradient
    assert df["passage"].tolist() == [None, "gap", "gap", None, None]
    assert df["back_projected"].tolist() == [False, True, False, False, False]
    assert df["cumulative"].tolist() == [s["cumulative"] for s in written["steps"]]
    assert logs.read_run(path).to_pandas().equals(df)


@pytest.fixture(scope="module")
def log_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    for ci, controller in enumerate(("open_loop", "grc1")):
        for run in range(2):
            write_run(logs.run_path(out, "quick", controller, run), controller=controller, run=run,
                      scale=1.0 + ci + 0.1 * run, images=False)
    # a killed run: a .part without summary, and a stray file that is not a run log
    partial = logs.run_path(out, "quick", "grc1", 2)
    with pytest.raises(LogError, match="without /grc/summary"):
        write_run(partial, controller="grc1", run=2, n_steps=3, summary=False, images=False)
    (out / "quick" / "notes.txt").write_text("not a log")
    return out


def test_directory_read_two_controllers_two_runs(log_dir):
    df = logs.read(log_dir)
    assert len(df) == 4 * 5
    assert sorted(df.groupby(["controller", "run"]).size().items()) == [
        (("grc1", 0), 5), (("grc1", 1), 5), (("open_loop", 0), 5), (("open_loop", 1), 5)]
    assert set(df["status"]) == {"complete"}
    last = df[df.n == 5].set_index(["controller", "run"])["cumulative"]
    assert last[("grc1", 1)] == pytest.approx(2.1 * 15)


def test_part_files_ignored_unless_asked(log_dir):
    assert not any(str(f).endswith(".part") for f in logs.read(log_dir)["file"])
    df = logs.read(log_dir, include_partial=True)
    part = df[df["file"].str.endswith(".part")]
    assert len(part) == 3 and set(part["status"]) == {"incomplete"} and set(part["run"]) == {2}


def test_summaries_and_completed_runs(log_dir):
    s = logs.summaries(log_dir)
    assert len(s) == 4
    assert list(s.columns[: len(logs.SUMMARY_COLUMNS)]) == list(logs.SUMMARY_COLUMNS)
    assert set(s["steps_logged"]) == {5} and set(s["planned_states"]) == {6}
    s2 = logs.summaries(log_dir, include_partial=True)
    assert len(s2) == 5 and s2["status"].tolist().count("incomplete") == 1
    done = logs.completed_runs(log_dir)
    assert done == {logs.run_path(log_dir, "quick", c, r) for c in ("open_loop", "grc1") for r in (0, 1)}
    assert not logs.is_complete(logs.part_path(logs.run_path(log_dir, "quick", "grc1", 2)))
    assert not logs.is_complete(logs.run_path(log_dir, "quick", "grc1", 9))


def test_empty_directory_reads_empty_frame(tmp_path):
    df = logs.read(tmp_path)
    assert df.empty and list(df.columns) == list(logs.BASE_COLUMNS)
    with pytest.raises(LogError, match="no such log"):
        logs.read(tmp_path / "missing")


# ---------------------------------------------------------------- truncation and recovery
def _messages(source):
    """(topic, log_time, data) of every message, in file order, via the plain mcap reader."""
    reader = make_reader(source)
    return [(c.topic, m.log_time, m.data) for _, c, m in reader.iter_messages(log_time_order=False)]


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("small") / "run-000.mcap"
    written = write_run(path, n_steps=5)
    return path.read_bytes(), written


def test_truncated_file_streams_its_complete_prefix(small_run, tmp_path):
    data, written = small_run
    full = _messages(io.BytesIO(data))
    size = len(data)
    offsets = sorted(set(range(0, size, max(1, size // 150))) | set(range(size - 60, size)))
    previous = 0
    for off in offsets:
        cut = io.BytesIO(data[:off])
        if off < 8:
            with pytest.raises(LogError, match="not an MCAP"):
                logs.read_run(cut)
            continue
        log = logs.read_run(cut)
        k = len(log.steps)
        assert log.steps == written["steps"][:k], off
        assert k >= previous, off  # more bytes never lose a step
        previous = k
        if k:
            assert log.meta is not None and log.plan == written["plan"]
        assert not log.indexed or off == size
        # recover keeps exactly the whole messages of the prefix, as an indexed file
        src = tmp_path / f"run-{off:06d}.mcap"
        src.write_bytes(data[:off])
        if not sum(log.counts.values()):  # cut before the first message: nothing to recover
            with pytest.raises(LogError, match="nothing to recover"):
                logs.recover(src)
            assert not (tmp_path / f"recovered-run-{off:06d}.mcap").exists()
            continue
        out = logs.recover(src)
        assert out == tmp_path / f"recovered-run-{off:06d}.mcap" and src.read_bytes() == data[:off]
        with open(out, "rb") as f:
            recovered = _messages(f)
            f.seek(0)
            summary = make_reader(f).get_summary()
        assert summary is not None and summary.statistics.message_count == len(recovered)
        assert recovered == full[: len(recovered)]
        assert sum(1 for t, _, _ in recovered if t == ch.STEP) == k
        assert logs.read_run(out).indexed or not recovered
        src.unlink()
        out.unlink()
    assert previous == 5  # everything but the footer region is enough for every step


def test_truncated_footer_loses_nothing(small_run):
    data, written = small_run
    log = logs.read_run(io.BytesIO(data[:-1]))
    assert not log.indexed and log.summary == written["summary"] and log.steps == written["steps"]


@settings(max_examples=25, deadline=None)
@given(st.data())
def test_truncation_property(small_run, data):
    raw, written = small_run
    off = data.draw(st.integers(8, len(raw)))
    log = logs.read_run(io.BytesIO(raw[:off]))
    assert log.steps == written["steps"][: len(log.steps)]
    assert log.truth == written["truth"][: len(log.truth)]


def test_recover_names(tmp_path, small_run):
    data, written = small_run
    # crashed after the summary, before the rename: recovery writes the final name, keeps the .part
    part = tmp_path / "a" / "run-000.mcap.part"
    part.parent.mkdir()
    part.write_bytes(data[:-100])
    out = logs.recover(part)
    assert out == tmp_path / "a" / "run-000.mcap" and part.read_bytes() == data[:-100]
    assert logs.is_complete(out) and logs.read_run(out).steps == written["steps"]
    # crashed mid-run: a name the experiment does not take for a complete run, indexed
    part = tmp_path / "b" / "run-000.mcap.part"
    part.parent.mkdir()
    cut = next(o for o in range(8, len(data), 97) if len(logs.read_run(io.BytesIO(data[:o])).steps) == 3)
    part.write_bytes(data[:cut])
    out = logs.recover(part)
    assert out == tmp_path / "b" / "recovered-run-000.mcap" and part.read_bytes() == data[:cut]
    assert logs.read_run(out).indexed and logs.read_summary(out) is None and not logs.is_complete(out)
    assert logs.completed_runs(tmp_path / "b") == set()
    # explicit destination
    dst = tmp_path / "c" / "fixed.mcap"
    assert logs.recover(out, dst) == dst and _messages(open(dst, "rb")) == _messages(open(out, "rb"))
    with pytest.raises(LogError, match="cannot open"):
        logs.recover(tmp_path / "missing.mcap.part")


def test_killed_writer_leaves_streamable_part(tmp_path):
    """A real process killed mid-run (os._exit: no close, no Python buffer flush)."""
    path = tmp_path / "quick" / "grc1" / "run-000.mcap"
    script = textwrap.dedent(f"""
        import os, sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_logs import make_meta, make_plan, make_step
        from grc import logs
        w = logs.RunWriter({str(path)!r})
        w.meta(make_meta()); w.plan(make_plan())
        for n in (1, 2, 3):
            w.image(b"not-really-a-jpeg", "jpeg", t=n)
            w.truth({{"n": n}})
            w.step(make_step(n))
        w.truth({{"n": 4}})  # unflushed: may be lost
        os._exit(9)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=60)
    assert proc.returncode == 9, proc.stderr.decode()
    part = logs.part_path(path)
    assert part.exists() and not path.exists()
    log = logs.read_run(part)
    assert not log.indexed and [s["n"] for s in log.steps] == [1, 2, 3] and log.summary is None
    assert logs.read(tmp_path).empty and len(logs.read(tmp_path, include_partial=True)) == 3
    assert "incomplete" in logs.describe(part)
    before = part.read_bytes()
    out = logs.recover(part)
    assert out == part.with_name("recovered-run-000.mcap") and logs.read_run(out).indexed
    assert part.read_bytes() == before and [s["n"] for s in logs.read_run(out).steps] == [1, 2, 3]


# ---------------------------------------------------------------- writer rules
def test_writer_that_raised_leaves_only_part(tmp_path):
    path = tmp_path / "run-000.mcap"
    with pytest.raises(RuntimeError, match="sim exploded"):
        with logs.RunWriter(path) as w:
            w.meta(make_meta())
            w.step(make_step(1))
            raise RuntimeError("sim exploded")
    assert not path.exists() and logs.part_path(path).exists()
    log = logs.read_run(logs.part_path(path))
    assert log.indexed and len(log.steps) == 1 and log.summary is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run-000.mcap.part"]


def test_writer_that_raised_after_aborted_summary_is_complete(tmp_path):
    path = tmp_path / "run-000.mcap"
    with pytest.raises(RuntimeError):
        with logs.RunWriter(path) as w:
            w.meta(make_meta())
            w.step(make_step(1))
            w.summary(make_summary(1, status="aborted"))
            raise RuntimeError("re-raised after logging the abort")
    assert path.exists() and not logs.part_path(path).exists()
    assert logs.read_summary(path)["status"] == "aborted" and logs.is_complete(path)


def test_writer_order_rules(tmp_path):
    w = logs.RunWriter(tmp_path / "run-000.mcap")
    with pytest.raises(LogError, match="before"):
        w.step(make_step(1))
    w.meta(make_meta())
    with pytest.raises(LogError, match="once"):
        w.meta(make_meta())
    with pytest.raises(LogError, match="lacks required keys cost"):
        w.step({k: v for k, v in make_step(1).items() if k != "cost"})
    with pytest.raises(LogError, match="not JSON-serializable"):
        w.truth({"n": 1, "bad": object()})
    w.summary(make_summary(0))
    with pytest.raises(LogError, match="after /grc/summary"):
        w.step(make_step(1))
    w.close()
    w.close()  # idempotent
    with pytest.raises(LogError, match="after close"):
        w.truth({"n": 1})
    with pytest.raises(LogError, match="final name"):
        logs.RunWriter(tmp_path / "run-001.mcap.part")
    with pytest.raises(LogError, match="compression"):
        logs.RunWriter(tmp_path / "run-001.mcap", compression="gzip")


def test_validating_writer_rejects_bad_values(tmp_path):
    with logs.RunWriter(tmp_path / "run-000.mcap", validate=True) as w:
        w.meta(make_meta())
        with pytest.raises(LogError, match="planned"):
            w.step({**make_step(1), "planned": [1.0, 2.0]})
        with pytest.raises(LogError, match="status"):
            w.summary({**make_summary(1), "status": "done"})
        w.summary(make_summary(0))


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_compressions_round_trip(tmp_path, compression):
    path = tmp_path / "run-000.mcap"
    written = write_run(path, n_steps=2, images=False, compression=compression)
    assert logs.read_run(path).steps == written["steps"]


# ---------------------------------------------------------------- schemas and the plain reader
def _walk_required(message, schema, where=""):
    """Every property a Foxglove schema lists is present in our message (recursively)."""
    if schema.get("type") == "object" and "properties" in schema:
        assert isinstance(message, dict), where
        for key, sub in schema["properties"].items():
            assert key in message, f"{where}/{key} missing"
            _walk_required(message[key], sub, f"{where}/{key}")
    elif schema.get("type") == "array" and isinstance(message, list):
        for i, item in enumerate(message[:3]):
            _walk_required(item, schema["items"], f"{where}/{i}")


def test_every_channel_sample_validates(run_file):
    path, _ = run_file
    seen = set()
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            spec = ch.BY_TOPIC[channel.topic]
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            assert schema.name == spec.schema_name
            stored = json.loads(schema.data)
            assert stored == spec.schema
            decoded = json.loads(message.data)
            jsonschema.validators.validator_for(stored)(stored).validate(decoded)
            if spec.schema_name.startswith("foxglove."):
                _walk_required(decoded, stored)
            seen.add(channel.topic)
    assert seen == set(ch.BY_TOPIC)


def test_schemas_are_valid_and_named_as_foxglove_names_them():
    for spec in ch.CHANNELS:
        jsonschema.validators.validator_for(spec.schema).check_schema(spec.schema)
        assert spec.schema["title"] == spec.schema_name
    names = {spec.topic: spec.schema_name for spec in ch.CHANNELS}
    assert names[ch.CAMERA] == "foxglove.CompressedImage"
    assert names[ch.SCENE] == "foxglove.SceneUpdate"
    assert names[ch.GRID] == "foxglove.Grid"
    assert {names[t] for t in ch.POSE_TOPICS} == {"foxglove.PoseInFrame"}
    entity = ch.SCENE_UPDATE_SCHEMA["properties"]["entities"]["items"]["properties"]
    assert entity["lines"]["items"]["title"] == "foxglove.LinePrimitive"
    assert entity["triangles"]["items"]["title"] == "foxglove.TriangleListPrimitive"


def test_contract_keys_are_exact():
    assert ch.required_keys(ch.META) == ("scenario", "scenario_sha256", "controller", "backend",
                                         "seed", "run", "grc_version")
    assert ch.META_SCHEMA["properties"]["controller"]["required"] == [
        "name", "kind", "lookahead", "alpha", "metric"]
    assert ch.required_keys(ch.PLAN) == ("states", "planned_cost", "passages", "stats")
    assert ch.required_keys(ch.STEP) == (
        "n", "planned", "target", "reached", "gradient", "gradient_at", "correction", "bounded",
        "back_projected", "cost", "cumulative", "planned_cost", "t")
    assert ch.required_keys(ch.SUMMARY) == (
        "status", "reason", "total_cost", "steps", "wall_s", "peak_penetration", "oscillation")
    with pytest.raises(LogError, match="lookahead"):
        logs.validate(ch.META, {**make_meta(lookahead=2), "grc_version": "x"})


def test_plain_mcap_reader_iterates(run_file):
    path, written = run_file
    with open(path, "rb") as f:
        reader = make_reader(f)
        steps = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=[ch.STEP])]
        assert steps == written["steps"]
        f.seek(0)
        counts = {}
        for _, channel, _ in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts[ch.META] == counts[ch.PLAN] == counts[ch.SUMMARY] == counts[ch.GRID] == 1
    assert counts[ch.STEP] == counts[ch.CAMERA] == counts[ch.POSE_REACHED] == 5


# ---------------------------------------------------------------- helpers
def test_run_path_layout():
    assert logs.run_path("out", "paper", "grc0", 12) == Path("out/paper/grc0/run-012.mcap")
    assert logs.part_path(Path("x/run-001.mcap")).name == "run-001.mcap.part"
    for bad in (("", "c", 1), ("s", "a/b", 1), ("s", "c", -1), ("s", "c", True), ("s", "..", 0)):
        with pytest.raises(LogError):
            logs.run_path("out", *bad)


def test_describe(run_file):
    path, _ = run_file
    text = logs.describe(path)
    for piece in ("quick", "grc1", "lookahead 1", "seed 103", "complete", "steps 5/5",
                  "total cost 15", "wall 1.25 s", "/grc/camera", "foxglove.CompressedImage", "indexed"):
        assert piece in text, piece
    assert len(text.splitlines()) < 25


def test_encode_image_formats():
    img = frame(3, (42, 58))
    assert logs.encode_image(img)[:2] == b"\xff\xd8"
    assert logs.encode_image(img, "png")[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(LogError, match="unsupported"):
        logs.encode_image(img, "bmp")
    with pytest.raises(LogError, match="uint8"):
        logs.encode_image(img.astype(float))


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(0.3, 1.0), min_size=3, max_size=12))
def test_triangulation_covers_star_polygons(radii):
    k = len(radii)
    angles = np.linspace(0, 2 * np.pi, k, endpoint=False)
    poly = np.c_[np.cos(angles), np.sin(angles)] * np.asarray(radii)[:, None]
    tri = triangulate(poly)
    x, y = poly[:, 0], poly[:, 1]
    area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))
    a, b, c = poly[tri[:, 0]], poly[tri[:, 1]], poly[tri[:, 2]]
    parts = 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
    assert len(tri) <= k - 2
    assert parts.sum() == pytest.approx(area, rel=1e-9, abs=1e-12)
