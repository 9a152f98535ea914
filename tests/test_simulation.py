"""The closed-loop simulator: initial state, contact reachability, a PD run, the electrical step,
divergence handling, step-size convergence and quiet mode. Short runs; the file takes < 60 s."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import pytest

from mobman_pin.control import Controller, VoltageOutput
from mobman_pin.exceptions import SimulationDivergedError, UnreachableContactError
from mobman_pin.model.constraints import PlaneContact
from mobman_pin.model.initial import consistent_initial_state
from mobman_pin.model.projections import ConstrainedModel
from mobman_pin.plant.plant import Plant
from mobman_pin.results import load
from mobman_pin.robot import load_robot
from mobman_pin.scenarios import load_scenario
from mobman_pin.scenarios.controller_loader import make_controller
from mobman_pin.scenarios.runner import build, run_scenario

_log = logging.getLogger(__name__)  # shown with pytest's captured output (-rA, failures)

PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml"


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(PAPER)


@pytest.fixture(scope="module")
def setup(scenario):
    return build(scenario, make_controller("pd"))


@pytest.fixture(scope="module")
def pd_run(scenario):
    """The paper scenario with the PD controller (default gains) for 3 s."""
    return run_scenario(scenario, controller=make_controller("pd"), progress=False, duration=3.0)


# (a) -----------------------------------------------------------------------------------------


def test_consistent_initial_state_is_on_both_manifolds(setup):
    """q0 is on the surface (|h| < 1e-10 m) and v0 satisfies A v0 = 0 and J v0 = 0."""
    model = setup.plant.model
    q0, v0 = setup.q0, setup.v0
    st = model.state(q0, v0, dynamics=False)
    h, J, _ = model.holonomic_terms(st)
    A = model.wheels.matrix(st)
    assert np.abs(h).max() < 1e-10
    np.testing.assert_allclose(A @ v0, 0.0, atol=1e-12)
    np.testing.assert_allclose(J @ v0, 0.0, atol=1e-12)
    # the independent coordinates are the scenario's; theta2 was solved: 1 + 0.6 sin(th2) = 0.7
    i2 = setup.robot.joint_index("arm_joint2")
    assert math.sin(q0[i2]) == pytest.approx(-0.5, abs=1e-9)
    assert q0[setup.robot.joint_index("base_y")] == 2.0
    # with a non-zero initial zeta_dot, v0 is still on both manifolds and reproduces zeta_dot
    zd = np.array([0.3, -0.2, 0.5])
    q1, v1 = consistent_initial_state(model, q0, zd)
    st = model.state(q1, v1, dynamics=False)
    _, J, _ = model.holonomic_terms(st)
    np.testing.assert_allclose(model.wheels.matrix(st) @ v1, 0.0, atol=1e-12)
    np.testing.assert_allclose(J @ v1, 0.0, atol=1e-12)
    np.testing.assert_allclose(v1[model.zeta_indices], zd, atol=1e-12)


# (b) -----------------------------------------------------------------------------------------


def test_plane_out_of_reach_raises_unreachable_contact(scenario):
    """The paper's tip reaches at most 2l1 + 2l2 = 1.6 m high; a plane at z = 5 m is out of
    reach and the error says so (with the residual)."""
    robot = load_robot("paper")
    co = scenario.coordinates
    model = ConstrainedModel(robot, PlaneContact(robot, "tip", (0, 0, 1), 5.0),
                             independent=list(co.independent), dependent=list(co.dependent))
    q = robot.q_home.copy()
    for name, val in scenario.initial.position.items():
        q[robot.joint_index(name)] = val
    with pytest.raises(UnreachableContactError, match="tip") as ei:
        consistent_initial_state(model, q)
    assert "arm_joint2" in str(ei.value)


# (c) -----------------------------------------------------------------------------------------


def test_pd_run_holds_the_force_and_the_constraints(pd_run):
    """PD force/motion control on the paper scenario, 3 s: lambda_h within 0.1 N of 10 N at the
    end, the contact kept to |h| < 1e-9 m, and |A v|, |J v| at round-off (the simulator projects
    v onto both manifolds every step; without the projection the explicit step's drift was
    2.2e-4 m/s peak at dt = 1 ms)."""
    res, summary, _ = pd_run
    assert res.error is None
    assert res["t"][-1] == pytest.approx(3.0)
    lam = res["lambda_h"][:, 0]
    assert abs(lam[-1] - 10.0) < 0.1
    assert summary["final"]["force_error_N"] == pytest.approx(abs(lam[-1] - 10.0))
    # after the first second the force stays near the set-point
    late = res["t"] >= 2.0
    assert np.abs(lam[late] - 10.0).max() < 0.1
    assert np.abs(res["h"]).max() < 1e-9
    assert np.abs(res["Jv"]).max() < 1e-9
    assert np.abs(res["Av"]).max() < 1e-9
    assert summary["residual_max"]["Av"] == pytest.approx(np.abs(res["Av"]).max())
    # the tracking error decays: smaller at the end than at the start
    e = np.linalg.norm(res["zeta"] - res["zeta_d"], axis=1)
    assert e[-1] < 0.5 * e[0]


# (d) -----------------------------------------------------------------------------------------


def test_electrical_step_pure_voltage_matches_the_exponential(setup):
    """With v = 0 and a pure voltage command, L_a I' = V - R_a I has the solution
    I(t) = V/R_a + (I0 - V/R_a) exp(-t R_a/L_a). The plant's electrical advance holds the
    loop's voltage over each substep and advances the current exactly (issue 23: the energy
    ledger), so it matches the exponential to round-off for any step (measured: below 1e-13
    A; the backward-Euler advance before issue 23 was first order, its error halving with h),
    reports the applied voltage V, and its step energies balance. The loop's own
    backward-Euler step (implicit_step, which gives the voltage for a current-feedback loop)
    keeps its O(h^2) local error."""
    m = setup.plant.motors
    n = m.n_motors
    V = np.linspace(-12.0, 24.0, n)
    I0 = np.linspace(1.0, -0.5, n)
    v = np.zeros(setup.plant.model.n)
    cmd = VoltageOutput(V)
    T = 5e-3
    tau_e = m.L_a / m.R_a  # 2 ms

    def exact(t):
        return V / m.R_a + (I0 - V / m.R_a) * np.exp(-t / tau_e)

    scale = np.abs(exact(T) - I0).max()
    for substeps in (1, 2):
        plant = Plant(setup.plant.model, m, electrical_substeps=substeps)
        for N in (1, 10, 160):
            h = T / N
            I = I0.copy()
            for _ in range(N):
                el = plant.electrical_advance(I, cmd, v, h)
                np.testing.assert_array_equal(el.voltage, V)
                assert not el.saturated
                E_in, E_R, E_L, E_emf = el.energy
                np.testing.assert_allclose(E_L, 0.5 * m.L_a * (el.I**2 - I**2), rtol=1e-12)
                np.testing.assert_allclose(E_in, E_R + E_L + E_emf, rtol=1e-9, atol=1e-15)
                I = el.I
            assert np.abs(I - exact(T)).max() < 1e-12 * max(1.0, scale), (substeps, N)
    # one backward-Euler step of the loop: local error O(h^2)
    for h in (1e-4, 5e-5):
        I1 = cmd.implicit_step(I0, np.zeros(n), m, h)
        loc = np.abs(I1 - exact(h)).max()
        assert loc < 0.6 * h**2 * np.abs((I0 - V / m.R_a) / tau_e**2).max()


# (e) -----------------------------------------------------------------------------------------


class HugeVoltage(Controller):
    """Commands 1e9 V on every motor."""

    name = "huge"

    def update(self, meas, ref):
        return VoltageOutput(np.full(self.nominal.n_motors, 1e9))


@pytest.mark.filterwarnings("ignore::mobman_pin.exceptions.MobmanWarning")  # a diverging run: its limit warnings are expected
def test_divergence_stops_names_time_and_signal_and_saves_data(scenario, tmp_path):
    out = tmp_path / "diverged"
    with pytest.raises(SimulationDivergedError) as ei:
        run_scenario(scenario, out, controller=HugeVoltage(), progress=False, duration=1.0)
    err = ei.value
    assert 0.0 < err.time < 1.0
    assert err.signal  # e.g. "constraint residual A v"
    assert err.value > err.bound if err.bound is not None else not math.isfinite(err.value)
    msg = str(err)
    assert f"t = {err.time:.6g} s" in msg and err.signal in msg
    assert err.saved_to == str(out.absolute()) and str(out.absolute()) in msg
    run = load(out)
    assert run["t"].size >= 1 and run["t"][-1] < 1.0
    assert run["t"][-1] <= err.time
    assert "error" in run.summary and err.signal in run.summary["error"]
    assert run["q"].shape == (run["t"].size, 7)


# (f) -----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def convergence(scenario):
    out = {}
    for s in (1.0, 0.5):
        res, summ, _ = run_scenario(scenario, controller=make_controller("pd"), progress=False,
                                    duration=4.0, dt_scale=s)
        out[s] = (res, summ)
    return out


def test_halving_the_steps_changes_the_final_errors_little(convergence):
    """PD run (default gains), 4 s, dt_scale 1 and 0.5. The paper scenario's step is
    dt_sim = dt_control = 0.5 ms, so this is 0.5 ms against 0.25 ms. Measured (python engine,
    with the exact armature substeps of issue 23; the compiled engine agrees to 1e-9):

        dt        final tracking   final force error   RMS tracking   RMS force
        1 ms      0.08694399       7.763e-4 N          0.5988605      0.195508 N
        0.5 ms    0.08692161       8.048e-4 N          0.5988692      0.195753 N
        0.25 ms   0.08690729       8.181e-4 N          0.5988802      0.195917 N

    (with the backward-Euler armature before: 0.08697367, 0.08693309, 0.08691206 and 7.735e-4,
    8.033e-4, 8.175e-4 N.) Halving 0.5 ms -> 0.25 ms changes the final tracking error by
    1.6e-4 (relative) and the final force error by 1.33e-5 N, which is 1.6 % of that error
    (over the issue's 1 % target) but 1.3e-6 of the 10 N set-point: the final force error is
    itself ~1e-4 of the set-point (the PD integral force loop still settling), so its relative
    change is large while lambda_h moves by 1.3e-5 N. The changes shrink with the step (first
    order): tracking 2.24e-5 then 1.43e-5, force 2.85e-5 N then 1.33e-5 N. Asserted: the 1 %
    target on the tracking error and on both RMS errors, and |delta lambda_h| < 1e-4 N (about
    7x the measured change) on the force.
    """
    (r1, s1), (r2, s2) = convergence[1.0], convergence[0.5]
    assert r1["t"][-1] == pytest.approx(4.0) and r2["t"][-1] == pytest.approx(4.0)
    assert r2["t"].size == r1["t"].size  # log_every scales with the step: same log times
    e1, e2 = s1["final"]["tracking_error"], s2["final"]["tracking_error"]
    f1, f2 = s1["final"]["force_error_N"], s2["final"]["force_error_N"]
    assert abs(e1 - e2) / e2 < 1e-3
    assert abs(f1 - f2) < 1e-4  # N
    assert f1 < 2e-3 and f2 < 2e-3
    lam1, lam2 = s1["final"]["lambda_h_N"][0], s2["final"]["lambda_h_N"][0]
    assert abs(lam1 - lam2) / 10.0 < 1e-5
    for key in ("tracking_error", "force_error_N"):
        a, b = s1["rms"][key], s2["rms"][key]
        assert abs(a - b) / b < 1e-2
    # the whole trajectories agree too (measured: at most 1.3e-4 rad, at 0.625 s)
    np.testing.assert_allclose(r1["zeta"], r2["zeta"], atol=1e-3)
    np.testing.assert_allclose(r1["zeta"][-1], r2["zeta"][-1], atol=2e-4)  # measured 1.5e-5
    _log.info(f"convergence (4 s, PD): final tracking {e1:.7g} / {e2:.7g}, "
              f"final force error {f1:.4g} N / {f2:.4g} N")


# (g) -----------------------------------------------------------------------------------------


def test_progress_false_prints_nothing(scenario, capsys):
    run_scenario(scenario, controller=make_controller("pd"), progress=False, duration=0.2)
    out = capsys.readouterr()
    assert out.out == "" and out.err == ""


def test_voltage_limits_saturate_and_are_reported(tmp_path, capsys):
    """With a 20 V supply limit the paper run's start saturates: the applied voltages stay
    within +-20 V, the steps are counted in the summary and the CLI warns."""
    from mobman_pin.cli.main import main

    text = Path("scenarios/paper.toml").read_text().replace(
        "G_r = 100.0     # [-]", "G_r = 100.0     # [-]\nv_max = 20.0", 1)
    assert "v_max = 20.0" in text
    path = tmp_path / "limited.toml"
    path.write_text(text)
    assert main(["simulate", str(path), "--out", str(tmp_path / "run"), "--duration", "0.2",
                 "--quiet"]) == 0
    assert "saturated" in capsys.readouterr().out
    from mobman_pin.results import load

    r = load(tmp_path / "run")
    assert r.summary["info"]["saturated_steps"] > 0
    assert r["saturated"].any()
    assert np.nanmax(np.abs(r["voltage"])) <= 20.0 + 1e-9
    assert np.isnan(r["voltage"][-1]).all()  # no step follows the last row


def test_tabulated_reference_equals_direct_evaluation():
    """The controller's precomputed reference table gives the trajectory's own values at the
    sampling instants, and off the grid it falls back to direct evaluation."""
    from mobman_pin.scenarios import load_scenario
    from mobman_pin.scenarios.runner import ScenarioReference

    sc = load_scenario("scenarios/paper.toml")
    motion = ["base_y", "base_theta", "arm_joint1"]
    direct = ScenarioReference(sc.trajectory, sc.force, motion)
    table = ScenarioReference(sc.trajectory, sc.force, motion)
    table.tabulate(5e-4, 4000)
    for t in (0.0, 0.0005, 0.7315, 2.0, 1.23456):
        a, b = direct(t), table(t)
        for x, y in zip((a.zeta, a.zeta_dot, a.zeta_ddot, a.lambda_d),
                        (b.zeta, b.zeta_dot, b.zeta_ddot, b.lambda_d), strict=True):
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-15)
    assert direct(1.0).zeta[0] == pytest.approx(1.5 * np.sin(1.0))
