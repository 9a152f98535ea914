"""The campaign file's model and what is derived from it: the shipped JSON Schema (a validator
takes every campaign the project ships, documents or tests, and refuses a misspelt key wherever
it is), docs/campaigns.md's generated tables, `mobman schema --campaign`.

Fast: no scenario is run and no robot is loaded (the model checks the file's own keys).
"""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import jsonschema
import pytest

from mobman_pin.campaigns import model
from mobman_pin.campaigns.parameters import PARAMETER_KINDS
from mobman_pin.exceptions import CampaignError

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import docs_models  # noqa: E402  (tools/docs_models.py, a repository tool)

SCHEMA = jsonschema.Draft202012Validator(model.campaign_schema())


def _doc_blocks(path: Path) -> list[str]:
    """The ```toml blocks of a Markdown file."""
    return re.findall(r"```toml\n(.*?)```", path.read_text(encoding="utf-8"), re.S)


def _test_strings(path: Path) -> list[str]:
    """The string constants of a test module (its campaign texts among them)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant)
            and isinstance(n.value, str)]


def campaigns() -> dict[str, dict]:
    """Every campaign document in the tree: name -> the parsed TOML.

    The shipped ones (scenarios/campaigns), the stored one (docs/data), those of the docs'
    TOML blocks, the bad-input corpus's, and every campaign text of the tests (a string that
    parses as TOML and names a ``scenario`` at its top level).
    """
    out: dict[str, dict] = {}
    files = sorted([*(ROOT / "scenarios" / "campaigns").glob("*.toml"),
                    *(ROOT / "docs" / "data").glob("*/campaign.toml"),
                    *(ROOT / "tests" / "bad_inputs").glob("campaign_*.toml")])
    for f in files:
        try:
            out[str(f.relative_to(ROOT))] = tomllib.loads(f.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError:
            continue  # a bad input that is no TOML at all (campaign_inline_table_extended)
    texts = [(f"{md.relative_to(ROOT)}[{i}]", t) for md in sorted((ROOT / "docs").glob("*.md"))
             for i, t in enumerate(_doc_blocks(md))]
    texts += [(f"{py.name}:{i}", t) for py in sorted((ROOT / "tests").glob("test_*.py"))
              for i, t in enumerate(_test_strings(py)) if "scenario =" in t]
    for name, text in texts:
        try:
            doc = tomllib.loads(text)
        except tomllib.TOMLDecodeError:
            continue  # a template ({n}) or a deliberately broken file
        if isinstance(doc.get("scenario"), str) and "simulation" not in doc:
            out[name] = doc
    return out


CAMPAIGNS = campaigns()


def _accepted(doc: dict) -> bool:
    try:
        model.parse_file(doc)
    except CampaignError:
        return False
    return True


def test_the_shipped_schema_is_the_generated_one():
    assert model.SCHEMA_FILE.read_text(encoding="utf-8") == model.schema_text(), (
        "run: .venv/bin/python tools/docs_models.py")
    jsonschema.Draft202012Validator.check_schema(json.loads(model.schema_text()))


def test_the_schema_takes_every_campaign_the_model_takes():
    assert len(CAMPAIGNS) >= 15, sorted(CAMPAIGNS)  # the shipped, docs' and tests' campaigns
    for f in ("scenarios/campaigns/paper_small.toml", "scenarios/campaigns/paper_robustness.toml",
              "docs/data/paper_robustness/campaign.toml"):
        assert f in CAMPAIGNS and _accepted(CAMPAIGNS[f]), f
    for name, doc in CAMPAIGNS.items():
        if _accepted(doc):
            errors = [e.message for e in SCHEMA.iter_errors(doc)]
            assert not errors, (name, errors)


def _keys(doc: dict, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    out = []
    for k, v in doc.items():
        out.append((*prefix, k))
        if isinstance(v, dict):
            out.extend(_keys(v, (*prefix, k)))
    return out


def _misspelt(doc: dict, path: tuple[str, ...]) -> dict:
    """A copy of doc with the key at ``path`` misspelt (a letter doubled)."""
    out = json.loads(json.dumps(doc))
    table = out
    for k in path[:-1]:
        table = table[k]
    k = path[-1]
    typo = k[:2] + k[1] + k[2:] if len(k) > 1 else k + k
    table[typo] = table.pop(k)
    return out


#: tables of [parameters] whose keys are names of the robot or the controller (a joint, a gain):
#: any name is a path there, checked against the robot by Campaign.check, not by the file's model
FREE = {"offset", "position", "velocity", "link_mass_scale", "link_inertia_scale", "gains"}


@pytest.mark.parametrize("name", ["scenarios/campaigns/paper_small.toml",
                                  "scenarios/campaigns/paper_robustness.toml"])
def test_a_misspelt_key_is_refused_by_the_schema_and_the_model(name):
    """Every key of a shipped campaign, misspelt: the schema refuses it and the model names it
    (but a joint's or a gain's name, which only the robot can check)."""
    doc = CAMPAIGNS[name]
    paths = [p for p in _keys(doc) if p[-1] != "kind"]  # kind misspelt: a parameter table
    assert len(paths) > 10
    for path in paths:
        bad = _misspelt(doc, path)
        if path[0] == "parameters" and len(path) > 2 and path[-2] in FREE:
            assert SCHEMA.is_valid(bad) and _accepted(bad), path
            continue
        assert not SCHEMA.is_valid(bad), path
        with pytest.raises(CampaignError) as e:
            model.parse_file(bad, "c.toml")
        assert e.value.key.startswith(".".join(path[:-1])), (path, str(e.value))
        typo = ".".join(_misspelt_path(path))
        if e.value.key == ".".join(path):  # a required key: missing, and the typo named
            assert f"unknown key '{typo.split('.')[-1]}': a typo" in str(e.value)
        elif len(path) == 1 or path[0] != "parameters" or path[-1] in ("low", "high"):
            assert e.value.key == typo, (path, str(e.value))
            assert "did you mean" in str(e.value), str(e.value)
        else:  # a parameter path off the registered patterns
            assert "not a parameter that can be varied (did you mean" in str(e.value), str(e.value)


def _misspelt_path(path: tuple[str, ...]) -> tuple[str, ...]:
    k = path[-1]
    return (*path[:-1], k[:2] + k[1] + k[2:] if len(k) > 1 else k + k)


def test_the_parameters_schema_follows_the_registered_kinds():
    """Each registered pattern, instantiated, is a path the schema and the model accept; a
    path off the patterns is refused by both."""
    for kind in PARAMETER_KINDS:
        segs = []
        for p in kind.pattern.split("."):
            if p.startswith("{"):
                name = p[1:-1]
                segs.append(kind.choices[name][-1] if name in kind.choices else
                            "0" if name == "index" else "base_y")
            else:
                segs.append(p)
        table: dict = {"kind": "grid", "values": [1.0]}
        for s in reversed(segs):
            table = {s: table}
        doc = {"scenario": "paper", "parameters": table}
        assert SCHEMA.is_valid(doc), kind.pattern
        assert _accepted(doc), kind.pattern
        dotted = {"scenario": "paper",
                  "parameters": {".".join(segs): {"kind": "grid", "values": [1.0]}}}
        assert SCHEMA.is_valid(dotted) and _accepted(dotted), kind.pattern
    for off in ({"plant": {"true": {"mass": {"kind": "grid", "values": [1.0]}}}},
                {"sensors": {"pose": {"noise_std_xy": {"kind": "grid", "values": [1.0]}}}},
                {"disturbance": {"forces": {"x": {"omega": {"kind": "grid", "values": [1.0]}}}}}):
        doc = {"scenario": "paper", "parameters": off}
        assert not SCHEMA.is_valid(doc), off
        assert not _accepted(doc), off


def test_the_schema_checks_a_distribution():
    def doc(d: dict) -> dict:
        return {"scenario": "paper", "samples": 2, "parameters": {"force": {"setpoint": d}}}

    good = [{"kind": "uniform", "low": 1.0, "high": 2.0, "seed": 3},
            {"kind": "normal", "mean": 1.0, "std": 0.1, "low": 0.5},
            {"kind": "log_uniform", "low": 1.0, "high": 2.0},
            {"kind": "grid", "values": [1.0, 2.0]}, {"kind": "grid", "start": 1, "stop": 2, "num": 3}]
    bad = [{"kind": "gaussian", "mean": 1.0, "std": 0.1}, {"kind": "uniform", "low": 1.0},
           {"kind": "uniform", "low": 1.0, "high": 2.0, "std": 1.0},
           {"kind": "normal", "mean": 1.0, "std": -0.1}, {"kind": "grid", "values": []},
           {"kind": "uniform", "low": "a", "high": 2.0}, {"kind": "uniform", "low": 1.0,
                                                          "high": 2.0, "seed": -1}]
    for d in good:
        assert SCHEMA.is_valid(doc(d)) and _accepted(doc(d)), d
    for d in bad:
        assert not SCHEMA.is_valid(doc(d)) and not _accepted(doc(d)), d


def test_docs_campaigns_md_tables_are_the_generated_ones():
    path = ROOT / "docs" / "campaigns.md"
    text = path.read_text(encoding="utf-8")
    for name in docs_models.docs_blocks():
        assert f"<!-- model:{name} -->" in text, name
    assert docs_models.rewrite_docs(text) == text, "run: .venv/bin/python tools/docs_models.py"
    for kind in PARAMETER_KINDS:
        assert f"`{kind.pattern}`" in text, kind.pattern
    for key in model.CampaignFile.model_fields:
        assert f"`{key}`" in text or f"[{key}]" in text, key


def test_mobman_schema_campaign_prints_the_shipped_schema():
    out = subprocess.run([sys.executable, "-m", "mobman_pin.cli", "schema", "--campaign"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout) == json.loads(model.SCHEMA_FILE.read_text(encoding="utf-8"))
