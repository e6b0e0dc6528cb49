"""Pictures of a scenario and its plan, for `grc plan --png` (matplotlib inside the functions)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Sequence

import numpy as np

from grc.core.errors import OutputError
from grc.core.geometry import transform_points


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _save(plt, fig, path: Path) -> Path:
    """Save ``fig`` at ``path`` whole or not at all (a temporary file, then rename), and close it."""
    tmp, made = path, False
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        # a new unique name (mkstemp: O_EXCL, no link followed), never a file that was there
        fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".writing", dir=path.parent)
        tmp, made = Path(name), True
        os.fchmod(fd, 0o666 & ~_umask())
        with open(fd, "wb") as f:
            fig.savefig(f, dpi=130, bbox_inches="tight", format=path.suffix[1:].lower() or "png")
        os.replace(tmp, path)
        made = False
    except OSError as err:  # a full or read-only disk: one line, not PIL's traceback
        raise OutputError(f"cannot write {path}: {err.strerror or err}") from None
    finally:
        plt.close(fig)
        if made:
            tmp.unlink(missing_ok=True)
    return path


def draw_world(ax, world, *, face="#f4a261", edge="#b5651d", alpha=0.8, label=None) -> None:
    """Blocks of ``world`` as filled polygons; rigid ones in grey."""
    from matplotlib.patches import Polygon

    for i, b in enumerate(world.blocks):
        rigid = world.material_of(b).rigid
        ax.add_patch(Polygon(b.polygon * 1e3, closed=True, facecolor="#888888" if rigid else face,
                             edgecolor=edge, alpha=alpha, lw=0.8, label=label if i == 0 else None))
    ax.set_xlim(0, world.width * 1e3)
    ax.set_ylim(0, world.height * 1e3)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")


def draw_robot(ax, footprint, pose, **kw) -> None:
    from matplotlib.patches import Polygon

    ax.add_patch(Polygon(transform_points(pose, footprint) * 1e3, closed=True, fill=False, **kw))


def plan_figure(scenario, plan, path: Path) -> Path:
    """The planned path over the model (filled) and the real world (outlined)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5, 6.5))
    draw_world(ax, scenario.model, label="model foam")
    for i, b in enumerate(scenario.real.blocks):
        ax.plot(*np.vstack([b.polygon, b.polygon[:1]]).T * 1e3, color="#264653", lw=0.8,
                label="real foam" if i == 0 else None)
    for p in scenario.passages:
        x0, y0, x1, y1 = np.asarray(p.region) * 1e3
        ax.axhspan(y0, y1, color="#e9c46a", alpha=0.15, lw=0)
        ax.text(x1 - 3, y1 - 3, p.name, ha="right", va="top", fontsize=7, color="#6c584c")
    xy = plan.states[:, :2] * 1e3
    ax.plot(xy[:, 0], xy[:, 1], color="#0072B2", lw=1.2, label="planned path")
    for pose in plan.states[:: max(1, len(plan.states) // 12)]:
        draw_robot(ax, scenario.robot.footprint, pose, edgecolor="#0072B2", lw=0.6, alpha=0.6)
    ax.set_title(f"{scenario.name}: {len(plan.states)} states, planned cost {plan.cost:.0f} mm²", fontsize=9)
    ax.legend(loc="lower left", fontsize=7)
    return _save(plt, fig, Path(path))


def pareto_figure(scenario, front: Sequence, path: Path) -> Path:
    """Length vs planned cost of the distinct paths of a Pareto sweep."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot([p.length for p in front], [p.cost for p in front], "o-", color="#0072B2")
    for p in front:
        ax.annotate(f"w={p.w:.2f}", (p.length, p.cost), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set_xlabel("path length (cells)")
    ax.set_ylabel("planned cost (mm²)")
    ax.set_title(f"{scenario.name}: Pareto front of the lattice planner", fontsize=9)
    return _save(plt, fig, Path(path))
