"""The sweep report: how the controllers' cost ratio to open loop moves over a grid.

A *sweep folder* (``grc sweep``) holds ``sweep.json``::

    {"scenario": "paper", "keys": ["perception.influence"], "runs": 5,
     "points": [{"name": "perception.influence=0.002", "values": {"perception.influence": 0.002},
                 "experiment": "perception.influence=0.002/paper"}, ...]}

and one experiment folder per point (``experiment``, relative to the sweep folder; a
point folder holding one experiment folder is accepted too). ``sweep_table`` gives a
row per (point, controller): runs, mean total cost with its interval, and the ratio
to open loop paired by run index with its interval (``grc.report.stats``; the same
bootstrap). ``write_sweep_report`` writes it (CSV, Markdown), one figure per swept key
(the ratio against the key's values, a band per controller; one panel per value of
the other keys), a heat map per controller for two keys, and ``index.html``. A point
that cannot be read is skipped with a warning (and ``grc report`` exits 1).
"""

from __future__ import annotations

import html
import json
import os
import stat
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from grc.core.errors import GrcError, ReportInputError
from grc.report import stats
from grc.report.colors import experiment_colors
from grc.report.experiment import experiment_dirs, load
from grc.report.figures import save_figure
from grc.report.metrics import _int_or_none, run_metrics
from grc.report.site import STYLE, Section, html_table, write_tables
from grc.report.staging import refuse_existing, staged_folder
from grc.report.tables import terminal_rows

if TYPE_CHECKING:
    import pandas as pd

SWEEP_FILE = "sweep.json"
MAX_SWEEP_BYTES = 1 << 20  # a sweep.json of 10k points is ~1 MB; anything larger is not one


@dataclass(frozen=True)
class Point:
    """One grid point: its folder ``name``, swept ``values`` (key -> value) and
    ``experiment`` folder (absolute)."""

    name: str
    values: dict[str, Any]
    experiment: Path


@dataclass(frozen=True)
class Sweep:
    """A read ``sweep.json``: ``root`` folder, ``scenario`` name, swept ``keys``, ``runs``
    per controller and point, ``points``."""

    root: Path
    scenario: str | None
    keys: tuple[str, ...]
    runs: int | None
    points: tuple[Point, ...]


def is_sweep(path: str | os.PathLike[str] | None) -> bool:
    """Whether ``path`` is a folder holding ``sweep.json``.

    Parameters
    ----------
    path : path or None
    """
    return path is not None and Path(path).is_dir() and (Path(path) / SWEEP_FILE).exists()


def read_sweep(path: str | os.PathLike[str]) -> Sweep:
    """Read and check ``path/sweep.json`` (a regular file up to ``MAX_SWEEP_BYTES``).

    Parameters
    ----------
    path : path
        The sweep folder.

    Raises
    ------
    ReportInputError
        Not a regular file, too large, not JSON, or not in the format above.
    """
    root = Path(path)
    file = root / SWEEP_FILE
    try:
        info = file.stat()
        if not stat.S_ISREG(info.st_mode):
            raise ReportInputError(f"{file}: not a regular file")
        if info.st_size > MAX_SWEEP_BYTES:
            raise ReportInputError(f"{file}: {info.st_size} bytes, more than a sweep file holds "
                                   f"({MAX_SWEEP_BYTES} bytes)")
        data = json.loads(file.read_text(encoding="utf-8"))
    except OSError as err:
        raise ReportInputError(f"{file}: cannot read: {err.strerror or err}") from None
    except (ValueError, UnicodeDecodeError, RecursionError) as err:
        raise ReportInputError(f"{file}: not valid JSON: {err}") from None
    if not isinstance(data, dict) or not isinstance(data.get("points"), list):
        raise ReportInputError(f"{file}: not a sweep file (expected an object with \"points\": [...])")
    keys = data.get("keys") or []
    if not isinstance(keys, list) or not all(isinstance(k, str) for k in keys):
        raise ReportInputError(f"{file}: \"keys\" must be a list of strings")
    points = []
    for i, p in enumerate(data["points"]):
        if not (isinstance(p, dict) and isinstance(p.get("name"), str) and isinstance(p.get("values"), dict)):
            raise ReportInputError(f"{file}: points[{i}] needs \"name\" (a string) and \"values\" (an object)")
        rel = p.get("experiment") or p["name"]
        if not isinstance(rel, str) or Path(rel).is_absolute() or ".." in Path(rel).parts:
            raise ReportInputError(f"{file}: points[{i}].experiment must be a path inside the sweep folder")
        points.append(Point(p["name"], dict(p["values"]), root / rel))
    if not points:
        raise ReportInputError(f"{file}: no points")
    runs = data.get("runs")
    return Sweep(root, data.get("scenario"), tuple(keys or points[0].values), runs if isinstance(runs, int) else None,
                 tuple(points))


def _experiment_folder(point: Point) -> Path:
    """The point's experiment folder: ``experiment`` itself, or the one folder under it."""
    if any(point.experiment.glob("*/run-*.mcap")):
        return point.experiment
    found = experiment_dirs(point.experiment)
    if len(found) == 1:
        return found[0]
    if not found:
        raise ReportInputError(f"{point.experiment}: no run logs")
    raise ReportInputError(f"{point.experiment}: {len(found)} experiment folders; expected one")


@dataclass
class SweepResult:
    """What ``write_sweep_report`` wrote: ``out``, ``files``, the ``table``, ``notes``
    and ``warnings`` (points or logs skipped; ``grc report`` exits 1)."""

    out: Path
    files: list[Path]
    table: "pd.DataFrame"
    notes: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    @property
    def index(self) -> Path:
        return self.out / "index.html"


def sweep_table(sweep: Sweep, warnings: list[str] | None = None,
                settings: stats.Bootstrap = stats.BOOTSTRAP) -> tuple["pd.DataFrame", dict[str, str]]:
    """A row per (point, controller), and a colour per controller.

    Parameters
    ----------
    sweep : Sweep
    warnings : list of str, optional
        Where to say which points (or logs in them) were skipped.
    settings : Bootstrap

    Returns
    -------
    (DataFrame, dict)
        Columns ``point``, one per swept key, ``controller, kind, lookahead, runs,
        complete, mean_cost_mm2, mean_low, mean_high, ratio_open_loop, ratio_low,
        ratio_high, pairs``; and controller -> colour.
    """
    import pandas as pd

    warnings = [] if warnings is None else warnings
    rows, colors = [], {}
    for point in sweep.points:
        try:
            exp = load(_experiment_folder(point))
        except GrcError as err:
            warnings.append(f"point {point.name}: skipped: {err}")
            continue
        warnings += [f"point {point.name}: {w}" for w in exp.warnings]
        for name, color in experiment_colors(exp).items():
            colors.setdefault(name, color)
        metrics = run_metrics(None, exp.runs, exp.plans)
        ol = stats.roles(exp.runs, exp.order).get("open_loop")
        for name in exp.order:
            mine = metrics[metrics["controller"] == name]
            mean = stats.mean_interval(mine["total_cost"], settings)
            ratio = stats.ratio_interval(metrics, "total_cost", name, ol, settings) if ol else \
                stats.Interval(np.nan, np.nan, np.nan, 0)
            rows.append({"point": point.name, **{k: point.values.get(k) for k in sweep.keys}, "controller": name,
                         "kind": mine["kind"].iloc[0], "lookahead": mine["lookahead"].iloc[0],
                         "runs": len(mine), "complete": int(mine["complete"].sum()),
                         "mean_cost_mm2": mean.estimate, "mean_low": mean.low, "mean_high": mean.high,
                         "ratio_open_loop": ratio.estimate, "ratio_low": ratio.low, "ratio_high": ratio.high,
                         "pairs": ratio.n})
    if not rows:
        raise ReportInputError(f"{sweep.root}: no point of the sweep could be read ({len(sweep.points)} points)")
    table = pd.DataFrame(rows)
    table["lookahead"] = pd.array([_int_or_none(v) for v in table["lookahead"]], dtype="Int64")
    return table, colors


def sweep_display(table: "pd.DataFrame", keys: Sequence[str]) -> "pd.DataFrame":
    """``sweep_table`` as strings for people: ``estimate [low, high]`` cells.

    Parameters
    ----------
    table : DataFrame
    keys : sequence of str
        The swept keys (shown as they are).
    """
    import pandas as pd

    def ci(e: float, lo: float, hi: float, fmt: str) -> str:
        if e != e:
            return ""
        return fmt.format(e) + ("" if lo != lo else f" [{fmt.format(lo)}, {fmt.format(hi)}]")

    rows = []
    for r in table.to_dict("records"):
        rows.append({**{k: str(r[k]) for k in keys}, "controller": r["controller"], "runs": str(r["runs"]),
                     "complete": str(r["complete"]),
                     "mean cost (mm²) [95%]": ci(r["mean_cost_mm2"], r["mean_low"], r["mean_high"], "{:.1f}"),
                     "ratio to open loop [95%, paired]": ci(r["ratio_open_loop"], r["ratio_low"], r["ratio_high"],
                                                            "{:.3f}"),
                     "pairs": str(r["pairs"])})
    return pd.DataFrame(rows)


def _axis(values: Sequence[Any]) -> tuple[np.ndarray, list[str], bool]:
    """x positions for swept values: the numbers themselves if all are numeric, else 0..k-1."""
    uniq = list(dict.fromkeys(values))
    try:
        nums = np.array([float(v) for v in uniq])
        if np.isfinite(nums).all() and not any(isinstance(v, bool) for v in uniq):
            order = np.argsort(nums)
            return nums[order], [str(uniq[i]) for i in order], True
    except (TypeError, ValueError):
        pass
    return np.arange(len(uniq), dtype=float), [str(v) for v in uniq], False


def ratio_figure(table: "pd.DataFrame", key: str, others: Sequence[str], colors: Mapping[str, str]):
    """The ratio to open loop against ``key``: a line and a 95 % band per controller,
    one panel per combination of the other keys' values.

    Parameters
    ----------
    table : DataFrame
        ``sweep_table`` output.
    key : str
        The swept key on the x axis.
    others : sequence of str
        The other swept keys (one panel per combination of their values).
    colors : mapping of controller -> colour
    """
    from grc.report.figures import _pyplot

    plt = _pyplot()
    combos = list(dict.fromkeys(tuple(r) for r in table[list(others)].astype(str).itertuples(index=False))) \
        if others else [()]
    n = len(combos)
    fig, axes = plt.subplots(1, n, figsize=(max(5.5, 0.8 + 3.6 * n), 3.6), squeeze=False, sharey=True,
                             layout="constrained")
    rows = table[table["kind"] != "open_loop"]
    x_all, labels, numeric = _axis(table[key].tolist())
    for ax, combo in zip(axes[0], combos):
        sel = rows
        for k, v in zip(others, combo):
            sel = sel[sel[k].astype(str) == v]
        for name, mine in sel.groupby("controller", sort=False):
            pos = {lab: x for lab, x in zip(labels, x_all)}
            x = np.array([pos[str(v)] for v in mine[key]])
            order = np.argsort(x)
            x = x[order]
            est, lo, hi = (mine[c].to_numpy(float)[order] for c in ("ratio_open_loop", "ratio_low", "ratio_high"))
            color = colors.get(name, "#000000")
            ax.fill_between(x, lo, hi, color=color, alpha=0.2, lw=0)
            ax.plot(x, est, "o-", color=color, lw=1.4, ms=4, label=name)
        ax.axhline(1.0, color="#0072B2", lw=0.9, ls="--", label="open loop (1)")
        if numeric and len(x_all) > 2 and x_all.min() > 0 and x_all.max() / x_all.min() > 20:
            ax.set_xscale("log")
        ax.set_xticks(x_all, labels, fontsize=7)
        ax.set_xlabel(key, fontsize=8)
        ax.set_title(", ".join(f"{k} = {v}" for k, v in zip(others, combo)) or f"cost ratio vs {key}", fontsize=8)
        ax.grid(alpha=0.25, lw=0.5)
    axes[0, 0].set_ylabel("mean total cost / open loop\n(paired, 95% bootstrap band)", fontsize=8)
    handles, names = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, names, loc="outside lower center", ncol=min(len(names), 3 if n == 1 else 5), fontsize=7,
               frameon=False)
    return fig


def heatmap_figure(table: "pd.DataFrame", keys: Sequence[str], colors: Mapping[str, str]):
    """For two swept keys: the ratio to open loop on the grid, one panel per controller
    (open loop left out), each cell annotated with its estimate and interval.

    Parameters
    ----------
    table : DataFrame
        ``sweep_table`` output.
    keys : sequence of two str
        Rows (first key) and columns (second key).
    colors : mapping of controller -> colour
        Panel title colours.
    """
    from grc.report.figures import _pyplot

    plt = _pyplot()
    k0, k1 = keys
    rows = table[table["kind"] != "open_loop"]
    names = list(dict.fromkeys(rows["controller"]))
    _, ylabels, _ = _axis(table[k0].tolist())
    _, xlabels, _ = _axis(table[k1].tolist())
    fig, axes = plt.subplots(1, max(1, len(names)), figsize=(0.8 + 3.4 * max(1, len(names)), 3.4), squeeze=False,
                             layout="constrained")
    finite = rows["ratio_open_loop"].to_numpy(float)
    finite = finite[np.isfinite(finite)]
    # symmetric about 1, so blue is always cheaper than open loop and red dearer
    span = max(0.05, float(np.abs(finite - 1.0).max())) if len(finite) else 1.0
    image = None
    for ax, name in zip(axes[0], names):
        grid = np.full((len(ylabels), len(xlabels)), np.nan)
        mine = rows[rows["controller"] == name]
        for r in mine.to_dict("records"):
            i, j = ylabels.index(str(r[k0])), xlabels.index(str(r[k1]))
            grid[i, j] = r["ratio_open_loop"]
            text = "" if r["ratio_open_loop"] != r["ratio_open_loop"] else f"{r['ratio_open_loop']:.2f}"
            if r["ratio_low"] == r["ratio_low"]:
                text += f"\n[{r['ratio_low']:.2f}, {r['ratio_high']:.2f}]"
            dark = r["ratio_open_loop"] == r["ratio_open_loop"] and abs(r["ratio_open_loop"] - 1) > 0.6 * span
            ax.text(j, i, text, ha="center", va="center", fontsize=6, color="white" if dark else "black")
        image = ax.imshow(grid, cmap="RdBu_r", vmin=1 - span, vmax=1 + span, origin="lower", aspect="auto")
        ax.set_xticks(range(len(xlabels)), xlabels, fontsize=7)
        ax.set_yticks(range(len(ylabels)), ylabels, fontsize=7)
        ax.set_xlabel(k1, fontsize=8)
        ax.set_ylabel(k0, fontsize=8)
        ax.set_title(name, fontsize=8, color=colors.get(name, "#000000"))
    if image is not None:
        fig.colorbar(image, ax=axes[0].tolist(), shrink=0.8, label="cost / open loop")
    return fig


def write_sweep_report(root: str | os.PathLike[str], out: str | os.PathLike[str] | None = None,
                       formats: Sequence[str] = ("png",), *, force: bool = False) -> SweepResult:
    """Read a sweep folder and write ``sweep.csv``, ``sweep.md``, the figures and
    ``index.html`` to ``out`` (default ``<root>/report``).

    Parameters
    ----------
    root : path
        The sweep folder (holding ``sweep.json``).
    out : path, optional
        Output folder, written whole or not at all (``grc.report.staging``).
    formats : sequence of {"png", "svg", "pdf"}
    force : bool
        Replace a report's files already in ``out`` (the default ``<root>/report`` is
        always regenerated).

    Raises
    ------
    ReportInputError
        A bad ``sweep.json``, no point readable, or ``out`` holds files it would
        overwrite (nothing written).
    """
    sweep = read_sweep(root)
    replace = force or out is None  # the default folder is grc's own; one the user named is theirs
    if not replace:
        refuse_existing(out)
    warnings: list[str] = []
    table, colors = sweep_table(sweep, warnings)
    counts = table.groupby("point")["runs"].agg(["min", "max"])
    uneven = counts[counts["min"] != counts["max"]]
    for point in uneven.index:
        warnings.append(f"point {point}: controllers have unequal run counts "
                        f"({int(uneven.at[point, 'min'])} to {int(uneven.at[point, 'max'])})")
    out = Path(out) if out is not None else sweep.root / "report"
    with staged_folder(out, replace=replace) as stage:
        files = _write_sweep_files(stage, sweep, table, colors, formats, warnings)
    return SweepResult(out, [out / f.name for f in files], table, [], warnings)


def _write_sweep_files(out: Path, sweep: Sweep, table: "pd.DataFrame", colors: Mapping[str, str],
                       formats: Sequence[str], warnings: list[str]) -> list[Path]:
    """Every file of the sweep report into the (staging) folder ``out``."""
    keys = list(sweep.keys)
    figures: list[tuple[str, str]] = []
    files: list[Path] = []
    for key in keys:
        stem = "ratio_vs_" + "".join(c if c.isalnum() else "_" for c in key)
        files += save_figure(ratio_figure(table, key, [k for k in keys if k != key], colors), out, stem, formats)
        figures.append((stem, f"Mean total cost / open loop against {key} (paired by run index; band: 95% "
                              "percentile bootstrap interval); one panel per value of the other keys."))
    if len(keys) == 2:
        files += save_figure(heatmap_figure(table, keys, colors), out, "ratio_heatmap", formats)
        figures.append(("ratio_heatmap", f"Cost ratio to open loop over {keys[0]} x {keys[1]}, per controller "
                                         "(blue: cheaper than open loop)."))
    section = Section("sweep", "Sweep", f"One row per (point, controller); {stats.BOOTSTRAP.label}.", table,
                      sweep_display(table, keys))
    files += write_tables(out, [section])
    index = out / "index.html"
    index.write_text(_html(sweep, section, figures, formats, warnings), encoding="utf-8")
    files.append(index)
    return files


def _html(sweep: Sweep, section: Section, figures: Sequence[tuple[str, str]], formats: Sequence[str],
          warnings: Sequence[str]) -> str:
    esc = html.escape
    title = f"grc sweep report: {sweep.scenario or sweep.root}"
    shown = next((f for f in formats if f in ("png", "svg")), None)
    parts = ["<!doctype html>", '<html lang="en"><head><meta charset="utf-8">', f"<title>{esc(title)}</title>",
             STYLE, "</head><body>", f"<h1>{esc(title)}</h1>",
             f"<p>{len(sweep.points)} points over {esc(', '.join(sweep.keys))}, read from "
             f"<code>{esc(str(sweep.root))}</code>.</p>"]
    if warnings:
        parts.append('<h2 class="warn">Warnings</h2><ul class="warn">'
                     + "".join(f"<li>{esc(w)}</li>" for w in warnings) + "</ul>")
    parts += [f"<h2>{esc(section.title)}</h2>", f"<p>{esc(section.caption)}</p>", html_table(section.shown),
              '<p>Also as <a href="sweep.csv">sweep.csv</a> and <a href="sweep.md">sweep.md</a>.</p>']
    for stem, caption in figures:
        links = " ".join(f'<a href="{esc(stem)}.{f}">{f}</a>' for f in formats)
        body = f'<img src="{esc(stem)}.{shown}" alt="{esc(stem)}">' if shown else ""
        parts.append(f"<figure>{body}<figcaption>{esc(caption)} [{links}]</figcaption></figure>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def grid_values(sweep: Sweep) -> dict[str, list[Any]]:
    """Each swept key's distinct values, in the order the points give them.

    Parameters
    ----------
    sweep : Sweep
    """
    return {k: list(dict.fromkeys(p.values.get(k) for p in sweep.points)) for k in sweep.keys}



def terminal_sweep(table: "pd.DataFrame", keys: Sequence[str]) -> str:
    """The sweep table, compact for a terminal.

    Parameters
    ----------
    table : DataFrame
        ``sweep_table`` output.
    keys : sequence of str
    """
    shown = sweep_display(table, keys).drop(columns=["complete"])
    return terminal_rows(shown, left=len(keys) + 1)
