"""Every error grc raises on purpose, under one root, so the CLI can map them to exit codes.

``GrcError`` (exit 1: a failure) and its subclasses; those with ``exit_code = 2`` are bad
usage or bad input, after which nothing has been written. ``grc.core.settings.FieldError``
(a wrong settings value, exit 2) is a ``GrcError`` too.
"""

from __future__ import annotations


class GrcError(Exception):
    """Base of every deliberate grc error. The CLI prints its message, never a traceback."""

    exit_code = 1


class ScenarioError(GrcError):
    """A scenario file is unreadable or invalid. Names the file and the field path."""

    exit_code = 2

    def __init__(self, source: str, field: str, problem: str):
        self.source = source
        self.field = field
        self.problem = problem
        where = f"{source}: {field}" if field else source
        super().__init__(f"{where}: {problem}")


class PlanningError(GrcError):
    """The planner found no path, or was asked something impossible."""


class BackendError(GrcError):
    """A backend failed: the simulation exploded, the robot did not answer, frames went stale."""


class LogError(GrcError):
    """A log file is missing, truncated beyond recovery, or breaks the log contract."""


class UsageError(GrcError):
    """Bad usage: exit status 2, nothing written."""

    exit_code = 2


class PerceptionError(GrcError):
    """Perception cannot go on: calibration failed, colours are not separable, or a frame
    does not match the calibration."""


class ReportInputError(GrcError):
    """Bad input for ``grc report`` / ``grc check``: no logs, an unreadable folder, a mix
    of experiments. Exit status 2 (nothing is written)."""

    exit_code = 2


class BaselineError(GrcError):
    """The baseline file is missing, unreadable or not a grc baseline. Exit status 2."""

    exit_code = 2


class LogInputError(LogError):
    """A log path that may not be used as asked: not a regular file (a FIFO, a device), or
    a recovery target that exists or is the input. Exit status 2 (nothing is written)."""

    exit_code = 2


class OutputError(GrcError):
    """An output cannot be written: a read-only or full disk, a path that is a file.
    Nothing partial is left behind (exit 1; a path that cannot be a folder is exit 2)."""


class BusyError(GrcError):
    """Another live grc process is writing the same experiment folder (its lock names it)."""
