"""Drives sized from the URDF: each joint's DC motor and gear from its effort and velocity limits.

The paper gives one motor (Section 6) for its own robot; a robot of another size needs other
drives (the paper's motor on a 2000 N lift gives kilovolts). The rule (this project's, not the
paper's), for a joint with URDF effort limit tau_max [N m or N] and velocity limit w_max
[rad/s or m/s], and the supply voltage V (48 V unless the scenario says otherwise):

* rated motor speed w_r = 3000 rpm (314.16 rad/s): the gear maps the joint's velocity limit to
  it, ``G_r = w_r / w_max`` (at least 1; [rad/m] for a prismatic joint, a lead screw);
* back-EMF at the rated speed is half the supply: ``K_e = 0.5 V / w_r``, and ``K_N = K_e``
  (SI units: the torque constant in N m/A equals the back-EMF constant in V s/rad);
* rated motor torque ``tau_r = tau_max / G_r``, rated current ``I_r = tau_r / K_N``: the URDF's
  effort limit is the rated torque at the joint;
* the resistance drops 0.4 V at the rated current, ``R_a = 0.4 V / I_r`` (stall current
  ``V / R_a = 2.5 I_r``): at the rated speed and torque together the drive needs 0.9 V;
* electrical time constant 2 ms (the paper's motor: 5 mH / 2.5 Ohm): ``L_a = 0.002 s * R_a``;
* rotor inertia from a scaling law on the rated torque, ``J_m = 1.3e-5 kg m^2 (tau_r / 0.18 N
  m)^(4/3)``; the constants are those of a 150 W class brushed motor (0.18 N m rated), the
  exponent 4/3 that of geometrically similar rotors (torque ~ r^3 l, inertia ~ r^4 l, at a fixed
  aspect ratio).

A limit that is not usable takes :data:`FALLBACK` (a wheel: 20 N m and 10 rad/s; an arm
joint: 50 N m and 2 rad/s), said so in the report (``fallback_limits``, and
``placeholder_limits`` with the value and why) and, for a value the URDF writes, in a
:class:`~mobman_pin.exceptions.PlaceholderLimitWarning`. The rule for a placeholder
(:func:`placeholder_reason`): an effort or velocity that is missing (the loader writes 1000 and
100 then, so these two values count as missing), zero, negative or not finite; an effort of
:data:`MAX_EFFORT` (10^4 N m at a revolute joint, 10^5 N at a prismatic one: PR2's torso lift
writes a real 10^4 N) or more; a velocity of :data:`MAX_VELOCITY` or more (100
rad/s = 955 rpm at a revolute joint, 10 m/s at a prismatic one: no geared joint of an arm or a
humanoid turns that fast; finger_edu's ``velocity="1000"``, iCub's ``velocity="100"``).
Each value is judged by itself: iCub keeps its efforts and takes the fallback velocity.

:func:`drive_report` checks a run against the drives: the supply (saturated samples), the
rated current (the URDF's effort) and the stall current.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mobman_pin.plant.motors import MotorParameters

__all__ = ["FALLBACK", "MAX_EFFORT", "MAX_VELOCITY", "SizedDrives", "SizingRule",
           "drive_report", "placeholder_reason", "size_drives"]

#: limits [effort, velocity] for a joint whose URDF gives none usable
FALLBACK = {"wheel": (20.0, 10.0), "arm": (50.0, 2.0)}
#: an effort limit at or above this is a placeholder: [N m] revolute, [N] prismatic (a lift's
#: lead screw carries 10^4 N: PR2's torso, effort="10000" at 0.013 m/s, is a real limit)
MAX_EFFORT = {"revolute": 1.0e4, "prismatic": 1.0e5}
#: a velocity limit at or above this is a placeholder: [rad/s] revolute, [m/s] prismatic
MAX_VELOCITY = {"revolute": 100.0, "prismatic": 10.0}


@dataclass(frozen=True)
class SizingRule:
    """The constants of the sizing rule (see the module docstring).

    Attributes:
        supply_V: Supply voltage V [V] (the drives' limit, v_max).
        rated_speed: Rated motor speed w_r [rad/s].
        emf_fraction: Back-EMF at the rated speed, as a fraction of V [-].
        drop_fraction: Resistive drop at the rated current, as a fraction of V [-].
        tau_electrical: Electrical time constant L_a / R_a [s].
        J_ref: Rotor inertia of the reference motor [kg m^2].
        tau_ref: Rated torque of the reference motor [N m].
        J_exponent: Exponent of the rotor-inertia scaling law [-].
    """

    supply_V: float = 48.0
    rated_speed: float = 3000.0 * 2.0 * math.pi / 60.0
    emf_fraction: float = 0.5
    drop_fraction: float = 0.4
    tau_electrical: float = 2.0e-3
    J_ref: float = 1.3e-5
    tau_ref: float = 0.18
    J_exponent: float = 4.0 / 3.0


@dataclass
class SizedDrives:
    """Drives sized for a robot.

    Attributes:
        motors: The motor parameters (v_max = the supply).
        joints: The actuated joints, in motor order.
        effort: Effort limit per joint used [N m or N].
        velocity: Velocity limit per joint used [rad/s or m/s].
        rated_current: Rated current I_r per motor [A] (the effort limit's current).
        stall_current: V / R_a per motor [A].
        fallback: Joints whose URDF limits were not usable (the fallback limits used).
        rule: The rule's constants.
        placeholders: Joint name -> why its limits were not usable (:func:`placeholder_reason`).
    """

    motors: MotorParameters
    joints: tuple[str, ...]
    effort: np.ndarray
    velocity: np.ndarray
    rated_current: np.ndarray
    stall_current: np.ndarray
    fallback: tuple[str, ...] = ()
    rule: SizingRule = field(default_factory=SizingRule)
    placeholders: dict[str, str] = field(default_factory=dict)

    def report(self) -> dict:
        """The sizing as JSON-ready data (per joint: the limits used and the drive)."""
        m = self.motors
        return {
            "rule": "sized from the URDF's effort and velocity limits (mobman_pin/plant/sizing.py)",
            "supply_V": self.rule.supply_V,
            "fallback_limits": list(self.fallback),
            "placeholder_limits": dict(self.placeholders),
            "joints": {j: {"effort": float(self.effort[i]), "velocity": float(self.velocity[i]),
                           "G_r": float(m.G_r[i]), "K_N": float(m.K_N[i]),
                           "K_e": float(m.K_e[i]), "R_a": float(m.R_a[i]),
                           "L_a": float(m.L_a[i]),
                           "J_m": float(m.J_m[i]) if m.J_m is not None else 0.0,
                           "rated_current_A": float(self.rated_current[i]),
                           "stall_current_A": float(self.stall_current[i])}
                       for i, j in enumerate(self.joints)},
        }


def placeholder_reason(value: float, what: str, kind: str = "revolute") -> str | None:
    """Why a URDF limit is a placeholder (module docstring), or None for a usable one.

    Args:
        value: The limit as the model has it [N m, N, rad/s or m/s].
        what: "effort" or "velocity".
        kind: "revolute" or "prismatic" (the velocity's bound and unit).

    Returns:
        None when usable; else a short reason, e.g. "velocity 1000 rad/s: 100 or more".
    """
    from mobman_pin.robot.urdf import DEFAULT_EFFORT, DEFAULT_VELOCITY

    unit = {"effort": {"revolute": "N m", "prismatic": "N"},
            "velocity": {"revolute": "rad/s", "prismatic": "m/s"}}[what][kind]
    default = DEFAULT_EFFORT if what == "effort" else DEFAULT_VELOCITY
    top = MAX_EFFORT[kind] if what == "effort" else MAX_VELOCITY[kind]
    if not math.isfinite(value) or value <= 0.0:
        return f"{what} {value:g} {unit}: not a positive number"
    if value == default:
        return f"{what} {value:g} {unit}: missing (or the loader's default for a missing one)"
    if value >= top:
        return f"{what} {value:g} {unit}: {top:g} or more"
    return None


def size_drives(robot, rule: SizingRule | None = None) -> SizedDrives:
    """Sizes one drive per actuated joint of ``robot`` from its URDF limits (module docstring).

    Args:
        robot: The :class:`~mobman_pin.robot.Robot` (its Pinocchio model's effortLimit and
            velocityLimit, in the order of ``actuated_joints``).
        rule: The constants (default :class:`SizingRule`: 48 V).

    Returns:
        The :class:`SizedDrives`.
    """
    rule = rule or SizingRule()
    model = robot.model
    V = float(rule.supply_V)
    eff, vel, fb = [], [], []
    why: dict[str, list[str]] = {}
    for j in robot.actuated_joints:
        jid = model.getJointId(j)
        iv = int(model.joints[jid].idx_v)
        e, w = float(model.effortLimit[iv]), float(model.velocityLimit[iv])
        kind = "wheel" if j in robot.wheel_joints else "arm"
        jk = "prismatic" if "P" in model.joints[jid].shortname().replace("Planar", "") \
            else "revolute"
        bad_e, bad_w = placeholder_reason(e, "effort", jk), placeholder_reason(w, "velocity", jk)
        if bad_e or bad_w:
            fb.append(j)
            why[j] = [r for r in (bad_e, bad_w) if r]
            e = FALLBACK[kind][0] if bad_e else e
            w = FALLBACK[kind][1] if bad_w else w
        eff.append(e)
        vel.append(w)
    written = {j: [r for r in rs if "missing" not in r] for j, rs in why.items()}
    written = {j: rs for j, rs in written.items() if rs}
    if written:
        import warnings

        from mobman_pin.exceptions import PlaceholderLimitWarning

        listed = "; ".join(f"{j} ({', '.join(rs)})" for j, rs in written.items())
        warnings.warn(PlaceholderLimitWarning(
            f"URDF limits read as placeholders, the fallback used instead ({FALLBACK['arm'][0]:g}"
            f" N m and {FALLBACK['arm'][1]:g} rad/s for an arm joint, {FALLBACK['wheel'][0]:g} "
            f"N m and {FALLBACK['wheel'][1]:g} rad/s for a wheel; the rule: "
            f"mobman_pin/plant/sizing.py): {listed}. Give the drive's values in "
            "[plant.true.motors] if these are real"), stacklevel=2)
    effort, velocity = np.array(eff), np.array(vel)
    G = np.maximum(rule.rated_speed / velocity, 1.0)
    K_e = np.full(effort.shape, rule.emf_fraction * V / rule.rated_speed)
    K_N = K_e.copy()
    I_r = effort / G / K_N
    R = rule.drop_fraction * V / I_r
    L = rule.tau_electrical * R
    J_m = rule.J_ref * (effort / G / rule.tau_ref) ** rule.J_exponent
    motors = MotorParameters(L_a=L, R_a=R, K_e=K_e, K_N=K_N, G_r=G,
                             v_max=np.full(effort.shape, V), J_m=J_m)
    return SizedDrives(motors, tuple(robot.actuated_joints), effort, velocity, I_r, V / R,
                       tuple(fb), rule, {j: "; ".join(rs) for j, rs in why.items()})


def drive_report(motors: MotorParameters, joints, effort, current: np.ndarray,
                 voltage: np.ndarray, peaks: dict | None = None) -> dict:
    """A run's drives against their limits: the supply and the rated current.

    The rated current of a drive is the current of its joint's effort limit, effort / (G_r K_N)
    (the torque is G_r K_N I): past it the joint exceeds the URDF's effort.

    Args:
        motors: The plant's motor parameters.
        joints: The motors' joint names, in order.
        effort: Each joint's effort limit [N m or N], in motor order.
        current: Logged armature currents (N, m) [A].
        voltage: Logged applied voltages (N, m) [V] (NaN entries, such as the last sample's
            mean over a step that was not taken, are skipped).
        peaks: Joint name -> {"voltage_V", "current_A"} over every step (the engine's running
            peaks, when it gives them), or None: the peaks are then the logged rows'.

    Returns:
        ``supply_V`` (None without a limit), ``at_supply_fraction`` (of the logged samples
        with a voltage at the supply) and per joint ``peak_voltage_V``, ``peak_current_A``,
        ``rated_current_A``, ``current_over_rated`` (peak / rated) and
        ``at_supply_samples``; ``over`` lists the joints that reached the supply or passed
        their rated current.
    """
    current = np.atleast_2d(np.asarray(current, float))
    voltage = np.atleast_2d(np.asarray(voltage, float))
    vmax = motors.v_max
    out: dict = {"supply_V": None if vmax is None else float(np.max(vmax)), "joints": {},
                 "over": [], "at_supply_fraction": 0.0}
    if current.shape[0] == 0:
        return out
    v = np.where(np.isfinite(voltage), np.abs(voltage), 0.0)
    pv = v.max(axis=0)
    pI = np.abs(current).max(axis=0)
    rated = np.asarray(effort, float) / (motors.G_r * motors.K_N)
    at = (np.zeros(current.shape[1], dtype=int) if vmax is None else
          np.sum(v >= vmax * (1.0 - 1e-9), axis=0))
    if vmax is not None:
        out["at_supply_fraction"] = float(np.mean((v >= vmax * (1.0 - 1e-9)).any(axis=1)))
    for i, j in enumerate(joints):
        p = (peaks or {}).get(j)
        if isinstance(p, dict):  # every step's peak, not only the logged rows'
            pv[i] = max(pv[i], float(p.get("voltage_V", 0.0)))
            pI[i] = max(pI[i], float(p.get("current_A", 0.0)))
        ratio = float(pI[i] / rated[i])
        out["joints"][j] = {"peak_voltage_V": float(pv[i]), "peak_current_A": float(pI[i]),
                            "rated_current_A": float(rated[i]), "current_over_rated": ratio,
                            "at_supply_samples": int(at[i])}
        if at[i] or ratio > 1.0:
            out["over"].append(j)
    return out
