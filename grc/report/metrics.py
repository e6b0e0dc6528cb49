"""Per-run and per-passage metrics of an experiment's step and run rows (pandas, numpy).

Shared by the summary table (``tables``), the paired statistics (``stats``), the
baseline check (``baseline``) and the run table ``grc run`` prints. No matplotlib,
no click, no file access: these functions take DataFrames (``grc.logs.read`` /
``grc.logs.summaries`` columns) and return DataFrames.

Definitions (the same text goes into ``index.html``; ``DEFINITIONS``):

- **total cost**: the run summary's ``total_cost`` (sum of incremental costs, mm²).
  Mean, min and max are over the *complete* executions of a controller; aborted ones
  are counted, and plotted up to where they stopped, but left out of cost statistics
  (a run that stopped early has a smaller, incomparable total).
- **ratio to open loop**: mean total cost / the mean total cost of the open-loop
  controller (the first controller whose ``kind`` is ``open_loop``). Blank without one.
- **cost per passage**: per execution, the sum of incremental ``cost`` over the
  passage's states (the plan's ``first``..``last``, inclusive); mean over the executions
  that executed the passage's last state.
- **lateral offset**: signed distance (m in the logs, mm in figures and tables) of a
  pose's position from the planned path, positive to the left of the direction of
  travel: ``lateral_n = (d_n x (p_n - P_n)) / |d_n|`` with ``P_n`` the planned position
  and ``d_n = P_n - P_{n-1}``. The executor's ``lateral`` and ``commanded_lateral``
  step fields (executed and commanded pose; direction of travel by central difference)
  are used when logged; otherwise they are computed from ``reached`` and ``target``.
- **oscillation** (per passage): the total variation of the lateral offset of the
  executed (reached) pose, ``TV = sum |lateral_n - lateral_{n-1}|`` over consecutive
  states ``n-1, n`` both in the passage, in mm; mean over the executions that
  completed the passage. A run that holds a steady offset scores 0; one that swings
  +-a about the path every state scores about 2a per state. ``path oscillation`` is
  the same over the whole path (complete executions).
- **commanded oscillation** (per passage): the same total variation for the commanded
  pose ``Q*_n``: what the controller asked for, without the actuator's error. The
  executed measure has a floor set by actuator noise (open loop's value); this one is
  0 for open loop and isolates the controller's own oscillation.
- **peak penetration**: the run summary's ``peak_penetration``: the deepest point of
  the footprint inside the *undeformed* foam (the reference frame's mask) over the
  execution, shown in mm (logged in metres); else the largest ``truth_peak_penetration_m``
  of its steps; mean and max over all executions of a controller (aborted included).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from grc.logs import channels as ch

if TYPE_CHECKING:
    import pandas as pd

MM_PER_M = 1e3

DEFINITIONS = {
    "total cost": "the run summary's total_cost (sum of incremental costs, mm²); mean/min/max over the "
                  "complete executions (aborted ones are counted and plotted up to where they stopped, "
                  "but left out of cost statistics).",
    "ratio to open loop": "mean total cost divided by the open-loop controller's mean total cost "
                          "(blank when no controller has kind open_loop).",
    "cost per passage": "per execution, the sum of incremental cost over the passage's states (the plan's "
                        "first..last, inclusive); mean over the executions that executed the passage's last state.",
    "lateral offset": "signed distance of a pose's position from the planned path, mm, positive to the left of "
                      "the direction of travel: (d_n × (p_n − P_n)) / |d_n| with P_n the planned position and "
                      "d_n = P_n − P_{n−1}. The logged 'lateral' step field when present.",
    "oscillation": "per passage, the total variation of the lateral offset of the executed pose: "
                   "Σ |lateral_n − lateral_{n−1}| over consecutive states both in the passage, mm; mean over the "
                   "executions that completed the passage. 0 for a steady offset; about 2a per state for a "
                   "swing of ±a every state. 'path oscillation' is the same over the whole path.",
    "commanded oscillation": "the same total variation for the commanded pose Q*_n (what the controller asked "
                             "for, without the actuator's error): 0 for open loop; it isolates the controller's "
                             "own oscillation from the actuator-noise floor of the executed measure.",
    "peak penetration": "the deepest point of the footprint inside the undeformed foam (reference frame), "
                        "from the run summary's peak_penetration (logged in m, shown in mm), else the sim's "
                        "truth_peak_penetration_m; mean and max over all executions.",
    "95% interval": "percentile bootstrap: the run indices resampled with replacement 10,000 times (numpy "
                    "Generator, seed 0), the statistic recomputed on each resample, its 2.5 and 97.5 percentiles. "
                    "Runs with the same index share their seed across controllers, so comparisons are paired: "
                    "a ratio to open loop is the ratio of the resampled means over the runs both completed.",
    "claim verdict": "a part holds if its 95% interval lies entirely on the claimed side of the null value "
                     "(1 for ratios, 0 for differences), does not hold if entirely on the other side, and is "
                     "inconclusive otherwise (or without 2 pairs or the controller it needs). A claim holds if "
                     "all its parts hold, does not hold if any part does not hold, else is inconclusive. "
                     "Controllers are found by kind and lookahead, not by name.",
    "representative run": "figure 2 draws, per controller, its complete run with the median total cost (the "
                          "lower middle for an even count), over its camera frame nearest to the state with the "
                          "largest incremental cost in the passage.",
}




def _int_or_none(value: Any) -> int | None:
    """``value`` as an int; None for None, NaN, pandas NA or anything non-integral."""
    try:
        f = float(value)
    except (TypeError, ValueError):
        return None
    return int(f) if math.isfinite(f) and f == int(f) else None



# ---------------------------------------------------------------- statistics (no matplotlib)
def passage_spans(plans: Mapping[str, Mapping[str, Any] | None] | None, controller: str | None = None,
                  steps: "pd.DataFrame | None" = None) -> list[tuple[str, int, int]]:
    """The high-cost passages as ``(name, first, last)`` inclusive state ranges.

    Parameters
    ----------
    plans : mapping of controller -> plan, or None
        Plans as logged; the controller's own plan is used, else the first one.
    controller : str, optional
        Whose plan to use.
    steps : DataFrame, optional
        Fallback without a plan: the ``passage`` column of these rows (first/last =
        the smallest/largest ``n`` seen in each passage).
    """
    plan = None
    if plans:
        plan = plans.get(controller) if controller is not None else None
        plan = plan or next((p for p in plans.values() if p), None)
    if plan is not None and plan.get("passages") is not None:
        return [(str(p["name"]), int(p["first"]), int(p["last"])) for p in plan["passages"]]
    if steps is None or "passage" not in steps or not len(steps):
        return []
    rows = steps.dropna(subset=["passage"])
    if controller is not None:
        rows = rows[rows["controller"] == controller]
    spans = rows.groupby("passage", sort=False)["n"].agg(["min", "max"])
    return sorted(((str(k), int(v["min"]), int(v["max"])) for k, v in spans.iterrows()), key=lambda s: s[1])


def all_passages(exp_or_plans: Any, steps: "pd.DataFrame | None" = None) -> list[tuple[str, int, int]]:
    """The passages of the experiment's plan (or of the first plan in a mapping).

    Parameters
    ----------
    exp_or_plans : Experiment or mapping of controller -> plan
    steps : DataFrame, optional
        Fallback as for ``passage_spans``.
    """
    if hasattr(exp_or_plans, "plans") and hasattr(exp_or_plans, "steps"):  # an Experiment
        return passage_spans(exp_or_plans.plans, None, exp_or_plans.steps)
    return passage_spans(exp_or_plans, None, steps)


def lateral_offset(steps: "pd.DataFrame", pose: str = "reached",
                   plans: Mapping[str, Mapping[str, Any] | None] | None = None) -> "pd.Series":
    """Signed lateral offset (metres, + left of travel) of ``pose`` from the planned path.

    Parameters
    ----------
    steps : DataFrame
        Step rows (``planned_x``, ``planned_y``, ``<pose>_x``, ``<pose>_y``, ``n``,
        ``file``, ``controller``).
    pose : {"reached", "target"}
        Which pose. A logged ``lateral`` (reached) or ``commanded_lateral`` (target)
        column wins where it has values.
    plans : mapping of controller -> plan, optional
        Gives ``Q_{n-1}`` for the first step of a run; without it the first step takes
        the direction of the next segment.

    Returns
    -------
    Series
        Aligned with ``steps.index``; NaN where the direction is undefined.
    """
    import pandas as pd

    if not len(steps):
        return pd.Series(dtype=float, index=steps.index)
    computed = _computed_lateral(steps, pose, plans)
    column = {"reached": "lateral", "target": "commanded_lateral"}[pose]
    if column in steps:
        logged = pd.to_numeric(steps[column], errors="coerce")
        return logged.where(logged.notna(), computed)
    return computed


def _computed_lateral(steps: "pd.DataFrame", pose: str, plans) -> "pd.Series":
    import pandas as pd

    if f"{pose}_x" not in steps or "planned_x" not in steps:
        return pd.Series(np.nan, index=steps.index)
    df = steps[["file", "controller", "n", "planned_x", "planned_y", f"{pose}_x", f"{pose}_y"]].copy()
    df["_i"] = np.arange(len(df))
    df = df.sort_values(["file", "n"], kind="stable")
    px, py = df["planned_x"].to_numpy(float), df["planned_y"].to_numpy(float)
    n = df["n"].to_numpy(float)
    same = (df["file"].to_numpy() == np.roll(df["file"].to_numpy(), 1)) & (n - np.roll(n, 1) == 1)
    same[0] = False
    dx = np.where(same, px - np.roll(px, 1), np.nan)
    dy = np.where(same, py - np.roll(py, 1), np.nan)
    if plans:  # the first step of each run: Q_{n-1} from the plan
        for k in np.flatnonzero(~same):
            plan = plans.get(df["controller"].iat[k]) or next((p for p in plans.values() if p), None)
            states = (plan or {}).get("states") or []
            j = int(n[k]) - 1
            if 0 <= j < len(states):
                dx[k], dy[k] = px[k] - states[j][0], py[k] - states[j][1]
    norm = np.hypot(dx, dy)
    ok = norm > 1e-12
    ux = pd.Series(np.where(ok, dx / np.where(ok, norm, 1), np.nan))
    uy = pd.Series(np.where(ok, dy / np.where(ok, norm, 1), np.nan))
    run = pd.Series(df["file"].to_numpy())
    ux = ux.groupby(run).transform(lambda s: s.ffill().bfill())
    uy = uy.groupby(run).transform(lambda s: s.ffill().bfill())
    ex = df[f"{pose}_x"].to_numpy(float) - px
    ey = df[f"{pose}_y"].to_numpy(float) - py
    lat = ux.to_numpy() * ey - uy.to_numpy() * ex
    out = np.empty(len(df))
    out[df["_i"].to_numpy()] = lat
    return pd.Series(out, index=steps.index)


def state_stats(steps: "pd.DataFrame", column: str) -> "pd.DataFrame":
    """Per controller and state ``n``: mean, min, max and count of ``column`` over the
    executions that reached that state.

    Parameters
    ----------
    steps : DataFrame
        Step rows with ``controller``, ``n`` and ``column``.
    column : str
        E.g. ``cost`` or ``cumulative``.

    Returns
    -------
    DataFrame
        Index ``(controller, n)``, columns ``mean``, ``min``, ``max``, ``count``.
    """
    import pandas as pd

    if column not in steps or not len(steps):
        idx = pd.MultiIndex.from_arrays([[], []], names=["controller", "n"])
        return pd.DataFrame({k: pd.Series(dtype=float) for k in ("mean", "min", "max", "count")}, index=idx)
    values = pd.to_numeric(steps[column], errors="coerce")
    grouped = values.groupby([steps["controller"], steps["n"]])
    return grouped.agg(["mean", "min", "max", "count"])


def run_passages(steps: "pd.DataFrame", plans: Mapping[str, Mapping[str, Any] | None] | None = None,
                 lateral: "pd.Series | None" = None) -> "pd.DataFrame":
    """Per execution and passage: its cost and oscillation, and whether it completed it.

    Parameters
    ----------
    steps : DataFrame
        Step rows (``controller``, ``file``, ``n``, ``cost``, position columns).
    plans : mapping of controller -> plan, optional
        Passage spans (else from the ``passage`` column) and ``Q_0`` for the lateral offset.
    lateral : Series, optional
        Lateral offsets in metres aligned with ``steps`` (default ``lateral_offset``
        of the reached pose).

    Returns
    -------
    DataFrame
        Columns ``controller, file, passage, first, last, cost, oscillation_mm,
        states, completed`` (``completed``: the run executed state ``last``); one row
        per (run, passage), including passages a run never entered (cost 0, not completed).
    """
    import pandas as pd

    columns = ["controller", "file", "passage", "first", "last", "cost", "oscillation_mm", "states", "completed"]
    if not len(steps):
        return pd.DataFrame(columns=columns)
    if lateral is None:
        lateral = lateral_offset(steps, "reached", plans)
    df = pd.DataFrame({
        "controller": steps["controller"].to_numpy(), "file": steps["file"].to_numpy(),
        "n": pd.to_numeric(steps["n"]).to_numpy(float),
        "cost": pd.to_numeric(steps["cost"], errors="coerce").to_numpy(float),
        "lat": np.asarray(lateral, dtype=float) * MM_PER_M,
    })
    rows = []
    for (controller, file), run in df.groupby(["controller", "file"], sort=False):
        run = run.sort_values("n")
        n = run["n"].to_numpy()
        cost = run["cost"].to_numpy()
        lat = run["lat"].to_numpy()
        last_n = n.max() if len(n) else -1
        for name, first, last in passage_spans(plans, controller, steps):
            inside = (n >= first) & (n <= last)
            pair = inside[1:] & inside[:-1] & (np.diff(n) == 1)
            tv = np.abs(np.diff(lat))[pair]
            rows.append({
                "controller": controller, "file": file, "passage": name, "first": first, "last": last,
                "cost": float(np.nansum(cost[inside])), "oscillation_mm": float(np.nansum(tv)),
                "states": int(inside.sum()), "completed": bool(last_n >= last),
            })
    return pd.DataFrame(rows, columns=columns)


def path_oscillation(steps: "pd.DataFrame", lateral: "pd.Series") -> "pd.Series":
    """Total variation (mm) of the lateral offset over each run's whole path, by file.

    Parameters
    ----------
    steps : DataFrame
        Step rows with ``file`` and ``n``.
    lateral : Series
        Lateral offsets in metres aligned with ``steps``.
    """
    import pandas as pd

    if not len(steps):
        return pd.Series(dtype=float)
    df = pd.DataFrame({"file": steps["file"].to_numpy(), "n": pd.to_numeric(steps["n"]).to_numpy(float),
                       "lat": np.asarray(lateral, dtype=float) * MM_PER_M}).sort_values(["file", "n"])
    out = {}
    for file, run in df.groupby("file", sort=False):
        n, lat = run["n"].to_numpy(), run["lat"].to_numpy()
        pair = np.diff(n) == 1
        out[file] = float(np.nansum(np.abs(np.diff(lat))[pair]))
    return pd.Series(out, dtype=float)


def passage_cost_means(steps: "pd.DataFrame", plans: Mapping[str, Mapping[str, Any] | None] | None = None,
                       passages: "pd.DataFrame | None" = None) -> "pd.DataFrame":
    """Mean cost per passage (mm²) over the executions that completed it.

    Parameters
    ----------
    steps : DataFrame
        Step rows.
    plans : mapping of controller -> plan, optional
    passages : DataFrame, optional
        ``run_passages`` output, if already computed.

    Returns
    -------
    DataFrame
        Index controller, one column per passage (NaN: no execution completed it).
    """
    if passages is None:
        passages = run_passages(steps, plans)
    done = passages[passages["completed"].astype(bool)]
    table = done.pivot_table(index="controller", columns="passage", values="cost", aggfunc="mean")
    names = list(dict.fromkeys(passages["passage"]))
    return table.reindex(columns=names)



def _mean(values: Any) -> float:
    arr = np.asarray(values, dtype=float)
    arr = arr[np.isfinite(arr)]
    return float(arr.mean()) if arr.size else float("nan")



def run_metrics(steps: "pd.DataFrame | None", runs: "pd.DataFrame",
                plans: Mapping[str, Mapping[str, Any] | None] | None = None) -> "pd.DataFrame":
    """One row per execution: its identity and every per-run quantity the statistics use.

    Parameters
    ----------
    steps : DataFrame or None
        Step rows (``grc.logs.read``); None gives the totals only.
    runs : DataFrame
        Run rows (``grc.logs.summaries``).
    plans : mapping of controller -> plan, optional
        Passage spans and ``Q_0`` (as for ``run_passages``).

    Returns
    -------
    DataFrame
        Columns ``controller, kind, lookahead, run, file, status, complete,
        total_cost`` (mm², NaN unless complete), then per passage ``cost_mm2[<p>]``,
        ``oscillation_mm[<p>]``, ``commanded_oscillation_mm[<p>]`` (NaN unless the run
        executed the passage's last state), and ``oscillation_mm[path]``,
        ``commanded_oscillation_mm[path]`` (NaN unless complete), ``replans`` if the
        runs table has that column. Runs are paired across controllers by ``run``.
    """
    import pandas as pd

    keep = [c for c in ("controller", "kind", "lookahead", "run", "file", "status") if c in runs]
    out = runs[keep].copy().reset_index(drop=True)
    out["complete"] = out["status"] == ch.STATUS_COMPLETE
    total = pd.to_numeric(runs["total_cost"], errors="coerce").to_numpy(float) if "total_cost" in runs \
        else np.full(len(runs), np.nan)
    out["total_cost"] = np.where(out["complete"], total, np.nan)
    if "replans" in runs:
        out["replans"] = pd.to_numeric(runs["replans"], errors="coerce").to_numpy(float)
    if steps is None or not len(steps):
        return out
    executed = lateral_offset(steps, "reached", plans)
    commanded = lateral_offset(steps, "target", plans)
    for label, lat in (("oscillation_mm", executed), ("commanded_oscillation_mm", commanded)):
        per = run_passages(steps, plans, lat)
        if label == "oscillation_mm" and len(per):
            done = per[per["completed"].astype(bool)]
            costs = done.pivot_table(index="file", columns="passage", values="cost", aggfunc="first")
            for p in dict.fromkeys(per["passage"]):
                out[f"cost_mm2[{p}]"] = out["file"].map(costs[p]) if p in costs else np.nan
        if len(per):
            done = per[per["completed"].astype(bool)]
            tv = done.pivot_table(index="file", columns="passage", values="oscillation_mm", aggfunc="first")
            for p in dict.fromkeys(per["passage"]):
                out[f"{label}[{p}]"] = out["file"].map(tv[p]) if p in tv else np.nan
        path = path_oscillation(steps, lat)
        out[f"{label}[path]"] = np.where(out["complete"], out["file"].map(path), np.nan)
    return out


def verify_totals(steps: "pd.DataFrame", summary: Mapping[str, Any] | None, rtol: float = 1e-6) -> list[str]:
    """Problems of one run's summary against its own steps (empty: consistent):
    ``grc.logs.reader.check_summary`` (the check ``grc.logs.verify`` makes on a ``RunLog``)
    on the run's DataFrame rows.

    Parameters
    ----------
    steps : DataFrame
        The run's step rows (``n``, ``cost``, ``cumulative``), in file order.
    summary : mapping or None
        Its ``/grc/summary`` (``status``, ``total_cost``, ``steps``).
    rtol : float
        Relative tolerance on the total.

    >>> import pandas as pd
    >>> s = pd.DataFrame({"n": [1, 2], "cost": [1.0, 2.0]})
    >>> verify_totals(s, {"status": "complete", "total_cost": 3.0, "steps": 2})
    []
    >>> verify_totals(s, {"status": "complete", "total_cost": None, "steps": 2})
    ['total_cost is null on a complete run']
    """
    from grc.logs.reader import check_summary

    columns = [c for c in ("n", "cost", "cumulative") if c in steps]
    rows = steps[columns].to_dict("records") if columns else [{} for _ in range(len(steps))]
    return check_summary(rows, summary, rtol=rtol)


def verify_experiment(steps: "pd.DataFrame", runs: "pd.DataFrame") -> dict[str, list[str]]:
    """``verify_totals`` for every run: file -> its problems (only runs that have some).

    Parameters
    ----------
    steps : DataFrame
        Step rows of all runs (``file`` column).
    runs : DataFrame
        Run rows (``file``, ``status``, ``total_cost``, ``steps``).
    """
    by_file = dict(tuple(steps.groupby("file", sort=False))) if len(steps) and "file" in steps else {}
    empty = steps.iloc[0:0]
    out: dict[str, list[str]] = {}
    for row in runs.to_dict("records"):
        summary = {k: (None if _missing(row.get(k)) else row.get(k)) for k in ("status", "total_cost", "steps")}
        if row.get("status") not in (ch.STATUS_COMPLETE, ch.STATUS_ABORTED):
            summary = None  # no /grc/summary in the file
        problems = verify_totals(by_file.get(row["file"], empty), summary)
        if problems:
            out[str(row["file"])] = problems
    return out


def _missing(value: Any) -> bool:
    try:
        return value is None or bool(value != value)
    except (TypeError, ValueError):
        return False


def median_run(runs: "pd.DataFrame", controller: str) -> str | None:
    """The log of a controller's representative run: the complete run with the median
    total cost (the lower middle for an even count; ties to the lowest run index);
    None without a complete run.

    Parameters
    ----------
    runs : DataFrame
        Run rows (``controller``, ``status``, ``total_cost``, ``run``, ``file``).
    controller : str

    >>> import pandas as pd
    >>> runs = pd.DataFrame({"controller": "c", "status": "complete", "total_cost": [5.0, 1.0, 9.0, 3.0],
    ...                      "run": [0, 1, 2, 3], "file": ["a", "b", "c", "d"]})
    >>> median_run(runs, "c")
    'd'
    """
    import pandas as pd

    mine = runs[(runs["controller"] == controller) & (runs["status"] == ch.STATUS_COMPLETE)].copy()
    mine["_cost"] = pd.to_numeric(mine["total_cost"], errors="coerce")
    mine = mine.dropna(subset=["_cost"]).sort_values(["_cost", "run"], kind="stable")
    if not len(mine):
        return None
    return str(mine["file"].iloc[(len(mine) - 1) // 2])


def worst_state(rows: "pd.DataFrame", first: int, last: int) -> int | None:
    """The state ``n`` in ``first..last`` with the largest incremental cost (the first
    such), or None if the run has no step there.

    Parameters
    ----------
    rows : DataFrame
        One run's step rows (``n``, ``cost``).
    first, last : int
        The passage's states, inclusive.
    """
    import pandas as pd

    inside = rows[(rows["n"] >= first) & (rows["n"] <= last)]
    cost = pd.to_numeric(inside["cost"], errors="coerce")
    if not len(inside) or not cost.notna().any():
        return None
    return int(inside["n"].loc[cost.idxmax()])
