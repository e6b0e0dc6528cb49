"""``grc run`` and ``grc sweep``: thin click commands over ``grc.run.experiment``.

Both validate everything (scenarios with their ``--set`` overrides, controllers, limits,
plans) before the first write, then run every pending execution on one executor with
one progress bar; Ctrl-C stops between states and prints the command that resumes.
"""

from __future__ import annotations

import contextlib
import math
import shlex
from concurrent.futures.process import BrokenProcessPool
import sys
import time
from pathlib import Path

import click

from grc.cli.main import DEFAULT_SCENARIO, SET_HELP, load_scenario, parse_sets, write_json


class BackendChoice(click.Choice):
    """The registered backends (grc.backends.REGISTRY), looked up only when needed, so
    that ``grc --help`` does not import the scenario stack."""

    def __init__(self) -> None:
        super().__init__([])

    @property
    def choices(self):
        from grc.backends import REGISTRY

        return tuple(REGISTRY)

    @choices.setter
    def choices(self, value) -> None:
        pass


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


def print_table(outcome, controllers: list[str]) -> None:
    """The run table, computed by ``grc.report.summary_table`` (the metrics of ``grc report``)."""
    from grc import logs, report

    runs = logs.summaries(outcome.exp_dir)
    if runs.empty:
        return
    table = report.summary_table(logs.read(outcome.exp_dir), runs, order=controllers)
    click.echo(f"{'controller':<24} {'runs':>4} {'aborted':>7} {'mean mm2':>10} {'min':>10} {'max':>10} {'vs open loop':>12}")
    for r in table.to_dict("records"):
        ratio = "" if r["ratio_open_loop"] != r["ratio_open_loop"] else f"{r['ratio_open_loop']:.2f}"
        click.echo(f"{r['controller']:<24} {r['runs']:>4} {r['aborted']:>7} {r['mean_cost_mm2']:>10.0f} "
                   f"{r['min_cost_mm2']:>10.0f} {r['max_cost_mm2']:>10.0f} {ratio:>12}")


def execution_options(f):
    """The options ``grc run`` and ``grc sweep`` share."""
    for decorator in reversed([
        click.option("--controller", "controller_names", multiple=True, metavar="NAME",
                     help="Run only these controllers of the scenario (repeatable)."),
        click.option("--runs", type=click.IntRange(min=1), help="Executions per controller (default: the scenario's)."),
        click.option("--seed", type=click.IntRange(min=0), help="Base seed (default: the scenario's)."),
        click.option("--backend", type=BackendChoice(), help="Backend (default: the scenario's)."),
        click.option("--workers", type=click.IntRange(min=1), help="Parallel executions (default: the machine's cores)."),
        click.option("--executor", type=click.Choice(["process", "dask"]), default="process", show_default=True,
                     help="Where executions run: local processes, or a Dask cluster."),
        click.option("--scheduler", metavar="ADDRESS",
                     help="Dask scheduler, e.g. tcp://host:8786 (default: a local cluster)."),
        click.option("--resume", is_flag=True, help="Require an existing experiment folder and finish it with the "
                     "options it was started with."),
        click.option("--camera-every", type=click.IntRange(min=0), default=10, show_default=True,
                     help="Log a camera frame every K states (0: none)."),
        click.option("--timeout", type=click.FloatRange(min=0, min_open=True), default=600.0, show_default=True,
                     callback=_finite, help="Abort an execution after this many wall seconds."),
        click.option("--quiet", "-q", is_flag=True, help="No progress bar or progress lines."),
    ]):
        f = decorator(f)
    return f


def _finite(ctx: click.Context, param: click.Parameter, value: float | None) -> float | None:
    """NaN passes ``FloatRange`` (it compares False with the bound) and NaN or inf would be
    written into options.json as ``NaN`` / ``Infinity``, which is not JSON."""
    if value is not None and not math.isfinite(value):
        raise click.BadParameter(f"{value!r} is not a finite number of seconds")
    return value


def _check_executor(opts: dict) -> None:
    """``--scheduler`` names a Dask scheduler: without ``--executor dask`` it would be ignored."""
    if opts.get("scheduler") and opts.get("executor") != "dask":
        raise click.BadParameter(f"a Dask scheduler ({opts['scheduler']}) is used only with --executor dask; "
                                 "add it, or drop --scheduler", param_hint="--scheduler")


def _sweep_started_options(out: Path, given: dict, started: dict) -> dict:
    """With ``sweep --resume``: the options the sweep was started with (``sweep.json``);
    a contradicting explicit option is refused (exit 2)."""
    recorded = {"runs": started["runs"], "seed": started["seed"], "backend": started["backend"],
                "controller_names": tuple(started["controllers"] or ()), "camera_every": started["camera_every"],
                "timeout": started["timeout"]}
    flags = {"runs": "--runs", "seed": "--seed", "backend": "--backend", "controller_names": "--controller",
             "camera_every": "--camera-every", "timeout": "--timeout"}
    clash = []
    for key, flag in flags.items():
        v = _explicit(key, given.get(key)) if key in ("camera_every", "timeout") else given.get(key)
        v = (tuple(v) or None) if key == "controller_names" else v
        w = recorded[key] or None if key == "controller_names" else recorded[key]
        if v is not None and v != w:
            clash.append(f"{flag} {v!r} (started with {'the scenario' + chr(39) + 's' if w is None else repr(w)})")
    if clash:
        raise click.BadParameter(f"{out} was started with other options: {'; '.join(clash)}; drop them to resume it",
                                 param_hint="--resume")
    return {**given, **recorded}


def _started_options(exp_dir: Path, given: dict) -> dict:
    """With ``--resume``: the options ``exp_dir`` was started with; a contradicting explicit
    option is refused (exit 2)."""
    from grc.run.folder import Started

    started = Started.load(exp_dir)
    if started is None:
        return given
    recorded = {"runs": started.runs, "seed": started.seed, "backend": started.backend,
                "controller_names": started.controllers, "camera_every": started.camera_every,
                "timeout": started.timeout, "backend_options": started.backend_options}
    flags = {"runs": "--runs", "seed": "--seed", "backend": "--backend", "controller_names": "--controller",
             "camera_every": "--camera-every", "timeout": "--timeout"}
    clash = []
    for key, flag in flags.items():
        v, w = given.get(key), recorded[key]
        if key in ("camera_every", "timeout"):
            v = _explicit(key, v)
        if key == "controller_names":
            v, w = (tuple(v) if v else None), tuple(w)
        if v is not None and v != w:
            clash.append(f"{flag} {v!r} (started with {w!r})")
    if clash:
        raise click.BadParameter(f"{exp_dir} was started with other options: {'; '.join(clash)}; drop them to "
                                 "resume it", param_hint="--resume")
    return {**given, **recorded}


def _recorded_overrides(exp_dir: Path) -> dict:
    """The ``--set`` overrides an experiment folder's resolved scenario records ({} if none)."""
    from grc.core.errors import GrcError
    from grc.scenario import parse_yaml
    from grc.scenario.limits import read_bounded

    path = exp_dir / "scenario.yaml"
    try:
        data = parse_yaml(read_bounded(path), str(path)) if path.is_file() else None
    except (GrcError, OSError, ValueError):
        return {}
    recorded = data.get("overrides") if isinstance(data, dict) else None
    return dict(recorded) if isinstance(recorded, dict) else {}


def _select(s, names) -> tuple:
    """The scenario's controllers named ``names`` (all when empty)."""
    if not names:
        return s.controllers
    known = {c.name: c for c in s.controllers}
    unknown = [n for n in names if n not in known]
    if unknown:
        raise click.BadParameter(f"{', '.join(unknown)} not in {s.source} (known: {', '.join(known)})",
                                 param_hint="--controller")
    return tuple(known[n] for n in dict.fromkeys(names))


def _execute(specs, options, opts: dict, resume_hint: str):
    """Run the experiments ``specs`` (scenario, folder, tasks, seed) with one executor and
    one progress bar; returns their outcomes and the failures."""
    from grc.run import experiment, stop

    todo = sum(len(experiment.pending(tasks)) for _, _, tasks, _ in specs)
    failures: list[str] = []
    with contextlib.ExitStack() as stack:
        stack.enter_context(stop.on_sigint())
        pool = (experiment.make_executor(opts["executor"], opts["workers"] or experiment.default_workers(),
                                         opts["scheduler"]) if todo else None)
        if pool is not None:
            stack.callback(experiment.close_executor, pool)  # no worker left behind, even from a broken pool
        bar = progress_printer(todo, opts["quiet"])
        if bar is not None:
            stack.enter_context(bar)

        def on_done(task, summary):
            if summary.get("status") != "complete":
                failures.append(f"{task.path}: {summary.get('reason')}")
            if bar is not None:
                bar.update(1)

        try:
            outcomes = experiment.run_experiments(specs, options, executor=pool, on_done=on_done)
        except KeyboardInterrupt:
            click.echo(f"\ninterrupted: complete logs are kept; resume with: {resume_hint}", err=True)
            sys.exit(130)
        except BrokenProcessPool:
            click.echo(f"\na worker process died (killed, or out of memory): complete logs are kept; "
                       f"resume with: {resume_hint}", err=True)
            sys.exit(1)
    return outcomes, failures


def _report_outcomes(outcomes, failures) -> None:
    done = sum(o.completed + o.aborted for o in outcomes)
    kept = sum(o.skipped for o in outcomes)
    aborted = sum(o.aborted for o in outcomes)
    wall = max((o.wall_s for o in outcomes), default=0.0)
    where = outcomes[0].exp_dir if len(outcomes) == 1 else f"{len(outcomes)} experiments"
    click.echo(f"{done} executed, {kept} kept, {aborted} aborted in {wall:.1f} s -> {where}", err=True)
    rerun = [p for o in outcomes for p in o.kept_aborted]
    if rerun:
        click.echo(f"re-ran {len(rerun)} aborted or damaged execution(s); the earlier logs are kept beside them, "
                   f"e.g. {rerun[0]}", err=True)
    for f in failures:
        click.echo(f"aborted: {f}", err=True)
    if aborted:
        sys.exit(1)


def _hint(command: str, scenario_file: str, out: Path, sets: dict) -> str:
    parts = ["grc", command, scenario_file, "--out", str(out), "--resume"]
    for k, v in sets.items():
        parts += ["--set", f"{k}={v}"]
    return shlex.join(parts)


@click.command()
@click.argument("scenario_file", metavar="[SCENARIO]", required=False, default=DEFAULT_SCENARIO)
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=Path("logs"), show_default=True,
              help="Log folder; logs go to OUT/<scenario>/<controller>/run-NNN.mcap.")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", callback=parse_sets, help=SET_HELP)
@execution_options
def run(scenario_file, out, sets, resume, **opts) -> None:
    """Plan SCENARIO once, then execute it with each controller, logging every execution.

    With no SCENARIO, runs the paper's experiment (scenarios/paper.yaml) into logs/paper/.
    A rerun of the same experiment resumes: complete logs are kept, missing and aborted
    ones are run (an aborted attempt is kept as aborted-run-NNN-K.mcap).
    """
    from grc import backends
    from grc.run import experiment

    _check_executor(opts)
    s = load_scenario(scenario_file, sets)
    exp_dir = experiment.experiment_dir(out, s)
    if resume and not sets and (recorded := _recorded_overrides(exp_dir)):
        sets = recorded  # the experiment was started with --set: resume it with the same
        s = load_scenario(scenario_file, sets)
    if resume:
        if not exp_dir.is_dir():
            raise click.BadParameter(f"nothing to resume in {exp_dir}", param_hint="--resume")
        opts = _started_options(exp_dir, opts)
    controllers = _select(s, opts["controller_names"])
    backends.check_backend_fits(s, opts["backend"] or s.backend.name)  # before anything is written
    exp_dir, tasks = experiment.prepare(s, out, controllers, opts["runs"], opts["seed"])
    base_seed = s.seed if opts["seed"] is None else opts["seed"]
    options = experiment.Options(backend=opts["backend"] or s.backend.name, camera_every=opts["camera_every"],
                                 timeout=opts["timeout"], backend_options=opts.get("backend_options") or {})
    todo = experiment.pending(tasks)
    click.echo(f"{s.name}: {len(tasks)} executions ({len(controllers)} controllers x {len(tasks) // len(controllers)}), "
               f"{len(tasks) - len(todo)} already complete, backend {options.backend} -> {exp_dir}", err=True)
    outcomes, failures = _execute([(s, exp_dir, tasks, base_seed)], options, opts,
                                  _hint("run", scenario_file, out, sets))
    print_table(outcomes[0], [c.name for c in controllers])
    _report_outcomes(outcomes, failures)


@click.command()
@click.argument("scenario_file", metavar="SCENARIO")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=Path("sweeps"), show_default=True,
              help="Sweep folder: OUT/sweep.json and one experiment folder per point, OUT/<point>/<scenario>/.")
@click.option("--set", "sets", multiple=True, metavar="KEY=V1,V2,...",
              help="A sweep axis: a dotted key path and its values, comma-separated YAML (repeatable; "
                   "the grid is the cartesian product), e.g. perception.influence=0.001,0.002,0.005.")
@execution_options
def sweep(scenario_file, out, sets, resume, **opts) -> None:
    """Run SCENARIO at every point of a grid: --set KEY=V1,V2,... (repeatable) sweeps the
    cartesian product. Each point is what `grc run --set KEY=V --out OUT/<point>` makes;
    OUT/sweep.json lists the points for `grc report OUT`. Rerun (or --resume) to finish."""
    from grc import backends
    from grc.core.settings import FieldError
    from grc.run import experiment
    from grc.run import sweep as sw

    _check_executor(opts)
    texts = tuple(sets)
    if resume:
        pts, recorded_runs = sw.recorded_grid(out)
        keys = list(pts[0].values) if pts else []
        started = sw.recorded_options(out)
        if started is None:  # a sweep.json of an older grc: its runs are all there is
            opts["runs"] = opts["runs"] or recorded_runs
        else:  # what the sweep started with, for the points it never reached (no folder of their own)
            opts = _sweep_started_options(out, opts, started)
        if texts:  # given with --resume, a grid must be the recorded one: it was ignored, and success reported
            try:
                given = sw.points(sw.parse_grid(texts))
            except FieldError as e:
                raise click.BadParameter(str(e), param_hint="--set") from None
            if not sw.same_points(given, pts):
                raise click.BadParameter(f"the grid is not the one recorded in {out / sw.SWEEP_JSON} "
                                         f"({len(pts)} points of {', '.join(keys) or 'no key'}); drop --set to "
                                         "resume that sweep, or use another --out", param_hint="--set")
    else:
        if not texts:
            raise click.BadParameter("give at least one axis, e.g. --set perception.influence=0.001,0.01",
                                     param_hint="--set")
        try:
            grid = sw.parse_grid(texts)
        except FieldError as e:
            raise click.BadParameter(str(e), param_hint="--set") from None
        pts, keys = sw.points(grid), list(grid)
    if not pts:
        raise click.BadParameter(f"nothing to resume in {out}", param_hint="--resume")
    # Validate every point (scenario, controllers, limits) before anything is written.
    specs, first = [], None
    for p in pts:
        s = load_scenario(scenario_file, p.values)
        point_out = out / p.name
        point_opts = opts
        if resume and (point_out / s.name).is_dir():
            point_opts = _started_options(point_out / s.name, opts)
        first = first or point_opts
        controllers = _select(s, point_opts["controller_names"])
        exp_dir, tasks = experiment.prepare(s, point_out, controllers, point_opts["runs"], point_opts["seed"])
        specs.append((s, exp_dir, tasks, s.seed if point_opts["seed"] is None else point_opts["seed"]))
    total = sum(len(t) for _, _, t, _ in specs)
    from grc.scenario.limits import MAX_EXECUTIONS

    if total > MAX_EXECUTIONS:
        raise click.BadParameter(f"{len(pts)} points make {total} executions, more than {MAX_EXECUTIONS} "
                                 "(grc.scenario.limits.MAX_EXECUTIONS)", param_hint="--set")
    s0 = specs[0][0]
    options = experiment.Options(backend=first["backend"] or s0.backend.name, camera_every=first["camera_every"],
                                 timeout=first["timeout"], backend_options=first.get("backend_options") or {})
    for s, *_ in specs:
        backends.check_backend_fits(s, options.backend)
    runs = opts["runs"] or s0.runs
    record = sw.sweep_record(s0.name, keys, runs, pts, {
        "runs": opts["runs"], "controllers": list(opts["controller_names"]) or None, "seed": opts["seed"],
        "backend": opts["backend"], "camera_every": opts["camera_every"], "timeout": opts["timeout"]},
        [s.name for s, _, _, _ in specs])
    from grc.run.folder import Lock, make_dirs

    make_dirs(out)
    lock = Lock(out).acquire()  # a second sweep into the same folder is refused, naming its PID
    try:
        sw.check_same_sweep(out, record)
        write_json(out / sw.SWEEP_JSON, record)
    except BaseException:
        lock.release()
        raise
    todo = sum(len(experiment.pending(t)) for _, _, t, _ in specs)
    click.echo(f"{s0.name}: {len(pts)} points, {total} executions, {total - todo} already complete, "
               f"backend {options.backend} -> {out}", err=True)
    hint = shlex.join(["grc", "sweep", scenario_file, "--out", str(out), "--resume"])
    try:
        outcomes, failures = _execute(specs, options, opts, hint)
    finally:
        lock.release()
    for p, o, (_, _, tasks, _) in zip(pts, outcomes, specs):
        click.echo(f"\n{p.name}")
        print_table(o, list(dict.fromkeys(t.controller.name for t in tasks)))
    _report_outcomes(outcomes, failures)
