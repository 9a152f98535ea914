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
