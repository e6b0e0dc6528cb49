"""``grc scenarios show --explain``: every key of a resolved scenario with its value and
its description (units included), from the JSON Schema the dataclasses' field docs make."""

from __future__ import annotations

from typing import Any, Iterator


def _choose(schema: dict, value: Any) -> dict:
    """The branch of a ``oneOf``/``anyOf`` that fits ``value`` (a perturbation by its op)."""
    for key in ("oneOf", "anyOf"):
        for option in schema.get(key, ()):
            op = option.get("properties", {}).get("op", {}).get("const")
            if isinstance(value, dict) and op is not None and value.get("op") == op:
                return option
            if op is None and option.get("type") == ("object" if isinstance(value, dict) else
                                                      "array" if isinstance(value, list) else option.get("type")):
                return option
    return schema


def explain(value: Any, schema: dict, path: str = "", description: str = "") -> Iterator[tuple[str, Any, str]]:
    """(dotted path, value, description) for every leaf of ``value`` under ``schema``.

    A list of mappings (blocks, controllers, perturbations) is walked item by item;
    other lists (poses, polygons) are one leaf.
    """
    schema = _choose(schema, value)
    description = schema.get("description", description) if not path.endswith("]") else description
    if isinstance(value, dict) and value:
        props = schema.get("properties", {})
        extra = schema.get("additionalProperties")
        for k, v in value.items():
            sub = props.get(k) or (extra if isinstance(extra, dict) else {})
            yield from explain(v, sub, f"{path}.{k}" if path else str(k), sub.get("description", ""))
    elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
        items = schema.get("items", {})
        for i, v in enumerate(value):
            yield from explain(v, items, f"{path}[{i}]", description)
    else:
        yield path, value, description
