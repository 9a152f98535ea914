"""The compiled engine (the C++ extension ``mobman_pin._core``), loaded on first use.

``_core`` links Pinocchio's C++ library from the ``pin`` wheel, whose SONAME carries no version:
loaded next to another pin it could crash. So before importing it, :func:`load_core` compares the
pin version the extension was built against (``mobman_pin._build_info``, written by CMake) with
the running one. On a mismatch, or when the extension is missing (installed without a C++
compiler) or does not load, it emits ONE one-line :class:`CompiledEngineWarning` per process and
reports the compiled engine unavailable (:func:`available` is False, :func:`unavailable_reason`
says why); it never raises. The python engine is the fallback.

:func:`compiled_model` builds the C++ mirror of a :class:`~mobman_pin.model.projections.ConstrainedModel`
(``_core.ConstrainedModel``) from the Python one: the Pinocchio model travels serialized
(``Model.saveToString()``), so C++ never parses URDF. Its methods (units as in projections.py):

* ``evaluate(q, v)`` -> dict of the :class:`~mobman_pin.model.projections.ModelTerms` arrays (M, C, G,
  A, Adot, h, J, Jdot, H, Hdot, J1, J1dot, L, Ldot, M1, C1, G1, B1, Cbar, Z, eta_dot, zeta_dot,
  M_L, C_L, G_L, q, v);
* ``kkt(q, v, tau, disturbance=None, baumgarte=0.0)`` -> dict qdd, lambda_n, lambda_h (and the
  step's A, h, J), keeping the factorized KKT matrix;
* ``project(v)``: the M-weighted velocity projection with that factorization;
* ``acceleration_change(dtau)``: the change of qdd for a torque change dtau (for currents,
  dtau = G_r K_N dI);
* ``contact_position(i)``, ``time_calls(kind, q, v, tau, baumgarte, count)`` (benchmarks).
"""

from __future__ import annotations

import importlib
import warnings
from types import ModuleType

from mobman_pin.exceptions import CompiledEngineUnavailableError, CompiledEngineWarning

__all__ = ["CompiledEngineUnavailableError", "CompiledEngineWarning", "available", "compiled_model",
           "compiled_model_kwargs", "load_core", "unavailable_reason", "unsupported_reason"]


_core: ModuleType | None = None
_reason: str | None = None
_checked = False


def _find_reason() -> tuple[ModuleType | None, str | None]:
    """Import _core after the version check: (module, None) or (None, why not)."""
    try:
        build_info = importlib.import_module("mobman_pin._build_info")
    except ImportError:
        return None, ("mobman_pin._core is not built (no C++ compiler at install time?); "
                      "reinstall mobman-pin with g++, cmake and ninja available")
    built = str(build_info.PINOCCHIO_VERSION)
    try:
        import pinocchio
    except ImportError as e:  # pragma: no cover - pin is a dependency
        return None, f"cannot import pinocchio ({e})"
    running = str(pinocchio.__version__)
    if running != built:
        return None, (f"mobman_pin._core was built against pin {built} but pin {running} is "
                      f"installed; reinstall mobman-pin, or pip install pin=={built}")
    try:
        core = importlib.import_module("mobman_pin._core")
    except ImportError as e:
        msg = " ".join(str(e).split())
        return None, f"mobman_pin._core does not load ({msg}); reinstall mobman-pin"
    if str(core.PINOCCHIO_VERSION) != running:
        return None, (f"mobman_pin._core was compiled with Pinocchio {core.PINOCCHIO_VERSION} "
                      f"headers but pin {running} is installed; reinstall mobman-pin")
    return core, None


def load_core(reload: bool = False) -> ModuleType | None:
    """The extension module ``mobman_pin._core``, or None when it cannot be used.

    The first call (or one with ``reload=True``) checks the pin version and imports it; when that
    fails it emits one one-line :class:`CompiledEngineWarning` naming the reason, and later calls
    return None silently.
    """
    global _core, _reason, _checked
    if _checked and not reload:
        return _core
    _core, _reason = _find_reason()
    _checked = True
    if _reason is not None:
        warnings.warn(f"compiled engine unavailable, using the python engine: {_reason}",
                      CompiledEngineWarning, stacklevel=2)
    return _core


def available() -> bool:
    """Whether the compiled engine can be used in this process (see :func:`load_core`)."""
    return load_core() is not None


def unavailable_reason() -> str | None:
    """Why the compiled engine cannot be used, or None when it can."""
    load_core()
    return _reason


def unsupported_reason(model) -> str | None:
    """Why the compiled engine cannot mirror this :class:`ConstrainedModel`, or None if it can.

    It supports the partition null space, :class:`~mobman_pin.model.constraints.WheelRolling` wheels
    and :class:`~mobman_pin.model.constraints.PlaneContact` contacts (any number).
    """
    from mobman_pin.model.constraints import PlaneContact, WheelRolling

    if getattr(model, "null_space", "partition") != "partition":
        return f"null_space={model.null_space!r} (the compiled engine has the partition only)"
    if type(model.wheels) is not WheelRolling:
        return f"wheel constraint {type(model.wheels).__name__} (compiled: WheelRolling only)"
    for c in model.contacts:
        if type(c) is not PlaneContact:
            return (f"contact {getattr(c, 'name', c)!r} of type {type(c).__name__} "
                    "(compiled: PlaneContact only)")
    if model.robot.nq != model.robot.nv:
        return "nq != nv"
    return None


def compiled_model(model):
    """The C++ ``_core.ConstrainedModel`` mirroring a Python :class:`ConstrainedModel`.

    Reads the model's public attributes (``robot``, ``wheels``, ``contacts``, ``ind``, ``dep``,
    ``di``, ``zi``, ``B``, ``max_condition``, ``wheel_dependent``, ``dependent``); the pinocchio
    model is copied (serialized), so later changes to the Python model are not seen.

    Raises:
        CompiledEngineUnavailableError: the extension cannot be used (see :func:`load_core`).
        ConstraintError: the model has a part the compiled engine does not implement.
    """
    core = load_core()
    if core is None:
        raise CompiledEngineUnavailableError(f"the compiled engine is unavailable: {_reason}")
    why = unsupported_reason(model)
    if why is not None:
        from mobman_pin.exceptions import ConstraintError

        raise ConstraintError(f"the compiled engine cannot run this model: {why}; use the "
                              "python engine")
    return core.ConstrainedModel(**compiled_model_kwargs(model))


def compiled_model_kwargs(model) -> dict:
    """The keyword arguments of ``_core.ConstrainedModel`` for a Python ConstrainedModel.

    They are the Pinocchio model serialized and the constraints' data; see
    :func:`compiled_model`.
    """
    core = load_core()
    if core is None:
        raise CompiledEngineUnavailableError(f"the compiled engine is unavailable: {_reason}")
    import numpy as np

    robot = model.robot
    wheels = model.wheels
    contacts = [core.PlaneContact(int(c.frame_id), np.asarray(c.point, float),
                                  np.asarray(c.normal, float), float(c.offset))
                for c in model.contacts]
    return dict(
        model=robot.model.saveToString(),
        wheel_joint_ids=[int(j) for j in wheels.joint_ids],
        wheel_radius=float(wheels.radius),
        wheel_rows=[int(r) for r in wheels.rows],
        theta_index=int(robot.joint_index("base_theta")),
        contacts=contacts,
        independent=[int(i) for i in model.ind],
        wheel_dependent=[int(i) for i in model.dep],
        dependent=[int(i) for i in model.di],
        motion=[int(i) for i in model.zi],
        B=np.asarray(model.B, float),
        max_condition=float(model.max_condition),
        wheel_dependent_names=list(model.wheel_dependent),
        dependent_names=list(model.dependent),
    )
