"""``grc report`` and ``grc check``: parse, call grc.report / grc.report.baseline, print.

Registered on the ``grc`` group with ``main.add_command(report)`` and
``main.add_command(check)``; grc's errors (``GrcError``) are mapped to their exit
status by the group. Heavy imports (pandas, matplotlib) happen inside the commands.
"""

from __future__ import annotations

import math
from pathlib import Path

import click


def _formats(ctx: click.Context, param: click.Parameter, value: str) -> tuple[str, ...]:
    from grc.report import parse_formats

    try:
        return parse_formats(value)
    except ValueError as err:
        raise click.BadParameter(str(err)) from None


@click.command()
@click.argument("logdir", required=False, type=click.Path(path_type=Path))
@click.option("--out", type=click.Path(file_okay=False, path_type=Path),
              help="Output folder (default: LOGDIR/report).")
@click.option("--format", "formats", default="png", show_default=True, callback=_formats, metavar="FMT[,FMT]",
              help="Figure formats: a comma list of png, svg, pdf.")
@click.option("--force", is_flag=True, help="Replace the files of a report already in --out (the default "
              "LOGDIR/report is always regenerated).")
def report(logdir: Path | None, out: Path | None, formats: tuple[str, ...], force: bool) -> None:
    """Write the paper's figures and a summary table for the logs in LOGDIR.

    LOGDIR is an experiment folder (holding <controller>/run-NNN.mcap, e.g. logs/paper)
    or a sweep folder (holding sweep.json, from grc sweep: then the sweep report);
    without it, the newest one under logs/. Writes fig3a/fig3b (incremental and
    cumulative cost), fig2 (executed footprints per passage), the corrections figure,
    the summary, claims and intervals tables (.csv, .md) and index.html, and prints
    the run table and the claims. Exit 1 (report still written) if logs were skipped as
    unreadable, a summary disagrees with its steps, or controllers have unequal runs.
    """
    from grc import report as grc_report
    from grc.report import sweep as grc_sweep
    from grc.report.staging import refuse_existing

    if out is not None and not force:
        refuse_existing(out)  # before reading any log: an existing report is quick to say
    if grc_sweep.is_sweep(logdir):
        swept = grc_sweep.write_sweep_report(logdir, out, formats, force=force)
        click.echo(grc_sweep.terminal_sweep(swept.table, grc_sweep.read_sweep(logdir).keys))
        click.echo(f"sweep report: {len(swept.files)} files -> {swept.index}", err=True)
        _warn_exit(swept.warnings)
        return
    exp = grc_report.load(logdir)
    result = grc_report.write_report(exp, out, formats, force=force)
    for note in result.notes:
        if note not in result.warnings:
            click.echo(f"note: {note}", err=True)
    click.echo(grc_report.terminal_table(result.table))
    if result.claims is not None:
        click.echo("")
        click.echo(grc_report.terminal_claims(result.claims))
    click.echo(f"report: {len(result.files)} files -> {result.index}", err=True)
    _warn_exit(result.warnings)


def _warn_exit(warnings: list[str]) -> None:
    """Print the report's warnings and exit 1 if there are any (the report is written)."""
    if not warnings:
        return
    for warning in warnings:
        click.echo(f"warning: {warning}", err=True)
    click.echo(f"report: {len(warnings)} warning(s); the report covers the rest", err=True)
    click.get_current_context().exit(1)


def _tolerance(ctx: click.Context, param: click.Parameter, value: float | None) -> float | None:
    """A tolerance is a finite number >= 0: ``nan`` would fail every statistic (and call
    equal costs moved), ``inf`` would pass any change."""
    if value is not None and not (math.isfinite(value) and value >= 0):
        raise click.BadParameter(f"{value!r} is not a finite number >= 0")
    return value


@click.command()
@click.argument("logdir", type=click.Path(path_type=Path))
@click.option("--baseline", "baseline_file", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Baseline JSON file (written by --update).")
@click.option("--rtol", type=float, default=None, callback=_tolerance,
              help="Relative tolerance on costs, a finite number >= 0 [default: 0.05].")
@click.option("--atol", type=float, default=None, callback=_tolerance,
              help="Absolute tolerance on costs, mm^2, a finite number >= 0 [default: 5].")
@click.option("--update", is_flag=True, help="Write the baseline from LOGDIR instead of checking.")
def check(logdir: Path, baseline_file: Path, rtol: float | None, atol: float | None, update: bool) -> None:
    """Compare the logged costs in LOGDIR with a baseline; exit 1 if anything moved.

    Per controller: executions and completions (exactly), mean and max total cost and
    each passage's mean cost (within ATOL + RTOL x |baseline|). Up is a regression, down
    an improvement; both fail, so an improvement is recorded on purpose with --update.
    """
    from grc.report import baseline as grc_check

    rtol = grc_check.DEFAULT_RTOL if rtol is None else rtol
    atol = grc_check.DEFAULT_ATOL_MM2 if atol is None else atol
    if not update:
        baseline = grc_check.read_baseline(baseline_file)  # before reading logs: a missing file is quick to say
    current, problems = grc_check.measure(logdir)
    if update:
        if problems:
            _problems(logdir, current, problems, "; baseline not written")
            click.get_current_context().exit(1)
        grc_check.write_baseline(baseline_file, current)
        click.echo(f"baseline written: {baseline_file} ({len(current['controllers'])} controllers)")
        return
    comparison = grc_check.compare(current, baseline, rtol, atol)
    tolerance = f"rtol {rtol:g}, atol {atol:g} mm^2"
    if comparison.ok and not problems:
        click.echo(f"check: ok, {comparison.checked} statistics within tolerance ({tolerance}) of {baseline_file}")
        return
    if not comparison.ok:
        click.echo(grc_check.format_changes(comparison))
        click.echo(f"check: {len(comparison.changes)} of {comparison.checked} statistics moved beyond tolerance "
                   f"({tolerance}) from {baseline_file}; if intended, rerun with --update")
    if problems:
        _problems(logdir, current, problems, "")
    click.get_current_context().exit(1)


def _problems(logdir: Path, current: dict, problems: list[str], suffix: str) -> None:
    """Say what the check could not trust: each problem, then a count of unread logs."""
    for problem in problems:
        click.echo(f"check: problem: {problem}", err=True)
    unread = sum(p.startswith("skipped ") for p in problems)
    read = sum(int(c.get("runs") or 0) for c in current["controllers"].values())
    click.echo(f"check: failed: {len(problems)} problem(s) in {logdir}: {unread} of {unread + read} log(s) could "
               f"not be read, {len(problems) - unread} other problem(s) listed above{suffix}")
