"""What a minimal scenario leaves out, found from the model.

That is the start pose (inverse kinematics, :mod:`mobman_pin.robot.startpose`), the coordinate
partition, a trajectory that holds the start pose, and the gains
(:mod:`mobman_pin.controllers.autogains`).

:func:`resolve_task` fills in the scenario before its models are built, and
:func:`resolve_gains` sizes the gains once the nominal model and the start state exist. Both
return a new :class:`~mobman_pin.scenarios.Scenario` whose values are the chosen ones, so the
run's summary.json (its ``scenario`` entry) records them: pin them by copying them into the
scenario file.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from mobman_pin.model.constraints import PlaneContact

__all__ = ["resolve_gains", "resolve_task"]


def resolve_task(sc: Any, robot: Any) -> tuple[Any, dict]:
    """The scenario with its start pose, coordinates and trajectory filled in.

    * ``[initial] pose = "auto"``: the arm joints by :func:`~mobman_pin.robot.startpose.solve_start_pose`
      (base pose ``initial.base``, joints named in ``initial.position`` held), written as
      ``initial.position`` with ``pose = "joints"``;
    * no [coordinates]: the model's choice at the start pose (the wheel partition of the best
      condition, the dependent joint of the best conditioned contact Jacobian);
    * no [trajectory]: every motion coordinate held at its start value.

    Returns:
        (scenario, report): report has "start_pose" (the IK figures) and "coordinates" when
        they were chosen here.

    Raises:
        StartPoseError: no start pose (the message gives the closest residual).
    """
    from mobman_pin.model.projections import ConstrainedModel
    from mobman_pin.robot.startpose import solve_start_pose
    from mobman_pin.scenarios.signals import SignalSpec, Trajectory

    report: dict = {}
    ini, c = sc.initial, sc.contact
    q = robot.q_home.copy()
    for name, val in ini.position.items():
        q[robot.joint_index(name)] = val
    if ini.auto_pose:
        base = ini.base if ini.base is not None else tuple(
            float(q[robot.joint_index(b)]) for b in ("base_x", "base_y", "base_theta"))
        fixed = {k: v for k, v in ini.position.items()
                 if k not in ("base_x", "base_y", "base_theta")}
        res = solve_start_pose(robot, c.frame, c.normal, c.offset, point=c.point, base=base,
                               target=ini.contact_point, approach=ini.approach,
                               tool_axis=ini.tool_axis, fixed=fixed, q_seed=q,
                               seed=sc.simulation.seed)
        q = res.q
        report["start_pose"] = {**res.as_dict(), "q": dict(zip(robot.joint_names,
                                                              q.tolist(), strict=True))}
        pos = {n: float(q[robot.joint_index(n)]) for n in
               ("base_x", "base_y", "base_theta", *robot.arm_joints)}
        ini = dataclasses.replace(ini, position=pos, pose="joints")
    co = sc.coordinates
    if not co.independent:
        contact = PlaneContact(robot, c.frame, c.normal, c.offset, c.point)
        cm = ConstrainedModel(robot, contact, q_ref=q)
        co = dataclasses.replace(co, independent=tuple(cm.independent), motion=tuple(cm.motion),
                                 dependent=tuple(cm.dependent))
        report["coordinates"] = {"independent": list(co.independent),
                                 "motion": list(co.motion), "dependent": list(co.dependent)}
    tr = sc.trajectory
    if not tr.coordinates:
        tr = Trajectory(coordinates=tuple(co.motion), signals=tuple(
            SignalSpec(kind="constant", offset=float(q[robot.joint_index(n)]))
            for n in co.motion))
        report["trajectory"] = "hold the start pose"
    out = dataclasses.replace(sc, initial=ini, coordinates=co, trajectory=tr)
    return out, report


def resolve_gains(sc: Any, nominal: Any, q0: np.ndarray, reference: Any) -> tuple[Any, dict]:
    """The scenario with its "auto" gains sized from the nominal model.

    The gains are sized (:func:`~mobman_pin.controllers.autogains.size_gains`) at q0 and along
    the reference; gains the scenario gives are kept.

    Returns:
        (scenario, report) with report {"gains": the sized values, "design": the figures};
        (sc, {}) when no gain is "auto".
    """
    from mobman_pin.controllers.autogains import reference_configurations, size_gains

    ctl = sc.controller
    if not ctl.auto_gains:
        return sc, {}
    s = sc.simulation
    qs = reference_configurations(nominal.model, q0, reference, s.duration)
    design = size_gains(nominal, qs, reference, controller=ctl.name, dt_control=s.dt_control,
                        duration=s.duration, settings=dict(ctl.auto), given=dict(ctl.gains))
    every = "*" in ctl.auto_gains
    chosen = {k: v for k, v in design.items()
              if (every or k in ctl.auto_gains) and k not in ctl.gains}
    missing = [k for k in ctl.auto_gains if k != "*" and k not in design]
    if missing:
        from mobman_pin.exceptions import GainError

        raise GainError(missing[0], f"is not sized automatically for {ctl.name!r}; the "
                                    f"automatic gains are {sorted(design)}")
    gains = {**{k: (tuple(v) if isinstance(v, list) else v) for k, v in chosen.items()},
             **dict(ctl.gains)}
    out = dataclasses.replace(sc, controller=dataclasses.replace(ctl, gains=gains))
    return out, {"gains": chosen, "design": design.report}


def _short(v) -> str:
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(f"{x:.4g}" for x in v) + "]"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def format_auto(auto: dict) -> str:
    """What the model chose (a summary's ``auto`` entry) as text.

    The gains are in TOML form so that they can be pinned by pasting them into
    [controller.gains].
    """
    lines = ["  chosen from the model (saved in summary.json under 'auto'):"]
    sp = auto.get("start_pose")
    if sp:
        q = ", ".join(f"{k} = {v:.6g}" for k, v in sp["q"].items())
        lines.append(f"    start pose (IK: residual {sp['position_error_m']:.2g} m, axis "
                     f"{sp['axis_error_rad']:.2g} rad, condition {sp['condition']:.3g}): "
                     f"position = {{ {q} }}")
    co = auto.get("coordinates")
    if co:
        lines.append(f"    coordinates: independent = {co['independent']}, dependent = "
                     f"{co['dependent']}")
    if auto.get("gains"):
        d = auto["design"]
        lines.append(f"    gains (bandwidth {d['bandwidth_rad_s']:.4g} rad/s, damping "
                     f"{d['damping']:g}, fastest mode {d['fastest_mode_1_s']:.4g} 1/s of "
                     f"{d['fastest_mode_limit_1_s']:.4g} allowed):")
        for k, v in auto["gains"].items():
            lines.append(f"      {k} = {_short(v)}")
        for n in d.get("notes", []):
            lines.append(f"    note: {n}")
    return "\n".join(lines)
