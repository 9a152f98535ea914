"""Faults during a run: numerical failures as divergences, and Ctrl-C (SIGINT).

* :func:`numerical_signal` names a numerical failure (a singular KKT matrix, a LinAlgError, the
  partition's motion coordinates becoming singular) as the ``signal`` of a
  :class:`~mobman_pin.exceptions.SimulationDivergedError`, with the same words on both engines
  (the compiled engine raises the same Python exceptions: its ``SingularKKTError`` arrives as
  ``numpy.linalg.LinAlgError``, its ``SingularPartitionError`` as mobman_pin's).
* :func:`install_sigint` makes SIGINT raise :class:`KeyboardInterrupt` and remember it, and
  :func:`check_interrupt` raises it again where a dependency's import swallowed it (a bare
  ``except:``): the command line checks after its start-up phases. The python engine stops at
  the next Python instruction; the compiled engine runs its loop in C++ without the GIL in
  chunks of :data:`mobman_pin.sim.compiled.CHUNK` steps (tens of milliseconds), and the
  interrupt is raised when a chunk returns. Either engine then hands back the data up to the
  interrupt with ``info["interrupted"] = True``.
"""

from __future__ import annotations

import signal
import threading
from types import FrameType

from mobman_pin.exceptions import ContactProblemError, SingularPartitionError

__all__ = ["NUMERICAL_FAULTS", "check_interrupt", "install_sigint", "interrupt_pending",
           "numerical_faults", "numerical_signal", "restore_sigint"]

_pending = False


def numerical_faults() -> tuple[type[BaseException], ...]:
    """The exception classes a run turns into a divergence.

    They are numpy's LinAlgError, the singular partition, the ill-posed contact with friction,
    and floating-point errors (including a division by zero).
    """
    import numpy as np

    return (np.linalg.LinAlgError, SingularPartitionError, ContactProblemError,
            FloatingPointError, ZeroDivisionError)


NUMERICAL_FAULTS = ("LinAlgError, SingularPartitionError, ContactProblemError, "
                    "FloatingPointError, ZeroDivisionError")
"""The names of :func:`numerical_faults`, for documentation."""


def numerical_signal(e: BaseException) -> str:
    """The divergence's ``signal`` for a numerical failure: what failed, in words.

    A singular partition names the block and its coordinates and condition number ("the motion
    coordinates became singular: contact partition ['arm_joint2'] (condition 1.2e+06) ..."); a
    LinAlgError is a "singular KKT system" with LAPACK's or the compiled solver's words.
    """
    if isinstance(e, SingularPartitionError):
        key = "coordinates.independent" if "wheel" in e.what else "coordinates.dependent"
        return (f"the partition became singular: {e.what} with dependent coordinates "
                f"{e.coordinates} (condition number {e.condition:.3g}); the motion coordinates "
                f"cannot be held there: choose another {key} or keep the motion away from "
                f"that configuration")
    if isinstance(e, ContactProblemError):
        return str(e)
    import numpy as np

    if isinstance(e, np.linalg.LinAlgError):
        return f"singular KKT system ({e})"
    return f"numerical failure ({type(e).__name__}: {e})"


def _handler(signum: int, frame: FrameType | None) -> None:
    global _pending
    _pending = True
    raise KeyboardInterrupt


def install_sigint() -> bool:
    """Makes SIGINT raise KeyboardInterrupt and be remembered (:func:`check_interrupt`).

    Only in the main thread (signal handlers can only be set there), and not where SIGINT is
    ignored (a background job of a non-interactive shell inherits SIGINT ignored, and Python
    keeps it so); returns whether it was installed.
    """
    global _pending
    if threading.current_thread() is not threading.main_thread():
        return False
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:  # e.g. a background job of a shell
        return False
    _pending = False
    signal.signal(signal.SIGINT, _handler)
    return True


def restore_sigint(handler: object) -> None:
    """Puts back a SIGINT handler saved before :func:`install_sigint` (main thread only)."""
    if threading.current_thread() is threading.main_thread() and handler is not None:
        signal.signal(signal.SIGINT, handler)  # type: ignore[arg-type]


def interrupt_pending() -> bool:
    """Whether a SIGINT arrived since :func:`install_sigint`."""
    return _pending


def check_interrupt() -> None:
    """Raises KeyboardInterrupt if a SIGINT arrived and was swallowed since :func:`install_sigint`."""
    if _pending:
        raise KeyboardInterrupt
