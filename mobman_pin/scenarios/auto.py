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

from typing import Any

import numpy as np

from mobman_pin.model.constraints import PlaneContact

__all__ = ["choose_partition", "format_auto", "resolve_gains", "resolve_task"]

#: the seed of the start-pose search's random restarts: fixed, so a scenario's start pose does
#: not depend on ``[simulation] seed`` (which seeds the sensors' noise only; a campaign draws one
#: per sample, ``Simulation(seed=)`` sets it)
START_POSE_SEED = 0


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
    from mobman_pin.robot.startpose import solve_start_pose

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
        disabled, srdf = collision_rules(sc, robot)
        res = solve_start_pose(robot, c.frame, c.normal, c.offset, point=c.point, base=base,
                               target=ini.contact_point, approach=ini.approach,
                               tool_axis=ini.tool_axis, fixed=fixed, q_seed=q,
                               seed=START_POSE_SEED, disabled_pairs=disabled)
        q = res.q
        report["start_pose"] = {**res.as_dict(), "q": dict(zip(robot.joint_names,
                                                              q.tolist(), strict=True)),
                                "srdf": srdf, "disabled_pairs": len(disabled)}
        pos = {n: float(q[robot.joint_index(n)]) for n in
               ("base_x", "base_y", "base_theta", *robot.arm_joints)}
        ini = ini.replace(position=pos, pose="joints")
    co = sc.coordinates
    tr = sc.trajectory
    if not co.independent:
        co, why = choose_partition(robot, sc.contact, q, tr.coordinates)
        report["coordinates"] = {"independent": list(co.independent),
                                 "motion": list(co.motion), "dependent": list(co.dependent),
                                 "why": why}
    start = {n: float(q[robot.joint_index(n)]) for n in robot.joint_names}
    held = [n for n in co.motion if n not in tr.coordinates]
    if held or tr.unresolved or list(tr.coordinates) != list(co.motion):
        if not tr.coordinates:
            report["trajectory"] = "hold the start pose"
        elif held:
            report["trajectory"] = (f"{', '.join(tr.coordinates)} as given; "
                                    f"{', '.join(held)} held at the start pose")
        tr = tr.with_start(start, co.motion)
    out = sc.replace(initial=ini, coordinates=co, trajectory=tr)
    return out, report


def collision_rules(sc: Any, robot: Any) -> tuple[set, str | None]:
    """The link pairs the start-pose check leaves out, and the SRDF they came from.

    The SRDF is ``[robot] srdf``, else the one shipped beside the URDF
    (:func:`~mobman_pin.robot.srdf.find_srdf`); ``[initial] allow_collisions`` adds pairs.

    Returns:
        (set of frozensets of two link names, the SRDF path or None).
    """
    from mobman_pin.robot.srdf import disabled_pairs, find_srdf

    path = getattr(sc.robot, "srdf", None) or find_srdf(getattr(robot, "source", None))
    pairs = set(disabled_pairs(path)) if path is not None else set()
    pairs |= {frozenset(p) for p in getattr(sc.initial, "allow_collisions", ())}
    return pairs, (str(path) if path is not None else None)


def choose_partition(robot: Any, contact_spec: Any, q: np.ndarray,
                     moving: tuple[str, ...] = ()) -> tuple[Any, str]:
    """The coordinate partition at q with the coordinates ``moving`` among the motion ones.

    The wheel partition solves from the wheels the base translation (base_x or base_y) not in
    ``moving`` whose wheel block is best conditioned at q; the dependent joint is, of the arm
    joints not in ``moving``, the one whose column of the contact Jacobian J H (the contact's
    rate along the normal per unit joint rate, with the wheels' constraint) is largest: the
    best-conditioned 1x1 contact block.

    Args:
        robot: The :class:`~mobman_pin.robot.Robot`.
        contact_spec: The scenario's [contact] (frame, normal, offset, point).
        q: The start configuration (nq,) [m, rad].
        moving: Coordinates that must be motion coordinates (the trajectory's).

    Returns:
        (the :class:`~mobman_pin.scenarios.specs.CoordinatesSpec`, the reason as one sentence).

    Raises:
        ScenarioError: A named coordinate is no coordinate of the robot, both base
            translations are named, or no arm joint left free moves the contact along the
            normal.
    """
    from mobman_pin.exceptions import ScenarioError, SingularPartitionError
    from mobman_pin.model.projections import ConstrainedModel
    from mobman_pin.scenarios.specs import CoordinatesSpec

    c = contact_spec
    contact = PlaneContact(robot, c.frame, c.normal, c.offset, c.point)
    mv = set(moving)
    names = list(robot.joint_names)
    wheels = set(robot.wheel_joints)
    bad = [n for n in moving if n in wheels]
    if bad:
        raise ScenarioError(f"trajectory.{bad[0]}", f"{bad[0]!r} is a wheel joint: the wheels "
                                                    f"follow from the base motion (give "
                                                    f"base_x, base_y or base_theta instead)")
    cm0 = ConstrainedModel(robot, (), q_ref=q)
    A = np.asarray(cm0.wheels.matrix(cm0.state(q, np.zeros(robot.nv), dynamics=False)))
    conds = {cand: float(np.linalg.cond(A[:, robot.joint_indices([cand, *robot.wheel_joints])]))
             for cand in ("base_x", "base_y") if cand not in mv}
    if not conds:
        raise ScenarioError("trajectory", "base_x and base_y are both given: one base translation "
                                          "is solved from the wheels (they roll without slipping);"
                                          " give the base's motion as base_x (or base_y) and "
                                          "base_theta")
    solved = min(conds, key=lambda k: conds[k])
    independent = [n for n in names if n != solved and n not in wheels]
    cm = ConstrainedModel(robot, (), independent=independent, q_ref=q)
    terms = cm.evaluate(q, np.zeros(robot.nv))
    st = cm.state(q, np.zeros(robot.nv), dynamics=False)
    J1 = np.asarray(contact.jacobian(st)) @ np.asarray(terms.H)  # (1, p)
    arm = [n for n in independent if n in robot.arm_joints]
    if not arm:
        raise ScenarioError("robot.locked_joints",
                            f"the arm has 0 joints, fewer than the 1 contact constraint: no joint "
                            f"is left to hold the contact (every arm joint is locked or fixed); "
                            f"unlock the joints that move {c.frame!r}")
    free = [n for n in arm if n not in mv]
    if not free:
        raise ScenarioError("trajectory", "every arm joint has a signal, so none is left to be "
                                          "solved from the contact: leave one out of "
                                          "[trajectory] (or name coordinates.dependent)")
    col = {n: float(abs(J1[0, independent.index(n)])) for n in free}
    ranked = sorted(free, key=lambda n: -col[n])
    dep = ranked[0]
    if col[dep] < 1e-6:
        raise SingularPartitionError(
            "contact partition", [dep], np.inf,
            f"none of the arm joints the trajectory leaves free ({', '.join(free)}) moves the "
            f"contact point along the surface normal at the start pose; leave another joint out "
            f"of [trajectory] or move the start pose")
    motion = [n for n in independent if n != dep]
    other = (f"; next {ranked[1]} ({col[ranked[1]]:.3g})" if len(ranked) > 1 else "")
    base_why = (f"{solved} is solved from the wheels (wheel-block condition {conds[solved]:.3g}"
                + ("" if len(conds) == 1 else
                   f"; {'base_y' if solved == 'base_x' else 'base_x'} would give "
                   f"{conds['base_y' if solved == 'base_x' else 'base_x']:.3g}") + ")")
    why = (f"{base_why}; {dep} is dependent (solved from the contact): of the arm joints without "
           f"a signal it moves the contact most along the normal, |dh/dq| = {col[dep]:.3g} m per "
           f"unit{other}. To choose yourself, give [coordinates] independent, motion and "
           f"dependent")
    return CoordinatesSpec(independent=tuple(independent), motion=tuple(motion),
                           dependent=(dep,)), why


def resolve_gains(sc: Any, nominal: Any, q0: np.ndarray, reference: Any,
                  drives: Any = None) -> tuple[Any, dict]:
    """The scenario with its "auto" gains sized from the nominal model.

    The gains are sized (:func:`~mobman_pin.controllers.autogains.size_gains`) at q0 and along
    the reference, inside the ``drives`` when given (size_gains' ``drives``); gains the
    scenario gives are kept.

    Returns:
        (scenario, report) with report {"gains": the sized values, "design": the figures};
        (sc, {}) when no gain is "auto".
    """
    from mobman_pin.controllers.autogains import reference_configurations, size_gains

    ctl = sc.controller
    if not ctl.auto_gains:
        return sc, {}
    from mobman_pin.scenarios.controller_loader import check_automatic_gains

    check_automatic_gains(sc)  # the built-in controllers only
    s = sc.simulation
    qs = reference_configurations(nominal.model, q0, reference, s.duration)
    design = size_gains(nominal, qs, reference, controller=ctl.name, dt_control=s.dt_control,
                        duration=s.duration, settings=dict(ctl.auto), given=dict(ctl.gains),
                        drives=drives)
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
    out = sc.replace(controller=ctl.replace(gains=gains))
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
        if co.get("why"):
            lines.append(f"      why: {co['why']}")
    if isinstance(auto.get("trajectory"), str):
        lines.append(f"    trajectory: {auto['trajectory']}")
    mo = auto.get("motors")
    if mo:
        g = [v["G_r"] for v in mo["joints"].values()]
        fb = mo.get("fallback_limits") or []
        lines.append(f"    drives: sized from the URDF's effort and velocity limits at "
                     f"{mo['supply_V']:g} V (gear ratios {min(g):.3g}..{max(g):.3g}; every "
                     f"value under auto.motors)"
                     + (f"; no usable URDF limits, the fallback ones: {', '.join(fb)}"
                        if fb else ""))
        ph = mo.get("placeholder_limits") or {}
        if ph:
            lines.append("      placeholder limits replaced by the fallback: "
                         + "; ".join(f"{j} ({r})" for j, r in ph.items()))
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
