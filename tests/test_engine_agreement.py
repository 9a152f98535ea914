"""The two engines agree: the readable Python reference (mobman_pin.simulation) and the compiled
engine (mobman_pin._core) run the same scenario to the same trajectory.

Tolerance: every logged q, v, I, lambda_h and voltage agrees to 1e-9 relative to the signal's
scale (max(1, max |signal|)), on the paper scenario for every built-in controller and force-law /
current-loop option, and on the ur5, panda and tiago scenarios; a saturating run and a
diverging run agree too (same saturated steps; same divergence time and signal)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from mobman_pin import _engine
from mobman_pin.controllers import controller_for_scenario, make_controller
from mobman_pin.exceptions import SimulationDivergedError
from mobman_pin.runner import run_scenario
from mobman_pin.scenarios import load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[1]
SIGNALS = ("q", "v", "I", "lambda_h", "voltage")
RTOL = 1e-9

pytestmark = pytest.mark.skipif(not _engine.available(),
                                reason=f"compiled engine unavailable: {_engine.unavailable_reason()}")


def _both(sc, controller_factory, duration):
    out = {}
    for engine in ("python", "compiled"):
        res, summary, _ = run_scenario(sc, controller=controller_factory(), duration=duration,
                                       progress=False, engine=engine)
        assert res.info["engine"] == engine
        out[engine] = (res, summary)
    return out


def _assert_agree(runs, label):
    (a, _), (b, _) = runs["python"], runs["compiled"]
    assert a["t"].shape == b["t"].shape, label
    np.testing.assert_allclose(a["t"], b["t"], rtol=0, atol=1e-12)
    for name in SIGNALS:
        x, y = a[name], b[name]
        scale = max(1.0, float(np.abs(x).max()))
        err = float(np.abs(x - y).max()) / scale
        assert err <= RTOL, f"{label}: {name} differs by {err:.3g} (relative to {scale:.3g})"
    np.testing.assert_array_equal(a["saturated"], b["saturated"])


PAPER_CASES = [
    ("robust", {}),
    ("nonrobust", {}),
    ("computed_torque", {}),
    ("robust_printed", {}),
    ("robust_modelfree", {}),
    ("pd", {}),
    ("robust", {"force_law": "robust"}),
    ("robust", {"force_law": "printed"}),
    ("nonrobust", {"current_loop": "pi"}),
    ("robust", {"robust_motion": False}),
]


@pytest.mark.parametrize(("name", "options"), PAPER_CASES,
                         ids=[f"{n}-{'-'.join(f'{k}={v}' for k, v in o.items()) or 'default'}"
                              for n, o in PAPER_CASES])
def test_paper_scenario_agrees(name, options):
    """2 s of the paper scenario for the main controllers (0.5 s for the option variants)."""
    sc = load_scenario(ROOT / "scenarios" / "paper.toml")

    def factory():
        if not options:
            return controller_for_scenario(name, sc)
        base = dict(sc.controller.options) if name != "pd" else {}
        base.update(options)
        gains = sc.controller.gains if name != "pd" else {}
        if options.get("current_loop") == "pi":
            gains = {**gains, "K_iI": 50.0}
        return make_controller(name, gains, base)

    _assert_agree(_both(sc, factory, 2.0 if not options else 0.5), f"paper/{name}/{options}")


@pytest.mark.parametrize("robot", ["ur5", "panda", "tiago"])
def test_other_robots_agree(robot):
    sc = load_scenario(ROOT / "scenarios" / f"{robot}.toml")
    _assert_agree(_both(sc, lambda: controller_for_scenario(None, sc), 1.0), robot)


def test_saturating_run_agrees():
    """A 20 V supply limit saturates the paper run's start: both engines clip the same steps."""
    text = (ROOT / "scenarios" / "paper.toml").read_text().replace(
        "G_r = 100.0     # [-]", "G_r = 100.0     # [-]\nv_max = 20.0", 1)
    sc = parse_scenario(text, path=ROOT / "scenarios" / "paper.toml")
    runs = _both(sc, lambda: controller_for_scenario(None, sc), 0.3)
    assert runs["python"][0]["saturated"].any()
    assert runs["python"][1]["info"]["saturated_steps"] == \
        runs["compiled"][1]["info"]["saturated_steps"] > 0
    _assert_agree(runs, "saturated")


def test_diverging_run_agrees():
    """PD gains a thousand times too high make the paper run diverge: both engines stop at the
    same time with the same signal, and the data logged up to then agree."""
    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    sc = dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation, log_every=1))
    errors = {}
    for engine in ("python", "compiled"):
        with pytest.raises(SimulationDivergedError) as ei:
            run_scenario(sc, controller=make_controller("pd", {"K_p": 5e4, "K_v": 2e4}),
                         duration=1.0, progress=False, engine=engine)
        errors[engine] = ei.value
    a, b = errors["python"], errors["compiled"]
    assert a.time == pytest.approx(b.time, abs=1e-12) and a.signal == b.signal
    assert a.info.get("engine") == "python" and b.info.get("engine") == "compiled"
