"""Tests of run folders (mobman_pin.results)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from mobman_pin.exceptions import MobmanError, ResultsError
from mobman_pin.results import load, package_versions, to_jsonable, write_run
from mobman_pin.results import rundir as results


@pytest.fixture
def signals() -> dict[str, tuple[np.ndarray, str]]:
    rng = np.random.default_rng(42)
    n = 50
    return {
        "t": (np.linspace(0.0, 1.0, n), "s"),
        "q": (rng.normal(size=(n, 7)), "m|rad"),
        "I": (rng.normal(size=(n, 4)).astype(np.float32), "A"),
        "saturated": (rng.random((n, 4)) > 0.5, "-"),
        "step": (np.arange(n, dtype=np.int64), "-"),
    }


@pytest.fixture
def summary() -> dict:
    return {
        "final_force_error": np.float64(1.5e-3),
        "steps": np.int64(200000),
        "rms": np.array([1e-3, 2e-3, 3e-3]),
        "ok": np.bool_(True),
        "diverged_at": float("nan"),
        "nested": {"peak": (np.float32(99.5), 7), 3: "int key"},
        "path": Path("results/paper"),
    }


def _leftovers(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith("."))


def test_round_trip(tmp_path, signals, summary):
    """Signals, units, summary and the scenario text come back as written."""
    out = write_run(tmp_path / "run", signals, summary, scenario_text="name = 'x'\n")
    assert out == (tmp_path / "run").absolute()
    assert sorted(p.name for p in out.iterdir()) == [
        "manifest.json", "scenario.toml", "summary.json", "trajectory.npz"]
    r = load(out)
    assert r.keys() == list(signals)
    for name, (arr, unit) in signals.items():
        np.testing.assert_array_equal(r[name], arr)
        assert r[name].dtype == arr.dtype
        assert r.units[name] == unit
        assert name in r
    assert "lambda" not in r
    with pytest.raises(KeyError, match="no signal 'lambda'"):
        r["lambda"]
    assert r.summary["final_force_error"] == 1.5e-3
    assert r.summary["steps"] == 200000
    assert r.summary["rms"] == [1e-3, 2e-3, 3e-3]
    assert r.summary["ok"] is True
    assert r.summary["diverged_at"] is None
    assert r.summary["nested"] == {"peak": [99.5, 7], "3": "int key"}
    assert r.summary["path"] == str(Path("results/paper"))
    assert r.scenario_text == "name = 'x'\n"
    assert r.path == out
    assert _leftovers(tmp_path) == []


def test_manifest_content(tmp_path, signals, summary):
    """The manifest, in the npz and in manifest.json, lists every signal's shape, dtype, unit."""
    out = write_run(tmp_path / "run", signals, summary)
    on_disk = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
    with np.load(out / "trajectory.npz", allow_pickle=False) as data:
        in_npz = json.loads(str(data[results.MANIFEST_KEY]))
        assert set(data.files) == set(signals) | {results.MANIFEST_KEY}
    assert on_disk == in_npz
    assert on_disk["format"] == "mobman-pin-run" and on_disk["version"] == 1
    assert list(on_disk["signals"]) == list(signals)
    assert on_disk["signals"]["q"] == {"shape": [50, 7], "dtype": "<f8", "unit": "m|rad"}
    assert on_disk["signals"]["I"]["dtype"] == "<f4"
    assert on_disk["signals"]["saturated"]["shape"] == [50, 4]
    assert not (out / "scenario.toml").exists()
    assert load(out).scenario_text is None
    assert load(out).manifest == on_disk


def test_summary_is_strict_json(tmp_path, signals, summary):
    """summary.json has no NaN/Infinity tokens, so strict JSON parsers read it."""
    summary["peak"] = -math.inf
    out = write_run(tmp_path / "run", signals, summary)
    text = (out / "summary.json").read_text(encoding="utf-8")
    assert "NaN" not in text and "Infinity" not in text
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict constant {c}"))


def test_replaces_an_existing_run(tmp_path, signals, summary):
    """Writing over a run folder replaces it entirely (no stale files remain)."""
    target = tmp_path / "run"
    write_run(target, signals, summary, scenario_text="old")
    (target / "stale.png").write_bytes(b"x")
    write_run(target, {"t": (np.zeros(3), "s")}, {"second": True})
    r = load(target)
    assert r.keys() == ["t"]
    assert r.summary == {"second": True}
    assert not (target / "stale.png").exists()
    assert not (target / "scenario.toml").exists()
    assert _leftovers(tmp_path) == []


def test_failure_midway_keeps_the_previous_run(tmp_path, signals, summary, monkeypatch):
    """A failure after some files are written leaves no partial folder and the old run intact."""
    target = tmp_path / "run"
    write_run(target, signals, summary, scenario_text="first")

    def boom(path: Path, text: str) -> None:
        assert (path.parent / "trajectory.npz").exists()  # the failure really is midway
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(results, "_write_scenario", boom)
    with pytest.raises(ResultsError, match="No space left"):
        write_run(target, {"t": (np.ones(3), "s")}, {"second": True}, scenario_text="second")
    r = load(target)
    assert r.scenario_text == "first"
    assert r.keys() == list(signals)
    assert _leftovers(tmp_path) == []

    fresh = tmp_path / "fresh"
    with pytest.raises(ResultsError):
        write_run(fresh, signals, summary, scenario_text="x")
    assert not fresh.exists()
    assert _leftovers(tmp_path) == []


def test_failure_in_extra_writer_is_atomic(tmp_path, signals, summary):
    """An exception raised by the extra-files callback propagates and nothing is moved in."""
    target = tmp_path / "run"

    def extra(folder: Path) -> None:
        (folder / "figure.png").write_bytes(b"png")
        raise RuntimeError("plotting failed")

    with pytest.raises(RuntimeError, match="plotting failed"):
        write_run(target, signals, summary, extra=extra)
    assert not target.exists()
    assert _leftovers(tmp_path) == []
    write_run(target, signals, summary, extra=lambda f: (f / "figure.png").write_bytes(b"png"))
    assert (target / "figure.png").read_bytes() == b"png"


def test_failure_while_swapping_restores_the_previous_run(tmp_path, signals, summary,
                                                          monkeypatch):
    """If the final rename fails, the previous run is moved back into place."""
    target = tmp_path / "run"
    write_run(target, signals, summary, scenario_text="first")
    real_replace = results.os.replace
    calls = []

    def flaky(src, dst):
        calls.append((Path(src).name, Path(dst).name))
        if len(calls) == 2:  # 1: old run aside, 2: new run into place
            raise OSError(5, "I/O error")
        return real_replace(src, dst)

    monkeypatch.setattr(results.os, "replace", flaky)
    with pytest.raises(ResultsError, match="I/O error"):
        write_run(target, signals, {"second": True}, scenario_text="second")
    monkeypatch.undo()
    assert load(target).scenario_text == "first"
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize(
    "bad, match",
    [
        ({"q": np.zeros(3)}, "pair"),
        ({"q": (np.zeros(3), 1)}, "pair"),
        ({"q": (np.array(["a", "b"]), "-")}, "numeric"),
        ({"__manifest__": (np.zeros(3), "-")}, "name"),
        ({"a/b": (np.zeros(3), "-")}, "name"),
    ],
)
def test_bad_signals_are_rejected_before_writing(tmp_path, bad, match):
    """Malformed signals raise ResultsError and create nothing."""
    with pytest.raises(ResultsError, match=match):
        write_run(tmp_path / "run", bad, {})
    assert list(tmp_path.iterdir()) == []


def test_unserializable_summary(tmp_path, signals):
    """A summary value with no JSON form is an error that says where it is."""
    with pytest.raises(ResultsError, match=r"summary\.inner\.obj"):
        write_run(tmp_path / "run", signals, {"inner": {"obj": object()}})
    assert list(tmp_path.iterdir()) == []
    assert isinstance(ResultsError("x", "y"), MobmanError)


def test_load_rejects_damaged_folders(tmp_path, signals, summary):
    """Missing files and an npz that disagrees with its manifest are reported."""
    with pytest.raises(ResultsError, match="not a run folder"):
        load(tmp_path)
    out = write_run(tmp_path / "run", signals, summary)
    (out / "summary.json").unlink()
    with pytest.raises(ResultsError, match="summary"):
        load(out)
    with np.load(out / "trajectory.npz") as data:
        arrays = {k: data[k] for k in data.files if k != "q"}
    np.savez(out / "trajectory.npz", **arrays)
    with pytest.raises(ResultsError, match="manifest lists"):
        load(out)


def test_to_jsonable_and_versions():
    """numpy values become plain Python values; package versions are strings or None."""
    assert to_jsonable({"a": np.arange(3), "b": np.float32(0.5)}) == {"a": [0, 1, 2], "b": 0.5}
    assert type(to_jsonable(np.int32(3))) is int
    v = package_versions()
    assert set(v) >= {"mobman-pin", "pin", "numpy", "scipy", "example-robot-data", "python"}
    assert v["numpy"] == np.__version__
    assert all(x is None or isinstance(x, str) for x in v.values())


# -- the scenario copy of a run folder ----------------------------------------------------------

_ROBOT = ('# my robot\n[robot]\nspec = "robots/arm.urdf"   # beside the scenario\n'
          'srdf = "robots/arm.srdf"\n\n[contact]\nframe = "tool"\nnormal = [0.0, 0.0, 1.0]\n'
          'offset = 0.3\n')


def test_scenario_copy_makes_relative_paths_absolute_and_keeps_the_text(tmp_path):
    """The run folder's scenario.toml names the same files as the run (relative paths are
    relative to the scenario's folder, which the copy is not in); comments and layout stay, a
    controller file gets allow_outside (the file is outside the run folder)."""
    import tomllib

    sc = tmp_path / "proj" / "s.toml"
    text = _ROBOT + '\n[controller]\nname = "ctrl/mine.py:Mine"   # my law\ngains = { K_p = 2.0 }\n'
    out = results.scenario_copy(text, sc)
    d = tomllib.loads(out)
    root = (tmp_path / "proj").resolve()
    assert d["robot"]["spec"] == str(root / "robots" / "arm.urdf")
    assert d["robot"]["srdf"] == str(root / "robots" / "arm.srdf")
    assert d["controller"] == {"name": f"{root / 'ctrl' / 'mine.py'}:Mine", "allow_outside": True,
                               "gains": {"K_p": 2.0}}
    assert "# my robot" in out and "# beside the scenario" in out and "# my law" in out
    assert d["contact"] == tomllib.loads(text)["contact"]
    # inline tables, literal strings, a controller already allowed outside
    inline = ("robot = { spec = 'arm.urdf' }\n"
              'controller = { name = "mine.py:Mine", gains = { K_p = 1.0 } }\n')
    d = tomllib.loads(results.scenario_copy(inline, sc))
    assert d["robot"]["spec"] == str(root / "arm.urdf")
    assert d["controller"]["allow_outside"] is True and d["controller"]["gains"] == {"K_p": 1.0}
    allowed = '[controller]\nname = "../x.py:C"\nallow_outside = true\n'
    assert tomllib.loads(results.scenario_copy(allowed, sc))["controller"] == {
        "name": f"{tmp_path.resolve() / 'x.py'}:C", "allow_outside": True}


def test_scenario_copy_leaves_names_and_absolute_paths(tmp_path):
    """Robot names, example-robot-data specs, absolute paths, module controllers: the text as
    it is."""
    for text in ('[robot]\nspec = "paper"\n',
                 '[robot]\nspec = "example-robot-data:ur_description/urdf/ur3_robot.urdf"\n',
                 f'[robot]\nspec = "{tmp_path / "a.urdf"}"\n',
                 '[controller]\nname = "mypkg.laws:Mine"\n', '[controller]\nname = "robust"\n'):
        assert results.scenario_copy(text, tmp_path / "s.toml") == text


def test_scenario_copy_written_anew_when_the_value_is_ambiguous(tmp_path):
    """The same string elsewhere in the file (here: the description) cannot be replaced in
    place: the copy is the table written anew, with the paths absolute and the rest equal."""
    import tomllib

    text = 'name = "x"\ndescription = "arm.urdf"\n[robot]\nspec = "arm.urdf"\n'
    out = results.scenario_copy(text, tmp_path / "s.toml")
    assert out.startswith("# the scenario")
    d = tomllib.loads(out)
    assert d["description"] == "arm.urdf" and d["robot"]["spec"] == str(tmp_path.resolve() / "arm.urdf")


def test_a_run_folders_scenario_copy_runs_from_the_run_folder(tmp_path, monkeypatch):
    """A scenario whose URDF sits beside it: the run folder's copy loads the same robot file
    (from another working directory), though the run folder does not hold the URDF."""
    from mobman_pin.resources import scenario_path, urdf_dir
    from mobman_pin.scenarios import load_scenario
    from mobman_pin.scenarios.runner import run_scenario

    proj = tmp_path / "proj"
    proj.mkdir()
    (proj / "robot.urdf").write_bytes((urdf_dir() / "paper_robot.urdf").read_bytes())
    text = scenario_path("paper").read_text().replace('spec = "paper"', 'spec = "robot.urdf"')
    assert 'spec = "robot.urdf"' in text
    (proj / "s.toml").write_text(text)
    monkeypatch.chdir(tmp_path)
    run_scenario(proj / "s.toml", tmp_path / "run", progress=False, duration=0.02)
    copy = tmp_path / "run" / "scenario.toml"
    assert "[m]" in copy.read_text()  # the paper scenario's comments are kept
    monkeypatch.chdir(proj)
    again = load_scenario(copy)
    assert again.robot.urdf_path == (proj / "robot.urdf").resolve()
    assert again.to_dict()["contact"] == load_scenario(proj / "s.toml").to_dict()["contact"]
