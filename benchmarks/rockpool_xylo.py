"""A Rockpool-trained network onto Xylo Audio 2: Rockpool's NIR export, snnmap compile, verify against XyloSim.

Trains a Rockpool 3.1 ``LinearTorch -> LIFTorch -> LinearTorch -> LIFTorch`` network (16
inputs, ``--hidden`` CUBA neurons, 4 outputs; dt = 1 ms) for ``--epochs`` Adam steps to fire
each output at a target rate on random Poisson-like input events, exports it with Rockpool's
own ``to_nir``, compiles the file with ``snnmap compile --target xylo-audio2 --dt 1e-3`` and
runs ``snnmap verify --against xylosim`` on fresh input events. Prints the training loss, the
compile summary's first lines and the verdict.

Needs rockpool 3.1.0 (AGPL-3.0, so not an snnmap dependency) and xylosim beside snnmap:
``pip install rockpool==3.1.0 'snnmap[xylo]'``. Not part of the test suite.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np


def train(hidden: int, epochs: int, seed: int):
    import torch
    from rockpool.nn.combinators import Sequential
    from rockpool.nn.modules import LIFTorch, LinearTorch

    torch.manual_seed(seed)
    net = Sequential(LinearTorch((16, hidden), has_bias=False), LIFTorch(hidden, tau_mem=0.02, tau_syn=0.005, dt=1e-3),
                     LinearTorch((hidden, 4), has_bias=False), LIFTorch(4, tau_mem=0.01, tau_syn=0.004, dt=1e-3))
    rng = np.random.default_rng(seed)
    x = torch.from_numpy((rng.random((8, 100, 16)) < 0.1).astype(np.float32))
    target = torch.tensor([0.05, 0.1, 0.15, 0.2])
    weights = [p for name, p in net.named_parameters() if name.endswith("weight")]  # time constants stay as set: Xylo's dashes are fixed
    optimiser = torch.optim.Adam(weights, lr=2e-3)
    for epoch in range(epochs):
        optimiser.zero_grad()
        out, _, _ = net(x)
        loss = ((out.mean(dim=(0, 1)) - target) ** 2).sum()
        loss.backward()
        optimiser.step()
        if epoch % max(epochs // 5, 1) == 0 or epoch == epochs - 1:
            print(f"epoch {epoch:3d}: loss {loss.item():.4f}, output rates {out.mean(dim=(0, 1)).detach().numpy().round(3).tolist()}")
    return net


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hidden", type=int, default=64)
    parser.add_argument("--epochs", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    import nir
    import torch
    from rockpool.nn.modules import to_nir

    net = train(args.hidden, args.epochs, args.seed)
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        nir.write(folder / "rockpool.nir", to_nir(net, torch.zeros(1, 1, 16)))
        rng = np.random.default_rng(args.seed + 1)
        np.savez(folder / "events.npz", x=rng.integers(0, 3, (100, 4, 16)).astype(np.float32))
        snnmap = [sys.executable, "-m", "snnmap"]
        port = nir.read(folder / "rockpool.nir", type_check=False).nodes  # the input node's name
        name = next(k for k, n in port.items() if isinstance(n, nir.Input))
        np.savez(folder / "events.npz", **{name: np.load(folder / "events.npz")["x"]})
        compiled = subprocess.run([*snnmap, "compile", str(folder / "rockpool.nir"), "--target", "xylo-audio2", "--dt", "1e-3",
                                   "--input", str(folder / "events.npz"), "-o", str(folder / "out")], capture_output=True, text=True)
        print("\n".join((compiled.stdout + compiled.stderr).splitlines()[:12]))
        if compiled.returncode:
            return compiled.returncode
        verified = subprocess.run([*snnmap, "verify", str(folder / "out"), "--against", "xylosim", "--input", str(folder / "events.npz"),
                                   "--frames", "100"], capture_output=True, text=True)
        print((verified.stdout + verified.stderr).strip())
        return verified.returncode


if __name__ == "__main__":
    sys.exit(main())
