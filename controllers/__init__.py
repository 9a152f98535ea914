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

A controller of your own is named in a scenario as ``"package.module:Class"``, as
``"file.py:Class"`` (a path relative to the scenario file), or by the name of an entry point
in the group ``mobman_pin.controllers``; it is constructed as ``Class(gains=..., options=...)``.
"""

from __future__ import annotations

if __name__ != "mobman_pin.controllers":  # e.g. `import controllers` from the repository root
    raise ImportError(
        f"this folder is the package mobman_pin.controllers, imported here as {__name__!r}: "
        "import mobman_pin.controllers instead (a second name would give a second copy of "
        "every controller class, which the compiled engine does not recognize)")

import importlib
import importlib.util
import sys
from collections.abc import Callable, Mapping
from pathlib import Path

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
from mobman_pin.exceptions import ControllerError, GainError, ScenarioError

__all__ = ["CONTROLLERS", "ENTRY_POINT_GROUP", "HybridController", "controller_for_scenario",
           "make_controller", "resolve_controller"]

ENTRY_POINT_GROUP = "mobman_pin.controllers"
FORCE_LAWS: dict[str, type[ForceLaw]] = {"nominal": NominalForceLaw,
                                         "boundary_layer": BoundaryLayerForceLaw,
                                         "printed": PrintedForceLaw}
_ROBUST_FAMILY_LAWS: tuple[type[Law], ...] = (RobustMotionLaw, ComputedTorqueMotionLaw, *FORCE_LAWS.values(),
                       CurrentDrive, DeltaSchedule)
#: gain names shared by the robust family (robust, nonrobust, computed torque, variants)
ROBUST_FAMILY_GAINS = frozenset().union(*(law.GAINS for law in _ROBUST_FAMILY_LAWS))

Factory = Callable[..., Controller]


def _options(options: Mapping | None, allowed: dict[str, object], name: str) -> dict:
    opts = dict(allowed)
    given = dict(options or {})
    unknown = sorted(set(given) - set(allowed))
    if unknown:
        raise GainError("options", f"unknown options {unknown} for controller {name!r}; known: "
                        f"{sorted(allowed)}")
    opts.update(given)
    return opts


def _robust_family(name: str, motion: str, *, robust_motion: bool, robust_voltage: bool,
                   force_law: str | None = None, **force_defaults) -> Factory:
    """A factory of the robust family. ``force_law`` fixed (not an option) when given."""

    def build(gains: Mapping | None = None, options: Mapping | None = None) -> Controller:
        allowed: dict[str, object] = {"robust_motion": robust_motion,
                                      "robust_voltage": robust_voltage, "current_loop": None}
        if force_law is None:
            allowed["force_law"] = "nominal"
        given = {k: v for k, v in dict(options or {}).items()
                 if not (force_law is not None and k == "force_law")}
        o = _options(given, allowed, name)
        fl = force_law or str(o["force_law"])
        if fl not in FORCE_LAWS:
            raise GainError("force_law", f"must be one of {tuple(FORCE_LAWS)}, got {fl!r}")
        g = dict(gains or {})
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

    build.__doc__ = f"The {name!r} controller (see the module docstring)."
    return build


def _pd(gains: Mapping | None = None, options: Mapping | None = None) -> Controller:
    """The ``"pd"`` controller: PD motion, nominal force law with integral, P current loop.

    The motion law is PD with nominal gravity compensation; the force law is the nominal one
    with an integral term and no proportional force gain (K_f = 0, K_fI = 20 [1/s]); the
    current loop is P, without command filter. Gains: K_p, K_v (per motion coordinate), K_fI
    (per contact), K_d [V/A].
    """
    if options:
        raise GainError("options", f"the pd controller takes no options, got {sorted(options)}")
    g = dict(gains or {})
    return HybridController(PDMotionLaw(g), NominalForceLaw(g, K_f=0.0, K_fI=20.0),
                            CurrentDrive(g, loop="p", tau_filter=0.0), name="pd")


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
_FAMILY = {n: ("pd" if n == "pd" else "robust") for n in CONTROLLERS}


def _load_file(path: Path) -> object:
    spec = importlib.util.spec_from_file_location(f"mobman_user_{path.stem}", path)
    if spec is None or spec.loader is None:
        raise ControllerError(f"cannot import controller file {path}")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def resolve_controller(name: str, base_dir: str | Path | None = None) -> Factory:
    """The factory of a controller name.

    Args:
        name: a built-in name, ``"module:Class"``, ``"file.py:Class"`` (relative to
            ``base_dir``) or the name of an entry point of the group ``mobman_pin.controllers``.
        base_dir: the folder a relative ``file.py`` is found in, e.g. the scenario's folder
            (None: the working directory).

    Raises:
        ControllerError: the name cannot be resolved, with what was tried.
    """
    if name in CONTROLLERS:
        return CONTROLLERS[name]
    if ":" in name:
        where, _, attr = name.rpartition(":")
        try:
            if where.endswith(".py"):
                path = Path(where)
                if not path.is_absolute() and base_dir is not None:
                    path = Path(base_dir) / path
                if not path.is_file():
                    raise ControllerError(f"controller {name!r}: no file {path}")
                mod = _load_file(path)
            else:
                mod = importlib.import_module(where)
        except ControllerError:
            raise
        except Exception as e:  # an import error in the user's module: say which
            raise ControllerError(f"controller {name!r}: importing {where!r} failed: "
                                  f"{type(e).__name__}: {e}") from e
        obj = getattr(mod, attr, None)
        if obj is None or not callable(obj):
            raise ControllerError(f"controller {name!r}: {where!r} has no class or factory "
                                  f"{attr!r}")
        return obj
    from importlib.metadata import entry_points

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == name:
            return ep.load()
    from mobman_pin.exceptions import _near

    near = _near(name, sorted(CONTROLLERS), n=3)
    hint = f"did you mean {', '.join(map(repr, near))}? " if near else ""
    raise ControllerError(
        f"unknown controller {name!r}; {hint}built-in: {', '.join(sorted(CONTROLLERS))}; or name "
        f"your own as 'package.module:Class', 'file.py:Class' (relative to the scenario file) "
        f"or an entry point in the group {ENTRY_POINT_GROUP!r}")


def make_controller(name: str, gains: Mapping | None = None, options: Mapping | None = None,
                    base_dir: str | Path | None = None) -> Controller:
    """Build a controller by name (see :func:`resolve_controller`) from its gains and options.

    Raises:
        ScenarioError: an unknown name (key ``controller.name``).
        GainError: an unknown gain or option of a built-in controller.
        ControllerError: a user's controller that cannot be built or is not a Controller.
    """
    try:
        factory = resolve_controller(name, base_dir)
    except ControllerError as e:
        raise ScenarioError("controller.name", str(e)) from None
    try:
        ctrl = factory(gains=dict(gains or {}), options=dict(options or {}))
    except TypeError as e:
        if name in CONTROLLERS:
            raise
        raise ControllerError(f"controller {name!r} must accept the keyword arguments gains "
                              f"and options (dicts): {e}") from e
    if not isinstance(ctrl, Controller):
        raise ControllerError(f"controller {name!r} built a {type(ctrl).__name__}, not a "
                              "mobman_pin.control.interface.Controller")
    return ctrl


def controller_for_scenario(name: str | None, scenario) -> Controller:
    """Controller ``name`` (default: the scenario's) for a scenario.

    The scenario's gains and options are written for its own controller; they are passed to
    controllers of the same family (the robust law and its variants share gain names and
    meanings). A controller of another family (e.g. "pd" for a "robust" scenario) gets its own
    defaults, so that a shared name such as K_p is not silently reinterpreted.
    """
    own = scenario.controller.name
    name = name or own
    base = Path(scenario.path).parent if getattr(scenario, "path", None) else None
    same = name == own or (name in _FAMILY and _FAMILY.get(name) == _FAMILY.get(own))
    if not same:
        return make_controller(name, base_dir=base)
    return make_controller(name, scenario.controller.gains, scenario.controller.options,
                           base_dir=base)
