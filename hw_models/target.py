"""Target descriptions as data: the schema (frozen dataclasses) and the TOML loader.

A target file has the top-level keys `name`, `description` and the tables [chip], [core],
[neuron], [energy], [timing] and [sources]; every key of every table is required, except
those with a default (``neuron.synaptic_current``, false: targets written before CUBA
neurons still load; ``neuron.weight_exponent``, "population": targets written before per-projection
exponents still load), and no other key is accepted. [sources] maps a dotted field path (``core.neurons_per_core``, or a
table name such as ``energy``) to its citation; it may be empty. Built-in targets are the
files in `snnmap.hw_models.targets`, read with importlib.resources.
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

from snnmap.errors import SnnmapError
from snnmap.hw_models._fields import FieldError, allowed, bounded, check_fields, toml_type
from snnmap.hw_models.neuron import NeuronSpec

_TARGETS_PACKAGE = "snnmap.hw_models.targets"
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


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

    def __post_init__(self) -> None:
        check_fields(self)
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


@dataclass(frozen=True)
class Core:
    """Per-core budgets. `max_fanout` counts destination cores per core.

    conv_weight_storage "expanded": every synapse of a convolution stores its weight;
    "shared": a kernel is stored once per core. A stored synapse takes weight_bits +
    synapse_index_bits; a routing entry (one source neuron to one destination core)
    takes routing_entry_bits of routing_memory_bits.
    """

    neurons_per_core: int = bounded(1, 1 << 32)
    synapse_memory_bits: int = bounded(1, 1 << 48)
    max_input_axons: int = bounded(1, 1 << 32)
    max_fanout: int = bounded(1, 1 << 32)
    conv_weight_storage: Literal["expanded", "shared"]
    routing_memory_bits: int = bounded(1, 1 << 48)
    synapse_index_bits: int = bounded(0, 64)
    routing_entry_bits: int = bounded(1, 1024)

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class Energy:
    """Energy per operation in pJ and static power in mW.

    mac_pj and ac_pj are the conventional-arithmetic figures used for the CNN comparison.
    spike_packet_pj is charged per packet (one per spike and destination core, SANA-FE's
    message); spike_generated_pj (optional, default 0) once per spike a neuron emits, as
    SANA-FE's soma ``energy_spike_out``.
    """

    synaptic_op_pj: float = bounded(0.0)
    neuron_update_active_pj: float = bounded(0.0)
    neuron_update_inactive_pj: float = bounded(0.0)
    spike_packet_pj: float = bounded(0.0)
    hop_east_west_pj: float = bounded(0.0)
    hop_north_south_pj: float = bounded(0.0)
    static_power_mw: float = bounded(0.0)
    mac_pj: float = bounded(0.0)
    ac_pj: float = bounded(0.0)
    spike_generated_pj: float = bounded(0.0, default=0.0)

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class Timing:
    """Time per operation in ns, a clock for converting to cycles, and a barrier model.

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

    clock_mhz: float = bounded(1e-6)
    synaptic_op_ns: float = bounded(0.0)
    neuron_update_ns: float = bounded(0.0)
    spike_packet_ns: float = bounded(0.0)
    hop_east_west_ns: float = bounded(0.0)
    hop_north_south_ns: float = bounded(0.0)
    barrier_model: Literal["linear", "constant", "table"]
    barrier_min_ns: float = bounded(0.0)
    barrier_max_ns: float = bounded(0.0)
    barrier_max_tiles: int = bounded(1, 1 << 32)
    neuron_update_active_ns: float = bounded(0.0, default=0.0)
    spike_generated_ns: float = bounded(0.0, default=0.0)
    message_in_ns: float = bounded(0.0, default=0.0)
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
        table = self.barrier_table
        fix = "write [[tiles, ns], ...] with whole tiles ascending from 1 and ns >= 0"
        try:
            pairs = tuple((entry[0], entry[1]) for entry in table) if isinstance(table, (list, tuple)) else None
        except (TypeError, IndexError, KeyError):
            pairs = None
        ok = pairs is not None and all(
            len(entry) == 2 and type(t) is int and t >= 1 and isinstance(ns, (int, float)) and not isinstance(ns, bool) and ns >= 0
            for entry, (t, ns) in zip(table, pairs))
        if not ok or [t for t, _ in pairs] != sorted({t for t, _ in pairs}) or (pairs and pairs[0][0] != 1):
            raise FieldError("Timing", "barrier_table", f"is not a table of (tiles, ns) pairs; {fix}")
        object.__setattr__(self, "barrier_table", tuple((int(t), float(ns)) for t, ns in pairs))
        if self.barrier_model == "table" and not pairs:
            raise FieldError("Timing", "barrier_table", f"is empty but barrier_model = \"table\"; {fix}")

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
_TOP_LEVEL = ("name", "description", *_SECTIONS, "sources")


def field_paths() -> list[str]:
    """Every dotted path a [sources] entry may name: the top-level keys, tables and their fields."""
    paths = ["name", "description", *_SECTIONS]
    for section, cls in _SECTIONS.items():
        paths += [f"{section}.{f.name}" for f in dataclasses.fields(cls)]
    return paths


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

    def __post_init__(self) -> None:
        check_fields(self)
        if not _NAME.fullmatch(self.name):
            raise FieldError(
                "Target",
                "name",
                f"= {self.name!r} is not a valid target name; "
                "use letters, digits, '.', '_' or '-', starting with a letter or digit",
            )
        valid = set(field_paths())
        for path, citation in self.sources.items():
            if path not in valid:
                raise FieldError("Target", f"sources.{path}", f"names no field; {_suggest(path, valid)}")
            if not isinstance(citation, str) or not citation.strip():
                raise FieldError("Target", f"sources.{path}", "must be a non-empty citation string")

    def source(self, path: str) -> str | None:
        """The citation of a dotted field path, falling back to its table's citation."""
        return self.sources.get(path) or self.sources.get(path.split(".")[0])

    def summary(self) -> str:
        """One line, e.g. 'generic-core: 128 cores/chip x up to 16 chips, 1024 neurons and ...'."""
        c, k, n = self.chip, self.core, self.neuron
        return (
            f"{self.name}: {c.cores_per_chip} cores/chip x up to {c.max_chips} "
            f"chip{'s' if c.max_chips != 1 else ''}, {k.neurons_per_core} neurons and "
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
    _check_keys(where, "", data, list(_TOP_LEVEL))
    for key in ("name", "description"):
        if not isinstance(data[key], str):
            raise SnnmapError(f"{where}: {key} has type {toml_type(data[key])}; use a string")
    parts: dict[str, Any] = {}
    for section, cls in _SECTIONS.items():
        table = data[section]
        if not isinstance(table, dict):
            raise SnnmapError(f"{where}: {section} has type {toml_type(table)}; write it as a table [{section}]")
        fields = dataclasses.fields(cls)
        _check_keys(where, f"{section}.", table, [f.name for f in fields], tuple(f.name for f in fields if f.default is not dataclasses.MISSING))
        try:
            parts[section] = cls(**table)
        except FieldError as exc:
            raise SnnmapError(f"{where}: {section}.{exc.key} {exc.problem}") from None
    if not isinstance(data["sources"], dict):
        raise SnnmapError(f"{where}: sources has type {toml_type(data['sources'])}; write it as a table [sources]")
    sources = _flatten(data["sources"])
    for path, citation in sources.items():
        if not isinstance(citation, str):
            raise SnnmapError(f"{where}: sources.{path} has type {toml_type(citation)}; use a citation string")
    try:
        return Target(data["name"], data["description"], sources=sources, origin=where, **parts)
    except FieldError as exc:
        raise SnnmapError(f"{where}: {exc.key} {exc.problem}") from None


def target_to_data(target: Target) -> dict[str, Any]:
    """The target as the plain tables of its TOML file (JSON-ready), for embedding in a program."""
    data: dict[str, Any] = {"name": target.name, "description": target.description}
    for section in _SECTIONS:
        data[section] = dataclasses.asdict(getattr(target, section))
    data["sources"] = dict(target.sources)
    return data


def target_from_data(data: dict[str, Any], where: str) -> Target:
    """Rebuild a target from :func:`target_to_data` output, validating it like a file."""
    return _build(data, where)
