"""The conformance vectors against a deliberately simple scalar oracle written from the neuron docstring."""

from __future__ import annotations

import dataclasses
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from snnmap.errors import SnnmapError
from snnmap.hw_models.conformance import (BASE, LOIHI, check_compartment_conformance, check_conformance, check_current_conformance,
                                          load_compartment_vectors, load_vectors)
from snnmap.hw_models.neuron import NeuronParams, NeuronSpec
from snnmap.hw_models.target import load_target
from conftest import examples


def _round(x: Fraction, rounding: str) -> int:
    if rounding == "floor":
        return x.numerator // x.denominator
    return int(x)  # int() of a Fraction truncates toward zero


def _sign(x: int) -> int:
    return (x > 0) - (x < 0)


def oracle_leak(spec: NeuronSpec, decay: int, v: int) -> int:
    """Step 2 of the docstring in exact Python integers."""
    if spec.decay == "multiplicative":
        return _round(Fraction(v * decay, 2**spec.decay_bits), spec.rounding)
    if spec.decay == "shift":
        dv = _round(Fraction(v, 2**decay), spec.rounding)
        return v - (_sign(v) if dv == 0 and v != 0 else dv)
    if spec.decay == "linear":
        return v - _sign(v) * min(abs(v), decay)
    return v


def oracle_bound(spec: NeuronSpec, u: int) -> int:
    lo, hi = spec.state_min, spec.state_max
    return max(lo, min(hi, u)) if spec.overflow == "saturate" else (u - lo) % 2**spec.state_bits + lo


def oracle_bound_current(spec: NeuronSpec, u: int) -> int:
    lo, hi = spec.current_min, spec.current_max
    return max(lo, min(hi, u)) if spec.current_mode == "saturate" else (u - lo) % 2**spec.state_bits + lo


def oracle_wrap(spec: NeuronSpec, u: int) -> int:
    half = 2 ** (spec.state_bits - 1)
    return (u + half) % 2**spec.state_bits - half


def oracle_neuron(spec: NeuronSpec, p: NeuronParams, v: int, syn: int) -> tuple[int, int]:
    """One neuron, one step, in exact Python integers, following the docstring step by step."""
    leaked = oracle_leak(spec, p.decay, v)
    syn = syn * 2**spec.input_shift
    drive, bias = (syn + p.bias, 0) if spec.bias_target == "input" else (syn, p.bias)
    if spec.membrane_saturation == "once":
        v = oracle_bound(spec, leaked + drive + bias)
    else:
        d = oracle_bound(spec, oracle_bound(spec, oracle_wrap(spec, leaked - v) + drive) + bias)
        v = oracle_bound(spec, v + d)
    fires = (lambda x: x >= p.threshold) if spec.threshold_compare == ">=" else (lambda x: x > p.threshold)
    k = 0
    while k < spec.max_spikes_per_step and fires(v - k * p.threshold):
        k += 1
    if k:
        v = 0 if spec.reset == "zero" else v - k * p.threshold
    return v, k


def oracle_current(spec: NeuronSpec, decay: int, i: np.ndarray, J: np.ndarray) -> list[int]:
    """Step 1b: the CUBA current, leaked and bounded like the membrane."""
    if spec.current_update == "add_then_leak":
        return [oracle_leak(spec, decay, oracle_bound_current(spec, int(a) + int(b))) for a, b in zip(i, J)]
    return [oracle_bound_current(spec, oracle_leak(spec, decay, int(a)) + int(b)) for a, b in zip(i, J)]


def test_current_vectors_agree_with_the_oracle():
    assert check_current_conformance(oracle_current) == []


def oracle_step(spec: NeuronSpec, p: NeuronParams, v: np.ndarray, J: np.ndarray) -> tuple[list[int], list[int]]:
    out = [oracle_neuron(spec, p, int(a), int(b)) for a, b in zip(v, J)]
    return [o[0] for o in out], [o[1] for o in out]


def test_vectors_pass_the_oracle() -> None:
    assert check_conformance(oracle_step) == []


def oracle_compartment(spec: NeuronSpec, p: NeuronParams, decay: int, i: np.ndarray, v: np.ndarray, J: np.ndarray):
    """Steps 1 to 5 with a current: i = bound(leak(i) + J * 2**input_shift (+ input bias)), then the membrane integrates i."""
    bias_in, bias_v = (p.bias, 0) if spec.bias_target == "input" else (0, p.bias)
    i = oracle_current(spec, decay, i, [int(j) * 2**spec.input_shift + bias_in for j in J])
    out = []
    for a, cur in zip(v, i):
        leaked = oracle_leak(spec, p.decay, int(a))
        x = oracle_bound(spec, leaked + cur + bias_v)
        fires = x > p.threshold if spec.threshold_compare == ">" else x >= p.threshold
        out.append((0 if fires else x, int(fires)))  # one spike, reset to zero: the compartment vectors' spec
    return i, [o[0] for o in out], [o[1] for o in out]


def test_compartment_vectors_pass_the_oracle() -> None:
    assert check_compartment_conformance(oracle_compartment) == []


def test_compartment_vectors_are_well_formed() -> None:
    vectors = load_compartment_vectors()
    assert len({v.name for v in vectors}) == len(vectors) >= 9
    for vec in vectors:
        vec.spec.check_params(vec.params)
        vec.spec.check_current_decay(vec.current_decay)
        assert all(vec.spec.current_min <= x <= vec.spec.current_max for x in vec.i0), vec.name
        assert all(vec.spec.state_min <= x <= vec.spec.state_max for x in vec.v0), vec.name
        assert len(vec.inputs) == len(vec.expected_i) == len(vec.expected_v) == len(vec.expected_spikes) >= 1, vec.name


def test_loihi_is_the_loihi_target() -> None:
    assert load_target("loihi").neuron == LOIHI
    assert (LOIHI.state_min, LOIHI.state_max, LOIHI.current_min, LOIHI.current_max) == (-(2**23 - 1), 2**23 - 1, -(2**23 - 1), 2**23)
    assert (LOIHI.threshold_step, LOIHI.threshold_max, LOIHI.bias_min, LOIHI.bias_max) == (64, 131071 << 6, -4096 << 7, 4095 << 7)
    assert (LOIHI.decay_min, LOIHI.current_decay_limit()) == (1, 4095)


def test_vectors_are_well_formed() -> None:
    vectors = load_vectors()
    assert len({v.name for v in vectors}) == len(vectors)
    for vec in vectors:
        vec.spec.check_params(vec.params)
        n = len(vec.v0)
        assert all(vec.spec.state_min <= x <= vec.spec.state_max for x in vec.v0), vec.name
        assert len(vec.currents) == len(vec.expected_v) == len(vec.expected_spikes) >= 1, vec.name
        for rows in (vec.currents, vec.expected_v, vec.expected_spikes):
            assert all(len(r) == n for r in rows), vec.name


def test_vectors_cover_the_brief() -> None:
    specs = [v.spec for v in load_vectors()]
    params = [(v.spec, v.params) for v in load_vectors()]
    assert {s.rounding for s in specs} == {"floor", "toward_zero"}
    assert {s.overflow for s in specs} == {"saturate", "wrap"}
    assert {s.threshold_compare for s in specs} == {">=", ">"}
    assert {s.reset for s in specs} == {"zero", "subtract"}
    assert {s.decay for s in specs} == {"multiplicative", "shift", "linear", "none"}
    assert any(s.decay == "multiplicative" and p.decay == 0 for s, p in params)
    assert any(s.decay == "multiplicative" and p.decay == s.decay_one for s, p in params)
    assert any(s.max_spikes_per_step > 1 for s in specs)
    assert {s.bias_target for s in specs} == {"input", "membrane"}
    assert {s.membrane_saturation for s in specs} == {"once", "per_term"}
    assert {s.membrane_range for s in specs} >= {"twos_complement", "symmetric"}
    assert any(s.input_shift and s.threshold_shift for s in specs) and any(s.bias_exponent_max for s in specs)


def test_base_is_generic_core() -> None:
    assert load_target("generic-core").neuron == BASE


def test_a_wrong_step_is_reported() -> None:
    def floor_always(spec: NeuronSpec, p: NeuronParams, v: np.ndarray, J: np.ndarray):
        return oracle_step(dataclasses.replace(spec, rounding="floor"), p, v, J)

    failures = check_conformance(floor_always)
    assert any(f.startswith("negative_toward_zero step 0") for f in failures)
    assert not any(f.startswith("negative_floor") for f in failures)

    def raises(*_: object):
        raise ValueError("boom")

    assert all("raised ValueError: boom" in f for f in check_conformance(raises))


def test_shift_and_multiplicative_helpers() -> None:
    assert BASE.decay_numerator(0.9) == 3686
    assert BASE.decay_numerator(0.0) == 0 and BASE.decay_numerator(1.0) == 4096
    assert BASE.alpha_of(2048) == 0.5
    shift = dataclasses.replace(BASE, decay="shift")
    assert shift.decay_shift(0.0) == 0 and shift.decay_shift(0.75) == 2
    assert shift.decay_shift(1 - 1e-12) == shift.state_bits
    assert shift.alpha_of(2) == 0.75
    with pytest.raises(SnnmapError, match="alpha = 1"):
        shift.decay_shift(1.0)
    with pytest.raises(SnnmapError, match="0..1"):
        BASE.decay_numerator(1.5)
    with pytest.raises(SnnmapError, match=r"NeuronParams.threshold = 0 .* 1..8388607"):
        BASE.check_params(NeuronParams(decay=0, threshold=0))


_specs = st.builds(
    lambda sb, rounding, overflow, cmp, reset, m, decay, db: NeuronSpec(
        weight_bits=min(8, sb), state_bits=sb, threshold_bits=sb, bias_bits=sb, decay=decay,
        decay_bits=db, rounding=rounding, overflow=overflow, threshold_compare=cmp,
        reset="subtract" if m > 1 else reset, max_spikes_per_step=m, synaptic_delay=0,
        per_channel_weight_scales=True, synaptic_current=True,
    ),
    st.integers(4, 24), st.sampled_from(["floor", "toward_zero"]), st.sampled_from(["saturate", "wrap"]),
    st.sampled_from([">=", ">"]), st.sampled_from(["zero", "subtract"]), st.integers(1, 3),
    st.sampled_from(["multiplicative", "shift", "linear", "none"]), st.integers(1, 12),
)


@settings(max_examples=examples(60), deadline=None)
@given(_specs, st.data())
def test_oracle_keeps_the_membrane_in_range(spec: NeuronSpec, data: st.DataObject) -> None:
    p = NeuronParams(
        decay=data.draw(st.integers(0, spec.decay_max())),
        threshold=data.draw(st.integers(1, spec.threshold_max)),
        bias=data.draw(st.integers(spec.bias_min, spec.bias_max)),
    )
    spec.check_params(p)
    v = data.draw(st.integers(spec.state_min, spec.state_max))
    v2, k = oracle_neuron(spec, p, v, data.draw(st.integers(-(2**40), 2**40)))
    assert spec.state_min <= v2 <= spec.state_max
    assert 0 <= k <= spec.max_spikes_per_step
