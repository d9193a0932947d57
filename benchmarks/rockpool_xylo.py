"""A Rockpool-trained network onto Xylo Audio 2: Rockpool's NIR export, snnmap compile, verify against XyloSim.

Trains a Rockpool 3.1 ``LinearTorch -> LIFTorch -> LinearTorch -> LIFTorch`` network (16
inputs, ``--hidden`` CUBA neurons, 4 outputs; dt = 1 ms; at most 31 spikes a step per hidden
neuron and 1 per output, Xylo's caps) for ``--epochs`` Adam steps to fire each output at a
target rate on random input events, exports it with Rockpool's own ``to_nir``, compiles the
file onto the built-in ``xylo-audio2`` target (``snnmap.compile``; snnmap reads Rockpool's dt
from the file) and verifies it against XyloSim on fresh input events (``snnmap.verify(...,
against="xylosim")``). Prints the training loss, the output rates and the verdict.

``tests/test_rockpool.py`` runs :func:`train` and :func:`onto_xylo` on a short training.
Needs rockpool 3.1.0 (AGPL-3.0: a test tool, never an snnmap dependency) and xylosim beside
snnmap: ``pip install --no-deps rockpool==3.1.0`` and ``pip install 'snnmap[xylo]'``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

INPUTS, OUTPUTS = 16, 4
TARGET_RATES = (0.05, 0.1, 0.15, 0.2)  # output spikes per step


def train(hidden: int = 64, epochs: int = 50, seed: int = 0, steps: int = 100, log=print):
    """A Rockpool network trained for ``epochs`` Adam steps (weights only: Xylo's dashes are
    fixed, so the time constants stay as set) to fire its outputs at :data:`TARGET_RATES`."""
    import torch
    from rockpool.nn.combinators import Sequential
    from rockpool.nn.modules import LIFTorch, LinearTorch
    from rockpool.nn.modules.torch.lif_torch import PeriodicExponential

    def neurons(n: int, tau_mem: float, tau_syn: float, cap: int):  # SynNet's neurons: Xylo's caps, a surrogate gradient everywhere
        return LIFTorch(n, tau_mem=tau_mem, tau_syn=tau_syn, dt=1e-3, max_spikes_per_dt=cap, spike_generation_fn=PeriodicExponential)

    torch.manual_seed(seed)
    net = Sequential(LinearTorch((INPUTS, hidden), has_bias=False), neurons(hidden, 0.02, 0.005, 31),
                     LinearTorch((hidden, OUTPUTS), has_bias=False), neurons(OUTPUTS, 0.01, 0.004, 1))
    x = torch.from_numpy((np.random.default_rng(seed).random((8, steps, INPUTS)) < 0.1).astype(np.float32))
    target = torch.tensor(TARGET_RATES)
    optimiser = torch.optim.Adam([p for name, p in net.named_parameters() if name.endswith("weight")], lr=5e-3)
    for epoch in range(epochs):
        optimiser.zero_grad()
        out, _, _ = net(x)
        rates = out.mean(dim=(0, 1))
        loss = ((rates - target) ** 2).sum()
        loss.backward()
        optimiser.step()
        if epoch % max(epochs // 5, 1) == 0 or epoch == epochs - 1:
            log(f"epoch {epoch:3d}: loss {loss.item():.4f}, output rates {', '.join(f'{r:.3f}' for r in rates.tolist())}")
    return net


def onto_xylo(net, folder: Path, steps: int = 100, batch: int = 4, seed: int = 1):
    """Export ``net`` with Rockpool's ``to_nir`` to ``folder/rockpool.nir``, compile it onto
    ``xylo-audio2`` calibrated on 0..2 input events per channel and step, and verify it against
    XyloSim on a fresh draw of them; returns the compiled model and the verdict."""
    import nir
    import torch
    from rockpool.nn.modules import to_nir

    import snnmap

    path = Path(folder) / "rockpool.nir"
    nir.write(path, to_nir(net, torch.zeros(1, 1, INPUTS)))
    rng = np.random.default_rng(seed)
    calibration, fresh = ({"input": rng.integers(0, 3, (steps, batch, INPUTS)).astype(np.float32)} for _ in range(2))
    compiled = snnmap.compile(path, "xylo-audio2", calibration)
    return compiled, snnmap.verify(compiled, fresh, against="xylosim")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hidden", type=int, default=64)
    parser.add_argument("--epochs", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    net = train(args.hidden, args.epochs, args.seed)
    with tempfile.TemporaryDirectory() as folder:
        _, verdict = onto_xylo(net, Path(folder), seed=args.seed + 1)
    print(verdict.line())
    return 0 if verdict.exact else 1


if __name__ == "__main__":
    sys.exit(main())
