"""Typed settings from plain mappings, and their JSON Schema: the one place that turns
YAML dicts into dataclasses (``from_mapping``) and dataclasses into schemas
(``dataclass_schema``, for editors and ``grc scenarios schema``).

Every settings dataclass in grc (controller, sim, pr2, camera...) is a frozen dataclass
with defaults. ``from_mapping`` refuses unknown keys and wrong types, and a dataclass's
``__post_init__`` refuses impossible values by raising ``FieldError``. The scenario
loader prefixes the field path and names the file.
"""

from __future__ import annotations

import dataclasses
import inspect
import re
import types
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

from grc.core.errors import GrcError

T = TypeVar("T")


class FieldError(GrcError, ValueError):
    """A settings value is wrong. ``field`` is a dotted path relative to the mapping.

    The scenario loader turns it into a ``ScenarioError`` naming the file."""

    exit_code = 2

    def __init__(self, field: str, problem: str):
        self.field = field
        self.problem = problem
        super().__init__(f"{field}: {problem}")


def require(condition: bool, field: str, problem: str) -> None:
    """Raise ``FieldError(field, problem)`` unless ``condition`` holds.

    Parameters
    ----------
    condition : bool
        The check; truthy passes.
    field : str
        Dotted path of the field, relative to the settings' mapping (e.g. ``"influence"``).
    problem : str
        What is wrong, shown after the field (e.g. ``"must be > 0 metres, got -1"``).

    Raises
    ------
    FieldError
        When ``condition`` is falsy.
    """
    if not condition:
        raise FieldError(field, problem)


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp).replace("typing.", ""))


def coerce(value: Any, tp: Any, field: str) -> Any:
    """Check ``value`` against annotation ``tp``; ints are accepted for floats, tuples from lists.

    ``float`` must be finite (no NaN or infinity), and ``bool`` is never accepted as a number. A ``Union``
    tries its options in order; ``tuple[...]`` and ``list[...]`` both give a tuple; a dataclass is built by
    :func:`from_mapping`; a ``dict`` or ``Mapping`` is copied without checking its values. Annotations not
    listed here pass ``value`` through unchecked.

    Parameters
    ----------
    value : Any
        The plain (YAML or JSON) value.
    tp : Any
        The type annotation to check against (``float``, ``int``, ``bool``, ``str``, ``Literal``, ``Union``
        or ``Optional``, ``tuple``, ``list``, ``dict``, a dataclass, ``Any``).
    field : str
        Dotted path of the value for error messages (list items get ``[i]`` appended).

    Returns
    -------
    Any
        The value converted (``float(int)``, tuples from lists, a dataclass from a mapping).

    Raises
    ------
    FieldError
        The value does not match ``tp``.
    """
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
        try:
            return float(value)
        except OverflowError:  # an integer past float's range (1e309 written out): was a traceback
            raise FieldError(field, f"must be finite, got an integer of about {int(value.bit_length() * 0.30103) + 1} digits") from None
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

    Fields missing from ``mapping`` take their defaults; a field without a default is required.
    ``FieldError`` raised by ``cls.__post_init__`` gets ``field`` prefixed to its path.

    Parameters
    ----------
    cls : type
        A dataclass type.
    mapping : Mapping or None
        Plain values by field name; None means an empty mapping.
    field : str
        Dotted path of ``mapping`` itself, prefixed to the field names in errors (``""`` at the top).

    Returns
    -------
    cls
        The instance, its values converted by :func:`coerce`.

    Raises
    ------
    FieldError
        ``mapping`` is not a mapping, has an unknown key, lacks a required field, has a value of the wrong
        type, or ``cls`` refuses a value.

    Examples
    --------
    >>> @dataclasses.dataclass(frozen=True)
    ... class Gains:
    ...     alpha: float = 0.5
    >>> from_mapping(Gains, {"alpha": 1})
    Gains(alpha=1.0)
    >>> from_mapping(Gains, {"alpah": 1}, "controller")
    Traceback (most recent call last):
    ...
    grc.core.settings.FieldError: controller.alpah: unknown key (known: alpha)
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
    """Plain-data view of a settings dataclass (tuples become lists), for YAML/JSON.

    Parameters
    ----------
    obj : Any
        A dataclass instance, or a value inside one; recursed into dataclasses, lists, tuples and mappings.

    Returns
    -------
    Any
        Dicts for dataclasses and mappings, lists for lists, tuples and arrays (``.tolist()``), other values
        as they are.
    """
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

    The merge is shallow: an override of a nested dataclass field replaces that field's whole mapping, so
    nested fields it leaves out go back to their defaults, not to the values in ``settings``.

    Parameters
    ----------
    settings : dataclass instance
        The current settings.
    overrides : Mapping of str to Any
        Plain values by top-level field name (not dotted paths). Empty or None returns ``settings`` itself,
        unvalidated.
    field : str
        Dotted path of ``settings``, prefixed to field names in errors.

    Returns
    -------
    same type as ``settings``
        A new instance, rebuilt by :func:`from_mapping` from ``to_mapping(settings)`` updated by ``overrides``.

    Raises
    ------
    FieldError
        An override is an unknown key or a wrong value.

    Examples
    --------
    >>> @dataclasses.dataclass(frozen=True)
    ... class Sim:
    ...     spacing: float = 0.01
    >>> with_overrides(Sim(), {"spacing": 0.005})
    Sim(spacing=0.005)
    """
    if not overrides:
        return settings
    return from_mapping(type(settings), {**to_mapping(settings), **overrides}, field)


# --------------------------------------------------------------------------------------
# JSON Schema from settings dataclasses, so editors can autocomplete scenario files.


def type_schema(tp: Any) -> dict:
    """JSON Schema of one type annotation as ``coerce`` accepts it.

    Parameters
    ----------
    tp : Any
        A type annotation (as for :func:`coerce`).

    Returns
    -------
    dict
        A new JSON Schema fragment; ``{}`` (anything) for annotations it does not know, such as ``Any``.
    """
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


_SECTION = re.compile(r"^(\S.*)\n-{3,}\s*$", re.M)
_ENTRY = re.compile(r"^(\w+(?:\s*,\s*\w+)*)\s*:(.*)$")


def field_docs(cls: type) -> dict[str, str]:
    """Per-field descriptions (with units) of a settings dataclass, from the numpydoc
    ``Attributes`` section of its docstring: the one place a field is documented, read
    by the JSON Schema, ``grc scenarios show --explain`` and the docs.

    Fields the section does not list fall back to the text of the docstring that
    introduces them as ````name````: (the older inline style of the backends' settings).

    >>> @dataclasses.dataclass
    ... class Gains:
    ...     '''Gains.
    ...
    ...     Attributes
    ...     ----------
    ...     alpha : float
    ...         Bound, dimensionless.
    ...     '''
    ...     alpha: float = 0.5
    >>> field_docs(Gains)
    {'alpha': 'Bound, dimensionless.'}
    """
    doc = inspect.cleandoc(cls.__doc__ or "")
    docs: dict[str, str] = {}
    sections = list(_SECTION.finditer(doc))
    for i, m in enumerate(sections):
        if m.group(1).strip() != "Attributes":
            continue
        body = doc[m.end(): sections[i + 1].start() if i + 1 < len(sections) else len(doc)]
        names: list[str] = []
        for line in body.splitlines():
            entry = _ENTRY.match(line)
            if entry and not line.startswith((" ", "\t")):
                names = [n.strip() for n in entry.group(1).split(",")]
                for n in names:
                    docs[n] = ""
            elif names and line.strip():
                for n in names:
                    docs[n] = f"{docs[n]} {line.strip()}".strip()
    text = " ".join(doc.split())
    for f in dataclasses.fields(cls):
        if docs.get(f.name):
            continue
        inline = re.search(rf"``{f.name}``[^.:]*?:\s*(.+?)(?=\s``\w+``[^.:]{{0,40}}?:\s|$)", text)
        if inline:
            docs[f.name] = inline.group(1).strip()[:400]
            continue
        sentence = re.search(rf"[^.]*``{f.name}``[^.]*(?:\.|$)", text)
        if sentence:
            docs[f.name] = sentence.group(0).strip()[:400]
    return {k: v for k, v in docs.items() if v}


def dataclass_schema(cls: type, overrides: dict | None = None, extra: dict | None = None) -> dict:
    """Schema of a dataclass: its fields, their defaults, required ones, no other keys,
    and each field's description (``field_docs``).

    Defaults are included except those from a ``default_factory`` and tuples that are empty or hold dicts.
    The schema's description is the first paragraph of the class docstring.

    Parameters
    ----------
    cls : type
        A dataclass type.
    overrides : dict, optional
        Dotted field paths (``"sim.spacing"``) to schemas that replace the derived ones; a path into a
        nested dataclass field recurses into it. A field's description is added only when its override
        has none.
    extra : dict, optional
        Additional properties by name, listed before the fields (a field of the same name replaces one).

    Returns
    -------
    dict
        A JSON Schema object: ``type``, ``properties``, ``additionalProperties: false``, and
        ``description`` and ``required`` when there are any.
    """
    overrides = overrides or {}
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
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
        if f.name in docs and "description" not in s:
            s["description"] = docs[f.name]
        props[f.name] = s
    schema = {"type": "object", "properties": props, "additionalProperties": False}
    if cls.__doc__ and not cls.__doc__.startswith(cls.__name__ + "("):
        schema["description"] = " ".join(inspect.cleandoc(cls.__doc__).split("\n\n")[0].split())
    if required:
        schema["required"] = required
    return schema
