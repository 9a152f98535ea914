"""Acceptance bounds and regression values: the two kinds of numbers a run is held to.

* **Acceptance bounds** (:data:`ACCEPTANCE_BOUNDS`, the default of every ``[targets]`` and
  campaign ``[bounds]`` table, also :data:`DEFAULT_BOUNDS`): what runs and campaigns are judged
  by. Each has a stated reason (:attr:`Bound.reason`): a tolerance of the task (a fraction of the
  force set-point, a tracking tolerance in the task's units, a current tolerance from the force
  it makes) or the model's own constraints. None is the paper's: the paper prints no number; its
  Theorem 5.1 claims convergence to a set and boundedness (docs/acceptance.md quotes it and says
  which bound tests which claim).
* **Regression values** (:data:`REGRESSION_VALUES`): what this version measures on the nominal
  run (:data:`REGRESSION_RUN`: the paper scenario, robust law, 20 s), rounded up a little. The
  tests hold them (tests/test_targets.py), so that a change that makes the nominal run worse is
  seen; they are not tolerances and a run that misses one has not failed its task.

A bound says that a statistic (``max``, ``final`` or ``rms``) of a metric (a time series over the
logged samples: the force error, the tracking error, a constraint residual, ...) over the window
t >= ``after`` must stay below ``limit``; the metrics, the statistics and the window are
defined once, in :mod:`mobman_pin.results.metrics` (:data:`~mobman_pin.results.metrics.METRICS`,
:data:`~mobman_pin.results.metrics.STATS`). Campaigns judge every run by their ``[bounds]``
(:mod:`mobman_pin.campaigns.spec`); a scenario's ``[targets]`` table, with the same keys, sets the
bounds that ``mobman simulate`` prints a run's numbers beside (:mod:`mobman_pin.results.targets`).

The table's schema (``?`` marks an optional key)::

    [targets]                         # or [bounds] in a campaign file
    use_defaults = true               # ? start from ACCEPTANCE_BOUNDS, default true
    [targets.force]                   # a bound: a default one of that name is overridden key
                                      #   by key; a new name needs metric and limit
    metric = "force_error_rel"        # one of METRICS
    limit = 0.01                      # met if the statistic < limit (the metric's unit)
    after = 1.0                       # ? [s] evaluate over t >= after, default 0
    stat = "max"                      # ? "max" (default), "final" or "rms" over that window
    enabled = true                    # ? false drops the bound
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from mobman_pin.results.metrics import METRICS, statistics

__all__ = ["ACCEPTANCE_BOUNDS", "DEFAULT_BOUNDS", "REGRESSION_RUN", "REGRESSION_VALUES", "Bound",
           "evaluate_bounds"]


@dataclass(frozen=True)
class Bound:
    """An acceptance bound: ``stat`` of ``metric`` over t >= ``after`` must be < ``limit``.

    Attributes:
        name: The bound's name (a column ``pass.<name>`` in the results).
        metric: One of :data:`METRICS`.
        limit: The bound, in the metric's unit.
        after: Start of the window [s] (a settling time).
        stat: "max", "final" (the last logged value) or "rms" over the window.
        reason: Why the limit is what it is (empty for a bound a table set; not compared).
    """

    name: str
    metric: str
    limit: float
    after: float = 0.0
    stat: str = "max"
    reason: str = field(default="", compare=False)

    def describe(self) -> str:
        """A one-line description, e.g. "max force_error over t >= 1 s < 0.015 N"."""
        unit = METRICS[self.metric][0]
        unit = " (a fraction)" if unit == "-" else f" {unit}"
        return f"{self.stat} {self.metric} over t >= {self.after:g} s < {self.limit:g}{unit}"


#: The acceptance bounds (the default targets and campaign bounds), each with its reason.
#: docs/acceptance.md explains them and what the paper claims.
ACCEPTANCE_BOUNDS: tuple[Bound, ...] = (
    Bound("force", "force_error_rel", 0.01, after=1.0, reason=(
        "task tolerance: the contact force within 1 % of its set-point (0.1 N of the paper's "
        "10 N) once the force loop has settled; 1 s is 20 time constants 1/K_fI of the paper "
        "scenario's force integral (K_fI = 20 1/s)")),
    Bound("tracking", "tracking_error", 0.02, after=5.0, reason=(
        "task tolerance: 2 cm of base position and 0.02 rad (1.1 deg; 1 cm at the tip of a "
        "0.5 m link) of heading and arm angle, as one norm over the motion coordinates; after "
        "5 s, five time constants 1/k_zeta of the sliding variable r = de/dt + k_zeta e "
        "(k_zeta = 1 1/s)")),
    Bound("current", "current_error", 0.01, after=1.0, reason=(
        "task tolerance from the force: on the paper robot the force motor makes about "
        "3.5 N per A at the tool (10 N at about -2.9 A on the nominal run), so 0.01 A of "
        "current error is 0.035 N, about a third of the force tolerance; over the force "
        "window")),
    Bound("contact", "residual_h", 1e-6, reason=(
        "the model: the contact constraint h(q) = 0 (2.2) holds; 1 um, far below any task "
        "tolerance, held at round-off by the constraint stabilization")),
    Bound("rolling", "residual_Av", 1e-6, reason=(
        "the model: the rolling constraint A(q) dq/dt = 0 (2.3) holds; 1 um/s, as for h(q)")),
)

#: The default targets and campaign bounds: the acceptance bounds.
DEFAULT_BOUNDS: tuple[Bound, ...] = ACCEPTANCE_BOUNDS

#: The nominal run the regression values are measured on: (scenario, controller, duration [s]).
REGRESSION_RUN: tuple[str, str, float] = ("paper", "robust", 20.0)

#: What this version measures on :data:`REGRESSION_RUN`, rounded up a little (the measured
#: values are in docs/acceptance.md, written by tools/docs_statements.py). The tests hold
#: them; they are not acceptance bounds.
REGRESSION_VALUES: tuple[Bound, ...] = (
    Bound("force", "force_error", 0.015, after=1.0,
          reason="regression value: just above the nominal run's"),
    Bound("tracking", "tracking_error", 0.016, after=5.0,
          reason="regression value: just above the nominal run's"),
    Bound("current", "current_error", 3e-4, after=1.0,
          reason="regression value: just above the nominal run's (references "
                 "interpolated at its logging, mobman_pin.results.current)"),
    Bound("current_lag", "current_lag", 0.01, after=1.0,
          reason="regression value: just above the nominal run's (the hold's lag)"),
    Bound("contact", "residual_h", 1e-12,
          reason="regression value: round-off (the nominal run measures ~1e-16 m)"),
    Bound("rolling", "residual_Av", 1e-12,
          reason="regression value: round-off (the nominal run measures ~1e-15 m/s)"),
)


def evaluate_bounds(res: Any, bounds: Sequence[Bound]) -> dict[str, Any]:
    """Each bound's statistic and verdict on a run.

    A bound whose window (t >= after) holds no logged sample, or whose metric is undefined
    throughout it (NaN), is not evaluated: value and verdict are None.

    Returns:
        ``bound.<name>`` -> value (or None), ``pass.<name>`` -> bool (or None).
    """
    values = statistics(res, [(b.metric, b.stat, b.after) for b in bounds])
    out: dict[str, Any] = {}
    for b, value in zip(bounds, values, strict=True):
        out[f"bound.{b.name}"] = value
        out[f"pass.{b.name}"] = None if value is None else bool(value < b.limit)
    return out
