"""Issue 16: sensor models, contact loss, unilateral contact, contact friction.

The sensor statistics are checked on recorded signals of short python-engine runs of the paper
scenario (dt_sim = dt_control = 0.5 ms, log_every = 1: one logged row per sensor sample); the
ideal scenario stays on the compiled engine.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from mobman_pin.exceptions import MobmanWarning, ScenarioError
from mobman_pin.plant.contact import ContactStepper, contact_loss_report
from mobman_pin.plant.sensors import (
    EncoderSpec,
    SensorLayout,
    encoder_noise_and_steps,
    first_order_beta,
    linear_coordinates,
    quantize,
    sensor_layout,
)
from mobman_pin.scenarios import parse_scenario
from mobman_pin.scenarios.runner import ContactLossWarning, build, run_scenario, select_engine

# under pytest-xdist (make test), this module's tests share one worker:
# its module fixtures make the runs
pytestmark = pytest.mark.xdist_group("realism")

ROOT = Path(__file__).resolve().parents[1]
PAPER = (ROOT / "scenarios" / "paper.toml").read_text()
DT = 5e-4


def paper(extra: str = "", contact: str = "", force: str | None = None, log_every: int = 1,
          seed: int = 0):
    """The paper scenario with extra sections, extra [contact] keys, another [force] table."""
    text = PAPER.replace("offset = 0.7        # [m]", "offset = 0.7\n" + contact)
    text = text.replace("log_every = 10", f"log_every = {log_every}")
    text = text.replace("seed = 0                #", f"seed = {seed}   #")
    if force is not None:
        text = text.replace("[force]\nsetpoint = 10.0     # λ_d [N]", "[force]\n" + force)
    return parse_scenario(text + "\n" + extra, path=ROOT / "scenarios" / "paper.toml")


def run(sc, duration: float, engine: str = "auto"):
    with warnings.catch_warnings():
        # contact loss, and the drift of the lifted runs, are what these runs are made for
        warnings.simplefilter("ignore", MobmanWarning)
        res, summary, _ = run_scenario(sc, progress=False, duration=duration, engine=engine)
    return res, summary


# -- parsing and engine selection -----------------------------------------------------------------


def test_sensors_parse_and_errors():
    sc = paper("[sensors.force]\nnoise_std = 0.1\nbias = 0.2\ndelay = 2\n"
               "[sensors.velocity]\nkind = 'differentiated'\ncutoff_hz = 50.0\n")
    assert sc.sensors is not None
    assert sc.sensors.channels() == ["velocity", "force"]
    assert sc.sensors.force.delay == 2 and sc.sensors.force.bias == 0.2
    assert sc.to_dict()["sensors"]["velocity"]["kind"] == "differentiated"
    assert paper().sensors is None
    with pytest.raises(ScenarioError, match="sensors.force.noise"):
        paper("[sensors.force]\nnoise = 0.1\n")
    with pytest.raises(ScenarioError, match="sensors.current.noise_std"):
        paper("[sensors.current]\nnoise_std = -1.0\n")
    with pytest.raises(ScenarioError, match="sensors.encoders.delay"):
        paper("[sensors.encoders]\ndelay = 1.5\n")
    with pytest.raises(ScenarioError, match="sensors.velocity.kind"):
        paper("[sensors.velocity]\nkind = 'gyro'\n")
    with pytest.raises(ScenarioError, match="sensors.lidar"):
        paper("[sensors.lidar]\nnoise_std = 1.0\n")
    # issue 23: where the encoders sit, where the base pose comes from
    e = paper("[sensors.encoders]\ncounts_per_rev = 4096\n").sensors
    assert e.encoders.location == "motor" and e.pose is None and e.pose_source() == "odometry"
    assert paper("[sensors.force]\nnoise_std = 0.1\n").sensors.pose_source() == "truth"
    j = paper("[sensors.encoders]\ncounts_per_rev = 1024\nlocation = 'joint'\n[sensors.pose]\n"
              "source = 'external'\n"
              "noise_std_xy = 0.01\nnoise_std_theta = 0.002\n")
    assert j.sensors.encoders.location == "joint" and j.sensors.pose_source() == "external"
    assert (j.sensors.pose.noise_std_xy, j.sensors.pose.noise_std_theta) == (0.01, 0.002)
    assert j.to_dict()["sensors"]["pose"]["source"] == "external"
    assert paper("[sensors.pose]\n").sensors.pose_source() == "odometry"
    with pytest.raises(ScenarioError, match="sensors.encoders.location.*'motor', 'joint'"):
        paper("[sensors.encoders]\nlocation = 'wheel'\n")
    with pytest.raises(ScenarioError, match="sensors.pose.source.*'odometry', 'external'"):
        paper("[sensors.pose]\nsource = 'gps'\n")
    with pytest.raises(ScenarioError, match="sensors.pose.noise_std_xy.*odometric pose"):
        paper("[sensors.pose]\nnoise_std_xy = 0.01\n")
    with pytest.raises(ScenarioError, match="sensors.pose.noise_std_theta.*odometric pose"):
        paper("[sensors.encoders]\n[sensors.pose]\nsource = 'odometry'\nnoise_std_theta = 0.1\n")
    with pytest.raises(ScenarioError, match="sensors.pose.noise_std_theta"):
        paper("[sensors.pose]\nsource = 'external'\nnoise_std_theta = -0.1\n")
    with pytest.raises(ScenarioError, match="sensors.pose.delay"):
        paper("[sensors.pose]\nsource = 'external'\ndelay = 1\n")
    with pytest.raises(ScenarioError, match="contact.unilateral"):
        paper(contact="unilateral = 1\n")
    with pytest.raises(ScenarioError, match="contact.friction.v_eps"):
        paper(contact="friction = { mu = 0.2, v_eps = 0.0 }\n")


def test_realism_models_run_compiled():
    """Sensors and the contact model run on the compiled engine (issue 22: one engine)."""
    setup = build(paper())
    if select_engine(setup, "auto", "ab2")[0] != "compiled":
        pytest.skip("the compiled engine is unavailable")
    for sc in (paper("[sensors.force]\nnoise_std = 0.1\n"),
               paper(contact="unilateral = true\nfriction = { mu = 0.3 }\n")):
        which, why = select_engine(build(sc), "auto", "ab2")
        assert which == "compiled", why


# -- sensor models ----------------------------------------------------------------------------------


def test_laws_take_the_measured_velocity_projected_onto_the_constraints():
    """Issue 33: with noisy encoders and a differentiated velocity the controller receives
    v_hat = H(q_m) L(q_m) zeta_dot_m (on both velocity constraints at the measured q, with the
    measured motion components), on both engines (a Python update: the compiled engine's
    external path), while the logs keep the sensor's own v_meas."""
    from mobman_pin.controllers import HybridController
    from mobman_pin.plant.sensors import projected_velocity
    from mobman_pin.scenarios.controller_loader import controller_for_scenario

    sc = paper("[sensors.encoders]\ncounts_per_rev = 4096\nnoise_std = 2e-4\n"
               "[sensors.velocity]\nkind = 'differentiated'\ncutoff_hz = 50.0\n", seed=3)
    model = build(sc).nominal.model
    seen: dict[str, list] = {}
    for engine in ("python", "compiled"):
        c = controller_for_scenario(None, sc)
        got = seen[engine] = []

        def update(self, meas, ref, _got=got, _base=type(c).update):  # noqa: B008
            _got.append((meas.q.copy(), meas.v.copy()))
            return _base(self, meas, ref)

        c.__class__ = type("Recording", (type(c),), {"update": update})
        assert isinstance(c, HybridController)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", MobmanWarning)
            res, summary, _ = run_scenario(sc, progress=False, duration=0.05, engine=engine,
                                           controller=c)
        assert summary["info"]["engine"] == engine
        assert len(got) == 101
        zi = model.zeta_indices
        moved = 0.0
        for j, (q_m, v_hat) in enumerate(got[1:], start=1):
            t = model.evaluate(q_m, v_hat)
            assert np.abs(t.A @ v_hat).max() < 1e-12 and np.abs(t.J @ v_hat).max() < 1e-12
            v_m = res["v_meas"][j]  # the sensor's output, logged as it is
            np.testing.assert_allclose(v_hat[zi], v_m[zi], rtol=0, atol=1e-12)
            np.testing.assert_allclose(projected_velocity(model, q_m, v_m), v_hat, rtol=0,
                                       atol=1e-12)
            moved = max(moved, float(np.abs(v_m - v_hat).max()))
        assert moved > 1e-6  # the raw measured velocity is off the constraints
    for (qa, va), (qb, vb) in zip(seen["python"], seen["compiled"], strict=True):
        np.testing.assert_allclose(qb, qa, rtol=0, atol=1e-9)  # the same measured q
        np.testing.assert_allclose(vb, va, rtol=0, atol=1e-9)


def test_zero_noise_sensors_give_exactly_the_ideal_run():
    """Every channel at zero noise, the pose from an external sensor without noise (the default
    odometry integrates the exact wheel angles: test_odometry_with_exact_encoders)."""
    zero = ("[sensors.encoders]\ncounts_per_rev = 0\nnoise_std = 0.0\n"
            "[sensors.velocity]\nkind = 'measured'\nnoise_std = 0.0\n"
            "[sensors.force]\nnoise_std = 0.0\nbias = 0.0\n"
            "[sensors.current]\nnoise_std = 0.0\nresolution = 0.0\n"
            "[sensors.pose]\nsource = 'external'\nnoise_std_xy = 0.0\n")
    ideal, _ = run(paper(), 0.1, engine="python")
    real, summary = run(paper(zero), 0.1, engine="python")
    assert summary["info"]["engine"] == "python"
    for name in ideal.signals:
        np.testing.assert_array_equal(real[name], ideal[name], err_msg=name)
    # the measured signals are logged beside the truth, and equal it here
    np.testing.assert_array_equal(real["q_meas"], real["q"])
    np.testing.assert_array_equal(real["lambda_meas"], real["lambda_h"])


@pytest.fixture(scope="module")
def noisy():
    """All four channels with noise (no delay, no filter): 0.25 s, 501 samples."""
    # (no linear_resolution / linear_noise_std: the paper robot's encoders measure no length,
    # its base x, y come from the pose; those keys are refused there)
    sc = paper("[sensors.encoders]\ncounts_per_rev = 4096\nnoise_std = 2e-4\n"
               "[sensors.velocity]\nkind = 'measured'\nnoise_std = 0.01\n"
               "[sensors.force]\nnoise_std = 0.05\nbias = 0.2\n"
               "[sensors.current]\nnoise_std = 0.01\nresolution = 0.005\n", seed=7)
    return run(sc, 0.25)[0], build(sc)


def test_force_sensor_mean_and_variance(noisy):
    res, _ = noisy
    e = (res["lambda_meas"] - res["lambda_h"]).ravel()
    n = e.size
    assert n == 501
    assert abs(e.mean() - 0.2) < 4 * 0.05 / math.sqrt(n)
    assert abs(e.var(ddof=1) / 0.05**2 - 1) < 4 * math.sqrt(2 / n)


def test_velocity_noise(noisy):
    """The gyro-like noise on every coordinate but the base's (those follow the odometry)."""
    res, setup = noisy
    joints = np.arange(3, setup.robot.nv)
    e = (res["v_meas"] - res["v"])[:, joints].ravel()
    assert abs(e.mean()) < 4 * 0.01 / math.sqrt(e.size)
    assert abs(e.std() / 0.01 - 1) < 4 * math.sqrt(1 / (2 * e.size))


def test_encoder_quantization_step_and_noise(noisy):
    """The joints' encoders on the motor shafts (the default): 4096 counts per motor revolution
    through G_r = 100 give the joint-side step 2 pi / 409600; the base comes from odometry."""
    res, setup = noisy
    lin = linear_coordinates(setup.robot)
    assert lin[setup.robot.joint_index("base_x")] and lin[setup.robot.joint_index("base_y")]
    assert not lin[setup.robot.joint_index("base_theta")]
    joints = np.arange(3, setup.robot.nv)  # the arm joints and the wheels, all motor-driven
    assert setup.plant.motors.G_r.tolist() == [100.0] * 4
    step = 2 * math.pi / (4096 * 100.0)
    qm = res["q_meas"][:, joints]
    counts = qm / step
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)  # on the grid
    # quantize(q + noise): the error's variance is noise^2 + step^2 / 12
    ej = (qm - res["q"][:, joints]).ravel()
    assert np.abs(ej).max() < step / 2 + 5 * 2e-4
    expected = (2e-4) ** 2 + step**2 / 12
    assert abs(ej.var() / expected - 1) < 0.25


def test_encoder_steps_motor_and_joint_side():
    """encoder_noise_and_steps: motor side 2 pi / (cpr |G_r|) on motor-driven angles, the joint
    side 2 pi / cpr on an angle without a motor and with location = "joint", lengths at
    linear_resolution; noise std per kind of coordinate."""
    lay = SensorLayout(linear=np.array([True, False, False, False]),
                       gear=np.array([50.0, 0.0, 100.0, 7.0]))
    e = EncoderSpec(counts_per_rev=1000, linear_resolution=1e-5, noise_std=1e-4,
                    linear_noise_std=2e-6)
    std, step = encoder_noise_and_steps(e, lay)
    np.testing.assert_array_equal(std, [2e-6, 1e-4, 1e-4, 1e-4])
    np.testing.assert_allclose(step, [1e-5, 2 * math.pi / 1000, 2 * math.pi / 1e5,
                                      2 * math.pi / 7000], rtol=1e-15)
    _, step_j = encoder_noise_and_steps(EncoderSpec(counts_per_rev=1000, location="joint"), lay)
    np.testing.assert_allclose(step_j, [0.0] + [2 * math.pi / 1000] * 3, rtol=1e-15)
    _, none = encoder_noise_and_steps(EncoderSpec(), lay)
    assert not none.any()


def _run_compiled(extra: str, duration: float, seed: int = 0):
    res, summary = run(paper(extra, seed=seed), duration, engine="compiled")
    assert summary["info"]["engine"] == "compiled"
    return res


def _body_twist(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(v_x, v_y, omega) in the base's own frame from world-frame base velocities, per row."""
    c, s = np.cos(q[:, 2]), np.sin(q[:, 2])
    return np.stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1], v[:, 2]], axis=1)


def test_odometry_map_is_the_differential_drive():
    """The odometry's map M (solved from the rolling constraints) is the differential drive's
    kinematics with the robot's wheel radius r and half-track b, and the true plant moves by it:
    its body twist equals M (phi_L', phi_R') on a 0.3 s run's truth (forward is the paper base's
    y axis)."""
    sc = paper("[sensors.encoders]\ncounts_per_rev = 4096\n")
    setup = build(sc)
    robot = setup.robot
    r, b = robot.wheel_radius, robot.half_track
    lay = sensor_layout(setup.plant)
    assert lay.base == (0, 1, 2)
    il, ir = (robot.joint_index(w) for w in robot.wheel_joints)
    assert lay.wheels == (il, ir)
    np.testing.assert_allclose(lay.odometry, [[0, 0], [r / 2, r / 2], [-r / (2 * b), r / (2 * b)]],
                               atol=1e-12)
    res = _run_compiled("[sensors.encoders]\ncounts_per_rev = 4096\n", 0.3)
    q, v = res["q"], res["v"]
    twist = _body_twist(q[:, :3], v[:, :3])
    wl, wr = v[:, il], v[:, ir]
    scale = np.abs(twist).max()
    assert scale > 0.1  # the base moves
    np.testing.assert_allclose(twist[:, 0], 0.0, atol=1e-6 * scale)
    np.testing.assert_allclose(twist[:, 1], r * (wl + wr) / 2, atol=1e-6 * scale)
    np.testing.assert_allclose(twist[:, 2], r * (wr - wl) / (2 * b), atol=1e-6 * scale)


def _integrate_odometry(phi_l, phi_r, pose0, r, b):
    """The differential drive's odometry, written out: forward along the base's y axis, the
    heading at the middle of each step (an independent copy of sensors.odometry_step)."""
    out = np.empty((phi_l.size, 3))
    x, y, th = pose0
    out[0] = pose0
    for k in range(1, phi_l.size):
        dl, dr = phi_l[k] - phi_l[k - 1], phi_r[k] - phi_r[k - 1]
        ds, dth = r * (dl + dr) / 2, r * (dr - dl) / (2 * b)
        mid = th + dth / 2
        x, y, th = x - ds * math.sin(mid), y + ds * math.cos(mid), th + dth
        out[k] = (x, y, th)
    return out


@pytest.fixture(scope="module")
def odometry_runs():
    """1 s compiled runs (one logged row per control instant), 4096 counts on the motors, with
    encoder noise std 0, 1e-4, 1e-3 rad."""
    return {std: _run_compiled(f"[sensors.encoders]\ncounts_per_rev = 4096\nnoise_std = {std}\n",
                               1.0, seed=3) for std in (0.0, 1e-4, 1e-3)}


def test_odometry_is_the_integral_of_the_measured_wheel_angles(odometry_runs):
    """The measured base pose is the odometry of the logged measured wheel angles (integrated
    here independently), from the true initial pose; the measured velocities of x, y, theta are
    the measured wheel rates (the truth here: no velocity channel) through the kinematics at
    the measured heading."""
    setup = build(paper())
    robot = setup.robot
    r, b = robot.wheel_radius, robot.half_track
    il, ir = (robot.joint_index(w) for w in robot.wheel_joints)
    for std, res in odometry_runs.items():
        t = res["t"]
        np.testing.assert_allclose(np.diff(t), DT, rtol=1e-9)  # a row per control instant
        qm, q = res["q_meas"], res["q"]
        np.testing.assert_array_equal(qm[0, :3], q[0, :3])
        ref = _integrate_odometry(qm[:, il], qm[:, ir], q[0, :3], r, b)
        np.testing.assert_allclose(qm[:, :3], ref, rtol=0, atol=1e-12, err_msg=str(std))
        vm, v = res["v_meas"], res["v"]
        np.testing.assert_array_equal(vm[:, 3:], v[:, 3:])
        ds = r * (v[:, il] + v[:, ir]) / 2
        np.testing.assert_allclose(vm[:, 0], -ds * np.sin(qm[:, 2]), atol=1e-12)
        np.testing.assert_allclose(vm[:, 1], ds * np.cos(qm[:, 2]), atol=1e-12)
        np.testing.assert_allclose(vm[:, 2], r * (v[:, ir] - v[:, il]) / (2 * b), atol=1e-12)


def test_odometry_with_exact_encoders():
    """Without encoder noise the odometric pose follows the truth to the integration's error
    (the heading exactly: it is a difference of wheel angles); quantization at the motor-side
    step adds an error of the step's order."""
    exact = _run_compiled("[sensors.encoders]\ncounts_per_rev = 0\n", 1.0)
    e = exact["q_meas"][:, :3] - exact["q"][:, :3]
    assert np.abs(e[:, 2]).max() < 1e-12
    assert 0 < np.hypot(e[:, 0], e[:, 1]).max() < 1e-6  # measured 3.5e-8 m over 1 s


def test_odometry_error_grows_with_encoder_noise(odometry_runs):
    """The pose error of the odometry against the truth: of the quantization's size without
    noise, and proportional to the encoders' noise std above it (x 10 per decade, within 30 %);
    the heading's error is r/(2b) times the difference of two wheel-angle errors."""
    err = {}
    for std, res in odometry_runs.items():
        e = res["q_meas"][:, :3] - res["q"][:, :3]
        err[std] = (float(np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2))),
                    float(np.sqrt(np.mean(e[:, 2] ** 2))))
    step = 2 * math.pi / 409600
    assert err[0.0][0] < step and err[0.0][1] < step
    assert err[1e-4][0] > 3 * err[0.0][0]
    for lo, hi in ((1e-4, 1e-3),):
        for i in (0, 1):
            assert 7.0 < err[hi][i] / err[lo][i] < 13.0, (lo, hi, i, err)
    # heading error: r/(2b) (n_R - n_L), std sqrt(2) sigma / 2 for r = b
    assert err[1e-3][1] == pytest.approx(math.sqrt(2) * 1e-3 / 2, rel=0.15)


def test_external_pose_sensor_noise_is_its_own_stream():
    """[sensors.pose] source = "external": x, y, theta are the truth plus the sensor's noise,
    drawn from the stream spawn_key 4 (three normals per control instant), exactly; the other
    coordinates keep their encoders; the base velocities are the velocity channel's (the truth
    here)."""
    res = _run_compiled("[sensors.encoders]\ncounts_per_rev = 4096\n[sensors.pose]\n"
                        "source = 'external'\nnoise_std_xy = 0.002\nnoise_std_theta = 0.001\n",
                        0.2, seed=11)
    n = res["t"].size
    draws = np.random.default_rng(np.random.SeedSequence(11, spawn_key=(4,))).standard_normal(
        (n, 3))
    e = res["q_meas"][:, :3] - res["q"][:, :3]
    np.testing.assert_allclose(e, draws * [0.002, 0.002, 0.001], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(res["v_meas"], res["v"])
    step = 2 * math.pi / 409600
    counts = res["q_meas"][:, 3:] / step
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)


def test_current_sensor_quantization_and_noise(noisy):
    res, _ = noisy
    Im = res["I_meas"]
    np.testing.assert_allclose(Im / 0.005, np.round(Im / 0.005), atol=1e-9)
    e = (Im - res["I"]).ravel()
    expected = 0.01**2 + 0.005**2 / 12
    assert abs(e.mean()) < 4 * math.sqrt(expected / e.size)
    assert abs(e.var() / expected - 1) < 0.2


def test_sensor_seed_reproducible_and_independent(noisy):
    res, _ = noisy
    sc = paper("[sensors.force]\nnoise_std = 0.05\nbias = 0.2\n", seed=7)
    a = run(sc, 0.02)[0]
    b = run(sc, 0.02)[0]
    np.testing.assert_array_equal(a["lambda_meas"], b["lambda_meas"])
    # the force channel's noise does not depend on the other channels being present
    k = a["t"].size
    np.testing.assert_allclose(a["lambda_meas"] - a["lambda_h"],
                               res["lambda_meas"][:k] - res["lambda_h"][:k], atol=1e-12)
    c = run(paper("[sensors.force]\nnoise_std = 0.05\nbias = 0.2\n", seed=8), 0.02)[0]
    assert not np.allclose(c["lambda_meas"] - c["lambda_h"], a["lambda_meas"] - a["lambda_h"])


def test_filter_bandwidth_and_delays():
    """Force: 20 Hz low-pass and a 3-period delay; currents: 2 periods; velocity from the
    encoders differentiated with a 50 Hz filter."""
    sc = paper("[sensors.force]\nbandwidth_hz = 20.0\ndelay = 3\n"
               "[sensors.current]\ndelay = 2\n"
               "[sensors.encoders]\ncounts_per_rev = 100000\n"
               "[sensors.velocity]\nkind = 'differentiated'\ncutoff_hz = 50.0\n")
    res = run(sc, 0.2)[0]
    lam, lm = res["lambda_h"][:, 0], res["lambda_meas"][:, 0]
    # the delay in steps: I_meas is I two control periods before
    np.testing.assert_array_equal(res["I_meas"][2:], res["I"][:-2])
    np.testing.assert_array_equal(res["I_meas"][:2], res["I"][[0, 0]])
    # undo the 3-step delay, then fit y_k - y_k-1 = beta (u_k - y_k-1) to the recorded signals
    y = lm[3:]
    u = lam[:-3]
    dy, du = np.diff(y), u[1:] - y[:-1]
    beta = float(dy @ du / (du @ du))
    f_c = -math.log1p(-beta) / (2 * math.pi * DT)
    assert f_c == pytest.approx(20.0, rel=1e-6)
    np.testing.assert_array_equal(lm[:3], lm[3])  # the first sample repeats in the delay line
    # velocity: differentiated measured encoders through the 50 Hz filter, recomputed here
    qm, vm = res["q_meas"], res["v_meas"]
    b50 = first_order_beta(50.0, DT)
    ref = np.zeros_like(vm)
    for k in range(1, len(qm)):
        ref[k] = ref[k - 1] + b50 * ((qm[k] - qm[k - 1]) / DT - ref[k - 1])
    np.testing.assert_allclose(vm, ref, rtol=1e-12, atol=1e-12)


def test_quantize():
    x = np.array([0.26, -0.26, 1.0])
    np.testing.assert_allclose(quantize(x, np.array([0.5, 0.5, 0.0])), [0.5, -0.5, 1.0])
    assert first_order_beta(0.0, 1e-3) == 1.0


# -- contact loss ---------------------------------------------------------------------------------

@pytest.mark.parametrize("engine", ["auto", "python"])
def test_contact_loss_reported_where_lambda_crosses_zero(engine):
    """lambda_d ramps from 10 to -10 N over [0.3, 1.3] s: zero at 0.8 s. A scenario file cannot
    ask for a negative force (the parser refuses it, tests/bad_inputs); the profile is set in
    Python here, to drive lambda_h negative at a known time."""

    from mobman_pin.scenarios import ForceProfile

    dur = 1.0 if engine == "auto" else 0.85
    sc = paper(log_every=10).replace(force=ForceProfile(
        kind="ramp", setpoint=-10.0, initial=10.0, start=0.3, duration=1.0))
    with pytest.warns(ContactLossWarning, match="went negative"):
        res, summary, _ = run_scenario(sc, progress=False, duration=dur, engine=engine)
    loss = summary["contact_loss"]
    assert loss["model"] == "bilateral" and loss["count"] == 1
    lam = res["lambda_h"][:, 0]
    t = res["t"]
    i = int(np.argmax(lam < 0))
    assert t[i - 1] <= loss["first_s"] <= t[i]  # the interpolated zero crossing
    assert loss["first_s"] == pytest.approx(0.8, abs=0.01)  # where lambda_d crosses 0
    assert loss["intervals"][0]["end_s"] is None
    assert loss["most_negative_N"] == pytest.approx(lam.min())
    assert loss["total_s"] == pytest.approx(t[-1] - loss["first_s"])


def test_no_contact_loss_on_the_paper_run():
    _, summary = run(paper(log_every=10), 0.3)
    assert summary["contact_loss"]["count"] == 0


def test_contact_loss_report_intervals():
    t = np.arange(6) * 0.1
    lam = np.array([1.0, -1.0, -3.0, 1.0, -1.0, 2.0]).reshape(-1, 1)
    r = contact_loss_report(t, lam)
    assert r["count"] == 2
    assert r["intervals"][0]["start_s"] == pytest.approx(0.05)
    assert r["intervals"][0]["end_s"] == pytest.approx(0.2 + 0.1 * 3 / 4)
    assert r["most_negative_N"] == -3.0


# -- unilateral contact ---------------------------------------------------------------------------

#: a 2 Hz disturbance on the arm's second joint that lifts the tool off (lambda_h < 0 from 0.24 s)
LIFT = """forces = [
    { joint = "base_x", amplitude = 0.1, omega = 1.0, kind = "sin" },
    { joint = "base_y", amplitude = 0.1, omega = 1.0, kind = "cos" },
    { joint = "arm_joint2", amplitude = 25.0, omega = 12.566370614359172, kind = "sin" },
]"""


def lifted(**kw):
    sc = paper(**kw)
    text = sc.source_text
    i = text.index("forces = [")
    j = text.index("]", text.index("kind = \"cos\" }"))
    return parse_scenario(text[:i] + LIFT + text[j + 1:], path=sc.path)


@pytest.fixture(scope="module")
def bilateral_lift():
    return run(lifted(log_every=1), 0.3, engine="python")


@pytest.mark.filterwarnings("ignore::mobman_pin.exceptions.MobmanWarning")  # a lifted run: contact loss and drift are the point
def test_unilateral_contact_leaves_and_returns(bilateral_lift):
    _, bi = bilateral_lift
    res, summary = run(lifted(contact="unilateral = true\n", log_every=1), 0.7)
    assert summary["info"]["engine"] in ("compiled", "python")  # compiled when it is built
    t, h, lam = res["t"], res["h"][:, 0], res["lambda_h"][:, 0]
    ic = res["in_contact"]
    ev = summary["info"]["contact_events"]
    kinds = [e["kind"] for e in ev]
    assert kinds[:2] == ["separation", "impact"]
    sep, imp = ev[0], ev[1]
    # it separates where the bilateral surface starts pulling (to a step), and comes back
    assert sep["t"] == pytest.approx(bi["contact_loss"]["first_s"], abs=2 * DT)
    assert sep["lambda_h_N"] < 0
    assert not ic[(t > sep["t"]) & (t < imp["t"])].any() and ic[t < sep["t"]].all()
    assert ic[t >= imp["t"]][:10].all()
    assert h[(t > sep["t"]) & (t < imp["t"])].max() > 1e-3  # it really leaves
    # h >= 0 throughout: the logs to round-off, the detected penetration at most |J v| dt_sim
    assert h.min() > -1e-8
    assert imp["gap_m"] <= 0 and imp["gap_m"] >= imp["Jv_before_m_s"] * DT - 1e-12
    assert np.abs(h[ic]).max() < 1e-8
    assert lam.min() >= 0 and np.all(lam[~ic] == 0)
    # the impact stops the normal approach and dissipates
    assert imp["Jv_before_m_s"] < 0 and abs(imp["Jv_after_m_s"]) < 1e-10
    assert imp["kinetic_energy_loss_J"] > 0
    loss = summary["contact_loss"]
    assert loss["model"] == "unilateral" and loss["intervals"][0]["start_s"] == sep["t"]
    assert loss["intervals"][0]["end_s"] == imp["t"]


def test_impact_is_the_M_orthogonal_projection():
    setup = build(lifted(contact="unilateral = true\n"))
    plant, robot = setup.plant, setup.robot
    model = plant.model
    stepper = ContactStepper(plant)
    stepper.in_contact = False
    q = setup.q0.copy()
    q[robot.joint_index("arm_joint2")] -= 1e-4  # the tip 1e-4 rad below the surface
    v = np.zeros(model.n)
    v[robot.joint_index("arm_joint2")] = -0.5
    v[robot.joint_index("base_theta")] = 0.3
    I = np.zeros(plant.motors.n_motors)
    s = stepper.step(q, v, I, 0.0)
    assert stepper.events[-1]["kind"] == "impact" or stepper.events[-2]["kind"] == "impact"
    v_minus, v_plus = stepper.last_impact
    st = model.state(s.q, np.zeros(model.n), dynamics="mass")
    A = model.wheels.matrix(st)
    h, J, _ = model.holonomic_terms(st)
    Abar = np.vstack([A, J])
    assert abs(float(h[0])) < 1e-12  # the penetration removed
    np.testing.assert_allclose(Abar @ v_plus, 0, atol=1e-12)  # J v+ = 0, A v+ = 0
    assert float((J @ v_minus)[0]) < -0.1
    # the jump M (v+ - v-) lies in the range of Abar^T: M-orthogonal to the constraint manifold
    _, sv, Vt = np.linalg.svd(Abar)
    N = Vt[Abar.shape[0]:].T  # basis of {Abar w = 0}
    jump = st.M @ (v_plus - v_minus)
    np.testing.assert_allclose(N.T @ jump, 0, atol=1e-10 * np.abs(jump).max())
    assert v_plus @ st.M @ v_plus < v_minus @ st.M @ v_minus


# -- friction ---------------------------------------------------------------------------------------


def test_friction_solves_the_kkt_system_exactly():
    sc = paper(contact="friction = { mu = 0.4, viscous = 2.0, v_eps = 1e-2 }\n")
    setup = build(sc)
    plant = setup.plant
    model = plant.model
    stepper = ContactStepper(plant)
    rng = np.random.default_rng(3)
    v = plant.step(setup.q0, rng.uniform(-0.5, 0.5, model.n), np.zeros(plant.motors.n_motors),
                   0.0).v  # on both manifolds
    I = rng.uniform(-3, 3, plant.motors.n_motors)
    s = stepper.step(setup.q0, v, I, 0.3)
    st = model.state(s.q, s.v)
    A, Ad = model.wheels.matrix_and_dot(st)
    h, J, Jd = model.holonomic_terms(st)
    c = model.contacts[0]
    Jc = st.frame_jacobian(c.frame_id)[:3]
    f = s.friction_force
    lam = float(s.lambda_h[0])
    tau = plant.torque_per_current * I
    lhs = st.M @ s.qdd - A.T @ s.lambda_n - J.T @ s.lambda_h - Jc.T @ f
    rhs = model.B @ tau - (st.C @ s.v + st.G) - plant.disturbance(0.3)
    np.testing.assert_allclose(lhs, rhs, atol=1e-9 * np.abs(rhs).max())
    a = plant.baumgarte
    np.testing.assert_allclose(J @ s.qdd, -Jd @ s.v - 2 * a * J @ s.v - a * a * h, atol=1e-9)
    # Coulomb + viscous against the sliding velocity, in the tangent plane
    vc = Jc @ s.v
    vt = vc - c.normal * (c.normal @ vc)
    speed = np.linalg.norm(vt)
    assert speed > 1e-3 and lam > 0
    np.testing.assert_allclose(f, -(0.4 * lam * np.tanh(speed / 1e-2) / speed + 2.0) * vt,
                               rtol=1e-12)
    assert s.friction_power < 0
    # the change of qdd with the currents, friction included, against a fresh solve
    dI = rng.uniform(-1, 1, I.size)
    s2 = ContactStepper(plant).step(setup.q0, v, I + dI, 0.3)
    np.testing.assert_allclose(s.qdd + s.acceleration_change(dI), s2.qdd, rtol=1e-9, atol=1e-9)


def energy_balance(res, setup):
    """(E(t) - E(0)) - the work of the motors, the disturbance and the friction [J] (N,)."""
    import pinocchio as pin

    model = setup.plant.model.robot.model
    data = model.createData()
    t, q, v = res["t"], res["q"], res["v"]
    E = np.array([pin.computeKineticEnergy(model, data, a, b) + pin.computePotentialEnergy(
        model, data, a) for a, b in zip(q, v, strict=True)])
    Pm = np.einsum("ij,ij->i", res["tau"] @ setup.plant.model.B.T, v)
    d = np.array([setup.plant.disturbance(x) for x in t])
    Pd = -np.einsum("ij,ij->i", d, v)

    def work(P):
        return np.concatenate([[0.0], np.cumsum(0.5 * (P[1:] + P[:-1]) * np.diff(t))])

    Wf = work(res["friction_power"]) if "friction_power" in res.signals else 0 * t
    return E - E[0] - work(Pm) - work(Pd), Wf


def test_friction_dissipates_energy():
    """Energy balance over 0.4 s: the change of kinetic + potential energy equals the motors'
    and the disturbance's work plus the friction's (negative) work."""
    sc = paper(contact="friction = { mu = 0.3, viscous = 0.5 }\n")
    res, _ = run(sc, 0.4)
    setup = build(sc)
    gap, Wf = energy_balance(res, setup)
    assert np.all(res["friction_power"] <= 0)
    assert Wf[-1] < -0.1  # [J]
    # with the friction's work the balance closes as well as the frictionless run's does ...
    ideal, _ = run(paper(), 0.4, engine="python")
    gap0, _ = energy_balance(ideal, build(paper()))
    err, err0 = np.abs(gap - Wf).max(), np.abs(gap0).max()
    assert err < 1.5 * err0 + 1e-3
    # ... and without it, it misses by the friction's work
    assert np.abs(gap).max() > 5 * err


# -- campaigns --------------------------------------------------------------------------------------


def test_campaign_varies_sensors_and_friction(tmp_path):
    from mobman_pin.campaigns import parse_campaign

    c = parse_campaign(
        'scenario = "paper"\nsamples = 1\n[parameters]\n'
        'sensors.force.noise_std = { kind = "grid", values = [0.1] }\n'
        'sensors.force.bias = { kind = "grid", values = [0.2] }\n'
        'sensors.force.bandwidth_hz = { kind = "grid", values = [30.0] }\n'
        'sensors.encoders.counts_per_rev = { kind = "grid", values = [4096] }\n'
        'sensors.velocity.noise_std = { kind = "grid", values = [0.04] }\n'
        'sensors.current.resolution = { kind = "grid", values = [0.01] }\n'
        'sensors.current.delay = { kind = "grid", values = [2] }\n'
        'sensors.force.delay = { kind = "uniform", low = 0.0, high = 3.0 }\n'
        'contact.friction.mu = { kind = "grid", values = [0.25] }\n', path=tmp_path / "c.toml")
    sc = c.scenario_for(0)
    s = sc.sensors
    assert (s.force.noise_std, s.force.bias, s.force.bandwidth_hz) == (0.1, 0.2, 30.0)
    assert s.encoders.counts_per_rev == 4096 and s.velocity.noise_std == 0.04
    assert s.current.resolution == 0.01 and s.current.delay == 2
    assert s.force.delay in (0, 1, 2, 3)
    assert sc.contact.friction is not None and sc.contact.friction.mu == 0.25


def test_friction_paradox_is_a_divergence_with_the_data(tmp_path):
    """mu = 5 on the paper run: at t ~ 0.06 s the frictional contact problem turns ill-posed
    (Painleve's paradox: no sign of lambda_h is consistent): the run stops there as a divergence
    that says so and what to change, its data saved, instead of a ValueError traceback."""
    from mobman_pin import results
    from mobman_pin.exceptions import SimulationDivergedError

    with warnings.catch_warnings(), pytest.raises(SimulationDivergedError) as e:
        warnings.simplefilter("ignore", MobmanWarning)
        run_scenario(paper(contact="friction = { mu = 5.0 }\n"), tmp_path / "run",
                     progress=False, duration=0.3)
    err = e.value
    assert 0.01 < err.time < 0.3
    assert "Painleve" in err.signal and "reduce [contact.friction] mu" in err.signal
    assert "1 - mu dlambda = " in err.signal
    saved = results.load(tmp_path / "run")
    assert err.time - 1e-3 <= saved["t"][-1] <= err.time  # up to the step that failed
    assert np.isfinite(saved["q"]).all()
    # mu = 50: mu dlambda > 1, so lam (1 - s mu dlambda) = lam0 has no solution of either sign
    # (it used to take the s = -1 branch and return a positive lam: a silent wrong force)
    with warnings.catch_warnings(), pytest.raises(SimulationDivergedError) as e:
        warnings.simplefilter("ignore", MobmanWarning)
        run_scenario(paper(contact="friction = { mu = 50.0 }\n"), None, progress=False,
                     duration=0.05)
    assert "Painleve" in e.value.signal and e.value.time < 0.05
    assert float(e.value.signal.split("1 - mu dlambda = ")[1].split(",")[0]) < 0


@pytest.mark.parametrize("name", ["ur5", "tiago"])
def test_odometry_map_of_other_bases(name):
    """Bases that drive along their x axis (the ur5 scenario's base, TIAGo's own wheels): M is
    the differential drive's map with each robot's r and b, forward along x; the motor-side
    steps follow each motor's gear ratio, and a prismatic joint (TIAGo's torso, G_r = 1000)
    keeps its linear resolution."""
    path = ROOT / "scenarios" / f"{name}.toml"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MobmanWarning)
        setup = build(parse_scenario(path.read_text() + "\n[sensors.encoders]\n", path=path))
    robot = setup.robot
    r, b = robot.wheel_radius, robot.half_track
    lay = sensor_layout(setup.plant)
    np.testing.assert_allclose(lay.odometry, [[r / 2, r / 2], [0, 0], [-r / (2 * b), r / (2 * b)]],
                               atol=1e-12)
    G = np.abs(np.broadcast_to(setup.plant.motors.G_r, (setup.plant.motors.n_motors,)))
    np.testing.assert_array_equal(lay.gear[setup.plant.drives.actuated_v_indices], G)
    assert not lay.gear[list(lay.base)].any()
    _, step = encoder_noise_and_steps(EncoderSpec(counts_per_rev=4096, linear_resolution=1e-5),
                                      lay)
    for i in range(3, robot.nv):
        want = 1e-5 if lay.linear[i] else 2 * math.pi / (4096 * lay.gear[i])
        assert step[i] == pytest.approx(want, rel=1e-15), robot.joint_names[i]
    assert lay.linear[3:].any() == (name == "tiago")
