"""Robot loading and composition: a URDF arm on a differential-drive base, as one Pinocchio model.

The composed robot always has the same structure:

* a planar root of three one-DoF joints ``base_x`` (prismatic along world x), ``base_y``
  (prismatic along world y) and ``base_theta`` (revolute about world z), so that
  ``q = [x, y, theta, ...]``;
* two wheel joints (real joints of the model, as in real robot URDFs);
* the arm's joints.

The order of the joints after the base is Pinocchio's depth-first order (alphabetical among
siblings), so wheels may come after the arm: :attr:`Robot.joint_names` gives the order of q.

Every joint has one configuration entry, so ``nq == nv``: URDF ``continuous`` joints (which
Pinocchio would parse as unbounded revolute joints with a (cos, sin) pair) are written as
``revolute`` joints with wide limits (+-1e4 rad). Joints a task does not use (a gripper, a head,
casters, mimic joints) are *locked*: they become fixed joints at a stated value, in the URDF
itself, so :meth:`Robot.to_urdf` writes exactly the model that is simulated.
"""

from __future__ import annotations

import copy
import io
import logging
import os
import sys
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import yourdfpy

from .exceptions import (
    FrameNotFoundError,
    JointNotFoundError,
    UnknownRobotError,
    URDFError,
    WheelConfigurationError,
)

logging.getLogger("yourdfpy").setLevel(logging.ERROR)  # it warns about every mesh path

__all__ = [
    "BASE_JOINTS",
    "Robot",
    "example_robot_data_dir",
    "load_robot",
    "robot_names",
    "shipped_urdf_dir",
]

BASE_JOINTS = ("base_x", "base_y", "base_theta")
"""Names of the planar root joints, the first three entries of q."""

_WIDE = 1.0e4  # [rad] or [m]: limits written for unbounded joints


def shipped_urdf_dir() -> Path:
    """Folder of the URDF files shipped with mobman-pin (``urdf/`` of the source tree, or the
    installed package data): see :func:`mobman_pin.resources.urdf_dir`."""
    from .resources import urdf_dir

    return urdf_dir()


def example_robot_data_dir() -> Path:
    """The installed example-robot-data share folder (holds ``robots/``).

    Found through the installed distribution's file list, never a hard-coded path.
    """
    from importlib import metadata

    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError as e:  # pragma: no cover - dependency of the package
        raise URDFError(
            "example-robot-data", "the package is not installed: pip install 'example-robot-data>=6'"
        ) from e
    for f in dist.files or []:
        s = str(f).replace("\\", "/")
        if s.endswith("share/example-robot-data/package.xml") or "/share/example-robot-data/robots/" in s:
            root = Path(str(dist.locate_file(f))).resolve()
            while root.name != "example-robot-data":
                root = root.parent
            return root
    cand = Path(sys.prefix) / "lib"  # fallback: search site-packages
    for p in cand.glob("python*/site-packages/cmeel.prefix/share/example-robot-data"):
        return p
    raise URDFError("example-robot-data", "cannot find its share/example-robot-data folder")


@dataclass(frozen=True)
class _ArmSpec:
    """An example-robot-data arm: its URDF (relative to the share folder) and defaults."""

    urdf: str
    ee_frame: str
    locked: Mapping[str, float]
    q_home: Mapping[str, float]


_ARMS: dict[str, _ArmSpec] = {
    "ur5": _ArmSpec(
        "robots/ur_description/urdf/ur5_robot.urdf",
        "tool0",
        {},
        {"shoulder_lift_joint": -1.2, "elbow_joint": 1.6, "wrist_1_joint": -1.9,
         "wrist_2_joint": -1.5708},
    ),
    "panda": _ArmSpec(
        "robots/panda_description/urdf/panda.urdf",
        "panda_hand_tcp",
        {"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02},
        {"panda_joint2": 0.3, "panda_joint4": -2.0, "panda_joint6": 2.3, "panda_joint7": 0.785},
    ),
}

# TIAGo: the whole mobile manipulator with its own wheels. Head and hand joints are locked.
_TIAGO_URDF = "robots/tiago_description/robots/tiago.urdf"
_TIAGO_LOCKED_PREFIXES = ("head_", "hand_")
_TIAGO_HOME = {"torso_lift_joint": 0.15, "arm_1_joint": 0.2, "arm_2_joint": -0.3,
               "arm_3_joint": -1.2, "arm_4_joint": 1.9, "arm_5_joint": -1.57,
               "arm_6_joint": 0.8, "arm_7_joint": 0.0}

_SHIPPED = {"paper": "paper_robot.urdf", "diff_base": "diff_base.urdf"}
_DEFAULT_EE = {"paper": "tip", "tiago": "arm_tool_link"}


def robot_names() -> list[str]:
    """The names :func:`load_robot` accepts besides a URDF path."""
    return sorted([*_SHIPPED, *_ARMS, "tiago"])


# ----------------------------------------------------------------------------------------------
# URDF manipulation (yourdfpy)
# ----------------------------------------------------------------------------------------------


def _read_urdf(path_or_xml: str | Path, source: str) -> yourdfpy.Robot:
    """Parse a URDF into yourdfpy's data classes, without loading meshes."""
    try:
        if isinstance(path_or_xml, Path) or (
            isinstance(path_or_xml, str) and not path_or_xml.lstrip().startswith("<")
        ):
            p = Path(path_or_xml)
            if not p.is_file():
                raise URDFError(source, f"no such file {str(p)!r}")
            text = p.read_text()
        else:
            text = str(path_or_xml)
        root = ET.fromstring(text.encode())  # strict: yourdfpy silently recovers broken XML
        if root.tag != "robot":
            raise URDFError(source, f"the root element is <{root.tag}>, not <robot>")
        urdf = yourdfpy.URDF.load(
            io.BytesIO(text.encode()), build_scene_graph=False, load_meshes=False,
            load_collision_meshes=False, build_collision_scene_graph=False,
            filename_handler=yourdfpy.filename_handler_null,
        )
    except URDFError:
        raise
    except Exception as e:  # lxml / yourdfpy raise many types
        raise URDFError(source, f"it does not parse ({type(e).__name__}: {e})") from e
    robot = urdf.robot
    if not robot.links:
        raise URDFError(source, "it has no links")
    return robot


def _root_link(robot: yourdfpy.Robot) -> str:
    children = {j.child for j in robot.joints}
    roots = [lk.name for lk in robot.links if lk.name not in children]
    if len(roots) != 1:
        raise URDFError(robot.name, f"expected one root link, found {roots}")
    return roots[0]


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = pin.AngleAxis(angle, axis / np.linalg.norm(axis)).matrix()
    return T


def _lock_joint(j: yourdfpy.Joint, value: float) -> None:
    """Turn a joint into a fixed joint at ``value`` [rad or m], keeping the child's pose."""
    origin = np.eye(4) if j.origin is None else np.asarray(j.origin, float)
    axis = np.array([1.0, 0.0, 0.0]) if j.axis is None else np.asarray(j.axis, float)
    if j.type in ("revolute", "continuous"):
        motion = _axis_rotation(axis, value)
    elif j.type == "prismatic":
        motion = np.eye(4)
        motion[:3, 3] = axis / np.linalg.norm(axis) * value
    elif j.type == "fixed":
        motion = np.eye(4)
    else:
        raise URDFError(j.name, f"cannot lock a joint of type {j.type!r}")
    j.origin = origin @ motion
    j.type = "fixed"
    j.axis = None
    j.limit = None
    j.mimic = None
    j.dynamics = None


def _normalize_joints(robot: yourdfpy.Robot, locked: Mapping[str, float]) -> dict[str, float]:
    """Lock requested and mimic joints; continuous -> revolute; check joint types."""
    names = [j.name for j in robot.joints]
    for name in locked:
        if name not in names:
            raise JointNotFoundError(name, names)
    applied: dict[str, float] = {}
    for j in robot.joints:
        if j.name in locked:
            _lock_joint(j, float(locked[j.name]))
            applied[j.name] = float(locked[j.name])
        elif j.mimic is not None:
            _lock_joint(j, 0.0)
            applied[j.name] = 0.0
        elif j.type == "continuous":
            j.type = "revolute"
            lim = j.limit or yourdfpy.Limit(effort=1000.0, velocity=100.0)
            lim.lower, lim.upper = -_WIDE, _WIDE
            if lim.effort is None:
                lim.effort = 1000.0
            if lim.velocity is None:
                lim.velocity = 100.0
            j.limit = lim
        elif j.type in ("floating", "planar"):
            raise URDFError(robot.name, f"joint {j.name!r} of type {j.type!r} is not supported: "
                            "the base's planar motion is added as joints base_x, base_y, base_theta")
        elif j.type in ("revolute", "prismatic") and (
            j.limit is None or j.limit.lower is None or j.limit.upper is None
        ):
            lim = j.limit or yourdfpy.Limit(effort=1000.0, velocity=100.0)
            lim.lower, lim.upper = -_WIDE, _WIDE
            j.limit = lim
    return applied


def _planar_root(robot: yourdfpy.Robot) -> None:
    """Prepend world -> base_x -> base_y -> base_theta to the robot's root link."""
    root = _root_link(robot)
    existing = {j.name for j in robot.joints} | {lk.name for lk in robot.links}
    for n in (*BASE_JOINTS, "world", "base_x_link", "base_y_link"):
        if n in existing:
            raise URDFError(robot.name, f"the name {n!r} is reserved for the planar base root")
    big = yourdfpy.Limit(effort=1.0e4, velocity=100.0, lower=-_WIDE, upper=_WIDE)
    robot.links[:0] = [yourdfpy.Link(name="world"), yourdfpy.Link(name="base_x_link"),
                       yourdfpy.Link(name="base_y_link")]
    robot.joints[:0] = [
        yourdfpy.Joint("base_x", "prismatic", "world", "base_x_link", np.eye(4),
                       np.array([1.0, 0, 0]), limit=copy.copy(big)),
        yourdfpy.Joint("base_y", "prismatic", "base_x_link", "base_y_link", np.eye(4),
                       np.array([0, 1.0, 0]), limit=copy.copy(big)),
        yourdfpy.Joint("base_theta", "revolute", "base_y_link", root, np.eye(4),
                       np.array([0, 0, 1.0]), limit=copy.copy(big)),
    ]


def _has_planar_root(robot: yourdfpy.Robot) -> bool:
    jmap = {j.name: j for j in robot.joints}
    return all(n in jmap for n in BASE_JOINTS)


def _mount(base: yourdfpy.Robot, arm: yourdfpy.Robot, mount_link: str, prefix: str) -> None:
    """Attach ``arm``'s root (skipping an empty 'world' link) to ``base``'s ``mount_link``."""
    base_links = {lk.name for lk in base.links}
    if mount_link not in base_links:
        raise URDFError(base.name, f"the base has no mount link {mount_link!r}")
    arm = copy.deepcopy(arm)
    root = _root_link(arm)
    root_link = next(lk for lk in arm.links if lk.name == root)
    if root_link.inertial is None and not root_link.visuals:
        outs = [j for j in arm.joints if j.parent == root]
        if len(outs) == 1 and outs[0].type == "fixed":
            # e.g. UR5's world -> base_link: the mount joint replaces it, keeping its origin
            arm.links = [lk for lk in arm.links if lk.name != root]
            mount_origin = outs[0].origin if outs[0].origin is not None else np.eye(4)
            arm.joints = [j for j in arm.joints if j is not outs[0]]
            root = outs[0].child
        else:
            mount_origin = np.eye(4)
    else:
        mount_origin = np.eye(4)
    taken = base_links | {j.name for j in base.joints}
    clash = ({lk.name for lk in arm.links} | {j.name for j in arm.joints}) & taken
    if clash:
        ren = {n: prefix + n for n in clash}
        for lk in arm.links:
            lk.name = ren.get(lk.name, lk.name)
        for j in arm.joints:
            j.name = ren.get(j.name, j.name)
            j.parent = ren.get(j.parent, j.parent)
            j.child = ren.get(j.child, j.child)
        root = ren.get(root, root)
    base.links.extend(arm.links)
    base.joints.append(yourdfpy.Joint("arm_mount_fixed", "fixed", mount_link, root,
                                      np.asarray(mount_origin, float)))
    base.joints.extend(arm.joints)
    known = {m.name for m in base.materials}
    base.materials.extend(m for m in arm.materials if m.name not in known)


def _to_xml(robot: yourdfpy.Robot) -> str:
    """The robot as URDF XML text (yourdfpy's writer)."""
    urdf = yourdfpy.URDF(robot=robot, build_scene_graph=False, load_meshes=False)
    xml = urdf.write_xml_string()
    return xml.decode() if isinstance(xml, bytes) else xml


# ----------------------------------------------------------------------------------------------
# The robot
# ----------------------------------------------------------------------------------------------


def _wheel_radius_from(robot: yourdfpy.Robot, link: str) -> float | None:
    lk = next((x for x in robot.links if x.name == link), None)
    if lk is None:
        return None
    for geoms in (lk.collisions, lk.visuals):
        for g in geoms:
            if g.geometry is not None and g.geometry.cylinder is not None:
                return float(g.geometry.cylinder.radius)
            if g.geometry is not None and g.geometry.sphere is not None:
                return float(g.geometry.sphere.radius)
    return None


class Robot:
    """A mobile manipulator as one Pinocchio model with a planar root, two wheels and an arm.

    Build it with :func:`load_robot`. The configuration is ``q = [x, y, theta, ...]`` in the
    order of :attr:`joint_names` (wheel and arm joints in Pinocchio's depth-first order);
    ``nq == nv`` and ``q`` entries are in [m] for prismatic
    and [rad] for revolute joints, velocities in [m/s] and [rad/s].

    Attributes:
        name: a short name ("paper", "ur5", "tiago", or the URDF file's stem).
        model: the ``pinocchio.Model``.
        data: a ``pinocchio.Data`` for the model (used by the dynamics methods).
        joint_names: names of the joints in the order of q.
        wheel_joints: (left, right) wheel joint names.
        wheel_radius: wheel radius [m] (from the URDF's wheel geometry, or given).
        actuated_joints: the motorized joints (wheels then arm joints), the columns of B.
        locked: joints locked at a value [rad or m].
        ee_frame: the default end-effector frame name for contact tasks.
        package_dirs: folders that resolve ``package://`` mesh paths of the URDF.
        q_home: a configuration [m, rad] where the arm is away from singularities.
    """

    def __init__(self, name: str, urdf_xml: str, *, wheel_joints: Sequence[str] | None = None,
                 wheel_radius: float | None = None, locked: Mapping[str, float] | None = None,
                 ee_frame: str | None = None, package_dirs: Sequence[str] = (),
                 q_home: Mapping[str, float] | None = None, source: str | None = None):
        self.name = name
        self.source = source or name
        self._xml = urdf_xml
        self._yrobot = _read_urdf(urdf_xml, self.source)
        try:
            self.model: pin.Model = pin.buildModelFromXML(urdf_xml)
        except Exception as e:  # pragma: no cover - pinocchio rejects what yourdfpy accepted
            raise URDFError(self.source, f"Pinocchio cannot build it: {e}") from e
        self.data = self.model.createData()
        if self.model.nq != self.model.nv:
            raise URDFError(self.source, f"nq ({self.model.nq}) != nv ({self.model.nv})")
        self.joint_names: tuple[str, ...] = tuple(self.model.names[1:])
        for b in BASE_JOINTS:
            if b not in self.joint_names:
                raise URDFError(self.source, f"the planar root joint {b!r} is missing")
        if self.joint_names[:3] != BASE_JOINTS:
            raise URDFError(self.source, f"q must start with {BASE_JOINTS}, got {self.joint_names[:3]}")
        self.locked = dict(locked or {})
        self.package_dirs = [str(p) for p in package_dirs]
        self.wheel_joints = self._find_wheels(wheel_joints)
        if wheel_radius is None:
            radii = []
            for w in self.wheel_joints:
                child = next(j.child for j in self._yrobot.joints if j.name == w)
                radii.append(_wheel_radius_from(self._yrobot, child))
            if any(r is None for r in radii):
                raise WheelConfigurationError(
                    f"cannot read the wheel radius of {self.wheel_joints} from the URDF (no "
                    "cylinder or sphere geometry on the wheel links); pass wheel_radius=...")
            if abs(radii[0] - radii[1]) > 1e-9:
                raise WheelConfigurationError(f"the two wheels have different radii {radii}")
            wheel_radius = float(radii[0])
        if not wheel_radius > 0:
            raise WheelConfigurationError(f"wheel radius must be > 0 m, got {wheel_radius}")
        self.wheel_radius = float(wheel_radius)
        self.actuated_joints: tuple[str, ...] = tuple(
            n for n in self.joint_names if n not in BASE_JOINTS
        )
        wl = list(self.wheel_joints)
        self.actuated_joints = tuple(wl + [n for n in self.actuated_joints if n not in wl])
        self.arm_joints: tuple[str, ...] = tuple(n for n in self.actuated_joints if n not in wl)
        self.ee_frame = ee_frame
        if ee_frame is not None:
            self.frame_id(ee_frame)
        self.q_home = np.zeros(self.nq)
        for k, v in (q_home or {}).items():
            self.q_home[self.joint_index(k)] = v
        self._check_axle()

    # -- names ------------------------------------------------------------------------------

    @property
    def nq(self) -> int:
        """Number of configuration entries (== nv)."""
        return self.model.nq

    @property
    def nv(self) -> int:
        """Number of velocity entries (== nq)."""
        return self.model.nv

    @property
    def frame_names(self) -> list[str]:
        """Names of all frames of the model."""
        return [f.name for f in self.model.frames]

    def joint_index(self, name: str) -> int:
        """Index of joint ``name`` in q (raises :class:`JointNotFoundError` listing near names)."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise JointNotFoundError(name, self.joint_names) from None

    def joint_indices(self, names: Sequence[str]) -> np.ndarray:
        """Indices in q of the given joint names."""
        return np.array([self.joint_index(n) for n in names], dtype=int)

    def frame_id(self, name: str) -> int:
        """Pinocchio frame id of ``name`` (raises :class:`FrameNotFoundError` listing near names)."""
        if not self.model.existFrame(name):
            raise FrameNotFoundError(name, self.frame_names)
        return self.model.getFrameId(name)

    @property
    def B(self) -> np.ndarray:
        """Input matrix (nv, m): column i puts motor i's joint torque on its joint."""
        Bm = np.zeros((self.nv, len(self.actuated_joints)))
        for i, n in enumerate(self.actuated_joints):
            Bm[self.joint_index(n), i] = 1.0
        return Bm

    def _find_wheels(self, names: Sequence[str] | None) -> tuple[str, str]:
        if names is not None:
            names = tuple(names)
            for n in names:
                self.joint_index(n)
            if len(names) != 2:
                raise WheelConfigurationError(f"expected two wheel joints, got {names}")
            return names  # type: ignore[return-value]
        cands = [n for n in self.joint_names if "wheel" in n.lower() and "caster" not in n.lower()]
        if len(cands) != 2:
            raise WheelConfigurationError(
                f"{self.source}: a differential-drive base needs exactly two wheel joints "
                f"(joints with 'wheel' in their name), found {cands or 'none'}; name them with "
                "wheel_joints=(left, right) or lock the others")
        left = [n for n in cands if "left" in n.lower()]
        right = [n for n in cands if "right" in n.lower()]
        if len(left) == 1 and len(right) == 1:
            return left[0], right[0]
        return cands[0], cands[1]

    def _check_axle(self) -> None:
        """Check the wheels turn about one common axle (collinear axes) at the neutral pose."""
        q = np.zeros(self.nq)
        pin.forwardKinematics(self.model, self.data, q)
        axes, centres = [], []
        for w in self.wheel_joints:
            jid = self.model.getJointId(w)
            M = self.data.oMi[jid]
            J = pin.computeJointJacobian(self.model, self.data, q, jid)  # LOCAL frame
            ax = J[3:, self.model.joints[jid].idx_v]
            axes.append(M.rotation @ np.asarray(ax, float))
            centres.append(M.translation.copy())
        a0, a1 = (a / np.linalg.norm(a) for a in axes)
        d = centres[1] - centres[0]
        if np.linalg.norm(np.cross(a0, a1)) > 1e-6 or np.linalg.norm(np.cross(a0, d)) > 1e-6 * max(
            1.0, np.linalg.norm(d)
        ):
            raise WheelConfigurationError(
                f"{self.source}: the wheels {self.wheel_joints} are not on one axle (axes "
                f"{np.round(a0, 4)}, {np.round(a1, 4)}, centres {np.round(centres, 4).tolist()})")
        if abs(a0[2]) > 1e-6:
            raise WheelConfigurationError(f"{self.source}: the wheel axle is not horizontal ({a0})")
        self.half_track = 0.5 * float(np.linalg.norm(d))

    # -- dynamics -------------------------------------------------------------------------------

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space inertia matrix M(q) (nv, nv) from CRBA, symmetrized [kg, kg m, kg m^2]."""
        M = pin.crba(self.model, self.data, np.asarray(q, float))
        return np.triu(M) + np.triu(M, 1).T

    def coriolis_matrix(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Coriolis matrix C(q, v) (nv, nv) such that Mdot - 2C is skew-symmetric.

        Pinocchio's ``computeCoriolisMatrix`` (Christoffel-consistent), so C v is the vector of
        Coriolis and centrifugal forces [N, N m].
        """
        return pin.computeCoriolisMatrix(self.model, self.data, np.asarray(q, float),
                                         np.asarray(v, float)).copy()

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Generalized gravity G(q) (nv,) [N, N m]: M qdd + C v + G = tau."""
        return pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q, float)).copy()

    def scaled(self, mass_scale: float = 1.0, inertia_scale: float = 1.0,
               bodies: Sequence[str] | None = None) -> Robot:
        """A copy whose link masses [kg] and rotational inertias [kg m^2] are scaled.

        Used to build a plant whose parameters differ from the nominal model's. ``bodies`` names
        the joints whose child bodies are scaled (default: every body). Centres of mass stay.
        """
        if mass_scale == 1.0 and inertia_scale == 1.0:
            return self
        if not (mass_scale > 0 and inertia_scale > 0):
            raise ValueError(f"scales must be > 0, got mass {mass_scale}, inertia {inertia_scale}")
        out = copy.copy(self)
        out.model = self.model.copy()
        ids = (range(1, self.model.njoints) if bodies is None
               else [self.model.getJointId(self.joint_names[self.joint_index(b)]) for b in bodies])
        for jid in ids:
            In = out.model.inertias[jid]
            out.model.inertias[jid] = pin.Inertia(In.mass * mass_scale, In.lever,
                                                  In.inertia * inertia_scale)
        out.data = out.model.createData()
        return out

    # -- URDF -----------------------------------------------------------------------------------

    def urdf_string(self) -> str:
        """The composed robot as one URDF XML string (planar root, locked joints fixed)."""
        return self._xml

    def to_urdf(self, path: str | os.PathLike) -> Path:
        """Write the composed robot as one URDF file (atomically) and return its path.

        The file loads back with ``load_robot(path)`` to the same model and dynamics.
        """
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        try:
            with os.fdopen(fd, "w") as f:
                f.write(self._xml)
            os.chmod(tmp, 0o644)  # mkstemp creates 0600
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return path

    def describe(self) -> str:
        """A human-readable summary of the model."""
        lines = [
            f"robot {self.name!r} ({self.source})",
            f"  nq = nv = {self.nq}; q = [{', '.join(self.joint_names)}]",
            f"  wheels: {self.wheel_joints[0]}, {self.wheel_joints[1]} "
            f"(radius {self.wheel_radius:.4g} m, half-track {self.half_track:.4g} m)",
            f"  motors ({len(self.actuated_joints)}): {', '.join(self.actuated_joints)}",
            f"  total mass {sum(i.mass for i in self.model.inertias):.4g} kg",
        ]
        if self.ee_frame:
            lines.append(f"  end-effector frame: {self.ee_frame}")
        if self.locked:
            lines.append("  locked: " + ", ".join(f"{k}={v:g}" for k, v in self.locked.items()))
        return "\n".join(lines)

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, nq={self.nq}, wheels={self.wheel_joints})"


def load_robot(spec: str | os.PathLike, *, arm_on_base: bool | None = None,
               locked: Mapping[str, float] | None = None,
               wheel_joints: Sequence[str] | None = None, wheel_radius: float | None = None,
               ee_frame: str | None = None, base: str | os.PathLike | None = None,
               mount_link: str = "arm_mount") -> Robot:
    """Load a mobile manipulator.

    Args:
        spec: one of

            * a shipped name: ``"paper"`` (the paper's robot), ``"diff_base"`` (the bare base);
            * an example-robot-data arm mounted on the shipped base: ``"ur5"``, ``"panda"``;
            * ``"tiago"``: the whole TIAGo from example-robot-data with its own wheels, head and
              hand joints locked at 0;
            * the path of a URDF file. A URDF that already has the joints base_x, base_y,
              base_theta (as :meth:`Robot.to_urdf` writes) is used as it is; one whose root link
              has wheel joints is taken as a whole mobile robot; otherwise (no wheel joints) it is
              taken as an arm and mounted on the shipped base (``arm_on_base`` forces either).
        arm_on_base: mount the URDF at ``spec`` on the base (True) or use it whole (False).
        locked: joints to lock, name -> value [rad or m], on top of the defaults.
        wheel_joints: (left, right) wheel joint names, when the names lack "wheel".
        wheel_radius: wheel radius [m], when the wheel links carry no cylinder geometry.
        ee_frame: the default end-effector frame.
        base: URDF path of another base to mount arms on (default: the shipped diff_base).
        mount_link: the base link an arm is attached to.

    Returns:
        The :class:`Robot`.

    Raises:
        UnknownRobotError: ``spec`` is neither a known name nor an existing file.
        URDFError: the URDF does not parse or lacks what a mobile manipulator needs.
        WheelConfigurationError: the base does not have two wheels on one axle.
    """
    locked = dict(locked or {})
    erd = None
    pkg_dirs: list[str] = []
    q_home: dict[str, float] = {}
    s = str(spec)
    if s in _SHIPPED:
        path = shipped_urdf_dir() / _SHIPPED[s]
        whole, name = True, s
    elif s in _ARMS:
        erd = example_robot_data_dir()
        arm = _ARMS[s]
        path = erd / arm.urdf
        whole, name = False, s
        locked = {**arm.locked, **locked}
        ee_frame = ee_frame or arm.ee_frame
        q_home = dict(arm.q_home)
    elif s == "tiago":
        erd = example_robot_data_dir()
        path = erd / _TIAGO_URDF
        whole, name = True, s
        yr = _read_urdf(path, str(path))
        auto = {j.name: 0.0 for j in yr.joints
                if j.type != "fixed" and j.name.startswith(_TIAGO_LOCKED_PREFIXES)}
        locked = {**auto, **locked}
        q_home = dict(_TIAGO_HOME)
    else:
        path = Path(s)
        if not path.is_file():
            if path.suffix.lower() in (".urdf", ".xml") or os.sep in s:
                raise URDFError(s, f"no such file {s!r}")
            raise UnknownRobotError(s, robot_names())
        name = path.stem
        whole = None
    if erd is None:
        try:
            erd = example_robot_data_dir()
        except URDFError:
            erd = None
    if erd is not None:
        pkg_dirs = [str(erd.parent)]  # package://example-robot-data/... resolves below share/
    pkg_dirs.append(str(Path(path).resolve().parent))
    yr = _read_urdf(path, str(path))
    if _has_planar_root(yr):
        _normalize_joints(yr, locked)
    else:
        if whole is None:
            if arm_on_base is not None:
                whole = not arm_on_base
            else:
                whole = any("wheel" in j.name.lower() and j.type in ("revolute", "continuous")
                            for j in yr.joints)
        if whole:
            _normalize_joints(yr, locked)
            _planar_root(yr)
        else:
            base_path = Path(base) if base is not None else shipped_urdf_dir() / "diff_base.urdf"
            by = _read_urdf(base_path, str(base_path))
            _normalize_joints(yr, locked)
            _normalize_joints(by, {})
            _mount(by, yr, mount_link, prefix=f"{name}_")
            by.name = f"{name}_on_{by.name}"
            yr = by
            _planar_root(yr)
    xml = _to_xml(yr)
    ee_frame = ee_frame or _DEFAULT_EE.get(s)
    return Robot(name, xml, wheel_joints=wheel_joints, wheel_radius=wheel_radius, locked=locked,
                 ee_frame=ee_frame, package_dirs=pkg_dirs, q_home=q_home, source=str(path))
