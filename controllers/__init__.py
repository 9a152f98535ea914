"""Controllers built on mobman_pin, composed from laws (installed as ``mobman_pin.controllers``).

The built-in controllers are compositions of a motion law, a force law and a drive
(:mod:`.laws`) in a :class:`~.hybrid.HybridController`:

============================  =================  ======================  ===================
name                          motion law         force law               drive (current loop)
============================  =================  ======================  ===================
``robust`` (Theorem 5.1)      RobustMotionLaw    option ``force_law``    robust
``nonrobust``                 PassivityMotionLaw option ``force_law``    p
``computed_torque``           ComputedTorque     option ``force_law``    p
``robust_printed``            RobustMotionLaw    PrintedForceLaw         robust
``boundary_layer``            RobustMotionLaw    BoundaryLayerForceLaw   robust
``pd``                        PDMotionLaw        NominalForceLaw, K_f=0  p, no command filter
============================  =================  ======================  ===================

``force_law`` is "nominal" (:class:`NominalForceLaw`, default), "boundary_layer"
(:class:`BoundaryLayerForceLaw`) or "printed" (:class:`PrintedForceLaw`); the options
``robust_motion`` and ``robust_voltage`` (bools) swap the robust motion law and the robust
current loop for their plain counterparts, and ``current_loop`` ("robust", "p", "pi", "voltage")
chooses the drive's loop directly.

Each is constructed with its gains and options as keyword arguments,
``CONTROLLERS["robust"](K_p=[2.0] * 5, force_law="boundary_layer")``; its signature
(``inspect.signature``) lists them all, the gains defaulting to None (the law's default).

This module is the registry only. A controller of your own, named in a scenario as
``"package.module:Class"``, ``"file.py:Class"`` or an entry point, is found and constructed
the same way, ``Class(**gains, **options)``, by the controller loader,
:mod:`mobman_pin.scenarios.controller_loader` (``make_controller``,
``controller_for_scenario``).
"""

from __future__ import annotations

if __name__ != "mobman_pin.controllers":  # e.g. `import controllers` from the repository root
    raise ImportError(
        f"this folder is the package mobman_pin.controllers, imported here as {__name__!r}: "
        "import mobman_pin.controllers instead (a second name would give a second copy of "
        "every controller class, which the compiled engine does not recognize)")

import inspect
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from mobman_pin.control import Controller
from mobman_pin.controllers.hybrid import HybridController
from mobman_pin.controllers.laws import (
    BoundaryLayerForceLaw,
    ComputedTorqueMotionLaw,
    CurrentDrive,
    DeltaSchedule,
    ForceLaw,
    Law,
    MotionLaw,
    NominalForceLaw,
    PassivityMotionLaw,
    PDMotionLaw,
    PrintedForceLaw,
    RobustMotionLaw,
)
from mobman_pin.exceptions import GainError

__all__ = ["CONTROLLERS", "FAMILY", "FORCE_LAWS", "ROBUST_FAMILY_GAINS", "HybridController"]

FORCE_LAWS: dict[str, type[ForceLaw]] = {"nominal": NominalForceLaw,
                                         "boundary_layer": BoundaryLayerForceLaw,
                                         "printed": PrintedForceLaw}
_ROBUST_FAMILY_LAWS: tuple[type[Law], ...] = (RobustMotionLaw, ComputedTorqueMotionLaw, *FORCE_LAWS.values(),
                       CurrentDrive, DeltaSchedule)
#: gain names shared by the robust family (robust, nonrobust, computed torque, variants)
ROBUST_FAMILY_GAINS = frozenset().union(*(law.GAINS for law in _ROBUST_FAMILY_LAWS))

Factory = Callable[..., Controller]


def _keywords(gains: Iterable[str], options: Mapping[str, object]) -> inspect.Signature:
    """A built-in factory's signature: its gains and options, all keyword-only.

    A gain defaults to None (the law's own default), an option to its value.
    """
    kw = inspect.Parameter.KEYWORD_ONLY
    return inspect.Signature(
        [inspect.Parameter(n, kw, default=None) for n in sorted(gains)]
        + [inspect.Parameter(n, kw, default=v) for n, v in options.items()],
        return_annotation=Controller)


def _robust_family(name: str, motion: str, *, robust_motion: bool, robust_voltage: bool,
                   force_law: str | None = None, **force_defaults: float) -> Factory:
    """A factory of the robust family. ``force_law`` fixed (not an option) when given."""
    defaults: dict[str, object] = {"robust_motion": robust_motion,
                                   "robust_voltage": robust_voltage, "current_loop": None}
    if force_law is None:
        defaults["force_law"] = "nominal"

    def build(**settings: Any) -> Controller:
        o = {k: settings.pop(k, v) for k, v in defaults.items()}
        g = {k: v for k, v in settings.items() if v is not None}  # the rest are gains
        fl = force_law or str(o["force_law"])
        if fl not in FORCE_LAWS:
            raise GainError("force_law", f"must be one of {tuple(FORCE_LAWS)}, got {fl!r}")
        m: MotionLaw
        if motion == "computed_torque":
            m = ComputedTorqueMotionLaw(g)
        elif bool(o["robust_motion"]):
            m = RobustMotionLaw(g)
        else:
            m = PassivityMotionLaw(g)
        f = FORCE_LAWS[fl](g, **{k: v for k, v in force_defaults.items()
                                 if k in FORCE_LAWS[fl].GAINS})
        loop = o["current_loop"] or ("robust" if bool(o["robust_voltage"]) else "p")
        if loop not in CurrentDrive.LOOPS:
            raise GainError("current_loop", f"must be one of {CurrentDrive.LOOPS}, got {loop!r}")
        return HybridController(m, f, CurrentDrive(g, loop=str(loop)), DeltaSchedule(g),
                                name=name, accept=ROBUST_FAMILY_GAINS)

    build.__doc__ = (f"The {name!r} controller (see the module docstring); its gains and "
                     f"options as keyword arguments.")
    build.__name__ = build.__qualname__ = name
    setattr(build, "__signature__", _keywords(ROBUST_FAMILY_GAINS, defaults))  # noqa: B010
    return build


_PD_GAINS = frozenset().union(PDMotionLaw.GAINS, NominalForceLaw.GAINS, CurrentDrive.GAINS)


def _pd(**gains: Any) -> Controller:
    """The ``"pd"`` controller: PD motion, nominal force law with integral, P current loop.

    The motion law is PD with nominal gravity compensation; the force law is the nominal one
    with an integral term and no proportional force gain (K_f = 0, K_fI = 20 [1/s]); the
    current loop is P, without command filter. Gains (keyword arguments): K_p, K_v (per motion
    coordinate), K_fI (per contact), K_d [V/A]; no options.
    """
    g = {k: v for k, v in gains.items() if v is not None}
    return HybridController(PDMotionLaw(g), NominalForceLaw(g, K_f=0.0, K_fI=20.0),
                            CurrentDrive(g, loop="p", tau_filter=0.0), name="pd")


setattr(_pd, "__signature__", _keywords(_PD_GAINS, {}))  # noqa: B010

CONTROLLERS: dict[str, Factory] = {
    "pd": _pd,
    "robust": _robust_family("robust", "robust", robust_motion=True, robust_voltage=True),
    "nonrobust": _robust_family("nonrobust", "robust", robust_motion=False,
                                robust_voltage=False),
    "computed_torque": _robust_family("computed_torque", "computed_torque", robust_motion=False,
                                      robust_voltage=False, K_fI=20.0),
    "robust_printed": _robust_family("robust_printed", "robust", robust_motion=True,
                                     robust_voltage=True, force_law="printed"),
    "boundary_layer": _robust_family("boundary_layer", "robust", robust_motion=True,
                                     robust_voltage=True, force_law="boundary_layer"),
}
#: each built-in controller's family (controllers of one family share their gains)
FAMILY = {n: ("pd" if n == "pd" else "robust") for n in CONTROLLERS}

