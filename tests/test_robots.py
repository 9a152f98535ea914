"""Acceptance runs of the robust controller on the three URDF mobile manipulators.

Each scenario (scenarios/ur5.toml, panda.toml, tiago.toml) is run once over its full duration
(module-scoped cache, written to a run folder) and checked against the issue's acceptance:

* the contact force lambda_h stays within 2 % of its set-point for t >= 2 s;
* the motion error ||zeta - zeta_d|| stays bounded (< 0.05) and decreases (its mean over the
  last 2 s is below its mean over [0.5 s, 2.5 s]);
* the constraints hold: |h| < 1e-6 m, |A v| < 1e-10;
* the run folder has summary.json.

Run with ``--log-cli-level=INFO`` to see the figures. The three runs take ~1.5 min together.
"""

from __future__ import annotations

import json
import logging
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from mobman_pin.exceptions import MobmanWarning
from mobman_pin.scenarios import load_scenario
from mobman_pin.scenarios.runner import run_scenario

_log = logging.getLogger(__name__)  # shown with pytest's captured output (-rA, failures)

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
ROBOTS = ["ur5", "panda", "tiago"]

FORCE_TOL = 0.02  # fraction of the set-point
T_FORCE = 2.0  # [s] force tolerance applies from here
TRACK_BOUND = 0.05  # [m | rad] bound on ||zeta - zeta_d|| over the whole run
H_TOL = 1e-6  # [m]
AV_TOL = 1e-10

_runs: dict[str, dict] = {}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("robot_runs")


@pytest.fixture(scope="module")
def runs(run_dir):
    """name -> the run's figures; each scenario runs once per module, on first use."""

    def get(name: str) -> dict:
        if name not in _runs:
            sc = load_scenario(SCENARIOS / f"{name}.toml")
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                # the shipped tiago run passes some URDF limits (reported in summary.json:
                # joint_limits); whichever test runs it first must not print them
                warnings.simplefilter("ignore", MobmanWarning)
                res, summary, path = run_scenario(sc, run_dir / name, progress=False)
            wall = time.perf_counter() - t0
            t = np.asarray(res["t"])
            e = np.linalg.norm(np.asarray(res["zeta"]) - np.asarray(res["zeta_d"]), axis=1)
            lam = np.asarray(res["lambda_h"])
            lam_d = np.asarray(res["lambda_d"])
            setpoint = float(sc.force.evaluate(sc.simulation.duration)[0])
            late = t >= T_FORCE
            ferr = float(np.abs(lam[late] - lam_d[late]).max())
            early_w = (t >= 0.5) & (t <= 2.5)
            late_w = t >= t[-1] - 2.0
            figs = {
                "sc": sc, "res": res, "summary": summary, "path": path, "wall": wall,
                "t": t, "e": e, "setpoint": setpoint, "force_err": ferr,
                "e_at_2": float(np.interp(2.0, t, e)), "e_end": float(e[-1]),
                "e_max": float(e.max()), "e_early": float(e[early_w].mean()),
                "e_late": float(e[late_w].mean()),
                "h_max": float(np.abs(res["h"]).max()), "Av_max": float(np.abs(res["Av"]).max()),
            }
            _log.info(f"[{name}] {t[-1]:.1f} s simulated in {wall:.1f} s wall; "
                      f"force error after {T_FORCE:g} s {ferr:.4f} N "
                      f"({100 * ferr / setpoint:.3f} % of {setpoint:g} N); "
                      f"||zeta - zeta_d||: max {figs['e_max']:.4f}, at 2 s {figs['e_at_2']:.5f}, "
                      f"end {figs['e_end']:.5f}, mean [0.5, 2.5] s {figs['e_early']:.5f}, "
                      f"mean last 2 s {figs['e_late']:.5f}; |h| {figs['h_max']:.2e} m, "
                      f"|Av| {figs['Av_max']:.2e}")
            _runs[name] = figs
        return _runs[name]

    return get


@pytest.mark.parametrize("name", ROBOTS)
def test_force_within_two_percent(runs, name):
    r = runs(name)
    assert r["setpoint"] > 0
    assert r["force_err"] < FORCE_TOL * r["setpoint"], (
        f"{name}: |lambda_h - lambda_d| reaches {r['force_err']:.4f} N after {T_FORCE:g} s "
        f"(limit {FORCE_TOL * r['setpoint']:.3f} N)")


@pytest.mark.parametrize("name", ROBOTS)
def test_tracking_bounded_and_decreasing(runs, name):
    r = runs(name)
    assert np.all(np.isfinite(r["e"]))
    assert r["e_max"] < TRACK_BOUND, f"{name}: max ||zeta - zeta_d|| = {r['e_max']:.4f}"
    assert r["e_late"] < r["e_early"], (
        f"{name}: mean tracking error over the last 2 s ({r['e_late']:.5f}) is not below the "
        f"mean over [0.5, 2.5] s ({r['e_early']:.5f})")


@pytest.mark.parametrize("name", ROBOTS)
def test_constraints_hold(runs, name):
    r = runs(name)
    assert r["h_max"] < H_TOL, f"{name}: |h| reaches {r['h_max']:.2e} m"
    assert r["Av_max"] < AV_TOL, f"{name}: |A v| reaches {r['Av_max']:.2e}"


@pytest.mark.parametrize("name", ROBOTS)
def test_full_duration_and_summary_written(runs, name):
    r = runs(name)
    assert r["t"][-1] == pytest.approx(r["sc"].simulation.duration, abs=1e-6)
    path = Path(r["path"])
    summary_file = path / "summary.json"
    assert summary_file.is_file()
    data = json.loads(summary_file.read_text())
    assert data["controller"] == "robust"
    assert data["duration_s"] == pytest.approx(r["sc"].simulation.duration, abs=1e-6)
    assert data["final"]["force_error_N"] == pytest.approx(r["summary"]["final"]["force_error_N"])
