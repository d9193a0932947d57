"""Declared constraints for the frozen target dataclasses, checked when an instance is built.

A numeric field declares its allowed values with `bounded(lo, hi)`, both bounds finite, so every
number of a target is finite and bounded; other fields through a `Literal[...]` annotation.
`check_fields(obj)` enforces types (a bool is never an int or a float, an int is accepted for a
float, a float never for an int), ranges and choices, and raises `FieldError`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
import typing
from typing import Any, Literal

from snnmap.errors import SnnmapError


class FieldError(SnnmapError):
    """A field value that violates its declared constraint.

    `key` is the field name, `problem` the rest of the one-line message
    (for example ``= 0 is out of range; use an integer in 1..32``).
    """

    def __init__(self, owner: str, key: str, problem: str) -> None:
        self.key = key
        self.problem = problem
        super().__init__(f"{owner}.{key} {problem}")


def bounded(lo: float, hi: float, default: Any = dataclasses.MISSING) -> Any:
    """A dataclass field whose value must lie in [lo, hi], finite bounds with lo <= hi;
    optional in target files when it has a ``default``."""
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise ValueError(f"bounded({lo!r}, {hi!r}): the bounds must be finite with lo <= hi")
    return dataclasses.field(default=default, metadata={"lo": lo, "hi": hi})


def number(x: float) -> str:
    """A bound as a message writes it: ``0``, ``1e6``, ``1e-6``, ``4294967296``."""
    if type(x) is int:
        return str(x)
    short = f"{x:g}"
    text = short if float(short) == x else repr(x)
    return re.sub(r"e\+?(-?)0*(?=\d)", r"e\1", text)


def in_range(x: float, lo: float, hi: float) -> bool:
    """Whether ``x`` is a number in [lo, hi]; nan never is."""
    return lo <= x <= hi


def toml_repr(value: object) -> str:
    """`value` as it would be written in TOML."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return "an array"
    return repr(value)


def toml_type(value: object) -> str:
    """The TOML type name of a parsed value."""
    if isinstance(value, bool):
        return "boolean"
    return {int: "integer", float: "float", str: "string", dict: "table", list: "array"}.get(
        type(value), type(value).__name__
    )


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def allowed(cls: type, name: str) -> str:
    """A phrase describing the values field `name` of `cls` accepts, e.g. 'an integer in 1..32'."""
    hint = _hints(cls)[name]
    if typing.get_origin(hint) is Literal:
        return "one of " + ", ".join(toml_repr(a) for a in typing.get_args(hint))
    if hint is bool:
        return "true or false"
    if hint is str:
        return "a string"
    lo, hi = bounds(cls, name)
    return f"{'an integer' if hint is int else 'a finite number'} in {number(lo)}..{number(hi)}"


def bounds(cls: type, name: str) -> tuple[float, float]:
    """The declared [lo, hi] of the numeric field `name` of `cls`; KeyError if it declares none."""
    meta = next(f.metadata for f in dataclasses.fields(cls) if f.name == name)
    return meta["lo"], meta["hi"]


def _problem(cls: type, name: str, value: object) -> str | None:
    hint = _hints(cls)[name]
    if dataclasses.is_dataclass(hint):
        return None if isinstance(value, hint) else f"must be a {hint.__name__}"
    want = allowed(cls, name)
    if typing.get_origin(hint) is Literal:
        choices = typing.get_args(hint)
        ok_type = all(type(c) is type(value) for c in choices)
        return None if ok_type and value in choices else f"= {toml_repr(value)} is not allowed; use {want}"
    if hint is float:
        ok_type = isinstance(value, (int, float)) and not isinstance(value, bool)
    else:
        ok_type = type(value) is hint
    if not ok_type:
        return f"= {toml_repr(value)} has type {toml_type(value)}; use {want}"
    if hint in (int, float) and not in_range(value, *bounds(cls, name)):
        return f"= {toml_repr(value)} is out of range; use {want}"
    return None


def check_fields(obj: Any) -> None:
    """Check every declared field of the dataclass instance `obj`; coerce ints given for floats.

    Raises FieldError for the first field that violates its constraint.
    """
    cls = type(obj)
    for f in dataclasses.fields(obj):
        if not f.init:
            continue
        hint = _hints(cls)[f.name]
        simple = hint in (int, float, str, bool) or typing.get_origin(hint) is Literal
        if not (simple or dataclasses.is_dataclass(hint)):
            continue
        value = getattr(obj, f.name)
        problem = _problem(cls, f.name, value)
        if problem is not None:
            raise FieldError(cls.__name__, f.name, problem)
        if hint is float and type(value) is int:
            object.__setattr__(obj, f.name, float(value))
