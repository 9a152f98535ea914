"""Checks an installed (non-editable) mobman-pin, run with that environment's Python from a
folder outside the repository: by .ci/wheel.sh and tests/test_packaging.py.

    python tests/_installed_check.py --repo REPO --out RUN_DIR [--duration S]

It fails (exit 1, the reason on stderr) unless:

* mobman_pin is imported from the environment, not from the repository;
* ``mobman_pin.controllers`` imports and no top-level ``controllers`` package is installed;
* the shipped URDF and scenario folders are the package data;
* every shipped robot (``robot_names()``) loads, and every shipped scenario loads and builds;
* the compiled engine loads without a warning and agrees with the Python model;
* ``mobman simulate <shipped paper.toml> --out RUN_DIR --duration S --quiet`` writes the run
  folder (summary.json, trajectory.npz, manifest.json, scenario.toml) covering S seconds;
* the wheel was installed without extras (``pip install mobman_pin-*.whl``): matplotlib, dask,
  distributed, pyarrow and pandas are not installed, and ``mobman campaign <a shipped campaign
  file> --out DIR`` (with and without ``--no-report``) and ``mobman reproduce`` exit 1 with one
  ``error: ...`` line naming ``pip install 'mobman-pin[campaigns]'`` (or ``[figures]``),
  writing nothing.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import subprocess
import sys
import warnings
from pathlib import Path


def _check(cond: bool, what: str) -> None:
    if not cond:
        print(f"installed-package check failed: {what}", file=sys.stderr)
        sys.exit(1)
    print(f"ok: {what}")


#: The optional packages (the campaigns and figures extras), absent from a bare install.
OPTIONAL = ("matplotlib", "dask", "distributed", "pyarrow", "pandas")


def _check_without_extras(mobman: Path, scenarios: Path, work: Path) -> None:
    """The bare install (no extras): the optional packages are absent, and the commands that
    need them say which extra to install."""
    for name in OPTIONAL:
        try:
            __import__(name)
        except ImportError:
            _check(True, f"`import {name}` fails (installed without extras)")
        else:
            _check(False, f"`import {name}` fails (installed without extras), but it imports")
    campaign = scenarios / "campaigns" / "paper_small.toml"
    _check(campaign.is_file(), f"the shipped campaign file {campaign}")
    runs = [
        (["campaign", str(campaign), "--out", str(work / "campaign")],
         "pip install 'mobman-pin[campaigns,figures]'"),
        (["campaign", str(campaign), "--out", str(work / "campaign"), "--no-report"],
         "pip install 'mobman-pin[campaigns]'"),
        (["reproduce", "--out", str(work / "paper"), "--quiet"],
         "pip install 'mobman-pin[figures]'"),
    ]
    for argv, wanted in runs:
        cmd = [str(mobman), *argv]
        p = subprocess.run(cmd, capture_output=True, text=True)
        err = p.stderr.strip()
        _check(p.returncode == 1 and err.startswith("error: ") and "\n" not in err
               and wanted in err and "Traceback" not in err,
               f"`{' '.join(cmd)}` exits 1 with one line naming {wanted} (exit {p.returncode}, "
               f"stderr: {err[-2000:]})")
    _check(not (work / "campaign").exists() and not (work / "paper").exists(),
           "and writes nothing")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repo", required=True, help="the source checkout, which must not be used")
    ap.add_argument("--out", required=True, help="the run folder to write")
    ap.add_argument("--duration", type=float, default=0.05, help="simulated time [s]")
    args = ap.parse_args()
    repo = Path(args.repo).resolve()

    import numpy as np

    import mobman_pin

    pkg = Path(mobman_pin.__file__).resolve().parent
    _check(repo not in pkg.parents, f"mobman_pin comes from the environment ({pkg})")
    import mobman_pin.controllers as controllers

    _check(Path(controllers.__file__).resolve().parent == pkg / "controllers",
           "mobman_pin.controllers is installed inside the package")
    _check(importlib.util.find_spec("controllers") is None,
           "no top-level 'controllers' package is installed")

    from mobman_pin import resources

    _check(resources.urdf_dir() == pkg / "data" / "urdf", f"URDF data in {resources.urdf_dir()}")
    _check(resources.scenario_dir() == pkg / "data" / "scenarios",
           f"scenarios in {resources.scenario_dir()}")

    from mobman_pin.robot import load_robot, robot_names

    for name in robot_names():
        r = load_robot(name)
        _check(r.nv > 0, f"robot {name!r} loads (nv = {r.nv})")

    from mobman_pin.scenarios import load_scenario
    from mobman_pin.scenarios.runner import build

    names = resources.scenario_names()
    _check({"paper", "ur5", "panda", "tiago"} <= set(names), f"shipped scenarios {names}")
    setups = {}
    for name in names:
        setups[name] = build(load_scenario(resources.scenario_path(name)))
        _check(True, f"scenario {name!r} loads and builds")

    from mobman_pin.sim import _engine

    with warnings.catch_warnings():
        warnings.simplefilter("error", _engine.CompiledEngineWarning)
        _check(_engine.available(), "the compiled engine loads")
    model = setups["paper"].plant.model
    cm = _engine.compiled_model(model)
    q, v = setups["paper"].q0, np.linspace(-0.5, 0.5, model.n)
    t_py, t_c = model.evaluate(q, v), cm.evaluate(q, v)
    err = max(float(np.abs(t_c[k] - getattr(t_py, k)).max()) for k in ("M", "H", "L", "Z", "M_L"))
    _check(err < 1e-9, f"compiled terms agree with Python (max difference {err:.2e})")

    out = Path(args.out)
    paper = resources.scenario_path("paper")
    mobman = Path(sys.executable).parent / "mobman"
    cmd = [str(mobman), "simulate", str(paper), "--out", str(out), "--duration",
           str(args.duration), "--quiet"]
    p = subprocess.run(cmd, capture_output=True, text=True)
    print(p.stdout, end="")
    _check(p.returncode == 0, f"`{' '.join(cmd)}` exits 0 (stderr: {p.stderr.strip()[-2000:]})")
    for f in ("summary.json", "trajectory.npz", "manifest.json", "scenario.toml"):
        _check((out / f).is_file(), f"the run folder has {f}")
    summary = json.loads((out / "summary.json").read_text())
    _check(abs(summary["duration_s"] - args.duration) < 1e-6,
           f"the run covers {summary['duration_s']} s")
    from mobman_pin.results import load

    res = load(out)
    t = np.asarray(res["t"])
    _check(abs(float(t[-1]) - args.duration) < 1e-6, f"trajectory.npz ends at t = {t[-1]:.4g} s")
    _check_without_extras(mobman, resources.scenario_dir(), out.parent)
    print("installed-package check passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
