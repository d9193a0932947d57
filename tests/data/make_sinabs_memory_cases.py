"""Regenerate sinabs_memory_cases.json: what sinabs 3.1.3 says about 99 conv networks on Speck.

Per network: per layer the kernel, neuron and bias entries of ``DynapcnnLayer.memory_summary``,
the cores ``find_chip_layers`` allows, and the verdict of ``get_valid_mapping`` on the speck2f
constraints (sinabs/backend/dynapcnn/chips/dynapcnn.py:298-332); or the error with which
sinabs refuses to build it. tests/test_speck.py checks snnmap against the file.

Needs sinabs next to snnmap, which pins a newer nir: ``pip install --no-deps sinabs==3.1.3 pbr``.
samna, which sinabs imports, is replaced by an empty shim: the PyPI samna runs pip at import.
Run: python tests/data/make_sinabs_memory_cases.py [N_RANDOM=80] [SEED=0]
"""

from __future__ import annotations

import json
import sys
import types
from pathlib import Path
from unittest import mock

import numpy as np

SHIMMED = ("samna", "samna.speck2e", "samna.speck2e.configuration", "samna.speck2f", "samna.speck2f.configuration",
           "samna.specksim", "samna.specksim.nodes", "samna.graph", "samnagui")


def install_samna_shim() -> None:
    """Empty samna modules (any attribute a MagicMock): nothing measured here touches samna."""
    for name in SHIMMED:
        module = types.ModuleType(name)
        module.__getattr__ = lambda attr, _n=name: mock.MagicMock(name=f"{_n}.{attr}")
        sys.modules[name] = module
    for name in SHIMMED:
        if "." in name:
            parent, child = name.rsplit(".", 1)
            setattr(sys.modules[parent], child, sys.modules[name])


def conv(c_in, c_out, k, s=1, p=0, pool=1, bias=False) -> dict:
    return dict(kind="conv", c_in=c_in, c_out=c_out, k=k, stride=s, padding=p, pool=pool, bias=bias)


def linear(c_in, c_out, bias=False) -> dict:
    return dict(kind="linear", c_in=c_in, c_out=c_out, pool=1, bias=bias)


def random_case(rng: np.random.Generator, i: int) -> dict:
    c = int(rng.choice([1, 2]))
    h = int(rng.choice([8, 16, 16, 24, 28, 32, 32, 48, 59, 64, 128]))
    w = h if rng.random() < 0.8 else int(rng.choice([16, 32, 40, 64, 128]))
    layers, shape = [], (c, h, w)
    for _ in range(int(rng.integers(1, 7))):
        k, s = int(rng.choice([1, 2, 3, 3, 3, 5, 7])), int(rng.choice([1, 1, 1, 2]))
        p = int(rng.integers(0, k // 2 + 1))
        c_out = int(rng.choice([2, 4, 8, 8, 12, 16, 16, 24, 32, 32, 48, 64, 100, 128]))
        ho, wo = (shape[1] + 2 * p - k) // s + 1, (shape[2] + 2 * p - k) // s + 1
        if ho < 1 or wo < 1:
            break
        pool = int(rng.choice([1, 1, 2, 4]))
        pool = pool if ho // pool >= 1 and wo // pool >= 1 else 1
        layers.append(conv(shape[0], c_out, k, s, p, pool, bool(rng.random() < 0.5)))
        shape = (c_out, ho // pool, wo // pool)
    if rng.random() < 0.6 and shape[1] <= 16 and shape[2] <= 16:
        width = int(rng.choice([2, 10, 16, 32, 33, 64, 128, 300]))
        layers.append(linear(shape[0] * shape[1] * shape[2], width, bool(rng.random() < 0.5)))
        if rng.random() < 0.5:
            layers.append(linear(width, int(rng.choice([2, 10, 64])), bool(rng.random() < 0.5)))
    return dict(name=f"random-{i}", input_shape=[c, h, w], layers=layers)


def limit_cases() -> list[dict]:
    """Networks at the chip's limits: the paper's image branch at several FC1 widths, layer counts,
    matching (Hall) limits of the 64 Ki memories, bias memory and power-of-two boundaries."""
    branch = lambda fc1: [conv(1, 8, 3, p=1, pool=2, bias=True), conv(8, 16, 3, p=1, pool=2, bias=True),  # noqa: E731
                          conv(16, 32, 3, p=1, pool=2, bias=True), linear(32 * 7 * 7, fc1, bias=True), linear(fc1, 2, bias=True)]
    big, n64 = conv(64, 64, 3, p=1), conv(64, 64, 1)
    return ([dict(name=f"lidar-image-branch-fc1-{w}", input_shape=[1, 59, 59], layers=branch(w)) for w in (16, 32, 33, 64, 128)] + [
        dict(name="ten-layers", input_shape=[2, 16, 16], layers=[conv(2, 4, 3, p=1)] + [conv(4, 4, 3, p=1)] * 9),
        dict(name="nine-layers", input_shape=[2, 16, 16], layers=[conv(2, 4, 3, p=1)] + [conv(4, 4, 3, p=1)] * 8),
        dict(name="three-64Ki-kernels", input_shape=[64, 8, 8], layers=[big] * 3),
        dict(name="two-64Ki-kernels", input_shape=[64, 8, 8], layers=[big] * 2),
        dict(name="four-64Ki-neuron-layers", input_shape=[2, 32, 32], layers=[conv(2, 64, 1)] + [n64] * 3),
        dict(name="three-64Ki-neuron-layers", input_shape=[2, 32, 32], layers=[conv(2, 64, 1)] + [n64] * 2),
        dict(name="kernel32Ki-neuron64Ki", input_shape=[32, 32, 32], layers=[conv(32, 64, 3, p=1)]),
        dict(name="bias-1025", input_shape=[1, 1, 1], layers=[conv(1, 1025, 1, bias=True)]),
        dict(name="nobias-1025", input_shape=[1, 1, 1], layers=[conv(1, 1025, 1)]),
        dict(name="k3-c_out-33", input_shape=[4, 16, 16], layers=[conv(4, 33, 3)]),
        dict(name="out-32x32-vs-33x33", input_shape=[1, 34, 35], layers=[conv(1, 2, 3)]),
        dict(name="k1-c_out-1", input_shape=[1, 1, 1], layers=[conv(1, 1, 1)]),
        dict(name="linear-nonsquare", input_shape=[2, 4, 6], layers=[linear(2 * 4 * 6, 10)]),
        dict(name="stride2-pool4", input_shape=[2, 128, 128], layers=[conv(2, 16, 5, 2, 2, pool=4), conv(16, 32, 3, p=1, pool=2), linear(32 * 8 * 8, 10)]),
    ])


def sinabs_view(case: dict) -> dict:
    """What sinabs builds and says for ``case``."""
    import torch.nn as nn
    import sinabs.layers as sl
    from sinabs.backend.dynapcnn import DynapcnnNetwork
    from sinabs.backend.dynapcnn.chip_factory import ChipFactory
    from sinabs.backend.dynapcnn.mapping import find_chip_layers, get_valid_mapping

    constraints = ChipFactory("speck2fdevkit").get_config_builder().get_constraints()
    modules = []
    for layer in case["layers"]:
        if layer["kind"] == "conv":
            modules.append(nn.Conv2d(layer["c_in"], layer["c_out"], layer["k"], layer["stride"], layer["padding"], bias=layer["bias"]))
        else:
            if not any(isinstance(m, nn.Flatten) for m in modules):
                modules.append(nn.Flatten())  # one Flatten only: sinabs refuses a second one
            modules.append(nn.Linear(layer["c_in"], layer["c_out"], bias=layer["bias"]))
        modules.append(sl.IAFSqueeze(batch_size=1, min_v_mem=-1.0))
        if layer["pool"] > 1:
            modules.append(sl.SumPool2d(layer["pool"]))
    entry = {"name": case["name"], "input_shape": case["input_shape"], "layers": case["layers"]}
    try:
        net = DynapcnnNetwork(nn.Sequential(*modules), input_shape=tuple(case["input_shape"]), discretize=False)
    except Exception as exc:  # noqa: BLE001 - sinabs' own refusal is the datum
        return {**entry, "construct_error": f"{type(exc).__name__}: {exc}"}
    summary = net.memory_summary()
    entry["memory"] = [{"kernel": int(summary["kernel"][i]), "neuron": int(summary["neuron"][i]), "bias": int(summary["bias"][i]),
                        "fits_cores": find_chip_layers(net.dynapcnn_layers[i], constraints)} for i in sorted(net.dynapcnn_layers)]
    try:
        get_valid_mapping(net.dynapcnn_layers, constraints)
        entry["verdict"] = "fit"
    except ValueError:
        entry["verdict"] = "no-fit"
    return entry


def main(n_random: int = 80, seed: int = 0) -> None:
    install_samna_shim()
    from sinabs.backend.dynapcnn.chip_factory import ChipFactory

    rng = np.random.default_rng(seed)
    cases = [sinabs_view(c) for c in [random_case(rng, i) for i in range(n_random)] + limit_cases()]
    constraints = ChipFactory("speck2fdevkit").get_config_builder().get_constraints()
    document = {"source": "sinabs 3.1.3 DynapcnnNetwork(...).memory_summary(), find_chip_layers and get_valid_mapping on the speck2fdevkit "
                          "constraints (sinabs/backend/dynapcnn/chips/dynapcnn.py:298-332), recorded by tests/data/make_sinabs_memory_cases.py",
                "constraints": [{"core": i, "kernel": c.kernel_memory, "neuron": c.neuron_memory, "bias": c.bias_memory} for i, c in enumerate(constraints)],
                "cases": cases}
    out = Path(__file__).with_name("sinabs_memory_cases.json")
    out.write_text(json.dumps(document, separators=(",", ":")))
    print(f"wrote {out}: {len(cases)} networks")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:]))
