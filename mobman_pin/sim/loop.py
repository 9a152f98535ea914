"""Closed-loop simulation of the constrained robot with DC-motor electrical dynamics.

The plant (state, KKT step, electrics) is :class:`mobman_pin.plant.plant.Plant`. One step of
the loop (documented choice):

* The motion/force loop of the controller runs every ``dt_control``, with a zero-order hold on
  the :class:`~mobman_pin.control.current_loops.CurrentLoop` it returns.
* The drives' inner current loop is treated as continuous (analog, or digital at tens of kHz):
  the paper's robust loop acts as a gain of up to mu^2/delta, which reaches 1e5 V/A as
  delta(t) -> 1e-3; sampled with a zero-order hold even at 0.1 ms it is unstable. So the
  armatures advance over the step in ``electrical_substeps`` (2) substeps
  (:meth:`Plant.electrical_advance`): the voltage of each is the loop's at the backward-Euler
  solution with the loop inside (the implicit step keeps the stiff loop stable), clipped to
  the supply; it is held over the substep with the back-EMF, and the current advances exactly
  (the exponential of the circuit). So the armature conserves energy exactly for what it
  holds: the per-motor ledger (input = resistive loss + magnetic energy change + back-EMF work,
  ``info["energy"]``, :mod:`mobman_pin.sim.signals`) closes to round-off, where the
  backward-Euler armature before issue 23 dissipated energy numerically (2.4 % of arm_joint1's
  input over the 3 s paper run). The mechanics use the exact mean current over the step. The
  logged ``voltage`` is the mean over the step of the voltages actually applied.
* The mechanics take an AB2 (default), Heun or semi-implicit Euler step with the step's mean
  current. Heun: a1 = qdd(q, v, I_mean) (the KKT system is linear in the torques, so this
  reuses the step's factorization), a predictor (q + h v, v + h a1), a2 = qdd(predictor,
  I_mean), then q+ = q + h (v + v_p)/2, v+ = v + h (a1 + a2)/2.

Order of accuracy: the coupled scheme is **first order** in dt_sim: the voltage comes from the
backward-Euler step and the back-EMF is held over the step (the mechanics alone would be
second order). Measured on the paper scenario (0.1 s, controller at 0.5 ms, steps 0.5, 0.25,
0.125 ms against 0.03125 ms), the error ratios per halving are 2.24 and 2.57 (a pure first-order
error gives 2.14 and 2.33 against that reference, a second-order one about 4;
``tests/test_core.py::test_order_of_accuracy_is_one``; 1.97 and 2.14 with the backward-Euler
armature). A
second-order coupling (trapezoidal electrics) is not L-stable for the stiff robust current loop
(mu^2/delta up to 1e5 V/A against L_a = 5 mH), so it would ring; the controller's sampling changes
results more than the integrator does (halving dt_sim at a fixed controller rate moves the 20 s
paper run's final tracking error by 0.034 % and its final force error by 0.0017 %).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from mobman_pin.control import Controller, CurrentLoop, Measurement, NominalModel, Reference, check_command
from mobman_pin.control.current_loops import shipped_loop
from mobman_pin.defaults import (
    DEFAULT_INTEGRATOR,
    DT_CONTROL,
    DT_SIM,
    INTEGRATORS,
    LOG_EVERY,
    RESIDUAL_BOUND,
)
from mobman_pin.exceptions import (
    ControllerFaultError,
    CurrentLoopError,
    SimulationDivergedError,
    SimulationSetupError,
)
from mobman_pin.plant.plant import Plant
from mobman_pin.sim.faults import (
    UpdateTimer,
    acknowledge_interrupt,
    controller_fault,
    controller_label,
    interrupt_pending,
    measurement_signal,
    numerical_faults,
    numerical_signal,
    reset_controller,
    timed_call,
    timed_update,
)
from mobman_pin.sim.signals import (
    SIGNAL_UNITS,
    EnergyLedger,
    RunningFigures,
    allocate_logs,
    energy_dict,
    figures_dict,
    loop_diagnostics,
    mechanics_ledger,
)

if TYPE_CHECKING:
    pass

__all__ = ["SimulationResult", "simulate"]


@dataclass
class SimulationResult:
    """Logged signals of a run (arrays over the logged samples) and run information."""

    signals: dict[str, tuple[np.ndarray, str]]
    info: dict = field(default_factory=dict)
    error: SimulationDivergedError | ControllerFaultError | None = None

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name][0]


def simulate(plant: Plant, controller: Controller, nominal: NominalModel,
             reference: Callable[[float], Reference], q0: np.ndarray, v0: np.ndarray,
             duration: float, *, dt_sim: float = DT_SIM, dt_control: float = DT_CONTROL,
             log_every: int = LOG_EVERY, residual_bound: float = RESIDUAL_BOUND, I0: np.ndarray | None = None,
             progress: bool = True, project: bool = True,
             integrator: str = DEFAULT_INTEGRATOR,
             update_limit_s: float | None = None) -> SimulationResult:
    """Run the closed loop for ``duration`` [s] (the readable Python engine).

    Args:
        plant: the true plant.
        controller: the controller (reset here with ``nominal``); its output is checked every
            update (a :class:`CurrentLoop` with one finite voltage per motor).
        nominal: what the controller knows.
        reference: t -> :class:`Reference`.
        q0: initial configuration (n,), on both constraint manifolds [m, rad].
        v0: initial velocity (n,), on both constraint manifolds [m/s, rad/s].
        duration: run length [s].
        dt_sim: mechanical integration step [s].
        dt_control: motion/force loop period [s], a multiple of dt_sim.
        log_every: log one sample every this many integration steps.
        residual_bound: a constraint residual (|h| [m], |A v|, |J v| [m/s]) past this stops the
            run with :class:`SimulationDivergedError`.
        I0: initial currents (m,) [A]; default zero.
        progress: show a progress bar on runs longer than about a second.
        project: project v onto the constraint manifolds at the start of every step, before
            qdd and lambda_h are computed from it.
        integrator: "heun" (two KKT solves a step; default), "euler" (semi-implicit Euler,
            one solve a step) or "ab2" (second-order Adams-Bashforth on q and v with the step's
            a1, one solve a step; its first step is a Heun step).
        update_limit_s: the longest wall time one ``controller.update`` may take [s], or None
            for no limit (see :class:`~mobman_pin.sim.faults.UpdateTimer`).

    Returns:
        The :class:`SimulationResult`. Row i of the logs holds the state at t_i and, for
        ``voltage`` and ``saturated``, the mean applied voltage over the step that starts at t_i
        (NaN on the last row and a failing sample, where no step follows; see
        :mod:`mobman_pin.sim.signals`); ``info["figures"]`` holds the peaks and residual maxima
        over every step (:func:`~mobman_pin.sim.signals.figures_dict`). On divergence ``error`` is set and
        the signals hold the data up to then (the caller saves them and raises). A controller
        fault (an exception from the controller's own ``update``, ``reset`` or current loop,
        or an update past ``update_limit_s``) is returned alike, as a
        :class:`~mobman_pin.exceptions.ControllerFaultError` in ``error``; an exception raised
        by the package's code alone is raised as before
        (:func:`~mobman_pin.sim.faults.controller_fault`).
    """
    from mobman_pin.sim.progress import progress as _progress

    if integrator not in INTEGRATORS:
        raise SimulationSetupError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
    ab2 = integrator == "ab2"
    v_prev = a1_prev = None  # AB2's previous v and a1 (None: the next step is a Heun step)
    ce = int(round(dt_control / dt_sim))
    if ce < 1 or abs(ce * dt_sim - dt_control) > 1e-9 * dt_control:
        raise SimulationSetupError(f"dt_control ({dt_control} s) must be a multiple of dt_sim ({dt_sim} s)")
    n_steps = int(round(duration / dt_sim))
    model = plant.model
    m = plant.motors.n_motors
    q, v = np.array(q0, float), np.array(v0, float)
    I = np.zeros(m) if I0 is None else np.array(I0, float)
    if nominal.model.shares_with(model):  # the controller's model is its own (issue 30)
        nominal = NominalModel(nominal.model.detached(), nominal.motors)
    timer = UpdateTimer(update_limit_s)  # every call into the controller's code is timed
    reset_fault = reset_controller(controller, nominal, 0.0, timer)
    n_log = n_steps // log_every + 1
    k_h = model.k
    zi = model.zeta_indices
    logs = allocate_logs(n_log, {"n": model.n, "m": m, "k": k_h, "l": model.l, "nz": zi.size})
    figures = RunningFigures(m)
    figures.electrics(0.0, None, np.abs(I))
    ledger = EnergyLedger(m)
    motor_idx = plant.drives.actuated_v_indices
    diag_logs: dict[str, np.ndarray] = {}
    # the realism hooks (mobman_pin.plant.contact, mobman_pin.plant.sensors): None for the ideal plant
    stepper, sensors = _realism(plant, dt_control)
    main_step = stepper.step if stepper is not None else plant.step
    pred_step = stepper.predict if stepper is not None else plant.step
    extra_logs: dict[str, np.ndarray] = {}
    extra_units: dict[str, str] = {}
    cmd: CurrentLoop | None = None
    shipped: type | None = None  # the shipped loop the command behaves as, None: its own
    ref = reference(0.0)
    sat_count = 0
    error: SimulationDivergedError | ControllerFaultError | None = None
    interrupted = False
    li = 0
    k = 0
    t = 0.0
    loop_name = None
    wall0 = time.perf_counter()
    bar = _progress(duration, enabled=progress)
    try:
        timer.__enter__()
        if reset_fault is not None:
            raise reset_fault
        for k in range(n_steps + 1):
            t = k * dt_sim
            # the plant at step k: v projected, then forces and the contact force lambda_h(t)
            st = main_step(q, v, I, t, project=project)
            if stepper is not None and stepper.switched:
                q = st.q  # an impact removes the penetration (mobman_pin/plant/contact.py)
                v_prev = a1_prev = None  # a contact switch: AB2 restarts with a Heun step
            v = st.v
            bad: tuple[str, float, float | None] | None = None
            state_bad = _nonfinite((("q", q), ("v", v), ("I", I), ("qdd", st.qdd)))
            if k % ce == 0:
                if interrupt_pending():  # a Ctrl-C that an import or a library swallowed
                    raise KeyboardInterrupt
                ref = reference(t)
                meas = Measurement(t, q, v, I, st.lambda_h)  # read-only copies: its own
                if sensors is not None and state_bad is None:
                    meas = sensors.measure(meas)
                    # a sensor model that gives a non-finite value from a finite state
                    which = _nonfinite((("q", meas.q), ("v", meas.v), ("I", meas.I),
                                        ("lambda_h", meas.lambda_h)))
                    if which is not None:
                        value = getattr(meas, which)
                        bad = (measurement_signal(which, value[~np.isfinite(value)][0]),
                               float("nan"), None)
                if state_bad is None and bad is None:  # else no update: the run stops here
                    try:
                        cmd = timed_update(controller, meas, ref, timer)
                        # a loop's voltage(I) is the controller's code too
                        cmd = timed_call(timer, "voltage", check_command, cmd, I, controller)
                    except KeyboardInterrupt:
                        raise
                    except BaseException as e:  # the controller's own code: a fault, data kept
                        fault = controller_fault(e, controller, "update", t)
                        if fault is None:
                            raise
                        raise fault from e
                    loop_name = loop_name or type(cmd).__name__
                    shipped = shipped_loop(cmd)
            if bad is not None:  # a sensor's fault: the run stops at this sample
                pass
            elif state_bad is not None:
                bad = (state_bad, float("nan"), None)
            else:
                # a separated tool (unilateral contact) has a gap and a normal velocity
                touching = getattr(st, "in_contact", True)
                worsts = [(name, float(np.abs(val).max()) if val.size else 0.0)
                          for name, val in (("h", st.h if touching else st.h[:0]),
                                            ("A v", st.Av),
                                            ("J v", st.Jv if touching else st.Jv[:0]))]
                figures.residuals(t, worsts[0][1], worsts[1][1], worsts[2][1])
                for name, worst in worsts:
                    if worst > residual_bound:
                        bad = (f"constraint residual {name}", worst, residual_bound)
                        break
            # electrics over the coming step (the applied voltages are logged with the state)
            el = None
            if bad is None and k < n_steps:
                assert cmd is not None
                try:
                    el = (plant.electrical_advance(I, cmd, v, dt_sim) if shipped is not None
                          else timed_call(timer, "current loop", plant.electrical_advance, I,
                                          cmd, v, dt_sim))  # a loop of its own: its code
                    figures.electrics(t, el.v_peak, el.I_peak)
                    ledger.add(el.energy)
                except CurrentLoopError as e:
                    bad = (f"current loop ({e})", float("nan"), None)
                except KeyboardInterrupt:
                    raise
                except BaseException as e:  # the controller's current loop
                    fault = controller_fault(e, controller, None, t)
                    if fault is None:
                        raise
                    raise fault from e
            figures.step(t, el.voltage if el is not None else None, I)
            if (k % log_every == 0 or bad is not None) and li < n_log:
                diag = loop_diagnostics(cmd, controller, t) if cmd is not None else []
                # a step mean; where no step follows (the last row, a fault): NaN
                volt = el.voltage if el is not None else np.nan
                logs["t"][li] = t
                logs["q"][li] = q
                logs["v"][li] = v
                logs["I"][li] = I
                logs["voltage"][li] = volt
                logs["saturated"][li] = el.saturated if el is not None else False
                logs["I_ref"][li] = (cmd.I_ref if cmd is not None and cmd.I_ref is not None
                                     else np.nan)
                logs["tau"][li] = plant.torque_per_current * I
                logs["lambda_h"][li] = st.lambda_h
                logs["lambda_d"][li] = ref.lambda_d
                logs["zeta"][li] = q[zi]
                logs["zeta_d"][li] = ref.zeta
                logs["zeta_dot_d"][li] = ref.zeta_dot
                logs["h"][li] = st.h
                logs["Av"][li] = st.Av
                logs["Jv"][li] = st.Jv
                if st.contact_points.shape[0]:
                    logs["contact_point"][li] = st.contact_points[0]
                for name, val in diag:
                    arr = diag_logs.get(name)
                    if arr is None:
                        arr = diag_logs[name] = np.full((n_log, val.size), np.nan)
                    if arr.shape[1] != val.size:
                        raise ControllerFaultError(
                            controller_label(controller), t, "diagnostics", "ValueError",
                            f"diagnostic {name!r} has {val.size} values, {arr.shape[1]} before")
                    arr[li] = val
                extra = dict(sensors.last.items()) if sensors is not None else {}
                if stepper is not None:
                    extra.update({k_: u_[0] for k_, u_ in stepper.log_values(st).items()})
                    extra_units.update({k_: u_[1] for k_, u_ in stepper.log_values(st).items()})
                for name, val in extra.items():
                    arr = extra_logs.get(name)
                    val = np.atleast_1d(np.asarray(val, float))
                    if arr is None:
                        arr = extra_logs[name] = np.full((n_log, val.size), np.nan)
                    arr[li] = val
                li += 1
            # faults: the failing sample is logged above, then the run stops
            if bad is not None:
                raise SimulationDivergedError(t, *bad)
            if k == n_steps:
                break
            assert el is not None
            if el.saturated:
                sat_count += 1
            # mechanics (Heun, or semi-implicit Euler) with the step's mean current
            a1 = st.qdd + st.acceleration_change(el.I_mean - I)
            q_start = q
            if integrator == "heun" or (ab2 and v_prev is None):
                q_p = q + dt_sim * v
                v_p = v + dt_sim * a1
                a2 = pred_step(q_p, v_p, el.I_mean, t + dt_sim, project=False).qdd
                if ab2:
                    v_prev, a1_prev = v, a1
                q = q + (0.5 * dt_sim) * (v + v_p)
                v = v + (0.5 * dt_sim) * (a1 + a2)
            elif ab2:
                assert v_prev is not None and a1_prev is not None
                v_new = v + dt_sim * (1.5 * a1 - 0.5 * a1_prev)
                q = q + dt_sim * (1.5 * v - 0.5 * v_prev)
                v_prev, a1_prev = v, a1
                v = v_new
            else:
                v = v + dt_sim * a1
                q = q + dt_sim * v
            # the mechanics' work over the step (signals.EnergyLedger.mechanics)
            dq = q - q_start
            d_mean = (0.5 * (plant.disturbance(t) + plant.disturbance(t + dt_sim))
                      if plant.disturbance is not None else None)
            ledger.mechanics(
                float(np.dot(plant.torque_per_current * el.I_mean, dq[motor_idx])),
                -float(np.dot(d_mean, dq)) if d_mean is not None else 0.0,
                dt_sim * float(getattr(st, "friction_power", 0.0)) if stepper is not None else 0.0)
            I = el.I
            bar.update(t)
    except SimulationDivergedError as e:
        error = e
    except ControllerFaultError as e:  # the controller's own code failed: the data up to then
        error = e
    except KeyboardInterrupt:  # Ctrl-C: the data up to now is returned, marked interrupted
        acknowledge_interrupt()
        interrupted = True
    except numerical_faults() as e:  # a singular KKT system or partition mid-run: a divergence
        error = SimulationDivergedError(t, numerical_signal(e), float("nan"))
    finally:
        timer.__exit__()
        bar.close()
    wall = time.perf_counter() - wall0
    signals = {k_: (arr[:li], SIGNAL_UNITS[k_]) for k_, arr in logs.items()}
    for name, arr in diag_logs.items():
        signals[f"diag_{name}"] = (arr[:li], "")
    if sensors is not None:
        extra_units.update(sensors.UNITS)
    for name, arr in extra_logs.items():
        unit = extra_units.get(name, "")
        signals[name] = ((arr[:li, 0] > 0.5) if unit == "bool" else
                         arr[:li, 0] if name == "friction_power" else arr[:li], unit)
    info = {"wall_time_s": wall, "steps": k, "saturated_steps": sat_count,
            "dt_sim": dt_sim, "dt_control": dt_control, "log_every": log_every,
            "engine": "python", "integrator": integrator,
            "electrical_substeps": plant.electrical_substeps, "current_loop": loop_name,
            "joint_names": list(model.robot.joint_names),
            "motor_joints": list(model.robot.actuated_joints),
            "motion_coordinates": list(model.motion),
            "figures": figures_dict(figures.as_core(), plant.torque_per_current,
                                    list(model.robot.actuated_joints))}
    if interrupted:
        info.update(interrupted=True, interrupted_at_s=t)
    if stepper is not None:
        info["contact_model"] = plant.contact.describe() if plant.contact else ""
        info["contact_events"] = stepper.events
    core = ledger.as_core()
    info["energy"] = energy_dict(core, list(model.robot.actuated_joints),
                                 mechanics_ledger(core, signals, model, info.get("contact_events")))
    if sensors is not None:
        info["sensors"] = plant.sensors.channels() if plant.sensors else []
    return SimulationResult(signals, info, error)


def _nonfinite(named) -> str | None:
    """The name of the first of (name, array) pairs holding a NaN or inf, or None."""
    for name, x in named:
        if not math.isfinite(float(x.sum())) and not np.isfinite(x).all():
            return name
    return None


def _realism(plant: Plant, dt_control: float):
    """The run's contact stepper and sensor suite (None, None for the ideal plant)."""
    stepper = sensors = None
    if plant.contact is not None and not plant.contact.ideal:
        from mobman_pin.plant.contact import ContactStepper

        stepper = ContactStepper(plant)
    if plant.sensors is not None and plant.sensors.channels():
        from mobman_pin.plant.sensors import SensorSuite

        sensors = SensorSuite.for_plant(plant, dt_control)
    return stepper, sensors
