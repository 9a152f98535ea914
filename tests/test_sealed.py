"""The controller boundary is sealed (issue 30), on both engines.

* What a controller receives is its own: the Measurement, the Reference and the ModelTerms are
  read-only arrays that the engine never writes again (a controller that scribbles into every
  one of them, or keeps them across steps, changes nothing in the run).
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mobman_pin.control import Measurement, Reference
from mobman_pin.model.projections import ModelTerms
from mobman_pin.scenarios.runner import build
from mobman_pin.sim import _engine
from mobman_pin.sim.loop import simulate

ROOT = Path(__file__).resolve().parents[1]
USAGE = ROOT / "docs" / "usage.md"

pytestmark = pytest.mark.filterwarnings("ignore::mobman_pin.exceptions.MobmanWarning")

if _engine.load_core() is None:
    ENGINES = ["python"]
else:
    ENGINES = ["python", "compiled"]

SENSORS = """
[sensors.encoders]
counts_per_rev = 4096
noise_std = 1e-4
delay = 1
[sensors.velocity]
kind = "differentiated"
cutoff_hz = 50.0
[sensors.force]
noise_std = 0.05
bias = 0.2
bandwidth_hz = 100.0
[sensors.current]
noise_std = 0.01
"""


def paper(extra: str = ""):
    """The paper scenario (its text with ``extra`` appended)."""
    from mobman_pin.scenarios import parse_scenario

    path = ROOT / "scenarios" / "paper.toml"
    return parse_scenario(path.read_text(encoding="utf-8") + extra, path=path)


def docs_controller_class():
    """The docs' MyController class (docs/usage.md section 6, 'From scratch')."""
    text = USAGE.read_text(encoding="utf-8")
    start = text.index("from mobman_pin.controllers.common import currents_for")
    ns: dict = {}
    exec(compile("import numpy as np\n" + text[start:text.index("```", start)],  # noqa: S102
                 "docs/usage.md", "exec"), ns)
    return ns["MyController"]


def run(sc, controller, engine: str, duration: float):
    """One closed loop of ``sc`` with ``controller`` on ``engine`` (every step logged)."""
    s = sc.simulation
    st = build(sc, controller)
    st.reference.tabulate(s.dt_control, int(math.ceil(duration / s.dt_control)) + 1)
    if engine == "python":
        fn = simulate
    else:
        from mobman_pin.sim.compiled import simulate_compiled as fn
    return fn(st.plant, st.controller, st.nominal, st.reference, st.q0, st.v0, duration,
              dt_sim=s.dt_sim, dt_control=s.dt_control, log_every=1,
              residual_bound=s.residual_bound, progress=False)


def assert_same_run(a, b):
    """Two results with the very same signals (bit for bit) and outcome."""
    assert a.signals.keys() == b.signals.keys()
    for name in a.signals:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert (a.error is None) == (b.error is None)
    assert a.info["steps"] == b.info["steps"]


# -- 1. what a controller receives is its own --------------------------------------------------

def _arrays(obj) -> dict[str, np.ndarray]:
    """Every array a controller can read from a Measurement, a Reference or a ModelTerms."""
    out = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)
           if isinstance(getattr(obj, f.name), np.ndarray)}
    if isinstance(obj, ModelTerms):
        out.update(M_L=obj.M_L, C_L=obj.C_L, G_L=obj.G_L, Adot_v=obj.Adot_v, Jdot_v=obj.Jdot_v)
    return out


def scribbler(base):
    """A subclass of ``base`` that, after computing its command, writes into every array it
    received and tries to rebind the fields; it records which writes got through."""

    class Scribbler(base):
        name = "scribbler"

        def reset(self, nominal, t0=0.0):
            super().reset(nominal, t0)
            self.got_through: list[str] = []
            self.refused = 0

        def update(self, meas, ref):
            loop = super().update(meas, ref)
            terms = self.nominal.model.evaluate(meas.q, meas.v)
            for label, obj in (("meas", meas), ("ref", ref), ("terms", terms)):
                for name, arr in _arrays(obj).items():
                    if not arr.size:
                        continue
                    try:
                        arr[...] = 1e6
                    except ValueError as e:
                        assert "read-only" in str(e)
                        self.refused += 1
                    else:
                        self.got_through.append(f"{label}.{name}")
            for obj, name in ((meas, "q"), (meas, "lambda_h"), (ref, "zeta"), (ref, "lambda_d")):
                try:
                    setattr(obj, name, np.full(3, 1e6))
                except dataclasses.FrozenInstanceError:
                    self.refused += 1
                else:
                    self.got_through.append(f"rebinding {name}")
            return loop

    return Scribbler


def keeper(base):
    """A subclass of ``base`` that keeps the first update's arrays and their values."""

    class Keeper(base):
        name = "keeper"

        def reset(self, nominal, t0=0.0):
            super().reset(nominal, t0)
            self.kept: list = []
            self.updates = 0

        def update(self, meas, ref):
            loop = super().update(meas, ref)
            self.updates += 1
            if self.updates <= 3:
                terms = self.nominal.model.evaluate(meas.q, meas.v)
                for obj in (meas, ref, terms):
                    for name, arr in _arrays(obj).items():
                        self.kept.append((name, arr, arr.copy()))
            return loop

    return Keeper


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("sensors", [False, True], ids=["ideal", "sensors"])
def test_writing_into_what_the_controller_receives_changes_nothing(engine, sensors):
    """Writing into every array of the Measurement, the Reference and the terms evaluate()
    returns is refused (read-only) and rebinding their fields too, and the run is exactly the
    run of the controller that does not try (logs, diagnostics, outcome)."""
    base = docs_controller_class()
    sc = paper(SENSORS if sensors else "")
    plain = run(sc, base(), engine, 0.05)
    bad = scribbler(base)()
    res = run(sc, bad, engine, 0.05)
    assert bad.got_through == []
    assert bad.refused > 40 * 100  # every array of every update (100 updates)
    assert_same_run(plain, res)


@pytest.mark.parametrize("engine", ENGINES)
def test_arrays_kept_from_an_earlier_step_keep_their_values(engine):
    """A controller may keep what it received: no later step overwrites those arrays."""
    k = keeper(docs_controller_class())()
    res = run(paper(), k, engine, 0.05)
    assert res.error is None and len(k.kept) > 3 * 30
    for name, arr, value in k.kept:
        np.testing.assert_array_equal(arr, value, err_msg=name)


def test_measurement_and_reference_are_read_only_copies():
    """A Measurement / Reference made from writeable arrays or lists copies them (the caller's
    array stays writeable and a later change to it does not reach the object)."""
    q = np.zeros(3)
    m = Measurement(0.0, q, [1.0, 2.0], np.ones(2), np.zeros(1))
    q[0] = 5.0
    assert m.q[0] == 0.0 and q.flags.writeable and not m.q.flags.writeable
    assert m.v.dtype == float and not m.v.flags.writeable
    with pytest.raises(ValueError, match="read-only"):
        m.I[0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.t = 1.0  # type: ignore[misc]
    r = Reference(0.0, np.zeros(3), np.zeros(3), np.zeros(3), np.ones(1), np.zeros(1))
    assert dataclasses.replace(r, t=1.0).t == 1.0
    with pytest.raises(ValueError, match="read-only"):
        r.zeta += 1.0


# -- 3. one check of a command, one message ----------------------------------------------------

def _malformed(kind: str):
    """A command of kind ``kind`` that no engine may accept (m = 4 motors on the paper robot)."""
    from mobman_pin.control import CurrentLoop, PICurrentLoop, RobustCurrentLoop, VoltageOutput

    z4 = np.zeros(4)

    class Own(CurrentLoop):
        def __init__(self, v, I_ref=None):
            super().__init__()
            self.v, self.I_ref = v, I_ref

        def voltage(self, I):
            return self.v

        def implicit_step(self, I, emf, motors, h):
            return I

    if kind == "pi_2x2":  # the case: runs on the compiled engine, refused on python
        return PICurrentLoop(np.zeros((2, 2)), np.zeros((2, 2)), K_p=np.full((2, 2), 10.0))
    if kind == "pi_gain_column":
        return PICurrentLoop(z4, z4, K_p=np.full((4, 1), 10.0))
    if kind == "voltage_3":
        return VoltageOutput(np.zeros(3))
    if kind == "voltage_scalar":
        return VoltageOutput(0.0)
    if kind == "voltage_nan":
        return VoltageOutput(np.array([0.0, np.nan, 0.0, 0.0]))
    if kind == "voltage_complex":
        loop = VoltageOutput(z4)
        loop.v_ff = np.full(4, 1j)
        return loop
    if kind == "pi_integral_nan":
        return PICurrentLoop(z4, z4, K_p=10.0, K_i=np.nan)
    if kind == "robust_delta":
        loop = RobustCurrentLoop(z4, z4, K_d=10.0, mu=[1.0], delta=1.0)
        loop.delta = 0.0
        return loop
    if kind == "robust_mu_nan":
        return RobustCurrentLoop(z4, z4, K_d=10.0, mu=[np.inf], delta=1.0)
    if kind == "own_shape":
        return Own(np.zeros((2, 2)))
    if kind == "own_strings":
        return Own(["a"] * 4)
    if kind == "own_i_ref":
        return Own(z4, I_ref=np.zeros((2, 2)))
    if kind == "not_a_loop":
        return np.zeros(4)
    raise AssertionError(kind)


MALFORMED = ["pi_2x2", "pi_gain_column", "voltage_3", "voltage_scalar", "voltage_nan",
             "voltage_complex", "pi_integral_nan", "robust_delta", "robust_mu_nan", "own_shape",
             "own_strings", "own_i_ref", "not_a_loop"]


@pytest.mark.skipif(len(ENGINES) < 2, reason="needs the compiled engine")
@pytest.mark.parametrize("kind", MALFORMED)
def test_a_malformed_command_is_refused_with_one_message_on_both_engines(kind):
    """Each malformed command (wrong shapes, dtypes, non-finite values; shipped loops and a
    loop of one's own) is refused at the update that returns it by both engines, with the
    same ControllerError message naming the controller and the part that is wrong."""
    from mobman_pin.control import Controller
    from mobman_pin.exceptions import ControllerError, ControllerFaultError

    class Malformed(Controller):
        name = "malformed"

        def update(self, meas, ref):
            return _malformed(kind)

    messages = {}
    for engine in ENGINES:
        with pytest.raises(ControllerError) as ei:
            run(paper(), Malformed(), engine, 0.01)
        assert not isinstance(ei.value, ControllerFaultError)
        messages[engine] = str(ei.value)
    assert messages["python"] == messages["compiled"]
    assert messages["python"].startswith("controller 'malformed' returned")
    print(messages["python"])


@pytest.mark.skipif(len(ENGINES) < 2, reason="needs the compiled engine")
def test_the_docs_quote_the_check_s_message():
    """docs/usage.md's example message is the check's, word for word."""
    from mobman_pin.control import check_command
    from mobman_pin.exceptions import ControllerError

    class Named:
        name = "my_controller"

    with pytest.raises(ControllerError) as ei:
        check_command(_malformed("pi_2x2"), np.zeros(4), Named())
    text = " ".join(USAGE.read_text(encoding="utf-8").split())
    assert f"`{ei.value}`" in text


# -- 5. a fault of user code in one message ----------------------------------------------------

class _BrokenStr(Exception):
    def __str__(self):
        raise RuntimeError("str is broken too")


def _faulty(kind: str):
    """A controller (the docs' MyController) whose update fails in the way ``kind`` says."""
    base = docs_controller_class()

    def deep(n):
        return deep(n + 1)

    class Faulty(base):
        name = "faulty"

        def update(self, meas, ref):
            if meas.t >= 0.005:
                if kind == "broken_str":
                    raise _BrokenStr()
                if kind == "recursion":
                    deep(0)
                if kind == "evaluate_list":
                    self.nominal.model.evaluate(list(meas.q), meas.v)
                if kind == "evaluate_length":
                    self.nominal.model.evaluate(meas.q[:3], meas.v)
                if kind == "evaluate_nan":
                    self.nominal.model.evaluate(np.full(meas.q.size, np.nan), meas.v)
            return super().update(meas, ref)

    return Faulty()


@pytest.mark.parametrize("kind", ["broken_str", "recursion", "evaluate_list", "evaluate_length",
                                  "evaluate_nan"])
def test_a_user_fault_is_one_message_with_the_data_saved(tmp_path, kind):
    """A fault of the controller's code, whatever its exception does (a __str__ that raises, a
    deep recursion, evaluate() given a list, a wrong length or NaN): one short message naming
    the controller, each of the user's frames once, the run folder saved; the same fault on
    both engines."""
    from mobman_pin.exceptions import ControllerFaultError
    from mobman_pin.scenarios.runner import run_scenario

    faults = {}
    for engine in ENGINES:
        out = tmp_path / engine
        with pytest.raises(ControllerFaultError) as ei:
            run_scenario(paper(), out, controller=_faulty(kind), duration=0.02, progress=False,
                         engine=engine)
        e = ei.value
        assert e.saved_to == str(out) and (out / "summary.json").exists()
        text = str(e)
        assert text.startswith("controller 'faulty' failed at t = 0.005 s in update: ")
        assert len(text.splitlines()) <= 2 + 6 and "Traceback" not in text
        assert len(set(e.frames)) == len(e.frames)
        faults[engine] = (e.exc_type, e.exc_message, e.frames, e.time)
    if kind == "broken_str":
        assert faults["python"][:2] == ("_BrokenStr", "<str() of the _BrokenStr raised RuntimeError>")
    if kind == "recursion":
        exc_type, _, frames, _ = faults["python"]
        assert exc_type == "RecursionError"
        assert any(f.endswith("in deep (repeated: a recursion)") for f in frames), frames
    if kind.startswith("evaluate"):
        exc_type, message, _, _ = faults["python"]
        assert message.startswith("evaluate(q, v): q must ")
        assert exc_type == ("TypeError" if kind == "evaluate_list" else "ValueError")
        if kind == "evaluate_nan":
            assert "q[0] (base_x) = nan" in message
    if len(ENGINES) == 2:
        assert faults["python"] == faults["compiled"]


@pytest.mark.skipif(len(ENGINES) < 2, reason="needs the compiled engine")
def test_evaluate_checks_its_arguments_identically_on_both_engines():
    """ConstrainedModel.evaluate and the compiled engine's CompiledTermsModel.evaluate refuse
    a non-array, a wrong dtype, a wrong length and a non-finite entry with the same exception
    and message; an integer array is taken by both."""
    from mobman_pin.sim.compiled import CompiledTermsModel

    st = build(paper())
    cm = st.nominal.model
    core = _engine.load_core().ConstrainedModel(**_engine.compiled_model_kwargs(cm))
    ctm = CompiledTermsModel(cm, core)
    q, v = st.q0, st.v0
    bad = [(list(q), v), (tuple(q), v), (q, None), (q.astype(complex), v), (q > 0, v),
           (q[:3], v), (q, np.zeros((7, 1))), (np.where(np.arange(7) == 2, np.inf, q), v),
           (q, np.full(7, np.nan))]
    for args in bad:
        got = []
        for model in (cm, ctm):
            with pytest.raises((TypeError, ValueError)) as ei:
                model.evaluate(*args)
            got.append((type(ei.value), str(ei.value)))
        assert got[0] == got[1]
        assert got[0][1].startswith("evaluate(q, v): ")
    a, b = cm.evaluate(np.round(q).astype(int), v), ctm.evaluate(np.round(q).astype(int), v)
    np.testing.assert_allclose(a.M, b.M, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("controller", ["robust", "python"])
def test_a_non_finite_measurement_is_the_sensor_s_doing(tmp_path, controller):
    """A force sensor whose bias and noise overflow (1e308 each: inf with the default seed's
    first draw, 0.94) gives inf from a finite plant state: the run stops at once as the
    sensor's fault (not the controller's: it is not called with it), the data up to then
    saved, the same message on both engines; the shipped law runs in C++ on the compiled
    engine, a Python controller is called from it."""
    from mobman_pin.exceptions import SimulationDivergedError
    from mobman_pin.scenarios.runner import run_scenario

    sc = paper("\n[sensors.force]\nbias = 1e308\nnoise_std = 1e308\n")
    messages = {}
    for engine in ENGINES:
        ctrl = None if controller == "robust" else docs_controller_class()()
        out = tmp_path / engine
        with pytest.raises(SimulationDivergedError) as ei:
            run_scenario(sc, out, controller=ctrl, duration=0.02, progress=False, engine=engine)
        e = ei.value
        assert "force sensor gave a non-finite measurement lambda_h = " in e.signal
        assert "not the controller's" in e.signal and "[sensors.force]" in e.signal
        assert e.saved_to == str(out) and (out / "summary.json").exists()
        assert "controller" not in str(e).split(":")[0]
        messages[engine] = str(e).replace(str(out), "RUN")
    if len(ENGINES) == 2:
        assert messages["python"] == messages["compiled"]


# -- 2. the nominal model is the controller's own, and live ------------------------------------

class _Zero:
    """A mixin: zero volts, whatever the controller computed (its model cannot act)."""

    def update(self, meas, ref):
        from mobman_pin.control import VoltageOutput

        super().update(meas, ref)
        return VoltageOutput(np.zeros(self.nominal.n_motors))


def _changer(base, zero: bool):
    """A controller that changes its nominal model at every update (a body's mass and inertia,
    the armature, the motors) and records what evaluate() gave before and after."""

    class Changer(base):
        name = "changer"

        def reset(self, nominal, t0=0.0):
            super().reset(nominal, t0)
            self.seen = nominal
            self.records: list = []
            self.n = 0

        def update(self, meas, ref):
            cm = self.nominal.model
            self.n += 1
            before = cm.evaluate(meas.q, meas.v)
            mass, com, rot = cm.body_inertia("arm_joint2")
            cm.set_body_inertia("arm_joint2", mass=mass * 1.01, com=com + 0.001, inertia=rot * 1.02)
            cm.set_armature(np.full(4, 1e-3 * self.n))
            after = cm.evaluate(meas.q, meas.v)
            if self.n <= 3:
                self.records.append((meas.q, meas.v, before, after, cm.body_inertia("arm_joint2"),
                                     np.array(cm.model.armature)))
            return super().update(meas, ref)

    if zero:
        return type("ZeroChanger", (_Zero, Changer), {})
    return Changer


@pytest.mark.parametrize("engine", ENGINES)
def test_the_controller_s_model_shares_nothing_with_the_plant(engine):
    """Even when the caller hands the engine the plant's own model as the nominal one, the
    controller gets a model that shares no Robot, Pinocchio model or data with the plant; the
    scenario's set-up keeps them apart too."""
    from mobman_pin.control import NominalModel

    sc = paper()
    st = build(sc)
    assert not st.nominal.model.shares_with(st.plant.model)
    c = _changer(docs_controller_class(), zero=True)()
    s = sc.simulation
    st.reference.tabulate(s.dt_control, 100)
    shared = NominalModel(st.plant.model, st.nominal.motors)
    if engine == "python":
        simulate(st.plant, c, shared, st.reference, st.q0, st.v0, 0.005, progress=False)
    else:
        from mobman_pin.sim.compiled import simulate_compiled

        simulate_compiled(st.plant, c, shared, st.reference, st.q0, st.v0, 0.005, progress=False)
    got = c.seen.model
    assert got is not st.plant.model and not got.shares_with(st.plant.model)
    assert got.robot is not st.plant.model.robot
    assert all(getattr(x, "robot", None) is not st.plant.model.robot
               for x in (*got.contacts, got.wheels))


@pytest.mark.parametrize("engine", ENGINES)
def test_a_model_change_reaches_evaluate_and_never_the_plant(engine):
    """A controller that changes its nominal model at every update: evaluate() gives the terms
    of the changed model from the next call on (the Python model's terms at the same state, to
    1e-12 on the compiled engine), while the run is bit for bit the run of a controller that
    changes nothing (both drive zero volts), and the plant's model keeps its inertias."""
    from mobman_pin.model.projections import ConstrainedModel

    sc = paper()
    base = docs_controller_class()
    plain = run(sc, type("Plain", (_Zero, base), {})(), engine, 0.01)
    c = _changer(base, zero=True)()
    st = build(sc)
    before_plant = [st.plant.model.model.inertias[j].toDynamicParameters().copy()
                    for j in range(1, st.plant.model.model.njoints)]
    res = run(sc, c, engine, 0.01)
    assert_same_run(plain, res)
    assert len(c.records) == 3
    ref_model = build(sc).nominal.model
    for i, (q, v, before, after, (mass, com, rot), armature) in enumerate(c.records):
        assert not np.allclose(before.M, after.M)
        ref_model.set_body_inertia("arm_joint2", mass=mass, com=com, inertia=rot)
        ref_model.set_armature(armature[ref_model.robot.joint_indices(ref_model.robot.actuated_joints)])
        expect = ConstrainedModel.evaluate(ref_model, q, v)
        for name in ("M", "C", "G", "M1", "C1", "G1", "Cbar", "Z", "M_L", "C_L", "G_L"):
            np.testing.assert_allclose(getattr(after, name), getattr(expect, name), rtol=1e-12,
                                       atol=1e-12, err_msg=f"{name} after change {i + 1}")
    # the plant of a fresh set-up: the scenario's, whatever the controller did to its model
    st2 = build(sc)
    after_plant = [st2.plant.model.model.inertias[j].toDynamicParameters()
                   for j in range(1, st2.plant.model.model.njoints)]
    np.testing.assert_array_equal(np.array(before_plant), np.array(after_plant))


@pytest.mark.parametrize("engine", ENGINES)
def test_replaced_model_and_motors_are_what_evaluate_uses(engine):
    """NominalModel.replace_model (another model: the plant's heavier links) and set_motors
    (rotor inertias: the armature follows) take effect at the next evaluate() on both engines;
    later changes to the model handed over do not reach the controller's copy."""
    import dataclasses as dc

    from mobman_pin.control import Controller, VoltageOutput
    from mobman_pin.model.projections import ConstrainedModel

    heavy = paper("").replace(plant_true=paper().plant_true.replace(mass_scale=1.5))
    other = build(heavy).plant.model  # a ConstrainedModel with 1.5x masses

    class Replacer(Controller):
        name = "replacer"

        def update(self, meas, ref):
            nom = self.nominal
            if not hasattr(self, "got"):
                t0 = nom.model.evaluate(meas.q, meas.v)
                nom.replace_model(other)
                t1 = nom.model.evaluate(meas.q, meas.v)
                motors = dc.replace(nom.motors, J_m=np.full(4, 1e-5))
                nom.set_motors(motors)
                t2 = nom.model.evaluate(meas.q, meas.v)
                other.set_body_inertia("arm_joint1", mass=99.0)  # not the controller's copy
                t3 = nom.model.evaluate(meas.q, meas.v)
                self.got = (meas.q, meas.v, t0, t1, t2, t3, motors)
            return VoltageOutput(np.zeros(nom.n_motors))

    c = Replacer()
    run(paper(), c, engine, 0.002)
    q, v, t0, t1, t2, t3, motors = c.got
    fresh = build(heavy).plant.model
    np.testing.assert_allclose(t1.M, ConstrainedModel.evaluate(fresh, q, v).M, rtol=1e-12)
    assert not np.allclose(t0.M, t1.M)
    dM = np.diag(t2.M - t1.M)
    idx = fresh.robot.joint_indices(fresh.robot.actuated_joints)
    np.testing.assert_allclose(dM[idx], motors.armature, rtol=1e-9)
    np.testing.assert_array_equal(t3.M, t2.M)


# -- 4. Ctrl-C and the time limit reach into the controller's code -----------------------------

_SCRIPT = Path(sys.executable).with_name("mobman")
CLI = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "mobman_pin.cli"]
CLI_ENV = {**os.environ, "PYTHONUNBUFFERED": "1", "OPENBLAS_NUM_THREADS": "1"}

BLOCKING = '''
import os
import sys
import threading
import time

import numpy as np

from mobman_pin.control import Controller, CurrentLoop, VoltageOutput


def sign(what):
    """The line the tests wait for: the controller is about to block."""
    print(f"BLOCKED in {what}", file=sys.stderr, flush=True)


class Zero(Controller):
    def update(self, meas, ref):
        return VoltageOutput(np.zeros(self.nominal.n_motors))


class SleepsInUpdate(Zero):
    def update(self, meas, ref):
        if meas.t >= 0.01:
            sign("update")
            time.sleep(3600)
        return super().update(meas, ref)


class ReadsInUpdate(Zero):
    """A read from a device that never answers (a pipe nobody writes to)."""

    def update(self, meas, ref):
        if meas.t >= 0.01:
            r, self.w = os.pipe()
            sign("update")
            os.read(r, 1)
        return super().update(meas, ref)


class SwallowsInUpdate(Zero):
    """Catches everything, KeyboardInterrupt included, and keeps waiting."""

    def update(self, meas, ref):
        if meas.t >= 0.01:
            while True:
                try:
                    sign("update")
                    time.sleep(3600)
                except BaseException:
                    pass
        return super().update(meas, ref)


class SleepsInReset(Zero):
    def reset(self, nominal, t0=0.0):
        super().reset(nominal, t0)
        sign("reset")
        time.sleep(3600)


class _Loop(CurrentLoop):
    """Zero volts, as a loop of its own that blocks after some steps in ``where``."""

    def __init__(self, m, where):
        super().__init__()
        self.m, self.where, self.calls = m, where, 0

    def _maybe_block(self, where):
        self.calls += 1
        if where == self.where and self.calls > 40:
            sign(where)
            time.sleep(3600)

    def voltage(self, I):
        self._maybe_block("voltage")
        return np.zeros(self.m)

    def implicit_step(self, I, emf, motors, h):
        self._maybe_block("implicit_step")
        La_h = motors.L_a / h
        return (-emf + La_h * I) / (La_h + motors.R_a)


class SleepsInImplicitStep(Zero):
    def update(self, meas, ref):
        if not hasattr(self, "loop"):
            self.loop = _Loop(self.nominal.n_motors, "implicit_step")
        return self.loop


class SleepsInVoltage(Zero):
    def update(self, meas, ref):
        if not hasattr(self, "loop"):
            self.loop = _Loop(self.nominal.n_motors, "voltage")
        return self.loop


class LeavesAThread(Zero):
    def reset(self, nominal, t0=0.0):
        super().reset(nominal, t0)
        threading.Thread(target=time.sleep, args=(3600,), name="device-poller").start()
'''


def _blocking_folder(tmp_path: Path, name: str, engine: str, extra: str = "",
                     duration: float = 1.0) -> Path:
    """A folder with the blocking controllers (ctrl.py) and the paper scenario naming one."""
    import re

    folder = tmp_path / "proj"
    folder.mkdir(exist_ok=True)
    (folder / "ctrl.py").write_text(BLOCKING)
    text = (ROOT / "scenarios" / "paper.toml").read_text(encoding="utf-8")
    start, end = text.index("[controller]"), text.index("[plant.true]")
    text = text[:start] + f'[controller]\nname = "ctrl.py:{name}"\n{extra}\n' + text[end:]
    text = re.sub(r"(?m)^duration = .*$", f"duration = {duration}", text)
    text = re.sub(r"(?m)^engine = .*$", "", text)
    text = text.replace("[simulation]\n", f'[simulation]\nengine = "{engine}"\n', 1)
    path = folder / "scenario.toml"
    path.write_text(text)
    return path


def _latency_bound() -> float:
    """The issue's 1 s, with room for a loaded machine (two cores shared by many jobs)."""
    load = os.getloadavg()[0]
    return 1.0 if load < 2.0 else 1.0 + 2.0 * load


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("name", ["SleepsInUpdate", "ReadsInUpdate", "SleepsInImplicitStep",
                                  "SleepsInVoltage"])
def test_ctrl_c_inside_the_controller_s_code_stops_the_run(tmp_path, spawn, engine, name):
    """Ctrl-C while the controller's code blocks (a sleep, a read that never returns, inside
    its update or its own current loop's implicit_step or voltage): the command exits 130
    within the bound (1 s on a quiet machine), one line, the data up to then saved."""
    import json

    sc = _blocking_folder(tmp_path, name, engine)
    out = tmp_path / "run"
    child = spawn([*CLI, "simulate", str(sc), "--out", str(out)], cwd=tmp_path, env=CLI_ENV)
    child.wait_for(r"^BLOCKED in ")
    t0 = time.monotonic()
    child.interrupt()
    code, _, err = child.finish()
    took = time.monotonic() - t0
    assert code == 130, child.describe()
    assert "Traceback" not in err and "interrupted (Ctrl-C) at t = " in err, child.describe()
    assert took < _latency_bound(), (took, os.getloadavg())
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["info"]["engine"] == engine
    from mobman_pin import results

    run_ = results.load(out)
    assert run_["t"].size >= 1 and run_["t"][-1] <= 0.5 and np.isfinite(run_["q"]).all()
    print(f"{engine} {name}: exit {took:.2f} s after SIGINT (load {os.getloadavg()[0]:.1f})")


@pytest.mark.parametrize("engine", ENGINES)
def test_ctrl_c_in_a_reset_that_blocks(tmp_path, spawn, engine):
    """Ctrl-C while the controller's reset blocks: exit 130 within the bound, one line."""
    sc = _blocking_folder(tmp_path, "SleepsInReset", engine)
    child = spawn([*CLI, "simulate", str(sc), "--out", str(tmp_path / "run")], cwd=tmp_path,
                  env=CLI_ENV)
    child.wait_for(r"^BLOCKED in reset")
    t0 = time.monotonic()
    child.interrupt()
    code, _, err = child.finish()
    assert code == 130 and "Traceback" not in err and "interrupted (Ctrl-C)" in err, \
        child.describe()
    assert time.monotonic() - t0 < _latency_bound()


@pytest.mark.parametrize("engine", ENGINES)
def test_ctrl_c_caught_by_the_controller_still_ends_the_command(tmp_path, spawn, engine):
    """A controller that catches the KeyboardInterrupt and keeps blocking cannot hold the
    command: it exits 130 about USER_CODE_GRACE_S (1 s) after Ctrl-C, saying why."""
    from mobman_pin.sim.faults import USER_CODE_GRACE_S

    sc = _blocking_folder(tmp_path, "SwallowsInUpdate", engine)
    child = spawn([*CLI, "simulate", str(sc), "--out", str(tmp_path / "run")], cwd=tmp_path,
                  env=CLI_ENV)
    child.wait_for(r"^BLOCKED in update")
    t0 = time.monotonic()
    child.interrupt()
    code, _, err = child.finish()
    took = time.monotonic() - t0
    assert code == 130, child.describe()
    assert "caught the interrupt (KeyboardInterrupt)" in err and "Traceback" not in err
    assert USER_CODE_GRACE_S - 0.05 <= took < USER_CODE_GRACE_S + _latency_bound()


@pytest.mark.parametrize("engine", ENGINES)
def test_a_thread_left_by_the_controller_does_not_keep_the_command_alive(tmp_path, spawn,
                                                                          engine):
    """A controller that starts a non-daemon thread (blocked for an hour): the run ends, the
    summary is written, and the command exits 0 at once, naming the thread it did not wait
    for."""
    sc = _blocking_folder(tmp_path, "LeavesAThread", engine, duration=0.05)
    p = spawn.run([*CLI, "simulate", str(sc), "--out", str(tmp_path / "run"), "--quiet"],
                  cwd=tmp_path, env=CLI_ENV, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "1 thread(s) started by user code are still running ('device-poller')" in p.stderr
    assert (tmp_path / "run" / "summary.json").exists()


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("name, where", [("SleepsInReset", "reset"),
                                         ("SleepsInImplicitStep", "implicit_step"),
                                         ("SleepsInVoltage", "voltage")])
def test_update_limit_covers_every_call_into_the_controller(tmp_path, engine, name, where):
    """[controller] update_limit_s stops a reset, a current loop's implicit_step or voltage of
    the controller's own that blocks, as a TimeoutError fault naming the call, on both engines
    (in the main thread: SIGALRM interrupts it)."""
    import threading

    from mobman_pin.exceptions import ControllerFaultError
    from mobman_pin.scenarios import load_scenario
    from mobman_pin.scenarios.runner import run_scenario

    assert threading.current_thread() is threading.main_thread()
    sc = load_scenario(_blocking_folder(tmp_path, name, engine, "update_limit_s = 0.3"))
    t0 = time.monotonic()
    with pytest.raises(ControllerFaultError) as ei:
        run_scenario(sc, tmp_path / "run", progress=False, duration=0.1)
    assert time.monotonic() - t0 < 30.0
    e = ei.value
    assert e.exc_type == "TimeoutError" and e.where == where, str(e)
    assert "did not return within [controller] update_limit_s = 0.3 s" in e.exc_message


# -- 7. campaigns know the code they ran -------------------------------------------------------

CAMPAIGN_CONTROLLER = '''
import numpy as np

from mobman_pin.control import Controller, VoltageOutput


class Hold(Controller):
    """Zero volts (version {version})."""

    def __init__(self, **gains):
        self.gains = gains

    def update(self, meas, ref):
        return VoltageOutput(np.zeros(self.nominal.n_motors))
'''


def test_resume_after_a_listed_controller_file_changed_is_refused(tmp_path):
    """Every controller file a campaign runs is hashed into its identity: a --resume after a
    file listed in controllers changed is refused naming the file (its rows ran the old
    code); unchanged, the resume goes on (every run done already); a built-in controller needs
    no file; a listed controller left out of a resumption keeps its hash for the next one."""
    pytest.importorskip("distributed")
    from mobman_pin.campaigns.run import run_campaign
    from mobman_pin.exceptions import CampaignError

    (tmp_path / "mine.py").write_text(CAMPAIGN_CONTROLLER.format(version=1))
    (tmp_path / "sc.toml").write_text((ROOT / "scenarios" / "paper.toml").read_text())
    text = ('name = "code"\nscenario = "sc.toml"\ncontrollers = ["mine.py:Hold", "robust"]\n'
            'samples = 1\n[run]\nduration = 0.01\nengine = "{engine}"\n')
    engine = ENGINES[-1]
    cfile = tmp_path / "c.toml"
    cfile.write_text(text.format(engine=engine))
    out = tmp_path / "out"
    res = run_campaign(cfile, out, workers=1, progress=False, report=False, log=None)
    assert res.n_ran == 2
    meta = __import__("json").loads((out / "campaign.json").read_text())
    assert set(meta["controller_files"]) == {"mine.py:Hold"}
    assert meta["controller_files"]["mine.py:Hold"]["path"] == str(tmp_path / "mine.py")
    # unchanged: resumes (nothing to run)
    res = run_campaign(cfile, out, resume=True, progress=False, report=False, log=None)
    assert (res.n_done_before, res.n_ran) == (2, 0)
    # the listed controller's file edited: refused, naming it
    (tmp_path / "mine.py").write_text(CAMPAIGN_CONTROLLER.format(version=2))
    with pytest.raises(CampaignError) as ei:
        run_campaign(cfile, out, resume=True, progress=False, report=False, log=None)
    msg = str(ei.value)
    assert "cannot resume" in msg and str(tmp_path / "mine.py") in msg and "'mine.py:Hold'" in msg
    # left out of controllers, the others resume; listed again later, the hash still counts
    cfile.write_text(text.format(engine=engine).replace('"mine.py:Hold", ', ""))
    res = run_campaign(cfile, out, resume=True, progress=False, report=False, log=None)
    assert res.n_ran == 0
    cfile.write_text(text.format(engine=engine))
    with pytest.raises(CampaignError, match="mine.py"):
        run_campaign(cfile, out, resume=True, progress=False, report=False, log=None)
    # the old code back: resumes
    (tmp_path / "mine.py").write_text(CAMPAIGN_CONTROLLER.format(version=1))
    res = run_campaign(cfile, out, resume=True, progress=False, report=False, log=None)
    assert (res.n_done_before, res.n_ran) == (2, 0)


def test_resume_after_the_base_scenario_s_controller_file_changed_names_it(tmp_path):
    """The base scenario's own controller file (hashed with its URDF and SRDF): a --resume
    after it changed is refused naming the file, not a key."""
    pytest.importorskip("distributed")
    import re

    from mobman_pin.campaigns.run import run_campaign
    from mobman_pin.exceptions import CampaignError

    (tmp_path / "mine.py").write_text(CAMPAIGN_CONTROLLER.format(version=1))
    text = (ROOT / "scenarios" / "paper.toml").read_text()
    start, end = text.index("[controller]"), text.index("[plant.true]")
    text = text[:start] + '[controller]\nname = "mine.py:Hold"\n\n' + text[end:]
    (tmp_path / "sc.toml").write_text(re.sub(r"(?m)^engine = .*$", "", text))
    cfile = tmp_path / "c.toml"
    cfile.write_text('name = "own"\nscenario = "sc.toml"\nsamples = 1\n[run]\nduration = 0.01\n'
                     f'engine = "{ENGINES[-1]}"\n')
    out = tmp_path / "out"
    run_campaign(cfile, out, workers=1, progress=False, report=False, log=None)
    (tmp_path / "mine.py").write_text(CAMPAIGN_CONTROLLER.format(version=2))
    with pytest.raises(CampaignError) as ei:
        run_campaign(cfile, out, resume=True, progress=False, report=False, log=None)
    assert "cannot resume" in str(ei.value) and "mine.py" in str(ei.value)
