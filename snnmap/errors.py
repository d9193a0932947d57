"""The two kinds of error snnmap raises on purpose.

:class:`SnnmapError` is the user's: bad input, named with its fix on one line (the CLI
prints it and exits 2). :class:`InternalError` is snnmap's own: a pass or a check found
a value no correct input can produce, so it is a bug to report (the CLI prints the
traceback and exits 70, as ``sysexits.h`` numbers an internal software error).
"""


class SnnmapError(Exception):
    """An error caused by the user's input; the CLI prints it on one line and exits 2."""


class InternalError(Exception):
    """A bug in snnmap, not bad input; the CLI prints its traceback and asks for a report (exit 70)."""


class Note(UserWarning):
    """Not a problem: a default snnmap chose for the user (generated inputs, say), said once
    so that the choice is never silent; the CLI prints it as ``snnmap: note: ...``."""
