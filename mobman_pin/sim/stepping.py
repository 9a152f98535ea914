"""Step the closed loop yourself: reset, hand it a command, advance a control period, read.

:class:`SteppedRun` owns one run of either engine, stopped at every control instant:
:meth:`~SteppedRun.reset` starts it (t = 0, the controller reset, the first measurement),
:meth:`~SteppedRun.step` gives the command of the coming control period(s) and advances them.
The command is the run's own controller's (``None``: what :func:`~mobman_pin.sim.loop.simulate`
does), a :class:`~mobman_pin.control.CurrentLoop` (a shipped loop:
:class:`~mobman_pin.control.current_loops.VoltageOutput`, ``PICurrentLoop``,
``RobustCurrentLoop``, or one of your own), or motor voltages [V] (a
:class:`~mobman_pin.control.current_loops.VoltageOutput`). Each step returns a :class:`Step`:
the measurement the controller would get (the sensor models applied), the reference, the true
and measured contact force, the constraint residuals and the run's events.

There is one implementation of each engine's loop: the python engine's is
:class:`~mobman_pin.sim.loop.PythonRun` (what simulate() runs), the compiled engine's the C++
``ClosedLoop`` behind :class:`~mobman_pin.sim.compiled.CompiledRun` (what simulate_compiled()
runs); stepping pauses them at the control instants and changes no arithmetic, so stepping the
run's own controller to the end gives simulate()'s result to round-off (tests/test_stepping.py:
1e-12 of each signal's scale, both engines). :meth:`~SteppedRun.result` is that
:class:`~mobman_pin.sim.loop.SimulationResult`.

The public class is :class:`mobman_pin.Simulation` (:mod:`mobman_pin.scenarios.stepping`),
built from a scenario or from simulate()'s arguments (:meth:`SteppedRun.from_parts`); it adds
``save(out)``, the run folder ``mobman simulate --out`` writes.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from mobman_pin.control import Controller, CurrentLoop, Measurement, NominalModel, Reference
from mobman_pin.control.current_loops import VoltageOutput
from mobman_pin.defaults import DEFAULT_INTEGRATOR, DT_CONTROL, DT_SIM, LOG_EVERY, RESIDUAL_BOUND
from mobman_pin.exceptions import (
    ControllerFaultError,
    SimulationDivergedError,
    SimulationEndedError,
    SimulationSetupError,
)
from mobman_pin.sim.faults import numerical_faults

_NUMERICAL = numerical_faults()
_packed = Measurement.packed
_refcount = sys.getrefcount


def _readonly(size: int) -> np.ndarray:
    """A read-only float64 buffer for the C++ side to write into (observe_into)."""
    buf = np.empty(size)
    buf.flags.writeable = False
    return buf

__all__ = ["DriveLimits", "SimulationEndedError", "Step", "SteppedRun"]


@dataclass(frozen=True)
class DriveLimits:
    """What bounds a command, per motor (m,).

    Attributes:
        v_max: the supply voltage [V] (a command past it is clipped), or None for no limit.
        I_rated: the rated current [A] (the URDF's effort limit over G_r K_N; NaN: unknown).
        I_peak: the stall current the supply can drive, v_max / R_a [A] (NaN without a supply
            limit).
    """

    v_max: np.ndarray | None
    I_rated: np.ndarray
    I_peak: np.ndarray


class Step(NamedTuple):
    """What one :meth:`SteppedRun.step` (or :meth:`~SteppedRun.reset`) hands back.

    Everything is the caller's own (copies or read-only arrays the engine never writes again);
    a named tuple (immutable, cheap to make: a step of the compiled engine is tens of us), so
    ``step._replace(...)`` gives a changed copy.

    Attributes:
        t: time of the control instant the run stopped at [s].
        measurement: what the controller sees at t (the sensor models applied).
        reference: the reference at t.
        force: the true contact force lambda_h (k,) [N].
        force_measured: the measured contact force (k,) [N] (the force sensor's output).
        residuals: the constraint residuals at t: ``"h"`` max |h| [m], ``"Av"`` max |A v| and
            ``"Jv"`` max |J v| [m/s] (J v and h are 0 for a separated tool).
        events: what happened over the last period or at t: ``"saturation"`` (a drive's
            voltage clipped at its supply), ``"contact_loss"`` (the tool separated, or the
            true contact force at or below 0), ``"fault"`` (the controller's code failed),
            ``"diverged"`` (a residual past its bound, a non-finite state, a numerical
            failure).
        done: the run has ended (duration reached, or a fault): further steps raise.
        fault: the exception that ended the run (a
            :class:`~mobman_pin.exceptions.ControllerFaultError` or
            :class:`~mobman_pin.exceptions.SimulationDivergedError`), or None.
        saturated: whether a drive's voltage was clipped in any step of the last period.
        voltage: the mean applied voltage over the last control period (m,) [V] (zeros after
            reset).
    """

    t: float
    measurement: Measurement
    reference: Reference
    force: np.ndarray
    force_measured: np.ndarray
    residuals: dict[str, float]
    events: tuple[str, ...]
    done: bool
    fault: BaseException | None
    saturated: bool
    voltage: np.ndarray


class _Caller:
    """Who gave an external command (named in check_command's message)."""

    name = "step(command)"


_CALLER = _Caller()


def _ro(x: np.ndarray) -> np.ndarray:
    x = np.array(x, float)
    x.flags.writeable = False
    return x


class SteppedRun:
    """One run of either engine, stepped a control period at a time (see the module).

    Build it with :meth:`from_parts` (simulate()'s arguments) or as a
    :class:`mobman_pin.Simulation` from a scenario. Attributes (read-only): ``dt_control``,
    ``dt_sim`` [s], ``duration`` [s], ``n_motors``, ``motor_names``, ``motion`` (the motion
    coordinates' names), ``engine`` ("python" or "compiled") and ``engine_reason``, ``plant``,
    ``controller``, ``nominal``, ``reference``, ``limits`` (:class:`DriveLimits`).
    """

    # -- construction ---------------------------------------------------------------------------

    @classmethod
    def from_parts(cls, plant: Any, controller: Controller, nominal: NominalModel,
                   reference: Callable[[float], Reference], q0: np.ndarray, v0: np.ndarray,
                   duration: float, *, engine: str | None = None, dt_sim: float = DT_SIM,
                   dt_control: float = DT_CONTROL, log_every: int = LOG_EVERY,
                   residual_bound: float = RESIDUAL_BOUND, I0: np.ndarray | None = None,
                   integrator: str = DEFAULT_INTEGRATOR, update_limit_s: float | None = None,
                   seed: int | None = None):
        """A stepped run of :func:`~mobman_pin.sim.loop.simulate`'s arguments.

        Args:
            plant: the true plant.
            controller: the controller (reset by :meth:`reset` with ``nominal``).
            nominal: what the controller knows.
            reference: t [s] -> :class:`~mobman_pin.control.Reference`.
            q0: start configuration (n,) on both constraint manifolds [m, rad].
            v0: start velocity (n,) on both constraint manifolds [m/s, rad/s].
            duration: run length [s].
            dt_sim: integration step [s].
            dt_control: control period [s], a multiple of dt_sim (one :meth:`step`).
            log_every: log one sample every this many integration steps.
            residual_bound: the constraint residual past which the run diverges [m, m/s].
            I0: start currents (m,) [A] (default zero).
            integrator: "heun", "euler" or "ab2".
            update_limit_s: the longest wall time one controller update may take [s] or None.
            engine: "compiled", "python" or None (the compiled engine when it can run these
                parts, else the python engine).
            seed: the sensors' noise seed (``plant.seed``), or None for the plant's own.

        Nothing runs until :meth:`reset`.
        """
        self = cls.__new__(cls)
        self._setup_parts(plant, controller, nominal, reference, q0, v0, duration, engine=engine,
                          dt_sim=dt_sim, dt_control=dt_control, log_every=log_every,
                          residual_bound=residual_bound, I0=I0, integrator=integrator,
                          update_limit_s=update_limit_s, seed=seed)
        return self

    def _setup_parts(self, plant, controller, nominal, reference, q0, v0, duration, *,
                     engine, dt_sim, dt_control, log_every, residual_bound, I0, integrator,
                     update_limit_s, seed, engine_reason: str | None = None,
                     limits: DriveLimits | None = None) -> None:
        if engine not in (None, "auto", "compiled", "python"):
            raise SimulationSetupError(f"engine must be 'compiled', 'python' or None, got {engine!r}")
        why = None
        if engine != "python":
            from mobman_pin.sim.compiled import unsupported_reason

            why = unsupported_reason(plant, controller, nominal, integrator=integrator)
            if why is not None and engine == "compiled":
                from mobman_pin.sim._engine import CompiledEngineUnavailableError

                raise CompiledEngineUnavailableError(
                    f"the compiled engine cannot run this simulation: {why}; use engine='python'")
        self.engine = "python" if engine == "python" or why is not None else "compiled"
        self.engine_reason = engine_reason or (
            "requested" if engine in ("python", "compiled") else
            "every part has a compiled implementation" if why is None else
            f"the compiled engine cannot run it: {why}")
        self.plant, self.controller, self.nominal, self.reference = (plant, controller, nominal,
                                                                      reference)
        n, m = plant.model.n, plant.motors.n_motors
        self._q0, self._v0 = np.array(q0, float), np.array(v0, float)
        self._I0 = np.zeros(m) if I0 is None else np.array(I0, float)
        self.duration = float(duration)
        self.dt_sim, self.dt_control = float(dt_sim), float(dt_control)
        self._kw = dict(dt_sim=dt_sim, dt_control=dt_control, log_every=log_every,
                        residual_bound=residual_bound, integrator=integrator,
                        update_limit_s=update_limit_s)
        self.residual_bound = float(residual_bound)
        self._ce = int(round(dt_control / dt_sim))
        self._n_steps = int(round(self.duration / self.dt_sim))
        self._m_shape = (plant.motors.n_motors,)
        self._fast = False
        self.n_motors = m
        self._n = n
        self.motor_names = list(plant.model.robot.actuated_joints)
        self.motion = list(plant.model.motion)
        if seed is not None:
            plant.seed = int(seed)
        if limits is None:
            vm = plant.motors.v_max
            v_max = None if vm is None else np.broadcast_to(np.asarray(vm, float), (m,)).copy()
            R = np.broadcast_to(np.asarray(plant.motors.R_a, float), (m,))
            limits = DriveLimits(v_max, np.full(m, math.nan),
                                 np.full(m, math.nan) if v_max is None else v_max / R)
        self.limits = limits
        self._run: Any = None
        self._wall = 0.0

    # -- state ------------------------------------------------------------------------------------

    @property
    def t(self) -> float:
        """The present time [s] (a control instant)."""
        self._need_run()
        return float(self._run.t if self.engine == "python" else self._run.sim.time)

    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q (n,) [m, rad], v (n,) [m/s, rad/s], I (m,) [A]) now: the true state (copies).

        v is the velocity after this instant's projection onto the constraints (the one the
        plant's step used).
        """
        self._need_run()
        if self.engine == "python":
            r = self._run
            return r.q.copy(), r.v.copy(), r.I.copy()
        return self._run.sim.state()

    @property
    def q(self) -> np.ndarray:
        """The true configuration (n,) [m, rad] (a copy)."""
        return self.state()[0]

    @property
    def v(self) -> np.ndarray:
        """The true velocity (n,) [m/s, rad/s] (a copy)."""
        return self.state()[1]

    @property
    def I(self) -> np.ndarray:  # noqa: E743 - the motor currents' name throughout the package
        """The true motor currents (m,) [A] (a copy)."""
        return self.state()[2]

    @property
    def done(self) -> bool:
        """Whether the run has ended (its duration reached, or a fault)."""
        return self._run is not None and self._ended

    @property
    def fault(self) -> BaseException | None:
        """The fault that ended the run, or None."""
        return None if self._run is None else self._fault

    def set_state(self, q: np.ndarray | None = None, v: np.ndarray | None = None,
                  I: np.ndarray | None = None) -> Step:  # noqa: E741
        """Replace the true state at the present control instant; returns the new :class:`Step`.

        Args:
            q: configuration (n,) [m, rad], or None to keep it.
            v: velocity (n,) [m/s, rad/s], or None to keep it.
            I: motor currents (m,) [A], or None to keep them.

        The state must be finite and on the constraint manifolds within ``residual_bound``
        (|h(q)| [m], |A(q) v|, |J(q) v| [m/s]; a separated tool of a unilateral contact model
        may have a gap h > 0). At t = 0 the run starts again from this state (the controller
        reset, as :meth:`reset`); later, this instant's plant step and measurement are taken
        again from it (a sensor with memory takes it as one more sample; the python engine
        draws new noise for it, the compiled engine reuses the instant's draw), and AB2
        restarts with a Heun step. :meth:`reset` goes back to the run's own start state.

        Raises:
            SimulationSetupError: a wrong size, a non-finite value or a state off the
                constraints (the message says which and how to fix it).
            SimulationEndedError: the run has ended.
        """
        self._need_live()
        q0, v0, I0 = self.state()
        q1 = self._vector(q0 if q is None else q, self._n, "q", "[m, rad]")
        v1 = self._vector(v0 if v is None else v, self._n, "v", "[m/s, rad/s]")
        I1 = self._vector(I0 if I is None else I, self.n_motors, "I", "[A]")
        self._check_manifolds(q1, v1)
        if self._k() == 0:
            self._start(q1, v1, I1)
        else:
            with _Timer(self._run.timer):
                self._run.set_state(q1, v1, I1)
                if self.engine == "python":
                    self._run.advance(self._run.k + 1)
        return self._observe()

    def _vector(self, x: object, size: int, name: str, unit: str) -> np.ndarray:
        try:
            a = np.array(x, dtype=float)
        except (TypeError, ValueError) as e:
            raise SimulationSetupError(f"set_state: {name} must be {size} real numbers {unit}: {e}"
                                       ) from None
        if a.shape != (size,):
            raise SimulationSetupError(f"set_state: {name} must have shape ({size},) {unit}, "
                                       f"got {a.shape}")
        if not np.isfinite(a).all():
            bad = int(np.flatnonzero(~np.isfinite(a))[0])
            raise SimulationSetupError(f"set_state: {name}[{bad}] = {a[bad]} is not finite")
        return a

    def _check_manifolds(self, q: np.ndarray, v: np.ndarray) -> None:
        model = self.plant.model
        terms = model.evaluate(q, v)
        h = np.asarray(terms.h, float)
        Av = np.asarray(terms.A, float) @ v
        Jv = np.asarray(terms.J, float) @ v
        contact = getattr(self.plant, "contact", None)
        unilateral = contact is not None and getattr(contact, "unilateral", False)
        bound = self.residual_bound
        separated = unilateral and h.size and float(h.min()) > bound
        worst_h = 0.0 if separated else (float(np.abs(h).max()) if h.size else 0.0)
        fix = ("(mobman_pin.model.initial.consistent_initial_state(model, q_guess, zeta_dot) "
               "gives a q on the contact and a v on both manifolds)")
        if worst_h > bound:
            raise SimulationSetupError(
                f"set_state: q is off the contact constraint: |h(q)| = {worst_h:.3g} m > the "
                f"residual bound {bound:g} m {fix}")
        for name, r in (("A(q) v", Av), ("J(q) v", Jv[:0] if separated else Jv)):
            worst = float(np.abs(r).max()) if r.size else 0.0
            if worst > bound:
                raise SimulationSetupError(
                    f"set_state: v is off the {'wheel' if name[0] == 'A' else 'contact'} "
                    f"constraint: |{name}| = {worst:.3g} m/s > the residual bound {bound:g} m/s "
                    f"{fix}")

    # -- running ----------------------------------------------------------------------------------

    def reset(self, seed: int | None = None) -> Step:
        """Start the run again at t = 0 from its start state; returns the first :class:`Step`.

        Args:
            seed: the sensors' noise seed (``plant.seed``): the same seed gives the same noise,
                so the same run; None keeps the present one.

        The controller is reset (``controller.reset(nominal, 0)``); a fault of its reset ends the
        run at once (the Step's ``fault``).
        """
        if seed is not None:
            self.plant.seed = int(seed)
        self._start(self._q0, self._v0, self._I0)
        return self._observe()

    def _start(self, q0: np.ndarray, v0: np.ndarray, I0: np.ndarray) -> None:
        kw = self._kw
        self._fault: BaseException | None = None
        self._ended = False
        self._interrupted = False
        self._wall = time.perf_counter()  # the run's start (result's wall_time_s)
        run: Any
        if self.engine == "python":
            from mobman_pin.sim.loop import PythonRun

            run = PythonRun(self.plant, self.controller, self.nominal, self.reference, q0, v0,
                            self.duration, I0=I0, pause=True, **kw)
        else:
            from mobman_pin.sim.compiled import prepare

            run = prepare(self.plant, self.controller, self.nominal, self.reference, q0, v0,
                          self.duration, I0=I0, pause=True, **kw)
        self._run = run
        self._sat_seen = 0.0
        # the compiled fast path: no Python controller, no time limit on a loop's own code
        self._fast = (self.engine == "compiled" and not run.external
                      and run.timer.limit is None)
        if self.engine == "compiled":
            self._sim = run.sim
            n, m, k = self._n, self.n_motors, self.plant.model.k
            self._meas_layout = {"q": (0, n), "v": (n, 2 * n), "I": (2 * n, 2 * n + m),
                                 "lambda_h": (2 * n + m, 2 * n + m + k)}
            # observe_into's buffer: the measurement, the true I, lambda_h, the period's
            # voltage, then the 7 numbers of its docstring; (lambda_h, voltage, tail) starts
            self._obs = (2 * n + 2 * m + k, 2 * n + 2 * m + 2 * k, 2 * n + 3 * m + 2 * k)
            self._obs_size = 2 * n + 3 * m + 2 * k + 7
            self._lam_meas = self._meas_layout["lambda_h"]
            self._pool = [_readonly(self._obs_size), _readonly(self._obs_size)]
            self._turn = 0
        if run.reset_fault is not None:
            self._fault = run.reset_fault
            self._ended = True
            return
        self._go(1)

    def _k(self) -> int:
        r = self._run
        return int(r.k if self.engine == "python" else r.sim.step)

    def _go(self, steps: int) -> None:
        """Advance ``steps`` integration steps at most (the run pauses at a control instant)."""
        from mobman_pin.sim.faults import numerical_faults, numerical_signal

        run = self._run
        try:
            with _Timer(run.timer):
                if self.engine == "python":
                    run.advance(run.k + steps)
                else:
                    run.advance(steps)
        except ControllerFaultError as e:
            self._fault, self._ended = e, True
        except numerical_faults() as e:
            self._fault = SimulationDivergedError(self.t, numerical_signal(e), float("nan"))
            self._ended = True
        except KeyboardInterrupt:
            self._interrupted = self._ended = True
            raise
        if run.done and not self._ended:
            self._ended = True
            if self.engine == "python":
                self._fault = run.error
            else:
                f = run.sim.fault
                if f is not None:
                    self._fault = run.result().error
        elif not self._ended and not run.waiting:  # pragma: no cover - a logic error
            raise SimulationSetupError("the run stopped between control instants")

    def _command(self, cmd: CurrentLoop | None) -> None:
        """The command of the present instant (the run waiting), its faults ending the run."""
        run = self._run
        try:
            with _Timer(run.timer):
                run.command(cmd, external=_CALLER)
        except ControllerFaultError as e:
            self._fault, self._ended = e, True

    def step(self, command: CurrentLoop | np.ndarray | None = None, n: int = 1) -> Step:
        """Hold ``command`` for ``n`` control periods (``n * dt_control`` [s]); the new Step.

        Args:
            command: None for the run's own controller (its update at every control instant,
                as simulate() calls it); a :class:`~mobman_pin.control.CurrentLoop` (held for
                the n periods: a PI loop's integral goes on across them); or motor voltages
                (m,) [V] (a :class:`~mobman_pin.control.current_loops.VoltageOutput`). It is
                checked with :func:`~mobman_pin.control.check_command` (a
                :class:`~mobman_pin.exceptions.ControllerError` naming ``step(command)``).
            n: control periods to advance (>= 1); fewer when the run ends first.

        At the last instant of the run (its duration) the same command is given once more (as
        simulate() updates the controller there: the last log row's I_ref), and the Step is
        ``done``. A controller fault or a divergence ends the run: the Step's ``fault`` and
        ``events`` say so, and further steps raise :class:`SimulationEndedError`.
        """
        if self._ended or self._run is None:
            self._need_live()
        if self._fast and n == 1:
            if command is None or isinstance(command, CurrentLoop):
                return self._fast_step(command)
            if type(command) is np.ndarray and command.shape == self._m_shape \
                    and command.dtype == np.float64:
                return self._fast_step(command)
        if isinstance(command, (np.ndarray, list, tuple)):
            v = np.asarray(command, dtype=float)
            if v.shape != self._m_shape:
                raise SimulationSetupError(
                    f"step: voltages must have shape ({self.n_motors},) [V] (one per motor: "
                    f"{', '.join(self.motor_names)}), got {v.shape}")
            command = VoltageOutput(v)
        elif command is not None and not isinstance(command, CurrentLoop):
            raise SimulationSetupError(
                f"step: command must be None, a CurrentLoop or an array of {self.n_motors} "
                f"voltages [V], got {type(command).__name__}")
        if int(n) != n or n < 1:
            raise SimulationSetupError(f"step: n must be a positive integer, got {n!r}")
        sat0 = self._saturated_steps()
        ce = self._ce
        for _ in range(int(n)):
            self._command(command)
            if self._ended:
                break
            self._go(ce + 1)
            if self._ended:
                break
            if self._k() >= self._n_steps:  # the last instant: its update, then the end
                self._command(command)
                if not self._ended:
                    self._go(1)
                break
        return self._observe(self._saturated_steps() > sat0)

    def _fast_step(self, cmd: np.ndarray | CurrentLoop | None) -> Step:
        """One period on the compiled engine with no Python controller (see :meth:`step`)."""
        run, sim = self._run, self._sim
        sat0 = self._sat_seen
        try:
            self._give(cmd)
            run.advance(self._ce + 1)
            if sim.waiting == 1 and sim.step >= self._n_steps:  # the last instant
                self._give(cmd)
                run.advance(1)
        except ControllerFaultError as e:  # the code of a current loop of one's own
            self._fault, self._ended = e, True
        except _NUMERICAL as e:
            from mobman_pin.sim.faults import numerical_signal

            self._fault = SimulationDivergedError(self.t, numerical_signal(e), float("nan"))
            self._ended = True
        except KeyboardInterrupt:
            self._interrupted = self._ended = True
            raise
        if sim.waiting != 1 and not self._ended:
            self._ended = True
            if sim.fault is not None:
                self._fault = run.result().error
        return self._observe(None, sat0)

    def _give(self, cmd: np.ndarray | CurrentLoop | None) -> None:
        """The compiled run's command now: its controller (None), voltages or a loop."""
        run = self._run
        if cmd is None:
            run.command(None)
        elif type(cmd) is np.ndarray:
            run.write_back()
            if self._sim.set_voltage_command(cmd, "VoltageOutput"):
                run.cmd = None
            else:  # non-finite voltages: check_command's error, word for word
                run.command(VoltageOutput(cmd), external=_CALLER)
        else:
            run.command(cmd, external=_CALLER)

    def _first_failed(self) -> Step:
        """The Step of a run that failed before its first plant step (its controller's reset).

        The start state is the measurement, the reference is at 0, no force is known (NaN).
        """
        k = self.plant.model.k
        meas = Measurement(0.0, self._q0, self._v0, self._I0, np.full(k, np.nan))
        nan = float("nan")
        return Step(0.0, meas, self.reference(0.0), meas.lambda_h, meas.lambda_h,
                    {"h": nan, "Av": nan, "Jv": nan}, self._fault_events(), True, self._fault,
                    False, _ro(np.zeros(self.n_motors)))

    def _saturated_steps(self) -> int:
        r = self._run
        return int(r.sat_count if self.engine == "python" else r.sim.saturated_steps)

    def _fault_events(self) -> tuple[str, ...]:
        if isinstance(self._fault, ControllerFaultError):
            return ("fault",)
        if isinstance(self._fault, SimulationDivergedError):
            return ("diverged",)
        return ()

    def _observe(self, saturated: bool | None = False, sat0: float = 0.0) -> Step:
        """The Step at the present instant (the last measurement after the end).

        ``saturated`` None: from the compiled engine's saturated-step count against ``sat0``.
        """
        run = self._run
        fault = self._fault
        if ((run.st is None) if self.engine == "python" else
                (run.sim.waiting != 1 and run.sim.log_rows == 0)):
            return self._first_failed()
        if self.engine == "python":
            t = float(run.meas.t)
            meas = run.meas
            st = run.st
            lam = _ro(st.lambda_h)
            touching = bool(getattr(st, "in_contact", True))
            h, Av, Jv = st.h, st.Av, st.Jv
            residuals = {"h": float(np.abs(h).max()) if touching and h.size else 0.0,
                         "Av": float(np.abs(Av).max()) if Av.size else 0.0,
                         "Jv": float(np.abs(Jv).max()) if touching and Jv.size else 0.0}
            loss = not touching or (lam.size > 0 and float(lam.min()) <= 0.0)
            voltage = _ro(run.v_period / run.n_period if run.n_period else run.v_period)
            ref = run.ref
        else:
            # two read-only buffers in turn: the one of the step before last, unless a Step
            # (or a view of its arrays) still holds it
            pool = self._pool
            i = self._turn = 1 - self._turn
            buf = pool[i]
            if _refcount(buf) > 3:
                buf = pool[i] = _readonly(self._obs_size)
            run.sim.observe_into(buf)
            o = self._obs
            h_max, av_max, jv_max, lam_min, touching, sat, t = buf[o[2]:].tolist()
            meas = _packed(t, buf, self._meas_layout)
            if saturated is None:
                saturated = sat > sat0
            self._sat_seen = sat
            loss = touching == 0.0 or lam_min <= 0.0
            ev = (((("contact_loss",) if loss else ()) + (("saturation",) if saturated else ())
                   + (self._fault_events() if fault is not None else ()))
                  if loss or saturated or fault is not None else ())
            lm = self._lam_meas
            return Step(t, meas, self.reference(t), buf[o[0]:o[1]], buf[lm[0]:lm[1]],
                        {"h": h_max, "Av": av_max, "Jv": jv_max}, ev, self._ended, fault,
                        bool(saturated), buf[o[1]:o[2]])
        events: tuple[str, ...] = ("contact_loss",) if loss else ()
        if saturated:
            events += ("saturation",)
        if fault is not None:
            events += self._fault_events()
        return Step(t, meas, ref, lam, meas.lambda_h, residuals, events, self._ended, fault,
                    bool(saturated), voltage)

    def _need_run(self) -> None:
        if self._run is None:
            raise SimulationEndedError("the simulation has not started: call reset() first")

    def _need_live(self) -> None:
        self._need_run()
        if self._ended:
            why = ("it was interrupted" if self._interrupted else
                   f"of a fault at t = {self.t:g} s ({type(self._fault).__name__}: {self._fault})"
                   if self._fault is not None else
                   f"its duration ({self.duration:g} s) is reached")
            raise SimulationEndedError(f"the simulation has ended because {why}: call reset() "
                                       "to start it again")

    # -- results ----------------------------------------------------------------------------------

    def result(self):
        """The :class:`~mobman_pin.sim.loop.SimulationResult` of the steps run so far.

        For a run stepped with its own controller to its end, exactly what
        :func:`~mobman_pin.sim.loop.simulate` (or simulate_compiled) returns (the wall time
        aside); ``info["engine_reason"]`` says why this engine ran.
        """
        self._need_run()
        run = self._run
        res = run.result(time.perf_counter() - self._wall)
        if self._fault is not None:
            res.error = self._fault
        if self._interrupted:
            res.info.update(interrupted=True, interrupted_at_s=self.t)
        res.info["engine_reason"] = self.engine_reason
        return res

    def close(self) -> None:
        """Let go of the run (its C++ loop and logs); :meth:`reset` starts a new one."""
        self._run = None

    def __enter__(self):
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _Timer:
    """The run's UpdateTimer entered around one call (cheap without a limit)."""

    __slots__ = ("timer",)

    def __init__(self, timer) -> None:
        self.timer = timer

    def __enter__(self) -> None:
        if self.timer.limit is not None:
            self.timer.__enter__()

    def __exit__(self, *exc: object) -> None:
        if self.timer.limit is not None:
            self.timer.__exit__()
