"""``mobman describe``: what a user needs to write a scenario for a robot.

:func:`describe_robot` gathers, as JSON-ready data: the kinematic tree (each joint with its type,
parent and child links, axis and limits), the frames with their Pinocchio type, end-effector
candidates (frames at the tips of the tree), the wheels (radius, track), the motors by kinematic
chain, the per-joint inertia at the home pose (diag M(q_home), and the rotor's reflected inertia
J_m G_r^2 of the motors given), and suggested gains (the sizing of :mod:`mobman_pin.controllers.autogains`
on the joint-space inertia at the home pose, for a 2 kHz loop). :func:`format_description`
prints it.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

__all__ = ["describe_robot", "describe_scenario", "format_description"]

_JOINT_TYPES = {"JointModelRX": "revolute", "JointModelRY": "revolute", "JointModelRZ": "revolute",
                "JointModelRevoluteUnaligned": "revolute", "JointModelPX": "prismatic",
                "JointModelPY": "prismatic", "JointModelPZ": "prismatic",
                "JointModelPrismaticUnaligned": "prismatic"}


def _frame_type(f) -> str:
    return str(f.type).split(".")[-1]


def describe_robot(robot, *, motors=None, dt_control: float = 5e-4) -> dict:
    """The description of ``robot`` (see the module docstring).

    Args:
        robot: the :class:`~mobman_pin.robot.Robot`.
        motors: :class:`~mobman_pin.plant.motors.MotorParameters` of its motors (default the
            paper's motor, no rotor inertia).
        dt_control: control period [s] the suggested gains are sized for.

    Returns:
        A dict of plain data (``--json`` prints it).
    """
    from mobman_pin.plant.motors import MotorParameters
    from mobman_pin.robot.chains import motor_chains

    model = robot.model
    m = len(robot.actuated_joints)
    motors = motors or MotorParameters.paper(m)
    tree = []
    for j in range(1, model.njoints):
        jm = model.joints[j]
        kind = _JOINT_TYPES.get(jm.shortname(), jm.shortname())
        parent = model.names[int(model.parents[j])]
        body = [f.name for f in model.frames if int(f.parentJoint) == j
                and f.type == pin.FrameType.BODY]
        iv = jm.idx_v
        tree.append({"joint": model.names[j], "type": kind, "parent_joint": parent,
                     "child_link": body[0] if body else None, "q_index": int(jm.idx_q),
                     "lower": float(model.lowerPositionLimit[jm.idx_q]),
                     "upper": float(model.upperPositionLimit[jm.idx_q]),
                     "effort": float(model.effortLimit[iv]),
                     "velocity": float(model.velocityLimit[iv])})
    frames = [{"name": f.name, "type": _frame_type(f), "joint": model.names[int(f.parentJoint)]}
              for f in model.frames]
    # end-effector candidates: frames on the leaf joints of the arm chains (the tips)
    children = {int(model.parents[j]) for j in range(1, model.njoints)}
    wheel_ids = {model.getJointId(w) for w in robot.wheel_joints}
    leaves = {j for j in range(1, model.njoints) if j not in children and j not in wheel_ids
              and model.names[j] in robot.arm_joints}
    ee = [f.name for f in model.frames if int(f.parentJoint) in leaves
          and f.type in (pin.FrameType.OP_FRAME, pin.FrameType.BODY)]
    M = robot.mass_matrix(robot.q_home)
    arm = list(robot.actuated_joints)
    idx = robot.joint_indices(arm)
    link_inertia = np.diag(M)[idx]
    arma = motors.armature
    # suggested gains: the fastest mode at a quarter of 0.5/dt, zeta = 1 (autogains' default)
    lim = 0.5 / dt_control
    omega = lim / 8.0
    inertia = link_inertia + arma
    sugg = {"dt_control_s": dt_control, "bandwidth_rad_s": omega, "damping": 1.0,
            "note": "joint-space sizes at the home pose; a scenario's gains = \"auto\" sizes "
                    "them on the reduced model M_L at its start pose",
            "per_joint": {n: {"K_p": float(omega * inertia[i]), "K_i": float(omega**2 *
                              inertia[i]), "W": float(omega * inertia[i] * 0.5 / 4.0)}
                          for i, n in enumerate(arm)}}
    return {
        "name": robot.name, "source": robot.source, "nq": robot.nq,
        "q": list(robot.joint_names),
        "tree": tree, "frames": frames, "end_effector_candidates": ee,
        "default_end_effector": robot.ee_frame,
        "wheels": {"joints": list(robot.wheel_joints), "radius_m": robot.wheel_radius,
                   "half_track_m": robot.half_track, "track_m": 2 * robot.half_track},
        "motors": arm,
        "chains": [{"label": lb, "joints": js} for lb, js in motor_chains(robot)],
        "locked": dict(robot.locked),
        "inertia": {n: {"link_kg_m2": float(link_inertia[i]), "rotor_reflected_kg_m2":
                        float(arma[i]), "total_kg_m2": float(inertia[i])}
                    for i, n in enumerate(arm)},
        "total_mass_kg": float(sum(i.mass for i in model.inertias)),
        "q_home": dict(zip(robot.joint_names, robot.q_home.tolist(), strict=True)),
        "suggested_gains": sugg,
    }


def format_description(d: dict) -> str:
    """The description as text (what ``Robot.describe`` does not already say)."""
    lines = ["  kinematic tree:"]
    depth: dict[str, int] = {"universe": 0}
    for j in d["tree"]:
        k = depth.get(j["parent_joint"], 0) + 1
        depth[j["joint"]] = k
        lim = (f" [{j['lower']:.3g}, {j['upper']:.3g}]" if abs(j["upper"]) < 1e3 else "")
        lines.append(f"    {'  ' * k}{j['joint']} ({j['type']}{lim}) -> {j['child_link']}")
    w = d["wheels"]
    lines.append(f"  wheel track {w['track_m']:.4g} m (radius {w['radius_m']:.4g} m)")
    lines.append("  arm motors by kinematic chain:")
    for ch in d["chains"]:
        lines.append(f"    {ch['label']}: {', '.join(ch['joints'])}")
    lines.append("  end-effector candidates: " + (", ".join(d["end_effector_candidates"])
                                                  or "none"))
    lines.append("  joint inertia at the home pose [kg m^2 or kg] (link diag M + rotor "
                 "J_m G_r^2), suggested K_p, K_i, W:")
    sg = d["suggested_gains"]["per_joint"]
    for n, v in d["inertia"].items():
        g = sg[n]
        lines.append(f"    {n:<28} {v['link_kg_m2']:10.4g} + {v['rotor_reflected_kg_m2']:<9.4g}"
                     f" K_p {g['K_p']:<9.4g} K_i {g['K_i']:<9.4g} W {g['W']:.4g}")
    s = d["suggested_gains"]
    lines.append(f"  (gains for bandwidth {s['bandwidth_rad_s']:.4g} rad/s, damping "
                 f"{s['damping']:g}, dt_control {s['dt_control_s']:g} s; {s['note']})")
    if "scenario" in s:
        from mobman_pin.scenarios.auto import format_auto

        sg = s["scenario"]
        lines.append(f"  gains sized for the scenario (controller {sg.get('controller')}):"
                     if "gains" in sg else f"  no gains sized for the scenario: {sg['error']}")
        if "gains" in sg:
            lines += format_auto({"gains": sg["gains"], "design": sg["design"]}).splitlines()[1:]
    lines.append("  frames: " + ", ".join(f"{f['name']} ({f['type']})" for f in d["frames"]
                                          if f["type"] != "JOINT"))
    return "\n".join(lines)


def describe_scenario(path, *, locked=(), wheels=None) -> tuple:
    """The description of a scenario's robot, with the gains sized for the scenario.

    The robot is described with its true motors (rotor inertia included) and control period;
    under ``suggested_gains.scenario`` are the gains sized for the scenario at its start pose
    (:mod:`mobman_pin.controllers.autogains`, whatever its own gains are).

    Args:
        path: the scenario file.
        locked: extra ``NAME=VALUE`` locks (the CLI's --lock) on top of the scenario's.
        wheels: (left, right) wheel joints overriding the scenario's, or None.

    Returns:
        (robot, description dict).
    """
    from mobman_pin.robot.chains import load_scenario_robot, parse_locks
    from mobman_pin.scenarios import load_scenario
    from mobman_pin.scenarios.auto import resolve_gains
    from mobman_pin.scenarios.runner import build

    sc = load_scenario(path)
    robot = load_scenario_robot(sc, locked=parse_locks(locked), wheel_joints=wheels)
    d = describe_robot(robot, motors=sc.plant_true.motors.for_robot(robot)[0],
                       dt_control=sc.simulation.dt_control)
    if sc.simulation.feasibility == "refuse":  # describe runs nothing: a misfit is a warning
        sc = sc.replace(simulation=sc.simulation.replace(feasibility="warn"))
    s = build(sc, robot=robot)
    auto_sc = s.scenario.replace(controller=s.scenario.controller.replace(gains={}, auto_gains=("*",)))
    try:
        _, rep = resolve_gains(auto_sc, s.nominal, s.q0, s.reference)
        d["suggested_gains"]["scenario"] = {"controller": sc.controller.name, **rep}
    except Exception as e:  # a controller the sizing does not cover: say so
        d["suggested_gains"]["scenario"] = {"error": str(e)}
    return robot, d
