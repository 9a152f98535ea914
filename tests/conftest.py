"""Shared fixtures: the four robots of the test matrix, loaded once per session."""

from __future__ import annotations

import numpy as np
import pytest

import mobman_pin as mp
from mobman_pin.constraints import PlaneContact
from mobman_pin.projections import ConstrainedModel

ROBOTS = ["paper", "ur5", "panda", "tiago"]
_cache: dict[str, mp.Robot] = {}


def get_robot(name: str) -> mp.Robot:
    if name not in _cache:
        _cache[name] = mp.load_robot(name)
    return _cache[name]


def constrained(name: str) -> ConstrainedModel:
    """The robot with its end-effector frame on a horizontal plane (at the home height)."""
    r = get_robot(name)
    st = ConstrainedModel(r).state(r.q_home, np.zeros(r.nv), dynamics=False)
    z = st.frame_placement(r.frame_id(r.ee_frame)).translation[2]
    offset = 0.7 if name == "paper" else float(z)
    return ConstrainedModel(r, PlaneContact(r, r.ee_frame, (0, 0, 1), offset))


@pytest.fixture(params=ROBOTS)
def robot_name(request) -> str:
    return request.param


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20121)


def random_state(r: mp.Robot, rng: np.random.Generator, spread: float = 0.4):
    """A random configuration near home and a random velocity [m, rad, m/s, rad/s]."""
    q = r.q_home + rng.uniform(-spread, spread, r.nq)
    v = rng.uniform(-1.0, 1.0, r.nv)
    return q, v
