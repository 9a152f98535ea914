"""Every default the package applies, in one place.

The Python API (:func:`~mobman_pin.sim.loop.simulate`,
:func:`~mobman_pin.sim.compiled.simulate_compiled`,
:func:`~mobman_pin.scenarios.runner.run_scenario`), the scenario files and the command line
read their defaults from here, so that a run started any of these ways runs the same.
"""

from __future__ import annotations

__all__ = ["BAUMGARTE", "DEFAULT_ENGINE", "DEFAULT_INTEGRATOR", "DT_CONTROL", "DT_SIM",
           "ELECTRICAL_SUBSTEPS", "ENGINES", "INTEGRATORS", "LOG_EVERY", "RESIDUAL_BOUND"]

INTEGRATORS: tuple[str, ...] = ("ab2", "heun", "euler")
"""The mechanical integrators: "ab2" (second-order Adams-Bashforth with the step's mean
current, one KKT solve a step), "heun" (explicit trapezoidal, two solves) and "euler"
(semi-implicit Euler, one solve)."""

DEFAULT_INTEGRATOR = "ab2"
"""The default integrator: one KKT solve a step; its final errors on the 20 s paper run are
within 0.08 % of a 4x finer Heun run (``benchmarks/bench_engines.py``)."""

ENGINES: tuple[str, ...] = ("auto", "compiled", "python")
"""The engines: "compiled" (``mobman_pin._core``), "python" (the readable reference) and
"auto" (the compiled engine when it can run the scenario)."""

DEFAULT_ENGINE = "auto"
"""The default engine."""

BAUMGARTE = 20.0
"""Baumgarte stabilization gain a [1/s] of the plant's constraints (-a A v on the wheels,
-2a J v - a^2 h on the contact)."""

ELECTRICAL_SUBSTEPS = 2
"""Backward-Euler substeps of the armatures per mechanical step [-]."""

DT_SIM = 1e-4
"""Mechanical integration step [s]."""

DT_CONTROL = 1e-3
"""Period of the controller's motion/force loop [s] (a whole multiple of the step)."""

LOG_EVERY = 10
"""One logged sample every this many integration steps [-]."""

RESIDUAL_BOUND = 1e-3
"""A constraint residual past this (|h| [m], |A v|, |J v| [m/s]) stops a run as diverged."""
