"""mobman-pin: robust hybrid force/motion control of mobile manipulators, backed by Pinocchio.

The public API that controllers of your own import:

* :func:`load_robot` -> :class:`Robot` (a Pinocchio model with the planar root x, y, theta);
* :class:`PlaneContact` (an end-effector point on a plane), :class:`WheelRolling`;
* :class:`ConstrainedModel` -> :class:`ModelTerms` (H, L, Z, M_L, C_L, G_L, B1, ...) and the KKT
  forward dynamics;
* the controller interface :class:`Controller`, :class:`Measurement`, :class:`Reference`,
  :class:`VoltageCommand`, :class:`NominalModel`; :class:`MotorParameters`;
* :func:`load_scenario`, :func:`run_scenario`, :func:`simulate`, :func:`load_results`.
"""

import sys as _sys

# Started as the command line (`mobman`, `python -m mobman_pin.cli`): a Ctrl-C before main()
# runs (while the package imports) ends with one line and exit code 130, not a traceback.
if _sys.argv[:1] == ["-m"] or _sys.argv[0].replace("\\", "/").rsplit("/", 1)[-1] == "mobman":
    from ._startup import quiet_interrupts

    quiet_interrupts()

from typing import TYPE_CHECKING  # noqa: E402

from ._lazy import lazy_exports  # noqa: E402

# Each name is imported from its module on first use, so `import mobman_pin` (and `mobman --help`)
# loads no numerical library: see mobman_pin/_lazy.py and tests/test_startup.py.
_EXPORTS = {
    "ConstrainedModel": ".projections",
    "Controller": ".control",
    "ForwardDynamics": ".projections",
    "FunctionConstraint": ".constraints",
    "Measurement": ".control",
    "MobmanError": ".exceptions",
    "ModelTerms": ".projections",
    "MotorParameters": ".actuators",
    "NominalModel": ".control",
    "PlaneContact": ".constraints",
    "Reference": ".control",
    "Robot": ".robot",
    "VoltageCommand": ".control",
    "WheelRolling": ".constraints",
    "consistent_initial_state": ".simulation",
    "load_results": ".results:load",
    "load_robot": ".robot",
    "load_scenario": ".scenarios",
    "robot_names": ".robot",
    "run_scenario": ".runner",
    "simulate": ".simulation",
}

if TYPE_CHECKING:
    from .actuators import MotorParameters
    from .constraints import FunctionConstraint, PlaneContact, WheelRolling
    from .control import Controller, Measurement, NominalModel, Reference, VoltageCommand
    from .exceptions import MobmanError
    from .projections import ConstrainedModel, ForwardDynamics, ModelTerms
    from .results import load as load_results
    from .robot import Robot, load_robot, robot_names
    from .runner import run_scenario
    from .scenarios import load_scenario
    from .simulation import consistent_initial_state, simulate
else:
    __getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

__all__ = [
    "ConstrainedModel",
    "Controller",
    "ForwardDynamics",
    "FunctionConstraint",
    "Measurement",
    "MobmanError",
    "ModelTerms",
    "MotorParameters",
    "NominalModel",
    "PlaneContact",
    "Reference",
    "Robot",
    "VoltageCommand",
    "WheelRolling",
    "consistent_initial_state",
    "load_results",
    "load_robot",
    "load_scenario",
    "robot_names",
    "run_scenario",
    "simulate",
]
__version__ = "0.1.0"
