"""mobman-pin: robust hybrid force/motion control of mobile manipulators, backed by Pinocchio.

The public API that controllers of your own import:

* :func:`load_robot` -> :class:`Robot` (a Pinocchio model with the planar root x, y, theta);
* :class:`PlaneContact` (an end-effector point on a plane), :class:`WheelRolling`,
  :class:`FunctionConstraint`;
* :class:`ConstrainedModel` -> :class:`ModelTerms` (H, L, Z, M_L, C_L, G_L, B1, ...) and the KKT
  forward dynamics;
* the controller interface :class:`Controller`, :class:`Measurement`, :class:`Reference`,
  :class:`NominalModel`; :class:`MotorParameters`;
* :func:`load_scenario`, :func:`run_scenario`, :func:`simulate`, :func:`load_results`;
* :class:`Simulation`: a scenario's closed loop stepped by you (reset, step(command), save);
* :class:`MobmanError` and :class:`MobmanWarning`, the bases of everything the package raises
  and warns (:mod:`mobman_pin.exceptions`).

The package's layers, as the data flows (each imports only those before it): ``model`` ->
``robot`` -> ``plant`` -> ``control`` -> ``controllers`` -> ``sim`` -> ``results`` ->
``scenarios`` -> ``campaigns`` -> ``figures``, ``replay`` -> ``gym`` (the Gymnasium
environment, the ``gym`` extra) -> ``cli``.
"""

from typing import TYPE_CHECKING

from mobman_pin._lazy import lazy_exports

# Each name is imported from its module on first use, so `import mobman_pin` (and `mobman --help`)
# loads no numerical library: see mobman_pin/_lazy.py and tests/test_startup.py.
_EXPORTS = {
    "ConstrainedModel": "mobman_pin.model.projections",
    "Controller": "mobman_pin.control",
    "ForwardDynamics": "mobman_pin.model.projections",
    "FunctionConstraint": "mobman_pin.model.constraints",
    "Measurement": "mobman_pin.control",
    "MobmanError": "mobman_pin.exceptions",
    "MobmanWarning": "mobman_pin.exceptions",
    "ModelTerms": "mobman_pin.model.projections",
    "MotorParameters": "mobman_pin.plant.motors",
    "NominalModel": "mobman_pin.control",
    "PlaneContact": "mobman_pin.model.constraints",
    "Reference": "mobman_pin.control",
    "Robot": "mobman_pin.robot",
    "Simulation": "mobman_pin.scenarios.stepping",
    "WheelRolling": "mobman_pin.model.constraints",
    "consistent_initial_state": "mobman_pin.model.initial",
    "load_results": "mobman_pin.results.rundir:load",
    "load_robot": "mobman_pin.robot",
    "load_scenario": "mobman_pin.scenarios",
    "robot_names": "mobman_pin.robot",
    "run_scenario": "mobman_pin.scenarios.runner",
    "simulate": "mobman_pin.sim.loop",
}

if TYPE_CHECKING:
    from mobman_pin.control import Controller, Measurement, NominalModel, Reference
    from mobman_pin.exceptions import MobmanError, MobmanWarning
    from mobman_pin.model.constraints import FunctionConstraint, PlaneContact, WheelRolling
    from mobman_pin.model.initial import consistent_initial_state
    from mobman_pin.model.projections import ConstrainedModel, ForwardDynamics, ModelTerms
    from mobman_pin.plant.motors import MotorParameters
    from mobman_pin.results.rundir import load as load_results
    from mobman_pin.robot import Robot, load_robot, robot_names
    from mobman_pin.scenarios import load_scenario
    from mobman_pin.scenarios.runner import run_scenario
    from mobman_pin.scenarios.stepping import Simulation
    from mobman_pin.sim.loop import simulate
else:
    __getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

__all__ = ["ConstrainedModel", "Controller", "ForwardDynamics", "FunctionConstraint", "Measurement",
           "MobmanError", "MobmanWarning", "ModelTerms", "MotorParameters", "NominalModel",
           "PlaneContact", "Reference", "Robot", "Simulation", "WheelRolling", "consistent_initial_state",
           "load_results", "load_robot", "load_scenario", "robot_names", "run_scenario", "simulate"]
__version__ = "0.1.0"
