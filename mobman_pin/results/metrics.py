"""Run metrics, each defined once: the summary, the bounds, the figures and the tables read them here.

A **metric** (:data:`METRICS`) is a time series over the logged rows of a run, one value per
row at the logged times t [s] (:func:`metric_series`): the tracking error ‖ζ − ζ_d‖, the force
error max |λ_h − λ_d|, the drives' current error (:mod:`mobman_pin.results.current`), a
constraint residual, ... NaN marks a row where a metric is undefined (no current reference, a
desired force of 0, the voltage of the last row, which no step follows).

A **statistic** (:func:`statistic`) reduces a series over a **window** of logged rows
(:func:`window_mask`): the rows at t ≥ ``after`` (less :data:`WINDOW_TOL` for the round-off of
the logged times) and, when ``until`` is given, t ≤ ``until``. ``"max"`` is the largest value
and ``"rms"`` the root mean square, both over the rows where the metric is defined;
``"final"`` is the value at the window's last row. A statistic that has no defined value is
None.

The run summary (:func:`summary_metrics`, through :func:`mobman_pin.scenarios.runner.summarize`)
and the columns a campaign copies from it (:func:`summary_columns`), the bounds and targets
(:func:`mobman_pin.results.bounds.evaluate_bounds`), the comparison table and the figures
(:mod:`mobman_pin.figures.paper`), the docs' statements, the drift check and the replay read
them here.

``peak`` and ``residual_max`` are over every simulation step (the engines' running figures,
``info["figures"]``, :mod:`mobman_pin.sim.signals`), not only the logged rows; a run without
running figures (an old run folder) has them over its logged rows.
"""

from __future__ import annotations

import weakref
from collections.abc import Iterable, Mapping
from types import MappingProxyType
from typing import Any

import numpy as np

from mobman_pin.results.current import CurrentErrors, run_info, run_timing
from mobman_pin.results.current import current_errors as _current_errors

__all__ = ["METRICS", "STATS", "WINDOW_TOL", "current_errors", "metric_series", "peaks",
           "residual_max", "row_max_abs", "statistic", "statistics", "summary_columns", "summary_layout",
           "summary_metrics", "tracking_error", "window_mask"]

#: Metric name -> (unit, what it is per logged row).
METRICS: Mapping[str, tuple[str, str]] = MappingProxyType({
    "force_error": ("N", "max over the contacts of |lambda_h - lambda_d|"),
    "force_error_rel": ("-", "max over the contacts of |lambda_h - lambda_d| / |lambda_d| (a "
                             "fraction of the set-point; undefined where lambda_d = 0)"),
    "tracking_error": ("m|rad", "||zeta - zeta_d||"),
    "current_error": ("A", "max over the motors of |I - I_ref(t-)|, the current against the "
                           "reference the drive was following before t (mobman_pin.results."
                           "current; not evaluated for a controller without a current "
                           "reference)"),
    "current_lag": ("A", "max over the motors of |I_ref(t) - I_ref(t-)|, how far the reference "
                         "moved in the control period that ended at t (the hold's lag, not a "
                         "tracking error)"),
    "voltage": ("V", "max over the motors of |v|"),
    "current": ("A", "max over the motors of |I|"),
    "residual_h": ("m", "max |h(q)|, the contact residual"),
    "residual_Av": ("m/s", "max |A(q) v|, the rolling residual"),
    "residual_Jv": ("m/s", "max |J(q) v|, the contact velocity residual"),
})

#: The statistics of a metric over a window (see :func:`statistic`).
STATS = ("max", "final", "rms")

#: A logged time this close [s] below a window's start still counts as inside it.
WINDOW_TOL = 1e-12

#: Metric name -> the logged signal of which it is the largest |component| per row.
_ROW_MAX_OF = {"voltage": "voltage", "current": "I", "residual_h": "h", "residual_Av": "Av",
               "residual_Jv": "Jv"}


def _as_rows(x: Any, rows: int) -> np.ndarray:
    """The values as a float array (rows, columns); a run without rows keeps its columns."""
    a = np.asarray(x, float)
    if rows == 0:
        return a.reshape(0, a.shape[-1] if a.ndim == 2 else 0)
    return a.reshape(rows, -1)


def row_max_abs(x: Any, rows: int) -> np.ndarray:
    """The largest |component| of each row (rows,), NaN left out (NaN where every one is NaN).

    Args:
        x: Values (rows, columns) in any unit, or anything that reshapes to it.
        rows: Number of rows.

    Returns:
        max_j |x[i, j]| per row i, in the unit of ``x``; NaN for a row of NaN or without
        columns.
    """
    a = np.abs(_as_rows(x, rows))
    out = np.full(rows, np.nan)
    if a.shape[1] == 0:
        return out
    ok = ~np.isnan(a).all(axis=1)
    out[ok] = np.nanmax(a[ok], axis=1)
    return out


def tracking_error(run: Any) -> np.ndarray:
    """‖ζ − ζ_d‖ (2-norm over the motion coordinates) of each logged row [m and rad mixed].

    Args:
        run: A :class:`~mobman_pin.sim.loop.SimulationResult`, a
            :class:`~mobman_pin.results.rundir.RunResult` or a mapping of signals (``t``,
            ``zeta``, ``zeta_d``).
    """
    n = len(run["t"])
    e = _as_rows(run["zeta"], n) - _as_rows(run["zeta_d"], n)
    return np.sqrt(np.sum(e**2, axis=1))


def current_errors(run: Any) -> CurrentErrors:
    """The current tracking error and the hold's lag of each logged row and motor [A].

    :func:`mobman_pin.results.current.current_errors` with the run's control period
    (:func:`~mobman_pin.results.current.run_timing`).

    Args:
        run: A run, or a mapping of signals (``t``, ``I``, ``I_ref``; without run information
            every row counts as a control instant).
    """
    return _current_errors(run["t"], run["I"], run["I_ref"], run_timing(run)[0])


def metric_series(res: Any, metric: str) -> np.ndarray:
    """A metric of :data:`METRICS` over the logged rows of a run.

    Args:
        res: A :class:`~mobman_pin.sim.loop.SimulationResult`, a
            :class:`~mobman_pin.results.rundir.RunResult` or anything indexable by signal name.
        metric: The metric name.

    Returns:
        One value per logged row, in the metric's unit (NaN where it is undefined, e.g. no
        current reference).

    Raises:
        ValueError: An unknown metric.
    """
    n = len(res["t"])
    if metric not in METRICS:
        raise ValueError(f"unknown metric {metric!r}; the metrics are {list(METRICS)}")
    if n == 0:
        return np.zeros(0)
    memo = _series_memo(res)
    if memo is None:
        return _series(res, metric, n)
    key = (metric, n)
    if key not in memo:
        memo[key] = _series(res, metric, n)
    return memo[key].copy()  # the caller's own (the summary and the bounds read the same)


#: id(run) -> (a weak reference to it, its metric series): a run's summary and its bounds
#: compute the same series once (a run object's signals are not changed after its run)
_SERIES: dict[int, tuple[Any, dict[tuple[str, int], np.ndarray]]] = {}


def _series_memo(res: Any) -> dict[tuple[str, int], np.ndarray] | None:
    """The series kept for a run object (None for a plain mapping of signals: not kept)."""
    if isinstance(res, Mapping):
        return None
    try:
        ref = weakref.ref(res)
    except TypeError:
        return None
    entry = _SERIES.get(id(res))
    if entry is not None and entry[0]() is res:
        return entry[1]
    memo: dict[tuple[str, int], np.ndarray] = {}
    _SERIES[id(res)] = (ref, memo)
    weakref.finalize(res, _SERIES.pop, id(res), None)
    return memo


def _series(res: Any, metric: str, n: int) -> np.ndarray:
    """:func:`metric_series` computed."""
    if metric == "tracking_error":
        return tracking_error(res)
    if metric == "force_error":
        return row_max_abs(np.asarray(res["lambda_h"], float) - np.asarray(res["lambda_d"], float), n)
    if metric == "force_error_rel":
        lam_d = np.abs(np.asarray(res["lambda_d"], float))
        with np.errstate(all="ignore"):
            rel = np.abs(np.asarray(res["lambda_h"], float) - np.asarray(res["lambda_d"], float)) / lam_d
        return row_max_abs(np.where(lam_d > 0, rel, np.nan), n)
    if metric in ("current_error", "current_lag"):
        ce = current_errors(res)
        return row_max_abs(ce.tracking if metric == "current_error" else ce.lag, n)
    return row_max_abs(res[_ROW_MAX_OF[metric]], n)


def window_mask(t: Any, after: float = 0.0, until: float | None = None) -> np.ndarray:
    """The logged rows in the window t ≥ after (less :data:`WINDOW_TOL`) and t ≤ until.

    Args:
        t: Logged times (rows,) [s].
        after: Start of the window [s].
        until: End of the window [s] (plus :data:`WINDOW_TOL`), or None: to the last row.

    Returns:
        A boolean mask (rows,).
    """
    t = np.asarray(t, float)
    m = t >= after - WINDOW_TOL
    if until is not None:
        m &= t <= until + WINDOW_TOL
    return m


def statistic(t: Any, x: Any, stat: str, after: float = 0.0,
              until: float | None = None) -> float | None:
    """A statistic of a series over a window of logged rows (see the module docstring).

    Args:
        t: Logged times (rows,) [s].
        x: The series (rows,), e.g. from :func:`metric_series`; NaN where it is undefined.
        stat: ``"max"`` (the largest value), ``"rms"`` (sqrt of the mean of x²), both over the
            rows where x is defined, or ``"final"`` (x at the window's last row).
        after: Start of the window [s].
        until: End of the window [s], or None (the last row).

    Returns:
        The statistic in the unit of ``x``, or None: an empty window, no defined value in it,
        or (``"final"``) an undefined last value.

    Raises:
        ValueError: An unknown statistic.
    """
    if stat not in STATS:
        raise ValueError(f"unknown statistic {stat!r}; the statistics are {STATS}")
    w = np.asarray(x, float)[window_mask(t, after, until)]
    if stat == "final":
        return float(w[-1]) if w.size and not np.isnan(w[-1]) else None
    w = w[~np.isnan(w)]
    if not w.size:
        return None
    return float(w.max()) if stat == "max" else float(np.sqrt(np.mean(w**2)))


def statistics(run: Any, wanted: Iterable[tuple[str, str, float]]) -> list[float | None]:
    """Several statistics of a run's metrics, each metric's series computed once.

    Args:
        run: A run, or anything indexable by signal name (see :func:`metric_series`).
        wanted: (metric, statistic, window start [s]) each: a metric of :data:`METRICS`, a
            statistic of :data:`STATS`, the window t >= start.

    Returns:
        Each :func:`statistic` (in the metric's unit, or None), in the order of ``wanted``.
    """
    series: dict[str, np.ndarray] = {}
    out: list[float | None] = []
    for metric, stat, after in wanted:
        if metric not in series:
            series[metric] = metric_series(run, metric)
        out.append(statistic(run["t"], series[metric], stat, after))
    return out


def _running_figures(run: Any) -> Mapping[str, Any] | None:
    """The engine's running figures of a run (``info["figures"]``), or None (an old run)."""
    fig = (run_info(run) or {}).get("figures")
    return fig if isinstance(fig, Mapping) and fig else None


def peaks(run: Any) -> dict[str, Any]:
    """The largest |voltage| [V], |I| [A] and |torque| [N m, N] of any motor over the run.

    Over every step, from the running figures (``info["figures"]``, with ``per_motor`` by
    joint and the times, and the electrical substeps' voltage peak ``voltage_substep_V``); a
    run without them (an old run) has the maxima over its logged rows (``over``: "logged
    rows"). A run without a logged row has None for each.

    Args:
        run: A :class:`~mobman_pin.sim.loop.SimulationResult` or a
            :class:`~mobman_pin.results.rundir.RunResult` (its summary's info).
    """
    n, fig = len(run["t"]), _running_figures(run)
    if not n:
        return dict.fromkeys(("voltage_V", "current_A", "torque"))
    if fig is None:
        return {"voltage_V": statistic(run["t"], row_max_abs(run["voltage"], n), "max"),
                "current_A": float(np.abs(run["I"]).max()),
                "torque": float(np.abs(run["tau"]).max()), "over": "logged rows"}
    pm = fig["peaks"]
    return {**{k: max(p[k] for p in pm.values())
               for k in ("voltage_V", "voltage_substep_V", "current_A", "torque")},
            "over": fig["over"], "per_motor": pm}


def residual_max(run: Any) -> dict[str, Any]:
    """The largest constraint residuals over the run: |h| [m], |A v|, |J v| [m/s] (any component).

    Over every step, from the running figures, with the times (``times_s``); a run without
    them has the maxima over its logged rows. A run without a logged row has None for each.

    Args:
        run: A :class:`~mobman_pin.sim.loop.SimulationResult` or a
            :class:`~mobman_pin.results.rundir.RunResult` (its summary's info).
    """
    if not len(run["t"]):
        return dict.fromkeys(("h_m", "Av", "Jv"))
    if (fig := _running_figures(run)) is None:
        return {k: float(np.abs(run[s]).max()) for k, s in (("h_m", "h"), ("Av", "Av"), ("Jv", "Jv"))}
    r = fig["residual_max"]
    return {"h_m": r["h_m"], "Av": r["Av_m_s"], "Jv": r["Jv_m_s"],
            "times_s": {"h": r["h_t_s"], "Av": r["Av_t_s"], "Jv": r["Jv_t_s"]}}


def summary_layout(t_force: float = 1.0, t_track: float = 5.0
                   ) -> tuple[tuple[str, str, str, str, float], ...]:
    """The run summary's statistics: (section, key, metric, statistic, window start [s]).

    Args:
        t_force: Start [s] of the window of the force and current maxima (``max_after_1s``).
        t_track: Start [s] of the window of the tracking maximum (``max_after_5s``).

    Returns:
        The entries in the summary's order: the final and RMS tracking and force errors (over
        the whole run), the final current error, the force error, current error and lag
        maxima over t ≥ t_force, the tracking error maximum over t ≥ t_track.
    """
    f, k = f"max_after_{t_force:g}s", f"max_after_{t_track:g}s"
    return (("final", "tracking_error", "tracking_error", "final", 0.0),
            ("final", "force_error_N", "force_error", "final", 0.0),
            ("final", "current_error_A", "current_error", "final", 0.0),
            ("rms", "tracking_error", "tracking_error", "rms", 0.0),
            ("rms", "force_error_N", "force_error", "rms", 0.0),
            (f, "force_error_N", "force_error", "max", t_force),
            (f, "current_error_A", "current_error", "max", t_force),
            (f, "current_lag_A", "current_lag", "max", t_force),
            (k, "tracking_error", "tracking_error", "max", t_track))


def summary_columns() -> dict[str, tuple[str, ...]]:
    """The summary's numbers a table copies: column name -> path in the summary.

    The statistics of :func:`summary_layout` (default windows), then ``peak`` (voltage_V,
    current_A, torque) and ``residual_max`` (h_m, Av, Jv); e.g. ``"max_after_1s.force_error_N"
    -> ("max_after_1s", "force_error_N")``.
    """
    paths = [(sec, key) for sec, key, *_ in summary_layout()]
    paths += [("peak", k) for k in ("voltage_V", "current_A", "torque")]
    paths += [("residual_max", k) for k in ("h_m", "Av", "Jv")]
    return {".".join(p): p for p in paths}


def summary_metrics(run: Any, t_force: float = 1.0, t_track: float = 5.0) -> dict[str, Any]:
    """The numbers of a run summary (summary.json), each None when it is undefined.

    Args:
        run: A :class:`~mobman_pin.sim.loop.SimulationResult` (or a
            :class:`~mobman_pin.results.rundir.RunResult`).
        t_force: Start [s] of the window of the force and current maxima.
        t_track: Start [s] of the window of the tracking maximum.

    Returns:
        ``duration_s`` (the last logged time [s]); the sections of :func:`summary_layout`, with
        ``final.lambda_h_N`` (the last logged contact force [N]) and, beside the current maxima,
        ``current_references`` ("logged": every reference in force before a control instant
        read from a logged row, "interpolated" otherwise); ``peak`` (:func:`peaks`) and
        ``residual_max`` (:func:`residual_max`). A run without a logged row has None for every
        value and a duration of 0.
    """
    t = np.asarray(run["t"], float)
    layout = summary_layout(t_force, t_track)
    values = statistics(run, [(metric, stat, after) for _, _, metric, stat, after in layout])
    out: dict[str, Any] = {"duration_s": float(t[-1]) if t.size else 0.0}
    for (sec, key, *_), value in zip(layout, values, strict=True):
        out.setdefault(sec, {})[key] = value
        if (sec, key) == ("final", "force_error_N"):
            lam = np.asarray(run["lambda_h"], float)
            out[sec]["lambda_h_N"] = lam[-1].tolist() if t.size else None
    out[f"max_after_{t_force:g}s"]["current_references"] = (
        ("logged" if current_errors(run).exact else "interpolated") if t.size else None)
    out["peak"] = peaks(run)
    out["residual_max"] = residual_max(run)
    return out
