"""Dynamics terms M, C, G of every robot: symmetry, definiteness, skew property, cross-checks."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from conftest import get_robot, random_state


def test_mass_matrix_symmetric_positive_definite(robot_name, rng):
    """M(q) from CRBA is symmetric and positive definite at random states."""
    r = get_robot(robot_name)
    for _ in range(5):
        q, _ = random_state(r, rng)
        M = r.mass_matrix(q)
        assert np.allclose(M, M.T, atol=1e-12)
        assert np.linalg.eigvalsh(M).min() > 0


def test_mdot_minus_2c_is_skew(robot_name, rng):
    """Mdot - 2C is skew-symmetric, with Mdot from central finite differences along v."""
    r = get_robot(robot_name)
    for _ in range(3):
        q, v = random_state(r, rng)
        eps = 1e-6
        Md = (r.mass_matrix(q + eps * v) - r.mass_matrix(q - eps * v)) / (2 * eps)
        S = Md - 2 * r.coriolis_matrix(q, v)
        assert np.abs(S + S.T).max() < 1e-6 * max(1.0, np.abs(Md).max())
        assert np.abs(S).max() > 1e-6  # not trivially zero


def test_coriolis_and_gravity_match_rnea(robot_name, rng):
    """C v + G equals Pinocchio's RNEA with zero acceleration (an independent computation)."""
    r = get_robot(robot_name)
    q, v = random_state(r, rng)
    nle = pin.rnea(r.model, r.model.createData(), q, v, np.zeros(r.nv))
    assert np.allclose(r.coriolis_matrix(q, v) @ v + r.gravity(q), nle, atol=1e-9)
    g = pin.rnea(r.model, r.model.createData(), q, np.zeros(r.nv), np.zeros(r.nv))
    assert np.allclose(r.gravity(q), g, atol=1e-12)


def test_gravity_does_not_act_on_planar_base(robot_name, rng):
    """The base translates and turns in the horizontal plane: gravity has no x, y, theta part."""
    r = get_robot(robot_name)
    q, _ = random_state(r, rng)
    assert np.abs(r.gravity(q)[:3]).max() < 1e-9
