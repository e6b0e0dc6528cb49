"""Finding and loading an experiment folder, through the ``grc.logs`` reading API.

An *experiment folder* holds ``<controller>/run-NNN.mcap`` logs of one scenario (e.g.
``logs/paper/``). ``load`` reads it into DataFrames (one row per step, one per run);
``passage_frames`` picks a camera frame per (controller, passage) for figure 2. This
module never opens an MCAP file itself: every byte comes through ``grc.logs``.
"""

from __future__ import annotations

import io
import json
import math
import os
import stat
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from grc.logs import channels as ch
from grc.core.errors import LogError, ReportInputError

if TYPE_CHECKING:
    import pandas as pd

DEFAULT_ROOT = Path("logs")
#: The re-plan channel (``grc.logs.channels.REPLAN`` once the logs stage defines it).
REPLAN = getattr(ch, "REPLAN", "/grc/replan")


# ---------------------------------------------------------------- finding the experiment
def experiment_dirs(root: str | os.PathLike[str] = DEFAULT_ROOT) -> list[Path]:
    """Experiment folders directly under ``root`` (``root/<scenario>/<controller>/run-*.mcap``),
    newest first by the modification time of their newest log.

    Parameters
    ----------
    root : path
        The log folder (``logs`` by default).
    """
    root = Path(root)
    newest: dict[Path, float] = {}
    for f in root.glob("*/*/run-*.mcap"):
        try:
            mtime = f.stat().st_mtime
        except OSError:
            continue
        exp = f.parent.parent
        newest[exp] = max(newest.get(exp, -math.inf), mtime)
    return sorted(newest, key=lambda p: (-newest[p], str(p)))


def find_experiment(logdir: str | os.PathLike[str] | None, root: str | os.PathLike[str] = DEFAULT_ROOT) -> Path:
    """The folder to report: ``logdir`` if given (must be a readable folder), else the
    newest experiment folder under ``root``. Raises ``ReportInputError``.

    Parameters
    ----------
    logdir : path or None
        As given on the command line.
    root : path
        Where to look when ``logdir`` is None.
    """
    if logdir is not None:
        path = Path(logdir)
        if not path.exists():
            raise ReportInputError(f"{path}: no such folder")
        if not path.is_dir():
            raise ReportInputError(f"{path}: not a folder (give an experiment folder, e.g. logs/paper)")
        if not os.access(path, os.R_OK | os.X_OK):
            raise ReportInputError(f"{path}: folder is not readable")
        return path
    found = experiment_dirs(root)
    if not found:
        raise ReportInputError(f"no run logs under {Path(root)}/ (expected {Path(root)}/<scenario>/<controller>/"
                               "run-NNN.mcap); run `grc run` first or give LOGDIR")
    return found[0]


# ---------------------------------------------------------------- loading
@dataclass
class Experiment:
    """One experiment's logs, read.

    ``steps``: one row per step (``grc.logs.read`` columns). ``runs``: one row per run
    (``grc.logs.summaries`` columns). ``plans`` / ``metas``: controller name -> the
    ``/grc/plan`` / ``/grc/meta`` of its first run (None if absent). ``order``:
    controller names, the scenario's order first. ``notes``: what was skipped and why;
    ``warnings``: the notes that make ``grc report`` exit 1 (also in ``notes``).
    ``replans``: the ``/grc/replan`` messages (``read_replans``); ``runs`` has their
    count per run in column ``replans``.
    """

    logdir: Path
    steps: "pd.DataFrame"
    runs: "pd.DataFrame"
    plans: dict[str, dict[str, Any] | None]
    metas: dict[str, dict[str, Any] | None]
    order: list[str]
    notes: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    replans: "pd.DataFrame | None" = None

    @property
    def scenario_name(self) -> str | None:
        names = [s for s in self.runs["scenario"].dropna().unique()] if len(self.runs) else []
        return str(names[0]) if names else None

    @property
    def plan(self) -> dict[str, Any] | None:
        """The plan of the first controller that has one (the experiment plans once)."""
        return next((p for c in self.order if (p := self.plans.get(c))), None)

    @property
    def scenario_data(self) -> dict[str, Any] | None:
        """The resolved scenario from the first meta that carries one."""
        for c in self.order:
            s = (self.metas.get(c) or {}).get("scenario")
            if isinstance(s, Mapping):
                return dict(s)
        return None

    def files(self, controller: str) -> list[str]:
        """Log files of one controller, by run index."""
        runs = self.runs[self.runs["controller"] == controller].sort_values("run")
        return [str(f) for f in runs["file"]]


def load(logdir: str | os.PathLike[str], *, strict: bool = False) -> Experiment:
    """Read every complete run log (``run-*.mcap``) under ``logdir``.

    Hostile folders: a log that does not read (damaged, not a regular file, no
    controller name) is skipped with a *warning*; so is a run whose summary disagrees
    with its steps (``metrics.verify_totals``: it stays in the tables, flagged);
    controllers with unequal run counts or different run indices are flagged with a
    warning (the paired statistics use the common run indices). Two versions of the
    scenario (different ``scenario_sha256``) are refused: their costs are not
    comparable, and one report has one plan and one set of passages.

    Parameters
    ----------
    logdir : path
        An experiment folder (or any folder holding the logs of one scenario).
    strict : bool
        Raise ``LogError`` on a damaged log instead of skipping it with a warning.

    Raises
    ------
    ReportInputError
        No logs, an unreadable folder, logs of more than one scenario or of more than
        one version of it.
    """
    from grc import logs

    logdir = find_experiment(logdir)
    try:
        found = sorted(logdir.rglob(logs.RUN_GLOB))
    except OSError as err:
        raise ReportInputError(f"{logdir}: cannot list folder: {err.strerror or err}") from None
    if not found:
        raise ReportInputError(f"{logdir}: no run logs (<controller>/run-NNN.mcap) found; run `grc run` first")
    notes: list[str] = []
    warnings: list[str] = []
    files = [f for f in found if _regular(f)]
    for f in sorted(set(found) - set(files)):
        warnings.append(f"skipped {f}: not a regular file")
    if strict and warnings:
        raise LogError(warnings[0])
    partial = sorted(logdir.rglob(logs.RUN_GLOB + logs.PART_SUFFIX))
    if partial:
        notes.append(f"{len(partial)} unfinished log(s) (run-*.mcap.part, e.g. {partial[0]}) not reported; "
                     "finish them with `grc run --resume` or rebuild with `grc logs recover`")
    try:  # the fast path: one pass over the folder for steps, one for summaries
        if len(files) != len(found):
            raise LogError("a log is not a regular file")  # read the regular ones one by one
        steps, runs = logs.read(logdir), logs.summaries(logdir)
    except LogError:
        if strict:
            raise
        steps, runs = _read_each(files, warnings)
    unnamed = runs["controller"].isna()
    for f in runs.loc[unnamed, "file"]:
        warnings.append(f"skipped {f}: no controller name in its meta or path")
    if unnamed.any():
        runs = runs[~unnamed].reset_index(drop=True)
        steps = steps[steps["file"].isin(set(runs["file"]))].reset_index(drop=True)
    if not len(runs):
        raise ReportInputError(f"{logdir}: no readable run logs ({len(found)} found, none usable)"
                               + (f": {warnings[0]}" if warnings else ""))
    if not len(steps):
        steps = _empty_steps()
    scenarios = sorted({str(s) for s in runs["scenario"].dropna()})
    if len(scenarios) > 1:
        dirs = sorted({str(Path(f).parent.parent) for f in runs["file"]})
        raise ReportInputError(f"{logdir}: holds logs of {len(scenarios)} scenarios ({', '.join(scenarios)}); "
                               f"report one experiment folder: {', '.join(dirs)}")
    metas_by_file = {str(f): _meta_or_none(f) for f in runs["file"]}
    _refuse_mixed_versions(logdir, metas_by_file)
    plans: dict[str, dict[str, Any] | None] = {}
    metas: dict[str, dict[str, Any] | None] = {}
    for name, first in runs.sort_values("run").groupby("controller", sort=False)["file"].first().items():
        metas[name] = metas_by_file.get(str(first))
        plans[name] = logs.read_plan(first)
    order = controller_order(runs, next((m for m in metas.values() if m), None))
    for name in order:
        if plans.get(name) is None:
            notes.append(f"{name}: no /grc/plan logged: passages taken from the step rows, no planned cost")
    from grc.logs.reader import SUMMARY_MISSING
    from grc.report.metrics import verify_experiment

    for file, problems in verify_experiment(steps, runs).items():
        what = "log without its summary (truncated or damaged)" if problems == [SUMMARY_MISSING] else \
            f"summary disagrees with its steps: {'; '.join(problems)}"
        warnings.append(f"{file}: {what}")
    warnings += run_count_problems(runs, order)
    warnings += missing_executions(logdir, runs)
    replans = read_replans([str(f) for f in runs["file"]])
    runs = runs.assign(replans=runs["file"].astype(str).map(replans["file"].value_counts()).fillna(0).astype(int))
    return Experiment(logdir, steps, runs, plans, metas, order, notes + warnings, warnings, replans)


def _regular(path: Path) -> bool:
    """Whether ``path`` is a regular file (a FIFO or device would block or never end)."""
    try:
        return stat.S_ISREG(path.stat().st_mode)
    except OSError:
        return False


def _meta_or_none(file: Any) -> dict[str, Any] | None:
    from grc import logs

    try:
        return logs.read_meta(file)
    except LogError:
        return None


def _refuse_mixed_versions(logdir: Path, metas: Mapping[str, dict[str, Any] | None]) -> None:
    """``ReportInputError`` if the logs carry more than one ``scenario_sha256``."""
    by_sha: dict[str, list[str]] = {}
    for file, meta in metas.items():
        sha = (meta or {}).get("scenario_sha256")
        if sha:
            by_sha.setdefault(str(sha), []).append(file)
    if len(by_sha) > 1:
        parts = [f"{sha[:12]} ({len(f)} logs, e.g. {Path(f[0]).relative_to(logdir)})" for sha, f in by_sha.items()]
        raise ReportInputError(f"{logdir}: logs of {len(by_sha)} versions of the scenario (scenario_sha256 "
                               f"{'; '.join(parts)}); their costs are not comparable: move one version's logs "
                               "to a folder of its own")


def missing_executions(logdir: Path, runs: "pd.DataFrame") -> list[str]:
    """Warnings for the executions the folder's ``options.json`` (what ``grc run``
    was started with: ``runs`` and ``controllers``) records but no log read here holds:
    a controller's folder deleted, a log deleted or left unfinished (``.part``) by a
    killed run. Without them a report (a sweep's point) silently covered less than
    the experiment, exit 0. None for a folder without a readable record.

    Parameters
    ----------
    logdir : Path
        The experiment folder.
    runs : DataFrame
        Run rows read (``controller``, ``run``).
    """
    started = _started(logdir / "options.json")
    if started is None:
        return []
    expected, controllers = started
    out = []
    for name in controllers:
        have = set(runs.loc[runs["controller"] == name, "run"].dropna().astype(int))
        lost = sorted(set(range(expected)) - have)
        if lost:
            first = logdir / name / f"run-{lost[0]:03d}.mcap"
            out.append(f"{name}: {len(lost)} of {expected} executions started here have no readable log (e.g. "
                       f"{first}): deleted, or not finished (rerun with --resume to finish them)")
    return out


def _started(path: Path) -> tuple[int, list[str]] | None:
    """``(runs, controllers)`` from an experiment folder's ``options.json``, or None if it
    is absent or not what ``grc run`` writes (then nothing is checked against it)."""
    try:
        if not _regular(path) or path.stat().st_size > 1 << 20:
            return None
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError, RecursionError):
        return None
    runs, controllers = (data.get("runs"), data.get("controllers")) if isinstance(data, dict) else (None, None)
    if not (isinstance(runs, int) and not isinstance(runs, bool) and 0 < runs <= 1_000_000
            and isinstance(controllers, list) and all(isinstance(c, str) for c in controllers)):
        return None
    return runs, controllers


def run_count_problems(runs: "pd.DataFrame", order: Sequence[str]) -> list[str]:
    """Warnings when controllers have unequal run counts or different run indices
    (the pairs of the paired statistics are then fewer than the runs).

    Parameters
    ----------
    runs : DataFrame
        Run rows (``controller``, ``run``).
    order : sequence of str
        Controllers, in display order.
    """
    counts = {c: int((runs["controller"] == c).sum()) for c in order}
    if len(set(counts.values())) > 1:
        listed = ", ".join(f"{c} {n}" for c, n in counts.items())
        return [f"unequal run counts per controller ({listed}): statistics compare unequal samples; "
                "paired ones use the common run indices"]
    indices = {c: frozenset(runs.loc[runs["controller"] == c, "run"].dropna().astype(int)) for c in order}
    if len(set(indices.values())) > 1:
        common = frozenset.intersection(*indices.values()) if indices else frozenset()
        return [f"controllers ran different run indices ({len(common)} in common of {max(counts.values())}): "
                "paired statistics use the common ones"]
    return []


def _read_each(files: Sequence[Path], warnings: list[str]) -> tuple["pd.DataFrame", "pd.DataFrame"]:
    """Read logs one by one, skipping (with a note) those that do not read."""
    import pandas as pd

    from grc import logs

    step_frames, run_frames = [], []
    for f in files:
        try:
            steps, run = logs.read(f), logs.summaries(f)
        except LogError as err:
            warnings.append(f"skipped {f}: {err}")
            continue
        if len(steps):
            step_frames.append(steps)
        run_frames.append(run)
    if not run_frames:
        raise ReportInputError(f"no readable run logs ({len(files)} found, all damaged)"
                               + (f": {warnings[0]}" if warnings else ""))
    steps = pd.concat(step_frames, ignore_index=True) if step_frames else _empty_steps()
    return steps, pd.concat(run_frames, ignore_index=True)


def _empty_steps() -> "pd.DataFrame":
    import pandas as pd

    from grc.logs import BASE_COLUMNS

    cols = list(BASE_COLUMNS) + ["n", "cost", "cumulative", "planned_cost", "t", "planned_x", "planned_y",
                                 "planned_theta", "target_x", "target_y", "target_theta", "reached_x",
                                 "reached_y", "reached_theta"]
    return pd.DataFrame({c: pd.Series(dtype=object if c in BASE_COLUMNS else float) for c in cols})


def controller_order(runs: "pd.DataFrame", meta: Mapping[str, Any] | None = None) -> list[str]:
    """Controller names: those of the scenario's ``experiment.controllers`` first, in its
    order, then any others by name.

    Parameters
    ----------
    runs : DataFrame
        One row per run, with a ``controller`` column.
    meta : mapping, optional
        A ``/grc/meta`` whose ``scenario`` is the resolved scenario.
    """
    present = [str(c) for c in dict.fromkeys(runs["controller"].dropna())]
    listed: list[str] = []
    scenario = (meta or {}).get("scenario")
    if isinstance(scenario, Mapping):
        for c in ((scenario.get("experiment") or {}).get("controllers") or []):
            if isinstance(c, Mapping) and c.get("name") in present:
                listed.append(str(c["name"]))
    return listed + sorted(c for c in present if c not in listed)


def _stamp_s(message: Mapping[str, Any]) -> float:
    """A Foxglove ``timestamp`` ({sec, nsec}) in seconds."""
    stamp = message["timestamp"]
    return stamp["sec"] + stamp["nsec"] / 1e9


def frame_states(file: str, frames: Sequence[Mapping[str, Any]], rows: "pd.DataFrame") -> np.ndarray | None:
    """The state ``n`` each camera frame was taken at, or None if it cannot be told.

    The writer logs a state's frame, its poses and its step at the same backend time
    ``t``; the ``/grc/pose/reached`` timestamps (unix time) of the steps give the
    file's clock offset (pose timestamp minus step ``t``), so a frame's timestamp
    maps to the nearest step in backend time.

    Parameters
    ----------
    file : str
        The log (read through ``grc.logs.read_topic``).
    frames : sequence of mapping
        Its ``/grc/camera`` messages.
    rows : DataFrame
        Its step rows (``n``, ``t``).
    """
    from grc import logs

    if not len(rows) or "t" not in rows or not len(frames):
        return None
    try:
        poses = logs.read_topic(file, ch.POSE_REACHED)
    except LogError:
        return None
    order = rows.sort_values("n")
    t_steps = order["t"].to_numpy(float)
    if len(poses) != len(order) or not np.isfinite(t_steps).all():
        return None  # no one-pose-per-step record to tie the clocks
    offset = float(np.median(np.array([_stamp_s(m) for m in poses]) - t_steps))
    times = np.array([_stamp_s(m) for m in frames]) - offset
    return order["n"].to_numpy(int)[np.abs(t_steps[None, :] - times[:, None]).argmin(axis=1)]


def _decode_image(data: bytes) -> np.ndarray:
    from PIL import Image  # matplotlib's own image dependency

    with Image.open(io.BytesIO(data)) as im:
        return np.asarray(im.convert("RGB"))


def passage_frames(exp: Experiment, passages: Sequence[tuple[str, int, int]], notes: list[str] | None = None,
                   chosen: Mapping[str, str] | None = None) -> dict[tuple[str, str], tuple[np.ndarray, str, int]]:
    """A camera frame per (controller, passage), for figure 2: from the controller's
    representative run (``chosen``, default ``metrics.median_run``), the logged frame
    nearest to the run's worst state in the passage (its largest incremental cost).

    Frames are matched to states by time (``frame_states``).

    Parameters
    ----------
    exp : Experiment
    passages : sequence of (name, first, last)
    notes : list of str, optional
        Where to say which frames could not be decoded.
    chosen : mapping of controller -> log file, optional
        The run to take frames from.

    Returns
    -------
    dict
        ``(controller, passage) -> (RGB image array, caption, state n of the frame)``.
    """
    from grc import logs
    from grc.report.metrics import median_run, worst_state

    out: dict[tuple[str, str], tuple[np.ndarray, str, int]] = {}
    for name in exp.order:
        file = (chosen or {}).get(name) or median_run(exp.runs, name)
        if file is None:
            continue
        try:
            frames = logs.read_topic(file, ch.CAMERA)
        except LogError:
            continue
        rows = exp.steps[exp.steps["file"] == file]
        state = frame_states(file, frames, rows)
        if state is None:
            continue
        run = rows["run"].iloc[0]
        for pname, first, last in passages:
            inside = np.flatnonzero((state >= first) & (state <= last))
            if not len(inside):
                continue
            worst = worst_state(rows, first, last)
            target = worst if worst is not None else (first + last) / 2
            k = inside[np.abs(state[inside] - target).argmin()]
            try:
                image = _decode_image(logs.image_bytes(frames[k]))
            except (OSError, ValueError, KeyError, TypeError) as err:  # a bad frame is skipped, not fatal
                if notes is not None:
                    notes.append(f"{file}: camera frame {k} not decodable ({err}); skipped")
                continue
            caption = f"run {run}, camera at state {state[k]}" + (f" (worst {worst})" if worst != state[k] else "")
            out[(name, pname)] = (image, caption, int(state[k]))
    return out


def read_replans(files: Sequence[str]) -> "pd.DataFrame":
    """Every ``/grc/replan`` message of the logs, one row each (``file`` + its fields:
    ``n``, ``reason``, ``predicted_cost``, ``planned_cost``, ``states``, ``planning_s``).

    Parameters
    ----------
    files : sequence of str
        Log files (a log that does not read contributes nothing).
    """
    import pandas as pd

    from grc import logs

    rows = []
    for file in files:
        try:
            messages = logs.read_topic(file, REPLAN)
        except LogError:
            continue
        rows += [{"file": str(file), **{k: v for k, v in m.items() if k != "file"}} for m in messages]
    cols = ["file", "n", "reason", "predicted_cost", "planned_cost", "planning_s"]
    return pd.DataFrame(rows, columns=list(dict.fromkeys(cols + [k for r in rows for k in r])))
