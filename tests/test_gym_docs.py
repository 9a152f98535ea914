"""docs/gym.md runs: every python block of the Gymnasium environment's guide, in order."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest

pytest.importorskip("gymnasium")

pytestmark = pytest.mark.xdist_group("gym")

ROOT = Path(__file__).resolve().parents[1]


def test_the_guide_code_runs():
    """Every python block of docs/gym.md runs, in order, in one namespace."""
    import re

    text = (ROOT / "docs" / "gym.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) >= 3
    ns: dict = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for b in blocks:
            exec(compile(b, "docs/gym.md", "exec"), ns)  # noqa: S102
