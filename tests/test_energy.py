"""The energy ledger (issue 23, item 4): per motor, accumulated by both loops over every
electrical substep, it closes; an independent recomputation from a run logged every step
agrees with it; both engines' ledgers agree; the mechanics' ledger; summary.json and summary.md.

The per-motor ledger: input ∫ v I dt, resistive loss ∫ R_a I² dt, magnetic energy change
½ L_a ΔI², back-EMF work ∫ K_e ω I dt, and residual = input − (the other three). "Closes to
0.5 %" is |residual| ≤ 0.005 × the motor's largest term (|input| for a motor that takes
energy in; the resistive loss for one that gives mechanical energy back).
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import numpy as np
import pytest

from mobman_pin.plant.motors import MotorParameters
from mobman_pin.results.rundir import energy_markdown, to_jsonable
from mobman_pin.scenarios import load_scenario
from mobman_pin.scenarios.runner import build, run_scenario
from mobman_pin.sim._engine import unavailable_reason
from mobman_pin.sim.signals import ENERGY_TERMS

_log = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[1]
TERMS = tuple(f"{k}_J" for k in ENERGY_TERMS)
#: (scenario, duration [s]): the paper run of the issue (3 s), a short ur5 run
RUNS = {"paper": 3.0, "ur5": 1.0}

needs_compiled = pytest.mark.skipif(unavailable_reason() is not None,
                                    reason=f"compiled engine: {unavailable_reason()}")


def _scenario(name: str):
    sc = load_scenario(ROOT / "scenarios" / f"{name}.toml")
    return sc.replace(simulation=sc.simulation.replace(log_every=1))


_CACHE: dict[tuple[str, str], tuple] = {}


def _run(name: str, engine: str):
    """(result, setup) of the scenario run logged every step on ``engine`` (cached)."""
    key = (name, engine)
    if key not in _CACHE:
        sc = _scenario(name)
        res, summary, _ = run_scenario(sc, progress=False, duration=RUNS[name], engine=engine)
        assert res.error is None, res.error
        assert res.info["engine"] == engine
        _CACHE[key] = (res, summary, build(sc))
    return _CACHE[key]


ENGINES = ["python", pytest.param("compiled", marks=needs_compiled)]


def _ledger(res) -> np.ndarray:
    """The loop's ledger as (4, m) [J] (rows input, resistive, magnetic, back-EMF)."""
    motors = res.info["energy"]["motors"]
    return np.array([[d[k] for d in motors.values()] for k in TERMS])


def _recompute(res, setup) -> np.ndarray:
    """The ledger from the logged rows alone (trapezoid sums of v, I, ω), (4, m) [J].

    Row k's voltage is the mean applied over [t_k, t_k+1) (a step mean); the current over that
    step is the trapezoid of I_k and I_k+1; ω is held over the step (the plant holds it).
    """
    mot = setup.plant.motors
    idx = setup.robot.joint_indices(setup.robot.actuated_joints)
    t, I, V, v = res["t"], res["I"], res["voltage"], res["v"]
    h = np.diff(t)[:, None]
    Im = 0.5 * (I[1:] + I[:-1])
    E_in = np.sum(h * V[:-1] * Im, axis=0)
    E_R = np.sum(h * mot.R_a * 0.5 * (I[1:] ** 2 + I[:-1] ** 2), axis=0)
    E_L = 0.5 * mot.L_a * (I[-1] ** 2 - I[0] ** 2)
    E_emf = np.sum(h * mot.K_e * mot.G_r * v[:-1][:, idx] * Im, axis=0)
    return np.stack([E_in, E_R, E_L, E_emf])


# -- the exact step ------------------------------------------------------------------------------


def test_exact_step_integrals_match_a_fine_ode_solution():
    """MotorParameters.step_exact's end current, ∫I and ∫I² equal those of the circuit
    L I' = v − R I − K_e ω integrated with 20000 RK4 steps (independent of the closed form),
    to 1e-9 relative, for currents rising, falling and reversing, short and long steps."""
    mot = MotorParameters.from_values(3, L_a=[0.005, 0.002, 0.05], R_a=[2.5, 0.4, 10.0],
                                      K_e=[0.02, 0.05, 0.1], K_N=0.01, G_r=[100.0, 50.0, 20.0])
    I0 = np.array([0.0, 3.0, -1.5])
    v = np.array([24.0, -6.0, 2.0])
    omega = np.array([10.0, -30.0, 5.0])
    for h in (2.5e-4, 5e-3, 0.05):
        ex = mot.step_exact(I0, v, omega, h)
        n = 20000
        dt = h / n

        def f(x):
            I_ = x[0]
            return np.stack([(v - mot.R_a * I_ - mot.K_e * omega) / mot.L_a, I_, I_ * I_])

        x = np.stack([I0, np.zeros(3), np.zeros(3)])
        for _ in range(n):
            k1 = f(x)
            k2 = f(x + 0.5 * dt * k1)
            k3 = f(x + 0.5 * dt * k2)
            k4 = f(x + dt * k3)
            x = x + (dt / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        for got, want, what in ((ex.I, x[0], "I"), (ex.int_I, x[1], "int I"),
                                (ex.int_I2, x[2], "int I^2")):
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12, err_msg=f"{what}, h={h}")
        np.testing.assert_allclose(ex.I, mot.step_current(I0, v, omega, h), rtol=1e-14)
        # the armature's energy balance over the step, exactly
        bal = v * ex.int_I - mot.R_a * ex.int_I2 - mot.K_e * omega * ex.int_I
        np.testing.assert_allclose(bal, 0.5 * mot.L_a * (ex.I**2 - I0**2), rtol=1e-9,
                                   atol=1e-12)


# -- the ledger of a run -------------------------------------------------------------------------


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("name", list(RUNS))
def test_ledger_closes_per_motor(name, engine):
    """Paper (3 s) and ur5 (1 s): every motor's ledger closes to 0.5 % of its largest term
    (measured: round-off, below 1e-12), and its terms are those of a working drive (the
    resistive loss positive, some motor taking energy in)."""
    res, _, _ = _run(name, engine)
    L = _ledger(res)
    big = np.abs(L).max(axis=0)
    residual = L[0] - L[1:].sum(axis=0)
    rel = residual / big
    _log.info(f"{name} {engine}: residual / largest term {rel}")
    assert np.all(big > 0)
    assert np.all(np.abs(rel) <= 0.005), rel
    assert np.all(L[1] > 0) and L[0].max() > 0
    reported = np.array([d["residual_rel"] for d in res.info["energy"]["motors"].values()])
    np.testing.assert_allclose(reported, rel, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("name", list(RUNS))
def test_recomputation_from_the_log_agrees(name, engine):
    """The ledger recomputed from the logged rows alone (trapezoid sums of the logged v, I, ω;
    log_every = 1) agrees with the loop's, term by term, to 1 % of the motor's largest term
    (measured: 0.16 % at most on the paper run, 0.92 % on ur5's third motor, whose 0.085 J go
    almost all into the first 10 ms, where a step's two substep voltages differ most); and the
    log's own balance closes to 2 % (measured: 0.22 % on the paper run's arm_joint1, where the
    issue measured 2.4 % with the backward-Euler armature; 1.3 % on ur5's third motor)."""
    res, _, setup = _run(name, engine)
    L = _ledger(res)
    R = _recompute(res, setup)
    big = np.abs(L).max(axis=0)
    dev = np.abs(R - L) / big
    gap = (R[0] - R[1:].sum(axis=0)) / big
    _log.info(f"{name} {engine}: |recomputed - ledger| / largest {dev.max(axis=0)}; "
              f"log's own gap / largest {gap}")
    assert np.all(dev <= 0.01), dev
    assert np.all(np.abs(gap) <= 0.02), gap


@needs_compiled
@pytest.mark.parametrize("name", list(RUNS))
def test_both_engines_ledgers_agree(name):
    """The python and the compiled engine accumulate the same ledger: each term to 1e-9 of
    the motor's largest term; the mechanics' ledger to 1e-9 of its largest term."""
    a, _, _ = _run(name, "python")
    b, _, _ = _run(name, "compiled")
    La, Lb = _ledger(a), _ledger(b)
    big = np.abs(La).max(axis=0)
    assert np.all(np.abs(La - Lb) <= 1e-9 * big), np.abs(La - Lb) / big
    ma, mb = a.info["energy"]["mechanics"], b.info["energy"]["mechanics"]
    keys = [k for k in ma if k.endswith("_J")]
    va = np.array([ma[k] for k in keys])
    vb = np.array([mb[k] for k in keys])
    assert np.all(np.abs(va - vb) <= 1e-9 * np.abs(va).max()), dict(zip(keys, va - vb, strict=True))


@pytest.mark.parametrize(("name", "tol"), [("paper", 0.005), ("ur5", 0.03)])
def test_mechanics_ledger(name, tol):
    """The mechanics' ledger (compiled engine when available): the motors' and the
    disturbance's work, accumulated by the loop over every step, equal the kinetic and
    potential energy change to ``tol`` of the largest term (measured: 0.15 % on the 3 s paper
    run, 1.45 % on 1 s of ur5, accrued in its first 0.1 s: the velocity projection, the
    Baumgarte terms, the integrator's error; a sign error in the disturbance's work (0.23 J of
    12.9 J on the paper run) or in ur5's potential change (0.096 J of 0.63 J) would pass
    neither bound). Independent checks: the kinetic change recomputed with Pinocchio's
    computeKineticEnergy (no rotor inertia in these scenarios); the motors' work against the
    trapezoid of the logged τ · q̇ (log_every = 1), to 2 % of the largest term (measured
    0.09 % and 0.81 %)."""
    import pinocchio as pin

    engine = "compiled" if unavailable_reason() is None else "python"
    res, _, setup = _run(name, engine)
    mech = res.info["energy"]["mechanics"]
    _log.info(f"{name}: mechanics {mech}")
    assert mech["over"].startswith("every step")
    assert abs(mech["residual_rel"]) <= tol, mech
    pm = setup.plant.model.model
    data = pm.createData()
    q, v = res["q"], res["v"]
    dK = (pin.computeKineticEnergy(pm, data, q[-1], v[-1])
          - pin.computeKineticEnergy(pm, data, q[0], v[0]))
    assert math.isclose(mech["kinetic_change_J"], dK, rel_tol=1e-9, abs_tol=1e-12)
    big = max(abs(mech[k]) for k in mech if k.endswith("_J"))
    tau, idx = res["tau"], setup.robot.joint_indices(setup.robot.actuated_joints)
    W_log = float(np.trapezoid(np.sum(tau * v[:, idx], axis=1), res["t"]))
    _log.info(f"{name}: motor work loop {mech['motor_work_J']:.6g} J, log trapezoid "
              f"{W_log:.6g} J: {abs(mech['motor_work_J'] - W_log) / big:.3g} of the largest")
    assert abs(mech["motor_work_J"] - W_log) <= 0.02 * big


def test_summary_json_and_md_carry_the_ledger(tmp_path):
    """The runner copies info["energy"] into summary.json (JSON without NaN), and
    energy_markdown writes its table: one row per motor, with the mechanics' line."""
    engine = "compiled" if unavailable_reason() is None else "python"
    res, summary, _ = _run("paper", engine)
    text = json.dumps(to_jsonable(summary), allow_nan=False)
    back = json.loads(text)["info"]["energy"]
    assert list(back["motors"]) == list(res.info["motor_joints"])
    md = energy_markdown({"robust": back and {"info": {"energy": back}}})
    assert md.startswith("## Energy ledger")
    for motor, d in back["motors"].items():
        row = next(line for line in md.splitlines() if line.startswith(f"| {motor} |"))
        assert f"{d['input_J']:.4g}" in row
    assert "| motor work |" in md
    assert energy_markdown({"x": {"info": {}}}) == ""


def test_mechanics_ledger_with_contact_friction():
    """With the contact model's friction (mu = 0.3, viscous 0.5 N s/m; 0.4 s of the paper run
    logged every step): the friction's work the loop accumulates is negative and agrees with
    the trapezoid of the logged friction power to 1 %; with it the mechanics' residual is as small as the frictionless run's (within
    1.5 x + 1 mJ), and without it the balance would miss by more than 5 x that residual; the
    per-motor ledger still closes."""
    from mobman_pin.scenarios import parse_scenario

    text = (ROOT / "scenarios" / "paper.toml").read_text()
    assert "offset = 0.7        # [m]" in text and "log_every = 10" in text
    text = text.replace("log_every = 10", "log_every = 1")
    fric = text.replace("offset = 0.7        # [m]",
                        "offset = 0.7\nfriction = { mu = 0.3, viscous = 0.5 }\n")
    engine = "compiled" if unavailable_reason() is None else "python"
    out = {}
    for key, txt in (("friction", fric), ("ideal", text)):
        sc = parse_scenario(txt, path=ROOT / "scenarios" / "paper.toml")
        res, _, _ = run_scenario(sc, progress=False, duration=0.4, engine=engine)
        assert res.error is None
        out[key] = res
    res = out["friction"]
    mech, mech0 = res.info["energy"]["mechanics"], out["ideal"].info["energy"]["mechanics"]
    Wf = float(np.trapezoid(res["friction_power"], res["t"]))
    assert Wf < -0.1
    _log.info(f"friction work: loop {mech['friction_work_J']:.6g} J, logged power's "
              f"trapezoid {Wf:.6g} J")
    assert math.isclose(mech["friction_work_J"], Wf, rel_tol=0.01)
    assert mech0["friction_work_J"] == 0.0
    _log.info(f"residual with friction {mech['residual_J']:.3g} J, ideal {mech0['residual_J']:.3g}"
              f" J, friction work {Wf:.3g} J")
    assert abs(mech["residual_J"]) < 1.5 * abs(mech0["residual_J"]) + 1e-3
    assert abs(mech["residual_J"] - Wf) > 5 * abs(mech["residual_J"])
    L = _ledger(res)
    assert np.all(np.abs(L[0] - L[1:].sum(axis=0)) <= 1e-9 * np.abs(L).max(axis=0))


#: a 2 Hz disturbance on the arm's second joint that lifts the tool off the surface (as in
#: tests/test_realism.py): with a unilateral contact the tool leaves at 0.24 s and hits again
LIFT = """forces = [
    { joint = "base_x", amplitude = 0.1, omega = 1.0, kind = "sin" },
    { joint = "base_y", amplitude = 0.1, omega = 1.0, kind = "cos" },
    { joint = "arm_joint2", amplitude = 25.0, omega = 12.566370614359172, kind = "sin" },
]"""


@pytest.mark.filterwarnings("ignore::mobman_pin.exceptions.MobmanWarning")  # contact loss is the point
def test_mechanics_ledger_with_an_impact():
    """A unilateral contact that the disturbance lifts off and that hits again (0.7 s): the
    impact's kinetic energy loss (about 12 J, contact_events) enters the mechanics' ledger, which
    then closes to 1 % of its largest term (measured 0.02 % compiled, 0.13 % python); without
    the impact term it would miss by the loss; the per-motor ledger closes."""
    from mobman_pin.scenarios import parse_scenario

    text = (ROOT / "scenarios" / "paper.toml").read_text()
    text = text.replace("log_every = 10", "log_every = 1").replace(
        "offset = 0.7        # [m]", "offset = 0.7\nunilateral = true\n")
    i = text.index("forces = [")
    j = text.index("]", text.index('kind = "cos" }'))
    sc = parse_scenario(text[:i] + LIFT + text[j + 1:], path=ROOT / "scenarios" / "paper.toml")
    res, _, _ = run_scenario(sc, progress=False, duration=0.7)
    assert res.error is None
    impacts = [e for e in res.info["contact_events"] if e["kind"] == "impact"]
    assert impacts
    mech = res.info["energy"]["mechanics"]
    loss = sum(e["kinetic_energy_loss_J"] for e in impacts)
    _log.info(f"impact: {mech}")
    assert mech["impact_loss_J"] == pytest.approx(loss, rel=1e-12) and loss > 1.0
    assert abs(mech["residual_rel"]) <= 0.01
    assert abs(mech["residual_J"] + loss) > 50 * abs(mech["residual_J"])
    L = _ledger(res)
    assert np.all(np.abs(L[0] - L[1:].sum(axis=0)) <= 1e-9 * np.abs(L).max(axis=0))
