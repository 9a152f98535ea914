"""Controllers built on mobman_pin, all with the interface of :mod:`mobman_pin.control`."""

from __future__ import annotations

from collections.abc import Mapping

from mobman_pin.control import Controller
from mobman_pin.exceptions import ScenarioError

from .pd import PDForceController
from .robust import (
    ComputedTorqueController,
    ModelFreeForceController,
    NonRobustController,
    PrintedForceLawController,
    RobustController,
)

__all__ = ["CONTROLLERS", "ComputedTorqueController", "ModelFreeForceController",
           "NonRobustController", "PDForceController", "PrintedForceLawController",
           "RobustController", "controller_for_scenario", "make_controller"]

CONTROLLERS: dict[str, type[Controller]] = {
    "pd": PDForceController,
    "robust": RobustController,
    "nonrobust": NonRobustController,
    "computed_torque": ComputedTorqueController,
    "robust_printed": PrintedForceLawController,
    "robust_modelfree": ModelFreeForceController,
}


def make_controller(name: str, gains: Mapping | None = None,
                    options: Mapping | None = None) -> Controller:
    """Build a controller by name (one of :data:`CONTROLLERS`) from its gains and options."""
    try:
        cls = CONTROLLERS[name]
    except KeyError:
        raise ScenarioError("controller.name", f"unknown controller {name!r}; known: "
                            f"{', '.join(sorted(CONTROLLERS))}") from None
    if cls is PDForceController:
        return cls(gains=dict(gains or {}))
    return cls(gains=dict(gains or {}), options=dict(options or {}))


def controller_for_scenario(name: str | None, scenario) -> Controller:
    """Controller ``name`` (default: the scenario's) with the scenario's gains; the scenario's
    options are passed to the controllers of the robust family, which understand them."""
    name = name or scenario.controller.name
    cls = CONTROLLERS.get(name)
    options = (dict(scenario.controller.options)
               if cls is not None and issubclass(cls, RobustController) else {})
    return make_controller(name, scenario.controller.gains, options)
