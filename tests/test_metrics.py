"""The run metrics (mobman_pin.results.metrics) against a direct numpy computation of each.

The summary's numbers, the bounds' statistics and the comparison table's numbers all come from
the one metrics module; here each is recomputed from the logged signals in the most
straightforward way, on two real runs: the paper scenario (20 s, logged every 10th control
period, so the reference in force before a row is interpolated) and the ur5 scenario (1 s,
logged at every control instant, so it is the previous row's).
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from mobman_pin.campaigns.table import SUMMARY_COLUMNS
from mobman_pin.figures.paper import run_metrics
from mobman_pin.results.bounds import Bound, evaluate_bounds
from mobman_pin.results.metrics import (
    METRICS,
    STATS,
    WINDOW_TOL,
    metric_series,
    statistic,
    summary_layout,
    summary_metrics,
)
from mobman_pin.scenarios import load_scenario
from mobman_pin.scenarios.runner import run_scenario

ROOT = Path(__file__).resolve().parents[1]
REL = 1e-12


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """name -> (SimulationResult, summary): the paper run (20 s) and a ur5 run (1 s)."""
    text = (ROOT / "scenarios" / "ur5.toml").read_text()
    assert "log_every = 10" in text
    ur5 = tmp_path_factory.mktemp("metrics") / "ur5_every_row.toml"
    ur5.write_text(text.replace("log_every = 10", "log_every = 1"))
    out = {}
    for name, path, duration in (("paper", ROOT / "scenarios" / "paper.toml", None),
                                 ("ur5", ur5, 1.0)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res, summary, _ = run_scenario(load_scenario(path), None, progress=False,
                                           duration=duration)
        out[name] = (res, summary)
    return out


def _close(value: float | None, expected: float | None, scale: float = 0.0) -> bool:
    """Equal to REL relative, or to REL x scale (a difference of values of that size)."""
    if expected is None or value is None:
        return value is None and expected is None
    return math.isclose(value, expected, rel_tol=REL, abs_tol=REL * scale)


def _direct(res) -> dict[str, np.ndarray]:
    """Each metric per logged row, from the signals, without the metrics module."""
    t = np.asarray(res["t"])
    e = np.sqrt(((res["zeta"] - res["zeta_d"]) ** 2).sum(axis=1))
    ef = np.abs(res["lambda_h"] - res["lambda_d"]).max(axis=1)
    I, R = np.asarray(res["I"]), np.asarray(res["I_ref"])
    dtc = res.info["dt_control"]
    steps = res.info["log_every"] * res.info["dt_sim"] / dtc  # control periods between rows
    assert np.allclose(np.diff(t), res.info["log_every"] * res.info["dt_sim"])
    held = np.full_like(R, np.nan)
    if math.isclose(steps, 1.0):  # every row a control instant: the previous row's reference
        held[1:] = R[:-1]
    else:  # rows several periods apart: interpolated at t - T_c between the rows around it
        w = 1.0 - 1.0 / steps
        held[1:] = (1.0 - w) * R[:-1] + w * R[1:]
    return {"tracking": e, "force": ef, "current": np.abs(I - held).max(axis=1),
            "lag": np.abs(R - held).max(axis=1), "t": t}


@pytest.mark.parametrize("name", ["paper", "ur5"])
def test_the_summary_is_the_direct_computation(runs, name):
    res, s = runs[name]
    d = _direct(res)
    t = d["t"]
    assert s["duration_s"] == float(t[-1])
    e, ef, ei, lag = d["tracking"], d["force"], d["current"], d["lag"]
    amps = float(np.abs(res["I"]).max())  # the current errors are differences of currents
    assert _close(s["final"]["tracking_error"], float(e[-1]))
    assert _close(s["final"]["force_error_N"], float(ef[-1]))
    assert s["final"]["lambda_h_N"] == res["lambda_h"][-1].tolist()
    assert _close(s["final"]["current_error_A"], float(ei[-1]), amps)
    assert _close(s["rms"]["tracking_error"], float(np.sqrt(np.mean(e**2))))
    assert _close(s["rms"]["force_error_N"], float(np.sqrt(np.mean(ef**2))))
    after1, after5 = t >= 1.0, t >= 5.0
    assert after1.any()
    m1 = s["max_after_1s"]
    assert _close(m1["force_error_N"], float(ef[after1].max()))
    assert _close(m1["current_error_A"], float(ei[after1].max()), amps)
    assert _close(m1["current_lag_A"], float(lag[after1].max()), amps)
    assert m1["current_references"] == ("logged" if name == "ur5" else "interpolated")
    expected5 = float(e[after5].max()) if after5.any() else None  # the ur5 run ends at 1 s
    assert _close(s["max_after_5s"]["tracking_error"], expected5)
    # peaks and residuals over every step: the engine's figures, at least the logged maxima
    pm = res.info["figures"]["peaks"]
    assert s["peak"]["voltage_V"] == max(p["voltage_V"] for p in pm.values())
    assert s["peak"]["voltage_V"] >= np.nanmax(np.abs(res["voltage"]))
    assert s["peak"]["current_A"] >= np.abs(res["I"]).max()
    for key, sig in (("h_m", "h"), ("Av", "Av"), ("Jv", "Jv")):
        assert s["residual_max"][key] >= np.abs(res[sig]).max()


@pytest.mark.parametrize("name", ["paper", "ur5"])
def test_bounds_and_table_give_the_summary_numbers(runs, name):
    """The bounds, the comparison table and the summary read the same metrics."""
    res, s = runs[name]
    # summary (section, key) -> the same number as a bound (metric, stat, after), the table's
    same = {("final", "tracking_error"): (("tracking_error", "final", 0.0), "tracking_final"),
            ("rms", "tracking_error"): (("tracking_error", "rms", 0.0), "tracking_rms"),
            ("max_after_1s", "force_error_N"): (("force_error", "max", 1.0), "force_max_after"),
            ("max_after_1s", "current_error_A"): (("current_error", "max", 1.0),
                                                  "current_max_after"),
            ("max_after_1s", "current_lag_A"): (("current_lag", "max", 1.0), "current_lag_after"),
            ("max_after_5s", "tracking_error"): (("tracking_error", "max", 5.0), None)}
    bs = [Bound(f"b{i}", metric, 1.0, after, stat)
          for i, ((metric, stat, after), _) in enumerate(same.values())]
    got = evaluate_bounds(res, bs)
    m = run_metrics(_run_result(res, s))
    for i, ((sec, key), (_, column)) in enumerate(same.items()):
        value = s[sec][key]
        assert got[f"bound.b{i}"] == value, (sec, key)
        assert got[f"pass.b{i}"] == (None if value is None else value < 1.0), (sec, key)
        if column is not None:
            assert m[column] == value, column
    assert m["voltage_peak"] == s["peak"]["voltage_V"]
    assert (m["h_max"], m["Av_max"], m["Jv_max"]) == tuple(
        s["residual_max"][k] for k in ("h_m", "Av", "Jv"))
    # every campaign column is a number of the summary
    for path in SUMMARY_COLUMNS.values():
        v = s[path[0]][path[1]]
        assert v is None or isinstance(v, float), path


def _run_result(res, summary):
    from mobman_pin.results.rundir import RunResult

    return RunResult(Path("<in memory>"), {k: v[0] for k, v in res.signals.items()},
                     {k: v[1] for k, v in res.signals.items()}, summary, {})


def test_every_metric_is_defined_on_a_run(runs):
    res, _ = runs["ur5"]
    n = len(res["t"])
    for metric in METRICS:
        x = metric_series(res, metric)
        assert x.shape == (n,), metric
        assert np.isfinite(x[1:-1]).all(), metric  # row 0: no reference before; last: no step
    with pytest.raises(ValueError, match="unknown metric 'nope'"):
        metric_series(res, "nope")


def test_statistics_over_a_window():
    """The window starts at `after` less round-off; NaN (undefined) is left out of max and
    rms; final is the last row's value, None when it is undefined or the window is empty."""
    t = np.array([0.0, 0.5, 1.0 - 0.5 * WINDOW_TOL, 1.5, 2.0])
    x = np.array([9.0, np.nan, 3.0, np.nan, 2.0])
    assert statistic(t, x, "max", 1.0) == 3.0  # the row a round-off before 1 s counts
    assert statistic(t, x, "max", 1.0 + 1e-9) == 2.0
    assert statistic(t, x, "rms", 1.0) == pytest.approx(math.sqrt((9 + 4) / 2), rel=1e-15)
    assert statistic(t, x, "final", 1.0) == 2.0
    assert statistic(t, x, "max", 0.0, until=1.0) == 9.0
    assert statistic(t, x, "final", 0.0, until=1.6) is None  # the last row in it is NaN
    assert statistic(t, x, "max", 2.5) is None
    assert statistic(t, np.full(5, np.nan), "rms") is None
    assert statistic(t, np.array([1.0, np.inf, 1.0, 1.0, 1.0]), "max") == math.inf  # kept
    assert set(STATS) == {"max", "final", "rms"}
    with pytest.raises(ValueError, match="unknown statistic"):
        statistic(t, x, "mean")


def _fake_run(rows: int, with_reference: bool = True) -> dict[str, np.ndarray]:
    t = np.arange(rows) * 0.5
    rng = np.random.default_rng(3)
    sig = {"t": t, "zeta": rng.normal(size=(rows, 2)), "zeta_d": np.zeros((rows, 2)),
           "lambda_h": 10 + rng.normal(size=(rows, 1)), "lambda_d": np.full((rows, 1), 10.0),
           "I": rng.normal(size=(rows, 3)), "voltage": rng.normal(size=(rows, 3)),
           "tau": rng.normal(size=(rows, 3)), "h": np.zeros((rows, 1)),
           "Av": np.zeros((rows, 3)), "Jv": np.zeros((rows, 1))}
    sig["I_ref"] = rng.normal(size=(rows, 3)) if with_reference else np.full((rows, 3), np.nan)
    return sig


def test_a_run_without_rows_has_none_everywhere():
    s = summary_metrics(_fake_run(0))
    assert s["duration_s"] == 0.0
    for sec, key, *_ in summary_layout():
        assert s[sec][key] is None, (sec, key)
    assert s["final"]["lambda_h_N"] is None
    assert s["max_after_1s"]["current_references"] is None
    assert set(s["peak"].values()) == {None}
    assert set(s["residual_max"].values()) == {None}


def test_a_controller_without_current_reference_has_no_current_error():
    s = summary_metrics(_fake_run(8, with_reference=False))
    assert s["final"]["current_error_A"] is None
    assert s["max_after_1s"]["current_error_A"] is None
    assert s["max_after_1s"]["current_lag_A"] is None
    assert s["final"]["tracking_error"] is not None
    # no running figures: the peaks and residuals over the logged rows
    run = _fake_run(8)
    s = summary_metrics(run)
    assert s["peak"]["over"] == "logged rows"
    assert s["peak"]["voltage_V"] == float(np.abs(run["voltage"]).max())
    assert s["peak"]["torque"] == float(np.abs(run["tau"]).max())
