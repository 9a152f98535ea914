"""From a scenario to a run folder.

Build the plant, the nominal model and the controller, simulate, summarize, save.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mobman_pin.control import Controller, NominalModel, Reference
from mobman_pin.defaults import DEFAULT_ENGINE, DEFAULT_INTEGRATOR, ENGINES
from mobman_pin.exceptions import (
    ContactLossWarning,
    ControllerFaultError,
    SimulationDivergedError,
    SimulationSetupError,
)
from mobman_pin.model.constraints import PlaneContact
from mobman_pin.model.initial import consistent_initial_state
from mobman_pin.model.projections import ConstrainedModel
from mobman_pin.plant.plant import Plant
from mobman_pin.robot import Robot, scale_links
from mobman_pin.scenarios import Scenario, load_scenario
from mobman_pin.scenarios.reuse import BuildCache
from mobman_pin.sim.loop import SimulationResult, simulate

__all__ = [
    "ENGINES",
    "ContactLossWarning",
    "ScenarioDisturbance",
    "ScenarioReference",
    "Setup",
    "build",
    "contact_loss",
    "realism_plant",
    "run_scenario",
    "run_summary",
    "save_run",
    "select_engine",
    "summarize",
]


#: most trajectory values a kept memo holds (the checks before a run ask a few hundred times)
MEMO_TIMES = 4096


class ScenarioReference:
    """The desired signals of a scenario as a callable t -> :class:`Reference`.

    :meth:`tabulate` evaluates them once, vectorized, on a grid of times (the controller's
    sampling instants); a call at a grid time then reads the table instead of evaluating the
    trajectory again (the control loop calls it 2000 times a simulated second).

    Args:
        trajectory: the scenario's trajectory.
        force: the scenario's force profile.
        motion: the motion coordinate names, in the order of zeta.
    """

    def __init__(self, trajectory, force, motion):
        self.trajectory = trajectory
        self.force = force
        self.order = [list(trajectory.coordinates).index(n) for n in motion]
        self._dt = None
        self._memo: dict | None = None

    def tabulate(self, dt: float, n: int) -> None:
        """Precompute the signals at t = k dt, k = 0..n [s]."""
        t = np.arange(n + 1) * dt
        s = self.trajectory.evaluate(t)
        lam, lamd = self.force.evaluate(t)
        o = self.order
        parts = (np.asarray(s.position)[:, o], np.asarray(s.velocity)[:, o],
                 np.asarray(s.acceleration)[:, o], np.asarray(lam, float).reshape(-1, 1),
                 np.asarray(lamd, float).reshape(-1, 1))
        # one row per instant, read-only: the References handed out are views of it (a
        # controller's own: nothing writes into it again)
        rows = np.ascontiguousarray(np.hstack(parts), dtype=float)
        rows.flags.writeable = False
        layout, off = {}, 0
        for name, part in zip(("zeta", "zeta_dot", "zeta_ddot", "lambda_d", "lambda_d_dot"),
                              parts, strict=True):
            layout[name] = (off, off + part.shape[1])
            off += part.shape[1]
        self._use_table((rows, layout, dt, n))

    def _table_state(self) -> tuple:
        """What :meth:`tabulate` made (its rows read-only), for :meth:`_use_table`."""
        return (self._rows, self._layout, self._dt, self._n)

    def _use_table(self, state: tuple) -> None:
        rows, layout, dt, n = state
        self._rows, self._layout = rows, layout
        self._tab = tuple(rows[:, a:b] for a, b in layout.values())
        self._dt, self._n = dt, n

    def _keep_evaluations(self, memo: dict) -> None:
        """Keep the trajectory's values at the times asked in ``memo`` (t -> its values).

        A memo is shared by the references of one trajectory (a campaign worker's); the
        values are what the trajectory gives.
        """
        self._memo = memo

    def __call__(self, t: float) -> Reference:
        """The desired signals at time ``t`` [s] (from the table when ``t`` is a grid time)."""
        if self._dt is not None:
            k = int(round(t / self._dt))
            if 0 <= k <= self._n and abs(k * self._dt - t) <= 1e-9 * max(1.0, t):
                return Reference.packed(float(t), self._rows[k], self._layout)
        memo = self._memo
        s = memo.get(t) if memo is not None else None
        if s is None:
            s = self.trajectory.evaluate(t)
            if memo is not None and len(memo) < MEMO_TIMES:
                memo[t] = s
        lam, lamd = self.force.evaluate(t)
        o = self.order
        return Reference(t, np.asarray(s.position)[o], np.asarray(s.velocity)[o],
                         np.asarray(s.acceleration)[o], np.atleast_1d(lam).astype(float),
                         np.atleast_1d(lamd).astype(float))

    def table(self, times: np.ndarray, k: int
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The reference at many times, vectorized: the rows that calls at ``times`` give.

        Args:
            times: Times [s], shape (N,).
            k: Number of contact-force components.

        Returns:
            (zeta, zeta_dot, zeta_ddot) (N, p - k) [m, rad and their rates] and lambda_d
            (N, k) [N].
        """
        N = times.size
        if self._dt is not None:
            # __call__'s table lookup, vectorized
            idx = np.rint(times / self._dt).astype(np.int64)
            ok = ((idx >= 0) & (idx <= self._n)
                  & (np.abs(idx * self._dt - times) <= 1e-9 * np.maximum(1.0, times)))
            if ok.all():
                z, zd, zdd, lam, _ = self._tab
                if N <= z.shape[0] and np.array_equal(idx, np.arange(N)):  # the table's rows
                    return (z[:N], zd[:N], zdd[:N],
                            np.broadcast_to(lam[:N].reshape(N, -1), (N, k)))
                return (z[idx], zd[idx], zdd[idx],
                        np.broadcast_to(lam[idx].reshape(N, -1), (N, k)))
        s = self.trajectory.evaluate(times)
        lam, _ = self.force.evaluate(times)
        o = self.order
        return (np.asarray(s.position)[:, o], np.asarray(s.velocity)[:, o],
                np.asarray(s.acceleration)[:, o],
                np.broadcast_to(np.asarray(lam, float).reshape(N, -1), (N, k)))


class ScenarioDisturbance:
    """A scenario's disturbance d(t) as the plant's callable t -> (n,) [N, N m].

    It has a vectorized :meth:`table` (the compiled engine tabulates it at every step time).

    Args:
        spec: the scenario's :class:`~mobman_pin.scenarios.Disturbance`.
        index: the velocity index of each term's joint (a joint may repeat: the terms add).
        nv: number of generalized velocities n.
    """

    def __init__(self, spec, index, nv: int):
        self.spec = spec
        self.index = [int(i) for i in index]
        self.nv = int(nv)
        self._memo: dict | None = None

    def _keep_tables(self, memo: dict) -> None:
        """Keep the tables made at the same times in ``memo`` (the same values).

        A memo is shared by the disturbances of one spec: a campaign worker's runs of a
        sample's controllers.
        """
        self._memo = memo

    def __call__(self, t: float) -> np.ndarray:
        """The generalized force d(t) (n,) [N, N m] at time ``t`` [s]."""
        return self.spec.generalized_force(t, self.index, self.nv)

    def table(self, t: np.ndarray) -> np.ndarray:
        """Each term's value (N, terms) [N, N m] at the times t (N,) [s].

        The arithmetic is the same as :meth:`Disturbance.evaluate`'s.
        """
        memo = self._memo
        if memo is None:
            return self.spec.table(t)
        import hashlib

        arr = np.asarray(t)
        key = (arr.dtype.str, arr.shape, hashlib.sha256(np.ascontiguousarray(arr).tobytes())
               .hexdigest())
        if key not in memo:
            while len(memo) >= 4:  # a run asks for two (t and the rows of t_next)
                memo.pop(next(iter(memo)))
            memo[key] = self.spec.table(t)
        return np.array(memo[key])  # the caller's own


@dataclass
class Setup:
    """Everything a run needs, built from a scenario."""

    scenario: Scenario
    robot: Robot
    plant: Plant
    nominal: NominalModel
    controller: Controller
    reference: ScenarioReference
    q0: np.ndarray
    v0: np.ndarray
    auto: dict = field(default_factory=dict)
    #: the check that the task fits the drives (scenarios/feasibility.py), or None (off)
    feasibility: dict | None = None


def _fingerprint(*parts: Any) -> str:
    from mobman_pin.scenarios.reuse import fingerprint

    return fingerprint(*parts)


#: the last scenario whose dict a key was made of, and that dict (a build makes several keys
#: of one scenario; the scenarios are frozen)
_LAST_DICT: list[Any] = [None, None]


def _scenario_dict(sc: Scenario) -> dict:
    """The scenario's values for a key (its file's path left out: the values say it all)."""
    if _LAST_DICT[0] is not sc:
        d = sc.to_dict()
        d.pop("path", None)
        _LAST_DICT[:] = [sc, d]
    return _LAST_DICT[1]


def _section(sc: Scenario, *names: str) -> list:
    d = _scenario_dict(sc)
    return [d.get(n) for n in names]


def _scales(p: Any) -> list:
    """A plant's mass and inertia scales (overall and per body), for a key."""
    return [p.mass_scale, p.inertia_scale, dict(p.link_mass_scale), dict(p.link_inertia_scale)]


def _motor_values(mp: Any) -> list:
    """Every value of a MotorParameters, for a key."""
    return [getattr(mp, k) for k in ("L_a", "R_a", "K_e", "K_N", "G_r", "v_max", "J_m")]


def _frozen_path(path: list) -> list:
    """A kept path's arrays read-only (every run that takes it only reads them)."""
    for _, q, v in path:
        q.flags.writeable = v.flags.writeable = False
    return path


def _read_only(needs: dict) -> dict:
    """A kept result's arrays as fresh copies (what the run does with them stays its own)."""
    return {k: np.array(v) if isinstance(v, np.ndarray) else v for k, v in needs.items()}


def _robot(sc: Scenario, reuse: BuildCache | None) -> tuple[Robot, str | None]:
    """The scenario's robot (kept by ``reuse``: composed once per process) and its key."""
    from mobman_pin.robot.chains import load_scenario_robot

    if reuse is None:
        return load_scenario_robot(sc), None
    from mobman_pin.scenarios.reuse import file_stamp

    r = sc.robot
    key = _fingerprint("robot", _section(sc, "robot"), file_stamp(r.urdf_path),
                       file_stamp(r.srdf), [sorted(p) for p in sc.initial.allow_collisions])
    return reuse.get("robot", key, lambda: load_scenario_robot(sc)), key


def _resolve_task(sc: Scenario, robot: Robot, reuse: BuildCache | None,
                  robot_key: str | None) -> tuple[Scenario, dict]:
    """:func:`~mobman_pin.scenarios.auto.resolve_task`, kept by ``reuse``."""
    from mobman_pin.scenarios.auto import resolve_task

    if reuse is None:
        return resolve_task(sc, robot)
    key = _fingerprint("task", robot_key, _section(sc, "initial", "contact", "coordinates",
                                                   "trajectory"))
    base = sc
    done, report = reuse.get("task", key, lambda: resolve_task(base, robot))
    return (sc.replace(initial=done.initial, coordinates=done.coordinates,
                       trajectory=done.trajectory), copy.deepcopy(report))


def _models(robot: Robot, sc: Scenario, mot_true: Any, mot_nom: Any
            ) -> tuple[ConstrainedModel, ConstrainedModel]:
    """The true and the nominal constrained models (scaled links, armature, contact)."""
    from mobman_pin.robot.armature import with_armature  # rotor inertia J_m G_r^2 (default none)

    pt, pn = sc.plant_true, sc.plant_nominal
    true_robot = scale_links(robot.scaled(pt.mass_scale, pt.inertia_scale),
                             pt.link_mass_scale, pt.link_inertia_scale)
    nom_robot = scale_links(robot.scaled(pn.mass_scale, pn.inertia_scale),
                            pn.link_mass_scale, pn.link_inertia_scale)
    true_robot = with_armature(true_robot, mot_true.armature)
    nom_robot = with_armature(nom_robot, mot_nom.armature)
    true_model = _constrained(true_robot, sc)
    nom_model = _constrained(nom_robot, sc)
    if nom_model.shares_with(true_model):  # equal links: the controller's model is its own
        nom_model = nom_model.detached()
    return true_model, nom_model


def _constrained(robot: Robot, sc: Scenario) -> ConstrainedModel:
    c = sc.contact
    contact = PlaneContact(robot, c.frame, c.normal, c.offset, c.point)
    co = sc.coordinates
    return ConstrainedModel(robot, contact, independent=list(co.independent) or None,
                            dependent=list(co.dependent) or None,
                            max_condition=getattr(co, "max_condition", 1e6))


def build(sc: Scenario, controller: Controller | str | None = None,
          robot: Robot | None = None, *, until: float | None = None,
          reuse: BuildCache | None = None) -> Setup:
    """Build the plant (true parameters), the nominal model and the controller of a scenario.

    ``controller``: None for the scenario's own; the name (or file) of another, built like the
    scenario's own once its automatic gains are sized (:func:`controller_for_scenario`: with
    the scenario's gains when it is of the same family); or a built :class:`Controller`, used
    as it is.

    ``reuse``: a :class:`~mobman_pin.scenarios.reuse.BuildCache` whose pieces (the robot, the
    start pose, the models, the feasibility needs, the automatic gains) a run takes when its
    inputs match, and keeps for the next run (a campaign worker's); the set-up equals the one
    built without it.
    """
    from mobman_pin.scenarios.controller_loader import controller_for_scenario

    if robot is None:  # the one loader of a scenario's robot (its errors name the keys)
        robot, robot_key = _robot(sc, reuse)
    else:
        robot_key, reuse = None, None  # a robot of the caller's: nothing is kept of it
    sc.check_names(robot.joint_names, robot.frame_names, locked=robot.locked)
    auto: dict = {}
    tr = sc.trajectory
    if (sc.initial.auto_pose or not sc.coordinates.independent or tr.unresolved
            or list(tr.coordinates) != list(sc.coordinates.motion)):
        # start pose, coordinates, the coordinates without a signal held
        sc, auto = _resolve_task(sc, robot, reuse, robot_key)
    pt, pn = sc.plant_true, sc.plant_nominal
    # the drives: the paper's motor for the paper's robot, else sized from the URDF's limits
    # (mobman_pin/plant/sizing.py) unless the scenario gives motor values
    mot_true, sizing = pt.motors.for_robot(robot)
    mot_nom, _ = pn.motors.for_robot(robot)
    if sizing is not None:
        auto["motors"] = sizing
    if reuse is None:
        true_model, nom_model = _models(robot, sc, mot_true, mot_nom)
        models_key, checked = None, nom_model
    else:
        models_key = _fingerprint(
            "models", robot_key, _scales(pt), _scales(pn), mot_true.armature, mot_nom.armature,
            _section(sc, "contact", "coordinates"))
        kept = reuse.get("models", models_key,
                         lambda: _models(robot, sc, mot_true, mot_nom))
        true_model, nom_model = kept[0].detached(), kept[1].detached()
        # the checks before the run only evaluate the nominal model: the kept one (its compiled
        # copy made once), the run its own copy
        checked = kept[1]
    if list(sc.coordinates.motion) and list(sc.coordinates.motion) != nom_model.motion:
        from mobman_pin.exceptions import ScenarioError
        given = set(sc.coordinates.motion)
        chosen = list(nom_model.dependent)
        how = ("coordinates.dependent" if sc.coordinates.dependent else
               "chosen by the model at the start pose (the arm joint that moves the contact "
               "most along the normal): name coordinates.dependent to choose another")
        raise ScenarioError("coordinates.motion",
                            f"must be the independent coordinates less the dependent "
                            f"{', '.join(chosen)} ({how}), in order: {nom_model.motion}"
                            + (f"; {', '.join(sorted(given & set(chosen)))} is dependent here"
                               if given & set(chosen) else ""), str(sc.path))
    v_index = {n: i for i, n in enumerate(robot.joint_names)}
    dist_idx = [v_index[j] for j in sc.disturbance.joints]
    nv = robot.nv
    dist = ScenarioDisturbance(sc.disturbance, dist_idx, nv) if dist_idx else None
    if dist is not None and reuse is not None:  # the tables of a sample's other runs
        dist._keep_tables(reuse.get("disturbance", _fingerprint(
            "disturbance", _section(sc, "disturbance"), dist_idx, nv), dict))
    plant = Plant(true_model, mot_true, dist, sc.simulation.baumgarte_alpha)
    realism_plant(plant, sc)
    if plant.sensors is not None and plant.sensors.encoders is not None:
        from mobman_pin.exceptions import ScenarioError
        from mobman_pin.plant.sensors import sensor_layout, unmeasured_length_keys

        keys = unmeasured_length_keys(plant.sensors.encoders, sensor_layout(plant))
        if keys:
            raise ScenarioError(
                f"sensors.encoders.{keys[0]}",
                "the encoders of this robot measure no length (it has no prismatic joint; the "
                "base's x and y come from the pose sensor, [sensors.pose]): remove "
                f"{' and '.join(keys)}", str(sc.path) if sc.path else None)
    nominal = NominalModel(nom_model, mot_nom)
    checks = nominal if checked is nom_model else NominalModel(checked, mot_nom)
    # initial state
    q = robot.q_home.copy()
    for name, val in sc.initial.position.items():
        q[robot.joint_index(name)] = val
    extra = sorted(set(sc.initial.velocity) - set(true_model.motion))
    if extra:
        from mobman_pin.exceptions import ScenarioError
        raise ScenarioError(
            "initial.velocity",
            f"{extra} are not motion coordinates: only the motion coordinates "
            f"{true_model.motion} take initial velocities; the others follow from the wheel "
            f"and contact constraints (v0 = H L zeta_dot0)", str(sc.path))
    zd0 = np.array([sc.initial.velocity.get(n, 0.0) for n in true_model.motion])
    q0, v0 = consistent_initial_state(true_model, q, zd0)
    reference = ScenarioReference(sc.trajectory, sc.force, true_model.motion)
    if reuse is not None:  # the checks' and the gains' evaluations of the same trajectory
        reference._keep_evaluations(reuse.get(
            "evaluations", _fingerprint("evaluations", _section(sc, "trajectory")), dict))
    _warn_start_step(sc, true_model.motion, zd0)

    from mobman_pin.scenarios import feasibility as fz

    def find_needs() -> dict:
        path = None
        if reuse is not None:  # where the robot is along the reference: not the force's
            path = reuse.get("path", _fingerprint(
                "path", models_key, _section(sc, "trajectory"), list(true_model.motion), q0,
                sc.simulation.duration), lambda: _frozen_path(fz.task_path(
                    checks.model, reference, q0, sc.simulation.duration)))
        return fz.task_needs(checks.model, mot_true, reference, q0, sc.simulation.duration,
                             dist, path=path)

    if sc.simulation.feasibility == "off" and not sc.controller.auto_gains:
        needs = None
    elif reuse is None:
        needs = find_needs()
    else:
        needs = _read_only(reuse.get("needs", _fingerprint(
            "needs", models_key, _motor_values(mot_true), _section(sc, "trajectory", "force"),
            list(true_model.motion), q0, sc.simulation.duration, _section(sc, "disturbance"),
            dist_idx), find_needs))
    if controller is None or isinstance(controller, str):
        if sc.controller.auto_gains:
            from mobman_pin.scenarios.auto import resolve_gains  # gains sized from the nominal model

            limits = fz.gain_limits(robot, true_model, mot_true, auto.get("motors"), needs,
                                    reference, q0, v0)
            if reuse is None:
                sc, g = resolve_gains(sc, nominal, q0, reference, limits)
            else:
                base = sc
                gained, g = reuse.get("gains", _fingerprint(
                    "gains", models_key, _motor_values(mot_nom), _motor_values(mot_true),
                    _scenario_dict(sc), q0, v0, limits),
                    lambda: resolve_gains(base, checks, q0, reference, limits))
                sc = sc.replace(controller=sc.controller.replace(
                    gains=gained.controller.gains))
                g = copy.deepcopy(g)
            auto.update(g)
        controller = controller_for_scenario(controller, sc)
    from mobman_pin.results.checks import check_force_feasible

    check_force_feasible(true_model, plant.motors, q0, v0,
                         max(sc.force.setpoint, sc.force.initial or 0.0),
                         "force.setpoint", str(sc.path) if sc.path else None)
    setup = Setup(sc, robot, plant, nominal, controller, reference, q0, v0, auto)
    # the start's check evaluates the nominal model: the kept one when there is one (the same
    # values; its compiled copy made once)
    to_check = setup if checks is nominal else dataclasses.replace(setup, nominal=checks)
    setup.feasibility = fz.check_feasibility(to_check, sc.simulation.feasibility, needs, until)
    return setup


def _warn_start_step(sc: Scenario, motion: list[str], zd0: np.ndarray) -> None:
    """Warns (DiscontinuousStartWarning) when a signal's velocity at t = 0 is not the robot's.

    A ``sine`` (or a phase-shifted ``cosine_ramp``) starts with a velocity: the controller sees
    a step of the velocity error at t = 0 (hundreds of volts on the drives in the first
    millisecond). A signal that says ``ramp = 0`` keeps its step on purpose (the paper's
    scenario).
    """
    import warnings

    from mobman_pin.exceptions import DiscontinuousStartWarning

    tr = sc.trajectory
    for name, sig in zip(tr.coordinates, tr.signals, strict=True):
        if sig.ramp == 0.0 or name not in motion:  # ramp = 0: the step on purpose
            continue
        _, vel, _ = sig.evaluate(0.0)
        v0 = float(zd0[motion.index(name)])
        if abs(float(vel) - v0) > 1e-9 * max(1.0, abs(v0)):
            warnings.warn(
                f"trajectory.{name}: the {sig.kind} starts at {float(vel):.4g} per s while the "
                f"robot starts at {v0:.4g} per s: a velocity step at t = 0 (the drives see it as "
                f"a voltage spike). Give it a ramp (ramp = 1.0 [s]: the amplitude rises "
                f"smoothly), use kind = \"move\" (rest to rest), or write ramp = 0 to keep the "
                f"step on purpose", DiscontinuousStartWarning, stacklevel=3)


def _drives(res: SimulationResult, setup: Setup) -> dict | None:
    """The sized drives against their limits over the run (summary.json: drives), or None.

    Only for drives sized from the URDF (:mod:`mobman_pin.plant.sizing`); see
    :func:`~mobman_pin.plant.sizing.drive_report`.
    """
    sizing = setup.auto.get("motors")
    if not sizing or not res["t"].size:
        return None
    from mobman_pin.plant.sizing import drive_report

    joints = list(setup.robot.actuated_joints)
    effort = [sizing["joints"][j]["effort"] for j in joints]
    fig = res.info.get("figures") if isinstance(res.info, dict) else None
    peaks = fig.get("peaks") if isinstance(fig, dict) else None
    return drive_report(setup.plant.motors, joints, effort, res["I"], res["voltage"], peaks)


def _saturation(res: SimulationResult) -> dict | None:
    """When the drives sat at their supply (summary.json: saturation), or None if they never did.

    ``steps`` (integration steps with a voltage at the supply, from the engine), ``first_s`` and
    ``last_s`` (the logged rows that saturated), ``saturated_s`` (their time, about),
    ``tracking_while_saturated`` (max ||zeta - zeta_d|| over those rows) and
    ``tracking_after`` (over the rows 0.5 s after the last one, None if the run ends first): a
    saturated drive cannot follow its command, so the tracking is lost while it is; the
    integrators hold meanwhile (anti-windup) so that it comes back when the demand falls.
    """
    n = int(res.info.get("saturated_steps") or 0) if isinstance(res.info, dict) else 0
    t = res["t"]
    if not n or "saturated" not in res.signals or not t.size:
        return None
    sat = res["saturated"]
    from mobman_pin.results.metrics import tracking_error

    sat = np.asarray(sat, bool).reshape(-1)[:t.size]
    e = tracking_error(res)
    rows = np.flatnonzero(sat)
    out: dict = {"steps": n, "first_s": None, "last_s": None, "saturated_s": 0.0,
                 "tracking_while_saturated": None, "tracking_after": None}
    if rows.size:
        dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
        last = float(t[rows[-1]])
        after = t >= last + 0.5
        out.update(first_s=float(t[rows[0]]), last_s=last, saturated_s=rows.size * dt,
                   tracking_while_saturated=float(np.nanmax(e[rows])),
                   tracking_after=float(np.nanmax(e[after])) if after.any() else None)
    return out


def _warn_saturation(sat: dict | None) -> None:
    if not sat or sat["first_s"] is None:
        return
    import warnings

    from mobman_pin.exceptions import MotorSaturationWarning

    after = ("" if sat["tracking_after"] is None else
             f"; 0.5 s after the last, it is back to {sat['tracking_after']:.3g}")
    warnings.warn(f"the drives sat at their supply for about {sat['saturated_s']:.3g} s between "
                  f"t = {sat['first_s']:.4g} and {sat['last_s']:.4g} s ({sat['steps']} steps): "
                  f"the motion is not tracked while they do (max |zeta - zeta_d| "
                  f"{sat['tracking_while_saturated']:.3g} there){after}; the integrators held "
                  f"meanwhile (anti-windup). A slower motion, a lower force or a higher supply "
                  f"keeps them inside (summary.json: saturation)", MotorSaturationWarning,
                  stacklevel=3)


def _warn_drives(drives: dict | None) -> None:
    if not drives or not drives["over"]:
        return
    import warnings

    from mobman_pin.exceptions import MotorSaturationWarning

    parts = []
    for j in drives["over"]:
        d = drives["joints"][j]
        bits = []
        if d["at_supply_samples"]:
            bits.append(f"at the {drives['supply_V']:g} V supply in {d['at_supply_samples']} "
                        f"samples")
        if d["current_over_rated"] > 1.0:
            bits.append(f"{d['peak_current_A']:.3g} A, {d['current_over_rated']:.2f} x its rated "
                        f"{d['rated_current_A']:.3g} A (the URDF's effort limit)")
        parts.append(f"{j} ({'; '.join(bits)})")
    warnings.warn(f"drives past their sized limits: {', '.join(parts)} (summary.json: drives; "
                  f"a gentler trajectory, a lower force, or [plant.true.motors] supply = ... "
                  f"[V])", MotorSaturationWarning, stacklevel=3)


def _oscillation(res: SimulationResult, setup: Setup) -> dict | None:
    """The oscillation check of the run (summary.json: oscillation); None without samples."""
    if not res["t"].size or res.error is not None:
        return None
    from mobman_pin.results.oscillation import oscillation_report

    idx = np.asarray(setup.plant.model.zeta_indices)  # partition mode: zeta_dot = v[zeta]
    return oscillation_report(res["t"], np.asarray(res["v"])[:, idx], res["zeta_dot_d"],
                              list(setup.plant.model.motion))


def _warn_oscillation(osc: dict | None) -> None:
    if not osc or not osc["oscillating"]:
        return
    import warnings

    from mobman_pin.exceptions import OscillationWarning

    warnings.warn(osc["message"], OscillationWarning, stacklevel=3)


def realism_plant(plant: Plant, sc: Scenario) -> None:
    """Give the plant the scenario's sensor models and contact model (issue 16), if any."""
    from mobman_pin.plant.contact import ContactModel

    c = sc.contact
    cm = ContactModel(unilateral=c.unilateral, friction=c.friction)
    plant.contact = None if cm.ideal else cm
    sensors = getattr(sc, "sensors", None)
    plant.sensors = sensors if sensors is not None and sensors.channels() else None
    plant.seed = sc.simulation.seed


def contact_loss(res: SimulationResult) -> dict | None:
    """The run's contact-loss report from its logs, or None when no contact force is logged.

    See :func:`mobman_pin.plant.contact.contact_loss_report`.
    """
    from mobman_pin.plant.contact import contact_loss_report

    if "lambda_h" not in res.signals or not res["lambda_h"].size:
        return None
    ic = res.signals.get("in_contact")
    return contact_loss_report(res["t"], res["lambda_h"], ic[0] if ic is not None else None,
                               res["h"])


def summarize(res: SimulationResult, setup: Setup | None = None, t_force: float = 1.0,
              t_track: float = 5.0) -> dict:
    """The run summary: its numbers, then what ran.

    The numbers (:func:`mobman_pin.results.metrics.summary_metrics`): final and RMS tracking and
    force errors, their maxima over t >= t_force and t >= t_track [s], peaks and residuals;
    then the set-up, the targets, the contact, the versions and the error.

    A run that logged no sample (a controller fault in its ``reset`` or first update) has
    None for every value.
    """
    from mobman_pin.results.metrics import summary_metrics

    out = summary_metrics(res, t_force, t_track)
    out["info"] = res.info
    return _summary_tail(res, setup, out)


def _summary_tail(res: SimulationResult, setup: Setup | None, out: dict) -> dict:
    """summarize()'s entries from the set-up, the contact, the versions and the error."""
    if setup is not None:
        sc = setup.scenario
        out["rates"] = {"dt_sim_s": sc.simulation.dt_sim, "dt_control_s": sc.simulation.dt_control,
                        "current_loop": f"continuous (the voltage from an implicit step, the "
                                        f"armature exact over each substep, "
                                        f"{res.info.get('electrical_substeps')} substeps): "
                                        f"{res.info.get('current_loop')}",
                        "baumgarte_alpha_per_s": sc.simulation.baumgarte_alpha}
        out["seed"] = sc.simulation.seed
        out["controller"] = setup.controller.name
        from mobman_pin.scenarios.controller_loader import controller_source

        src = controller_source(setup.controller)
        if src is not None:
            out["controller_source"] = src.to_dict()  # what was loaded, from where
        out["robot"] = setup.robot.name
        out["zeta_names"] = list(setup.plant.model.motion)
        c = sc.contact
        out["plane"] = {"normal": list(c.normal), "offset": c.offset, "frame": c.frame}
        out["scenario"] = sc.to_dict()
        from mobman_pin.results.targets import evaluate_targets

        out["targets"] = [
            {"name": tg.name, "what": tg.what, "unit": tg.unit, "limit": tg.limit,
             "after_s": tg.after, "value": tg.value, "met": tg.met}
            for tg in (evaluate_targets(res, sc.targets) if res["t"].size else ())]
        if setup.auto:
            out["auto"] = setup.auto  # what the model chose: start pose, coordinates, gains
    loss = contact_loss(res)
    if loss is not None:
        out["contact_loss"] = loss
    from mobman_pin.results.rundir import package_versions

    out["versions"] = package_versions()
    if res.error is not None:
        out["error"] = str(res.error)
    if isinstance(res.error, ControllerFaultError):
        out["controller_fault"] = res.error.to_dict()
    return out




def select_engine(setup: Setup, engine: str = DEFAULT_ENGINE, integrator: str = DEFAULT_INTEGRATOR
                  ) -> tuple[str, str]:
    """Which engine runs a set-up run, and why: ("compiled" | "python", reason).

    "auto" takes the compiled engine when the extension loads and every part of the run has a
    compiled implementation (:func:`mobman_pin.sim.compiled.unsupported_reason`: any
    controller runs on it), else the python engine, with the reason and an
    :class:`~mobman_pin.exceptions.EngineFallbackWarning`. "python" never loads the extension.

    Raises:
        CompiledEngineUnavailableError: "compiled" was asked for and a part has no compiled
            implementation (or the extension is unavailable); the message names it.
        ValueError: an unknown engine name.
    """
    if engine not in ENGINES:
        raise SimulationSetupError(f"engine must be one of {ENGINES}, got {engine!r}")
    if engine == "python":
        return "python", "requested (engine = 'python')"
    from mobman_pin.sim.compiled import unsupported_reason

    why = unsupported_reason(setup.plant, setup.controller, setup.nominal, project=True,
                             integrator=integrator)
    if why is None:
        return "compiled", ("requested (engine = 'compiled')" if engine == "compiled" else
                            "auto: every part has a compiled implementation")
    if engine == "compiled":
        from mobman_pin.sim._engine import CompiledEngineUnavailableError

        raise CompiledEngineUnavailableError(
            f"engine = 'compiled' cannot run this scenario: {why}. Use engine = 'auto' (falls "
            "back to the python engine) or 'python'.")
    import warnings

    from mobman_pin.exceptions import EngineFallbackWarning

    warnings.warn(f"engine = 'auto' runs this simulation on the python engine (100-200 times "
                  f"slower than the compiled one): the compiled engine cannot run {why}. "
                  f"Set engine = 'python' to choose it and silence this warning.",
                  EngineFallbackWarning, stacklevel=3)
    return "python", f"auto: the compiled engine cannot run it: {why}"


def _warn_unused(sc: Scenario) -> None:
    """Warns about the advisory keys a scenario sets that this run does not read.

    ``simulation.seed`` without a sensor model that draws noise, ``robot.srdf`` when the start
    pose is not solved (only the start-pose collision check reads it).
    """
    import warnings

    from mobman_pin.exceptions import IneffectiveKeyWarning

    if sc.simulation.seed != 0 and not (
            sc.sensors is not None and sc.sensors.draws_noise()):
        warnings.warn("simulation.seed has no effect: no sensor model draws noise (it seeds "
                      "the [sensors] noise only); remove it, or give a sensor a noise_std",
                      IneffectiveKeyWarning, stacklevel=3)
    if sc.robot.srdf is not None and sc.initial.pose != "auto":
        warnings.warn('robot.srdf has no effect: the start pose is not solved (pose = "joints")'
                      ", and only the start-pose collision check reads the SRDF; remove it",
                      IneffectiveKeyWarning, stacklevel=3)


def _warn_untimed(controller) -> None:
    """Warns that ``controller.update_limit_s`` cannot time a controller that runs in C++."""
    from mobman_pin.sim.compiled import controller_reason

    if controller_reason(controller) is not None:
        return  # its update is called from the compiled loop, and timed
    import warnings

    from mobman_pin.exceptions import IneffectiveKeyWarning

    warnings.warn("controller.update_limit_s has no effect here: the controller's law runs "
                  "inside the compiled loop (C++), whose updates are not timed. Use "
                  "engine = \"python\" or a Python controller to time its updates.",
                  IneffectiveKeyWarning, stacklevel=3)


def _warn_contact_loss(loss: dict | None) -> None:
    if not loss or not loss["count"]:
        return
    import warnings

    if loss["model"] == "bilateral":
        what = (f"the contact force lambda_h went negative {loss['count']} time(s), first at "
                f"t = {loss['first_s']:.4g} s, {loss['total_s']:.4g} s in all, down to "
                f"{loss['most_negative_N']:.4g} N: a real surface cannot pull (set "
                "contact.unilateral = true to let the tool separate)")
    else:
        what = (f"the tool left the surface {loss['count']} time(s), first at "
                f"t = {loss['first_s']:.4g} s, {loss['total_s']:.4g} s in all, gap up to "
                f"{loss['max_gap_m']:.4g} m")
    warnings.warn(f"contact loss: {what} (summary.json: contact_loss)", ContactLossWarning,
                  stacklevel=3)


def run_summary(res: SimulationResult, setup: Setup) -> dict:
    """The summary.json of a finished (or stopped) run of a set-up scenario.

    :func:`summarize` with what the run folder records beside it: the robot's record, the
    drives' use, the feasibility check, saturation, oscillation, the joint limits passed and the
    drift (the same dict for :func:`run_scenario` and
    :meth:`mobman_pin.scenarios.stepping.Simulation.save`).
    """
    summary = summarize(res, setup)
    from mobman_pin.results.rundir import ROBOT_RECORD_KEY, robot_record

    record = robot_record(setup.robot)  # what rebuilds the robot exactly (replay, describe)
    if record is not None:
        summary[ROBOT_RECORD_KEY] = record
    drives = _drives(res, setup)
    if drives is not None:
        summary["drives"] = drives
    if setup.feasibility is not None:
        summary["feasibility"] = dict(setup.feasibility)
    saturation = _saturation(res)
    if saturation is not None:
        summary["saturation"] = saturation
    osc = _oscillation(res, setup)
    if osc is not None:
        summary["oscillation"] = osc
    from mobman_pin.results.checks import drift_report, joint_limit_report

    sig = {k: res[k] for k in ("t", "q", "v", "tau", "zeta", "zeta_d", "lambda_h", "lambda_d")}
    limits = joint_limit_report(setup.robot, sig)
    summary["joint_limits"] = limits
    interrupted = bool(res.info.get("interrupted"))
    drift = [] if (res.error is not None or interrupted) else drift_report(sig)
    summary["drift"] = drift
    if interrupted:
        summary["interrupted"] = True
    return summary


def save_run(res: SimulationResult, summary: dict, sc: Scenario, out_dir: str | Path) -> Path:
    """Write the run folder (atomically: :func:`~mobman_pin.results.rundir.write_run`).

    An interrupted run goes beside a folder that holds a previous run
    (``<out_dir>.interrupted``). Returns the folder written.
    """
    target = Path(out_dir)
    if res.info.get("interrupted") and target.is_dir() and any(target.iterdir()):
        # the run is not complete: the previous contents of out_dir stay, the partial run
        # goes beside them
        target = target.with_name(target.name + ".interrupted")
    from mobman_pin.results.rundir import scenario_copy, write_run

    return write_run(target, res.signals, summary,
                     scenario_copy(sc.source_text, sc.path) if sc.source_text else None)


def run_scenario(scenario: Scenario | str | Path, out_dir: str | Path | None = None, *,
                 controller: Controller | str | None = None, progress: bool = True,
                 duration: float | None = None, dt_scale: float = 1.0, substeps: int = 1,
                 engine: str | None = None, integrator: str | None = None,
                 reuse: BuildCache | None = None):
    """Run a scenario; write its run folder when ``out_dir`` is given.

    Args:
        scenario: a :class:`Scenario` or the path of its TOML file.
        out_dir: run folder to write (atomically), or None.
        controller: override the scenario's controller: a name (or file), built after the
            scenario's automatic gains are sized (see :func:`build`), or a Controller.
        progress: show a progress bar.
        duration: override the duration [s].
        dt_scale: multiply dt_sim and dt_control (0.5 runs the controller twice as fast too).
        substeps: integration steps per dt_sim (2 halves the integration step with the
            controller's rate unchanged: the convergence check of the integrator).
        engine: "auto", "compiled" or "python" (default: the scenario's [simulation] engine);
            see :func:`select_engine`. The summary's info says which ran ("engine") and why
            ("engine_reason").
        integrator: "heun", "euler" or "ab2" (default: the scenario's).
        reuse: a :class:`~mobman_pin.scenarios.reuse.BuildCache` (a campaign worker's): the
            run takes the pieces of its set-up kept there whose inputs it shares, and keeps
            its own (see :func:`build`); the run is the same as without it.

    Returns:
        (SimulationResult, summary dict, run folder or None).

    A controller loaded from a file, a module or an entry point is announced on stderr when
    ``progress`` is on (``controller: loaded Class from /abs/path/file.py``) and recorded in
    the summary (``controller_source``). ``[controller] update_limit_s`` limits the wall time of
    each update of a Python controller (on either engine).

    Raises:
        SimulationDivergedError: the run diverged; its data up to then is saved first (when
            out_dir is given) and the error says where. The joint limits it passed on the
            way are one note of the error (``__notes__``), not a warning per joint.
        ControllerFaultError: the controller's own code raised during the run (or an update
            passed ``update_limit_s``); its data up to then is saved first, as for a
            divergence, and summary.json has ``controller_fault``. The exception the
            controller raised is its ``__cause__``.
        ControllerError: a controller that cannot be loaded or built (any error of its
            import or constructor, ``SystemExit`` included), or whose file is outside the
            scenario's folder (:func:`mobman_pin.scenarios.controller_loader.resolve_controller`).
        CompiledEngineUnavailableError: engine "compiled" for a run it cannot do.
    """
    from mobman_pin.results.checks import check_out_dir, check_run_size, row_values
    from mobman_pin.sim.faults import check_interrupt

    scenario_file = None if isinstance(scenario, Scenario) else scenario
    if out_dir is not None:  # before the scenario is read: a folder holding it is refused
        check_out_dir(out_dir, inputs=[(scenario_file, "the scenario you are running")])
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if out_dir is not None and isinstance(scenario, Scenario) and sc.path:
        check_out_dir(out_dir, inputs=[(sc.path, "the scenario you are running")])
    check_interrupt()
    setup = build(sc, controller, until=duration, reuse=reuse)  # checked over what runs
    check_interrupt()
    if progress:
        from mobman_pin.scenarios.controller_loader import controller_source

        src = controller_source(setup.controller)
        if src is not None and src.path is not None:
            print(src.line(), file=sys.stderr, flush=True)
    s = sc.simulation
    if int(substeps) != substeps or substeps < 1:
        raise SimulationSetupError(f"substeps must be a positive integer, got {substeps}")
    integ = integrator or s.integrator
    which, why = select_engine(setup, engine or s.engine, integ)
    if which == "compiled" and sc.controller.update_limit_s is not None:
        _warn_untimed(setup.controller)
    _warn_unused(sc)
    dur = duration if duration is not None else s.duration
    dtc = s.dt_control * dt_scale
    check_run_size(dur, s.dt_sim * dt_scale / substeps,
                   max(1, int(round(s.log_every * substeps / dt_scale))),
                   row_values(setup.plant.model, len(setup.robot.actuated_joints)),
                   "simulation", str(sc.path) if sc.path else None)
    n_tab = int(math.ceil(dur / dtc)) + 1
    if reuse is None:
        setup.reference.tabulate(dtc, n_tab)
    else:
        ref = setup.reference

        def table() -> tuple:
            ref.tabulate(dtc, n_tab)
            return ref._table_state()

        ref._use_table(reuse.get("table", _fingerprint(
            "table", _section(setup.scenario, "trajectory", "force"), list(ref.order),
            list(setup.plant.model.motion), dtc, n_tab), table))
    kw: dict[str, Any] = dict(
        dt_sim=s.dt_sim * dt_scale / substeps, dt_control=dtc,
        log_every=max(1, int(round(s.log_every * substeps / dt_scale))),
        residual_bound=s.residual_bound, progress=progress, integrator=integ)
    args = (setup.plant, setup.controller, setup.nominal, setup.reference, setup.q0, setup.v0,
            dur)
    if which == "compiled":
        from mobman_pin.sim.compiled import simulate_compiled

        res = simulate_compiled(*args, **kw, update_limit_s=sc.controller.update_limit_s)
    else:
        res = simulate(*args, **kw, update_limit_s=sc.controller.update_limit_s)
    res.info["engine_reason"] = why
    summary = run_summary(res, setup)
    from mobman_pin.exceptions import warn
    from mobman_pin.results.checks import limit_messages, limits_line

    limits, drift = summary["joint_limits"], summary["drift"]
    drives, saturation = summary.get("drives"), summary.get("saturation")
    osc = summary.get("oscillation")
    interrupted = bool(res.info.get("interrupted"))
    path = save_run(res, summary, sc, out_dir) if out_dir is not None else None
    if interrupted:
        from mobman_pin.exceptions import RunInterruptedError

        raise RunInterruptedError(float(res.info.get("interrupted_at_s", 0.0)),
                                  str(path) if path is not None else None)
    folded = limits_line(limits) if res.error is not None else None  # under its message
    for line in limit_messages(limits) if res.error is None else []:
        warn(f"{line}, the URDF's limit (summary.json: joint_limits)")
    for line in drift:
        warn(line)
    if res.error is None:  # a diverged run's error says more than its contact force
        _warn_contact_loss(summary.get("contact_loss"))
        _warn_drives(drives)
        _warn_saturation(saturation)
        _warn_oscillation(osc)
    if isinstance(res.error, ControllerFaultError):
        fault = res.error.saved(str(path) if path is not None else None)
        fault.info = res.info  # what ran (engine, steps) up to the fault
        if folded:
            fault.add_note(folded)
        raise fault from res.error.exception
    if res.error is not None:
        err = res.error
        if path is not None:
            err = SimulationDivergedError(err.time, err.signal, err.value, err.bound, str(path))
        err.info = res.info  # what ran (engine, steps) up to the divergence
        if folded:
            err.add_note(folded)
        raise err
    return res, summary, path
