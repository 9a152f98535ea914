"""The stepping API built from a scenario: :class:`Simulation` (``mobman_pin.Simulation``).

``Simulation("paper")`` builds the run as ``mobman simulate paper`` does (:func:`~mobman_pin.
scenarios.runner.build`: the robot, the true and nominal plants, the sensor and contact models,
the start pose, the automatic gains, the feasibility check, the controller;
:func:`~mobman_pin.scenarios.runner.select_engine`), then steps it a control period at a time
(:class:`~mobman_pin.sim.stepping.SteppedRun`: ``reset``, ``step``, ``set_state``, ``result``).
:meth:`Simulation.save` writes the run folder ``mobman simulate --out`` writes (the same
summary, :func:`~mobman_pin.scenarios.runner.run_summary`, the same atomic writer). See
docs/stepping.md.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

from mobman_pin.control import Controller
from mobman_pin.scenarios.parse import load_scenario
from mobman_pin.scenarios.specs import Scenario
from mobman_pin.sim.stepping import DriveLimits, SimulationEndedError, Step, SteppedRun

__all__ = ["DriveLimits", "Simulation", "SimulationEndedError", "Step"]


def _scenario(scenario: Scenario | str | os.PathLike[str]) -> Scenario:
    """A parsed scenario, a path to a .toml, or a shipped scenario's name, parsed."""
    if isinstance(scenario, Scenario):
        return scenario
    spec = os.fspath(scenario)
    if not (Path(spec).exists() or spec.endswith(".toml") or "/" in spec):
        from mobman_pin.resources import scenario_path

        spec = str(scenario_path(spec))
    return load_scenario(spec)


class Simulation(SteppedRun):
    """A scenario's closed loop, stepped by you: reset, step(command), read, save.

    Args:
        scenario: a shipped scenario's name (``"paper"``), the path of a TOML file, or a parsed
            :class:`~mobman_pin.scenarios.Scenario`.
        engine: "compiled", "python", "auto" or None (the scenario's ``[simulation] engine``),
            chosen as ``mobman simulate`` chooses (:func:`~mobman_pin.scenarios.runner.select_engine`).
        controller: None for the scenario's controller, another one's name (or file), or a
            :class:`~mobman_pin.control.Controller` (as :func:`~mobman_pin.scenarios.runner.build`
            takes it).
        seed: the sensors' noise seed (default: the scenario's ``[simulation] seed``).
        progress: unused (a stepped run has no progress bar); kept for ``run_scenario``'s
            signature.
        duration: the run's length [s] (default: the scenario's); the feasibility check covers
            what runs.
        integrator: "heun", "euler" or "ab2" (default: the scenario's).

    Attributes (read-only): ``scenario`` (the parsed scenario, its automatic choices resolved),
    ``setup`` (:class:`~mobman_pin.scenarios.runner.Setup`), ``controller``, ``nominal``,
    ``plant``, ``dt_control`` [s], ``duration`` [s], ``n_motors``, ``motor_names``, ``motion``
    (the motion coordinates' names), ``limits`` (:class:`~mobman_pin.sim.stepping.DriveLimits`:
    supply [V], rated and peak current [A] per motor), ``engine``. See
    :class:`~mobman_pin.sim.stepping.SteppedRun` for the methods.
    """

    def __init__(self, scenario: Scenario | str | os.PathLike[str], *, engine: str | None = None,
                 controller: Controller | str | None = None, seed: int | None = None,
                 progress: bool = False, duration: float | None = None,
                 integrator: str | None = None):
        from mobman_pin.results.checks import check_run_size, row_values
        from mobman_pin.scenarios.feasibility import drive_limits
        from mobman_pin.scenarios.runner import build, select_engine

        sc = _scenario(scenario)
        if seed is not None:
            sc = sc.replace(simulation=sc.simulation.replace(seed=int(seed)))
        setup = build(sc, controller, until=duration)
        s = setup.scenario.simulation
        integ = integrator or s.integrator
        which, why = select_engine(setup, engine or s.engine, integ)
        dur = float(duration if duration is not None else s.duration)
        check_run_size(dur, s.dt_sim, s.log_every,
                       row_values(setup.plant.model, len(setup.robot.actuated_joints)),
                       "simulation", str(sc.path) if sc.path else None)
        setup.reference.tabulate(s.dt_control, int(math.ceil(dur / s.dt_control)) + 1)
        motors = setup.plant.motors
        lim = drive_limits(setup.robot, motors, setup.auto.get("motors"))
        import numpy as np

        m = motors.n_motors
        v_max = None if motors.v_max is None else np.broadcast_to(
            np.asarray(motors.v_max, float), (m,)).copy()
        R = np.broadcast_to(np.asarray(motors.R_a, float), (m,))
        limits = DriveLimits(v_max, np.asarray(lim["current"], float),
                             np.full(m, math.nan) if v_max is None else v_max / R)
        self._setup_parts(setup.plant, setup.controller, setup.nominal, setup.reference,
                          setup.q0, setup.v0, dur, engine=which, dt_sim=s.dt_sim,
                          dt_control=s.dt_control, log_every=s.log_every,
                          residual_bound=s.residual_bound, I0=None, integrator=integ,
                          update_limit_s=sc.controller.update_limit_s, seed=None,
                          engine_reason=why, limits=limits)
        self.scenario: Scenario | None = sc
        self.setup: Any = setup

    @classmethod
    def from_parts(cls, *args: Any, **kwargs: Any) -> Simulation:  # noqa: D102
        self = super().from_parts(*args, **kwargs)
        self.scenario = None
        self.setup = None
        return self

    from_parts.__doc__ = SteppedRun.from_parts.__doc__

    def save(self, out: str | os.PathLike[str]) -> Path:
        """Write the run folder of :meth:`result` into ``out`` (atomically); returns its path.

        Built from a scenario: exactly the folder ``mobman simulate --out`` writes for the same
        steps (signals, summary.json with
        :func:`~mobman_pin.scenarios.runner.run_summary`, the scenario's copy). Built from parts:
        the signals and :func:`~mobman_pin.scenarios.runner.summarize`'s summary. ``out`` is
        checked as ``--out`` is (:func:`~mobman_pin.results.checks.check_out_dir`).
        """
        from mobman_pin.results.checks import check_out_dir
        from mobman_pin.scenarios.runner import run_summary, save_run, summarize

        sc = self.scenario
        check_out_dir(out, inputs=[(sc.path if sc is not None else None,
                                    "the scenario you are running")])
        res = self.result()
        if sc is None:
            from mobman_pin.results.rundir import write_run

            return write_run(Path(out), res.signals, summarize(res), None)
        return save_run(res, run_summary(res, self.setup), sc, Path(out))
