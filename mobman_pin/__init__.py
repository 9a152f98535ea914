"""mobman-pin: robust hybrid force/motion control of mobile manipulators, backed by Pinocchio."""

from .exceptions import MobmanError
from .robot import Robot, load_robot, robot_names

__all__ = ["MobmanError", "Robot", "load_robot", "robot_names"]
__version__ = "0.1.0"
