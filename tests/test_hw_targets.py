"""The target schema and loader: the built-in target, and a one-line error for every kind of bad file."""

from __future__ import annotations

import copy
import dataclasses
import json
import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from snnmap.errors import SnnmapError
from snnmap.hw_models.neuron import NeuronSpec
from snnmap.hw_models.target import Target, field_paths, list_targets, load_target
from conftest import examples

_BUILTIN_TEXT = resources.files("snnmap.hw_models.targets").joinpath("generic-core.toml").read_text("utf-8")
_BUILTIN = tomllib.loads(_BUILTIN_TEXT)


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    return repr(v)


def _dump(data: dict[str, Any]) -> str:
    def pairs(table: dict[str, Any], prefix: str = "") -> list[str]:
        out: list[str] = []
        for k, v in table.items():
            out += pairs(v, f"{prefix}{k}.") if isinstance(v, dict) else [f"{prefix}{k} = {_value(v)}"]
        return out

    lines = [f"{k} = {_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines += [f"[{k}]", *pairs(v)]
    return "\n".join(lines) + "\n"


def _write(tmp_path: Path, data: dict[str, Any], name: str = "t.toml") -> Path:
    path = tmp_path / name
    path.write_text(_dump(data), encoding="utf-8")
    return path


def _variant(**changes: Any) -> dict[str, Any]:
    """The built-in data with 'section.key' set (value given) or deleted (value ...)."""
    data = copy.deepcopy(_BUILTIN)
    for dotted, value in changes.items():
        *parents, key = dotted.split("__")
        table = data
        for p in parents:
            table = table[p]
        if value is ...:
            del table[key]
        else:
            table[key] = value
    return data


def _error(tmp_path: Path, data: dict[str, Any] | str) -> str:
    path = tmp_path / "bad.toml"
    path.write_text(data if isinstance(data, str) else _dump(data), encoding="utf-8")
    with pytest.raises(SnnmapError) as info:
        load_target(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(str(path)), message
    return message


def test_builtin_loads() -> None:
    t = load_target("generic-core")
    assert t.name == "generic-core"
    assert (t.chip.cores_per_chip, t.chip.mesh_rows, t.chip.mesh_cols, t.chip.cores_per_tile) == (128, 4, 8, 4)
    assert t.core.neurons_per_core == 1024 and t.core.synapse_memory_bits == 128 * 1024 * 8
    assert (t.core.max_input_axons, t.core.max_fanout, t.core.conv_weight_storage) == (4096, 4096, "expanded")
    n = t.neuron
    assert (n.weight_bits, n.state_bits, n.decay, n.decay_bits) == (8, 24, "multiplicative", 12)
    assert (n.rounding, n.overflow, n.threshold_compare, n.reset) == ("toward_zero", "saturate", ">=", "zero")
    assert (n.max_spikes_per_step, n.synaptic_delay, n.per_channel_weight_scales) == (1, 0, True)
    assert (t.energy.synaptic_op_pj, t.energy.mac_pj, t.energy.ac_pj) == (23.6, 4.6, 0.9)
    assert t.timing.barrier_ns(1) == 113.0 and t.timing.barrier_ns(32) == pytest.approx(465.0)
    assert t.summary() == (
        "generic-core: 128 cores/chip x up to 16 chips, 1024 neurons and 128 KiB synapses per core, "
        "8-bit weights, 24-bit membrane"
    )


def _unused_optional(target: Target, path: str) -> bool:
    """An optional [energy] or [timing] key the file leaves out (at its default): nothing to cite."""
    section, _, name = path.partition(".")
    if section not in ("energy", "timing"):
        return False
    f = next(f for f in dataclasses.fields(getattr(target, section)) if f.name == name)
    return f.default is not dataclasses.MISSING and getattr(getattr(target, section), name) == f.default


def test_builtin_cites_every_number() -> None:
    t = load_target("generic-core")
    leaves = [p for p in field_paths() if "." in p and not _unused_optional(t, p)]
    assert [p for p in leaves if t.source(p) is None] == []
    commented = {}
    section = ""
    for line in _BUILTIN_TEXT.splitlines():
        if m := re.match(r"\[(\w+)\]", line):
            section = m.group(1)
        elif section != "sources" and (m := re.match(r"(\w+)\s*=.*#\s*(.+)", line)):
            commented[f"{section}.{m.group(1)}"] = m.group(2)
    assert set(commented) == set(leaves)
    for path, comment in commented.items():
        assert ("unconfirmed placeholder" in comment) == ("unconfirmed placeholder" in t.sources[path]), path
        assert comment.startswith("choice") == t.sources[path].startswith("choice"), path


def test_list_targets_round_trip() -> None:
    listed = list_targets()
    assert ("generic-core", load_target("generic-core").summary()) in listed
    for name, summary in listed:
        assert load_target(name).summary() == summary
        assert summary.startswith(name + ": ") and "\n" not in summary


def test_path_loads_like_builtin(tmp_path: Path) -> None:
    path = tmp_path / "mine.toml"
    path.write_text(_BUILTIN_TEXT, encoding="utf-8")
    assert load_target(path) == load_target("generic-core")
    assert load_target(str(path)).origin == str(path)
    assert load_target(_write(tmp_path, _BUILTIN)) == load_target("generic-core")


def test_missing_file_directory_and_unknown_name(tmp_path: Path) -> None:
    with pytest.raises(SnnmapError, match=r"does not exist; .*generic-core"):
        load_target(tmp_path / "nope.toml")
    with pytest.raises(SnnmapError, match="is a directory"):
        load_target(tmp_path)
    with pytest.raises(SnnmapError, match=r"unknown target 'loihi9'; use one of generic-core"):
        load_target("loihi9")


def test_bad_syntax_and_encoding(tmp_path: Path) -> None:
    assert re.search(r"invalid TOML: .*line 1.*; fix the syntax", _error(tmp_path, "name = = 3\n"))
    path = tmp_path / "latin.toml"
    path.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(SnnmapError, match="not UTF-8"):
        load_target(path)


@pytest.mark.parametrize(
    ("changes", "expected"),
    [
        ({"core__neurons_per_cor": 1}, "unknown key core.neurons_per_cor; did you mean core.neurons_per_core?"),
        ({"core__cores_per_chip": 1}, "unknown key core.cores_per_chip; did you mean chip.cores_per_chip?"),
        ({"chips": {}}, "unknown key chips; did you mean chip?"),
        ({"neuron__zzz": 1}, "unknown key neuron.zzz; valid keys in [neuron] are weight_bits, state_bits"),
        ({"sources__core__neurons": "x"}, "sources.core.neurons names no field; did you mean core.neurons_per_core?"),
    ],
)
def test_unknown_keys_suggest(tmp_path: Path, changes: dict[str, Any], expected: str) -> None:
    assert expected in _error(tmp_path, _variant(**changes))


def test_missing_keys(tmp_path: Path) -> None:
    assert "missing key core.max_fanout; add it (an integer in 1..4294967296)" in _error(
        tmp_path, _variant(core__max_fanout=...)
    )
    assert "missing key timing; add it (a table [timing] with keys clock_mhz" in _error(
        tmp_path, _variant(timing=...)
    )
    assert "missing key sources" in _error(tmp_path, _variant(sources=...))


@pytest.mark.parametrize(
    ("changes", "expected"),
    [
        ({"neuron__weight_bits": True}, "neuron.weight_bits = true has type boolean; use an integer in 1..32"),
        ({"neuron__per_channel_weight_scales": 1}, "per_channel_weight_scales = 1 has type integer; use true or false"),
        ({"core__neurons_per_core": 1024.0}, "core.neurons_per_core = 1024.0 has type float; use an integer"),
        ({"energy__synaptic_op_pj": "23.6"}, 'energy.synaptic_op_pj = "23.6" has type string; use a finite number in 0..1e6'),
        ({"energy__ac_pj": False}, "energy.ac_pj = false has type boolean"),
        ({"name": 3}, "name has type integer; use a string"),
        ({"chip": 5}, "chip has type integer; write it as a table [chip]"),
        ({"sources__energy__ac_pj": 1}, "sources.energy.ac_pj has type integer; use a citation string"),
    ],
)
def test_wrong_types(tmp_path: Path, changes: dict[str, Any], expected: str) -> None:
    assert expected in _error(tmp_path, _variant(**changes))


def test_int_accepted_for_float(tmp_path: Path) -> None:
    t = load_target(_write(tmp_path, _variant(energy__neuron_update_active_pj=81)))
    assert type(t.energy.neuron_update_active_pj) is float


@pytest.mark.parametrize(
    ("changes", "expected"),
    [
        ({"core__neurons_per_core": 0}, "core.neurons_per_core = 0 is out of range; use an integer in 1..4294967296"),
        ({"neuron__weight_bits": 33}, "neuron.weight_bits = 33 is out of range; use an integer in 1..32"),
        ({"neuron__decay_bits": 25}, "neuron.decay_bits = 25 is out of range; use an integer in 1..24"),
        ({"neuron__decay_bits": 0}, "neuron.decay_bits = 0 is out of range"),
        ({"neuron__synaptic_delay": 2}, "neuron.synaptic_delay = 2 is out of range; use an integer in 0..1"),
        ({"energy__hop_east_west_pj": -1.0}, "energy.hop_east_west_pj = -1.0 is out of range; use a finite number in 0..1e6"),
        ({"timing__clock_mhz": 0.0}, "timing.clock_mhz = 0.0 is out of range"),
        ({"neuron__threshold_compare": "=>"}, 'neuron.threshold_compare = "=>" is not allowed; use one of ">=", ">"'),
        ({"neuron__rounding": "nearest"}, 'neuron.rounding = "nearest" is not allowed; use one of "floor"'),
        ({"core__conv_weight_storage": "dense"}, 'use one of "expanded", "shared"'),
        ({"chip__mesh_rows": 2}, "chip.mesh_rows x mesh_cols = 2 x 8 tiles of 4 cores hold 64 cores, fewer than"),
        ({"neuron__weight_bits": 30}, "neuron.weight_bits = 30 is wider than state_bits = 24"),
        ({"neuron__max_spikes_per_step": 3}, 'neuron.max_spikes_per_step = 3 needs reset = "subtract"'),
        ({"timing__barrier_max_ns": 100.0}, "timing.barrier_max_ns = 100.0 is below barrier_min_ns = 113.0"),
        ({"name": "my target"}, "name = 'my target' is not a valid target name"),
    ],
)
def test_impossible_values(tmp_path: Path, changes: dict[str, Any], expected: str) -> None:
    assert expected in _error(tmp_path, _variant(**changes))


def test_direct_construction_validates() -> None:
    good = load_target("generic-core").neuron
    with pytest.raises(SnnmapError, match=r"^NeuronSpec.state_bits = 1 is out of range; use an integer in 2..32$"):
        dataclasses.replace(good, state_bits=1)
    assert isinstance(load_target("generic-core"), Target)


_neuron_values = st.fixed_dictionaries(
    {
        "weight_bits": st.integers(1, 16),
        "state_bits": st.integers(16, 32),
        "threshold_bits": st.integers(2, 16),
        "bias_bits": st.integers(1, 16),
        "decay": st.sampled_from(["multiplicative", "shift", "linear", "none"]),
        "decay_bits": st.integers(1, 24),
        "rounding": st.sampled_from(["floor", "toward_zero"]),
        "overflow": st.sampled_from(["saturate", "wrap"]),
        "threshold_compare": st.sampled_from([">=", ">"]),
        "reset": st.just("subtract"),
        "max_spikes_per_step": st.integers(1, 65535),
        "synaptic_delay": st.integers(0, 1),
        "per_channel_weight_scales": st.booleans(),
        "synaptic_current": st.booleans(),
    }
)


@settings(max_examples=examples(40), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(_neuron_values)
def test_random_valid_specs_load(tmp_path: Path, neuron: dict[str, Any]) -> None:
    assert load_target(_write(tmp_path, _variant(neuron=neuron))).neuron == NeuronSpec(**neuron)


_RANGES = {
    "neuron.weight_bits": (1, 32),
    "neuron.state_bits": (2, 32),
    "neuron.decay_bits": (1, 24),
    "neuron.max_spikes_per_step": (1, 65535),
    "core.neurons_per_core": (1, 2**32),
    "chip.max_chips": (1, 2**20),
}


@settings(max_examples=examples(60), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(sorted(_RANGES)), st.data())
def test_random_out_of_range_rejected(tmp_path: Path, key: str, data: st.DataObject) -> None:
    lo, hi = _RANGES[key]
    value = data.draw(st.integers(-(2**62), lo - 1) | st.integers(hi + 1, 2**62))
    message = _error(tmp_path, _variant(**{key.replace(".", "__"): value}))
    assert f"{key} = {value} is out of range; use an integer in {lo}..{hi}" in message


_XYLO_TEXT = resources.files("snnmap.hw_models.targets").joinpath("xylo-audio2.toml").read_text("utf-8")


@pytest.mark.parametrize("old, new, message", [
    ('name = "output"\ncount = 1', 'name = "output"\ncount = 2',
     "core_group counts add up to 3 cores, chip.cores_per_chip is 2; make them equal"),
    ('name = "output"\ncount = 1', 'name = "output"\ncount = 1\nneurons = 8',
     "unknown key core_group[output].neurons; did you mean core_group[output].neurons_per_core?"),
    ('layout = "sparse"', 'layout = "compressed"',
     "core.memory[1].layout = \"compressed\" is not allowed; use one of \"expanded\", \"sparse\", \"kernel\", \"kernel_power_of_two\""),
    ('split_layers = false', 'split_layers = true',
     "core.split_layers = true (a layer may span cores) works with the default memory"),
    ('name = "output"\ncount = 1', 'name = "hidden"\ncount = 1', "core_group names ['hidden', 'hidden'] repeat"),
])
def test_core_groups_and_memories_are_checked_with_one_line(tmp_path: Path, old: str, new: str, message: str) -> None:
    assert old in _XYLO_TEXT
    assert message in _error(tmp_path, _XYLO_TEXT.replace(old, new, 1))


def test_groups_round_trip_through_the_program_embedding() -> None:
    from snnmap.hw_models.target import target_from_data, target_to_data

    xylo = load_target("xylo-audio2")
    assert target_from_data(json.loads(json.dumps(target_to_data(xylo))), "embedded") == xylo
    assert [c.neurons_per_core for c in xylo.core_budget(np.arange(2))] == [1000, 8]
    assert "1 hidden (1,000 neurons, 16,000 input + 32,000 local weights); 1 output (8 neurons, 8,000 remote weights)" in xylo.summary()
