"""A run that diverges: its joint limits fold into one line under the divergence message
(issue 34, point 4).

A diverging run passes the URDF's limits of most joints just before it stops. Before, each was
a warning line (sixteen for the UR5 below) printed above the one line that said the run diverged
and where its data is; under ``--strict`` the first of them was the error and the divergence was
not reported at all. Now they are one note of the error (``__notes__``), printed indented under
it; summary.json keeps every limit. A run that does not diverge still warns per joint
(tests/test_faults.py::test_joint_limits_are_reported_and_warned).
"""

from __future__ import annotations

import json
import re
import warnings
from pathlib import Path

import pytest

from mobman_pin.cli.main import main
from mobman_pin.exceptions import MobmanWarning, SimulationDivergedError, strict
from mobman_pin.resources import scenario_path
from mobman_pin.scenarios import load_scenario
from mobman_pin.scenarios.runner import run_scenario

HAND_GAINS = "K_p = [750.0, 50.0, 20.0, 10.0, 2.0, 2.5, 0.2]"


@pytest.fixture(scope="module")
def blowing_up(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The UR5 scenario with its K_p a thousand times too large: diverges within 5 ms."""
    text = scenario_path("ur5").read_text(encoding="utf-8")
    assert HAND_GAINS in text
    path = tmp_path_factory.mktemp("diverge") / "blow.toml"
    text = text.replace(HAND_GAINS, "K_p = [7.5e5, 5e4, 2e4, 1e4, 2e3, 2.5e3, 2e2]")
    # the drives check would warn (an error under --strict) of the start transient such gains
    # make, before the run: the divergence is what is tested here
    assert text.count("\n[simulation]\n") == 1
    path.write_text(text.replace("\n[simulation]\n", '\n[simulation]\nfeasibility = "off"\n'),
                    encoding="utf-8")
    return path


def _limits(run: Path) -> dict[str, list[dict]]:
    return json.loads((run / "summary.json").read_text())["joint_limits"]


@pytest.mark.parametrize("strict_flag", [False, True], ids=["plain", "strict"])
def test_the_cli_prints_the_divergence_then_one_line_of_limits(blowing_up: Path, tmp_path: Path,
                                                              capsys, strict_flag: bool) -> None:
    out = tmp_path / "run"
    args = ["simulate", str(blowing_up), "--out", str(out), "--duration", "0.05", "--quiet"]
    assert main(args + (["--strict"] if strict_flag else [])) == 1
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert "Traceback" not in err and "warning:" not in err and "passed its" not in err, err
    assert lines[0].startswith("error: simulation diverged at t = ") and str(out) in lines[0]
    assert len(lines) == 2, err  # the divergence, and the limits folded under it
    limits = _limits(out)
    n = sum(len(v) for v in limits.values())
    assert n >= 10  # the case the issue describes: ten or more
    m = re.fullmatch(r"  before that it passed (\d+) joint limits of the URDF: (.*); the first "
                     r"at t = ([0-9.e-]+) s \(summary.json: joint_limits\)", lines[1])
    assert m is not None, lines[1]
    assert int(m.group(1)) == n
    for kind, entries in limits.items():
        if entries:
            assert f"{kind} of {entries[0]['joint']}" in m.group(2)
    first = min(e["first_time_s"] for v in limits.values() for e in v)
    assert float(m.group(3)) == pytest.approx(first, rel=1e-3)


def test_the_api_raises_with_the_limits_as_one_note(blowing_up: Path, tmp_path: Path) -> None:
    sc = load_scenario(blowing_up)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(SimulationDivergedError) as e:
            run_scenario(sc, tmp_path / "run", progress=False, duration=0.05)
    limit_warnings = [w for w in caught if issubclass(w.category, MobmanWarning)
                      and "limit" in str(w.message)]
    assert limit_warnings == []
    notes = getattr(e.value, "__notes__", [])
    assert len(notes) == 1 and "joint limits of the URDF" in notes[0]
    assert str(tmp_path / "run") in str(e.value)
    with strict(), pytest.raises(SimulationDivergedError):  # not a limit warning as the error
        run_scenario(sc, tmp_path / "run2", progress=False, duration=0.05)
