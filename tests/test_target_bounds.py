"""Every number of a target file is bounded.

Each numeric key of generic-core, and the first and last of every table of the other built-in
targets (with every key of their core groups, weight memories and barrier tables), is set to a
non-finite, huge, negative, zero (where zero means nothing) or wrongly typed value; load_target
refuses each with one line that names the key, the value and the valid range, and so does the
CLI. The edge values that stay physical (zero energies, the ceilings) still load.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import re
import tomllib
import typing
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import pytest

from snnmap.cli import main
from snnmap.errors import SnnmapError
from snnmap.hw_models import load_target
from snnmap.hw_models.neuron import NeuronSpec
from snnmap.hw_models.target import Chip, Core, CoreGroup, Energy, Timing, WeightMemory, builtin_names

_TABLES: dict[str, type] = {"chip": Chip, "core": Core, "neuron": NeuronSpec, "energy": Energy, "timing": Timing}
_BUILTINS = {name: tomllib.loads(resources.files("snnmap.hw_models.targets").joinpath(f"{name}.toml").read_text("utf-8"))
             for name in builtin_names()}
_OTHERS = [name for name in _BUILTINS if name != "generic-core"]

PJ_MAX, MW_MAX, NS_MAX, MHZ_MIN, MHZ_MAX = 1e6, 1e6, 1e9, 1e-6, 1e6


def _numbers(cls: type, kinds: tuple[type, ...] = (int, float)) -> list[str]:
    """The fields of ``cls`` declared as one of ``kinds``."""
    hints = typing.get_type_hints(cls)
    return [f.name for f in dataclasses.fields(cls) if hints[f.name] in kinds]


# Schema names ("table.field"; "memory.field" for a weight memory) whose zero is meaningful.
ZERO_VALID = {
    "chip.input_channels",
    "core.synapse_index_bits", "core.routing_entry_bits", "core.max_destination_cores", "core.layers_per_core", "core.bias_entries",
    "memory.entries",
    "neuron.synaptic_delay", "neuron.output_max_spikes_per_step", "neuron.input_shift", "neuron.threshold_shift",
    "neuron.bias_exponent_max", "neuron.decay_min", "neuron.current_decay_max", "neuron.weight_exponent_max",
    "neuron.output_synaptic_currents",
    *(f"energy.{name}" for name in _numbers(Energy)),
    *(f"timing.{name}" for name in _numbers(Timing) if name not in ("clock_mhz", "barrier_max_tiles")),
}


def _toml(value: Any) -> str:
    """``value`` as an inline TOML value (nan, inf and -inf spelled as TOML spells them)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {_toml(v)}" for k, v in value.items()) + "}"


def _dump(data: dict[str, Any]) -> str:
    """A parsed target file written back as TOML: top-level values first, then one header per table."""
    lines = [f"{json.dumps(k)} = {_toml(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for key, table in data.items():
        if isinstance(table, dict):
            lines += [f"[{key}]", *(f"{json.dumps(k)} = {_toml(v)}" for k, v in table.items())]
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class Bad:
    """Built-in ``target`` with the value at ``path`` (into its parsed file) replaced by ``value``;
    ``key`` is the dotted key the error must name."""

    target: str
    path: tuple[str | int, ...]
    key: str
    value: Any

    def data(self) -> dict[str, Any]:
        data = copy.deepcopy(_BUILTINS[self.target])
        *parents, leaf = self.path
        table: Any = data
        for part in parents:
            table = table[part]
        table[leaf] = self.value
        return data

    @property
    def id(self) -> str:
        return f"{self.target}:{self.key}={_toml(self.value)}"


def _bad_values(hint: type, zero_valid: bool) -> list[Any]:
    """Values no field of type ``hint`` (int or float) accepts; zero too unless ``zero_valid``."""
    values: list[Any] = [math.nan, math.inf, -math.inf, 1e308, hint(-1), "1", True, False]
    if not zero_valid:
        values.append(hint(0))
    values += [1.0, 2**62] if hint is int else [1e12]
    return values


def _numeric(cls: type, table: dict[str, Any], every: bool) -> list[tuple[str, type]]:
    """The numeric fields of ``cls`` to vary: every one (also those ``table`` leaves out) when ``every``,
    else the first and the last that ``table`` sets."""
    hints = typing.get_type_hints(cls)
    names = [name for name in _numbers(cls) if every or name in table]
    if not every:
        names = sorted(set(names[:1] + names[-1:]), key=names.index)
    return [(name, hints[name]) for name in names]


def _keys(target: str, every: bool) -> Iterator[tuple[tuple[str | int, ...], str, str, type]]:
    """(path, dotted key, schema name, declared type) of the numeric keys of ``target`` to vary:
    the tables' (see :func:`_numeric`), and every numeric key of its core groups and weight memories."""
    data = _BUILTINS[target]
    for section, cls in _TABLES.items():
        for name, hint in _numeric(cls, data[section], every):
            yield (section, name), f"{section}.{name}", f"{section}.{name}", hint
    memories = [(("core", "memory", j), f"core.memory[{j}]") for j in range(len(data["core"].get("memory", [])))]
    for i, group in enumerate(data.get("core_group", [])):
        label = f"core_group[{group['name']}]"
        yield ("core_group", i, "count"), f"{label}.count", "core_group.count", int
        for name, hint in _numeric(Core, group, every=False):
            yield ("core_group", i, name), f"{label}.{name}", f"core.{name}", hint
        memories += [(("core_group", i, "memory", j), f"{label}.memory[{j}]") for j in range(len(group.get("memory", [])))]
    for path, label in memories:
        for name, hint in _numeric(WeightMemory, {}, every=True):
            yield (*path, name), f"{label}.{name}", f"memory.{name}", hint


def _barrier_variants(target: str) -> Iterator[Bad]:
    """Bad tiles and bad times in each entry of ``target``'s barrier table."""
    table = _BUILTINS[target]["timing"].get("barrier_table", [])
    for i, (tiles, ns) in enumerate(table):
        for bad_ns in (math.nan, math.inf, -math.inf, 1e308, -1.0, NS_MAX * 10, "1", True):
            yield Bad(target, ("timing", "barrier_table", i), "timing.barrier_table", [tiles, bad_ns])
        for bad_tiles in (0, -1, 2**62, 1.0, math.inf, True):
            yield Bad(target, ("timing", "barrier_table", i), "timing.barrier_table", [bad_tiles, ns])


def _variants(target: str, every: bool) -> list[Bad]:
    out = [Bad(target, path, key, value) for path, key, schema, hint in _keys(target, every)
           for value in _bad_values(hint, schema in ZERO_VALID)]
    return out + list(_barrier_variants(target))


GENERIC = _variants("generic-core", every=True)
OTHERS = [bad for name in _OTHERS for bad in _variants(name, every=False)]


def _write(tmp_path: Path, data: dict[str, Any], name: str = "t.toml") -> Path:
    path = tmp_path / name
    path.write_text(_dump(data), encoding="utf-8")
    return path


def _refusal(path: Path) -> str:
    with pytest.raises(SnnmapError) as info:
        load_target(path)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{path}: "), message
    return message


@pytest.mark.parametrize("bad", GENERIC + OTHERS, ids=lambda b: b.id)
def test_a_bad_number_is_refused_with_its_key_value_and_range(tmp_path: Path, bad: Bad) -> None:
    message = _refusal(_write(tmp_path, bad.data()))
    if bad.key == "timing.barrier_table":
        assert f"timing.barrier_table entry {bad.path[-1]} = {_toml(bad.value)} is out of range" in message, message
    else:
        assert f"{bad.key} = {_toml(bad.value)} " in message, message
        assert "is out of range; use " in message or "has type " in message, message
    assert re.search(r" in -?\d[\w.+-]*\.\.\d[\w.+-]*", message), message


def test_the_corpus_covers_every_numeric_key_and_every_table() -> None:
    assert len(GENERIC) >= 272
    file_keys = {f"{s}.{k}" for s in _TABLES for k, v in _BUILTINS["generic-core"][s].items()
                 if isinstance(v, (int, float)) and not isinstance(v, bool)}
    assert file_keys <= {b.key for b in GENERIC}
    assert len(_OTHERS) >= 3
    for name in _OTHERS:
        varied = {b.key.split(".")[0].split("[")[0] for b in OTHERS if b.target == name}
        expected = {*_TABLES, *(["core_group"] if "core_group" in _BUILTINS[name] else [])}
        assert expected <= varied, (name, varied)
    assert any(b.key == "timing.barrier_table" for b in OTHERS)
    assert any(".memory[" in b.key for b in OTHERS)


@pytest.mark.parametrize("name", sorted(_BUILTINS))
def test_the_dump_round_trips_every_builtin(tmp_path: Path, name: str) -> None:
    assert load_target(_write(tmp_path, _BUILTINS[name])) == load_target(name)


def test_every_numeric_field_declares_finite_bounds() -> None:
    for cls in (*_TABLES.values(), WeightMemory, CoreGroup):
        for f in dataclasses.fields(cls):
            if f.name in _numbers(cls):
                lo, hi = f.metadata["lo"], f.metadata["hi"]
                assert math.isfinite(lo) and math.isfinite(hi) and lo <= hi, (cls.__name__, f.name)


def _generic(**tables: dict[str, Any]) -> dict[str, Any]:
    data = copy.deepcopy(_BUILTINS["generic-core"])
    for section, values in tables.items():
        data[section].update(values)
    return data


@pytest.mark.parametrize("key", sorted(k for k in ZERO_VALID if k.split(".")[0] in _TABLES))
def test_zero_loads_where_it_is_meaningful(tmp_path: Path, key: str) -> None:
    section, name = key.split(".")
    beside = {"barrier_min_ns": 0} if name == "barrier_max_ns" else {}  # the maximum is at least the minimum
    target = load_target(_write(tmp_path, _generic(**{section: {name: 0, **beside}})))
    value = getattr(getattr(target, section), name)
    assert value == 0 and type(value) is typing.get_type_hints(_TABLES[section])[name]


def test_the_ceilings_and_the_floors_load(tmp_path: Path) -> None:
    energy = {name: MW_MAX if name == "static_power_mw" else PJ_MAX for name in _numbers(Energy, (float,))}
    timing = {name: NS_MAX for name in _numbers(Timing, (float,)) if name != "clock_mhz"}
    top = load_target(_write(tmp_path, _generic(energy=energy, timing={**timing, "clock_mhz": MHZ_MAX})))
    assert top.energy.synaptic_op_pj == PJ_MAX and top.energy.static_power_mw == MW_MAX and top.timing.barrier_ns(10**6) == NS_MAX
    floor = load_target(_write(tmp_path, _generic(energy=dict.fromkeys(energy, 0.0), timing={**dict.fromkeys(timing, 0.0), "clock_mhz": MHZ_MIN})))
    assert floor.timing.cycles(NS_MAX) == pytest.approx(1.0)
    table = load_target(_write(tmp_path, _generic(timing={"barrier_model": "table", "barrier_table": [[1, 0.0], [2**32, NS_MAX]]})))
    assert table.timing.barrier_ns(2**40) == NS_MAX


@pytest.mark.parametrize(("section", "name", "value"), [
    ("energy", "synaptic_op_pj", math.nextafter(PJ_MAX, math.inf)),
    ("energy", "static_power_mw", math.nextafter(MW_MAX, math.inf)),
    ("timing", "hop_east_west_ns", math.nextafter(NS_MAX, math.inf)),
    ("timing", "clock_mhz", math.nextafter(MHZ_MAX, math.inf)),
    ("timing", "clock_mhz", math.nextafter(MHZ_MIN, 0.0)),
    ("energy", "ac_pj", -5e-324),
])
def test_just_beyond_a_limit_is_refused(tmp_path: Path, section: str, name: str, value: float) -> None:
    message = _refusal(_write(tmp_path, _generic(**{section: {name: value}})))
    assert f"{section}.{name} = {value!r} is out of range; use a finite number in " in message


def test_integers_are_numbers_but_numbers_are_not_integers(tmp_path: Path) -> None:
    target = load_target(_write(tmp_path, _generic(energy={"ac_pj": 1}, timing={"clock_mhz": 1000})))
    assert type(target.energy.ac_pj) is float and type(target.timing.clock_mhz) is float
    assert "core.neurons_per_core = 1024.0 has type float; use an integer in 1..4294967296" in _refusal(
        _write(tmp_path, _generic(core={"neurons_per_core": 1024.0})))


# --- through the CLI ------------------------------------------------------------------------

_CLI_FILES: dict[str, Bad] = {
    "sop-inf.toml": Bad("generic-core", ("energy", "synaptic_op_pj"), "energy.synaptic_op_pj", math.inf),
    "update-nan.toml": Bad("generic-core", ("timing", "neuron_update_ns"), "timing.neuron_update_ns", math.nan),
    "static-huge.toml": Bad("generic-core", ("energy", "static_power_mw"), "energy.static_power_mw", 1e308),
    "clock-zero.toml": Bad("generic-core", ("timing", "clock_mhz"), "timing.clock_mhz", 0.0),
    "state-bool.toml": Bad("generic-core", ("neuron", "state_bits"), "neuron.state_bits", True),
    "chips-negative.toml": Bad("generic-core", ("chip", "max_chips"), "chip.max_chips", -1),
    "barrier-inf.toml": Bad("loihi", ("timing", "barrier_table", 3), "timing.barrier_table", [29, math.inf]),
    "count-huge.toml": Bad("xylo-audio2", ("core_group", 1, "count"), "core_group[output].count", 2**62),
}

CASES: list[tuple[list[str] | str, str]] = [
    (["compile", "TINY", "--target", "B/sop-inf.toml", "-o", "OUT"], "energy.synaptic_op_pj = inf is out of range; use a finite number in 0..1e6"),
    (["compile", "TINY", "--target", "B/update-nan.toml", "-o", "OUT"], "timing.neuron_update_ns = nan is out of range; use a finite number in 0..1e9"),
    (["compile", "TINY", "--target", "B/static-huge.toml", "-o", "OUT"], "energy.static_power_mw = 1e+308 is out of range; use a finite number in 0..1e6"),
    (["compile", "TINY", "--target", "B/clock-zero.toml", "-o", "OUT"], "timing.clock_mhz = 0.0 is out of range; use a finite number in 1e-6..1e6"),
    (["compile", "TINY", "--target", "B/state-bool.toml", "-o", "OUT"], "neuron.state_bits = true has type boolean; use an integer in 2..32"),
    (["compile", "TINY", "--target", "B/chips-negative.toml", "-o", "OUT"], "chip.max_chips = -1 is out of range; use an integer in 1..1048576"),
    (["compile", "TINY", "--target", "B/barrier-inf.toml", "-o", "OUT"], "timing.barrier_table entry 3 = [29, inf] is out of range"),
    ("compile TINY --target B/count-huge.toml -o OUT", "core_group[output].count = 4611686018427387904 is out of range; use an integer in 1..16777216"),
]


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A tiny model and the bad target files of :data:`CASES`."""
    from snnmap.modelfile import save_model
    from snnmap.models import LidarConfig, build_model

    b = tmp_path_factory.mktemp("bounds")
    save_model(build_model("lidar-snn", LidarConfig(channels=(2,), fc1=8, fc2=4, fc3=4), seed=0), b / "tiny.pt")
    for name, bad in _CLI_FILES.items():
        _write(b, bad.data(), name)
    return {"B": b, "TINY": b / "tiny.pt"}


def _argv(command: list[str] | str, corpus: dict[str, Path], out: Path) -> list[str]:
    words = command.split() if isinstance(command, str) else command
    return [str(out) if w == "OUT" else str(corpus["TINY"]) if w == "TINY" else str(corpus["B"] / w[2:]) if w.startswith("B/") else w
            for w in words]


@pytest.mark.usefixtures("one_torch_thread")
@pytest.mark.parametrize(("command", "message"), CASES, ids=[c[1].split(" =")[0] for c in CASES])
def test_the_cli_refuses_a_bad_target_with_one_line(corpus: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                    command: list[str] | str, message: str) -> None:
    out = tmp_path / "out"
    capsys.readouterr()
    try:
        code = main(_argv(command, corpus, out))
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("snnmap: error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    assert message in err, err
    assert not out.exists()


def test_every_cli_case_has_its_file() -> None:
    named = {w[2:] for command, _ in CASES for w in (command.split() if isinstance(command, str) else command) if w.startswith("B/")}
    assert named == set(_CLI_FILES)


@pytest.mark.usefixtures("one_torch_thread")
def test_the_cli_compiles_at_the_ceilings_with_finite_figures(corpus: dict[str, Path], tmp_path: Path) -> None:
    energy = {name: MW_MAX if name == "static_power_mw" else PJ_MAX for name in _numbers(Energy, (float,))}
    timing = {name: NS_MAX for name in _numbers(Timing, (float,)) if name != "clock_mhz"}
    path = _write(tmp_path, _generic(energy=energy, timing={**timing, "clock_mhz": MHZ_MAX}), "ceilings.toml")
    out = tmp_path / "out"
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        assert main(["compile", str(corpus["TINY"]), "--target", str(path), "--calibration-frames", "2", "-o", str(out)]) == 0
    totals = json.loads((out / "report.json").read_text())["totals"]
    assert all(math.isfinite(totals[k]) and totals[k] > 0 for k in ("energy_pj", "latency_cycles", "latency_us")), totals
