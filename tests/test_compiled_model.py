"""The compiled model core (mobman_pin._core.ConstrainedModel) against the Python reference.

On the paper, ur5, panda and tiago scenarios (their contact frame, plane and partition), at
random consistent states: every term equals ConstrainedModel.evaluate to 1e-10 of its norm; the
KKT solve equals forward_dynamics; the projection equals PlantStep.project and the
M-weighted least-change formula; acceleration_change equals Plant.acceleration_change and the
KKT difference. Invariants and finite differences are checked on the C++ terms alone. The
per-step functions are shown not to allocate (malloc counted through LD_PRELOAD), singular
partitions raise the Python exception, and a pin-version mismatch gives one warning, no crash.
"""

from __future__ import annotations

import ctypes  # noqa: F401  (used in the allocation probe's subprocess code)
import os
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import _malloc_counter  # tests/ is on sys.path (pytest's rootdir-less import)
import numpy as np
import pytest

from mobman_pin.exceptions import SingularPartitionError
from mobman_pin.model.constraints import PlaneContact
from mobman_pin.model.initial import consistent_initial_state
from mobman_pin.model.projections import ConstrainedModel
from mobman_pin.plant.plant import Plant
from mobman_pin.robot.chains import load_scenario_robot
from mobman_pin.scenarios import load_scenario
from mobman_pin.sim import _engine

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = ["paper", "ur5", "panda", "tiago"]
TERMS = ["q", "v", "M", "C", "G", "A", "Adot", "h", "J", "Jdot", "H", "Hdot", "J1", "J1dot", "L",
         "Ldot", "M1", "C1", "G1", "B1", "Cbar", "Z", "eta_dot", "zeta_dot", "M_L", "C_L", "G_L"]
RTOL = 1e-10

if _engine.load_core() is None:
    if os.environ.get("CI"):
        raise RuntimeError(f"CI must build the compiled engine: {_engine.unavailable_reason()}")
    pytest.skip(f"compiled engine unavailable: {_engine.unavailable_reason()}",
                allow_module_level=True)

_cache: dict[str, tuple] = {}


def setup(name: str):
    """(Python ConstrainedModel, compiled model, motors) of a shipped scenario's true plant."""
    if name not in _cache:
        sc = load_scenario(ROOT / "scenarios" / f"{name}.toml")
        robot = load_scenario_robot(sc, warn=False)
        c = sc.contact
        model = ConstrainedModel(robot, PlaneContact(robot, c.frame, c.normal, c.offset, c.point),
                                 independent=list(sc.coordinates.independent) or None,
                                 dependent=list(sc.coordinates.dependent) or None)
        motors = sc.plant_true.motors.parameters(len(robot.actuated_joints))
        _cache[name] = (model, _engine.compiled_model(model), motors, sc)
    return _cache[name]


def consistent_states(model: ConstrainedModel, rng: np.random.Generator, count: int = 3):
    """Random (q, v) with h(q) = 0, A v = 0, J v = 0, near the scenario's start."""
    out = []
    robot = model.robot
    while len(out) < count:
        q = robot.q_home + rng.uniform(-0.3, 0.3, robot.nq)
        q[robot.joint_index("base_theta")] = rng.uniform(-0.6, 0.6)
        try:
            q0, _ = consistent_initial_state(model, q)
        except Exception:  # an unreachable random draw: draw again
            continue
        zd = rng.uniform(-0.5, 0.5, model.p - model.k)
        out.append((q0, model.velocity_from_zeta(q0, zd)))
    return out


def rel_err(x: np.ndarray, y: np.ndarray) -> float:
    x, y = np.asarray(x, float), np.asarray(y, float)
    assert x.shape == y.shape
    if y.size == 0:
        return 0.0
    return float(np.linalg.norm(x - y) / max(np.linalg.norm(y), 1e-12))


@pytest.fixture(params=ROBOTS)
def robot_name(request):
    return request.param


def test_model_travels_through_serialization(robot_name):
    """C++ reads the model Python built: serialized again, it is the same text."""
    from mobman_pin import _core

    model = setup(robot_name)[0].model
    text = model.saveToString()
    assert _core.model_roundtrip(text) == text


def test_every_term_matches_python(robot_name):
    model, cm, _, _ = setup(robot_name)
    rng = np.random.default_rng(11)
    states = consistent_states(model, rng)
    # also an arbitrary state off both manifolds: the terms are defined there too
    q, v = states[0]
    states.append((q + rng.normal(0, 0.02, q.size), rng.uniform(-1, 1, v.size)))
    for q, v in states:
        t = model.evaluate(q, v)
        d = cm.evaluate(q, v)
        assert set(d) == set(TERMS)
        for name in TERMS:
            err = rel_err(d[name], getattr(t, name))
            assert err <= RTOL, f"{robot_name}: {name} differs by {err:.2e} of its norm"


@pytest.mark.parametrize("k", [0, 2])
def test_no_contact_and_two_contacts_match_python(k):
    """k = 0 (wheels only: L = I, empty J, Z) and k = 2 (the UR5 tool on two planes, the LU
    path of the contact partition) at arbitrary states."""
    model = setup("ur5")[0]
    robot = model.robot
    c = model.contacts[0]
    contacts = [] if k == 0 else [
        c, PlaneContact(robot, c.frame, (1.0, 0.0, 0.0), 0.3, (0.0, 0.0, 0.05))]
    dependent = None if k == 0 else ["shoulder_lift_joint", "elbow_joint"]
    pm = ConstrainedModel(robot, contacts, independent=model.independent, dependent=dependent)
    cm = _engine.compiled_model(pm)
    assert cm.k == k
    rng = np.random.default_rng(21)
    (q0, _), = consistent_states(model, rng, 1)
    for _ in range(3):
        q = q0 + rng.normal(0, 0.05, q0.size)
        v = rng.uniform(-1, 1, q0.size)
        t, d = pm.evaluate(q, v), cm.evaluate(q, v)
        for name in TERMS:
            err = rel_err(d[name], getattr(t, name))
            assert err <= RTOL, f"k = {k}: {name} differs by {err:.2e} of its norm"
        tau = rng.normal(0, 2.0, cm.m)
        ref = pm.forward_dynamics(q, v, tau, baumgarte=15.0)
        got = cm.kkt(q, v, tau, None, 15.0)
        for name in ("qdd", "lambda_n", "lambda_h"):
            assert rel_err(got[name], getattr(ref, name)) <= RTOL, name


def test_invariants_in_cpp(robot_name):
    """A H = 0, J1 L = 0, A Hdot + Adot H = 0, J1 Ldot + J1dot L = 0, Z J1^T = I."""
    model, cm, _, _ = setup(robot_name)
    for q, v in consistent_states(model, np.random.default_rng(12)):
        d = cm.evaluate(q, v)
        sH = np.linalg.norm(d["A"]) * np.linalg.norm(d["H"])
        assert np.abs(d["A"] @ d["H"]).max() < 1e-12 * sH
        assert np.abs(d["J1"] @ d["L"]).max() < 1e-12 * np.linalg.norm(d["J1"]) * np.linalg.norm(d["L"])
        assert np.abs(d["A"] @ d["Hdot"] + d["Adot"] @ d["H"]).max() < 1e-11 * (1 + sH)
        assert np.abs(d["J1"] @ d["Ldot"] + d["J1dot"] @ d["L"]).max() < 1e-11 * (
            1 + np.linalg.norm(d["J1dot"]) * np.linalg.norm(d["L"]))
        assert np.allclose(d["Z"] @ d["J1"].T, np.eye(model.k), atol=1e-11)
        assert np.allclose(d["M"], d["M"].T, atol=0)
        assert np.allclose(d["M_L"], d["L"].T @ d["M1"] @ d["L"], rtol=1e-12, atol=1e-12)
        # on both manifolds: A v = 0, J v = 0 and v = H L zeta_dot
        assert np.abs(d["A"] @ v).max() < 1e-12 and np.abs(d["J"] @ v).max() < 1e-12
        assert np.allclose(d["H"] @ d["L"] @ d["zeta_dot"], v, atol=1e-12)


def test_time_derivatives_by_finite_differences(robot_name):
    """Adot, Jdot, Hdot, Ldot from C++ are the derivatives of A, J, H, L along v."""
    model, cm, _, _ = setup(robot_name)
    (q, v), = consistent_states(model, np.random.default_rng(13), 1)
    eps = 1e-6
    d0 = cm.evaluate(q, v)
    dp = cm.evaluate(q + eps * v, v)
    dm = cm.evaluate(q - eps * v, v)
    for name, dname in (("A", "Adot"), ("J", "Jdot"), ("H", "Hdot"), ("L", "Ldot")):
        fd = (dp[name] - dm[name]) / (2 * eps)
        assert np.abs(fd - d0[dname]).max() < 1e-6 * (1 + np.abs(d0[dname]).max()), name


def test_kkt_matches_forward_dynamics(robot_name):
    model, cm, _, sc = setup(robot_name)
    rng = np.random.default_rng(14)
    a = sc.simulation.baumgarte_alpha
    for q, v in consistent_states(model, rng):
        # off the manifolds too, so that the Baumgarte terms act
        q = q + rng.normal(0, 1e-3, q.size)
        v = v + rng.normal(0, 1e-2, v.size)
        tau = rng.normal(0, 2.0, cm.m)
        dist = rng.normal(0, 1.0, model.n)
        for d, gain in ((None, 0.0), (dist, a)):
            ref = model.forward_dynamics(q, v, tau, disturbance=d, baumgarte=gain)
            got = cm.kkt(q, v, tau, d, gain)
            for name in ("qdd", "lambda_n", "lambda_h"):
                err = rel_err(got[name], getattr(ref, name))
                assert err <= RTOL, f"{robot_name}: {name} differs by {err:.2e}"
            # the constraint rows of the KKT system hold
            t = model.evaluate(q, v)
            assert np.allclose(t.A @ got["qdd"] + t.Adot @ v, -gain * t.A @ v,
                               atol=1e-9 * (1 + np.abs(got["qdd"]).max()))


def test_projection_matches_plant_and_least_change(robot_name):
    model, cm, motors, sc = setup(robot_name)
    plant = Plant(model, motors, None, sc.simulation.baumgarte_alpha)
    rng = np.random.default_rng(15)
    for q, v in consistent_states(model, rng):
        v_off = v + rng.normal(0, 1e-3, v.size)
        I = rng.normal(0, 1.0, cm.m)
        fd = plant.step(q, v_off, I, 0.0, project=False)
        ref = fd.project(v_off)
        got_kkt = cm.kkt(q, v_off, plant.motors.G_r * plant.motors.K_N * I, None,
                         plant.baumgarte)
        assert rel_err(got_kkt["qdd"], fd.qdd) <= RTOL
        got = cm.project(v_off)
        assert rel_err(got, ref) <= RTOL
        # independently: dv = -M^-1 Ab^T (Ab M^-1 Ab^T)^-1 Ab v, the M-weighted least change
        t = model.evaluate(q, v_off)
        Ab = np.vstack([t.A, t.J])
        MiAt = np.linalg.solve(t.M, Ab.T)
        dv = -MiAt @ np.linalg.solve(Ab @ MiAt, Ab @ v_off)
        assert np.allclose(got, v_off + dv, rtol=1e-9, atol=1e-12)
        assert np.abs(Ab @ got).max() < 1e-12 * (1 + np.abs(v_off).max())


def test_acceleration_change_matches_plant_and_linearity(robot_name):
    model, cm, motors, sc = setup(robot_name)
    plant = Plant(model, motors, None, sc.simulation.baumgarte_alpha)
    rng = np.random.default_rng(16)
    (q, v), = consistent_states(model, rng, 1)
    I = rng.normal(0, 1.0, cm.m)
    dI = rng.normal(0, 0.5, cm.m)
    gain = plant.motors.G_r * plant.motors.K_N
    ref = plant.step(q, v, I, 0.0, project=False).acceleration_change(dI)
    base = cm.kkt(q, v, gain * I, None, plant.baumgarte)["qdd"]
    got = cm.acceleration_change(gain * dI)
    assert rel_err(got, ref) <= RTOL
    moved = cm.kkt(q, v, gain * (I + dI), None, plant.baumgarte)["qdd"]
    assert np.allclose(base + got, moved, rtol=1e-10, atol=1e-10 * np.abs(moved).max())


def test_contact_position_and_residual(robot_name):
    model, cm, _, _ = setup(robot_name)
    (q, v), = consistent_states(model, np.random.default_rng(17), 1)
    cm.kkt(q, v, np.zeros(cm.m), None, 0.0)
    c = model.contacts[0]
    st = model.state(q, v, dynamics=False)
    assert np.allclose(cm.contact_position(0), c.position(st), atol=1e-14)
    assert abs(float(c.normal @ cm.contact_position(0)) - c.offset) < 1e-11


def test_bad_inputs_raise_clear_errors():
    model, cm, _, _ = setup("paper")
    with pytest.raises(ValueError, match="q and v must have nv = 7"):
        cm.evaluate(np.zeros(3), np.zeros(7))
    with pytest.raises(ValueError, match="tau must have m = "):
        cm.kkt(np.zeros(7), np.zeros(7), np.zeros(99), None, 0.0)
    fresh = _engine.compiled_model(model)
    with pytest.raises(RuntimeError, match="needs a kkt"):
        fresh.project(np.zeros(7))
    from mobman_pin import _core

    with pytest.raises(RuntimeError, match="cannot read the serialized Pinocchio model"):
        _core.ConstrainedModel(model="not a model", wheel_joint_ids=[1, 2], wheel_radius=0.1,
                               wheel_rows=[0, 1, 2], theta_index=2, contacts=[],
                               independent=[0, 1, 2, 3], wheel_dependent=[4, 5, 6], dependent=[],
                               motion=[0, 1, 2, 3], B=np.zeros((7, 4)))


def test_singular_wheel_partition_raises_like_python():
    """Paper: base_x is wheel-dependent; heading the base along y (theta = 90 deg) makes it
    unsolvable: both raise SingularPartitionError naming the wheel-dependent coordinates."""
    model, cm, _, _ = setup("paper")
    q = model.robot.q_home.copy()
    q[model.robot.joint_index("base_theta")] = np.pi / 2
    v = np.zeros(model.n)
    with pytest.raises(SingularPartitionError) as py_err:
        model.evaluate(q, v)
    with pytest.raises(SingularPartitionError) as c_err:
        cm.evaluate(q, v)
    assert c_err.value.what == py_err.value.what == "wheel partition"
    assert c_err.value.coordinates == py_err.value.coordinates == model.wheel_dependent
    assert "Choose other independent coordinates" in str(c_err.value)


@pytest.mark.parametrize("name, dependent", [("paper", "arm_joint1"), ("ur5", "wrist_3_joint")])
def test_singular_contact_partition_raises_like_python(name, dependent):
    """A dependent joint that cannot move the contact along the normal (the paper arm's
    vertical first joint; the UR5 wrist's last joint, whose axis holds tool0): both raise
    SingularPartitionError for the contact block."""
    model = setup(name)[0]
    (q, v), = consistent_states(model, np.random.default_rng(18), 1)
    bad = ConstrainedModel(model.robot, model.contacts, independent=model.independent,
                           dependent=[dependent])
    cs = _engine.compiled_model(bad)
    with pytest.raises(SingularPartitionError) as py_err:
        bad.evaluate(q, v)
    with pytest.raises(SingularPartitionError) as c_err:
        cs.evaluate(q, v)
    assert c_err.value.what == py_err.value.what == "contact partition"
    assert c_err.value.coordinates == py_err.value.coordinates == [dependent]
    assert c_err.value.condition > bad.max_condition and py_err.value.condition > bad.max_condition
    assert "name another arm joint as dependent" in str(c_err.value)


def test_unsupported_models_are_refused_with_the_reason():
    from mobman_pin.exceptions import ConstraintError
    from mobman_pin.model.constraints import FunctionConstraint

    model = setup("paper")[0]
    fc = ConstrainedModel(model.robot, FunctionConstraint(lambda q: q[3:4] - 0.1, 1),
                          independent=model.independent, dependent=["arm_joint1"])
    assert "FunctionConstraint" in _engine.unsupported_reason(fc)
    with pytest.raises(ConstraintError, match="FunctionConstraint.*python engine"):
        _engine.compiled_model(fc)
    assert _engine.unsupported_reason(model) is None


_PROBE = r"""
import ctypes, sys
import numpy as np
sys.path.insert(0, {tests!r})
import test_compiled_model as t
count = ctypes.CDLL(None).mobman_malloc_count
count.restype = ctypes.c_long
for name in {robots!r}:
    model, cm, motors, sc = t.setup(name)
    (q, v), = t.consistent_states(model, np.random.default_rng(19), 1)
    tau = np.full(cm.m, 0.3)
    for kind in ("evaluate", "kkt", "kkt_step", "pinocchio_evaluate"):
        per = []
        for n in (10, 1010, 10, 1010):
            c0 = count(); cm.time_calls(kind, q, v, tau, 20.0, n); per.append(count() - c0)
        extra = min(per[1], per[3]) - max(per[0], per[2])
        print(name, kind, extra, per)
"""


@pytest.mark.skipif(_malloc_counter.CC is None,
                    reason="needs a C compiler for the malloc counter")
def test_per_step_functions_do_not_allocate(tmp_path):
    """1000 more calls of evaluate / kkt+project+acceleration_change (looped in C++) make no
    more malloc calls: the workspace is allocated by the constructor (malloc is counted by an
    LD_PRELOAD shim, so Pinocchio's own calls are counted too)."""
    lib = _malloc_counter.build(tmp_path)
    code = _PROBE.format(tests=str(ROOT / "tests"), robots=ROBOTS)
    env = dict(os.environ, LD_PRELOAD=str(lib), OPENBLAS_NUM_THREADS="1")
    p = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env, cwd=ROOT,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    lines = [ln.split() for ln in p.stdout.splitlines() if ln.strip()]
    assert len(lines) == 4 * len(ROBOTS), p.stdout
    for name, kind, extra, *_ in lines:
        assert int(extra) <= 0, f"{name} {kind}: {extra} more allocations over 1000 more calls"


def test_pin_mismatch_gives_one_warning_and_no_crash(monkeypatch):
    from mobman_pin import _build_info

    model = setup("paper")[0]
    monkeypatch.setattr(_build_info, "PINOCCHIO_VERSION", "0.0.1")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert _engine.load_core(reload=True) is None
        assert not _engine.available()  # no second warning
        assert _engine.load_core() is None
    ours = [w for w in caught if issubclass(w.category, _engine.CompiledEngineWarning)]
    assert len(ours) == 1, [str(w.message) for w in caught]
    msg = str(ours[0].message)
    assert "\n" not in msg and "built against pin 0.0.1" in msg and "python engine" in msg
    assert "pin 0.0.1" in _engine.unavailable_reason()
    with pytest.raises(_engine.CompiledEngineUnavailableError, match="built against pin 0.0.1"):
        _engine.compiled_model(model)
    monkeypatch.undo()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert _engine.load_core(reload=True) is not None
    assert _engine.available() and _engine.unavailable_reason() is None


def test_missing_extension_gives_one_warning(monkeypatch):
    """Installed without a compiler: no _build_info, no _core."""
    monkeypatch.setitem(sys.modules, "mobman_pin._build_info", None)  # import raises ImportError
    with pytest.warns(_engine.CompiledEngineWarning, match="not built") as rec:
        assert _engine.load_core(reload=True) is None
        assert _engine.load_core() is None
    assert len(rec) == 1
    monkeypatch.undo()
    assert _engine.load_core(reload=True) is not None


def test_world_frame_bias_terms_match_pinocchio(robot_name):
    """The compiled step's nle = C v + G (a Newton-Euler pass in the world frame on crba's
    kinematics) equals pinocchio.nonLinearEffects, and its Adot v, Jdot v equal the Python
    model's (pinocchio's Jacobian time variations), to 1e-12 of their scale, at random states
    off the constraint manifolds."""
    import pinocchio as pin

    model, cm, _, _ = setup(robot_name)
    pm = model.robot.model
    data = pm.createData()
    rng = np.random.default_rng(21)
    for _ in range(4):
        q = model.robot.q_home + rng.uniform(-0.5, 0.5, model.n)
        v = rng.uniform(-1.5, 1.5, model.n)
        got = cm.kkt(q, v, np.zeros(cm.m))
        nle = pin.nonLinearEffects(pm, data, q, v)
        assert rel_err(got["nle"], nle) <= 1e-12, robot_name
        t = model.evaluate(q, v)
        assert rel_err(got["Adv"], t.Adot @ v) <= 1e-12, robot_name
        assert rel_err(got["Jdv"], t.Jdot @ v) <= 1e-12, robot_name
