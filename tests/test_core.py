"""The simulation core (issue 10): the current loops and their implicit step, the logged voltage
and the electrical energy balance, motor passivity, the order of accuracy, the projection
before the dynamics, the controllers' refusal of the orthonormal null space, state objects
that do not alias, and controllers composed from laws or named from outside the package."""

from __future__ import annotations

import dataclasses
import logging
import math
import textwrap
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from mobman_pin.control import (
    Controller,
    CurrentLoop,
    PICurrentLoop,
    RobustCurrentLoop,
    VoltageOutput,
    solve_robust_error,
)
from mobman_pin.controllers import CONTROLLERS
from mobman_pin.exceptions import (
    ControllerError,
    CurrentLoopError,
    GainError,
    ScenarioError,
    StaleStateError,
)
from mobman_pin.model.constraints import PlaneContact
from mobman_pin.model.initial import consistent_initial_state
from mobman_pin.model.projections import ConstrainedModel
from mobman_pin.plant.motors import MotorParameters
from mobman_pin.plant.plant import Plant
from mobman_pin.scenarios import load_scenario, parse_scenario
from mobman_pin.scenarios.controller_loader import make_controller
from mobman_pin.scenarios.runner import build, run_scenario
from mobman_pin.sim.loop import simulate

_log = logging.getLogger(__name__)  # shown with pytest's captured output (-rA, failures)

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(PAPER)


@pytest.fixture(scope="module")
def setup(scenario):
    return build(scenario)


# -- 1. the implicit robust current solve ---------------------------------------------------------


def _old_newton(b, D, mu, delta):
    """Version 0.1's vector Newton for unequal D (kept here to show the failure it had)."""
    b2 = b * b
    s = 0.0
    for _ in range(60):
        phi = sum(m * m / (s * m + delta) for m in mu)
        dphi = -sum(m**3 / (s * m + delta) ** 2 for m in mu)
        den = D + phi
        g = math.sqrt(float(np.sum(b2 / (den * den))))
        F = g - s
        if abs(F) <= 1e-13 * (1.0 + g):
            break
        dg = -float(np.sum(b2 / (den * den * den))) * dphi / g if g > 0 else 0.0
        s_new = s - F / (dg - 1.0)
        s = s_new if s_new >= 0.0 else 0.5 * s
    phi = sum(m * m / (s * m + delta) for m in mu)
    return b / (D + phi)


def _residual(e, b, D, mu, delta):
    s = float(np.linalg.norm(e))
    return np.linalg.norm((D + np.sum(mu**2 / (s * mu + delta))) * e - b) / np.linalg.norm(b)


def test_robust_solve_converges_for_random_per_motor_drives():
    """Drive-like random cases with per-motor L_a/h + R_a + K_d: the bracketed solve meets
    the equation to 1e-12 relative in every case, where version 0.1's Newton missed many
    (it stalled at s = 0 and returned the linearized answer)."""
    rng = np.random.default_rng(7)
    worst, old_bad = 0.0, 0
    for _ in range(2000):
        m = int(rng.integers(2, 8))
        D = rng.uniform(5.0, 5e3, m) * rng.choice([1.0, 10.0, 100.0], m)
        b = rng.normal(0, 1, m) * 10 ** rng.uniform(-3, 2)
        mu = rng.uniform(0, 1, 3) * 10 ** rng.uniform(-2, 2, 3)
        delta = 10 ** rng.uniform(-3, -1)
        e, s = solve_robust_error(b, D, mu, delta)
        assert s == pytest.approx(np.linalg.norm(e), rel=1e-12, abs=1e-300)
        worst = max(worst, _residual(e, b, D, mu, delta))
        old_bad += _residual(_old_newton(b, D, mu, delta), b, D, mu, delta) > 1e-6
    assert worst < 1e-12
    assert old_bad > 20  # the old iteration failed on a sizeable share of these cases
    _log.info(f"robust solve: worst relative residual {worst:.2e}; old Newton failed {old_bad}/2000")


def test_robust_solve_warm_start_and_errors():
    """A warm start gives the same root; non-finite input is a clear CurrentLoopError."""
    b, D, mu = np.array([1.0, -2.0, 0.5]), np.array([20.0, 3000.0, 50.0]), np.array([3.0, 0.2])
    e1, s1 = solve_robust_error(b, D, mu, 1e-3)
    e2, s2 = solve_robust_error(b, D, mu, 1e-3, s_guess=0.9 * s1)
    np.testing.assert_allclose(e1, e2, rtol=1e-12)
    assert solve_robust_error(np.zeros(3), D, mu, 1e-3)[1] == 0.0
    with pytest.raises(CurrentLoopError, match="non-finite"):
        solve_robust_error(np.array([np.nan, 1.0, 0.0]), D, mu, 1e-3)


def test_current_loops_satisfy_their_backward_euler_equation():
    """For each shipped loop, the implicit step's result solves
    L_a (I+ - I)/h = v(I+) - R_a I+ - emf (the PI loop with its advanced integral)."""
    rng = np.random.default_rng(3)
    m = 4
    mot = MotorParameters.from_values(m, L_a=rng.uniform(1e-3, 1e-2, m), R_a=rng.uniform(1, 4, m),
                                      K_e=0.02, K_N=0.01, G_r=100.0)
    I, emf = rng.normal(0, 1, m), rng.normal(0, 2, m)
    v_ff, I_ref = rng.normal(0, 5, m), rng.normal(0, 1, m)
    h = 2.5e-4
    for loop in (VoltageOutput(v_ff), PICurrentLoop(v_ff, I_ref, 10.0, 300.0, z0=np.ones(m)),
                 RobustCurrentLoop(v_ff, I_ref, rng.uniform(5, 20, m), [2.0, 30.0, 0.5], 1e-3)):
        I_new = loop.implicit_step(I, emf, mot, h)
        res = mot.L_a * (I_new - I) / h - (loop.voltage(I_new) - mot.R_a * I_new - emf)
        assert np.abs(res).max() < 1e-9 * (1 + np.abs(v_ff).max()), type(loop).__name__


# -- 2. the logged voltage is the voltage applied: the electrical energy balance ----------------


def test_logged_voltage_closes_the_electrical_energy_balance(scenario):
    """Over 0.3 s of the paper run (robust law, log_every = 1): the loop's per-motor ledger
    (info["energy"], accumulated exactly over every electrical substep) closes to 1e-9 of each
    motor's largest term; and each term recomputed from the log alone, the input
    sum h v_k (I_k + I_k+1)/2 with v_k the logged step mean, the resistive loss (trapezoid),
    the magnetic change 1/2 L (I_end^2 - I_0^2) and the back-EMF work sum h K_e omega_k
    (I_k + I_k+1)/2, agrees with the loop's to 1 % of the motor's largest term (measured
    0.19 % at most), so the logged voltage is the one applied. Version 0.1 logged the law at
    the pre-step current (a 47 V peak on the force motor where 8.7 V were applied). The test
    this replaces compared the log's own balance with the backward-Euler armature, which
    dissipated energy numerically (2.4 % on arm_joint1 over 3 s): the trapezoid's sampling
    error happened to offset that loss; now the log's own balance closes to 0.26 % over 0.3 s
    (tests/test_energy.py holds the 3 s runs on both engines)."""
    sc = scenario.replace(simulation=scenario.simulation.replace(
                                                                      log_every=1))
    res, _, _ = run_scenario(sc, progress=False, duration=0.3)
    setup = build(sc)
    mot = setup.plant.motors
    idx = setup.robot.joint_indices(setup.robot.actuated_joints)
    t, I, V, v = res["t"], res["I"], res["voltage"], res["v"]
    h = np.diff(t)[:, None]
    Im = 0.5 * (I[1:] + I[:-1])
    E_in = np.sum(h * V[:-1] * Im, axis=0)
    E_R = np.sum(h * mot.R_a * 0.5 * (I[1:] ** 2 + I[:-1] ** 2), axis=0)
    E_L = 0.5 * mot.L_a * (I[-1] ** 2 - I[0] ** 2)
    omega = mot.G_r * v[:-1][:, idx]
    E_emf = np.sum(h * mot.K_e * omega * Im, axis=0)
    led = res.info["energy"]["motors"]
    L = np.array([[d[k] for d in led.values()]
                  for k in ("input_J", "resistive_J", "magnetic_J", "back_emf_J")])
    big = np.abs(L).max(axis=0)
    assert np.all(np.abs(L[0] - L[1:].sum(axis=0)) <= 1e-9 * big)
    dev = np.abs(np.stack([E_in, E_R, E_L, E_emf]) - L) / big
    assert np.all(dev <= 0.01), dev
    gap = E_in - (E_R + E_L + E_emf)
    _log.info(f"log vs ledger / largest: {np.round(dev.max(axis=0), 5)}; "
              f"log's own gap / largest: {np.round(gap / big, 5)}")


# -- 3. motor passivity -------------------------------------------------------------------------


class ZeroVoltage(Controller):
    """Applies 0 V on every motor."""

    name = "zero"

    def update(self, meas, ref):
        return VoltageOutput(np.zeros(self.nominal.n_motors))


def test_motor_with_equal_constants_is_passive(setup):
    """With K_e = K_N (power in = power out of the electromechanical conversion), zero voltage,
    no disturbance: the total energy (kinetic + gravity + magnetic 1/2 L I^2) never increases
    over 0.5 s from a moving start with currents flowing (tolerance 1e-7 of the initial energy
    per step, the integrator's error), and it decreases overall."""
    true = setup.plant
    mot = dataclasses.replace(true.motors, K_e=true.motors.K_N)
    plant = Plant(true.model, mot, None, true.baumgarte)
    model = true.model
    q0, v0 = consistent_initial_state(model, setup.q0, np.array([0.3, -0.4, 0.8]))
    I0 = np.linspace(-1.0, 1.0, mot.n_motors)
    res = simulate(plant, ZeroVoltage(), setup.nominal, setup.reference, q0, v0, 0.5,
                   dt_sim=2.5e-4, dt_control=5e-4, I0=I0, progress=False)
    assert res.error is None
    pm, data = model.model, model.model.createData()
    E = np.array([pin.computeKineticEnergy(pm, data, q, v) + pin.computePotentialEnergy(pm, data, q)
                  + 0.5 * float(np.sum(mot.L_a * i**2))
                  for q, v, i in zip(res["q"], res["v"], res["I"], strict=True)])
    assert np.diff(E).max() < 1e-7 * abs(E[0])
    assert E[-1] < E[0]


# -- 4. order of accuracy -------------------------------------------------------------------------


def test_order_of_accuracy_is_one(scenario):
    """Paper scenario, 0.1 s, controller fixed at 0.5 ms, dt_sim = 0.5 ms / {1, 2, 4}, against
    0.5 ms / 16: the final-state error halves with the step (first order: the voltage comes
    from the backward-Euler step with the loop inside and the back-EMF is held over the step).
    Measured ratios 2.24 and 2.57 with the exact armature substeps of issue 23 (1.97 and 2.14
    with the backward-Euler armature before); a pure first-order error against the h/16
    reference gives 2.14 and 2.33, a second-order one 4.06 and 4.2."""
    finals = {}
    for sub in (1, 2, 4, 16):
        res, _, _ = run_scenario(scenario, progress=False, duration=0.1, substeps=sub)
        finals[sub] = np.concatenate([res["q"][-1], res["v"][-1], res["I"][-1]])
    err = [np.abs(finals[s] - finals[16]).max() for s in (1, 2, 4)]
    r1, r2 = err[0] / err[1], err[1] / err[2]
    _log.info(f"order: errors {err}, ratios {r1:.3f} {r2:.3f}")
    # with the s/16 reference the last ratio is biased up by its own error: 2 * (1 - 1/4)/(1 - 1/8)
    assert 1.6 < r1 < 2.6 and 1.6 < r2 < 3.2


# -- 5. projection before the dynamics --------------------------------------------------------------


def test_step_projects_v_before_the_dynamics(setup):
    """Plant.step with an off-manifold velocity computes qdd and lambda_h at the projected v:
    the same as the KKT forward dynamics evaluated at that projected v."""
    plant = setup.plant
    rng = np.random.default_rng(0)
    v_bad = setup.v0 + 1e-3 * rng.normal(size=setup.v0.size)
    I = np.linspace(-0.5, 0.5, plant.motors.n_motors)
    st = plant.step(setup.q0, v_bad, I, 0.3, project=True)
    assert np.abs(st.Av).max() < 1e-13 and np.abs(st.Jv).max() < 1e-13
    d = plant.disturbance(0.3) if plant.disturbance else None
    fd = plant.model.forward_dynamics(setup.q0, st.v, plant.torque_per_current * I, d,
                                      plant.baumgarte)
    np.testing.assert_allclose(st.qdd, fd.qdd, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(st.lambda_h, fd.lambda_h, rtol=1e-12)
    raw = plant.model.forward_dynamics(setup.q0, v_bad, plant.torque_per_current * I, d,
                                       plant.baumgarte)
    assert np.abs(raw.qdd - st.qdd).max() > 1e-6  # it matters
    # acceleration_change is the KKT solution's linear response to the currents
    dI = rng.normal(size=I.size)
    st2 = plant.step(setup.q0, st.v, I + dI, 0.3, project=False)
    np.testing.assert_allclose(st.qdd + st.acceleration_change(dI), st2.qdd, atol=1e-10)


# -- 6. the orthonormal null space and the controllers ----------------------------------------


def test_controllers_refuse_the_orthonormal_null_space(setup):
    robot = setup.robot
    model = ConstrainedModel(robot, PlaneContact(robot, "tip", (0, 0, 1), 0.7),
                             null_space="orthonormal")
    nominal = dataclasses.replace(setup.nominal, model=model)
    for name in ("robust", "pd"):
        with pytest.raises(ControllerError, match="partition"):
            make_controller(name).reset(nominal)


# -- 7. states do not alias -----------------------------------------------------------------------


def test_states_do_not_alias_one_pinocchio_data(setup):
    """Terms taken from one evaluation stay as they were after another evaluation; a state read
    after its data was reused raises instead of returning the later state's frames."""
    model = setup.plant.model
    q1 = setup.q0
    q2 = q1.copy()
    q2[0] += 0.5
    st1 = model.state(q1, np.zeros(model.n))
    p1 = model.contacts[0].position(st1).copy()
    t1 = model.evaluate(q1, np.zeros(model.n))
    J1 = t1.J.copy()
    model.evaluate(q2, np.zeros(model.n))
    np.testing.assert_array_equal(t1.J, J1)
    assert not st1.valid
    with pytest.raises(StaleStateError):
        model.contacts[0].position(st1)
    st3 = model.state(q1, np.zeros(model.n))
    np.testing.assert_allclose(model.contacts[0].position(st3), p1)


# -- 8. initial velocities of non-motion joints -------------------------------------------------


def test_initial_velocity_of_a_dependent_joint_is_refused():
    text = PAPER.read_text()
    text = text.replace("arm_joint1 = 0.5 }", "arm_joint1 = 0.5 }\nvelocity = { arm_joint2 = 0.3 }",
                        1)
    assert "velocity = { arm_joint2 = 0.3 }" in text
    sc = parse_scenario(text, path=PAPER)
    with pytest.raises(ScenarioError, match="arm_joint2.*motion coordinates"):
        build(sc)


# -- structure: laws, registry, user controllers ----------------------------------------------


def test_unknown_gain_lists_the_known_ones():
    with pytest.raises(ScenarioError, match=r"controller\.gains\.Kp: .*did you mean 'K_p'"):
        make_controller("robust", {"Kp": 1.0})
    with pytest.raises(ScenarioError, match="K_pp"):  # pd does not take computed-torque gains
        make_controller("pd", {"K_pp": 1.0})
    with pytest.raises(GainError, match="K_pp"):  # called directly: the laws' own check
        CONTROLLERS["pd"](K_pp=1.0)
    # a sibling's gain is accepted (one scenario's gains serve the comparison)
    make_controller("computed_torque", {"c": [1, 1, 1, 1, 1]})


def test_pi_current_loop_keeps_its_integral_across_updates(setup):
    """The drive with loop "pi" hands the integral of one update's loop to the next."""
    ctrl = make_controller("nonrobust", {"K_iI": 50.0}, {"current_loop": "pi"})
    res = simulate(setup.plant, ctrl, setup.nominal, setup.reference, setup.q0, setup.v0, 0.05,
                   dt_sim=5e-4, dt_control=5e-4, progress=False)
    assert res.error is None and res.info["current_loop"] == "PICurrentLoop"
    assert ctrl.drive._pi is not None and np.abs(ctrl.drive._pi.z).max() > 0


def _write_user_controller(folder: Path) -> Path:
    code = '''
        import numpy as np
        from mobman_pin.control import Controller, CurrentLoop


        class HalfVoltageLoop(CurrentLoop):
            """A user's loop: v = v_ff - K (I - I_ref), with its own implicit step."""

            def __init__(self, v_ff, I_ref, K):
                super().__init__()
                self.v_ff, self.I_ref, self.K = v_ff, I_ref, K

            def voltage(self, I):
                return self.v_ff - self.K * (I - self.I_ref)

            def implicit_step(self, I, emf, motors, h):
                La_h = motors.L_a / h
                b = self.v_ff - motors.R_a * self.I_ref - emf + La_h * (I - self.I_ref)
                return self.I_ref + b / (La_h + motors.R_a + self.K)


        class HoldCurrents(Controller):
            """Holds zero currents with a P loop of gain K (gains: K)."""

            name = "hold_currents"
            calls = 0

            def __init__(self, K=5.0):
                self.K = float(K)

            def update(self, meas, ref):
                type(self).calls += 1
                m = self.nominal.n_motors
                return HalfVoltageLoop(np.zeros(m), np.zeros(m), self.K)


        class BadLength(Controller):
            def update(self, meas, ref):
                return HalfVoltageLoop(np.zeros(2), np.zeros(2), 1.0)
    '''
    path = folder / "my_controller.py"
    path.write_text(textwrap.dedent(code))
    return path


def test_user_controller_from_a_file_runs_by_name(tmp_path):
    """A controller class in a file outside the package, named in a scenario file as
    "my_controller.py:HoldCurrents" (relative to the scenario), runs through `mobman simulate`
    with its own current loop; a wrong output length is a clear error naming the controller."""
    from mobman_pin.cli.main import main
    from mobman_pin.results import load

    _write_user_controller(tmp_path)
    text = PAPER.read_text()
    start = text.index("[controller]")
    end = text.index("[plant.true]")
    text = (text[:start] + '[controller]\nname = "my_controller.py:HoldCurrents"\n\n'
            '[controller.gains]\nK = 8.0\n\n' + text[end:])
    text = text.replace('urdf = "../urdf/', f'urdf = "{ROOT}/urdf/')
    path = tmp_path / "user.toml"
    path.write_text(text)
    assert main(["simulate", str(path), "--out", str(tmp_path / "run"), "--duration", "0.05",
                 "--quiet"]) == 0
    run = load(tmp_path / "run")
    assert run.summary["info"]["current_loop"] == "HalfVoltageLoop"
    assert np.abs(run["I_ref"]).max() == 0.0
    sc = load_scenario(path)
    sc = sc.replace(controller=sc.controller.replace(name="my_controller.py:BadLength", gains={}))
    with pytest.raises(ControllerError, match="BadLength|2 voltages for 6 motors"):
        run_scenario(sc, progress=False, duration=0.01)


def test_unknown_controller_name_says_how_to_name_your_own():
    with pytest.raises(ScenarioError, match="package.module:Class"):
        make_controller("no_such_controller")
    with pytest.raises(ScenarioError, match="no file"):
        make_controller("nowhere.py:X", base_dir="/tmp")


def test_command_is_checked(setup):
    class NaNVoltage(Controller):
        name = "nan_voltage"

        def update(self, meas, ref):
            return VoltageOutput(np.full(self.nominal.n_motors, np.nan))

    class NotALoop(Controller):
        name = "not_a_loop"

        def update(self, meas, ref):
            return np.zeros(self.nominal.n_motors)

    for ctrl, msg in ((NaNVoltage(), "nan_voltage.*non-finite"), (NotALoop(), "not a CurrentLoop")):
        with pytest.raises(ControllerError, match=msg):
            simulate(setup.plant, ctrl, setup.nominal, setup.reference, setup.q0, setup.v0,
                     0.01, dt_sim=5e-4, dt_control=5e-4, progress=False)


def test_current_loop_is_abstract():
    with pytest.raises(TypeError):
        CurrentLoop()  # type: ignore[abstract]
