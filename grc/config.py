"""Typed settings from plain mappings: the one place that turns YAML dicts into dataclasses.

Every settings dataclass in grc (controller, sim, pr2, camera...) is a frozen dataclass
with defaults. ``from_mapping`` refuses unknown keys and wrong types, and a dataclass's
``__post_init__`` refuses impossible values by raising ``FieldError``. The scenario
loader prefixes the field path and names the file.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

T = TypeVar("T")


class FieldError(ValueError):
    """A settings value is wrong. ``field`` is a dotted path relative to the mapping."""

    def __init__(self, field: str, problem: str):
        self.field = field
        self.problem = problem
        super().__init__(f"{field}: {problem}")


def require(condition: bool, field: str, problem: str) -> None:
    """Raise ``FieldError(field, problem)`` unless ``condition`` holds."""
    if not condition:
        raise FieldError(field, problem)


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp).replace("typing.", ""))


def coerce(value: Any, tp: Any, field: str) -> Any:
    """Check ``value`` against annotation ``tp``; ints are accepted for floats, tuples from lists."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for option in args:
            if option is type(None):
                continue
            try:
                return coerce(value, option, field)
            except FieldError as e:
                errors.append(e.problem)
        raise FieldError(field, f"expected {' or '.join(_type_name(a) for a in args)}, got {value!r}")
    if origin is typing.Literal:
        if value in args:
            return value
        raise FieldError(field, f"must be one of {', '.join(map(repr, args))}, got {value!r}")
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise FieldError(field, f"expected a list, got {type(value).__name__}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise FieldError(field, f"expected {len(args)} items, got {len(value)}")
            return tuple(coerce(v, a, f"{field}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
        item = args[0] if args else Any
        return tuple(coerce(v, item, f"{field}[{i}]") for i, v in enumerate(value))
    if origin in (dict, Mapping) or tp in (dict, Mapping):
        if not isinstance(value, Mapping):
            raise FieldError(field, f"expected a mapping, got {type(value).__name__}")
        return dict(value)
    if dataclasses.is_dataclass(tp):
        return from_mapping(tp, value, field)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise FieldError(field, f"expected a number, got {value!r}")
        if value != value or value in (float("inf"), float("-inf")):
            raise FieldError(field, f"must be finite, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise FieldError(field, f"expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise FieldError(field, f"expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise FieldError(field, f"expected a string, got {value!r}")
        return value
    return value


def from_mapping(cls: type[T], mapping: Any, field: str = "") -> T:
    """Build dataclass ``cls`` from ``mapping``, refusing unknown keys and wrong types.

    >>> @dataclasses.dataclass(frozen=True)
    ... class Gains:
    ...     alpha: float = 0.5
    >>> from_mapping(Gains, {"alpha": 1})
    Gains(alpha=1.0)
    >>> from_mapping(Gains, {"alpah": 1}, "controller")
    Traceback (most recent call last):
    ...
    grc.config.FieldError: controller.alpah: unknown key (known: alpha)
    """
    prefix = f"{field}." if field else ""
    if mapping is None:
        mapping = {}
    if not isinstance(mapping, Mapping):
        raise FieldError(field or "(top level)", f"expected a mapping, got {type(mapping).__name__}")
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for key in mapping:
        if key not in known:
            raise FieldError(f"{prefix}{key}", f"unknown key (known: {', '.join(known)})")
    values = {}
    for name, f in known.items():
        if name in mapping:
            values[name] = coerce(mapping[name], hints[name], f"{prefix}{name}")
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise FieldError(f"{prefix}{name}", "required")
    try:
        return cls(**values)
    except FieldError as e:
        raise FieldError(f"{prefix}{e.field}", e.problem) from None


def to_mapping(obj: Any) -> Any:
    """Plain-data view of a settings dataclass (tuples become lists), for YAML/JSON."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_mapping(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_mapping(v) for v in obj]
    if isinstance(obj, Mapping):
        return {k: to_mapping(v) for k, v in obj.items()}
    if hasattr(obj, "tolist"):
        return obj.tolist()
    return obj


def with_overrides(settings: T, overrides: Mapping[str, Any], field: str = "") -> T:
    """``settings`` with some fields replaced, validated as ``from_mapping`` does.

    >>> @dataclasses.dataclass(frozen=True)
    ... class Sim:
    ...     spacing: float = 0.01
    >>> with_overrides(Sim(), {"spacing": 0.005})
    Sim(spacing=0.005)
    """
    if not overrides:
        return settings
    return from_mapping(type(settings), {**to_mapping(settings), **overrides}, field)
