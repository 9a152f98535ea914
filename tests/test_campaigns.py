"""Campaigns: the file format and its errors, sampling, the rows, Parquet, resume after a kill,
a local Dask cluster and a real `dask scheduler` / `dask worker` on 127.0.0.1.

Runs are 0.05 s of the paper scenario (100 steps); the file takes about a minute and a half.
"""

from __future__ import annotations

import json
import math
import re
import sys
import textwrap
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mobman_pin import campaigns
from mobman_pin.campaigns import CampaignError, load_campaign, parse_campaign, toml_dumps
from mobman_pin.campaigns import model as cm
from mobman_pin.campaigns import parameters as cpar
from mobman_pin.campaigns.run import evaluate_bounds, run_campaign, run_task
from mobman_pin.cli.main import main
from mobman_pin.resources import scenario_path
from mobman_pin.results import load as load_run
from mobman_pin.results.bounds import DEFAULT_BOUNDS, Bound
from mobman_pin.scenarios import load_scenario, parse_scenario
from mobman_pin.sim import _engine

# under pytest-xdist (make test), this module's tests share one worker:
# its module fixtures run campaigns
pytestmark = pytest.mark.xdist_group("campaigns")

#: the engine "auto" picks for the shipped laws on a plane contact: the compiled one when built
AUTO_ENGINE = "compiled" if _engine.available() else "python"
PAPER = scenario_path("paper")
BIN = Path(sys.executable).parent

TINY = """\
name = "tiny"
scenario = "paper"
controllers = ["robust", "nonrobust"]
samples = 2
seed = 11

[run]
duration = 0.05
keep_samples = [0]

[parameters.plant.true]
mass_scale = { kind = "uniform", low = 0.7, high = 1.3 }

[parameters.plant.nominal.motors.scale]
K_N = { kind = "uniform", low = 0.6, high = 1.0 }

[parameters.controller.gains]
K_p = { kind = "grid", values = [1.0, -1.0] }   # -1: the controller rejects it -> a row with its error

[bounds.force]
metric = "force_error"
after = 0.02
limit = 0.7
"""

# columns that depend on where and how fast a run went, not on what it computed
MACHINE = ["wall_time_s", "loop_time_s", "host"]


def write(tmp_path: Path, text: str, name: str = "c.toml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def comparable(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=MACHINE).reset_index(drop=True)


# ====================================================================== the file


@pytest.mark.parametrize("text, key, message", [
    ('scenario = "paper"\nsample = 3\n', "sample", "unknown key"),
    ('scenario = "paper"\nsamples = "ten"\n', "samples", "expected an integer"),
    ('scenario = "paper"\ncontrollers = "robust"\n', "controllers", "list of controller names"),
    ('scenario = "nope"\n', "scenario", "no shipped scenario 'nope'"),
    ('scenario = "missing.toml"\n', "scenario", "scenario file not found"),
    ('scenario = "paper"\nsamples = 2\n[parameters.plant.true]\n'
     'mass_scale = { kind = "uniform", low = 0.7, high = 1.3, hgih = 2 }\n',
     "parameters.plant.true.mass_scale.hgih", "unknown key"),
    ('scenario = "paper"\nsamples = 2\n[parameters.plant.true]\n'
     'mass_scale = { kind = "gaussian", mean = 1.0 }\n',
     "parameters.plant.true.mass_scale.kind", "expected one of 'uniform', 'normal'"),
    ('scenario = "paper"\nsamples = 2\n[parameters.plant.true]\n'
     'mass_scale = { kind = "uniform", low = 1.3, high = 0.7 }\n',
     "parameters.plant.true.mass_scale.high", "must be >= low"),
    ('scenario = "paper"\nsamples = 2\n[parameters.plant.true]\n'
     'mass_scale = { kind = "log_uniform", low = 0.0, high = 2.0 }\n',
     "parameters.plant.true.mass_scale.low", "low > 0"),
    ('scenario = "paper"\nsamples = 2\n[parameters.plant.true]\n'
     'mass_scale = { kind = "normal", mean = 1.0, std = -0.1 }\n',
     "parameters.plant.true.mass_scale.std", "> 0"),
    ('scenario = "paper"\nsamples = 2\n[parameters.plant.true]\n'
     'mass_scale = { kind = "uniform", low = "a", high = 1.0 }\n',
     "parameters.plant.true.mass_scale.low", "expected a number"),
    ('scenario = "paper"\n[parameters.plant.true]\n'
     'mass_scale = { kind = "grid", values = [] }\n',
     "parameters.plant.true.mass_scale.values", "non-empty list"),
    ('scenario = "paper"\n[parameters.plant.true]\nmass_scale = { uniform = [0.7, 1.3] }\n',
     "parameters.plant.true.mass_scale", "needs kind ="),
    ('scenario = "paper"\nsamples = 2\n[parameters.plant.true]\n'
     'mass = { kind = "uniform", low = 0.7, high = 1.3 }\n',
     "parameters.plant.true.mass", "not a parameter that can be varied"),
    ('scenario = "paper"\n[parameters.plant.true]\n'
     'mass_scale = { kind = "uniform", low = 0.7, high = 1.3 }\n',
     "samples", "required when a parameter is a distribution"),
    ('scenario = "paper"\nsamples = 2\n[parameters.plant.true]\n'
     'mass_scale = { kind = "normal", mean = -1.0, std = 0.1 }\n',
     "parameters.plant.true.mass_scale", "sample 0 (value -"),
    ('scenario = "paper"\n[parameters.initial.offset]\nbase_x = { kind = "grid", values = [0.1] }\n'
     '[parameters.initial.offset]\n', "parameters.initial.offset",
     "declares the table [parameters.initial.offset] a second time (line 2 has the first)"),
    ('scenario = "paper"\n[parameters.initial.offset]\narm_joint2 = { kind = "grid", values = [0.1] }\n',
     "parameters.initial.offset.arm_joint2", "gives no initial.position.arm_joint2"),
    ('scenario = "paper"\n[parameters.disturbance.forces.5]\namplitude = { kind = "grid", values = [0.1] }\n',
     "parameters.disturbance.forces.5.amplitude", "there is no force 5"),
    ('scenario = "paper"\n[run]\nduration = -1.0\n', "run.duration", "> 0"),
    ('scenario = "paper"\n[run]\nkeep = "some"\n', "run.keep", "expected one of"),
    ('scenario = "paper"\n[run]\nkeep_samples = [3]\n', "run.keep_samples", "sample 3 does not exist"),
    ('scenario = "paper"\n[bounds.force]\nlimit = -1.0\n', "bounds.force.limit", "> 0"),
    ('scenario = "paper"\n[bounds.smoothness]\nlimit = 1.0\n', "bounds.smoothness.metric",
     "missing required key"),
    ('scenario = "paper"\n[bounds.x]\nmetric = "jerk"\nlimit = 1.0\n', "bounds.x.metric",
     "expected one of"),
    ('scenario = "paper"\nsamples = 2\nscenari = "x"\n', "scenari", "did you mean 'scenario'"),
    ('scenario = "paper"\n[run]\nkeep_sample = [0]\n', "run.keep_sample",
     "did you mean 'keep_samples'"),
    ('scenario = "paper"\nsamples = 2\n[parameters.plant.true]\n'
     'mass = { kind = "uniform", low = 0.7, high = 1.3 }\n',
     "parameters.plant.true.mass", "did you mean plant.true.mass_scale?"),
    ('scenario = "paper"\n[parameters.force]\n'
     'setpoint = { kind = "grid", values = [1.0], start = 1.0 }\n',
     "parameters.force.setpoint.start", "values or start, stop and num, not both"),
    ('scenario = "paper"\n[parameters.force]\nsetpoint = { kind = "grid", start = 1.0, stop = 2.0 }\n',
     "parameters.force.setpoint.num", "missing required key"),
    ('scenario = "paper"\n[parameters.sensors.encoders]\n'
     'counts_per_rev = { kind = "grid", values = [1000.5] }\n',
     "parameters.sensors.encoders.counts_per_rev.values", "whole numbers"),
    ('scenario = "paper"\ncontrollers = ["robust", "robust"]\n', "controllers", "listed twice"),
    ('scenario = "paper"\ncontrollers = ["a b:C", "a_b:C"]\n', "controllers", "same run id"),
    ('scenario = "paper"\n[run]\nkeep = "all"\nkeep_samples = [0]\n', "run.keep_samples",
     "has no effect"),
])
def test_bad_files_name_the_key(tmp_path, text, key, message):
    path = write(tmp_path, text)
    with pytest.raises(CampaignError) as e:
        load_campaign(path)
    assert e.value.key == key, str(e.value)
    assert message in str(e.value)
    assert str(path) in str(e.value)


def test_names_are_checked_against_the_robot(tmp_path):
    c = load_campaign(write(tmp_path, """\
        scenario = "paper"
        [parameters.plant.true.link_mass_scale]
        elbow = { kind = "grid", values = [1.1] }
        """))
    with pytest.raises(CampaignError, match=r"parameters\.plant\.true\.link_mass_scale\.elbow.*"
                                            r"unknown joint 'elbow'"):
        c.check()
    c = load_campaign(write(tmp_path, 'scenario = "paper"\ncontrollers = ["robust", "robus"]\n'))
    with pytest.raises(CampaignError, match=r"controllers\[1\]: unknown controller 'robus'"):
        c.check()


def test_defaults_and_bounds(tmp_path):
    c = load_campaign(write(tmp_path, 'scenario = "paper"\n'))
    assert c.controllers == ("robust",) and c.n_runs == 1 and c.parameters == ()
    assert c.bounds == DEFAULT_BOUNDS
    c = load_campaign(write(tmp_path, """\
        scenario = "../c/../paper_copy.toml"
        [bounds.force]
        limit = 0.05
        [bounds.tracking]
        enabled = false
        [bounds.voltage]
        metric = "voltage"
        limit = 24.0
        stat = "final"
        """.replace("../c/../paper_copy.toml", str(PAPER))))
    b = {x.name: x for x in c.bounds}
    assert b["force"] == Bound("force", "force_error_rel", 0.05, after=1.0)  # the rest inherited
    assert b["force"].reason == ""  # a changed bound loses the default's reason
    assert "tracking" not in b and b["voltage"].stat == "final"
    c = load_campaign(write(tmp_path, 'scenario = "paper"\n[bounds]\nuse_defaults = false\n'))
    assert c.bounds == ()


def test_relative_scenario_path(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "mine.toml").write_text(PAPER.read_text())
    c = load_campaign(write(tmp_path, 'scenario = "sub/mine.toml"\n'))
    assert c.scenario.path == (tmp_path / "sub" / "mine.toml").resolve()


def test_the_srdf_beside_the_urdf_travels_with_the_runs(tmp_path):
    """The SRDF a run reads (beside the base scenario's URDF file, or [robot] srdf) is one of
    the files that travel to the workers, and the run's scenario names that copy; with a start
    pose that is not solved (pose = "joints"), which reads no SRDF, neither."""
    (tmp_path / "r").mkdir()
    urdf = tmp_path / "r" / "paper_robot.urdf"
    urdf.write_text((PAPER.parent.parent / "urdf" / "paper_robot.urdf").read_text())
    srdf = tmp_path / "r" / "paper_robot.srdf"
    srdf.write_text('<robot name="paper"><disable_collisions link1="a" link2="b"/></robot>\n')
    text = PAPER.read_text().replace('spec = "paper"', 'spec = "r/paper_robot.urdf"')
    (tmp_path / "sc.toml").write_text(text)
    c = parse_campaign('scenario = "sc.toml"\n', path=tmp_path / "c.toml")
    assert c.own_files() == {"paper_robot.urdf": urdf.resolve()}
    assert "srdf" not in c.run_doc(0, "robust")["robot"]
    (tmp_path / "sc.toml").write_text(text.replace("[initial]\n", '[initial]\npose = "auto"\n'))
    c = parse_campaign('scenario = "sc.toml"\n', path=tmp_path / "c.toml")
    assert c.own_files() == {"paper_robot.urdf": urdf.resolve(), "paper_robot.srdf": srdf.resolve()}
    assert set(c.definition()["files_sha256"]) == {"paper_robot.urdf", "paper_robot.srdf"}
    run = tmp_path / "worker"  # what a worker writes: the files beside the run's scenario
    run.mkdir()
    for name, f in c.own_files().items():
        (run / name).write_bytes(f.read_bytes())
    (run / "scenario.toml").write_text(c.run_text(0, "robust"))
    sc = load_scenario(run / "scenario.toml")
    assert sc.robot.urdf_path == (run / "paper_robot.urdf").resolve()
    assert sc.robot.srdf == (run / "paper_robot.srdf").resolve()


def test_a_base_scenario_without_simulation_table(tmp_path):
    """A base scenario without [simulation] runs its default duration in every sample (the
    sample's [simulation] table, which holds its seed, gets the base's duration)."""
    import re

    text = re.sub(r"\n\[simulation\]\n(.*?)(?=\n\[|\Z)", "\n", PAPER.read_text(), flags=re.S)
    assert "[simulation]" not in text
    (tmp_path / "short.toml").write_text(text)
    c = parse_campaign('scenario = "short.toml"\n', path=tmp_path / "c.toml")
    assert c.scenario.simulation.duration == 10.0
    sc = c.scenario_for(0)
    assert sc.simulation.duration == 10.0
    assert sc.simulation.seed == 0  # no sensor noise in paper.toml: no run seed is written
    c = parse_campaign('scenario = "short.toml"\n[run]\nduration = 0.5\n', path=tmp_path / "c.toml")
    assert c.scenario_for(0).simulation.duration == 0.5


def test_paths_are_relative_to_the_campaign_file(tmp_path, monkeypatch):
    """The base scenario and a "file.py:Class" of `controllers` are found next to the campaign
    file, whatever the working directory (a file of the same name there is not taken); an
    absolute path is taken as given."""
    home, elsewhere, scen = tmp_path / "home", tmp_path / "elsewhere", tmp_path / "scen"
    for d in (home, elsewhere, scen):
        d.mkdir()
    law = "from mobman_pin.controllers import CONTROLLERS\n\nMine = CONTROLLERS['robust']\n"
    (home / "mine.toml").write_text(PAPER.read_text())
    (home / "law.py").write_text(law)
    # decoys of the same names in the working directory and in the scenario's folder
    (elsewhere / "mine.toml").write_text("not = 'a scenario'\n")
    (elsewhere / "law.py").write_text("raise SystemExit('the wrong law.py')\n")
    (scen / "law.py").write_text("raise SystemExit('the wrong law.py')\n")
    (scen / "paper_copy.toml").write_text(PAPER.read_text())
    camp = write(home, 'scenario = "mine.toml"\ncontrollers = ["law.py:Mine", "robust"]\n')
    monkeypatch.chdir(elsewhere)
    c = load_campaign(Path("..") / "home" / camp.name)
    assert c.scenario.path == (home / "mine.toml").resolve()
    assert c.own_files() == {"law.py": (home / "law.py").resolve()}
    assert c.check() == 1  # law.py:Mine is imported from home/, not from elsewhere/ or scen/
    assert 'name = "law.py:Mine"' in c.run_text(0, "law.py:Mine")
    # the scenario given by an absolute path: taken as given, controllers still from home/
    c = load_campaign(write(home, f'scenario = "{scen / "paper_copy.toml"}"\n'
                                  'controllers = ["law.py:Mine"]\n', "abs.toml"))
    assert c.scenario.path == (scen / "paper_copy.toml").resolve()
    assert c.own_files() == {"law.py": (home / "law.py").resolve()}
    c.check()
    # the same campaign text parsed without a file: the working directory
    monkeypatch.chdir(home)
    assert parse_campaign('scenario = "mine.toml"\n').scenario.path == (home / "mine.toml").resolve()


# ====================================================================== sampling


def test_samples_are_reproducible_and_keyed_by_sample_and_parameter(tmp_path):
    base = """\
        scenario = "paper"
        samples = {n}
        seed = {seed}
        [parameters.plant.true]
        mass_scale = {{ kind = "uniform", low = 0.7, high = 1.3 }}
        {extra}
        [parameters.force]
        setpoint = {{ kind = "grid", values = [5.0, 10.0, 15.0] }}
        """

    def values(n=4, seed=3, extra=""):
        c = parse_campaign(textwrap.dedent(base.format(n=n, seed=seed, extra=extra)))
        return c, [c.sample_values(i) for i in range(c.n_samples)]

    c, a = values()
    assert c.grid_size == 3 and c.n_samples == 12 and c.n_runs == 12
    assert values()[1] == a  # the same file gives the same samples
    assert values(seed=4)[1] != a
    # more samples: the first ones do not change (replicate-major indices)
    assert values(n=6)[1][:12] == a
    # another parameter does not change this one's draws
    _, b = values(extra='inertia_scale = { kind = "log_uniform", low = 0.5, high = 2.0 }')
    assert [x["plant.true.mass_scale"] for x in b] == [x["plant.true.mass_scale"] for x in a]
    # every replicate covers the grid once
    for r in range(4):
        assert sorted(x["force.setpoint"] for x in a[3 * r:3 * r + 3]) == [5.0, 10.0, 15.0]
    # run seeds: one per sample, shared by the controllers, distinct across samples
    seeds = [c.sample_seed(i) for i in range(c.n_samples)]
    assert len(set(seeds)) == len(seeds)


def test_distributions_draw_what_they_say():
    def draws(dist: cm.Distribution, n=2000, path="x"):
        kind = cpar.ParameterKind(path, "", "", cpar.set_at_path)
        p = cpar.Parameter(path, kind, {}, dist)
        return np.array([p.value(5, i) for i in range(n)])

    def dist(kind, **keys):
        return cm.distribution({"kind": kind, **keys})

    u = draws(dist("uniform", low=2.0, high=4.0))
    assert u.min() >= 2.0 and u.max() <= 4.0
    assert abs(u.mean() - 3.0) < 4 * (2 / math.sqrt(12)) / math.sqrt(u.size)
    lu = np.log(draws(dist("log_uniform", low=0.1, high=10.0)))
    assert abs(lu.mean()) < 4 * (2 * math.log(10) / math.sqrt(12)) / math.sqrt(lu.size)
    nrm = draws(dist("normal", mean=1.0, std=0.2))
    assert abs(nrm.mean() - 1.0) < 4 * 0.2 / math.sqrt(nrm.size)
    assert abs(nrm.std() - 0.2) < 0.02
    tr = draws(dist("normal", mean=1.0, std=0.2, low=0.9, high=1.5))
    assert tr.min() >= 0.9 and tr.max() <= 1.5 and (tr < 1.0).any()
    # a parameter's own seed: the same stream whatever its path
    d = dist("uniform", low=0.0, high=1.0, seed=42)
    np.testing.assert_array_equal(draws(d, 50, "a.b"), draws(d, 50, "c.d"))
    assert not np.array_equal(draws(dist("uniform", low=0.0, high=1.0), 50, "a.b"),
                              draws(dist("uniform", low=0.0, high=1.0), 50, "c.d"))
    # a grid's points, either form; a distribution's keys are checked like the file's
    assert dist("grid", start=1.0, stop=2.0, num=3).points() == (1.0, 1.5, 2.0)
    assert dist("grid", values=[3, 1]).to_dict() == {"kind": "grid", "values": [3.0, 1.0]}
    with pytest.raises(CampaignError, match=r"^p\.std: expected a number > 0"):
        cm.distribution({"kind": "normal", "mean": 0.0, "std": 0.0}, key="p")


def test_each_parameter_kind_lands_in_the_parsed_scenario(tmp_path):
    c = parse_campaign(textwrap.dedent("""\
        scenario = "paper"
        [parameters]
        plant.true.mass_scale = { kind = "grid", values = [1.2] }
        plant.true.link_inertia_scale.arm_joint1 = { kind = "grid", values = [0.8] }
        plant.true.motors.R_a = { kind = "grid", values = [3.0] }
        plant.nominal.motors.scale.K_N = { kind = "grid", values = [0.65] }
        plant.nominal.motors.scale.G_r = { kind = "grid", values = [0.9] }
        disturbance.amplitude = { kind = "grid", values = [0.3] }
        disturbance.forces.1.omega = { kind = "grid", values = [2.0] }
        initial.offset.base_y = { kind = "grid", values = [0.25] }
        force.setpoint = { kind = "grid", values = [12.0] }
        contact.offset = { kind = "grid", values = [0.65] }
        trajectory.base_y.amplitude = { kind = "grid", values = [1.0] }
        controller.gains.K_p = { kind = "grid", values = [2.0] }
        "controller.gains.K_f" = { kind = "grid", values = [0.9] }
        [run]
        duration = 0.5
        """), path=tmp_path / "c.toml")
    sc = c.scenario_for(0)
    assert sc.plant_true.mass_scale == 1.2
    assert dict(sc.plant_true.link_inertia_scale) == {"arm_joint1": 0.8}
    assert sc.plant_true.motors.R_a == 3.0
    # the file's scale = 0.8 (L_a, R_a, K_e, K_N) is expanded, K_N and G_r replaced
    assert dict(sc.plant_nominal.motors.scale) == {"L_a": 0.8, "R_a": 0.8, "K_e": 0.8,
                                                   "K_N": 0.65, "G_r": 0.9}
    assert [t.amplitude for t in sc.disturbance.forces] == [0.3, 0.3]
    assert [t.omega for t in sc.disturbance.forces] == [1.0, 2.0]
    assert sc.initial.position["base_y"] == pytest.approx(2.25)  # 2.0 in paper.toml, + 0.25
    assert sc.force.setpoint == 12.0 and sc.contact.offset == 0.65
    assert sc.trajectory.signals[0].amplitude == 1.0
    assert sc.controller.gains["K_p"] == (2.0, 2.0, 2.0) and sc.controller.gains["K_f"] == 0.9
    assert sc.simulation.duration == 0.5
    assert sc.simulation.seed == 0  # no sensor model draws noise: no run seed is written
    # the text is self-contained TOML that parses to the same scenario
    assert parse_scenario(c.scenario_text(0), path=PAPER).to_dict() == sc.to_dict()


def test_registering_a_parameter_kind(tmp_path):
    text = 'scenario = "paper"\n[parameters.simulation]\nbaumgarte_alpha = { kind = "grid", values = [5.0, 10.0] }\n'
    with pytest.raises(CampaignError, match="not a parameter"):
        parse_campaign(text)
    cpar.register_parameter("simulation.baumgarte_alpha", "constraint stabilization", "1/s")
    try:
        c = parse_campaign(text)
        assert [c.scenario_for(i).simulation.baumgarte_alpha for i in range(2)] == [5.0, 10.0]
        with pytest.raises(ValueError, match="already registered"):
            cpar.register_parameter("simulation.baumgarte_alpha", "again")
    finally:
        cpar.unregister_parameter("simulation.baumgarte_alpha")


def test_toml_writer_round_trips():
    for f in sorted(PAPER.parent.glob("**/*.toml")):
        d = tomllib.loads(f.read_text())
        assert tomllib.loads(toml_dumps(d)) == d, f
    d = {"a b": {"c": {"d": [1, 2.5e-300, -0.0]}, "e": {}}, "s": 'q"\\\n\t\u00e9\x01',
         "l": [{"x": True, "y": [{"z": "w"}]}], "n": {"k": 1}}
    assert tomllib.loads(toml_dumps(d)) == d
    # a sample's values are numpy-free floats and ints, and the run's scenario loads back
    c = parse_campaign(TINY)
    doc = c.run_doc(1, "nonrobust")
    assert tomllib.loads(c.run_text(1, "nonrobust")) == doc
    with pytest.raises(TypeError):
        toml_dumps({"x": {"y": object()}})


# ====================================================================== one run (in process)


def test_a_diverged_run_and_a_raising_run_are_rows(tmp_path):
    c = parse_campaign(TINY, path=tmp_path / "c.toml")
    doc = c.scenario_doc(0)
    doc["simulation"]["residual_bound"] = 1e-300  # round-off already exceeds it
    task = {"run_id": "00000-robust", "controller": "robust", "scenario_text": toml_dumps(doc),
            "scenario_path": str(PAPER), "bounds": [b.__dict__ for b in c.bounds],
            "keep_always": False, "keep_failed": True, "out_dir": str(tmp_path)}
    row = run_task(task)
    assert row["status"] == "diverged" and "diverged at t =" in row["error"]
    assert row["sim_time_s"] < 0.05 and row["engine"] == AUTO_ENGINE
    run = load_run(tmp_path / row["folder"])  # the data up to the divergence
    assert run["t"].size >= 1 and run["t"][-1] <= row["sim_time_s"]
    row = run_task({**task, "controller": "no_such_law", "keep_failed": False})
    assert row["status"] == "error" and "unknown controller 'no_such_law'" in row["error"]
    assert row["folder"] is None and row["wall_time_s"] > 0


def test_bound_evaluation_windows():
    t = np.linspace(0.0, 1.0, 11)
    res = {"t": t, "lambda_h": (10 + 0.1 * (1 - t)).reshape(-1, 1),
           "lambda_d": np.full((11, 1), 10.0), "I": np.zeros((11, 2)),
           "I_ref": np.full((11, 2), np.nan)}
    bounds = [Bound("a", "force_error", 0.055, after=0.5),
              Bound("b", "force_error", 0.055, after=0.0, stat="final"),
              Bound("c", "force_error", 0.055, after=2.0),
              Bound("d", "current_error", 1.0)]
    out = evaluate_bounds(res, bounds)
    assert out["bound.a"] == pytest.approx(0.05) and out["pass.a"] is True
    assert out["bound.b"] == pytest.approx(0.0, abs=1e-12) and out["pass.b"] is True
    assert out["bound.c"] is None and out["pass.c"] is None  # window past the run
    assert out["bound.d"] is None and out["pass.d"] is None  # no current reference


# ====================================================================== on Dask


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The tiny campaign run on a one-worker LocalCluster."""
    d = tmp_path_factory.mktemp("tiny")
    path = d / "tiny.toml"
    path.write_text(TINY)
    res = run_campaign(path, d / "one", workers=1, progress=False, log=None)
    return path, d, res, campaigns.load(d / "one")


def test_rows_of_a_local_campaign(tiny):
    path, d, res, df = tiny
    c = load_campaign(path)
    assert res.n_ran == c.n_runs == len(df) == 8 and not res.interrupted
    assert list(df["run_id"]) == [r.run_id for r in c.runs()]
    for _, r in df.iterrows():
        v = c.sample_values(int(r["sample"]))
        assert r["param.plant.true.mass_scale"] == v["plant.true.mass_scale"]
        assert r["seed"] == c.sample_seed(int(r["sample"]))
        # what ran; a run that raised before it started records the engine it asked for
        assert r["engine"] == ("auto" if r["status"] == "error" else AUTO_ENGINE)
        if v["controller.gains.K_p"] < 0:  # the controller rejects the gain: a row, not a crash
            assert r["status"] == "error" and "GainError" in r["error"] and not r["passed"]
        else:
            assert r["status"] == "ok" and pd.isna(r["error"])
            assert r["sim_time_s"] == pytest.approx(0.05)
            assert bool(r["passed"]) == bool(r["bound.force"] < 0.7)
    # kept folders: sample 0 (asked for) and every run that did not pass; none for the others
    for _, r in df.iterrows():
        kept = r["sample"] == 0 or not r["passed"]
        assert (isinstance(r["folder"], str) and (d / "one" / r["folder"]).is_dir()) == kept
    # a kept run's row agrees with its trajectory, recomputed here
    r = df[df["run_id"] == "00000-robust"].iloc[0]
    run = load_run(d / "one" / r["folder"])
    t, e = run["t"], np.abs(run["lambda_h"] - run["lambda_d"]).max(axis=1)
    assert r["bound.force"] == pytest.approx(e[t >= 0.02].max(), rel=1e-12)
    assert r["final.force_error_N"] == pytest.approx(e[-1], rel=1e-12)
    sc = parse_scenario(run.scenario_text)
    assert sc.plant_true.mass_scale == r["param.plant.true.mass_scale"]
    assert run.summary["campaign"]["run_id"] == "00000-robust"
    # the report
    text = (d / "one" / "summary.md").read_text()
    for ctl in ("robust", "nonrobust"):
        m = df["controller"] == ctl
        assert f"| {ctl} | {int(m.sum())} | {int(df['passed'][m].sum())} |" in text
    for f in ("pass_rate", "errors", "pass_rate_vs_parameters", "margin_vs_parameters"):
        png = d / "one" / "figures" / f"{f}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000


def test_results_do_not_depend_on_the_number_of_workers(tiny):
    path, d, _, one = tiny
    run_campaign(path, d / "two", workers=2, progress=False, log=None, report=False)
    pd.testing.assert_frame_equal(comparable(campaigns.load(d / "two")), comparable(one), check_exact=True)


def test_parquet_round_trip(tiny):
    _, d, _, df = tiny
    import pyarrow.parquet as pq

    table = pq.read_table(d / "one" / "results.parquet")
    assert table.num_rows == len(df)
    assert str(table.schema.field("passed").type) == "bool"
    assert str(table.schema.field("param.plant.true.mass_scale").type) == "double"
    meta = json.loads(table.schema.metadata[b"mobman_campaign"])
    assert meta["name"] == "tiny" and df.attrs["campaign"]["n_runs"] == 8
    assert [p["column"] for p in meta["parameters"]] == [
        "param.plant.true.mass_scale", "param.plant.nominal.motors.scale.K_N",
        "param.controller.gains.K_p"]
    pd.testing.assert_frame_equal(table.to_pandas().reset_index(drop=True)[["run_id", "margin"]],
                                  df.reset_index(drop=True)[["run_id", "margin"]])
    assert df["passed"].dtype == "boolean" and df["sample"].dtype == "Int64"


def test_resume_after_an_interruption(tiny, tmp_path):
    path, _, _, one = tiny
    out = tmp_path / "run"
    seen = []

    def stop_after_three(row):
        seen.append(row["run_id"])
        if len(seen) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_campaign(path, out, workers=1, progress=False, log=None, flush_seconds=0.0,
                     on_row=stop_after_three)
    first = campaigns.load(out)
    assert sorted(first["run_id"]) == sorted(seen)  # what finished is kept, nothing else
    assert "incomplete" in (out / "summary.md").read_text()
    with pytest.raises(CampaignError, match="--resume"):
        run_campaign(path, out, workers=1, progress=False, log=None)
    res = run_campaign(path, out, workers=1, progress=False, log=None, resume=True,
                       report=False)
    assert (res.n_done_before, res.n_ran) == (3, 5)
    full = campaigns.load(out)
    pd.testing.assert_frame_equal(comparable(full), comparable(one), check_exact=True)
    kept = full.set_index("run_id").loc[seen, "wall_time_s"]
    np.testing.assert_array_equal(kept.to_numpy(), first.set_index("run_id").loc[seen,
                                                                              "wall_time_s"])
    assert not list((out / "parts").glob("*.parquet"))  # consolidated
    res = run_campaign(path, out, progress=False, log=None, resume=True, report=False)
    assert res.n_ran == 0
    # a changed campaign is not resumed into the same folder
    changed = path.with_name("changed.toml")
    changed.write_text(TINY.replace("seed = 11", "seed = 12"))
    with pytest.raises(CampaignError, match=r"cannot resume.*seed"):
        run_campaign(changed, out, progress=False, log=None, resume=True)


def test_resume_after_kill_9(tiny, tmp_path, spawn):
    """`mobman campaign` killed with SIGKILL (with its cluster) keeps every run whose part file
    was written; --resume runs the others."""
    path = write(tmp_path, TINY.replace("duration = 0.05", "duration = 0.1"))
    out = tmp_path / "killed"
    proc = spawn([BIN / "mobman", "campaign", path, "--out", out, "--workers", "1",
                  "--flush-seconds", "0", "--quiet"])
    # the sign: the second part file (each is written under a temporary name, then renamed)
    proc.wait_until(lambda: len(list((out / "parts").glob("part-*.parquet"))) >= 2,
                    "two part files were written")
    proc.kill()  # SIGKILL to the campaign and its local cluster (one process group)
    assert not (out / "results.parquet").exists()  # it never got to consolidate
    done = campaigns.load(out)
    assert 2 <= len(done) < 8
    res = run_campaign(path, out, workers=1, progress=False, log=None, resume=True,
                       report=False)
    assert res.n_done_before == len(done) and res.n_ran == 8 - len(done)
    full = campaigns.load(out)
    assert list(full["run_id"]) == [r.run_id for r in load_campaign(path).runs()]
    before = done.set_index("run_id")
    after = full.set_index("run_id").loc[before.index]
    pd.testing.assert_frame_equal(after, before)  # the rows from before the kill, untouched


def test_a_real_scheduler_and_two_workers(tiny, tmp_path, spawn):
    """`dask scheduler` and two `dask worker` processes on 127.0.0.1, started here; the campaign
    through them (with --scheduler) gives the rows of the local cluster."""
    path, _, _, one = tiny
    sched = spawn([BIN / "dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
                   "--no-dashboard"], cwd=tmp_path)
    # the sign: the scheduler logs its address once it listens
    address = sched.wait_for(r"Scheduler at:\s+(tcp://127\.0\.0\.1:\d+)").group(1)
    workers = [spawn([BIN / "dask", "worker", address, "--nthreads", "1", "--host", "127.0.0.1",
                      "--no-dashboard", "--name", f"test-worker-{k}",
                      "--local-directory", tmp_path / f"w{k}"], cwd=tmp_path)
               for k in range(2)]
    for w in workers:  # each logs the scheduler it registered with
        w.wait_for(r"Registered to:\s+" + re.escape(address))
    code = main(["campaign", str(path), "--out", str(tmp_path / "sched"), "--scheduler",
                 address, "--quiet", "--no-report"])
    assert code == 0
    pd.testing.assert_frame_equal(comparable(campaigns.load(tmp_path / "sched")),
                                  comparable(one), check_exact=True)
    # the spawn fixture kills the scheduler and the workers (their process groups)


def test_cli_dry_run_and_errors(tmp_path, capsys):
    path = write(tmp_path, TINY)
    assert main(["campaign", str(path), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "8 runs = 4 samples (2 draws x 2 grid points) x 2 controllers" in out
    assert "bound force: max force_error over t >= 0.02 s < 0.7 N" in out
    bad = write(tmp_path, TINY.replace("samples = 2", "samples = 0"), "bad.toml")
    assert main(["campaign", str(bad), "--out", str(tmp_path / "x")]) == 1
    assert "samples: expected an integer >= 1" in capsys.readouterr().err
    assert main(["campaign", str(path)]) == 2
    assert main(["campaign", str(path), "--out", str(tmp_path / "y"), "--workers", "0"]) == 2
    with pytest.raises(CampaignError, match="--workers"):
        run_campaign(path, tmp_path / "z", scheduler="tcp://127.0.0.1:1", workers=2)


def test_a_local_cluster_that_does_not_start_is_one_message(tmp_path, capsys, monkeypatch):
    """A worker process that fails to start (a loaded machine, a broken environment): Dask's
    nanny logs a traceback and LocalCluster raises; `mobman campaign` says it in one line that
    names the cause, exits 1 and writes nothing (it printed the nanny's traceback before)."""
    import distributed.nanny

    async def fail(self):
        raise RuntimeError("no process for you")

    monkeypatch.setattr(distributed.nanny.WorkerProcess, "start", fail)
    path = write(tmp_path, TINY)
    assert main(["campaign", str(path), "--out", str(tmp_path / "out"), "--workers", "1",
                 "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1, err
    assert err.startswith("error: --workers: the local Dask cluster of 1 worker process did "
                          "not start") and "RuntimeError: no process for you" in err, err
    assert not (tmp_path / "out").exists()


def test_a_local_cluster_s_workers_keep_dask_s_shutdown_errors_quiet(tmp_path, monkeypatch):
    """A worker's heartbeat racing the scheduler's close printed a Dask traceback after a
    campaign had finished (seen once in the command matrix): the local cluster's worker
    processes have Dask's own loggers at CRITICAL (what a run raises reaches the campaign as its
    task's error)."""
    import logging

    import distributed

    seen: dict = {}
    real = distributed.Client.run

    def run(self, fn, *args, **kwargs):
        out = real(self, fn, *args, **kwargs)
        seen[getattr(fn, "__name__", "?")] = out
        # a Logger pickles by its name: the bound method runs on the worker's own logger
        seen["levels"] = real(self, logging.getLogger("distributed.worker").getEffectiveLevel)
        return out

    monkeypatch.setattr(distributed.Client, "run", run)
    path = write(tmp_path, TINY)
    assert main(["campaign", str(path), "--out", str(tmp_path / "out"), "--workers", "1",
                 "--quiet"]) == 0
    assert "quiet_worker_logs" in seen, seen
    assert seen["levels"] and set(seen["levels"].values()) == {logging.CRITICAL}, seen
    assert logging.getLogger("distributed.worker").getEffectiveLevel() < logging.CRITICAL


def test_shipped_campaigns_and_the_docs():
    """The example campaign files are valid in every sample, and docs/campaigns.md lists every
    registered parameter kind (its generated table: tests/test_campaign_schema.py) and the
    default bounds."""
    small = load_campaign(PAPER.parent / "campaigns" / "paper_small.toml")
    big = load_campaign(PAPER.parent / "campaigns" / "paper_robustness.toml")
    assert (small.n_runs, big.n_runs) == (16, 600)
    assert big.controllers == ("robust", "nonrobust", "computed_torque")
    small.check()
    docs = (PAPER.parent.parent / "docs" / "campaigns.md").read_text()
    for kind in cpar.PARAMETER_KINDS:
        assert f"`{kind.pattern}`" in docs, kind.pattern
    for b in DEFAULT_BOUNDS:
        assert f"| `{b.name}` |" in docs and f"< {b.limit:g}" in docs, b


def test_the_engine_goes_to_the_scenario():
    """[run] engine is written to the scenario's [simulation] engine (default: not touched), so
    the scenario parser decides whether it knows the engine."""
    import dataclasses

    c = parse_campaign(TINY)
    assert "engine" not in c.scenario_doc(0)["simulation"]
    c2 = dataclasses.replace(c, run=c.run.model_copy(update={"engine": "compiled"}))
    assert c2.scenario_doc(0)["simulation"]["engine"] == "compiled"
    try:
        c3 = parse_campaign(TINY.replace("[run]\n", '[run]\nengine = "python"\n'))
    except CampaignError as e:  # a scenario parser without an engine key names it as ours
        assert e.key == "run.engine" and "simulation.engine: unknown key" in str(e)
    else:
        assert c3.scenario_for(0).simulation.engine == "python"
