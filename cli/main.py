"""The ``grc`` command: click commands only — parse, call grc, print.

Exit status: 0 success; 1 a failure (an execution failed, a regression found); 2 bad
usage or bad input, and then nothing is written. Errors are one line, no traceback
(``grc --debug ...`` shows one). Heavy modules are imported inside the commands that
need them, so ``grc --help`` answers fast.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import click

from grc.core.errors import GrcError, UsageError


class OneLineUsageError(click.ClickException):
    """A click usage error shown as one line, ``Error: <message>`` (exit 2): click's own
    prints three (Usage, Try --help, Error), which breaks the one-line rule for bad input."""

    exit_code = 2

    def show(self, file=None) -> None:
        click.echo(f"Error: {short(' '.join(self.format_message().split()))}", err=True, file=file)


MAX_MESSAGE = 1000  # characters of an error line: a path or two and the value, not a whole --set list


def short(message: str) -> str:
    """An error message as one short line: a line break (in a file name, a value) shown
    escaped, and the middle of a huge message (the repr of a 30,000-item --set value)
    left out, saying how much.

    >>> short("a\\nb"), len(short("x" * 5000)) < 1100
    ('a\\\\nb', True)
    """
    message = message.replace("\r", "\\r").replace("\n", "\\n")
    if len(message) <= MAX_MESSAGE:
        return message
    cut = len(message) - MAX_MESSAGE
    return f"{message[:MAX_MESSAGE - 200]} ... ({cut} characters left out) ... {message[-200:]}"


_NO_ARGS_IS_HELP = getattr(click.exceptions, "NoArgsIsHelpError", ())  # click >= 8.2; before, no error


def _one_line(err: click.UsageError) -> click.ClickException:
    if isinstance(err, _NO_ARGS_IS_HELP):  # `grc` alone: the help is the answer
        return err
    where = f"{err.ctx.command_path}: " if err.ctx is not None else ""  # which command, as click's Usage line said
    return OneLineUsageError(where + err.format_message())


class GrcGroup(click.Group):
    """Maps grc's own errors, and click's usage errors (of this group and every command
    under it), to one clear line and their exit status."""

    def make_context(self, info_name, args, parent=None, **extra):
        try:
            return super().make_context(info_name, args, parent=parent, **extra)
        except click.UsageError as e:  # the group's own options (grc --bogus)
            raise _one_line(e) from None

    def invoke(self, ctx: click.Context):
        from grc.cli import entry

        entry.release()  # Ctrl-C is KeyboardInterrupt again, handled below and by the commands
        try:
            return super().invoke(ctx)
        except click.UsageError as e:  # a command's arguments, an unknown command
            raise _one_line(e) from None
        except GrcError as e:
            if ctx.obj and ctx.obj.get("debug"):
                raise
            click.echo(f"grc: error: {short(str(e))}", err=True)
            ctx.exit(e.exit_code)
        except KeyboardInterrupt:  # Ctrl-C before a run's own handling (loading, planning): click said
            if ctx.obj and ctx.obj.get("debug"):  # "Aborted!" and exit 1, a failure
                raise
            click.echo("\ninterrupted", err=True)
            ctx.exit(130)


@click.group(cls=GrcGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--debug", is_flag=True, help="Show tracebacks for errors.")
@click.version_option(package_name="grc")
@click.pass_context
def main(ctx: click.Context, debug: bool) -> None:
    """grc: execute cost-space paths in deformable environments with the Gradient
    Rejection Controller, log every execution, and report the paper's figures."""
    ctx.obj = {"debug": debug}


DEFAULT_SCENARIO = "paper"


def load_scenario(path: str, overrides: dict | None = None):
    """The scenario named or at ``path`` (``paper`` finds a shipped one), with ``--set``
    ``overrides`` applied, validated."""
    from grc import backends, scenario

    return scenario.load(scenario.resolve_path(path), backends.SETTINGS, overrides)


def parse_sets(ctx, param, values: tuple[str, ...]) -> dict:
    """``--set KEY=VALUE`` (repeatable) -> {path: value}; a malformed one is exit 2."""
    from grc.core.settings import FieldError
    from grc.scenario import overrides

    out = {}
    for v in values:
        try:
            key, value = overrides.parse_assignment(v)
        except FieldError as e:
            raise click.BadParameter(str(e), param_hint="--set") from None
        out[key] = value
    return out


SET_HELP = ("Override a scenario value: a dotted path with list indices and a YAML value, e.g. "
            "perception.influence=0.005 or experiment.controllers[2].alpha=1.0 (repeatable).")


def write_json(path: Path, data) -> None:
    """Write JSON whole or not at all; a read-only or full disk is one line (exit 1)."""
    from grc.run.folder import write_atomic

    write_atomic(path, json.dumps(data, indent=1))


# ---------------------------------------------------------------- scenarios


@main.group()
def scenarios() -> None:
    """List, show, validate scenario files, or print their JSON Schema."""


@scenarios.command("list")
def scenarios_list() -> None:
    """List the scenarios found in ./scenarios and those shipped with grc."""
    from grc import scenario

    for path in scenario.available():
        try:
            s = load_scenario(path)
            click.echo(f"{path.stem:<16} {path}  {s.resolved.get('description', '').strip()[:70]}")
        except GrcError as e:
            click.echo(f"{path.stem:<16} {path}  INVALID: {e}")


@scenarios.command("show")
@click.argument("file")
@click.option("--explain", is_flag=True, help="One line per key: its value and what it means, with units.")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", callback=parse_sets, help=SET_HELP)
def scenarios_show(file: str, explain: bool, sets: dict) -> None:
    """Print the resolved scenario (every default filled in) as YAML."""
    import yaml

    s = load_scenario(file, sets)
    if explain:
        from grc.backends import scenario_schema
        from grc.scenario.explain import explain as lines

        for path, value, doc in lines(s.resolved, scenario_schema()):
            shown = json.dumps(value)
            shown = shown if len(shown) <= 60 else shown[:57] + "..."
            click.echo(f"{path} = {shown}" + (f"  # {doc}" if doc else ""))
        return
    click.echo(yaml.safe_dump(s.resolved, sort_keys=False, default_flow_style=None, width=100), nl=False)


@scenarios.command("validate")
@click.argument("files", nargs=-1, required=True)
def scenarios_validate(files: tuple[str, ...]) -> None:
    """Validate scenario files; exit 2 if any is invalid."""
    bad = 0
    for f in files:
        try:
            s = load_scenario(f)
            click.echo(f"ok      {f}  ({s.name}: {len(s.model.blocks)} blocks, {len(s.controllers)} controllers)")
        except GrcError as e:
            bad += 1
            click.echo(f"invalid {e}", err=True)
    if bad:
        sys.exit(2)


@scenarios.command("schema")
def scenarios_schema() -> None:
    """Print the JSON Schema of scenario files (for editor autocompletion)."""
    from grc.backends import scenario_schema

    click.echo(json.dumps(scenario_schema(), indent=1))


# ---------------------------------------------------------------- plan


def _not_nan(value: float | None) -> float | None:
    """NaN passes ``FloatRange`` (it compares False with both bounds)."""
    if value is not None and value != value:
        raise click.BadParameter("nan is not a number in [0, 1]")
    return value


@main.command()
@click.argument("scenario_file", metavar="SCENARIO")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), help="Write the plan as JSON.")
@click.option("--png", type=click.Path(dir_okay=False, path_type=Path), help="Draw the path over the model.")
@click.option("--pareto", metavar="START:STOP:COUNT", help="Sweep the Pareto weight w, e.g. 0:1:21.")
@click.option("-w", "weight", type=click.FloatRange(0, 1), callback=lambda ctx, param, v: _not_nan(v),
              help="Pareto weight (default: the scenario's).")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", callback=parse_sets, help=SET_HELP)
@click.option("--force", is_flag=True, help="Replace --out / --png if they exist.")
def plan(scenario_file: str, out: Path | None, png: Path | None, pareto: str | None, weight: float | None,
         sets: dict, force: bool) -> None:
    """Plan SCENARIO on its model with lattice A* and print a summary."""
    from grc import plan as plans

    for path, flag in ((out, "--out"), (png, "--png")):
        if path is not None and os.path.exists(path) and not path.is_file():
            raise UsageError(f"{flag} {path}: exists and is not a regular file; not replaced")
        if path is not None and not force and os.path.lexists(path):
            raise UsageError(f"{path}: exists; not overwritten (pass --force to replace it, or {flag} elsewhere)")
    if png is not None:
        from matplotlib.backend_bases import FigureCanvasBase

        kind = png.suffix[1:].lower() or "png"
        if kind not in FigureCanvasBase.get_supported_filetypes():
            raise UsageError(f"--png {png}: unknown image format {kind!r} (use .png, .svg or .pdf)")

    ws = None
    if pareto is not None:
        try:
            ws = plans.parse_sweep(pareto)
        except ValueError as e:
            raise click.BadParameter(str(e), param_hint="--pareto") from None
    s = load_scenario(scenario_file, sets)
    if ws is not None:
        front = plans.pareto_front(s, ws)
        click.echo(f"{'w':>6} {'length':>9} {'cost mm2':>11} {'states':>7}")
        for p in front:
            click.echo(f"{p.w:6.3f} {p.length:9.2f} {p.cost:11.1f} {len(p.states):7d}")
        if out:
            write_json(out, [p.to_json() for p in front])
        if png:
            from grc.report import figures

            figures.pareto_figure(s, front, png)
        return
    p = plans.plan_scenario(s, weight)
    stats = p.stats
    click.echo(f"{s.name}: {len(p.states)} states, length {p.length:.2f} cells, "
               f"planned cost {p.cost:.1f} mm^2, value {p.value:.2f} (w = {p.w:g})")
    for span in p.passages:
        c = p.planned_cost[span["first"] : span["last"] + 1].sum()
        click.echo(f"  {span['name']}: states {span['first']}-{span['last']}, planned cost {c:.1f} mm^2")
    click.echo(f"  cost volume {stats['cost_volume_s'] * 1e3:.1f} ms, search {stats['search_s'] * 1e3:.1f} ms, "
               f"{stats['expanded']} states expanded")
    if out:
        write_json(out, p.to_json())
    if png:
        from grc.report import figures

        figures.plan_figure(s, p, png)


# ---------------------------------------------------------------- logs


@main.group()
def logs() -> None:
    """Inspect or repair MCAP run logs."""


@logs.command("show")
@click.argument("run_file", metavar="RUN.mcap", type=click.Path(exists=True, dir_okay=False))
def logs_show(run_file: str) -> None:
    """Print a summary of one run log."""
    from grc import logs as grc_logs

    click.echo(grc_logs.describe(run_file))


@logs.command("recover")
@click.argument("run_file", metavar="RUN.mcap", type=click.Path(exists=True, dir_okay=False))
@click.option("--out", type=click.Path(dir_okay=False),
              help="Where to write (default: run-NNN.mcap for a .part holding its summary, else "
                   "recovered-<name>.mcap beside it).")
@click.option("--force", is_flag=True, help="Replace --out (or the default target) if it exists.")
def logs_recover(run_file: str, out: str | None, force: bool) -> None:
    """Rebuild a truncated or damaged log as a new file (e.g. a .part left by a killed run).

    The input is never modified; nothing is written if the result would lose messages."""
    from grc import logs as grc_logs

    click.echo(f"recovered -> {grc_logs.recover(run_file, out, force=force)}")


# ---------------------------------------------------------------- serve-sim


@main.command("serve-sim")
@click.argument("scenario_file", metavar="SCENARIO")
@click.option("--host", default="127.0.0.1", show_default=True, help="Address to bind (loopback by default).")
@click.option("--port", type=click.IntRange(0, 65535), default=9090, show_default=True)
def serve_sim(scenario_file: str, host: str, port: int) -> None:
    """Serve a simulated PR2 (rosbridge v2 protocol) backed by the sim backend of SCENARIO."""
    from grc.backends.pr2 import simulator as simpr2

    s = load_scenario(scenario_file)
    click.echo(f"simulated PR2 for {s.name} on ws://{host}:{port} (Ctrl-C to stop)", err=True)
    try:
        simpr2.serve(s, host=host, port=port)
    except KeyboardInterrupt:
        click.echo("stopped", err=True)


from grc.cli.report_cmds import check, report  # noqa: E402  (thin click commands; heavy imports inside)
from grc.cli.run_cmds import run, sweep  # noqa: E402

main.add_command(run)
main.add_command(sweep)
main.add_command(report)
main.add_command(check)


def _name_the_command(command: click.Command) -> None:
    """Attach the command's context to the usage errors its option parser raises without
    one ('Option --out requires an argument'), so ``_one_line`` can name the command."""
    parse = command.parse_args

    def parse_args(ctx: click.Context, args: list[str]) -> list[str]:
        try:
            return parse(ctx, args)
        except click.UsageError as err:
            if err.ctx is None:
                err.ctx = ctx
            raise

    command.parse_args = parse_args  # type: ignore[method-assign]
    for sub in getattr(command, "commands", {}).values():
        _name_the_command(sub)


_name_the_command(main)

if __name__ == "__main__":  # pragma: no cover
    main()
