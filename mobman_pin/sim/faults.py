"""Faults during a run: numerical failures as divergences, controller faults, and Ctrl-C.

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
* :func:`controller_fault` turns an exception that a controller's own code raised during a run
  (its ``update`` or ``reset``, its current loop's ``voltage`` or ``implicit_step``) into a
  :class:`~mobman_pin.exceptions.ControllerFaultError` that names the controller and keeps only
  the user's frames of the traceback; an exception raised by the package's or a library's
  code alone keeps its former handling (a divergence, or raised).
* :func:`user_frames` tells the user's own frames of a traceback from the package's, the
  standard library's and the installed packages' (the controller's own package counts as the
  user's): the filter of the faults above and of the controller loader's messages
  (:mod:`mobman_pin.scenarios.controller_loader`).
* :class:`UpdateTimer` enforces ``[controller] update_limit_s``: it measures the wall time of
  each update and, in the main thread where the platform has ``signal.setitimer``, interrupts
  an update that does not return with SIGALRM (:class:`UpdateTimeLimit`).
"""

from __future__ import annotations

import functools
import os
import signal
import sys
import threading
import time
from collections.abc import Iterable
from pathlib import Path
from types import FrameType, TracebackType

from mobman_pin.exceptions import (
    ContactProblemError,
    ControllerError,
    ControllerFaultError,
    CurrentLoopError,
    SimulationDivergedError,
    SingularPartitionError,
)

__all__ = ["NUMERICAL_FAULTS", "USER_CODE_GRACE_S", "UpdateTimeLimit", "UpdateTimer",
           "acknowledge_interrupt", "check_interrupt", "controller_fault", "controller_label",
           "exception_text", "install_sigint", "interrupt_pending", "measurement_signal",
           "numerical_faults", "numerical_signal", "reset_controller", "restore_sigint",
           "timed_call", "timed_update", "user_frames", "user_threads"]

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


#: a measured quantity -> (the sensor model that gives it, its scenario table)
_SENSORS = {"q": ("position sensors (encoders, base pose)", "[sensors.encoders], [sensors.pose]"),
            "v": ("velocity sensor", "[sensors.velocity]"),
            "I": ("current sensor", "[sensors.current]"),
            "lambda_h": ("force sensor", "[sensors.force]")}


def measurement_signal(field: str, value: float) -> str:
    """The divergence's ``signal`` for a sensor model that gave a non-finite measurement.

    The plant's state was finite: the sensor's doing (its noise, bias, saturation...), not the
    controller's, which is not called with it. Both engines stop the run there with the data up
    to then, as for a divergence.

    Args:
        field: The Measurement field (``"q"``, ``"v"``, ``"I"``, ``"lambda_h"``).
        value: The first non-finite value.
    """
    sensor, table = _SENSORS.get(field, ("sensor", "[sensors]"))
    return (f"the {sensor} gave a non-finite measurement {field} = {value:g} from a finite "
            f"plant state (the sensor model's doing, not the controller's: see {table})")


#: how long the controller's code may hold on to a Ctrl-C (caught, and still running) before
#: the command exits at once without saving [s] (:func:`acknowledge_interrupt`)
USER_CODE_GRACE_S = 1.0

_acknowledged = False
_user_code_depth = 0  # > 0 while a controller's code runs (timed_call)
_watchdog: threading.Thread | None = None


def _watch() -> None:
    """The watchdog of a Ctrl-C that arrived inside the controller's code.

    The package stops the run (and saves its data) as soon as the KeyboardInterrupt reaches
    it; code of the user's that catches it and keeps running (``except BaseException`` around
    a blocking read) would hold the run forever, so after :data:`USER_CODE_GRACE_S` the
    process exits (status 130) without saving.
    """
    time.sleep(USER_CODE_GRACE_S)
    if _pending and not _acknowledged and _user_code_depth > 0:
        msg = ("interrupted (Ctrl-C): the controller's code caught the interrupt "
               "(KeyboardInterrupt) and kept running; exiting at once, the run is not saved "
               "(catch Exception, not BaseException, in your controller)\n")
        try:
            sys.stderr.flush()
        except Exception:  # noqa: BLE001 - exiting anyway
            pass
        os.write(2, msg.encode())
        os._exit(130)


def _handler(signum: int, frame: FrameType | None) -> None:
    global _pending, _watchdog
    _pending = True
    if _user_code_depth > 0 and not _acknowledged and _watchdog is None:
        _watchdog = threading.Thread(target=_watch, name="mobman-interrupt-watchdog",
                                     daemon=True)
        _watchdog.start()
    raise KeyboardInterrupt


def acknowledge_interrupt() -> None:
    """Says that the package has caught the Ctrl-C and is stopping (the run's data is saved).

    The engines call it where they catch the KeyboardInterrupt; the watchdog of an interrupt
    that arrived inside the controller's code (:data:`USER_CODE_GRACE_S`) then stands down.
    """
    global _acknowledged
    _acknowledged = True


def install_sigint() -> bool:
    """Makes SIGINT raise KeyboardInterrupt and be remembered (:func:`check_interrupt`).

    The KeyboardInterrupt is raised wherever the main thread is, inside the controller's code
    too (a blocked read or a sleep is interrupted; a C call raises it when it returns); a
    Ctrl-C that arrives inside the controller's code and is not acknowledged by the package
    within :data:`USER_CODE_GRACE_S` (the code caught it) ends the process (:func:`_watch`).

    Only in the main thread (signal handlers can only be set there), and not where SIGINT is
    ignored (a background job of a non-interactive shell inherits SIGINT ignored, and Python
    keeps it so); returns whether it was installed.
    """
    global _pending, _acknowledged, _watchdog
    if threading.current_thread() is not threading.main_thread():
        return False
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:  # e.g. a background job of a shell
        return False
    _pending = _acknowledged = False
    _watchdog = None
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


# ------------------------------------------------------------------ controller faults

#: the characters of an exception's message a fault keeps
MAX_MESSAGE = 300
#: faults of the model or of a current loop keep their handling as divergences, even when a
#: user's controller called the code that raised them
_DIVERGENCES = (SimulationDivergedError, SingularPartitionError, ContactProblemError,
                CurrentLoopError)


class UpdateTimeLimit(BaseException):
    """A call of the controller's code that passed ``[controller] update_limit_s``.

    Raised by :class:`UpdateTimer`'s SIGALRM handler inside a stuck call, or after a call
    that returned too late. A BaseException, so that a controller's ``except Exception`` does
    not swallow it.

    Attributes:
        where: The call (``"update"``, ``"reset"``, ``"voltage"``, ``"current loop"``).
    """

    def __init__(self, message: str, where: str = "update"):
        super().__init__(message)
        self.where = where


#: how a timed call is named in the time limit's message
_CALLS = {"update": "the update", "reset": "its reset", "voltage": "its current loop's voltage(I)",
          "current loop": "its current loop (voltage, implicit_step)"}


def controller_label(controller: object) -> str:
    """The name a controller is reported by.

    That is its name in the scenario when it was built by name
    (``"my_controller.py:MyController"``), else its ``name``, else its class name.
    """
    src = getattr(controller, "mobman_source", None)
    spec = getattr(src, "spec", None)
    if isinstance(spec, str) and spec:
        return spec
    name = getattr(controller, "name", None)
    if isinstance(name, str) and name and name != "controller":
        return name
    return type(controller).__qualname__


def _safe_text(obj: object, how=str) -> str | None:
    """``how(obj)`` (str or repr), or None when that raises or gives no string."""
    try:
        out = how(obj)
    except BaseException:  # noqa: BLE001 - a user's __str__ may raise anything
        return None
    return out if isinstance(out, str) else None


def exception_text(e: BaseException) -> str:
    """An exception's message, whatever its ``__str__`` does.

    It is ``str(e)``; when that raises (or returns something that is not a string), the
    message says so instead of raising: ``"<str() of the ValueError raised RuntimeError>"``,
    and a ``SystemExit`` reads ``"sys.exit(3) was called"``.
    """
    if isinstance(e, SystemExit):
        code = e.code
        shown = "" if code is None else (_safe_text(code, repr) or f"<a {type(code).__name__}>")
        return f"sys.exit({shown}) was called"
    text = _safe_text(e)
    if text is None:
        try:
            str(e)
        except BaseException as inner:  # noqa: BLE001
            return f"<str() of the {type(e).__name__} raised {type(inner).__name__}>"
        return f"<str() of the {type(e).__name__} did not give a string>"
    return text


def _message(e: BaseException) -> str:
    """The first line of :func:`exception_text`, shortened to :data:`MAX_MESSAGE`."""
    text = exception_text(e).strip()
    first = text.splitlines()[0] if text else ""
    if len(first) > MAX_MESSAGE:
        first = first[:MAX_MESSAGE - 3] + "..."
    elif len(text.splitlines()) > 1:
        first += " ..."
    return first


# ------------------------------------------------------------------ whose code is whose

#: the innermost user frames kept in a message (it stays one short paragraph)
MAX_FRAMES = 6


@functools.lru_cache(maxsize=1)
def _package_roots() -> tuple[Path, ...]:
    """The folders of mobman_pin's own code.

    The controllers folder is resolved: in the source tree it is a symlink to the top-level
    controllers/.
    """
    import mobman_pin

    pkg = Path(mobman_pin.__file__).resolve().parent
    return tuple(dict.fromkeys((pkg, (pkg / "controllers").resolve())))


@functools.lru_cache(maxsize=1)
def _library_roots() -> tuple[Path, ...]:
    """The folders of the standard library and the installed packages (site-packages)."""
    import site
    import sysconfig

    paths = sysconfig.get_paths()
    found = [paths.get(k) for k in ("stdlib", "platstdlib", "purelib", "platlib")]
    try:
        found += list(site.getsitepackages()) + [site.getusersitepackages()]
    except AttributeError:  # pragma: no cover - a virtualenv's old site module
        pass
    out: list[Path] = []
    for f in found:
        if f:
            try:
                out.append(Path(f).resolve())
            except OSError:  # pragma: no cover
                pass
    return tuple(dict.fromkeys(out))


@functools.lru_cache(maxsize=512)
def _resolved(filename: str) -> Path | None:
    if filename.startswith("<"):  # <frozen importlib._bootstrap>, <string>, <stdin>
        return None
    try:
        return Path(filename).resolve()
    except (OSError, ValueError):  # pragma: no cover
        return None


def _under(path: Path, roots: Iterable[Path]) -> bool:
    return any(path == r or path.is_relative_to(r) for r in roots)


def _is_user_file(filename: str, own: tuple[Path, ...]) -> bool:
    """Whether a frame's file is the user's.

    It is not when the file is mobman_pin's, the standard library's or an installed package's
    (except the controller's own package, ``own``), or frozen.
    """
    if filename.startswith("<frozen"):
        return False
    p = _resolved(filename)
    if p is None:  # <string>, <stdin>, a notebook's cell: code the user typed
        return True
    if own and _under(p, own):
        return True
    return not (_under(p, _package_roots()) or _under(p, _library_roots()))


def _own_roots(controller: object) -> tuple[Path, ...]:
    """The source of the controller's classes (and its laws'), when a package of its own."""
    out: list[Path] = []
    for obj in (controller, *(getattr(controller, "laws", None) or ())):
        top = type(obj).__module__.partition(".")[0]
        if top in ("mobman_pin", "builtins"):
            continue
        file = getattr(sys.modules.get(top), "__file__", None)
        if file:
            p = Path(file).resolve()
            out.append(p.parent if p.name == "__init__.py" else p)
    return tuple(out)


def user_frames(tb: TracebackType | None, controller: object = None) -> list[str]:
    """The user's own frames of a traceback, innermost last, as ``"file.py:LINE in NAME"``.

    A frame is the user's when its file is neither in the mobman_pin package (with its
    controllers folder) nor in the standard library or site-packages, except that the package
    a controller's class comes from is the user's even when installed. Each distinct frame is
    kept once, at its innermost place (a recursion's frame is one line, ``"ctrl.py:12 in f
    (repeated: a recursion)"``), and at most :data:`MAX_FRAMES` are kept (the innermost).

    Args:
        tb: The traceback.
        controller: The controller whose code ran (its own package counts as the user's).

    Returns:
        The frames, formatted.
    """
    import traceback

    own = _own_roots(controller) if controller is not None else ()
    frames = [f"{os.path.basename(fs.filename)}:{fs.lineno} in {fs.name}"
              for fs in traceback.extract_tb(tb) if _is_user_file(fs.filename, own)]
    # each distinct frame once, where it was innermost (a recursion is one line, with its count)
    count: dict[str, int] = {}
    for f in frames:
        count[f] = count.get(f, 0) + 1
    out: list[str] = []
    for f in reversed(frames):
        if f in out:
            continue
        out.append(f)
        if len(out) == MAX_FRAMES:
            break
    return [f if count[f] == 1 else f"{f} (repeated: a recursion)" for f in reversed(out)]


def controller_fault(e: BaseException, controller: object, where: str | None,
                     t: float) -> ControllerFaultError | None:
    """The controller fault of an exception raised while the loop ran a controller's code.

    An exception raised with user frames on its traceback (any type, ``SystemExit`` included)
    is a fault, as is the time limit (:class:`UpdateTimeLimit`, whose frames say where the
    update was). Exceptions raised by the package's or libraries' code alone (a built-in
    controller), the model's faults (a singular partition, an ill-posed contact, a current
    loop's :class:`~mobman_pin.exceptions.CurrentLoopError`, a divergence) and Ctrl-C are not:
    None, and the caller keeps their former handling. A
    :class:`~mobman_pin.exceptions.ControllerError` that :func:`check_command` raised from a
    current loop's failing ``voltage`` is the fault of that cause.

    Args:
        e: The exception.
        controller: The controller whose code ran.
        where: The call (``"update"``, ``"reset"``), or None for the outermost user frame's
            function (a current loop's ``voltage`` or ``implicit_step``).
        t: The simulated time [s].

    Returns:
        The fault, or None.
    """
    if isinstance(e, KeyboardInterrupt):
        return None
    if isinstance(e, UpdateTimeLimit):
        frames = user_frames(e.__traceback__, controller)
        where = e.where  # the timed call; in a current loop, the function it was in
        if where == "current loop" and frames:
            where = frames[0].split(" (", 1)[0].rpartition(" in ")[2]
        return ControllerFaultError(controller_label(controller), t, where, "TimeoutError",
                                    str(e), frames, exception=e)
    if (isinstance(e, ControllerError) and isinstance(e.__cause__, BaseException)
            and not user_frames(e.__traceback__, controller)):
        e, where = e.__cause__, None  # check_command: the loop's voltage(I) raised
    if isinstance(e, _DIVERGENCES):
        return None
    frames = user_frames(e.__traceback__, controller)
    if not frames:
        return None
    if where is None:
        where = frames[0].split(" (", 1)[0].rpartition(" in ")[2]
    return ControllerFaultError(controller_label(controller), t, where, type(e).__name__,
                                _message(e), frames, exception=e)


class UpdateTimer:
    """The per-update time limit of a run (``[controller] update_limit_s``).

    Used as a context manager around the run: :meth:`start` before each update, :meth:`stop`
    after it (in a ``finally``), then :meth:`check` once it returned. The wall time of every
    update is measured, and one that took longer than the limit raises
    :class:`UpdateTimeLimit` in :meth:`check`. In the main thread,
    where the platform has ``signal.setitimer`` and SIGALRM's handler was set from Python, an
    update that does not return is interrupted: SIGALRM fires at the limit (and every limit
    after, should the controller swallow the exception) and its handler raises
    :class:`UpdateTimeLimit` inside the update. The previous SIGALRM handler and timer are put
    back on exit.

    Args:
        limit: The limit [s], or None for none (the timer does nothing).
    """

    def __init__(self, limit: float | None):
        self.limit = None if limit is None else float(limit)
        self._alarm = False
        self._active = False
        self._t0 = 0.0
        self._took = 0.0
        self._old_handler: object = None
        self._old_timer = (0.0, 0.0)
        self._entered = 0.0
        self._what = "update"

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        if self._active:
            raise UpdateTimeLimit(f"{_CALLS.get(self._what, self._what)} did not return within "
                                  f"[controller] update_limit_s = {self.limit:g} s "
                                  "(interrupted)", self._what)

    def __enter__(self) -> UpdateTimer:
        if (self.limit is not None and hasattr(signal, "setitimer")
                and hasattr(signal, "SIGALRM")
                and threading.current_thread() is threading.main_thread()):
            old = signal.getsignal(signal.SIGALRM)
            if old is not None:  # None: a handler set from C, which could not be put back
                self._old_handler = old
                self._old_timer = signal.getitimer(signal.ITIMER_REAL)
                signal.setitimer(signal.ITIMER_REAL, 0.0)
                signal.signal(signal.SIGALRM, self._handler)
                self._alarm = True
        self._entered = time.monotonic()
        return self

    def __exit__(self, *exc: object) -> None:
        self._active = False
        if self._alarm:
            self._alarm = False
            signal.setitimer(signal.ITIMER_REAL, 0.0)
            signal.signal(signal.SIGALRM, self._old_handler)  # type: ignore[arg-type]
            delay, interval = self._old_timer
            if delay > 0.0:  # a timer of the caller's: what was left of it
                left = max(delay - (time.monotonic() - self._entered), 1e-6)
                signal.setitimer(signal.ITIMER_REAL, left, interval)

    def start(self, what: str = "update") -> None:
        """Before a call of the controller's code: the clock starts (and the alarm is set).

        Args:
            what: The call (``"update"``, ``"reset"``, ``"voltage"``, ``"current loop"``).
        """
        self._what = what
        if self.limit is None:
            return
        self._t0 = time.perf_counter()
        if self._alarm:
            self._active = True
            signal.setitimer(signal.ITIMER_REAL, self.limit, max(self.limit, 0.05))

    def stop(self) -> None:
        """After an update (in a ``finally``): the alarm is cleared and the time taken kept."""
        if self.limit is None:
            return
        if self._alarm:
            self._active = False
            signal.setitimer(signal.ITIMER_REAL, 0.0)
        self._took = time.perf_counter() - self._t0

    def check(self) -> None:
        """After an update that returned.

        Raises:
            UpdateTimeLimit: it took longer than the limit.
        """
        if self.limit is not None and self._took > self.limit:
            what = _CALLS.get(self._what, self._what).removeprefix("the ").removeprefix("its ")
            raise UpdateTimeLimit(f"one call of {what} took {self._took:.3g} s, more than "
                                  f"[controller] update_limit_s = {self.limit:g} s", self._what)


def reset_controller(controller, nominal, t0: float = 0.0,
                     timer: UpdateTimer | None = None) -> ControllerFaultError | None:
    """``controller.reset(nominal, t0)``, a fault of the controller's own code returned.

    Args:
        controller: The controller.
        nominal: Its nominal model.
        t0: The start time [s].
        timer: The run's time limit (``[controller] update_limit_s``), which covers the reset
            too, or None.

    Returns:
        None, or the :class:`~mobman_pin.exceptions.ControllerFaultError` of an exception its
        ``reset`` raised or of the time limit (the run then ends at t0 with no data); an
        exception of the package's or a library's code alone is raised as it is
        (:func:`controller_fault`).
    """
    timer = timer if timer is not None else UpdateTimer(None)
    try:
        with timer:
            timed_call(timer, "reset", controller.reset, nominal, t0)
    except KeyboardInterrupt:
        raise
    except BaseException as e:  # the user's reset: a controller fault at t0, no data
        fault = controller_fault(e, controller, "reset", t0)
        if fault is None:
            raise
        return fault
    return None


def timed_call(timer: UpdateTimer, what: str, fn, *args):
    """``fn(*args)``, a call into the controller's code, under ``timer``.

    Every piece of the controller's code the loops call goes through here: its ``update``,
    ``reset``, its current loop's ``voltage`` and (a loop of its own) ``implicit_step``. The
    call is timed against ``[controller] update_limit_s`` (:class:`UpdateTimer`) and marked as
    the user's (a Ctrl-C inside it that the code catches ends the process after
    :data:`USER_CODE_GRACE_S`).

    Args:
        timer: The run's timer.
        what: The call, for the messages (``"update"``, ``"reset"``, ``"voltage"``,
            ``"current loop"``).
        fn: The callable.
        *args: Its arguments.

    Raises:
        UpdateTimeLimit: the call passed the limit (from :meth:`UpdateTimer.check`); any
            exception the call raised, as it is (the caller turns it into a fault).
    """
    global _user_code_depth
    if timer.limit is None:  # no limit: only marked as the user's (every update: keep it cheap)
        _user_code_depth += 1
        try:
            return fn(*args)
        finally:
            _user_code_depth -= 1
    timer.start(what)
    _user_code_depth += 1
    try:
        out = fn(*args)
    finally:
        _user_code_depth -= 1
        timer.stop()
    timer.check()
    return out


def timed_update(controller, meas, ref, timer: UpdateTimer):
    """``controller.update(meas, ref)`` under ``timer`` (:func:`timed_call`).

    Raises:
        UpdateTimeLimit: the update passed the limit (from :meth:`UpdateTimer.check`); any
            exception the update raised, as it is (the caller turns it into a fault).
    """
    return timed_call(timer, "update", controller.update, meas, ref)


def user_threads() -> list[threading.Thread]:
    """The threads still running that would keep the process alive at exit.

    Those are the non-daemon threads other than the main one: threads a controller started
    and left (the package starts none); the command line exits without waiting for them and
    says so.
    """
    main = threading.main_thread()
    return [t for t in threading.enumerate()
            if t is not main and t.is_alive() and not t.daemon]
