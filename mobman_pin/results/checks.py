"""Checks of a run before it starts (its size, its output folder) and after it ends.

The URDF checks are :mod:`mobman_pin.robot.checks`.

Every check raises a :class:`~mobman_pin.exceptions.MobmanError` subclass whose message names
what is wrong (the link, joint, key or file) and how to fix it, or warns with a
:class:`~mobman_pin.exceptions.MobmanWarning` (an error under :func:`mobman_pin.exceptions.strict`).

* Run sizes (:func:`check_run_size`): the step count, log memory and run time of a run,
  refused before anything is allocated when they are absurd.
* Output folders (:func:`check_out_dir`): an ``--out`` that is a file or cannot be written,
  refused before the run starts.
* Finished runs (:func:`joint_limit_report`, :func:`drift_report`): the URDF's joint position,
  velocity and effort limits along the run, and a tracking or force error that ended far
  outside the scenario's request.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from mobman_pin.exceptions import ResultsError, ScenarioError

__all__ = [
    "MAX_LOG_BYTES",
    "MAX_STEPS",
    "check_force_feasible",
    "check_out_dir",
    "check_run_size",
    "drift_report",
    "joint_limit_report",
    "limit_messages",
    "row_values",
]

MAX_STEPS = 200_000_000
"""Most integration steps a run may have (~40 min on the compiled engine, ~3 days on python)."""

MAX_LOG_BYTES = 8 * 1024**3
"""Most bytes the logs of one run may take in memory [B] (8 GiB)."""

#: seconds a step takes, for the run-time estimate of refused runs (measured, README)
STEP_SECONDS = {"compiled": 12e-6, "python": 1.4e-3}


# -- run sizes and output folders -----------------------------------------------------------------


def _fmt_bytes(b: float) -> str:
    for unit, f in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if b >= f:
            return f"{b / f:.3g} {unit}"
    return f"{b:.0f} B"


def _fmt_seconds(s: float) -> str:
    for unit, f in (("years", 3.15e7), ("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if s >= f:
            return f"{s / f:.3g} {unit}"
    return f"{s:.3g} s"


def check_run_size(duration: float, dt_sim: float, log_every: int, n_values: int,
                   key: str = "simulation", source: str | None = None) -> dict[str, float]:
    """Refuses a run whose step count or log memory would be absurd, before anything is allocated.

    Args:
        duration: run length [s].
        dt_sim: integration step [s].
        log_every: steps per logged row.
        n_values: floats in one logged row (q, v, I, ... together).
        key: the scenario table to name in errors.
        source: the scenario file, for errors.

    Returns:
        The estimates: ``steps``, ``log_bytes`` [B], ``seconds_compiled`` and
        ``seconds_python`` [s].

    Raises:
        ScenarioError: dt_sim larger than the duration, more than :data:`MAX_STEPS` steps, or
            logs beyond :data:`MAX_LOG_BYTES`; the message gives the estimates.
    """
    if dt_sim > duration:
        raise ScenarioError(f"{key}.dt_sim", f"the step dt_sim = {dt_sim:g} s is larger than the "
                                             f"duration = {duration:g} s: the run would have no "
                                             f"step; make dt_sim smaller than the duration",
                            source)
    steps = duration / dt_sim
    rows = steps / max(1, log_every) + 1
    log_bytes = rows * n_values * 8.0
    est = {"steps": steps, "log_bytes": log_bytes,
           "seconds_compiled": steps * STEP_SECONDS["compiled"],
           "seconds_python": steps * STEP_SECONDS["python"]}
    what = (f"{steps:.3g} steps (duration {duration:g} s / dt_sim {dt_sim:g} s), log memory "
            f"{_fmt_bytes(log_bytes)} (log_every = {log_every}), run time about "
            f"{_fmt_seconds(est['seconds_compiled'])} compiled, "
            f"{_fmt_seconds(est['seconds_python'])} python")
    if steps > MAX_STEPS:
        raise ScenarioError(f"{key}.dt_sim", f"the run is too long: {what}; the limit is "
                                             f"{MAX_STEPS:.3g} steps: shorten the duration or "
                                             f"take a larger dt_sim", source)
    if log_bytes > MAX_LOG_BYTES:
        raise ScenarioError(f"{key}.log_every", f"the logs would not fit in memory: {what}; the "
                                                f"limit is {_fmt_bytes(MAX_LOG_BYTES)}: raise "
                                                f"log_every or shorten the run", source)
    return est


def check_out_dir(path: str | os.PathLike[str]) -> Path:
    """Refuses an output folder that cannot be written, before a run starts.

    The folder may exist (it is replaced atomically at the end) or not (its nearest existing
    parent must be a folder this process can write into).

    Returns:
        The absolute path.

    Raises:
        ResultsError: the path is a file, a parent is a file, or the folder cannot be written.
    """
    target = Path(path).absolute()
    if target.exists() and not target.is_dir():
        raise ResultsError(str(target), "--out exists and is not a folder (it is a file); "
                                        "give a folder path")
    parent = target.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ResultsError(str(target), f"--out cannot be made: {parent} is not a folder "
                                        "(it is a file)")
    if not os.access(parent, os.W_OK | os.X_OK) or \
            (target.exists() and not os.access(target, os.W_OK | os.X_OK)):
        raise ResultsError(str(target), f"--out is not writable: this process cannot write "
                                        f"into {parent}")
    probe = parent / f".mobman-write-check-{os.getpid()}"
    try:
        probe.mkdir()
        probe.rmdir()
    except OSError as e:
        raise ResultsError(str(target), f"--out is not writable: cannot create a folder in "
                                        f"{parent} ({e.strerror})") from None
    return target


# -- finished runs --------------------------------------------------------------------------------


def joint_limit_report(robot: Any, signals: Any, *, wide: float = 1e4) -> dict[str, Any]:
    """The URDF's joint limits checked along a run.

    Positions q against [lower, upper], speeds |v| against the velocity limit, and each motor's
    joint torque |tau| against the effort limit of its joint; joints without a limit (written
    as +-``wide`` or more) are skipped. Limits of the planar root joints are not checked.

    Args:
        robot: the run's :class:`~mobman_pin.robot.Robot`.
        signals: a mapping with the logged "t", "q", "v" and "tau" arrays.
        wide: bounds at or beyond this magnitude count as no bound.

    Returns:
        ``{"position": [...], "velocity": [...], "effort": [...]}``: one entry per joint that
        passed its limit, ``{"joint", "limit", "worst", "first_time_s"}`` [m, rad, m/s, rad/s,
        N, N m, s].
    """
    import numpy as np

    t = np.asarray(signals["t"], float)
    q = np.asarray(signals["q"], float)
    v = np.asarray(signals["v"], float)
    tau = np.asarray(signals["tau"], float)
    model = robot.model
    names = list(robot.joint_names)
    out: dict[str, list[dict[str, Any]]] = {"position": [], "velocity": [], "effort": []}
    if t.size == 0:
        return out
    lo, hi = np.asarray(model.lowerPositionLimit), np.asarray(model.upperPositionLimit)
    vel = np.asarray(model.velocityLimit)
    eff = np.asarray(model.effortLimit)
    tol = 1e-9
    for i, n in enumerate(names):
        if n in ("base_x", "base_y", "base_theta"):
            continue
        if abs(lo[i]) < wide:
            below = q[:, i] < lo[i] - tol
            if below.any():
                out["position"].append({"joint": n, "limit": float(lo[i]), "worst":
                                        float(q[:, i].min()),
                                        "first_time_s": float(t[np.argmax(below)])})
        if abs(hi[i]) < wide:
            above = q[:, i] > hi[i] + tol
            if above.any():
                out["position"].append({"joint": n, "limit": float(hi[i]), "worst":
                                        float(q[:, i].max()),
                                        "first_time_s": float(t[np.argmax(above)])})
        if 0 < vel[i] < wide:
            fast = np.abs(v[:, i]) > vel[i] * (1 + tol)
            if fast.any():
                out["velocity"].append({"joint": n, "limit": float(vel[i]),
                                        "worst": float(np.abs(v[:, i]).max()),
                                        "first_time_s": float(t[np.argmax(fast)])})
    for k, n in enumerate(robot.actuated_joints):
        i = names.index(n)
        if 0 < eff[i] < wide and tau.shape[1] > k:
            big = np.abs(tau[:, k]) > eff[i] * (1 + tol)
            if big.any():
                out["effort"].append({"joint": n, "limit": float(eff[i]),
                                      "worst": float(np.abs(tau[:, k]).max()),
                                      "first_time_s": float(t[np.argmax(big)])})
    return out


def limit_messages(report: dict[str, Any]) -> list[str]:
    """One line per limit a run passed (:func:`joint_limit_report`)."""
    unit = {"position": "m or rad", "velocity": "m/s or rad/s", "effort": "N or N m"}
    lines = []
    for kind in ("position", "velocity", "effort"):
        for e in report.get(kind, []):
            lines.append(f"joint {e['joint']!r} passed its {kind} limit {e['limit']:.4g} "
                         f"[{unit[kind]}] (worst {e['worst']:.4g}, first at t = "
                         f"{e['first_time_s']:.4g} s)")
    return lines


#: a final tracking error above this [m, rad] that is also worse than at the start is a drift
DRIFT_TRACKING = 0.1
#: a final force error above this [N] and above half the desired force is a drift
DRIFT_FORCE = 1.0


def drift_report(signals: Any) -> list[str]:
    """Messages for a run whose tracking or force error ended far outside the request.

    Tracking: the final |zeta - zeta_d| is above :data:`DRIFT_TRACKING` and above 1.5x its
    initial value (the controller lost the trajectory instead of converging). Force: the final
    |lambda_h - lambda_d| is above :data:`DRIFT_FORCE` N and above half of |lambda_d|.

    Returns:
        One message per drifted quantity (empty: the run ended where it was asked to).
    """
    import numpy as np

    t = np.asarray(signals["t"], float)
    if t.size < 2:
        return []
    out = []
    e = np.linalg.norm(np.asarray(signals["zeta"]) - np.asarray(signals["zeta_d"]), axis=1)
    if e[-1] > DRIFT_TRACKING and e[-1] > 1.5 * e[0]:
        z = np.abs(np.asarray(signals["zeta"])[-1] - np.asarray(signals["zeta_d"])[-1])
        out.append(f"the tracking error ended at {e[-1]:.4g} (started at {e[0]:.4g}; the worst "
                   f"coordinate is entry {int(np.argmax(z))} of zeta, off by {z.max():.4g}): the "
                   f"motion drifted away from the trajectory")
    lh, ld = np.asarray(signals["lambda_h"]), np.asarray(signals["lambda_d"])
    if lh.size:
        ef = float(np.abs(lh[-1] - ld[-1]).max())
        if ef > DRIFT_FORCE and ef > 0.5 * float(np.abs(ld[-1]).max()):
            out.append(f"the force error ended at {ef:.4g} N (desired {np.abs(ld[-1]).max():.4g}"
                       f" N): the contact force drifted away from its set-point")
    return out


def check_force_feasible(model: Any, motors: Any, q: Any, v: Any, force: float,
                         key: str = "force.setpoint", source: str | None = None,
                         *, wide: float = 1e4) -> None:
    """Refuses a desired contact force the motors or the joints cannot hold.

    A static lower bound at the initial state (gravity and motion left out): the motor torques
    tau (m,) that hold ``force`` on the surface solve H^T B G_r K_N I = J1^T lambda (least
    squares, smallest currents). Each motor needs at least R_a |I| volts at rest, checked
    against its voltage limit ``v_max``; each joint's torque G_r K_N |I| is checked against the
    URDF's effort limit of its joint (limits of ``wide`` or more count as none). Without
    either limit the motors are ideal and any force passes.

    Args:
        model: the plant's :class:`~mobman_pin.model.projections.ConstrainedModel`.
        motors: its :class:`~mobman_pin.plant.motors.MotorParameters`.
        q: the initial configuration (n,) [m, rad].
        v: the initial velocity (n,) [m/s, rad/s].
        force: the largest desired contact force [N].
        key: the scenario key named in the error.
        source: the scenario file named in the error.
        wide: effort limits at or above this [N m, N] are no limit (as in
            :func:`joint_limit_report`).

    Raises:
        ScenarioError: the voltage needed passes the limit, or the torque needed passes a
            joint's effort limit; the message gives it and the largest force that holds.
    """
    import numpy as np

    if not force > 0 or model.k == 0:
        return
    robot = model.robot
    names = list(robot.joint_names)
    effort = np.asarray(robot.model.effortLimit, float)
    eff = np.array([effort[names.index(j)] if j in names else np.inf
                    for j in robot.actuated_joints])
    eff = np.where((eff > 0) & (eff < wide), eff, np.inf)
    if motors.v_max is None and not np.isfinite(eff).any():
        return
    t = model.evaluate(np.asarray(q, float), np.asarray(v, float))
    gk = np.asarray(motors.G_r) * np.asarray(motors.K_N) * np.ones(len(eff))
    B = robot.B * gk[None, :]
    HtB = t.H.T @ B
    rhs = t.J1.T @ np.full(model.k, float(force) / max(1, model.k))
    I, *_ = np.linalg.lstsq(HtB, rhs, rcond=None)
    if motors.v_max is not None:
        volts = np.abs(np.asarray(motors.R_a) * I)
        ratio = volts / np.asarray(motors.v_max)
        worst = int(np.argmax(ratio))
        if ratio[worst] > 1.0:
            joint = robot.actuated_joints[worst]
            raise ScenarioError(key, f"the desired force {force:g} N is beyond the motors: "
                                     f"holding it needs at least {volts[worst]:.4g} V on the "
                                     f"motor of {joint!r} ({abs(I[worst]):.4g} A), above its "
                                     f"voltage limit v_max = "
                                     f"{np.asarray(motors.v_max)[worst]:g} V; the motors hold "
                                     f"at most about {force / ratio[worst]:.4g} N here", source)
    tau = np.abs(gk * I)
    ratio = tau / eff
    worst = int(np.argmax(ratio))
    if ratio[worst] > 1.0:
        joint = robot.actuated_joints[worst]
        raise ScenarioError(key, f"the desired force {force:g} N is beyond the joints: holding "
                                 f"it needs at least {tau[worst]:.4g} N m (N on a prismatic "
                                 f"joint) on {joint!r}, above its effort limit "
                                 f"{eff[worst]:g} in the URDF; the joints hold at most about "
                                 f"{force / ratio[worst]:.4g} N here (a larger effort limit in "
                                 f"the URDF allows more)", source)


def row_values(model: Any, n_motors: int) -> int:
    """Floats in one logged row of a run on ``model`` (for :func:`check_run_size`)."""
    n, k, l_, nz = model.n, model.k, model.l, len(model.motion)
    return 1 + 2 * n + 4 * n_motors + 2 * k + 3 * nz + 2 * k + l_ + 3 + 1 + (3 * nz + 2 * k
                                                                             + n_motors + 1)
