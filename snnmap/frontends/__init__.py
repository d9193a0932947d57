"""Frontends: other representations lowered to the snnmap IR."""

from __future__ import annotations

import os
from pathlib import Path

from snnmap.errors import SnnmapError
from snnmap.frontends.torch_fx import FrontendError, from_torch
from snnmap.ir.graph import Graph


def load_graph(path: str | os.PathLike, *, trust_pickle: bool = False, dt: float | None = None,
               discretisation: str | None = None) -> Graph:
    """The float IR of a model file: ``.nir`` through the NIR reader (``dt`` and
    ``discretisation`` as :func:`snnmap.frontends.nir.read_nir` takes them), ``.json`` as
    snnmap's own IR bundle (``NAME.json`` + ``NAME.npz``, checksummed, from ``snnmap export
    -o NAME.json`` or :func:`snnmap.ir.save_graph`: any network, no code run on load),
    anything else as an snnmap model file (``.pt``) through the torch.fx frontend."""
    if Path(path).suffix.lower() == ".json":
        from snnmap.ir.serialize import load_graph as load_bundle

        return load_bundle(path)
    if Path(path).suffix.lower() == ".nir":
        from snnmap.frontends.nir import read_nir

        if Path(path).is_dir():
            raise SnnmapError(f"{path}: is a directory, not a NIR file; pass the path of a .nir file (write one with 'snnmap export')")

        return read_nir(path, dt=dt, discretisation=discretisation)
    from snnmap.modelfile import load_model

    return from_torch(load_model(path, trust_pickle=trust_pickle))


__all__ = ["FrontendError", "from_torch", "load_graph"]
