"""Sweeps: one experiment per point of a grid of scenario overrides.

``grc sweep SCENARIO --set KEY=V1,V2 [--set KEY2=...]`` runs the cartesian product of the
values. Each point is an ordinary experiment folder, exactly what ``grc run --out
DIR/<point> --set ...`` makes, named by the swept values (``perception.influence-0.005``);
``DIR/sweep.json`` lists them for ``grc report`` (HELPERS.md interface 5)::

    {"scenario": "paper", "keys": ["perception.influence"], "runs": 5,
     "points": [{"name": "perception.influence-0.001", "values": {"perception.influence": 0.001},
                 "experiment": "perception.influence-0.001/paper"}, ...],
     "options": {"runs": 5, "controllers": null, "seed": null, "backend": null, "camera_every": 10,
                 "timeout": 600.0}}

``options`` (what the sweep was started with; null: each point's scenario decides) lets
``--resume`` run a point the sweep never reached the way the sweep would have.
"""

from __future__ import annotations

import itertools
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from grc.core.errors import UsageError
from grc.core.settings import FieldError
from grc.scenario import limits
from grc.scenario import overrides as ov

SWEEP_JSON = "sweep.json"
_POINT_NAME = re.compile(r"[A-Za-z0-9_+][A-Za-z0-9._+-]*")  # what points() makes: one folder, never . or ..


@dataclass(frozen=True)
class Point:
    """One point of the grid: its folder ``name`` and its override ``values`` (path -> value)."""

    name: str
    values: dict[str, Any]


def split_values(text: str) -> list[str]:
    """``"0.1,[1, 2],x"`` -> ``["0.1", "[1, 2]", "x"]``: commas inside brackets stay.

    >>> split_values("0.001,0.002,[0, 0.01]")
    ['0.001', '0.002', '[0, 0.01]']
    """
    parts, depth, current = [], 0, ""
    for ch in text:
        depth += ch in "[{"
        depth -= ch in "]}"
        if ch == "," and depth == 0:
            parts.append(current)
            current = ""
        else:
            current += ch
    parts.append(current)
    return [p.strip() for p in parts]


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._+-]+", "-", text).strip("-.") or "x"


def parse_grid(assignments: tuple[str, ...]) -> dict[str, list[tuple[str, Any]]]:
    """``("K=V1,V2", ...)`` -> ``{K: [(text, value), ...]}`` in the order given. FieldError if bad."""
    grid: dict[str, list[tuple[str, Any]]] = {}
    for a in assignments:
        key, sep, values = a.partition("=")
        if not sep:
            raise FieldError(a[:60] or "(empty)", "a sweep axis is KEY=V1,V2,..., e.g. perception.influence=0.001,0.01")
        path = ov.dotted(ov.parse_path(key.strip()))
        if path in grid:
            raise FieldError(path, "given twice; list all its values in one --set")
        texts = split_values(values)
        grid[path] = [(t, ov.parse_value(t, path)) for t in texts]
        seen: dict[str, str] = {}
        for t, v in grid[path]:
            twin = seen.get(_same_value(v))
            if twin is not None:  # an earlier value equal to this one: the point would run twice
                also = "" if twin == t else f" (also as {twin!r})"
                raise FieldError(path, f"value {t!r} is given twice{also}; list each value once")
            seen[_same_value(v)] = t
    size = 1
    for values in grid.values():
        size *= len(values)
    if size > limits.MAX_SWEEP_POINTS:  # before the product is built: 1000^3 points filled the memory
        raise FieldError(", ".join(grid), f"the grid has {size:,} points ({' x '.join(str(len(v)) for v in grid.values())}), "
                         f"more than {limits.MAX_SWEEP_POINTS:,} (limits.MAX_SWEEP_POINTS)")
    return grid


def _same_value(value: Any) -> str:
    """A key equal for values that make the same scenario: 1, 1.0 and 1e0 alike (not True),
    0 and -0.0 alike, at any depth of a list or mapping ([0, 1] and [0.0, 1e0])."""
    return json.dumps(_numbers_as_floats(value), sort_keys=True, default=str)


def _numbers_as_floats(value: Any) -> Any:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return {"number": repr(float(value) + 0.0)}  # + 0.0: -0.0 is 0.0
    if isinstance(value, (list, tuple)):
        return [_numbers_as_floats(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _numbers_as_floats(v) for k, v in value.items()}
    return value


def points(grid: dict[str, list[tuple[str, Any]]]) -> list[Point]:
    """The cartesian product, each named by the values of the keys that vary (or all)."""
    varying = [k for k, vs in grid.items() if len(vs) > 1] or list(grid)
    out, seen = [], set()
    for combo in itertools.product(*grid.values()):
        texts = dict(zip(grid, (t for t, _ in combo)))
        name = "_".join(f"{_safe(k)}-{_safe(texts[k])}" for k in varying)[: limits.MAX_NAME * 2]
        base, i = name, 1
        while name in seen:  # two values that read alike once made safe
            i += 1
            name = f"{base}-{i}"
        seen.add(name)
        out.append(Point(name, dict(zip(grid, (v for _, v in combo)))))
    return out


def same_points(a: list[Point], b: list[Point]) -> bool:
    """Whether two grids have the same points (values compared as ``parse_grid`` does:
    0.1, 0.10 and 1e-1 alike), in any order and whatever their names."""
    def key(p: Point) -> str:
        return json.dumps({k: _same_value(v) for k, v in p.values.items()}, sort_keys=True)

    return sorted(map(key, a)) == sorted(map(key, b))


OPTION_TYPES = {"runs": int, "controllers": list, "seed": int, "backend": str, "camera_every": int,
                "timeout": (int, float)}


def sweep_record(scenario: str, keys: list[str], runs: int, pts: list[Point],
                 options: dict[str, Any] | None = None, names: list[str] | None = None) -> dict[str, Any]:
    """The content of ``sweep.json`` (HELPERS.md interface 5); ``options``: what the
    sweep was started with (``OPTION_TYPES``; None where each point's scenario decides),
    so that ``--resume`` runs a point the sweep never reached as it would have run;
    ``names``: each point's scenario name (default ``scenario``), which differ when the
    sweep's axis is ``name`` itself."""
    names = names or [scenario] * len(pts)
    record = {"scenario": scenario, "keys": keys, "runs": runs,
              "points": [{"name": p.name, "values": p.values, "experiment": f"{p.name}/{n}"}
                         for p, n in zip(pts, names)]}
    if options is not None:
        record["options"] = options
    return record


def recorded_options(out: Path) -> dict[str, Any] | None:
    """The ``options`` of ``out/sweep.json``, or None for a record without them (an older
    grc's). ``UsageError`` for options of the wrong type: guessing would resume another sweep."""
    path = Path(out) / SWEEP_JSON
    try:
        options = json.loads(path.read_text()).get("options")
    except (OSError, ValueError, AttributeError, RecursionError):
        return None
    if options is None:
        return None
    ok = isinstance(options, dict) and set(options) == set(OPTION_TYPES) and all(
        v is None or (isinstance(v, OPTION_TYPES[k]) and not isinstance(v, bool)) for k, v in options.items())
    if not ok or not all(isinstance(c, str) for c in options.get("controllers") or []):
        raise UsageError(f"{path}: \"options\" is not what grc sweep records; not resumed (fix or remove the file)")
    return options


def check_same_sweep(out: Path, record: dict[str, Any]) -> None:
    """Refuse to write ``record`` over another sweep's ``sweep.json`` in ``out`` (another
    scenario, other keys or points): the other sweep's report would silently lose them."""
    path = Path(out) / SWEEP_JSON
    if not path.exists():
        return
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError, RecursionError):
        raise UsageError(f"{path} exists and cannot be read; move it away or use another --out") from None
    same = isinstance(old, dict) and all(old.get(k) == record[k] for k in ("scenario", "keys", "points"))
    if not same:
        raise UsageError(f"{out} holds another sweep ({old.get('scenario') if isinstance(old, dict) else '?'}: "
                         f"{', '.join(map(str, old.get('keys', []))) if isinstance(old, dict) else '?'}); "
                         "use another --out")


def recorded_grid(out: Path) -> tuple[list[Point], int]:
    """The points and runs of the sweep recorded in ``out/sweep.json`` (for ``--resume``).

    The file is checked as input: each point's name must be one folder name as
    ``points`` makes them (a name ``../x`` or ``/x`` would resume a point outside ``out``),
    names are distinct, and ``runs`` is a whole number in 1..``limits.MAX_RUNS`` (``-3``
    resumed nothing and said so with exit 0). ``UsageError`` (exit 2) otherwise."""
    path = Path(out) / SWEEP_JSON
    try:
        data = json.loads(path.read_text())
        pts = [Point(p["name"], dict(p["values"])) for p in data["points"]]
        runs = data["runs"]
    except (OSError, ValueError, KeyError, TypeError, RecursionError):
        raise UsageError(f"nothing to resume in {out} (no readable {SWEEP_JSON})") from None
    for i, p in enumerate(pts):
        if not (isinstance(p.name, str) and _POINT_NAME.fullmatch(p.name) and len(p.name) <= 255):
            raise UsageError(f"{path}: points[{i}].name {str(p.name)[:80]!r} is not a folder name grc makes; "
                             "not resumed (fix or remove the file)")
    if len({p.name for p in pts}) != len(pts):
        raise UsageError(f"{path}: two points share a name; not resumed (fix or remove the file)")
    if not (isinstance(runs, int) and not isinstance(runs, bool) and 1 <= runs <= limits.MAX_RUNS):
        raise UsageError(f"{path}: runs must be a whole number from 1 to {limits.MAX_RUNS}, got {runs!r}; "
                         "not resumed")
    return pts, runs
