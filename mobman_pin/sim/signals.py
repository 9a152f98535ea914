"""What both engines produce: the logged signals, their units and shapes, and the running figures.

Written once, used by :func:`mobman_pin.sim.loop.simulate` (the python engine) and
:mod:`mobman_pin.sim.compiled` (the compiled engine), so that the two results have the same
names, units, shapes and meaning (tests/test_engines.py compares them).

Logged signals
    Row i holds the state at t_i = i * log_every * dt_sim (and the failing sample of a
    diverged run). ``voltage`` and ``saturated`` are the *step means* over the step that starts
    at t_i: the mean of the voltages the drives applied at the electrical substeps of
    [t_i, t_i + dt_sim). Where no step follows (the last row of a run, the failing sample) they
    are NaN and False: no voltage was applied after that instant. Every other signal is the
    value at t_i.

Running figures
    Kept by the loop over *every* step (not only the logged ones), so that peaks do not depend
    on ``log_every``: per motor the largest |applied voltage| over every electrical substep,
    the largest |current| at the substeps' ends, the largest |torque| G_r K_N |I|, each with the
    start time of the step where it occurred; and the largest constraint residuals |h|, |A v|,
    |J v| at the steps (after the projection), with their times. ``info["figures"]`` holds them
    (:func:`figures_dict`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mobman_pin.exceptions import ControllerFaultError

__all__ = ["LOGGED", "SIGNAL_UNITS", "RunningFigures", "allocate_logs", "figures_dict"]

#: signal name -> unit (the units of q and v depend on the coordinate: "m|rad")
SIGNAL_UNITS: dict[str, str] = {
    "t": "s", "q": "m|rad", "v": "m/s|rad/s", "I": "A", "voltage": "V", "I_ref": "A",
    "tau": "N m|N", "lambda_h": "N", "lambda_d": "N", "zeta": "m|rad", "zeta_d": "m|rad",
    "zeta_dot_d": "m/s|rad/s", "h": "m", "Av": "m/s", "Jv": "m/s", "contact_point": "m",
    "saturated": "bool",
}

#: signal name -> the size key of its columns (n = nv, m motors, k contacts, l = 3 wheel
#: constraints, nz motion coordinates, 0: a 1-D signal, 3: a point)
LOGGED: dict[str, str | int] = {
    "t": 0, "q": "n", "v": "n", "I": "m", "voltage": "m", "I_ref": "m", "tau": "m",
    "lambda_h": "k", "lambda_d": "k", "zeta": "nz", "zeta_d": "nz", "zeta_dot_d": "nz",
    "h": "k", "Av": "l", "Jv": "k", "contact_point": 3, "saturated": 0,
}


def allocate_logs(n_log: int, sizes: dict[str, int]) -> dict[str, np.ndarray]:
    """The log arrays of a run (uninitialized, ``contact_point`` NaN, ``saturated`` False).

    Args:
        n_log: rows.
        sizes: the sizes n, m, k, l, nz.
    """
    logs: dict[str, np.ndarray] = {}
    for name, key in LOGGED.items():
        if name == "saturated":
            logs[name] = np.zeros(n_log, dtype=bool)
        elif key == 0:
            logs[name] = np.empty(n_log)
        elif name == "contact_point":
            logs[name] = np.full((n_log, 3), np.nan)
        else:
            logs[name] = np.empty((n_log, int(sizes[key] if isinstance(key, str) else key)))
    return logs


@dataclass
class RunningFigures:
    """The python engine's running figures (the compiled engine keeps the same in C++).

    Args:
        m: number of motors.
    """

    m: int
    v_peak: np.ndarray = field(init=False)
    v_peak_t: np.ndarray = field(init=False)
    I_peak: np.ndarray = field(init=False)
    I_peak_t: np.ndarray = field(init=False)
    residual: dict[str, list[float]] = field(init=False)

    def __post_init__(self):
        self.v_peak = np.zeros(self.m)
        self.v_peak_t = np.zeros(self.m)
        self.I_peak = np.zeros(self.m)
        self.I_peak_t = np.zeros(self.m)
        self.residual = {"h": [0.0, 0.0], "Av": [0.0, 0.0], "Jv": [0.0, 0.0]}

    def electrics(self, t: float, v_abs: np.ndarray | None, I_abs: np.ndarray) -> None:
        """Take a step's peaks: |voltage| [V] (None: none) and |I| [A], in the step at t [s]."""
        for peak, when, x in ((self.v_peak, self.v_peak_t, v_abs),
                              (self.I_peak, self.I_peak_t, I_abs)):
            if x is None:
                continue
            up = x > peak
            if up.any():
                peak[up] = x[up]
                when[up] = t

    def residuals(self, t: float, h: float, Av: float, Jv: float) -> None:
        """Take a step's largest residuals |h| [m], |A v|, |J v| [m/s] at t [s]."""
        for name, val in (("h", h), ("Av", Av), ("Jv", Jv)):
            r = self.residual[name]
            if val > r[0]:
                r[0], r[1] = val, t

    def as_core(self) -> dict:
        """The figures in the compiled engine's form (``_core.ClosedLoop.figures``)."""
        r = self.residual
        return {"v_peak": self.v_peak, "v_peak_t": self.v_peak_t, "I_peak": self.I_peak,
                "I_peak_t": self.I_peak_t, "h_max": r["h"][0], "h_max_t": r["h"][1],
                "Av_max": r["Av"][0], "Av_max_t": r["Av"][1], "Jv_max": r["Jv"][0],
                "Jv_max_t": r["Jv"][1]}


def figures_dict(core: dict, torque_per_current: np.ndarray, motor_names: list[str]) -> dict:
    """``info["figures"]``: the running figures by motor, with units in the keys.

    Args:
        core: the figures as ``_core.ClosedLoop.figures`` or :meth:`RunningFigures.as_core`
            give them.
        torque_per_current: G_r K_N per motor [N m/A] (the torque peak is G_r K_N times the
            current peak).
        motor_names: the motors' joint names.
    """
    gk = np.abs(np.asarray(torque_per_current, float))
    I_peak = np.asarray(core["I_peak"], float)
    per_motor = {
        name: {"voltage_V": float(core["v_peak"][i]), "voltage_t_s": float(core["v_peak_t"][i]),
               "current_A": float(I_peak[i]), "current_t_s": float(core["I_peak_t"][i]),
               "torque": float(gk[i] * I_peak[i]), "torque_t_s": float(core["I_peak_t"][i])}
        for i, name in enumerate(motor_names)}
    return {"over": "every step (running figures; voltages over every electrical substep)",
            "peaks": per_motor,
            "residual_max": {"h_m": float(core["h_max"]), "h_t_s": float(core["h_max_t"]),
                             "Av_m_s": float(core["Av_max"]), "Av_t_s": float(core["Av_max_t"]),
                             "Jv_m_s": float(core["Jv_max"]), "Jv_t_s": float(core["Jv_max_t"])}}


def loop_diagnostics(cmd: Any, controller: Any, t: float) -> list[tuple[str, np.ndarray]]:
    """A current loop's ``diagnostics`` as named 1-D float arrays (logged as ``diag_<name>``).

    Args:
        cmd: the :class:`~mobman_pin.control.current_loops.CurrentLoop`.
        controller: the controller that returned it (named in the error).
        t: the time [s] (for the error).

    Raises:
        ControllerFaultError: a value that is not numbers (naming it).
    """
    from mobman_pin.sim.faults import controller_label

    out = []
    for name, val in cmd.diagnostics.items():
        try:
            arr = np.atleast_1d(np.asarray(val, float)).ravel()
        except (TypeError, ValueError) as e:
            raise ControllerFaultError(
                controller_label(controller), t, "diagnostics", type(e).__name__,
                f"diagnostic {name!r} of its {type(cmd).__name__} is not numbers: {e}") from e
        out.append((str(name), arr))
    return out
