"""Acceptance bounds: what a run is judged by.

A bound says that a statistic (``max``, ``final`` or ``rms``) of a metric (a time series over the
logged samples: the force error, the tracking error, a constraint residual, ...) over the window
t >= ``after`` must stay below ``limit``. Campaigns judge every run by their ``[bounds]``
(:mod:`mobman_pin.campaigns.spec`); a scenario's ``[targets]`` table, with the same keys, sets the
targets that ``mobman simulate`` prints a run's numbers beside (:mod:`mobman_pin.results.targets`).
Without either table the default targets apply (:data:`DEFAULT_BOUNDS`).

The table's schema (``?`` marks an optional key)::

    [targets]                         # or [bounds] in a campaign file
    use_defaults = true               # ? start from DEFAULT_BOUNDS, default true
    [targets.force]                   # a bound: a default one of that name is overridden key
                                      #   by key; a new name needs metric and limit
    metric = "force_error"            # one of METRICS
    limit = 0.015                     # met if the statistic < limit (the metric's unit)
    after = 1.0                       # ? [s] evaluate over t >= after, default 0
    stat = "max"                      # ? "max" (default), "final" or "rms" over that window
    enabled = true                    # ? false drops the bound
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

__all__ = ["DEFAULT_BOUNDS", "METRICS", "STATS", "Bound", "evaluate_bounds", "metric_series",
           "parse_bounds"]

#: Metric name -> (unit, what it is); each is a time series over the logged samples.
METRICS: Mapping[str, tuple[str, str]] = MappingProxyType({
    "force_error": ("N", "max over the contacts of |lambda_h - lambda_d|"),
    "tracking_error": ("m|rad", "||zeta - zeta_d||"),
    "current_error": ("A", "max over the motors of |I - I_ref| (not evaluated for a controller "
                           "without a current reference)"),
    "voltage": ("V", "max over the motors of |v|"),
    "current": ("A", "max over the motors of |I|"),
    "residual_h": ("m", "max |h(q)|, the contact residual"),
    "residual_Av": ("m/s", "max |A(q) v|, the rolling residual"),
    "residual_Jv": ("m/s", "max |J(q) v|, the contact velocity residual"),
})

STATS = ("max", "final", "rms")


@dataclass(frozen=True)
class Bound:
    """An acceptance bound: ``stat`` of ``metric`` over t >= ``after`` must be < ``limit``.

    Attributes:
        name: The bound's name (a column ``pass.<name>`` in the results).
        metric: One of :data:`METRICS`.
        limit: The bound, in the metric's unit.
        after: Start of the window [s] (a settling time).
        stat: "max", "final" (the last logged value) or "rms" over the window.
    """

    name: str
    metric: str
    limit: float
    after: float = 0.0
    stat: str = "max"

    def describe(self) -> str:
        """A one-line description, e.g. "max force_error over t >= 1 s < 0.015 N"."""
        unit = METRICS[self.metric][0]
        return f"{self.stat} {self.metric} over t >= {self.after:g} s < {self.limit:g} {unit}"


#: The default targets. They are this project's, not the paper's (the paper states no numbers;
#: its Theorem 5.1 claims convergence to a set): values just above what the robust law measures
#: on the nominal paper run, i.e. regression values, not task tolerances. Contact force
#: within 0.015 N after 1 s, tracking within 0.016 after 5 s, current error below 0.01 A after
#: 1 s, and the contact and rolling constraints held (round-off in practice; 1e-6 here).
DEFAULT_BOUNDS: tuple[Bound, ...] = (
    Bound("force", "force_error", 0.015, after=1.0),
    Bound("tracking", "tracking_error", 0.016, after=5.0),
    Bound("current", "current_error", 0.01, after=1.0),
    Bound("contact", "residual_h", 1e-6),
    Bound("rolling", "residual_Av", 1e-6),
)



def parse_bounds(t: Any) -> tuple[Bound, ...]:
    """The bounds of a ``[targets]`` (scenario) or ``[bounds]`` (campaign) table.

    Args:
        t: The table, a :class:`mobman_pin.tables.Table` (its ``error`` raises the
            reader's error type, naming the file and the key).

    Returns:
        The enabled bounds: the defaults (unless ``use_defaults = false``) with the table's
        overrides, then the table's new bounds, in order.

    Raises:
        ScenarioError / CampaignError: An unknown key, an unknown metric or stat, a limit that is
            not positive, a window start that is negative, a new bound without metric or limit.
    """
    from mobman_pin.tables import REQUIRED  # here: the scenario parser imports this module

    use_defaults = t.raw("use_defaults", True)
    if not isinstance(use_defaults, bool):
        t.error("use_defaults", f"expected true or false, got {use_defaults!r:.60}")
    out: dict[str, Bound | None] = {b.name: b for b in DEFAULT_BOUNDS} if use_defaults else {}
    defaults = {b.name: b for b in DEFAULT_BOUNDS}
    for name in list(t.data):
        if name == "use_defaults":
            continue
        b = t.table(name, required=True)
        base = defaults.get(name)
        enabled = b.raw("enabled", True)
        if not isinstance(enabled, bool):
            b.error("enabled", f"expected true or false, got {enabled!r:.60}")
        metric = b.string("metric", base.metric if base else REQUIRED, choices=tuple(METRICS))
        limit = b.number("limit", base.limit if base else REQUIRED, positive=True)
        after = b.number("after", base.after if base else 0.0, nonnegative=True)
        stat = b.string("stat", base.stat if base else "max", choices=STATS)
        b.finish()
        out[name] = Bound(name, metric, limit, after, stat) if enabled else None
    t.finish()
    return tuple(b for b in out.values() if b is not None)


def metric_series(res: Any, metric: str) -> np.ndarray:
    """A metric of :data:`METRICS` over the logged samples of a run.

    Args:
        res: A :class:`~mobman_pin.sim.loop.SimulationResult` (or anything indexable by
            signal name).
        metric: The metric name.

    Returns:
        One value per logged sample (NaN where it is undefined, e.g. no current reference).
    """
    def rowmax(x: np.ndarray) -> np.ndarray:
        x = np.abs(np.asarray(x, float)).reshape(len(res["t"]), -1)
        if x.shape[1] == 0:
            return np.full(x.shape[0], np.nan)
        with np.errstate(all="ignore"):
            ok = np.isfinite(x).any(axis=1)
            out = np.full(x.shape[0], np.nan)
            out[ok] = np.nanmax(x[ok], axis=1)
        return out

    if metric == "force_error":
        return rowmax(res["lambda_h"] - res["lambda_d"])
    if metric == "tracking_error":
        e = np.asarray(res["zeta"] - res["zeta_d"], float).reshape(len(res["t"]), -1)
        return np.sqrt(np.sum(e**2, axis=1))
    if metric == "current_error":
        return rowmax(res["I"] - res["I_ref"])
    signal = {"voltage": "voltage", "current": "I", "residual_h": "h", "residual_Av": "Av",
              "residual_Jv": "Jv"}.get(metric)
    if signal is None:
        raise ValueError(f"unknown metric {metric!r}")
    return rowmax(res[signal])


def evaluate_bounds(res: Any, bounds: Sequence[Bound]) -> dict[str, Any]:
    """Each bound's statistic and verdict on a run.

    A bound whose window (t >= after) holds no logged sample, or whose metric is undefined
    throughout it (NaN), is not evaluated: value and verdict are None.

    Returns:
        ``bound.<name>`` -> value (or None), ``pass.<name>`` -> bool (or None).
    """
    t = np.asarray(res["t"], float)
    out: dict[str, Any] = {}
    for b in bounds:
        x = metric_series(res, b.metric)[t >= b.after - 1e-12]
        x = x[np.isfinite(x)] if b.stat != "final" else x
        if x.size == 0 or not np.isfinite(x[-1] if b.stat == "final" else x).all():
            value = None
        elif b.stat == "max":
            value = float(x.max())
        elif b.stat == "final":
            value = float(x[-1])
        else:
            value = float(np.sqrt(np.mean(x**2)))
        out[f"bound.{b.name}"] = value
        out[f"pass.{b.name}"] = None if value is None else bool(value < b.limit)
    return out
