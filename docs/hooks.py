"""MkDocs hook: the scenario reference page is generated from the scenario JSON Schema,
so it cannot drift from the code (every key, its type, default, unit and description)."""

from __future__ import annotations

import json
from typing import Any

from mkdocs.structure.files import File


def _type(schema: dict[str, Any]) -> str:
    if "enum" in schema:
        return " | ".join(json.dumps(v) for v in schema["enum"])
    if "const" in schema:
        return json.dumps(schema["const"])
    if "anyOf" in schema:
        return " or ".join(_type(s) for s in schema["anyOf"])
    if schema.get("type") == "array":
        if "prefixItems" in schema:
            return "[" + ", ".join(_type(s) for s in schema["prefixItems"]) + "]"
        return f"list of {_type(schema.get('items', {}))}"
    return str(schema.get("type", "any"))


def _rows(schema: dict[str, Any], prefix: str) -> list[str]:
    rows = []
    for name, prop in schema.get("properties", {}).items():
        key = f"{prefix}{name}"
        default = f"`{json.dumps(prop['default'])}`" if "default" in prop else ""
        desc = " ".join(str(prop.get("description", "")).split()).replace("|", "\\|")
        rows.append(f"| `{key}` | {_type(prop).replace('|', '/')} | {default} | {desc} |")
        if prop.get("type") == "object" and "properties" in prop:
            rows += _rows(prop, f"{key}.")
        items = prop.get("items", {})
        if isinstance(items, dict) and "properties" in items:
            rows += _rows(items, f"{key}[].")
        for alt in items.get("oneOf", []) if isinstance(items, dict) else []:
            op = alt.get("properties", {}).get("op", {}).get("const", "?")
            rows += _rows(alt, f"{key}[op={op}].")
        extra = prop.get("additionalProperties")
        if isinstance(extra, dict) and "properties" in extra:
            rows += _rows(extra, f"{key}.<name>.")
    return rows


def scenario_reference() -> str:
    from grc.backends import scenario_schema

    schema = scenario_schema()
    lines = [
        "# Scenario reference",
        "",
        "Every key of a scenario file, generated from the scenario's JSON Schema "
        "(`grc scenarios schema`). Units are SI: metres, seconds, radians; costs in mm². "
        "`grc scenarios show FILE --explain` prints the same for one file's values.",
        "",
        "| key | type | default | description |",
        "| --- | --- | --- | --- |",
        *_rows(schema, ""),
        "",
    ]
    return "\n".join(lines)


def on_files(files, config):
    files.append(File.generated(config, "reference/scenario.md", content=scenario_reference()))
    return files
