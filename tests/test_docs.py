"""The documentation runs: the code in docs/usage.md executes, and docs/deviations.md covers every
error of the paper notes."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
USAGE = ROOT / "docs" / "usage.md"
DEVIATIONS = ROOT / "docs" / "deviations.md"

_BLOCK = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.DOTALL | re.MULTILINE)


def python_blocks(text: str) -> list[str]:
    """The bodies of the ```python fenced blocks of a markdown text, in order."""
    return [m.group(1) for m in _BLOCK.finditer(text)]


def test_usage_has_code_with_asserts():
    """The usage guide has python blocks, and they check what they show."""
    blocks = python_blocks(USAGE.read_text(encoding="utf-8"))
    assert len(blocks) >= 6
    assert sum(b.count("assert ") for b in blocks) >= 20


def test_usage_snippets_run(monkeypatch):
    """Every python block of docs/usage.md runs, in order, in one namespace, from the repo root,
    and its asserts hold."""
    monkeypatch.chdir(ROOT)
    namespace: dict = {"__name__": "usage_md"}
    for i, code in enumerate(python_blocks(USAGE.read_text(encoding="utf-8")), start=1):
        try:
            exec(compile(code, f"{USAGE.name}[block {i}]", "exec"), namespace)
        except AssertionError as e:
            pytest.fail(f"an assert of python block {i} of {USAGE} fails: {e!r}\n{code}")
    assert os.getcwd() == str(ROOT)


@pytest.mark.parametrize("number", range(1, 19))
def test_deviations_cover_every_paper_note(number):
    """docs/deviations.md has an entry for each error 1..18 of the paper notes."""
    text = DEVIATIONS.read_text(encoding="utf-8")
    assert re.search(rf"\b(?:note|error)s? {number}\b", text, re.IGNORECASE), (
        f"docs/deviations.md does not mention paper-notes error {number} "
        f"(write 'note {number}' in its entry)")


def _fenced(text: str, lang: str, contains: str) -> str:
    """The body of the first ```LANG fenced block of a markdown text that contains a string."""
    for m in re.finditer(rf"^```{lang}[ \t]*\n(.*?)^```[ \t]*$", text, re.DOTALL | re.MULTILINE):
        if contains in m.group(1):
            return m.group(1)
    raise AssertionError(f"no ```{lang} block with {contains!r}")


def test_the_docs_controller_runs_from_a_scenario_as_printed(tmp_path):
    """docs/usage.md's MyController block saved as my_controller.py and its my_scenario.toml
    beside it run through `mobman simulate` as printed: the scenario's gains reach the class
    as keyword arguments (its other arguments keep their defaults), and a misspelt gain gives
    the error the docs quote."""
    import json

    from mobman_pin.cli.main import main
    from mobman_pin.exceptions import ScenarioError
    from mobman_pin.scenarios import load_scenario
    from mobman_pin.scenarios.runner import build

    text = USAGE.read_text(encoding="utf-8")
    folder = tmp_path.resolve()
    (folder / "my_controller.py").write_text(_fenced(text, "python", "class MyController"))
    scenario = _fenced(text, "toml", 'name = "my_controller.py:MyController"')
    (folder / "my_scenario.toml").write_text(scenario)
    assert main(["simulate", str(folder / "my_scenario.toml"), "--out", str(folder / "run"),
                 "--quiet"]) == 0
    summary = json.loads((folder / "run" / "summary.json").read_text())
    assert summary["controller_source"] == {
        "spec": "my_controller.py:MyController", "kind": "file", "class": "MyController",
        "path": str(folder / "my_controller.py")}
    assert "error" not in summary and summary["duration_s"] == 1.0
    c = build(load_scenario(folder / "my_scenario.toml")).controller
    assert (type(c).__name__, c.K_p, c.K_v, c.K_fI, c.K_d) == ("MyController", 6.0, 5.0, 20.0,
                                                               10.0)
    quoted = re.search(r"\(`(controller\.gains\.K_pp: .*?) \.\.\.`\)", text, re.DOTALL)
    assert quoted, "docs/usage.md quotes the error of a misspelt gain"
    (folder / "bad.toml").write_text(scenario.replace("K_p = 6.0", "K_pp = 6.0"))
    with pytest.raises(ScenarioError) as ei:
        build(load_scenario(folder / "bad.toml"))
    assert " ".join(quoted.group(1).split()) in str(ei.value)
