"""Every URDF that example-robot-data ships through ``mobman describe`` (issue 32, point 4): a
description, or a one-line error; never a traceback (iCub's empty ``<texture/>`` ended in a
yourdfpy TypeError, TALOS v2's ``package:///`` meshes were refused as outside the package).

Each file is described in its own ``mobman`` process, two at a time (subprocess.run kills a
process at its time limit). The robots that are refused are listed with the reason, so that a
change of behaviour shows."""

from __future__ import annotations

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from mobman_pin.robot.registry import example_robot_data_dir

pytestmark = pytest.mark.xdist_group("erd_urdfs")  # the module fixture runs them once

ROBOTS = example_robot_data_dir() / "robots"
URDFS = sorted(p.relative_to(ROBOTS).as_posix() for p in ROBOTS.rglob("*.urdf"))
ENV = {**os.environ, "PYTHONUNBUFFERED": "1", "COLUMNS": "100", "OPENBLAS_NUM_THREADS": "1"}
_SCRIPT = Path(sys.executable).with_name("mobman")
COMMAND = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "mobman_pin.cli"]
TIME_LIMIT = 120.0
#: the files refused, with a word of the reason (a one-line error each)
REFUSED = {
    "centauro_description/urdf/centauro.urdf": "wheel_joints",   # four wheels: name two
    "tiago_pro_description/robots/tiago_pro.urdf": "wheel_joints",
    "romeo_description/urdf/romeo_laas_small.urdf": "mesh",      # meshes in /usr/Romeo/...
    "ur_description/urdf/ur3.urdf": "no links",                  # an include-only file
}


def _describe(rel: str) -> tuple[str, int | None, str, str]:
    try:
        p = subprocess.run([*COMMAND, "describe", f"example-robot-data:{rel}"],
                           capture_output=True, text=True, timeout=TIME_LIMIT, env=ENV)
    except subprocess.TimeoutExpired as e:
        return rel, None, str(e.stdout or ""), str(e.stderr or "")
    return rel, p.returncode, p.stdout, p.stderr


@pytest.fixture(scope="module")
def outcomes() -> dict[str, tuple[int | None, str, str]]:
    """Every file's (return code, stdout, stderr), two processes at a time."""
    with ThreadPoolExecutor(max_workers=2) as pool:
        return {rel: (rc, out, err) for rel, rc, out, err in pool.map(_describe, URDFS)}


def test_the_walk_finds_them_all():
    assert len(URDFS) >= 60 and "icub_description/robots/icub.urdf" in URDFS


@pytest.mark.parametrize("rel", URDFS)
def test_describe_gives_a_description_or_one_line(rel, outcomes):
    rc, out, err = outcomes[rel]
    assert rc is not None, f"{rel}: no answer in {TIME_LIMIT:g} s"
    assert "Traceback" not in out + err, err[-2000:]
    if rc == 0:
        assert rel not in REFUSED, f"{rel} is described now: update REFUSED"
        assert out.startswith("robot ") and "\n  nq = nv = " in out and "motors (" in out
        return
    errors = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and err.rstrip().endswith(errors[0].rstrip()), err[-2000:]
    assert "\n" not in errors[0]
    assert rel in REFUSED and REFUSED[rel] in errors[0], errors[0]
