"""The report folder: figures, tables (Markdown + CSV) and ``index.html`` (``write_report``)."""

from __future__ import annotations

import html
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from grc.backends import scenario_from_data
from grc.core.errors import GrcError, ReportInputError
from grc.report.colors import experiment_colors
from grc.report.experiment import Experiment, load, passage_frames
from grc.report.figures import (corrections_figure, cumulative_cost_figure, incremental_cost_figure,
                                passages_figure, save_figure)
from grc.report.metrics import DEFINITIONS, all_passages
from grc.report.tables import display_table, markdown_table, summary_table

if TYPE_CHECKING:
    import pandas as pd

FORMATS = ("png", "svg", "pdf")


# ---------------------------------------------------------------- the report
FIGURES = (
    ("fig3a_incremental_cost", "Fig. 3a — incremental cost at each state (mean over executions, min–max shaded; "
                               "grey bands: high-cost passages; dashed: the planner's predicted cost)."),
    ("fig3b_cumulative_cost", "Fig. 3b — cumulative cost (mean over executions, min–max shaded; "
                              "× marks where an aborted run stopped; dashed: planned)."),
    ("fig2_passages", "Fig. 2 in spirit — the executed footprints of every run in each passage, over the real "
                      "environment (deformed foam from a logged camera frame where there is one)."),
    ("corrections", "Lateral offset from the planned path per state, one line per execution: "
                    "zero-step oscillation shows as a zig-zag."),
)


@dataclass
class ReportResult:
    """What ``write_report`` wrote: ``out`` folder, ``files``, the summary ``table``,
    and ``notes`` (what was skipped and why)."""

    out: Path
    files: list[Path]
    table: "pd.DataFrame"
    notes: list[str]

    @property
    def index(self) -> Path:
        return self.out / "index.html"


def parse_formats(text: str) -> tuple[str, ...]:
    """``"png,svg"`` -> ``("png", "svg")``; ``ValueError`` naming an unknown format.

    Parameters
    ----------
    text : str
        Comma-separated figure formats.

    >>> parse_formats("png, pdf,png")
    ('png', 'pdf')
    """
    parts = [p.strip().lower() for p in text.split(",") if p.strip()]
    bad = [p for p in parts if p not in FORMATS]
    if bad or not parts:
        raise ValueError(f"unknown figure format {', '.join(bad) or repr(text)}; use a comma list of "
                         f"{', '.join(FORMATS)}")
    return tuple(dict.fromkeys(parts))


def write_report(logdir: str | os.PathLike[str] | Experiment, out: str | os.PathLike[str] | None = None,
                 formats: Sequence[str] = ("png",)) -> ReportResult:
    """Read the logs under ``logdir`` and write the figures, ``summary.csv``,
    ``summary.md`` and ``index.html`` to ``out`` (default ``<logdir>/report``).

    Parameters
    ----------
    logdir : path or Experiment
        An experiment folder, or one already loaded.
    out : path, optional
        Output folder, created if needed.
    formats : sequence of {"png", "svg", "pdf"}
        Figure formats; ``index.html`` shows the first of png/svg and links the rest.

    Raises
    ------
    ReportInputError
        Nothing to report (then nothing is written).
    """
    exp = logdir if isinstance(logdir, Experiment) else load(logdir)
    formats = tuple(formats) or ("png",)
    for fmt in formats:
        if fmt not in FORMATS:
            raise ReportInputError(f"unknown figure format {fmt!r}; use {', '.join(FORMATS)}")
    out = Path(out) if out is not None else exp.logdir / "report"
    notes = list(exp.notes)
    table = summary_table(exp.steps, exp.runs, exp.plans, exp.order)
    if not (table["kind"] == "open_loop").any():
        notes.append("no open-loop controller: ratio column left blank")
    if not len(exp.steps):
        notes.append("no steps logged in any run: cost figures are empty")
    colors = experiment_colors(exp)
    scenario = None
    data = exp.scenario_data
    if data is None:
        notes.append("no resolved scenario in the meta: figure 2 drawn without the environment")
    else:
        try:
            scenario = scenario_from_data(data, "<meta scenario>")
        except GrcError as err:
            notes.append(f"scenario in the meta could not be rebuilt ({err}): figure 2 drawn without the environment")
    passages = all_passages(exp)
    if not passages:
        notes.append("no high-cost passages in the plan: figure 2 shows the whole path, no passage columns")
    frames = passage_frames(exp, passages or [("whole path", 0, 10**9)], notes) if len(exp.steps) else {}
    if not frames:
        notes.append("no camera frames logged: figure 2 drawn without deformed foam")
    else:
        missing = [f"{c} / {p}" for c in exp.order for p, _, _ in (passages or [("whole path", 0, 0)])
                   if (c, p) not in frames]
        if missing:
            notes.append(f"no camera frame in {', '.join(missing)}: those panels drawn without deformed foam")
        if scenario is None:
            notes.append("camera frames not drawn: no map size without the scenario")
    if "lateral" not in exp.steps or not exp.steps["lateral"].notna().any():
        notes.append("no 'lateral' step field logged: oscillation computed from the reached poses, "
                     "the corrections figure shows the commanded offset (target)")

    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ReportInputError(f"{out}: cannot create the report folder: {err.strerror or err}") from None
    files: list[Path] = []
    makers = {
        "fig3a_incremental_cost": lambda: incremental_cost_figure(exp, colors),
        "fig3b_cumulative_cost": lambda: cumulative_cost_figure(exp, colors),
        "fig2_passages": lambda: passages_figure(exp, colors, scenario, frames),
        "corrections": lambda: corrections_figure(exp, colors),
    }
    figure_files: dict[str, list[Path]] = {}
    for stem, _ in FIGURES:
        figure_files[stem] = save_figure(makers[stem](), out, stem, formats)
        files += figure_files[stem]
    shown = display_table(table)
    csv = out / "summary.csv"
    table.to_csv(csv, index=False, float_format="%.6g")
    md = out / "summary.md"
    md.write_text(_markdown(exp, shown, notes), encoding="utf-8")
    index = out / "index.html"
    index.write_text(_html(exp, shown, figure_files, colors, notes), encoding="utf-8")
    files += [csv, md, index]
    return ReportResult(out, files, table, notes)


def _markdown(exp: Experiment, shown: "pd.DataFrame", notes: Sequence[str]) -> str:
    lines = [f"# grc report: {exp.scenario_name or exp.logdir}", "",
             f"{len(exp.runs)} executions of {len(exp.order)} controllers, from `{exp.logdir}`.", "",
             markdown_table(shown), "", "## Definitions", ""]
    lines += [f"- **{k}**: {v}" for k, v in DEFINITIONS.items()]
    if notes:
        lines += ["", "## Notes", ""] + [f"- {n}" for n in notes]
    return "\n".join(lines) + "\n"


def _html(exp: Experiment, shown: "pd.DataFrame", figure_files: Mapping[str, list[Path]],
          colors: Mapping[str, str], notes: Sequence[str]) -> str:
    from grc import __version__

    esc = html.escape
    title = f"grc report: {exp.scenario_name or exp.logdir}"
    parts = [
        "<!doctype html>", '<html lang="en"><head><meta charset="utf-8">', f"<title>{esc(title)}</title>",
        "<style>body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}"
        "table{border-collapse:collapse;font-size:0.85em}th,td{border:1px solid #ccc;padding:3px 6px}"
        "td{text-align:right}td:first-child,td:nth-child(2){text-align:left}th{background:#f3f3f3}"
        "figure{margin:1.5em 0}img{max-width:100%}figcaption{font-size:0.9em;color:#444}"
        ".swatch{display:inline-block;width:0.9em;height:0.9em;margin-right:0.3em;vertical-align:middle}"
        "</style></head><body>",
        f"<h1>{esc(title)}</h1>",
        f"<p>{len(exp.runs)} executions of {len(exp.order)} controllers, read from <code>{esc(str(exp.logdir))}"
        f"</code> by grc {esc(__version__)}. Costs are foam area compressed, mm²; states are indexed along the "
        "planned path.</p>",
        "<p>" + " ".join(f'<span class="swatch" style="background:{colors[c]}"></span>{esc(c)}&nbsp;&nbsp;'
                         for c in exp.order) + "</p>",
        "<h2>Summary</h2>",
        shown.to_html(index=False, escape=True, border=0),
        '<p>Also as <a href="summary.csv">summary.csv</a> and <a href="summary.md">summary.md</a>.</p>',
    ]
    for stem, caption in FIGURES:
        paths = figure_files.get(stem) or []
        if not paths:
            continue
        img = next((p for p in paths if p.suffix in (".png", ".svg")), None)
        links = " ".join(f'<a href="{esc(p.name)}">{esc(p.suffix[1:])}</a>' for p in paths)
        body = f'<img src="{esc(img.name)}" alt="{esc(stem)}">' if img is not None else ""
        parts.append(f"<figure>{body}<figcaption>{esc(caption)} [{links}]</figcaption></figure>")
    parts.append("<h2>About this report</h2><dl>")
    for k, v in DEFINITIONS.items():
        parts.append(f"<dt><b>{esc(k)}</b></dt><dd>{esc(v)}</dd>")
    parts.append("</dl>")
    if notes:
        parts.append("<h2>Notes</h2><ul>" + "".join(f"<li>{esc(n)}</li>" for n in notes) + "</ul>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"

