"""Figures and tables of one experiment, from its run logs (``grc report``).

An *experiment folder* holds ``<controller>/run-NNN.mcap`` logs of one scenario (e.g.
``logs/paper/``). ``load`` reads it into DataFrames (``grc.logs``: one row per step,
one per run), the table functions turn those into statistics (pandas and numpy only:
this module never imports matplotlib at import time, and never imports click), the
figure functions draw them (matplotlib, Agg, imported inside them), and
``write_report`` writes everything to one folder.

Definitions (the same text goes into ``index.html``; ``DEFINITIONS``):

- **total cost**: the run summary's ``total_cost`` (sum of incremental costs, mm²).
  Mean, min and max are over the *complete* executions of a controller; aborted ones
  are counted, and plotted up to where they stopped, but left out of cost statistics
  (a run that stopped early has a smaller, incomparable total).
- **ratio to open loop**: mean total cost / the mean total cost of the open-loop
  controller (the first controller whose ``kind`` is ``open_loop``). Blank without one.
- **cost per passage**: per execution, the sum of incremental ``cost`` over the
  passage's states (the plan's ``first``..``last``, inclusive); mean over the executions
  that executed the passage's last state.
- **lateral offset**: signed distance (m in the logs, mm in figures and tables) of a
  pose's position from the planned path, positive to the left of the direction of
  travel: ``lateral_n = (d_n x (p_n - P_n)) / |d_n|`` with ``P_n`` the planned position
  and ``d_n = P_n - P_{n-1}``. The executor's ``lateral`` and ``commanded_lateral``
  step fields (executed and commanded pose; direction of travel by central difference)
  are used when logged; otherwise they are computed from ``reached`` and ``target``.
- **oscillation** (per passage): the total variation of the lateral offset of the
  executed (reached) pose, ``TV = sum |lateral_n - lateral_{n-1}|`` over consecutive
  states ``n-1, n`` both in the passage, in mm; mean over the executions that
  completed the passage. A run that holds a steady offset scores 0; one that swings
  +-a about the path every state scores about 2a per state. ``path oscillation`` is
  the same over the whole path (complete executions).
- **commanded oscillation** (per passage): the same total variation for the commanded
  pose ``Q*_n``: what the controller asked for, without the actuator's error. The
  executed measure has a floor set by actuator noise (open loop's value); this one is
  0 for open loop and isolates the controller's own oscillation.
- **peak penetration**: the run summary's ``peak_penetration``: the deepest point of
  the footprint inside the *undeformed* foam (the reference frame's mask) over the
  execution, shown in mm (logged in metres); else the largest ``truth_peak_penetration_m``
  of its steps; mean and max over all executions of a controller (aborted included).

Colours: one fixed Okabe-Ito (colour-blind-safe) colour per controller in every
figure (``controller_colors``): open loop blue, GRC zero-step bluish green, GRC
one-step reddish purple (the paper's blue, green, magenta), the others orange,
vermillion, sky blue, black, yellow.
"""

from __future__ import annotations

import html
import io
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from grc.backends import scenario_from_data
from grc.logs import channels as ch
from grc.core.errors import GrcError, LogError, ReportInputError

if TYPE_CHECKING:
    import pandas as pd

FORMATS = ("png", "svg", "pdf")
DPI = 130
MM_PER_M = 1e3
DEFAULT_ROOT = Path("logs")

#: Okabe & Ito (2008), colour-blind-safe.
OKABE_ITO = {
    "blue": "#0072B2", "bluish green": "#009E73", "reddish purple": "#CC79A7",
    "orange": "#E69F00", "vermillion": "#D55E00", "sky blue": "#56B4E9",
    "black": "#000000", "yellow": "#F0E442",
}
_ROLE_COLORS = (  # (kind, lookahead) -> colour, for the paper's three controllers
    (("open_loop", None), OKABE_ITO["blue"]),
    (("grc", 0), OKABE_ITO["bluish green"]),
    (("grc", 1), OKABE_ITO["reddish purple"]),
)
_OTHER_COLORS = tuple(OKABE_ITO[k] for k in ("orange", "vermillion", "sky blue", "black", "yellow"))

DEFINITIONS = {
    "total cost": "the run summary's total_cost (sum of incremental costs, mm²); mean/min/max over the "
                  "complete executions (aborted ones are counted and plotted up to where they stopped, "
                  "but left out of cost statistics).",
    "ratio to open loop": "mean total cost divided by the open-loop controller's mean total cost "
                          "(blank when no controller has kind open_loop).",
    "cost per passage": "per execution, the sum of incremental cost over the passage's states (the plan's "
                        "first..last, inclusive); mean over the executions that executed the passage's last state.",
    "lateral offset": "signed distance of a pose's position from the planned path, mm, positive to the left of "
                      "the direction of travel: (d_n × (p_n − P_n)) / |d_n| with P_n the planned position and "
                      "d_n = P_n − P_{n−1}. The logged 'lateral' step field when present.",
    "oscillation": "per passage, the total variation of the lateral offset of the executed pose: "
                   "Σ |lateral_n − lateral_{n−1}| over consecutive states both in the passage, mm; mean over the "
                   "executions that completed the passage. 0 for a steady offset; about 2a per state for a "
                   "swing of ±a every state. 'path oscillation' is the same over the whole path.",
    "commanded oscillation": "the same total variation for the commanded pose Q*_n (what the controller asked "
                             "for, without the actuator's error): 0 for open loop; it isolates the controller's "
                             "own oscillation from the actuator-noise floor of the executed measure.",
    "peak penetration": "the deepest point of the footprint inside the undeformed foam (reference frame), "
                        "from the run summary's peak_penetration (logged in m, shown in mm), else the sim's "
                        "truth_peak_penetration_m; mean and max over all executions.",
}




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
    controller names, the scenario's order first. ``notes``: what was skipped and why.
    """

    logdir: Path
    steps: "pd.DataFrame"
    runs: "pd.DataFrame"
    plans: dict[str, dict[str, Any] | None]
    metas: dict[str, dict[str, Any] | None]
    order: list[str]
    notes: list[str] = field(default_factory=list)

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

    Parameters
    ----------
    logdir : path
        An experiment folder (or any folder holding the logs of one scenario).
    strict : bool
        Raise ``LogError`` on a damaged log instead of skipping it with a note.

    Raises
    ------
    ReportInputError
        No logs, an unreadable folder, or logs of more than one scenario.
    """
    from grc import logs

    logdir = find_experiment(logdir)
    try:
        files = sorted(logdir.rglob(logs.RUN_GLOB))
    except OSError as err:
        raise ReportInputError(f"{logdir}: cannot list folder: {err.strerror or err}") from None
    if not files:
        raise ReportInputError(f"{logdir}: no run logs (<controller>/run-NNN.mcap) found; run `grc run` first")
    notes: list[str] = []
    partial = sorted(logdir.rglob(logs.RUN_GLOB + logs.PART_SUFFIX))
    if partial:
        notes.append(f"{len(partial)} unfinished log(s) (run-*.mcap.part, e.g. {partial[0]}) not reported; "
                     "finish them with `grc run --resume` or rebuild with `grc logs recover`")
    try:  # the fast path: one pass over the folder for steps, one for summaries
        steps, runs = logs.read(logdir), logs.summaries(logdir)
    except LogError:
        if strict:
            raise
        steps, runs = _read_each(files, notes)
    unnamed = runs["controller"].isna()
    for f in runs.loc[unnamed, "file"]:
        notes.append(f"skipped {f}: no controller name in its meta or path")
    if unnamed.any():
        runs = runs[~unnamed].reset_index(drop=True)
        steps = steps[steps["file"].isin(set(runs["file"]))].reset_index(drop=True)
    if not len(runs):
        raise ReportInputError(f"{logdir}: no readable run logs ({len(files)} found, none usable)")
    if not len(steps):
        steps = _empty_steps()
    plans: dict[str, dict[str, Any] | None] = {}
    metas: dict[str, dict[str, Any] | None] = {}
    for name, first in runs.sort_values("run").groupby("controller", sort=False)["file"].first().items():
        metas[name] = logs.read_meta(first)
        plans[name] = logs.read_plan(first)
    scenarios = sorted({str(s) for s in runs["scenario"].dropna()})
    if len(scenarios) > 1:
        dirs = sorted({str(Path(f).parent.parent) for f in runs["file"]})
        raise ReportInputError(f"{logdir}: holds logs of {len(scenarios)} scenarios ({', '.join(scenarios)}); "
                               f"report one experiment folder: {', '.join(dirs)}")
    order = controller_order(runs, next((m for m in metas.values() if m), None))
    for name in order:
        if plans.get(name) is None:
            notes.append(f"{name}: no /grc/plan logged: passages taken from the step rows, no planned cost")
    return Experiment(logdir, steps, runs, plans, metas, order, notes)


def _read_each(files: Sequence[Path], notes: list[str]) -> tuple["pd.DataFrame", "pd.DataFrame"]:
    """Read logs one by one, skipping (with a note) those that do not read."""
    import pandas as pd

    from grc import logs

    step_frames, run_frames = [], []
    for f in files:
        try:
            steps, run = logs.read(f), logs.summaries(f)
        except LogError as err:
            notes.append(f"skipped {f}: {err}")
            continue
        if len(steps):
            step_frames.append(steps)
        run_frames.append(run)
    if not run_frames:
        raise ReportInputError(f"no readable run logs ({len(files)} found, all damaged): {notes[0]}")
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


def controller_colors(controllers: Iterable[tuple[str, str | None, Any]]) -> dict[str, str]:
    """A fixed colour per controller, the same in every figure.

    Parameters
    ----------
    controllers : iterable of (name, kind, lookahead)
        In display order. The first open-loop controller is blue, the first plain GRC
        with zero-step lookahead bluish green, the first with one-step lookahead
        reddish purple; the others take orange, vermillion, sky blue, black, yellow,
        then repeat.

    >>> controller_colors([("ol", "open_loop", None), ("z", "grc", 0), ("d", "grc_damped", 0)])
    {'ol': '#0072B2', 'z': '#009E73', 'd': '#E69F00'}
    """
    colors: dict[str, str] = {}
    taken: set[str] = set()
    rest = []
    controllers = list(controllers)
    for name, kind, lookahead in controllers:
        la = _int_or_none(lookahead)
        color = next((c for (k, l), c in _ROLE_COLORS if k == kind and l == la and c not in taken), None)
        if color is None:
            rest.append(name)
        else:
            colors[name] = color
            taken.add(color)
    for i, name in enumerate(rest):
        colors[name] = _OTHER_COLORS[i % len(_OTHER_COLORS)]
    return {n: colors[n] for n, _, _ in controllers}


def _int_or_none(value: Any) -> int | None:
    """``value`` as an int; None for None, NaN, pandas NA or anything non-integral."""
    try:
        f = float(value)
    except (TypeError, ValueError):
        return None
    return int(f) if math.isfinite(f) and f == int(f) else None


def experiment_colors(exp: Experiment) -> dict[str, str]:
    """``controller_colors`` for an experiment's controllers, in its order.

    Parameters
    ----------
    exp : Experiment
    """
    first = exp.runs.drop_duplicates("controller").set_index("controller")
    return controller_colors([(c, first.at[c, "kind"], first.at[c, "lookahead"]) for c in exp.order])


# ---------------------------------------------------------------- statistics (no matplotlib)
def passage_spans(plans: Mapping[str, Mapping[str, Any] | None] | None, controller: str | None = None,
                  steps: "pd.DataFrame | None" = None) -> list[tuple[str, int, int]]:
    """The high-cost passages as ``(name, first, last)`` inclusive state ranges.

    Parameters
    ----------
    plans : mapping of controller -> plan, or None
        Plans as logged; the controller's own plan is used, else the first one.
    controller : str, optional
        Whose plan to use.
    steps : DataFrame, optional
        Fallback without a plan: the ``passage`` column of these rows (first/last =
        the smallest/largest ``n`` seen in each passage).
    """
    plan = None
    if plans:
        plan = plans.get(controller) if controller is not None else None
        plan = plan or next((p for p in plans.values() if p), None)
    if plan is not None and plan.get("passages") is not None:
        return [(str(p["name"]), int(p["first"]), int(p["last"])) for p in plan["passages"]]
    if steps is None or "passage" not in steps or not len(steps):
        return []
    rows = steps.dropna(subset=["passage"])
    if controller is not None:
        rows = rows[rows["controller"] == controller]
    spans = rows.groupby("passage", sort=False)["n"].agg(["min", "max"])
    return sorted(((str(k), int(v["min"]), int(v["max"])) for k, v in spans.iterrows()), key=lambda s: s[1])


def all_passages(exp_or_plans: Any, steps: "pd.DataFrame | None" = None) -> list[tuple[str, int, int]]:
    """The passages of the experiment's plan (or of the first plan in a mapping).

    Parameters
    ----------
    exp_or_plans : Experiment or mapping of controller -> plan
    steps : DataFrame, optional
        Fallback as for ``passage_spans``.
    """
    if isinstance(exp_or_plans, Experiment):
        return passage_spans(exp_or_plans.plans, None, exp_or_plans.steps)
    return passage_spans(exp_or_plans, None, steps)


def lateral_offset(steps: "pd.DataFrame", pose: str = "reached",
                   plans: Mapping[str, Mapping[str, Any] | None] | None = None) -> "pd.Series":
    """Signed lateral offset (metres, + left of travel) of ``pose`` from the planned path.

    Parameters
    ----------
    steps : DataFrame
        Step rows (``planned_x``, ``planned_y``, ``<pose>_x``, ``<pose>_y``, ``n``,
        ``file``, ``controller``).
    pose : {"reached", "target"}
        Which pose. A logged ``lateral`` (reached) or ``commanded_lateral`` (target)
        column wins where it has values.
    plans : mapping of controller -> plan, optional
        Gives ``Q_{n-1}`` for the first step of a run; without it the first step takes
        the direction of the next segment.

    Returns
    -------
    Series
        Aligned with ``steps.index``; NaN where the direction is undefined.
    """
    import pandas as pd

    if not len(steps):
        return pd.Series(dtype=float, index=steps.index)
    computed = _computed_lateral(steps, pose, plans)
    column = {"reached": "lateral", "target": "commanded_lateral"}[pose]
    if column in steps:
        logged = pd.to_numeric(steps[column], errors="coerce")
        return logged.where(logged.notna(), computed)
    return computed


def _computed_lateral(steps: "pd.DataFrame", pose: str, plans) -> "pd.Series":
    import pandas as pd

    if f"{pose}_x" not in steps or "planned_x" not in steps:
        return pd.Series(np.nan, index=steps.index)
    df = steps[["file", "controller", "n", "planned_x", "planned_y", f"{pose}_x", f"{pose}_y"]].copy()
    df["_i"] = np.arange(len(df))
    df = df.sort_values(["file", "n"], kind="stable")
    px, py = df["planned_x"].to_numpy(float), df["planned_y"].to_numpy(float)
    n = df["n"].to_numpy(float)
    same = (df["file"].to_numpy() == np.roll(df["file"].to_numpy(), 1)) & (n - np.roll(n, 1) == 1)
    same[0] = False
    dx = np.where(same, px - np.roll(px, 1), np.nan)
    dy = np.where(same, py - np.roll(py, 1), np.nan)
    if plans:  # the first step of each run: Q_{n-1} from the plan
        for k in np.flatnonzero(~same):
            plan = plans.get(df["controller"].iat[k]) or next((p for p in plans.values() if p), None)
            states = (plan or {}).get("states") or []
            j = int(n[k]) - 1
            if 0 <= j < len(states):
                dx[k], dy[k] = px[k] - states[j][0], py[k] - states[j][1]
    norm = np.hypot(dx, dy)
    ok = norm > 1e-12
    ux = pd.Series(np.where(ok, dx / np.where(ok, norm, 1), np.nan))
    uy = pd.Series(np.where(ok, dy / np.where(ok, norm, 1), np.nan))
    run = pd.Series(df["file"].to_numpy())
    ux = ux.groupby(run).transform(lambda s: s.ffill().bfill())
    uy = uy.groupby(run).transform(lambda s: s.ffill().bfill())
    ex = df[f"{pose}_x"].to_numpy(float) - px
    ey = df[f"{pose}_y"].to_numpy(float) - py
    lat = ux.to_numpy() * ey - uy.to_numpy() * ex
    out = np.empty(len(df))
    out[df["_i"].to_numpy()] = lat
    return pd.Series(out, index=steps.index)


def state_stats(steps: "pd.DataFrame", column: str) -> "pd.DataFrame":
    """Per controller and state ``n``: mean, min, max and count of ``column`` over the
    executions that reached that state.

    Parameters
    ----------
    steps : DataFrame
        Step rows with ``controller``, ``n`` and ``column``.
    column : str
        E.g. ``cost`` or ``cumulative``.

    Returns
    -------
    DataFrame
        Index ``(controller, n)``, columns ``mean``, ``min``, ``max``, ``count``.
    """
    import pandas as pd

    if column not in steps or not len(steps):
        idx = pd.MultiIndex.from_arrays([[], []], names=["controller", "n"])
        return pd.DataFrame({k: pd.Series(dtype=float) for k in ("mean", "min", "max", "count")}, index=idx)
    values = pd.to_numeric(steps[column], errors="coerce")
    grouped = values.groupby([steps["controller"], steps["n"]])
    return grouped.agg(["mean", "min", "max", "count"])


def run_passages(steps: "pd.DataFrame", plans: Mapping[str, Mapping[str, Any] | None] | None = None,
                 lateral: "pd.Series | None" = None) -> "pd.DataFrame":
    """Per execution and passage: its cost and oscillation, and whether it completed it.

    Parameters
    ----------
    steps : DataFrame
        Step rows (``controller``, ``file``, ``n``, ``cost``, position columns).
    plans : mapping of controller -> plan, optional
        Passage spans (else from the ``passage`` column) and ``Q_0`` for the lateral offset.
    lateral : Series, optional
        Lateral offsets in metres aligned with ``steps`` (default ``lateral_offset``
        of the reached pose).

    Returns
    -------
    DataFrame
        Columns ``controller, file, passage, first, last, cost, oscillation_mm,
        states, completed`` (``completed``: the run executed state ``last``); one row
        per (run, passage), including passages a run never entered (cost 0, not completed).
    """
    import pandas as pd

    columns = ["controller", "file", "passage", "first", "last", "cost", "oscillation_mm", "states", "completed"]
    if not len(steps):
        return pd.DataFrame(columns=columns)
    if lateral is None:
        lateral = lateral_offset(steps, "reached", plans)
    df = pd.DataFrame({
        "controller": steps["controller"].to_numpy(), "file": steps["file"].to_numpy(),
        "n": pd.to_numeric(steps["n"]).to_numpy(float),
        "cost": pd.to_numeric(steps["cost"], errors="coerce").to_numpy(float),
        "lat": np.asarray(lateral, dtype=float) * MM_PER_M,
    })
    rows = []
    for (controller, file), run in df.groupby(["controller", "file"], sort=False):
        run = run.sort_values("n")
        n = run["n"].to_numpy()
        cost = run["cost"].to_numpy()
        lat = run["lat"].to_numpy()
        last_n = n.max() if len(n) else -1
        for name, first, last in passage_spans(plans, controller, steps):
            inside = (n >= first) & (n <= last)
            pair = inside[1:] & inside[:-1] & (np.diff(n) == 1)
            tv = np.abs(np.diff(lat))[pair]
            rows.append({
                "controller": controller, "file": file, "passage": name, "first": first, "last": last,
                "cost": float(np.nansum(cost[inside])), "oscillation_mm": float(np.nansum(tv)),
                "states": int(inside.sum()), "completed": bool(last_n >= last),
            })
    return pd.DataFrame(rows, columns=columns)


def path_oscillation(steps: "pd.DataFrame", lateral: "pd.Series") -> "pd.Series":
    """Total variation (mm) of the lateral offset over each run's whole path, by file.

    Parameters
    ----------
    steps : DataFrame
        Step rows with ``file`` and ``n``.
    lateral : Series
        Lateral offsets in metres aligned with ``steps``.
    """
    import pandas as pd

    if not len(steps):
        return pd.Series(dtype=float)
    df = pd.DataFrame({"file": steps["file"].to_numpy(), "n": pd.to_numeric(steps["n"]).to_numpy(float),
                       "lat": np.asarray(lateral, dtype=float) * MM_PER_M}).sort_values(["file", "n"])
    out = {}
    for file, run in df.groupby("file", sort=False):
        n, lat = run["n"].to_numpy(), run["lat"].to_numpy()
        pair = np.diff(n) == 1
        out[file] = float(np.nansum(np.abs(np.diff(lat))[pair]))
    return pd.Series(out, dtype=float)


def passage_cost_means(steps: "pd.DataFrame", plans: Mapping[str, Mapping[str, Any] | None] | None = None,
                       passages: "pd.DataFrame | None" = None) -> "pd.DataFrame":
    """Mean cost per passage (mm²) over the executions that completed it.

    Parameters
    ----------
    steps : DataFrame
        Step rows.
    plans : mapping of controller -> plan, optional
    passages : DataFrame, optional
        ``run_passages`` output, if already computed.

    Returns
    -------
    DataFrame
        Index controller, one column per passage (NaN: no execution completed it).
    """
    if passages is None:
        passages = run_passages(steps, plans)
    done = passages[passages["completed"].astype(bool)]
    table = done.pivot_table(index="controller", columns="passage", values="cost", aggfunc="mean")
    names = list(dict.fromkeys(passages["passage"]))
    return table.reindex(columns=names)


def summary_table(steps: "pd.DataFrame", runs: "pd.DataFrame",
                  plans: Mapping[str, Mapping[str, Any] | None] | None = None,
                  order: Sequence[str] | None = None) -> "pd.DataFrame":
    """One row per controller: executions, total cost statistics, ratio to open loop,
    cost and oscillation per passage, peak penetration (definitions: module docstring).

    Parameters
    ----------
    steps : DataFrame
        Step rows (``grc.logs.read``).
    runs : DataFrame
        Run rows (``grc.logs.summaries``): ``controller, kind, lookahead, status,
        total_cost, peak_penetration, file``.
    plans : mapping of controller -> plan, optional
        Logged plans (passage spans); without them, passages come from ``steps``.
    order : sequence of str, optional
        Controller order (default: first appearance in ``runs``).

    Returns
    -------
    DataFrame
        Columns ``controller, kind, lookahead, runs, complete, aborted, mean_cost_mm2,
        min_cost_mm2, max_cost_mm2, ratio_open_loop``, then ``cost_mm2[<passage>]`` per
        passage, ``peak_penetration_mean_mm, peak_penetration_max_mm``,
        ``oscillation_mm[<passage>]`` per passage, ``oscillation_mm[path]``,
        ``commanded_oscillation_mm[<passage>]`` per passage.
    """
    import pandas as pd

    order = list(order) if order is not None else [str(c) for c in dict.fromkeys(runs["controller"].dropna())]
    lateral = lateral_offset(steps, "reached", plans)
    per_passage = run_passages(steps, plans, lateral)
    names = list(dict.fromkeys(per_passage["passage"])) if len(per_passage) else [s[0] for s in all_passages(plans or {}, steps)]
    completed = per_passage[per_passage["completed"].astype(bool)] if len(per_passage) else per_passage
    path_tv = path_oscillation(steps, lateral)
    commanded = run_passages(steps, plans, lateral_offset(steps, "target", plans))
    commanded = commanded[commanded["completed"].astype(bool)] if len(commanded) else commanded
    peak_steps = (pd.to_numeric(steps["truth_peak_penetration_m"], errors="coerce").groupby(steps["file"]).max()
                  if "truth_peak_penetration_m" in steps and len(steps) else pd.Series(dtype=float))
    rows = []
    for name in order:
        mine = runs[runs["controller"] == name]
        if not len(mine):
            continue
        complete = mine[mine["status"] == ch.STATUS_COMPLETE]
        costs = pd.to_numeric(complete["total_cost"], errors="coerce").dropna()
        peak = pd.to_numeric(mine["peak_penetration"], errors="coerce") if "peak_penetration" in mine \
            else pd.Series(np.nan, index=mine.index)
        peak = peak.where(peak.notna(), mine["file"].map(peak_steps)).astype(float).dropna() * 1e3
        lookahead = mine["lookahead"].iloc[0]
        row: dict[str, Any] = {
            "controller": name, "kind": mine["kind"].iloc[0],
            "lookahead": None if lookahead is None or pd.isna(lookahead) else int(lookahead),
            "runs": int(len(mine)), "complete": int(len(complete)), "aborted": int(len(mine) - len(complete)),
            "mean_cost_mm2": _mean(costs), "min_cost_mm2": float(costs.min()) if len(costs) else np.nan,
            "max_cost_mm2": float(costs.max()) if len(costs) else np.nan, "ratio_open_loop": np.nan,
        }
        done = completed[completed["controller"] == name] if len(completed) else completed
        for p in names:
            row[f"cost_mm2[{p}]"] = _mean(done.loc[done["passage"] == p, "cost"]) if len(done) else np.nan
        row["peak_penetration_mean_mm"] = _mean(peak)
        row["peak_penetration_max_mm"] = float(peak.max()) if len(peak) else np.nan
        for p in names:
            row[f"oscillation_mm[{p}]"] = _mean(done.loc[done["passage"] == p, "oscillation_mm"]) if len(done) else np.nan
        row["oscillation_mm[path]"] = _mean(complete["file"].map(path_tv).dropna())
        asked = commanded[commanded["controller"] == name] if len(commanded) else commanded
        for p in names:
            row[f"commanded_oscillation_mm[{p}]"] = (_mean(asked.loc[asked["passage"] == p, "oscillation_mm"])
                                                     if len(asked) else np.nan)
        rows.append(row)
    table = pd.DataFrame(rows)
    if not len(table):
        return table
    open_loop = table[table["kind"] == "open_loop"]
    if len(open_loop):
        base = open_loop["mean_cost_mm2"].iloc[0]
        if base and np.isfinite(base):
            table["ratio_open_loop"] = table["mean_cost_mm2"] / base
    table["lookahead"] = pd.array(table["lookahead"].tolist(), dtype="Int64")
    return table


def _mean(values: Any) -> float:
    arr = np.asarray(values, dtype=float)
    arr = arr[np.isfinite(arr)]
    return float(arr.mean()) if arr.size else float("nan")


# ---------------------------------------------------------------- table text
_HEADERS = {
    "controller": "controller", "kind": "kind", "lookahead": "lookahead", "runs": "runs",
    "complete": "complete", "aborted": "aborted", "mean_cost_mm2": "mean cost (mm²)",
    "min_cost_mm2": "min cost (mm²)", "max_cost_mm2": "max cost (mm²)", "ratio_open_loop": "ratio to open loop",
    "peak_penetration_mean_mm": "peak penetration mean (mm)",
    "peak_penetration_max_mm": "peak penetration max (mm)",
}


def display_table(table: "pd.DataFrame") -> "pd.DataFrame":
    """``summary_table`` as strings for people: units in headers, NaN blank, costs to
    0.1 mm², ratios to 0.001, offsets to 0.01 mm.

    Parameters
    ----------
    table : DataFrame
        ``summary_table`` output.
    """
    import pandas as pd

    out = pd.DataFrame(index=table.index)
    for col in table.columns:
        values = table[col]
        unit = col.split("[", 1)[0]  # "cost_mm2[passage 1]" has the unit of "cost_mm2"
        if unit.endswith("_mm2"):
            fmt = "{:.1f}"
        elif col == "ratio_open_loop":
            fmt = "{:.3f}"
        elif unit.endswith("_mm"):
            fmt = "{:.2f}"
        else:
            fmt = None
        if fmt is None:
            text = ["" if v is None or (not isinstance(v, str) and pd.isna(v)) else str(v) for v in values]
        else:
            text = ["" if pd.isna(v) else fmt.format(float(v)) for v in values]
        header = _HEADERS.get(col) or _bracket_header(col)
        out[header] = text
    return out


def _bracket_header(col: str) -> str:
    """``cost_mm2[passage 1]`` -> ``passage 1 cost (mm²)``."""
    stat, _, rest = col.partition("[")
    if not rest.endswith("]"):
        return col
    label = {"cost_mm2": "cost (mm²)", "oscillation_mm": "oscillation (mm)",
             "commanded_oscillation_mm": "commanded oscillation (mm)"}.get(stat, stat)
    return f"{rest[:-1]} {label}"


def markdown_table(table: "pd.DataFrame") -> str:
    """A GitHub-flavoured Markdown table of a DataFrame of strings (``display_table``).

    Parameters
    ----------
    table : DataFrame

    >>> import pandas as pd
    >>> print(markdown_table(pd.DataFrame({"a": ["x"], "b (mm²)": ["1.0"]})))
    | a | b (mm²) |
    | --- | ---: |
    | x | 1.0 |
    """
    cols = [str(c) for c in table.columns]
    numeric = [all(_numberish(v) for v in table[c]) and any(v != "" for v in table[c]) for c in table.columns]
    lines = ["| " + " | ".join(c.replace("|", "\\|") for c in cols) + " |",
             "| " + " | ".join("---:" if num else "---" for num in numeric) + " |"]
    for _, row in table.iterrows():
        lines.append("| " + " | ".join(str(v).replace("|", "\\|") for v in row) + " |")
    return "\n".join(lines)


def _numberish(v: Any) -> bool:
    if v == "":
        return True
    try:
        float(v)
        return True
    except (TypeError, ValueError):
        return False


# ---------------------------------------------------------------- figures (matplotlib inside)
def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _shade_passages(ax, passages: Sequence[tuple[str, int, int]], label: bool = True) -> None:
    import matplotlib.transforms as mtransforms

    trans = mtransforms.blended_transform_factory(ax.transData, ax.transAxes)
    for i, (name, first, last) in enumerate(passages):
        ax.axvspan(first - 0.5, last + 0.5, color="#BBBBBB", alpha=0.3, lw=0, zorder=0,
                   label="high-cost passage" if i == 0 and label else None)
        if label:
            ax.text((first + last) / 2, 0.98, name, transform=trans, ha="center", va="top", fontsize=7,
                    color="#444444")


def _planned_cost(exp: Experiment) -> np.ndarray | None:
    plan = exp.plan
    if plan is not None and plan.get("planned_cost"):
        return np.asarray([np.nan if v is None else v for v in plan["planned_cost"]], dtype=float)
    if "planned_cost" in exp.steps and len(exp.steps):
        s = exp.steps.groupby("n")["planned_cost"].mean()
        out = np.full(int(s.index.max()) + 1, np.nan)
        out[s.index.to_numpy(int)] = s.to_numpy(float)
        return out
    return None


def _band_figure(exp: Experiment, colors: Mapping[str, str], column: str, ylabel: str, title: str,
                 planned: np.ndarray | None, mark_aborted: bool):
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.2), layout="constrained")
    _shade_passages(ax, all_passages(exp))
    stats = state_stats(exp.steps, column)
    for name in exp.order:
        if name not in stats.index.get_level_values(0):
            continue
        s = stats.loc[name]
        n = s.index.to_numpy(float)
        k = int((exp.runs["controller"] == name).sum())
        ax.fill_between(n, s["min"], s["max"], color=colors[name], alpha=0.2, lw=0)
        ax.plot(n, s["mean"], color=colors[name], lw=1.4, label=f"{name} (mean of {k}, min–max shaded)")
    if planned is not None:
        ax.plot(np.arange(len(planned)), planned, color="#333333", lw=1.0, ls="--", label="planned (model) cost")
    if mark_aborted:
        first = True
        for file in exp.runs.loc[exp.runs["status"] != ch.STATUS_COMPLETE, "file"]:
            rows = exp.steps[exp.steps["file"] == file]
            if not len(rows):
                continue
            last = rows.loc[rows["n"].idxmax()]
            ax.plot([last["n"]], [last[column]], marker="x", ms=7, mew=1.5, ls="none",
                    color=colors.get(last["controller"], "#000000"), label="aborted run (last state)" if first else None)
            first = False
    ax.set_xlabel("state index n")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.margins(x=0.01)
    ax.set_ylim(bottom=min(0.0, ax.get_ylim()[0]))
    # Below the axes: inside it hid the passage labels and, in figure 3a, the peaks.
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncol=2, fontsize=7, frameon=False)
    ax.grid(alpha=0.25, lw=0.5)
    return fig


def incremental_cost_figure(exp: Experiment, colors: Mapping[str, str]):
    """Fig. 3a: incremental cost at each state, mean over executions with min–max
    shading per controller, high-cost passages highlighted, planned cost dashed.

    Parameters
    ----------
    exp : Experiment
    colors : mapping of controller -> colour
    """
    return _band_figure(exp, colors, "cost", "incremental cost (mm²)",
                        "Incremental cost at each state", _planned_cost(exp), mark_aborted=False)


def cumulative_cost_figure(exp: Experiment, colors: Mapping[str, str]):
    """Fig. 3b: cumulative cost, mean with min–max shading per controller; aborted runs
    marked where they stopped.

    Parameters
    ----------
    exp : Experiment
    colors : mapping of controller -> colour
    """
    planned = _planned_cost(exp)
    if planned is not None:
        planned = np.nancumsum(np.where(np.arange(len(planned)) == 0, 0.0, planned))
    return _band_figure(exp, colors, "cumulative", "cumulative cost (mm²)",
                        "Cumulative cost of execution", planned, mark_aborted=True)


def corrections_figure(exp: Experiment, colors: Mapping[str, str]):
    """Lateral offset per state, one panel per controller and one line per execution:
    the zero-step oscillation shows as a zig-zag.

    Uses the logged ``lateral`` (executed pose) when present, else the commanded
    correction (``target`` offset from the path).

    Parameters
    ----------
    exp : Experiment
    colors : mapping of controller -> colour
    """
    plt = _pyplot()
    steps = exp.steps
    logged = "lateral" in steps and steps["lateral"].notna().any()
    lateral = lateral_offset(steps, "reached" if logged else "target", exp.plans) * MM_PER_M
    what = "executed pose" if logged else "commanded pose Q*_n"
    k = max(1, len(exp.order))
    fig, axes = plt.subplots(k, 1, figsize=(7.5, 0.6 + 1.5 * k), sharex=True, sharey=True,
                             layout="constrained", squeeze=False)
    passages = all_passages(exp)
    for ax, name in zip(axes[:, 0], exp.order):
        _shade_passages(ax, passages, label=ax is axes[0, 0])
        ax.axhline(0.0, color="#666666", lw=0.6)
        mine = steps["controller"] == name
        for file, run in steps[mine].groupby("file", sort=True):
            order = run["n"].argsort().to_numpy()
            ax.plot(run["n"].to_numpy()[order], lateral[run.index].to_numpy()[order], color=colors[name],
                    lw=0.8, alpha=0.7)
        ax.set_ylabel(f"{name}\n(mm)", fontsize=8)
        ax.grid(alpha=0.25, lw=0.5)
    axes[-1, 0].set_xlabel("state index n")
    fig.suptitle(f"Lateral offset of the {what} from the planned path (+ left of travel), one line per execution",
                 fontsize=9)
    return fig


def _decode_image(data: bytes) -> np.ndarray:
    from PIL import Image  # matplotlib's own image dependency

    with Image.open(io.BytesIO(data)) as im:
        return np.asarray(im.convert("RGB"))


def _start_ns(file: str) -> int | None:
    """Unix ns of backend time 0: the earliest log time in the file (``/grc/meta`` is
    logged at the writer's start time)."""
    import struct

    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    try:
        with open(file, "rb") as f:
            summary = make_reader(f).get_summary()
    except (OSError, McapError, ValueError, struct.error):  # no usable index: no frame matching
        return None
    if summary is None or summary.statistics is None:
        return None
    return int(summary.statistics.message_start_time)


def passage_frames(exp: Experiment, passages: Sequence[tuple[str, int, int]], notes: list[str] | None = None
                   ) -> dict[tuple[str, str], tuple[np.ndarray, str]]:
    """A camera frame per (controller, passage): from the lowest-numbered run that logged
    one during the passage, the frame nearest the passage's middle state.

    Frames are matched to states by time: a frame's ``timestamp`` minus the file's
    start time is the backend clock, compared with the steps' ``t``.

    Parameters
    ----------
    exp : Experiment
    passages : sequence of (name, first, last)
    notes : list of str, optional
        Where to say which frames could not be decoded.

    Returns
    -------
    dict
        ``(controller, passage) -> (RGB image array, caption)``.
    """
    from grc import logs

    out: dict[tuple[str, str], tuple[np.ndarray, str]] = {}
    for name in exp.order:
        for file in exp.files(name):
            if all((name, p[0]) in out for p in passages):
                break
            try:
                frames = logs.read_topic(file, ch.CAMERA)
            except LogError:
                continue
            if not frames:
                continue
            rows = exp.steps[exp.steps["file"] == file]
            if not len(rows) or "t" not in rows:
                continue
            start = _start_ns(file)
            if start is None:
                continue
            t_steps = rows["t"].to_numpy(float)
            n_steps = rows["n"].to_numpy(int)
            times = np.array([(m["timestamp"]["sec"] * 10**9 + m["timestamp"]["nsec"] - start) / 1e9 for m in frames])
            state = n_steps[np.abs(t_steps[None, :] - times[:, None]).argmin(axis=1)]
            run = rows["run"].iloc[0]
            for pname, first, last in passages:
                if (name, pname) in out:
                    continue
                inside = np.flatnonzero((state >= first) & (state <= last))
                if not len(inside):
                    continue
                k = inside[np.abs(state[inside] - (first + last) / 2).argmin()]
                try:
                    image = _decode_image(logs.image_bytes(frames[k]))
                except (OSError, ValueError, KeyError, TypeError) as err:  # a bad frame is skipped, not fatal
                    if notes is not None:
                        notes.append(f"{file}: camera frame {k} not decodable ({err}); skipped")
                    continue
                out[(name, pname)] = (image, f"run {run}, state {state[k]}")
    return out


def passages_figure(exp: Experiment, colors: Mapping[str, str], scenario: Any = None,
                    frames: Mapping[tuple[str, str], tuple[np.ndarray, str]] | None = None):
    """Fig. 2 in spirit: per passage (rows) and controller (columns), the executed
    footprints of every run over the real environment, and the deformed foam from a
    logged camera frame when there is one.

    Parameters
    ----------
    exp : Experiment
    colors : mapping of controller -> colour
    scenario : grc.scenario.Scenario, optional
        For the real and model blocks and the robot footprint (else a 2 cm square
        marks each reached position).
    frames : mapping, optional
        ``passage_frames`` output.
    """
    import matplotlib.collections as mcoll

    from grc.core.geometry import transform_points

    plt = _pyplot()
    frames = frames or {}
    passages = all_passages(exp) or [("whole path", 0, int(exp.steps["n"].max()) if len(exp.steps) else 0)]
    footprint = (np.asarray(scenario.robot.footprint, dtype=float) if scenario is not None
                 else np.array([[-0.01, -0.01], [0.01, -0.01], [0.01, 0.01], [-0.01, 0.01]]))
    ncol, nrow = max(1, len(exp.order)), len(passages)
    fig, axes = plt.subplots(nrow, ncol, figsize=(0.4 + 2.5 * ncol, 0.6 + 2.5 * nrow), squeeze=False,
                             layout="constrained")
    plan = exp.plan
    planned = np.asarray(plan["states"], dtype=float) if plan and plan.get("states") else None
    steps = exp.steps
    for r, (pname, first, last) in enumerate(passages):
        inside = steps[(steps["n"] >= first) & (steps["n"] <= last)]
        polys = {}
        for name in exp.order:
            rows = inside[inside["controller"] == name]
            poses = rows[["reached_x", "reached_y", "reached_theta"]].to_numpy(float)
            poses = poses[np.isfinite(poses).all(axis=1)]
            polys[name] = [transform_points(q, footprint) * MM_PER_M for q in poses]
        pts = [p for v in polys.values() for p in v]
        if planned is not None and len(planned) > first:
            seg = planned[first : last + 1]
            pts += [transform_points(q, footprint) * MM_PER_M for q in seg]
        if pts:
            allp = np.vstack(pts)
            lo, hi = allp.min(axis=0) - 15.0, allp.max(axis=0) + 15.0
        else:
            lo, hi = np.zeros(2), np.ones(2) * 100.0
        for c, name in enumerate(exp.order):
            ax = axes[r, c]
            frame = frames.get((name, pname))
            if frame is not None and scenario is not None:
                ax.imshow(frame[0], origin="lower", extent=(0, scenario.real.width * MM_PER_M, 0,
                                                            scenario.real.height * MM_PER_M),
                          interpolation="nearest", alpha=0.9, zorder=0)
            if scenario is not None:
                for b in scenario.real.blocks:
                    poly = np.vstack([b.polygon, b.polygon[:1]]) * MM_PER_M
                    if frame is None:
                        ax.fill(*poly.T, color="#DDDDDD", lw=0, zorder=0)
                    ax.plot(*poly.T, color="#555555", lw=0.7, zorder=1)
            if planned is not None:
                ax.plot(planned[:, 0] * MM_PER_M, planned[:, 1] * MM_PER_M, color="#000000", lw=0.8, ls="--",
                        zorder=2)
            if polys[name]:
                ax.add_collection(mcoll.PolyCollection(polys[name], closed=True, facecolors="none",
                                                       edgecolors=colors[name], linewidths=0.5, alpha=0.45,
                                                       zorder=3))
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
            ax.set_aspect("equal", adjustable="box")
            ax.tick_params(labelsize=6)
            caption = f"{name}\n{pname}" + (f" · camera: {frame[1]}" if frame is not None else "")
            ax.set_title(caption, fontsize=7, color=colors[name] if colors[name] != OKABE_ITO["yellow"] else "#000000")
            if r == nrow - 1:
                ax.set_xlabel("x (mm)", fontsize=7)
            if c == 0:
                ax.set_ylabel("y (mm)", fontsize=7)
    fig.suptitle("Executed footprints of every run over the real foam (grey outlines: undeformed real blocks; "
                 "dashed: planned path)", fontsize=8)
    return fig


def save_figure(fig, out: Path, stem: str, formats: Sequence[str]) -> list[Path]:
    """Write ``fig`` as ``out/stem.<fmt>`` for each format and close it.

    Parameters
    ----------
    fig : matplotlib Figure
    out : Path
    stem : str
    formats : sequence of {"png", "svg", "pdf"}
    """
    plt = _pyplot()
    written = []
    try:
        for fmt in formats:
            path = out / f"{stem}.{fmt}"
            fig.savefig(path, dpi=DPI, metadata=_metadata(fmt))
            written.append(path)
    finally:
        plt.close(fig)
    return written


def _metadata(fmt: str) -> dict[str, Any] | None:
    # No creation dates, so reports of the same logs are byte-identical (svg, pdf).
    if fmt == "svg":
        return {"Date": None}
    if fmt == "pdf":
        return {"CreationDate": None}
    return None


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
        from grc import scenario as grc_scenario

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
