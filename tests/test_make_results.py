"""Results from a clean commit (issue 34, point 1): ``make results`` (tools/make_results.py).

The tool refuses a working tree with changes (unless ``--allow-dirty``), and each stored record
holds its provenance: the commit, the clean flag, the machine and its load. docs/realism.md's
tables and docs/performance.md's robots' table are generated blocks (tools/docs_tables.py) that
must match the stored data (docs/data/realism/results.json, docs/data/any_robot.json), as
tests/test_statements.py checks the other blocks.
"""

from __future__ import annotations

import importlib.util
import json
import re
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _tool(name: str) -> ModuleType:
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / f"{name}.py")
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    return sys.modules[name]


mr = _tool("make_results")
dt = _tool("docs_tables")


@pytest.fixture
def repo(tmp_path: Path) -> Path:
    """A git repository with one commit (a tracked file, an ignored folder)."""
    def git(*a: str) -> None:
        subprocess.run(["git", *a], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "a.txt").write_text("a\n")
    (tmp_path / ".gitignore").write_text("/ignored/\n")
    git("add", "a.txt", ".gitignore")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "one")
    return tmp_path


def test_a_clean_tree_passes_and_is_recorded_clean(repo: Path) -> None:
    (repo / "ignored").mkdir()
    (repo / "ignored" / "run.npz").write_text("x")  # ignored files do not count
    assert mr.check_tree(False, cwd=repo) == []
    prov = mr.provenance([], cwd=repo)
    assert re.fullmatch(r"[0-9a-f]{40}", prov["commit"]) and prov["clean"] is True
    assert prov["machine"]["cpus"] >= 1 and prov["machine"]["cpu"]
    assert len(prov["load_before"]) == 3
    done = mr.finish(prov)
    assert len(done["load_after"]) == 3 and done["wall_s"] >= 0 and "started" not in done


@pytest.mark.parametrize("change", ["modified", "untracked"])
def test_a_dirty_tree_is_refused_unless_allowed(repo: Path, change: str) -> None:
    if change == "modified":
        (repo / "a.txt").write_text("b\n")
    else:
        (repo / "new.py").write_text("x = 1\n")
    with pytest.raises(mr.DirtyTreeError, match="uncommitted change.*--allow-dirty") as e:
        mr.check_tree(False, cwd=repo)
    assert ("a.txt" if change == "modified" else "new.py") in str(e.value)
    changes = mr.check_tree(True, cwd=repo)
    assert len(changes) == 1
    assert mr.provenance(changes, cwd=repo)["clean"] is False


def test_main_refuses_a_dirty_tree_before_any_step(monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    ran: list[str] = []
    monkeypatch.setattr(mr, "tree_changes", lambda cwd=mr.ROOT: [" M mobman_pin/io.py"])
    monkeypatch.setattr(mr, "STEPS", {"models": lambda changes: ran.append("models")})
    assert mr.main(["--only", "models"]) == 1
    assert "mobman_pin/io.py" in capsys.readouterr().err and ran == []
    assert mr.main(["--only", "models", "--allow-dirty"]) == 0
    assert ran == ["models"]


def test_the_makefile_has_the_target() -> None:
    text = (ROOT / "Makefile").read_text(encoding="utf-8")
    assert re.search(r"^results: .*\n\t\$\(BIN\)/python tools/make_results.py", text, re.M)
    assert re.search(r"^\.PHONY:.*\bresults\b", text, re.M)  # results/ is also a folder


@pytest.mark.parametrize("kind", ["realism", "robots", "engines", "erd", "gym"])
def test_the_stored_data_records_its_provenance(kind: str) -> None:
    data = dt.load()[kind]
    prov = data["provenance"]
    assert re.fullmatch(r"[0-9a-f]{40}", prov["commit"]) and isinstance(prov["clean"], bool)
    assert prov["machine"]["cpus"] and prov["load_before"] and prov["load_after"]
    if kind == "realism":
        assert len(data["results"]) == data["meta"]["runs"] == 99
        assert not any("series" in r for r in data["results"])  # stored small
    elif kind == "engines":  # both benchmarks' rows, each with its target and floor column
        assert [p["script"] for p in data["parts"]] == ["benchmarks/bench_engines.py",
                                                        "benchmarks/bench_one_engine.py",
                                                        "benchmarks/bench_stepping.py",
                                                        "benchmarks/bench_gym.py"]
        assert all(set(r) == {"what", "measured", "target", "floor", "note"}
                   for p in data["parts"] for r in p["rows"]) and len(data["parts"][1]["rows"]) == 3
    elif kind == "erd":  # one row a robot of the corpus
        from_tree = {p.stem for d in ("erd", "any_robot")
                     for p in (ROOT / "tests" / "data" / d).glob("*.toml")}
        assert {r["name"] for r in data["rows"]} == from_tree, (
            "docs/data/erd.json is not the corpus of tests/data: make results --only erd")
    elif kind == "gym":  # the example's search and its two episodes (the figure's series)
        s = data["search"]
        assert len(s["history"]) == s["options"]["generations"] and s["evaluations"] > 1
        assert data["before"]["return"] == pytest.approx(s["baseline_return"], rel=1e-9)
        assert data["after"]["return"] == pytest.approx(s["best_return"], rel=1e-9)
        assert (ROOT / "docs" / "figures" / "gym_residual.png").is_file()
    else:
        assert len(data["rows"]) == 7


@pytest.mark.parametrize("doc", dt.DOC_FILES, ids=lambda p: p.name)
def test_the_tables_are_what_the_stored_data_gives(doc: Path) -> None:
    text = doc.read_text(encoding="utf-8")
    assert dt.BLOCK.search(text)
    assert dt.regenerate(text, dt.load(), str(doc)) == text, (
        f"{doc.name}'s tables differ from the stored data in docs/data/: regenerate them with "
        f".venv/bin/python tools/docs_tables.py")


def test_every_table_of_the_studies_is_a_block() -> None:
    realism = dt.DOC_FILES[0].read_text(encoding="utf-8")
    names = {m.group("name") for m in dt.BLOCK.finditer(realism) if m.group("kind") == "realism"}
    assert names == set(dt.tables()["realism"]), names
    perf = dt.DOC_FILES[1].read_text(encoding="utf-8")
    for kind in ("robots", "engines"):
        names = {m.group("name") for m in dt.BLOCK.finditer(perf) if m.group("kind") == kind}
        assert names == set(dt.tables()[kind]) - {"gym"}, (kind, names)  # gym: in docs/gym.md
    robots = dt.DOC_FILES[2].read_text(encoding="utf-8")
    names = {m.group("name") for m in dt.BLOCK.finditer(robots) if m.group("kind") == "erd"}
    assert names == set(dt.tables()["erd"]), names
    gym = dt.DOC_FILES[3].read_text(encoding="utf-8")
    names = {m.group("name") for m in dt.BLOCK.finditer(gym) if m.group("kind") == "gym"}
    assert names == set(dt.tables()["gym"]), names
    assert {m.group("name") for m in dt.BLOCK.finditer(gym) if m.group("kind") == "engines"} == {
        "gym"}  # bench_gym's speed table
    # and no table of the studies is left pasted outside a block
    for text in (realism, perf, robots, gym):
        outside = dt.BLOCK.sub("", text)
        assert not re.search(r"^\| (force_noise|encoder_counts|delay|recovery|robot \(tests|what|robot \| lines)",
                             outside, re.M)


def test_a_changed_engine_figure_changes_the_table() -> None:
    data = json.loads(json.dumps(dt.load()))
    text = dt.DOC_FILES[1].read_text(encoding="utf-8")
    data["engines"]["parts"][0]["rows"][0]["measured"] = "9.876 s"
    assert "| 9.876 s |" in dt.regenerate(text, data) and "9.876 s" not in text


def test_a_block_that_names_no_table_is_an_error() -> None:
    with pytest.raises(KeyError, match="nope"):
        dt.regenerate('<!-- [[[cog realism("nope") ]]] -->\n<!-- [[[end]]] -->\n', dt.load())


def test_a_changed_result_changes_the_table() -> None:
    data = json.loads(json.dumps(dt.load()))
    text = dt.DOC_FILES[0].read_text(encoding="utf-8")
    r = next(x for x in data["realism"]["results"] if x["factor"] == "delay"
             and x["value"] == 4 and x["controller"] == "robust")
    r["force_max_after_1s"] = 0.001
    assert "0.001 N (ok)" in dt.regenerate(text, data) and "0.001 N (ok)" not in text


def test_every_step_runs_a_script_that_exists() -> None:
    """Each step's scripts are in the tree (a renamed tool would fail only at `make results`)."""
    import inspect

    for name, step in mr.STEPS.items():
        scripts = re.findall(r'"((?:tools|benchmarks|examples)/[a-z_]+\.py)"', inspect.getsource(step))
        assert scripts, name
        for s in scripts:
            assert (ROOT / s).is_file(), (name, s)
