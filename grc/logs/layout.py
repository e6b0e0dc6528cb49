"""Where run logs live and what their names mean::

    <out>/<scenario>/<controller>/run-NNN.mcap       complete (has /grc/summary)
    <out>/<scenario>/<controller>/run-NNN.mcap.part  being written, or left by a crash

A final-named file is a complete log: the writer renames ``.part`` only once it holds
``/grc/summary`` and its footer.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from grc.core.errors import LogError
from grc.logs import channels as ch
from grc.logs import mcapio
from grc.logs.mcapio import Source

PART_SUFFIX = ".part"
RUN_GLOB = "run-*.mcap"
RUN_NAME = re.compile(r"^run-(\d+)\.mcap(\.part)?$")


def run_path(out: str | os.PathLike[str], scenario: str, controller: str, run: int) -> Path:
    """Final path of one execution's log: ``<out>/<scenario>/<controller>/run-NNN.mcap``.

    Parameters
    ----------
    out : path
        Output folder (``logs`` by default in the CLI).
    scenario, controller : str
        Scenario and controller names; one path component each.
    run : int
        Repetition index (>= 0), zero-padded to three digits.

    >>> run_path("logs", "paper", "grc1", 7).as_posix()
    'logs/paper/grc1/run-007.mcap'
    """
    for label, name in (("scenario", scenario), ("controller", controller)):
        if not isinstance(name, str) or not name or name in (".", "..") or "/" in name or "\\" in name:
            raise LogError(f"invalid {label} name for a log path: {name!r}")
    if isinstance(run, bool) or not isinstance(run, (int, np.integer)) or run < 0:
        raise LogError(f"invalid run index for a log path: {run!r} (an integer >= 0)")
    return Path(out) / scenario / controller / f"run-{int(run):03d}.mcap"


def part_path(path: str | os.PathLike[str]) -> Path:
    """The temporary name a log is written under: ``run-NNN.mcap.part``.

    Parameters
    ----------
    path : path
        A final log path (a ``.part`` path is returned unchanged).
    """
    path = Path(path)
    return path if path.name.endswith(PART_SUFFIX) else path.with_name(path.name + PART_SUFFIX)


def is_complete(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a complete run log: final-named, present, holding a summary.

    Parameters
    ----------
    path : path
        A log path, typically ``run_path(...)``. Unreadable files count as incomplete.
    """
    path = Path(path)
    if path.name.endswith(PART_SUFFIX) or not path.is_file():
        return False
    try:
        with mcapio.opened(path) as (stream, name):
            found = mcapio.raw(stream, name, (ch.SUMMARY,))
        return any(mcapio.decode(m, t, name) is not None for t, m in found.messages if t == ch.SUMMARY)
    except LogError:
        return False


def completed_runs(out: str | os.PathLike[str]) -> set[Path]:
    """Every complete run log under ``out`` (recursively), for resuming.

    Parameters
    ----------
    out : path
        Output folder. The paths returned are joined onto ``out`` as given, so they
        compare equal to ``run_path(out, ...)``: skip a run when
        ``run_path(out, s, c, r) in completed_runs(out)``.
    """
    out = Path(out)
    if not out.is_dir():
        return set()
    return {p for p in out.rglob(RUN_GLOB) if is_complete(p)}


def log_files(source: Source, include_partial: bool) -> list[Source]:
    """The logs ``source`` names: itself (a file or stream) or every run log under a folder."""
    if not isinstance(source, (str, os.PathLike)):
        return [source]
    path = Path(source)
    if path.is_dir():
        found = list(path.rglob(RUN_GLOB))
        if include_partial:
            found += list(path.rglob(RUN_GLOB + PART_SUFFIX))
        return sorted(found)
    if not os.path.lexists(path):
        raise LogError(f"{path}: no such log file or folder")
    return [mcapio.regular_file(path)]  # a FIFO or device is refused here, never opened


def identity_from_path(file: str | None) -> dict[str, Any]:
    """``run``, ``controller``, ``scenario`` guessed from a log path (``{}`` if not a run name)."""
    if not file:
        return {}
    path = Path(file)
    match = RUN_NAME.match(path.name)
    if not match:
        return {}
    return {"run": int(match.group(1)), "controller": path.parent.name or None,
            "scenario": path.parent.parent.name or None}
