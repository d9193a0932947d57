"""The chip registry: from a target's ``chip.module`` key to its :class:`~snnmap.chips.base.ChipPlugin`.

A target names the chip it runs on in its data (``[chip] module = "xylo-audio2"``); a target
without the key, or with ``module = ""`` (generic-core, loihi), has no chip: no design rules,
and ``verify`` compares with snnmap's integer reference only. A user's target file that
describes a variant of a built-in chip gives the same key; a file's name or its target name
never selects a chip.

Built-in chips: ``xylo-audio2`` (:mod:`snnmap.chips.xylo`) and ``speck``
(:mod:`snnmap.chips.speck`). Other packages register chips under the entry point group
``snnmap.chips``: the entry point's name is the chip's name (the value of ``chip.module``) and
it loads a ChipPlugin, or a callable without arguments that returns one. A built-in name is never
looked up among the entry points. Chips are imported when a target that names them is
compiled or verified, not before.
"""

from __future__ import annotations

import importlib
from importlib import metadata
from typing import TYPE_CHECKING

from snnmap.chips.base import ChipPlugin, Simulator, check_rules
from snnmap.errors import SnnmapError

if TYPE_CHECKING:
    from snnmap.compilers.qgraph import QGraph
    from snnmap.hw_models.target import Target

ENTRY_POINT_GROUP = "snnmap.chips"
REFERENCE = "reference"
BUILTIN: dict[str, str] = {"xylo-audio2": "snnmap.chips.xylo", "speck": "snnmap.chips.speck"}  # name -> module holding CHIP


def _entry_points() -> dict[str, metadata.EntryPoint]:
    return {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP) if ep.name not in BUILTIN}


def chip_names() -> list[str]:
    """Every registered chip: the built-in ones, then those of installed packages, sorted."""
    return [*BUILTIN, *sorted(_entry_points())]


def load_chip(name: str) -> ChipPlugin:
    """The chip registered as ``name``; a one-line SnnmapError when none is, or when it does not load."""
    if name in BUILTIN:
        return importlib.import_module(BUILTIN[name]).CHIP
    found = _entry_points().get(name)
    if found is None:
        raise SnnmapError(f"no chip is registered as {name!r} (registered: {', '.join(chip_names())}); install the package "
                          f"that provides it (entry point group {ENTRY_POINT_GROUP}) or set the target's chip.module to one of those")
    try:
        chip = found.load()
        if not isinstance(chip, ChipPlugin) and callable(chip):
            chip = chip()
    except Exception as exc:  # a third-party package's bug, named with where it came from
        raise SnnmapError(f"chip {name!r} (entry point {found.value}) failed to load: {type(exc).__name__}: {exc}; "
                          "fix or reinstall the package that provides it") from None
    if not isinstance(chip, ChipPlugin):
        raise SnnmapError(f"entry point {name!r} ({found.value}) loads an object of type {type(chip).__name__}, not a snnmap chip "
                          "(name, design_rules, simulators, export_config); fix the package that provides it")
    if chip.name != name:
        raise SnnmapError(f"entry point {name!r} ({found.value}) gives the chip {chip.name!r}; register it under its own name")
    return chip


def chip_of(target: Target) -> ChipPlugin | None:
    """The chip ``target`` names in ``chip.module``; None where it names none."""
    name = target.chip.module
    if not name:
        return None
    try:
        return load_chip(name)
    except SnnmapError as exc:
        raise SnnmapError(f"target {target.name}: {exc}") from None


def simulators(target: Target) -> dict[str, Simulator]:
    """What ``verify --against`` may compare a network compiled for ``target`` with: "reference",
    then its chip's simulators, by name."""
    from snnmap.reference import run_reference

    chip = chip_of(target)
    offered = dict(chip.simulators) if chip is not None else {}
    if REFERENCE in offered:
        raise SnnmapError(f"chip {chip.name!r} offers a simulator called {REFERENCE!r}, the name of snnmap's integer reference; rename it")
    return {REFERENCE: run_reference, **offered}


def simulator(target: Target, against: str) -> Simulator:
    """The simulator ``against`` of ``target``; a one-line SnnmapError naming both when it offers none by that name."""
    offered = simulators(target)
    if against not in offered:
        raise SnnmapError(f"target {target.name} offers no simulator {against!r}; it can be verified against: {', '.join(offered)}")
    return offered[against]


def check_design_rules(qgraph: QGraph, target: Target) -> None:
    """Refuse ``qgraph`` with the first design rule of ``target``'s chip it breaks (nothing to check without a chip)."""
    chip = chip_of(target)
    if chip is not None:
        check_rules(tuple(chip.design_rules), qgraph)
