"""The report folder: figures, tables (Markdown + CSV) and ``index.html`` (``write_report``)."""

from __future__ import annotations

import html
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from grc.backends import scenario_from_data
from grc.core.errors import GrcError, ReportInputError
from grc.report.colors import experiment_colors
from grc.report.experiment import Experiment, load, passage_frames
from grc.report.figures import (corrections_figure, cumulative_cost_figure, incremental_cost_figure,
                                passages_figure, save_figure)
from grc.report import stats
from grc.report.metrics import DEFINITIONS, all_passages, run_metrics
from grc.report.staging import refuse_existing, staged_folder
from grc.report.tables import claims_display, display_table, interval_display, markdown_table, summary_table

if TYPE_CHECKING:
    import pandas as pd

FORMATS = ("png", "svg", "pdf")


# ---------------------------------------------------------------- the report
FIGURES = (
    ("fig3a_incremental_cost", "Fig. 3a — incremental cost at each state (mean over executions, min–max shaded; "
                               "grey bands: high-cost passages; dashed: the planner's predicted cost; triangles: re-plans)."),
    ("fig3b_cumulative_cost", "Fig. 3b — cumulative cost (mean over executions, min–max shaded; "
                              "× marks where an aborted run stopped; dashed: planned)."),
    ("fig2_passages", "Fig. 2 — per passage and controller, one representative execution (the median-cost run): "
                      "its footprint every few states over the camera frame at the passage's worst state "
                      "(filled: the footprint at the frame's state; dashed outline: the undeformed foam)."),
    ("corrections", "Lateral offset from the planned path per state, one line per execution: "
                    "zero-step oscillation shows as a zig-zag."),
)


@dataclass
class ReportResult:
    """What ``write_report`` wrote: ``out`` folder, ``files``, the summary ``table``,
    the ``claims`` and ``intervals`` tables (``grc.report.stats``), ``notes`` (what
    was skipped and why) and ``warnings`` (the subset that makes ``grc report`` exit 1:
    unreadable logs, summaries that disagree with their steps, unequal run counts)."""

    out: Path
    files: list[Path]
    table: "pd.DataFrame"
    notes: list[str]
    claims: "pd.DataFrame | None" = None
    intervals: "pd.DataFrame | None" = None
    warnings: list[str] = field(default_factory=list)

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
                 formats: Sequence[str] = ("png",), *, force: bool = False) -> ReportResult:
    """Read the logs under ``logdir`` and write the figures, the tables (``summary``,
    ``intervals``, ``claims``; each as ``.csv`` and ``.md``), ``report.md`` and
    ``index.html`` to ``out`` (default ``<logdir>/report``).

    Parameters
    ----------
    logdir : path or Experiment
        An experiment folder, or one already loaded.
    out : path, optional
        Output folder, created if needed. The report is written whole or not at all
        (``grc.report.staging``).
    formats : sequence of {"png", "svg", "pdf"}
        Figure formats; ``index.html`` shows the first of png/svg and links the rest.
    force : bool
        Replace a report's files already in ``out``; without it they are refused. The
        default ``<logdir>/report`` is grc's own and always regenerated.

    Raises
    ------
    ReportInputError
        Nothing to report, or ``out`` holds files it would overwrite (then nothing is written).
    """
    exp = logdir if isinstance(logdir, Experiment) else load(logdir)
    formats = tuple(formats) or ("png",)
    for fmt in formats:
        if fmt not in FORMATS:
            raise ReportInputError(f"unknown figure format {fmt!r}; use {', '.join(FORMATS)}")
    replace = force or out is None  # the default folder is grc's own; one the user named is theirs
    out = Path(out) if out is not None else exp.logdir / "report"
    if not replace:
        refuse_existing(out)  # before drawing anything; the full check runs when the files are known
    notes = list(exp.notes)
    warnings = list(exp.warnings)
    table = summary_table(exp.steps, exp.runs, exp.plans, exp.order)
    metrics = run_metrics(exp.steps, exp.runs, exp.plans)
    found = stats.roles(exp.runs, exp.order)
    passages = all_passages(exp)
    names = [p[0] for p in passages]
    intervals = stats.interval_table(metrics, exp.order, names, found.get("open_loop"))
    claims = stats.claims_table(stats.claim_parts(metrics, found, names))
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
    if not passages:
        notes.append("no high-cost passages in the plan: figure 2 shows the whole path, no passage columns")
    frames = passage_frames(exp, passages or [("whole path", 0, 10**9)], notes) if len(exp.steps) else {}
    if not frames:
        notes.append("no camera frames logged: figure 2 drawn without deformed foam")
    else:
        missing = [f"{c} / {p}" for c in exp.order for p, _, _ in (passages or [("whole path", 0, 0)])
                   if (c, p) not in frames]  # e.g. camera-every too sparse for a short passage
        if missing:
            notes.append(f"no camera frame in {', '.join(missing)}: those panels drawn without deformed foam")
        if scenario is None:
            notes.append("camera frames not drawn: no map size without the scenario")
    if "lateral" not in exp.steps or not exp.steps["lateral"].notna().any():
        notes.append("no 'lateral' step field logged: oscillation computed from the reached poses, "
                     "the corrections figure shows the commanded offset (target)")

    with staged_folder(out, replace=replace) as stage:
        files, figure_files = _write_files(stage, exp, colors, scenario, frames, formats, table, claims,
                                           intervals, notes)
    return ReportResult(out, [out / f.name for f in files], table, notes, claims, intervals, warnings)


def _write_files(out: Path, exp: Experiment, colors, scenario, frames, formats, table, claims, intervals,
                 notes) -> tuple[list[Path], dict[str, list[Path]]]:
    """Every file of the report into the (staging) folder ``out``."""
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
    sections = [
        Section("summary", "Summary", "One row per controller (definitions below); the ratio to open loop here is "
                "the ratio of the unpaired means over complete runs.", table, display_table(table)),
        Section("claims", "The paper's claims", f"Verdicts as defined in grc.report.stats; {stats.BOOTSTRAP.label}; "
                "paired by run index.", claims, claims_display(claims)),
        Section("intervals", "Intervals", f"{stats.BOOTSTRAP.label}. Means over each controller's complete runs "
                "(passages: runs that completed the passage); ratios to open loop paired by run index "
                "(ratio of the resampled means).", intervals, interval_display(intervals)),
    ]
    files += write_tables(out, sections)
    md = out / "report.md"
    md.write_text(_markdown(exp, sections, notes), encoding="utf-8")
    index = out / "index.html"
    index.write_text(_html(exp, sections, figure_files, colors, notes), encoding="utf-8")
    files += [md, index]
    return files, figure_files


@dataclass(frozen=True)
class Section:
    """One table of the report: file ``stem``, ``title``, ``caption``, the ``data``
    (numbers, written as CSV) and its ``shown`` string form (Markdown, HTML)."""

    stem: str
    title: str
    caption: str
    data: "pd.DataFrame"
    shown: "pd.DataFrame"


def write_tables(out: Path, sections: Sequence[Section]) -> list[Path]:
    """Each section as ``<stem>.csv`` (numbers) and ``<stem>.md`` (its caption and table).

    Parameters
    ----------
    out : Path
        The report folder.
    sections : sequence of Section
    """
    files = []
    for sec in sections:
        csv, md = out / f"{sec.stem}.csv", out / f"{sec.stem}.md"
        sec.data.to_csv(csv, index=False, float_format="%.6g")
        md.write_text(f"## {sec.title}\n\n{sec.caption}\n\n{markdown_table(sec.shown)}\n", encoding="utf-8")
        files += [csv, md]
    return files


def _markdown(exp: Experiment, sections: Sequence[Section], notes: Sequence[str]) -> str:
    lines = [f"# grc report: {exp.scenario_name or exp.logdir}", "",
             f"{len(exp.runs)} executions of {len(exp.order)} controllers, from `{exp.logdir}`.", ""]
    for sec in sections:
        lines += [f"## {sec.title}", "", sec.caption, "", markdown_table(sec.shown), ""]
    lines += ["## Definitions", ""]
    lines += [f"- **{k}**: {v}" for k, v in DEFINITIONS.items()]
    if notes:
        lines += ["", "## Notes", ""] + [f"- {n}" for n in notes]
    return "\n".join(lines) + "\n"


STYLE = ("<style>body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}"
         "table{border-collapse:collapse;font-size:0.85em}th,td{border:1px solid #ccc;padding:3px 6px}"
         "td{text-align:right;white-space:nowrap}td:first-child,td:nth-child(2){text-align:left;white-space:normal}"
         "th{background:#f3f3f3;position:sticky;top:0}"
         ".scroll{overflow-x:auto;max-width:100%}.scroll td:first-child{position:sticky;left:0;background:#fff}"
         "figure{margin:1.5em 0}img{max-width:100%}figcaption{font-size:0.9em;color:#444}"
         ".swatch{display:inline-block;width:0.9em;height:0.9em;margin-right:0.3em;vertical-align:middle}"
         ".holds{color:#006d2c;font-weight:bold}.fails{color:#a50f15;font-weight:bold}.warn{color:#a50f15}"
         "</style>")


def html_table(shown: "pd.DataFrame") -> str:
    """A table of strings as HTML inside a horizontally scrolling box (wide tables
    scroll; the first column stays put); verdict cells get a class.

    Parameters
    ----------
    shown : DataFrame of str
    """
    esc = html.escape
    head = "".join(f"<th>{esc(str(c))}</th>" for c in shown.columns)
    body = []
    for row in shown.itertuples(index=False):
        cells = []
        for col, v in zip(shown.columns, row):
            cls = ""
            if col == "verdict":
                cls = {"holds": "holds", "does not hold": "fails"}.get(str(v).lower(), "")
            cells.append(f'<td class="{cls}">{esc(str(v))}</td>' if cls else f"<td>{esc(str(v))}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f'<div class="scroll"><table><thead><tr>{head}</tr></thead><tbody>{"".join(body)}</tbody></table></div>'


def _html(exp: Experiment, sections: Sequence[Section], figure_files: Mapping[str, list[Path]],
          colors: Mapping[str, str], notes: Sequence[str]) -> str:
    from grc import __version__

    esc = html.escape
    title = f"grc report: {exp.scenario_name or exp.logdir}"
    parts = [
        "<!doctype html>", '<html lang="en"><head><meta charset="utf-8">', f"<title>{esc(title)}</title>",
        STYLE, "</head><body>", f"<h1>{esc(title)}</h1>",
        f"<p>{len(exp.runs)} executions of {len(exp.order)} controllers, read from <code>{esc(str(exp.logdir))}"
        f"</code> by grc {esc(__version__)}. Costs are foam area compressed, mm²; states are indexed along the "
        "planned path.</p>",
        "<p>" + " ".join(f'<span class="swatch" style="background:{colors[c]}"></span>{esc(c)}&nbsp;&nbsp;'
                         for c in exp.order) + "</p>",
    ]
    if exp.warnings:
        parts.append('<h2 class="warn">Warnings</h2><ul class="warn">'
                     + "".join(f"<li>{esc(w)}</li>" for w in exp.warnings) + "</ul>")
    for sec in sections:
        parts += [f"<h2>{esc(sec.title)}</h2>", f"<p>{esc(sec.caption)}</p>", html_table(sec.shown),
                  f'<p>Also as <a href="{sec.stem}.csv">{sec.stem}.csv</a> and '
                  f'<a href="{sec.stem}.md">{sec.stem}.md</a>.</p>']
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
