"""The controller interface: what a controller sees and what it returns.

A controller sees what a real one would: the time, a :class:`Measurement` (q, v, motor currents
and the measured contact force), the desired signals (:class:`Reference`) and the *nominal*
model (:class:`NominalModel`), never the plant's true parameters. Every update of its (slower)
motion/force loop it returns a :class:`~mobman_pin.control.current_loops.CurrentLoop`: the law by
which the drives set the motor voltages from the motor currents until the next update (see
:mod:`mobman_pin.control.current_loops`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from mobman_pin.control.current_loops import (
    CurrentLoop,
    VoltageOutput,
    loop_parameters,
    shipped_loop,
)
from mobman_pin.exceptions import ControllerError
from mobman_pin.model.projections import ConstrainedModel, frozen_array
from mobman_pin.plant.motors import MotorParameters

__all__ = ["Controller", "ControllerSource", "Measurement", "NominalModel", "Reference",
           "check_command", "controller_name", "frozen_array", "plain_parameters"]


_new = object.__new__


def _freeze_fields(obj: object, names: tuple[str, ...]) -> None:
    for name in names:
        object.__setattr__(obj, name, frozen_array(getattr(obj, name)))


@dataclass(frozen=True)
class Measurement:
    """What the sensors give at time t.

    The controller's own: the arrays are read-only and never written again by the engine
    (fresh each update; keep them if you like; writing into one raises ``ValueError``), and
    the fields cannot be reassigned (``dataclasses.replace`` gives a changed copy).

    Attributes:
        t: time [s].
        q: joint positions (n,) [m, rad] (base pose from odometry/localization).
        v: joint velocities (n,) [m/s, rad/s].
        I: motor currents (m,) [A].
        lambda_h: measured contact force (k,) [N] (a force sensor).
    """

    t: float
    q: np.ndarray
    v: np.ndarray
    I: np.ndarray
    lambda_h: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "t", float(self.t))
        _freeze_fields(self, ("q", "v", "I", "lambda_h"))

    @classmethod
    def packed(cls, t: float, buffer: np.ndarray, layout: dict[str, tuple[int, int]]
               ) -> Measurement:
        """The engines' constructor: the fields are views into one read-only ``buffer``.

        Each array field is ``buffer[start:end]`` (``layout``: name -> (start, end)), made
        when first read; ``buffer`` must be a read-only float64 array that nothing writes
        again, ``t`` a float [s]. No checks.
        """
        out = _new(_PackedMeasurement)
        d = out.__dict__
        d["t"], d["buffer_"], d["layout_"] = t, buffer, layout
        return out


@dataclass(frozen=True)
class Reference:
    """Desired signals at time t.

    Like :class:`Measurement`, the controller's own: read-only arrays that the engine never
    writes again, fields that cannot be reassigned.

    Attributes:
        t: time [s].
        zeta: desired motion coordinates zeta_d (p - k,) [m, rad].
        zeta_dot: their rate zeta_d' [m/s, rad/s].
        zeta_ddot: their second derivative zeta_d'' [m/s^2, rad/s^2].
        lambda_d: desired contact force (k,) [N].
        lambda_d_dot: its rate [N/s].
    """

    t: float
    zeta: np.ndarray
    zeta_dot: np.ndarray
    zeta_ddot: np.ndarray
    lambda_d: np.ndarray
    lambda_d_dot: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "t", float(self.t))
        _freeze_fields(self, ("zeta", "zeta_dot", "zeta_ddot", "lambda_d", "lambda_d_dot"))

    @classmethod
    def packed(cls, t: float, buffer: np.ndarray, layout: dict[str, tuple[int, int]]
               ) -> Reference:
        """The engines' constructor, as :meth:`Measurement.packed`."""
        out = _new(_PackedReference)
        d = out.__dict__
        d["t"], d["buffer_"], d["layout_"] = t, buffer, layout
        return out


class _Packed:
    """Fields that are read-only views into one buffer, made when first read."""

    def __getattr__(self, name: str) -> np.ndarray:
        d = self.__dict__
        layout = d.get("layout_")
        if layout is None or name not in layout:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        start, end = layout[name]
        a = d["buffer_"][start:end]
        d[name] = a
        return a


class _PackedMeasurement(_Packed, Measurement):
    """A :class:`Measurement` made by :meth:`Measurement.packed`."""


class _PackedReference(_Packed, Reference):
    """A :class:`Reference` made by :meth:`Reference.packed`."""


@dataclass
class NominalModel:
    """The model a controller may use, with nominal (believed) parameters.

    The constrained model is built with the nominal inertial parameters, the motors are the
    nominal motor parameters. It is the controller's own and live: it shares no object with
    the plant (the engines hand a controller a detached copy when it would), and what the
    controller changes through :meth:`ConstrainedModel.set_body_inertia
    <mobman_pin.model.projections.ConstrainedModel.set_body_inertia>`,
    :meth:`~mobman_pin.model.projections.ConstrainedModel.set_armature`, :meth:`set_motors` or
    :meth:`replace_model` is what ``model.evaluate`` uses from its next call on, on both
    engines; the plant never sees it.

    Attributes:
        model: the :class:`~mobman_pin.model.projections.ConstrainedModel` with nominal inertias.
        motors: nominal :class:`~mobman_pin.plant.motors.MotorParameters` (m motors).
        mirror: set by the compiled engine: how it mirrors a replaced model in C++ (a function
            of a ConstrainedModel), or None.
    """

    model: ConstrainedModel
    motors: MotorParameters
    mirror: Callable[[ConstrainedModel], ConstrainedModel] | None = None

    def set_motors(self, motors: MotorParameters) -> None:
        """Replace the nominal motor parameters (as many motors).

        The model's armature follows their rotor inertias: each motor's J_m G_r^2 replaces the
        old motors' at its joint (:meth:`ConstrainedModel.set_armature
        <mobman_pin.model.projections.ConstrainedModel.set_armature>`).

        Raises:
            ValueError: another number of motors.
        """
        if motors.n_motors != self.motors.n_motors:
            raise ValueError(f"set_motors: expected {self.motors.n_motors} motors, got "
                             f"{motors.n_motors}")
        old, new = self.motors.armature, motors.armature
        if not np.array_equal(old, new):
            cm = self.model
            idx = [cm.model.joints[cm.model.getJointId(j)].idx_v for j in cm.robot.actuated_joints]
            present = np.asarray(cm.model.armature, float)[idx]
            cm.set_armature(np.maximum(present - old + new, 0.0))
        self.motors = motors

    def replace_model(self, model: ConstrainedModel) -> None:
        """Replace the constrained model (a re-identified one, another partition's).

        A detached copy of ``model`` is kept (:meth:`ConstrainedModel.detached
        <mobman_pin.model.projections.ConstrainedModel.detached>`; on the compiled engine it
        is mirrored in C++ too), so later changes to ``model`` itself do not reach it.

        Raises:
            ValueError: a model of other sizes (n, the contacts k, the motors m) or other
                motion coordinates.
        """
        cm = self.model
        if (model.n, model.k, model.B.shape[1], list(model.motion)) != \
                (cm.n, cm.k, cm.B.shape[1], list(cm.motion)):
            raise ValueError(f"replace_model: the model must have n = {cm.n}, k = {cm.k}, "
                             f"{cm.B.shape[1]} motors and the motion coordinates {cm.motion}")
        own = model.detached()
        self.model = self.mirror(own) if self.mirror is not None else own

    @property
    def n_motors(self) -> int:
        """Number of motors m."""
        return self.motors.n_motors

    @property
    def motion_coordinates(self) -> list[str]:
        """Names of the motion coordinates zeta."""
        return self.model.motion



@dataclass(frozen=True)
class ControllerSource:
    """Where a controller named in a scenario came from.

    Attributes:
        spec: The name as given (``"my_controller.py:MyController"``).
        kind: ``"built-in"``, ``"file"``, ``"module"`` or ``"entry point"``.
        attr: The class or factory (``"MyController"``).
        path: The absolute path of the file its code was loaded from, or None (a built-in).
    """

    spec: str
    kind: str
    attr: str
    path: str | None = None

    def line(self) -> str:
        """The announcement ``controller: loaded Class from /abs/path/file.py``."""
        return f"controller: loaded {self.attr} from {self.path or 'mobman_pin (built-in)'}"

    def to_dict(self) -> dict:
        """As summary.json's ``controller_source``."""
        return {"spec": self.spec, "kind": self.kind, "class": self.attr, "path": self.path}


class Controller(ABC):
    """Base class of controllers.

    Subclasses implement :meth:`update` and may override :meth:`reset` (called once before a
    run with the nominal model).

    Attributes:
        name: The controller's name (in summaries and messages).
        mobman_source: Where the controller's code was loaded from when a scenario named it
            (set by :func:`mobman_pin.scenarios.controller_loader.make_controller` on a
            controller of the user's), else None.
    """

    name = "controller"
    mobman_source: ControllerSource | None = None

    def reset(self, nominal: NominalModel, t0: float = 0.0) -> None:
        """Prepare a run: keep the nominal model, clear integrators and filters."""
        self.nominal = nominal

    @abstractmethod
    def update(self, meas: Measurement, ref: Reference) -> CurrentLoop:
        """One update of the motion/force loop.

        Args:
            meas: what the sensors give at this update.
            ref: the desired signals at the same time.

        Returns:
            The drives' current loop: the voltages as a law of the currents until the next
            update.
        """


def controller_name(controller: object) -> str:
    """How a command's check names the controller: ``"controller 'robust'"``.

    Its ``name``, or its class name when it has none of its own.
    """
    name = getattr(controller, "name", None)
    if not (isinstance(name, str) and name and name != Controller.name):
        name = type(controller).__name__
    return f"controller {name!r}"


def _numbers(value: object) -> np.ndarray | None:
    """``value`` as an array of real numbers, or None when it is not (strings, complex...)."""
    try:
        a = np.asarray(value)
    except Exception:  # an object numpy cannot read
        return None
    return a if a.dtype.kind in "fiu" else None


def _what(a: np.ndarray) -> str:
    if a.size == 1:
        return repr(a.ravel().tolist()[0])
    vals = a.ravel()[:6].tolist()
    return f"{vals}{' ...' if a.size > 6 else ''}"


def _plain(kind: type, params: dict[str, Any], m: int) -> bool:
    """Whether a shipped loop's parameters are plainly of the right kind and size.

    Floats, or float64 vectors of m values (or one, but a VoltageOutput's v_ff), mu >= 0 and
    delta > 0 with bounds: the common case, checked without numpy calls but the bounds' sign.
    Their finiteness is not looked at (the compiled engine checks the voltages in C++).
    """
    for name, x in params.items():
        t = type(x)
        if t is float or t is int:
            if kind is VoltageOutput:
                return False
            continue
        if t is not np.ndarray or x.dtype.char != "d" or x.ndim != 1:
            return False
        n = x.shape[0]
        if name != "mu" and n != m and (n != 1 or kind is VoltageOutput):
            return False
    mu = params.get("mu")
    if mu is not None and mu.size:
        delta = params["delta"]
        if not ((mu >= 0).all() and type(delta) is float and delta > 0):
            return False
    return True


def plain_parameters(cmd: object, m: int) -> tuple[type, dict[str, Any]] | None:
    """A shipped loop's parameters when they pass :func:`check_command`'s fast path.

    That is (its :func:`~mobman_pin.control.current_loops.shipped_loop` class, its
    :func:`~mobman_pin.control.current_loops.loop_parameters`) when every parameter is a float
    or a float64 vector of m values (or one; a VoltageOutput's v_ff m), mu >= 0 and delta > 0
    with bounds; else None (a loop of one's own, or one the full check must look at). What
    :func:`check_command` accepts with ``voltage=False`` without its full check; the compiled
    engine then checks the voltages' finiteness in C++.

    Args:
        cmd: The command.
        m: The number of motors.
    """
    kind = shipped_loop(cmd)
    if kind is None:
        return None
    params = loop_parameters(cmd, kind)  # type: ignore[arg-type]
    return (kind, params) if _plain(kind, params, m) else None


def _check_parameters(kind: type, params: dict[str, Any], m: int, bad, finite: bool) -> None:
    """The full check of a shipped loop's parameters (raises ``bad(name, why)``).

    Finiteness of v_ff, I_ref and the gains only with ``finite`` (the compiled engine's check
    leaves it to its voltages' in C++; a non-finite one always makes them non-finite).
    """
    mu = _numbers(params.get("mu", ()))
    for name, value in params.items():
        a = _numbers(value)
        if a is None:
            raise bad(name, f"is not real numbers ({type(value).__name__} "
                            f"{getattr(getattr(value, 'dtype', None), 'name', '')}".rstrip()
                      + ")")
        if name == "delta":  # used with robust bounds only
            if mu is not None and mu.size and (a.size != 1 or not (
                    np.isfinite(a).all() and float(a.ravel()[0]) > 0)):
                raise bad(name, f"is {_what(a)}: delta takes one number > 0 [A V]")
            continue
        if name == "mu":
            if a.ndim > 1 or not (np.isfinite(a).all() and (a >= 0).all()):
                raise bad(name, f"is {_what(a)}: mu takes finite robust bounds >= 0 [V], "
                                "one number or a list")
            continue
        if kind is VoltageOutput:
            if a.shape != (m,):
                raise bad(name, f"has shape {a.shape}: a VoltageOutput's v_ff takes {m} "
                                "values [V] (one per motor)")
        elif a.ndim > 1 or a.size not in (1, m):
            sized = [n for n in params if n not in ("mu", "delta")]
            raise bad(name, f"has shape {a.shape}: its {', '.join(sized[:-1])} and "
                            f"{sized[-1]} each take one number or {m} values (one per motor)")
        if finite and not np.isfinite(a).all():
            raise bad(name, f"holds non-finite values {_what(a)}")


def check_command(cmd: object, I: np.ndarray, controller: object, *,
                  voltage: bool = True) -> CurrentLoop:
    """The one check of a controller's command, for both engines (one message each).

    The command must be a :class:`CurrentLoop`. A shipped loop (or a subclass overriding none
    of its methods, :func:`~mobman_pin.control.current_loops.shipped_loop`) must have real,
    finite parameters of the right sizes: ``VoltageOutput``'s v_ff m values; a
    ``PICurrentLoop``'s v_ff, I_ref, K_p, K_i and z, a ``RobustCurrentLoop``'s v_ff, I_ref and
    K_d one number or m values each (mu any number of bounds >= 0, delta > 0 with bounds). A
    loop of one's own must have an ``I_ref`` of one number or m values, or None. Then its
    voltage at the present currents must be m finite real numbers (with ``voltage=False`` that
    last part is left to the caller: the compiled engine computes the shipped loops' voltages
    in C++ and calls this again with ``voltage=True`` when one is not finite).

    Args:
        cmd: what the controller's :meth:`~Controller.update` returned.
        I: the present motor currents (m,) [A].
        controller: the controller, named in the error.
        voltage: whether to evaluate and check ``cmd.voltage(I)``.

    Returns:
        ``cmd``, checked.

    Raises:
        ControllerError: naming the controller and what is wrong with its output.
    """
    m = I.size
    if not voltage and plain_parameters(cmd, m) is not None:
        return cmd  # type: ignore[return-value]  # the compiled engine's common case (fast)
    kind = shipped_loop(cmd)  # None for anything but a shipped loop
    if not isinstance(cmd, CurrentLoop):
        raise ControllerError(f"{controller_name(controller)} returned {type(cmd).__name__}, "
                              "not a CurrentLoop (VoltageOutput, PICurrentLoop, "
                              "RobustCurrentLoop or your own subclass of "
                              "mobman_pin.control.CurrentLoop)")
    loop = type(cmd).__name__

    article = "an" if loop[:1] in "AEIOU" else "a"

    def bad(name: str, why: str) -> ControllerError:
        return ControllerError(f"{controller_name(controller)} returned {article} {loop} whose "
                               f"{name} {why}")

    if kind is not None:
        params = loop_parameters(cmd, kind)
        if voltage or not _plain(kind, params, m):
            _check_parameters(kind, params, m, bad, finite=voltage)
    else:
        I_ref = cmd.I_ref
        if I_ref is not None:
            a = _numbers(I_ref)
            if a is None or a.ndim > 1 or a.size not in (1, m):
                raise bad("I_ref", (f"has shape {a.shape}" if a is not None else
                                    f"is not real numbers ({type(I_ref).__name__})")
                          + f": I_ref takes one number or {m} values [A] (one per motor), or "
                            "None")
    if not voltage:
        return cmd
    try:
        out = cmd.voltage(I)
    except Exception as e:  # a user's loop that cannot evaluate at these currents
        try:
            text = str(e)
        except Exception:  # a __str__ that raises
            text = "<its message cannot be shown>"
        raise ControllerError(f"{controller_name(controller)}: its {loop}.voltage(I) failed "
                              f"for {m} motor currents: {type(e).__name__}: {text}") from e
    v = _numbers(out)
    if v is None:
        raise bad("voltage(I)", f"is not real numbers ({type(out).__name__})")
    if v.shape != I.shape:
        raise ControllerError(f"{controller_name(controller)} returned {v.size} voltages for "
                              f"{m} motors (shape {v.shape}, expected {I.shape})")
    if not np.all(np.isfinite(v)):
        raise ControllerError(f"{controller_name(controller)} returned non-finite voltages "
                              f"{v.tolist()} [V]")
    return cmd
