"""Target descriptions as data: the schema (frozen dataclasses) and the TOML loader.

A target file has the top-level keys `name`, `description` and the tables [chip], [core],
[neuron], [energy], [timing] and [sources]; every key of every table is required, except
those with a default (the defaults are what every target meant before the key existed, so
older files keep loading), and no other key is accepted.

Cores. [core] is the budget of every core. A chip whose cores differ (Xylo's hidden and
output neuron pools, Speck's nine cores with their own memory sizes) lists them as an array
``[[core_group]]``: each entry has a ``name``, a ``count`` and any [core] key it overrides;
the counts add up to ``chip.cores_per_chip``. Without it the chip is ``cores_per_chip``
cores of the [core] kind. A core's weight memories are ``[[core.memory]]`` (or
``[[core_group.memory]]``) entries, see :class:`WeightMemory`; without them a core has one
memory of ``synapse_memory_bits`` for every synapse, as before. [sources] maps a dotted field path (``core.neurons_per_core``, or a
table name such as ``energy``) to its citation; it may be empty. Built-in targets are the
files in `snnmap.hw_models.targets`, read with importlib.resources.

Chip module. ``chip.module`` (default "": none) names the registered chip module whose design
rules the compiler applies and whose simulators ``verify --against`` offers
(:mod:`snnmap.chips.registry`: ``xylo-audio2``, ``speck``, or one a package registers); a
file that describes a variant of a registered chip names it too, since neither a file's name
nor its target name selects one.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from os import PathLike
from pathlib import Path
from typing import Any, Literal

import numpy as np

from snnmap.errors import SnnmapError
from snnmap.hw_models._fields import FieldError, allowed, bounded, check_fields, in_range, number, toml_repr, toml_type
from snnmap.hw_models.neuron import NeuronSpec

_TARGETS_PACKAGE = "snnmap.hw_models.targets"
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")

# Physical ranges of the [energy] and [timing] numbers: generous for any chip, and far below where
# a report's float64 products of them with event counts, and their sums, could overflow.
_PJ = (0.0, 1e6)  # one operation's energy, up to 1 uJ
_MW = (0.0, 1e6)  # a system's static power, up to 1 kW
_NS = (0.0, 1e9)  # one operation's or one barrier's time, up to 1 s
_MHZ = (1e-6, 1e6)  # the reporting clock, 1 Hz to 1 THz
_TILES = (1, 1 << 32)  # tile counts of the barrier model


@dataclass(frozen=True)
class Chip:
    """One chip: cores arranged on a 2-D mesh of tiles (routers), each tile holding cores_per_tile cores.

    Hops east-west move along a row (between columns), north-south along a column.
    """

    cores_per_chip: int = bounded(1, 1 << 24)
    cores_per_tile: int = bounded(1, 1 << 16)
    mesh_rows: int = bounded(1, 1 << 16)
    mesh_cols: int = bounded(1, 1 << 16)
    max_chips: int = bounded(1, 1 << 20)
    input_channels: int = bounded(0, 1 << 32, default=0)  # network input channels the chip takes (0: no chip-level limit)
    module: str = ""  # the registered chip module (snnmap.chips.registry) of its design rules and simulators; "": none

    def __post_init__(self) -> None:
        check_fields(self)
        if self.module and not _NAME.fullmatch(self.module):
            raise FieldError("Chip", "module", f"= {toml_repr(self.module)} is not a chip name; use a registered chip such as "
                             '"xylo-audio2", or "" for none')
        if self.mesh_rows * self.mesh_cols * self.cores_per_tile < self.cores_per_chip:
            raise FieldError(
                "Chip",
                "mesh_rows",
                f"x mesh_cols = {self.mesh_rows} x {self.mesh_cols} tiles of {self.cores_per_tile} "
                f"cores hold {self.mesh_rows * self.mesh_cols * self.cores_per_tile} cores, fewer than "
                f"cores_per_chip = {self.cores_per_chip}; enlarge the mesh or lower cores_per_chip",
            )

    @property
    def tiles_per_chip(self) -> int:
        """Tiles that hold at least one core."""
        return math.ceil(self.cores_per_chip / self.cores_per_tile)

    @property
    def max_cores(self) -> int:
        return self.cores_per_chip * self.max_chips


Sources = Literal["any", "input", "local", "remote"]
Layout = Literal["expanded", "sparse", "kernel", "kernel_power_of_two"]


@dataclass(frozen=True)
class WeightMemory:
    """One weight memory of a core: the synapses it stores and its capacity in entries.

    sources: "any" every synapse into the core's neurons; "input" those from network inputs;
    "local" from neurons on the same core (Xylo's recurrent memory); "remote" from neurons on
    other cores. A synapse whose source kind no memory of its core takes cannot be mapped
    there: this is how a target says which pool may feed which.

    layout, the entries a projection p takes:
    - "expanded": one per synapse, zero weights included (Loihi's dense synapse rows);
    - "sparse": one per non-zero synapse (Xylo's recurrent fan-out list);
    - "kernel": a convolution's kernel once, c_out * c_in/groups * kh * kw; any other
      projection expanded;
    - "kernel_power_of_two": Speck's kernel addressing, c_in * 2**(ceil(log2(kh*kw)) +
      ceil(log2(c_out))), where a Linear reading a (C, H, W) source is a conv with an H x W
      kernel and c_in = C (a flat source of n values: c_in = n, a 1 x 1 kernel), and a sum
      pool takes no entries (the chip pools in the layer it feeds).
    entry_bits: the width of one entry, for the memory figures of the report.
    """

    sources: Sources
    layout: Layout
    entries: int = bounded(0, 1 << 48)
    entry_bits: int = bounded(1, 1024)

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class Core:
    """Per-core budgets. `max_fanout` counts routing entries (one source neuron to one
    destination core) per core; `max_destination_cores` (0: unbounded) the distinct cores
    its neurons send to (Speck: 2 destination layers).

    conv_weight_storage "expanded": every synapse of a convolution stores its weight;
    "shared": a kernel is stored once per core (the default memory's layout "kernel").
    A stored synapse takes weight_bits + synapse_index_bits; a routing entry takes
    routing_entry_bits of routing_memory_bits.

    Mapping rules: `holds` says which populations a core may hold ("output": those driving
    a network output; "hidden": the others); `split_layers` false keeps each population on
    one core; `layers_per_core` (0: any) bounds the populations a core holds;
    `neuron_layout` "power_of_two" counts a (C, H, W) population as C * 2**(ceil(log2 H) +
    ceil(log2 W)) neuron entries (Speck's neuron memory addressing), "packed" as its size;
    `bias_entries` (0: no separate bias memory) bounds the output channels with a bias that
    a core's layers hold (Speck: 1,024).
    `memory` lists the core's weight memories; empty: one "any"/expanded (or kernel)
    memory of synapse_memory_bits.
    """

    neurons_per_core: int = bounded(1, 1 << 32)
    synapse_memory_bits: int = bounded(1, 1 << 48)
    max_input_axons: int = bounded(1, 1 << 32)
    max_fanout: int = bounded(1, 1 << 32)
    conv_weight_storage: Literal["expanded", "shared"]
    routing_memory_bits: int = bounded(1, 1 << 48)
    synapse_index_bits: int = bounded(0, 64)
    routing_entry_bits: int = bounded(0, 1024)
    max_destination_cores: int = bounded(0, 1 << 32, default=0)
    holds: Literal["any", "hidden", "output"] = "any"
    split_layers: bool = True
    layers_per_core: int = bounded(0, 1 << 20, default=0)
    neuron_layout: Literal["packed", "power_of_two"] = "packed"
    bias_entries: int = bounded(0, 1 << 32, default=0)
    memory: tuple[WeightMemory, ...] = ()

    def __post_init__(self) -> None:
        check_fields(self)
        if not isinstance(self.memory, tuple) or not all(isinstance(m, WeightMemory) for m in self.memory):
            raise FieldError("Core", "memory", "must be an array of tables [[core.memory]] with keys sources, layout, entries, entry_bits")
        if self.split_layers and (self.memory or self.neuron_layout != "packed" or self.layers_per_core or self.holds != "any" or self.bias_entries):
            raise FieldError("Core", "split_layers", "= true (a layer may span cores) works with the default memory, packed neurons and no "
                             "holds, layers_per_core or bias_entries rule; set split_layers = false to map whole layers with those rules")

    def weight_memories(self, weight_bits: int) -> tuple[WeightMemory, ...]:
        """The core's memories; the default one holds every synapse in synapse_memory_bits."""
        if self.memory:
            return self.memory
        layout = "kernel" if self.conv_weight_storage == "shared" else "expanded"
        entry_bits = weight_bits + self.synapse_index_bits
        return (WeightMemory("any", layout, self.synapse_memory_bits // entry_bits, entry_bits),)


@dataclass(frozen=True)
class CoreGroup:
    """`count` cores of one kind on every chip; a chip's groups fill its core indices in order."""

    name: str
    count: int = bounded(1, 1 << 24)
    core: Core

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class Energy:
    """Energy per operation in pJ (0..1e6) and static power in mW (0..1e6).

    mac_pj and ac_pj are the conventional-arithmetic figures used for the CNN comparison.
    spike_packet_pj is charged per packet (one per spike and destination core, SANA-FE's
    message); spike_generated_pj (optional, default 0) once per spike a neuron emits, as
    SANA-FE's soma ``energy_spike_out``.
    """

    synaptic_op_pj: float = bounded(*_PJ)
    neuron_update_active_pj: float = bounded(*_PJ)
    neuron_update_inactive_pj: float = bounded(*_PJ)
    spike_packet_pj: float = bounded(*_PJ)
    hop_east_west_pj: float = bounded(*_PJ)
    hop_north_south_pj: float = bounded(*_PJ)
    static_power_mw: float = bounded(*_MW)
    mac_pj: float = bounded(*_PJ)
    ac_pj: float = bounded(*_PJ)
    spike_generated_pj: float = bounded(*_PJ, default=0.0)

    def __post_init__(self) -> None:
        check_fields(self)


_BARRIER_FIX = (f"write [[tiles, ns], ...] with tiles whole numbers in {_TILES[0]}..{_TILES[1]} ascending from 1 "
                f"and ns finite numbers in {number(_NS[0])}..{number(_NS[1])}")


def _barrier_pairs(table: object) -> tuple[tuple[int, float], ...]:
    """``table`` as (tiles, ns) pairs; FieldError naming the first entry out of range, or the table if it is no such list."""
    if not isinstance(table, (list, tuple)) or not all(isinstance(e, (list, tuple)) and len(e) == 2 for e in table):
        raise FieldError("Timing", "barrier_table", f"is not a table of (tiles, ns) pairs; {_BARRIER_FIX}")
    for i, (tiles, ns) in enumerate(table):
        number_ok = isinstance(ns, (int, float)) and not isinstance(ns, bool)
        if type(tiles) is not int or not in_range(tiles, *_TILES) or not number_ok or not in_range(ns, *_NS):
            raise FieldError("Timing", "barrier_table", f"entry {i} = [{toml_repr(tiles)}, {toml_repr(ns)}] is out of range; {_BARRIER_FIX}")
    tiles = [t for t, _ in table]
    if tiles != sorted(set(tiles)) or (tiles and tiles[0] != 1):
        raise FieldError("Timing", "barrier_table", f"tiles {tiles} are not strictly ascending from 1; {_BARRIER_FIX}")
    return tuple((t, float(ns)) for t, ns in table)


@dataclass(frozen=True)
class Timing:
    """Time per operation in ns (0..1e9), a clock in MHz (1e-6..1e6) for converting to cycles, and a barrier model.

    barrier_model "linear": barrier_ns(t) interpolates linearly between barrier_min_ns at 1
    tile and barrier_max_ns at barrier_max_tiles tiles and extrapolates beyond;
    "constant": always barrier_min_ns; "table": the entry of barrier_table
    (``[[tiles, ns], ...]``, tiles ascending from 1) with the most tiles <= t, as SANA-FE's
    ``latency_sync`` table.

    step_model "waves" (default): the simulator's step latency (its waves, or under synaptic
    delay 1 its busiest core over all waves). "core_pipelines" and "message_fifo": each core
    runs a neuron pipeline (``neuron_update_ns`` per neuron, ``neuron_update_active_ns`` more
    per active one, ``spike_generated_ns`` per spike, ``spike_packet_ns`` per packet sent)
    beside a receiving pipeline (``message_in_ns`` per packet, ``synaptic_op_ns`` per synapse),
    as SANA-FE's cores; the first takes the slower pipeline of the slowest core (SANA-FE's
    "simple" model), the second serves each packet when it arrives, first come first served
    (its "detailed" model; with ``link_buffer_packets`` > 0 also its congestion estimate,
    links holding that many packets per hop); see ``snnmap.reports.cost.step_latency_cycles``.
    The three per-event times and link_buffer_packets default to 0.
    """

    clock_mhz: float = bounded(*_MHZ)
    synaptic_op_ns: float = bounded(*_NS)
    neuron_update_ns: float = bounded(*_NS)
    spike_packet_ns: float = bounded(*_NS)
    hop_east_west_ns: float = bounded(*_NS)
    hop_north_south_ns: float = bounded(*_NS)
    barrier_model: Literal["linear", "constant", "table"]
    barrier_min_ns: float = bounded(*_NS)
    barrier_max_ns: float = bounded(*_NS)
    barrier_max_tiles: int = bounded(*_TILES)
    neuron_update_active_ns: float = bounded(*_NS, default=0.0)
    spike_generated_ns: float = bounded(*_NS, default=0.0)
    message_in_ns: float = bounded(*_NS, default=0.0)
    step_model: Literal["waves", "core_pipelines", "message_fifo"] = "waves"
    barrier_table: tuple[tuple[int, float], ...] = ()
    link_buffer_packets: int = bounded(0, 1 << 20, default=0)

    def __post_init__(self) -> None:
        check_fields(self)
        if self.barrier_max_ns < self.barrier_min_ns:
            raise FieldError(
                "Timing",
                "barrier_max_ns",
                f"= {self.barrier_max_ns} is below barrier_min_ns = {self.barrier_min_ns}; "
                "use a value >= barrier_min_ns",
            )
        pairs = _barrier_pairs(self.barrier_table)
        object.__setattr__(self, "barrier_table", pairs)
        if self.barrier_model == "table" and not pairs:
            raise FieldError("Timing", "barrier_table", f"is empty but barrier_model = \"table\"; {_BARRIER_FIX}")

    def barrier_ns(self, tiles: int) -> float:
        """Barrier time of one timestep across `tiles` (>= 1) participating tiles."""
        if self.barrier_model == "table":
            return next(ns for t, ns in reversed(self.barrier_table) if t <= max(tiles, 1))
        if self.barrier_model == "constant" or self.barrier_max_tiles == 1:
            return self.barrier_min_ns
        slope = (self.barrier_max_ns - self.barrier_min_ns) / (self.barrier_max_tiles - 1)
        return self.barrier_min_ns + slope * (max(tiles, 1) - 1)

    def cycles(self, ns: float) -> float:
        """`ns` in clock cycles."""
        return ns * self.clock_mhz / 1000.0


_SECTIONS: dict[str, type] = {
    "chip": Chip,
    "core": Core,
    "neuron": NeuronSpec,
    "energy": Energy,
    "timing": Timing,
}
_TOP_LEVEL = ("name", "description", *_SECTIONS, "core_group", "sources")


def field_paths() -> list[str]:
    """Every dotted path a [sources] entry may name: the top-level keys, tables and their fields."""
    paths = ["name", "description", *_SECTIONS, "core_group"]
    for section, cls in _SECTIONS.items():
        paths += [f"{section}.{f.name}" for f in dataclasses.fields(cls)]
    return paths


_GROUP_KEYS = ("name", "count")
_MEMORY_KEYS = tuple(f.name for f in dataclasses.fields(WeightMemory))


@dataclass(frozen=True)
class Target:
    """A loaded target. `sources` maps a dotted field path to its citation; `origin` says where it came from."""

    name: str
    description: str
    chip: Chip
    core: Core
    neuron: NeuronSpec
    energy: Energy
    timing: Timing
    sources: Mapping[str, str] = field(default_factory=dict, hash=False)
    origin: str = field(default="", compare=False, hash=False)
    groups: tuple[CoreGroup, ...] = ()  # empty: cores_per_chip cores of the [core] kind

    def __post_init__(self) -> None:
        check_fields(self)
        if self.groups:
            names = [g.name for g in self.groups]
            if len(set(names)) < len(names):
                raise FieldError("Target", "core_group", f"names {names} repeat; give every group its own name")
            total = sum(g.count for g in self.groups)
            if total != self.chip.cores_per_chip:
                raise FieldError("Target", "core_group", f"counts add up to {total} cores, chip.cores_per_chip is {self.chip.cores_per_chip}; "
                                 "make them equal")
            if any(g.core.split_layers for g in self.groups):
                raise FieldError("Target", "core_group", "needs split_layers = false in every group (whole layers are matched to the "
                                 "cores that fit them); set it in [core]")
        if not _NAME.fullmatch(self.name):
            raise FieldError(
                "Target",
                "name",
                f"= {self.name!r} is not a valid target name; "
                "use letters, digits, '.', '_' or '-', starting with a letter or digit",
            )
        valid = set(field_paths()) | {f"core_group.{g.name}.{f}" for g in self.groups for f in ("count", *(x.name for x in dataclasses.fields(Core)))}
        for path, citation in self.sources.items():
            if path not in valid:
                raise FieldError("Target", f"sources.{path}", f"names no field; {_suggest(path, valid)}")
            if not isinstance(citation, str) or not citation.strip():
                raise FieldError("Target", f"sources.{path}", "must be a non-empty citation string")

    @property
    def whole_layers(self) -> bool:
        """Whether layers are mapped whole onto cores (core groups, or split_layers = false)."""
        return any(not g.core.split_layers for g in self.core_groups)

    @property
    def core_groups(self) -> tuple[CoreGroup, ...]:
        """The kinds of core on each chip, in core-index order."""
        return self.groups or (CoreGroup("core", self.chip.cores_per_chip, self.core),)

    def core_budget(self, physical: np.ndarray) -> list[Core]:
        """The Core budget of each physical core index (within its chip)."""
        kinds = [g.core for g in self.core_groups for _ in range(g.count)]
        return [kinds[int(i) % self.chip.cores_per_chip] for i in physical]

    def source(self, path: str) -> str | None:
        """The citation of a dotted field path, falling back to its table's citation."""
        return self.sources.get(path) or self.sources.get(path.split(".")[0])

    def summary(self) -> str:
        """One line, e.g. 'generic-core: 128 cores/chip x up to 16 chips, 1024 neurons and ...'."""
        c, k, n = self.chip, self.core, self.neuron
        chips = f"{c.cores_per_chip} cores/chip x up to {c.max_chips} chip{'s' if c.max_chips != 1 else ''}"
        if self.groups:
            kinds = "; ".join(f"{g.count} {g.name} ({g.core.neurons_per_core:,} neuron{' entries' if g.core.neuron_layout == 'power_of_two' else 's'}, "
                              + " + ".join(f"{m.entries:,} {m.sources}" for m in g.core.weight_memories(n.weight_bits)) + " weights)"
                              for g in self.groups)
            return f"{self.name}: {chips}: {kinds}, {n.weight_bits}-bit weights, {n.state_bits}-bit membrane"
        return (
            f"{self.name}: {chips}, {k.neurons_per_core} neurons and "
            f"{_memory(k.synapse_memory_bits)} synapses per core, {n.weight_bits}-bit weights, "
            f"{n.state_bits}-bit membrane"
        )


def _memory(bits: int) -> str:
    if bits % 8:
        return f"{bits} bits"
    size = bits // 8
    for unit in ("B", "KiB", "MiB"):
        if size % 1024 or unit == "MiB":
            return f"{size} {unit}"
        size //= 1024
    raise AssertionError


def _suggest(dotted: str, valid: set[str] | list[str]) -> str:
    """'did you mean X?' for the closest valid dotted path, comparing the last part first."""
    head, _, leaf = dotted.rpartition(".")
    siblings = [v for v in valid if v.rpartition(".")[0] == head]
    close = difflib.get_close_matches(leaf, [v.rpartition(".")[2] for v in siblings], n=1, cutoff=0.6)
    if close:
        return f"did you mean {head + '.' if head else ''}{close[0]}?"
    elsewhere = {v.rpartition(".")[2]: v for v in sorted(valid, reverse=True)}
    close = difflib.get_close_matches(leaf, list(elsewhere), n=1, cutoff=0.8)
    if close:
        return f"did you mean {elsewhere[close[0]]}?"
    names = [v.rpartition(".")[2] for v in siblings] or sorted(valid)
    return f"valid keys{' in [' + head + ']' if head else ''} are " + ", ".join(names)


def builtin_names() -> list[str]:
    """Names of the built-in targets, sorted."""
    folder = resources.files(_TARGETS_PACKAGE)
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


def list_targets() -> list[tuple[str, str]]:
    """(name, Target.summary()) for every built-in target; the summary starts with the name."""
    return [(name, load_target(name).summary()) for name in builtin_names()]


def load_target(name_or_path: str | PathLike[str]) -> Target:
    """Load a built-in target by name, or a user's target file by path.

    A string without a path separator or `.toml` suffix that names a built-in loads it;
    anything else is a path. Every problem raises a one-line SnnmapError that names the file,
    the dotted key and what is allowed.
    """
    arg = str(name_or_path)
    if isinstance(name_or_path, str) and arg in builtin_names():
        where = f"built-in target {arg}.toml"
        text = resources.files(_TARGETS_PACKAGE).joinpath(f"{arg}.toml").read_text(encoding="utf-8")
    else:
        where = arg
        text = _read_file(Path(name_or_path), looks_like_name="/" not in arg and not arg.endswith(".toml"))
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SnnmapError(f"{where}: invalid TOML: {exc}; fix the syntax") from None
    return _build(data, where)


def _read_file(path: Path, *, looks_like_name: bool) -> str:
    if path.is_dir():
        raise SnnmapError(f"{path} is a directory, not a target file; pass the path of a .toml file")
    if not path.exists():
        if looks_like_name:
            raise SnnmapError(
                f"unknown target {str(path)!r}; use one of {', '.join(builtin_names())} "
                "or the path of a .toml target file"
            )
        raise SnnmapError(
            f"target file {path} does not exist; pass an existing .toml file "
            f"or a built-in name ({', '.join(builtin_names())})"
        )
    try:
        return path.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise SnnmapError(f"{path} is not UTF-8 text; save the target file as UTF-8 TOML") from None
    except OSError as exc:
        raise SnnmapError(f"cannot read target file {path}: {exc.strerror}; check that it is readable") from None


def _check_keys(where: str, prefix: str, got: Mapping[str, Any], want: list[str], optional: tuple[str, ...] = ()) -> None:
    valid = [prefix + w for w in want] + [p for p in field_paths() if "." in p]
    for key in got:
        if key not in want:
            raise SnnmapError(f"{where}: unknown key {prefix}{key}; {_suggest(prefix + key, valid)}")
    for key in want:
        if key not in got and key not in optional:
            raise SnnmapError(f"{where}: missing key {prefix}{key}; add it ({_describe(prefix, key)})")


def _describe(prefix: str, key: str) -> str:
    if not prefix:
        if key in _SECTIONS:
            return f"a table [{key}] with keys " + ", ".join(f.name for f in dataclasses.fields(_SECTIONS[key]))
        return "a table of citations, may be empty" if key == "sources" else "a string"
    if ".memory[" in prefix:
        return allowed(WeightMemory, key)
    if prefix.startswith("core_group["):
        return "the group's name, a string" if key == "name" else f"its number of cores, {allowed(CoreGroup, key)}"
    return allowed(_SECTIONS[prefix[:-1]], key)


def _flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in table.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = value
    return out


def _build(data: dict[str, Any], where: str) -> Target:
    _check_keys(where, "", data, list(_TOP_LEVEL), ("core_group",))
    for key in ("name", "description"):
        if not isinstance(data[key], str):
            raise SnnmapError(f"{where}: {key} has type {toml_type(data[key])}; use a string")
    parts: dict[str, Any] = {}
    for section, cls in _SECTIONS.items():
        table = data[section]
        if not isinstance(table, dict):
            raise SnnmapError(f"{where}: {section} has type {toml_type(table)}; write it as a table [{section}]")
        parts[section] = _section(where, section, cls, table)
    groups = tuple(_group(where, i, entry, data["core"]) for i, entry in enumerate(_array(where, "core_group", data.get("core_group", []))))
    if not isinstance(data["sources"], dict):
        raise SnnmapError(f"{where}: sources has type {toml_type(data['sources'])}; write it as a table [sources]")
    sources = _flatten(data["sources"])
    for path, citation in sources.items():
        if not isinstance(citation, str):
            raise SnnmapError(f"{where}: sources.{path} has type {toml_type(citation)}; use a citation string")
    try:
        return Target(data["name"], data["description"], sources=sources, origin=where, groups=groups, **parts)
    except FieldError as exc:
        raise SnnmapError(f"{where}: {exc.key} {exc.problem}") from None


def _section(where: str, section: str, cls: type, table: dict[str, Any]) -> Any:
    fields = dataclasses.fields(cls)
    _check_keys(where, f"{section}.", table, [f.name for f in fields], tuple(f.name for f in fields if f.default is not dataclasses.MISSING))
    values = dict(table)
    if cls is Core:
        values["memory"] = tuple(_memory_entry(where, f"{section}.memory[{i}]", m) for i, m in enumerate(_array(where, f"{section}.memory", table.get("memory", []))))
    try:
        return cls(**values)
    except FieldError as exc:
        raise SnnmapError(f"{where}: {section}.{exc.key} {exc.problem}") from None


def _array(where: str, key: str, value: Any) -> list[dict[str, Any]]:
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, dict) for v in value):
        raise SnnmapError(f"{where}: {key} has type {toml_type(value)}; write it as an array of tables [[{key}]]")
    return value


def _memory_entry(where: str, key: str, table: dict[str, Any]) -> WeightMemory:
    if isinstance(table, WeightMemory):
        return table
    _check_keys(where, f"{key}.", table, list(_MEMORY_KEYS))
    try:
        return WeightMemory(**table)
    except FieldError as exc:
        raise SnnmapError(f"{where}: {key}.{exc.key} {exc.problem}") from None


def _group(where: str, i: int, entry: dict[str, Any], core: dict[str, Any]) -> CoreGroup:
    """Group i: its keys over the [core] table (its own memories, if it lists any, replace the core's)."""
    name = entry.get("name", f"#{i}")
    label = f"core_group[{name}]"
    core_keys = [f.name for f in dataclasses.fields(Core)]
    _check_keys(where, f"{label}.", entry, [*_GROUP_KEYS, *core_keys], tuple(core_keys))
    if not isinstance(entry["name"], str) or not _NAME.fullmatch(entry["name"]):
        raise SnnmapError(f"{where}: {label}.name = {toml_repr(entry['name'])} is not a valid group name; use letters, digits, '.', '_' or '-'")
    merged = {**core, **{k: v for k, v in entry.items() if k not in _GROUP_KEYS}}
    try:
        return CoreGroup(entry["name"], entry["count"], _section(where, label, Core, merged))
    except FieldError as exc:
        raise SnnmapError(f"{where}: {label}.{exc.key} {exc.problem}") from None


def target_to_data(target: Target) -> dict[str, Any]:
    """The target as the plain tables of its TOML file (JSON-ready), for embedding in a program."""
    data: dict[str, Any] = {"name": target.name, "description": target.description}
    for section in _SECTIONS:
        data[section] = dataclasses.asdict(getattr(target, section))
    if target.groups:
        data["core_group"] = [{"name": g.name, "count": g.count, **dataclasses.asdict(g.core)} for g in target.groups]
    data["sources"] = dict(target.sources)
    return data


def target_from_data(data: dict[str, Any], where: str) -> Target:
    """Rebuild a target from :func:`target_to_data` output, validating it like a file."""
    return _build(data, where)
