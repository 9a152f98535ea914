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
from typing import TYPE_CHECKING, Any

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

__all__ = ["PythonRun", "SimulationResult", "simulate"]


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

    It is :class:`PythonRun` (the loop, its state held in the object) run to its end.
    """
    from mobman_pin.sim.progress import progress as _progress

    run = PythonRun(plant, controller, nominal, reference, q0, v0, duration, dt_sim=dt_sim,
                    dt_control=dt_control, log_every=log_every, residual_bound=residual_bound,
                    I0=I0, project=project, integrator=integrator,
                    update_limit_s=update_limit_s)
    error: SimulationDivergedError | ControllerFaultError | None = None
    interrupted = False
    wall0 = time.perf_counter()
    bar = _progress(duration, enabled=progress)
    try:
        run.timer.__enter__()
        if run.reset_fault is not None:
            raise run.reset_fault
        while not run.done:
            run.advance(run.k + _PY_CHUNK)
            bar.update(run.t)
    except ControllerFaultError as e:  # the controller's own code failed: the data up to then
        error = e
    except KeyboardInterrupt:  # Ctrl-C: the data up to now is returned, marked interrupted
        acknowledge_interrupt()
        interrupted = True
    except numerical_faults() as e:  # a singular KKT system or partition mid-run: a divergence
        error = SimulationDivergedError(run.t, numerical_signal(e), float("nan"))
    finally:
        run.timer.__exit__()
        bar.close()
    res = run.result(time.perf_counter() - wall0)
    if error is not None:
        res.error = error
    if interrupted:
        res.info.update(interrupted=True, interrupted_at_s=run.t)
    return res


#: steps per advance() between progress-bar updates on the python engine
_PY_CHUNK = 64


class PythonRun:
    """The python engine's closed loop, one step at a time (its whole state held here).

    :func:`simulate` is this object advanced to its end and its :meth:`result`; the stepping
    API (:class:`mobman_pin.sim.stepping.Simulation`) drives the same object, so there is one
    implementation of the loop. Its arguments are simulate()'s (units there).

    With ``pause=True`` :meth:`advance` returns at every control instant after the plant's
    step at that instant (the measurement and reference ready: :attr:`measurement`,
    :attr:`reference`) with :attr:`waiting` set; :meth:`command` then gives the command for
    the coming control period (None: the controller's own update, as simulate() calls it;
    or a :class:`~mobman_pin.control.CurrentLoop`), and :meth:`advance` goes on. Without
    ``pause`` the controller is called at every control instant (simulate()).

    A divergence (a residual past its bound, a non-finite state or measurement, a failing
    current loop) ends the run with :attr:`error` set (its failing sample logged), as the
    compiled engine's fault; a controller fault (:class:`ControllerFaultError`), a numerical
    failure and KeyboardInterrupt are raised by :meth:`advance` or :meth:`command`.
    """

    def __init__(self, plant: Plant, controller: Controller, nominal: NominalModel,
                 reference: Callable[[float], Reference], q0: np.ndarray, v0: np.ndarray,
                 duration: float, *, dt_sim: float = DT_SIM, dt_control: float = DT_CONTROL,
                 log_every: int = LOG_EVERY, residual_bound: float = RESIDUAL_BOUND,
                 I0: np.ndarray | None = None, project: bool = True,
                 integrator: str = DEFAULT_INTEGRATOR, update_limit_s: float | None = None,
                 pause: bool = False):
        if integrator not in INTEGRATORS:
            raise SimulationSetupError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
        ce = int(round(dt_control / dt_sim))
        if ce < 1 or abs(ce * dt_sim - dt_control) > 1e-9 * dt_control:
            raise SimulationSetupError(f"dt_control ({dt_control} s) must be a multiple of "
                                       f"dt_sim ({dt_sim} s)")
        self.plant, self.controller, self.reference = plant, controller, reference
        self.duration = duration
        self.dt_sim, self.dt_control, self.control_every = dt_sim, dt_control, ce
        self.log_every, self.residual_bound = log_every, residual_bound
        self.project, self.integrator, self.pause = project, integrator, pause
        self.n_steps = int(round(duration / dt_sim))
        model = plant.model
        m = plant.motors.n_motors
        self.q, self.v = np.array(q0, float), np.array(v0, float)
        self.I = np.zeros(m) if I0 is None else np.array(I0, float)
        if nominal.model.shares_with(model):  # the controller's model is its own (issue 30)
            nominal = NominalModel(nominal.model.detached(), nominal.motors)
        self.nominal = nominal
        self.timer = UpdateTimer(update_limit_s)  # every call into the controller's code is timed
        self.reset_fault = reset_controller(controller, nominal, 0.0, self.timer)
        self.n_log = n_log = self.n_steps // log_every + 1
        zi = model.zeta_indices
        self.logs = allocate_logs(n_log, {"n": model.n, "m": m, "k": model.k, "l": model.l,
                                          "nz": zi.size})
        self.figures = RunningFigures(m)
        self.figures.electrics(0.0, None, np.abs(self.I))
        self.ledger = EnergyLedger(m)
        self.diag_logs: dict[str, np.ndarray] = {}
        # the realism hooks (mobman_pin.plant.contact, mobman_pin.plant.sensors): None for the ideal plant
        self.stepper, self.sensors = _realism(plant, dt_control)
        self.extra_logs: dict[str, np.ndarray] = {}
        self.extra_units: dict[str, str] = {}
        self.v_prev: np.ndarray | None = None  # AB2's previous v and a1 (None: a Heun step next)
        self.a1_prev: np.ndarray | None = None
        self.cmd: CurrentLoop | None = None
        self.shipped: type | None = None  # the shipped loop the command behaves as, None: its own
        self.loop_name: str | None = None
        self.ref = reference(0.0)
        self.meas: Measurement | None = None
        self.st: Any = None  # the plant's step at step k (while paused)
        self.state_bad: str | None = None
        self.sat_count = 0
        self.error: SimulationDivergedError | None = None
        self.li = 0
        self.k = 0  # the step in progress (the next one), its time k dt_sim
        self.stage = 0  # 0: step k from its start; 1: after the command
        self.waiting = False
        self.done = False
        self.v_period = np.zeros(m)  # the sum of the steps' mean voltages since the command [V]
        self.n_period = 0  # and their number

    @property
    def t(self) -> float:
        """The time of the step in progress [s]."""
        return self.k * self.dt_sim

    def command(self, cmd: CurrentLoop | None = None, *, external: object = None) -> None:
        """The command of the control period starting now (the run is :attr:`waiting`).

        Args:
            cmd: None for the controller's own ``update`` (its faults are
                :class:`ControllerFaultError`); else a :class:`CurrentLoop` from the caller,
                checked with :func:`~mobman_pin.control.check_command` (a
                :class:`~mobman_pin.exceptions.ControllerError` naming ``external``).
            external: who gave ``cmd`` (named in check_command's message).
        """
        if not self.waiting:
            raise SimulationSetupError("PythonRun.command: the run is not at a control instant")
        I, t, controller, timer = self.I, self.t, self.controller, self.timer
        if cmd is None:
            assert self.meas is not None
            try:
                new = timed_update(controller, self.meas, self.ref, timer)
                # a loop's voltage(I) is the controller's code too
                new = timed_call(timer, "voltage", check_command, new, I, controller)
            except KeyboardInterrupt:
                raise
            except BaseException as e:  # the controller's own code: a fault, data kept
                fault = controller_fault(e, controller, "update", t)
                if fault is None:
                    raise
                raise fault from e
        else:
            new = check_command(cmd, I, external if external is not None else controller)
        self.cmd = new
        self.v_period = np.zeros(I.size)
        self.n_period = 0
        self.loop_name = self.loop_name or type(new).__name__
        self.shipped = shipped_loop(new)
        self.waiting = False

    def set_state(self, q: np.ndarray, v: np.ndarray, I: np.ndarray) -> None:
        """Replace the state at the present control instant (the run is :attr:`waiting`).

        Step k is taken again from its start (the plant's step with the projection, the
        measurement), and :meth:`advance` returns at this instant again; AB2 restarts with a
        Heun step. q, v (n,) [m, rad, m/s, rad/s], I (m,) [A].
        """
        if not self.waiting:
            raise SimulationSetupError("PythonRun.set_state: the run is not at a control instant")
        self.q, self.v, self.I = (np.array(q, float), np.array(v, float), np.array(I, float))
        self.v_prev = self.a1_prev = None
        self.stage = 0
        self.waiting = False

    def advance(self, k_end: int) -> None:
        """Run the steps up to ``k_end`` (exclusive), the end of the run or a fault.

        With ``pause`` it returns at the next control instant with :attr:`waiting` set.
        """
        if self.waiting:
            raise SimulationSetupError("PythonRun.advance: waiting for a command (command())")
        plant = self.plant
        model = plant.model
        dt_sim, ce, n_steps = self.dt_sim, self.control_every, self.n_steps
        log_every, residual_bound, project = self.log_every, self.residual_bound, self.project
        integrator = self.integrator
        ab2 = integrator == "ab2"
        stepper, sensors, figures, ledger = self.stepper, self.sensors, self.figures, self.ledger
        main_step = stepper.step if stepper is not None else plant.step
        pred_step = stepper.predict if stepper is not None else plant.step
        logs, diag_logs, extra_logs, extra_units = (self.logs, self.diag_logs, self.extra_logs,
                                                    self.extra_units)
        controller, timer, n_log = self.controller, self.timer, self.n_log
        zi = model.zeta_indices
        motor_idx = plant.drives.actuated_v_indices
        q, v, I = self.q, self.v, self.I
        v_prev, a1_prev = self.v_prev, self.a1_prev
        li, k = self.li, self.k
        bad: tuple[str, float, float | None] | None = None
        try:
            while k < k_end and not self.done:
                t = k * dt_sim
                if self.stage == 0:
                    # the plant at step k: v projected, then forces and the contact force lambda_h(t)
                    st = main_step(q, v, I, t, project=project)
                    if stepper is not None and stepper.switched:
                        q = st.q  # an impact removes the penetration (mobman_pin/plant/contact.py)
                        v_prev = a1_prev = None  # a contact switch: AB2 restarts with a Heun step
                    v = st.v
                    bad = None
                    state_bad = _nonfinite((("q", q), ("v", v), ("I", I), ("qdd", st.qdd)))
                    if k % ce == 0:
                        if interrupt_pending():  # a Ctrl-C that an import or a library swallowed
                            raise KeyboardInterrupt
                        self.ref = self.reference(t)
                        meas = Measurement(t, q, v, I, st.lambda_h)  # read-only copies: its own
                        if sensors is not None and state_bad is None:
                            truth, meas = meas, sensors.measure(meas)
                            # a sensor model that gives a non-finite value from a finite state
                            which = _nonfinite((("q", meas.q), ("v", meas.v), ("I", meas.I),
                                                ("lambda_h", meas.lambda_h)))
                            if which is not None:
                                value = getattr(meas, which)
                                bad = (measurement_signal(which, value[~np.isfinite(value)][0]),
                                       float("nan"), None)
                            else:  # the laws take v_hat = H L zeta_dot at the measured q
                                meas = sensors.estimate(meas, truth, self.nominal.model)
                        self.meas = meas
                        if state_bad is None and bad is None:  # else no update: the run stops here
                            self.waiting = True
                            self.st, self.state_bad = st, state_bad
                            self.q, self.v, self.I, self.k = q, v, I, k
                            if self.pause:
                                self.stage = 1
                                return
                            self.command(None)
                else:  # resumed after the command
                    st, state_bad = self.st, self.state_bad
                    bad = None
                self.stage = 0
                cmd, shipped = self.cmd, self.shipped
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
                if el is not None:  # the period's applied voltage (the stepping API's Step)
                    self.v_period += el.voltage
                    self.n_period += 1
                figures.step(t, el.voltage if el is not None else None, I)
                if (k % log_every == 0 or bad is not None) and li < n_log:
                    diag = loop_diagnostics(cmd, controller, t) if cmd is not None else []
                    # a step mean; where no step follows (the last row, a fault): NaN
                    volt = el.voltage if el is not None else np.nan
                    ref = self.ref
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
                    self.error = SimulationDivergedError(t, *bad)
                    self.done = True
                    break
                if k == n_steps:
                    self.done = True
                    break
                assert el is not None
                if el.saturated:
                    self.sat_count += 1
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
                k += 1
        finally:
            self.q, self.v, self.I = q, v, I
            self.v_prev, self.a1_prev = v_prev, a1_prev
            self.li, self.k = li, k

    def result(self, wall_time: float = float("nan")) -> SimulationResult:
        """The :class:`SimulationResult` of the steps run so far (simulate()'s)."""
        plant, model, li = self.plant, self.plant.model, self.li
        sensors, stepper = self.sensors, self.stepper
        signals = {k_: (arr[:li], SIGNAL_UNITS[k_]) for k_, arr in self.logs.items()}
        for name, arr in self.diag_logs.items():
            signals[f"diag_{name}"] = (arr[:li], "")
        extra_units = dict(self.extra_units)
        if sensors is not None:
            extra_units.update(sensors.UNITS)
        for name, arr in self.extra_logs.items():
            unit = extra_units.get(name, "")
            signals[name] = ((arr[:li, 0] > 0.5) if unit == "bool" else
                             arr[:li, 0] if name == "friction_power" else arr[:li], unit)
        info = {"wall_time_s": wall_time, "steps": self.k, "saturated_steps": self.sat_count,
                "dt_sim": self.dt_sim, "dt_control": self.dt_control, "log_every": self.log_every,
                "engine": "python", "integrator": self.integrator,
                "electrical_substeps": plant.electrical_substeps, "current_loop": self.loop_name,
                "joint_names": list(model.robot.joint_names),
                "motor_joints": list(model.robot.actuated_joints),
                "motion_coordinates": list(model.motion),
                "figures": figures_dict(self.figures.as_core(), plant.torque_per_current,
                                        list(model.robot.actuated_joints))}
        if stepper is not None:
            info["contact_model"] = plant.contact.describe() if plant.contact else ""
            info["contact_events"] = stepper.events
        core = self.ledger.as_core()
        info["energy"] = energy_dict(core, list(model.robot.actuated_joints),
                                     mechanics_ledger(core, signals, model, info.get("contact_events")))
        if sensors is not None:
            info["sensors"] = plant.sensors.channels() if plant.sensors else []
        return SimulationResult(signals, info, self.error)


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
