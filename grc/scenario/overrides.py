"""Overrides: ``--set KEY=VALUE`` edits of a scenario's data before it is validated.

``KEY`` is a dotted path with list indices into the scenario as written
(``perception.influence``, ``experiment.controllers[2].alpha``, ``perturbations[3].by``);
``VALUE`` is parsed as YAML (``0.005``, ``true``, ``[0.01, 0]``). The edited data is
validated exactly like a file, so a wrong key or value is refused naming its path.
Missing mappings on the way are created (``perception`` need not be in the file);
list items must exist. The applied overrides are recorded in the resolved scenario under
``overrides`` (a mapping ``path -> value``), and only when there are any, so a scenario
without overrides keeps its sha256.
"""

from __future__ import annotations

import copy
import re
from typing import Any

import yaml

from grc.core.settings import FieldError
from grc.scenario import limits
from grc.scenario.yaml_loader import StrictLoader

_PATH = re.compile(r"[A-Za-z_]\w*(?:\.[A-Za-z_]\w*|\[\d+\])*")
_TOKEN = re.compile(r"([A-Za-z_]\w*)|\[(\d+)\]")
MAX_OVERRIDES = 64  # keys per command (a sweep's grid is bounded by the executions limit)


def parse_path(path: str) -> tuple[str | int, ...]:
    """``"a.b[2].c"`` -> ``("a", "b", 2, "c")``; raises ``FieldError`` for a malformed path.

    >>> parse_path("experiment.controllers[2].alpha")
    ('experiment', 'controllers', 2, 'alpha')
    """
    if not _PATH.fullmatch(path):
        raise FieldError(path[:60] or "(empty)", "not a key path like perception.influence or perturbations[3].by")
    return tuple(name if name else int(index) for name, index in _TOKEN.findall(path))


def dotted(parts: tuple[str | int, ...]) -> str:
    """The canonical spelling of a parsed path (``a.b[2].c``)."""
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out


def parse_value(text: str, where: str) -> Any:
    """A ``--set`` value as YAML (``0.005`` -> float, ``abc`` -> str), bounded like a file."""
    try:
        limits.check_yaml(text)
        return yaml.load(text, Loader=StrictLoader) if text.strip() else ""  # noqa: S506 - a SafeLoader
    except (ValueError, yaml.YAMLError) as e:
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise FieldError(where, f"value {text[:40]!r} is not valid YAML: {problem}") from None


def parse_assignment(text: str) -> tuple[str, Any]:
    """``"KEY=VALUE"`` -> (canonical key path, parsed value)."""
    key, sep, value = text.partition("=")
    if not sep:
        raise FieldError(text[:60] or "(empty)", "an override is KEY=VALUE, e.g. perception.influence=0.005")
    path = dotted(parse_path(key.strip()))
    return path, parse_value(value, path)


def apply(data: Any, overrides: dict[str, Any]) -> Any:
    """A deep copy of scenario ``data`` with ``overrides`` (path -> value) applied, and
    recorded under ``overrides`` (merged after any already recorded)."""
    if not overrides:
        return data
    if len(overrides) > MAX_OVERRIDES:
        raise FieldError("overrides", f"at most {MAX_OVERRIDES} --set keys")
    if not isinstance(data, dict):
        return data  # the loader refuses it with its own message
    recorded = data.get("overrides")
    if recorded is not None and not isinstance(recorded, dict):  # a file's own, wrong: its message, not a crash
        raise FieldError("overrides", f"expected a mapping, got {type(recorded).__name__}")
    data = copy.deepcopy(data)
    for path, value in overrides.items():
        parts = parse_path(path)
        if parts[0] == "overrides":  # the record of what was set: setting it forges the record, and a
            raise FieldError(path, "is grc's record of the --set values; it cannot be set")  # resume replays it
        node: Any = data
        for i, (key, nxt) in enumerate(zip(parts, parts[1:] + (None,))):
            here = dotted(parts[: i + 1])
            last = nxt is None
            if isinstance(key, int):
                if not isinstance(node, list):
                    raise FieldError(dotted(parts[:i]), "is not a list; cannot index it")
                if key >= len(node):
                    raise FieldError(here, f"no such item (the list has {len(node)})")
            elif not isinstance(node, dict):
                raise FieldError(dotted(parts[:i]), f"is not a mapping; cannot set {key!r} in it")
            if last:
                node[key] = value
            else:
                if isinstance(key, str) and node.get(key) is None:
                    if not isinstance(nxt, str):  # an empty list made here has no item to set
                        raise FieldError(here, "is not in the scenario, so it has no items to set")
                    node[key] = {}
                node = node[key]
    recorded = dict(data.get("overrides") or {})
    recorded.update(overrides)
    data["overrides"] = recorded
    return data
