"""The error policy of every ``cowlift`` command (:func:`run_handler`; the package docstring
of :mod:`cowlift_drake.cli` describes it). A module of its own, importing no sub-command, so
that the package (which builds the parser from every sub-command) and a sub-command that runs
a handler under the policy (``analyze``) both import it without importing each other."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable

from cowlift_drake.errors import CowliftError

Handler = Callable[[argparse.Namespace], int]

#: Exit status of a refused input (a :class:`CowliftError` or ``OSError``).
EXIT_USER_ERROR = 2
#: Exit status after Ctrl-C.
EXIT_INTERRUPTED = 130


def quiet_libraries() -> None:
    """Drake's INFO lines (Meshcat URL, context allocation) are noise for users; keep warnings."""
    logging.getLogger("drake").setLevel(logging.WARNING)


def run_handler(command: str, handler: Handler, args: argparse.Namespace) -> int:
    """Run ``handler(args)``: a :class:`CowliftError` or ``OSError`` prints one line
    ``cowlift <command>: error: ...`` and returns 2 (re-raised with ``args.debug``); Ctrl-C
    prints ``cowlift <command>: interrupted`` and returns 130."""
    debug = bool(getattr(args, "debug", False))
    if not debug:
        quiet_libraries()
    try:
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


__all__ = ["EXIT_INTERRUPTED", "EXIT_USER_ERROR", "Handler", "quiet_libraries", "run_handler"]
