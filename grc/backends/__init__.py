"""The Backend contract: what the executor needs from a simulated or real test bed.

A backend owns a robot that holds the L-shaped body and a top-down camera over the
foam. The executor sees it only through this contract, so the same control and
perception code drives the sim and the PR2.

- ``reset(seed) -> Frame``: put the environment at rest with the robot at the start
  pose, reseed every random source from ``seed``, and return the first frame.
- ``capture() -> Frame``: the current camera frame and measured pose.
- ``move_to(pose) -> ndarray``: move the robot to ``pose`` (``[x, y, theta]``, metres
  and radians), let the environment settle, and return the measured pose reached.
- ``close()``: release everything; the robot is left holding still.

Backends are found by name (``make_backend``); their modules, and heavy libraries such
as pymunk or roslibpy, are imported only when that backend is made. Each backend
validates its own scenario section (``backend.<name>``) with a settings dataclass that
imports nothing heavy; ``load_scenario`` loads a scenario with every registered one.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from grc import scenario as _scenario
from grc.backends.pr2.settings import PR2Settings
from grc.backends.sim.settings import SimSettings
from grc.core.errors import BackendError, ScenarioError
from grc.core.frame import Calibration, Frame
from grc.core.settings import FieldError, with_overrides
from grc.scenario import Scenario


@runtime_checkable
class Backend(Protocol):
    """The contract above. ``calibration`` maps plane metres to image pixels."""

    name: str
    calibration: Calibration

    def reset(self, seed: int) -> Frame: ...

    def capture(self) -> Frame: ...

    def move_to(self, pose: np.ndarray) -> np.ndarray: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class Registration:
    """A backend by name: ``factory`` is ``"module:Class"``, imported only when the backend
    is made (it takes ``(scenario, **options)``); ``settings`` validates ``backend.<name>``."""

    factory: str
    settings: type


# The one list of backends: scenario validation, the schema and the CLI read it from here.
REGISTRY: dict[str, Registration] = {
    "sim": Registration("grc.backends.sim.backend:SimBackend", SimSettings),
    "pr2": Registration("grc.backends.pr2.backend:PR2Backend", PR2Settings),
}
SETTINGS: dict[str, type] = {name: r.settings for name, r in REGISTRY.items()}


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate the scenario at ``path`` with every registered backend's settings."""
    return _scenario.load(path, SETTINGS)


def scenario_from_data(data: Any, source: str = "<scenario>") -> Scenario:
    """Validate plain data (as parsed from YAML) into a ``Scenario`` (``grc.scenario.from_data``)."""
    return _scenario.from_data(data, SETTINGS, source)


def scenario_schema() -> dict:
    """The JSON Schema of scenario files, with every registered backend's section."""
    return _scenario.json_schema(SETTINGS)


def backend_settings(scenario: Scenario, name: str, options: dict[str, Any]) -> Any:
    """The scenario's ``backend.<name>`` settings with ``options`` overriding fields (as
    ``make_backend`` passes them); a bad option is a ``BackendError`` naming it."""
    try:
        return with_overrides(scenario.backend.of(name), options, f"backend.{name}")
    except FieldError as e:
        raise BackendError(f"{name} settings: {e}") from None


def check_backend_fits(scenario: Scenario, name: str) -> None:
    """Refuse, as the loader would (``ScenarioError``: exit 2, the field and the file), a
    scenario that backend ``name``, chosen after loading (``grc run --backend``), cannot
    run as written: a camera margin for a backend whose camera is real."""
    if scenario.camera.margin and not getattr(SETTINGS.get(name), "RENDERED_CAMERA", True):
        raise ScenarioError(scenario.source, "camera.margin",
                            f"is a setting of the sim's rendered camera; backend {name!r} has a real camera "
                            "(its view is where it is mounted): remove camera.margin")


def make_backend(name: str, scenario: Scenario, **options: Any) -> Backend:
    """Instantiate the backend registered as ``name`` for ``scenario``."""
    try:
        target = REGISTRY[name].factory
    except KeyError:
        raise BackendError(f"unknown backend {name!r} (known: {', '.join(REGISTRY)})") from None
    module_name, attr = target.split(":")
    module = importlib.import_module(module_name)
    return getattr(module, attr)(scenario, **options)
