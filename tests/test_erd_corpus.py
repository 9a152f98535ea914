"""Every arm of example-robot-data from a short scenario (issue 32, point 6).

The corpus: tests/data/erd/*.toml (this issue's) and tests/data/any_robot/*.toml (issue 24's),
one scenario a robot, each at most ten non-comment lines, the base moving 0.3 m. Each runs 1 s
as its own ``mobman simulate`` process, two at a time, and is replayed (``mobman replay``); the
run must end without an error, with the force within 2 % of its set-point after 0.5 s, no
oscillation warning and every drive within its supply and rated current (summary.json
``drives.over`` empty). The 10 s runs are benchmarks/bench_erd.py (``make bench``; its table
is in docs/new-robot.md)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.xdist_group("erd_corpus")  # the module fixture runs them once

DATA = Path(__file__).parent / "data"
CORPUS = sorted([*(DATA / "erd").glob("*.toml"), *(DATA / "any_robot").glob("*.toml")])
ENV = {**os.environ, "PYTHONUNBUFFERED": "1", "COLUMNS": "100", "OPENBLAS_NUM_THREADS": "1"}
_SCRIPT = Path(sys.executable).with_name("mobman")
COMMAND = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "mobman_pin.cli"]
TIME_LIMIT = 300.0
DURATION = 1.0


def _lines(path: Path) -> int:
    """Non-comment, non-blank lines of a TOML file."""
    return sum(1 for ln in path.read_text().splitlines()
               if ln.strip() and not ln.strip().startswith("#"))


def _run(args: tuple[Path, Path]) -> dict:
    """Simulate and replay one scenario in its own processes; what they gave."""
    path, root = args
    out = root / path.stem
    got: dict = {"name": path.stem}
    for step, argv in (("simulate", ["simulate", str(path), "--duration", str(DURATION),
                                     "--out", str(out), "--quiet"]),
                       ("replay", ["replay", str(out), "--out", str(out / "replay.html")])):
        try:
            p = subprocess.run([*COMMAND, *argv], capture_output=True, text=True,
                               timeout=TIME_LIMIT, env=ENV)
        except subprocess.TimeoutExpired:
            got[step] = (None, "", f"no answer in {TIME_LIMIT:g} s")
            return got
        got[step] = (p.returncode, p.stdout, p.stderr)
        if p.returncode != 0:
            return got
    got["summary"] = json.loads((out / "summary.json").read_text())
    with np.load(out / "trajectory.npz") as z:
        got["t"], got["lambda_h"] = z["t"], z["lambda_h"]
    got["html"] = (out / "replay.html").stat().st_size
    return got


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, dict]:
    """Every corpus scenario's 1 s run and replay, two processes at a time."""
    root = tmp_path_factory.mktemp("erd_corpus")
    with ThreadPoolExecutor(max_workers=2) as pool:
        return {g["name"]: g for g in pool.map(_run, [(p, root) for p in CORPUS])}


#: the example-robot-data robots without an arm or a humanoid upper body, and why (by package
#: folder, or by file for a package whose other URDF is in the corpus)
NO_ARM = {
    **dict.fromkeys(["a1_description", "anymal_c_simple_description", "bolt_description",
                     "go1_description", "go2_description", "hyq_description",
                     "laikago_description", "quadruped_description", "solo_description",
                     "anymal_b_simple_description/robots/anymal.urdf",
                     "b1_description/urdf/b1.urdf"], "legs only"),
    "alexander_description": "a lower body only (lowerBodyOnly)",
    "allegro_hand_description": "a hand alone (fingers of 4 joints, no arm to carry them)",
    "double_pendulum_description": "a passive double pendulum (its joints' range is [0, 0])",
    "hector_description": "a quadrotor without an arm",
    "iris_description": "a quadrotor without an arm",
}


def _erd_urdfs() -> list[str]:
    from mobman_pin.robot.registry import resolve_erd

    ur3 = Path(resolve_erd("example-robot-data:ur_description/urdf/ur3_robot.urdf"))
    robots = ur3.parents[2]
    return sorted(str(u.relative_to(robots)) for u in robots.rglob("*.urdf"))


def test_the_corpus_covers_the_arms():
    """Every example-robot-data robot with an arm or a humanoid upper body is in the corpus (a
    URDF of a package that has one there is a variant of it: another hand, gripper, collision
    model or joint-limited copy); the others are listed with the reason (NO_ARM); every
    scenario short and moving the base."""
    specs = {ln.split("example-robot-data:")[1].strip().strip('"')
             for p in CORPUS for ln in p.read_text().splitlines()
             if ln.startswith("spec") and "example-robot-data:" in ln}
    folders = {s.split("/")[0] for s in specs}
    urdfs = _erd_urdfs()
    missing = [u for u in urdfs if u not in specs and u not in NO_ARM
               and u.split("/")[0] not in NO_ARM and u.split("/")[0] not in folders]
    assert not missing, f"example-robot-data robots neither in the corpus nor excluded: {missing}"
    stale = [k for k in NO_ARM if not any(u == k or u.split("/")[0] == k for u in urdfs)]
    assert not stale, stale
    assert not specs & set(NO_ARM), "a robot both excluded and in the corpus"
    assert len(specs) >= 25 and len(CORPUS) >= 30, (len(specs), len(CORPUS))
    for p in CORPUS:
        assert _lines(p) <= 10, p
        assert "base_x" in p.read_text(), p


@pytest.mark.parametrize("path", CORPUS, ids=[p.stem for p in CORPUS])
def test_one_second_within_the_drives(path, runs):
    from mobman_pin.scenarios import load_scenario

    got = runs[path.stem]
    rc, out, err = got["simulate"]
    assert rc == 0, err[-3000:]
    assert "Traceback" not in err
    assert "OscillationWarning" not in err and "MotorSaturationWarning" not in err, err[-2000:]
    rc, _, err = got["replay"]
    assert rc == 0 and got["html"] > 10_000, err[-2000:]
    s = got["summary"]
    assert not s["oscillation"]["oscillating"]
    assert s["drives"]["over"] == [], s["drives"]["over"]
    sp = load_scenario(path).force.setpoint
    t, lam = got["t"], got["lambda_h"][:, 0]
    assert np.abs(lam[t >= 0.5] - sp).max() < 0.02 * sp
