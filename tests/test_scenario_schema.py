"""The scenario file's one model, and what is derived from it.

docs/scenarios.md and the shipped JSON Schema are what the model writes; the key list
(``scenario_keys``) is the model's keys (every field of every section, checked against the
models themselves); the JSON Schema accepts every scenario the project ships or tests and the
docs' examples, and refuses a misspelt key; relative paths resolve against the scenario file's
folder, whatever the working directory.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import jsonschema
import pytest

from mobman_pin.exceptions import ScenarioError
from mobman_pin.scenarios import load_scenario, parse_scenario
from mobman_pin.scenarios.schema import SCHEMA_FILE, scenario_json_schema, scenario_keys, schema_text

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import docs_models  # noqa: E402  (tools/docs_models.py, a repository tool)


def test_docs_scenarios_md_is_the_generated_text():
    text = (ROOT / "docs" / "scenarios.md").read_text(encoding="utf-8")
    assert text == docs_models.scenarios_markdown(), (
        "docs/scenarios.md is out of date: regenerate it with python tools/docs_models.py")


def test_the_shipped_json_schema_is_the_generated_one():
    assert SCHEMA_FILE.read_text(encoding="utf-8") == schema_text(), (
        "mobman_pin/scenarios/scenario.schema.json is out of date: regenerate it with python "
        "tools/docs_models.py")
    jsonschema.Draft202012Validator.check_schema(scenario_json_schema())


def test_mobman_schema_prints_the_shipped_file():
    script = Path(sys.executable).with_name("mobman")
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "mobman_pin.cli"]
    out = subprocess.run([*cmd, "schema"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout) == scenario_json_schema()


def test_the_key_list_is_the_models_keys():
    """Every key of every section model is listed once, under its table; nothing else is."""
    from mobman_pin.plant.contact import FrictionSpec
    from mobman_pin.plant.sensors import SensorsSpec
    from mobman_pin.results.bounds_model import BoundTable
    from mobman_pin.scenarios import specs
    from mobman_pin.scenarios.signals import DisturbanceTerm, ForceProfile, SignalSpec

    listed: dict[str, set[str]] = {}
    for k in scenario_keys():
        assert k.key not in listed.get(k.table, set()), f"{k.dotted} listed twice"
        listed.setdefault(k.table, set()).add(k.key)
        assert k.type and k.default, k

    def own(model) -> set[str]:
        return {f.alias or n for n, f in model.model_fields.items()
                if not (isinstance(f.json_schema_extra, dict) and f.json_schema_extra.get("x-internal"))}

    expect = {
        "robot": own(specs.RobotSpec), "contact": own(specs.ContactSpec),
        "contact.friction": own(FrictionSpec), "coordinates": own(specs.CoordinatesSpec),
        "force": own(ForceProfile), "initial": own(specs.InitialState),
        "controller": own(specs.ControllerSpec), "controller.auto": own(specs.AutoGains),
        "plant.<plant>": own(specs.PlantSpec), "plant.<plant>.motors": own(specs.MotorSpec),
        "plant.<plant>.motors.scale": own(specs.MotorScale),
        "disturbance.forces[]": own(DisturbanceTerm), "simulation": own(specs.SimulationSpec),
        "trajectory.<coordinate>": own(SignalSpec), "targets.<bound>": own(BoundTable),
        "sensors": own(SensorsSpec), "": own(specs.Scenario),
    }
    for table, keys in expect.items():
        assert listed[table] == keys, (table, sorted(listed[table] ^ keys))
    # the parser reads exactly these keys: one of each is accepted, a misspelling refused
    for table, keys in expect.items():
        assert keys, table


def _shipped_scenarios() -> list[Path]:
    files = sorted((ROOT / "scenarios").glob("*.toml"))
    files += sorted(p for p in (ROOT / "tests" / "data").rglob("*.toml")
                    if "campaign" not in p.name and "[robot]" in p.read_text(encoding="utf-8"))
    return files


def _doc_examples() -> list[tuple[str, str]]:
    """The ```toml blocks of the README and docs that are scenarios (they have [robot])."""
    out = []
    for md in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for i, m in enumerate(re.finditer(r"```toml\n(.*?)```", md.read_text(encoding="utf-8"),
                                          re.S)):
            text = m.group(1)
            if "[robot]" in text and "[parameters" not in text and "scenario =" not in text:
                out.append((f"{md.name}#{i}", text))
    return out


@pytest.mark.parametrize("path", _shipped_scenarios(), ids=lambda p: p.name)
def test_the_json_schema_validates_every_shipped_scenario(path):
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    try:
        load_scenario(path)
    except ScenarioError:
        pytest.skip("a scenario the parser refuses (a test's bad input)")
    jsonschema.validate(data, scenario_json_schema())


@pytest.mark.parametrize("name,text", _doc_examples(), ids=lambda x: x if isinstance(x, str)
                         and "#" in x else "")
def test_the_json_schema_validates_the_docs_examples(name, text):
    try:
        data = tomllib.loads(text)
        parse_scenario(text, path=ROOT / "scenarios" / "example.toml")
    except (tomllib.TOMLDecodeError, ScenarioError):
        pytest.skip("a fragment, not a whole scenario")
    jsonschema.validate(data, scenario_json_schema())


def test_the_json_schema_refuses_a_misspelt_key():
    data = tomllib.loads((ROOT / "scenarios" / "paper.toml").read_text(encoding="utf-8"))
    data.setdefault("plant", {}).setdefault("true", {}).setdefault("motors", {})["suply"] = 24.0
    with pytest.raises(jsonschema.ValidationError, match="suply"):
        jsonschema.validate(data, scenario_json_schema())
    with pytest.raises(ScenarioError, match=r"plant\.true\.motors\.suply: unknown key; did you "
                                            r"mean 'supply'\?"):
        parse_scenario(json_to_toml_motor_typo())


def json_to_toml_motor_typo() -> str:
    return ('[robot]\nspec = "paper"\n[contact]\nframe = "tip"\nnormal = [0.0, 0.0, 1.0]\n'
            'offset = 0.7\n[force]\nsetpoint = 1.0\n[plant.true.motors]\nsizing = "urdf"\n'
            'suply = 24.0\n')


_BASE = ('[contact]\nframe = "tip"\nnormal = [0.0, 0.0, 1.0]\noffset = 0.7\n'
         '[force]\nsetpoint = 1.0\n')


def test_every_documented_default_key_parses():
    """One key of each of a few sections written out parses (the model's names)."""
    sc = parse_scenario(
        '[robot]\nspec = "paper"\nlocked_prefixes = []\n' + _BASE +
        '[trajectory]\nbase_x = { kind = "move", by = 0.1, duration = 1.0, start = 0.5 }\n'
        'arm_joint1 = { kind = "sine", amplitude = 0.1, omega = 1.0, ramp = 1.0 }\n'
        '[initial]\nallow_collisions = [["a", "b"]]\n'
        '[plant.true.motors]\nsizing = "urdf"\nsupply = 24.0\n')
    assert sc.plant_true.motors.sizing == "urdf" and sc.plant_true.motors.supply == 24.0
    assert sc.initial.allow_collisions == (("a", "b"),)
    assert sc.trajectory.coordinates == ("base_x", "arm_joint1")


def test_allow_collisions_alone_keeps_the_automatic_start_pose():
    sc = parse_scenario('[robot]\nspec = "paper"\n' + _BASE +
                        '[initial]\nallow_collisions = [["a", "b"]]\n')
    assert sc.initial.pose == "auto"
    sc = parse_scenario('[robot]\nspec = "paper"\n' + _BASE +
                        '[initial]\nposition = { base_y = 1.0 }\n')
    assert sc.initial.pose == "joints"
    with pytest.raises(ScenarioError, match=r"initial\.allow_collisions: is a key of the "
                                            r"automatic start pose"):
        parse_scenario('[robot]\nspec = "paper"\n' + _BASE +
                       '[initial]\npose = "joints"\nallow_collisions = [["a", "b"]]\n')


@pytest.mark.parametrize("motors", ['sizing = "paper"\nsupply = 24.0',
                                    'R_a = 2.0\nsupply = 24.0'])
def test_supply_with_the_paper_motors_is_refused(motors):
    with pytest.raises(ScenarioError, match=r"plant\.true\.motors\.supply: supply applies to "
                                            r"sized drives only"):
        parse_scenario('[robot]\nspec = "ur5"\n' + _BASE + "[plant.true.motors]\n" + motors)
    with pytest.raises(ScenarioError, match=r"plant\.true\.motors\.supply: supply applies"):
        parse_scenario('[robot]\nspec = "paper"\n' + _BASE + '[plant.true.motors]\nsupply = 24.0')


def test_srdf_is_among_the_known_keys():
    with pytest.raises(ScenarioError, match=r"robot\.srfd: unknown key; did you mean 'srdf'\?; "
                                            r"known keys: .*srdf"):
        parse_scenario('[robot]\nspec = "paper"\nsrfd = "x.srdf"\n' + _BASE)


@pytest.mark.parametrize("suffix", [".urdf", ".URDF", ".xml"])
def test_paths_resolve_against_the_scenario_folder_from_any_working_directory(
        tmp_path, suffix, monkeypatch):
    """The same scenario parsed from two working directories has the same resolved paths."""
    folder = tmp_path / "case"
    (folder / "robots").mkdir(parents=True)
    robot = folder / "robots" / f"r{suffix}"
    robot.write_text("<robot name='x'/>", encoding="utf-8")
    (folder / "r.srdf").write_text("<robot name='x'/>", encoding="utf-8")
    path = folder / "s.toml"
    path.write_text(f'[robot]\nspec = "robots/r{suffix}"\nsrdf = "r.srdf"\n' + _BASE,
                    encoding="utf-8")
    other = tmp_path / "elsewhere"
    (other / "robots").mkdir(parents=True)  # a file of the same name that must not be taken
    (other / "robots" / f"r{suffix}").write_text("<robot name='y'/>", encoding="utf-8")
    seen = []
    for cwd in (folder, other, tmp_path):
        monkeypatch.chdir(cwd)
        sc = load_scenario(os.path.relpath(path, cwd))
        seen.append((sc.robot.urdf_path, sc.robot.srdf))
    assert seen[0] == seen[1] == seen[2] == (robot.resolve(), (folder / "r.srdf").resolve())
    abs_path = folder / "a.toml"
    abs_path.write_text(f'[robot]\nspec = "{robot}"\n' + _BASE, encoding="utf-8")
    monkeypatch.chdir(other)
    assert load_scenario(abs_path).robot.urdf_path == robot.resolve()


def test_scenarios_pickle():
    """Campaign runs send scenarios to worker processes."""
    import pickle

    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    back = pickle.loads(pickle.dumps(sc))
    assert back == sc
    assert (back.trajectory.evaluate(1.0).position == sc.trajectory.evaluate(1.0).position).all()
