"""The ``grc`` command: click commands only — parse, call grc, print.

Exit status: 0 success; 1 a failure (an execution failed, a regression found); 2 bad
usage or bad input, and then nothing is written. Errors are one line, no traceback
(``grc --debug ...`` shows one). Heavy modules are imported inside the commands that
need them, so ``grc --help`` answers fast.
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from pathlib import Path

import click

from grc.core.errors import GrcError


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
    """The scenario named or at ``path`` (``paper`` finds a shipped one), validated."""
    from grc import backends, scenario

    return backends.load_scenario(scenario.resolve_path(path))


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
def scenarios_show(file: str) -> None:
    """Print the resolved scenario (every default filled in) as YAML."""
    import yaml

    s = load_scenario(file)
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


@main.command()
@click.argument("scenario_file", metavar="SCENARIO")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), help="Write the plan as JSON.")
@click.option("--png", type=click.Path(dir_okay=False, path_type=Path), help="Draw the path over the model.")
@click.option("--pareto", metavar="START:STOP:COUNT", help="Sweep the Pareto weight w, e.g. 0:1:21.")
@click.option("-w", "weight", type=click.FloatRange(0, 1), help="Pareto weight (default: the scenario's).")
def plan(scenario_file: str, out: Path | None, png: Path | None, pareto: str | None, weight: float | None) -> None:
    """Plan SCENARIO on its model with lattice A* and print a summary."""
    from grc import plan as plans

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


# ---------------------------------------------------------------- run


DEFAULT_SCENARIO = "paper"


class ProgressLines:
    """Without a terminal: a line about every 10% of the executions (for CI logs)."""

    def __init__(self, total: int):
        self.total, self.done, self.next = total, 0, 0.1
        self.t0 = time.monotonic()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        pass

    def update(self, n: int) -> None:
        self.done += n
        if self.done >= self.total * self.next - 1e-9 or self.done == self.total:
            while self.next <= self.done / self.total + 1e-9:
                self.next += 0.1
            click.echo(f"progress: {self.done}/{self.total} executions ({100 * self.done // self.total}%), "
                       f"{time.monotonic() - self.t0:.0f} s", err=True)


def progress_printer(total: int, quiet: bool):
    """A progress bar with ETA on a terminal, a line every ~10% otherwise; none with --quiet."""
    if quiet or total == 0:
        return None
    if not sys.stderr.isatty():
        return ProgressLines(total)
    return click.progressbar(length=total, label="executions", show_eta=True, show_pos=True, file=sys.stderr)


def _explicit(name: str, value):
    """``value`` if the option ``name`` was given on the command line, else None."""
    from click.core import ParameterSource

    source = click.get_current_context().get_parameter_source(name)
    return value if source == ParameterSource.COMMANDLINE else None


def print_table(rows: list[dict]) -> None:
    if not rows:
        return
    click.echo(f"{'controller':<24} {'runs':>4} {'aborted':>7} {'mean mm2':>10} {'min':>10} {'max':>10} {'vs open loop':>12}")
    for r in rows:
        ratio = "" if r["ratio"] != r["ratio"] else f"{r['ratio']:.2f}"
        click.echo(f"{r['controller']:<24} {r['runs']:>4} {r['aborted']:>7} {r['mean']:>10.0f} {r['min']:>10.0f} "
                   f"{r['max']:>10.0f} {ratio:>12}")


@main.command()
@click.argument("scenario_file", metavar="[SCENARIO]", required=False, default=DEFAULT_SCENARIO)
@click.option("--controller", "controller_names", multiple=True, metavar="NAME",
              help="Run only these controllers of the scenario (repeatable).")
@click.option("--runs", type=click.IntRange(min=1), help="Executions per controller (default: the scenario's).")
@click.option("--seed", type=click.IntRange(min=0), help="Base seed (default: the scenario's).")
@click.option("--backend", type=click.Choice(["sim", "pr2"]), help="Backend (default: the scenario's).")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=Path("logs"), show_default=True,
              help="Log folder; logs go to OUT/<scenario>/<controller>/run-NNN.mcap.")
@click.option("--workers", type=click.IntRange(min=1), help="Parallel executions (default: the machine's cores).")
@click.option("--executor", type=click.Choice(["process", "dask"]), default="process", show_default=True,
              help="Where executions run: local processes, or a Dask cluster.")
@click.option("--scheduler", metavar="ADDRESS", help="Dask scheduler, e.g. tcp://host:8786 (default: a local cluster).")
@click.option("--resume", is_flag=True, help="Require an existing experiment folder and finish it.")
@click.option("--camera-every", type=click.IntRange(min=0), default=10, show_default=True,
              help="Log a camera frame every K states (0: none).")
@click.option("--timeout", type=click.FloatRange(min=0, min_open=True), default=600.0, show_default=True,
              help="Abort an execution after this many wall seconds.")
@click.option("--quiet", "-q", is_flag=True, help="No progress bar.")
def run(scenario_file, controller_names, runs, seed, backend, out, workers, executor, scheduler, resume,
        camera_every, timeout, quiet) -> None:
    """Plan SCENARIO once, then execute it with each controller, logging every execution.

    With no SCENARIO, runs the paper's experiment (scenarios/paper.yaml) into logs/paper/.
    A rerun of the same experiment resumes: complete logs are kept, missing ones are run.
    """
    from grc.run import experiment
    from grc.run.folder import Started

    s = load_scenario(scenario_file)
    exp_dir = experiment.experiment_dir(out, s)
    started = None
    if resume:
        if not exp_dir.is_dir():
            raise click.BadParameter(f"nothing to resume in {exp_dir}", param_hint="--resume")
        started = Started.load(exp_dir)
        if started is not None:  # resume exactly what was started; refuse contradicting options
            given = {"--runs": (runs, started.runs), "--seed": (seed, started.seed),
                     "--backend": (backend, started.backend),
                     "--controller": (tuple(controller_names) or None, started.controllers),
                     "--camera-every": (_explicit("camera_every", camera_every), started.camera_every),
                     "--timeout": (_explicit("timeout", timeout), started.timeout)}
            clash = [f"{k} {v!r} (started with {w!r})" for k, (v, w) in given.items()
                     if v is not None and v != w and not (k == "--controller" and tuple(v) == tuple(w))]
            if clash:
                raise click.BadParameter(f"{exp_dir} was started with other options: {'; '.join(clash)}; "
                                         "drop them to resume it", param_hint="--resume")
            runs, seed, backend = started.runs, started.seed, started.backend
            controller_names, camera_every, timeout = started.controllers, started.camera_every, started.timeout
    controllers = s.controllers
    if controller_names:
        known = {c.name: c for c in s.controllers}
        unknown = [n for n in controller_names if n not in known]
        if unknown:
            raise click.BadParameter(f"{', '.join(unknown)} not in {s.source} (known: {', '.join(known)})",
                                     param_hint="--controller")
        controllers = tuple(known[n] for n in dict.fromkeys(controller_names))
    exp_dir, tasks = experiment.prepare(s, out, controllers, runs, seed)
    base_seed = s.seed if seed is None else seed
    backend_options = started.backend_options if started is not None else {}
    options = experiment.Options(backend=backend or s.backend.name, camera_every=camera_every, timeout=timeout,
                                 backend_options=backend_options)
    todo = experiment.pending(tasks)
    click.echo(f"{s.name}: {len(tasks)} executions ({len(controllers)} controllers x {len(tasks) // len(controllers)}), "
               f"{len(tasks) - len(todo)} already complete, backend {options.backend} -> {exp_dir}", err=True)
    failures: list[str] = []
    from grc.run import stop

    with contextlib.ExitStack() as stack:
        stack.enter_context(stop.on_sigint())
        pool = experiment.make_executor(executor, workers or experiment.default_workers(), scheduler) if todo else None
        if pool is not None:
            stack.callback(pool.shutdown, wait=False, cancel_futures=True)
        bar = progress_printer(len(todo), quiet)
        if bar is not None:
            stack.enter_context(bar)

        def on_done(task, summary):
            if summary.get("status") != "complete":
                failures.append(f"{task.path}: {summary.get('reason')}")
            if bar is not None:
                bar.update(1)

        try:
            outcome = experiment.run_experiment(s, exp_dir, tasks, options, base_seed=base_seed, executor=pool,
                                                on_done=on_done)
        except KeyboardInterrupt:
            click.echo(f"\ninterrupted: complete logs are kept in {exp_dir}; resume with: "
                       f"grc run {scenario_file} --out {out} --resume", err=True)
            sys.exit(130)
    print_table(outcome.table)
    click.echo(f"{outcome.completed + outcome.aborted} executed, {outcome.skipped} kept, "
               f"{outcome.aborted} aborted in {outcome.wall_s:.1f} s -> {exp_dir}", err=True)
    if outcome.kept_aborted:
        click.echo(f"re-ran {len(outcome.kept_aborted)} aborted execution(s); the earlier attempts are kept "
                   f"beside them, e.g. {outcome.kept_aborted[0]}", err=True)
    for f in failures:
        click.echo(f"aborted: {f}", err=True)
    if outcome.aborted:
        sys.exit(1)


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
@click.option("--out", type=click.Path(dir_okay=False), help="Where to write (default: beside it, .recovered.mcap).")
def logs_recover(run_file: str, out: str | None) -> None:
    """Rebuild the index of a truncated log (e.g. a .part left by a killed run)."""
    from grc import logs as grc_logs

    click.echo(f"recovered -> {grc_logs.recover(run_file, out)}")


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

main.add_command(report)
main.add_command(check)

if __name__ == "__main__":  # pragma: no cover
    main()
