"""Figures, tables and statistics of experiments, from their run logs (``grc report``, ``grc check``).

One concept per module, in pipeline order:

- ``experiment``: find and load an experiment folder (through ``grc.logs``; this
  package never opens an MCAP file itself).
- ``metrics``: per-run totals, per-passage costs, lateral offset and oscillation, the
  summary-versus-steps check (``verify_totals``); the definitions (``DEFINITIONS``).
- ``tables``: the summary table (``summary_table``) and its text forms.
- ``colors``: one fixed colour per controller.
- ``figures``: the paper's figures (matplotlib, imported inside the functions).
- ``site``: the report folder and ``index.html`` (``write_report``).
- ``baseline``: the regression check against a committed baseline.
- ``scene``: pictures of a scenario and its plan (``grc plan --png``).

Statistics never import matplotlib or click; figures import matplotlib when drawn.
The names below are the package's public API.
"""

from __future__ import annotations

from grc.report.colors import OKABE_ITO, controller_colors, experiment_colors
from grc.report.experiment import (DEFAULT_ROOT, Experiment, controller_order, experiment_dirs,
                                   find_experiment, frame_states, load, passage_frames)
from grc.report.metrics import (DEFINITIONS, MM_PER_M, all_passages, lateral_offset, passage_cost_means,
                                passage_spans, path_oscillation, run_passages, state_stats)
from grc.report import stats
from grc.report import figures
from grc.report.experiment import read_replans
from grc.report.metrics import median_run, run_metrics, verify_experiment, verify_totals, worst_state
from grc.report.site import FIGURES, FORMATS, ReportResult, parse_formats, write_report
from grc.report.tables import (RUN_COLUMNS, claims_display, display_table, interval_display, markdown_table,
                               summary_table, terminal_claims, terminal_table)

__all__ = [
    "DEFAULT_ROOT", "DEFINITIONS", "Experiment", "FIGURES", "FORMATS", "MM_PER_M", "OKABE_ITO", "RUN_COLUMNS", "ReportResult",
    "all_passages", "controller_colors", "controller_order", "display_table", "experiment_colors",
    "experiment_dirs", "find_experiment", "frame_states", "lateral_offset", "load", "markdown_table",
    "parse_formats", "passage_cost_means", "passage_frames", "passage_spans", "path_oscillation",
    "run_metrics", "run_passages", "state_stats", "stats", "summary_table", "terminal_claims", "terminal_table",
    "verify_experiment", "verify_totals", "write_report", "figures", "median_run", "worst_state", "read_replans", "claims_display", "interval_display",
]
