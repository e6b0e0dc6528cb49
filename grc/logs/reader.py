"""Reading run logs: ``read_run`` / ``read_meta`` / ``read_plan`` / ``read_summary`` /
``read_topic`` (one file or stream), ``read`` (one DataFrame row per step, over a file,
a stream or a folder tree), ``summaries`` (one row per run), ``describe`` (for
``grc logs show``).

A file with a footer is read through its index (channels not asked for, such as camera
frames, are never decompressed); a file without one (killed writer) is streamed, keeping
every complete record and dropping a truncated last one. pandas is imported only inside
the functions that build DataFrames.
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from grc.core.errors import LogError
from grc.logs import channels as ch
from grc.logs import mcapio
from grc.logs.layout import identity_from_path, log_files
from grc.logs.mcapio import Source

if TYPE_CHECKING:
    import pandas as pd

STATUS_INCOMPLETE = "incomplete"  # the status column of a run without /grc/summary
BASE_COLUMNS = ("scenario", "controller", "kind", "lookahead", "run", "seed", "file", "status", "passage")
_AXES = ("x", "y", "theta")
_VECTOR_FIELDS = ("planned", "target", "reached", "gradient", "gradient_at")


@dataclass(frozen=True)
class RunLog:
    """One execution's log, decoded.

    ``meta``, ``plan``, ``summary``: the contract's once-messages (None if absent).
    ``steps``, ``truth``, ``replans``: in write order. ``counts``: messages per topic in the file
    (every channel, read or not). ``schemas``: topic -> schema name. ``indexed``: read
    through the footer's index (False: streamed, e.g. a killed writer's prefix).
    ``file``: where it was read from.
    """

    meta: dict[str, Any] | None
    plan: dict[str, Any] | None
    steps: list[dict[str, Any]]
    summary: dict[str, Any] | None
    truth: list[dict[str, Any]] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    schemas: dict[str, str] = field(default_factory=dict)
    indexed: bool = True
    file: str | None = None
    replans: list[dict[str, Any]] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        """Whether the log holds its ``/grc/summary`` (the run ended, either way)."""
        return self.summary is not None

    @property
    def status(self) -> str:
        """``complete``, ``aborted`` or ``incomplete`` (no summary)."""
        return str(self.summary.get("status")) if self.summary else STATUS_INCOMPLETE

    def to_pandas(self) -> "pd.DataFrame":
        """One row per step; the columns of ``read``."""
        return _frame(_step_rows(self))


def _load(source: Source, topics: Iterable[str] | None = ch.GRC_TOPICS) -> RunLog:
    with mcapio.opened(source) as (stream, name):
        raw = mcapio.raw(stream, name, topics)
    once: dict[str, Any] = {}
    steps: list[dict[str, Any]] = []
    truth: list[dict[str, Any]] = []
    replans: list[dict[str, Any]] = []
    for topic, message in raw.messages:
        if topic not in ch.GRC_TOPICS:
            continue
        obj = mcapio.decode(message, topic, name)
        if topic == ch.STEP:
            steps.append(obj)
        elif topic == ch.TRUTH:
            truth.append(obj)
        elif topic == ch.REPLAN:
            replans.append(obj)
        else:
            once.setdefault(topic, obj)
    return RunLog(
        meta=once.get(ch.META), plan=once.get(ch.PLAN), steps=steps, summary=once.get(ch.SUMMARY),
        truth=truth, counts=raw.counts, schemas=raw.schemas, indexed=raw.indexed, file=name, replans=replans,
    )


def read_run(source: Source) -> RunLog:
    """Read one log: meta, plan, steps, truth, summary (camera frames are not decoded).

    Parameters
    ----------
    source : path or binary stream
        A log file (final or ``.part``, truncated or not) or a stream over one.
    """
    return _load(source)


def read_whole(source: Source) -> RunLog:
    """Read one log to its end: every message of every channel, camera frames included
    (their chunks are decompressed and CRC-checked, not decoded), so a flipped byte
    anywhere in the data is a ``LogError``. What ``--resume`` trusts as complete.

    Parameters
    ----------
    source : path or binary stream
        One log file or a stream over one.
    """
    return _load(source, None)


def read_meta(source: Source) -> dict[str, Any]:
    """``/grc/meta`` of one log; ``LogError`` if it has none.

    Parameters
    ----------
    source : path or binary stream
        One log file or a stream over one.
    """
    meta = _load(source, (ch.META,)).meta
    if meta is None:
        raise LogError(f"{_name(source)}: log has no {ch.META}")
    return meta


def read_plan(source: Source) -> dict[str, Any] | None:
    """``/grc/plan`` of one log, or None.

    Parameters
    ----------
    source : path or binary stream
        One log file or a stream over one.
    """
    return _load(source, (ch.PLAN,)).plan


def read_summary(source: Source) -> dict[str, Any] | None:
    """``/grc/summary`` of one log, or None (the run did not finish writing).

    Parameters
    ----------
    source : path or binary stream
        One log file or a stream over one.
    """
    return _load(source, (ch.SUMMARY,)).summary


def read_topic(source: Source, topic: str) -> list[dict[str, Any]]:
    """Every message on ``topic`` (any channel, Foxglove ones included), decoded, in order.

    Parameters
    ----------
    source : path or binary stream
        One log file or a stream over one.
    topic : str
        Channel topic, e.g. ``channels.CAMERA``.
    """
    with mcapio.opened(source) as (stream, name):
        raw = mcapio.raw(stream, name, (topic,))
    return [mcapio.decode(m, topic, name) for t, m in raw.messages if t == topic]


SUMMARY_MISSING = f"{ch.SUMMARY} is missing: the run did not finish"


def check_summary(steps: Sequence[Mapping[str, Any]], summary: Mapping[str, Any] | None, *,
                  planned: int | None = None, rtol: float = 1e-6) -> list[str]:
    """Contradictions between a run's summary and its steps, as short sentences (empty:
    consistent). Pure: the one check behind ``verify`` (a ``RunLog``) and
    ``grc.report.metrics.verify_totals`` (a run's DataFrame rows).

    Checked: step indices are 1..k in order with none missing or duplicated; no step cost
    is null; the summary is present, its ``steps`` equals the steps logged, and a complete
    run executed every ``planned`` state; ``total_cost`` is a number on a complete run
    (null is allowed on an aborted one) and equals the sum of the step costs and the
    last step's ``cumulative`` within ``rtol``.

    Parameters
    ----------
    steps : sequence of mapping
        The run's steps in write order, each with ``n``, ``cost`` (mm^2) and optionally
        ``cumulative`` (mm^2); NaN counts as null, as in a DataFrame.
    summary : mapping or None
        Its ``/grc/summary`` (``status``, ``total_cost``, ``steps``); None if absent.
    planned : int, optional
        States the plan has to execute (not checked when None).
    rtol : float
        Relative tolerance of the cost sums (absolute floor 1e-9 mm^2).

    Returns
    -------
    list of str
        One line per problem.

    >>> check_summary([{"n": 1, "cost": 1.0}, {"n": 2, "cost": 2.0}], {"status": "complete", "total_cost": 3.0, "steps": 2})
    []
    >>> check_summary([{"n": 1, "cost": 1.0}], {"status": "complete", "total_cost": None, "steps": 1})
    ['total_cost is null on a complete run']
    """
    problems: list[str] = []
    ns = [_index(s.get("n")) for s in steps]
    if ns != list(range(1, len(ns) + 1)):
        known = [n for n in ns if n is not None]
        duplicated = sorted({n for n in known if known.count(n) > 1})
        missing = sorted(set(range(1, max(known, default=0) + 1)) - set(known))
        problems.append(f"step indices are not 1..{len(ns)} in order"
                        + (f"; duplicated: {duplicated[:5]}" if duplicated else "")
                        + (f"; missing: {missing[:5]}" if missing else ""))
    costs = [s.get("cost") for s in steps]
    nulls = [s.get("n") for s, c in zip(steps, costs) if not _is_real(c)]
    if nulls:
        problems.append(f"{len(nulls)} step cost(s) are null or not numbers (n = {nulls[:5]})")
    if summary is None:
        return problems + [SUMMARY_MISSING]
    status = summary.get("status")
    declared = summary.get("steps")
    if _index(declared) != len(steps):
        problems.append(f"summary says {declared} steps, the log holds {len(steps)}")
    if status == ch.STATUS_COMPLETE and planned is not None and len(steps) != planned:
        problems.append(f"complete, but {len(steps)} of {planned} planned states were logged")
    total = summary.get("total_cost")
    if not _is_real(total):
        if total is not None and not (isinstance(total, float) and math.isnan(total)):
            problems.append(f"total_cost is not a number ({total!r})")
        elif status == ch.STATUS_COMPLETE:
            problems.append("total_cost is null on a complete run")
    elif not nulls:
        summed = math.fsum(float(c) for c in costs)
        if not math.isclose(total, summed, rel_tol=rtol, abs_tol=1e-9):
            problems.append(f"total_cost {total:.6g} mm^2 is not the sum of the step costs {summed:.6g} mm^2")
        last = steps[-1].get("cumulative") if steps else 0.0
        if _is_real(last) and not math.isclose(total, last, rel_tol=rtol, abs_tol=1e-9):
            problems.append(f"total_cost {total:.6g} mm^2 is not the last step's cumulative {last:.6g} mm^2")
    return problems


def verify(log: RunLog, rtol: float = 1e-6) -> list[str]:
    """Contradictions inside one run log, as short sentences (empty: consistent).

    Checked: a meta is present, and ``check_summary`` of its steps and summary against
    the plan (the summary's ``planned_states``, else ``/grc/plan``'s states unless the
    run re-planned, which makes ``/grc/plan`` stale).

    Parameters
    ----------
    log : RunLog
        A log as ``read_run`` returns it.
    rtol : float
        Relative tolerance of the cost sums (absolute floor 1e-9 mm^2).

    Returns
    -------
    list of str
        One line per problem, naming the file.
    """
    where = log.file or "<stream>"
    problems = [] if log.meta is not None else [f"{ch.META} is missing"]
    planned = (log.summary or {}).get("planned_states")
    if planned is None and log.plan is not None and not log.replans:
        planned = len(log.plan.get("states") or []) - 1
    problems += check_summary(log.steps, log.summary, planned=planned if isinstance(planned, int) else None,
                              rtol=rtol)
    return [f"{where}: {p}" for p in problems]


def _index(v: Any) -> int | None:
    """``v`` as a step index (3, 3.0 or numpy's 3), or None if it is not a whole number."""
    return int(v) if _is_real(v) and float(v).is_integer() else None


def _is_real(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)


def _name(source: Source) -> str:
    if isinstance(source, (str, os.PathLike)):
        return str(source)
    return str(getattr(source, "name", "<stream>"))


def _identity_of(log: RunLog) -> dict[str, Any]:
    meta = log.meta or {}
    controller = meta.get("controller") or {}
    scenario = meta.get("scenario")
    guess = identity_from_path(log.file)
    scenario_name = scenario.get("name") if isinstance(scenario, Mapping) else scenario
    return {
        "scenario": scenario_name if scenario_name is not None else guess.get("scenario"),
        "controller": controller.get("name", guess.get("controller")),
        "kind": controller.get("kind"),
        "lookahead": controller.get("lookahead"),
        "run": meta.get("run", guess.get("run")),
        "seed": meta.get("seed"),
        "file": log.file,
        "status": log.status,
    }


def _is_number(v: Any) -> bool:
    return v is None or (isinstance(v, (int, float)) and not isinstance(v, bool))


def _flatten(key: str, value: Any, out: dict[str, Any]) -> None:
    if key in _VECTOR_FIELDS and value is None:
        value = [None, None, None]
    if isinstance(value, Mapping):
        for k, v in value.items():
            _flatten(f"{key}_{k}", v, out)
    elif isinstance(value, list) and len(value) == 3 and all(_is_number(v) for v in value):
        for axis, v in zip(_AXES, value):
            out[f"{key}_{axis}"] = v
    elif isinstance(value, list):
        out[key] = tuple(value)
    else:
        out[key] = value


def _step_rows(log: RunLog) -> list[dict[str, Any]]:
    ident = _identity_of(log)
    passages = [
        (p.get("name"), p.get("first"), p.get("last"))
        for p in ((log.plan or {}).get("passages") or [])
    ]
    truth = {t.get("n"): t for t in log.truth}
    rows = []
    for step in log.steps:
        n = step.get("n")
        row = dict(ident)
        row["passage"] = next(
            (name for name, first, last in passages
             if isinstance(n, int) and first is not None and last is not None and first <= n <= last),
            None,
        )
        for key, value in step.items():
            if key not in row:
                _flatten(key, value, row)
        for key, value in truth.get(n, {}).items():
            if key not in ("n", "t"):
                _flatten(f"truth_{key}", value, row)
        rows.append(row)
    return rows


def _frame(rows: list[dict[str, Any]], first: Sequence[str] = BASE_COLUMNS) -> "pd.DataFrame":
    import pandas as pd

    columns = list(first)
    seen = set(columns)
    for row in rows:
        for key in row:
            if key not in seen:
                seen.add(key)
                columns.append(key)
    df = pd.DataFrame(rows, columns=columns)
    for column in ("passage", "status", "scenario", "controller", "kind"):
        if column in df:
            df[column] = df[column].astype(object).where(df[column].notna(), None)
    if "lookahead" in df:
        try:  # nullable integers: 0, 1 or <NA>
            df["lookahead"] = pd.array(
                [None if v is None or v != v else int(v) for v in df["lookahead"]], dtype="Int64"
            )
        except (TypeError, ValueError):
            pass  # a non-integer lookahead breaks the contract; show it as it is
    return df


def read(source: Source, *, include_partial: bool = False) -> "pd.DataFrame":
    """One row per logged step, over one log file or stream, or every run log in a folder tree.

    Parameters
    ----------
    source : path or binary stream
        A ``run-NNN.mcap`` file (``.part`` files are read when named), a stream, or a
        folder searched recursively for ``run-*.mcap``.
    include_partial : bool
        Also read ``run-*.mcap.part`` files found in a folder.

    Returns
    -------
    pandas.DataFrame
        Columns ``scenario, controller, kind, lookahead, run, seed, file, status,
        passage`` (``status``: complete, aborted or incomplete; ``passage``: the plan
        passage containing step ``n``, or None), then every step field: scalars as
        they are, ``[x, y, theta]`` vectors as ``<field>_x``, ``<field>_y``,
        ``<field>_theta``, nested objects as ``<field>_<key>``; ``/grc/truth`` fields as
        ``truth_<key>`` joined on ``n``. Rows in file then step order.
    """
    rows: list[dict[str, Any]] = []
    for file in log_files(source, include_partial):
        rows.extend(_step_rows(_load(file)))
    return _frame(rows)


SUMMARY_COLUMNS = BASE_COLUMNS[:-1] + (
    "alpha", "backend", "reason", "total_cost", "steps", "wall_s", "peak_penetration",
    "oscillation", "steps_logged", "planned_states",
)


def summaries(source: Source, *, include_partial: bool = False) -> "pd.DataFrame":
    """One row per run log: identity, ``/grc/summary`` fields (missing if absent), counts.

    Parameters
    ----------
    source : path or binary stream
        As for ``read``.
    include_partial : bool
        Also read ``run-*.mcap.part`` files found in a folder.

    Returns
    -------
    pandas.DataFrame
        Columns ``SUMMARY_COLUMNS`` (``steps_logged``: step messages in the file;
        ``planned_states``: states in the plan), then other summary fields.
    """
    rows = []
    for file in log_files(source, include_partial):
        log = _load(file, (ch.META, ch.PLAN, ch.SUMMARY))
        row = _identity_of(log)
        controller = (log.meta or {}).get("controller") or {}
        row.update(alpha=controller.get("alpha"), backend=(log.meta or {}).get("backend"))
        for key, value in (log.summary or {}).items():
            if key not in row:
                _flatten(key, value, row)
        row["steps_logged"] = log.counts.get(ch.STEP, 0)
        row["planned_states"] = len((log.plan or {}).get("states") or [])
        rows.append(row)
    return _frame(rows, SUMMARY_COLUMNS)


def describe(source: Source) -> str:
    """A short human summary of one log, for ``grc logs show``.

    Parameters
    ----------
    source : path or binary stream
        One log file (final, ``.part`` or truncated) or a stream over one.
    """
    log = _load(source, None)
    meta = log.meta or {}
    ident = _identity_of(log)
    controller = meta.get("controller") or {}
    summary = log.summary or {}
    sha = str(meta.get("scenario_sha256", ""))[:12]
    lines = [
        f"{log.file}  ({'indexed' if log.indexed else 'streamed: no footer, truncated or still being written'})",
        f"scenario    {ident['scenario']}" + (f"  (sha256 {sha}...)" if sha else ""),
        f"controller  {ident['controller']}  kind {ident['kind']}, lookahead {ident['lookahead']}, "
        f"alpha {controller.get('alpha')}, metric {controller.get('metric')}",
        f"run         {ident['run']}  seed {ident['seed']}  backend {meta.get('backend')}  "
        f"grc {meta.get('grc_version')}",
    ]
    planned = len((log.plan or {}).get("states") or []) - 1
    if log.summary is not None:
        reason = summary.get("reason")
        lines.append(
            f"status      {summary.get('status')}" + (f" ({reason})" if reason else "")
            + f"  steps {summary.get('steps')}/{max(planned, 0)}  total cost {_fmt(summary.get('total_cost'))} mm^2"
            + f"  wall {_fmt(summary.get('wall_s'))} s"
        )
    else:
        last = log.steps[-1] if log.steps else {}
        lines.append(
            f"status      {STATUS_INCOMPLETE} (no summary)  steps {len(log.steps)}/{max(planned, 0)}"
            f"  cumulative cost {_fmt(last.get('cumulative'))} mm^2"
        )
    if log.summary is not None:  # an unfinished run is said above; list only contradictions
        prefix = f"{log.file or '<stream>'}: "
        lines.extend(f"problem     {p.removeprefix(prefix)}" for p in verify(log))
    lines.append("channels")
    width = max((len(t) for t in log.counts), default=0)
    for topic in sorted(log.counts, key=lambda t: (t not in ch.GRC_TOPICS, t)):
        lines.append(f"  {topic:<{width}}  {log.schemas.get(topic, ''):<26} {log.counts[topic]}")
    return "\n".join(lines)


def _fmt(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, (int, float)) and not isinstance(value, bool) else str(value)

