"""The chip interface: what a real chip adds to its target data.

A target file (:mod:`snnmap.hw_models.target`) says what a chip holds and computes; a chip
whose structure the numbers cannot say, or whose vendor ships a simulator, also has a
:class:`ChipPlugin`, found through the target's ``chip.module`` key (:mod:`snnmap.chips.registry`):

* ``name``: the name it is registered under, the value a target file gives ``chip.module``;
* ``design_rules``: small named functions ``rule(qgraph) -> str | None``, each returning None
  where the quantized network obeys it, else one line naming the rule, the layer and the fix.
  The compiler runs them once on the final quantized network, before placement;
* ``simulators``: ``{name: run(qgraph, inputs) -> IntegerRun}``, what ``verify --against name``
  compares snnmap's simulator with: each runs the quantized network on ``inputs``
  (``{input: [T, B, ...]}``), every sample from zero state, and returns every step's spikes
  and the final states as :func:`snnmap.reference.run_reference` does. "reference" (snnmap's
  integer reference) is offered for every target and is no chip's name to give;
* ``export_config``: ``export_config(qgraph, path)`` writes the vendor's own configuration of
  the network to ``path``, or None where the chip offers none.

:class:`ChipModule` is a ready-made ChipPlugin (a frozen record of the four); any object with the
four attributes is one too.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from os import PathLike
from types import MappingProxyType
from typing import TYPE_CHECKING, Protocol, runtime_checkable

from snnmap.errors import SnnmapError

if TYPE_CHECKING:
    import numpy as np

    from snnmap.compilers.qgraph import QGraph
    from snnmap.reference import IntegerRun

Rule = Callable[["QGraph"], "str | None"]
Simulator = Callable[["QGraph", "Mapping[str, np.ndarray]"], "IntegerRun"]
Exporter = Callable[["QGraph", "str | PathLike[str]"], None]


@runtime_checkable
class ChipPlugin(Protocol):
    """A real chip's design rules, simulators and configuration writer (see the module docstring)."""

    @property
    def name(self) -> str: ...

    @property
    def design_rules(self) -> tuple[Rule, ...]: ...

    @property
    def simulators(self) -> Mapping[str, Simulator]: ...

    @property
    def export_config(self) -> Exporter | None: ...


@dataclass(frozen=True, eq=False)
class ChipModule:
    """A :class:`ChipPlugin` as plain data: one instance per chip module, registered under ``name``."""

    name: str
    design_rules: tuple[Rule, ...] = ()
    simulators: Mapping[str, Simulator] = field(default_factory=dict)
    export_config: Exporter | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "design_rules", tuple(self.design_rules))
        object.__setattr__(self, "simulators", MappingProxyType(dict(self.simulators)))


def check_rules(rules: tuple[Rule, ...], qgraph: QGraph) -> None:
    """Raise a one-line SnnmapError with the first rule ``qgraph`` breaks, in order."""
    for rule in rules:
        message = rule(qgraph)
        if message is not None:
            raise SnnmapError(message)


def one_spike_input(chip: str, takes: str) -> Rule:
    """The design rule ``one_spike_input`` of a chip (``chip``, as its messages name it) that reads
    one stream of spike events; ``takes`` says what it takes, for the message."""

    def rule(qgraph: QGraph) -> str | None:
        """One network input, of spike events."""
        ports = list(qgraph.inputs.values())
        if len(ports) == 1 and ports[0].encoding == "spikes":
            return None
        inputs = ", ".join(f"{p.name!r} ({p.encoding})" for p in ports)
        return f"{chip} rule one_spike_input: the network's inputs are {inputs}; {takes}; merge the inputs into one input of event counts"

    rule.__name__ = "one_spike_input"
    return rule
