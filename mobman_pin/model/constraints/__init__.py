"""Constraints of a mobile manipulator: wheel rolling (nonholonomic) and holonomic contacts.

Every constraint family has the same verbs, evaluated on a :class:`~mobman_pin.model.state.KinematicState`
(which has already run Pinocchio's kinematics for (q, v)):

* nonholonomic (velocity) constraints ``A(q) v = 0``: ``matrix(state)`` -> A, ``matrix_dot(state)``
  -> Adot;
* holonomic constraints ``h(q) = 0``: ``residual(state)`` -> h, ``jacobian(state)`` -> J = dh/dq,
  ``jacobian_dot(state)`` -> Jdot.
"""

from mobman_pin.model.constraints.holonomic import FunctionConstraint, HolonomicConstraint, PlaneContact
from mobman_pin.model.constraints.wheels import WheelRolling

__all__ = ["FunctionConstraint", "HolonomicConstraint", "PlaneContact", "WheelRolling"]
