"""The report's figures (matplotlib, Agg; imported inside the functions).

Fig. 3a/3b (incremental and cumulative cost per state), fig. 2 (executed footprints
per passage over the camera frame) and the corrections figure; ``save_figure`` writes
them without creation dates so reports of the same logs are byte-identical.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from grc.logs import channels as ch
from grc.report.colors import OKABE_ITO
from grc.report.metrics import MM_PER_M, all_passages, lateral_offset, state_stats
from grc.report.scene import pareto_figure, plan_figure  # noqa: F401  (grc plan --png calls them here)

DPI = 130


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


def _planned_cost(exp: Any) -> np.ndarray | None:
    plan = exp.plan
    if plan is not None and plan.get("planned_cost"):
        return np.asarray([np.nan if v is None else v for v in plan["planned_cost"]], dtype=float)
    if "planned_cost" in exp.steps and len(exp.steps):
        s = exp.steps.groupby("n")["planned_cost"].mean()
        out = np.full(int(s.index.max()) + 1, np.nan)
        out[s.index.to_numpy(int)] = s.to_numpy(float)
        return out
    return None


def _band_figure(exp: Any, colors: Mapping[str, str], column: str, ylabel: str, title: str,
                 planned: np.ndarray | None, mark_aborted: bool, mark_replans: bool = False):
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
        ax.plot(n, s["mean"], color=colors[name], lw=1.4, label=f"{name} ({k})")
    if planned is not None:
        ax.plot(np.arange(len(planned)), planned, color="#333333", lw=1.0, ls="--", label="planned")
    if mark_aborted:
        first = True
        for file in exp.runs.loc[exp.runs["status"] != ch.STATUS_COMPLETE, "file"]:
            rows = exp.steps[exp.steps["file"] == file]
            if not len(rows):
                continue
            last = rows.loc[rows["n"].idxmax()]
            ax.plot([last["n"]], [last[column]], marker="x", ms=7, mew=1.5, ls="none",
                    color=colors.get(last["controller"], "#000000"), label="aborted run" if first else None)
            first = False
    if mark_replans:
        _mark_replans(ax, exp, colors)
    ax.set_xlabel("state index n")
    ax.set_ylabel(ylabel)
    ax.set_title(f"{title} (mean over executions, min–max shaded; legend: controller (executions))", fontsize=9)
    ax.margins(x=0.01)
    ax.set_ylim(bottom=min(0.0, ax.get_ylim()[0]))
    # Below the axes: inside it hid the passage labels and, in figure 3a, the peaks.
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(4, len(labels)), fontsize=7, frameon=False,
               handlelength=1.5, columnspacing=1.2)
    ax.grid(alpha=0.25, lw=0.5)
    return fig


def _mark_replans(ax, exp: Any, colors: Mapping[str, str]) -> None:
    """A triangle on the x axis at each re-plan's state, one row per controller, in
    its colour; the legend counts them."""
    import matplotlib.transforms as mtransforms

    replans = getattr(exp, "replans", None)
    if replans is None or not len(replans):
        return
    trans = mtransforms.blended_transform_factory(ax.transData, ax.transAxes)
    by_file = exp.runs.set_index("file")["controller"]
    controllers = replans["file"].map(by_file)
    for i, name in enumerate(c for c in exp.order if (controllers == c).any()):
        n = replans.loc[controllers == name, "n"].to_numpy(float)
        ax.plot(n, np.full(len(n), 0.02 + 0.035 * i), ls="none", marker="^", ms=5, mec="#000000", mew=0.4,
                color=colors.get(name, "#000000"), transform=trans, clip_on=False,
                label=f"re-plan, {name} ({len(n)})")


def incremental_cost_figure(exp: Any, colors: Mapping[str, str]):
    """Fig. 3a: incremental cost at each state, mean over executions with min–max
    shading per controller, high-cost passages highlighted, planned cost dashed,
    re-plans (``/grc/replan``) marked at their state.

    Parameters
    ----------
    exp : Experiment
    colors : mapping of controller -> colour
    """
    return _band_figure(exp, colors, "cost", "incremental cost (mm²)",
                        "Incremental cost at each state", _planned_cost(exp), mark_aborted=False, mark_replans=True)


def cumulative_cost_figure(exp: Any, colors: Mapping[str, str]):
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


def corrections_figure(exp: Any, colors: Mapping[str, str]):
    """Lateral offset per state, one panel per controller and one line per execution:
    the zero-step oscillation shows as a zig-zag.

    Uses the logged ``lateral`` (executed pose) when present, else the commanded
    correction (``target`` offset from the path).

    Parameters
    ----------
    exp : Experiment
    colors : mapping of controller -> colour
    """
    from matplotlib.ticker import AutoMinorLocator, MaxNLocator

    plt = _pyplot()
    steps = exp.steps
    logged = "lateral" in steps and steps["lateral"].notna().any()
    lateral = lateral_offset(steps, "reached" if logged else "target", exp.plans) * MM_PER_M
    what = "executed pose" if logged else "commanded pose Q*_n"
    k = max(1, len(exp.order))
    fig, axes = plt.subplots(k, 1, figsize=(7.5, 0.8 + 1.5 * k), sharex=True, sharey=True,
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
        ax.text(0.005, 0.04, name, transform=ax.transAxes, fontsize=8, color=colors[name], va="bottom",
                fontweight="bold")
        ax.yaxis.set_major_locator(MaxNLocator(nbins=5, symmetric=True, integer=False))
        ax.yaxis.set_minor_locator(AutoMinorLocator(2))
        ax.tick_params(axis="y", labelsize=7)
        ax.grid(alpha=0.25, lw=0.5)
        ax.grid(alpha=0.12, lw=0.4, which="minor", axis="y")
    axes[-1, 0].set_xlabel("state index n")
    fig.supylabel("lateral offset (mm, + left of travel)", fontsize=8)
    fig.suptitle(f"Lateral offset of the {what} from the planned path, one line per execution", fontsize=9)
    return fig


def passages_figure(exp: Any, colors: Mapping[str, str], scenario: Any = None,
                    frames: Mapping[tuple[str, str], tuple[np.ndarray, str, int]] | None = None,
                    chosen: Mapping[str, str] | None = None, every: int | None = None):
    """Fig. 2 as in the paper: per passage (rows) and controller (columns), one
    representative execution (the median-cost run), its footprint every few states
    over the camera frame at the passage's worst state.

    The footprint at the frame's state is filled; the others are outlines, getting
    darker along the path; the undeformed real foam is a dashed white-and-black outline
    over the camera image (the deformed foam), the planned path a thin dashed line.

    Parameters
    ----------
    exp : Experiment
    colors : mapping of controller -> colour
    scenario : grc.scenario.Scenario, optional
        For the real blocks, the map size and the robot footprint (else a 2 cm square
        marks each reached position).
    frames : mapping, optional
        ``passage_frames`` output.
    chosen : mapping of controller -> log file, optional
        The representative runs (default ``metrics.median_run``).
    every : int, optional
        Draw every k-th state (default: about 7 footprints per passage).
    """
    import matplotlib.patheffects as pe
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch, Polygon

    from grc.core.geometry import transform_points
    from grc.report.metrics import median_run

    plt = _pyplot()
    frames = frames or {}
    passages = all_passages(exp) or [("whole path", 0, int(exp.steps["n"].max()) if len(exp.steps) else 0)]
    footprint = (np.asarray(scenario.robot.footprint, dtype=float) if scenario is not None
                 else np.array([[-0.01, -0.01], [0.01, -0.01], [0.01, 0.01], [-0.01, 0.01]]))
    chosen = {c: (chosen or {}).get(c) or median_run(exp.runs, c) for c in exp.order}
    ncol, nrow = max(1, len(exp.order)), len(passages)
    fig, axes = plt.subplots(nrow, ncol, figsize=(0.6 + 2.6 * ncol, 1.0 + 2.7 * nrow), squeeze=False,
                             layout="constrained")
    plan = exp.plan
    planned = np.asarray(plan["states"], dtype=float) if plan and plan.get("states") else None
    steps = exp.steps
    outline = [pe.Stroke(linewidth=1.6, foreground="white"), pe.Normal()]
    for r, (pname, first, last) in enumerate(passages):
        stride = every or max(1, round((last - first + 1) / 7))
        rows = {}
        for name in exp.order:
            mine = steps[(steps["file"] == chosen[name]) & (steps["n"] >= first) & (steps["n"] <= last)]
            rows[name] = mine.sort_values("n")
        pts = [transform_points(q, footprint) * MM_PER_M for v in rows.values()
               for q in v[["reached_x", "reached_y", "reached_theta"]].to_numpy(float) if np.isfinite(q).all()]
        if planned is not None and len(planned) > first:
            pts += [transform_points(q, footprint) * MM_PER_M for q in planned[first: last + 1]]
        allp = np.vstack(pts) if pts else np.array([[0.0, 0.0], [100.0, 100.0]])
        lo, hi = allp.min(axis=0) - 12.0, allp.max(axis=0) + 12.0
        for c, name in enumerate(exp.order):
            ax = axes[r, c]
            frame = frames.get((name, pname))
            if frame is not None and scenario is not None:
                # The sim camera sees past the map (camera.margin) by as much on every
                # side: the image's extent follows from its size, whatever made it.
                pad = (frame[0].shape[1] / scenario.camera.px_per_mm - scenario.real.width * MM_PER_M) / 2
                ax.imshow(frame[0], origin="lower", extent=(-pad, scenario.real.width * MM_PER_M + pad, -pad,
                                                            scenario.real.height * MM_PER_M + pad),
                          interpolation="nearest", zorder=0)
            if scenario is not None:
                for b in scenario.real.blocks:
                    poly = np.vstack([b.polygon, b.polygon[:1]]) * MM_PER_M
                    if frame is None:
                        ax.fill(*poly.T, color="#E9C9A0", lw=0, zorder=0)
                    ax.plot(*poly.T, color="#000000", lw=0.8, ls=(0, (3, 2)), zorder=1, path_effects=outline)
            if planned is not None:
                ax.plot(planned[:, 0] * MM_PER_M, planned[:, 1] * MM_PER_M, color="#333333", lw=0.7,
                        ls=(0, (1, 1.5)), zorder=2)
            mine = rows[name]
            poses = mine[["reached_x", "reached_y", "reached_theta"]].to_numpy(float)
            ns = mine["n"].to_numpy(int)
            ok = np.isfinite(poses).all(axis=1)
            poses, ns = poses[ok], ns[ok]
            if len(poses):
                ax.plot(poses[:, 0] * MM_PER_M, poses[:, 1] * MM_PER_M, color=colors[name], lw=0.6, alpha=0.8,
                        zorder=3)  # the reference point's trace: oscillation shows as a zig-zag
            shown_state = frame[2] if frame is not None else None
            pick = [i for i in range(len(ns)) if (ns[i] - first) % stride == 0 or ns[i] == shown_state]
            for j, i in enumerate(pick):
                xy = transform_points(poses[i], footprint) * MM_PER_M
                if ns[i] == shown_state:
                    ax.add_patch(Polygon(xy, closed=True, facecolor=colors[name], alpha=0.55, edgecolor="#000000",
                                         lw=1.0, zorder=5))
                else:
                    shade = 0.35 + 0.6 * j / max(1, len(pick) - 1)
                    ax.add_patch(Polygon(xy, closed=True, fill=False, edgecolor=colors[name], lw=1.1, alpha=shade,
                                         zorder=4, path_effects=outline))
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
            ax.set_aspect("equal", adjustable="box")
            ax.tick_params(labelsize=6)
            run = mine["run"].iloc[0] if len(mine) else "-"
            caption = f"{name} · {pname}\n" + (frame[1] if frame is not None else f"run {run}, no camera frame")
            ax.set_title(caption, fontsize=7, color=colors[name] if colors[name] != OKABE_ITO["yellow"] else "#000000")
            if r == nrow - 1:
                ax.set_xlabel("x (mm)", fontsize=7)
            if c == 0:
                ax.set_ylabel("y (mm)", fontsize=7)
    handles = [Line2D([], [], color="#000000", lw=0.8, ls=(0, (3, 2)), path_effects=outline),
               Patch(facecolor="#E69F00", edgecolor="none"),
               Line2D([], [], color="#333333", lw=0.7, ls=(0, (1, 1.5))),
               Patch(facecolor="none", edgecolor="#555555", lw=1.1),
               Patch(facecolor="#888888", alpha=0.55, edgecolor="#000000")]
    labels = ["undeformed foam", "deformed foam (camera)", "planned path", "footprint, every few states (darker: later)",
              "footprint at the frame's state"]
    fig.legend(handles, labels, loc="outside lower center", ncol=5 if ncol >= 4 else 3 if ncol >= 2 else 1,
               fontsize=7, frameon=False, handlelength=1.8)
    fig.suptitle("Fig. 2 — the median-cost run of each controller in each passage, over the camera frame "
                 "at the passage's worst state" if ncol >= 3 else "Fig. 2 — median-cost run per controller,\n"
                 "camera frame at the passage's worst state", fontsize=8)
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


