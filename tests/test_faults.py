"""Faults during runs: numerical failures and singular partitions as divergences with the data
saved (both engines), Ctrl-C (SIGINT) at start-up and mid-run, joint limits and drift."""

from __future__ import annotations

import json
import os
import re
import shutil
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from _urdf_reference import ROVER, WHEEL

from mobman_pin import results
from mobman_pin.exceptions import MobmanWarning, SimulationDivergedError
from mobman_pin.resources import scenario_path
from mobman_pin.scenarios import load_scenario, parse_scenario
from mobman_pin.scenarios.runner import run_scenario
from mobman_pin.sim import _engine

# under pytest-xdist (make test), this module's tests share one worker:
# its module fixtures make the crossing runs
pytestmark = pytest.mark.xdist_group("faults")

PAPER = scenario_path("paper")


def _paper_text(**replace: str) -> str:
    text = PAPER.read_text(encoding="utf-8")
    for old, new in replace.items():
        assert old in text, old
        text = text.replace(old, new)
    return text


def _crossing(tmp_path: Path) -> Path:
    """The paper scenario with a heading that crosses pi/2, where the wheel partition's
    dependent block (base_x, wheels) is singular: theta_d = 0.6 + 1.2 sin t reaches pi/2 at
    t ~ 0.95 s."""
    p = tmp_path / "crossing.toml"
    p.write_text(_paper_text(**{
        "[trajectory.base_theta]      # θ_d = 1.0 sin t [rad]\nkind = \"sine\"\n"
        "ramp = 0.0                   # the velocity step at t = 0 kept on purpose (the paper's "
        "sine)\namplitude = 1.0":
        "[trajectory.base_theta]\nkind = \"sine\"\nramp = 0.0\noffset = 0.6\namplitude = 1.2",
        "duration = 20.0": "duration = 1.5"}), encoding="utf-8")
    return p


@pytest.fixture(scope="module")
def crossing_runs(tmp_path_factory):
    """The crossing scenario on both engines: (error, run folder) per engine."""
    tmp = tmp_path_factory.mktemp("crossing")
    sc = load_scenario(_crossing(tmp))
    out = {}
    for engine in ("compiled", "python"):
        with pytest.raises(SimulationDivergedError) as err:
            run_scenario(sc, tmp / engine, progress=False, engine=engine)
        out[engine] = (err.value, tmp / engine)
    return out


@pytest.mark.parametrize("engine", ["compiled", "python"])
def test_singular_partition_mid_run_is_a_divergence_with_data(crossing_runs, engine):
    """The heading crossing the wheel partition's singular angle stops the run (no silent
    kilovolt spike): a divergence naming the partition and its coordinates at the time the
    heading is near pi/2, with the data up to then saved."""
    e, folder = crossing_runs[engine]
    assert "partition became singular" in e.signal
    assert "base_x" in e.signal and "wheel partition" in e.signal
    assert e.saved_to == str(folder)
    run = results.load(folder)
    t, q = run["t"], run["q"]
    assert 0.5 < e.time < 1.5 and t[-1] <= e.time + 1e-12
    theta = q[-1, 2]
    assert abs(np.cos(theta)) < 0.05  # the heading is at the singular angle
    # no kilovolt spike before the stop: the voltages stay within 10x the early run's peak
    v = np.abs(run["voltage"])
    early = np.nanmax(v[t < 0.5])
    assert np.nanmax(v) < 10 * early + 50
    assert "error" in run.summary


def test_engines_agree_on_the_divergence(crossing_runs):
    """Both engines stop at the same step with the same message."""
    (ec, _), (ep, _) = crossing_runs["compiled"], crossing_runs["python"]
    assert ec.signal.split("(condition")[0] == ep.signal.split("(condition")[0]
    assert ec.time == pytest.approx(ep.time, abs=1e-3)


@pytest.mark.parametrize("engine", ["compiled", "python"])
def test_linalg_error_mid_run_is_a_divergence(tmp_path, engine, monkeypatch):
    """A LinAlgError raised by the numerics mid-run (here: the plant's KKT solve failing at
    t >= 0.05 s) is a divergence naming the KKT system, with the data up to then saved."""
    sc = parse_scenario(_paper_text(**{"duration = 20.0": "duration = 0.2"}),
                        path=tmp_path / "s.toml")
    if engine == "python":
        from mobman_pin.sim import loop as simulation

        real = simulation.Plant.step

        def failing(self, q, v, I, t, project=True):
            if t >= 0.05:
                raise np.linalg.LinAlgError("singular KKT matrix (LAPACK info 3)")
            return real(self, q, v, I, t, project=project)

        monkeypatch.setattr(simulation.Plant, "step", failing)
    else:
        from mobman_pin.sim import compiled as engine_compiled

        real_prepare = engine_compiled.prepare

        class Failing:
            def __init__(self, run):
                self.run = run

            def __getattr__(self, name):
                return getattr(self.run, name)

            def advance(self, steps):
                self.run.advance(min(steps, 100))
                if self.run.sim.time >= 0.05:
                    raise np.linalg.LinAlgError("M1 = H^T M H is not positive definite")

        monkeypatch.setattr(engine_compiled, "prepare", lambda *a, **k: Failing(real_prepare(*a, **k)))
    with pytest.raises(SimulationDivergedError) as err:
        run_scenario(sc, tmp_path / "run", progress=False, engine=engine)
    e = err.value
    assert e.signal.startswith("singular KKT system (")
    assert 0.05 <= e.time < 0.06
    run = results.load(tmp_path / "run")
    assert run["t"][-1] <= e.time + 1e-12 and run["t"].size >= 5


# ---------------------------------------------------------------------------- Ctrl-C (SIGINT)
#
# What is promised (docs/faults.md): a Ctrl-C once `main()` runs -- while the subcommand imports
# its libraries and sets up, or during the run -- ends `mobman` with exit 130 and one line on
# stderr, never a traceback; during the run, the data up to then is saved and marked
# interrupted. (A Ctrl-C while Python itself starts, before the package's first line, is out of
# the package's reach and not tested.)
#
# Every interrupt is sent on a sign the program gives, never after a sleep: a line of
# Python's import profile (PYTHONPROFILEIMPORTTIME, printed as each module finishes importing)
# for a moment of the start-up, the progress bar (drawn on a terminal: the child's stderr is a
# pty) for the run. The runs are 1000 s long (~10 s on the compiled engine, hours on python),
# so the signal always finds them running; the spawn fixture kills each child's process group
# at teardown.
#
# The command is `mobman` (the console script users run), not `python -m mobman_pin.cli`:
# under -m, CPython 3.11 exits by killing itself with SIGINT (status -2; a shell shows 130)
# when a KeyboardInterrupt once escaped an exec() of a string -- dataclasses' generated methods,
# when the interrupt lands while a dataclass is created during an import -- even though main()
# caught it and returned 130.

CLI = [Path(sys.executable).parent / "mobman"]
ENV = {**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONPROFILEIMPORTTIME": "1"}


def _imported(module: str) -> str:
    """The regular expression of the import profile's line for ``module`` (printed once
    imported)."""
    return rf"^import time:\s+\d+ \|\s+\d+ \|\s*{re.escape(module)}\s*$"


#: the progress bar of a run of _long_run past t = 0 (group 1: the simulated time shown [s])
PROGRESS = r"simulating:.*\|\s*(?!0\.00/)(\d+\.\d+)/1000\.00 s sim"


def _messages(err: str) -> list[str]:
    """The lines of a child's stderr other than the import profile's and the progress bar's (tqdm
    redraws its line with carriage returns; a pty ends lines with \r\n)."""
    parts = (x.strip() for x in re.split(r"[\r\n]+", err))
    return [x for x in parts if x and not x.startswith(("import time:", "simulating:"))]


@pytest.fixture(scope="module")
def previous_run(tmp_path_factory) -> Path:
    """A run folder of 0.01 s of the paper scenario: what --out holds before the interrupted
    run (a run folder; mobman refuses an --out holding files that are not a run)."""
    d = tmp_path_factory.mktemp("previous") / "run"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a run shorter than the targets' windows
        run_scenario(load_scenario(PAPER), d, progress=False, duration=0.01)
    return d


def _files(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` with its contents (to show a folder was left untouched)."""
    return {str(f.relative_to(folder)): f.read_bytes() for f in sorted(folder.rglob("*"))
            if f.is_file()}


def _long_run(tmp_path: Path, previous: Path | None = None) -> tuple[Path, Path]:
    """A 1000 s paper scenario (~10 s on the compiled engine, hours on python; no
    disturbance: its table for the compiled engine is built step by step in Python; one sample
    every 100 steps = 0.05 s) and its --out folder: a copy of ``previous`` (a run folder), or
    not there yet.

    Not longer: the compiled engine tabulates the reference at every step before the run
    (~0.2 kB a step: 450 MB for these 2e6 steps)."""
    sc = tmp_path / "long.toml"
    text = _paper_text(**{"duration = 20.0": "duration = 1000.0",
                          "log_every = 10": "log_every = 100"})
    i = text.index("forces = [")
    j = text.index("]\n", text.index('kind = "cos" },')) + 2
    sc.write_text(text[:i] + "forces = []\n" + text[j:], encoding="utf-8")
    out = tmp_path / "run"
    if previous is not None:
        shutil.copytree(previous, out)
    return sc, out


def _assert_one_line(code: int, err: str, child) -> str:
    """Exit 130, no traceback, and one line ``interrupted (Ctrl-C)...``; returns it."""
    assert code == 130, child.describe()
    assert "Traceback" not in err and "Exception ignored" not in err, child.describe()
    lines = _messages(err)
    assert len(lines) == 1 and lines[0].startswith("interrupted (Ctrl-C)"), child.describe()
    return lines[0]


#: how long an interrupted `mobman` may take to exit [s]: the issue's 1 s, with room for a
#: loaded machine (two CPU-bound processes beside the tests on two cores)
EXIT_LATENCY = 15.0

_COMPILED = pytest.mark.skipif(not _engine.available(), reason="the compiled engine is not built")

#: moments of `mobman simulate`'s start-up, once main() runs: the modules it imports after
#: mobman_pin.sim.faults (whose install_sigint main calls first), in their order (import profile);
#: the interrupt lands just after the module's import, in what comes next
START_UP = [
    "mobman_pin.replay",            # the parser
    "numpy",                        # the output folder's checks
    "mobman_pin.results.checks",    # the scenario's parser
    "mobman_pin.scenarios",
    "pinocchio",                    # the model and the robot
    "mobman_pin.robot",
    "mobman_pin.scenarios.runner",  # the controller
    "mobman_pin.controllers",
    pytest.param("mobman_pin.sim.compiled", marks=_COMPILED),  # the run's set-up
]


@pytest.mark.parametrize("module", START_UP)
def test_sigint_during_the_start_up(tmp_path, spawn, previous_run, module):
    """Ctrl-C while `mobman simulate` imports its libraries and sets up: exit 130, one line, no
    traceback, soon, and the previous run in --out untouched."""
    sc, out = _long_run(tmp_path, previous_run)
    before = _files(out)
    child = spawn([*CLI, "simulate", sc, "--out", out, "--quiet"], cwd=tmp_path, env=ENV)
    started = child.wait_for(_imported("mobman_pin.sim.faults"))
    child.wait_for(_imported(module), start=started.end())
    t0 = time.monotonic()
    child.interrupt()
    code, _, err = child.finish()
    took = time.monotonic() - t0
    _assert_one_line(code, err, child)
    assert took < EXIT_LATENCY, (took, child.describe())
    assert _files(out) == before


@pytest.mark.parametrize("engine", [pytest.param("compiled", marks=_COMPILED), "python"])
def test_sigint_mid_run_saves_the_partial_run(tmp_path, spawn, previous_run, engine):
    """Ctrl-C during the run: exit 130, a one-line message, the data up to then saved and
    marked interrupted: in the run folder when it was empty, beside it (RUN.interrupted) when
    it held a previous run, which stays untouched (the new run never completed)."""
    sc, out = _long_run(tmp_path, previous_run)
    before = _files(out)
    child = spawn([*CLI, "simulate", sc, "--out", out, "--engine", engine], cwd=tmp_path,
                  env=ENV, tty_stderr=True)
    # the sign: the progress bar, drawn once the run has lasted a second (then ~10 times a
    # second), showing a simulated time past 0 (its first drawing shows 0.00)
    bar = child.wait_for(PROGRESS)
    shown = float(bar.group(1))
    assert _files(out) == before  # untouched while the run goes on
    t0 = time.monotonic()
    child.interrupt()
    code, _, err = child.finish()
    took = time.monotonic() - t0
    line = _assert_one_line(code, err, child)
    assert took < EXIT_LATENCY, (took, child.describe())
    saved = tmp_path / "run.interrupted"
    assert str(saved) in line
    run = results.load(saved)
    assert run.summary["interrupted"] is True
    assert run.summary["info"]["interrupted"] is True
    # the data reaches (to within one sample, 0.05 s) the time the bar showed, not the end
    assert shown - 0.06 <= run["t"][-1] < 1000.0
    assert np.isfinite(run["q"]).all()
    assert _files(out) == before


def test_sigint_mid_run_into_an_empty_folder(tmp_path, spawn):
    """Ctrl-C during a run whose --out does not exist yet: the partial run is that folder."""
    sc, out = _long_run(tmp_path)
    child = spawn([*CLI, "simulate", sc, "--out", out], cwd=tmp_path, env=ENV, tty_stderr=True)
    child.wait_for(PROGRESS)
    child.interrupt()
    code, _, err = child.finish()
    line = _assert_one_line(code, err, child)
    assert str(out) in line and not (tmp_path / "run.interrupted").exists()
    assert results.load(out).summary["interrupted"] is True


# ------------------------------------------------------------------------- limits and drift


def test_joint_limits_are_reported_and_warned(tmp_path):
    """A URDF velocity limit the arm passes: listed in summary.json with its worst value and
    first time, warned about, and an error under strict (the data saved first)."""
    from mobman_pin.exceptions import strict
    from mobman_pin.resources import urdf_dir

    text = (urdf_dir() / "paper_robot.urdf").read_text(encoding="utf-8")
    i = text.index('<joint name="arm_joint1"')
    j = text.index("</joint>", i)
    seg = text[i:j]
    import re

    seg2 = re.sub(r'velocity="[^"]*"', 'velocity="0.05"', seg)
    assert seg2 != seg
    (tmp_path / "tight.urdf").write_text(text[:i] + seg2 + text[j:], encoding="utf-8")
    sc = parse_scenario(_paper_text(**{'spec = "paper"': 'spec = "tight.urdf"',
                                       # the run must pass the limit: no check before it
                                       "duration = 20.0": 'duration = 1.0\nfeasibility = "off"'}),
                        path=tmp_path / "s.toml")
    with pytest.warns(MobmanWarning, match="arm_joint1.*velocity limit 0.05"):
        _, summary, _ = run_scenario(sc, tmp_path / "run", progress=False)
    lim = summary["joint_limits"]["velocity"]
    assert [e["joint"] for e in lim] == ["arm_joint1"]
    run = results.load(tmp_path / "run")
    k = run["t"] >= lim[0]["first_time_s"]
    jv = run["v"][:, list(run.summary["info"]["joint_names"]).index("arm_joint1")]
    assert np.abs(jv[k][0]) > 0.05 and np.all(np.abs(jv[run["t"] < lim[0]["first_time_s"]]) <= 0.05)
    assert lim[0]["worst"] == pytest.approx(np.abs(jv).max())
    with strict(), pytest.raises(MobmanWarning, match="velocity limit"):
        run_scenario(sc, tmp_path / "run2", progress=False)
    assert (tmp_path / "run2" / "summary.json").is_file()


def test_drift_warns_and_strict_exits_nonzero(tmp_path, spawn):
    """A run whose tracking error ends far above where it started (a weak controller against a
    large disturbance on arm_joint1): a warning, and exit 1 under --strict with the data saved."""
    text = _paper_text(**{
        "duration = 20.0": "duration = 2.0",
        '{ joint = "base_x", amplitude = 0.1, omega = 1.0, kind = "sin" },':
        '{ joint = "arm_joint1", amplitude = 300.0, omega = 0.0, phase = 1.5707963267948966, '
        'kind = "sin" },'})
    sc = tmp_path / "drift.toml"
    sc.write_text(text, encoding="utf-8")
    base = [sys.executable, "-m", "mobman_pin.cli", "simulate", str(sc), "--quiet", "--out"]
    p = spawn.run([*base, str(tmp_path / "a")])
    assert p.returncode == 0, p.stderr
    assert "warning: the tracking error ended at" in p.stderr
    p = spawn.run([*base, str(tmp_path / "b"), "--strict"])
    assert p.returncode == 1 and "error: the tracking error ended at" in p.stderr
    assert "Traceback" not in p.stderr
    s = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert s["drift"] and s["drift"][0].startswith("the tracking error ended at")


# ------------------------------------------------------------------------------------ robots

# the rover with its own wheels, the same text the URDF reference composes
_ROVER, _WHEEL = ROVER, WHEEL


def test_wheels_detected_without_wheel_names(tmp_path):
    """Drive wheels named left_drive / right_drive (continuous joints out of the root with
    cylinder links on one axle) are found: the robot is whole (not mounted on the shipped
    base), left is +y, and the radius and half-track come from the geometry."""
    from mobman_pin import load_robot

    wheels = "\n  ".join(_WHEEL.format(n=n, r=0.12, x=0.0, y=y)
                         for n, y in (("right_drive", -0.3), ("left_drive", 0.3)))
    p = tmp_path / "rover.urdf"
    p.write_text(_ROVER.format(wheels=wheels))
    robot = load_robot(p)
    assert robot.wheel_joints == ("left_drive", "right_drive")
    assert robot.wheel_radius == pytest.approx(0.12)
    assert robot.half_track == pytest.approx(0.3)
    assert set(robot.actuated_joints) == {"left_drive", "right_drive", "joint1"}


def test_wheels_off_axle_refused_with_how_to_name_them(tmp_path):
    """Two wheel-like joints that are not on one axle: refused, naming them and wheel_joints=."""
    from mobman_pin import load_robot
    from mobman_pin.exceptions import WheelConfigurationError

    wheels = "\n  ".join(_WHEEL.format(n=n, r=0.1, x=x, y=y)
                         for n, x, y in (("a", 0.0, -0.3), ("b", 0.2, 0.3)))
    p = tmp_path / "skew.urdf"
    p.write_text(_ROVER.format(wheels=wheels))
    with pytest.raises(WheelConfigurationError, match=r"wheel_joints=\(left, right\).*") as e:
        load_robot(p)
    assert "['a', 'b']" in str(e.value) and "not on one axle" in str(e.value)


def test_link_and_joint_of_one_name(tmp_path):
    """A link and a joint with the same name (Unitree Z1): the robot loads and the name as a
    frame is the link's body frame, not Pinocchio's 'several frames match' error."""
    import pinocchio as pin

    from mobman_pin import load_robot

    text = (Path(__file__).parent / "bad_inputs" / "urdf_mass_nan.urdf").read_text()
    text = text.replace('value="nan"', 'value="0.5"').replace('"upper"', '"shoulder"')
    p = tmp_path / "z1like.urdf"
    p.write_text(text)
    robot = load_robot(p)
    fid = robot.frame_id("shoulder")
    assert robot.model.frames[fid].type == pin.FrameType.BODY
    assert [f.name for f in robot.model.frames].count("shoulder") == 2


def test_robot_names_case_insensitive():
    """'Paper' and 'UR5' load the named robots; a near miss lists the near names."""
    from mobman_pin import load_robot
    from mobman_pin.exceptions import UnknownRobotError

    assert load_robot("Paper").name == "paper"
    assert load_robot("UR5").name == "ur5"
    with pytest.raises(UnknownRobotError, match="did you mean 'paper'"):
        load_robot("papr")


def test_inertia_warning_and_strict(tmp_path):
    """An inertia breaking the triangle inequality warns naming the link; strict=True makes it
    an error; the paper's massless wheels (marked in the URDF) do not warn."""
    import warnings

    from mobman_pin import load_robot

    text = (Path(__file__).parent / "bad_inputs" / "urdf_inertia_triangle_strict.urdf").read_text()
    p = tmp_path / "tri.urdf"
    p.write_text(text)
    with pytest.warns(MobmanWarning, match="link 'upper'.*triangle"):
        load_robot(p)
    with pytest.raises(MobmanWarning, match="triangle"):
        load_robot(p, strict=True)
    from mobman_pin.resources import urdf_dir

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_robot(urdf_dir() / "paper_robot.urdf", strict=True)


def test_mesh_paths_inside_the_folder_or_a_package_are_kept(tmp_path):
    """Meshes under the URDF's folder or a package folder load; one that climbs out with '..'
    or points into /etc is refused, naming the link."""
    import xml.etree.ElementTree as ET

    from mobman_pin.exceptions import URDFError
    from mobman_pin.robot.checks import check_mesh_paths

    (tmp_path / "pkg" / "robot" / "meshes").mkdir(parents=True)

    def tree(fn: str) -> ET.Element:
        return ET.fromstring(f'<robot name="r"><link name="l"><visual><geometry>'
                             f'<mesh filename="{fn}"/></geometry></visual></link></robot>')

    here = tmp_path / "urdf"
    here.mkdir()
    for ok in ("meshes/a.stl", "file://meshes/a.stl", "package://robot/meshes/a.stl",
               str(tmp_path / "urdf" / "b.dae")):
        check_mesh_paths(tree(ok), "r", here, [tmp_path / "pkg"])
    for bad in ("../secret.stl", "package://robot/../../../etc/passwd", "/etc/passwd",
                "file:///etc/shadow"):
        with pytest.raises(URDFError, match="link 'l': the mesh .* outside"):
            check_mesh_paths(tree(bad), "r", here, [tmp_path / "pkg"])
