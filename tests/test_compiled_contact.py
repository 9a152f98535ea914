"""The compiled contact model (mobman_pin._core.ContactStepper, src/mobman/contact.hpp) against the
Python reference (mobman_pin.plant.contact.ContactStepper).

Both steppers are driven with the same states: a python-engine run of a unilateral scenario with
Coulomb and viscous friction whose ContactStepper is replaced by a subclass that, at every
step() and predict() the loop makes, calls the C++ stepper with the same (q, v, tau = G_r K_N I,
d(t), baumgarte, t, project) and records both results, their acceleration changes for a random
current change, and a predict() at the step's Euler predictor state. The runs separate, re-touch
(an inelastic impact that moves q) and, on the ur5, separate again at the very impact step.
Every quantity agrees to 1e-10 of its scale over the run (in practice ~1e-14); the contact state,
the switch flags and the event records agree. acceleration_change is also checked against a
finite difference of the C++ step, the frictional equations of motion against the Python model's
terms, the new ConstrainedModel functions against projections.py, Painleve's case against the
Python exception, and the per-step functions are shown not to allocate.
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

from mobman_pin.exceptions import ContactProblemError, MobmanWarning, SimulationDivergedError
from mobman_pin.plant import contact as pc
from mobman_pin.scenarios import parse_scenario
from mobman_pin.scenarios.runner import build, run_scenario
from mobman_pin.sim import _engine

ROOT = Path(__file__).resolve().parents[1]
RTOL = 1e-10
FRICTION = "friction = { mu = 0.3, viscous = 0.5, v_eps = 1e-2 }\n"

core = _engine.load_core()
if core is None:
    if os.environ.get("CI"):
        raise RuntimeError(f"CI must build the compiled engine: {_engine.unavailable_reason()}")
    pytest.skip(f"compiled engine unavailable: {_engine.unavailable_reason()}",
                allow_module_level=True)


# -- the scenarios ---------------------------------------------------------------------------------

def paper_text(contact: str, lift: float = 40.0, omega: float = 6 * 2 * np.pi) -> str:
    """The paper scenario with [contact] keys and a sine torque lift [N m] at omega [rad/s] on
    arm_joint2 that lifts the tool off (40 N m at 6 Hz: separation at 0.081 s, back at 0.33 s)."""
    text = (ROOT / "scenarios" / "paper.toml").read_text()
    text = text.replace("offset = 0.7        # [m]", "offset = 0.7\n" + contact)
    extra = f'    {{ joint = "arm_joint2", amplitude = {lift!r}, omega = {omega!r}, kind = "sin" }},\n'
    key = '    { joint = "base_y", amplitude = 0.1, omega = 1.0, kind = "cos" },\n'
    assert key in text
    return text.replace(key, key + (extra if lift else ""))


def ur5_text(contact: str, lift: float = 150.0) -> str:
    """The ur5 scenario with [contact] keys and a 2 Hz sine torque on the shoulder lift joint
    (150 N m: separation at 0.0635 s, impact and separation again at 0.064 s, impact at 0.146 s)."""
    text = (ROOT / "scenarios" / "ur5.toml").read_text()
    key = "offset = 0.45       # [m]"
    assert key in text
    text = text.replace(key, "offset = 0.45\n" + contact + "#")
    extra = (f'    {{ joint = "shoulder_lift_joint", amplitude = {lift!r}, omega = {4 * np.pi!r}, '
             'kind = "sin" },\n')
    key = '    { joint = "base_y", amplitude = 0.1, omega = 1.0, kind = "cos" },\n'
    assert key in text
    # the check of the drives along the reference is not what these tests are about: with the
    # friction of some cases the shoulder lift needs 1.10 x its rated current at t = 3.35 s
    text = text.replace("[simulation]\n", '[simulation]\nfeasibility = "off"\n', 1)
    return text.replace(key, key + extra)


SCENARIOS = {
    "paper": (lambda c: parse_scenario(paper_text(c), path=ROOT / "scenarios" / "paper.toml"), 0.35),
    "ur5": (lambda c: parse_scenario(ur5_text(c), path=ROOT / "scenarios" / "ur5.toml"), 0.2),
}


# -- the mirrored stepper --------------------------------------------------------------------------

def compiled_stepper(plant, cm=None):
    """A _core.ContactStepper with the plant's contact model (and its own compiled model)."""
    f = plant.contact.friction
    cm = cm if cm is not None else _engine.compiled_model(plant.model)
    return core.ContactStepper(cm, unilateral=plant.contact.unilateral,
                               mu=f.mu if f else 0.0, viscous=f.viscous if f else 0.0,
                               v_eps=f.v_eps if f else 1e-3)


_PyStepper = pc.ContactStepper  # the reference (the runs patch the module attribute)


class Mirrored(_PyStepper):
    """The Python stepper, with the C++ one called alongside on the same arguments."""

    instances: list[Mirrored] = []

    def __init__(self, plant):
        super().__init__(plant)
        self.c = compiled_stepper(plant)
        self.rng = np.random.default_rng(7)
        self.records: list[dict] = []
        self.errors: list[tuple[Exception, Exception]] = []
        Mirrored.instances.append(self)

    def _args(self, I, t):
        p = self.plant
        d = p.disturbance(t) if p.disturbance is not None else None
        return p.torque_per_current * I, d

    def _call(self, verb, q, v, I, t, project):
        tau, d = self._args(I, t)
        py_err = c_err = None
        s = c = None
        try:
            s = getattr(_PyStepper, verb)(self, q, v, I, t, project)
        except ContactProblemError as e:
            py_err = e
        try:
            c = getattr(self.c, verb)(q, v, tau, d, self.plant.baumgarte, t, project)
        except ContactProblemError as e:
            c_err = e
        if py_err is not None or c_err is not None:
            self.errors.append((py_err, c_err))
            raise py_err if py_err is not None else AssertionError(f"C++ only: {c_err}")
        # the acceleration change for a random current change, before any other kkt
        dI = self.rng.uniform(-1, 1, I.size)
        rec = {"verb": verb, "t": t, "py": s, "c": c, "dI": dI,
               "ac_py": s.acceleration_change(dI),
               "ac_c": self.c.acceleration_change(self.plant.torque_per_current * dI),
               "state": (np.array(q), np.array(v), np.array(I), project),
               "in_contact": (self.in_contact, self.c.in_contact)}
        if verb == "step":
            rec["switched"] = (self.switched, self.c.switched, c["switched"])
            rec["events"] = (len(self.events), len(self.c.events))
        self.records.append(rec)
        return s

    def step(self, q, v, I, t, project=True):
        s = self._call("step", q, v, I, t, project)
        # and a predict at the Euler predictor state (the loop's AB2 predicts at restarts only)
        dt = 5e-4
        self._call("predict", s.q + dt * s.v, s.v + dt * s.qdd, I, t + dt, False)
        return s

    def predict(self, q, v, I, t, project=False):
        return self._call("predict", q, v, I, t, project)


def mirrored_run(name: str, contact: str, duration: float | None = None, monkeypatch=None):
    """A python-engine run of scenario `name` with the mirrored stepper: (records' stepper, res)."""
    make, dur = SCENARIOS[name]
    Mirrored.instances.clear()
    mp = pytest.MonkeyPatch()
    mp.setattr(pc, "ContactStepper", Mirrored)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", MobmanWarning)  # contact loss is the point
            res, summary, _ = run_scenario(make(contact), progress=False,
                                           duration=duration or dur, engine="python")
    finally:
        mp.undo()
    assert summary["info"]["engine"] == "python"
    (st,) = Mirrored.instances
    return st, res, summary


@pytest.fixture(scope="module", params=["paper", "ur5"])
def run(request):
    return request.param, *mirrored_run(request.param, "unilateral = true\n" + FRICTION)


KEYS = ["q", "v", "qdd", "lambda_n", "lambda_h", "h", "Av", "Jv", "friction_force",
        "friction_power", "contact_point"]


def scales(records) -> dict[str, float]:
    """Each quantity's scale over the run: max |x| of the Python values (the residuals h, Av, Jv
    on the scale of the largest gap and velocities)."""
    out = {}
    for k in KEYS:
        attr = "contact_points" if k == "contact_point" else k
        out[k] = max(float(np.abs(np.asarray(getattr(r["py"], attr), float)).max())
                     for r in records)
    vs = max(out["v"], out["Jv"])
    out["Av"] = max(out["Av"], vs)
    out["Jv"] = vs
    out["h"] = max(out["h"], 1e-3)
    return out


def test_every_step_agrees(run):
    """Every step and predict of the run: the same contact state and switches, every result to
    1e-10 of its scale, acceleration_change to 1e-10, and the run really exercises the model."""
    name, st, res, summary = run
    recs = st.records
    assert len(recs) > 600 and not st.errors and res.error is None
    sc = scales(recs)
    worst = {}
    for r in recs:
        s, c = r["py"], r["c"]
        assert r["in_contact"][0] == r["in_contact"][1] == s.in_contact == c["in_contact"], r["t"]
        if r["verb"] == "step":
            assert r["switched"][0] == r["switched"][1] == r["switched"][2], r["t"]
            assert r["events"][0] == r["events"][1], r["t"]
        for k in KEYS:
            py = np.asarray(s.contact_points[0] if k == "contact_point" else getattr(s, k), float)
            err = float(np.abs(py - np.asarray(c[k], float)).max()) / sc[k]
            worst[k] = max(worst.get(k, 0.0), err)
        ac = np.abs(r["ac_py"]).max()
        worst["acceleration_change"] = max(worst.get("acceleration_change", 0.0),
                                           float(np.abs(r["ac_py"] - r["ac_c"]).max()) / ac)
    bad = {k: v for k, v in worst.items() if not v <= RTOL}
    assert not bad, f"{name}: relative errors above {RTOL}: {bad}"
    # what the run went through: both contact states, impacts that moved q, friction in its
    # Coulomb (|v_t| >> v_eps) regime, switches
    steps = [r for r in recs if r["verb"] == "step"]
    ic = np.array([r["py"].in_contact for r in steps])
    assert ic.any() and (~ic).any()
    moved = [r for r in steps if r["py"].in_contact and not np.array_equal(r["py"].q, r["state"][0])]
    assert moved, "no impact moved q"
    model, ct = st.plant.model, st.plant.model.contacts[0]

    def slip(r):  # |v_t| [m/s] of the contact point at the step's state
        ms = model.state(r["py"].q, r["py"].v, dynamics=False)
        vc = ms.frame_jacobian(ct.frame_id)[:3] @ r["py"].v  # ct.point is zero on both robots
        return float(np.linalg.norm(vc - ct.normal * (ct.normal @ vc)))

    assert not np.any(ct.point)
    pressed = [r for r in steps if r["py"].in_contact and r["py"].lambda_h[0] > 1.0]
    v_eps = st.plant.contact.friction.v_eps
    assert sum(slip(r) > 3 * v_eps for r in pressed[::10]) > 5  # tanh > 0.995: Coulomb
    power = np.array([r["py"].friction_power for r in pressed])
    assert np.all(power <= 0) and np.mean(power < 0) > 0.9  # it dissipates
    assert sum(r["switched"][0] for r in steps) >= 2
    # the separated steps predict in the free state too
    assert any(r["verb"] == "predict" and not r["py"].in_contact for r in recs)


def test_events_agree(run):
    """The event records: the same kinds at the same times, every field to 1e-10 of its scale;
    the latest impact's velocities; the events the loop logged are the Python stepper's."""
    name, st, res, summary = run
    py, c = st.events, st.c.events
    kinds = [e["kind"] for e in py]
    assert kinds[:2] == ["separation", "impact"], kinds
    if name == "ur5":  # the impact pulls at once: separation again at the impact's step
        assert kinds[:4] == ["separation", "impact", "separation", "impact"]
        assert py[1]["t"] == py[2]["t"]
    assert [e["kind"] for e in c] == kinds
    assert summary["info"]["contact_events"] == py
    sc = scales(st.records)
    field_scale = {"gap_m": sc["h"], "Jv_before_m_s": sc["Jv"], "Jv_after_m_s": sc["Jv"],
                   "lambda_h_N": sc["lambda_h"]}
    for e_py, e_c in zip(py, c, strict=True):
        assert set(e_py) == set(e_c)
        assert e_c["t"] == e_py["t"]
        for key, val in e_py.items():
            if key in ("t", "kind"):
                continue
            scale = field_scale.get(key, abs(val))
            assert abs(e_c[key] - val) <= RTOL * scale, (name, e_py, e_c, key)
        if e_py["kind"] == "impact":
            assert e_py["kinetic_energy_loss_J"] > 0 and e_py["Jv_before_m_s"] < 0
    vm, vp = st.last_impact
    vm_c, vp_c = st.c.last_impact
    np.testing.assert_allclose(vm_c, vm, rtol=0, atol=RTOL * sc["v"])
    np.testing.assert_allclose(vp_c, vp, rtol=0, atol=RTOL * sc["v"])


def test_acceleration_change_against_a_finite_difference(run):
    """The C++ acceleration change at states of the run (in contact with friction, and
    separated) equals the central difference of the C++ step in the torques (the KKT system with
    friction is linear in tau at a given v and sign of lambda_h), and friction changes it."""
    name, st, res, summary = run
    plant = st.plant
    cm = _engine.compiled_model(plant.model)
    rng = np.random.default_rng(11)
    steps = [r for r in st.records if r["verb"] == "step"]
    touching = [r for r in steps if r["py"].in_contact and r["py"].lambda_h[0] > 1.0]
    free = [r for r in steps if not r["py"].in_contact and r["py"].h[0] > 1e-4]
    assert touching and free
    f = plant.contact.friction
    for r, in_contact in ((touching[len(touching) // 2], True), (free[len(free) // 2], False)):
        q, v, I, _ = r["state"]
        t = r["t"]
        d = plant.disturbance(t)
        a = plant.baumgarte
        # a fresh bilateral stepper in contact (no switching), a unilateral one separated
        c = core.ContactStepper(cm, unilateral=not in_contact, mu=f.mu, viscous=f.viscous,
                                v_eps=f.v_eps)
        c.in_contact = in_contact
        tau = plant.torque_per_current * I
        dtau = plant.torque_per_current * rng.uniform(-1, 1, I.size)
        # the state the step used (projected v) without projecting again
        base = c.step(q, v, tau, d, a, t, True)
        qs, vs = base["q"], base["v"]
        c.step(qs, vs, tau, d, a, t, False)
        ac = c.acceleration_change(dtau)
        eps = 1e-3
        up = c.step(qs, vs, tau + eps * dtau, d, a, t, False)["qdd"]
        dn = c.step(qs, vs, tau - eps * dtau, d, a, t, False)["qdd"]
        fd = (up - dn) / (2 * eps)
        assert c.in_contact == in_contact
        np.testing.assert_allclose(ac, fd, rtol=0, atol=1e-8 * np.abs(fd).max())
        if in_contact:  # the frictionless change differs: the friction term is tested
            c0 = core.ContactStepper(cm, unilateral=False)
            c0.step(qs, vs, tau, d, a, t, False)
            assert np.abs(c0.acceleration_change(dtau) - fd).max() > 1e-4 * np.abs(fd).max()


def test_frictional_equations_of_motion(run):
    """The C++ result at a sliding state satisfies M qdd - A^T lambda_n - J^T lambda_h -
    J_c^T f = B tau - (C v + G) - d and the constraint rows, with the Python model's terms, and
    f is the Coulomb + viscous law."""
    name, st, res, summary = run
    plant = st.plant
    model = plant.model
    f = plant.contact.friction
    r = next(r for r in st.records if r["verb"] == "step" and r["py"].in_contact
             and r["py"].lambda_h[0] > 1.0 and np.linalg.norm(r["py"].friction_force) > 0.1)
    c = r["c"]
    q, v, I, _ = r["state"]
    ms = model.state(c["q"], c["v"])
    A, Ad = model.wheels.matrix_and_dot(ms)
    h, J, Jd = model.holonomic_terms(ms)
    ct = model.contacts[0]
    J6 = ms.frame_jacobian(ct.frame_id)
    rp = ms.frame_placement(ct.frame_id).rotation @ ct.point
    Jc = J6[:3] - np.array([[0, -rp[2], rp[1]], [rp[2], 0, -rp[0]], [-rp[1], rp[0], 0]]) @ J6[3:]
    tau = plant.torque_per_current * I
    lhs = ms.M @ c["qdd"] - A.T @ c["lambda_n"] - J.T @ c["lambda_h"] - Jc.T @ c["friction_force"]
    rhs = model.B @ tau - (ms.C @ c["v"] + ms.G) - plant.disturbance(r["t"])
    np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-9 * np.abs(rhs).max())
    a = plant.baumgarte
    np.testing.assert_allclose(J @ c["qdd"], -Jd @ c["v"] - 2 * a * J @ c["v"] - a * a * h,
                               atol=1e-9)
    np.testing.assert_allclose(A @ c["qdd"], -Ad @ c["v"] - a * A @ c["v"], atol=1e-9)
    vc = Jc @ c["v"]
    vt = vc - ct.normal * (ct.normal @ vc)
    speed = np.linalg.norm(vt)
    lam = c["lambda_h"][0]
    expect = -(f.mu * lam * np.tanh(speed / f.v_eps) / speed + f.viscous) * vt
    np.testing.assert_allclose(c["friction_force"], expect, rtol=1e-12, atol=1e-14)
    assert c["friction_power"] == pytest.approx(expect @ vc, rel=1e-12)


# -- ConstrainedModel's new functions --------------------------------------------------------------

@pytest.mark.parametrize("name", ["paper", "ur5"])
def test_model_functions_against_projections(name):
    """kkt_free (with and without projection), kkt_solve (one and two columns, with and without
    the contact rows), contact_jacobian, mass_matrix and the wheels-only project against
    projections.py's kkt_step(contact=False), KKTStep.solve, the frame Jacobian and M."""
    make, _ = SCENARIOS[name]
    setup = build(make("unilateral = true\n"))
    plant = setup.plant
    model = plant.model
    cm = _engine.compiled_model(model)
    rng = np.random.default_rng(5)
    n = model.n
    for _ in range(3):
        q = setup.q0 + rng.uniform(-0.05, 0.05, n)
        v = rng.uniform(-0.5, 0.5, n)
        tau = rng.uniform(-2, 2, model.B.shape[1])
        d = rng.uniform(-1, 1, n)
        for project in (False, True):
            py = model.kkt_step(q, v, tau, d, 20.0, project=project, contact=False)
            c = core.model_kkt_free(cm, q, v, tau, d, 20.0, project)
            assert c["contact"] is False and core.model_kkt_size(cm) == n + model.l
            for k in ("v", "qdd", "lambda_n", "h", "Av", "Jv"):
                ref = np.asarray(getattr(py, k))
                scale = max(np.abs(ref).max(), np.abs(v).max() if k in ("Av", "Jv") else 1e-3)
                np.testing.assert_allclose(c[k], ref, rtol=0, atol=RTOL * scale, err_msg=k)
            assert not c["lambda_h"].any()
            if project:
                np.testing.assert_allclose(model.wheels.matrix(model.state(q, v, dynamics=False))
                                           @ c["v"], 0, atol=1e-12)
            for cols in (1, 2):
                rhs = rng.uniform(-1, 1, (n + model.l, cols))
                ref = py.solve(rhs)
                np.testing.assert_allclose(core.model_kkt_solve(cm, rhs), ref.reshape(rhs.shape),
                                           rtol=0, atol=RTOL * np.abs(ref).max())
            w = rng.uniform(-1, 1, n)
            np.testing.assert_allclose(core.model_project(cm, w), py.project(w), rtol=0,
                                       atol=RTOL * np.abs(w).max())
        # with the contact rows (kkt), the solve and the contact point's Jacobian
        cm.kkt(q, v, tau, d, 20.0)
        py = model.kkt_step(q, v, tau, d, 20.0)
        assert core.model_kkt_size(cm) == n + model.l + model.k
        rhs = rng.uniform(-1, 1, (n + model.l + model.k, 2))
        ref = py.solve(rhs)
        np.testing.assert_allclose(core.model_kkt_solve(cm, rhs), ref, rtol=0,
                                   atol=RTOL * np.abs(ref).max())
        with pytest.raises(ValueError, match="kkt_solve: rhs and out must both be"):
            core.model_kkt_solve(cm, rhs[:-1])
        ms = model.state(q, v, dynamics=False)
        ct = model.contacts[0]
        J6 = ms.frame_jacobian(ct.frame_id)
        R = ms.frame_placement(ct.frame_id).rotation
        rp = R @ ct.point
        Jc_ref = J6[:3] - np.array([[0, -rp[2], rp[1]], [rp[2], 0, -rp[0]],
                                    [-rp[1], rp[0], 0]]) @ J6[3:]
        Jc, Rc = core.model_contact_jacobian(cm, 0)
        np.testing.assert_allclose(Jc, Jc_ref, rtol=0, atol=1e-12 * np.abs(Jc_ref).max())
        np.testing.assert_allclose(Rc, R, rtol=0, atol=1e-14)
        # the contact point's velocity from Jc: J v along the normal
        np.testing.assert_allclose(ct.normal @ (Jc @ v), py.Jv[0], atol=1e-12)
        M = model.state(q, np.zeros(n), dynamics="mass").M
        np.testing.assert_allclose(core.model_mass_matrix(cm, q), M, rtol=0,
                                   atol=1e-12 * np.abs(M).max())


# -- errors ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("mu,duration", [(5.0, 0.1), (50.0, 0.02)])
def test_painleve_raises_the_python_exception(mu, duration):
    """mu = 5: the frictional contact problem turns ill-posed (1 - mu dlambda <= 0.1) at the same
    step in both; mu = 50: mu dlambda > 1 (no consistent sign). The C++ error is
    mobman_pin.exceptions.ContactProblemError with the same mu, den and message; the run up to it
    agreed."""
    mp = pytest.MonkeyPatch()
    mp.setattr(pc, "ContactStepper", Mirrored)
    Mirrored.instances.clear()
    try:
        with warnings.catch_warnings(), pytest.raises(SimulationDivergedError) as e:
            warnings.simplefilter("ignore", MobmanWarning)
            run_scenario(parse_scenario(paper_text(f"friction = {{ mu = {mu!r} }}\n", lift=0.0),
                                        path=ROOT / "scenarios" / "paper.toml"),
                         progress=False, duration=duration, engine="python")
    finally:
        mp.undo()
    assert "Painleve" in e.value.signal
    (st,) = Mirrored.instances
    (py_err, c_err), = st.errors
    assert type(c_err) is ContactProblemError and type(py_err) is ContactProblemError
    assert c_err.mu == py_err.mu == mu
    assert c_err.den == pytest.approx(py_err.den, rel=1e-9, abs=1e-12)
    assert py_err.den <= 0.1 and (py_err.den < 0 or mu != 50.0)
    assert str(c_err) == str(py_err)
    assert st.records and all(r["in_contact"] == (True, True) for r in st.records)
    last = st.records[-1]["c"]["qdd"]
    np.testing.assert_allclose(last, st.records[-1]["py"].qdd, rtol=0,
                               atol=RTOL * np.abs(st.records[-1]["py"].qdd).max())


def test_bad_input_is_refused_with_the_reason():
    make, _ = SCENARIOS["paper"]
    setup = build(make("unilateral = true\n"))
    model = setup.plant.model
    cm = _engine.compiled_model(model)
    with pytest.raises(ValueError, match="v_eps must be > 0"):
        core.ContactStepper(cm, unilateral=True, mu=0.3, v_eps=0.0)
    with pytest.raises(ValueError, match="mu and viscous must be >= 0"):
        core.ContactStepper(cm, mu=-0.1)
    from mobman_pin.model.projections import ConstrainedModel

    free = _engine.compiled_model(ConstrainedModel(model.robot, (), independent=model.independent))
    with pytest.raises(ValueError, match="exactly one PlaneContact, the model has 0"):
        core.ContactStepper(free, unilateral=True)
    c = core.ContactStepper(cm, unilateral=True)
    tau = np.zeros(model.B.shape[1])
    with pytest.raises(ValueError, match="q and v must have nv = "):
        c.step(setup.q0[:-1], np.zeros(model.n), tau)
    with pytest.raises(ValueError, match="tau must have m = "):
        c.step(setup.q0, np.zeros(model.n), tau[:-1])


# -- no allocation ---------------------------------------------------------------------------------

_PROBE = r"""
import ctypes, sys, warnings
import numpy as np
sys.path.insert(0, {tests!r})
import test_compiled_contact as t
from mobman_pin.scenarios.runner import build
from mobman_pin.sim import _engine
core = _engine.load_core()
count = ctypes.CDLL(None).mobman_malloc_count
count.restype = ctypes.c_long
for name in ("paper", "ur5"):
    make, _ = t.SCENARIOS[name]
    setup = build(make("unilateral = true\n" + t.FRICTION))
    plant, model = setup.plant, setup.plant.model
    f = plant.contact.friction
    cm = _engine.compiled_model(model)
    rng = np.random.default_rng(3)
    q0 = setup.q0
    v0 = plant.step(q0, rng.uniform(-0.3, 0.3, model.n), np.zeros(plant.motors.n_motors), 0.0).v
    tau = np.full(model.B.shape[1], 0.2)
    d = plant.disturbance(0.0)
    # in contact with friction (bilateral: no switch); a separated tool (up 5 mm, at rest);
    # an impact every call (2 mm down, approaching)
    n = model.contacts[0].normal
    def shifted(dz):
        st = model.state(q0, np.zeros(model.n), dynamics=False)
        J = model.holonomic_terms(st)[1]
        return q0 + np.linalg.pinv(J) @ np.array([dz])
    q_up, q_dn = shifted(5e-3), shifted(-2e-3)
    st = model.state(q_dn, np.zeros(model.n), dynamics=False)
    J = model.holonomic_terms(st)[1]
    v_dn = v0 - np.linalg.pinv(J) @ np.array([0.2])
    cases = [
        ("contact", core.ContactStepper(cm, unilateral=False, mu=f.mu, viscous=f.viscous,
                                        v_eps=f.v_eps), "step", q0, v0),
        ("predict", core.ContactStepper(cm, unilateral=False, mu=f.mu, viscous=f.viscous,
                                        v_eps=f.v_eps), "predict", q0, v0),
        ("free", core.ContactStepper(cm, unilateral=True, mu=f.mu, viscous=f.viscous,
                                     v_eps=f.v_eps), "step", q_up, np.zeros(model.n)),
        ("impact", core.ContactStepper(cm, unilateral=True, mu=f.mu, viscous=f.viscous,
                                       v_eps=f.v_eps), "impact", q_dn, v_dn),
    ]
    for label, c, kind, q, v in cases:
        if label == "free":
            c.in_contact = False
        per = []
        for k in (10, 1010, 10, 1010):
            c0 = count(); c.time_calls(kind, q, v, tau, d, 20.0, 0.0, k); per.append(count() - c0)
        extra = min(per[1], per[3]) - max(per[0], per[2])
        ev = [e["kind"] for e in c.events]
        print(name, label, extra, int(c.in_contact), "|".join(ev) or "-", per)
"""


@pytest.mark.skipif(_malloc_counter.CC is None,
                    reason="needs a C compiler for the malloc counter")
def test_steps_do_not_allocate(tmp_path):
    """1000 more step/predict + acceleration_change calls (looped in C++) make no more malloc
    calls: in contact with friction, separated, and an impact every call (its event appended to
    a cleared list: within the reserved capacity). malloc is counted by an LD_PRELOAD shim."""
    lib = _malloc_counter.build(tmp_path)
    code = _PROBE.format(tests=str(ROOT / "tests"))
    env = dict(os.environ, LD_PRELOAD=str(lib), OPENBLAS_NUM_THREADS="1")
    p = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env, cwd=ROOT,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    lines = [ln.split() for ln in p.stdout.splitlines() if ln.strip()]
    assert len(lines) == 8, p.stdout
    for name, label, extra, in_contact, events, *_ in lines:
        assert int(extra) <= 0, f"{name} {label}: {extra} more allocations over 1000 more calls"
        if label == "free":
            assert in_contact == "0" and events == "-", p.stdout
        if label == "impact":
            assert events.startswith("impact"), p.stdout
