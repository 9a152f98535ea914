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
    return cls(gains=dict(gains or {}), options=dict(options or {}))


def controller_for_scenario(name: str | None, scenario) -> Controller:
    """Controller ``name`` (default: the scenario's) for a scenario.

    The scenario's gains and options are written for its own controller; they are passed to
    controllers of the same family (the robust law and its variants share gain names and
    meanings). A controller of another family (e.g. "pd" for a "robust" scenario) gets its own
    defaults, so that a shared name such as K_p is not silently reinterpreted.
    """
    own = scenario.controller.name
    name = name or own
    cls, own_cls = CONTROLLERS.get(name), CONTROLLERS.get(own)

    def family(c):
        return RobustController if c is not None and issubclass(c, RobustController) else c

    same = name == own or (cls is not None and family(cls) is family(own_cls))
    if not same:
        return make_controller(name)
    return make_controller(name, scenario.controller.gains, scenario.controller.options)
