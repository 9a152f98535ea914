"""The controller boundary is sealed (issue 30), on both engines.

* What a controller receives is its own: the Measurement, the Reference and the ModelTerms are
  read-only arrays that the engine never writes again (a controller that scribbles into every
  one of them, or keeps them across steps, changes nothing in the run).
"""

from __future__ import annotations

import dataclasses
import math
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
