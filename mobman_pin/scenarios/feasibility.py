"""Does the task fit the drives? Checked before the run, from the nominal model.

Along the reference (``samples`` instants over the run) the robot is put where the task wants
it: the motion coordinates at zeta_d(t), the wheel-dependent coordinates integrated from
v = H L zeta_d' (Heun), the contact-dependent ones solved on the surface. There the constrained
inverse dynamics of the nominal model give the generalized force the task needs,

    u_a = M_L zeta_d'' + C_L zeta_d' + G_L + L^T H^T d(t)          (the motion)
    u_b = lambda_d - Z (Cbar zeta_d' + G1 + H^T d(t) - L^{+T} u_a) (the contact force)
    u = L^{+T} u_a - J1^T u_b,      B1 tau = u                    (the controller's split)

and the drives' equations (mobman_pin/plant/motors.py, the true motors) what it costs them:
the joint speed q', the current I = tau / (G_r K_N), the voltage
v = R_a I + L_a I' + K_e G_r q' (I' by differences along the samples).

The start transient: the run starts at rest with zero currents, off the reference by its
start error (the start pose against zeta_d(0), its velocity against zeta_d'(0): a sine without
a ramp starts with a velocity step). At t = 0 the drives then need the holding torques plus the
motion law's command on that error (:func:`start_feedback`: the robust family's law with the
scenario's gains, sized or given; another controller as a critically damped loop at the
automatic gains' bandwidth or their default 1 / (16 dt_control)), the currents rising from
zero through the command filter (the controller's tau_filter, 1 ms by default): v = (L_a +
alpha_0) I / tau_f + R_a I + K_e omega_m, alpha_0 the robust current loop's bound on I_d'
(alpha[0], 0.008 V s/A by default; 0 for a P or PI loop), which acts fully while the current
error is large: a UR5 holding its arm on the base needed 48 V at 1 ms, 38 V at 2 ms.

Each need is compared with what the drive gives: the joint's velocity limit (the URDF's; not a
fallback the sizing invented), its rated current (the current of the joint's effort limit,
effort / (G_r K_N): sized drives always have one, given motors when the URDF's effort is
usable) and the supply (v_max). Along the reference a need past a limit refuses the run
(:class:`~mobman_pin.exceptions.FeasibilityError`; ``[simulation] feasibility = "warn"`` warns
instead, ``"off"`` skips the check); the start transient only warns: the controller meets it
with the drives at their limit for a few milliseconds (saturation, with anti-windup), which a
steady need cannot be. The report (summary.json ``feasibility``) gives every drive's headroom,
needed / available, for speed, current and voltage.

Position limits: the actuated joints' positions along the reference (the same samples: the
motion coordinates at zeta_d(t), the contact-dependent joint solved on the surface) and at the
start pose are compared with the URDF's position limits (:func:`position_limits`: none for a
continuous joint or a wheel). A joint past its limit refuses the run like a drive's need,
naming the joint, the instant (or the start pose), the value, the limit and the ways out (a
motion inside the range, a start pose farther from the limit, a surface at another height or
another dependent joint for the joint solved on the contact); the report gives each joint's
range along the reference and its margin to the nearer limit (``joints[j]["position"]``).
"""

from __future__ import annotations

import contextlib
import math
import weakref
from typing import Any

import numpy as np

__all__ = ["FeasibilityReport", "check_feasibility", "drive_limits", "gain_limits",
           "position_limits", "start_error", "start_needs", "task_needs", "task_path"]

#: the reference is sampled at most this far apart [s], and at least this many times
SAMPLE_STEP = 0.05
MIN_SAMPLES = 40
MAX_SAMPLES = 200
#: the command filter's time constant assumed for the start's current rise [s]
TAU_FILTER = 1e-3
_WHAT = {"speed": ("rad/s or m/s", "velocity limit"), "current": ("A", "rated current"),
         "voltage": ("V", "supply")}


class FeasibilityReport(dict):
    """The check's result (a dict for summary.json) with the misfits as attributes.

    Keys: ``mode``, ``samples``, ``bandwidth_rad_s`` (of the start transient), ``joints``
    (joint -> {"speed" | "current" | "voltage": {"needed", "available", "ratio", "t_s"},
    "start": the same for the start transient, "position": {"min", "max", "lower", "upper",
    "margin"} [rad or m] along the reference}), ``over`` and ``start_over`` (lists of
    {"joint", "what", "needed", "available", "unit", "t_s"}; ``what`` "position" for a joint
    past its URDF position limit, with "side" and "start"), ``fits``.
    """


def drive_limits(robot: Any, motors: Any, sizing: dict | None) -> dict[str, np.ndarray]:
    """What each drive gives: velocity limit, rated current and supply (NaN: none).

    Args:
        robot: The :class:`~mobman_pin.robot.Robot`.
        motors: The true :class:`~mobman_pin.plant.motors.MotorParameters`.
        sizing: The sizing report (``SizedDrives.report()``) of sized drives, or None.

    Returns:
        ``speed`` [rad/s or m/s] (the URDF's usable velocity limits only), ``current`` [A]
        (effort / (G_r K_N)), ``voltage`` [V] (v_max), each (m,).
    """
    from mobman_pin.robot.urdf import DEFAULT_EFFORT, DEFAULT_VELOCITY

    joints = list(robot.actuated_joints)
    model = robot.model
    fb = set(sizing.get("fallback_limits", ())) if sizing else set()
    speed, effort = [], []
    for j in joints:
        iv = int(model.joints[model.getJointId(j)].idx_v)
        e, w = float(model.effortLimit[iv]), float(model.velocityLimit[iv])
        ok_w = math.isfinite(w) and 0 < w < 1e9 and w != DEFAULT_VELOCITY and j not in fb
        speed.append(w if ok_w else math.nan)
        if sizing:
            effort.append(float(sizing["joints"][j]["effort"]))
        else:
            ok_e = math.isfinite(e) and 0 < e < 1e9 and e != DEFAULT_EFFORT
            effort.append(e if ok_e else math.nan)
    gk = np.asarray(motors.G_r) * np.asarray(motors.K_N)
    vmax = (np.full(len(joints), math.nan) if motors.v_max is None
            else np.asarray(motors.v_max, float))
    return {"speed": np.array(speed), "current": np.array(effort) / gk, "voltage": vmax}


def _path(model: Any, evaluate: Any, reference: Any, q0: np.ndarray, times: np.ndarray):
    """Configurations and velocities along the reference (module docstring), one per time."""
    from mobman_pin.exceptions import MobmanError
    from mobman_pin.model.initial import consistent_initial_state

    n = model.n
    zi = model.zeta_indices
    q = np.array(q0, float)
    out = []
    v_prev = np.zeros(n)
    q_prev = q.copy()
    for i, t in enumerate(times):
        r = reference(float(t))
        if i:
            dt = float(t - times[i - 1])
            q = q + dt * v_prev  # predictor; the corrector below once v is known
        q[zi] = r.zeta
        try:
            q, _ = consistent_initial_state(model, q)
        except MobmanError:
            break
        tm0 = evaluate(q, np.zeros(n))
        v = np.asarray(tm0.H) @ (np.asarray(tm0.L) @ np.asarray(r.zeta_dot, float))
        if i:  # Heun for the wheel-dependent coordinates (the contact was solved at the predictor)
            q[model.dep] = q_prev[model.dep] + dt * 0.5 * (v_prev[model.dep] + v[model.dep])
        out.append((float(t), q.copy(), v, r))
        q_prev, v_prev = q.copy(), v
    return out


#: model -> (its dynamic parameters' bytes, the compiled evaluator of them): one C++ copy of
#: a model for the checks of a build (task_needs, start_needs), made again when the model's
#: inertias or armature changed
_EVALUATORS: weakref.WeakKeyDictionary[Any, tuple[bytes, Any]] = weakref.WeakKeyDictionary()


def _parameters(model: Any) -> bytes:
    """The model's inertias and armature, as bytes (what the compiled copy is made of)."""
    pm = model.model
    params = [pm.inertias[j].toDynamicParameters() for j in range(1, pm.njoints)]
    return np.asarray(params, float).tobytes() + np.asarray(pm.armature, float).tobytes()


def _evaluator(model: Any):
    """The model's terms as a function of (q, v).

    The compiled model's when the extension loads (a compiled run imports no scipy), else the
    Python model's.
    """
    from types import SimpleNamespace

    from mobman_pin.exceptions import MobmanError
    from mobman_pin.sim import _engine

    if _engine.load_core() is not None and _engine.unsupported_reason(model) is None:
        try:
            key = _parameters(model)
            kept = _EVALUATORS.get(model)
        except TypeError:  # a model that cannot be weakly referenced: not kept
            key, kept = b"", None
        if kept is not None and kept[0] == key:
            return kept[1]
        try:
            cm = _engine.compiled_model(model)
        except MobmanError:
            return model.evaluate

        def evaluate(q: np.ndarray, v: np.ndarray) -> Any:
            return SimpleNamespace(**cm.evaluate(q, v))

        if key:
            with contextlib.suppress(TypeError):
                _EVALUATORS[model] = (key, evaluate)
        return evaluate
    return model.evaluate


def _torques(B1: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The torques tau with B1 tau = u (numpy).

    Square B1 solved, more motors the minimum norm, fewer the least squares (the run itself then
    refuses it: ActuationError).
    """
    p, m = B1.shape
    if m == p:
        return np.linalg.solve(B1, u)
    if m > p:
        return B1.T @ np.linalg.solve(B1 @ B1.T, u)
    return np.linalg.lstsq(B1, u, rcond=None)[0]


def _inverse_dynamics(evaluate: Any, k: int, q: np.ndarray, v: np.ndarray, zdd: np.ndarray,
                      lam: np.ndarray, d: np.ndarray | None,
                      feedback: Any = None) -> np.ndarray:
    """The motor torques tau (m,) [N m, N] the task needs at (q, v) (module docstring).

    ``feedback``: terms -> an extra u_a (p - k,) [N, N m] (the start error's feedback), or None.
    """
    tm = evaluate(q, v)
    L = np.asarray(tm.L)
    d1 = np.asarray(tm.H).T @ d if d is not None else np.zeros(L.shape[0])
    zd = np.asarray(tm.zeta_dot)
    u_a = np.asarray(tm.M_L) @ zdd + np.asarray(tm.C_L) @ zd + np.asarray(tm.G_L) + L.T @ d1
    if feedback is not None:
        u_a = u_a + feedback(tm)
    Lpt_ua = L @ np.linalg.solve(L.T @ L, u_a)  # L^{+T} u_a
    u = Lpt_ua
    if k:
        w = np.asarray(tm.Z) @ (np.asarray(tm.Cbar) @ zd + np.asarray(tm.G1) + d1 - Lpt_ua)
        u = Lpt_ua - np.asarray(tm.J1).T @ (np.asarray(lam, float) - w)
    return _torques(np.asarray(tm.B1), u)


def _times(duration: float) -> np.ndarray:
    n_s = int(min(MAX_SAMPLES, max(MIN_SAMPLES, math.ceil(duration / SAMPLE_STEP))))
    return np.linspace(0.0, float(duration), n_s + 1)


def task_path(model: Any, reference: Any, q0: np.ndarray, duration: float
              ) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """Where the robot is along the reference at the check's instants: (t, q, v) each.

    The motion coordinates at zeta_d(t), the dependent ones solved (module docstring); it
    depends on the model, the reference's motion (not its force) and q0 only, so
    :func:`task_needs` takes it (``path=``) for another force or disturbance.

    Args:
        model: The nominal constrained model.
        reference: t [s] -> Reference.
        q0: The start configuration (n,) [m, rad].
        duration: The run's length [s].

    Returns:
        (t [s], q (n,) [m, rad], v (n,) [m/s, rad/s]) per instant, fewer when the reference
        leaves the surface's reach.
    """
    evaluate = _evaluator(model)
    return [(t, q, v) for t, q, v, _ in _path(model, evaluate, reference, q0, _times(duration))]


def task_needs(model: Any, motors: Any, reference: Any, q0: np.ndarray, duration: float,
               disturbance: Any = None, path: Any = None) -> dict[str, np.ndarray]:
    """The speeds, torques, currents and voltages the reference needs (module docstring).

    Args:
        model: The nominal :class:`~mobman_pin.model.projections.ConstrainedModel`.
        motors: The true motors (m).
        reference: t [s] -> :class:`~mobman_pin.control.interface.Reference`.
        q0: The start configuration (n,) [m, rad].
        duration: The run's length [s].
        disturbance: t -> d(t) (n,) [N, N m], or None.
        path: :func:`task_path` of the same model, reference motion, q0 and duration, or
            None (found here); the result is the same.

    Returns:
        ``t`` (N,) [s] and ``speed`` [rad/s, m/s], ``torque`` [N m, N], ``current`` [A],
        ``voltage`` [V], ``position`` [rad, m] (the actuated joints'), each (N, m); fewer rows
        when the reference leaves the surface's reach (the contact cannot be solved there).
    """
    idx = model.robot.joint_indices(model.robot.actuated_joints)
    rows = []
    evaluate = _evaluator(model)
    points = (_path(model, evaluate, reference, q0, _times(duration)) if path is None else
              ((t, q, v, reference(t)) for t, q, v in path))
    for t, q, v, r in points:
        d = disturbance(t) if disturbance is not None else None
        tau = _inverse_dynamics(evaluate, model.k, q, v, np.asarray(r.zeta_ddot, float),
                                r.lambda_d, d)
        rows.append((t, v[idx], tau, q[idx]))
    t = np.array([x[0] for x in rows])
    position = np.array([x[3] for x in rows]).reshape(len(rows), -1)
    speed = np.array([x[1] for x in rows]).reshape(len(rows), -1)
    tau = np.array([x[2] for x in rows]).reshape(len(rows), -1)
    current = tau / (np.asarray(motors.G_r) * np.asarray(motors.K_N))
    dI = np.gradient(current, t, axis=0) if len(t) > 1 else np.zeros_like(current)
    volt = (np.asarray(motors.R_a) * current + np.asarray(motors.L_a) * dI
            + np.asarray(motors.K_e) * np.asarray(motors.G_r) * speed)
    return {"t": t, "speed": speed, "torque": tau, "current": current, "voltage": volt,
            "position": position}


_ROBUST_FAMILY = ("robust", "nonrobust", "robust_printed", "boundary_layer")


def start_feedback(gains: dict | None, controller: str, bandwidth: float, reference: Any,
                   e0: np.ndarray, ed0: np.ndarray) -> Any:
    """The motion law's command on the start error (the integral still zero), terms -> u_a.

    The robust family's law with its gains (laws.py: u_a = -K_p r - W r Phi^2 / (Phi gamma +
    delta), r = e' + k_zeta e, delta(0) = delta_a + delta_c); any other controller as a
    critically damped loop at ``bandwidth`` omega [rad/s]: u_a = -2 omega m r with k_zeta =
    omega / 4 and m the apparent inertia 1 / diag(M_L^-1).
    """
    r = reference(0.0)
    nz = len(e0)
    def sized(name: str, n: int) -> bool:  # a gain of a wrong size: the controller says so
        x = np.atleast_1d(np.asarray(gains.get(name, 0.0), float)) if gains else np.zeros(1)
        return x.size in (1, n)

    if (gains is not None and controller in _ROBUST_FAMILY
            and all(sized(k, nz) for k in ("K_p", "k_zeta", "W")) and sized("c", 5)):
        def g(name: str, default: Any, n: int = nz) -> np.ndarray:
            x = np.atleast_1d(np.asarray(gains.get(name, default), float))
            return np.full(n, x[0]) if x.size == 1 else x

        K_p, k_z = g("K_p", 1.0), g("k_zeta", 1.0)
        r0 = ed0 + k_z * e0
        if controller == "nonrobust":
            return lambda tm: -K_p * r0
        W, c, rho = g("W", 1.0), g("c", 8.0, 5), float(g("rho", 0.05, 1)[0])
        dl = float(g("delta_a", 0.1, 1)[0] + g("delta_c", 1e-3, 1)[0])

        def robust(tm: Any) -> np.ndarray:
            zr_d = np.asarray(r.zeta_dot) - k_z * e0
            zr_dd = np.asarray(r.zeta_ddot) - k_z * ed0
            nzr = float(np.linalg.norm(zr_d))
            Phi = (c[0] * np.linalg.norm(zr_dd) + c[1] * nzr
                   + c[2] * np.linalg.norm(tm.zeta_dot) * nzr + c[3] + c[4])
            gam = max(float(np.linalg.norm(r0)), rho)
            return -K_p * r0 - W * r0 * (Phi**2 / (Phi * gam + dl))
        return robust

    def closure(tm: Any) -> np.ndarray:
        m = 1.0 / np.diag(np.linalg.inv(np.asarray(tm.M_L)))
        return -2.0 * bandwidth * m * (ed0 + bandwidth / 4.0 * e0)
    return closure


def start_needs(model: Any, motors: Any, reference: Any, q0: np.ndarray, v0: np.ndarray,
                feedback: Any, disturbance: Any = None, tau_filter: float = TAU_FILTER,
                alpha0: float = 0.0) -> dict[str, np.ndarray]:
    """The start transient's needs (module docstring), each (m,).

    Args:
        model: The nominal constrained model.
        motors: The true motors.
        reference: t -> Reference.
        q0: The start configuration (n,) [m, rad].
        v0: The start velocity (n,) [m/s, rad/s].
        feedback: terms -> the start error's u_a (:func:`start_feedback`).
        disturbance: t -> d(t), or None.
        tau_filter: The command filter's time constant [s] the currents rise through.
        alpha0: The robust current loop's bound on I_d' [V s / A] (alpha[0]; 0 for a PI or P
            loop): at the start it adds about alpha0 I / tau_filter to each drive's voltage.

    Returns:
        ``speed``, ``torque``, ``current``, ``voltage`` (m,).
    """
    r = reference(0.0)
    evaluate = _evaluator(model)
    d = disturbance(0.0) if disturbance is not None else None
    tau = _inverse_dynamics(evaluate, model.k, q0, v0, np.asarray(r.zeta_ddot, float),
                            r.lambda_d, d, feedback)
    idx = model.robot.joint_indices(model.robot.actuated_joints)
    speed = np.abs(np.asarray(v0)[idx])
    cur = tau / (np.asarray(motors.G_r) * np.asarray(motors.K_N))
    volt = ((np.asarray(motors.L_a) + alpha0) / tau_filter + np.asarray(motors.R_a)) * cur \
        + np.asarray(motors.K_e) * np.asarray(motors.G_r) * speed
    return {"speed": speed, "torque": tau, "current": cur, "voltage": volt}


def _start_filter(ctl: Any) -> tuple[float, float]:
    """The command filter [s] and the robust loop's alpha_0 [V s / A] the start meets.

    The controller's ``tau_filter`` (default :data:`TAU_FILTER`; none or 0, as ``pd`` has:
    :data:`TAU_FILTER`) and, for the robust current loop (robust, robust_printed,
    boundary_layer), ``alpha[0]`` (default the drive's); 0 for the others.
    """
    from mobman_pin.controllers.laws import CurrentDrive

    g = dict(ctl.gains)
    try:
        tau_f = float(g.get("tau_filter", TAU_FILTER))
    except (TypeError, ValueError):  # a wrong gain: the controller says so
        tau_f = TAU_FILTER
    if not (math.isfinite(tau_f) and tau_f > 0.0):
        tau_f = TAU_FILTER
    a0 = 0.0
    if ctl.name in ("robust", "robust_printed", "boundary_layer"):
        try:
            a0 = float(np.atleast_1d(np.asarray(g.get("alpha", CurrentDrive.GAINS["alpha"][1]),
                                                float))[0])
        except (TypeError, ValueError):
            a0 = 0.0
        a0 = a0 if math.isfinite(a0) and a0 > 0.0 else 0.0
    return tau_f, a0


def _table(joints: list[str], needs: dict, limits: dict, t: np.ndarray | None
           ) -> tuple[dict, list[dict]]:
    out: dict = {}
    over: list[dict] = []
    for i, j in enumerate(joints):
        row = {}
        for what in ("speed", "current", "voltage"):
            x = np.abs(np.atleast_2d(needs[what])[:, i])
            k = int(np.argmax(x)) if x.size else 0
            need = float(x[k]) if x.size else 0.0
            avail = float(limits[what][i])
            ratio = need / avail if math.isfinite(avail) and avail > 0 else None
            row[what] = {"needed": need, "available": avail if math.isfinite(avail) else None,
                         "ratio": ratio, "t_s": float(t[k]) if t is not None and x.size else 0.0}
            if ratio is not None and ratio > 1.0:
                over.append({"joint": j, "what": what, "needed": need, "available": avail,
                             "unit": _WHAT[what][0], "t_s": row[what]["t_s"]})
        out[j] = row
    return out, over


#: a position limit this wide or wider is no limit (a continuous joint's +-1e4 rad) [rad, m]
NO_POSITION_LIMIT = 1e3


def position_limits(robot: Any) -> tuple[np.ndarray, np.ndarray]:
    """The URDF's position limits of the actuated joints (lower, upper), NaN where there is none.

    None: a continuous joint (the loader's +-1e4 rad), a wheel, an infinite or empty range
    (lower >= upper), a bound at or beyond :data:`NO_POSITION_LIMIT`.

    Returns:
        (lower, upper), each (m,) [rad or m].
    """
    model = robot.model
    lo, hi = [], []
    wheels = set(getattr(robot, "wheel_joints", ()) or ())
    for j in robot.actuated_joints:
        iq = int(model.joints[model.getJointId(j)].idx_q)
        a, b = float(model.lowerPositionLimit[iq]), float(model.upperPositionLimit[iq])
        ok = (j not in wheels and math.isfinite(a) and math.isfinite(b) and a < b
              and max(abs(a), abs(b)) < NO_POSITION_LIMIT)
        lo.append(a if ok else math.nan)
        hi.append(b if ok else math.nan)
    return np.array(lo), np.array(hi)


def _position_table(joints: list[str], q: np.ndarray, t: np.ndarray, lo: np.ndarray,
                    hi: np.ndarray, start: bool = False) -> tuple[dict, list[dict]]:
    """Each joint's range along the samples q (N, m) against its limits, and the misfits."""
    out: dict = {}
    over: list[dict] = []
    q = np.atleast_2d(q)
    for i, j in enumerate(joints):
        x = q[:, i] if q.size else np.zeros(0)
        row = {"min": float(x.min()) if x.size else None,
               "max": float(x.max()) if x.size else None,
               "lower": None if math.isnan(lo[i]) else float(lo[i]),
               "upper": None if math.isnan(hi[i]) else float(hi[i]), "margin": None}
        if x.size and not math.isnan(lo[i]):
            below, above = lo[i] - x, x - hi[i]
            ex = np.maximum(below, above)
            k = int(np.argmax(ex))
            row["margin"] = float(-ex[k])
            if ex[k] > 1e-9:
                side = "lower" if below[k] >= above[k] else "upper"
                over.append({"joint": j, "what": "position", "needed": float(x[k]),
                             "available": float(lo[i] if side == "lower" else hi[i]),
                             "side": side, "unit": "rad or m",
                             "ratio": 1.0 + float(ex[k]) / float(hi[i] - lo[i]),
                             "t_s": 0.0 if start else float(t[k]), "start": start})
        out[j] = row
    return out, over


def _worst(names: list[str], x: np.ndarray) -> str:
    i = int(np.argmax(np.abs(x))) if len(x) else 0
    return f"{names[i]} {float(x[i]):+.3g}" if len(x) else "none"


def _line(o: dict) -> str:
    if o["what"] == "position":
        where = "the start pose" if o.get("start") else f"t = {o['t_s']:.3g} s"
        return (f"{o['joint']} at {where} reaches {o['needed']:.4g} rad or m, past its URDF "
                f"{o['side']} position limit {o['available']:.4g} (by "
                f"{abs(o['needed'] - o['available']):.3g})")
    return (f"{o['joint']} at t = {o['t_s']:.3g} s needs {o['needed']:.4g} {o['unit']} of "
            f"{o['what']}, {o['needed'] / o['available']:.2f} x its {_WHAT[o['what']][1]} "
            f"{o['available']:.4g} {o['unit']}")


def ways_out(over: list[dict], sized: bool, lockable: dict[str, float] | None = None) -> str:
    """The ways out of a misfit, for the messages.

    ``lockable``: joint -> its start value [rad, m] for the misfit joints the task may do
    without (arm joints, not wheels): a ``[robot] locked_joints`` line holds them there.
    """
    whats = {o["what"] for o in over}
    out = []
    if "position" in whats:
        out.append("a motion that keeps the joint inside its range (a smaller move's by or "
                   "sine amplitude, or one away from the limit), a start pose farther from it "
                   "([initial] position or contact_point), for a joint solved on the contact "
                   "(coordinates.dependent) a surface at another height (contact.offset) or "
                   "another dependent joint ([coordinates] dependent)")
    if whats & {"speed", "current", "voltage"}:
        out.append("a slower motion (a longer duration of the move, a smaller amplitude or "
                   "omega of the sine)")
    if "current" in whats:
        out.append("a lower force (force.setpoint) or a pose that loads the joint less "
                   "(the surface nearer, initial.base)")
    if "voltage" in whats:
        need = max(o["needed"] for o in over if o["what"] == "voltage")
        v = math.ceil(need * 1.2 / 12.0) * 12.0
        out.append(f"a higher supply: [plant.true.motors] v_max = {v:g} [V]"
                   + (" (keeps the sized motors; supply = ... sizes them anew for that supply, "
                      "which scales their voltage need with it)" if sized else ""))
    out.append("a drive of your own ([plant.true.motors] values, sizing = \"urdf\" to replace "
               "only some)")
    locks = {o["joint"]: lockable[o["joint"]] for o in over
             if lockable and o["joint"] in lockable and o["what"] != "position"}
    if locks:
        out.append("if the task can do without the joint (a torso or waist between the base and "
                   "the arm), lock it where it starts: [robot] locked_joints = { "
                   + ", ".join(f"{j} = {v:.4g}" for j, v in locks.items()) + " }")
    return "; ".join(out)


def start_error(model: Any, reference: Any, q0: np.ndarray, v0: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """The start's error against the reference at t = 0: (zeta(0) - zeta_d(0), its rate).

    Returns:
        (e0, e0') (p - k,) [m, rad; per s].
    """
    r = reference(0.0)
    zi = model.zeta_indices
    # zeta' = eta'[zi] with eta' the independent velocities (the partition's true coordinates)
    return (np.asarray(q0)[zi] - np.asarray(r.zeta),
            np.asarray(v0)[zi] - np.asarray(r.zeta_dot))


def gain_limits(robot: Any, model: Any, motors: Any, sizing: dict | None, needs: dict | None,
                reference: Any, q0: np.ndarray, v0: np.ndarray) -> dict:
    """What the automatic gains must stay inside (size_gains' ``drives``), per motor.

    Args:
        robot: The robot.
        model: A constrained model (for the motion coordinates).
        motors: The true motors.
        sizing: The sizing report, or None.
        needs: :func:`task_needs`' result.
        reference: t -> Reference.
        q0: The start configuration [m, rad].
        v0: The start velocity [m/s, rad/s].

    Returns:
        ``rated_current`` [A], ``supply`` [V] (NaN: none), ``current_need`` [A],
        ``voltage_need`` [V] (peaks along the reference), ``start_current`` [A] (the
        reference's currents at t = 0, which rise from zero at the start), ``start_error`` and
        ``joints``.
    """
    lim = drive_limits(robot, motors, sizing)
    if needs is None:  # not computed: the reference's needs left out
        needs = {"current": np.zeros((0, len(robot.actuated_joints))),
                 "voltage": np.zeros((0, len(robot.actuated_joints)))}
    peak = (lambda x: np.abs(x).max(axis=0) if x.size else np.zeros(x.shape[-1]))  # noqa: E731
    start = (np.abs(needs["current"][0]) if needs["current"].shape[0]
             else np.zeros(needs["current"].shape[-1]))
    return {"rated_current": lim["current"], "supply": lim["voltage"],
            "current_need": peak(needs["current"]), "voltage_need": peak(needs["voltage"]),
            "start_current": start,
            "start_error": start_error(model, reference, q0, v0),
            "joints": list(robot.actuated_joints)}


def check_feasibility(setup: Any, mode: str = "refuse", needs: dict | None = None,
                      until: float | None = None) -> FeasibilityReport | None:
    """The feasibility check of a built run (module docstring); None when ``mode`` is "off".

    Args:
        setup: The runner's :class:`~mobman_pin.scenarios.runner.Setup`.
        mode: "refuse", "warn" or "off" (``[simulation] feasibility``).
        needs: :func:`task_needs`' result when computed already (build() does, for the gains).
        until: check only t <= until [s] (a run shorter than its scenario), or None: all.

    Returns:
        The :class:`FeasibilityReport`.

    Raises:
        FeasibilityError: with ``mode = "refuse"``, a need along the reference past its drive's
            limit, or a joint past its URDF position limit along the reference or at the start
            pose; the message names the joint, the instant, the need (the value) and the limit,
            and the ways out.
    """
    import warnings

    from mobman_pin.exceptions import FeasibilityError, MotorSaturationWarning

    if mode == "off":
        return None
    sc = setup.scenario
    model = setup.nominal.model
    motors = setup.plant.motors
    joints = list(setup.robot.actuated_joints)
    sizing = (setup.auto or {}).get("motors")
    limits = drive_limits(setup.robot, motors, sizing)
    dist = setup.plant.disturbance
    if needs is None:
        needs = task_needs(model, motors, setup.reference, setup.q0, sc.simulation.duration,
                           dist)
    if until is not None and needs["t"].size:
        keep = needs["t"] <= until + 1e-9
        keep[0] = True
        needs = {k: v[keep] for k, v in needs.items()}
    design = (setup.auto or {}).get("design") or {}
    omega = float(design.get("bandwidth_rad_s") or 1.0 / (16.0 * sc.simulation.dt_control))
    e0, ed0 = start_error(model, setup.reference, setup.q0, setup.v0)
    ctl = sc.controller
    fb = start_feedback(dict(ctl.gains), ctl.name, omega, setup.reference, e0, ed0)
    tau_f, alpha0 = _start_filter(ctl)
    start = start_needs(model, motors, setup.reference, setup.q0, setup.v0, fb, dist, tau_f,
                        alpha0)
    start["e0"], start["ed0"] = e0, ed0
    table, over = _table(joints, needs, limits, needs["t"])
    stable, sover = _table(joints, start, limits, None)
    lo, hi = position_limits(setup.robot)
    idx = setup.robot.joint_indices(joints)
    ptable, pover = _position_table(joints, needs.get("position", np.zeros((0, len(joints)))),
                                    needs["t"], lo, hi)
    _, pstart = _position_table(joints, np.asarray(setup.q0)[idx][None, :], needs["t"], lo,
                                hi, start=True)
    started = {o["joint"]: o for o in pstart}  # the reference's t = 0 repeats the start pose
    pover = [o for o in pover if o["joint"] not in started
             or o["side"] != started[o["joint"]]["side"]
             or abs(o["needed"] - o["available"]) > abs(started[o["joint"]]["needed"]
                                                        - o["available"]) + 1e-9]
    over = over + pstart + pover  # a start pose or a reference past a limit: refused
    for j in joints:
        table[j]["start"] = stable[j]
        table[j]["position"] = ptable[j]
    rep = FeasibilityReport(
        mode=mode, samples=int(needs["t"].size), reached_s=float(needs["t"][-1]) if needs[
            "t"].size else 0.0, bandwidth_rad_s=omega,
        start_error={"zeta": start["e0"].tolist(), "zeta_dot": start["ed0"].tolist()},
        joints=table, over=over, start_over=sover, fits=not over)
    src = str(sc.path) if sc.path else None
    if over:
        over.sort(key=lambda o: -o.get("ratio", o["needed"] / o["available"]))
        wheels = set(getattr(setup.robot, "wheel_joints", ()) or ())
        lockable = {j: float(setup.q0[i]) for j, i in zip(joints, idx, strict=True)
                    if j not in wheels and j in set(setup.robot.arm_joints)}
        kinds = {o["what"] == "position" for o in over}
        what = {frozenset({False}): "the drives", frozenset({True}): "the joints' position "
                "limits"}.get(frozenset(kinds), "the drives and the joints' position limits")
        text = (f"the task does not fit {what}: {'; '.join(_line(o) for o in over[:4])}"
                + (f" (and {len(over) - 4} more)" if len(over) > 4 else "")
                + f". Ways out: {ways_out(over, bool(sizing), lockable)}; or set [simulation] "
                  f"feasibility = \"warn\" to run it anyway (summary.json: feasibility)")
        if mode == "refuse":
            raise FeasibilityError("simulation.feasibility", text, src, report=rep)
        warnings.warn(text, MotorSaturationWarning, stacklevel=3)
    if sover:
        warnings.warn(
            f"the start transient will saturate drives for a few milliseconds: "
            f"{'; '.join(_line(o) for o in sover[:3])} (closing the start error, "
            f"{_worst(model.motion, start['e0'])} and {_worst(model.motion, start['ed0'])} per "
            f"s, answered by the motion law's gains, the currents rising in "
            f"{tau_f * 1e3:.3g} ms). Start "
            f"the trajectory where the robot starts (its offset, a ramp; [initial] position and "
            f"velocity), or accept it (summary.json: feasibility.start_over)",
            MotorSaturationWarning, stacklevel=3)
    return rep
