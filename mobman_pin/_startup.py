"""Start-up of the command line: a Ctrl-C while the package imports is one line, exit 130.

Only the standard library: it runs before anything else of the package.
"""

from __future__ import annotations

import os
import sys

TYPE_CHECKING = False  # typing itself is not imported: a Ctrl-C could land in it (~5 ms here)
if TYPE_CHECKING:
    from types import TracebackType
    from typing import Any

__all__ = ["quiet_interrupts"]


def quiet_interrupts() -> None:
    """Makes an uncaught KeyboardInterrupt print ``interrupted (Ctrl-C)`` and exit with 130.

    For the command line's start-up, before :func:`mobman_pin.cli.main` catches interrupts
    itself; every other uncaught exception goes to the previous hook.
    """
    previous = sys.excepthook

    def hook(kind: type[BaseException], value: BaseException,
             tb: TracebackType | None) -> None:
        if issubclass(kind, KeyboardInterrupt) or _caused_by_interrupt(value):
            try:
                sys.stderr.write("interrupted (Ctrl-C)\n")
                sys.stderr.flush()
            finally:
                os._exit(130)
        previous(kind, value, tb)

    sys.excepthook = hook
    previous_unraisable = sys.unraisablehook

    def unraisable(u: Any) -> None:
        # a Ctrl-C that lands in a callback Python cannot raise from (an import lock's weakref
        # callback, a finalizer) is "ignored" and printed as a traceback: not for a Ctrl-C
        if u.exc_type is not None and issubclass(u.exc_type, KeyboardInterrupt):
            import signal

            handler = signal.getsignal(signal.SIGINT)
            if getattr(handler, "__module__", "") == "mobman_pin.faults":
                return  # the command's handler remembered it (faults.check_interrupt acts)
            try:
                sys.stderr.write("interrupted (Ctrl-C)\n")
                sys.stderr.flush()
            finally:
                os._exit(130)
        previous_unraisable(u)

    sys.unraisablehook = unraisable


def _caused_by_interrupt(value: BaseException | None) -> bool:
    """Whether a KeyboardInterrupt is in the exception's chain (Python 3.11 wraps one raised
    while a class is created, in ``__set_name__``, in a RuntimeError)."""
    seen = 0
    while value is not None and seen < 20:
        if isinstance(value, KeyboardInterrupt):
            return True
        value = value.__cause__ or value.__context__
        seen += 1
    return False
