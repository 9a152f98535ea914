"""Projections H, L, Z and the reduced dynamics: invariants, derivatives, KKT agreement."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import constrained, get_robot, random_state

from mobman_pin.exceptions import ConstraintError, SingularPartitionError
from mobman_pin.model.constraints import PlaneContact
from mobman_pin.model.projections import ConstrainedModel


def _on_manifold(cm, q, rng):
    t = cm.evaluate(q, np.zeros(cm.n))
    zd = rng.uniform(-1, 1, cm.p - cm.k)
    return t.H @ t.L @ zd


@pytest.mark.parametrize("null_space", ["partition", "orthonormal"])
def test_null_spaces(robot_name, rng, null_space):
    """A H = 0 and J1 L = 0; Hdot and Ldot agree with central finite differences along v."""
    base = constrained(robot_name)
    cm = ConstrainedModel(base.robot, base.contacts, null_space=null_space)
    r = cm.robot
    for _ in range(2):
        q, v = random_state(r, rng)
        t = cm.evaluate(q, v)
        assert np.abs(t.A @ t.H).max() < 1e-12
        assert np.abs(t.J1 @ t.L).max() < 1e-10
        if null_space == "orthonormal":
            assert np.allclose(t.H.T @ t.H, np.eye(cm.p), atol=1e-12)
        eps = 1e-6
        tp, tm = cm.evaluate(q + eps * v, v), cm.evaluate(q - eps * v, v)
        assert np.abs(t.Hdot - (tp.H - tm.H) / (2 * eps)).max() < 1e-6
        assert np.abs(t.Ldot - (tp.L - tm.L) / (2 * eps)).max() < 1e-6 * max(1, np.abs(t.L).max())
        assert np.abs(t.J1dot - (tp.J1 - tm.J1) / (2 * eps)).max() < 1e-6


def test_partition_coordinates_are_true_coordinates(rng):
    """With the partition option the independent velocities are the chosen entries of v."""
    cm = constrained("paper")
    q, _ = random_state(cm.robot, rng)
    v = _on_manifold(cm, q, rng)
    t = cm.evaluate(q, v)
    assert np.allclose(t.eta_dot, v[cm.ind]) and np.allclose(t.H @ t.eta_dot, v)
    assert cm.independent == ["base_y", "base_theta", "arm_joint1", "arm_joint2"]
    assert cm.dependent == ["arm_joint2"] and cm.motion == ["base_y", "base_theta", "arm_joint1"]


def test_reduced_form_agrees_with_kkt(robot_name, rng):
    """On both manifolds, the KKT solve and the reduced (M_L, C_L, G_L, Z) form give the same
    qdd, and lambda_h from the KKT solve equals Z (Cbar zeta_dot + G1 + d1 - u)."""
    cm = constrained(robot_name)
    r = cm.robot
    for _ in range(3):
        q, _ = random_state(r, rng)
        v = _on_manifold(cm, q, rng)
        tau = rng.uniform(-5, 5, len(r.actuated_joints))
        d = rng.uniform(-1, 1, r.nv)
        kkt = cm.forward_dynamics(q, v, tau, d)
        red = cm.reduced_forward_dynamics(q, v, tau, d)
        assert np.allclose(kkt.lambda_h, red.lambda_h, rtol=1e-8, atol=1e-8)
        assert np.allclose(kkt.qdd, red.qdd, atol=1e-8 * max(1, np.abs(kkt.qdd).max()))
        t = cm.evaluate(q, v)
        assert np.abs(t.A @ kkt.qdd + t.Adot_v).max() < 1e-9
        assert np.abs(t.J @ kkt.qdd + t.Jdot_v).max() < 1e-9


def test_reduced_inertia_positive_and_skew(robot_name, rng):
    """M_L is positive definite and Mdot_L - 2 C_L is skew-symmetric (Mdot_L by differences
    along a velocity on the manifolds)."""
    cm = constrained(robot_name)
    r = cm.robot
    q, _ = random_state(r, rng)
    v = _on_manifold(cm, q, rng)
    t = cm.evaluate(q, v)
    assert np.linalg.eigvalsh(t.M_L).min() > 0
    eps = 1e-6
    MLd = (cm.evaluate(q + eps * v, v).M_L - cm.evaluate(q - eps * v, v).M_L) / (2 * eps)
    S = MLd - 2 * t.C_L
    assert np.abs(S + S.T).max() < 1e-5 * max(1, np.abs(MLd).max())


def test_z_and_b1_shapes(robot_name):
    """Z is k x p with Z J1^T = I, B1 = H^T B is p x m, and for these robots B1 is square and
    invertible."""
    cm = constrained(robot_name)
    t = cm.evaluate(cm.robot.q_home, np.zeros(cm.n))
    assert t.Z.shape == (1, cm.p) and t.B1.shape == (cm.p, len(cm.robot.actuated_joints))
    assert np.linalg.matrix_rank(t.B1) == cm.p
    assert np.allclose(t.Z @ t.J1.T, np.eye(1), atol=1e-10)


def test_singular_wheel_partition_names_coordinate():
    """For the paper robot, heading theta = 90 deg makes x' undetermined by the lateral
    constraint: the error names base_x and gives the condition number."""
    cm = constrained("paper")
    q = np.zeros(cm.n)
    q[2] = np.pi / 2
    with pytest.raises(SingularPartitionError) as e:
        cm.evaluate(q, np.zeros(cm.n))
    assert "base_x" in str(e.value) and e.value.condition > 1e6


def test_singular_contact_partition():
    """A dependent joint that does not move the contact along the normal is refused."""
    r = get_robot("paper")
    cm = ConstrainedModel(r, PlaneContact(r, "tip", (0, 0, 1), 0.7), dependent=["arm_joint1"])
    with pytest.raises(SingularPartitionError, match="arm_joint1"):
        cm.evaluate(np.array([0, 2, 0.6, 0.5, -0.5, 0, 0]), np.zeros(7))


def test_dependent_must_be_independent_coordinate():
    r = get_robot("paper")
    with pytest.raises(ConstraintError, match="wheel-dependent"):
        ConstrainedModel(r, PlaneContact(r, "tip", (0, 0, 1), 0.7), dependent=["base_x"])


def test_kkt_step_without_the_contact_rows(robot_name, rng):
    """kkt_step(contact=False) (a unilateral contact in free flight) solves the wheels-only
    system [[M, -A^T], [A, 0]] [qdd; lambda_n] = [B tau - nle - d; -Adot v - a A v], assembled
    here from the model's own terms and solved densely, and still reports h and J v."""
    cm = constrained(robot_name)
    r = cm.robot
    n, l = cm.n, cm.l
    for project in (False, True):
        q, v = random_state(r, rng)
        tau = rng.uniform(-5, 5, len(r.actuated_joints))
        d = rng.uniform(-1, 1, n)
        a = 20.0
        s = cm.kkt_step(q, v, tau, d, a, project=project, contact=False)
        assert s.lambda_h.shape == (0,) and s.lambda_n.shape == (l,)
        if project:  # projected onto A v = 0 only: the contact's J v is left as it is
            assert np.abs(s.A @ s.v).max() < 1e-10
            assert np.abs(s.Jv).max() > 1e-6
        else:
            np.testing.assert_array_equal(s.v, v)
        t = cm.evaluate(q, s.v)
        K = np.zeros((n + l, n + l))
        K[:n, :n], K[n:, :n], K[:n, n:] = t.M, t.A, -t.A.T
        nle = t.C @ s.v + t.G
        rhs = np.concatenate([cm.B @ tau - nle - d, -t.Adot_v - a * t.A @ s.v])
        x = np.linalg.solve(K, rhs)
        scale = max(1.0, np.abs(x).max())
        np.testing.assert_allclose(s.qdd, x[:n], atol=1e-9 * scale)
        np.testing.assert_allclose(s.lambda_n, x[n:], atol=1e-9 * scale)
        np.testing.assert_allclose(s.h, t.h, atol=1e-12)
        np.testing.assert_allclose(s.Jv, t.J @ s.v, atol=1e-12)
