"""Exceptions raised by mobman-pin.

Every error the package raises on purpose derives from :class:`MobmanError`, so a caller can
catch them all at once. Each exception carries the data that explains it and a message that says
how to fix the problem.
"""

from __future__ import annotations

import contextlib
import difflib
import warnings
from collections.abc import Iterable, Iterator, Mapping, Sequence


class MobmanError(Exception):
    """Base class of every error raised by mobman-pin."""


def near_names(name: str, candidates: Iterable[str], n: int = 5) -> list[str]:
    """The candidates closest to a misspelt name (for "did you mean ...?" in messages).

    Args:
        name: The name that was not found.
        candidates: The valid names.
        n: Most names returned.

    Returns:
        Up to ``n`` close names (difflib), else names that contain it or that it contains.
    """
    cands = list(candidates)
    near = difflib.get_close_matches(name, cands, n=n, cutoff=0.4)
    if not near:
        near = [c for c in cands if name.lower() in c.lower()
                or (len(c) > 2 and c.lower() in name.lower())][:n]
    return near


class URDFError(MobmanError):
    """A URDF file or string that does not parse, or that lacks what a robot needs."""

    def __init__(self, source: str, reason: str):
        self.source = source
        self.reason = reason
        super().__init__(f"cannot use URDF {source!r}: {reason}")


class UnknownRobotError(MobmanError):
    """A robot spec that is neither a shipped name, a known arm, nor a URDF file."""

    def __init__(self, spec: str, valid: Sequence[str]):
        self.spec = spec
        self.valid = list(valid)
        self.near = near_names(spec, self.valid, n=3)
        hint = f"did you mean {', '.join(map(repr, self.near))}? " if self.near else ""
        super().__init__(
            f"unknown robot {spec!r}: {hint}it is not a URDF file path and not one of the known "
            f"names {', '.join(self.valid)}. Pass one of these names or the path of a .urdf file."
        )


class NameNotFoundError(MobmanError):
    """A frame, link or joint name that the model does not have (lists the near names)."""

    def __init__(self, kind: str, name: str, candidates: Iterable[str]):
        self.kind = kind
        self.name = name
        self.candidates = list(candidates)
        self.near = near_names(name, self.candidates)
        hint = (
            f"did you mean {', '.join(repr(c) for c in self.near)}?"
            if self.near
            else f"valid names: {', '.join(self.candidates[:30])}"
        )
        super().__init__(f"{kind} {name!r} does not exist in the model; {hint}")


class FrameNotFoundError(NameNotFoundError):
    """A frame name the model does not have."""

    def __init__(self, name: str, candidates: Iterable[str]):
        super().__init__("frame", name, candidates)


class JointNotFoundError(NameNotFoundError):
    """A joint name the model does not have."""

    def __init__(self, name: str, candidates: Iterable[str]):
        super().__init__("joint", name, candidates)


class PrefixNotFoundError(NameNotFoundError):
    """A ``locked_prefixes`` entry that starts no moving joint's name (lists the near prefixes)."""

    def __init__(self, prefix: str, candidates: Iterable[str]):
        super().__init__("prefix", prefix, candidates)
        self.near = near_names(prefix, self.candidates, n=3)
        hint = (f"did you mean {', '.join(repr(c) for c in self.near)}?" if self.near
                else "no joint name is near it")
        Exception.__init__(self, f"no moving joint's name starts with {prefix!r}, so it locks "
                                 f"nothing; {hint}")


class WheelConfigurationError(MobmanError):
    """The base does not have exactly two wheels on one axle."""


class SingularPartitionError(MobmanError):
    """A coordinate partition whose dependent block is singular (or nearly) at the state."""

    def __init__(self, what: str, coordinates: Sequence[str], condition: float, hint: str = ""):
        self.what = what
        self.coordinates = list(coordinates)
        self.condition = float(condition)
        msg = (
            f"{what}: the coordinates {self.coordinates} give a singular partition at "
            f"this state (condition number {self.condition:.3g})."
        )
        if hint:
            msg += " " + hint
        super().__init__(msg)


class ContactProblemError(MobmanError):
    """The contact with friction has no well-posed solution at the state.

    With ``1 - mu dlambda`` at or below 0.1 the normal force is (nearly) indeterminate
    (Painleve's paradox of Coulomb friction); a run stops there as a divergence.
    """

    def __init__(self, mu: float, den: float):
        self.mu = float(mu)
        self.den = float(den)
        super().__init__(f"contact friction mu = {self.mu:g} makes the contact problem "
                         f"ill-posed here (1 - mu dlambda = {self.den:.3g}, at most 0.1: "
                         f"Painleve's paradox); reduce [contact.friction] mu")


class UnreachableContactError(MobmanError):
    """The contact cannot be satisfied from the given independent coordinates."""


class ConstraintError(MobmanError):
    """A constraint that is ill-posed (rank deficient Jacobian, wrong shapes)."""


class _KeyedError(MobmanError):
    """An error on a key of a file (``key``, ``message``, ``source``: the file or None)."""

    def __init__(self, key: str, message: str, source: str | None = None):
        self.key, self.message, self.source = key, message, source
        super().__init__(f"{key}: {message}" + (f" in {source}" if source else ""))


class ScenarioError(_KeyedError):
    """A scenario file with an unknown key, a wrong type or an inconsistent value."""


class FeasibilityError(ScenarioError):
    """A task that does not fit its drives, found before the run (scenarios/feasibility.py).

    ``report`` is the check's :class:`~mobman_pin.scenarios.feasibility.FeasibilityReport`
    (each drive's needs, limits and headroom).
    """

    def __init__(self, key: str, message: str, source: str | None = None, *,
                 report: dict | None = None):
        super().__init__(key, message, source)
        self.report = report


class SimulationSetupError(MobmanError, ValueError):
    """Arguments of a run that cannot work; raised before the run.

    For example an unknown integrator or engine, a control period that is not a multiple of
    the step, or a non-positive substep count.
    """


class SimulationDivergedError(MobmanError):
    """A simulation that produced NaN/inf or a constraint residual past its bound."""

    def __init__(self, time: float, signal: str, value: float, bound: float | None = None,
                 saved_to: str | None = None):
        self.time = float(time)
        self.signal = signal
        self.value = float(value)
        self.bound = bound
        self.saved_to = saved_to
        self.info: dict = {}  # the run's information up to the divergence (engine, steps)
        b = f" (bound {bound:.3g})" if bound is not None else ""
        s = f"; the data up to then is saved in {saved_to}" if saved_to else ""
        # a quantity with its value ("q = nan", "constraint residual h = 0.002"); a failure
        # described in words (a singular KKT system, an ill-posed contact) has no value to show
        v = "" if self.value != self.value and " " in signal else f" = {self.value:.6g}"
        super().__init__(f"simulation diverged at t = {self.time:.6g} s: {signal}{v}{b}{s}")


class ActuationError(MobmanError):
    """The motors cannot realize the commanded generalized force."""


class GainError(MobmanError):
    """A controller gain with the wrong shape or that is not positive definite."""

    def __init__(self, name: str, message: str):
        self.name = name
        super().__init__(f"gain {name}: {message}")


class MotorParameterError(MobmanError):
    """DC-motor parameters with a wrong shape or a value out of range."""

    def __init__(self, name: str, message: str):
        self.name = name
        super().__init__(f"motor parameter {name}: {message}")


class ResultsError(MobmanError):
    """A run folder that cannot be written, or read back (missing or inconsistent files)."""

    def __init__(self, path: str, message: str):
        self.path = path
        super().__init__(f"{path}: {message}")


class ControllerError(MobmanError):
    """A controller that is misconfigured, cannot be found by name, or returned a bad output.

    A bad output is one the simulator cannot use: a wrong length, non-finite voltages, not a
    current loop.
    """


class ControllerFaultError(ControllerError):
    """A controller's own code failed during a run (a controller fault).

    Its ``update`` or ``reset``, or its current loop's ``voltage`` or ``implicit_step``, raised
    (any exception, ``SystemExit`` too), or one ``update`` took longer than ``[controller]
    update_limit_s``. The run stops there; its data up to then is saved (``saved_to``), like a
    divergence's.

    Attributes:
        controller: The controller, as named (``"my_controller.py:MyController"``).
        time: The simulated time of the failing call [s].
        where: The call that failed (``"update"``, ``"reset"``, ``"voltage"``...).
        exc_type: The exception's class name (``"ValueError"``; ``"TimeoutError"`` for the
            time limit).
        exc_message: Its message (first line, shortened).
        frames: The user's own frames of its traceback, innermost last, each
            ``"file.py:LINE in FUNCTION"`` (the package's and libraries' frames left out).
        saved_to: The run folder holding the data up to the fault, or None.
        exception: The exception itself (not pickled), or None.
    """

    def __init__(self, controller: str, time: float, where: str, exc_type: str,
                 exc_message: str, frames: Sequence[str] = (), saved_to: str | None = None,
                 exception: BaseException | None = None):
        self.controller = controller
        self.time = float(time)
        self.where = where
        self.exc_type = exc_type
        self.exc_message = exc_message
        self.frames = tuple(frames)
        self.saved_to = saved_to
        self.exception = exception
        self.info: dict = {}  # the run's information up to the fault (engine, steps)
        what = f"{exc_type}: {exc_message}" if exc_message else exc_type
        lines = [f"controller {controller!r} failed at t = {self.time:.6g} s in {where}: {what}"]
        lines += [f"  {f}" for f in self.frames]
        if saved_to:
            lines.append(f"the run stopped there; the data up to then is saved in {saved_to} "
                         "(summary.json: controller_fault)")
        super().__init__("\n".join(lines))

    def __reduce__(self) -> tuple[type[ControllerFaultError], tuple[object, ...]]:
        return (type(self), (self.controller, self.time, self.where, self.exc_type,
                             self.exc_message, self.frames, self.saved_to))

    def saved(self, saved_to: str | None) -> ControllerFaultError:
        """The same fault with the run folder that holds its data (``saved_to``)."""
        e = type(self)(self.controller, self.time, self.where, self.exc_type, self.exc_message,
                       self.frames, saved_to, self.exception)
        e.info = self.info
        return e

    def to_dict(self) -> dict:
        """The fault as summary.json's ``controller_fault`` entry (JSON-able)."""
        return {"controller": self.controller, "t_s": self.time, "where": self.where,
                "exception": self.exc_type, "message": self.exc_message,
                "frames": list(self.frames)}


class CurrentLoopError(MobmanError):
    """The implicit step of a current loop failed (no convergence, non-finite input)."""


class MobmanWarning(MobmanError, UserWarning):
    """A warning of mobman-pin (a doubtful input or result); an error under ``strict``.

    It is raised as an error within :func:`strict` (``--strict`` on the command line).
    """


class RunInterruptedError(MobmanError):
    """A run stopped by Ctrl-C (SIGINT); its data up to then is saved (``saved_to``)."""

    def __init__(self, time: float, saved_to: str | None = None):
        self.time = float(time)
        self.saved_to = saved_to
        s = f"; the data up to then is saved in {saved_to} (marked interrupted)" if saved_to \
            else ""
        super().__init__(f"interrupted at t = {self.time:.6g} s{s}")


class StaleStateError(MobmanError):
    """A kinematic state was read after a later evaluation reused its Pinocchio data."""


class SimulationEndedError(MobmanError, RuntimeError):
    """A step asked of a stepped simulation that has ended (its duration, or a fault).

    The message says why and that ``reset()`` starts it again (:mod:`mobman_pin.sim.stepping`).
    """


class WholeBodyWarning(MobmanWarning):
    """A robot loaded without a lock list has motors on several kinematic chains."""


class StartPoseError(MobmanError):
    """No start pose meets the task; the message gives the closest residual."""


class DiscontinuousStartWarning(MobmanWarning):
    """A desired trajectory that does not start at rest with the robot: a step at t = 0.

    Its velocity at t = 0 differs from the coordinate's initial velocity (a ``sine`` starts
    with the velocity amplitude * omega), so the drives see a step; give the sine a ``ramp``
    [s], use a ``move``, or say ``ramp = 0`` to keep the step on purpose.
    """


class PlaceholderLimitWarning(MobmanWarning):
    """A URDF effort or velocity limit read as a placeholder (the rule: plant/sizing.py).

    The drive is sized from the fallback limits instead.
    """


class OscillationWarning(MobmanWarning):
    """A run whose motion keeps oscillating about its reference over the second half."""


class MotorSaturationWarning(MobmanWarning):
    """A motor of a run reached its supply voltage or passed its sized current or torque."""


class CompiledEngineWarning(MobmanWarning):
    """The compiled engine cannot be used in this process; the python engine runs instead."""


class IneffectiveKeyWarning(MobmanWarning):
    """A scenario key that is set but cannot take effect in the run at hand (advisory).

    The message names the dotted key and why it has no effect.
    """


class EngineFallbackWarning(MobmanWarning):
    """engine = "auto" runs a simulation on the python engine (a part the compiled one lacks).

    The python engine is the readable reference, 100 to 200 times slower; the message names
    the part.
    """


class CompiledEngineUnavailableError(MobmanError):
    """The compiled engine was asked for explicitly but cannot be loaded (the reason says why)."""


class MissingExtraError(MobmanError, ImportError):
    """A command or function that needs an optional extra whose packages do not import.

    The extras are ``campaigns``, ``figures`` and ``gym``; the message gives the ``pip install``
    command that adds them (raised by :func:`mobman_pin.extras.require`).
    """

    def __init__(self, what: str, extras: Sequence[str], modules: Mapping[str, str],
                 hint: str = ""):
        self.what = what
        self.extras = list(extras)
        self.modules = dict(modules)  # module -> why it does not import
        names = " and ".join(repr(e) for e in self.extras)
        plural = "s" if len(self.extras) > 1 else ""
        absent = [m for m, why in self.modules.items() if why == "not installed"]
        why = [f"not installed: {', '.join(absent)}"] if absent else []
        why += [f"{m} {r}" for m, r in self.modules.items() if r != "not installed"]
        msg = (f"{what} needs the {names} extra{plural}: pip install "
               f"'mobman-pin[{','.join(self.extras)}]' ({'; '.join(why)})")
        super().__init__(msg + (f"; {hint}" if hint else ""))


class CacheEntryWarning(MobmanWarning):
    """A damaged entry of the composed-robot cache was set aside and the robot composed again.

    Issued as a warning also inside :func:`strict` (the run's input is not at fault):
    :mod:`mobman_pin.robot.cache`.
    """


class ContactLossWarning(MobmanWarning):
    """The contact force went negative, or the tool left the surface (unilateral contact).

    A negative contact force is one where the surface would have pulled.
    """


class ReplayError(MobmanError, ValueError):
    """Replay inputs with a wrong shape or value, or a geometry that cannot be shown."""


class CampaignError(_KeyedError):
    """A campaign file with a bad key or value, or a results folder that does not fit it.

    A bad key or value is an unknown key, a wrong type or a value the scenario rejects.
    """


class CampaignIncompleteError(CampaignError):
    """A campaign that ended with runs its cluster did not run.

    The scheduler or a worker was lost, a task was cancelled, ``KilledWorker``: those runs have
    no row in the results, and ``--resume`` runs them. Everything that finished is saved.

    Attributes:
        out: The campaign folder.
        missing: Runs of the campaign not in its results.
        total: Runs of the campaign.
        reasons: Why, one short line per kind of failure (with its count of runs).
        resume: The command that runs the missing runs.
        result: The :class:`~mobman_pin.campaigns.run.CampaignRun` of the call, or None.
        exit_code: The exit code of ``mobman campaign`` for it (3).
    """

    exit_code = 3

    def __init__(self, out: str, missing: int, total: int, reasons: Sequence[str],
                 resume: str, result: object = None):
        self.out = out
        self.missing = int(missing)
        self.total = int(total)
        self.reasons = tuple(reasons)
        self.resume = resume
        self.result = result
        why = "; ".join(self.reasons) or "the cluster did not run them"
        super().__init__(out, f"{self.missing} of {self.total} runs were not run ({why}); they "
                              f"have no row in the results. Run them with: {resume}")

    def __reduce__(self) -> tuple[type[CampaignIncompleteError], tuple[object, ...]]:
        return (type(self), (self.out, self.missing, self.total, self.reasons, self.resume))


class CorruptResultsWarning(MobmanWarning):
    """A campaign's results file (a part file or results.parquet) that cannot be read.

    A kill during a write on a file system without atomic renames, a truncated copy: its rows
    are left out, and ``--resume`` moves it to ``parts/corrupt/`` and runs its runs again.
    """


def warn(message: str) -> None:
    """Warns with a :class:`MobmanWarning` (an error inside :func:`strict`)."""
    warnings.warn(message, MobmanWarning, stacklevel=3)


@contextlib.contextmanager
def strict(enabled: bool = True) -> Iterator[None]:
    """A context within which (when ``enabled``) every :class:`MobmanWarning` is an error.

    The warning class derives from :class:`~mobman_pin.exceptions.MobmanError`, so the error
    raised is a :class:`MobmanWarning`.

    Args:
        enabled: Whether to raise the warnings as errors (else the context does nothing).
    """
    if not enabled:
        yield
        return
    with warnings.catch_warnings():
        warnings.simplefilter("error", MobmanWarning)
        yield
