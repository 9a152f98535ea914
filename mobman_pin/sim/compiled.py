"""The compiled engine: the whole closed loop of :func:`mobman_pin.sim.loop.simulate` in C++.

:func:`simulate_compiled` takes simulate()'s arguments and returns the same
:class:`~mobman_pin.sim.loop.SimulationResult` (signals with the same names, shapes and units;
``info["engine"] == "compiled"``). The C++ (``mobman_pin._core.ClosedLoop``, src/mobman/) mirrors
the Python engine operation by operation, so both agree to round-off (tests/test_engines.py:
1e-9 of each signal's scale over 2 s runs).

What it implements, and what :func:`unsupported_reason` checks:

* the plant: a :class:`~mobman_pin.plant.plant.Plant` (not a subclass) on a
  :class:`~mobman_pin.model.projections.ConstrainedModel` with the partition null space,
  :class:`~mobman_pin.model.constraints.WheelRolling` wheels and at least one
  :class:`~mobman_pin.model.constraints.PlaneContact`; any disturbance callable (tabulated here at
  every step time t_k and t_k + dt_sim: a scenario's disturbance vectorized, another callable
  called once per time);
* the controller: a :class:`~mobman_pin.controllers.HybridController` (not a subclass) of the
  shipped laws: motion :class:`PassivityMotionLaw`, :class:`RobustMotionLaw`,
  :class:`ComputedTorqueMotionLaw` or :class:`PDMotionLaw`; force :class:`NominalForceLaw`,
  :class:`PrintedForceLaw` or :class:`BoundaryLayerForceLaw`; drive :class:`CurrentDrive`
  with any of its loops (robust, p, pi, voltage); :class:`DeltaSchedule` or none; every built-in
  controller of the registry is such a composition;
* any reference callable (tabulated at the control instants; a tabulated
  :class:`~mobman_pin.scenarios.runner.ScenarioReference` is read from its table);
* the integrators "heun", "euler" and "ab2", with the projection on (``project=True``).

Not implemented (:func:`realism_reason` names them, so "auto" runs python): the plant's sensor
models (``Plant.sensors``, a scenario's ``[sensors]``) and contact model (``Plant.contact``:
unilateral contact, contact friction), docs/realism.md.

The nominal model's terms are computed with the products the laws use (Cbar zeta_dot + G1 as
H^T (M drift + nle), no Coriolis matrix); when the nominal model has the plant's Pinocchio model
and constraints (the shipped scenarios: only the motors' parameters differ), the controller reads
the plant's Pinocchio results at the measured state instead of computing them again.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from mobman_pin.defaults import (
    DEFAULT_INTEGRATOR,
    DT_CONTROL,
    DT_SIM,
    INTEGRATORS,
    LOG_EVERY,
    RESIDUAL_BOUND,
)
from mobman_pin.exceptions import SimulationDivergedError, SimulationSetupError
from mobman_pin.sim import _engine

__all__ = ["CHUNK", "INTEGRATORS", "CompiledRun", "compiled_controller", "controller_reason", "prepare",
           "realism_reason", "simulate_compiled", "unsupported_reason"]

#: the integrators of the compiled engine
#: steps per call into C++ between progress-bar updates
CHUNK = 4000


def _laws():
    from mobman_pin.controllers import HybridController
    from mobman_pin.controllers import laws as L

    motion = {L.PassivityMotionLaw: "passivity", L.RobustMotionLaw: "robust",
              L.ComputedTorqueMotionLaw: "computed_torque", L.PDMotionLaw: "pd"}
    force = {L.NominalForceLaw: "nominal", L.PrintedForceLaw: "printed",
             L.BoundaryLayerForceLaw: "boundary_layer"}
    return HybridController, L, motion, force


def controller_reason(controller) -> str | None:
    """Why the compiled engine has no implementation of this controller, or None if it has."""
    HybridController, L, motion, force = _laws()

    def name(obj) -> str:
        cls = type(obj)
        return (cls.__qualname__ if cls.__module__.startswith("mobman_pin.") else
                f"{cls.__module__}.{cls.__qualname__}")

    if type(controller) is not HybridController:
        return (f"controller {name(controller)} (compiled: a mobman_pin.controllers."
                f"HybridController of the shipped laws)")
    if type(controller.motion) not in motion:
        return f"motion law {name(controller.motion)} (compiled: the shipped laws)"
    if type(controller.force) not in force:
        return f"force law {name(controller.force)} (compiled: the shipped laws)"
    if type(controller.drive) is not L.CurrentDrive:
        return f"drive {name(controller.drive)} (compiled: CurrentDrive)"
    if controller.schedule is not None and type(controller.schedule) is not L.DeltaSchedule:
        return f"schedule {name(controller.schedule)} (compiled: DeltaSchedule)"
    return None


def unsupported_reason(plant, controller, nominal, *, project: bool = True,
                       integrator: str = DEFAULT_INTEGRATOR) -> str | None:
    """Why the compiled engine cannot run this closed loop, or None when it can.

    Checks the extension (:func:`mobman_pin.sim._engine.unavailable_reason`), the plant, the nominal
    model, the controller, ``project`` and ``integrator`` (see the module docstring).
    """
    from mobman_pin.plant.plant import Plant

    why = _engine.unavailable_reason()
    if why is not None:
        return why
    if type(plant) is not Plant:
        return f"plant {type(plant).__name__} (compiled: Plant)"
    for role, model in (("plant", plant.model), ("nominal model", nominal.model)):
        why = _engine.unsupported_reason(model)
        if why is not None:
            return f"the {role}'s {why}"
    if plant.model.k < 1:
        return "no holonomic contact (compiled: at least one PlaneContact)"
    why = realism_reason(plant)
    if why is not None:
        return why
    why = controller_reason(controller)
    if why is not None:
        return why
    if not project:
        return "project=False (compiled: the velocity projection on)"
    if integrator not in INTEGRATORS:
        return f"integrator {integrator!r} (compiled: {', '.join(INTEGRATORS)})"
    return None


def realism_reason(plant) -> str | None:
    """The plant's sensor models and contact model that only the python engine implements, named.

    These are the realistic sensors and contact of issue 16; None for the ideal plant.
    """
    parts = []
    sensors = getattr(plant, "sensors", None)
    if sensors is not None and sensors.channels():
        parts.append(f"sensor models [sensors] ({', '.join(sensors.channels())})")
    contact = getattr(plant, "contact", None)
    if contact is not None and not contact.ideal:
        parts.append(contact.describe())
    if not parts:
        return None
    return f"{' and '.join(parts)} (compiled: ideal sensors and contact; python engine only)"


def compiled_controller(controller, nominal) -> dict:
    """The controller's description for ``_core.ClosedLoop`` (after ``controller.reset``)."""
    _, L, motion, force = _laws()
    m, f, d, s = controller.motion, controller.force, controller.drive, controller.schedule
    vec = lambda x: np.atleast_1d(np.asarray(x, float)).ravel()  # noqa: E731
    g: dict[str, object] = {}
    kind_m = motion[type(m)]
    if kind_m in ("passivity", "robust"):
        g.update(K_p=vec(m.K_p), k_zeta=vec(m.k_zeta), K_i=vec(m.K_i))
        if kind_m == "robust":
            g.update(c=vec(m.c), W=vec(m.W), rho=float(m.rho))
    elif kind_m == "computed_torque":
        g.update(K_pp=vec(m.K_pp), K_v=vec(m.K_v))
    else:
        g.update(K_p=vec(m.K_p), K_v=vec(m.K_v))
    kind_f = force[type(f)]
    g["K_f"] = vec(f.K_f)
    if kind_f in ("nominal", "boundary_layer"):
        g["K_fI"] = vec(f.K_fI)
    if kind_f == "boundary_layer":
        g.update(chi=vec(f.chi), kappa_f=float(f.kappa_f))
    if kind_f == "printed":
        g["c_force"] = vec(f.c)
    g.update(K_d=vec(d.K_d), tau_filter=float(d.tau_filter), alpha=vec(d.alpha),
             K_iI=vec(d.K_iI))
    if s is not None:
        g.update(delta_a=float(s.delta_a), delta_b=float(s.delta_b), delta_c=float(s.delta_c))
    mot = d.motors
    return {"motion": kind_m, "force": kind_f, "drive": d.loop, "schedule": s is not None,
            "gains": g,
            "motors": {k: vec(getattr(mot, k)) for k in ("L_a", "R_a", "K_e", "K_N", "G_r")},
            "motor_q_index": [int(i) for i in d._idx_motor],
            "zeta_q_index": [int(i) for i in nominal.model.zeta_indices]}


def _controller_label(controller) -> str:
    """check_command's name of the controller ("controller 'robust'")."""
    from mobman_pin.control import Controller

    name = getattr(controller, "name", None)
    return f"controller {name if name and name != Controller.name else type(controller).__name__!r}"


def _reference_table(reference: Callable, times: np.ndarray, nz: int, k: int):
    """zeta, zeta_dot, zeta_ddot (N, nz) and lambda_d (N, k) at the control instants ``times``.

    These are the rows simulate() would read: a reference's vectorized ``table(times, k)`` when
    it has one, as :class:`~mobman_pin.scenarios.runner.ScenarioReference` does, else calls.
    """
    table = getattr(reference, "table", None)
    if callable(table):
        return table(times, k)
    N = times.size
    z = np.empty((N, nz))
    zd = np.empty((N, nz))
    zdd = np.empty((N, nz))
    lam = np.empty((N, k))
    for j, t in enumerate(times.tolist()):
        r = reference(t)
        z[j], zd[j], zdd[j], lam[j] = r.zeta, r.zeta_dot, r.zeta_ddot, r.lambda_d
    return z, zd, zdd, lam


def _disturbance_tables(disturbance, t: np.ndarray, t_next: np.ndarray, n: int):
    """(index, d at t, d at t_next) of a disturbance callable; index [] for none."""
    if disturbance is None:
        return [], None, None
    table = getattr(disturbance, "table", None)
    if callable(table):  # a scenario's disturbance: vectorized (runner.ScenarioDisturbance)
        d0 = table(t)
        # d at t_next[i] is d0[i + 1] wherever t_next[i] == t[i + 1] to the bit (most rows):
        # evaluate only the other rows (the same arithmetic, half the sines)
        d1 = np.empty_like(d0)
        same = np.zeros(t.size, dtype=bool)
        same[:-1] = t_next[:-1] == t[1:]
        d1[:-1][same[:-1]] = d0[1:][same[:-1]]
        other = ~same
        if other.any():
            d1[other] = table(t_next[other])
        return list(disturbance.index), d0, d1
    d0 = np.empty((t.size, n))
    d1 = np.empty((t.size, n))
    for i, (a, b) in enumerate(zip(t.tolist(), t_next.tolist(), strict=True)):
        d0[i] = disturbance(a)
        d1[i] = disturbance(b)
    return list(range(n)), d0, d1


def _same_kwargs(ka: dict, kb: dict) -> bool:
    """Whether two compiled models' arguments describe the same Pinocchio model and constraints.

    The arguments are those of :func:`_engine.compiled_model_kwargs`.
    """
    if ka is kb:
        return True
    if ka.keys() != kb.keys():
        return False
    for key in ka:
        x, y = ka[key], kb[key]
        if key == "contacts":
            if len(x) != len(y) or any(
                    (c.frame_id, c.offset) != (e.frame_id, e.offset)
                    or not np.array_equal(c.point, e.point)
                    or not np.array_equal(c.normal, e.normal) for c, e in zip(x, y, strict=True)):
                return False
        elif isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if not np.array_equal(x, y):
                return False
        elif x != y:
            return False
    return True


class CompiledRun:
    """A prepared compiled run: the ``_core.ClosedLoop`` with its tables and log arrays.

    Built by :func:`prepare`; :meth:`advance` runs steps (without the GIL), :meth:`result`
    gives the :class:`~mobman_pin.sim.loop.SimulationResult`. :func:`simulate_compiled` is
    prepare + advance to the end + result.
    """

    def __init__(self, sim, logs: dict, info: dict, duration: float):
        self.sim, self.logs, self.info, self.duration = sim, logs, info, duration

    @property
    def done(self) -> bool:
        """Whether the run has ended (its last step, or a fault)."""
        return bool(self.sim.done)

    def advance(self, steps: int) -> None:
        """Run up to ``steps`` more integration steps (fewer at the end or on a fault)."""
        self.sim.advance(self.sim.step + int(steps))

    def result(self, wall_time: float = float("nan")):
        """The :class:`~mobman_pin.sim.loop.SimulationResult` of the steps run so far."""
        from mobman_pin.sim.loop import SimulationResult

        sim = self.sim
        li = sim.log_rows
        error = SimulationDivergedError(*sim.fault) if sim.fault is not None else None
        units = {"t": "s", "q": "m|rad", "v": "m/s|rad/s", "I": "A", "voltage": "V",
                 "I_ref": "A", "tau": "N m|N", "lambda_h": "N", "lambda_d": "N",
                 "zeta": "m|rad", "zeta_d": "m|rad", "zeta_dot_d": "m/s|rad/s", "h": "m",
                 "Av": "m/s", "Jv": "m/s", "contact_point": "m", "saturated": "bool"}
        signals = {k: (arr[:li], units.get(k, "")) for k, arr in self.logs.items()}
        info = dict(self.info)
        info.update(wall_time_s=wall_time, steps=sim.step, saturated_steps=sim.saturated_steps,
                    current_loop=sim.loop_name)
        return SimulationResult(signals, info, error)


def prepare(plant, controller, nominal, reference, q0: np.ndarray, v0: np.ndarray,
            duration: float, *, dt_sim: float = DT_SIM, dt_control: float = DT_CONTROL,
            log_every: int = LOG_EVERY, residual_bound: float = RESIDUAL_BOUND, I0: np.ndarray | None = None,
            project: bool = True, integrator: str = DEFAULT_INTEGRATOR) -> CompiledRun:
    """Build the compiled run of :func:`simulate_compiled`'s arguments; nothing is run yet.

    It resets the controller, tabulates the reference and the disturbance, and allocates the
    logs.

    Raises:
        CompiledEngineUnavailableError: a part has no compiled implementation (the message
            names it) or the extension cannot be used.
        ValueError: dt_control not a multiple of dt_sim, an unknown integrator.
    """
    if integrator not in INTEGRATORS:
        raise SimulationSetupError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
    why = unsupported_reason(plant, controller, nominal, project=project, integrator=integrator)
    if why is not None:
        raise _engine.CompiledEngineUnavailableError(
            f"the compiled engine cannot run this simulation: {why}; use engine='python'")
    ce = int(round(dt_control / dt_sim))
    if ce < 1 or abs(ce * dt_sim - dt_control) > 1e-9 * dt_control:
        raise SimulationSetupError(f"dt_control ({dt_control} s) must be a multiple of dt_sim ({dt_sim} s)")
    n_steps = int(round(duration / dt_sim))
    model = plant.model
    n, m, k_h, l_ = model.n, plant.motors.n_motors, model.k, model.l
    nz = model.zeta_indices.size
    q0 = np.array(q0, float)
    v0 = np.array(v0, float)
    I0 = np.zeros(m) if I0 is None else np.array(I0, float)
    controller.reset(nominal, 0.0)
    core = _engine.load_core()
    assert core is not None  # unsupported_reason checked it
    plant_kw = _engine.compiled_model_kwargs(model)
    nominal_kw = plant_kw if nominal.model is model else \
        _engine.compiled_model_kwargs(nominal.model)
    shared = _same_kwargs(plant_kw, nominal_kw)
    # two objects even for one model: each keeps its own terms and Pinocchio data
    plant_cm = core.ConstrainedModel(**plant_kw)
    nominal_cm = core.ConstrainedModel(**nominal_kw)
    desc = compiled_controller(controller, nominal)
    mot = plant.motors
    sim = core.ClosedLoop(
        plant=plant_cm, nominal=nominal_cm, shared=shared,
        motors={"L_a": mot.L_a, "R_a": mot.R_a, "K_e": mot.K_e, "K_N": mot.K_N, "G_r": mot.G_r,
                "v_max": mot.v_max},
        motor_v_index=[int(i) for i in plant.drives.actuated_v_indices],
        controller=desc,
        settings={"dt_sim": float(dt_sim), "control_every": ce, "n_steps": n_steps,
                  "log_every": int(log_every), "residual_bound": float(residual_bound),
                  "baumgarte": float(plant.baumgarte), "substeps": int(plant.electrical_substeps),
                  "integrator": integrator},
        label=_controller_label(controller))
    t_ctrl = (np.arange(n_steps // ce + 1) * ce) * dt_sim
    zt, zdt, zddt, lamt = _reference_table(reference, t_ctrl, nz, k_h)
    c = np.ascontiguousarray
    t_steps = np.arange(n_steps + 1) * dt_sim
    d_idx, d0, d1 = _disturbance_tables(plant.disturbance, t_steps, t_steps + dt_sim, n)
    sim.set_tables(c(zt, float), c(zdt, float), c(zddt, float), c(lamt, float), d_idx,
                   None if d0 is None else c(d0, float), None if d1 is None else c(d1, float))
    n_log = n_steps // log_every + 1
    logs = {
        "t": np.empty(n_log), "q": np.empty((n_log, n)), "v": np.empty((n_log, n)),
        "I": np.empty((n_log, m)), "voltage": np.empty((n_log, m)),
        "I_ref": np.empty((n_log, m)), "tau": np.empty((n_log, m)),
        "lambda_h": np.empty((n_log, k_h)), "lambda_d": np.empty((n_log, k_h)),
        "zeta": np.empty((n_log, nz)), "zeta_d": np.empty((n_log, nz)),
        "zeta_dot_d": np.empty((n_log, nz)),
        "h": np.empty((n_log, k_h)), "Av": np.empty((n_log, l_)), "Jv": np.empty((n_log, k_h)),
        "contact_point": np.full((n_log, 3), np.nan),
        "saturated": np.zeros(n_log, dtype=bool),
    }
    # the diagnostics HybridController.update attaches, in its order
    diag = {"e_zeta": nz, "e_lambda": k_h, "u_a": nz, "u_b": k_h}
    if desc["motion"] in ("passivity", "robust"):
        diag["r"] = nz
    diag["I_d"] = m
    if desc["schedule"]:
        diag["delta"] = 1
    for name, size in diag.items():
        logs[f"diag_{name}"] = np.full((n_log, size), np.nan)
    sim.set_logs(logs, n_log)
    sim.start(q0, v0, I0)
    info = {"dt_sim": dt_sim, "dt_control": dt_control, "log_every": log_every,
            "engine": "compiled", "integrator": integrator,
            "electrical_substeps": plant.electrical_substeps,
            "joint_names": list(model.robot.joint_names),
            "motor_joints": list(model.robot.actuated_joints),
            "motion_coordinates": list(model.motion),
            "shared_model": shared}
    return CompiledRun(sim, logs, info, duration)


def simulate_compiled(plant, controller, nominal, reference, q0: np.ndarray, v0: np.ndarray,
                      duration: float, *, dt_sim: float = DT_SIM, dt_control: float = DT_CONTROL,
                      log_every: int = LOG_EVERY, residual_bound: float = RESIDUAL_BOUND,
                      I0: np.ndarray | None = None, progress: bool = True, project: bool = True,
                      integrator: str = DEFAULT_INTEGRATOR):
    """:func:`mobman_pin.sim.loop.simulate` on the compiled engine.

    It has the same arguments, units and result; ``info["engine"] == "compiled"``, and
    ``info["shared_model"]`` says whether the controller read the plant's Pinocchio results.
    The loop runs without the GIL, in chunks of :data:`CHUNK` steps between progress-bar
    updates.

    Ctrl-C stops the loop at the end of its chunk and returns the run up to then, marked
    interrupted.

    Raises:
        CompiledEngineUnavailableError: a part has no compiled implementation (the message
            names it) or the extension cannot be used.
        ValueError: dt_control not a multiple of dt_sim, an unknown integrator.
        ControllerError, ActuationError, SingularPartitionError: as simulate() raises them.
    """
    from mobman_pin.sim.progress import progress as _progress

    run = prepare(plant, controller, nominal, reference, q0, v0, duration, dt_sim=dt_sim,
                  dt_control=dt_control, log_every=log_every, residual_bound=residual_bound,
                  I0=I0, project=project, integrator=integrator)
    from mobman_pin.sim.faults import numerical_faults, numerical_signal

    wall0 = time.perf_counter()
    # a chunk is tens of milliseconds of work: the bar looks at the clock after each one
    bar = _progress(duration, enabled=progress, check_every=1)
    fault: BaseException | None = None
    interrupted = False
    try:
        # a SIGINT is raised here when a chunk (CHUNK steps in C++, without the GIL) returns
        _advance(run, bar, duration)
    except KeyboardInterrupt:  # Ctrl-C: the data up to now is returned, marked interrupted
        interrupted = True
    except numerical_faults() as e:  # a singular KKT system or partition mid-run: a divergence
        fault = e
    finally:
        bar.close()
    res = run.result(time.perf_counter() - wall0)
    if fault is not None and res.error is None:
        res.error = SimulationDivergedError(run.sim.time, numerical_signal(fault), float("nan"))
    if interrupted:
        res.info.update(interrupted=True, interrupted_at_s=float(run.sim.time))
    return res


def _advance(run: CompiledRun, bar, duration: float) -> None:
    """Runs ``run`` chunk by chunk to its end, updating the bar after each chunk.

    A chunk is CHUNK steps, run in C++ without the GIL.
    """
    from mobman_pin.sim.faults import interrupt_pending

    while not run.done:
        if interrupt_pending():  # a Ctrl-C that an import or a library swallowed
            raise KeyboardInterrupt
        run.advance(CHUNK)
        bar.update(min(run.sim.time, duration))
