"""The ``snnmap`` command line. User errors print one line and exit 2, with no traceback; an
internal error (a bug: :class:`snnmap.errors.InternalError` or any exception snnmap did not
mean to raise) prints its traceback and a request to report it, and exits 70.

Only the standard library (and snnmap's own standard-library-only modules) is imported at module level: the subcommands (and torch behind
them) are imported inside :func:`main`, so that Ctrl-C during those imports is handled
like Ctrl-C anywhere else and ``snnmap --version`` answers without importing torch.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import os
import signal
import sys
import threading
import traceback
import warnings
from collections.abc import Iterator, Sequence

from snnmap import __version__
from snnmap.atomic import destination
from snnmap.errors import Note, SnnmapError

INTERRUPTED = 130  # 128 + SIGINT, as a shell reports a process killed by Ctrl-C
BROKEN_PIPE = 141  # 128 + SIGPIPE, as a shell reports `seq 1000000 | head`
INTERNAL_ERROR = 70  # EX_SOFTWARE in sysexits.h


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line like every other snnmap error (exit 2)."""

    def error(self, message: str):
        self.exit(2, f"snnmap: error: {message}; see '{self.prog} --help'\n")


def build_parser() -> argparse.ArgumentParser:
    """The full parser with every subcommand (imports the command modules)."""
    from snnmap.commands import experiments, hardware, models, nir

    parser = Parser(prog="snnmap", description="Map spiking neural networks onto neuromorphic hardware.")
    parser.add_argument("--version", action="version", version=f"snnmap {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in (models, hardware, experiments, nir):
        module.register(sub)
    return parser


# Operating-system errors that come from the user's environment, not from snnmap, and what to do about each.
SYSTEM_ERRORS = {
    errno.EROFS: "choose a writable location",
    errno.EACCES: "choose a location you may write, or change its permissions",
    errno.EPERM: "choose a location you may write, or change its permissions",
    errno.ENOSPC: "free some space or choose another location",
    errno.EDQUOT: "free some space or choose another location",
    errno.EFBIG: "free some space, raise the file-size limit (ulimit -f) or choose another location",
    errno.EMFILE: "raise the open-file limit (ulimit -n) or run fewer --workers",
    errno.ENFILE: "close other programs or run fewer --workers",
    errno.ENOTDIR: "a part of the path is a file, not a folder; choose another location",
    errno.ENAMETOOLONG: "choose a shorter path",
    errno.EIO: "check the device, or choose another location",
}


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; return its exit status (0, 1 for a verify mismatch, 2 for a user error
    or an operating-system error of the user's environment (read-only, full, closed stdout),
    70 for an internal error (a bug), 130 when interrupted by SIGINT or SIGTERM, 141 when the
    reader of stdout went away)."""
    if sys.stdout is None:
        print("snnmap: error: standard output is closed; run snnmap with it open (redirect it to a file or /dev/null)",
              file=sys.stderr)
        return 2
    with _counting_interrupts() as interrupts, _named_stdout():
        try:
            return _run(list(sys.argv[1:] if argv is None else argv))
        except SnnmapError as exc:
            print(f"snnmap: error: {exc}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            return _interrupted()
        except BrokenPipeError:
            _silence_stdout()
            return BROKEN_PIPE
        except OSError as exc:
            if exc.errno not in SYSTEM_ERRORS:
                return _internal_error()
            message = _system_error(exc)
            if hasattr(exc, "snnmap_stream"):
                _silence_stdout()  # its unwritten output must not fail again at exit
            print(f"snnmap: error: {message}", file=sys.stderr)
            return 2
        except Exception:
            # Ctrl-C inside a third-party import can surface as another error (numpy's
            # lazy attributes turn it into a RecursionError); it is still an interrupt.
            if interrupts:
                return _interrupted()
            return _internal_error()


def _run(argv: list[str]) -> int:
    if _asks_for_version(argv):
        print(f"snnmap {__version__}")
        return _flushed(0)
    args = build_parser().parse_args(argv)
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        warnings.showwarning = _show_warning
        return _flushed(args.run(args))


def _system_error(exc: OSError) -> str:
    """``exc`` as one line: the path (or standard output), the reason, the fix."""
    where = destination(exc.filename) if exc.filename is not None else getattr(exc, "snnmap_stream", "writing a file")
    reason = exc.strerror or os.strerror(exc.errno)
    return f"{where}: {reason[0].lower() + reason[1:]}; {SYSTEM_ERRORS[exc.errno]}"


def _internal_error() -> int:
    """Print the exception being handled with its traceback and a request to report it."""
    traceback.print_exc()
    print(f"snnmap: internal error (a bug in snnmap {__version__}, not in your input); please report it with the "
          "traceback above and the command that caused it", file=sys.stderr)
    return INTERNAL_ERROR


def _interrupted() -> int:
    print("snnmap: interrupted", file=sys.stderr)
    return INTERRUPTED


@contextlib.contextmanager
def _counting_interrupts() -> Iterator[list[int]]:
    """A list that gets one entry per SIGINT or SIGTERM while the block runs; both raise
    KeyboardInterrupt (SIGTERM is an interrupt like Ctrl-C: exit 130, temporaries cleaned up).
    A signal the process inherited as ignored stays ignored."""
    received: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield received
        return

    def handler(signum, frame):
        received.append(signum)
        signal.default_int_handler(signum, frame)

    previous = {signum: signal.signal(signum, handler) for signum in (signal.SIGINT, signal.SIGTERM)
                if signal.getsignal(signum) is not signal.SIG_IGN}
    try:
        yield received
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


class _NamedStream:
    """A text stream whose failed writes say which stream failed (an OSError on a full or
    broken stdout names no file)."""

    def __init__(self, stream, name: str) -> None:
        self._stream, self._name = stream, name

    def write(self, text: str) -> int:
        return self._named(self._stream.write, text)

    def flush(self) -> None:
        self._named(self._stream.flush)

    def _named(self, call, *args):
        try:
            return call(*args)
        except OSError as exc:
            exc.snnmap_stream = self._name
            raise

    def __getattr__(self, name: str):
        return getattr(self._stream, name)


@contextlib.contextmanager
def _named_stdout() -> Iterator[None]:
    original = sys.stdout
    sys.stdout = _NamedStream(original, "standard output")
    try:
        yield
    finally:
        sys.stdout = original


def _asks_for_version(argv: list[str]) -> bool:
    """Whether ``--version`` comes among the options before the command name."""
    for token in argv:
        if not token.startswith("-"):
            return False
        if token == "--version":
            return True
    return False


def _flushed(code: int) -> int:
    """``code`` once stdout is flushed, so that a closed pipe or a full device shows up here and not at exit."""
    sys.stdout.flush()
    return code


def _silence_stdout() -> None:
    """Point stdout at /dev/null so that the interpreter's final flush cannot fail again."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        return
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
    except OSError:
        return
    os.dup2(devnull, fd)
    os.close(devnull)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    kind = "note" if issubclass(category, Note) else "warning"
    print(f"snnmap: {kind}: {message}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
