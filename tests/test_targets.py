"""The targets a run is judged by (mobman_pin.results.targets) and `mobman simulate`'s closing lines."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from mobman_pin.cli.main import main
from mobman_pin.results import load
from mobman_pin.results.targets import default_targets, evaluate_targets, format_targets

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"


def _synthetic(duration: float = 6.0, dt: float = 0.01) -> dict[str, np.ndarray]:
    """A made-up run: decaying errors with a known maximum in each window."""
    t = np.arange(0.0, duration + dt / 2, dt)
    lam_d = np.full((len(t), 1), 10.0)
    lam = lam_d + 0.5 * np.exp(-5 * t)[:, None]  # 0.5 N at t = 0, 3.4e-3 N at 1 s
    zd = np.column_stack([np.sin(t), np.cos(t)])
    z = zd + 0.03 * np.exp(-0.1 * t)[:, None] * np.array([0.6, 0.8])  # ||e|| = 0.03 e^{-0.1 t}
    I_ref = np.zeros((len(t), 3))
    I = I_ref + 0.02 * np.exp(-t)[:, None]  # 7.4e-3 A at 1 s
    return {"t": t, "lambda_h": lam, "lambda_d": lam_d, "zeta": z, "zeta_d": zd, "I": I,
            "I_ref": I_ref, "h": np.full((len(t), 1), 1e-15), "Av": np.full((len(t), 3), 2e-7),
            "Jv": np.zeros((len(t), 1)), "voltage": np.zeros((len(t), 3))}


def test_targets_are_the_acceptance_bounds_evaluated_on_the_samples():
    """Each value is the window's statistic, computed here directly, against the acceptance
    bound; a window the run does not reach has no value."""
    run = _synthetic()
    t = run["t"]
    got = {tg.name: tg for tg in evaluate_targets(run)}
    assert [tg.name for tg in evaluate_targets(run)] == [b.name for b in default_targets()]
    # force: a fraction of the 10 N set-point
    assert got["force"].value == pytest.approx(0.5 * np.exp(-5 * t[t >= 1.0][0]) / 10.0)
    assert got["force"].limit == 0.01 and got["force"].met is True
    # 0.03 e^{-0.5} = 0.0182 < 0.02: met
    assert got["tracking"].value == pytest.approx(0.03 * np.exp(-0.1 * t[t >= 5.0][0]))
    assert got["tracking"].limit == 0.02 and got["tracking"].met is True
    for tg in got.values():
        assert tg.met == (tg.value < tg.limit)
    # a table without run information: the row before is the reference followed (I_ref = 0)
    assert got["current"].value == pytest.approx(0.02 * np.exp(-t[t >= 1.0][0]))
    assert got["contact"].value == pytest.approx(1e-15) and got["contact"].met
    assert got["rolling"].value == pytest.approx(2e-7) and got["rolling"].met
    short = {tg.name: tg for tg in evaluate_targets(_synthetic(duration=2.0))}
    assert short["tracking"].value is None and short["tracking"].met is None
    lines = format_targets(list(short.values()), duration=2.0)
    assert any("not reached" in ln and ln.startswith("tracking") for ln in lines)
    worse = _synthetic()
    worse["zeta"] = worse["zeta_d"] + 0.05  # ||e|| = 0.05 sqrt(2) > 0.02
    assert {tg.name: tg for tg in evaluate_targets(worse)}["tracking"].met is False


def test_every_acceptance_bound_has_its_reason_and_none_is_called_the_papers():
    """Acceptance bounds carry a reason (a task tolerance or the model's constraints); the
    regression values say they are regression values; no reason claims the paper's number."""
    from mobman_pin.results.bounds import ACCEPTANCE_BOUNDS, DEFAULT_BOUNDS, REGRESSION_VALUES

    assert DEFAULT_BOUNDS is ACCEPTANCE_BOUNDS
    for b in ACCEPTANCE_BOUNDS:
        assert b.reason.startswith(("task tolerance", "the model")), b
        assert "paper's bound" not in b.reason and "paper's 0" not in b.reason
    for b in REGRESSION_VALUES:
        assert b.reason.startswith("regression value"), b
    acc = {b.name: b for b in ACCEPTANCE_BOUNDS}
    # the regression values are tighter than the acceptance bounds they shadow
    reg = {b.name: b for b in REGRESSION_VALUES}
    assert reg["force"].limit < acc["force"].limit * 10.0  # 0.015 N < 1 % of 10 N
    assert reg["tracking"].limit < acc["tracking"].limit
    assert reg["current"].limit < acc["current"].limit


def test_the_nominal_run_holds_the_regression_values():
    """The nominal run (REGRESSION_RUN) measures below each regression value, and each value is
    just above what it measures (within 25 %; round-off values: below 1e-12): they are what
    this version does, so that a change that makes the nominal run worse is seen."""
    import warnings

    from mobman_pin.results.bounds import REGRESSION_RUN, REGRESSION_VALUES, evaluate_bounds
    from mobman_pin.scenarios.runner import run_scenario

    name, controller, duration = REGRESSION_RUN
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res, _, _ = run_scenario(ROOT / "scenarios" / f"{name}.toml", None,
                                 controller=controller, duration=duration, progress=False)
    got = evaluate_bounds(res, REGRESSION_VALUES)
    for b in REGRESSION_VALUES:
        value = got[f"bound.{b.name}"]
        assert value is not None and value < b.limit, (b, value)
        if b.limit > 1e-9:
            assert value > 0.75 * b.limit, (b, value)


def test_format_aligns_columns_and_spells_out_symbols():
    lines = format_targets(evaluate_targets(_synthetic()), ascii_only=True)
    assert len(lines) == 5 and all(ln.isascii() for ln in lines)
    assert "|lambda_h - lambda_d| / |lambda_d|" in lines[0] and "|zeta - zeta_d|" in lines[1]
    starts = {ln.index("<") for ln in lines}
    assert len(starts) == 1  # the limits line up
    unicode_lines = format_targets(evaluate_targets(_synthetic()))
    assert "‖ζ − ζ_d‖" in unicode_lines[1]


def test_simulate_ends_with_the_targets_and_the_replay_command(tmp_path, capsys):
    """`mobman simulate` prints each target with the run's value (the values of the saved run)
    and, last, the replay command for the run folder."""
    out = tmp_path / "run"
    assert main(["simulate", str(PAPER), "--out", str(out), "--duration", "1.2", "--quiet"]) == 0
    text = capsys.readouterr().out
    lines = text.strip().splitlines()
    assert lines[-1] == f"next: mobman replay {out.absolute()} --out {out.absolute() / 'replay.html'}"
    i = lines.index("targets (the acceptance bounds: task tolerances, each with its reason in "
                    "docs/acceptance.md; the paper states no numbers):")
    rows = lines[i + 1:-1]
    # the current tracking error and the hold's lag, apart, as summary.json has them
    after = json.loads((out / "summary.json").read_text())["max_after_1s"]
    (cur,) = [ln for ln in lines if ln.strip().startswith("current tracking error")]
    assert f"max {after['current_error_A']:.4g} A over t >= 1 s" in cur
    assert f"(the lag, not a tracking error): max {after['current_lag_A']:.4g} A" in cur
    expected = evaluate_targets(load(out))
    assert len(rows) == len(expected)
    for row, tg in zip(rows, expected, strict=True):
        assert row.split()[0] == tg.name
        if tg.value is None:
            assert "not reached" in row  # tracking: its window starts at 5 s
        else:
            assert f"{tg.value:.3g}" in row and f"< {tg.limit:g}" in row
            assert re.search(r"\b(ok|MISSED)$", row)


def test_a_scenarios_targets_table_overrides_adds_and_drops_bounds(tmp_path, capsys):
    """[targets] follows the campaign [bounds] schema: a default bound overridden key by key,
    one dropped, a new one added; mobman simulate prints the scenario's own targets, and
    summary.json holds them with the run's values (the values of the saved run)."""
    from mobman_pin.results.bounds import DEFAULT_BOUNDS
    from mobman_pin.scenarios import load_scenario, parse_scenario

    text = PAPER.read_text() + """
[targets.force]
limit = 0.02
after = 0.5
metric = "force_error"
[targets.rolling]
enabled = false
[targets.peak_voltage]
metric = "voltage"
limit = 150.0
"""
    sc = parse_scenario(text, path=PAPER)
    names = [b.name for b in sc.targets]
    assert names == ["force", "tracking", "current", "contact", "peak_voltage"]
    force = sc.targets[0]
    assert (force.limit, force.after, force.metric) == (0.02, 0.5, "force_error")
    assert load_scenario(PAPER).targets == DEFAULT_BOUNDS
    assert sc.to_dict()["targets"]["peak_voltage"]["limit"] == 150.0

    path = tmp_path / "paper_targets.toml"
    path.write_text(text.replace('name = "paper"', 'name = "paper_targets"', 1))
    out = tmp_path / "run"
    assert main(["simulate", str(path), "--out", str(out), "--duration", "0.8", "--quiet"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    i = lines.index("targets (scenario paper_targets's [targets]):")
    rows = lines[i + 1:-1]
    assert [r.split()[0] for r in rows] == names
    saved = json.loads((out / "summary.json").read_text())["targets"]
    expected = evaluate_targets(load(out), sc.targets)
    assert [s["name"] for s in saved] == names
    for s, tg in zip(saved, expected, strict=True):
        assert s["value"] == pytest.approx(tg.value) and s["met"] == tg.met
    assert saved[-1]["value"] == pytest.approx(float(np.nanmax(np.abs(load(out)["voltage"]))))


@pytest.mark.parametrize("body, needle", [
    ("[targets.force]\nlimit = -1.0\n", "limit"),
    ("[targets.force]\nlimt = 0.1\n", "limt"),
    ("[targets.new]\nlimit = 0.1\n", "metric"),
    ("[targets.new]\nmetric = \"speed\"\nlimit = 0.1\n", "speed"),
    ("[targets]\nuse_defaults = 1\n", "use_defaults"),
])
def test_a_bad_targets_table_names_the_key(body, needle):
    from mobman_pin.exceptions import ScenarioError
    from mobman_pin.scenarios import parse_scenario

    with pytest.raises(ScenarioError, match=needle):
        parse_scenario(PAPER.read_text() + "\n" + body, path=PAPER)
