"""The stepping API (issue 31 point 1): mobman_pin.Simulation on both engines.

Stepping a scenario's own controller by hand equals run_scenario/simulate to 1e-12 of every
signal's scale (max |a - b| / max |b|); external commands equal a controller that returns the
same commands; set_state round-trips and refuses bad states; reset(seed) reproduces a noisy run;
save() writes what run_scenario writes; a fault ends the run and further steps say reset().
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from _sensors import ENGINES, SENSORS

from mobman_pin import Simulation, run_scenario
from mobman_pin.control import Controller, CurrentLoop
from mobman_pin.control.current_loops import PICurrentLoop, VoltageOutput
from mobman_pin.exceptions import ControllerError, ControllerFaultError, SimulationSetupError
from mobman_pin.scenarios import load_scenario, parse_scenario
from mobman_pin.sim.stepping import SimulationEndedError

ROOT = Path(__file__).resolve().parents[1]



def _with_sensors(name: str, seed: int = 3):
    """A shipped scenario with every sensor model (noisy), seeded."""
    path = ROOT / "scenarios" / f"{name}.toml"
    text = path.read_text()
    text = text.replace("seed = 0 ", f"seed = {seed} ", 1)
    return parse_scenario(text + "\n" + SENSORS, path=path)


#: (scenario, duration [s]): the paper's robot, the UR5 on its base with every sensor model, the
#: SO-101 of tests/data (sized drives)
ROBOTS = {
    "paper": (lambda: load_scenario(ROOT / "scenarios" / "paper.toml"), 0.04),
    "ur5_sensors": (lambda: _with_sensors("ur5"), 0.04),
    "so101": (lambda: load_scenario(ROOT / "tests" / "data" / "any_robot" / "so101.toml"), 0.04),
}


def _quiet():
    warnings.simplefilter("ignore")


def assert_same(a, b, tol: float = 1e-12) -> None:
    """Every signal of b in a, the same shape, NaNs in the same places, within tol of its scale."""
    assert set(a.signals) == set(b.signals)
    for k in b.signals:
        x, y = np.asarray(a[k], float), np.asarray(b[k], float)
        assert x.shape == y.shape, k
        assert np.array_equal(np.isnan(x), np.isnan(y)), k
        if not np.isfinite(y).any():
            continue
        scale = max(float(np.nanmax(np.abs(y))), 1e-300)
        err = float(np.nanmax(np.abs(x - y))) / scale
        assert err <= tol, f"{k}: {err:.3g} of its scale"


def _info(res) -> dict:
    return {k: v for k, v in res.info.items() if k != "wall_time_s"}


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("robot", list(ROBOTS))
def test_stepping_the_own_controller_equals_run_scenario(engine, robot):
    """step(None) to the end is run_scenario's run: every signal to 1e-12, the same info."""
    _quiet()
    make, dur = ROBOTS[robot]
    sim = Simulation(make(), engine=engine, duration=dur)
    step = sim.reset()
    assert step.t == 0.0 and not step.done and step.fault is None
    n = 0
    while not step.done:
        step = sim.step()
        n += 1
    assert step.fault is None
    assert n == round(dur / sim.dt_control)
    ref, _, _ = run_scenario(make(), engine=engine, duration=dur, progress=False)
    got = sim.result()
    assert got.info["engine"] == engine
    assert_same(got, ref)
    assert repr(_info(got)) == repr(_info(ref))
    with pytest.raises(SimulationEndedError, match=r"reset\(\)"):
        sim.step()


@pytest.mark.parametrize("engine", ENGINES)
def test_step_n_and_the_step_fields(engine):
    """step(n=5) advances 5 periods; a Step's fields have their sizes and are the caller's."""
    _quiet()
    sim = Simulation("paper", engine=engine, duration=0.02)
    s0 = sim.reset()
    m, k = sim.n_motors, s0.force.size
    assert s0.measurement.q.shape == sim.q.shape and s0.voltage.shape == (m,)
    s = sim.step(None, n=5)
    assert s.t == pytest.approx(5 * sim.dt_control, abs=1e-15)
    assert s.force.shape == (k,) and s.force_measured.shape == (k,)
    assert set(s.residuals) == {"h", "Av", "Jv"} and max(s.residuals.values()) < 1e-6
    assert np.abs(s.voltage).max() > 0  # the robust loop drives the motors
    assert s.reference.t == pytest.approx(s.t)
    q = sim.q
    q[0] += 1.0  # a copy: the run's state is not touched
    assert sim.q[0] != q[0]
    with pytest.raises(ValueError):
        s.measurement.q[0] = 1.0
    assert len(sim.limits.I_rated) == m and sim.limits.v_max is None  # the paper: no supply limit


class Scripted(Controller):
    """A controller that returns the commands a script gives (the same objects each update)."""

    name = "scripted"

    def __init__(self, commands):
        self.commands = commands
        self.calls = 0

    def reset(self, nominal, t0=0.0):
        self.calls = 0

    def update(self, meas, ref):
        cmd = self.commands(self.calls)
        self.calls += 1
        return cmd


def _voltages(i: int, m: int) -> np.ndarray:
    return 2.0 * np.sin(0.3 * i + np.arange(m))


@pytest.mark.parametrize("engine", ENGINES)
def test_external_voltages_equal_a_controller_returning_them(engine):
    """step(voltages) each period equals a controller whose update returns VoltageOutput of the
    same voltages: every signal to 1e-12."""
    _quiet()
    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    dur = 0.02
    m = 4
    ref, _, _ = run_scenario(sc, engine=engine, duration=dur, progress=False,
                             controller=Scripted(lambda i: VoltageOutput(_voltages(i, m))))
    sim = Simulation(sc, engine=engine, duration=dur, controller=Scripted(lambda i: None))
    step = sim.reset()
    i = 0
    while not step.done:
        step = sim.step(_voltages(i, m))
        if not step.done:
            np.testing.assert_allclose(step.voltage, _voltages(i, m), rtol=0, atol=1e-12)
        i += 1
    got = sim.result()
    # the last instant repeats the last command (the scripted controller gives the next one):
    # its row's I_ref is NaN for both (a VoltageOutput has none), so every signal agrees
    assert_same(got, ref)


@pytest.mark.parametrize("engine", ENGINES)
def test_external_pi_loop_held_over_periods_equals_a_controller(engine):
    """A PICurrentLoop held for n = 4 periods (its integral going on) equals a controller that
    returns that same object at 4 updates in a row."""
    _quiet()
    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    dur = 0.02
    m = 4

    def loops():
        out = {}

        def get(i):
            j = i // 4
            if j not in out:
                out[j] = PICurrentLoop(v_ff=np.zeros(m), I_ref=0.3 * np.cos(j + np.arange(m)),
                                       K_p=np.full(m, 20.0), K_i=np.full(m, 400.0))
            return out[j]
        return get

    last = round(dur / 5e-4) - 1  # the last period's loop is held at the last instant too
    ctrl = loops()
    ref, _, _ = run_scenario(sc, engine=engine, duration=dur, progress=False,
                             controller=Scripted(lambda i: ctrl(min(i, last))))
    sim = Simulation(sc, engine=engine, duration=dur, controller=Scripted(lambda i: None))
    step = sim.reset()
    get = loops()
    j = 0
    while not step.done:
        step = sim.step(get(4 * j), n=4)
        j += 1
    assert_same(sim.result(), ref)


@pytest.mark.parametrize("engine", ENGINES)
def test_bad_commands_are_refused_naming_the_step(engine):
    _quiet()
    sim = Simulation("paper", engine=engine, duration=0.01)
    sim.reset()
    with pytest.raises(SimulationSetupError, match=r"shape \(4,\)"):
        sim.step(np.zeros(3))
    with pytest.raises(SimulationSetupError, match="CurrentLoop"):
        sim.step("fast")
    with pytest.raises(ControllerError, match="step"):
        sim.step(np.array([0.0, np.nan, 0.0, 0.0]))
    with pytest.raises(ControllerError, match=r"step.*I_ref"):
        sim.step(PICurrentLoop(np.zeros(4), np.zeros(3), 20.0, 400.0))
    with pytest.raises(ControllerError, match="step"):
        sim.step(PICurrentLoop(np.zeros(4), np.zeros(4), 20.0, np.inf))
    s = sim.step(PICurrentLoop(np.zeros(4), np.zeros(4), 20.0, 400.0))  # still running
    assert not s.done and s.fault is None


@pytest.mark.parametrize("engine", ENGINES)
def test_set_state_round_trips_and_refuses_bad_states(engine):
    """The state read is the state set (at t = 0 and mid-run); a state set at t = 0 restarts the
    run from it exactly; wrong sizes, NaN and states off the constraints are refused."""
    _quiet()
    sim = Simulation("paper", engine=engine, duration=0.02)
    sim.reset()
    for _ in range(3):
        sim.step()
    q, v, I = sim.state()
    s = sim.set_state(q, v, I)
    q2, v2, I2 = sim.state()
    np.testing.assert_allclose(q2, q, rtol=0, atol=1e-15)
    np.testing.assert_allclose(v2, v, rtol=0, atol=1e-12)  # projected again
    np.testing.assert_array_equal(I2, I)
    assert s.t == pytest.approx(3 * sim.dt_control)
    sim.set_state(I=I + 0.1)
    np.testing.assert_allclose(sim.I, I + 0.1)
    # at t = 0: the run restarts from the state given
    first = sim.reset()
    q0, v0, I0 = sim.state()
    s0 = sim.set_state(q0, v0, I0 + 0.05)
    assert s0.t == 0.0
    np.testing.assert_allclose(s0.measurement.I, I0 + 0.05)
    assert first.measurement.I[0] == I0[0]
    with pytest.raises(SimulationSetupError, match=r"shape \(4,\)"):
        sim.set_state(I=np.zeros(3))
    with pytest.raises(SimulationSetupError, match="not finite"):
        sim.set_state(v=np.full(q0.size, np.nan))
    off = q0.copy()
    model = sim.plant.model
    off[int(model.ind[model.di[0]])] += 0.05  # the dependent coordinate: off the surface
    with pytest.raises(SimulationSetupError, match=r"off the contact constraint.*consistent_initial_state"):
        sim.set_state(q=off)
    with pytest.raises(SimulationSetupError, match="off the wheel constraint"):
        sim.set_state(v=v0 + np.eye(q0.size)[1] * 0.1)  # a sideways base velocity


@pytest.mark.parametrize("engine", ENGINES)
def test_reset_with_a_seed_reproduces_a_noisy_run(engine):
    _quiet()
    sim = Simulation(_with_sensors("paper"), engine=engine, duration=0.02)

    def run(seed):
        s = sim.reset(seed=seed)
        out = [s.measurement.lambda_h.copy()]
        for _ in range(10):
            out.append(sim.step().measurement.lambda_h.copy())
        return np.array(out)

    a, b, c = run(5), run(5), run(6)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-3
    d = run(None)  # None keeps the present seed (6)
    np.testing.assert_array_equal(c, d)


def _folder(path: Path):
    from mobman_pin.results.rundir import load

    summary = json.loads((path / "summary.json").read_text())
    return load(path), summary


def _drop_wall(d):
    if isinstance(d, dict):
        return {k: _drop_wall(v) for k, v in d.items() if "wall" not in k}
    if isinstance(d, list):
        return [_drop_wall(x) for x in d]
    return d


@pytest.mark.parametrize("engine", ENGINES)
def test_save_writes_the_run_folder_run_scenario_writes(engine, tmp_path):
    _quiet()
    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    run_scenario(sc, tmp_path / "a", engine=engine, duration=0.02, progress=False)
    sim = Simulation(sc, engine=engine, duration=0.02)
    s = sim.reset()
    while not s.done:
        s = sim.step()
    path = sim.save(tmp_path / "b")
    assert path == tmp_path / "b"
    (ra, sa), (rb, sb) = _folder(tmp_path / "a"), _folder(tmp_path / "b")
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == sorted(
        p.name for p in (tmp_path / "b").iterdir())
    assert _drop_wall(sa) == _drop_wall(sb)
    assert_same(rb, ra, tol=0.0)


class FailsLater(Controller):
    """The scenario's controller until t >= 0.005 s, then an exception of its own code."""

    name = "fails_later"

    def __init__(self, inner):
        self.inner = inner

    def reset(self, nominal, t0=0.0):
        self.inner.reset(nominal, t0)

    def update(self, meas, ref):
        if meas.t >= 0.005:
            raise RuntimeError("my sensor driver is gone")
        return self.inner.update(meas, ref)


@pytest.mark.parametrize("engine", ENGINES)
def test_a_controller_fault_ends_the_run_and_step_names_reset(engine):
    _quiet()
    from mobman_pin.scenarios.runner import build

    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    inner = build(sc, until=0.02).controller
    sim = Simulation(sc, engine=engine, duration=0.02, controller=FailsLater(inner))
    s = sim.reset()
    while not s.done:
        s = sim.step()
    assert isinstance(s.fault, ControllerFaultError) and "fault" in s.events
    assert "my sensor driver is gone" in str(s.fault)
    assert s.t == pytest.approx(0.005, abs=sim.dt_control)
    with pytest.raises(SimulationEndedError, match=r"(?s)fault.*call reset\(\)"):
        sim.step()
    res = sim.result()
    assert isinstance(res.error, ControllerFaultError)
    assert sim.reset().fault is None  # a new run


class GoesNaN(CurrentLoop):
    """A current loop of one's own: 1 V until the currents move, then NaN volts."""

    def __init__(self, m: int):
        super().__init__()
        self.I_ref = None
        self.first: np.ndarray | None = None
        self.m = m

    def voltage(self, I):
        if self.first is None:
            self.first = np.array(I, float)
        return np.full(self.m, np.nan) if np.abs(I - self.first).max() > 1e-3 else np.ones(self.m)

    def implicit_step(self, I, emf, motors, h):
        v = self.voltage(I)
        La_h = motors.L_a / h
        return (v - emf + La_h * I) / (La_h + motors.R_a)


@pytest.mark.parametrize("engine", ENGINES)
def test_a_divergence_ends_the_run_as_an_event(engine):
    """A command whose voltages turn non-finite mid-step ends the run with "diverged" (a
    SimulationDivergedError as the fault); further steps are refused naming reset()."""
    _quiet()
    from mobman_pin.exceptions import SimulationDivergedError

    sim = Simulation("paper", engine=engine, duration=0.1)
    s = sim.reset()
    for _ in range(200):
        s = sim.step(GoesNaN(4))
        if s.done:
            break
    assert s.done and "diverged" in s.events, s.events
    assert isinstance(s.fault, SimulationDivergedError) and s.t < 0.1
    with pytest.raises(SimulationEndedError, match=r"(?s)Diverged.*call reset\(\)"):
        sim.step()
    assert isinstance(sim.result().error, SimulationDivergedError)


def test_the_docs_example_runs(tmp_path, monkeypatch):
    """docs/stepping.md's first block runs as printed (in a scratch folder) and saves its run."""
    _quiet()
    text = (ROOT / "docs" / "stepping.md").read_text()
    start = text.index("```python\n") + len("```python\n")
    code = text[start:text.index("```", start)]
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(code, "docs/stepping.md", "exec"), ns)  # noqa: S102
    assert ns["step"].done and ns["step"].t == pytest.approx(0.5)
    assert (tmp_path / "runs" / "mine" / "summary.json").is_file()


@pytest.mark.parametrize("engine", ENGINES)
def test_from_parts_equals_simulate(engine):
    """Simulation.from_parts(simulate()'s arguments) stepped with its controller is simulate()
    (or simulate_compiled) of the same arguments."""
    _quiet()
    from mobman_pin.scenarios.runner import build
    from mobman_pin.sim.compiled import simulate_compiled
    from mobman_pin.sim.loop import simulate

    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    kw = dict(dt_sim=5e-4, dt_control=1e-3, log_every=2)  # two integration steps a period
    st = build(sc, until=0.03)
    st.reference.tabulate(1e-3, 40)
    run = simulate if engine == "python" else simulate_compiled
    ref = run(st.plant, st.controller, st.nominal, st.reference, st.q0, st.v0, 0.03,
              progress=False, **kw)
    st = build(sc, until=0.03)
    st.reference.tabulate(1e-3, 40)
    sim = Simulation.from_parts(st.plant, st.controller, st.nominal, st.reference, st.q0, st.v0,
                                0.03, engine=engine, **kw)
    s = sim.reset()
    while not s.done:
        s = sim.step()
    got = sim.result()
    assert_same(got, ref)
    info = _info(got)
    info.pop("engine_reason")
    assert repr(info) == repr(_info(ref))
