"""numba, configured once for snnmap: ``njit`` with its cache in the user's cache folder.

The cache lives in ``$XDG_CACHE_HOME/snnmap/numba`` (default ``~/.cache``) unless
``NUMBA_CACHE_DIR`` says otherwise. numba's default, beside the source, would write into
site-packages, which may be read-only and which pip does not clean on uninstall (the
left-over folder then shadows a later editable install). Import ``njit`` from here, so the
folder is set before any kernel is decorated: numba picks a function's cache locator then.
"""

from __future__ import annotations

import os
from pathlib import Path

from numba import config, njit

__all__ = ["njit"]


def _user_cache() -> str:
    """``$XDG_CACHE_HOME/snnmap/numba`` (default ``~/.cache``), or "" where it cannot be made."""
    folder = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "snnmap" / "numba"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return ""
    return str(folder) if os.access(folder, os.W_OK) else ""


if not config.CACHE_DIR:
    config.CACHE_DIR = _user_cache()
