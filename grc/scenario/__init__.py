"""The scenario stage: YAML scenario files -> validated ``Scenario`` values.

``spec`` holds the dataclasses (the YAML shape and the validated scenario), ``load`` the
safe YAML reading, validation and the search path (./scenarios, then the shipped ones).
Backends are not known here: the loader is given their settings classes; use
``grc.backends.load_scenario`` for a scenario with the registered backends.
"""

from grc.scenario.load import (
    available,
    build,
    from_data,
    json_schema,
    load,
    parse_yaml,
    resolve_path,
    scenario_dirs,
    shipped_dir,
)
from grc.scenario.spec import (
    PAPER_FOOTPRINT,
    BackendSpec,
    CameraSpec,
    Passage,
    PlannerSettings,
    Robot,
    Scenario,
    ScenarioSpec,
)

__all__ = [
    "PAPER_FOOTPRINT", "BackendSpec", "CameraSpec", "Passage", "PlannerSettings", "Robot", "Scenario",
    "ScenarioSpec", "available", "build", "from_data", "json_schema", "load", "parse_yaml", "resolve_path",
    "scenario_dirs", "shipped_dir",
]
