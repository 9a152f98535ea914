"""The start pose from the task: inverse kinematics on the Pinocchio model.

A scenario's ``[initial]`` may give, instead of joint values, where the tool should touch the
surface and how it should point (``contact_point``, ``approach``, ``tool_axis``) and the base
pose (``base = [x, y, theta]``). :func:`solve_start_pose` finds arm joint values q for which

* the contact point of the contact frame is at the desired point (on the plane),
* the frame's ``tool_axis`` points along ``approach`` (default: into the surface, -n),

within the joint limits (with a margin), away from singularities and free of self-collision
where the URDF has collision geometry, by damped least squares (Levenberg-Marquardt) on
Pinocchio's frame Jacobians, with the joint limits enforced by clamping each step, a posture
term that keeps the free directions near the start, and restarts from seeded random
configurations when a start ends at a limit, a singular or a self-colliding pose. Self-collision
uses Pinocchio's collision model of the URDF (``buildGeomFromUrdfString``, COLLISION geometry):
every pair of bodies not on the same or adjacent joints, less the pairs already in contact at
the robot's home pose (overlapping meshes the URDF means as touching). The first start that
meets the task with a condition number below a tenth of the limit is kept, else the best one
(collision-free first, then the smallest residual). The result is then made consistent with
the constraints by :func:`~mobman_pin.model.initial.consistent_initial_state` (the dependent joint
solved by Newton so that h(q0) = 0 to 1e-12 m).

Why not pink (differential IK on Pinocchio)? It solves a QP each step (pink pulls qpsolvers and
a QP solver), which pays off for many tasks and inequality constraints at control rates; this is
a one-off solve of one point and one axis on at most a few tens of joints, where clamped damped
least squares with restarts converges in a few milliseconds, needs nothing beyond Pinocchio and
numpy, and is deterministic (seeded restarts).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from mobman_pin.exceptions import StartPoseError

__all__ = ["StartPoseError", "StartPoseResult", "solve_start_pose"]


def _self_collision(robot, disabled=frozenset()):
    """A function q -> the colliding pairs (link names).

    Pairs in ``disabled`` (frozensets of two link names: the SRDF's disabled pairs and the
    scenario's ``initial.allow_collisions``) are not checked. None when the URDF has no
    collision geometry Pinocchio can load.
    """
    try:
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gm = pin.buildGeomFromUrdfString(robot.model, robot.urdf_string(), pin.COLLISION,
                                             robot.package_dirs)
    except Exception:  # no collision geometry, or meshes that do not load
        return None
    if len(gm.geometryObjects) < 2:
        return None
    model = robot.model
    gm.addAllCollisionPairs()
    objs = gm.geometryObjects

    def adjacent(a: int, b: int) -> bool:
        return a == b or int(model.parents[a]) == b or int(model.parents[b]) == a

    def link(k: int) -> str:
        return str(model.frames[int(objs[k].parentFrame)].name)

    keep = [cp for cp in gm.collisionPairs
            if not adjacent(int(objs[cp.first].parentJoint), int(objs[cp.second].parentJoint))
            and frozenset((link(cp.first), link(cp.second))) not in disabled]
    gm.removeAllCollisionPairs()
    for cp in keep:
        gm.addCollisionPair(cp)
    data = model.createData()

    def colliding(q) -> list[tuple[str, str]]:
        gd = pin.GeometryData(gm)
        pin.computeCollisions(model, data, gm, gd, np.asarray(q, float), False)
        out = []
        for k, cp in enumerate(gm.collisionPairs):
            if gd.collisionResults[k].isCollision():
                pair = (link(cp.first), link(cp.second))
                if pair not in out:
                    out.append(pair)
        return out

    home = {frozenset(p) for p in colliding(robot.q_home)}
    if home:
        keep = [cp for cp in gm.collisionPairs
                if frozenset((link(cp.first), link(cp.second))) not in home]
        gm.removeAllCollisionPairs()
        for cp in keep:
            gm.addCollisionPair(cp)
    return colliding


def _collision_hint(robot, pairs, moving) -> str:
    """What would remove colliding link pairs: the free joints between them, or the key."""
    model = robot.model

    def joints_above(link: str) -> list[str]:
        j = int(model.frames[model.getFrameId(link)].parentJoint)
        out = []
        while j > 0:
            out.append(str(model.names[j]))
            j = int(model.parents[j])
        return out

    between: list[str] = []
    for a, b in pairs:
        try:
            ja, jb = joints_above(a), joints_above(b)
        except Exception:  # a link the model does not know by that name
            continue
        for n in [*ja, *jb]:
            if (n in ja) != (n in jb) and n in moving and n not in between:
                between.append(n)
    keys = ", ".join(f'["{a}", "{b}"]' for a, b in pairs)
    lock = ""
    if between:
        off = [n for n in between if n not in robot.arm_joints] or between
        lock = (f"the joints that move one against the other here are {', '.join(off[:6])} "
                f"(lock one not needed at a value that keeps the pair apart, [robot] "
                f"locked_joints); or, ")
    return (f"{lock}if the pair may touch (the robot's SRDF or its meshes say so), turn it off "
            f"with [initial] allow_collisions = [{keys}]")


@dataclass
class StartPoseResult:
    """A solved start pose.

    Attributes:
        q: configuration (nq,) [m, rad].
        position_error: distance of the contact point from the target [m].
        axis_error: angle between the tool axis and the approach direction [rad].
        condition: condition number of the task Jacobian at q [-].
        limit_margin: smallest distance of an arm joint from its limits [rad or m].
        attempts: number of starts tried.
        collision_checked: whether self-collision was checked (the URDF has collision
            geometry).
        target: the target contact point (3,) [m].
    """

    q: np.ndarray
    position_error: float
    axis_error: float
    condition: float
    limit_margin: float
    attempts: int
    target: np.ndarray = field(default_factory=lambda: np.zeros(3))
    collision_checked: bool = False

    def as_dict(self) -> dict:
        """JSON-ready summary (q as a list)."""
        return {"position_error_m": self.position_error, "axis_error_rad": self.axis_error,
                "condition": self.condition, "limit_margin": self.limit_margin,
                "attempts": self.attempts, "target_m": self.target.tolist(),
                "self_collision_checked": self.collision_checked}


_AXES = {"x": 0, "y": 1, "z": 2}


def _wrap(x: np.ndarray) -> np.ndarray:
    """Angles [rad] wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(x, float), 2.0 * np.pi)


def _axis_vector(spec) -> np.ndarray:
    if isinstance(spec, str):
        s = spec.strip().lower()
        sign = -1.0 if s.startswith("-") else 1.0
        s = s.lstrip("+-")
        if s not in _AXES:
            raise ValueError(f"tool_axis must be x, y, z (optionally signed) or a 3-vector, "
                             f"got {spec!r}")
        v = np.zeros(3)
        v[_AXES[s]] = sign
        return v
    v = np.asarray(spec, float).reshape(3)
    n = np.linalg.norm(v)
    if n < 1e-12:
        raise ValueError("tool_axis must not be zero")
    return v / n


def _tool_axis(robot, fid: int, point: np.ndarray, q: np.ndarray) -> str:
    """The frame axis (signed) most aligned with the tool, at q.

    The tool runs from the origin of the last moving joint before the frame to the contact
    point; "z" when they coincide.
    """
    model, data = robot.model, robot.model.createData()
    pin.framesForwardKinematics(model, data, q)
    M = data.oMf[fid]
    j = int(model.frames[fid].parentJoint)
    p = M.translation + M.rotation @ point
    v = M.rotation.T @ (p - data.oMi[j].translation)  # in the frame
    if np.linalg.norm(v) < 0.01:
        return "z"
    k = int(np.argmax(np.abs(v)))
    return ("-" if v[k] < 0 else "") + "xyz"[k]


def solve_start_pose(robot, frame: str, normal, offset: float, *, point=(0.0, 0.0, 0.0),
                     base=(0.0, 0.0, 0.0), target=None, approach=None, tool_axis="auto",
                     fixed: dict | None = None, joints=None, q_seed=None,
                     margin: float = 0.1, tol: float = 1e-9, axis_tol: float = 1e-8,
                     max_condition: float = 1e3, restarts: int = 30, seed: int = 0,
                     max_iter: int = 300, check_collision: bool = True,
                     disabled_pairs=None) -> StartPoseResult:
    """Arm joint values that put ``frame``'s contact point on the plane n . p = offset.

    Args:
        robot: the :class:`~mobman_pin.robot.Robot`.
        frame: the contact frame's name.
        normal: unit plane normal (3,) in the world [-].
        offset: plane offset [m].
        point: contact point in the frame (3,) [m].
        base: base pose [x m, y m, theta rad] (held fixed).
        target: desired contact point in the world (3,) [m], projected onto the plane; None: the
            point of the plane nearest the contact point at the robot's home pose (the least
            motion), or for a robot without one (a URDF's zero pose) the plane point nearest
            40 % of the arm's reach out from its first joint; when no start reaches that point,
            the point is freed along the plane (only the distance to the plane and the axis
            are solved, a null-space pull keeping it near the chosen one), which a wrist that
            cannot point down at the chosen spot (a humanoid's) needs. The result's ``target``
            is the point reached.
        approach: desired world direction of ``tool_axis`` (3,); None: -normal (the tool
            pointing into the surface) for an arm of 5 free joints or more, no orientation task
            for fewer; False: no orientation task.
        tool_axis: the frame axis that should point along ``approach``: "x", "y", "z" (signed,
            e.g. "-z"), a 3-vector in the frame, or "auto": the signed axis most aligned with
            the tool, from the last moving joint's origin to the contact point ("z" if they
            coincide).
        fixed: joint name -> value [rad, m] held fixed (not moved by the solver).
        joints: the joints the solver moves (default: the arm joints that move ``frame``, not
            in ``fixed``; the other chains keep their home values).
        q_seed: first start (nq,) (default: the robot's home pose with base and fixed values).
        margin: distance [rad, m] kept from each joint limit (shrunk to a quarter of the range
            for a narrow joint).
        tol: position tolerance [m].
        axis_tol: alignment tolerance [rad].
        max_condition: largest accepted condition number of the task Jacobian.
        restarts: random starts tried after the seed.
        seed: their random seed.
        max_iter: iterations per start.
        check_collision: refuse self-colliding poses (where the URDF has collision geometry).
        disabled_pairs: link pairs (2-tuples or frozensets of link names) not checked: the
            robot's SRDF disabled pairs and the scenario's ``initial.allow_collisions``.

    Returns:
        The :class:`StartPoseResult`.

    Raises:
        StartPoseError: no start met the tolerances within the limits away from singularities;
            the message gives the closest residual (position, angle, condition).
    """
    model, data = robot.model, robot.model.createData()
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    fid = robot.frame_id(frame)
    pt = np.asarray(point, float)
    fixed = dict(fixed or {})
    q0 = robot.q_home.copy() if q_seed is None else np.array(q_seed, float)
    for k, v in zip(("base_x", "base_y", "base_theta"), base, strict=True):
        q0[robot.joint_index(k)] = float(v)
    for k, v in fixed.items():
        q0[robot.joint_index(k)] = float(v)
    if joints is None:
        from mobman_pin.robot.chains import contact_path

        joints = contact_path(robot, frame) or list(robot.arm_joints)
    names = [j for j in joints if j not in fixed]
    if not names:
        raise StartPoseError(
            f"no start pose can be searched for: the arm of {robot.name!r} has no movable joint "
            f"(every arm joint is locked or fixed{'; held here: ' + ', '.join(fixed) if fixed else ''}"
            f"); unlock at least the joints that reach the contact ([robot] locked_joints), or "
            f"give the start pose yourself ([initial] pose = \"joints\")")
    idx = robot.joint_indices(names)
    lo = np.asarray(model.lowerPositionLimit, float)[idx]
    hi = np.asarray(model.upperPositionLimit, float)[idx]
    mg = np.minimum(margin, 0.25 * (hi - lo))
    lo_m, hi_m = lo + mg, hi - mg
    # revolute joints that turn all the way (continuous joints, bounded +-1e4 rad): their start
    # values are searched and returned in (-pi, pi], which keeps them within their limits
    turns = np.array([model.joints[model.getJointId(nm)].shortname().startswith("JointModelR")
                      for nm in names], dtype=bool) & (lo_m <= -np.pi) & (hi_m >= np.pi)
    lo_s, hi_s = np.where(turns, -np.pi, lo_m), np.where(turns, np.pi, hi_m)
    q0[idx] = np.clip(q0[idx], lo_m, hi_m)
    q0[idx] = np.where(turns, _wrap(q0[idx]), q0[idx])

    def contact(q):
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        M = data.oMf[fid]
        return M.translation + M.rotation @ pt, M.rotation

    if target is None:
        p_home, _ = contact(q0)
        if not np.any(robot.q_home[idx]) and names:
            # no curated home pose (a URDF's zero pose is often stretched out or folded): aim
            # at 40 % of the arm's reach (the length of its chain of joints at q0) from its first
            # joint, across the normal, towards the tool (or the base's heading)
            pin.forwardKinematics(model, data, q0)
            chain = [model.getJointId(nm) for nm in names]
            pts = [data.oMi[j].translation.copy() for j in chain] + [p_home]
            reach = float(sum(np.linalg.norm(b - a) for a, b in zip(pts, pts[1:], strict=False)))
            root = pts[0]
            u = (p_home - root) - ((p_home - root) @ n) * n
            # the base's forward direction: across the axle, left wheel to the left
            wl, wr = (data.oMi[model.getJointId(w)].translation for w in robot.wheel_joints)
            ahead = np.cross(wl - wr, n)
            if np.linalg.norm(ahead) < 1e-9:
                th = float(q0[robot.joint_index("base_theta")])
                ahead = np.array([np.cos(th), np.sin(th), 0.0])
            ahead -= (ahead @ n) * n
            ahead /= max(float(np.linalg.norm(ahead)), 1e-300)
            nu = float(np.linalg.norm(u))
            if nu < 0.25 * reach or (np.linalg.norm(ahead) > 0.5
                                     and u @ ahead < 0.5 * nu * np.linalg.norm(ahead)):
                # the arm hangs, is folded or points sideways or back: ahead of it, along the
                # base's heading (where the base drives to)
                u = ahead
            u /= np.linalg.norm(u)
            p_home = root + 0.4 * reach * u
        tgt = p_home - (n @ p_home - offset) * n
    else:
        tgt = np.asarray(target, float).reshape(3)
        tgt = tgt - (n @ tgt - offset) * n
    # an arm with fewer than 5 free joints cannot also aim an axis (3 + 2 conditions): without
    # an approach given, only the point is solved (a 5-joint arm whose tool axis lies along its
    # wrist roll has a singular axis task: 6 free joints or more aim the axis)
    use_axis = approach is not False and (approach is not None or len(idx) >= 6)
    d = -n if approach is None or approach is False else np.asarray(approach, float)
    d = d / np.linalg.norm(d)
    if isinstance(tool_axis, str) and tool_axis.strip().lower() == "auto":
        tool_axis = _tool_axis(robot, fid, pt, q0)
    a_loc = _axis_vector(tool_axis)

    P_t = np.eye(3) - np.outer(n, n)  # the plane's tangential directions

    def residual(q, plane=False):
        p, R = contact(q)
        ep = p - tgt
        if plane:  # only the distance to the plane: the point on it is free (a second task)
            ep = np.array([float(n @ ep)])
        a = R @ a_loc
        ea = a - d if use_axis else np.zeros(3)  # zero only for a = d (not a = -d)
        return ep, ea, a, R

    def jac(q, a, R, plane=False):
        pin.computeJointJacobians(model, data, q)
        Jf = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        Jv = Jf[:3, idx] - pin.skew(R @ pt) @ Jf[3:, idx]
        if plane:
            Jv = n[None, :] @ Jv
        Jw = Jf[3:, idx]
        # d/dt a = w x a = -[a]x w
        Ja = -pin.skew(a) @ Jw
        return np.vstack([Jv, Ja]) if use_axis else Jv

    def solve_from(q, plane=False):
        q = q.copy()
        q_post = q[idx].copy()  # the posture term keeps the free directions near the start
        lam = 1e-3
        for _ in range(max_iter):
            ep, ea, a, R = residual(q, plane)
            e = np.concatenate([ep, ea]) if use_axis else ep
            if np.linalg.norm(ep) < tol and np.linalg.norm(ea) < axis_tol:
                break
            J = jac(q, a, R, plane)
            JJt = J @ J.T + lam * np.eye(J.shape[0])
            dq = -J.T @ np.linalg.solve(JJt, e)
            # posture in the task's null space, towards home (away from limits)
            N = np.eye(len(idx)) - J.T @ np.linalg.solve(JJt, J)
            if np.linalg.norm(e) > 1e-3:  # off near the solution: it would stall the polish
                dq += 0.1 * N @ (q_post - q[idx])
                if plane:  # and towards the chosen point along the plane
                    p_now, _ = contact(q)
                    Jt = P_t @ (jac(q, a, R)[:3])
                    dq -= 0.5 * N @ (Jt.T @ (P_t @ (p_now - tgt)))
            step = np.abs(dq).max()
            if step > 0.3:
                dq *= 0.3 / step
            qn = q.copy()
            qn[idx] = np.clip(q[idx] + dq, lo_m, hi_m)
            epn, ean, _, _ = residual(qn, plane)
            en = np.concatenate([epn, ean]) if use_axis else epn
            if np.linalg.norm(en) < np.linalg.norm(e):
                q, lam = qn, max(lam / 3, 1e-6)
            else:
                lam *= 5
                if lam > 1e3:
                    break
        q[idx] = np.where(turns, _wrap(q[idx]), q[idx])
        ep, ea, a, R = residual(q, plane)
        J = jac(q, a, R, plane)
        sv = np.linalg.svd(J, compute_uv=False)
        # the axis rows span 2 directions: the task has rank 3 (+2); ignore the null direction
        rank = (1 if plane else 3) + (2 if use_axis else 0)
        sv = sv[:min(rank, len(sv))]
        cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else np.inf
        marg = float(np.min(np.minimum(q[idx] - lo, hi - q[idx]))) if len(idx) else np.inf
        ang = 2.0 * float(np.arcsin(min(1.0, 0.5 * float(np.linalg.norm(ea)))))
        return q, float(np.linalg.norm(ep)), ang, cond, marg

    disabled = frozenset(frozenset(p) for p in (disabled_pairs or ()))
    collide = _self_collision(robot, disabled) if check_collision else None
    rng = np.random.default_rng(seed)
    best = None
    n_coll = 0
    collided: list[tuple[str, str]] = []
    tries = 0
    # the package's own point first; when it chose the point (no target given) and no start
    # meets it, the point is freed along the plane (pulled towards the chosen one)
    for plane in ((False, True) if target is None else (False,)):
        if best is not None and not best[0][0]:
            break
        starts = [q0] + [None] * restarts
        for s in starts:
            tries += 1
            if s is None:
                s = q0.copy()
                s[idx] = rng.uniform(lo_s, hi_s)
            q, pe, ae, cond, marg = solve_from(s, plane)
            hits = collide(q) if collide is not None else []
            ok = pe < tol and ae < axis_tol and cond < max_condition and not hits
            if hits and pe < tol and ae < axis_tol:
                n_coll += 1
                collided = hits
            key = (not ok, bool(hits), pe + ae, cond)
            if best is None or key < best[0]:  # with the point it reached (on the plane)
                best = (key, q, pe, ae, cond, marg, hits,
                        tgt + P_t @ (contact(q)[0] - tgt) if plane else tgt)
            if ok and cond < max_condition / 10:
                break
    assert best is not None
    _, q, pe, ae, cond, marg, hits, tgt = best
    if not (pe < tol and ae < axis_tol and cond < max_condition) or hits:
        pairs = (hits or collided)[:4]
        shown = ", ".join(f"{a} / {b}" for a, b in pairs)
        coll = (f"; {n_coll} start(s) met the task but collided with itself ({shown}): "
                + _collision_hint(robot, pairs, names) if n_coll else "")
        grip = [nm for nm in names if re.search(r"gripper|finger|thumb", nm, re.IGNORECASE)]
        if grip:  # a gripper joint left free moves the contact frame (Z1's jointGripper)
            coll += (f"; the free joints include the gripper's {', '.join(grip)}: lock it, "
                     f"[robot] locked_joints = {{ "
                     + ", ".join(f"{nm} = 0.0" for nm in grip) + " }")
        pin.framesForwardKinematics(model, data, q)
        wz = [float(data.oMi[model.getJointId(w)].translation[2]) for w in robot.wheel_joints]
        ground = min(wz) - float(getattr(robot, "wheel_radius", 0.0) or 0.0) if wz else 0.0
        heights = ("z from the ground under the wheels" if abs(ground) < 1e-3 else
                   f"z from the root link's origin: the ground under the wheels is at z = "
                   f"{ground:.3g} m, so the surface is {offset - ground:.3g} m above it")
        raise StartPoseError(
            f"no start pose puts {frame!r} at {np.round(tgt, 4).tolist()} m (world frame, "
            f"{heights})"
            + (f" with its {tool_axis} axis along {np.round(d, 3).tolist()}" if use_axis else "")
            + f" within the joint limits (margin {margin:g}) from base {list(base)}: after "
            f"{tries} starts the closest has a position residual {pe:.3g} m, an axis error "
            f"{ae:.3g} rad and a task-Jacobian condition number {cond:.3g} (limit "
            f"{max_condition:g}){coll}. Move the surface or the contact point within the arm's "
            "reach, move the base (initial.base), or relax the approach (initial.approach).")
    return StartPoseResult(q, pe, ae, cond, marg, tries, tgt, collide is not None)
