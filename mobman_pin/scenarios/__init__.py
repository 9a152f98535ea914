"""Scenario files: their model, parsing, the automatic choices and the runner.

A scenario is a TOML file (``mobman simulate FILE``) describing one run: the robot, the
contact, the desired motion and force, the controller, the plants and the simulation. Its one
description is the declarative model in :mod:`mobman_pin.scenarios.specs` (pydantic; the
signals in :mod:`mobman_pin.scenarios.signals`): :func:`load_scenario` checks a file against it
(an unknown key, a wrong type or a key that cannot take effect raises
:class:`~mobman_pin.exceptions.ScenarioError` naming the dotted key and the file), and the
parsed :class:`Scenario` is the frozen spec the runner reads. Every key, with its type, default
and units, is in docs/scenarios.md, generated from the model by
:mod:`mobman_pin.scenarios.schema`, which also writes the JSON Schema that ``mobman schema``
prints. Joint and frame names are checked against the robot when it is loaded
(:meth:`Scenario.check_names`).
"""

from mobman_pin.scenarios.parse import load_scenario, parse_scenario
from mobman_pin.scenarios.signals import (
    Disturbance,
    DisturbanceTerm,
    ForceProfile,
    SignalSpec,
    Trajectory,
    TrajectorySample,
)
from mobman_pin.scenarios.specs import (
    ContactSpec,
    ControllerSpec,
    CoordinatesSpec,
    InitialState,
    MotorSpec,
    PlantSpec,
    RobotSpec,
    Scenario,
    SimulationSpec,
)

__all__ = ["ContactSpec", "ControllerSpec", "CoordinatesSpec", "Disturbance", "DisturbanceTerm",
           "ForceProfile", "InitialState", "MotorSpec", "PlantSpec", "RobotSpec", "Scenario",
           "SignalSpec", "SimulationSpec", "Trajectory", "TrajectorySample", "load_scenario",
           "parse_scenario"]
