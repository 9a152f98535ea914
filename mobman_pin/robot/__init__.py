"""Robots: a URDF arm on a differential-drive base (or a whole mobile robot) as one Pinocchio model.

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

The main parts: :mod:`~mobman_pin.robot.urdf` (the URDF layer: a safe XML gate with the checks
of :mod:`~mobman_pin.robot.checks`, then yourdfpy's data model for locking, the planar root,
mounting and scaling, and yourdfpy's writer), :mod:`~mobman_pin.robot.registry` (the robots
known by name and where their files are), :mod:`~mobman_pin.robot.robot` (the :class:`Robot`
class), :mod:`~mobman_pin.robot.load` (:func:`load_robot`; :class:`RobotRecipe`, what rebuilds a
robot exactly, which every command loads its robot from) and :mod:`~mobman_pin.robot.cache`
(composed robots cached by content, so that yourdfpy is imported only to compose a robot the
first time). The dynamics (M, C, G) are in :mod:`mobman_pin.model.dynamics`.
"""

from mobman_pin.robot.load import RobotRecipe, load_robot
from mobman_pin.robot.registry import example_robot_data_dir, robot_names, shipped_urdf_dir
from mobman_pin.robot.robot import Robot, scale_links
from mobman_pin.robot.urdf import BASE_JOINTS

__all__ = ["BASE_JOINTS", "Robot", "RobotRecipe", "example_robot_data_dir", "load_robot",
           "robot_names", "scale_links", "shipped_urdf_dir"]
