"""The Gymnasium environment (issue 31, points 2-3): mobman/ForceMotion-v0 and its options.

``check_env`` on the registered paper task and on a scenario with sensor models; the action
kinds; a zero residual equal to the shipped controller's run; the reward's terms; the episode's
ends; seeded resets; the replay page; the vectorized environments (their worker processes
ended); the residual-CMA example for a few hundred steps.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import mobman_pin.gym as mg  # noqa: E402
from mobman_pin.gym import ENV_ID, ForceMotionEnv, RewardWeights  # noqa: E402
from mobman_pin.scenarios import parse_scenario  # noqa: E402

pytestmark = pytest.mark.xdist_group("gym")

ROOT = Path(__file__).resolve().parents[1]
PAPER = (ROOT / "scenarios" / "paper.toml").read_text()
SENSORS = """
[sensors.encoders]
counts_per_rev = 4096
noise_std = 1e-4
[sensors.velocity]
kind = "differentiated"
cutoff_hz = 200.0
[sensors.force]
noise_std = 0.2
bias = 0.1
[sensors.current]
noise_std = 0.01
"""

#: check_env's advice that is expected here: observations in physical units are unbounded,
#: and the physical action box is not [-1, 1] (normalize=True gives that).
EXPECTED = ("infinity", "symmetric and normalized")


def sensor_scenario():
    return parse_scenario(PAPER + SENSORS, path=ROOT / "scenarios" / "paper.toml")


def _check(env, expected=EXPECTED):
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    other = [str(w.message) for w in caught
             if not any(e in str(w.message) for e in expected)]
    assert not other, other


def test_registered_on_import_and_checked_by_check_env(tmp_path):
    assert ENV_ID in gym.registry and gym.registry[ENV_ID].kwargs == {"scenario": "paper"}
    env = gym.make(ENV_ID, duration=0.05)
    try:
        base = env.unwrapped
        assert isinstance(base, ForceMotionEnv) and base.spec.id == ENV_ID
        assert base.action_space.shape == (4,) and base.motor_names[0] == "wheel_left"
        # the paper's drives give no rated current or supply: the documented fallbacks
        assert np.all(base.action_limit == mg.FALLBACK_CURRENT)
        lay = base.layout
        assert lay.size == base.observation_space.shape[0] == 1 + 7 + 7 + 4 + 1 + 3 + 3 + 1 + 3 + 3 + 1
        assert list(lay.slices)[:2] == ["t", "q"] and lay.motion == ("base_y", "base_theta",
                                                                    "arm_joint1")
        _check(env)
    finally:
        env.close()
    # the module path form imports the module itself; normalize=True leaves only the
    # unbounded observation's advice
    env = gym.make("mobman_pin.gym:" + ENV_ID, duration=0.05, normalize=True)
    try:
        assert np.all(env.action_space.high == 1.0)
        _check(env, expected=("infinity",))
    finally:
        env.close()


def test_check_env_on_a_scenario_with_sensor_models():
    env = gym.make(ENV_ID, scenario=sensor_scenario(), duration=0.05)
    try:
        _check(env)
        base = env.unwrapped
        a = np.full(4, 0.5)

        def episode(seed):
            obs = [env.reset(seed=seed)[0]]
            obs += [env.step(a)[0] for _ in range(10)]
            return np.array(obs)

        one, again, other = episode(3), episode(3), episode(4)
        assert np.array_equal(one, again)  # a seeded reset repeats the sensor noise
        f = slice(*base.layout.slices["lambda"])
        assert not np.array_equal(one[:, f], other[:, f])  # another seed, other noise
        # the observation is the measurement: the force sensor's noise, not the truth
        env.reset(seed=3)
        obs, _, _, _, _ = env.step(a)
        st = base.last_step
        lam = base.layout.part(obs, "lambda")
        np.testing.assert_array_equal(lam, st.force_measured)
        assert not np.allclose(lam, st.force, atol=1e-3)
        # unseeded resets continue the seeded sequence: the same after the same seed
        env.reset(seed=5)
        s1 = env.reset()[1]["seed"]
        env.reset(seed=5)
        assert env.reset()[1]["seed"] == s1 and s1 is not None
    finally:
        env.close()


def test_zero_residual_is_the_shipped_controller():
    """action='residual' with zero actions steps the scenario's controller exactly as
    simulate does (to 1e-12), on the default engine."""
    from mobman_pin.scenarios.runner import run_scenario

    T = 0.05
    env = ForceMotionEnv("paper", action="residual", duration=T)
    try:
        env.reset()
        zero = np.zeros(4)
        n, done = 0, False
        while not done:
            _, r, term, trunc, info = env.step(zero)
            done = term or trunc
            n += 1
        assert trunc and not term and n == round(T / env.dt)
        mine = env.simulation.result()
    finally:
        env.close()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res, _, _ = run_scenario(ROOT / "scenarios" / "paper.toml", progress=False, duration=T)
    for name in ("q", "v", "I", "lambda_h"):
        assert mine[name].shape == res[name].shape
        np.testing.assert_allclose(mine[name], res[name], rtol=0, atol=1e-12, err_msg=name)


def test_action_kinds_and_bounds():
    for kind, bound in (("current", mg.FALLBACK_CURRENT), ("voltage", mg.FALLBACK_VOLTAGE),
                        ("residual", mg.FALLBACK_CURRENT)):
        env = ForceMotionEnv("paper", action=kind, duration=0.01)
        try:
            assert np.all(env.action_space.high == bound) and np.all(env.action_space.low == -bound)
            env.reset(seed=0)
            obs, r, term, trunc, info = env.step(np.zeros(4))
            assert np.isfinite(obs).all() and np.isfinite(r) and not term
            assert info["t"] == pytest.approx(env.dt)
        finally:
            env.close()
    env = ForceMotionEnv("paper", action="voltage", action_limit=[12.0, 12.0, 24.0, 24.0],
                         duration=0.01)
    try:
        assert env.action_space.high.tolist() == [12.0, 12.0, 24.0, 24.0]
    finally:
        env.close()
    with pytest.raises(ValueError, match="action must be one of"):
        ForceMotionEnv("paper", action="torque")


def test_current_references_are_followed():
    """The PI current loop makes the motors' currents follow the action's references."""
    env = ForceMotionEnv("paper", action="current", duration=0.05)
    try:
        env.reset()
        ref = np.array([1.0, -1.0, 2.0, -2.5])
        for _ in range(40):  # 20 ms: the loop's slowest pole is 500 1/s
            obs, *_ = env.step(ref)
        I = env.layout.part(obs, "I")
        # within 5 %: the rising back-EMF of the accelerating joints (its nominal feed-forward
        # 0.8 x the true K_e) leaves the PI loop a small lag
        np.testing.assert_allclose(I, ref, rtol=0.05)
    finally:
        env.close()


def test_reward_terms_and_weights():
    def first_step(weights, scenario="paper"):
        env = ForceMotionEnv(scenario, reward=weights, duration=0.01)
        try:
            env.reset(seed=0)
            for _ in range(3):
                _, r, _, _, info = env.step(np.full(4, 0.5))
            # the terms are the plant's truth (with or without sensor models)
            q, _, I = env.simulation.state()
            st, w = env.last_step, env.weights
            ref = st.reference
            lay = env.layout
            e_z = q[[lay.joint_names.index(n) for n in lay.motion]] - ref.zeta
            e_f = st.force - ref.lambda_d
            assert info["tracking"] == pytest.approx(-env.dt * w.tracking * e_z @ e_z, rel=1e-12)
            assert info["force"] == pytest.approx(-env.dt * w.force * e_f @ e_f, rel=1e-12)
            assert info["effort"] == pytest.approx(
                -env.dt * w.effort * np.sum((I / env.action_limit) ** 2), rel=1e-12)
            return r, info
        finally:
            env.close()

    first_step(None, sensor_scenario())  # the noisy measurement is not what the reward reads

    r, info = first_step(None)
    assert r == pytest.approx(info["tracking"] + info["force"] + info["effort"], rel=1e-12)
    assert info["tracking"] < 0 and info["force"] <= 0 and info["effort"] <= 0
    r2, info2 = first_step({"tracking": 200.0})
    assert info2["tracking"] == pytest.approx(2 * info["tracking"], rel=1e-12)
    assert info2["force"] == pytest.approx(info["force"], rel=1e-12)
    # the paper starts at y, theta, theta1 = 2 m, 0.6 rad, 0.5 rad with the desired ones 0:
    # the tracking term is -w dt ||e||^2
    assert info["tracking"] == pytest.approx(-100.0 * 5e-4 * (4 + 0.36 + 0.25), rel=0.02)
    with pytest.raises(ValueError, match="unknown reward weights"):
        RewardWeights.of({"speed": 1.0})
    with pytest.raises(ValueError, match="must be a finite number >= 0"):
        RewardWeights(tracking=-1.0)


def test_episode_ends_truncated_at_the_duration_and_refuses_more_steps():
    env = ForceMotionEnv("paper", duration=0.01, periods_per_step=4)
    try:
        env.reset()
        ends = [env.step(np.zeros(4))[2:4] for _ in range(5)]
        assert ends == [(False, False)] * 4 + [(False, True)]
        with pytest.raises(RuntimeError, match="call reset"):
            env.step(np.zeros(4))
        obs, info = env.reset()
        assert info["t"] == 0.0 and obs[0] == 0.0
    finally:
        env.close()


def test_render_writes_the_replay_page(tmp_path):
    out = tmp_path / "episode.html"
    env = ForceMotionEnv("paper", duration=0.05, render_mode="html", render_path=out)
    try:
        env.reset()
        for _ in range(20):
            env.step(np.zeros(4))
        html = env.render()
        assert isinstance(html, str) and html.lstrip().lower().startswith("<!doctype html")
        assert out.read_text(encoding="utf-8") == html
    finally:
        env.close()


def test_vectorized_environments_sync_and_async():
    sync = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="sync", duration=0.01)
    try:
        obs, _ = sync.reset(seed=1)
        assert obs.shape == (3, sync.single_observation_space.shape[0])
        acts = np.zeros((3, 4))
        for _ in range(5):
            obs, r, term, trunc, info = sync.step(acts)
        assert r.shape == (3,) and np.all(r == r[0])  # the same task, the same action
    finally:
        sync.close()
    asyn = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="async", duration=0.01)
    procs = list(asyn.processes)
    try:
        assert all(p.is_alive() for p in procs)
        obs, _ = asyn.reset(seed=1)
        for _ in range(25):  # past the 20-step episode: the sub-environments reset themselves
            obs, r, term, trunc, info = asyn.step(np.zeros((2, 4)))
        assert obs.shape == (2, asyn.single_observation_space.shape[0])
        assert np.isfinite(obs).all()
    finally:
        asyn.close(terminate=True)
        for p in procs:
            p.join(timeout=30)
    assert not any(p.is_alive() for p in procs)


def test_the_residual_cma_example_runs_briefly(tmp_path):
    """examples/residual_cma.py for a few hundred steps: 1 generation of 2 candidates on
    0.02 s episodes (40 steps each: 5 episodes = 200 steps) and the 0.01 s evaluation (40),
    its record and figure."""
    rec, fig = tmp_path / "r.json", tmp_path / "r.png"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    p = subprocess.run([sys.executable, str(ROOT / "examples" / "residual_cma.py"),
                        "--duration", "0.02", "--generations", "1", "--popsize", "2",
                        "--eval-duration", "0.01",
                        "--record", str(rec), "--figure", str(fig)],
                       capture_output=True, text=True, timeout=600, env=env, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "return before" in p.stdout and "return after" in p.stdout
    data = json.loads(rec.read_text())
    s = data["search"]
    assert s["evaluations"] == 3 and len(s["history"]) == 1
    assert s["best_return"] >= s["baseline_return"]
    assert data["before"]["return"] == pytest.approx(s["baseline_return"], rel=1e-12)
    assert data["after"]["return"] == pytest.approx(s["best_return"], rel=1e-12)
    assert data["env_steps"] == 5 * 40
    ev = data["evaluation"]  # both controllers once more, 0.01 s (20 steps)
    assert ev["duration_s"] == 0.01 and ev["before"]["steps"] == ev["after"]["steps"] == 20
    assert fig.stat().st_size > 10_000


def test_residual_policy_shape_and_zero_action():
    from mobman_pin.gym.residual import LinearResidualPolicy

    env = ForceMotionEnv("paper", action="residual", duration=0.01)
    try:
        pol = LinearResidualPolicy(env.layout, env.action_limit)
        assert pol.shape == (4, 3 + 3 + 1 + 1) and pol.n_params == 32
        obs, _ = env.reset()
        assert np.array_equal(pol(obs), np.zeros(4))
        pol.set_weights(np.full(32, 1e3))
        assert np.all(np.abs(pol(obs)) <= env.action_limit)  # clipped to the bounds
        with pytest.raises(ValueError, match="32 weights"):
            pol.set_weights(np.zeros(3))
    finally:
        env.close()


def test_import_without_gymnasium_names_the_extra():
    code = ("import sys\nsys.modules['gymnasium'] = None\n"
            "from mobman_pin.exceptions import MissingExtraError\n"
            "try:\n    import mobman_pin.gym\nexcept MissingExtraError as e:\n    print(e)\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120, env=env, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    assert "pip install 'mobman-pin[gym]'" in p.stdout and "gymnasium" in p.stdout


def test_the_notebook_executes(tmp_path):
    """notebooks/learn_residual.ipynb runs top to bottom (0.02 s episodes, 1 generation of 2)
    and draws its figure."""
    import nbformat
    from nbclient import NotebookClient

    path = ROOT / "notebooks" / "learn_residual.ipynb"
    nb = nbformat.read(path, as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), \
        "commit the notebook without outputs"
    short = {"MOBMAN_NOTEBOOK_DURATION": "0.02", "MOBMAN_NOTEBOOK_GENERATIONS": "1",
             "MOBMAN_NOTEBOOK_POPSIZE": "2"}
    old = {k: os.environ.get(k) for k in short}
    os.environ.update(short)
    try:
        NotebookClient(nb, timeout=600, kernel_name="python3",
                       resources={"metadata": {"path": str(ROOT)}}).execute()
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    text = "".join(o.get("text", "") for c in nb.cells for o in c.get("outputs", []))
    assert "return before" in text and "generation 1/1" in text
    assert sum("image/png" in o.get("data", {}) for c in nb.cells
               for o in c.get("outputs", [])) == 1



def test_terminated_on_contact_loss_when_the_contact_is_unilateral():
    """A unilateral contact: lifting the tool (the force motor's current reference +20 A)
    ends the episode at once, terminated; the bilateral paper task only reports it."""
    P = ROOT / "scenarios" / "paper.toml"
    sc = parse_scenario(PAPER.replace("offset = 0.7        # [m]",
                                      "offset = 0.7\nunilateral = true\n"), path=P)
    lift = np.array([0.0, 0.0, 0.0, 20.0])
    env = ForceMotionEnv(sc, duration=0.05)
    try:
        assert env.terminate_on_contact_loss
        env.reset()
        _, r, term, trunc, info = env.step(lift)
        assert term and not trunc and "contact_loss" in info["events"] and info["fault"] is None
        assert r > -env.weights.fault  # no fault penalty for a contact loss
    finally:
        env.close()
    env = ForceMotionEnv("paper", duration=0.01)
    try:
        assert not env.terminate_on_contact_loss
        env.reset()
        lost, term, trunc = 0, False, False
        while not (term or trunc):  # the same lift: the (bilateral) surface would pull
            _, _, term, trunc, info = env.step(lift)
            lost += "contact_loss" in info["events"]
        assert trunc and not term and lost > 0
    finally:
        env.close()


def test_terminated_on_a_fault_with_the_penalty():
    """A controller whose current loop fails: the step is terminated, info names the fault,
    the reward is the fault penalty."""
    from mobman_pin.control import Controller, CurrentLoop

    class Broken(CurrentLoop):
        def __init__(self, m):
            super().__init__()
            self.I_ref = np.zeros(m)

        def voltage(self, I):
            return np.zeros_like(I)

        def implicit_step(self, I, emf, motors, h):
            raise RuntimeError("the drive broke")

    class BrokenDrive(Controller):
        name = "broken_drive"

        def update(self, meas, ref):
            return Broken(len(meas.I))

    env = ForceMotionEnv("paper", action="residual", controller=BrokenDrive(), duration=0.05,
                         reward={"fault": 50.0})
    try:
        env.reset()
        obs, r, term, trunc, info = env.step(np.zeros(4))
        assert term and not trunc and "fault" in info["events"]
        assert "ControllerFaultError" in info["fault"] and "the drive broke" in info["fault"]
        assert r == pytest.approx(-50.0 + info["tracking"] + info["force"] + info["effort"])
        assert np.isfinite(obs).all()
        with pytest.raises(RuntimeError, match="call reset"):
            env.step(np.zeros(4))
    finally:
        env.close()


@pytest.mark.parametrize("engine", [None, "python"])
def test_the_observation_is_the_named_fields(engine):
    """The observation read from the engines' packed measurement and reference (one linear
    map) equals the one built from the Step's named fields, entry for entry, exactly."""
    for sc in ("paper", sensor_scenario()):
        env = ForceMotionEnv(sc, engine=engine, duration=0.02)
        try:
            env.reset(seed=2)
            lay = env.layout
            for _ in range(30):
                obs, *_ = env.step(np.full(4, 0.3))
                st = env.last_step
                m, r = st.measurement, st.reference
                zi = [lay.joint_names.index(n) for n in lay.motion]
                named = np.concatenate(((m.t,), m.q, m.v, m.I, m.lambda_h, r.zeta, r.zeta_dot,
                                        r.lambda_d, m.q[zi] - r.zeta, m.v[zi] - r.zeta_dot,
                                        m.lambda_h - r.lambda_d))
                np.testing.assert_array_equal(obs, named)
        finally:
            env.close()
