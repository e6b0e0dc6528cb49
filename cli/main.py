"""The ``grc`` command: click commands only — parse, call grc, print.

Exit status: 0 success; 1 a failure (an execution failed, a regression found); 2 bad
usage or bad input, and then nothing is written. Errors are one line, no traceback
(``grc --debug ...`` shows one). Heavy modules are imported inside the commands that
need them, so ``grc --help`` answers fast.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from grc.errors import GrcError


class GrcGroup(click.Group):
    """Maps grc's own errors to one clear line and their exit status."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except GrcError as e:
            if ctx.obj and ctx.obj.get("debug"):
                raise
            click.echo(f"grc: error: {e}", err=True)
            ctx.exit(e.exit_code)


@click.group(cls=GrcGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--debug", is_flag=True, help="Show tracebacks for errors.")
@click.version_option(package_name="grc")
@click.pass_context
def main(ctx: click.Context, debug: bool) -> None:
    """grc: execute cost-space paths in deformable environments with the Gradient
    Rejection Controller, log every execution, and report the paper's figures."""
    ctx.obj = {"debug": debug}


def load_scenario(path: str):
    from grc import scenario

    return scenario.load(scenario.resolve_path(path))


def write_json(path: Path, data) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(json.dumps(data, indent=1))
    tmp.replace(path)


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
            s = scenario.load(path)
            click.echo(f"{path.stem:<16} {path}  {s.resolved.get('description', '').strip()[:70]}")
        except GrcError as e:
            click.echo(f"{path.stem:<16} {path}  INVALID: {e}")


@scenarios.command("show")
@click.argument("file")
def scenarios_show(file: str) -> None:
    """Print the resolved scenario (every default filled in) as YAML."""
    import yaml

    s = load_scenario(file)
    click.echo(yaml.safe_dump(s.resolved, sort_keys=False, default_flow_style=None, width=100), nl=False)


@scenarios.command("validate")
@click.argument("files", nargs=-1, required=True)
def scenarios_validate(files: tuple[str, ...]) -> None:
    """Validate scenario files; exit 2 if any is invalid."""
    from grc import scenario

    bad = 0
    for f in files:
        try:
            s = scenario.load(f)
            click.echo(f"ok      {f}  ({s.name}: {len(s.model.blocks)} blocks, {len(s.controllers)} controllers)")
        except GrcError as e:
            bad += 1
            click.echo(f"invalid {e}", err=True)
    if bad:
        sys.exit(2)


@scenarios.command("schema")
def scenarios_schema() -> None:
    """Print the JSON Schema of scenario files (for editor autocompletion)."""
    from grc import scenario

    click.echo(json.dumps(scenario.json_schema(), indent=1))


# ---------------------------------------------------------------- plan


@main.command()
@click.argument("scenario_file", metavar="SCENARIO")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), help="Write the plan as JSON.")
@click.option("--png", type=click.Path(dir_okay=False, path_type=Path), help="Draw the path over the model.")
@click.option("--pareto", metavar="START:STOP:COUNT", help="Sweep the Pareto weight w, e.g. 0:1:21.")
@click.option("-w", "weight", type=click.FloatRange(0, 1), help="Pareto weight (default: the scenario's).")
def plan(scenario_file: str, out: Path | None, png: Path | None, pareto: str | None, weight: float | None) -> None:
    """Plan SCENARIO on its model with lattice A* and print a summary."""
    from grc import plans

    ws = None
    if pareto is not None:
        try:
            ws = plans.parse_sweep(pareto)
        except ValueError as e:
            raise click.BadParameter(str(e), param_hint="--pareto") from None
    s = load_scenario(scenario_file)
    if ws is not None:
        front = plans.pareto_front(s, ws)
        click.echo(f"{'w':>6} {'length':>9} {'cost mm2':>11} {'states':>7}")
        for p in front:
            click.echo(f"{p.w:6.3f} {p.length:9.2f} {p.cost:11.1f} {len(p.states):7d}")
        if out:
            write_json(out, [p.to_json() for p in front])
        if png:
            from grc import figures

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
        from grc import figures

        figures.plan_figure(s, p, png)


if __name__ == "__main__":  # pragma: no cover
    main()
