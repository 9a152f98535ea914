"""The README is for users (issue 34, point 2): at most 200 lines, the two commands as CI runs
them, the problem, a use from Python (run here) and from the shell, the pictures of what comes
out, links into the docs that resolve; the engines' figures and measurement notes live in
docs/performance.md and docs/design.md, not in it.

The README's TIAGo dual scenario is run by tests/test_robot_loader.py and
tests/test_command_matrix.py; its generated blocks are checked by tests/test_statements.py.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
TEXT = README.read_text(encoding="utf-8")
MAX_LINES = 200


def _fenced(lang: str) -> list[str]:
    return re.findall(rf"^```{lang}[ \t]*\n(.*?)^```[ \t]*$", TEXT, re.S | re.M)


def test_it_is_short() -> None:
    assert len(TEXT.splitlines()) <= MAX_LINES


def test_it_holds_the_two_commands_as_ci_runs_them() -> None:
    sh = "\n".join(_fenced("sh"))
    assert re.search(r"^make run\s+#", sh, re.M) and re.search(r"^make test\s+#", sh, re.M)
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    assert re.search(r"^run: ", makefile, re.M) and re.search(r"^test: ", makefile, re.M)
    assert re.search(r"^docs: ", makefile, re.M)
    assert re.search(r"^\s*make test\b", (ROOT / ".ci" / "run").read_text(), re.M)
    assert "make docs" in TEXT and "site/index.html" in TEXT  # how to build and open the site


def test_the_problem_is_one_display_equation() -> None:
    math = _fenced("math")
    assert len(math) == 1
    for term in (r"M(q)", r"\lambda_h", r"L_a \dot I"):
        assert term in math[0]


def test_the_pictures_exist_and_are_images() -> None:
    from PIL import Image

    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", TEXT)
    assert len(images) >= 2
    assert "docs/images/replay_frame.png" in images and "docs/images/paper_positions.png" in images
    for rel in images:
        with Image.open(ROOT / rel) as im:
            assert im.format == "PNG" and im.width >= 600 and im.height >= 400, rel


def test_every_relative_link_resolves() -> None:
    links = [m for m in re.findall(r"\]\(([^)]+)\)", TEXT) if "://" not in m]
    assert len(links) >= 12
    for link in links:
        path = link.split("#", 1)[0]
        assert (ROOT / path).exists(), link
    for page in ("usage", "new-robot", "scenarios", "campaigns", "design", "performance"):
        assert f"(docs/{page}.md)" in TEXT, page


def test_the_measurements_moved_to_the_docs() -> None:
    perf = (ROOT / "docs" / "performance.md").read_text(encoding="utf-8")
    design = (ROOT / "docs" / "design.md").read_text(encoding="utf-8")
    for moved, where in (("| what | measured | target | floor | note |", perf),
                         ("| robot (tests/data/any_robot) |", perf),
                         ("Where the 0.54 s of 2026-12-18 went", perf),
                         ("Two engines run the same closed loop", design),
                         ("    mobman_pin/    the library", design)):
        assert moved in where, moved
        assert moved not in TEXT, moved


def test_the_python_example_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (code,) = _fenced("python")
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md[python]", "exec"), {"__name__": "readme"})
    assert (tmp_path / "runs" / "paper-py" / "summary.json").is_file()
