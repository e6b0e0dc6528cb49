"""Experiments: plan once, then execute every (controller, repetition) pair and log it.

The fan-out is written against ``concurrent.futures.Executor``: inline for one worker,
a process pool for several, or a Dask cluster (``distributed``, optional) beyond one
machine. Every execution is a pure function of (scenario, plan, controller, seed), and
seeds come from ``numpy.random.SeedSequence`` over (base seed, repetition) -- the same
for every controller (common random numbers) -- so the logs are the same whatever runs
them, and the controllers' run r can be compared pair by pair.

Layout of an experiment folder ``<out>/<scenario>/``::

    scenario.yaml     the resolved scenario (every default filled in)
    plan.json         the plan, reused while the scenario's hash is unchanged
    options.json      what it was started with (runs, controllers, seed...): --resume reuses it
    provenance.json   grc version, git commit, packages, host, seeds, status
    grc.lock          while a grc process writes it (``PID host start-time``)
    <controller>/run-NNN.mcap   one log per execution
    <controller>/aborted-run-NNN-K.mcap   earlier aborted attempts, kept for the record

A rerun of the same experiment resumes: complete logs are kept as they are, only the
missing and aborted executions run (``.part`` files of killed runs are started afresh).
The folder's mechanics (lock, atomic writes, options) are in ``grc.run.folder``, the
executors in ``grc.run.workers``.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Executor, Future, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from grc import __version__
from grc.run import stop, workers
from grc.run.folder import Lock, Started, discard_partial, keep_aborted, log_status, make_dirs, write_atomic
from grc.run.workers import close as close_executor, make_executor  # noqa: F401  (the CLI's entry points)
from grc.core.control import ControllerSpec
from grc.core.errors import UsageError
from grc.plan import Plan, plan_scenario
from grc.scenario import Scenario


@dataclass(frozen=True)
class Task:
    """One execution: ``controller`` at repetition ``run`` with ``seed``, logged to ``path``."""

    controller: ControllerSpec
    run: int
    seed: int
    path: Path


@dataclass(frozen=True)
class Options:
    """How executions run. ``camera_every``: log a camera frame every K steps (0: never);
    ``timeout``: wall seconds after which an execution is aborted (None: no limit)."""

    backend: str = "sim"
    camera_every: int = 10
    timeout: float | None = 600.0
    backend_options: dict[str, Any] = field(default_factory=dict)


def run_seed(base_seed: int, run: int) -> int:
    """The seed of repetition ``run``, from the base seed and the repetition only.

    Common random numbers: every controller's run ``r`` sees the same seed (the same
    sensor noise, the same physics), so controllers compare pair by pair.

    >>> run_seed(0, 0) == run_seed(0, 0) != run_seed(0, 1)
    True
    """
    return int(np.random.SeedSequence([base_seed, run]).generate_state(1, np.uint32)[0])


def experiment_dir(out: Path, scenario: Scenario) -> Path:
    return Path(out) / scenario.name


def tasks_for(scenario: Scenario, out: Path, controllers: tuple[ControllerSpec, ...], runs: int, base_seed: int) -> list[Task]:
    from grc.logs import run_path

    # Run by run, every controller of a run together: an experiment stopped half-way holds
    # whole pairs for the paired statistics, and a worker's calibration cache (run r of
    # every controller calibrates on the same frames) hits within a run.
    return [
        Task(c, r, run_seed(base_seed, r), run_path(out, scenario.name, c.name, r))
        for r in range(runs)
        for c in controllers
    ]


def pending(tasks: list[Task]) -> list[Task]:
    """Tasks whose log is not complete yet: missing, unfinished, or aborted (re-run)."""
    return [t for t in tasks if log_status(t.path) != "complete"]


# ---------------------------------------------------------------- the experiment folder


def check_compatible(exp_dir: Path, scenario: Scenario, base_seed: int) -> None:
    """Refuse to mix logs of another scenario version or base seed into an experiment folder."""
    prov = exp_dir / "provenance.json"
    if not prov.exists():
        return
    try:
        old = json.loads(prov.read_text())
    except (OSError, ValueError, RecursionError):
        return
    if old.get("scenario_sha256") not in (None, scenario.sha256):
        raise UsageError(f"{exp_dir} holds logs of a different version of scenario {scenario.name!r}; "
                         "use another --out, or move that folder away")
    if old.get("seed") not in (None, base_seed):
        raise UsageError(f"{exp_dir} holds logs made with base seed {old['seed']}, not {base_seed}; "
                         "use another --out, or the same --seed")




def cached_plan(exp_dir: Path, scenario: Scenario) -> Plan | None:
    """The experiment's plan from ``plan.json``, if it was made for this scenario's hash."""
    try:
        data = json.loads((exp_dir / "plan.json").read_text())
        if data.get("scenario_sha256") == scenario.sha256:
            return Plan.from_json(data)
    except (OSError, ValueError, KeyError, RecursionError):
        pass
    return None


def git_state() -> dict[str, Any]:
    """Commit and dirty flag of the grc checkout, if it is one."""
    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    if commit.returncode != 0:
        return {"commit": None, "dirty": None}
    return {"commit": commit.stdout.strip(), "dirty": bool(dirty.stdout.strip())}


def package_versions() -> dict[str, str]:
    from importlib import metadata

    names = ["numpy", "pymunk", "opencv-python-headless", "mcap", "pandas", "matplotlib", "numba", "click", "pyyaml"]
    versions = {}
    for n in names:
        try:
            versions[n] = metadata.version(n)
        except metadata.PackageNotFoundError:
            pass
    return versions


def provenance(scenario: Scenario, base_seed: int, options: Options, status: str, counts: dict[str, int]) -> dict[str, Any]:
    return {
        "grc_version": __version__,
        "git": git_state(),
        "packages": package_versions(),
        "python": sys.version.split()[0],
        "host": platform.node(),
        "platform": platform.platform(),
        "scenario": scenario.name,
        "scenario_source": scenario.source,
        "scenario_sha256": scenario.sha256,
        "seed": base_seed,
        "backend": options.backend,
        "status": status,
        "runs": counts,
        "updated": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


# ---------------------------------------------------------------- executing


@dataclass(frozen=True)
class Job:
    """One task of one experiment (a sweep runs the jobs of many experiments together)."""

    scenario: Scenario
    plan: Plan
    task: Task


def _finish(executor: Executor | None, result: Any, task: Task) -> dict[str, Any]:
    """The summary of a finished execution; a worker that returned its log's bytes (Dask)
    has them written here, under ``--out``."""
    if isinstance(result, tuple):
        summary, data = result
        write_atomic(task.path, data)
        return summary
    return result


def run_jobs(jobs: list[Job], options: Options, executor: Executor | None,
             on_done: Callable[[Job, dict[str, Any]], None]) -> None:
    """Execute ``jobs`` inline or on ``executor``, calling ``on_done`` as each finishes.

    A stop request (``grc.run.stop``) cancels what has not started; running executions stop
    at their next state, and ``KeyboardInterrupt`` is raised here.
    """
    if executor is None:
        for j in jobs:
            stop.check()
            on_done(j, workers.execute_task(j.scenario, j.plan, j.task, options))
        return
    fn = workers.execute_returning_log if getattr(executor, "returns_logs", False) else workers.execute_task
    futures: dict[Future, Job] = {}
    for j in jobs:  # a pool starts its workers in submit: a Ctrl-C must not kill them half-started; held per
        with stop.held():  # submit, so in a sweep of many jobs a Ctrl-C does not wait for all to be pickled
            futures[executor.submit(fn, j.scenario, j.plan, j.task, options)] = j
    waiting = set(futures)
    try:
        while waiting:
            done, waiting = wait(waiting, timeout=0.2, return_when=FIRST_COMPLETED)
            for f in done:
                job = futures[f]
                on_done(job, _finish(executor, f.result(), job.task))
            stop.check()
    except BaseException:
        for f in futures:
            f.cancel()
        # Executions already handed to workers stop at their next state; wait for them so
        # that the caller's clean-up sees every file they leave.
        wait([f for f in futures if not f.cancelled()], timeout=60)
        raise


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


@dataclass
class Outcome:
    """What a ``run_experiment`` did: counts (the cost table is ``grc.report.summary_table``'s)."""

    exp_dir: Path
    total: int
    skipped: int
    completed: int = 0
    aborted: int = 0
    wall_s: float = 0.0
    kept_aborted: list[Path] = field(default_factory=list)


def prepare(scenario: Scenario, out: Path, controllers: tuple[ControllerSpec, ...] | None = None,
            runs: int | None = None, base_seed: int | None = None) -> tuple[Path, list[Task]]:
    """Check the experiment folder and list its tasks; writes nothing."""
    exp_dir = experiment_dir(out, scenario)
    base_seed = scenario.seed if base_seed is None else base_seed
    check_compatible(exp_dir, scenario, base_seed)
    controllers = controllers if controllers is not None else scenario.controllers
    runs = scenario.runs if runs is None else runs
    from grc.scenario.limits import MAX_EXECUTIONS, MAX_RUNS

    if runs > MAX_RUNS or runs * len(controllers) > MAX_EXECUTIONS:
        raise UsageError(f"--runs {runs} x {len(controllers)} controllers is more than the limits "
                         f"({MAX_RUNS} runs, {MAX_EXECUTIONS} executions; grc.scenario.limits)")
    return exp_dir, tasks_for(scenario, out, controllers, runs, base_seed)


@dataclass
class Experiment:
    """An open experiment folder (locked, headers written), while its tasks execute."""

    scenario: Scenario
    exp_dir: Path
    tasks: list[Task]
    options: Options
    base_seed: int
    plan: Plan
    lock: Lock
    outcome: Outcome
    t0: float = field(default_factory=time.perf_counter)

    def jobs(self) -> list[Job]:
        return [Job(self.scenario, self.plan, t) for t in pending(self.tasks)]

    def record(self, summary: dict[str, Any]) -> None:
        if summary.get("status") == "complete":
            self.outcome.completed += 1
        else:
            self.outcome.aborted += 1


def started_with(tasks: list[Task], options: Options, base_seed: int) -> Started:
    """The options record of an experiment made of ``tasks``."""
    runs = max((t.run for t in tasks), default=-1) + 1
    return Started(runs=runs, controllers=tuple(dict.fromkeys(t.controller.name for t in tasks)), seed=base_seed,
                   camera_every=options.camera_every, timeout=options.timeout, backend=options.backend,
                   backend_options=dict(options.backend_options))


def open_experiment(scenario: Scenario, exp_dir: Path, tasks: list[Task], options: Options, *, base_seed: int,
                    plan: Plan | None = None) -> Experiment:
    """Plan (or reuse the plan), take the folder's lock and write its headers.

    Planning comes first: a scenario that cannot be planned leaves no folder. Aborted
    logs of earlier attempts are moved aside (``aborted-run-NNN-K.mcap``) to run again.
    """
    import yaml

    plan = plan or cached_plan(exp_dir, scenario) or plan_scenario(scenario)
    make_dirs(exp_dir)
    lock = Lock(exp_dir).acquire()
    try:
        todo = pending(tasks)
        outcome = Outcome(exp_dir, total=len(tasks), skipped=len(tasks) - len(todo))
        write_atomic(exp_dir / "scenario.yaml", yaml.safe_dump(scenario.resolved, sort_keys=False))
        write_atomic(exp_dir / "plan.json", json.dumps({**plan.to_json(), "scenario_sha256": scenario.sha256},
                                                        indent=1))
        started_with(tasks, options, base_seed).save(exp_dir)
        discard_partial(exp_dir)
        for t in todo:
            status = log_status(t.path)
            if status == "aborted":
                outcome.kept_aborted.append(keep_aborted(t.path))
            elif t.path.exists():  # final-named but unreadable: damaged, never overwrite it
                outcome.kept_aborted.append(keep_aborted(t.path, "damaged"))
        counts = {"total": len(tasks), "complete": outcome.skipped}
        write_atomic(exp_dir / "provenance.json",
                     json.dumps(provenance(scenario, base_seed, options, "running", counts), indent=1))
    except BaseException:
        lock.release()
        raise
    return Experiment(scenario, exp_dir, tasks, options, base_seed, plan, lock, outcome)


def close_experiment(exp: Experiment, status: str) -> Outcome:
    """Write the final provenance and release the lock (also after an interruption)."""
    o = exp.outcome
    try:
        discard_partial(exp.exp_dir)
        counts = {"total": len(exp.tasks), "complete": o.skipped + o.completed, "aborted": o.aborted}
        write_atomic(exp.exp_dir / "provenance.json",
                     json.dumps(provenance(exp.scenario, exp.base_seed, exp.options, status, counts), indent=1))
    finally:
        exp.lock.release()
    o.wall_s = time.perf_counter() - exp.t0
    return o


def run_experiments(specs: list[tuple[Scenario, Path, list[Task], int]], options: Options, *,
                    executor: Executor | None = None,
                    on_done: Callable[[Task, dict[str, Any]], None] | None = None) -> list[Outcome]:
    """Run several experiments (a sweep's points) as one pool of executions.

    ``specs``: (scenario, experiment folder, tasks, base seed) per experiment. Every
    scenario is planned before any folder is written; then each folder is locked and
    its headers written, the pending executions of all run together on ``executor``,
    and each folder's provenance is finished (also when interrupted).
    """
    plans = [cached_plan(d, s) or plan_scenario(s) for s, d, _, _ in specs]
    opened: list[Experiment] = []
    interrupted = True
    try:
        for (s, d, tasks, seed), plan in zip(specs, plans):
            opened.append(open_experiment(s, d, tasks, options, base_seed=seed, plan=plan))
        owner = {t.path: exp for exp in opened for t in exp.tasks}

        def done(job: Job, summary: dict[str, Any]) -> None:
            owner[job.task.path].record(summary)
            if on_done is not None:
                on_done(job.task, summary)

        run_jobs([j for exp in opened for j in exp.jobs()], options, executor, done)
        interrupted = False
    finally:
        outcomes = [close_experiment(e, "interrupted" if interrupted else
                                     "complete" if e.outcome.aborted == 0 else "failed") for e in opened]
    return outcomes


def run_experiment(scenario: Scenario, exp_dir: Path, tasks: list[Task], options: Options, *, base_seed: int,
                   executor: Executor | None = None,
                   on_done: Callable[[Task, dict[str, Any]], None] | None = None) -> Outcome:
    """Plan (or reuse the plan), then execute the tasks whose logs are not complete."""
    return run_experiments([(scenario, exp_dir, tasks, base_seed)], options, executor=executor, on_done=on_done)[0]
