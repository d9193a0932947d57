"""The ``snnmap`` command line. User errors print one line and exit 2; no tracebacks.

Only the standard library is imported at module level: the subcommands (and torch behind
them) are imported inside :func:`main`, so that Ctrl-C during those imports is handled
like Ctrl-C anywhere else and ``snnmap --version`` answers without importing torch.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading
import warnings
from collections.abc import Iterator, Sequence

from snnmap import __version__
from snnmap.errors import SnnmapError

INTERRUPTED = 130  # 128 + SIGINT, as a shell reports a process killed by Ctrl-C
BROKEN_PIPE = 141  # 128 + SIGPIPE, as a shell reports `seq 1000000 | head`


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


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; return its exit status (0, 1 for a verify mismatch, 2 for a user error,
    130 when interrupted by SIGINT or SIGTERM, 141 when the reader of stdout went away)."""
    with _counting_interrupts() as interrupts:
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
        except Exception:
            # Ctrl-C inside a third-party import can surface as another error (numpy's
            # lazy attributes turn it into a RecursionError); it is still an interrupt.
            if interrupts:
                return _interrupted()
            raise


def _run(argv: list[str]) -> int:
    if _asks_for_version(argv):
        print(f"snnmap {__version__}")
        return _flushed(0)
    args = build_parser().parse_args(argv)
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        warnings.showwarning = _show_warning
        return _flushed(args.run(args))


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


def _asks_for_version(argv: list[str]) -> bool:
    """Whether ``--version`` comes among the options before the command name."""
    for token in argv:
        if not token.startswith("-"):
            return False
        if token == "--version":
            return True
    return False


def _flushed(code: int) -> int:
    """``code`` once stdout is flushed, so that a closed pipe shows up here and not at exit."""
    sys.stdout.flush()
    return code


def _silence_stdout() -> None:
    """Point stdout at /dev/null so that the interpreter's final flush cannot fail again."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, fd)
    os.close(devnull)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"snnmap: warning: {message}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
