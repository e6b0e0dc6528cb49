"""The contract's own messages as frozen dataclasses, named as DESIGN.md's log contract
names them: ``Meta`` (``/grc/meta``), ``Plan`` (``/grc/plan``), ``Step`` (``/grc/step``),
``Summary`` (``/grc/summary``), ``Replan`` (``/grc/replan``).

Each field carries its documentation (units, frame, sign) in ``metadata["doc"]`` and any
extra JSON Schema keywords in ``metadata["schema"]``; ``record_schema`` derives the
channel's JSON Schema from the dataclass with ``grc.core.settings.dataclass_schema``, so
the writer (``RunWriter`` takes records), the reader and the schema cannot drift apart.
Fields without a default are the contract's required keys; the others are free fields
("add fields freely, rename none"). ``message()`` gives the JSON-ready mapping, keys in
field order (the order written to the file).

Units: metres, radians, mm^2, seconds. Poses are ``[x, y, theta]`` in the world frame
(theta counter-clockwise from +x). Pure data: no I/O.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

from grc.core.settings import dataclass_schema

DRAFT = "https://json-schema.org/draft/2020-12/schema"
STATUS_COMPLETE = "complete"
STATUS_ABORTED = "aborted"
UNITS = {"length": "m", "angle": "rad", "cost": "mm^2"}

Pose = tuple[float, float, float]


def _f(doc: str, default: Any = dataclasses.MISSING, factory: Any = dataclasses.MISSING, **schema: Any) -> Any:
    """A record field with its documentation and extra JSON Schema keywords."""
    return dataclasses.field(default=default, default_factory=factory, metadata={"doc": doc, "schema": schema})


class _Record:
    """Shared behaviour of the records: ``message()`` (a plain dict in field order)."""

    def message(self) -> dict[str, Any]:
        """The JSON-ready mapping, keys in field order (shallow: values as given)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}  # type: ignore[arg-type]


_CONTROLLER_SCHEMA: dict[str, Any] = {
    "type": "object",
    "required": ["name", "kind", "lookahead", "alpha", "metric"],
    "properties": {
        "name": {"type": "string", "description": "Name as given in the scenario"},
        "kind": {"type": "string", "description": "open_loop, grc, grc_damped, ..."},
        "lookahead": {
            "enum": [0, 1, None],
            "description": "0: gradient at Q_{n-1}; 1: at Q_n; null: no gradient used",
        },
        "alpha": {"type": ["number", "null"], "description": "Bound 1: |Q*_n - Q_n| <= alpha |Q_n - Q_{n-1}|"},
        "metric": {
            "type": "array",
            "items": {"type": "number", "exclusiveMinimum": 0},
            "minItems": 3,
            "maxItems": 3,
            "description": "[1, 1, L]: the controller works in (x, y, L theta); L in m/rad",
        },
        "window": {
            "type": ["integer", "null"],
            "minimum": 1,
            "description": "Window controllers: k, the number of states optimized together (optional)",
        },
    },
    "additionalProperties": True,
}


@dataclasses.dataclass(frozen=True, kw_only=True)
class Meta(_Record):
    """Once, first: what was run. Everything needed to reproduce the execution."""

    scenario: dict[str, Any] = _f("The resolved scenario (every default filled in)", type="object")
    scenario_sha256: str = _f("SHA-256 (hex) of the resolved scenario", pattern="^[0-9a-f]{64}$")
    scenario_name: str | None = _f("The scenario's name", None)
    controller: dict[str, Any] = _f("The controller's settings: name, kind, lookahead, alpha, metric, "
                                    "window (window controllers) and its other settings", **_CONTROLLER_SCHEMA)
    backend: str = _f("Backend name: sim, pr2, ...")
    seed: int = _f("Seed of this execution's random generator")
    run: int = _f("Repetition index (the NNN of run-NNN)", minimum=0)
    grc_version: str = _f("Version of grc that wrote the log")
    units: dict[str, str] = _f("Units of the log: length m, angle rad, cost mm^2", factory=lambda: dict(UNITS),
                               type="object")


@dataclasses.dataclass(frozen=True, kw_only=True)
class Plan(_Record):
    """Once: the planned path Q_0..Q_N on the model world."""

    states: tuple[Pose, ...] = _f("Q_0..Q_N, each [x, y, theta] (m, m, rad), world frame", minItems=1)
    planned_cost: tuple[float, ...] = _f("Model cost (mm^2 of overlap) at each state, same length as states")
    passages: tuple[dict[str, Any], ...] = _f(
        "High-cost passages as inclusive state-index ranges {name, first, last}",
        items={"type": "object", "required": ["name", "first", "last"], "properties": {
            "name": {"type": "string"},
            "first": {"type": "integer", "minimum": 0, "description": "First state index"},
            "last": {"type": "integer", "minimum": 0, "description": "Last state index (inclusive)"},
        }})
    stats: dict[str, Any] = _f("Planner figures (length, cost, expansions, ...)", type="object")
    length: float | None = _f("Lattice length of the path in cells (the planner's edge metric)", None)
    cost: float | None = _f("Sum of planned_cost, mm^2", None)
    value: float | None = _f("What A* minimised: (1 - w) * length + w * cost", None)
    w: float | None = _f("Weight of cost against length in the planner's objective, 0..1", None)


@dataclasses.dataclass(frozen=True, kw_only=True)
class Step(_Record):
    """One per executed state n = 1..N."""

    n: int = _f("State index n (1..N)", minimum=0)
    planned: Pose = _f("Q_n, the planned state [x, y, theta] (m, m, rad), world frame")
    target: Pose = _f("Q*_n, the commanded state [x, y, theta] (m, m, rad), world frame")
    reached: Pose = _f("The measured pose after the move [x, y, theta] (m, m, rad), world frame")
    gradient: Pose | None = _f("Config-space push out of the foam at gradient_at, [x, y, theta] (m, m, rad), "
                               "before rejection (Q*_n = Q_n + its component orthogonal to "
                               "Q_n - Q_{n-1}, bounded); null if none taken")
    gradient_at: Pose | None = _f("The pose the gradient was taken at (Q_{n-1} reached or Q_n); null if none taken")
    correction: float = _f("|Q*_n - Q_n| in the controller's metric, m")
    bounded: bool = _f("Bound 1 (alpha) acted")
    back_projected: bool = _f("Bound 2 (next hyperplane) acted")
    cost: float = _f("Incremental cost at this state: foam area compressed, mm^2 (negative: foam reappeared)")
    cumulative: float = _f("Running sum of cost, mm^2")
    planned_cost: float = _f("Model cost at Q_n, mm^2")
    t: float = _f("Backend clock, seconds since reset")
    lateral: float | None = _f("Signed offset of the reached position from Q_n perpendicular to the planned "
                               "direction of travel, m (positive: to the left)", None)
    commanded_lateral: float | None = _f("The same offset for the commanded target Q*_n, m", None)
    penetration: float | None = _f("Deepest footprint point inside the undeformed foam (reference frame), m", None)
    heading_error: float | None = _f("Reached theta minus planned theta, wrapped to [-pi, pi), rad", None)
    visible_area: float | None = _f("Visible foam area in the frame after the move, mm^2", None)
    raw_cost: float | None = _f("Reference minus visible foam area before the dead band, mm^2, signed", None)
    gradient_valid: bool | None = _f("False when (a row of) the gradient was not finite and was zeroed", None)
    degenerate: bool | None = _f("Q_n == Q_{n-1}: no correction hyperplane, so no correction (target Q_n)", None)


@dataclasses.dataclass(frozen=True, kw_only=True)
class Summary(_Record):
    """Last message: how the execution ended."""

    status: Literal["complete", "aborted"] = _f("complete, or aborted (see reason)")
    reason: str | None = _f("Why it was aborted; null or '' if complete")
    total_cost: float = _f("Sum of incremental costs over the executed states, mm^2")
    steps: int = _f("States executed", minimum=0)
    planned_states: int | None = _f("States in the plan after Q_0 (N)", None)
    wall_s: float = _f("Wall-clock duration, seconds")
    peak_penetration: float | None = _f("Deepest point of the footprint inside the undeformed foam "
                                        "(reference frame) over the execution, m")
    oscillation: float | None = _f("Total variation of the lateral offset over the execution, m")
    timing: dict[str, float] | None = _f("Wall seconds per part of the loop (physics, camera, ...)", None,
                                         type=["object", "null"])
    seed: int | None = _f("Seed of this execution's random generator", None)
    run: int | None = _f("Repetition index", None)


@dataclasses.dataclass(frozen=True, kw_only=True)
class Replan(_Record):
    """One per re-plan (re-planning controllers): the new plan from state n on."""

    n: int = _f("State index at which the new plan takes over", minimum=0)
    reason: str = _f("Why the controller re-planned (e.g. the unexpected cost it detected)")
    predicted_cost: float | None = _f("Cost the detector predicted from the camera for the next horizon states "
                                      "of the old plan, mm^2 (summed)")
    planned_cost: float | None = _f("The old plan's model cost of the same states, mm^2 (summed)")
    states: tuple[Pose, ...] = _f("The new plan's states [x, y, theta] (m, m, rad), world frame")
    planning_s: float = _f("Wall seconds spent planning")


RECORDS: tuple[type, ...] = (Meta, Plan, Step, Summary, Replan)


def record_schema(cls: type) -> dict[str, Any]:
    """The JSON Schema of a record's message: derived fields, documented, extras allowed.

    Parameters
    ----------
    cls : type
        One of ``RECORDS``.

    Returns
    -------
    dict
        A draft 2020-12 schema titled ``grc.<Name>``; ``required`` lists the fields
        without a default; every property has a ``description``.

    >>> record_schema(Summary)["required"][:3]
    ['status', 'reason', 'total_cost']
    """
    derived = dataclass_schema(cls)
    properties = {}
    for f in dataclasses.fields(cls):
        prop = dict(derived["properties"][f.name])
        prop.update(f.metadata.get("schema", {}))
        prop["description"] = f.metadata["doc"]
        properties[f.name] = prop
    return {
        "$schema": DRAFT,
        "title": f"grc.{cls.__name__}",
        "description": (cls.__doc__ or "").strip().splitlines()[0],
        "type": "object",
        "required": derived.get("required", []),
        "properties": properties,
        "additionalProperties": True,
    }
