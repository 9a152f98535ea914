"""Tests of the DC-motor bank (mobman_pin.plant.motors)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mobman_pin.exceptions import MobmanError, MotorParameterError
from mobman_pin.plant.motors import MotorBank, MotorParameters


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240611)


@pytest.fixture
def motors(rng: np.random.Generator) -> MotorParameters:
    """Four motors with different parameters, so that per-motor mixing would show."""
    m = 4
    return MotorParameters(
        L_a=rng.uniform(0.002, 0.01, m),
        R_a=rng.uniform(1.0, 4.0, m),
        K_e=rng.uniform(0.01, 0.05, m),
        K_N=rng.uniform(0.05, 0.2, m),
        G_r=rng.uniform(20.0, 150.0, m),
    )


def test_paper_values():
    """The paper's motor: L_a = 5 mH, R_a = 2.5 Ω, K_e = 0.02, K_N = 0.01, G_r = 100."""
    p = MotorParameters.paper(4)
    assert p.n_motors == 4
    np.testing.assert_array_equal(p.L_a, np.full(4, 0.005))
    np.testing.assert_array_equal(p.R_a, np.full(4, 2.5))
    np.testing.assert_array_equal(p.K_e, np.full(4, 0.02))
    np.testing.assert_array_equal(p.K_N, np.full(4, 0.01))
    np.testing.assert_array_equal(p.G_r, np.full(4, 100.0))
    assert p.v_max is None


def test_electrical_poles_of_the_paper():
    """The open-loop pole is 500 1/s and 2500 1/s with the current feedback K_d = 10."""
    p = MotorParameters.paper(2)
    np.testing.assert_allclose(p.electrical_pole(), [500.0, 500.0])
    np.testing.assert_allclose(p.electrical_pole(10.0), [2500.0, 2500.0])


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"L_a": [0.005, -1.0]}, "L_a"),
        ({"R_a": [2.5, 0.0]}, "R_a"),
        ({"K_e": [0.02, np.nan]}, "K_e"),
        ({"K_N": [0.1, 0.1, 0.1]}, "K_N"),
        ({"G_r": [[100.0, 100.0]]}, "G_r"),
        ({"v_max": [12.0, -12.0]}, "v_max"),
        ({"K_N": ["a", "b"]}, "K_N"),
    ],
)
def test_invalid_parameters_are_named(kwargs, name):
    """A wrong shape or a non-positive value raises an error that names the parameter."""
    values = {"L_a": [0.005] * 2, "R_a": [2.5] * 2, "K_e": [0.02] * 2, "K_N": [0.1] * 2,
              "G_r": [100.0] * 2}
    values.update(kwargs)
    with pytest.raises(MotorParameterError) as info:
        MotorParameters(**values)
    assert info.value.name == name
    assert name in str(info.value)
    assert isinstance(info.value, MobmanError)


def test_from_values_broadcasts_and_checks_length():
    """One number applies to every motor; a list must have one entry per motor."""
    p = MotorParameters.from_values(3, L_a=0.005, R_a=[1.0, 2.0, 3.0], K_e=0.02, K_N=0.1,
                                    G_r=50, v_max=24.0)
    np.testing.assert_array_equal(p.R_a, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(p.G_r, [50.0, 50.0, 50.0])
    np.testing.assert_array_equal(p.v_max, [24.0] * 3)
    with pytest.raises(MotorParameterError, match="R_a"):
        MotorParameters.from_values(3, L_a=0.005, R_a=[1.0, 2.0], K_e=0.02, K_N=0.1, G_r=50)
    with pytest.raises(MotorParameterError, match="number of motors"):
        MotorParameters.paper(0)


def test_frozen_and_read_only(motors: MotorParameters):
    """Fields cannot be reassigned and the arrays cannot be written in place."""
    with pytest.raises(dataclasses.FrozenInstanceError):
        motors.L_a = np.ones(4)  # type: ignore[misc]
    with pytest.raises(ValueError):
        motors.R_a[0] = 1.0


def test_scaled(motors: MotorParameters):
    """scaled(f) scales L_a, R_a, K_e, K_N but not G_r; per-field factors override f."""
    s = motors.scaled(0.8)
    for name in ("L_a", "R_a", "K_e", "K_N"):
        np.testing.assert_allclose(getattr(s, name), 0.8 * getattr(motors, name))
    np.testing.assert_array_equal(s.G_r, motors.G_r)
    t = motors.scaled(0.8, R_a=1.5, G_r=2.0)
    np.testing.assert_allclose(t.R_a, 1.5 * motors.R_a)
    np.testing.assert_allclose(t.L_a, 0.8 * motors.L_a)
    np.testing.assert_allclose(t.G_r, 2.0 * motors.G_r)
    only = motors.scaled(K_e=[1.0, 2.0, 3.0, 4.0])
    np.testing.assert_allclose(only.K_e, motors.K_e * [1.0, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(only.L_a, motors.L_a)
    with pytest.raises(MotorParameterError, match="scale of L_a"):
        motors.scaled(-1.0)
    assert motors.scaled(1.0) == motors
    assert s != motors


def _integrate(p: MotorParameters, I0, v, omega, h):
    sol = solve_ivp(lambda _t, I: p.current_derivative(I, v, omega), (0.0, h), I0,
                    method="Radau", rtol=1e-11, atol=1e-13, dense_output=True)
    assert sol.success
    return sol


def test_exact_step_matches_ode_solution(motors: MotorParameters, rng: np.random.Generator):
    """step_current equals a tight stiff ODE solution of L_a İ = v − R_a I − K_e ω."""
    I0 = rng.normal(0.0, 3.0, 4)
    v = rng.normal(0.0, 20.0, 4)
    omega = rng.normal(0.0, 100.0, 4)
    for h in (1e-5, 1e-4, 1e-3, 2e-2):
        ref = _integrate(motors, I0, v, omega, h).y[:, -1]
        np.testing.assert_allclose(motors.step_current(I0, v, omega, h), ref, rtol=1e-8,
                                   atol=1e-9)


def test_exact_step_composes_and_settles(motors: MotorParameters, rng: np.random.Generator):
    """Two steps h1, h2 equal one step h1 + h2; a long step reaches I∞ = (v − K_e ω)/R_a."""
    I0, v, omega = rng.normal(size=4), rng.normal(size=4) * 10, rng.normal(size=4) * 50
    two = motors.step_current(motors.step_current(I0, v, omega, 3e-4), v, omega, 7e-4)
    one = motors.step_current(I0, v, omega, 1e-3)
    np.testing.assert_allclose(two, one, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(motors.step_current(I0, v, omega, 10.0),
                               (v - motors.K_e * omega) / motors.R_a, rtol=1e-12)
    np.testing.assert_array_equal(motors.step_current(I0, v, omega, 0.0), I0)


def test_exact_step_slope_is_the_current_derivative(motors: MotorParameters,
                                                    rng: np.random.Generator):
    """The step's slope at h = 0 (central finite difference) is current_derivative."""
    I0, v, omega = rng.normal(size=4), rng.normal(size=4) * 10, rng.normal(size=4) * 50
    eps = 1e-8
    # the exact solution extends to negative h, so a central difference is valid
    fd = (motors.step_current(I0, v, omega, eps) - motors.step_current(I0, v, omega, -eps)) / (
        2 * eps)
    np.testing.assert_allclose(fd, motors.current_derivative(I0, v, omega), rtol=1e-6)


def test_torque_and_its_inverse(motors: MotorParameters, rng: np.random.Generator):
    """τ = G_r K_N I, and current_for_torque inverts it."""
    I = rng.normal(size=4)
    np.testing.assert_allclose(motors.torque(I), motors.G_r * motors.K_N * I)
    np.testing.assert_allclose(motors.current_for_torque(motors.torque(I)), I)


def test_saturate():
    """Voltages beyond ±v_max are clipped and flagged; no limit leaves them alone."""
    p = MotorParameters.from_values(3, v_max=[10.0, 20.0, 30.0], **{
        "L_a": 0.005, "R_a": 2.5, "K_e": 0.02, "K_N": 0.01, "G_r": 100.0})
    v_sat, mask = p.saturate([15.0, -25.0, 5.0])
    np.testing.assert_array_equal(v_sat, [10.0, -20.0, 5.0])
    np.testing.assert_array_equal(mask, [True, True, False])
    v_free, mask_free = MotorParameters.paper(3).saturate([1e6, -1e6, 0.0])
    np.testing.assert_array_equal(v_free, [1e6, -1e6, 0.0])
    assert not mask_free.any()
    assert p.with_v_max(None).v_max is None


def test_motor_bank_selection(motors: MotorParameters, rng: np.random.Generator):
    """B selects the driven joints: ω = G_r Bᵀ q̇ and the generalized force is B τ."""
    nv = 7
    bank = MotorBank(motors, np.array([3, 4, 5, 6]), nv)
    B = bank.B
    assert B.shape == (nv, 4)
    np.testing.assert_array_equal(B.sum(axis=0), np.ones(4))
    qdot = rng.normal(size=nv)
    I = rng.normal(size=4)
    np.testing.assert_allclose(bank.motor_speed(qdot), motors.G_r * (B.T @ qdot))
    np.testing.assert_allclose(bank.generalized_force(I), B @ motors.torque(I))
    v = rng.normal(size=4)
    np.testing.assert_allclose(bank.step_current(I, v, qdot, 1e-4),
                               motors.step_current(I, v, motors.G_r * (B.T @ qdot), 1e-4))


@pytest.mark.parametrize("indices", [[0, 1, 2], [0, 1, 2, 2], [0, 1, 2, 7], [-1, 0, 1, 2]])
def test_motor_bank_rejects_bad_indices(motors: MotorParameters, indices):
    """Wrong count, duplicates and out-of-range joint indices are errors."""
    with pytest.raises(MotorParameterError, match="actuated_v_indices"):
        MotorBank(motors, np.array(indices), 7)
