"""Regression check of logged costs against a committed baseline (``grc check``).

The statistics compared, per controller (computed by ``grc.report.summary_table``):

- ``runs`` and ``complete``: how many executions were logged and how many completed
  (integers, compared exactly: fewer complete is a regression, more an improvement);
  a check also fails on any log it could not use (``measure``: unreadable, a summary
  that disagrees with its steps, unequal run counts), and says how many;
- ``mean_total_cost`` and ``max_total_cost`` (mm², over the complete executions);
- ``passage_mean_cost[<passage>]`` (mm², mean over the executions that completed it).

A cost is *within tolerance* when ``|current - baseline| <= atol + rtol * |baseline|``
(``DEFAULT_RTOL`` 5 %, ``DEFAULT_ATOL_MM2`` 5 mm²: a handful of camera pixels at
1 px/mm, so near-zero passage costs do not flap on noise). Both missing (null) is
equal; one missing is a move. Anything outside is *moved*: up is a ``regression``,
down an ``improvement``; both fail the check, so a better controller updates the
baseline on purpose (``--update``). A controller or passage in the baseline but not in
the logs is ``missing``; in the logs but not the baseline, ``new``; both fail too.
A baseline holding NaN or an infinity is refused (exit 2); given one anyway, ``compare``
calls it ``changed``: NaN is neither better nor worse, and never within tolerance.

The baseline file (JSON, ``BASELINE_FORMAT``)::

    {
      "format": "grc-baseline/1",
      "scenario": "quick",
      "units": {"cost": "mm^2"},
      "controllers": {
        "open-loop": {
          "kind": "open_loop", "runs": 2, "complete": 2,
          "mean_total_cost": 2051.3, "max_total_cost": 2110.0,
          "passage_mean_cost": {"passage 1": 1630.2}
        }
      }
    }

No matplotlib, no click.
"""

from __future__ import annotations

import json
import math
import os
import stat
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from grc.core.errors import BaselineError

BASELINE_FORMAT = "grc-baseline/1"
DEFAULT_RTOL = 0.05
DEFAULT_ATOL_MM2 = 5.0
COST_STATS = ("mean_total_cost", "max_total_cost")
COUNT_STATS = ("runs", "complete")
MAX_BASELINE_BYTES = 4 << 20  # a baseline of 1,000 controllers is ~300 kB




# ---------------------------------------------------------------- statistics
def statistics(logdir: str | os.PathLike[str]) -> dict[str, Any]:
    """The baseline statistics of the logs under ``logdir`` (a dict in the file's format).

    Parameters
    ----------
    logdir : path
        An experiment folder.

    Raises
    ------
    BaselineError
        Some logs could not be used (``measure`` lists them).
    grc.report.ReportInputError
        No logs, an unreadable folder, more than one scenario (exit status 2).
    """
    stats, problems = measure(logdir)
    if problems:
        raise BaselineError(f"{logdir}: {len(problems)} problem(s) in the logs, e.g. {problems[0]}")
    return stats


def measure(logdir: str | os.PathLike[str]) -> tuple[dict[str, Any], list[str]]:
    """The baseline statistics, and what made them untrustworthy.

    ``problems``: logs that could not be read (damaged, not regular files: skipped,
    and counted), summaries that disagree with their steps (a ``total_cost`` of null
    on a complete run, a total that is not the sum of the step costs, missing steps),
    unequal run counts between controllers. A check with problems fails, whatever the
    statistics say; ``--update`` refuses to write them.

    Parameters
    ----------
    logdir : path
        An experiment folder.
    """
    from grc import report

    exp = report.load(logdir)
    table = report.summary_table(exp.steps, exp.runs, exp.plans, exp.order)
    passages = report.passage_cost_means(exp.steps, exp.plans)
    return statistics_from_table(table, passages, exp.scenario_name), list(exp.warnings)


def statistics_from_table(table: Any, passage_means: Any, scenario: str | None = None) -> dict[str, Any]:
    """Baseline statistics from a ``summary_table`` and ``passage_cost_means``.

    Parameters
    ----------
    table : DataFrame
        ``grc.report.summary_table`` output.
    passage_means : DataFrame
        ``grc.report.passage_cost_means`` output (index controller, a column per passage).
    scenario : str, optional
        Scenario name, recorded in the file.
    """
    controllers: dict[str, Any] = {}
    for _, row in table.iterrows():
        name = str(row["controller"])
        means = {}
        for passage in passage_means.columns:
            value = passage_means.at[name, passage] if name in passage_means.index else math.nan
            means[str(passage)] = _number(value)
        controllers[name] = {
            "kind": row["kind"], "runs": int(row["runs"]), "complete": int(row["complete"]),
            "mean_total_cost": _number(row["mean_cost_mm2"]), "max_total_cost": _number(row["max_cost_mm2"]),
            "passage_mean_cost": means,
        }
    return {"format": BASELINE_FORMAT, "scenario": scenario, "units": {"cost": "mm^2"},
            "controllers": controllers}


def _finite(value: Any) -> bool:
    """A real, finite number (not a bool, NaN or infinity)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _number(value: Any) -> float | None:
    try:
        f = float(value)
    except (TypeError, ValueError):
        return None
    return round(f, 6) if math.isfinite(f) else None


# ---------------------------------------------------------------- the file
def read_baseline(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and check a baseline file; ``BaselineError`` naming the problem.

    Parameters
    ----------
    path : path
    """
    path = Path(path)
    try:
        info = path.stat()
        if not stat.S_ISREG(info.st_mode):  # a FIFO or device would block or never end
            raise BaselineError(f"{path}: not a regular file")
        if info.st_size > MAX_BASELINE_BYTES:
            raise BaselineError(f"{path}: {info.st_size} bytes; a baseline is at most {MAX_BASELINE_BYTES}")
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise BaselineError(f"{path}: no such baseline; create it with --update") from None
    except (OSError, UnicodeDecodeError) as err:
        raise BaselineError(f"{path}: cannot read baseline: {getattr(err, 'strerror', None) or err}") from None
    try:
        data = json.loads(text)
    except (ValueError, RecursionError) as err:
        raise BaselineError(f"{path}: not valid JSON: {err}") from None
    if not isinstance(data, dict) or data.get("format") != BASELINE_FORMAT:
        raise BaselineError(f"{path}: not a grc baseline (expected \"format\": \"{BASELINE_FORMAT}\")")
    controllers = data.get("controllers")
    if not isinstance(controllers, dict) or not all(isinstance(v, dict) for v in controllers.values()):
        raise BaselineError(f"{path}: \"controllers\" must map controller names to statistics")
    _check_types(path, data)
    for name, stats in controllers.items():
        means = stats.get("passage_mean_cost", {})
        if not isinstance(means, dict):
            raise BaselineError(f"{path}: controllers.{name}.passage_mean_cost: a mapping of passage -> mm^2")
        values = [(key, stats.get(key)) for key in COST_STATS]
        values += [(f"passage_mean_cost.{p}", v) for p, v in means.items()]
        for key, value in values:
            if value is not None and not _finite(value):  # NaN compares unequal to everything
                raise BaselineError(f"{path}: controllers.{name}.{key}: a finite number or null, got {value!r}")
    return data


def _check_types(path: Path, data: dict[str, Any]) -> None:
    """Refuse fields of the wrong type, naming them: a ``kind`` or ``scenario`` that is
    not a string (``"kind": 3`` was taken), ``units`` that is not a mapping, counts
    that are not whole numbers >= 0 (``"runs": 2.5``, ``-1``, ``true``) or more complete
    than run. ``BaselineError`` (exit 2)."""
    for key in ("scenario",):
        if data.get(key) is not None and not isinstance(data[key], str):
            raise BaselineError(f"{path}: {key}: a string or null, got {data[key]!r}")
    if "units" in data and not (isinstance(data["units"], dict)
                                and all(isinstance(v, str) for v in data["units"].values())):
        raise BaselineError(f"{path}: units: a mapping of quantity -> unit name, got {data['units']!r}")
    for name, stats in data["controllers"].items():
        if "kind" in stats and not isinstance(stats["kind"], str):
            raise BaselineError(f"{path}: controllers.{name}.kind: a controller kind (a string such as "
                                f"\"open_loop\"), got {stats['kind']!r}")
        for key in COUNT_STATS:
            value = stats.get(key)
            if value is not None and not (isinstance(value, int) and not isinstance(value, bool) and value >= 0):
                raise BaselineError(f"{path}: controllers.{name}.{key}: a finite whole number >= 0 or null, got {value!r}")
        runs, complete = stats.get("runs"), stats.get("complete")
        if runs is not None and complete is not None and complete > runs:
            raise BaselineError(f"{path}: controllers.{name}.complete: {complete} complete of {runs} runs")


def write_baseline(path: str | os.PathLike[str], stats: Mapping[str, Any]) -> Path:
    """Write ``stats`` as a baseline (atomically: a temporary file, then rename).

    Parameters
    ----------
    path : path
        Parent folders are created.
    stats : mapping
        ``statistics`` output.
    """
    path = Path(path)
    if os.path.exists(path) and not path.is_file():  # a FIFO or device: replacing it is not writing it
        raise BaselineError(f"{path}: exists and is not a regular file; not replaced")
    tmp = path.with_name(path.name + ".part")
    data = (json.dumps(stats, indent=2, sort_keys=False) + "\n").encode("utf-8")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        # never through a link at the temporary name: the file it names is not ours to overwrite
        with open(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o666), "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except OSError as err:
        if not tmp.is_symlink():  # a link there was not ours (O_NOFOLLOW refused it): left as it was
            tmp.unlink(missing_ok=True)
        raise BaselineError(f"{path}: cannot write baseline: {err.strerror or err}") from None
    return path


# ---------------------------------------------------------------- comparing
@dataclass(frozen=True)
class Change:
    """One statistic outside tolerance.

    ``controller``, ``statistic`` (e.g. ``mean_total_cost`` or
    ``passage_mean_cost[passage 2]``), ``baseline`` and ``current`` values (None:
    absent), ``verdict``: ``regression``, ``improvement``, ``missing`` (in the
    baseline, not the logs), ``new`` (in the logs, not the baseline) or ``changed``.
    """

    controller: str
    statistic: str
    baseline: float | None
    current: float | None
    verdict: str

    @property
    def delta(self) -> float | None:
        """``current - baseline`` (None if either is absent)."""
        if self.baseline is None or self.current is None:
            return None
        return self.current - self.baseline

    @property
    def relative(self) -> float | None:
        """``delta / |baseline|`` (None if undefined)."""
        d = self.delta
        if d is None or not self.baseline:
            return None
        return d / abs(self.baseline)


@dataclass(frozen=True)
class Comparison:
    """The outcome of ``compare``: ``changes`` outside tolerance, ``checked`` statistics
    compared, and the tolerances used."""

    changes: tuple[Change, ...]
    checked: int
    rtol: float
    atol: float

    @property
    def ok(self) -> bool:
        return not self.changes


def within(current: float, baseline: float, rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL_MM2) -> bool:
    """``|current - baseline| <= atol + rtol * |baseline|``.

    Parameters
    ----------
    current, baseline : float
    rtol : float
        Relative tolerance (0.05 = 5 %).
    atol : float
        Absolute tolerance, mm².

    >>> within(104.9, 100.0, rtol=0.05, atol=0.0), within(0.3, 0.0)
    (True, True)
    """
    return abs(current - baseline) <= atol + rtol * abs(baseline)


def compare(current: Mapping[str, Any], baseline: Mapping[str, Any], rtol: float = DEFAULT_RTOL,
            atol: float = DEFAULT_ATOL_MM2) -> Comparison:
    """Compare current statistics with a baseline.

    Parameters
    ----------
    current, baseline : mapping
        ``statistics`` / ``read_baseline`` output.
    rtol : float
        Relative tolerance on costs.
    atol : float
        Absolute tolerance on costs, mm².
    """
    if not (_finite(rtol) and _finite(atol) and rtol >= 0 and atol >= 0):
        raise BaselineError(f"tolerances must be finite numbers >= 0, got rtol {rtol!r}, atol {atol!r}")
    changes: list[Change] = []
    checked = 0
    cur_c, base_c = current.get("controllers", {}), baseline.get("controllers", {})
    for name in list(base_c) + [n for n in cur_c if n not in base_c]:
        if name not in cur_c:
            changes.append(Change(name, "controller", None, None, "missing"))
            continue
        if name not in base_c:
            changes.append(Change(name, "controller", None, None, "new"))
            continue
        cur, base = cur_c[name], base_c[name]
        for key in COUNT_STATS:
            checked += 1
            b, c = base.get(key), cur.get(key)
            if b != c:
                verdict = "changed" if key == "runs" or b is None or c is None else (
                    "regression" if c < b else "improvement")
                changes.append(Change(name, key, b, c, verdict))
        pairs = [(key, base.get(key), cur.get(key)) for key in COST_STATS]
        bp, cp = base.get("passage_mean_cost") or {}, cur.get("passage_mean_cost") or {}
        for passage in list(bp) + [p for p in cp if p not in bp]:
            label = f"passage_mean_cost[{passage}]"
            if passage not in cp:
                changes.append(Change(name, label, bp[passage], None, "missing"))
            elif passage not in bp:
                changes.append(Change(name, label, None, cp[passage], "new"))
            else:
                pairs.append((label, bp[passage], cp[passage]))
        for label, b, c in pairs:
            checked += 1
            if b is None and c is None:
                continue
            if b is None or c is None:
                changes.append(Change(name, label, b, c, "missing" if c is None else "new"))
            elif not (_finite(b) and _finite(c)):  # NaN is neither better nor worse: never a pass
                changes.append(Change(name, label, b, c, "changed"))
            elif not within(float(c), float(b), rtol, atol):
                changes.append(Change(name, label, float(b), float(c), "regression" if c > b else "improvement"))
    return Comparison(tuple(changes), checked, rtol, atol)


def format_changes(comparison: Comparison) -> str:
    """A fixed-width table of what moved: controller, statistic, baseline, current,
    change (absolute and %), verdict.

    Parameters
    ----------
    comparison : Comparison
    """
    def num(v: float | None) -> str:
        if v is None:
            return "-"
        return f"{v:.0f}" if float(v).is_integer() and abs(v) >= 1 else f"{v:.4g}" if abs(v) < 100 else f"{v:.1f}"

    rows = [("controller", "statistic", "baseline", "current", "change", "change %", "verdict")]
    for c in comparison.changes:
        delta, rel = c.delta, c.relative
        rows.append((c.controller, c.statistic, num(c.baseline), num(c.current),
                     "-" if delta is None else f"{delta:+.4g}", "-" if rel is None else f"{rel * 100:+.1f}%",
                     c.verdict))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    right = {2, 3, 4, 5}
    lines = ["  ".join(v.rjust(w) if i in right else v.ljust(w) for i, (v, w) in enumerate(zip(r, widths))).rstrip()
             for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
