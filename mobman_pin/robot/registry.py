"""The robots that :func:`~mobman_pin.robot.load_robot` knows by name, and where their files are.

* shipped with mobman-pin (``urdf/``): ``paper`` (the paper's robot), ``diff_base`` (the
  differential-drive base that arms are mounted on);
* arms from example-robot-data, mounted on the shipped base: ``ur5``, ``panda``;
* ``tiago``: the whole TIAGo from example-robot-data, with its own wheels.

Each entry is data (a file, an end-effector frame, joints locked by default, a home pose); the
loader turns it into a :class:`~mobman_pin.robot.Robot`.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from mobman_pin.exceptions import URDFError

__all__ = ["ARMS", "DEFAULT_EE_FRAMES", "ERD_PREFIX", "SHIPPED", "TIAGO", "ArmSpec",
           "example_robot_data_dir", "resolve_erd", "robot_names", "shipped_urdf_dir"]


def shipped_urdf_dir() -> Path:
    """Folder of the URDF files shipped with mobman-pin.

    ``urdf/`` of the source tree, or the installed package data: see
    :func:`mobman_pin.resources.urdf_dir`.
    """
    from mobman_pin.resources import urdf_dir

    return urdf_dir()


def example_robot_data_dir() -> Path:
    """The installed example-robot-data share folder (holds ``robots/``).

    Found in the cmeel prefix that holds pinocchio, else from the installed distribution (its
    prefix, else its file list), never a hard-coded path.

    Raises:
        URDFError: If example-robot-data is not installed or its folder is not found.
    """
    # the cmeel prefix that holds pinocchio (importlib.metadata costs ~30 ms to import)
    import pinocchio

    prefix = next((p for p in Path(pinocchio.__file__).resolve().parents
                   if p.name == "cmeel.prefix"), None)
    if prefix is not None and (prefix / "share" / "example-robot-data" / "package.xml").is_file():
        return prefix / "share" / "example-robot-data"
    from importlib import metadata

    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError as e:  # pragma: no cover - dependency of the package
        raise URDFError(
            "example-robot-data", "the package is not installed: pip install 'example-robot-data>=6'"
        ) from e
    # the cmeel wheel's place first (reading the distribution's file list costs ~30 ms)
    usual = Path(str(dist.locate_file(""))) / "cmeel.prefix" / "share" / "example-robot-data"
    if (usual / "package.xml").is_file():
        return usual.resolve()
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
class ArmSpec:
    """A robot from example-robot-data: its URDF and its defaults.

    Attributes:
        urdf: The URDF path relative to the example-robot-data share folder.
        ee_frame: The default end-effector frame.
        locked: Joints locked by default, name -> value [rad or m].
        q_home: A configuration away from singularities, joint name -> value [rad or m].
        locked_prefixes: Every moving joint whose name starts with one of these is locked at 0.
    """

    urdf: str
    ee_frame: str
    locked: Mapping[str, float] = field(default_factory=dict)
    q_home: Mapping[str, float] = field(default_factory=dict)
    locked_prefixes: tuple[str, ...] = ()


ARMS: dict[str, ArmSpec] = {
    "ur5": ArmSpec(
        "robots/ur_description/urdf/ur5_robot.urdf",
        "tool0",
        {},
        {"shoulder_lift_joint": -1.2, "elbow_joint": 1.6, "wrist_1_joint": -1.9,
         "wrist_2_joint": -1.5708},
    ),
    "panda": ArmSpec(
        "robots/panda_description/urdf/panda.urdf",
        "panda_hand_tcp",
        {"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02},
        {"panda_joint2": 0.3, "panda_joint4": -2.0, "panda_joint6": 2.3, "panda_joint7": 0.785},
    ),
}
"""Arms mounted on the shipped base, by name."""

TIAGO = ArmSpec(
    "robots/tiago_description/robots/tiago.urdf",
    "arm_tool_link",
    {},
    {"torso_lift_joint": 0.15, "arm_1_joint": 0.2, "arm_2_joint": -0.3, "arm_3_joint": -1.2,
     "arm_4_joint": 1.9, "arm_5_joint": -1.57, "arm_6_joint": 0.8, "arm_7_joint": 0.0},
    locked_prefixes=("head_", "hand_"),
)
"""TIAGo: the whole mobile manipulator with its own wheels; head and hand joints locked."""

SHIPPED = {"paper": "paper_robot.urdf", "diff_base": "diff_base.urdf"}
"""Robots shipped in ``urdf/``: name -> file."""

DEFAULT_EE_FRAMES = {"paper": "tip"}
"""End-effector frames of the shipped robots."""


ERD_PREFIX = "example-robot-data:"
"""A robot spec ``example-robot-data:<path>`` names a file under example-robot-data's ``robots/``
folder (``example-robot-data:xarm_description/urdf/xarm7.urdf``), wherever it is installed."""


def resolve_erd(spec: str) -> Path | None:
    """The file an ``example-robot-data:<path>`` spec names, or None for another spec.

    Raises:
        URDFError: The path leaves the ``robots/`` folder, or example-robot-data is missing.
    """
    if not spec.startswith(ERD_PREFIX):
        return None
    rest = spec[len(ERD_PREFIX):].lstrip("/")
    root = (example_robot_data_dir() / "robots").resolve()
    p = (root / rest).resolve()
    if root not in p.parents:
        raise URDFError(spec, f"the path leaves example-robot-data's robots/ folder ({root})")
    return p


def robot_names() -> list[str]:
    """The names :func:`~mobman_pin.robot.load_robot` accepts besides a URDF path."""
    return sorted([*SHIPPED, *ARMS, "tiago"])
