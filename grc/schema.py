"""JSON Schema from settings dataclasses, so editors can autocomplete scenario files."""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any


def type_schema(tp: Any) -> dict:
    """JSON Schema of one type annotation as ``grc.config.coerce`` accepts it."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        return {"anyOf": [type_schema(a) for a in args]}
    if origin is typing.Literal:
        return {"enum": list(args)}
    if origin in (tuple, list):
        if origin is tuple and args and args[-1] is not Ellipsis:
            return {"type": "array", "prefixItems": [type_schema(a) for a in args],
                    "minItems": len(args), "maxItems": len(args)}
        return {"type": "array", "items": type_schema(args[0]) if args else {}}
    if dataclasses.is_dataclass(tp):
        return dataclass_schema(tp)
    simple = {float: {"type": "number"}, int: {"type": "integer"}, bool: {"type": "boolean"},
              str: {"type": "string"}, type(None): {"type": "null"}, dict: {"type": "object"}}
    return dict(simple.get(tp, {}))


def dataclass_schema(cls: type, overrides: dict | None = None, extra: dict | None = None) -> dict:
    """Schema of a dataclass: its fields, their defaults, required ones, no other keys.

    ``overrides`` maps dotted field paths to schemas that replace the derived ones.
    """
    overrides = overrides or {}
    hints = typing.get_type_hints(cls)
    props: dict[str, Any] = dict(extra or {})
    required = []
    for f in dataclasses.fields(cls):
        nested = {k.split(".", 1)[1]: v for k, v in overrides.items() if k.startswith(f"{f.name}.")}
        if f.name in overrides:
            s = dict(overrides[f.name])
        elif nested and dataclasses.is_dataclass(hints[f.name]):
            s = dataclass_schema(hints[f.name], nested)
        else:
            s = type_schema(hints[f.name])
        if f.default is not dataclasses.MISSING and not isinstance(f.default, (tuple, dict)) or (
            isinstance(f.default, tuple) and f.default and not isinstance(f.default[0], dict)
        ):
            s["default"] = list(f.default) if isinstance(f.default, tuple) else f.default
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            required.append(f.name)
        props[f.name] = s
    schema = {"type": "object", "properties": props, "additionalProperties": False}
    if cls.__doc__ and not cls.__doc__.startswith(cls.__name__ + "("):
        schema["description"] = " ".join(cls.__doc__.split())
    if required:
        schema["required"] = required
    return schema
