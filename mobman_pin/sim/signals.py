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

Energy ledger
    ``info["energy"]`` (:func:`energy_dict`). *Per motor*, accumulated by the loop over every
    electrical substep (:class:`EnergyLedger`; the compiled engine keeps the same in C++): the
    input ∫ v I dt, the resistive loss ∫ R_a I² dt, the magnetic energy change ½ L_a ΔI² and
    the back-EMF work ∫ K_e ω I dt, each the exact integral over the substep for the voltage and
    the back-EMF the substep holds (:meth:`~mobman_pin.plant.motors.MotorParameters.step_exact`),
    and the closing residual input − (resistive + magnetic + back-EMF), which is round-off.
    *For the mechanics* (:func:`mechanics_ledger`): the work the loop accumulates over every
    step, the motors' Σ G_r K_N I_mean Δq on their joints (the step's mean current, the step's
    displacement), the disturbance's −½ (d(t) + d(t + h)) · Δq (d is on the left-hand side),
    the contact friction's h f · v_c (contact model; the friction power at the step's start);
    the kinetic energy lost in impacts (``info["contact_events"]``); the kinetic energy change
    ½ q̇ᵀ M(q) q̇ (M from ``pin.crba``, rotor inertias included) and the potential energy change
    (``pin.computePotentialEnergy``) between the first and the last logged rows; and the
    residual, work in minus the energy changes and losses, which holds what the ledger does
    not name: the velocity projection and the Baumgarte terms, the constraint forces' work on
    the residual velocities, and the integrator's error.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mobman_pin.exceptions import ControllerFaultError

__all__ = ["ENERGY_TERMS", "LOGGED", "SIGNAL_UNITS", "WORK_TERMS", "EnergyLedger",
           "RunningFigures", "allocate_logs", "energy_dict", "figures_dict", "mechanics_ledger"]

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


#: the realism models' logged signals: name -> (unit, size key as in LOGGED). The contact
#: model's (plant/contact.py: in_contact with unilateral contact, friction_force and
#: friction_power with friction) and the sensors' (plant/sensors.py: what the controller
#: measured at the latest control instant).
REALISM_LOGGED: dict[str, tuple[str, str | int]] = {
    "in_contact": ("bool", 0), "friction_force": ("N", 3), "friction_power": ("W", 0),
    "q_meas": ("m|rad", "n"), "v_meas": ("m/s|rad/s", "n"), "I_meas": ("A", "m"),
    "lambda_meas": ("N", "k"),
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
    step_peaks: dict[str, tuple[np.ndarray, np.ndarray]] = field(init=False)

    def __post_init__(self):
        self.v_peak = np.zeros(self.m)
        self.v_peak_t = np.zeros(self.m)
        self.I_peak = np.zeros(self.m)
        self.I_peak_t = np.zeros(self.m)
        self.residual = {"h": [0.0, 0.0], "Av": [0.0, 0.0], "Jv": [0.0, 0.0]}
        self.step_peaks = {key: (np.zeros(self.m), np.zeros(self.m)) for key in ("vs", "Is")}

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

    def step(self, t: float, v_mean: np.ndarray | None, I: np.ndarray) -> None:
        """Take the logged signals' values at the step at t [s].

        These are its mean voltage [V] (None: no step follows) and its current [A].
        """
        for key, x in (("vs", v_mean), ("Is", I)):
            if x is None:
                continue
            peak, when = self.step_peaks[key]
            a = np.abs(x)
            up = a > peak
            if up.any():
                peak[up] = a[up]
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
        return {"vs_peak": self.step_peaks["vs"][0], "vs_peak_t": self.step_peaks["vs"][1],
                "Is_peak": self.step_peaks["Is"][0], "Is_peak_t": self.step_peaks["Is"][1],
                "v_peak": self.v_peak, "v_peak_t": self.v_peak_t, "I_peak": self.I_peak,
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
    Is = np.asarray(core["Is_peak"], float)
    per_motor = {
        name: {"voltage_V": float(core["vs_peak"][i]), "voltage_t_s": float(core["vs_peak_t"][i]),
               "voltage_substep_V": float(core["v_peak"][i]),
               "voltage_substep_t_s": float(core["v_peak_t"][i]),
               "current_A": float(Is[i]), "current_t_s": float(core["Is_peak_t"][i]),
               "current_substep_A": float(core["I_peak"][i]),
               "torque": float(gk[i] * Is[i]), "torque_t_s": float(core["Is_peak_t"][i])}
        for i, name in enumerate(motor_names)}
    return {"over": ("every step: voltage_V the step means (the logged signal's peak had every "
                     "step been logged), voltage_substep_V the voltages applied at the "
                     "electrical substeps; current_A at the steps, current_substep_A at the "
                     "substeps' ends; each time is the start of the step"),
            "peaks": per_motor,
            "residual_max": {"h_m": float(core["h_max"]), "h_t_s": float(core["h_max_t"]),
                             "Av_m_s": float(core["Av_max"]), "Av_t_s": float(core["Av_max_t"]),
                             "Jv_m_s": float(core["Jv_max"]), "Jv_t_s": float(core["Jv_max_t"])}}


#: the per-motor ledger's terms, in the order of ``ElectricalStep.energy``'s rows
ENERGY_TERMS = ("input", "resistive", "magnetic", "back_emf")


#: the mechanics' work the loops accumulate over every step [J]
WORK_TERMS = ("motor_work", "disturbance_work", "friction_work")


class EnergyLedger:
    """The python engine's energy ledger (the compiled engine keeps the same in C++).

    Per motor the electrical sums over every substep (:meth:`add`); for the mechanics the work
    over every step (:meth:`mechanics`).

    Args:
        m: number of motors.
    """

    def __init__(self, m: int):
        self.sums = np.zeros((len(ENERGY_TERMS), m))
        self.work = dict.fromkeys(WORK_TERMS, 0.0)

    def add(self, energy: np.ndarray) -> None:
        """Add a step's energies (4, m) [J] (``ElectricalStep.energy``)."""
        self.sums += energy

    def mechanics(self, motor: float, disturbance: float, friction: float) -> None:
        """Add a step's work [J].

        The motors' Σ G_r K_N I_mean Δq, the disturbance's −½ (d(t) + d(t + h)) · Δq, the
        friction's h f · v_c (at the step's start).
        """
        w = self.work
        w["motor_work"] += motor
        w["disturbance_work"] += disturbance
        w["friction_work"] += friction

    def as_core(self) -> dict:
        """The sums [J] in the compiled engine's form (``_core.ClosedLoop.energy``)."""
        out: dict[str, Any] = {name: self.sums[i].copy() for i, name in enumerate(ENERGY_TERMS)}
        out.update(self.work)
        return out


def energy_dict(core: dict, motor_names: list[str], mechanics: dict | None = None) -> dict:
    """``info["energy"]``: the per-motor ledger by motor, and the mechanics' ledger.

    Args:
        core: the sums [J] as ``_core.ClosedLoop.energy`` or :meth:`EnergyLedger.as_core` give
            them (input, resistive, magnetic, back_emf: (m,) each).
        motor_names: the motors' joint names.
        mechanics: :func:`mechanics_ledger`'s dict, or None.

    Returns:
        {"over", "motors": {name: {input_J, resistive_J, magnetic_J, back_emf_J, residual_J,
        residual_rel}}, "mechanics"}; ``residual_rel`` is the residual over the largest of the
        four terms' magnitudes [-] (0 when all are 0).
    """
    arr = {k: np.asarray(core[k], float) for k in ENERGY_TERMS}
    motors = {}
    for i, name in enumerate(motor_names):
        e_in, e_r, e_l, e_b = (float(arr[k][i]) for k in ENERGY_TERMS)
        res = e_in - (e_r + e_l + e_b)
        big = max(abs(e_in), abs(e_r), abs(e_l), abs(e_b))
        motors[name] = {"input_J": e_in, "resistive_J": e_r, "magnetic_J": e_l,
                        "back_emf_J": e_b, "residual_J": res,
                        "residual_rel": res / big if big > 0 else 0.0}
    out: dict[str, Any] = {
        "over": "motors: every electrical substep (exact for the substep's held voltage and "
                "back-EMF); residual = input - (resistive + magnetic + back_emf), residual_rel "
                "= residual / the largest term",
        "motors": motors}
    if mechanics is not None:
        out["mechanics"] = mechanics
    return out


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def mechanics_ledger(core: dict, signals: dict, model: Any,
                     contact_events: Any = None) -> dict:
    """The mechanics' energy ledger of a run: the loop's work over every step, the energies.

    Args:
        core: the ledger as ``_core.ClosedLoop.energy`` or :meth:`EnergyLedger.as_core` give it
            (its ``motor_work``, ``disturbance_work``, ``friction_work`` [J]).
        signals: the run's signals (name -> (array, unit)): q [m, rad] and v [m/s, rad/s] at
            the first and the last logged row (t = 0 and the run's end).
        model: the plant's :class:`~mobman_pin.model.projections.ConstrainedModel`.
        contact_events: ``info["contact_events"]`` (impacts carry ``kinetic_energy_loss_J``).

    Returns:
        {"over", "motor_work_J", "disturbance_work_J", "friction_work_J", "impact_loss_J",
        "kinetic_change_J", "potential_change_J", "residual_J", "residual_rel"}: the residual =
        motor + disturbance + friction work − impact loss − kinetic − potential change,
        ``residual_rel`` over the largest term's magnitude; None for a value that is not
        finite.
    """
    import pinocchio as pin

    q = np.asarray(signals["q"][0], float)
    v = np.asarray(signals["v"][0], float)
    out: dict[str, Any] = {
        "over": "every step: the work the loop accumulates (the motors' G_r K_N I_mean and the "
                "disturbance's mean of d(t), d(t + h) times the step's displacement, the "
                "friction power at the step's start times the step); the kinetic and "
                "potential energies at the first and the last logged rows"}
    if q.shape[0] < 1:
        return out
    W_motor = float(core["motor_work"])
    W_dist = float(core["disturbance_work"])
    W_fric = float(core["friction_work"])
    E_imp = float(sum(e.get("kinetic_energy_loss_J", 0.0) for e in contact_events or ()))
    pm = model.model
    data = pm.createData()

    def kinetic(qi: np.ndarray, vi: np.ndarray) -> float:
        M = pin.crba(pm, data, qi)
        M = np.triu(M) + np.triu(M, 1).T
        return float(0.5 * vi @ M @ vi)

    dK = kinetic(q[-1], v[-1]) - kinetic(q[0], v[0])
    dP = float(pin.computePotentialEnergy(pm, data, q[-1])
               - pin.computePotentialEnergy(pm, data, q[0]))
    res = W_motor + W_dist + W_fric - E_imp - dK - dP
    big = max(abs(W_motor), abs(W_dist), abs(W_fric), abs(E_imp), abs(dK), abs(dP))
    out.update(motor_work_J=_finite(W_motor), disturbance_work_J=_finite(W_dist),
               friction_work_J=_finite(W_fric), impact_loss_J=_finite(E_imp),
               kinetic_change_J=_finite(dK), potential_change_J=_finite(dP),
               residual_J=_finite(res), residual_rel=_finite(res / big) if big > 0 else 0.0)
    return out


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
            arr = np.array(val, float, ndmin=1).ravel()  # a copy: later edits change no log
        except (TypeError, ValueError) as e:
            raise ControllerFaultError(
                controller_label(controller), t, "diagnostics", type(e).__name__,
                f"diagnostic {name!r} of its {type(cmd).__name__} is not numbers: {e}") from e
        out.append((str(name), arr))
    return out
