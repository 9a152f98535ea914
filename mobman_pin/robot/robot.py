"""The :class:`Robot`: a mobile manipulator as one Pinocchio model, with its names and motors.

A Robot is built from composed URDF text (see :func:`~mobman_pin.robot.load_robot`): it checks
the planar root, finds the two wheels and their common axle, and lists the motorized joints.
Its dynamics methods wrap :mod:`mobman_pin.model.dynamics`. Scaled copies
(:meth:`Robot.scaled`) are composed on yourdfpy's model (:mod:`~mobman_pin.robot.urdf`) and
cached by content (:mod:`~mobman_pin.robot.cache`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from mobman_pin.exceptions import FrameNotFoundError, JointNotFoundError, URDFError, WheelConfigurationError
from mobman_pin.io import atomic_write_text
from mobman_pin.model import dynamics
from mobman_pin.robot import urdf
from mobman_pin.robot.urdf import BASE_JOINTS

if TYPE_CHECKING:
    from mobman_pin.robot.load import RobotRecipe

__all__ = ["Robot", "scale_links"]

FloatArray = NDArray[np.float64]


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
        recipe: what rebuilds it exactly (:class:`~mobman_pin.robot.load.RobotRecipe`), set by
            :func:`load_robot`; None for a robot built otherwise (a scaled copy).

    The constructor's ``link_radii`` (link name -> radius [m] of its first cylinder or sphere,
    as :func:`~mobman_pin.robot.urdf.link_radii` gives) is what the wheel radius is read from;
    when it is None, ``urdf_xml`` is read (and checked) with yourdfpy to find it.
    """

    def __init__(self, name: str, urdf_xml: str, *, wheel_joints: Sequence[str] | None = None,
                 wheel_radius: float | None = None, locked: Mapping[str, float] | None = None,
                 ee_frame: str | None = None, package_dirs: Sequence[str] = (),
                 q_home: Mapping[str, float] | None = None, source: str | None = None,
                 link_radii: Mapping[str, float] | None = None):
        self.name = name
        self.source = source or name
        self.recipe: RobotRecipe | None = None
        self._xml = urdf_xml
        if link_radii is None:
            link_radii = urdf.link_radii(urdf.read_urdf(urdf_xml, self.source))
        self._link_radii = {str(k): float(v) for k, v in link_radii.items()}
        try:
            self.model: pin.Model = pin.buildModelFromXML(urdf_xml)
        except Exception as e:  # pragma: no cover - pinocchio rejects what read_urdf accepted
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
        # named by the caller (and checked to hang from the base's root) or found by name: a
        # copy (scaled) finds them the same way, so a robot's own wheels are never refused
        self._wheels_named = wheel_joints is not None
        if wheel_radius is None:
            found = [self._link_radii.get(self._child_link(w)) for w in self.wheel_joints]
            radii = [r for r in found if r is not None]
            if len(radii) != 2:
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
        """Pinocchio frame id of ``name`` (raises :class:`FrameNotFoundError` listing near names).

        Where a link and a joint share the name (Unitree Z1's URDF), the link's frame.
        """
        if not self.model.existFrame(name):
            raise FrameNotFoundError(name, self.frame_names)
        same = [i for i, f in enumerate(self.model.frames) if f.name == name]
        if len(same) == 1:
            return same[0]
        # a link and a joint of one name (Unitree Z1): the link's frame (a contact point is on
        # a body), else a fixed or operational frame, else the joint's
        for kind in (pin.FrameType.BODY, pin.FrameType.FIXED_JOINT, pin.FrameType.OP_FRAME,
                     pin.FrameType.JOINT):
            match = [i for i in same if self.model.frames[i].type == kind]
            if match:
                return match[0]
        return same[0]

    @property
    def B(self) -> np.ndarray:
        """Input matrix (nv, m): column i puts motor i's joint torque on its joint."""
        Bm = np.zeros((self.nv, len(self.actuated_joints)))
        for i, n in enumerate(self.actuated_joints):
            Bm[self.joint_index(n), i] = 1.0
        return Bm

    def _find_wheels(self, names: Sequence[str] | None) -> tuple[str, str]:
        if names is not None:
            given = tuple(names)
            for n in given:
                self.joint_index(n)
            if len(given) != 2:
                raise WheelConfigurationError(f"expected two wheel joints, got {given}")
            root = self.model.getJointId("base_theta")
            for n in given:
                jid = self.model.getJointId(n)
                par = int(self.model.parents[jid])
                if par != root:
                    above = []  # the moving joints between the root and the wheel
                    for w in given:
                        j = int(self.model.parents[self.model.getJointId(w)])
                        while j != root and j > 0:
                            if str(self.model.names[j]) not in above:
                                above.append(str(self.model.names[j]))
                            j = int(self.model.parents[j])
                    line = ", ".join(f"{a} = 0.0" for a in above)
                    raise WheelConfigurationError(
                        f"wheel_joints: {n!r} is not a drive wheel of the base: it hangs from "
                        f"joint {self.model.names[par]!r}, not from the base's root link (a wheel "
                        f"turns about an axle of the root link); name the two drive-wheel joints "
                        f"of the base, or lock the {len(above)} joints the wheels hang from (a "
                        f"leg), [robot] locked_joints = {{ {line} }}")
            return given[0], given[1]
        cands = [n for n in self.joint_names if "wheel" in n.lower() and "caster" not in n.lower()]
        if len(cands) != 2:
            raise WheelConfigurationError(
                f"{self.source}: a differential-drive base needs exactly two wheel joints "
                f"(joints with 'wheel' in their name), found {cands or 'none'}; name the two "
                "that drive it in the scenario, [robot] wheel_joints = "
                + (f'["{cands[0]}", "{cands[1]}"]' if len(cands) > 2 else '["LEFT", "RIGHT"]')
                + " (the CLI: --wheels LEFT RIGHT) and lock the others")
        left = [n for n in cands if "left" in n.lower()]
        right = [n for n in cands if "right" in n.lower()]
        if len(left) == 1 and len(right) == 1:
            return left[0], right[0]
        return cands[0], cands[1]

    def _child_link(self, joint: str) -> str:
        """The child link of a moving joint: the body frame that follows the joint's frame."""
        jid = self.model.getJointId(joint)
        jf = self.model.getFrameId(joint, pin.FrameType.JOINT)
        return next((f.name for f in self.model.frames if f.type == pin.FrameType.BODY
                     and f.parentJoint == jid and f.parentFrame == jf), joint)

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
        if (np.linalg.norm(np.cross(a0, a1)) > 1e-6
                or np.linalg.norm(np.cross(a0, d)) > 1e-6 * max(1.0, float(np.linalg.norm(d)))):
            raise WheelConfigurationError(
                f"{self.source}: the wheels {self.wheel_joints} are not on one axle (axes "
                f"{np.round(a0, 4)}, {np.round(a1, 4)}, centres {np.round(centres, 4).tolist()})")
        if abs(a0[2]) > 1e-6:
            raise WheelConfigurationError(f"{self.source}: the wheel axle is not horizontal ({a0})")
        self.half_track = 0.5 * float(np.linalg.norm(d))

    # -- dynamics -------------------------------------------------------------------------------

    def mass_matrix(self, q: ArrayLike) -> FloatArray:
        """Joint-space inertia matrix M(q) [kg, kg m, kg m^2], shape (nv, nv).

        See :func:`mobman_pin.model.dynamics.mass_matrix`; q in [m, rad].
        """
        return dynamics.mass_matrix(self.model, self.data, q)

    def coriolis_matrix(self, q: ArrayLike, v: ArrayLike) -> FloatArray:
        """Coriolis matrix C(q, v), shape (nv, nv), with Ṁ − 2C skew-symmetric.

        See :func:`mobman_pin.model.dynamics.coriolis_matrix`; C v is in [N, N m].
        """
        return dynamics.coriolis_matrix(self.model, self.data, q, v)

    def gravity(self, q: ArrayLike) -> FloatArray:
        """Generalized gravity G(q) [N, N m], shape (nv,): M q̈ + C v + G = τ.

        See :func:`mobman_pin.model.dynamics.gravity`.
        """
        return dynamics.gravity(self.model, self.data, q)

    def scaled(self, mass_scale: float = 1.0, inertia_scale: float = 1.0,
               bodies: Sequence[str] | None = None) -> Robot:
        """A copy whose link masses [kg] and rotational inertias [kg m^2] are scaled.

        Used to build a plant whose parameters differ from the nominal model's. The scaling is
        done in the URDF (every ``<inertial>``: mass × ``mass_scale``, inertia about the link's
        centre of mass × ``inertia_scale``; centres of mass stay), and the copy is built from
        it, so :meth:`to_urdf` writes the scaled robot and it loads back to the same M(q).

        Args:
            mass_scale: Factor on masses [-], > 0.
            inertia_scale: Factor on rotational inertias [-], > 0.
            bodies: Joints whose bodies are scaled (the child link and the links fixed to it);
                None for every link.

        Returns:
            The scaled robot (``self`` when both scales are 1).

        Raises:
            ValueError: If a scale is not > 0.
            JointNotFoundError: If a name in ``bodies`` is not a joint.
        """
        if mass_scale == 1.0 and inertia_scale == 1.0:
            return self
        if not (mass_scale > 0 and inertia_scale > 0):
            raise ValueError(f"scales must be > 0, got mass {mass_scale}, inertia {inertia_scale}")
        joints = None if bodies is None else [self.joint_names[self.joint_index(b)] for b in bodies]

        def build() -> dict[str, str]:
            desc = urdf.read_urdf(self._xml, self.source)
            links = None if joints is None else [lk for b in joints
                                                 for lk in urdf.body_links(desc, b)]
            urdf.scale_inertials(desc, mass_scale, inertia_scale, links)
            return {"urdf": urdf.to_xml(desc)}

        from mobman_pin.robot.cache import cached

        options = json.dumps([float(mass_scale), float(inertia_scale), joints])
        xml = cached("scaled", [options, self._xml], build, fields={"urdf": str})["urdf"]
        return Robot(self.name, xml, wheel_joints=self.wheel_joints if self._wheels_named else None,
                     wheel_radius=self.wheel_radius, locked=self.locked, ee_frame=self.ee_frame,
                     package_dirs=self.package_dirs,
                     q_home=dict(zip(self.joint_names, self.q_home.tolist(), strict=True)),
                     source=self.source, link_radii=self._link_radii)

    # -- URDF -----------------------------------------------------------------------------------

    def urdf_string(self) -> str:
        """The composed robot as one URDF XML string (planar root, locked joints fixed)."""
        return self._xml

    def to_urdf(self, path: str | os.PathLike[str]) -> Path:
        """Writes the composed robot as one URDF file, atomically.

        The file loads back with ``load_robot(path)`` to the same model and dynamics (scaled
        masses included).

        Args:
            path: The file to write; its folder is created if missing.

        Returns:
            The path written.
        """
        return atomic_write_text(path, self._xml)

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


def scale_links(robot: Robot, mass: Mapping[str, float] | None = None,
                inertia: Mapping[str, float] | None = None) -> Robot:
    """A copy of ``robot`` with per-body factors on the link masses and rotational inertias.

    Each key names a joint of ``robot.joint_names``; its factor applies to the body that joint
    moves (for the paper's base: ``base_theta``; a locked joint's body is part of its parent's).
    The centres of mass stay where they are. Factors compose with (multiply) any scaling the
    robot already has, e.g. ``Robot.scaled``'s overall factors.

    Args:
        robot: The robot.
        mass: Joint name -> factor on that body's mass [-], > 0.
        inertia: Joint name -> factor on that body's rotational inertia about its centre of
            mass [-], > 0.

    Returns:
        The scaled copy (``robot`` itself when there is nothing to scale).

    Raises:
        JointNotFoundError: For a name that is not a joint of the robot.
        ValueError: For a factor that is not > 0.
    """
    mass, inertia = dict(mass or {}), dict(inertia or {})
    out = robot
    for name in sorted(set(mass) | set(inertia)):
        out = out.scaled(float(mass.get(name, 1.0)), float(inertia.get(name, 1.0)),
                         bodies=[name])
    return out
