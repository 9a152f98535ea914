"""Statements about runs in the docs are written by code (tools/docs_statements.py, a repository
tool that cogapp runs) from named windows of runs: each generated block of README.md and
docs/*.md is regenerated here and compared with the file, and the window helpers are checked
against direct computations."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
FIX = "regenerate them with: .venv/bin/python tools/docs_statements.py"


def _tool():
    """tools/docs_statements.py, imported as the module ``docs_statements``."""
    if "docs_statements" not in sys.modules:
        spec = importlib.util.spec_from_file_location("docs_statements",
                                                      ROOT / "tools" / "docs_statements.py")
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        sys.modules["docs_statements"] = mod
        spec.loader.exec_module(mod)
    return sys.modules["docs_statements"]


st = _tool()


@pytest.fixture(scope="module")
def ctx():
    return st.Context()


def test_window_helpers_against_direct_computations():
    t = np.linspace(0.0, 20.0, 2001)
    x = np.sin(t) * np.exp(-0.1 * t)
    m = (t >= 15.0) & (t <= 20.0)
    assert st.window_max(t, x, 15.0) == pytest.approx(np.abs(x[m]).max(), rel=0)
    assert st.window_max(t, x, 15.0, 18.0) == pytest.approx(
        np.abs(x[(t >= 15.0) & (t <= 18.0)]).max(), rel=0)
    mean, std = st.mean_std(t, x, 5.0)
    assert mean == pytest.approx(x[t >= 5.0].mean()) and std == pytest.approx(x[t >= 5.0].std())
    assert np.isnan(st.window_max(t, x, 25.0))


def test_every_block_names_a_statement_and_the_docs_have_them():
    seen = set()
    for name in st.DOC_FILES:
        text = (ROOT / name).read_text(encoding="utf-8")
        for block, _ in st.blocks(text):
            assert block in st.STATEMENTS, (name, block)
            seen.add(block)
    assert seen == set(st.STATEMENTS)
    with pytest.raises(KeyError, match="nope"):
        st.regenerate('<!-- [[[cog statement("nope") ]]] -->\n<!-- [[[end]]] -->', st.Context())


def test_cog_rewrites_a_block_and_leaves_the_rest():
    """cogapp writes a statement's text between the markers, and nothing else changes; the
    generator is not part of the installed package."""
    ctx = st.Context()
    ctx.runs[("paper", None, 1.0, None)] = (None, {})
    text = ("before\n<!-- [[[cog statement(\"campaign-bench\") ]]] -->\nold\n"
            "<!-- [[[end]]] -->\nafter\n")
    new = st.regenerate(text, ctx)
    body = st.campaign_bench(ctx)
    assert new == text.replace("old\n", body) and st.blocks(new) == [("campaign-bench", body)]
    assert not (ROOT / "mobman_pin" / "figures" / "statements.py").exists()


@pytest.mark.parametrize("name", st.DOC_FILES)
def test_the_docs_statements_are_what_the_runs_give(name, ctx):
    """Each generated block is what its statement computes now."""
    path = ROOT / name
    text = path.read_text(encoding="utf-8")
    new = st.regenerate(text, ctx, name)
    for (b, old_body), (_, new_body) in zip(st.blocks(text), st.blocks(new), strict=True):
        assert old_body == new_body, f"{name}: block {b} is out of date; {FIX}"


def test_the_nominal_statement_against_an_independent_computation(ctx):
    """The README's numbers on the nominal run, recomputed here from the run's arrays
    (maxima over the stated windows), appear in its text as written."""
    res, _ = ctx.run("paper")
    t = res["t"]
    text = st.nominal_summary(ctx)
    force = np.abs(res["lambda_h"] - res["lambda_d"]).max(axis=1)
    track = np.sqrt(((res["zeta"] - res["zeta_d"]) ** 2).sum(axis=1))
    assert f"within {force[t >= 1.0].max():.3g} N" in text
    assert f"at most {track[t >= 5.0].max():.3g} (max over 5–20 s" in text
    assert f"{track[t >= 15.0].max():.3g} over 15–20 s" in text
    k = list(res.info["motor_joints"]).index("arm_joint2")
    i = res["I"][t >= 5.0, k]
    bullet = st.robust_findings(ctx)
    assert re.search(rf"{i.mean():.3g} ± {i.std():.2g} A", bullet)
