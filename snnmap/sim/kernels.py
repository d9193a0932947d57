"""The simulator's hot loops as numba kernels: the integer neuron update, synaptic delivery
through the CSR tables with the per-core counters, and per-event saturation's ordered replay.

Every kernel is compiled on its first call and cached on disk (``cache=True``: later processes
load it), runs in nopython mode on int64 state and follows the NeuronSpec text step by step,
scalar by scalar (the cache folder: :mod:`snnmap.jit`).
A spec reaches the kernels as the tuple of ints :func:`spec_codes` builds (numba cannot read
the dataclass; a tuple is passed by value, so its fields stay in registers); its fields are the
``_NAME`` indices below.
"""

from __future__ import annotations

import numpy as np

from snnmap.hw_models.neuron import NeuronSpec
from snnmap.jit import njit

# indices into the spec tuple
_DECAY, _DECAY_BITS, _TOWARD_ZERO, _SATURATE, _STATE_BITS, _STATE_MIN, _STATE_MAX = range(7)
_CURRENT_SATURATE, _CURRENT_MIN, _CURRENT_MAX, _ADD_THEN_LEAK, _INPUT_SHIFT, _STRICT, _RESET_ZERO, _PER_TERM = range(7, 15)
_MULTIPLICATIVE, _SHIFT, _LINEAR, _NONE = range(4)


def spec_codes(spec: NeuronSpec) -> tuple[int, ...]:
    """The spec as the tuple of ints the kernels read."""
    codes = [0] * 15
    codes[_DECAY] = ("multiplicative", "shift", "linear", "none").index(spec.decay)
    codes[_DECAY_BITS], codes[_TOWARD_ZERO] = spec.decay_bits, spec.rounding != "floor"
    codes[_SATURATE], codes[_STATE_BITS] = spec.overflow == "saturate", spec.state_bits
    codes[_STATE_MIN], codes[_STATE_MAX] = spec.state_min, spec.state_max
    codes[_CURRENT_SATURATE], codes[_CURRENT_MIN], codes[_CURRENT_MAX] = spec.current_mode == "saturate", spec.current_min, spec.current_max
    codes[_ADD_THEN_LEAK], codes[_INPUT_SHIFT] = spec.current_update == "add_then_leak", spec.input_shift
    codes[_STRICT], codes[_RESET_ZERO] = spec.threshold_compare == ">", spec.reset == "zero"
    codes[_PER_TERM] = spec.membrane_saturation == "per_term"
    return tuple(int(x) for x in codes)


# -- scalar steps of the spec (numpy's results for shifts of 64 bits or more, which LLVM leaves undefined)

@njit(cache=True, inline="always")
def _rshift(a, s):
    return a >> s if s < 64 else (0 if a >= 0 else -1)


@njit(cache=True, inline="always")
def _lshift(a, s):
    return a << s if s < 64 else 0


@njit(cache=True, inline="always")
def _round_div(n, power, toward_zero):
    """R(n / 2**power) exactly, floor or toward zero."""
    floor = _rshift(n, power)
    if toward_zero and n < 0 and _lshift(floor, power) != n:
        return floor + 1
    return floor


@njit(cache=True, inline="always")
def _sign(x):
    return 1 if x > 0 else (-1 if x < 0 else 0)


@njit(cache=True, inline="always")
def _leak(c, decay, x):
    """Step 2 (the leak) with decay constant ``decay``."""
    kind = c[_DECAY]
    if kind == _MULTIPLICATIVE:
        return _round_div(x * decay, c[_DECAY_BITS], c[_TOWARD_ZERO])
    if kind == _SHIFT:
        step = _round_div(x, decay, c[_TOWARD_ZERO])
        return x - (_sign(x) if step == 0 and x != 0 else step)
    if kind == _LINEAR:
        return x - _sign(x) * min(abs(x), decay)
    return x


@njit(cache=True, inline="always")
def _wrap_into(lo, bits, u):
    """u modulo 2**bits into [lo, lo + 2**bits)."""
    return ((u - lo) & ((1 << bits) - 1)) + lo


@njit(cache=True, inline="always")
def _bound(c, u):
    """Step 3's saturation or wrap into the membrane's range."""
    if c[_SATURATE]:
        return min(max(u, c[_STATE_MIN]), c[_STATE_MAX])
    return _wrap_into(c[_STATE_MIN], c[_STATE_BITS], u)


@njit(cache=True, inline="always")
def _bound_current(c, u):
    """Step 1b's saturation or wrap into the current's range."""
    if c[_CURRENT_SATURATE]:
        return min(max(u, c[_CURRENT_MIN]), c[_CURRENT_MAX])
    return _wrap_into(c[_CURRENT_MIN], c[_STATE_BITS], u)


@njit(cache=True, inline="always")
def _current_start(c, current_decay, i):
    return i if c[_ADD_THEN_LEAK] else _leak(c, current_decay, i)


@njit(cache=True, inline="always")
def _current_finish(c, current_decay, x):
    return _leak(c, current_decay, x) if c[_ADD_THEN_LEAK] else x


@njit(cache=True, inline="always")
def _membrane(c, decay, v, current, bias):
    """Steps 2 and 3: leak, then integrate the drive and the membrane bias."""
    leaked = _leak(c, decay, v)
    if not c[_PER_TERM]:
        return _bound(c, leaked + current + bias)
    bits = c[_STATE_BITS]
    increment = _bound(c, _bound(c, _wrap_into(-(1 << (bits - 1)), bits, leaked - v) + current) + bias)
    return _bound(c, v + increment)


@njit(cache=True, inline="always")
def _spikes(c, threshold, v, cap):
    """Step 4: the spike count, at most ``cap``."""
    fired = v - threshold > 0 if c[_STRICT] else v - threshold >= 0
    if not fired:
        return 0
    if cap == 1:
        return 1
    return min((v - c[_STRICT]) // threshold, cap)


@njit(cache=True, inline="always")
def _reset(c, threshold, v, spikes):
    """Step 5."""
    if c[_RESET_ZERO]:
        return 0 if spikes > 0 else v
    return v - spikes * threshold


# -- array kernels

@njit(cache=True)
def drive(c, synaptic, dense, input_bias, out):
    """Step 1 over a ``[B, n]`` block: J = ((rint(synaptic) + dense) << input_shift) + input_bias
    per neuron into ``out``; ``synaptic`` (the float64 accumulator, exact below 2**53) is cleared."""
    shift = c[_INPUT_SHIFT]
    for b in range(synaptic.shape[0]):
        for j in range(synaptic.shape[1]):
            out[b, j] = _lshift(np.int64(np.rint(synaptic[b, j])) + dense[b, j], shift) + input_bias[j]
            synaptic[b, j] = 0.0


@njit(cache=True)
def currents(c, current_decay, i, x):
    """Step 1b over a ``[B, n]`` block: the current register ``i`` becomes bound(leak(i) + J)
    (or leak(bound(i + J)) when the input is added first) for the drive J in ``x``, and ``x``
    becomes the new current; both in place."""
    for b in range(i.shape[0]):
        for j in range(i.shape[1]):
            i[b, j] = _current_finish(c, current_decay, _bound_current(c, _current_start(c, current_decay, i[b, j]) + x[b, j]))
            x[b, j] = i[b, j]


@njit(cache=True)
def population_step(c, decay, threshold, bias, cap, readout, v, current, core, lo, spikes, active, event_b, event_source, event_count):
    """Steps 2-5 over one population's ``[B, n]`` block: leak, integrate the drive ``current``
    and the membrane ``bias``, bound, then (unless ``readout``) fire at most ``cap`` spikes into
    ``spikes`` and reset; ``v`` is updated in place. Also counts per (sample, core) the active
    updates (drive or prior membrane non-zero) into ``active`` and lists the spiking neurons, in
    sample then neuron order, as events (sample, ``lo`` + neuron, count); returns how many."""
    events = 0
    for b in range(v.shape[0]):
        for j in range(v.shape[1]):
            before, x = v[b, j], current[b, j]
            u = _membrane(c, decay, before, x, bias[j])
            k = 0 if readout else _spikes(c, threshold[j], u, cap)
            v[b, j] = u if readout else _reset(c, threshold[j], u, k)
            spikes[b, j] = k
            if x != 0 or before != 0:
                active[b, core[j]] += 1
            if k > 0:
                event_b[events], event_source[events], event_count[events] = b, lo + j, k
                events += 1
    return events


TALLY = ("sops", "sops_nonzero", "packets", "hops_ew", "hops_ns")  # the rows of deliver's tally


@njit(cache=True)
def deliver(event_b, event_source, event_count, synapses, indptr, target, weight, into, neurons,
            route_indptr, route_core, route_synapses, route_nonzero, route_sender, hops_ew, hops_ns, route_ns,
            tally, totals, route_max, route_use):
    """Events (sample, source, count): when ``synapses``, add each source's CSR row, weight x
    count, into ``into[sample * neurons + target]``. Counts into ``tally[:, sample, core]``, rows
    as :data:`TALLY` (zeroed first, then also added to ``totals``), per route entry of the source
    the SOPs with and without zero weights (on the receiving core), one packet and its hops (on
    the sending core; the receiving one for the host's, ``route_sender`` -1); the longest route
    per sample into ``route_max``, and each entry's use into ``route_use``."""
    tally[:] = 0.0
    for e in range(event_b.size):
        b, source, k = event_b[e], event_source[e], event_count[e]
        if synapses:
            base = b * neurons
            for s in range(indptr[source], indptr[source + 1]):
                into[np.uint64(base + target[s])] += weight[s] * k  # unsigned: no negative-index wrap check
        for r in range(route_indptr[source], route_indptr[source + 1]):
            core = route_core[r]
            tally[0, b, core] += route_synapses[r] * k
            tally[1, b, core] += route_nonzero[r] * k
            charged = route_sender[r] if route_sender[r] >= 0 else core
            tally[2, b, charged] += 1
            tally[3, b, charged] += hops_ew[r]
            tally[4, b, charged] += hops_ns[r]
            route_max[b] = max(route_max[b], route_ns[r])
            route_use[r] += 1
    totals += tally


@njit(cache=True)
def replay(c, current_decay, event_b, event_source, event_count, indptr, target, weight, lo, i, currents, current):
    """Per-event saturation over one population's current register ``i`` ``[B, n]`` (neurons
    ``lo``..``lo + n``, synaptic current ``current`` of ``currents`` per neuron: ``target`` holds
    slots ``neuron * currents + k``): start step 1b, then for each event in the given order add
    the source's synapses onto the population's current, rint(weight) x count summed per target,
    and bound every touched register; then finish step 1b. ``i`` is updated in place."""
    n = i.shape[1]
    first = lo * currents
    for b in range(i.shape[0]):
        for j in range(n):
            i[b, j] = _current_start(c, current_decay, i[b, j])
    delta = np.zeros(n, np.int64)
    touched = np.empty(n, np.int64)
    seen = np.zeros(n, np.bool_)
    for e in range(event_b.size):
        b, source, k = event_b[e], event_source[e], event_count[e]
        count = 0
        for s in range(indptr[source], indptr[source + 1]):
            slot = target[s] - first
            j = slot // currents
            if 0 <= slot and j < n and slot - j * currents == current:
                if not seen[j]:
                    seen[j] = True
                    touched[count] = j
                    count += 1
                delta[j] += np.int64(np.rint(weight[s])) * k
        for m in range(count):
            j = touched[m]
            i[b, j] = _bound_current(c, i[b, j] + delta[j])
            delta[j], seen[j] = 0, False
    for b in range(i.shape[0]):
        for j in range(n):
            i[b, j] = _current_finish(c, current_decay, i[b, j])
