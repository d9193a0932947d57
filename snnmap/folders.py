"""Folders snnmap writes: a new folder, an empty one, or one snnmap wrote itself, never another.

A folder snnmap writes (a compiled program, a dataset, a folder of figures) holds a marker,
``.snnmap.json``::

    {"format": "snnmap-folder", "version": 1, "kind": KIND, "files": {PATH: SHA-256, ...}}

naming what kind of folder it is and every file snnmap put there with its checksum. Writing
a folder of one kind again is allowed only where the folder holds nothing but what the
marker lists: a file of the user's in it, a marker of another kind, or a non-empty folder
without a marker is refused with one line naming the path and the fix, so no command ever
deletes or overwrites a file it did not write. Folders written before the marker existed are
recognised by their signature file (``program.json``, ``manifest.json``) and the names
snnmap gives its files there.

A folder is replaced by staging (:func:`staged_folder`): everything is written into a
temporary folder beside it, which is renamed over it at the end, so a failure leaves the
old folder as it was and no half-written one.
"""

from __future__ import annotations

import contextlib
import errno
import fnmatch
import hashlib
import json
import os
import shutil
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from snnmap.atomic import atomic_write, staging_dir, temporary_path
from snnmap.errors import SnnmapError

MARKER = ".snnmap.json"
FORMAT = "snnmap-folder"
VERSION = 1


@dataclass(frozen=True)
class FolderKind:
    """What a kind of folder is called, the command that writes it, and how to tell one written
    before markers: its ``signature`` file and the name patterns of the files snnmap wrote there."""

    name: str
    writer: str
    signature: str | None = None
    legacy_files: tuple[str, ...] = ()


KINDS = {kind.name: kind for kind in (
    FolderKind("compiled", "snnmap compile", "program.json",
               ("program.json", "program.npz", "qgraph.json", "qgraph.npz", "graph.json", "graph.npz", "quantization.md",
                "quantization.csv", "report.json", "report.md", "layers.csv", "cores.csv", "totals.csv", "comparison.csv",
                "waves.csv")),
    FolderKind("dataset", "snnmap data generate", "manifest.json", ("manifest.json", "*.npz")),
    FolderKind("figures", "snnmap data show"),  # no signature: a folder of PNGs may well be the user's
    FolderKind("recording", "snnmap.data.write_real_sequence", "meta.json",
               ("commands.csv", "states.csv", "meta.json", "scans", "scans/*.csv")),
)}


def _entries(folder: Path) -> list[str]:
    """Every file and folder under ``folder``, as sorted POSIX paths relative to it (the marker excluded)."""
    found = []
    for root, dirs, files in os.walk(folder):
        base = Path(root).relative_to(folder)
        found += [(base / name).as_posix() for name in (*dirs, *files)]
    return sorted(name for name in found if name != MARKER)


def read_marker(folder: str | os.PathLike) -> dict | None:
    """The marker of ``folder`` (None when it has none); a damaged marker is an error."""
    path = Path(folder) / MARKER
    if not path.is_file():
        return None
    try:
        marker = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError):
        marker = None
    if (not isinstance(marker, dict) or marker.get("format") != FORMAT or marker.get("kind") not in KINDS
            or not isinstance(marker.get("files"), dict)):
        raise SnnmapError(f"{path}: not a readable snnmap folder marker (damaged or edited); restore it, or write the folder "
                          "again into a new location")
    if marker.get("version") != VERSION:
        raise SnnmapError(f"{path}: folder marker version {marker.get('version')!r} is not supported (this snnmap reads "
                          f"{VERSION}); upgrade snnmap or write the folder again into a new location")
    return marker


def _owned(folder: Path, kind: FolderKind) -> tuple[bool, list[str]]:
    """Whether ``folder`` is a ``kind`` folder snnmap wrote, and what in it snnmap did not write."""
    marker = read_marker(folder)
    entries = _entries(folder)
    if marker is not None:
        if marker["kind"] != kind.name:
            raise SnnmapError(f"{folder} is a snnmap {marker['kind']} folder (written by '{KINDS[marker['kind']].writer}'), "
                              f"not a {kind.name} folder; choose another location")
        listed = set(marker["files"])
        parents = {p.as_posix() for name in listed for p in Path(name).parents if p != Path(".")}
        return True, [e for e in entries if e not in listed and e not in parents]
    if kind.signature is not None and (folder / kind.signature).is_file():
        return True, [e for e in entries if not any(fnmatch.fnmatchcase(e, pattern) for pattern in kind.legacy_files)]
    return False, entries


def check_writable(path: str | os.PathLike) -> None:
    """Raise the OSError a write to ``path`` would raise (read-only file system, permission
    denied) now, before any work is done, by asking about its nearest existing folder."""
    folder = Path(os.path.abspath(path))
    while not folder.exists():
        folder = folder.parent
    if folder.is_dir() and not os.access(folder, os.W_OK | os.X_OK):
        code = errno.EROFS if os.statvfs(folder).f_flag & os.ST_RDONLY else errno.EACCES
        raise OSError(code, os.strerror(code), str(path))


def check_output_folder(path: str | os.PathLike, kind: str, *, replace: bool = True, fix: str = "choose a new or empty -o folder",
                        replace_flag: str = "--overwrite") -> Path:
    """``path`` as a Path once snnmap may write a ``kind`` folder there: it does not exist, is
    empty, or (with ``replace``) is a ``kind`` folder that holds only files snnmap wrote.
    Anything else raises :class:`SnnmapError` naming the path and ``fix`` (and, for a folder
    that only ``replace`` would allow, ``replace_flag``)."""
    path, spec = Path(path), KINDS[kind]
    if path.exists() and not path.is_dir():
        raise SnnmapError(f"{path} exists and is not a folder; {fix}")
    check_writable(path.parent if path.is_dir() else path)
    if not path.is_dir() or not any(path.iterdir()):
        return path
    owned, foreign = _owned(path, spec)
    shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3:,} more" if len(foreign) > 3 else "")
    if not owned:
        raise SnnmapError(f"{path} is not empty and was not written by '{spec.writer}' (it holds {shown}); {fix}")
    if foreign:
        raise SnnmapError(f"{path} holds files snnmap did not write ({shown}); move them out of the folder, or {fix}")
    if not replace:
        raise SnnmapError(f"{path} already holds a {kind} folder; {fix}, or pass {replace_flag} to replace it")
    return path


def file_sha256(path: str | os.PathLike) -> str:
    """The SHA-256 of the file at ``path``, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_marker(folder: str | os.PathLike, kind: str, keep: dict[str, str] | None = None) -> None:
    """Write ``folder``'s marker listing every file in it with its SHA-256 (``keep``: entries of
    an earlier marker for files still present, so that a folder written in parts lists them all)."""
    folder = Path(folder)
    files = {name: file_sha256(folder / name) for name in _entries(folder) if (folder / name).is_file()}
    listed = {**{k: v for k, v in (keep or {}).items() if k in files}, **files}
    marker = {"format": FORMAT, "version": VERSION, "kind": kind, "files": dict(sorted(listed.items()))}
    atomic_write(folder / MARKER, lambda h: h.write(json.dumps(marker, indent=1) + "\n"), mode="w")


def check_marked_file(folder: str | os.PathLike, name: str) -> None:
    """Refuse ``folder/name`` when the folder's marker lists it with another checksum (edited or
    damaged since snnmap wrote it); a folder without a marker, from before markers, is not checked."""
    folder = Path(folder)
    marker = read_marker(folder)
    if marker is None:
        return
    expected = marker["files"].get(name)
    if expected is None:
        raise SnnmapError(f"{folder / name}: not among the files snnmap wrote in {folder}; restore the folder or write it again")
    if file_sha256(folder / name) != expected:
        raise SnnmapError(f"{folder / name}: its content does not match the checksum snnmap recorded (edited or damaged); "
                          f"restore it or write the folder again with '{KINDS[marker['kind']].writer}'")


@contextlib.contextmanager
def staged_folder(path: str | os.PathLike, kind: str, *, replace: bool = True, fix: str = "choose a new or empty -o folder",
                  mode: int | None = None) -> Iterator[Path]:
    """A temporary folder beside ``path`` that, when the block succeeds, gets its marker and is
    renamed over ``path`` (checked with :func:`check_output_folder` before and again at the end);
    when it fails, the temporary folder and the parent folders made for it are removed.
    ``mode``: permissions given to every file (folders get the matching search bits)."""
    path = check_output_folder(path, kind, replace=replace, fix=fix)
    made = [folder for folder in Path(os.path.abspath(path)).parents if not folder.exists()]
    staging = staging_dir(path)
    try:
        yield staging
        write_marker(staging, kind)
        if mode is not None:
            for root, _, files in os.walk(staging):
                os.chmod(root, mode | (mode & 0o444) >> 2)
                for name in files:
                    os.chmod(os.path.join(root, name), mode)
        check_output_folder(path, kind, replace=replace, fix=fix)  # a file the user put there meanwhile is kept
        old = None
        if path.exists():
            old = temporary_path(path, "old")
            os.replace(path, old)
        os.replace(staging, path)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        for folder in made:  # innermost first: the folders made for the staging folder, while still empty
            with contextlib.suppress(OSError):
                folder.rmdir()
        raise


@contextlib.contextmanager
def adding_to_folder(path: str | os.PathLike, kind: str, *, fix: str = "choose a new or empty -o folder") -> Iterator[Path]:
    """For a folder written in place, file by file (figures): check it, yield it, and when the
    block succeeds list what it holds in its marker."""
    path = check_output_folder(path, kind, fix=fix)
    marker = read_marker(path) if path.is_dir() else None
    path.mkdir(parents=True, exist_ok=True)
    yield path
    write_marker(path, kind, keep=(marker or {}).get("files"))


LOCK = ".snnmap.lock"


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike, what: str) -> Iterator[None]:
    """Hold ``folder``'s writer lock while the block runs; another process holding it is an error.

    The lock is an advisory ``flock`` on ``folder/.snnmap.lock``, which the kernel releases when
    its holder exits, however it exits; the file records the holder's pid and ``what`` it is
    doing, for the message another writer gets, and is removed on release. A record left by a
    process that was killed is taken over with a warning."""
    import warnings

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK
    fd = _locked(path, folder)
    try:
        stale = _lock_record(fd)
        if stale:
            warnings.warn(f"{folder}: took over the lock of pid {stale.get('pid', '?')} ({stale.get('what', 'unknown')}), "
                          "which no longer runs", stacklevel=3)
        record = json.dumps({"pid": os.getpid(), "what": what}).encode()
        os.ftruncate(fd, 0)
        os.pwrite(fd, record, 0)
        try:
            yield
        finally:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(path)  # still holding the flock, so no other process holds this file's lock
    finally:
        os.close(fd)


def _locked(path: Path, folder: Path) -> int:
    """An open descriptor of ``path`` holding its exclusive flock (the file at ``path`` when
    it was taken, not one removed meanwhile by the previous holder)."""
    import fcntl

    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _lock_record(fd)
            os.close(fd)
            raise SnnmapError(f"{folder} is being written by another snnmap process ({holder.get('what', 'unknown')}, pid "
                              f"{holder.get('pid', '?')}); wait for it to finish, stop it, or choose another folder") from None
        with contextlib.suppress(FileNotFoundError):
            if os.stat(path).st_ino == os.fstat(fd).st_ino:
                return fd
        os.close(fd)


def _lock_record(fd: int) -> dict:
    try:
        record = json.loads(os.pread(fd, 4096, 0) or b"{}")
    except (ValueError, UnicodeDecodeError):
        return {"what": "an unreadable lock record"}
    return record if isinstance(record, dict) else {}


def check_output_file(path: str | os.PathLike, what: str, is_own: Callable[[Path], bool], example: str) -> Path:
    """``path`` as a Path once snnmap may write a file there: nothing is there, or ``what`` is
    (``is_own(path)``: a file of the kind the command writes). A folder or any other file is
    refused with one line, so that no command replaces a file of the user's."""
    path = Path(path)
    if path.is_dir():
        raise SnnmapError(f"{path} is a directory; pass a file name such as {example} to -o")
    if path.exists() and not is_own(path):
        raise SnnmapError(f"{path} exists and is not {what}; snnmap replaces only a file of the kind it writes: "
                          "choose another -o FILE or move that file away")
    check_writable(path)
    return path
