"""Atomic file writes: a reader sees the old file or the whole new one, never half of it.

Temporaries live beside their destination as ``.NAME.PID-TOKEN.tmp`` (and, while a folder
is being replaced, ``.NAME.PID-TOKEN.old``). A process killed mid-write (SIGKILL, power
loss) leaves its temporary behind; the next write to the same destination removes the
temporaries of ``NAME`` whose process is gone, and never those of a live process.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success rename it over ``path``. An OSError
    that names no file (a failed write on a full disk) is given ``path``'s name."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path)
    tmp = temporary_path(path, "tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # the umask applies, as for open()
    try:
        with os.fdopen(fd, mode) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.filename is None:
            exc.filename = str(path)  # a failed write() names no file; the user wants the destination's name
        raise


def atomic_write(path: str | os.PathLike, write: Callable[[IO], None], mode: str = "wb") -> None:
    """Call ``write(handle)`` on a temporary file and move it to ``path`` when it returns."""
    with atomic_open(path, mode) as handle:
        write(handle)


def staging_dir(path: str | os.PathLike) -> Path:
    """A new empty folder beside ``path`` (mode 0o777 less the umask) to be renamed to ``path``;
    stale temporaries of ``path`` are removed first."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path)
    while True:
        tmp = temporary_path(path, "tmp")
        try:
            os.mkdir(tmp, 0o777)
            return tmp
        except FileExistsError:
            continue


def temporary_path(path: Path, kind: str) -> Path:
    """``.NAME.PID-TOKEN.KIND`` beside ``path``: hidden, owned by this process, unique."""
    return path.with_name(f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}.{kind}")


_TEMPORARY = re.compile(r"\.(.+)\.\d+-[0-9a-f]{8}\.(?:tmp|old)")


def destination(path: str | os.PathLike) -> str:
    """``path`` with every temporary in it (see :func:`temporary_path`) named as the file or
    folder it stands for: what a user asked snnmap to write."""
    parts = [(m[1] if (m := _TEMPORARY.fullmatch(part)) else part) for part in Path(path).parts]
    return str(Path(*parts)) if parts else str(path)


def remove_stale_temporaries(path: str | os.PathLike) -> list[Path]:
    """Remove the temporaries of ``path`` left by processes that no longer run; return them."""
    path = Path(path)
    pattern = re.compile(rf"\.{re.escape(path.name)}\.(\d+)-[0-9a-f]+\.(tmp|old)")
    removed = []
    with contextlib.suppress(OSError):
        for entry in os.scandir(path.parent):
            match = pattern.fullmatch(entry.name)
            if match is None or _running(int(match[1])):
                continue
            stale = Path(entry.path)
            if entry.is_dir(follow_symlinks=False):
                shutil.rmtree(stale, ignore_errors=True)
            else:
                with contextlib.suppress(FileNotFoundError):
                    stale.unlink()
            removed.append(stale)
    return removed


def _running(pid: int) -> bool:
    """Whether process ``pid`` exists (when unsure, it does: nothing of a live writer is removed)."""
    if pid == os.getpid() or os.name != "posix":
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True
