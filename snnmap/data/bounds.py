"""Valid ranges of the generator's settings, declared as data beside the fields they bound.

A dataclass field states its range with ``field(default=..., metadata=bounded(Bound(...)))``
and a class its conditions on several fields together as :class:`Rule` s.
:func:`check_fields` and :func:`check_rules` validate an instance against them, and
:func:`parse_changes` turns the command line's ``FIELD=VALUE`` items into checked values.
Every refusal is a one-line :class:`~snnmap.errors.SnnmapError` that names the flag, the
field, the value and what was expected, e.g.
``--rover physics_hz=1e9 is out of range: expected a number in [10, 10000] (Hz)``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from numbers import Real
from typing import Any

from snnmap.errors import SnnmapError


@dataclass(frozen=True)
class Bound:
    """The finite numbers in ``[low, high]`` (``high`` may be infinite), measured in ``unit``.

    ``integer`` and ``even`` restrict them further. With ``count = (least, most)`` the value
    is a tuple of that many such numbers (comma-separated on the command line); ``ordered``
    asks for a non-decreasing tuple, e.g. a (low, high) range.
    """

    low: float
    high: float
    unit: str = ""
    integer: bool = False
    even: bool = False
    count: tuple[int, int] | None = None
    ordered: bool = False

    def describe(self) -> str:
        """What a valid value looks like, e.g. 'a number in [10, 10000] (Hz)'."""
        kind = "even integer" if self.even else "integer" if self.integer else "number"
        if self.low == self.high and self.count is None:
            return f"exactly {show(self.low)}{f' {self.unit}' if self.unit else ''}"
        if math.isinf(self.high):
            span = f">= {show(self.low)}"
        else:
            span = f"in [{show(self.low)}, {show(self.high)}]"
        unit = f" ({self.unit})" if self.unit else ""
        if self.count is None:
            return f"{'an' if kind[0] in 'ei' else 'a'} {kind} {span}{unit}"
        least, most = self.count
        if self.ordered and least == most == 2:
            return f"low,high with low <= high, each {span}{unit}"
        many = f"{least} to {most}" if least != most else f"{least}"
        order = ", not decreasing" if self.ordered else ""
        return f"{many} comma-separated {kind}s{order}, each {span}{unit}"

    def problem(self, value: object) -> str | None:
        """Why ``value`` is not valid ('is out of range', ...), or None when it is."""
        if self.count is None:
            flaw = self._flaw(value)
            return f"is {flaw}" if flaw else None
        if not isinstance(value, tuple):
            return "is not a list"
        if not self.count[0] <= len(value) <= self.count[1]:
            return f"has {len(value)} value{'s' if len(value) != 1 else ''}"
        for item in value:
            flaw = self._flaw(item)
            if flaw:
                return f"has a value that is {flaw}"
        if self.ordered and any(b < a for a, b in zip(value, value[1:])):
            return "decreases"
        return None

    def _flaw(self, item: object) -> str | None:
        if isinstance(item, bool) or not isinstance(item, Real):
            return "not a number"
        if not math.isfinite(item):
            return "not a finite number"
        if self.integer and not float(item).is_integer():
            return "not an integer"
        if self.even and int(item) % 2:
            return "not even"
        if not self.low <= item <= self.high:
            return "out of range"
        return None

    def convert(self, text: str) -> object:
        """The value command-line ``text`` stands for, unchecked: a number, a tuple of numbers
        for a list, and a part that is no number left as its text (which :meth:`problem` refuses)."""
        items: list[object] = []
        for part in text.split(",") if self.count is not None else (text,):
            try:
                number = float(part)
            except ValueError:
                items.append(part.strip())
                continue
            items.append(int(number) if self.integer and number.is_integer() else number)
        return tuple(items) if self.count is not None else items[0]


@dataclass(frozen=True)
class Rule:
    """A condition on fields together: ``measure(settings)``, called ``name``, must lie in ``bound``.

    ``fields`` are the fields it depends on (the message names them with their values);
    ``advice`` says what to change when it fails.
    """

    name: str
    fields: tuple[str, ...]
    measure: Callable[[Any], float]
    bound: Bound
    advice: str = ""


def bounded(bound: Bound) -> Mapping[str, Bound]:
    """Field metadata that declares ``bound`` as the field's range."""
    return {"bound": bound}


def bounds(cls: type) -> dict[str, Bound]:
    """The declared range of every bounded field of dataclass ``cls``, by name."""
    return {f.name: f.metadata["bound"] for f in dataclasses.fields(cls) if "bound" in f.metadata}


def show(value: object) -> str:
    """A value as a message shows it: numbers short (6 significant digits), tuples comma-separated."""
    if isinstance(value, tuple):
        return ",".join(show(v) for v in value)
    if isinstance(value, float) or (isinstance(value, int) and abs(value) >= 10**7):
        return f"{value:.6g}"
    return str(value)


def refusal(flag: str, name: str, shown: str, problem: str, bound: Bound) -> SnnmapError:
    """The one-line error for ``FLAG NAME=SHOWN``."""
    return SnnmapError(f"{flag} {name}={shown} {problem}: expected {bound.describe()}")


def check_fields(settings: object, flag: str) -> None:
    """Raise a :func:`refusal` for the first bounded field of dataclass ``settings`` out of its range."""
    for name, bound in bounds(type(settings)).items():
        value = getattr(settings, name)
        problem = bound.problem(value)
        if problem:
            raise refusal(flag, name, show(value), problem, bound)


def check_rules(settings: object, rules: tuple[Rule, ...], value: Callable[[str], tuple[str, object]]) -> None:
    """Raise a one-line SnnmapError for the first of ``rules`` that ``settings`` break.

    ``value(field)`` gives a rule field's flag and current value.
    """
    for rule in rules:
        measured = rule.measure(settings)
        if rule.bound.problem(measured) is None:
            continue
        named = " and ".join(f"{flag} {field.rpartition('.')[2]}={show(current)}" for field, (flag, current) in
                             ((field, value(field)) for field in rule.fields))
        unit = f" {rule.bound.unit}" if rule.bound.unit else ""
        advice = f"; {rule.advice}" if rule.advice else ""
        raise SnnmapError(f"{named}: {rule.name} is {show(float(measured))}{unit}, expected {rule.bound.describe()}{advice}")


def parse_changes(flag: str, items: list[str], fields: Mapping[str, Bound], fixed: Mapping[str, str] | None = None) -> dict[str, object]:
    """Checked values from ``FIELD=VALUE`` items of ``flag``, by field name (a later item wins).

    ``fields`` are the settable fields and their ranges; ``fixed`` maps fields that exist but
    cannot be set to the reason. Dashes in a name count as underscores.
    """
    changes: dict[str, object] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip().replace("-", "_")
        if sep and fixed and name in fixed:
            raise SnnmapError(f"{flag} {name} cannot be set: {fixed[name]}")
        if not sep or name not in fields:
            raise SnnmapError(f"{flag} takes FIELD=VALUE with FIELD one of {', '.join(sorted(fields))}, not {item!r}")
        bound, text = fields[name], text.strip()
        value = bound.convert(text)
        problem = bound.problem(value)
        if problem:
            raise refusal(flag, name, text if text.isprintable() else repr(text), problem, bound)
        changes[name] = value
    return changes
