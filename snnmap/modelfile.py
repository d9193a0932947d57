"""Model files: a ``.pt`` that ``torch.load(weights_only=True)`` reads, never a pickle.

Layout (a plain dict)::

    format        "snnmap-model"
    version       2 (1: the same, written before the checksums were required)
    architecture  {"name": "lidar-snn" | "lidar-cnn", "config": LidarConfig as a dict}
    alpha, gain   the LIF leak and gain mode (None for the CNN)
    state_dict    the weights
    metadata      free JSON-like data (training results go here)
    sha256        SHA-256 of the payload above (:func:`payload_sha256`)

The zip's end-of-archive comment is ``snnmap-sha256:<hex>``, the SHA-256 of every byte of
the file before the comment's length field, so that a flipped bit anywhere in the file
(weights, pickle, zip headers, padding, the comment itself) is refused on load. Both checksums are
required from version 2 on; version-1 files written before the checksums (no ``sha256``
key, no comment) still load, unchecked. A file with the key but without an intact comment
(damaged, or re-saved by another tool) is refused.

A pickled ``nn.Module`` is read only with ``trust_pickle=True`` (``--trust-pickle``).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import pickle
import warnings
import zipfile
from pathlib import Path

import torch
from torch import nn

from snnmap.atomic import atomic_write
from snnmap.errors import SnnmapError
from snnmap.models import MODELS, LidarConfig, build_model

FORMAT = "snnmap-model"
VERSION = 2
TRAILER = b"snnmap-sha256:"  # the zip comment: this prefix and 64 hex digits
_EOCD = b"PK\x05\x06"  # zip end-of-central-directory record, 22 bytes plus the comment
_PAYLOAD = ("format", "version", "architecture", "alpha", "gain", "metadata")


def payload_sha256(record: dict) -> str:
    """SHA-256 over a record's payload: the canonical JSON of its header fields and
    metadata, then each weight's name, dtype, shape and bytes in name order."""
    digest = hashlib.sha256(json.dumps({k: record.get(k) for k in _PAYLOAD}, sort_keys=True, separators=(",", ":"), default=repr).encode())
    state = record.get("state_dict")
    for key in sorted(state, key=str) if isinstance(state, dict) else ():
        value = state[key]
        if isinstance(value, torch.Tensor):
            digest.update(json.dumps([str(key), str(value.dtype), list(value.shape)]).encode())
            digest.update(value.detach().contiguous().reshape(-1).view(torch.uint8).numpy().tobytes())
        else:
            digest.update(json.dumps([str(key), repr(value)]).encode())
    return digest.hexdigest()


def _with_trailer(archive: bytes) -> bytes:
    """``archive`` (a zip without comment, as torch.save writes) with the checksum comment."""
    if archive[-22:-18] != _EOCD or archive[-2:] != b"\0\0":
        raise SnnmapError("torch.save wrote an unexpected zip layout; cannot add the checksum (report this as a bug)")
    body = archive[:-2]
    comment = TRAILER + hashlib.sha256(body).hexdigest().encode()
    return body + len(comment).to_bytes(2, "little") + comment


def _trailer_state(data: bytes) -> bool | None:
    """True when the file ends with an intact checksum comment that matches its bytes,
    False when it holds a damaged or mismatching one, None when it has none."""
    size = len(TRAILER) + 64
    eocd = len(data) - size - 22
    if eocd >= 0 and data[eocd:eocd + 4] == _EOCD and data[eocd + 20:eocd + 22] == size.to_bytes(2, "little") and data[-size:].startswith(TRAILER):
        return hashlib.sha256(data[:eocd + 20]).hexdigest().encode() == data[-size + len(TRAILER):]
    return False if TRAILER[:8] in data[-size - 22:] else None


def written_by_snnmap(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a model file snnmap wrote (it ends with snnmap's checksum comment, intact or not)."""
    with open(path, "rb") as handle:
        handle.seek(0, os.SEEK_END)
        handle.seek(max(0, handle.tell() - 4096))
        return _trailer_state(handle.read()) is not None


def check_model_output(path: str | os.PathLike):
    """``path`` as a Path once a command may write a model file there (see :func:`snnmap.folders.check_output_file`)."""
    from snnmap.folders import check_output_file

    return check_output_file(path, "a snnmap model file", written_by_snnmap, "model.pt")


def save_model(model: nn.Module, path: str | os.PathLike, metadata: dict | None = None) -> None:
    """Write ``model`` (a LidarSNN or LidarCNN) to ``path`` atomically."""
    if getattr(model, "kind", None) not in MODELS:
        raise SnnmapError(f"cannot save {type(model).__name__}: only {', '.join(MODELS)} models have a file format")
    if Path(path).is_dir():
        raise SnnmapError(f"{path} is a directory; pass a file name such as model.pt")
    record = {
        "format": FORMAT,
        "version": VERSION,
        "architecture": {"name": model.kind, "config": model.config.to_dict()},
        "alpha": model.alpha,
        "gain": model.gain,
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "metadata": dict(model.metadata if metadata is None else metadata),
    }
    record["sha256"] = payload_sha256(record)
    buffer = io.BytesIO()
    torch.save(record, buffer)
    data = _with_trailer(buffer.getvalue())
    atomic_write(path, lambda handle: handle.write(data))


def load_model(path: str | os.PathLike, *, trust_pickle: bool = False) -> nn.Module:
    """Read a model file; every problem raises :class:`SnnmapError` with a one-line message.

    A file with checksums (see the module docstring) must match them; an older file without
    any loads unchecked."""
    path = Path(path)
    if not path.is_file():
        raise SnnmapError(f"{path}: {'is a directory' if path.is_dir() else 'no such file'}; pass the path of a .pt model file (make one with 'snnmap new')")
    data = path.read_bytes()
    trailer = _trailer_state(data)
    if trailer is False:
        raise SnnmapError(f"{path}: checksum mismatch (the file changed after snnmap wrote it: damaged or edited); copy it again "
                          "or write it again with 'snnmap new' or 'snnmap train'")
    if not _is_zip(data):
        raise SnnmapError(f"{path}: not a PyTorch model file (truncated or another format); write models with 'snnmap new' or 'snnmap train'")
    try:
        record = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        if not trust_pickle:
            raise SnnmapError(f"{path}: holds pickled Python objects that could run code on load; re-run with --trust-pickle only if you trust its author") from exc
        return _load_pickled_module(path, data)
    except Exception as exc:
        raise SnnmapError(f"{path}: cannot read the model file ({_first_line(exc)}); it may be truncated, write it again") from exc
    if isinstance(record, dict) and record.get("format") == FORMAT:
        if "sha256" in record and trailer is None:
            raise SnnmapError(f"{path}: the file's checksum is missing (damaged, or re-saved by another tool); "
                              "write it again with 'snnmap new' or 'snnmap train'")
        return _from_record(path, record)
    if trust_pickle:
        return _load_pickled_module(path, data)
    raise SnnmapError(f"{path}: not an snnmap model file (no format tag {FORMAT!r}); write it with 'snnmap new' or 'snnmap train'")


def _is_zip(data: bytes) -> bool:
    """Whether ``data`` parses as a zip archive (a damaged end record can make zipfile raise)."""
    try:
        return zipfile.is_zipfile(io.BytesIO(data))
    except (zipfile.BadZipFile, OSError, ValueError):
        return False


def _from_record(path: Path, record: dict) -> nn.Module:
    version = record.get("version")
    if version not in (1, VERSION):
        raise SnnmapError(f"{path}: model file version {version!r} is not supported (this snnmap reads versions 1 and {VERSION}); upgrade snnmap or re-save the model")
    if version == VERSION and "sha256" not in record:
        raise SnnmapError(f"{path}: the model file has no checksum (edited, or re-saved by another tool); "
                          "write it again with 'snnmap new' or 'snnmap train'")
    missing = [key for key in ("architecture", "state_dict", "alpha", "gain", "metadata") if key not in record]
    if missing:
        raise SnnmapError(f"{path}: model file lacks {', '.join(missing)}; write it again with 'snnmap new' or 'snnmap train'")
    if not isinstance(record["metadata"], dict):
        raise SnnmapError(f"{path}: the model's metadata is a {type(record['metadata']).__name__}, not a table of names to values; "
                          "the file is damaged or not written by snnmap, write it again with 'snnmap new' or 'snnmap train'")
    if "sha256" in record and record["sha256"] != payload_sha256(record):
        raise SnnmapError(f"{path}: the weights or config do not match the file's checksum (damaged or edited); "
                          "write it again with 'snnmap new' or 'snnmap train'")
    arch = record["architecture"]
    name = arch.get("name") if isinstance(arch, dict) else None
    if name not in MODELS:
        raise SnnmapError(f"{path}: unknown architecture {name!r}; this snnmap knows {', '.join(MODELS)}")
    try:
        config = LidarConfig(**{"cnn_output": "tanh", **arch.get("config", {})})  # files from before cnn_output: tanh
        kwargs = {"alpha": record["alpha"], "gain": record["gain"]} if record["alpha"] is not None else {}
        model = build_model(name, config, **kwargs)
    except (TypeError, ValueError) as exc:
        raise SnnmapError(f"{path}: invalid architecture spec ({_first_line(exc)}); the file is damaged or not written by snnmap, "
                          "write it again with 'snnmap new' or 'snnmap train'") from exc
    _load_state(path, model, record["state_dict"])
    model.metadata = dict(record["metadata"])
    return model.eval()


def _load_state(path: Path, model: nn.Module, state: dict) -> None:
    expected = model.state_dict()
    if not isinstance(state, dict) or set(state) != set(expected):
        got = set(state) if isinstance(state, dict) else set()
        diff = sorted((set(expected) - got) | (got - set(expected)))
        raise SnnmapError(f"{path}: weights do not match the architecture (missing or unexpected: {', '.join(diff[:4])}); the file is damaged or from another model")
    for key, tensor in expected.items():
        if not isinstance(state[key], torch.Tensor) or state[key].shape != tensor.shape:
            got = tuple(state[key].shape) if isinstance(state[key], torch.Tensor) else type(state[key]).__name__
            raise SnnmapError(f"{path}: shape mismatch for {key}: file has {got}, architecture needs {tuple(tensor.shape)}; the architecture spec and weights disagree")
    model.load_state_dict(state)


def _load_pickled_module(path: Path, data: bytes) -> nn.Module:
    warnings.warn(f"{path}: loading a pickled module runs code from the file (--trust-pickle)", stacklevel=3)
    try:
        module = torch.load(io.BytesIO(data), map_location="cpu", weights_only=False)
    except Exception as exc:
        raise SnnmapError(f"{path}: cannot unpickle the file ({_first_line(exc)})") from exc
    if not isinstance(module, nn.Module):
        raise SnnmapError(f"{path}: the pickle holds a {type(module).__name__}, not a torch.nn.Module")
    if not hasattr(module, "metadata"):
        module.metadata = {}
    return module.eval()


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
