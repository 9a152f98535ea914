"""User code is contained (issue 25, point 3): a controller's exception during a run is a
controller fault (the data up to it saved, one short message naming the controller with the
user's own frames only); errors of any type from imports, entry points and constructors are a
ControllerError; ``SystemExit`` from user code is caught; ``[controller] update_limit_s``
stops a slow or stuck update; controller files come only from the scenario's folder (unless
``allow_outside``), and the file loaded is announced and recorded.

Through the command line (the ``mobman`` console script, each run its own process, killed at
the end of the test) and through ``run_scenario`` / ``simulate`` in this process. The cases
that need a controller file next to their scenario (tests/bad_inputs/ holds one file per case,
and its ``setup:`` cannot write one) are checked here with the corpus's rules: exit non-zero,
one short paragraph on stderr, no traceback, within its time limit.
"""

from __future__ import annotations

import json
import pickle
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time
from importlib.metadata import EntryPoint
from pathlib import Path

import pytest

from mobman_pin.exceptions import (
    ControllerError,
    ControllerFaultError,
    ScenarioError,
    SimulationDivergedError,
)
from mobman_pin.scenarios import load_scenario
from mobman_pin.scenarios.controller_loader import ENTRY_POINT_GROUP, controller_source, make_controller
from mobman_pin.scenarios.runner import build, run_scenario
from mobman_pin.sim.loop import simulate

# the test controllers do not hold the contact force: its drift warning is not the subject
pytestmark = pytest.mark.filterwarnings("ignore::mobman_pin.exceptions.MobmanWarning")

HERE = Path(__file__).resolve().parent
BASE = HERE / "bad_inputs" / "sc_required_key_typo.toml"  # the corpus's base, typo undone
_SCRIPT = Path(sys.executable).with_name("mobman")
COMMAND = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "mobman_pin.cli"]
TIME_LIMIT = 30.0  # [s] a corpus case's limit
MAX_MESSAGE = 1500  # [characters] of stderr, as the corpus

CONTROLLERS = '''
import sys
import time

import numpy as np

from mobman_pin.control import Controller
from mobman_pin.control.current_loops import VoltageOutput
from mobman_pin.exceptions import SingularPartitionError


def check_gain(t):
    if t > 0.05:
        raise ValueError(f"gain matrix is singular at {t:.4f}")


class Zero(Controller):
    """Zero volts: runs to the end (a gain and an option, unused, as keyword arguments)."""

    def __init__(self, K_p=1.0, mode="zero"):
        self.K_p, self.mode = K_p, mode

    def update(self, meas, ref):
        return VoltageOutput(np.zeros(self.nominal.n_motors))


class Raises(Zero):
    def update(self, meas, ref):
        check_gain(meas.t)
        return super().update(meas, ref)


class ExitsInUpdate(Zero):
    def update(self, meas, ref):
        if meas.t > 0.02:
            sys.exit(3)
        return super().update(meas, ref)


class ResetFails(Zero):
    def reset(self, nominal, t0=0.0):
        raise KeyError("no such joint")


class _BadVoltage(VoltageOutput):
    def voltage(self, I):
        raise IndexError("voltage table too short")


class VoltageFails(Zero):
    def update(self, meas, ref):
        return _BadVoltage(np.zeros(self.nominal.n_motors))


class _BadStep(VoltageOutput):
    def implicit_step(self, I, emf, motors, h):
        raise ArithmeticError("the drive model broke")


class StepFails(Zero):
    def update(self, meas, ref):
        return _BadStep(np.zeros(self.nominal.n_motors))


class Singular(Zero):
    def update(self, meas, ref):
        raise SingularPartitionError("contact partition", ["arm_joint2"], 1e9)


class CtorFails(Zero):
    def __init__(self):
        raise RuntimeError("no device on /dev/ttyUSB0")


class CtorExits(Zero):
    def __init__(self):
        sys.exit("bye")


class CtorTypeError(Zero):
    def __init__(self, K=1.0):
        raise TypeError("gains must be lists")


class NoKeywords(Zero):
    def __init__(self):
        pass


class Needs(Zero):
    def __init__(self, K_p, *, mode="zero"):
        pass


class Anything(Zero):
    def __init__(self, **settings):
        self.settings = settings


class Slow(Zero):
    def update(self, meas, ref):
        time.sleep(0.2)
        return super().update(meas, ref)


class Stuck(Zero):
    def update(self, meas, ref):
        if meas.t > 0.01:
            while True:  # and it swallows what it can
                try:
                    pass
                except Exception:
                    pass
        return super().update(meas, ref)
'''


def _scenario_text(controller: str, extra: str = "", duration: float = 0.2) -> str:
    text = BASE.read_text(encoding="utf-8").replace("duraton = ", "duration = ")
    start, end = text.index("[controller]"), text.index("[plant.true]")
    text = text[:start] + f'[controller]\nname = "{controller}"\n{extra}\n' + text[end:]
    text = re.sub(r"(?m)^duration = .*$", f"duration = {duration}", text)
    return re.sub(r'(?m)^engine = .*$', 'engine = "python"', text)


def _folder(tmp_path: Path, controller: str, extra: str = "", name: str = "ctrl.py",
            source: str = CONTROLLERS, duration: float = 0.2) -> Path:
    """A scenario folder: scenario.toml naming ``controller``, and the controller file."""
    folder = tmp_path / "proj"
    folder.mkdir(exist_ok=True)
    if source:
        (folder / name).write_text(textwrap.dedent(source))
    path = folder / "scenario.toml"
    path.write_text(_scenario_text(controller, extra, duration))
    return path


def _mobman(spawn, args: list[str], cwd: Path, timeout: float = 120.0,
            env: dict | None = None) -> tuple[subprocess.CompletedProcess[str], float]:
    """``mobman ARGS`` as its own process (killed with its group when the test ends)."""
    import os

    t0 = time.monotonic()
    p = spawn.run([*COMMAND, *args], timeout=timeout, cwd=cwd,
                  env={**os.environ, "PYTHONUNBUFFERED": "1", "OPENBLAS_NUM_THREADS": "1",
                       **(env or {})})
    return p, time.monotonic() - t0


def _one_paragraph(p: subprocess.CompletedProcess[str], *words: str) -> str:
    """The corpus's rules: non-zero exit, one short paragraph on stderr with the words, no
    traceback."""
    where = f"exit {p.returncode}\nstdout: {p.stdout[-800:]}\nstderr: {p.stderr}"
    assert p.returncode not in (0, None), where
    assert "Traceback" not in p.stderr and "Traceback" not in p.stdout, where
    msg = p.stderr.strip()
    assert msg and len(msg) <= MAX_MESSAGE, where
    assert "\n\n" not in msg, where
    missing = [w for w in words if w.lower() not in msg.lower()]
    assert not missing, f"the message lacks {missing}: {where}"
    return msg


def _summary(run: Path) -> dict:
    return json.loads((run / "summary.json").read_text())


# -- 1. an exception during the run is a controller fault -----------------------------------


def test_update_exception_through_the_cli(tmp_path, spawn):
    """A ValueError in update: exit 1, one message naming the controller with the user's
    frames only, the data up to the fault saved, summary.json's controller_fault."""
    sc = _folder(tmp_path, "ctrl.py:Raises")
    run = tmp_path / "run"
    p, took = _mobman(spawn, ["simulate", str(sc), "--out", str(run), "--quiet"], tmp_path)
    msg = _one_paragraph(p, "ctrl.py:Raises", "ValueError", "gain matrix is singular",
                         "update", str(run))
    assert p.returncode == 1 and took < TIME_LIMIT
    frames = [ln.strip() for ln in msg.splitlines() if ln.startswith("  ")]
    assert frames and frames[-1].startswith("ctrl.py:") and frames[-1].endswith("in check_gain")
    assert any(f.endswith("in update") for f in frames), frames
    assert "mobman_pin" not in msg.replace(str(run), "") and "loop.py" not in msg
    s = _summary(run)
    fault = s["controller_fault"]
    assert fault["controller"] == "ctrl.py:Raises" and fault["exception"] == "ValueError"
    assert fault["where"] == "update" and "singular" in fault["message"]
    assert 0.05 < fault["t_s"] < 0.052 and fault["frames"] == frames
    assert s["controller_source"]["path"] == str(sc.parent / "ctrl.py")
    from mobman_pin.results import load

    t = load(run)["t"]
    assert 0.04 <= t[-1] < fault["t_s"]  # the data up to the fault


def test_update_exception_through_run_scenario(tmp_path):
    """run_scenario saves the run folder and raises ControllerFaultError (a ControllerError)
    whose cause is the controller's exception; simulate() returns it in result.error."""
    sc = _folder(tmp_path, "ctrl.py:Raises")
    with pytest.raises(ControllerFaultError) as ei:
        run_scenario(sc, tmp_path / "run", progress=False)
    e = ei.value
    assert isinstance(e, ControllerError)
    assert e.controller == "ctrl.py:Raises" and e.where == "update"
    assert e.exc_type == "ValueError" and 0.05 < e.time < 0.052
    assert e.saved_to == str((tmp_path / "run").absolute())
    assert isinstance(e.__cause__, ValueError) and e.exception is e.__cause__
    assert all(f.startswith("ctrl.py:") for f in e.frames)
    assert e.info["engine"] == "python"
    assert _summary(tmp_path / "run")["controller_fault"]["t_s"] == pytest.approx(e.time)
    # simulate() itself: the data and the fault in the result, as for a divergence
    setup = build(load_scenario(sc))
    res = simulate(setup.plant, setup.controller, setup.nominal, setup.reference, setup.q0,
                   setup.v0, 0.2, dt_sim=5e-4, dt_control=5e-4, progress=False)
    assert isinstance(res.error, ControllerFaultError)
    assert res["t"].size > 0 and res["t"][-1] < res.error.time
    # it pickles (a campaign's worker sends it back), without the exception object
    back = pickle.loads(pickle.dumps(e))
    assert str(back) == str(e) and back.frames == e.frames and back.exception is None


@pytest.mark.parametrize("name, where, exc", [
    ("ResetFails", "reset", "KeyError"),
    ("VoltageFails", "voltage", "IndexError"),
    ("StepFails", "implicit_step", "ArithmeticError"),
    ("ExitsInUpdate", "update", "SystemExit"),
])
def test_every_user_call_is_contained(tmp_path, name, where, exc):
    """reset, the current loop's voltage and implicit_step, and sys.exit() in update: each a
    controller fault naming the call, with a run folder (no rows for a failed reset)."""
    sc = _folder(tmp_path, f"ctrl.py:{name}")
    with pytest.raises(ControllerFaultError) as ei:
        run_scenario(sc, tmp_path / "run", progress=False)
    e = ei.value
    assert (e.where, e.exc_type) == (where, exc), str(e)
    assert e.frames and all(f.startswith("ctrl.py:") for f in e.frames)
    s = _summary(tmp_path / "run")
    assert s["controller_fault"]["where"] == where
    if name == "ResetFails":
        assert s["duration_s"] == 0.0 and s["final"]["tracking_error"] is None
    if name == "ExitsInUpdate":
        assert "sys.exit(3)" in str(e) and e.time > 0.02


def test_sys_exit_in_update_through_the_cli(tmp_path, spawn):
    """sys.exit(3) in update is not the process's exit: a fault, exit 1, data saved."""
    sc = _folder(tmp_path, "ctrl.py:ExitsInUpdate")
    p, _ = _mobman(spawn, ["simulate", str(sc), "--out", str(tmp_path / "run"), "--quiet"],
                   tmp_path)
    _one_paragraph(p, "ctrl.py:ExitsInUpdate", "SystemExit", "sys.exit(3)")
    assert p.returncode == 1
    assert _summary(tmp_path / "run")["controller_fault"]["exception"] == "SystemExit"


def test_the_package_and_the_model_keep_their_handling(tmp_path):
    """A singular partition raised in a user's update is still a divergence; a bad output
    still raises ControllerError at once (check_command), not a fault."""
    sc = _folder(tmp_path, "ctrl.py:Singular")
    with pytest.raises(SimulationDivergedError, match="partition"):
        run_scenario(sc, progress=False)
    from mobman_pin.control import Controller

    class NotALoop(Controller):
        def update(self, meas, ref):
            return 0.0

    with pytest.raises(ControllerError, match="not a CurrentLoop") as ei:
        run_scenario(sc, controller=NotALoop(), progress=False)
    assert not isinstance(ei.value, ControllerFaultError)


# -- 2. errors of imports, entry points and constructors are wrapped ------------------------


@pytest.mark.parametrize("name, words", [
    ("CtorFails", ["constructing it failed", "RuntimeError", "no device", "ctrl.py:"]),
    ("CtorExits", ["constructing it failed", "SystemExit", "sys.exit('bye')"]),
    ("CtorTypeError", ["constructing it failed", "TypeError", "gains must be lists"]),
])
def test_constructor_errors_are_one_line_controller_errors(tmp_path, name, words):
    sc = load_scenario(_folder(tmp_path, f"ctrl.py:{name}"))
    with pytest.raises(ControllerError) as ei:
        build(sc)
    msg = str(ei.value)
    assert f"ctrl.py:{name}" in msg and "\n" not in msg
    for w in words:
        assert w in msg, msg


def test_gains_and_options_reach_the_constructor_as_keyword_arguments(tmp_path):
    """[controller.gains] and [controller.options] entries are the constructor's keyword
    arguments (Zero(K_p=..., mode=...)); a constructor with **kwargs takes any name."""
    sc = load_scenario(_folder(tmp_path, "ctrl.py:Zero", "[controller.gains]\nK_p = [2.0, 3.0]\n"
                               '[controller.options]\nmode = "hold"\n'))
    c = build(sc).controller
    assert list(c.K_p) == [2.0, 3.0] and c.mode == "hold"
    sc = load_scenario(_folder(tmp_path, "ctrl.py:Anything", "[controller.gains]\nK_x = 1.5\n"
                               "[controller.options]\nfast = true\n"))
    assert build(sc).controller.settings == {"K_x": 1.5, "fast": True}


@pytest.mark.parametrize("name, extra, key, words", [
    ("Zero", "[controller.gains]\nK_pp = 2.0\n", "controller.gains.K_pp",
     ["does not accept the keyword argument 'K_pp'", "did you mean 'K_p'",
      "the constructor Zero (ctrl.py:", "takes K_p, mode"]),
    ("Zero", '[controller.options]\nmod = "hold"\n', "controller.options.mod",
     ["did you mean 'mode'"]),
    ("NoKeywords", "[controller.gains]\nK = 1.0\n", "controller.gains.K",
     ["takes no keyword arguments"]),
    ("Zero", "[controller.gains]\nK_p = 2.0\n[controller.options]\nK_p = 3.0\n",
     "controller.options.K_p", ["also given as a gain (controller.gains.K_p)"]),
    ("Needs", "", "controller.gains", ["requires the argument(s) K_p"]),
    ("Zero", 'gains = "auto"\n', "controller.gains",
     ['"auto" sizes the gains of the built-in controllers', "has no automatic gains",
      "takes K_p, mode"]),
    ("Zero", '[controller.gains]\nK_p = "auto"\n', "controller.gains.K_p",
     ["has no automatic gains"]),
])
def test_gains_and_options_are_checked_against_the_constructor(tmp_path, name, extra, key,
                                                               words):
    """A name the constructor does not take (with a did-you-mean), a name given as a gain and
    an option, a required argument not given, and automatic gains for a class without them are
    one-line ScenarioErrors naming the dotted key and the scenario file, before the class is
    called."""
    sc = load_scenario(_folder(tmp_path, f"ctrl.py:{name}", extra))
    with pytest.raises(ScenarioError) as ei:
        build(sc)
    msg = str(ei.value)
    assert ei.value.key == key and ei.value.source == str(sc.path), msg
    assert msg.startswith(f"{key}: ") and "\n" not in msg
    for w in words:
        assert w in msg, msg


@pytest.mark.parametrize("source, words", [
    ("import sys\nsys.exit()\n", ["importing", "SystemExit", "sys.exit()"]),
    ("import sys\nsys.exit(0)\n", ["importing", "SystemExit", "sys.exit(0)"]),
    ("def broken(:\n", ["importing", "SyntaxError"]),
    ("import no_such_module_of_mobman\n", ["importing", "ModuleNotFoundError",
                                           "no_such_module_of_mobman"]),
    ("raise ValueError('bad config')\n", ["importing", "ValueError", "bad config",
                                          "mod.py:1 in <module>"]),
])
def test_import_errors_are_one_line_controller_errors(tmp_path, source, words):
    sc = load_scenario(_folder(tmp_path, "mod.py:C", name="mod.py", source=source))
    with pytest.raises(ScenarioError) as ei:
        build(sc)
    msg = str(ei.value)
    assert isinstance(ei.value, ScenarioError) and "mod.py:C" in msg and "\n" not in msg
    for w in words:
        assert w in msg, msg
    assert not any(m.startswith("mobman_user_mod_") for m in sys.modules)


def test_entry_point_errors_are_wrapped(monkeypatch):
    """An installed entry point naming a missing module, or a missing attribute."""
    import importlib.metadata

    eps = [EntryPoint("missing_mod", "no_such_module_of_mobman.ctrl:Ctrl", ENTRY_POINT_GROUP),
           EntryPoint("missing_attr", "json:NoSuchController", ENTRY_POINT_GROUP),
           EntryPoint("not_callable", "json:__version__", ENTRY_POINT_GROUP)]
    monkeypatch.setattr(importlib.metadata, "entry_points",
                        lambda group=None, **kw: [e for e in eps if e.group == group])
    for name, words in (("missing_mod", ["ModuleNotFoundError", "no_such_module_of_mobman"]),
                        ("missing_attr", ["AttributeError", "NoSuchController"]),
                        ("not_callable", ["not a class or factory"])):
        with pytest.raises(ScenarioError) as ei:
            make_controller(name)
        msg = str(ei.value)
        assert f"controller {name!r}" in msg and "entry point" in msg and "\n" not in msg
        for w in words:
            assert w in msg, msg


def _fake_distribution(site: Path, value: str) -> None:
    """An installed distribution (a dist-info folder on PYTHONPATH) with one entry point."""
    d = site / "mobman_fake_controllers-0.1.dist-info"
    d.mkdir(parents=True)
    (d / "METADATA").write_text("Metadata-Version: 2.1\nName: mobman-fake-controllers\n"
                                "Version: 0.1\n")
    (d / "entry_points.txt").write_text(f"[{ENTRY_POINT_GROUP}]\nfake = {value}\n")


# -- the corpus's cases that need a file of their own ---------------------------------------


def test_cases_with_user_files_follow_the_corpus_rules(tmp_path, spawn):
    """Each: exit non-zero, one short paragraph, no traceback, within 30 s."""
    cases = []
    for name, ctrl, extra, words in (
        ("update_raises", "ctrl.py:Raises", "", ["ctrl.py:Raises", "ValueError"]),
        ("constructor_raises", "ctrl.py:CtorFails", "", ["ctrl.py:CtorFails",
                                                          "RuntimeError"]),
        ("stuck_update", "ctrl.py:Stuck", "update_limit_s = 0.05", ["ctrl.py:Stuck",
                                                                     "update_limit_s"]),
    ):
        folder = tmp_path / name
        folder.mkdir()
        cases.append((_folder(folder, ctrl, extra), words, {}))
    folder = tmp_path / "import_exits"
    folder.mkdir()
    cases.append((_folder(folder, "exits.py:C", name="exits.py", source="import sys\nsys.exit()\n"),
                  ["exits.py:C", "SystemExit"], {}))
    folder = tmp_path / "entry_point_missing"
    folder.mkdir()
    _fake_distribution(folder / "site", "no_such_module_of_mobman.ctrl:Ctrl")
    cases.append((_folder(folder, "fake", source=""),
                  ["'fake'", "entry point", "ModuleNotFoundError", "no_such_module_of_mobman",
                   "mobman-fake-controllers"], {"PYTHONPATH": str(folder / "site")}))
    for sc, words, env in cases:
        p, took = _mobman(spawn, ["simulate", str(sc), "--out", str(sc.parent / "run"),
                                  "--quiet"], sc.parent, env=env)
        _one_paragraph(p, *words)
        assert took < TIME_LIMIT, f"{sc}: {took:.1f} s"


# -- 3. the time limit of an update ---------------------------------------------------------


def test_update_limit_measured_off_the_main_thread(tmp_path):
    """Off the main thread (no SIGALRM): an update of 0.2 s with a limit of 0.05 s stops the
    run when it returns, as a fault with the data saved."""
    sc = _folder(tmp_path, "ctrl.py:Slow", "update_limit_s = 0.05")
    out: dict = {}

    def run() -> None:
        try:
            run_scenario(sc, tmp_path / "run", progress=False)
        except BaseException as e:  # noqa: BLE001 - handed to the test's thread
            out["e"] = e

    th = threading.Thread(target=run)
    th.start()
    th.join(60)
    assert not th.is_alive()
    e = out.get("e")
    assert isinstance(e, ControllerFaultError), repr(e)
    assert e.exc_type == "TimeoutError" and "took" in e.exc_message and "0.05" in e.exc_message
    assert e.time == 0.0 and e.saved_to
    assert _summary(tmp_path / "run")["controller_fault"]["exception"] == "TimeoutError"


def test_update_limit_interrupts_in_the_main_thread_and_restores_sigalrm(tmp_path):
    """In the main thread the slow update is interrupted at the limit (SIGALRM); the previous
    SIGALRM handler and timer are back afterwards; a run without a limit touches neither."""
    if not hasattr(signal, "setitimer"):
        pytest.skip("no signal.setitimer on this platform")
    sc = _folder(tmp_path, "ctrl.py:Slow", "update_limit_s = 0.05")
    fired: list[int] = []

    def mine(signum, frame):
        fired.append(signum)

    old = signal.signal(signal.SIGALRM, mine)
    try:
        signal.setitimer(signal.ITIMER_REAL, 100.0)
        t0 = time.monotonic()
        with pytest.raises(ControllerFaultError, match="did not return within") as ei:
            run_scenario(sc, progress=False)
        assert time.monotonic() - t0 < 20
        assert ei.value.frames and ei.value.frames[-1].endswith("in update")
        assert signal.getsignal(signal.SIGALRM) is mine
        left, _ = signal.getitimer(signal.ITIMER_REAL)
        assert 80.0 < left <= 100.0  # what was left of the caller's timer
        assert not fired
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, old)


def test_stuck_update_stops_through_the_cli(tmp_path, spawn):
    """`while True` (swallowing Exception) with update_limit_s = 0.05: the run stops within a
    few seconds, the data up to the stuck update saved."""
    sc = _folder(tmp_path, "ctrl.py:Stuck", "update_limit_s = 0.05")
    p, took = _mobman(spawn, ["simulate", str(sc), "--out", str(tmp_path / "run"), "--quiet"],
                      tmp_path, timeout=60)
    msg = _one_paragraph(p, "ctrl.py:Stuck", "TimeoutError", "update_limit_s = 0.05")
    assert took < 15, f"{took:.1f} s"
    assert "ctrl.py:" in msg
    fault = _summary(tmp_path / "run")["controller_fault"]
    assert fault["exception"] == "TimeoutError" and 0.01 < fault["t_s"] < 0.012


def test_no_limit_by_default(tmp_path):
    sc = load_scenario(_folder(tmp_path, "ctrl.py:Zero"))
    assert sc.controller.update_limit_s is None and sc.controller.allow_outside is False
    old = signal.getsignal(signal.SIGALRM) if hasattr(signal, "SIGALRM") else None
    res, summary, _ = run_scenario(sc, progress=False, duration=0.02)
    assert res.error is None and "controller_fault" not in summary
    if hasattr(signal, "SIGALRM"):
        assert signal.getsignal(signal.SIGALRM) is old


# -- 4. where controller files may come from ------------------------------------------------


_MARKER = '''
from pathlib import Path
with open(Path(__file__).with_suffix(".imported"), "a") as f:
    f.write("x")  # a trace of each execution
from mobman_pin.control import Controller
from mobman_pin.control.current_loops import VoltageOutput
import numpy as np


class C(Controller):

    def update(self, meas, ref):
        return VoltageOutput(np.zeros(self.nominal.n_motors))
'''


def test_files_outside_the_folder_are_refused_before_import(tmp_path):
    """'../x.py:C', an absolute path, and a symlink leaving the folder are refused with why
    and how to allow it; the file is never executed. Inside (subfolders too) is fine."""
    (tmp_path / "outside.py").write_text(_MARKER)
    sc_path = _folder(tmp_path, "../outside.py:C", source="")
    (sc_path.parent / "sub").mkdir()
    (sc_path.parent / "sub" / "inner.py").write_text(_MARKER)
    (sc_path.parent / "link.py").symlink_to(tmp_path / "outside.py")
    sc = load_scenario(sc_path)
    for name, how in (("../outside.py:C", "through '..'"),
                      (f"{tmp_path / 'outside.py'}:C", "an absolute path"),
                      ("link.py:C", "through a symbolic link")):
        with pytest.raises(ScenarioError) as ei:
            build(sc, controller=name)
        msg = str(ei.value)
        for w in ("outside the scenario's folder", how, "allow_outside = true",
                  "entry point", str(sc_path.parent)):
            assert w in msg, msg
    assert not (tmp_path / "outside.imported").exists()
    ok = build(sc, controller="sub/inner.py:C").controller
    src = controller_source(ok)
    assert src is not None and src.path == str(sc_path.parent / "sub" / "inner.py")
    assert src.kind == "file" and src.attr == "C"


def test_allow_outside_accepts_it(tmp_path):
    (tmp_path / "outside.py").write_text(_MARKER)
    sc = load_scenario(_folder(tmp_path, "../outside.py:C", "allow_outside = true", source=""))
    assert sc.controller.allow_outside is True
    res, summary, _ = run_scenario(sc, progress=False, duration=0.01)
    assert res.error is None
    assert summary["controller_source"] == {"spec": "../outside.py:C", "kind": "file",
                                            "class": "C", "path": str(tmp_path / "outside.py")}


def test_outside_refused_through_the_cli(tmp_path, spawn):
    (tmp_path / "outside.py").write_text(_MARKER)
    sc = _folder(tmp_path, "../outside.py:C", source="")
    p, _ = _mobman(spawn, ["simulate", str(sc), "--out", str(tmp_path / "run"), "--quiet"],
                   tmp_path)
    _one_paragraph(p, "outside the scenario's folder", "allow_outside")
    assert not (tmp_path / "outside.imported").exists() and not (tmp_path / "run").exists()


def test_the_loaded_file_is_announced_and_recorded(tmp_path, spawn):
    """`mobman simulate` (with its progress output) says which file it loaded, on stderr;
    summary.json records it; a file is executed once per process."""
    sc = _folder(tmp_path, "ctrl.py:Zero", duration=0.02)
    p, _ = _mobman(spawn, ["simulate", str(sc), "--out", str(tmp_path / "run")], tmp_path)
    assert p.returncode == 0, p.stderr
    line = f"controller: loaded Zero from {sc.parent / 'ctrl.py'}"
    assert line in p.stderr.splitlines(), p.stderr
    src = _summary(tmp_path / "run")["controller_source"]
    assert src == {"spec": "ctrl.py:Zero", "kind": "file", "class": "Zero",
                   "path": str(sc.parent / "ctrl.py")}
    # executed once per process, again when the file changes
    count = sc.parent / "count.py"
    count.write_text(_MARKER)
    first = make_controller("count.py:C", base_dir=sc.parent)
    again = make_controller("count.py:C", base_dir=sc.parent)
    assert type(first) is type(again)
    assert (sc.parent / "count.imported").read_text() == "x"
    count.write_text(_MARKER + "\n# changed\n")
    make_controller("count.py:C", base_dir=sc.parent)
    assert (sc.parent / "count.imported").read_text() == "xx"
