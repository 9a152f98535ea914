"""Start-up of the command line: a Ctrl-C while the package imports is one line, exit 130.

Only the standard library: it runs before anything else of the package.
"""

from __future__ import annotations

import os
import sys
from types import TracebackType

__all__ = ["quiet_interrupts"]


def quiet_interrupts() -> None:
    """Makes an uncaught KeyboardInterrupt print ``interrupted (Ctrl-C)`` and exit with 130.

    For the command line's start-up, before :func:`mobman_pin.cli.main` catches interrupts
    itself; every other uncaught exception goes to the previous hook.
    """
    previous = sys.excepthook

    def hook(kind: type[BaseException], value: BaseException,
             tb: TracebackType | None) -> None:
        if issubclass(kind, KeyboardInterrupt):
            try:
                sys.stderr.write("interrupted (Ctrl-C)\n")
                sys.stderr.flush()
            finally:
                os._exit(130)
        previous(kind, value, tb)

    sys.excepthook = hook
