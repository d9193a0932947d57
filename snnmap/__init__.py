"""snnmap: map spiking neural networks onto neuromorphic hardware."""

__version__ = "0.1.0"

from snnmap.errors import SnnmapError

__all__ = ["SnnmapError", "__version__", "load_model", "save_model"]


def __getattr__(name: str):
    """``load_model`` and ``save_model`` on first use, so that ``import snnmap`` does not import torch."""
    if name in ("load_model", "save_model"):
        from snnmap import modelfile

        return getattr(modelfile, name)
    raise AttributeError(f"module 'snnmap' has no attribute {name!r}")
