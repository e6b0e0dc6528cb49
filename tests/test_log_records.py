"""Log records (issue 11): each record's fields are its schema, and a record written is
the record read."""

from __future__ import annotations

import dataclasses
import json

import jsonschema
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from test_logs import SCENARIO, START_NS

from grc import logs
from grc.core.errors import LogError
from grc.logs import channels as ch
from grc.logs import records


# ---------------------------------------------------------------- records

def _sample(cls):
    """One record of every field set (field types -> plain values)."""
    values = {
        records.Meta: dict(scenario=SCENARIO, scenario_sha256="ab" * 32, scenario_name="quick",
                           controller={"name": "w", "kind": "grc_window", "lookahead": 1, "alpha": 0.5,
                                       "metric": [1.0, 1.0, 0.05], "window": 3},
                           backend="sim", seed=3, run=0, grc_version=logs.__version__),
        records.Plan: dict(states=[[0.0, 0.1, 0.0], [0.05, 0.1, 0.01]], planned_cost=[0.0, 1.0],
                           passages=[{"name": "gap", "first": 0, "last": 1}], stats={"expansions": 3},
                           length=1.0, cost=1.0, value=0.5, w=0.5),
        records.Step: dict(n=1, planned=[0.05, 0.1, 0.01], target=[0.05, 0.11, 0.01], reached=[0.05, 0.1, 0.0],
                           gradient=[0.1, -0.2, 0.0], gradient_at=[0.0, 0.1, 0.0], correction=0.01, bounded=True,
                           back_projected=False, cost=2.5, cumulative=2.5, planned_cost=1.0, t=0.5, lateral=0.001,
                           commanded_lateral=0.01, penetration=0.002, heading_error=-0.01, visible_area=100.0,
                           raw_cost=2.6, gradient_valid=True, degenerate=False),
        records.Summary: dict(status="complete", reason="", total_cost=2.5, steps=1, planned_states=1, wall_s=0.1,
                              peak_penetration=0.002, oscillation=0.001, timing={"physics": 0.1}, seed=3, run=0),
        records.Replan: dict(n=1, reason="cost ahead", predicted_cost=9.0, planned_cost=1.0,
                             states=[[0.05, 0.1, 0.01], [0.1, 0.1, 0.0]], planning_s=0.2),
    }[cls]
    return cls(**values)


@pytest.mark.parametrize("cls", records.RECORDS)
def test_record_fields_are_their_schema(cls):
    schema = records.record_schema(cls)
    fields = [f.name for f in dataclasses.fields(cls)]
    assert list(schema["properties"]) == fields  # every field, in order, nothing else
    assert all(p["description"] for p in schema["properties"].values())
    required = [f.name for f in dataclasses.fields(cls)
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    assert schema["required"] == required
    channel = {records.Meta: ch.META, records.Plan: ch.PLAN, records.Step: ch.STEP,
               records.Summary: ch.SUMMARY, records.Replan: ch.REPLAN}[cls]
    assert ch.BY_TOPIC[channel].schema == schema  # the channel table uses the derived schema
    jsonschema.validators.validator_for(schema).check_schema(schema)
    message = _sample(cls).message()
    assert list(message) == fields
    jsonschema.validators.validator_for(schema)(schema).validate(json.loads(json.dumps(message)))


def test_records_round_trip_write_read(tmp_path):
    path = tmp_path / "run-000.mcap"
    meta, plan, step, replan, summary = (_sample(c) for c in
                                         (records.Meta, records.Plan, records.Step, records.Replan, records.Summary))
    with logs.RunWriter(path, start_ns=START_NS, validate=True) as w:
        w.meta(meta)
        w.plan(plan)
        w.step(step)
        w.replan(replan)
        w.summary(summary)
    log = logs.read_run(path)
    assert log.meta == meta.message()
    assert list(log.meta)[0] == "grc_version"  # the writer puts the version first, as it always has
    assert log.plan == plan.message()
    assert log.steps == [step.message()]
    assert log.replans == [replan.message()]
    assert log.summary == summary.message()
    assert records.Step(**log.steps[0]).message() == step.message()
    with open(path, "rb") as f:  # log time of a step is its backend time t
        (_, _, m), = make_reader(f).iter_messages(topics=[ch.STEP])
    assert m.log_time == START_NS + round(step.t * 1e9)


def test_writer_refuses_a_record_on_the_wrong_channel(tmp_path):
    with pytest.raises(LogError, match="expected a Summary record, got Step"):
        with logs.RunWriter(tmp_path / "run-000.mcap") as w:
            w.meta(_sample(records.Meta))
            w.summary(_sample(records.Step))
    assert not (tmp_path / "run-000.mcap").exists()


def test_meta_schema_documents_the_window():
    controller = ch.META_SCHEMA["properties"]["controller"]
    assert "window" in controller["properties"] and "window" not in controller["required"]
    with pytest.raises(LogError, match="window"):
        bad = _sample(records.Meta).message()
        logs.validate(ch.META, {**bad, "controller": {**bad["controller"], "window": 0}})


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=7, max_size=7))
def test_step_record_values_round_trip_exactly(tmp_path_factory, values):
    path = tmp_path_factory.mktemp("rt") / "run-000.mcap"
    base = _sample(records.Step).message()
    step = records.Step(**{**base, "planned": values[:3], "target": values[3:6], "cost": values[6]})
    with logs.RunWriter(path, start_ns=START_NS) as w:
        w.meta(_sample(records.Meta))
        w.step(step)
        w.summary(_sample(records.Summary))
    assert logs.read_run(path).steps == [step.message()]
