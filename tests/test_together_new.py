"""This session's new capabilities tried across each other, on robots they were not built on.

* ``mobman_pin.Simulation`` on example-robot-data robots of tests/data/erd (the UR5, iCub with
  its legs locked, the flying arm of Borinot), both engines: ``step(None)`` to the end equals
  ``run_scenario`` to 1e-12 of every signal's scale (same info); ``save(out)`` writes a folder
  ``mobman replay`` and ``mobman describe <out>/scenario.toml`` accept; with every sensor model
  (the velocity projection of issue 33 on the compiled engine) stepped by hand equals
  ``run_scenario`` too.
* ``mobman/ForceMotion-v0`` on a corpus robot: its action Box is the drives' limits the
  Simulation reports (rated current, supply), the observations are finite and in the space.
* The campaign worker cache with a corpus robot with noisy sensors and a plant parameter (the
  true mass scale): ``mobman campaign`` with and without ``--no-reuse`` gives the same rows and
  run summaries; the samples' noise seeds differ, their automatic start pose does not.
* ``[simulation] seed`` (the sensors' noise) leaves the automatic start pose alone.

The CLI is called in-process through ``mobman_pin.cli.main.main`` (as tests/test_cli.py and
tests/test_campaigns.py do); the campaign's one-worker LocalCluster is closed by run_campaign.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from _sensors import ENGINES, SENSORS

from mobman_pin import Simulation, run_scenario
from mobman_pin.cli.main import main
from mobman_pin.scenarios import load_scenario, parse_scenario
from mobman_pin.sim import _engine

pytestmark = [pytest.mark.xdist_group("together_new"), pytest.mark.filterwarnings("ignore")]

ROOT = Path(__file__).resolve().parents[1]
ERD = ROOT / "tests" / "data" / "erd"
#: robots none of the new features was built or tested on (a fixed arm on a base, a humanoid
#: with locked legs, torso and arm, a drone's arm)
ROBOTS = ["ur5", "icub", "borinot"]
DURATION = 0.05  # [s]



def _corpus(name: str):
    return load_scenario(ERD / f"{name}.toml")


def _with_sensors(name: str, seed: int = 4):
    """A corpus scenario with every sensor model (noisy), seeded."""
    path = ERD / f"{name}.toml"
    text = path.read_text() + f"\n[simulation]\nduration = 10.0\nseed = {seed}\n" + SENSORS
    return parse_scenario(text, path=path)


def assert_same(a, b, tol: float = 1e-12) -> None:
    """Every signal of b in a, the same shape, NaNs in the same places, within tol of its scale."""
    assert set(a.signals) == set(b.signals)
    for k in b.signals:
        x, y = np.asarray(a[k], float), np.asarray(b[k], float)
        assert x.shape == y.shape, k
        assert np.array_equal(np.isnan(x), np.isnan(y)), k
        if not np.isfinite(y).any():
            continue
        scale = max(float(np.nanmax(np.abs(y))), 1e-300)
        err = float(np.nanmax(np.abs(x - y))) / scale
        assert err <= tol, f"{k}: {err:.3g} of its scale"


def _info(res) -> dict:
    return {k: v for k, v in res.info.items() if k != "wall_time_s"}


def _step_to_end(sim: Simulation) -> int:
    step = sim.reset()
    n = 0
    while not step.done:
        step = sim.step()
        n += 1
    assert step.fault is None, step.fault
    return n


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("robot", ROBOTS)
def test_a_corpus_robot_stepped_by_hand_equals_run_scenario_and_its_folder_replays(
        robot, engine, tmp_path, capsys):
    sim = Simulation(_corpus(robot), engine=engine, duration=DURATION)
    n = _step_to_end(sim)
    assert n == round(DURATION / sim.dt_control)
    ref, _, _ = run_scenario(_corpus(robot), engine=engine, duration=DURATION, progress=False)
    got = sim.result()
    assert got.info["engine"] == engine
    assert_same(got, ref)
    assert repr(_info(got)) == repr(_info(ref))
    out = sim.save(tmp_path / "run")
    capsys.readouterr()
    assert main(["replay", str(out), "--out", str(tmp_path / "r.html")]) == 0
    assert (tmp_path / "r.html").stat().st_size > 10_000
    assert main(["describe", str(out / "scenario.toml")]) == 0
    text = capsys.readouterr().out
    assert sim.motor_names[0] in text


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("robot", ["ur5", "borinot"])
def test_a_corpus_robot_with_sensor_models_stepped_by_hand_equals_run_scenario(
        robot, engine, tmp_path):
    """The measured velocities are estimated (projected on the constraints on the compiled
    engine, issue 33) inside the loop the Simulation steps: the same run as run_scenario's. The
    saved folder's scenario.toml (the start pose, gains and seed pinned) runs it again."""
    sim = Simulation(_with_sensors(robot), engine=engine, duration=DURATION)
    step = sim.reset()
    for _ in range(5):
        step = sim.step()
    # the sensors are on: what the controller sees is not the truth
    assert np.abs(step.measurement.q - sim.q).max() > 0
    assert np.abs(step.force_measured - step.force).max() > 1e-3
    while not step.done:
        step = sim.step()
    assert step.fault is None
    ref, _, _ = run_scenario(_with_sensors(robot), engine=engine, duration=DURATION,
                             progress=False)
    assert_same(sim.result(), ref)
    assert repr(_info(sim.result())) == repr(_info(ref))
    out = sim.save(tmp_path / "run")
    again, _, _ = run_scenario(load_scenario(out / "scenario.toml"), engine=engine,
                               duration=DURATION, progress=False)
    assert_same(again, ref)


def test_the_noise_seed_leaves_the_start_pose_alone():
    """[simulation] seed seeds the sensors' noise only: the automatic start pose of a corpus
    robot is the same at any seed (the search's restarts took it before: iCub's arm started
    0.44 rad apart at seeds 0 and 4, HexTilt's found no pose at seed 4), so Simulation(seed=s)
    and reset(seed=s) start from the same state."""
    a = Simulation(_with_sensors("icub", seed=0), engine="compiled" if _engine.available()
                   else "python", duration=0.01)
    b = Simulation(_with_sensors("icub", seed=0), engine=a.engine, seed=4, duration=0.01)
    sa, sb = a.reset(seed=4), b.reset()
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(sa.measurement.q, sb.measurement.q)
    np.testing.assert_array_equal(sa.measurement.lambda_h, sb.measurement.lambda_h)
    c = Simulation(_with_sensors("hextilt", seed=4), engine=a.engine, duration=0.01)
    assert c.reset().fault is None


# ------------------------------------------------------------------------------ gymnasium


@pytest.mark.parametrize("action", ["current", "voltage"])
def test_the_gym_env_on_a_corpus_robot(action):
    gym = pytest.importorskip("gymnasium")
    import mobman_pin.gym  # noqa: F401  (registers the env)

    path = ERD / "ur5.toml"
    env = gym.make("mobman/ForceMotion-v0", scenario=str(path), action=action, duration=0.02)
    try:
        sim = Simulation(_corpus("ur5"), duration=0.02)
        lim = sim.limits
        box = env.action_space
        assert box.shape == (sim.n_motors,) == (8,)  # two wheels, six arm joints
        drive = lim.I_rated if action == "current" else lim.v_max
        assert drive is not None and np.isfinite(drive).all()  # the UR5's URDF and drives
        np.testing.assert_array_equal(box.high, drive)
        np.testing.assert_array_equal(box.low, -drive)
        assert tuple(env.unwrapped.motor_names) == tuple(sim.motor_names)
        obs, info = env.reset(seed=1)
        assert env.observation_space.contains(obs) and np.isfinite(obs).all()
        rng = np.random.default_rng(0)
        for _ in range(8):
            a = 0.05 * rng.uniform(box.low, box.high)
            obs, reward, terminated, truncated, info = env.step(a)
            assert env.observation_space.contains(obs) and np.isfinite(obs).all()
            assert np.isfinite(reward) and reward <= 0.0
            assert not terminated
        assert info["t"] == pytest.approx(8 * sim.dt_control)
    finally:
        env.close()


#: what a zero residual must give as run_scenario does, every sample: the trajectory, the drives,
#: the contact and the reference (I_ref and the controller's diag_* signals: see the test)
TRAJECTORY = ("t", "q", "v", "I", "voltage", "tau", "saturated", "lambda_h", "lambda_d", "h",
              "contact_point", "zeta", "zeta_d", "zeta_dot_d")


@pytest.mark.parametrize("engine", ENGINES)
def test_a_zero_residual_on_a_corpus_robot_with_sensors_is_its_controller(engine):
    """action='residual' with zero actions on Borinot's arm with every sensor model: the
    scenario's own controller's run as run_scenario gives it (every trajectory signal to 1e-12
    of its scale). The current reference I_ref equals but at the last instant t = duration,
    where the env gives no command (the episode is truncated) and the Simulation records the
    last period's command again, where run_scenario updates the controller once more (the
    same on the paper's task; reported on the board, mobman_pin/gym is H2's)."""
    gym = pytest.importorskip("gymnasium")
    import mobman_pin.gym  # noqa: F401  (registers the env)

    env = gym.make("mobman/ForceMotion-v0", scenario=_with_sensors("borinot"),
                   action="residual", engine=engine, duration=DURATION)
    try:
        obs, _ = env.reset()
        zero = np.zeros(env.action_space.shape)
        n, done = 0, False
        while not done:
            obs, reward, term, trunc, info = env.step(zero)
            assert env.observation_space.contains(obs) and np.isfinite(obs).all()
            done = term or trunc
            n += 1
        assert trunc and not term and n == round(DURATION / env.unwrapped.dt)
        mine = env.unwrapped.simulation.result()
    finally:
        env.close()
    ref, _, _ = run_scenario(_with_sensors("borinot"), engine=engine, duration=DURATION,
                             progress=False)
    assert mine.info["engine"] == engine
    for k in TRAJECTORY:
        x, y = np.asarray(mine[k], float), np.asarray(ref[k], float)
        assert x.shape == y.shape and np.array_equal(np.isnan(x), np.isnan(y)), k
        scale = max(float(np.nanmax(np.abs(y))), 1e-300)
        assert float(np.nanmax(np.abs(x - y))) <= 1e-12 * scale, k
    x, y = np.asarray(mine["I_ref"]), np.asarray(ref["I_ref"])
    np.testing.assert_allclose(x[:-1], y[:-1], rtol=0, atol=1e-12 * np.abs(y).max())


# ------------------------------------------------------------------------------ campaign reuse

CAMPAIGN = """\
name = "erd-reuse"
scenario = "{scenario}"
controllers = ["robust"]
samples = 2
seed = 11
[run]
keep = "all"
engine = "{engine}"
duration = 0.05
[parameters.plant.true]
mass_scale = {{ kind = "uniform", low = 0.9, high = 1.1 }}
"""


SCRATCH = re.compile(r"/worker-[^/]+/")


def _flat(x, path=""):
    if isinstance(x, dict):
        for k, v in x.items():
            yield from _flat(v, f"{path}.{k}")
    elif isinstance(x, (list, tuple)):
        for i, v in enumerate(x):
            yield from _flat(v, f"{path}[{i}]")
    else:
        yield path, x


def _same_summary(a: dict, b: dict, what: str) -> None:
    """Equal summaries but for the machine's timings and the versions."""
    def keep(k: str) -> bool:
        return "wall_time" not in k and not k.startswith((".info.", ".versions"))

    fa = [(k, v) for k, v in _flat(a) if keep(k)]
    fb = [(k, v) for k, v in _flat(b) if keep(k)]
    assert [k for k, _ in fa] == [k for k, _ in fb], what
    for (k, va), (_, vb) in zip(fa, fb, strict=True):
        if isinstance(va, float) and isinstance(vb, float) and not (
                math.isnan(va) and math.isnan(vb)):
            assert va == pytest.approx(vb, rel=1e-12, abs=1e-12), f"{what}: {k}"
        elif isinstance(va, str) and isinstance(vb, str):
            # the robot's files are the worker's copy of the campaign's (its scratch folder)
            assert SCRATCH.sub("<worker>/", va) == SCRATCH.sub("<worker>/", vb), f"{what}: {k}"
        else:
            assert va == vb, f"{what}: {k}"


def test_a_corpus_robot_campaign_with_and_without_reuse(tmp_path):
    pytest.importorskip("distributed")
    from mobman_pin import campaigns

    engine = "compiled" if _engine.available() else "python"
    # iCub with noisy sensors: each sample draws its own [simulation] seed
    scenario = tmp_path / "icub.toml"
    scenario.write_text((ERD / "icub.toml").read_text() + "\n[simulation]\nduration = 10.0\n"
                        + SENSORS)
    path = tmp_path / "c.toml"
    path.write_text(CAMPAIGN.format(scenario=scenario, engine=engine))
    tables = {}
    for flag in ([], ["--no-reuse"]):
        out = tmp_path / ("fresh" if flag else "reuse")
        assert main(["campaign", str(path), "--out", str(out), "--workers", "1", "--quiet",
                     "--no-report", *flag]) == 0
        tables[bool(flag)] = out
    a, b = (campaigns.load(tables[f]).drop(columns=["wall_time_s", "loop_time_s", "host",
                                                    "folder"])
            .sort_values("run_id").reset_index(drop=True) for f in (False, True))
    assert len(a) == len(b) == 2
    assert set(a["status"]) == {"ok"}
    assert a["param.plant.true.mass_scale"].nunique() == 2  # two plants
    assert a["peak.torque"].nunique() == 2  # which the runs feel
    for col in a.columns:
        x, y = a[col].to_numpy(), b[col].to_numpy()
        if x.dtype.kind == "f":
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12, err_msg=col)
        else:
            assert list(x) == list(y), col
    starts = []
    for run_id in a["run_id"]:
        sa = json.loads((tables[False] / "runs" / run_id / "summary.json").read_text())
        sb = json.loads((tables[True] / "runs" / run_id / "summary.json").read_text())
        _same_summary(sa, sb, run_id)
        starts.append((sa["scenario"]["simulation"]["seed"], sa["scenario"]["initial"]))
    # the samples' noise differs, their start pose does not
    assert starts[0][0] != starts[1][0] and starts[0][1] == starts[1][1]
    assert len(starts[0][1]["position"]) > 3  # the arm joints the search chose
    # a kept run folder of the campaign replays once its cluster (and the worker's copies of
    # the robot's files) is gone
    run = tables[False] / "runs" / a["run_id"][0]
    assert main(["replay", str(run), "--out", str(tmp_path / "r.html")]) == 0
    assert (tmp_path / "r.html").stat().st_size > 10_000
    assert main(["describe", str(run / "scenario.toml")]) == 0


@pytest.mark.parametrize("engine", ENGINES)
def test_the_worker_cache_on_a_corpus_robot_with_sensors_equals_fresh_builds(engine, tmp_path):
    """In one process (as a worker): Borinot's arm with noisy sensors, two samples of a mass
    scale and a force set-point, two controllers, run in a mixed order with one BuildCache, each
    equal to its run built afresh (summary to 1e-12, every signal); the start pose is found
    once for every sample (the noise seeds differ)."""
    from mobman_pin.campaigns import parse_campaign
    from mobman_pin.campaigns.run import materialize_files
    from mobman_pin.scenarios.reuse import BuildCache

    scenario = tmp_path / "borinot.toml"
    scenario.write_text((ERD / "borinot.toml").read_text() + "\n[simulation]\nduration = 10.0\n"
                        + SENSORS)
    text = CAMPAIGN.format(scenario=scenario, engine=engine).replace(
        '["robust"]', '["robust", "nonrobust"]').replace('keep = "all"', 'keep = "none"')
    c = parse_campaign(text + '[parameters.force]\nsetpoint = { kind = "uniform", low = 1.5, '
                       'high = 2.5 }\n', path=tmp_path / "c.toml")
    files = {n: f.read_bytes() for n, f in c.own_files().items()}
    where = materialize_files(files) / "scenario.toml" if files else c.scenario.path
    runs = [(spec.run_id, c.run_text(spec.sample, spec.controller)) for spec in c.runs()]
    assert len(runs) == 4
    cache = BuildCache()
    for i in (2, 0, 3, 1, 0):
        run_id, run_text = runs[i]
        kept, ks, _ = run_scenario(parse_scenario(run_text, path=where), None, progress=False,
                                   duration=0.03, reuse=cache)
        fresh, fs, _ = run_scenario(parse_scenario(run_text, path=where), None, progress=False,
                                    duration=0.03)
        assert kept.info["engine"] == engine
        _same_summary(ks, fs, run_id)
        assert_same(kept, fresh, tol=1e-12)
    assert cache.misses["task"] == 1 and cache.hits["task"] == 4
    assert cache.misses["models"] == 2  # one plant per sample
