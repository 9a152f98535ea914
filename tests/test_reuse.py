"""What a campaign worker keeps of the runs it built (mobman_pin/scenarios/reuse.py).

A run built from kept pieces must equal the same run built afresh: every sample's summary and
signals, to 1e-12, for the paper campaign (true link masses and inertias, nominal motors,
disturbance, start offsets), for campaigns whose samples change the robot's plant (overall
mass scale, rotor inertia, contact height, gains, force) and a humanoid with
``locked_prefixes`` (TALOS: start pose, automatic gains), in-process and on a one-worker Dask
LocalCluster (127.0.0.1, closed by run_campaign). Kept models are never handed out: what a
run or its controller changes in them reaches no other run. The cache is bounded and can be
turned off.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mobman_pin import campaigns
from mobman_pin.campaigns import load_campaign, parse_campaign
from mobman_pin.campaigns.run import materialize_files, run_campaign, run_task
from mobman_pin.resources import scenario_path
from mobman_pin.results import load as load_run
from mobman_pin.scenarios import parse_scenario, reuse
from mobman_pin.scenarios.reuse import BuildCache, fingerprint
from mobman_pin.scenarios.runner import build, run_scenario
from mobman_pin.sim import _engine

pytestmark = pytest.mark.filterwarnings("ignore")

ENGINE = "compiled" if _engine.available() else "python"
ROOT = Path(__file__).resolve().parents[1]
PAPER_CAMPAIGN = ROOT / "scenarios" / "campaigns" / "paper_robustness.toml"
TALOS = ROOT / "tests" / "data" / "any_robot" / "talos.toml"
RTOL = 1e-12


def _paper_campaign(samples: int, duration: float):
    text = PAPER_CAMPAIGN.read_text(encoding="utf-8").replace("samples = 200",
                                                              f"samples = {samples}")
    text = text.replace('[run]\nkeep = "failed"',
                        f'[run]\nkeep = "none"\nengine = "{ENGINE}"\nduration = {duration!r}')
    return parse_campaign(text, path=PAPER_CAMPAIGN)


PLANT = f"""\
name = "plant-reuse"
scenario = "{scenario_path('paper')}"
controllers = ["robust", "nonrobust"]
samples = 2
seed = 7
[run]
keep = "none"
engine = "{ENGINE}"
duration = 0.3
[parameters.plant.true]
mass_scale = {{ kind = "uniform", low = 0.8, high = 1.2 }}
[parameters.plant.true.motors]
J_m = {{ kind = "uniform", low = 0.0, high = 1e-6 }}
[parameters.contact]
offset = {{ kind = "uniform", low = 0.698, high = 0.702 }}
[parameters.force]
setpoint = {{ kind = "uniform", low = 8.0, high = 12.0 }}
[parameters.controller.gains]
K_p = {{ kind = "uniform", low = 0.8, high = 1.2 }}
"""

HUMANOID = f"""\
name = "talos-reuse"
scenario = "{TALOS}"
controllers = ["robust", "nonrobust"]
samples = 2
seed = 5
[run]
keep = "none"
engine = "{ENGINE}"
duration = 0.1
[parameters.force]
setpoint = {{ kind = "uniform", low = 8.0, high = 12.0 }}
[parameters.plant.true]
mass_scale = {{ kind = "uniform", low = 0.95, high = 1.05 }}
"""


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
    """Equal summaries (the machine's timings and the engine's own wall times left out)."""
    fa = [(k, v) for k, v in _flat(a) if "wall_time" not in k and not k.startswith(".info.")]
    fb = [(k, v) for k, v in _flat(b) if "wall_time" not in k and not k.startswith(".info.")]
    assert [k for k, _ in fa] == [k for k, _ in fb], what
    for (k, va), (_, vb) in zip(fa, fb, strict=True):
        if isinstance(va, float) and isinstance(vb, float) and not (
                math.isnan(va) and math.isnan(vb)):
            assert va == pytest.approx(vb, rel=RTOL, abs=RTOL), f"{what}: {k}"
        else:
            assert va == vb, f"{what}: {k}"


def _same_signals(a, b, what: str) -> None:
    assert sorted(a) == sorted(b), what
    for name in a:
        x, y = (np.asarray(s[name][0] if isinstance(s[name], tuple) else s[name]) for s in (a, b))
        assert x.shape == y.shape, f"{what}: {name}"
        if x.dtype.kind in "fc":
            scale = max(1.0, float(np.nanmax(np.abs(y)))) if y.size else 1.0
            np.testing.assert_allclose(x, y, rtol=RTOL, atol=RTOL * scale, err_msg=f"{what}: {name}")
        else:
            np.testing.assert_array_equal(x, y, err_msg=f"{what}: {name}")


def _scenarios(c):
    """Each run's (run id, parsed scenario), with the base scenario's files on this machine."""
    files = {n: f.read_bytes() for n, f in c.own_files().items()}
    where = materialize_files(files) / "scenario.toml" if files else c.scenario.path
    return [(spec.run_id, c.run_text(spec.sample, spec.controller), where) for spec in c.runs()]


def _compare(c, order=None) -> BuildCache:
    """Runs a campaign's scenarios with one cache (in ``order``), each against a fresh build."""
    cache = BuildCache()
    runs = _scenarios(c)
    for i in (order if order is not None else range(len(runs))):
        run_id, text, where = runs[i]
        kept, ks, _ = run_scenario(parse_scenario(text, path=where), None, progress=False,
                                   reuse=cache)
        fresh, fs, _ = run_scenario(parse_scenario(text, path=where), None, progress=False)
        _same_summary(ks, fs, run_id)
        _same_signals(kept.signals, fresh.signals, run_id)
    return cache


def test_paper_campaign_with_reuse_equals_fresh():
    c = _paper_campaign(2, 0.5)
    cache = _compare(c)
    # one robot for the campaign; the needs of a sample found once for its three controllers
    assert cache.misses["robot"] == 1 and cache.hits["robot"] == c.n_runs - 1
    assert cache.misses["needs"] == c.n_samples and cache.hits["needs"] > 0
    assert cache.hits["table"] == c.n_runs - 1  # the reference is the same in every sample


def test_plant_parameters_with_reuse_equal_fresh_in_any_order():
    c = parse_campaign(PLANT, path=Path("plant.toml").absolute())
    n = c.n_runs
    cache = _compare(c, order=[3, 0, 2, 1, 0])  # a sample after another equals it run alone
    assert cache.misses["models"] == c.n_samples  # the plant is rebuilt for each sample
    assert cache.hits["models"] == 5 - c.n_samples
    assert n == 4


def test_humanoid_with_locked_prefixes_reuses_its_robot_and_start_pose():
    c = parse_campaign(HUMANOID, path=Path("talos.toml").absolute())
    cache = _compare(c)
    assert cache.misses["robot"] == 1 and cache.hits["robot"] == c.n_runs - 1
    assert cache.misses["task"] == 1 and cache.hits["task"] == c.n_runs - 1  # the start pose
    assert cache.misses["models"] == c.n_samples


def test_a_run_changes_nothing_kept():
    """What a run (or its controller) changes in its models does not reach the next run."""
    sc = parse_scenario(scenario_path("paper").read_text(), path=scenario_path("paper"))
    cache = BuildCache()
    first = build(sc, reuse=cache)
    joint = "arm_joint1"
    was = first.nominal.model.body_inertia(joint)
    first.nominal.model.set_body_inertia(joint, mass=was[0] * 5)  # an adaptive controller
    first.plant.model.set_body_inertia(joint, mass=was[0] * 3)
    first.nominal.model.set_armature(np.full(len(first.robot.actuated_joints), 0.5))
    again = build(sc, reuse=cache)
    fresh = build(sc)
    assert cache.hits["models"] == 1
    for a, b in ((again.nominal.model, fresh.nominal.model), (again.plant.model, fresh.plant.model)):
        assert not a.shares_with(first.nominal.model) and not a.shares_with(first.plant.model)
        for j in a.robot.joint_names:
            np.testing.assert_array_equal(a.body_inertia(j)[2], b.body_inertia(j)[2])
            assert a.body_inertia(j)[0] == b.body_inertia(j)[0]
        np.testing.assert_array_equal(a.model.armature, b.model.armature)
    assert not again.nominal.model.shares_with(again.plant.model)


def test_the_cache_is_bounded_and_keys_are_exact():
    cache = BuildCache(max_entries=2)
    made = []
    for k in ("a", "b", "a", "c", "b"):
        cache.get("x", k, lambda k=k: made.append(k) or k.upper())
    assert made == ["a", "b", "c", "b"]  # "b" was the least recently used when "c" came
    assert cache.sizes() == {"x": 2} and len(cache) == 2
    assert cache.hits["x"] == 1 and cache.misses["x"] == 4
    with pytest.raises(ValueError):
        BuildCache(0)
    assert fingerprint(0.1 + 0.2) != fingerprint(0.3)  # floats keyed by their exact value
    assert fingerprint(np.array([1.0, 2.0])) != fingerprint(np.array([1.0, 2.0], np.float32))
    assert fingerprint({"a": 1, "b": [1, 2]}) == fingerprint({"a": 1, "b": (1, 2)})
    with pytest.raises(TypeError):
        fingerprint(object())


def test_reuse_can_be_turned_off(monkeypatch):
    monkeypatch.setenv("MOBMAN_NO_REUSE", "1")
    assert reuse.worker_cache() is None
    monkeypatch.delenv("MOBMAN_NO_REUSE")
    cache = reuse.worker_cache()
    assert cache is not None and reuse.worker_cache() is cache
    c = _paper_campaign(1, 0.05)
    from mobman_pin.campaigns.run import _tasks

    task = _tasks(c, Path("/nonexistent"), list(c.runs())[:1], reuse=False)[0]
    assert task["reuse"] is False
    cache.clear()
    before = sum(cache.misses.values())
    row = run_task(task, {n: f.read_bytes() for n, f in c.own_files().items()})
    assert row["status"] == "ok" and sum(cache.misses.values()) == before and len(cache) == 0
    task["reuse"] = True
    row2 = run_task(task, {n: f.read_bytes() for n, f in c.own_files().items()})
    assert len(cache) > 0
    for k in row:
        if k not in ("wall_time_s", "loop_time_s", "host"):
            assert row[k] == row2[k] or (row[k] != row[k] and row2[k] != row2[k]), k


def test_dask_campaign_with_reuse_equals_without(tmp_path):
    """One LocalCluster worker (127.0.0.1) per campaign; every run kept: rows and signals."""
    text = PLANT.replace('keep = "none"', 'keep = "all"').replace("duration = 0.3",
                                                                  "duration = 0.1")
    path = tmp_path / "plant.toml"
    path.write_text(text)
    out = {}
    for flag in (True, False):
        run_campaign(path, tmp_path / f"reuse-{flag}", workers=1, progress=False, log=None,
                     report=False, reuse=flag)
        out[flag] = campaigns.load(tmp_path / f"reuse-{flag}")
    a, b = (out[f].drop(columns=["wall_time_s", "loop_time_s", "host", "folder"])
            .sort_values("run_id").reset_index(drop=True) for f in (True, False))
    assert len(a) == load_campaign(path).n_runs == 4
    for col in a.columns:
        x, y = a[col].to_numpy(), b[col].to_numpy()
        if x.dtype.kind == "f":
            np.testing.assert_allclose(x, y, rtol=RTOL, atol=RTOL, err_msg=col)
        else:
            assert list(x) == list(y), col
    for run_id in a["run_id"]:
        ka = load_run(tmp_path / "reuse-True" / "runs" / run_id)
        kb = load_run(tmp_path / "reuse-False" / "runs" / run_id)
        _same_signals(ka.signals, kb.signals, run_id)
        _same_summary({k: v for k, v in ka.summary.items() if k != "versions"},
                      {k: v for k, v in kb.summary.items() if k != "versions"}, run_id)


def test_the_feasibility_check_follows_a_changed_model():
    """The compiled copy the checks keep per model is made again when its inertias change."""
    from mobman_pin.scenarios import feasibility as fz

    sc = parse_scenario(scenario_path("paper").read_text(), path=scenario_path("paper"))
    s, other = build(sc), build(sc)

    def needs(setup):
        return fz.task_needs(setup.nominal.model, setup.plant.motors, setup.reference,
                             setup.q0, 1.0)["torque"]

    before = needs(s)
    for setup in (s, other):
        m = setup.nominal.model
        m.set_body_inertia("arm_joint1", mass=m.body_inertia("arm_joint1")[0] * 2)
    after = needs(s)
    assert not np.allclose(before, after)
    np.testing.assert_array_equal(after, needs(other))  # as a model changed before any check
