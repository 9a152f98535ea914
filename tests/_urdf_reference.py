"""Reference quantities of every composed robot, for tests/test_urdf.py.

``tests/data/urdf_reference.json`` holds, per robot, what its Pinocchio model must give: joint
names, nq, each body's mass [kg], lever arm (centre of mass in the joint frame) [m] and
rotational inertia about the centre of mass [kg m^2], the joint placements (parent joint frame
-> joint frame, 3x4 [R | p]), the frames, the limits, and M(q) (applied to a random vector, and
its diagonal) and G(q) at two seeded random configurations (see :func:`quantities`).

The file was written by the ElementTree composer that yourdfpy replaced (commit 600f838), with
``python tests/_urdf_reference.py [FOLDER]`` (FOLDER: also write each composed URDF text
there); the test checks that the yourdfpy composer gives the same models to 1e-12. Running it
again overwrites the reference with the current composer's models: do so only for a change of
the models that is meant.

The robots: the named ones (``robot_names()``) and those the tests build (example-robot-data
arms by path, whole TIAGo, arms mounted on the shipped base, bases with their own wheels,
scaled copies, a URDF surgery chain without wheels).
"""

from __future__ import annotations

import hashlib
import json
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pinocchio as pin

REFERENCE = Path(__file__).parent / "data" / "urdf_reference.json"

# -- the test robots' URDFs (copies, so that the reference does not move with the tests) ------

INERTIAL = """<inertial><mass value="{m}"/><origin xyz="0.1 0 0"/>
  <inertia ixx="0.01" iyy="0.02" izz="0.03" ixy="0" ixz="0" iyz="0"/></inertial>"""

SURGERY_ARM = f"""<robot name="arm">
  <link name="a0">{INERTIAL.format(m=1)}</link>
  <joint name="j1" type="revolute"><parent link="a0"/><child link="a1"/>
    <origin xyz="0.1 0.2 0.3" rpy="0.3 -0.2 0.9"/><axis xyz="0 1 1"/>
    <limit lower="-2" upper="2" effort="10" velocity="3"/></joint>
  <link name="a1">{INERTIAL.format(m=2)}</link>
  <joint name="j2" type="prismatic"><parent link="a1"/><child link="a2"/>
    <origin xyz="0.4 0 0" rpy="0 0.5 0"/><axis xyz="1 0 1"/>
    <limit lower="-1" upper="1" effort="10" velocity="3"/></joint>
  <link name="a2">{INERTIAL.format(m=3)}</link>
  <joint name="j3" type="continuous"><parent link="a2"/><child link="a3"/>
    <axis xyz="0 0 1"/></joint>
  <link name="a3">{INERTIAL.format(m=4)}</link>
  <joint name="finger" type="revolute"><parent link="a3"/><child link="a4"/>
    <origin xyz="0 0 0.1"/><axis xyz="1 0 0"/><mimic joint="j3"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <link name="a4">{INERTIAL.format(m=0.5)}</link>
  <transmission name="t1"><type>SimpleTransmission</type></transmission>
</robot>"""

NEW_ARM = """<robot name="test_arm">
  <link name="arm_base"><inertial><mass value="2.0"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="yaw" type="continuous"><parent link="arm_base"/><child link="upper"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/></joint>
  <link name="upper"><inertial><origin xyz="0 0 0.05"/><mass value="1.5"/>
    <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.003"/></inertial>
    <visual><origin xyz="0 0 0.05"/><geometry><box size="0.08 0.08 0.1"/></geometry></visual></link>
  <joint name="shoulder" type="revolute"><parent link="upper"/><child link="link1"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 1 0"/><limit lower="-2.5" upper="2.5" effort="50" velocity="2"/></joint>
  <link name="link1"><inertial><origin xyz="0.2 0 0"/><mass value="2.0"/>
    <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.0266667" iyz="0" izz="0.0266667"/></inertial>
    <visual><origin xyz="0.2 0 0"/><geometry><box size="0.4 0.05 0.05"/></geometry></visual></link>
  <joint name="elbow" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="0.4 0 0"/><axis xyz="0 1 0"/><limit lower="-2.5" upper="2.5" effort="30" velocity="2"/></joint>
  <link name="link2"><inertial><origin xyz="0.175 0 0"/><mass value="1.0"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.0102083" iyz="0" izz="0.0102083"/></inertial>
    <visual><origin xyz="0.175 0 0"/><geometry><box size="0.35 0.04 0.04"/></geometry></visual></link>
  <joint name="tool_joint" type="fixed"><parent link="link2"/><child link="tool"/>
    <origin xyz="0.35 0 0"/></joint>
  <link name="tool"/>
</robot>
"""

EMPTY_ROOT_ARM = """<robot name="arm"><link name="world"/>
  <joint name="fix" type="fixed"><parent link="world"/><child link="base_link"/>
    <origin xyz="0.1 0 0" rpy="0 0 1.0"/></joint>
  <link name="base_link"><inertial><mass value="1"/><origin xyz="0 0 0.1"/>
    <inertia ixx="0.01" iyy="0.02" izz="0.03" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base_link"/><child link="a1"/>
    <origin xyz="0 0 0.2" rpy="0.1 0.2 0.3"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
  <link name="a1"><inertial><mass value="2"/><origin xyz="0.2 0 0"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
</robot>"""

ROVER = """<robot name="rover">
  <link name="chassis">
    <inertial><origin xyz="0 0 0.2"/><mass value="10.0"/>
      <inertia ixx="0.5" ixy="0" ixz="0" iyy="0.5" iyz="0" izz="0.8"/></inertial>
  </link>
  {wheels}
  <link name="link1">
    <inertial><origin xyz="0 0 0.2"/><mass value="1.0"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.002"/></inertial>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="chassis"/><child link="link1"/>
    <origin xyz="0.1 0 0.3"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="20" velocity="2"/>
  </joint>
</robot>
"""

WHEEL = """<link name="{n}_link">
    <inertial><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.01"/></inertial>
    <collision><origin rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="{r}" length="0.05"/></geometry></collision>
  </link>
  <joint name="{n}" type="continuous">
    <parent link="chassis"/><child link="{n}_link"/>
    <origin xyz="{x} {y} 0.1"/><axis xyz="0 1 0"/>
  </joint>"""

WHEEL_BASE = """<robot name="b"><link name="base_link"><inertial><mass value="10"/>
    <inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>{joints}</robot>"""

BASE_WHEEL = """<joint name="{n}" type="continuous"><parent link="base_link"/><child link="{n}_l"/>
    <origin xyz="{xyz}"/><axis xyz="{ax}"/></joint>
    <link name="{n}_l"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01"
    ixy="0" ixz="0" iyz="0"/></inertial><collision><geometry><cylinder radius="0.1"
    length="0.05"/></geometry></collision></link>"""


def _write(folder: Path, name: str, text: str) -> Path:
    p = folder / name
    p.write_text(text, encoding="utf-8")
    return p


def _erd(rel: str) -> Path:
    from mobman_pin.robot.registry import example_robot_data_dir

    return example_robot_data_dir() / rel


def _z1like() -> str:
    text = (Path(__file__).parent / "bad_inputs" / "urdf_mass_nan.urdf").read_text()
    return text.replace('value="nan"', 'value="0.5"').replace('"upper"', '"shoulder"')


def builders(folder: Path) -> dict[str, Callable[[], str]]:
    """Robot name -> a function giving its composed URDF text (files written under ``folder``)."""
    from mobman_pin.robot import load_robot, robot_names

    def load(spec: object, **kw: object) -> Callable[[], str]:
        def build() -> str:
            args = {k: v() if callable(v) else v for k, v in kw.items()}
            return load_robot(spec() if callable(spec) else spec, **args).urdf_string()
        return build

    out: dict[str, Callable[[], str]] = {n: load(n) for n in robot_names()}
    out["ur5_locked_wrist3"] = load("ur5", locked={"wrist_3_joint": 0.2})
    out["ur3"] = load(lambda: _erd("robots/ur_description/urdf/ur3_robot.urdf"))
    out["ur10"] = load(lambda: _erd("robots/ur_description/urdf/ur10_robot.urdf"))
    out["z1"] = load(lambda: _erd("robots/z1_description/urdf/z1.urdf"),
                     locked={"jointGripper": 0.0})

    def tiago_whole() -> str:
        import warnings

        from mobman_pin.robot.registry import TIAGO

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the antenna inertias
            return load_robot(_erd(TIAGO.urdf)).urdf_string()

    out["tiago_whole"] = tiago_whole
    out["new_arm"] = load(lambda: _write(folder, "my_arm.urdf", NEW_ARM))
    out["empty_root_arm"] = load(lambda: _write(folder, "arm.urdf", EMPTY_ROOT_ARM))
    wheels = "\n  ".join(WHEEL.format(n=n, r=0.12, x=0.0, y=y)
                         for n, y in (("right_drive", -0.3), ("left_drive", 0.3)))
    out["rover"] = load(lambda: _write(folder, "rover.urdf", ROVER.format(wheels=wheels)))
    joints = "".join(BASE_WHEEL.format(n=n, xyz=xyz, ax="0 1 0")
                     for n, xyz in (("wheel_left", "0 0.2 0.1"), ("wheel_right", "0 -0.2 0.1")))
    out["wheel_base"] = load(lambda: _write(folder, "base.urdf", WHEEL_BASE.format(joints=joints)))
    out["z1like"] = load(lambda: _write(folder, "z1like.urdf", _z1like()))
    out["ur5_on_rover"] = load("ur5", base=lambda: _write(folder, "rover_base.urdf", ROVER.format(
        wheels=wheels).replace("</robot>", '<joint name="m" type="fixed"><parent link="chassis"/>'
                                           '<child link="arm_mount"/><origin xyz="0.2 0 0.4"/>'
                                           '</joint><link name="arm_mount"/></robot>')),
                               wheel_joints=("left_drive", "right_drive"))
    out["ur5_scaled"] = lambda: load_robot("ur5").scaled(1.3, 0.7).urdf_string()
    out["ur5_scaled_elbow"] = lambda: load_robot("ur5").scaled(
        2.0, 0.5, bodies=["elbow_joint"]).urdf_string()
    out["paper_scaled_base"] = lambda: load_robot("paper").scaled(
        1.1, 0.9, bodies=["base_theta"]).urdf_string()

    def surgery() -> str:
        from mobman_pin.robot import urdf

        tree = urdf.read_urdf(SURGERY_ARM, "arm")
        urdf.normalize_joints(tree, {"j1": 0.7, "j2": -0.3})
        urdf.add_planar_root(tree)
        return urdf.to_xml(tree)

    out["surgery_arm"] = surgery
    return out


def _round(x: object) -> object:
    """Numbers to 14 significant digits (a relative 5e-15, below the test's 1e-12)."""
    if isinstance(x, float):
        return float(f"{x:.14g}")
    if isinstance(x, list):
        return [_round(v) for v in x]
    return x


def configurations(nq: int, nframes: int) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """Two seeded random configurations [m, rad] in [-1, 1], the weights (nv,) that M(q) is
    applied to, and the weights (2, nframes, 12) of the frame placements' two check numbers."""
    rng = np.random.default_rng(20121)
    qs = [rng.uniform(-1.0, 1.0, nq) for _ in range(2)]
    return qs, rng.uniform(-1.0, 1.0, nq), rng.uniform(-1.0, 1.0, (2, nframes, 12))


def quantities(xml: str) -> dict:
    """What a composed robot's Pinocchio model gives (see the module docstring).

    Per body: mass, lever, the rotational inertia's upper triangle; per joint: its placement
    [R | p] row by row; the frames: the SHA-1 of their names, types and parent joints, and two
    check numbers sum_k w_k . [R | p]_k of their placements in their parent joints' frames; at
    each configuration q: M(q) w, diag M(q) and G(q).
    """
    model = pin.buildModelFromXML(xml)
    data = model.createData()
    qs, w, wf = configurations(model.nq, len(model.frames))
    frames = np.array([np.hstack([f.placement.rotation, f.placement.translation[:, None]])
                       .reshape(-1) for f in model.frames])
    names = " ".join(f"{f.name}:{int(f.type)}:{int(f.parentJoint)}" for f in model.frames)
    out: dict = {
        "joint_names": list(model.names[1:]),
        "nq": int(model.nq),
        "mass": [float(i.mass) for i in model.inertias],
        "lever": [np.asarray(i.lever).tolist() for i in model.inertias],
        "inertia": [np.asarray(i.inertia)[np.triu_indices(3)].tolist() for i in model.inertias],
        "placement": [np.hstack([p.rotation, p.translation[:, None]]).reshape(-1).tolist()
                      for p in model.jointPlacements],
        "frames": [len(model.frames), hashlib.sha1(names.encode()).hexdigest()],
        "frame_check": [float(np.sum(wk * frames)) for wk in wf],
        "limits": [np.asarray(model.lowerPositionLimit).tolist(),
                   np.asarray(model.upperPositionLimit).tolist(),
                   np.asarray(model.effortLimit).tolist(),
                   np.asarray(model.velocityLimit).tolist()],
        "Mw": [], "diagM": [], "G": [],
    }
    for q in qs:
        M = np.asarray(pin.crba(model, data, q))
        M = np.triu(M) + np.triu(M, 1).T
        out["Mw"].append((M @ w).tolist())
        out["diagM"].append(np.diag(M).tolist())
        out["G"].append(np.asarray(pin.computeGeneralizedGravity(model, data, q)).tolist())
    return {k: _round(v) for k, v in out.items()}


def main(argv: list[str]) -> int:
    """Writes the reference (and, with a folder argument, each composed URDF text there)."""
    import tempfile

    dump = Path(argv[0]) if argv else None
    with tempfile.TemporaryDirectory() as tmp:
        ref = {}
        for name, build in builders(Path(tmp)).items():
            xml = build()
            if dump is not None:
                dump.mkdir(parents=True, exist_ok=True)
                (dump / f"{name}.urdf").write_text(xml, encoding="utf-8")
            ref[name] = quantities(xml)
    REFERENCE.parent.mkdir(exist_ok=True)
    REFERENCE.write_text(json.dumps(ref, separators=(",", ":")) + "\n", encoding="utf-8")
    print(f"wrote {REFERENCE} ({REFERENCE.stat().st_size / 1024:.0f} KiB, {len(ref)} robots)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
