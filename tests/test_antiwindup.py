"""Saturation that degrades gracefully (issue 32, point 3): every integrator holds while the
drives sit at their supply (the PI current loop's, the force integral, the motion integral), on
both engines alike; a task beyond its drives for two seconds settles back when the demand
falls, and the run says it saturated; runs that never saturate are unchanged."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mobman_pin.control.current_loops import PICurrentLoop
from mobman_pin.exceptions import MotorSaturationWarning
from mobman_pin.plant.motors import MotorParameters
from mobman_pin.scenarios import parse_scenario
from mobman_pin.scenarios.runner import ScenarioReference, build
from mobman_pin.sim import _engine
from mobman_pin.sim.compiled import simulate_compiled
from mobman_pin.sim.loop import simulate

ROOT = Path(__file__).resolve().parents[1]


def test_pi_current_loop_integral_holds_only_where_it_winds_past_the_supply():
    """A PI loop far from its set-point on a 10 V supply: the integral of the motor whose
    voltage is past the supply holds, the other integrates; without a supply both integrate."""
    mot = MotorParameters.paper(2, v_max=10.0)
    loop = PICurrentLoop(np.zeros(2), np.array([50.0, 0.1]), 10.0, 100.0)
    loop.implicit_step(np.zeros(2), np.zeros(2), mot, 1e-4)
    assert loop.z[0] == 0.0 and loop.z[1] < 0.0  # motor 0 wants ~500 V: held
    free = PICurrentLoop(np.zeros(2), np.array([50.0, 0.1]), 10.0, 100.0)
    free.implicit_step(np.zeros(2), np.zeros(2), mot.with_v_max(None), 1e-4)
    assert free.z[0] < 0.0 and free.z[1] == loop.z[1]


class _ForcePulse:
    """lambda_d = 10 N, ``high`` N over [t0, t0 + 2) s (the force profile interface)."""

    def __init__(self, high: float, t0: float = 0.5):
        self.high, self.t0 = high, t0
        self.setpoint, self.initial = 10.0, 10.0

    def evaluate(self, t):
        t = np.asarray(t, float)
        lam = np.where((t >= self.t0) & (t < self.t0 + 2.0), self.high, 10.0)
        return (lam if lam.ndim else float(lam)), np.zeros_like(t)


#: the wheels and the first arm joint at 48 V, the force motor (arm_joint2) at 20 V
SUPPLY = [48.0, 48.0, 48.0, 20.0]


def _setup(tmp_path, high: float):
    text = (ROOT / "scenarios/paper.toml").read_text()
    text = text.replace("[controller.options]\n", '[controller.options]\ncurrent_loop = "pi"\n')
    text = text.replace("[plant.true.motors]\n", f"[plant.true.motors]\nv_max = {SUPPLY}\n")
    text = text.replace("K_d = 10.0 ", "K_iI = 200.0\nK_d = 10.0 ")
    text = text.replace("duration = 20.0 ", "duration = 4.0 ")
    sc = parse_scenario(text, path=tmp_path / "paper_12V.toml")
    s = build(sc)
    s.reference = ScenarioReference(sc.trajectory, _ForcePulse(high), s.plant.model.motion)
    return s


def _run(s, engine: str, duration: float = 4.0):
    f = simulate_compiled if engine == "compiled" else simulate
    sim = s.scenario.simulation
    s.reference.tabulate(sim.dt_control, int(np.ceil(duration / sim.dt_control)) + 1)
    return f(s.plant, s.controller, s.nominal, s.reference, s.q0, s.v0, duration,
             dt_sim=sim.dt_sim, dt_control=sim.dt_control, progress=False)


def _force_needing(tmp_path, volts: float) -> float:
    """The contact force [N] whose steady need on the force motor is ``volts`` [V] (the
    feasibility check's inverse dynamics at two forces: the need is affine in the force)."""
    from mobman_pin.scenarios.feasibility import task_needs

    v = []
    for lam in (10.0, 20.0):
        s = _setup(tmp_path, high=lam)
        s.reference = ScenarioReference(s.scenario.trajectory, _ForcePulse(lam, t0=0.0),
                                        s.plant.model.motion)
        n = task_needs(s.nominal.model, s.plant.motors, s.reference, s.q0, 0.2)
        v.append(np.abs(n["voltage"][1:]).max(axis=0))
    i = int(np.argmax(np.abs(v[1] - v[0])))
    return 10.0 + (volts - v[0][i]) * 10.0 / (v[1][i] - v[0][i])


ENGINES = ["python"] + (["compiled"] if _engine.load_core() is not None else [])


@pytest.mark.parametrize("engine", ENGINES)
def test_a_task_one_and_a_half_times_beyond_its_drives_for_two_seconds_settles_back(
        tmp_path, engine):
    """The paper's robot on a 20 V supply asked for 1.5x the force its force motor's supply
    holds, for 2 s: the drive saturates, the force falls short meanwhile, and 1 s after the
    demand falls back to 10 N the force is within 1 % and the motion tracked as in a run
    without the pulse; no divergence."""
    base = _run(_setup(tmp_path, high=10.0), engine)
    high = _force_needing(tmp_path, 1.5 * 20.0)  # 30 V on the force motor: 1.5 x the supply
    s = _setup(tmp_path, high=high)
    res = _run(s, engine)
    ratio = high / 10.0
    assert res.error is None and base.error is None
    t = res["t"]
    sat = np.asarray(res["saturated"], bool)
    assert sat[(t >= 0.6) & (t < 2.5)].mean() > 0.9  # saturated through the pulse
    lam = res["lambda_h"][:, 0]
    during = (t >= 1.5) & (t < 2.5)
    assert lam[during].max() < 10.0 * ratio * 0.9  # the force falls short while saturated
    after = t >= 3.5
    assert np.abs(lam[after] - 10.0).max() < 0.1, np.abs(lam[after] - 10.0).max()
    e = np.linalg.norm(res["zeta"] - res["zeta_d"], axis=1)
    e0 = np.linalg.norm(base["zeta"] - base["zeta_d"], axis=1)
    assert e[after].max() < 2.0 * e0[after].max() + 1e-3


@pytest.mark.skipif(len(ENGINES) < 2, reason="compiled engine unavailable")
def test_saturated_runs_are_equal_on_both_engines(tmp_path):
    """The anti-windup is the same on both engines: a saturated 0.6 s run agrees to 1e-7."""
    runs = [_run(_setup(tmp_path, high=40.0), e, duration=0.6) for e in ENGINES]
    for key in ("q", "I", "lambda_h"):
        a, b = runs[0][key], runs[1][key]
        assert np.abs(a - b).max() <= 1e-7 * max(1.0, np.abs(a).max()), key
    assert np.asarray(runs[0]["saturated"], bool).any()


def test_a_saturated_run_says_so(tmp_path):
    """run_scenario on the paper's task on 48 V drives (20 V on the force motor): its start
    (147 V in the first millisecond) saturates them; summary.json's saturation entry and a
    MotorSaturationWarning say that the motion is not tracked meanwhile."""
    from mobman_pin.scenarios.runner import run_scenario

    text = (ROOT / "scenarios/paper.toml").read_text().replace(
        "[plant.true.motors]\n", f"[plant.true.motors]\nv_max = {SUPPLY}\n")
    sc = parse_scenario(text, path=tmp_path / "p.toml")
    with pytest.warns(MotorSaturationWarning, match="not tracked while they do"):
        _, summary, _ = run_scenario(sc, progress=False, duration=0.2)
    sat = summary["saturation"]
    assert sat["steps"] > 0 and sat["first_s"] is not None and sat["tracking_while_saturated"] > 0
