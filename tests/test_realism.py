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

from mobman_pin.contact import contact_loss_report
from mobman_pin.exceptions import ScenarioError
from mobman_pin.runner import ContactLossWarning, build, run_scenario, select_engine
from mobman_pin.scenarios import parse_scenario
from mobman_pin.sensors import first_order_beta, linear_coordinates, quantize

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
        warnings.simplefilter("ignore", ContactLossWarning)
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
    with pytest.raises(ScenarioError, match="contact.unilateral"):
        paper(contact="unilateral = 1\n")
    with pytest.raises(ScenarioError, match="contact.friction.v_eps"):
        paper(contact="friction = { mu = 0.2, v_eps = 0.0 }\n")


def test_engine_selection_names_the_realism_parts():
    setup = build(paper())
    assert select_engine(setup, "auto", "ab2")[0] in ("compiled", "python")
    ideal_engine = select_engine(setup, "auto", "ab2")
    setup = build(paper("[sensors.force]\nnoise_std = 0.1\n"))
    which, why = select_engine(setup, "auto", "ab2")
    if ideal_engine[0] == "compiled":
        assert which == "python" and "sensor models [sensors] (force)" in why
    setup = build(paper(contact="unilateral = true\nfriction = { mu = 0.3 }\n"))
    which, why = select_engine(setup, "auto", "ab2")
    if ideal_engine[0] == "compiled":
        assert which == "python"
        assert "unilateral contact" in why and "contact friction (mu = 0.3" in why


# -- sensor models ----------------------------------------------------------------------------------


def test_zero_noise_sensors_give_exactly_the_ideal_run():
    zero = ("[sensors.encoders]\ncounts_per_rev = 0\nnoise_std = 0.0\n"
            "[sensors.velocity]\nkind = 'measured'\nnoise_std = 0.0\n"
            "[sensors.force]\nnoise_std = 0.0\nbias = 0.0\n"
            "[sensors.current]\nnoise_std = 0.0\nresolution = 0.0\n")
    ideal, _ = run(paper(), 0.1, engine="python")
    real, summary = run(paper(zero), 0.1)
    assert summary["info"]["engine"] == "python"
    for name in ideal.signals:
        np.testing.assert_array_equal(real[name], ideal[name], err_msg=name)
    # the measured signals are logged beside the truth, and equal it here
    np.testing.assert_array_equal(real["q_meas"], real["q"])
    np.testing.assert_array_equal(real["lambda_meas"], real["lambda_h"])


@pytest.fixture(scope="module")
def noisy():
    """All four channels with noise (no delay, no filter): 0.25 s, 501 samples."""
    sc = paper("[sensors.encoders]\ncounts_per_rev = 4096\nlinear_resolution = 1e-3\n"
               "noise_std = 2e-4\nlinear_noise_std = 1e-4\n"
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
    res, _ = noisy
    e = (res["v_meas"] - res["v"]).ravel()
    assert abs(e.mean()) < 4 * 0.01 / math.sqrt(e.size)
    assert abs(e.std() / 0.01 - 1) < 4 * math.sqrt(1 / (2 * e.size))


def test_encoder_quantization_step_and_noise(noisy):
    res, setup = noisy
    lin = linear_coordinates(setup.robot)
    assert lin[setup.robot.joint_index("base_x")] and lin[setup.robot.joint_index("base_y")]
    assert not lin[setup.robot.joint_index("base_theta")]
    step = np.where(lin, 1e-3, 2 * math.pi / 4096)
    qm = res["q_meas"]
    counts = qm / step
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)  # on the grid
    # quantize(q + noise): the error's variance is noise^2 + step^2 / 12
    e = (qm - res["q"])
    for mask, std in ((lin, 1e-4), (~lin, 2e-4)):
        ej = e[:, mask].ravel()
        s = step[mask][0]
        assert np.abs(ej).max() < s / 2 + 5 * std
        expected = std**2 + s**2 / 12
        assert abs(ej.var() / expected - 1) < 0.25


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

RAMP = "kind = 'ramp'\ninitial = 10.0\nsetpoint = -10.0\nstart = 0.3\nduration = 1.0"


@pytest.mark.parametrize("engine", ["auto", "python"])
def test_contact_loss_reported_where_lambda_crosses_zero(engine):
    """lambda_d ramps from 10 to -10 N over [0.3, 1.3] s: zero at 0.8 s."""
    dur = 1.0 if engine == "auto" else 0.85
    sc = paper(force=RAMP, log_every=10)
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
