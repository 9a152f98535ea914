"""Per-link mass and inertia scaling: robot.scale_links and [plant.*] link_mass_scale /
link_inertia_scale in scenarios (what campaigns vary per link)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from mobman_pin.exceptions import MobmanError, ScenarioError
from mobman_pin.resources import scenario_path
from mobman_pin.robot import load_robot, scale_links
from mobman_pin.scenarios import parse_scenario
from mobman_pin.scenarios.runner import build


@pytest.fixture(scope="module")
def robot():
    return load_robot("paper")


def _jid(robot, name):
    return robot.model.getJointId(name)


def test_only_the_named_bodies_change(robot):
    mass0 = [float(i.mass) for i in robot.model.inertias]
    out = scale_links(robot, {"arm_joint1": 1.5}, {"arm_joint1": 0.5, "base_theta": 2.0})
    j1, jb = _jid(robot, "arm_joint1"), _jid(robot, "base_theta")
    for jid in range(robot.model.njoints):
        a, b = robot.model.inertias[jid], out.model.inertias[jid]
        fm = 1.5 if jid == j1 else 1.0
        fi = {j1: 0.5, jb: 2.0}.get(jid, 1.0)
        assert b.mass == pytest.approx(fm * a.mass, rel=1e-15)
        np.testing.assert_allclose(b.inertia, fi * a.inertia, rtol=1e-15, atol=0)
        np.testing.assert_array_equal(b.lever, a.lever)
    # the original is untouched (a copy, not a view)
    assert [float(i.mass) for i in robot.model.inertias] == mass0
    assert scale_links(robot) is robot


def test_kinetic_energy_is_the_sum_of_scaled_body_terms(robot, rng):
    """1/2 v^T M(q) v of the scaled robot (CRBA) equals the sum over bodies of the unscaled
    translational and rotational kinetic energies, each times its factor (body velocities from
    forward kinematics): an independent check of what scaling a body means."""
    fm = {"base_theta": 1.3, "arm_joint2": 0.7}
    fi = {"arm_joint1": 1.6, "arm_joint2": 0.4}
    out = scale_links(robot, fm, fi)
    model, data = robot.model, robot.model.createData()
    for _ in range(3):
        q = rng.uniform(-1.0, 1.0, model.nq)
        v = rng.uniform(-1.0, 1.0, model.nv)
        M = pin.crba(out.model, out.model.createData(), q)
        M = np.triu(M) + np.triu(M, 1).T
        pin.forwardKinematics(model, data, q, v)
        twice_t = 0.0
        for jid in range(1, model.njoints):
            In = model.inertias[jid]
            name = model.names[jid]
            point = pin.Inertia(In.mass, In.lever, np.zeros((3, 3)))
            rot = pin.Inertia(0.0, In.lever, In.inertia)
            twice_t += fm.get(name, 1.0) * point.vtiv(data.v[jid])
            twice_t += fi.get(name, 1.0) * rot.vtiv(data.v[jid])
        assert v @ M @ v == pytest.approx(twice_t, rel=1e-12)


def test_every_body_scaled_alike_is_the_overall_scaling(robot, rng):
    names = list(robot.joint_names)
    per = scale_links(robot, dict.fromkeys(names, 1.4), dict.fromkeys(names, 0.6))
    whole = robot.scaled(1.4, 0.6)
    q = rng.uniform(-1, 1, robot.nq)
    v = rng.uniform(-1, 1, robot.nv)
    for a, b in ((per, whole),):
        np.testing.assert_allclose(pin.crba(a.model, a.model.createData(), q),
                                   pin.crba(b.model, b.model.createData(), q), rtol=1e-13)
        np.testing.assert_allclose(pin.rnea(a.model, a.model.createData(), q, v, 0 * v),
                                   pin.rnea(b.model, b.model.createData(), q, v, 0 * v),
                                   rtol=1e-13, atol=1e-13)


def test_bad_names_and_factors(robot):
    with pytest.raises(MobmanError, match="arm_jiont1"):
        scale_links(robot, {"arm_jiont1": 1.2})
    with pytest.raises(ValueError, match="> 0"):
        scale_links(robot, {"arm_joint1": 0.0})


def _paper_with(extra: str) -> str:
    text = scenario_path("paper").read_text()
    return text.replace("[plant.true]\n", "[plant.true]\n" + extra + "\n", 1)


def test_scenario_keys_are_parsed_checked_and_applied():
    path = scenario_path("paper")
    sc = parse_scenario(_paper_with("link_mass_scale = { arm_joint1 = 1.25 }\n"
                                    "link_inertia_scale = { arm_joint2 = 0.5 }"), path=path)
    assert dict(sc.plant_true.link_mass_scale) == {"arm_joint1": 1.25}
    assert dict(sc.plant_true.link_inertia_scale) == {"arm_joint2": 0.5}
    assert dict(sc.plant_nominal.link_mass_scale) == {}  # not inherited by the nominal plant
    setup = build(sc)
    true_m = setup.plant.model.robot.model
    nom_m = setup.nominal.model.robot.model
    base = setup.robot.model
    j1, j2 = base.getJointId("arm_joint1"), base.getJointId("arm_joint2")
    assert true_m.inertias[j1].mass == pytest.approx(1.25 * base.inertias[j1].mass)
    np.testing.assert_allclose(true_m.inertias[j2].inertia, 0.5 * base.inertias[j2].inertia)
    assert nom_m.inertias[j1].mass == base.inertias[j1].mass

    with pytest.raises(ScenarioError, match=r"plant\.true\.link_mass_scale\.arm_joint1.*> 0"):
        parse_scenario(_paper_with("link_mass_scale = { arm_joint1 = -1.0 }"), path=path)
    with pytest.raises(ScenarioError, match=r"plant\.true\.link_mass_scale\.arm_joint1.*number"):
        parse_scenario(_paper_with('link_mass_scale = { arm_joint1 = "big" }'), path=path)
    sc = parse_scenario(_paper_with("link_mass_scale = { elbow = 1.1 }"), path=path)
    with pytest.raises(ScenarioError, match=r"plant\.true\.link_mass_scale: unknown joint 'elbow'"):
        build(sc)
