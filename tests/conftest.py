"""Shared fixtures: the four robots of the test matrix, loaded once per session, the headless
Chromium of the replay tests (one per test process), and ``spawn``: every process a test starts
goes through it, in its own session, and its process group is killed when the test ends, passed
or failed (tests/_spawn.py)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import _browser
import numpy as np
import pytest
from _spawn import kill_all_left, spawn  # noqa: F401  (spawn: the fixture)

import mobman_pin as mp
from mobman_pin.model.constraints import PlaneContact
from mobman_pin.model.projections import ConstrainedModel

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


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """A last safety net: kill any process group a test started that is still registered."""
    kill_all_left()


@pytest.fixture(scope="session")
def _chromium_session() -> Iterator[Any]:
    with _browser.browser_or_skip() as driver:
        yield driver


@pytest.fixture
def driver(_chromium_session: Any) -> Any:
    """The headless Chromium of this test process, on ``about:blank`` with its logs drained
    (skips the test with the reason when chromium, chromedriver or selenium is missing)."""
    return _browser.fresh_page(_chromium_session)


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
