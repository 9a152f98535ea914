"""One engine (issue 22): every shipped scenario, campaign, realism-study configuration and the
tests' realism scenarios run on the compiled engine when the extension is present.

The check is the one ``engine = "auto"`` makes (:func:`mobman_pin.scenarios.runner.select_engine`),
on the set-up each would run, and it must come without an EngineFallbackWarning. A short run of a
few of them confirms that the compiled engine really ran (``info["engine"]``).
"""

from __future__ import annotations

import importlib.util
import os
import sys
import warnings
from pathlib import Path

import pytest

from mobman_pin.exceptions import EngineFallbackWarning
from mobman_pin.scenarios import load_scenario, parse_scenario
from mobman_pin.scenarios.runner import build, run_scenario, select_engine
from mobman_pin.sim import _engine

ROOT = Path(__file__).resolve().parents[1]

if _engine.load_core() is None:
    if os.environ.get("CI"):
        raise RuntimeError(f"CI must build the compiled engine: {_engine.unavailable_reason()}")
    pytest.skip(f"compiled engine unavailable: {_engine.unavailable_reason()}",
                allow_module_level=True)


def _compiled(sc, controller=None) -> None:
    """select_engine on sc's set-up picks the compiled engine, and warns of no fallback."""
    setup = build(sc, controller)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        which, why = select_engine(setup, "auto", sc.simulation.integrator)
    assert which == "compiled", f"{sc.name}: {why}"
    assert not [x for x in w if issubclass(x.category, EngineFallbackWarning)]


@pytest.mark.parametrize("path", sorted((ROOT / "scenarios").glob("*.toml")), ids=lambda p: p.stem)
def test_shipped_scenarios_run_compiled(path):
    _compiled(load_scenario(path))


@pytest.mark.parametrize("path", sorted((ROOT / "scenarios" / "campaigns").glob("*.toml")),
                         ids=lambda p: p.stem)
def test_shipped_campaigns_run_compiled(path):
    """Sample 0 and a later sample of every controller of every shipped campaign."""
    from mobman_pin.campaigns import load_campaign

    camp = load_campaign(path)
    for c in camp.controllers:
        for sample in (0, min(7, camp.samples - 1)):
            sc = parse_scenario(_toml(camp.run_doc(sample, c, local=False)),
                                path=camp.scenario.path)
            _compiled(sc)


def _toml(doc) -> str:
    from mobman_pin.campaigns.spec import toml_dumps

    return toml_dumps(doc)


def _realism_study():
    spec = importlib.util.spec_from_file_location("realism_study",
                                                  ROOT / "benchmarks" / "realism_study.py")
    mod = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    sys.modules.setdefault("realism_study", mod)
    spec.loader.exec_module(mod)
    return mod


def test_realism_study_configurations_run_compiled():
    """Every configuration of docs/realism.md's study (benchmarks/realism_study.py tasks)."""
    from mobman_pin.scenarios.controller_loader import controller_for_scenario

    study = _realism_study()
    seen = set()
    for task in study.tasks(1.0):
        key = (task["text"], task["controller"])
        if key in seen:
            continue
        seen.add(key)
        sc = parse_scenario(task["text"], path=ROOT / "scenarios" / "paper.toml")
        _compiled(sc, controller_for_scenario(task["controller"], sc))
    assert len(seen) > 20


#: the realism sections tests/test_realism.py runs (sensors, unilateral contact, friction)
REALISM_TESTS = [
    "[sensors.force]\nnoise_std = 0.1\nbias = 0.2\ndelay = 2\n"
    "[sensors.velocity]\nkind = 'differentiated'\ncutoff_hz = 50.0\n",
    "[sensors.encoders]\ncounts_per_rev = 4096\n"
    "[sensors.velocity]\nkind = 'measured'\nnoise_std = 0.01\n"
    "[sensors.force]\nnoise_std = 0.05\nbias = 0.2\n"
    "[sensors.current]\nnoise_std = 0.01\nresolution = 0.005\n",
    "[sensors.force]\nbandwidth_hz = 20.0\ndelay = 3\n[sensors.current]\ndelay = 2\n"
    "[sensors.encoders]\ncounts_per_rev = 100000\n"
    "[sensors.velocity]\nkind = 'differentiated'\ncutoff_hz = 50.0\n",
]
CONTACTS = ["unilateral = true\n", "friction = { mu = 0.3, viscous = 0.5 }\n",
            "unilateral = true\nfriction = { mu = 0.3 }\n"]


@pytest.mark.parametrize("i", range(len(REALISM_TESTS) + len(CONTACTS)))
def test_realism_test_scenarios_run_compiled(i):
    text = (ROOT / "scenarios" / "paper.toml").read_text()
    if i < len(REALISM_TESTS):
        text += "\n" + REALISM_TESTS[i]
    else:
        text = text.replace("offset = 0.7        # [m]",
                            "offset = 0.7\n" + CONTACTS[i - len(REALISM_TESTS)])
    sc = parse_scenario(text, path=ROOT / "scenarios" / "paper.toml")
    _compiled(sc)
    if i in (1, len(REALISM_TESTS) + 2):  # and it really runs there
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res, summary, _ = run_scenario(sc, progress=False, duration=0.05)
        assert summary["info"]["engine"] == "compiled"
        assert "auto: every part" in summary["info"]["engine_reason"]
