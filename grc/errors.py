"""One root for every error grc raises on purpose, so the CLI can map them to exit codes."""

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
