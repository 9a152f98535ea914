"""The model: the mathematics of the paper's Section 2, on a Pinocchio robot.

* :mod:`~mobman_pin.model.state`: :class:`KinematicState`, one Pinocchio pass cached per (q, v);
* :mod:`~mobman_pin.model.dynamics`: M(q), C(q, v), G(q) (Section 2, eq. (2.1));
* :mod:`~mobman_pin.model.constraints`: wheel rolling A(q) q' = 0 (eq. (2.3)) and end-effector
  contacts h(q) = 0 (eq. (2.2));
* :mod:`~mobman_pin.model.projections`: the null spaces H, L, Z and the reduced matrices M_L,
  C_L, G_L (eqs. (2.6)-(2.7) and (2.10)-(2.14)), and the KKT step of the constrained dynamics;
* :mod:`~mobman_pin.model.initial`: a start on both constraint manifolds.
"""
