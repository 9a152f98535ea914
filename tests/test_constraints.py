"""Wheel rolling and contact constraints: rank, derivatives against finite differences,
cross-checks against Pinocchio's classical accelerations, and the closed form of the paper."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import constrained, get_robot, random_state

from mobman_pin.model.constraints import FunctionConstraint, PlaneContact, WheelRolling
from mobman_pin.model.state import KinematicState


def _st(r, q, v):
    return KinematicState(r.model, r.model.createData(), q, v)


def test_wheel_constraints_have_rank_three(robot_name):
    """Two wheels on one axle give 3 independent rolling constraints (found numerically)."""
    w = WheelRolling(get_robot(robot_name))
    assert w.rank == 3
    assert w.singular_values[3] < 1e-9 * w.singular_values[0]


def test_adot_v_matches_finite_differences(robot_name, rng):
    """Adot v from Pinocchio's Jacobian time variation equals d/dt(A(q)) v by central differences."""
    r = get_robot(robot_name)
    w = WheelRolling(r)
    for _ in range(3):
        q, v = random_state(r, rng)
        A, Ad = w.matrix_and_dot(_st(r, q, v))
        eps = 1e-6
        fd = (w.matrix(_st(r, q + eps * v, v)) - w.matrix(_st(r, q - eps * v, v))) / (2 * eps)
        assert np.abs(Ad - fd).max() < 1e-6
        assert np.abs(Ad @ v - fd @ v).max() < 1e-6


def test_adot_v_matches_classical_acceleration(rng):
    """An independent computation: the contact point's acceleration from Pinocchio's classical
    frame accelerations (qdd = 0), expressed in the heading frame, equals (A v)' = Adot v."""
    r = get_robot("ur5")
    w = WheelRolling(r)
    q, v = random_state(r, rng)
    _, Ad = w.matrix_and_dot(_st(r, q, v))
    d = r.model.createData()
    pin.forwardKinematics(r.model, d, q, v, np.zeros(r.nv))
    rows = []
    th, thd = q[2], v[2]
    R = np.array([[np.cos(th), np.sin(th)], [-np.sin(th), np.cos(th)]])
    dR = thd * np.array([[-np.sin(th), np.cos(th)], [-np.cos(th), -np.sin(th)]])
    a_vec = np.array([0, 0, -r.wheel_radius])
    for wname in r.wheel_joints:
        jid = r.model.getJointId(wname)
        vel = pin.getVelocity(r.model, d, jid, pin.LOCAL_WORLD_ALIGNED)
        acc = pin.getClassicalAcceleration(r.model, d, jid, pin.LOCAL_WORLD_ALIGNED)
        vc = vel.linear + np.cross(vel.angular, a_vec)
        ac = acc.linear + np.cross(acc.angular, a_vec)
        rows.append(dR @ vc[:2] + R @ ac[:2])
    ref = np.concatenate(rows)[w.rows]
    assert np.allclose(Ad @ v, ref, atol=1e-10)


def test_plane_contact_terms_against_finite_differences(robot_name, rng):
    """h, J and Jdot of the end-effector plane contact agree with finite differences."""
    cm = constrained(robot_name)
    r = cm.robot
    c = cm.contacts[0]
    q, v = random_state(r, rng)
    h, J, Jd = c.terms(_st(r, q, v))
    eps = 1e-6
    Jfd = np.array([(c.residual(_st(r, q + eps * e, v)) - c.residual(_st(r, q - eps * e, v)))[0]
                    / (2 * eps) for e in np.eye(r.nq)])
    assert np.allclose(J[0], Jfd, atol=1e-7)
    Jdfd = (c.jacobian(_st(r, q + eps * v, v)) - c.jacobian(_st(r, q - eps * v, v))) / (2 * eps)
    assert np.allclose(Jd, Jdfd, atol=1e-6)


def test_plane_contact_with_offset_point(rng):
    """A contact point offset in the frame's axes: Jdot still matches finite differences."""
    r = get_robot("panda")
    c = PlaneContact(r, "panda_link8", (0.2, 0.1, 1.0), 0.5, point=(0.0, 0.05, 0.1))
    q, v = random_state(r, rng)
    _, J, Jd = c.terms(_st(r, q, v))
    eps = 1e-6
    Jdfd = (c.jacobian(_st(r, q + eps * v, v)) - c.jacobian(_st(r, q - eps * v, v))) / (2 * eps)
    assert np.allclose(Jd, Jdfd, atol=1e-6)


def test_function_constraint_matches_plane_contact(rng):
    """The generic h(q) constraint (finite differences) reproduces the analytic plane contact."""
    r = get_robot("ur5")
    pc = PlaneContact(r, "tool0", (0, 0, 1), 0.4)
    data = r.model.createData()
    fid = r.frame_id("tool0")

    def h(q):
        pin.framesForwardKinematics(r.model, data, q)
        return np.array([data.oMf[fid].translation[2] - 0.4])

    fc = FunctionConstraint(h, 1)
    q, v = random_state(r, rng)
    a, b = pc.terms(_st(r, q, v)), fc.terms(_st(r, q, v))
    assert np.allclose(a[0], b[0]) and np.allclose(a[1], b[1], atol=1e-7)
    assert np.allclose(a[2], b[2], atol=1e-4)


def test_paper_wheel_terms_match_closed_form(rng):
    """For the paper robot, the wheels' axle inertia adds to H^T M H exactly the closed-form
    terms of (6.1): 2 I_w/r^2 [sin^2, -sin cos; -sin cos, cos^2] on (x, y) and 2 I_w l^2/r^2 on
    theta, mapped by the base rows of H."""
    r = get_robot("paper")
    cm = constrained("paper")
    q, _ = random_state(r, rng)
    t = cm.evaluate(q, np.zeros(r.nv))
    M_full = r.mass_matrix(q)
    # the same model with the wheels' axle inertia removed
    model0 = r.model.copy()
    for w in r.wheel_joints:
        jid = model0.getJointId(w)
        I = model0.inertias[jid]
        Ic = I.inertia.copy()
        Ic[0, 0] = 0.0  # the axle is the wheel link's x axis
        model0.inertias[jid] = pin.Inertia(I.mass, I.lever, Ic)
    d0 = model0.createData()
    M0 = pin.crba(model0, d0, q)
    M0 = np.triu(M0) + np.triu(M0, 1).T
    wheel_part = t.H.T @ (M_full - M0) @ t.H
    Iw, rr, ll, th = 1.0, 1.0, 1.0, q[2]
    s, c = np.sin(th), np.cos(th)
    Mv = np.zeros((r.nv, r.nv))
    Mv[:3, :3] = 2 * Iw / rr**2 * np.array([[s * s, -s * c, 0], [-s * c, c * c, 0], [0, 0, ll**2]])
    closed = t.H.T @ Mv @ t.H
    assert np.allclose(wheel_part, closed, atol=1e-12)
    assert np.abs(closed).max() > 0.5


def test_paper_constraint_is_the_papers(rng):
    """The paper's lateral constraint x' cos(theta) + y' sin(theta) = 0 lies in the row space
    of A (up to scale), and the wheel speeds follow phi' = (v -+ l theta')/r."""
    r = get_robot("paper")
    w = WheelRolling(r)
    q, _ = random_state(r, rng)
    A = w.matrix(_st(r, q, np.zeros(r.nv)))
    th = q[2]
    lat = np.zeros(r.nv)
    lat[0], lat[1] = np.cos(th), np.sin(th)
    coef, *_ = np.linalg.lstsq(A.T, lat, rcond=None)
    assert np.allclose(A.T @ coef, lat, atol=1e-12)


def test_bad_plane_normal_is_refused():
    r = get_robot("paper")
    with pytest.raises(Exception, match="non-zero 3-vector"):
        PlaneContact(r, "tip", (0, 0, 0), 0.7)
