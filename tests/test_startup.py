"""Start-up stays light: ``import mobman_pin`` and ``mobman --help`` load none of the heavy
libraries (checked by the modules a fresh interpreter has loaded, not by timing).

What a Ctrl-C during the start-up does is tested in tests/test_faults.py (from the moment
``main()`` runs; the package patches no interpreter hook, so an interrupt while Python is still
importing the package, before ``main``, may print a traceback: docs/faults.md)."""

from __future__ import annotations

import json
import sys

import pytest

HEAVY = ("yourdfpy", "trimesh", "scipy", "meshcat", "matplotlib")
NUMERICAL = ("numpy", "pinocchio")


def _loaded_after(spawn, code: str) -> set[str]:
    """Top-level names of the modules loaded in a fresh interpreter after running ``code``."""
    probe = (f"{code}\nimport json, sys\n"
             "sys.stderr.write('MODULES=' + json.dumps(sorted(sys.modules)) + '\\n')")
    out = spawn.run([sys.executable, "-c", probe])
    assert out.returncode == 0, out.stderr
    line = next(x for x in out.stderr.splitlines() if x.startswith("MODULES="))
    return {m.split(".")[0] for m in json.loads(line[len("MODULES="):])}


def test_probe_sees_what_is_imported(spawn):
    """The probe itself works: importing numpy shows numpy (so an empty result means something)."""
    assert "numpy" in _loaded_after(spawn, "import numpy")


def test_import_mobman_pin_loads_no_heavy_library(spawn):
    """``import mobman_pin`` loads no heavy or numerical library (its API is lazy)."""
    loaded = _loaded_after(spawn, "import mobman_pin")
    assert not loaded & {*HEAVY, *NUMERICAL}, loaded & {*HEAVY, *NUMERICAL}


def test_mobman_help_loads_only_the_standard_library(spawn):
    """``mobman --help`` (and a subcommand's --help) parses arguments with argparse only."""
    for argv in (["--help"], ["simulate", "--help"], ["replay", "--help"]):
        loaded = _loaded_after(
            spawn, "import sys\nfrom mobman_pin.cli.main import main\n"
            f"assert main({argv!r}) == 0")
        assert not loaded & {*HEAVY, *NUMERICAL}, (argv, loaded & {*HEAVY, *NUMERICAL})


@pytest.mark.parametrize("module", [
    "mobman_pin.robot", "mobman_pin.scenarios", "mobman_pin.results", "mobman_pin.io",
    "mobman_pin.model.dynamics", "mobman_pin.replay", "mobman_pin.figures.paper", "mobman_pin.cli.reproduce",
    "mobman_pin.sim.progress", "mobman_pin.cli",
])
def test_modules_load_heavy_libraries_only_when_used(spawn, module):
    """Importing a module loads none of the heavy libraries; they load where they are used."""
    loaded = _loaded_after(spawn, f"import {module}")
    assert not loaded & set(HEAVY), loaded & set(HEAVY)


def test_loading_a_composed_robot_again_needs_no_urdf_library(spawn, tmp_path, monkeypatch):
    """The first load of a robot composes it with yourdfpy (and trimesh, which yourdfpy imports)
    and caches the result by content (mobman_pin/robot/cache.py); a second process loads it
    from the cache without importing either."""
    monkeypatch.setenv("MOBMAN_CACHE_DIR", str(tmp_path / "cache"))
    code = "import mobman_pin\nmobman_pin.load_robot('paper')"
    first = _loaded_after(spawn, code)
    assert "yourdfpy" in first
    second = _loaded_after(spawn, code)
    assert "pinocchio" in second and not second & set(HEAVY), second & set(HEAVY)


def test_simulate_path_sets_single_threaded_blas_before_numpy(spawn):
    """Before numpy loads, single_threaded_blas sets one thread (keeping a user's own setting);
    once numpy is loaded it changes nothing (too late to take effect)."""
    code = """
import json, os, sys
for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.pop(k, None)
os.environ["MKL_NUM_THREADS"] = "3"
from mobman_pin.cli.main import BLAS_THREAD_VARIABLES, single_threaded_blas
first = single_threaded_blas()
env = {k: os.environ.get(k) for k in BLAS_THREAD_VARIABLES}
import numpy
os.environ.pop("OMP_NUM_THREADS")
second = single_threaded_blas()
print(json.dumps([first, env, second, os.environ.get("OMP_NUM_THREADS")]))
"""
    out = spawn.run([sys.executable, "-c", code])
    assert out.returncode == 0, out.stderr
    first, env, second, omp_after = json.loads(out.stdout)
    assert first is True and second is False and omp_after is None
    assert env == {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "3"}
