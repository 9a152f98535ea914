"""The drives' current error: tracking against the reference in force, and the hold's lag.

The motion/force law runs every control period T_c and hands the drive a current loop that
holds its reference I_ref(t_k) (computed from the measurement at t_k) until the next update at
t_k + T_c. The logs hold, per row at time t, the current I(t) (the state at t, before the step
that starts there) and the reference I_ref the law returned at the last update at or before t.

At a row that is a control instant t_k, ``I(t_k) - I_ref(t_k)`` compares the current with a
reference the drive has not been asked to follow yet: it has just been computed. Over
[t_k - T_c, t_k) the drive followed I_ref(t_k - T_c). So that difference is mostly how far
the reference moved in one period (the zero-order hold's lag, ~ T_c |dI_ref/dt|), which halves
with T_c, not how well the drive tracks. The two parts:

* **tracking error** ``e_I(t) = I(t) - I_ref(t-)``: the current against the reference the drive
  was following just before t: I_ref(t_k - T_c) at a control instant, the row's own (held)
  I_ref between control instants. This is what the metric ``current_error`` and the summary's
  ``current_error_A`` are.
* **lag** ``I_ref(t) - I_ref(t-)``: how far the reference jumped at t (zero between control
  instants); the metric ``current_lag``, the summary's ``current_lag_A``.

Their difference ``e_I - lag = I(t) - I_ref(t)`` is the old (version <= 0.1) "current error".

Which reference was in force before a control instant is read from the logs: exactly when the
row at t - T_c is logged (``log_every`` steps of ``dt_sim`` equal to or dividing T_c);
otherwise (the paper scenario logs every 10th period) it is interpolated linearly between the
logged references at the rows before and at t, at t - T_c. On the paper run the interpolated
value is within 10 % of the exact one (tests/test_current_error.py compares them on a run
logged every step). The first row (t = 0) has no reference before it: NaN.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

__all__ = ["CurrentErrors", "current_errors", "run_info", "run_timing"]


class CurrentErrors(NamedTuple):
    """The current error of each logged row, in its two parts (arrays (rows, motors) [A]).

    Attributes:
        tracking: I(t) - I_ref(t-), the current against the reference in force before t.
        lag: I_ref(t) - I_ref(t-), the reference's jump at t (0 between control instants).
        held: I_ref(t-), the reference in force before t (NaN at t = 0).
        exact: True if every I_ref(t-) was read from a logged row, False if some were
            interpolated (rows further apart than T_c).
    """

    tracking: np.ndarray
    lag: np.ndarray
    held: np.ndarray
    exact: bool


def run_info(res: Any) -> Mapping[str, Any] | None:
    """A run's information (engine, timing, running figures, ...), or None.

    ``res.info`` (a :class:`~mobman_pin.sim.loop.SimulationResult`) or ``res.summary["info"]``
    (a :class:`~mobman_pin.results.rundir.RunResult`).
    """
    info: Mapping[str, Any] | None = getattr(res, "info", None)
    if not isinstance(info, Mapping):
        summary = getattr(res, "summary", None)
        info = summary.get("info") if isinstance(summary, Mapping) else None
    return info if isinstance(info, Mapping) else None


def run_timing(res: Any) -> tuple[float | None, float | None, int | None]:
    """(dt_control [s], dt_sim [s], log_every) of a run, or None for what it does not say.

    Read from the run's information (:func:`run_info`).
    """
    info = run_info(res)
    if info is None:
        return None, None, None

    def num(key: str) -> float | None:
        v = info.get(key)
        return float(v) if isinstance(v, (int, float)) and v > 0 else None

    le = info.get("log_every")
    return num("dt_control"), num("dt_sim"), int(le) if isinstance(le, int) and le > 0 else None


def current_errors(t: np.ndarray, I: np.ndarray, I_ref: np.ndarray,
                   dt_control: float | None) -> CurrentErrors:
    """The tracking error and the lag of each logged row (see the module docstring).

    Args:
        t: Logged times (rows,) [s], increasing.
        I: Logged currents (rows, m) [A].
        I_ref: Logged references (rows, m) [A] (NaN for a controller without one).
        dt_control: The control period T_c [s]; None: every row is taken to be a control
            instant and the row before it the previous one (a table without run information).

    Returns:
        A :class:`CurrentErrors`.
    """
    t = np.asarray(t, float)
    I = np.asarray(I, float).reshape(len(t), -1)
    R = np.asarray(I_ref, float).reshape(len(t), -1)
    held = np.full_like(R, np.nan)
    exact = True
    if len(t) == 0:
        return CurrentErrors(held.copy(), held.copy(), held, exact)
    if dt_control is None:
        held[1:] = R[:-1]
        return CurrentErrors(I - held, R - held, held, exact)
    tc = float(dt_control)
    phase = t / tc
    at_update = np.abs(phase - np.round(phase)) < 1e-6
    # between control instants the row's reference is the one in force
    held[~at_update] = R[~at_update]
    idx = np.flatnonzero(at_update & (t >= tc * (1 - 1e-9)))  # t = 0: nothing followed before
    if idx.size:
        target = t[idx] - tc
        # the first row at or after t - T_c: it holds the reference of the update at t - T_c
        k = np.searchsorted(t, target - 1e-6 * tc, side="left")
        on = np.abs(t[k] - target) <= 1e-6 * tc
        between = ~on & (k < idx)  # a row inside (t - T_c, t): it holds that reference
        held[idx[on | between]] = R[k[on | between]]
        gap = ~(on | between)  # no row in [t - T_c, t): interpolate between rows i-1 and i
        if gap.any():
            i, j = idx[gap], idx[gap] - 1
            w = ((target[gap] - t[j]) / (t[i] - t[j]))[:, None]
            held[i] = (1 - w) * R[j] + w * R[i]
            exact = False
    lag = np.where(np.isnan(held), np.nan, R - held)
    lag[~at_update] = 0.0
    return CurrentErrors(I - held, lag, held, exact)
