"""Kinematic chains of a robot's motors, and loading a scenario's robot with its locks and wheels.

A whole-body robot (a humanoid, a mobile robot with two arms and a head) loaded whole turns every
moving joint into a motor. :func:`motor_chains` groups the arm motors by kinematic chain (joints
that carry the same set of leaf bodies: a trunk, then each arm, head or hand), so that a user
can see which chains to lock; :func:`load_scenario_robot` warns, listing them, when a scenario
without ``[robot] locked_joints`` gives a robot with more than one chain.

:func:`load_scenario_robot` is the one loader of a scenario's robot (every command that runs,
describes or checks a scenario); a run folder's robot is rebuilt from its record
(:func:`mobman_pin.results.rundir.load_run_robot`); both through
:class:`~mobman_pin.robot.load.RobotRecipe`.
"""

from __future__ import annotations

import dataclasses
import re
import warnings
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mobman_pin.exceptions import (
    JointNotFoundError,
    MobmanWarning,
    ScenarioError,
    WholeBodyWarning,
)

if TYPE_CHECKING:
    from mobman_pin.robot.robot import Robot

__all__ = ["WholeBodyWarning", "chains_message", "check_collision_links", "contact_path",
           "links_below_ground",
           "load_scenario_robot", "lock_prefixes", "motor_chains", "parse_locks",
           "suggested_locks"]


def motor_chains(robot: Robot) -> list[tuple[str, list[str]]]:
    """The arm motors grouped by kinematic chain.

    Joints are grouped by the set of leaf joints of the kinematic tree below them, in q's
    order: a trunk joint (carrying every arm) forms one group, each arm, head or hand another.

    Returns:
        [(label, joint names)], label "<first joint> .. <last joint>" of the group.
    """
    model = robot.model
    arm = set(robot.arm_joints)
    njo = model.njoints
    children: dict[int, list[int]] = {i: [] for i in range(njo)}
    for j in range(1, njo):
        children[int(model.parents[j])].append(j)

    def leaves(j: int) -> frozenset[int]:
        if not children[j]:
            return frozenset([j])
        return frozenset().union(*(leaves(c) for c in children[j]))

    groups: dict[frozenset[int], list[str]] = {}
    for j in range(1, njo):
        name = model.names[j]
        if name in arm:
            groups.setdefault(leaves(j), []).append(name)
    return [(f"{g[0]} .. {g[-1]}" if len(g) > 1 else g[0], g) for g in groups.values()]


def contact_path(robot: Robot, frame: str) -> list[str]:
    """The arm motors between the root and ``frame`` (the joints that move it), in q's order."""
    model = robot.model
    j = int(model.frames[robot.frame_id(frame)].parentJoint)
    path: list[str] = []
    while j > 0:
        if model.names[j] in robot.arm_joints:
            path.append(model.names[j])
        j = int(model.parents[j])
    return path[::-1]


def lock_prefixes(lock: Iterable[str], keep: Iterable[str]) -> tuple[list[str], list[str]]:
    """The shortest name prefixes that cover the joints ``lock`` and none of ``keep``.

    Candidates end at an underscore (``arm_left_`` of ``arm_left_1_joint``); a joint that no
    such prefix separates from the kept ones is listed by name.

    Returns:
        (prefixes, joint names left to lock by name).
    """
    keep = list(keep)
    lock = list(lock)
    prefixes: list[str] = []
    by_name: list[str] = []
    for n in lock:
        if any(n.startswith(p) for p in prefixes):
            continue
        cands = [n[:i + 1] for i, ch in enumerate(n) if ch == "_"]
        ok = [c for c in cands if not any(k.startswith(c) for k in keep)]
        if ok:
            prefixes.append(ok[0])
        else:
            by_name.append(n)
    prefixes = [p for p in prefixes if not any(p != q and p.startswith(q) for q in prefixes)]
    return prefixes, by_name


_GRIPPER = re.compile(r"gripper|finger|thumb", re.IGNORECASE)


def suggested_locks(robot: Robot, frame: str) -> tuple[list[str], list[str]]:
    """The locks that keep only what moves ``frame``: (prefixes, joint names).

    Every arm motor not between the root and the frame is locked: the other chains (another arm,
    a head, legs) and the contact arm's own gripper (the joints below the frame, and a joint
    named gripper, finger or thumb on the way to it).
    """
    keep = set(contact_path(robot, frame)) | set(robot.wheel_joints)
    # a gripper's own joint on the way to the frame (Z1's jointGripper moves gripperMover):
    # locked too, or the start-pose search opens and closes the gripper
    keep -= {n for n in keep if n in robot.arm_joints and _GRIPPER.search(n)}
    lock = [n for n in robot.arm_joints if n not in keep]
    return lock_prefixes(lock, [*keep, "base_x", "base_y", "base_theta"])


def chains_message(robot: Robot, frame: str | None = None) -> str:
    """The motors by kinematic chain, and the short lock line that keeps the contact's chain."""
    ch = motor_chains(robot)
    keep = set(contact_path(robot, frame)) if frame else set()
    lines = [f"{robot.name}: {len(robot.actuated_joints)} motors on {len(ch)} kinematic chains "
             f"besides the wheels {', '.join(robot.wheel_joints)}:"]
    ch = sorted(ch, key=lambda c: not (keep & set(c[1])))  # the contact's chains first
    for label, joints in ch[:12]:
        moves = bool(keep & set(joints))
        mark = " (moves the contact frame)" if moves else ""
        shown = f"{len(joints)} joint{'s' if len(joints) > 1 else ''}"
        lines.append(f"  chain {label}{mark}: {shown}")
    if len(ch) > 12:
        lines.append(f"  ... and {len(ch) - 12} more chains")
    if frame:
        prefixes, names = suggested_locks(robot, frame)
        if prefixes or names:
            parts = []
            if prefixes:
                parts.append("locked_prefixes = [" + ", ".join(f'"{p}"' for p in prefixes) + "]")
            if names:
                parts.append("locked_joints = { " + ", ".join(f"{n} = 0.0" for n in names)
                             + " }")
            n_lock = sum(1 for n in robot.arm_joints
                         if n in names or n.startswith(tuple(prefixes)))
            lines.append(f"lock the {n_lock} joints that do not move {frame!r} (its gripper "
                         f"too): add to [robot] " + "; ".join(parts))
    return "\n".join(lines)


def links_below_ground(robot: Robot, margin: float = 0.05,
                       moving: Iterable[str] = ()) -> list[tuple[str, float]]:
    """The links whose origin lies more than ``margin`` [m] below the ground at the home pose.

    The ground is the lowest wheel axle less the wheel radius. Links that a joint of ``moving``
    carries are left out (the contact frame's chain: the start pose places them; TALOS's left
    arm alone hangs its gripper below the ground at its home pose). Returns (link, height
    above the ground [m]) pairs, lowest first.
    """
    import pinocchio as pin

    model, data = robot.model, robot.model.createData()
    pin.framesForwardKinematics(model, data, robot.q_home)
    wz = [float(data.oMi[model.getJointId(w)].translation[2]) for w in robot.wheel_joints]
    if not wz:
        return []
    ground = min(wz) - float(robot.wheel_radius or 0.0)
    carried = {model.getJointId(j) for j in moving if model.existJointName(j)}

    def placed(f: Any) -> bool:
        return bool(carried & {int(k) for k in model.supports[int(f.parentJoint)]})

    low = [(str(f.name), float(data.oMf[i].translation[2]) - ground)
           for i, f in enumerate(model.frames)
           if f.type == pin.FrameType.BODY and not placed(f)]
    return sorted(((n, z) for n, z in low if z < -margin), key=lambda nz: nz[1])


def load_scenario_robot(sc: Any, *, warn: bool = True, strict: bool = False,
                        locked: Mapping[str, float] | None = None,
                        wheel_joints: Sequence[str] | None = None) -> Robot:
    """The scenario's robot: the one loader of every command (simulate, describe, a campaign).

    Its recipe (:meth:`~mobman_pin.robot.load.RobotRecipe.from_robot_spec`) is [robot] spec
    (a URDF path resolved against the scenario's folder), locked_joints, locked_prefixes,
    wheel_joints, wheel_radius and srdf; the robot's :attr:`~mobman_pin.robot.Robot.recipe` is
    what a run folder records. The link names of [initial] allow_collisions are checked
    against the robot.

    Warns (:class:`WholeBodyWarning`, with :func:`chains_message`) when the scenario locks no
    joint and the robot's arm motors lie on more than one kinematic chain.

    Args:
        sc: The scenario (:class:`~mobman_pin.scenarios.Scenario`).
        warn: Warn about a whole-body robot loaded without locks.
        strict: Make the URDF's warnings errors.
        locked: More joints to lock [rad or m] on top of the scenario's (the CLI's --lock).
        wheel_joints: (left, right) wheel joints overriding the scenario's (--wheels).

    Raises:
        ScenarioError: naming the key: a robot spec that is no name and no file
            (``robot.spec``), a locked or wheel joint or a locked prefix that the URDF does not
            have (``robot.locked_joints``, ``robot.wheel_joints``, ``robot.locked_prefixes``,
            with the near names), a link of ``initial.allow_collisions`` the robot does not
            have.
    """
    from mobman_pin.exceptions import (
        NameNotFoundError,
        PrefixNotFoundError,
        UnknownRobotError,
        URDFError,
    )
    from mobman_pin.robot.load import RobotRecipe

    rs = sc.robot
    src = str(sc.path) if sc.path else None
    try:
        recipe = RobotRecipe.from_robot_spec(rs, Path(sc.path).parent if sc.path else None)
        if locked or wheel_joints:
            recipe = dataclasses.replace(
                recipe, locked={**recipe.locked, **dict(locked or {})},
                wheel_joints=tuple(wheel_joints) if wheel_joints else recipe.wheel_joints)
        robot = recipe.load(strict=strict)
    except (UnknownRobotError, URDFError) as e:
        if isinstance(e, URDFError) and Path(e.source).is_file():
            raise  # the file is there; what is wrong is inside it (the error names the file)
        raise ScenarioError("robot.spec", str(e), src) from None
    except PrefixNotFoundError as e:
        raise ScenarioError("robot.locked_prefixes", str(e), src) from None
    except JointNotFoundError as e:
        name = getattr(e, "name", None) or str(e)
        key = ("robot.wheel_joints" if name in (*rs.wheel_joints, *(wheel_joints or ()))
               else "robot.locked_joints")
        raise ScenarioError(key, str(e), src) from None
    pairs = getattr(getattr(sc, "initial", None), "allow_collisions", ())
    try:
        check_collision_links(robot, pairs)
    except NameNotFoundError as e:
        raise ScenarioError("initial.allow_collisions", str(e), src) from None
    frame = getattr(getattr(sc, "contact", None), "frame", None)
    path = contact_path(robot, frame) if frame in robot.frame_names else []
    low = links_below_ground(robot, moving=path)
    if warn and low:
        warnings.warn(MobmanWarning(
            f"{robot.name}: at its home pose {len(low)} links reach below the ground under the "
            f"wheels ({', '.join(f'{n} at {z:.2f} m' for n, z in low[:4])}"
            f"{', ...' if len(low) > 4 else ''}; heights from the ground): legs mounted on the "
            f"base go through the floor, which holds nothing (the model has no ground contact "
            f"but the wheels'); locked, only their mass acts"), stacklevel=2)
    if warn and not recipe.locked and not recipe.locked_prefixes \
            and len(motor_chains(robot)) > 1:
        frame = sc.contact.frame if sc.contact.frame in robot.frame_names else None
        warnings.warn(chains_message(robot, frame), WholeBodyWarning, stacklevel=2)
    return robot


def check_collision_links(robot: Robot, pairs: Iterable[Iterable[str]]) -> None:
    """Every link named in ``pairs`` (as ``[initial] allow_collisions`` gives) is a robot link.

    Args:
        robot: The robot.
        pairs: Pairs of link names.

    Raises:
        NameNotFoundError: For the first name that is no link of the robot (its body frames,
            as the start-pose check names the colliding pairs), with the near names.
    """
    import pinocchio as pin

    from mobman_pin.exceptions import NameNotFoundError

    links = [f.name for f in robot.model.frames if f.type == pin.FrameType.BODY]
    known = set(links)
    for pair in pairs:
        for name in pair:
            if name not in known:
                raise NameNotFoundError("link", name, links)


def parse_locks(items: Iterable[str]) -> dict[str, float]:
    """``NAME=VALUE`` strings (the CLI's --lock) as {name: value [rad or m]}.

    Raises:
        ValueError: an item without ``=`` or whose value is not a number.
    """
    out: dict[str, float] = {}
    for it in items:
        name, eq, val = str(it).partition("=")
        if not eq or not name.strip():
            raise ValueError(f"--lock expects NAME=VALUE (e.g. head_1_joint=0), got {it!r}")
        try:
            out[name.strip()] = float(val)
        except ValueError:
            raise ValueError(f"--lock {it!r}: {val!r} is not a number [rad or m]") from None
    return out
