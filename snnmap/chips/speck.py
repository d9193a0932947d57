"""Speck (DYNAP-CNN): what target data cannot say, running a compiled network on sinabs' model of the chip.

:func:`sinabs_model` rebuilds a QGraph quantized for Speck as the torch model sinabs 3.1.3's
``DynapcnnNetwork`` takes: per population a Conv2d (a Linear after a Flatten) with snnmap's
integer weights and bias, an ``IAFSqueeze`` with its integer threshold, subtractive (or
zero) reset and the membrane's lower bound as ``min_v_mem``, and the sum pool that snnmap
folded into the next layer put back in front of it (the folded kernel's taps repeat over
each pool window, so the chip's kernel is every pool-th tap). :func:`sinabs_run` builds the
``DynapcnnNetwork`` (without discretisation: the integers are already the chip's) and runs
it sample by sample from zero state, recording every layer's spikes before pooling and its
final membrane, as an :class:`IntegerRun` to compare with snnmap's simulator.

sinabs computes in float32 and bounds the membrane only from below; snnmap's 16-bit state
saturates from above. Both agree while the membranes stay within 16 bits, which the
comparison reports through the simulator's saturation count.

sinabs 3.1.3 pins ``nir<=1.0.4`` (snnmap needs ``nir>=1.0.5``) and imports samna at module
level; the PyPI samna runs pip when imported. So sinabs is installed without its
dependencies and samna is replaced by empty modules before sinabs is imported.

:data:`CHIP` is the chip module the ``speck`` target names: Speck's design rules
(:mod:`snnmap.chips.speck_rules`, checked at compile time) and the ``sinabs`` simulator.
"""

from __future__ import annotations

import sys
import types
from unittest import mock

import numpy as np

from snnmap.chips.base import ChipModule, check_rules
from snnmap.chips.speck_rules import DESIGN_RULES
from snnmap.compilers.qgraph import Projection, QGraph
from snnmap.encoding import check_inputs, quantize_input
from snnmap.errors import SnnmapError
from snnmap.reference import IntegerRun

INSTALL = "pip install --no-deps sinabs==3.1.3 pbr (sinabs pins nir<=1.0.4, which snnmap's nir excludes; samna is not needed)"
_SAMNA = ("samna", "samna.speck2e", "samna.speck2e.configuration", "samna.speck2f", "samna.speck2f.configuration",
          "samna.specksim", "samna.specksim.nodes", "samna.graph", "samnagui")


def _install_samna_shim() -> None:
    """Empty samna modules (any attribute a MagicMock) unless samna is already imported: the
    network model, its memory summary and mapping never touch samna."""
    if "samna" in sys.modules:
        return
    for name in _SAMNA:
        module = types.ModuleType(name)
        module.__getattr__ = lambda attr, _n=name: mock.MagicMock(name=f"{_n}.{attr}")
        sys.modules[name] = module
    for name in (n for n in _SAMNA if "." in n):
        parent, child = name.rsplit(".", 1)
        setattr(sys.modules[parent], child, sys.modules[name])


def _sinabs():
    _install_samna_shim()
    try:
        import sinabs.layers as layers
        from sinabs.activation import MembraneReset, MembraneSubtract
        from sinabs.backend.dynapcnn import DynapcnnNetwork
    except ImportError:
        raise SnnmapError(f"sinabs is not installed; {INSTALL}") from None
    return layers, MembraneReset, MembraneSubtract, DynapcnnNetwork


def _chip_weight(qgraph: QGraph, p: Projection) -> tuple[np.ndarray, int, tuple, tuple]:
    """(integer weight as the chip stores it, the sum pool before it (1: none), stride, padding)."""
    weight = np.asarray(p.weight, np.int64) * 2**p.shift
    pooled = qgraph.metadata.get("pooled_inputs", {}).get(p.layer)
    if not pooled:
        return weight, 1, p.stride, p.padding
    k = pooled["pool"][0]
    if p.op == "conv2d":
        chip = weight[:, :, ::k, ::k]
        if not np.array_equal(np.repeat(np.repeat(chip, k, axis=2), k, axis=3), weight):
            raise SnnmapError(f"layer {p.layer!r}: its folded kernel is not a pooled kernel; recompile")
        return chip, k, tuple(st // k for st in p.stride), tuple(pad // k for pad in p.padding)
    _, h, w = pooled["input_shape"]
    full = weight.reshape(weight.shape[0], *qgraph.source_shape(p.src))
    chip = full[:, :, : h * k : k, : w * k : k]
    if not np.array_equal(np.repeat(np.repeat(chip, k, axis=2), k, axis=3), full[:, :, : h * k, : w * k]):
        raise SnnmapError(f"layer {p.layer!r}: its folded weights are not a pooled layer's; recompile")
    return chip.reshape(weight.shape[0], -1), k, p.stride, p.padding


def sinabs_model(qgraph: QGraph):
    """The torch model (a Sequential) sinabs' ``DynapcnnNetwork`` takes, with snnmap's integers; a one-line
    SnnmapError where the network breaks one of Speck's design rules or is not a chain sinabs can build."""
    import torch
    import torch.nn as nn

    layers, MembraneReset, MembraneSubtract, _ = _sinabs()
    spec = qgraph.spec
    if spec.synaptic_current or spec.decay != "none":
        raise SnnmapError("sinabs' Speck model has integrate-and-fire neurons without leak or current; compile for the speck target")
    check_rules(DESIGN_RULES, qgraph)
    (port,) = qgraph.inputs.values()
    modules, previous, flat = [], port.name, False
    for name, pop in qgraph.populations.items():
        into = qgraph.into(name)
        if len(into) != 1 or into[0].src != previous or into[0].delay or into[0].op == "sumpool" or into[0].src_index is not None:
            raise SnnmapError(f"layer {name!r} is not the next link of a chain of Conv2d / Linear layers, which is all sinabs' Speck model takes")
        p = into[0]
        weight, pool, stride, padding = _chip_weight(qgraph, p)
        if pool > 1:
            modules.append(layers.SumPool2d(pool))
        bias = np.broadcast_to(pop.bias, pop.shape).reshape(pop.shape[0], -1)
        if p.op == "conv2d":
            layer = nn.Conv2d(weight.shape[1] * p.groups, weight.shape[0], weight.shape[2:], stride, padding, p.dilation, p.groups, bias=bool(bias.any()))
        else:
            if not flat and len(qgraph.source_shape(p.src)) == 3:
                modules.append(nn.Flatten())
                flat = True
            layer = nn.Linear(weight.shape[1], weight.shape[0], bias=bool(bias.any()))
        with torch.no_grad():
            layer.weight.copy_(torch.from_numpy(weight.astype(np.float32)).reshape(layer.weight.shape))
            if layer.bias is not None:
                layer.bias.copy_(torch.from_numpy(bias[:, 0].astype(np.float32)))
        reset = MembraneSubtract() if spec.reset == "subtract" else MembraneReset()
        modules += [layer, layers.IAFSqueeze(batch_size=1, spike_threshold=float(np.asarray(pop.threshold).flat[0]),
                                             min_v_mem=float(spec.state_min), reset_fn=reset)]
        previous = name
    return nn.Sequential(*modules)


def sinabs_run(qgraph: QGraph, inputs: dict[str, np.ndarray]) -> IntegerRun:
    """Run ``qgraph`` on sinabs' Speck model, one sample at a time from zero state."""
    import torch

    *_, DynapcnnNetwork = _sinabs()
    model = sinabs_model(qgraph)  # refuses what sinabs' model cannot take before any input is read
    check_inputs(qgraph.inputs, inputs, qgraph.spec.max_input_events)
    (port,) = qgraph.inputs.values()
    events = quantize_input(port, np.asarray(inputs[port.name]), qgraph.spec.max_input_events)
    steps, batch = events.shape[:2]
    names = list(qgraph.populations)
    spikes = {n: np.zeros((steps, batch, *qgraph.populations[n].shape), qgraph.spec.spike_dtype) for n in names}
    membrane = {n: np.zeros((batch, *qgraph.populations[n].shape), np.int64) for n in names}
    network = DynapcnnNetwork(model, input_shape=port.shape, discretize=False)
    chip_layers = [network.dynapcnn_layers[i] for i in sorted(network.dynapcnn_layers)]
    for b in range(batch):
        recorded: dict[int, torch.Tensor] = {}
        hooks = []
        for i, layer in enumerate(chip_layers):
            layer.spk.reset_states()  # DynapcnnNetwork.reset_states() is broken in sinabs 3.1.3
            hooks.append(layer.spk.register_forward_hook(lambda module, args, out, i=i: recorded.__setitem__(i, out.detach().clone())))
        with torch.no_grad():
            network(torch.from_numpy(events[:, b].astype(np.float32)))
        for hook in hooks:
            hook.remove()
        for i, name in enumerate(names):
            spikes[name][:, b] = recorded[i].numpy().reshape(steps, *qgraph.populations[name].shape)
            membrane[name][b] = chip_layers[i].spk.v_mem.detach().numpy().reshape(qgraph.populations[name].shape)
    return IntegerRun(spikes, membrane, {name: 0 for name in names})


CHIP = ChipModule("speck", DESIGN_RULES, {"sinabs": sinabs_run})
