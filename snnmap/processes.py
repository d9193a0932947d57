"""Worker processes that never outlive the command that started them."""

from __future__ import annotations

import contextlib
import importlib
import os
import signal
import sys
import threading
import time


def die_with_parent(parent: int) -> None:
    """End this worker as soon as ``parent`` is gone, however it died (SIGKILL included): on
    Linux the kernel sends SIGKILL at once (prctl PR_SET_PDEATHSIG), and everywhere a daemon
    thread that polls the parent's pid exits the process when it is re-parented."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)  # 1 = PR_SET_PDEATHSIG
    if os.getppid() != parent:  # the parent died before the line above took effect
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.2)
        os._exit(1)

    threading.Thread(target=watch, name="snnmap-parent-watch", daemon=True).start()


def init_worker(parent: int, initializer: str, *args) -> None:
    """Pool initializer: leave with ``parent`` first, before anything heavy is imported (a
    worker still importing torch would outlive a killed parent), then run
    ``initializer`` ("module:function") with ``args``. Pass it with the initializer's name, so
    that unpickling it imports only this module; a task calls :func:`check_worker` first."""
    die_with_parent(parent)
    module, _, function = initializer.partition(":")
    try:
        getattr(importlib.import_module(module), function)(*args)
    except Exception as exc:  # a pool would restart a worker whose initializer raised, forever: its first task raises it instead
        global _SETUP_ERROR
        _SETUP_ERROR = exc


_SETUP_ERROR: Exception | None = None


def check_worker() -> None:
    """Raise, in a task, the error this worker's initializer met (see :func:`init_worker`)."""
    if _SETUP_ERROR is not None:
        raise _SETUP_ERROR
