"""The error policy of every ``cowlift`` command (:func:`run_handler`; the package docstring
of :mod:`cowlift_drake.cli` describes it). A module of its own, importing no sub-command, so
that the package (which builds the parser from every sub-command) and a sub-command that runs
a handler under the policy (``analyze``) both import it without importing each other."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from cowlift_drake.errors import CowliftError

Handler = Callable[[argparse.Namespace], int]

#: Exit status of a refused input (a :class:`CowliftError` or ``OSError``).
EXIT_USER_ERROR = 2
#: Exit status after Ctrl-C.
EXIT_INTERRUPTED = 130


def quiet_libraries() -> None:
    """Drake's INFO lines (Meshcat URL, context allocation) are noise for users; keep warnings."""
    logging.getLogger("drake").setLevel(logging.WARNING)


#: The package's loggers (``cowlift_drake`` and below): the only records shown without --debug.
PACKAGE_LOGGER = "cowlift_drake"


class _PackageRecordsToStderr(logging.Handler):
    """Python's last-resort output (WARNING and above, the message only, on the current
    ``sys.stderr``) for the package's own records; every other record is dropped."""

    def __init__(self):
        super().__init__(logging.WARNING)
        self.addFilter(lambda r: r.name == PACKAGE_LOGGER
                       or r.name.startswith(PACKAGE_LOGGER + "."))

    def emit(self, record: logging.LogRecord) -> None:
        try:
            sys.stderr.write(self.format(record) + "\n")
        except Exception:   # as logging's own handlers: never raise from a log call
            self.handleError(record)


@contextmanager
def library_output(debug: bool) -> Iterator[None]:
    """While a command runs without ``debug``: log records of libraries (loggers outside
    ``cowlift_drake`` that have no handler of their own) and warnings raised outside the package
    are not printed, so a command's stderr is its own lines (an error is one line). With
    ``debug`` nothing changes (Python's defaults print them)."""
    root = logging.getLogger()
    if debug or any(isinstance(h, _PackageRecordsToStderr) for h in root.handlers):
        yield                      # --debug, or already inside one (a nested handler run)
        return
    handler = _PackageRecordsToStderr()
    root.addHandler(handler)
    # Warnings go to logging ("py.warnings", not the package's: dropped) instead of stderr; the
    # warning filters themselves stay as they are (a filter of "ignore" for the whole command
    # changed what a simulated station in this process computed: found by its calibration test).
    capturing = logging.captureWarnings
    capturing(True)
    try:
        yield
    finally:
        capturing(False)
        root.removeHandler(handler)


def run_handler(command: str, handler: Handler, args: argparse.Namespace) -> int:
    """Run ``handler(args)``: a :class:`CowliftError` or ``OSError`` prints one line
    ``cowlift <command>: error: ...`` and returns 2 (re-raised with ``args.debug``); Ctrl-C
    prints ``cowlift <command>: interrupted`` and returns 130."""
    debug = bool(getattr(args, "debug", False))
    if not debug:
        quiet_libraries()
    try:
        with library_output(debug):
            return handler(args)
    except (CowliftError, OSError) as exc:
        if debug:
            raise
        print(f"cowlift {command}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print(f"cowlift {command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split("\n"))


__all__ = ["EXIT_INTERRUPTED", "EXIT_USER_ERROR", "PACKAGE_LOGGER", "Handler", "library_output",
           "quiet_libraries", "run_handler"]
