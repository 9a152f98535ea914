"""Controllers built on mobman_pin, all with the interface of :mod:`mobman_pin.control`."""

from __future__ import annotations

from collections.abc import Mapping

from mobman_pin.control import Controller
from mobman_pin.exceptions import ScenarioError

from .pd import PDForceController

__all__ = ["CONTROLLERS", "PDForceController", "make_controller"]

CONTROLLERS: dict[str, type[Controller]] = {"pd": PDForceController}


def make_controller(name: str, gains: Mapping | None = None,
                    options: Mapping | None = None) -> Controller:
    """Build a controller by name (one of :data:`CONTROLLERS`) from its gains and options."""
    try:
        cls = CONTROLLERS[name]
    except KeyError:
        raise ScenarioError("controller.name", f"unknown controller {name!r}; known: "
                            f"{', '.join(sorted(CONTROLLERS))}") from None
    kwargs = {"gains": dict(gains or {})}
    if options:
        kwargs["options"] = dict(options)
    return cls(**kwargs)
