"""The summary table: one row per controller (``summary_table``), and its text forms.

``summary_table`` is public API: ``grc report`` writes it, ``grc check`` compares it
with a baseline, and ``grc run`` prints its run columns (``RUN_COLUMNS``). Definitions
of every column: ``grc.report.metrics``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from grc.logs import channels as ch
from grc.report.metrics import (_mean, all_passages, lateral_offset, path_oscillation, run_passages)

if TYPE_CHECKING:
    import pandas as pd


#: The run table ``grc run`` prints (``terminal_table(table, RUN_COLUMNS)``).
RUN_COLUMNS = ("controller", "runs", "aborted", "mean_cost_mm2", "min_cost_mm2", "max_cost_mm2", "ratio_open_loop")


def summary_table(steps: "pd.DataFrame | None", runs: "pd.DataFrame",
                  plans: Mapping[str, Mapping[str, Any] | None] | None = None,
                  order: Sequence[str] | None = None) -> "pd.DataFrame":
    """One row per controller: executions, total cost statistics, ratio to open loop,
    cost and oscillation per passage, peak penetration (definitions: module docstring).

    Parameters
    ----------
    steps : DataFrame or None
        Step rows (``grc.logs.read``). None: the run columns only (``RUN_COLUMNS``
        and ``kind, lookahead, complete``, from the summaries; what ``grc run``
        prints), no passage or oscillation columns.
    runs : DataFrame
        Run rows (``grc.logs.summaries``): ``controller, kind, lookahead, status,
        total_cost, peak_penetration, file``.
    plans : mapping of controller -> plan, optional
        Logged plans (passage spans); without them, passages come from ``steps``.
    order : sequence of str, optional
        Controller order (default: first appearance in ``runs``).

    Returns
    -------
    DataFrame
        Columns ``controller, kind, lookahead, runs, complete, aborted, mean_cost_mm2,
        min_cost_mm2, max_cost_mm2, ratio_open_loop``, then ``cost_mm2[<passage>]`` per
        passage, ``peak_penetration_mean_mm, peak_penetration_max_mm``,
        ``oscillation_mm[<passage>]`` per passage, ``oscillation_mm[path]``,
        ``commanded_oscillation_mm[<passage>]`` per passage; ``replans`` (total) and
        ``replans_per_run`` when ``runs`` has a ``replans`` column with any re-plan.
    """
    import pandas as pd

    run_only = steps is None
    if run_only:
        steps = pd.DataFrame({c: pd.Series(dtype=float) for c in ("controller", "file", "n", "cost")})
    order = list(order) if order is not None else [str(c) for c in dict.fromkeys(runs["controller"].dropna())]
    lateral = lateral_offset(steps, "reached", plans)
    per_passage = run_passages(steps, plans, lateral)
    names = list(dict.fromkeys(per_passage["passage"])) if len(per_passage) else [s[0] for s in all_passages(plans or {}, steps)]
    completed = per_passage[per_passage["completed"].astype(bool)] if len(per_passage) else per_passage
    path_tv = path_oscillation(steps, lateral)
    commanded = run_passages(steps, plans, lateral_offset(steps, "target", plans))
    commanded = commanded[commanded["completed"].astype(bool)] if len(commanded) else commanded
    peak_steps = (pd.to_numeric(steps["truth_peak_penetration_m"], errors="coerce").groupby(steps["file"]).max()
                  if "truth_peak_penetration_m" in steps and len(steps) else pd.Series(dtype=float))
    # re-planning controllers log /grc/replan; count them only where some run did
    replanned = "replans" in runs and bool(pd.to_numeric(runs["replans"], errors="coerce").fillna(0).sum())
    rows = []
    for name in order:
        mine = runs[runs["controller"] == name]
        if not len(mine):
            continue
        complete = mine[mine["status"] == ch.STATUS_COMPLETE]
        costs = pd.to_numeric(complete["total_cost"], errors="coerce").dropna()
        peak = pd.to_numeric(mine["peak_penetration"], errors="coerce") if "peak_penetration" in mine \
            else pd.Series(np.nan, index=mine.index)
        peak = peak.where(peak.notna(), mine["file"].map(peak_steps)).astype(float).dropna() * 1e3
        lookahead = mine["lookahead"].iloc[0]
        row: dict[str, Any] = {
            "controller": name, "kind": mine["kind"].iloc[0],
            "lookahead": None if lookahead is None or pd.isna(lookahead) else int(lookahead),
            "runs": int(len(mine)), "complete": int(len(complete)), "aborted": int(len(mine) - len(complete)),
            "mean_cost_mm2": _mean(costs), "min_cost_mm2": float(costs.min()) if len(costs) else np.nan,
            "max_cost_mm2": float(costs.max()) if len(costs) else np.nan, "ratio_open_loop": np.nan,
        }
        done = completed[completed["controller"] == name] if len(completed) else completed
        for p in names:
            row[f"cost_mm2[{p}]"] = _mean(done.loc[done["passage"] == p, "cost"]) if len(done) else np.nan
        row["peak_penetration_mean_mm"] = _mean(peak)
        row["peak_penetration_max_mm"] = float(peak.max()) if len(peak) else np.nan
        for p in names:
            row[f"oscillation_mm[{p}]"] = _mean(done.loc[done["passage"] == p, "oscillation_mm"]) if len(done) else np.nan
        row["oscillation_mm[path]"] = _mean(complete["file"].map(path_tv).dropna())
        asked = commanded[commanded["controller"] == name] if len(commanded) else commanded
        for p in names:
            row[f"commanded_oscillation_mm[{p}]"] = (_mean(asked.loc[asked["passage"] == p, "oscillation_mm"])
                                                     if len(asked) else np.nan)
        if replanned:
            counts = pd.to_numeric(mine["replans"], errors="coerce").fillna(0)
            row["replans"] = int(counts.sum())
            row["replans_per_run"] = float(counts.mean())
        rows.append(row)
    table = pd.DataFrame(rows)
    if not len(table):
        return table
    open_loop = table[table["kind"] == "open_loop"]
    if len(open_loop):
        base = open_loop["mean_cost_mm2"].iloc[0]
        if base and np.isfinite(base):
            table["ratio_open_loop"] = table["mean_cost_mm2"] / base
    table["lookahead"] = pd.array(table["lookahead"].tolist(), dtype="Int64")
    if run_only:
        table = table.drop(columns=[c for c in table.columns if c.startswith("oscillation_mm")])
    return table




# ---------------------------------------------------------------- table text
_HEADERS = {
    "controller": "controller", "kind": "kind", "lookahead": "lookahead", "runs": "runs",
    "complete": "complete", "aborted": "aborted", "mean_cost_mm2": "mean cost (mm²)",
    "min_cost_mm2": "min cost (mm²)", "max_cost_mm2": "max cost (mm²)", "ratio_open_loop": "ratio to open loop",
    "peak_penetration_mean_mm": "peak penetration mean (mm)",
    "peak_penetration_max_mm": "peak penetration max (mm)",
    "replans": "re-plans", "replans_per_run": "re-plans per run",
}


def display_table(table: "pd.DataFrame") -> "pd.DataFrame":
    """``summary_table`` as strings for people: units in headers, NaN blank, costs to
    0.1 mm², ratios to 0.001, offsets to 0.01 mm.

    Parameters
    ----------
    table : DataFrame
        ``summary_table`` output.
    """
    import pandas as pd

    out = pd.DataFrame(index=table.index)
    for col in table.columns:
        values = table[col]
        unit = col.split("[", 1)[0]  # "cost_mm2[passage 1]" has the unit of "cost_mm2"
        if unit.endswith("_mm2"):
            fmt = "{:.1f}"
        elif col == "ratio_open_loop":
            fmt = "{:.3f}"
        elif unit.endswith("_mm") or col == "replans_per_run":
            fmt = "{:.2f}"
        else:
            fmt = None
        if fmt is None:
            text = ["" if v is None or (not isinstance(v, str) and pd.isna(v)) else str(v) for v in values]
        else:
            text = ["" if pd.isna(v) else fmt.format(float(v)) for v in values]
        header = _HEADERS.get(col) or _bracket_header(col)
        out[header] = text
    return out


def _bracket_header(col: str) -> str:
    """``cost_mm2[passage 1]`` -> ``passage 1 cost (mm²)``."""
    stat, _, rest = col.partition("[")
    if not rest.endswith("]"):
        return col
    label = {"cost_mm2": "cost (mm²)", "oscillation_mm": "oscillation (mm)",
             "commanded_oscillation_mm": "commanded oscillation (mm)"}.get(stat, stat)
    return f"{rest[:-1]} {label}"


def markdown_table(table: "pd.DataFrame") -> str:
    """A GitHub-flavoured Markdown table of a DataFrame of strings (``display_table``).

    Parameters
    ----------
    table : DataFrame

    >>> import pandas as pd
    >>> print(markdown_table(pd.DataFrame({"a": ["x"], "b (mm²)": ["1.0"]})))
    | a | b (mm²) |
    | --- | ---: |
    | x | 1.0 |
    """
    cols = [str(c) for c in table.columns]
    numeric = [all(_numberish(v) for v in table[c]) and any(v != "" for v in table[c]) for c in table.columns]
    lines = ["| " + " | ".join(c.replace("|", "\\|") for c in cols) + " |",
             "| " + " | ".join("---:" if num else "---" for num in numeric) + " |"]
    for _, row in table.iterrows():
        lines.append("| " + " | ".join(str(v).replace("|", "\\|") for v in row) + " |")
    return "\n".join(lines)


def _numberish(v: Any) -> bool:
    if v == "":
        return True
    try:
        float(v)
        return True
    except (TypeError, ValueError):
        return False



def terminal_table(table: "pd.DataFrame", columns: Sequence[str] | None = None) -> str:
    """A fixed-width text table for the terminal (what ``grc run`` and ``grc report`` print).

    Parameters
    ----------
    table : DataFrame
        ``summary_table`` output (numbers, not ``display_table`` strings).
    columns : sequence of str, optional
        Which columns, in order (default ``RUN_COLUMNS`` plus the per-passage costs);
        absent ones are left out.

    >>> import pandas as pd
    >>> t = pd.DataFrame({"controller": ["ol"], "runs": [2], "aborted": [0], "mean_cost_mm2": [1234.56],
    ...                   "min_cost_mm2": [1200.0], "max_cost_mm2": [1269.1], "ratio_open_loop": [1.0]})
    >>> print(terminal_table(t))
    controller  runs  aborted  mean cost (mm²)  min cost (mm²)  max cost (mm²)  ratio to open loop
    ol             2        0           1234.6          1200.0          1269.1               1.000
    """
    if columns is None:
        columns = list(RUN_COLUMNS) + [c for c in table.columns if c.startswith("cost_mm2[")] + ["replans"]
    return terminal_rows(display_table(table[[c for c in columns if c in table.columns]]))


def terminal_rows(shown: "pd.DataFrame", left: int = 1) -> str:
    """A DataFrame of strings as fixed-width text: the first ``left`` columns
    left-aligned, the rest right-aligned.

    Parameters
    ----------
    shown : DataFrame of str
    left : int
    """
    cols = [str(c) for c in shown.columns]
    rows = [cols] + [[str(v) for v in r] for r in shown.itertuples(index=False)]
    widths = [max(len(r[i]) for r in rows) for i in range(len(cols))]
    lines = []
    for r in rows:
        cells = [v.ljust(w) if i < left else v.rjust(w) for i, (v, w) in enumerate(zip(r, widths))]
        lines.append("  ".join(cells).rstrip())
    return "\n".join(lines)


def _fmt_unit(unit: str) -> str:
    return {"mm²": "{:.1f}", "ratio": "{:.3f}", "mm": "{:.2f}"}.get(unit, "{:.4g}")


def _cell(value: Any, fmt: str) -> str:
    return "" if value is None or value != value else fmt.format(float(value))


def interval_display(table: "pd.DataFrame") -> "pd.DataFrame":
    """``stats.interval_table`` as strings: estimate, ``[low, high]``, n.

    Parameters
    ----------
    table : DataFrame
        Columns ``controller, quantity, unit, estimate, low, high, n``.
    """
    import pandas as pd

    rows = []
    for r in table.to_dict("records"):
        fmt = _fmt_unit(r["unit"])
        ci = "" if r["low"] != r["low"] else f"[{_cell(r['low'], fmt)}, {_cell(r['high'], fmt)}]"
        unit = "" if r["unit"] == "ratio" else f" ({r['unit']})"
        rows.append({"controller": r["controller"], "quantity": f"{r['quantity']}{unit}",
                     "estimate": _cell(r["estimate"], fmt), "95% interval": ci, "n": str(r["n"])})
    return pd.DataFrame(rows, columns=["controller", "quantity", "estimate", "95% interval", "n"])


def claims_display(table: "pd.DataFrame") -> "pd.DataFrame":
    """``stats.claims_table`` as strings: claim, statement, estimate, ``[low, high]``,
    pairs, verdict (claim rows in bold), note.

    Parameters
    ----------
    table : DataFrame
        Columns ``claim, statement, unit, estimate, low, high, n, verdict, note``.
    """
    import pandas as pd

    rows = []
    for r in table.to_dict("records"):
        fmt = _fmt_unit(r["unit"])
        head = "." not in r["claim"] and r["claim"].isdigit()
        ci = "" if r["low"] != r["low"] else f"[{_cell(r['low'], fmt)}, {_cell(r['high'], fmt)}]"
        unit = "" if r["unit"] in ("ratio", "") else f" {r['unit']}"
        n = r["n"]
        rows.append({"claim": r["claim"], "statement": r["statement"],
                     "estimate": _cell(r["estimate"], fmt) + (unit if r["estimate"] == r["estimate"] else ""),
                     "95% interval": ci, "pairs": "" if n is None or n is pd.NA else str(n),
                     "verdict": r["verdict"].upper() if head else r["verdict"], "note": r["note"]})
    return pd.DataFrame(rows, columns=["claim", "statement", "estimate", "95% interval", "pairs", "verdict", "note"])


def terminal_claims(claims: "pd.DataFrame") -> str:
    """The claims table, compact for a terminal: one line per claim and part.

    Parameters
    ----------
    claims : DataFrame
        ``stats.claims_table`` output.
    """
    shown = claims_display(claims)
    width = max(len(s) for s in shown["statement"])
    lines = []
    for r in shown.to_dict("records"):
        head = r["claim"].isdigit()
        text = f"{r['claim']:<3} {r['statement']:<{width}}"
        detail = " ".join(v for v in (r["estimate"], r["95% interval"]) if v) or r["note"]
        lines.append(f"{text}  {r['verdict']:<13} {'' if head else detail}")
    return "\n".join(line.rstrip() for line in lines)
