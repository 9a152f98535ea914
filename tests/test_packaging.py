"""Packaging: the pin pin, the shipped data's resolution, and a built wheel in a fresh venv.

The wheel test (marked ``wheel``) builds the wheel with build isolation, installs it into a new
venv without extras (as .ci/wheel.sh does) and runs tests/_installed_check.py there from a
folder outside the repository (every shipped robot and scenario loads, the compiled engine
loads, `mobman simulate` on the shipped paper scenario writes its run folder, the extras'
packages are absent and `mobman campaign` / `mobman reproduce` name the extra to install). It
reuses the wheel of $MOBMAN_WHEEL when set (.ci/run builds one with .ci/wheel.sh); without it,
it builds one when $CI or $MOBMAN_TEST_WHEEL is set (about 3 min here) and is skipped otherwise.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
import venv
from pathlib import Path

import pytest

import mobman_pin
from mobman_pin import resources
from mobman_pin.robot import shipped_urdf_dir

ROOT = Path(__file__).resolve().parents[1]


def _pins() -> dict[str, str]:
    py = tomllib.loads((ROOT / "pyproject.toml").read_text())

    def pin_of(reqs):
        found = [r.split("==", 1)[1].strip() for r in reqs
                 if r.replace(" ", "").startswith("pin==")]
        assert len(found) == 1, f"expected one exact pin==X.Y.Z in {reqs}"
        return found[0]

    return {
        "build-system.requires": pin_of(py["build-system"]["requires"]),
        "project.dependencies": pin_of(py["project"]["dependencies"]),
        "cmake.define.MOBMAN_PIN_VERSION": py["tool"]["scikit-build"]["cmake"]["define"][
            "MOBMAN_PIN_VERSION"],
    }


def test_pin_is_pinned_to_one_version_everywhere():
    """The extension links pin's unversioned libpinocchio_default.so: build and run must use
    one exact pin version, and it must be the one installed here."""
    import pinocchio

    pins = _pins()
    assert len(set(pins.values())) == 1, pins
    assert pinocchio.__version__ == pins["project.dependencies"]


def test_built_extension_records_the_pin_it_was_built_with():
    from mobman_pin.sim import _engine

    if _engine.load_core() is None:
        pytest.skip(f"compiled engine unavailable: {_engine.unavailable_reason()}")
    from mobman_pin import _build_info, _core

    assert _build_info.PINOCCHIO_VERSION == _core.PINOCCHIO_VERSION == _pins()[
        "project.dependencies"]


def test_license_is_an_spdx_string():
    """The SPDX string form (no deprecated license table)."""
    py = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert py["project"]["license"] == "BSD-3-Clause"


def test_shipped_folders_from_the_source_tree():
    """In a source checkout (editable install) the shipped files are the repository's own."""
    pkg = Path(mobman_pin.__file__).resolve().parent
    assert pkg.parent == ROOT, "these tests run against the source tree"
    assert resources.urdf_dir() == ROOT / "urdf" == shipped_urdf_dir()
    assert resources.scenario_dir() == ROOT / "scenarios"
    assert resources.scenario_names() == sorted(p.stem for p in (ROOT / "scenarios").glob("*.toml"))
    assert resources.scenario_path("paper") == ROOT / "scenarios" / "paper.toml"
    assert resources.scenario_path("paper.toml") == ROOT / "scenarios" / "paper.toml"


def test_unknown_shipped_scenario_names_the_shipped_ones():
    from mobman_pin.exceptions import ScenarioError

    with pytest.raises(ScenarioError, match=r"no shipped scenario 'nope'.*'paper'"):
        resources.scenario_path("nope")


def test_package_data_layout_is_preferred(tmp_path, monkeypatch):
    """An installed wheel has mobman_pin/data/{urdf,scenarios}: those win over a folder beside
    the package (site-packages/urdf could be another project's), which must hold our files."""
    pkg = tmp_path / "site" / "mobman_pin"
    (pkg / "data" / "urdf").mkdir(parents=True)
    (pkg / "data" / "urdf" / "paper_robot.urdf").write_text("<robot/>")
    (pkg / "data" / "scenarios").mkdir(parents=True)
    (pkg / "data" / "scenarios" / "paper.toml").write_text("")
    (tmp_path / "site" / "scenarios").mkdir()  # a stray folder beside the package
    monkeypatch.setattr(resources, "_PACKAGE", pkg)
    assert resources.urdf_dir() == pkg / "data" / "urdf"
    assert resources.scenario_dir() == pkg / "data" / "scenarios"
    (pkg / "data" / "scenarios" / "paper.toml").unlink()
    from mobman_pin.exceptions import ScenarioError

    with pytest.raises(ScenarioError, match="shipped scenario folder is missing"):
        resources.scenario_dir()


def test_controllers_live_in_the_package_namespace():
    import mobman_pin.controllers as c

    assert Path(c.__file__).resolve().parent == ROOT / "controllers"
    assert c.__name__ == "mobman_pin.controllers"
    assert (ROOT / "mobman_pin" / "controllers").is_symlink()


def _wheel(tmp_path_factory) -> Path:
    given = os.environ.get("MOBMAN_WHEEL")
    if given:
        p = Path(given)
        assert p.is_file(), f"MOBMAN_WHEEL={given} is not a file"
        return p
    if not (os.environ.get("CI") or os.environ.get("MOBMAN_TEST_WHEEL")):
        pytest.skip("building a wheel takes minutes: set MOBMAN_TEST_WHEEL=1 (CI sets CI, or "
                    "MOBMAN_WHEEL to a built wheel)")
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(out),
                    str(ROOT)], check=True)
    (whl,) = out.glob("mobman_pin-*.whl")
    return whl


@pytest.mark.wheel
def test_wheel_in_a_fresh_venv_runs_the_shipped_paper_scenario(tmp_path, tmp_path_factory):
    whl = _wheel(tmp_path_factory)
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True).create(env_dir)
    py = env_dir / "bin" / "python"
    # no extras: _installed_check.py checks that the campaigns and figures packages are absent
    subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-compile", str(whl)], check=True)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    p = subprocess.run([str(py), str(ROOT / "tests" / "_installed_check.py"), "--repo", str(ROOT),
                        "--out", str(elsewhere / "run"), "--duration", "0.05"],
                       cwd=elsewhere, env=env, capture_output=True, text=True)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    assert "installed-package check passed" in p.stdout
    assert (elsewhere / "run" / "summary.json").is_file()


def test_cli_lists_and_resolves_shipped_scenarios(tmp_path, capsys):
    from mobman_pin.cli.main import _scenario_file, main

    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    assert str(ROOT / "scenarios") in out and "  paper" in out
    assert _scenario_file("paper") == str(ROOT / "scenarios" / "paper.toml")
    assert _scenario_file("my.toml") == "my.toml"  # a path stays a path (even a missing one)
    assert main(["simulate", "nope", "--out", str(tmp_path / "run")]) == 1
    assert "no shipped scenario 'nope'" in capsys.readouterr().err
