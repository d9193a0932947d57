"""A versioned JSON document plus an ``.npz`` of arrays, written atomically as a pair.

``STEM.npz`` is written first, then ``STEM.json``, which records the SHA-256 of the
npz (``npz_sha256``): a reader never pairs a document with arrays from another write. The
json also records the SHA-256 of its own content (``json_sha256``, over the canonical JSON
of the document without that key, see :func:`document_sha256`), so an edited or damaged
value anywhere in the document is refused on load, not taken for the compiler's output.
Documents of the versions written before ``json_sha256`` existed (a reader names them) are
read without that check; a document of any later version must carry it. Arrays load with
``allow_pickle=False``.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
from pathlib import Path

import numpy as np

from snnmap.atomic import atomic_write
from snnmap.errors import SnnmapError


def bundle_paths(path: str | os.PathLike) -> tuple[Path, Path]:
    """``(STEM.json, STEM.npz)`` for a path given with either suffix or none."""
    path = Path(path)
    stem = path.with_suffix("") if path.suffix in (".json", ".npz") else path
    return stem.with_suffix(".json"), stem.with_suffix(".npz")


CHECKSUM_KEYS = ("npz_sha256", "json_sha256")


def document_sha256(document: dict) -> str:
    """SHA-256 of ``document`` without ``json_sha256``, as canonical JSON (sorted keys, no
    spaces, ASCII): whitespace and key order do not count, every value does."""
    content = {k: v for k, v in document.items() if k != "json_sha256"}
    return hashlib.sha256(json.dumps(content, sort_keys=True, separators=(",", ":"), ensure_ascii=True).encode()).hexdigest()


def write_bundle(path: str | os.PathLike, document: dict, arrays: dict[str, np.ndarray]) -> None:
    """Write ``document`` (JSON-ready) and ``arrays``; the document gains the ``npz_sha256``
    and ``json_sha256`` keys (any it held are replaced)."""
    json_path, npz_path = bundle_paths(path)
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    payload = buffer.getvalue()
    atomic_write(npz_path, lambda handle: handle.write(payload))
    document = {**{k: v for k, v in document.items() if k not in CHECKSUM_KEYS}, "npz_sha256": hashlib.sha256(payload).hexdigest()}
    text = json.dumps({**document, "json_sha256": document_sha256(document)}, indent=1)
    atomic_write(json_path, lambda handle: handle.write(text + "\n"), mode="w")


def read_bundle(path: str | os.PathLike, fmt: str, versions: tuple[int, ...], unchecked: tuple[int, ...] = ()) -> tuple[dict, dict[str, np.ndarray]]:
    """Read a pair written by :func:`write_bundle`, checking format tag, version and both
    checksums; a document of a version in ``unchecked`` (from before ``json_sha256``) may lack
    its own checksum."""
    json_path, npz_path = bundle_paths(path)
    for part in (json_path, npz_path):
        if not part.is_file():
            raise SnnmapError(f"{part}: no such file; a {fmt} is the pair {json_path.name} + {npz_path.name}")
    try:
        document = json.loads(json_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise SnnmapError(f"{json_path}: not valid JSON ({exc}); the file is damaged, write it again") from None
    if not isinstance(document, dict) or document.get("format") != fmt:
        raise SnnmapError(f"{json_path}: not a {fmt} file (format tag {document.get('format') if isinstance(document, dict) else None!r})")
    if document.get("version") not in versions:
        raise SnnmapError(f"{json_path}: {fmt} version {document.get('version')!r} is not supported (this snnmap reads {', '.join(map(str, versions))}); upgrade snnmap or write the file again")
    if ("json_sha256" in document or document["version"] not in unchecked) and document.get("json_sha256") != document_sha256(document):
        what = "has no checksum" if "json_sha256" not in document else "does not match its checksum"
        raise SnnmapError(f"{json_path}: its content {what} (edited or damaged); write it again "
                          "(for a compiled folder: run 'snnmap compile MODEL --target TARGET -o OUTDIR' again)")
    payload = npz_path.read_bytes()
    if hashlib.sha256(payload).hexdigest() != document.get("npz_sha256"):
        raise SnnmapError(f"{npz_path}: does not match {json_path.name} (checksum differs); the pair is damaged or from different writes, write it again")
    try:
        with np.load(io.BytesIO(payload), allow_pickle=False) as npz:
            arrays = {key: npz[key] for key in npz.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        reason = "it holds Python objects, not plain arrays" if "pickle" in str(exc) else f"truncated or damaged: {type(exc).__name__}"
        raise SnnmapError(f"{npz_path}: cannot read arrays ({reason}); the file is damaged, write it again") from None
    return document, arrays
