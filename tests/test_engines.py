"""The compiled engine (mobman_pin.sim.compiled, C++) against the python engine (simulate).

Both engines run the same closed loop from the same set-up; every logged signal (q, v, I,
voltage, I_ref, tau, lambda_h, zeta, h, A v, J v, contact point, the controller's diagnostics)
must agree to 1e-9 of the signal's scale (its largest magnitude over the run; for the constraint
residuals h, A v, J v, which sit at round-off, the scale is the residual bound), at every step
(log_every = 1), with the same saturation flags, step count and current loop.

Runs (chosen for a ~2-3 minute file; the python engine takes ~1.5 ms a step here):
* the paper scenario, 2 s, each of the six built-in controllers;
* the paper scenario, 0.5 s: the force-law and current-loop variants (force_law boundary_layer/printed
  with other motion laws, current_loop pi/voltage, robust_motion off), the euler and ab2
  integrators, a plant whose inertias differ from the nominal model (the controller's own
  Pinocchio calls), a reference and a disturbance given as plain callables;
* ur5, panda, tiago, 2 s each, with their scenario's controller;
* a divergence (K_p = 2e4: the state blows up within 20 ms): the same time, signal and bound;
* a saturation case (v_max = 30 V against ~150 V peaks).
Plus: the compiled step makes no heap allocation (malloc counted), and the engine selection
("auto" / "compiled" / "python", run_scenario and mobman simulate).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import _malloc_counter  # tests/ is on sys.path (pytest's rootdir-less import)
import numpy as np
import pytest

from mobman_pin.scenarios import load_scenario
from mobman_pin.scenarios.controller_loader import controller_for_scenario, make_controller
from mobman_pin.scenarios.runner import build, run_scenario
from mobman_pin.sim import _engine
from mobman_pin.sim.loop import simulate

ROOT = Path(__file__).resolve().parents[1]
RTOL = 1e-9
RESIDUALS = ("h", "Av", "Jv")

if _engine.load_core() is None:
    if os.environ.get("CI"):
        raise RuntimeError(f"CI must build the compiled engine: {_engine.unavailable_reason()}")
    pytest.skip(f"compiled engine unavailable: {_engine.unavailable_reason()}",
                allow_module_level=True)

from mobman_pin.sim.compiled import simulate_compiled  # noqa: E402


def scenario(name: str = "paper", gains: dict | None = None, v_max: float | None = None,
             mass_scale: float | None = None):
    """A shipped scenario with optional gain overrides, a supply limit, a plant mass scale."""
    sc = load_scenario(ROOT / "scenarios" / f"{name}.toml")
    if gains:
        g = dict(sc.controller.gains)
        g.update(gains)
        sc = sc.replace(controller=sc.controller.replace(gains=g))
    if v_max is not None:
        pt = sc.plant_true
        sc = sc.replace(plant_true=pt.replace(motors=pt.motors.replace(v_max=v_max)))
        # these runs are short: the feasibility check of the whole 20 s task is not theirs
        sc = sc.replace(simulation=sc.simulation.replace(feasibility="off"))
    if mass_scale is not None:
        sc = sc.replace(plant_true=sc.plant_true.replace(mass_scale=mass_scale, inertia_scale=mass_scale))
    return sc


def run_both(sc, duration: float, controller: str | None = None, options: dict | None = None,
             integrator: str = "heun", wrap=None):
    """{engine: SimulationResult} of one closed loop on both engines (fresh set-ups)."""
    s = sc.simulation
    out = {}
    for engine, fn in (("python", simulate), ("compiled", simulate_compiled)):
        if options is not None:
            ctrl = make_controller(controller or sc.controller.name, sc.controller.gains, options)
        else:
            ctrl = controller_for_scenario(controller, sc)
        st = build(sc, ctrl)
        st.reference.tabulate(s.dt_control, int(math.ceil(duration / s.dt_control)) + 1)
        plant, reference = st.plant, st.reference
        if wrap is not None:
            plant, reference = wrap(plant, reference)
        out[engine] = fn(plant, st.controller, st.nominal, reference, st.q0, st.v0, duration,
                         dt_sim=s.dt_sim, dt_control=s.dt_control, log_every=1,
                         residual_bound=s.residual_bound, progress=False, integrator=integrator)
    return out


def compare(res: dict, rows=slice(None), bound: float = 1e-3, skip=()) -> dict[str, float]:
    """Assert the two results agree (on the logged rows ``rows``, every signal but ``skip``);
    returns each signal's error relative to its scale."""
    a, b = res["python"], res["compiled"]
    assert a.signals.keys() == b.signals.keys()
    for key in ("steps", "saturated_steps", "current_loop", "integrator"):
        assert a.info[key] == b.info[key], key
    assert a.info["engine"] == "python" and b.info["engine"] == "compiled"
    errs = {}
    for name in a.signals:
        if name in skip:
            continue
        (x, ux), (y, uy) = a.signals[name], b.signals[name]
        assert ux == uy and x.shape == y.shape, name
        x, y = x[rows], y[rows]
        if x.dtype == bool:
            assert np.array_equal(x, y), name
            continue
        fin = np.isfinite(x)
        assert np.array_equal(fin, np.isfinite(y)), f"{name}: the NaN entries differ"
        if not fin.any():
            continue
        scale = float(np.abs(x[fin]).max())
        if name in RESIDUALS:
            scale = max(scale, bound)
        err = float(np.abs(x[fin] - y[fin]).max())
        errs[name] = err / scale if scale > 0 else err
        assert err <= RTOL * scale, f"{name}: max difference {err:.3g} vs scale {scale:.3g}"
    print({k: f"{v:.1e}" for k, v in errs.items()})
    return errs


@pytest.mark.parametrize("controller", ["robust", "nonrobust", "computed_torque",
                                        "robust_printed", "boundary_layer", "pd"])
def test_paper_controllers_agree(controller):
    """Each built-in controller, 2 s of the paper scenario: every signal to 1e-9."""
    res = run_both(scenario(), 2.0, controller)
    assert res["compiled"].info["shared_model"]
    assert res["compiled"].error is None and res["python"].error is None
    compare(res)


@pytest.mark.parametrize("controller, options, gains", [
    ("nonrobust", {"force_law": "boundary_layer"}, None),
    ("computed_torque", {"force_law": "printed"}, None),
    ("robust", {"force_law": "nominal", "current_loop": "pi"}, {"K_iI": 200.0}),
    ("robust", {"force_law": "nominal", "current_loop": "voltage"}, None),
    ("robust", {"force_law": "boundary_layer", "robust_motion": False}, None),
])
def test_paper_variants_agree(controller, options, gains):
    """Force laws on other motion laws, the pi and voltage current loops, 0.5 s."""
    res = run_both(scenario(gains=gains), 0.5, controller, options)
    compare(res)
    if options.get("current_loop") == "voltage":
        assert res["compiled"].info["current_loop"] == "VoltageOutput"
        assert np.isnan(res["compiled"]["I_ref"]).all()


@pytest.mark.parametrize("integrator", ["euler", "ab2"])
def test_integrators_agree(integrator):
    """The semi-implicit Euler and AB2 steps of both engines, 0.5 s."""
    compare(run_both(scenario(), 0.5, integrator=integrator))


def test_mismatched_nominal_model_agrees():
    """Plant inertias x1.3, nominal model unchanged: the controller makes its own Pinocchio
    calls on the nominal model (no sharing), 0.5 s."""
    res = run_both(scenario(mass_scale=1.3), 0.5)
    assert not res["compiled"].info["shared_model"]
    compare(res)


def test_plain_callable_reference_and_disturbance_agree():
    """A reference and a disturbance given as plain functions (tabulated by calling them)."""
    from mobman_pin.plant.plant import Plant

    def wrap(plant, reference):
        d = plant.disturbance
        p = Plant(plant.model, plant.motors, lambda t: 2.0 * d(t), plant.baumgarte,
                  plant.electrical_substeps)
        return p, lambda t: reference(t)

    compare(run_both(scenario(), 0.3, wrap=wrap))


@pytest.mark.parametrize("name", ["ur5", "panda", "tiago"])
def test_robots_agree(name):
    """The URDF robots with their scenario's controller, 2 s."""
    res = run_both(scenario(name), 2.0)
    compare(res)


def test_divergence_agrees():
    """K_p = 2e4 makes the loop unstable: both engines stop at the same step with the same
    signal and bound (its value differs: the state is ~1e17 there), and agree to 1e-9 until the
    last two samples, where the magnitudes reach 1e16-1e33; the velocity residuals A v, J v
    (round-off times |v|) are compared while |v| < 10."""
    res = run_both(scenario(gains={"K_p": 2e4}), 0.1)
    a, b = res["python"].error, res["compiled"].error
    assert a is not None and b is not None
    assert (a.time, a.signal, a.bound) == (b.time, b.signal, b.bound)
    assert a.time < 0.05
    assert res["python"]["t"].size == res["compiled"]["t"].size
    compare(res, rows=slice(0, -2), skip=("Av", "Jv"))
    calm = np.abs(res["python"]["v"]).max(axis=1) < 10.0
    assert calm.sum() >= 8
    compare(res, rows=calm)


def test_saturation_agrees():
    """v_max = 30 V (the robust law asks ~150 V early): the same saturated steps and signals."""
    res = run_both(scenario(v_max=30.0), 0.5)
    assert res["compiled"].info["saturated_steps"] > 0
    assert np.nanmax(np.abs(res["compiled"]["voltage"])) <= 30.0 + 1e-12
    compare(res)


def _compiled_paper(duration: float, gains: dict | None = None, **kw):
    """simulate_compiled on a fresh paper set-up (log_every = 1)."""
    sc = scenario(gains=gains)
    s = sc.simulation
    st = build(sc)
    st.reference.tabulate(s.dt_control, int(math.ceil(duration / s.dt_control)) + 1)
    return simulate_compiled(st.plant, st.controller, st.nominal, st.reference, st.q0, st.v0,
                             duration, dt_sim=s.dt_sim, dt_control=s.dt_control, log_every=1,
                             residual_bound=s.residual_bound, progress=False,
                             integrator="ab2", **kw)


_PROBE = r"""
import ctypes, dataclasses, math, sys
sys.path.insert(0, {tests!r})
import test_engines as t
from mobman_pin.scenarios.controller_loader import controller_for_scenario
from mobman_pin.sim.compiled import prepare
from mobman_pin.scenarios.runner import build
count = ctypes.CDLL(None).mobman_malloc_count
count.restype = ctypes.c_long
cases = [("paper", None, "heun", None), ("paper", "computed_torque", "ab2", None),
         ("paper", "pd", "euler", 1.3), ("paper", "boundary_layer", "heun", None),
         ("ur5", None, "heun", None), ("tiago", None, "ab2", 0.9)]
for name, ctrl, integ, mass in cases:
    sc = t.scenario(name, mass_scale=mass, v_max=40.0 if name == "paper" else None)
    s = sc.simulation
    st = build(sc, controller_for_scenario(ctrl, sc))
    st.reference.tabulate(s.dt_control, 6000)
    run = prepare(st.plant, st.controller, st.nominal, st.reference, st.q0, st.v0, 2.0,
                  dt_sim=s.dt_sim, dt_control=s.dt_control, log_every=1, integrator=integ)
    per = []
    for n in (10, 1010, 10, 1010):
        c0 = count(); run.advance(n); per.append(count() - c0)
    assert not run.done and run.sim.fault is None
    print(name, ctrl, integ, min(per[1], per[3]) - max(per[0], per[2]), per)
"""


@pytest.mark.skipif(_malloc_counter.CC is None,
                    reason="needs a C compiler for the malloc counter")
def test_closed_loop_does_not_allocate(tmp_path):
    """1000 more closed-loop steps (plant, controller, electrics, logging; heun/euler/ab2; with
    and without the shared model; with saturation) make no more malloc calls (counted by an
    LD_PRELOAD shim, so Pinocchio's calls are counted too)."""
    lib = _malloc_counter.build(tmp_path)
    env = dict(os.environ, LD_PRELOAD=str(lib), OPENBLAS_NUM_THREADS="1")
    p = subprocess.run([sys.executable, "-c", textwrap.dedent(_PROBE.format(tests=str(ROOT / "tests")))],
                       env=env, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    lines = [ln.split() for ln in p.stdout.splitlines() if ln.strip()]
    assert len(lines) == 6, p.stdout
    for name, ctrl, integ, extra, *_ in lines:
        assert int(extra) <= 0, f"{name} {ctrl} {integ}: {extra} more allocations in 1000 steps"


# -- engine selection ---------------------------------------------------------------------------


class _MyRobust:
    """A user's controller: the robust law, subclassed (the compiled engine cannot know it)."""

    @staticmethod
    def make(sc):
        from mobman_pin.controllers import HybridController

        base = controller_for_scenario(None, sc)

        class Mine(HybridController):
            pass

        mine = Mine(base.motion, base.force, base.drive, base.schedule, name="mine")
        return mine


def test_auto_picks_compiled_and_says_why():
    sc = scenario()
    res, summary, _ = run_scenario(sc, progress=False, duration=0.05)
    assert summary["info"]["engine"] == "compiled"
    assert "every part has a compiled implementation" in summary["info"]["engine_reason"]


def test_auto_runs_a_user_controller_compiled():
    """A user's subclass of the shipped controller (it overrides nothing) runs compiled, in
    C++; the summary says so (no silent fallback)."""
    sc = scenario()
    res, summary, _ = run_scenario(sc, controller=_MyRobust.make(sc), progress=False,
                                   duration=0.05)
    assert summary["info"]["engine"] == "compiled"
    assert summary["info"]["controller_runs"] == "compiled"


def test_explicit_compiled_refuses_an_unsupported_part():
    """A plant subclass (the compiled loop has Plant's step only): engine 'compiled' is an
    error before the run that names it; 'auto' runs python and warns."""
    import warnings

    from mobman_pin.exceptions import EngineFallbackWarning
    from mobman_pin.plant.plant import Plant
    from mobman_pin.scenarios.runner import select_engine

    class MyPlant(Plant):
        pass

    st = build(scenario())
    st = dataclasses.replace(st, plant=MyPlant(**{f.name: getattr(st.plant, f.name)
                                                  for f in dataclasses.fields(Plant)}))
    with pytest.raises(_engine.CompiledEngineUnavailableError, match=r"plant MyPlant"):
        select_engine(st, "compiled")
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        which, why = select_engine(st, "auto")
    assert which == "python" and "plant MyPlant" in why
    assert any(issubclass(x.category, EngineFallbackWarning) and "slower" in str(x.message)
               for x in w)


def test_scenario_engine_key_and_cli_flag(tmp_path):
    """[simulation] engine = "python" runs the python engine; --engine compiled overrides it;
    summary.json records which ran."""
    from mobman_pin.cli.main import main

    text = (ROOT / "scenarios" / "paper.toml").read_text()
    text = text.replace("[simulation]\n", '[simulation]\nengine = "python"\n', 1)
    path = tmp_path / "paper_python.toml"
    path.write_text(text)
    assert main(["simulate", str(path), "--out", str(tmp_path / "a"), "--duration", "0.02",
                 "--quiet"]) == 0
    assert json.loads((tmp_path / "a" / "summary.json").read_text())["info"]["engine"] == "python"
    assert main(["simulate", str(path), "--out", str(tmp_path / "b"), "--duration", "0.02",
                 "--quiet", "--engine", "compiled", "--integrator", "euler"]) == 0
    info = json.loads((tmp_path / "b" / "summary.json").read_text())["info"]
    assert info["engine"] == "compiled" and info["integrator"] == "euler"


# -- start-up ---------------------------------------------------------------------------------


def test_compiled_run_imports_no_scipy():
    """A scenario run on the compiled engine never imports scipy (~0.2-0.6 s of start-up): the
    python engine's LAPACK wrappers load on first use (mobman_pin.model._lapack)."""
    code = textwrap.dedent("""
        import sys
        from mobman_pin.scenarios.runner import run_scenario
        res, summary, _ = run_scenario("scenarios/paper.toml", progress=False, duration=0.05)
        assert summary["info"]["engine"] == "compiled", summary["info"]
        bad = sorted(m for m in sys.modules if m == "scipy" or m.startswith("scipy."))
        assert not bad, bad[:5]
        print("ok")
        """)
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0 and p.stdout.strip() == "ok", p.stderr[-2000:]


@pytest.mark.parametrize("name", ["paper", "ur5", "panda", "tiago", "diff_base"])
def test_wheel_rows_are_lapacks(name):
    """WheelRolling's row choice (numpy, mobman_pin.model.constraints.wheels.pivoted_order) is the
    column order of scipy's pivoted QR (LAPACK dgeqp3), ties included, at random states."""
    import scipy.linalg

    from mobman_pin.model.constraints import WheelRolling
    from mobman_pin.model.constraints.wheels import pivoted_order
    from mobman_pin.model.state import KinematicState
    from mobman_pin.robot import load_robot

    robot = load_robot(name)
    wheels = WheelRolling(robot)
    for seed in (12345, 1, 2, 3, 4):
        q = np.random.default_rng(seed).uniform(-1.0, 1.0, robot.nq)
        st = KinematicState(robot.model, robot.model.createData(), q, np.zeros(robot.nv),
                            dynamics=False)
        raw = wheels._raw(st)
        _, _, piv = scipy.linalg.qr(raw.T, pivoting=True)
        assert list(pivoted_order(raw)) == list(piv), (name, seed)


def test_progress_bar_moves_on_a_long_compiled_run(monkeypatch):
    """The bar of a compiled run refreshes as the chunks come back (from the loop's worker
    thread): it used to look at the clock only every 64 chunks, so a run of fewer chunks (ur5,
    20 s: 10) never showed it. The bar's 1 s delay is set to 0 here to keep the test short."""
    import io

    from mobman_pin.sim import progress as progress_module

    class Tty(io.StringIO):
        def isatty(self):
            return True

    err = Tty()
    monkeypatch.setattr(sys, "stderr", err)
    make = progress_module.progress
    monkeypatch.setattr(progress_module, "progress",
                        lambda total, enabled=True, **kw: make(total, enabled,
                                                               **{**kw, "delay": 0.0,
                                                                  "min_interval": 0.0}))
    res, _, _ = run_scenario(ROOT / "scenarios" / "ur5.toml", progress=True, duration=20.0,
                             engine="compiled")
    assert res.info["engine"] == "compiled" and res.error is None
    text = err.getvalue()
    assert "simulating:" in text and "/20.00 s sim" in text
    assert text.count("\r") >= 5  # refreshed chunk by chunk (10 chunks), then closed
    assert "20.00/20.00 s sim" in text


# -- any controller on the compiled plant (issue 22) ------------------------------------------

def _docs_controller_source() -> str:
    """The docs' MyController (docs/usage.md §6, 'From scratch'), as the docs print it."""
    text = (ROOT / "docs" / "usage.md").read_text()
    start = text.index("from mobman_pin.controllers.common import currents_for")
    return "import numpy as np\n" + text[start:text.index("```", start)]


def _docs_controller(**kw):
    ns: dict = {}
    exec(compile(_docs_controller_source(), "docs/usage.md", "exec"), ns)  # noqa: S102
    return ns["MyController"](**kw)


def run_both_with(sc, duration: float, make, log_every: int = 1) -> dict:
    """{engine: result} of one closed loop on both engines with the controller make() builds."""
    s = sc.simulation
    out = {}
    for engine, fn in (("python", simulate), ("compiled", simulate_compiled)):
        st = build(sc, make())
        st.reference.tabulate(s.dt_control, int(math.ceil(duration / s.dt_control)) + 1)
        out[engine] = fn(st.plant, st.controller, st.nominal, st.reference, st.q0, st.v0,
                         duration, dt_sim=s.dt_sim, dt_control=s.dt_control,
                         log_every=log_every, residual_bound=s.residual_bound, progress=False)
    return out



def _own_loop_controller():
    """A controller that returns its own CurrentLoop subclass (run in Python at every step)."""
    from mobman_pin.control import CurrentLoop

    class MyPI(CurrentLoop):
        def __init__(self, v_ff, I_ref, K):
            super().__init__()
            self.v_ff, self.I_ref, self.K = v_ff, I_ref, K

        def voltage(self, I):
            return self.v_ff - self.K * (I - self.I_ref)

        def implicit_step(self, I, emf, motors, h):
            La_h = motors.L_a / h
            D = La_h + motors.R_a + self.K
            b = self.v_ff - motors.R_a * self.I_ref - emf + La_h * (I - self.I_ref)
            return self.I_ref + b / D

    inner = _docs_controller()

    class OwnLoop(type(inner)):
        name = "own_loop"

        def update(self, meas, ref):
            loop = super().update(meas, ref)
            return MyPI(loop.v_ff, loop.I_ref, loop.K_p).with_diagnostics(**loop.diagnostics)

    return OwnLoop()


@pytest.mark.parametrize("name", ["paper", "ur5"])
def test_docs_controller_agrees_on_the_compiled_plant(name):
    """The docs' MyController on the compiled plant (its update called from the C++ loop, its
    PI loop run in C++, its nominal terms computed in C++): every signal to 1e-9 of the python
    engine, diagnostics included, over 0.5 s."""
    res = run_both_with(scenario(name), 0.5, _docs_controller)
    c = res["compiled"]
    assert c.info["controller_runs"].startswith("python")
    assert c.error is None and res["python"].error is None
    assert c.info["current_loop"] == "PICurrentLoop"
    assert "diag_e_zeta" in c.signals and "diag_I_d" in c.signals
    compare(res)


def test_own_current_loop_agrees():
    """A CurrentLoop subclass of the controller's own: run in Python at every electrical
    substep while the rest of the step is compiled; 1e-9 of the python engine, 0.3 s."""
    res = run_both_with(scenario(), 0.3, _own_loop_controller)
    assert res["compiled"].info["current_loop"] == "MyPI"
    compare(res)


def test_pi_integral_state_is_kept_across_updates():
    """A controller that carries its PI loop's integral into the next loop (z0 = previous z):
    the C++ loop writes the integral back into the object before the next update."""
    from mobman_pin.control import PICurrentLoop

    def make():
        inner = _docs_controller()

        class Carry(type(inner)):
            name = "carry"
            prev = None

            def update(self, meas, ref):
                loop = super().update(meas, ref)
                z0 = None if self.prev is None else self.prev.z
                self.prev = PICurrentLoop(loop.v_ff, loop.I_ref, K_p=10.0, K_i=300.0, z0=z0)
                return self.prev

        return Carry()

    res = run_both_with(scenario(), 0.3, make)
    compare(res)


def test_renamed_subclass_runs_compiled():
    """A HybridController subclass that only renames the shipped one (and its laws) runs in
    C++ and gives exactly the shipped controller's run; one that overrides update is called
    from the loop and agrees to 1e-9."""
    from mobman_pin.controllers import HybridController
    from mobman_pin.sim.compiled import controller_reason

    sc = scenario()

    def renamed():
        c = controller_for_scenario(None, sc)
        cls = type("MyRobust", (HybridController,), {"name": "my_robust"})
        c.__class__ = cls
        law = c.motion
        law.__class__ = type("MyMotion", (type(law),), {})
        return c

    assert controller_reason(renamed()) is None
    s = sc.simulation
    runs = {}
    for label, make in (("shipped", lambda: controller_for_scenario(None, sc)), ("renamed", renamed)):
        st = build(sc, make())
        st.reference.tabulate(s.dt_control, 1001)
        runs[label] = simulate_compiled(st.plant, st.controller, st.nominal, st.reference, st.q0,
                                        st.v0, 0.3, dt_sim=s.dt_sim, dt_control=s.dt_control,
                                        progress=False)
    assert runs["renamed"].info["controller_runs"] == "compiled"
    for key in ("q", "I", "voltage"):
        np.testing.assert_array_equal(runs["renamed"][key], runs["shipped"][key])

    def overriding():
        c = controller_for_scenario(None, sc)
        c.__class__ = type("Logged", (HybridController,),
                           {"update": lambda self, meas, ref: HybridController.update(self, meas, ref)})
        return c

    assert "overrides" in controller_reason(overriding())
    res = run_both_with(sc, 0.3, overriding)
    assert res["compiled"].info["controller_runs"].startswith("python")
    compare(res)


def test_python_controller_fault_on_the_compiled_plant():
    """A Python controller that raises mid-run: the same ControllerFaultError, time and data
    on both engines."""
    from mobman_pin.exceptions import ControllerFaultError

    def make():
        inner = _docs_controller()

        class Faulty(type(inner)):
            name = "faulty"

            def update(self, meas, ref):
                if meas.t >= 0.05:
                    raise ValueError("gain matrix is singular")
                return super().update(meas, ref)

        return Faulty()

    res = run_both_with(scenario(), 0.2, make)
    for r in res.values():
        assert isinstance(r.error, ControllerFaultError)
        assert "gain matrix is singular" in str(r.error)
    assert res["python"].error.time == res["compiled"].error.time
    compare(res)


@pytest.mark.parametrize("substeps", [1, 2])
def test_peaks_are_over_every_step(substeps):
    """info['figures']: with one electrical substep the voltage peak equals the largest |step
    mean| of a run logged every step, with two it bounds it; the current peak bounds the
    logged currents; the residual maxima equal the logged ones (every step logged); the same
    on both engines. The last logged voltage row is NaN (no step follows)."""
    sc = scenario()
    s = sc.simulation
    res = {}
    for engine, fn in (("python", simulate), ("compiled", simulate_compiled)):
        st = build(sc)
        plant = dataclasses.replace(st.plant, electrical_substeps=substeps)
        st.reference.tabulate(s.dt_control, 1001)
        res[engine] = fn(plant, st.controller, st.nominal, st.reference, st.q0, st.v0, 0.2,
                         dt_sim=s.dt_sim, dt_control=s.dt_control, log_every=1, progress=False)
    for r in res.values():
        fig = r.info["figures"]
        V = np.abs(r["voltage"])
        assert np.isnan(V[-1]).all() and np.isfinite(V[:-1]).all()
        joints = r.info["motor_joints"]
        pk = fig["peaks"]
        vp = np.array([pk[j]["voltage_V"] for j in joints])
        vsub = np.array([pk[j]["voltage_substep_V"] for j in joints])
        Ip = np.array([pk[j]["current_A"] for j in joints])
        Isub = np.array([pk[j]["current_substep_A"] for j in joints])
        # the step-mean peaks are the logged-every-step maxima, exactly
        np.testing.assert_array_equal(vp, np.nanmax(V, axis=0))
        np.testing.assert_array_equal(Ip, np.abs(r["I"]).max(axis=0))
        if substeps == 1:
            np.testing.assert_array_equal(vsub, vp)
        else:
            assert np.all(vsub >= vp) and np.any(vsub > vp * (1 + 1e-6))
        assert np.all(Isub >= Ip - 1e-12)
        i = int(np.argmax(vp))
        row = int(np.rint(pk[joints[i]]["voltage_t_s"] / s.dt_sim))
        assert V[row, i] == vp[i]
        rm = fig["residual_max"]
        assert rm["h_m"] == np.abs(r["h"]).max() and rm["Av_m_s"] == np.abs(r["Av"]).max()
    a, b = (res[e].info["figures"]["peaks"] for e in ("python", "compiled"))
    for j in a:
        assert a[j]["voltage_V"] == pytest.approx(b[j]["voltage_V"], rel=1e-9)
        assert a[j]["voltage_t_s"] == b[j]["voltage_t_s"]


# -- realism models on the compiled engine (issue 22) ---------------------------------------------

ALL_SENSORS = """
[sensors.encoders]
counts_per_rev = 4096
noise_std = 1e-4
delay = 1
[sensors.velocity]
kind = "differentiated"
cutoff_hz = 50.0
delay = 1
[sensors.force]
noise_std = 0.05
bias = 0.2
bandwidth_hz = 100.0
saturation = 50.0
delay = 1
[sensors.current]
noise_std = 0.01
resolution = 0.005
delay = 1
"""


def realism_scenario(extra: str = ALL_SENSORS, contact: str = "", lift: bool = False, seed: int = 3):
    """The paper scenario with sensor sections, [contact] keys, optionally the lifting
    disturbance of tests/test_realism.py (the tool leaves the surface and comes back)."""
    from mobman_pin.scenarios import parse_scenario

    text = (ROOT / "scenarios" / "paper.toml").read_text()
    text = text.replace("offset = 0.7        # [m]", "offset = 0.7\n" + contact)
    text = text.replace("seed = 0                #", f"seed = {seed}   #")
    if lift:
        i = text.index("forces = [")
        j = text.index("]", text.index("kind = \"cos\" }"))
        text = text[:i] + """forces = [
    { joint = "base_x", amplitude = 0.1, omega = 1.0, kind = "sin" },
    { joint = "base_y", amplitude = 0.1, omega = 1.0, kind = "cos" },
    { joint = "arm_joint2", amplitude = 25.0, omega = 12.566370614359172, kind = "sin" },
]""" + text[j + 1:]
    return parse_scenario(text + "\n" + extra, path=ROOT / "scenarios" / "paper.toml")


def test_noise_tables_are_the_suites_draws():
    """standard_normal((N, size)) gives the rows of N calls of standard_normal(size): the
    compiled engine's pre-drawn noise is the python engine's."""
    a = np.random.default_rng(np.random.SeedSequence(5, spawn_key=(2,)))
    b = np.random.default_rng(np.random.SeedSequence(5, spawn_key=(2,)))
    np.testing.assert_array_equal(a.standard_normal((50, 7)),
                                  np.stack([b.standard_normal(7) for _ in range(50)]))


def test_every_sensor_model_agrees():
    """Encoders (noise, quantization), differentiated and filtered velocity, force noise, bias,
    low-pass, saturation, current noise and quantization, every channel delayed one period:
    both engines, every signal (q_meas ... included) to 1e-9, 0.3 s."""
    res = run_both(realism_scenario(), 0.3)
    assert res["compiled"].info["sensors"] == ["encoders", "velocity", "force", "current"]
    for name in ("q_meas", "v_meas", "I_meas", "lambda_meas"):
        assert name in res["compiled"].signals
    # the measurement really differs from the truth
    c = res["compiled"]
    assert np.abs(c["lambda_meas"][5:] - c["lambda_h"][5:]).max() > 0.1
    compare(res)


def test_measured_velocity_and_gyro_noise_agree():
    """The 'measured' velocity kind with noise, with the computed-torque law (M_L, CG1 at the
    measured state), 0.3 s."""
    extra = ("[sensors.velocity]\nkind = 'measured'\nnoise_std = 0.01\n"
             "[sensors.encoders]\nnoise_std = 1e-4\n")
    compare(run_both(realism_scenario(extra), 0.3, "computed_torque"))


@pytest.mark.filterwarnings("ignore::mobman_pin.exceptions.MobmanWarning")
def test_unilateral_contact_with_friction_agrees():
    """The lifting disturbance: separation, flight, inelastic re-contact, with Coulomb and
    viscous friction and every sensor on; both engines to 1e-9 (in_contact, friction force and
    power included) and the same events, 0.8 s."""
    sc = realism_scenario(contact="unilateral = true\nfriction = { mu = 0.3, viscous = 0.5 }\n",
                          lift=True)
    res = run_both(sc, 0.8)
    a, b = res["python"], res["compiled"]
    kinds = [e["kind"] for e in a.info["contact_events"]]
    assert "separation" in kinds and "impact" in kinds
    assert len(a.info["contact_events"]) == len(b.info["contact_events"])
    for x, y in zip(a.info["contact_events"], b.info["contact_events"], strict=True):
        assert x.keys() == y.keys() and x["kind"] == y["kind"] and x["t"] == y["t"]
        for key in x:
            if key not in ("kind", "t"):
                assert y[key] == pytest.approx(x[key], rel=1e-7, abs=1e-12), key
    assert not b["in_contact"].all() and b["in_contact"].any()
    assert np.nanmax(np.abs(b["friction_power"])) > 0
    compare(res)


def test_summary_peak_does_not_depend_on_logging():
    """The summary's (and the CLI's) peak voltage is the largest step-mean voltage over every
    step: equal to the maximum of the same run logged every step, and the same when only every
    10th step is logged (the logged maximum is then smaller)."""
    from mobman_pin.scenarios import parse_scenario

    text = (ROOT / "scenarios" / "paper.toml").read_text()
    peaks = {}
    for every in (1, 10):
        sc = parse_scenario(text.replace("log_every = 10", f"log_every = {every}"),
                            path=ROOT / "scenarios" / "paper.toml")
        res, summary, _ = run_scenario(sc, progress=False, duration=0.1)
        peaks[every] = (summary["peak"]["voltage_V"], float(np.nanmax(np.abs(res["voltage"]))))
    assert peaks[1][0] == peaks[1][1]
    assert peaks[10][0] == peaks[1][0] and peaks[10][1] < peaks[1][0]


@pytest.mark.parametrize("extra", [
    # odometry from noisy motor-side encoders, the base velocities from the noisy wheel rates
    "[sensors.encoders]\ncounts_per_rev = 1024\nnoise_std = 2e-4\n"
    "[sensors.velocity]\nkind = 'measured'\nnoise_std = 0.02\n",
    # odometry without a velocity channel (the true wheel rates at the odometric heading)
    "[sensors.encoders]\ncounts_per_rev = 2048\nnoise_std = 1e-3\ndelay = 2\n",
    # an external pose sensor with its own noise, joint-side encoders, a gyro
    "[sensors.encoders]\ncounts_per_rev = 4096\nlocation = 'joint'\n"
    "[sensors.pose]\nsource = 'external'\nnoise_std_xy = 0.003\nnoise_std_theta = 0.002\n"
    "[sensors.velocity]\nkind = 'measured'\nnoise_std = 0.01\n",
], ids=["odometry-gyro", "odometry-truth-velocity", "external-joint-side"])
def test_pose_sources_and_encoder_locations_agree(extra):
    """Issue 23 item 7: the base pose from wheel odometry or an external pose sensor, encoders
    on the motor or the joint side: both engines, every signal to 1e-9, 0.3 s."""
    res = run_both(realism_scenario(extra), 0.3)
    c = res["compiled"]
    e = c["q_meas"][1:, :3] - c["q"][1:, :3]
    assert np.abs(e).max() > 1e-6  # the measured pose is not the truth
    assert np.abs(c["v_meas"][:, :3] - c["v"][:, :3]).max() > 1e-6
    compare(res)


@pytest.mark.filterwarnings("ignore::mobman_pin.exceptions.MobmanWarning")
def test_unilateral_contact_alone_agrees():
    """Unilateral contact with exact sensors and no friction: while the tool is off the surface
    the controller's terms are evaluated in full (the on-manifold shortcut does not hold with
    J v != 0); both engines to 1e-9 through separation and impact, 0.7 s."""
    res = run_both(realism_scenario(extra="", contact="unilateral = true\n", lift=True), 0.7)
    ev = [(e["kind"], e["t"]) for e in res["python"].info["contact_events"]]
    assert [k for k, _ in ev] == ["separation", "impact"]
    assert ev == [(e["kind"], e["t"]) for e in res["compiled"].info["contact_events"]]
    compare(res)
