"""The current error that measures tracking (mobman_pin.results.current), and the lag apart."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from mobman_pin.results.bounds import Bound, evaluate_bounds
from mobman_pin.results.current import current_errors

ROOT = Path(__file__).resolve().parents[1]


def _held_sequence(tc: float, rows_per_period: int, n_periods: int):
    """A made-up log: the reference is updated every tc to a known sequence and held; rows
    every tc / rows_per_period; the current tracks the held reference with a known error."""
    t = np.arange(n_periods * rows_per_period + 1) * (tc / rows_per_period)
    k = np.floor(t / tc + 1e-9).astype(int)  # the last update at or before t
    ref_of_update = np.sin(0.3 * np.arange(n_periods + 1))[:, None] * np.array([1.0, -2.0])
    I_ref = ref_of_update[k]
    held = I_ref.copy()
    at = np.isclose(t / tc, np.round(t / tc))
    held[at] = ref_of_update[np.maximum(k[at] - 1, 0)]  # just before an update: the previous
    err = 1e-4 * np.cos(t)[:, None]
    return t, held + err, I_ref, held, err, at


@pytest.mark.parametrize("rows_per_period", [1, 2, 4])
def test_the_reference_in_force_is_read_from_the_log(rows_per_period):
    """Rows at every update or finer: the reference followed before each row is exactly the
    one the log shows for the period that ended there; the tracking error is the current's
    own error and the lag is the reference's jump at the update (zero between updates)."""
    tc = 5e-4
    t, I, I_ref, held, err, at = _held_sequence(tc, rows_per_period, 40)
    ce = current_errors(t, I, I_ref, tc)
    assert ce.exact
    assert np.isnan(ce.tracking[0]).all()  # t = 0: nothing was followed before
    np.testing.assert_allclose(ce.tracking[1:], np.broadcast_to(err[1:], I[1:].shape), atol=1e-15)
    np.testing.assert_allclose(ce.lag[1:][at[1:]], (I_ref - held)[1:][at[1:]], atol=1e-15)
    assert np.all(ce.lag[~at] == 0.0)


def test_rows_further_apart_than_the_period_interpolate_the_reference():
    """Rows every 4 periods: the reference at t - T_c is interpolated between the logged rows
    (exact for a reference linear in time) and the result says so."""
    tc = 1e-3
    t = np.arange(0, 0.2 + 1e-12, 4 * tc)
    slope = np.array([2.0, -0.5])  # [A/s]
    I_ref = t[:, None] * slope
    I = I_ref - tc * slope + 3e-5  # tracks the reference of the period before, 3e-5 A off
    ce = current_errors(t, I, I_ref, tc)
    assert not ce.exact
    np.testing.assert_allclose(ce.tracking[1:], 3e-5, rtol=1e-9)
    np.testing.assert_allclose(ce.lag[1:], np.broadcast_to(tc * slope, ce.lag[1:].shape),
                               rtol=1e-9)


def _paper_run(dt_scale: float, log_every: int, duration: float):
    from mobman_pin.scenarios import load_scenario
    from mobman_pin.scenarios.runner import run_scenario

    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    sc = sc.replace(simulation=sc.simulation.replace(
                                                                log_every=log_every))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res, summary, _ = run_scenario(sc, None, progress=False, duration=duration,
                                       engine="python", dt_scale=dt_scale)
    return res, summary


def test_on_the_paper_run_the_lag_halves_with_the_period_and_the_tracking_error_does_not():
    """The old "current error" |I - I_ref(t)| is mostly one control period of the reference's
    motion: it halves with the period. The tracking error (against the reference followed)
    does not scale with it and is much smaller; the summary reports both, and the bounds
    evaluate the tracking error. Independent check: with every row logged, the reference
    followed before a control instant is the previous row's."""
    after = 0.15
    runs = {s: _paper_run(s, 1, 0.3) for s in (1.0, 0.5)}
    got = {}
    for s, (res, summary) in runs.items():
        t = res["t"]
        a = t >= after
        I, R = np.asarray(res["I"]), np.asarray(res["I_ref"])
        if s == 1.0:  # rows at every control instant: the previous row is the one followed
            track = np.abs(I[1:] - R[:-1])[a[1:]].max()
            lag = np.abs(R[1:] - R[:-1])[a[1:]].max()
            vals = evaluate_bounds(res, [Bound("c", "current_error", 1.0, after),
                                         Bound("l", "current_lag", 1.0, after)])
            assert vals["bound.c"] == pytest.approx(track, rel=1e-12)
            assert vals["bound.l"] == pytest.approx(lag, rel=1e-12)
        ce = current_errors(t, I, R, res.info["dt_control"])
        got[s] = (np.nanmax(np.abs(ce.tracking[a])), np.nanmax(np.abs(ce.lag[a])),
                  np.abs(I - R)[a].max())
        assert summary["max_after_1s"]["current_lag_A"] is None or np.isfinite(
            summary["max_after_1s"]["current_lag_A"])
    (tr1, lag1, old1), (tr2, lag2, old2) = got[1.0], got[0.5]
    assert lag2 / lag1 == pytest.approx(0.5, rel=0.1)
    assert old2 / old1 == pytest.approx(0.5, rel=0.15)
    assert tr2 / tr1 == pytest.approx(1.0, rel=0.2)
    assert tr1 < 0.2 * lag1


def test_the_default_logging_interpolates_within_a_tenth_of_the_exact_value():
    """The paper scenario logs every 10th period: its tracking error, from interpolated
    references, is within 10 % of the one from the same run logged every period, and the
    summary says the references were interpolated."""
    res, _ = _paper_run(1.0, 1, 0.3)
    t, I, R = res["t"], np.asarray(res["I"]), np.asarray(res["I_ref"])
    tc = res.info["dt_control"]
    a = t >= 0.15
    exact = current_errors(t, I, R, tc)
    sub = current_errors(t[::10], I[::10], R[::10], tc)
    assert exact.exact and not sub.exact
    e_exact = np.nanmax(np.abs(exact.tracking[::10][a[::10]]), axis=0)
    e_sub = np.nanmax(np.abs(sub.tracking[a[::10]]), axis=0)
    np.testing.assert_allclose(e_sub, e_exact, rtol=0.1)
    _, summary = _paper_run(1.0, 10, 1.05)
    assert summary["max_after_1s"]["current_references"] == "interpolated"
