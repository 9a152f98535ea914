"""TOML's table rules explained (issue 34, point 4): an inline table extended later.

``trajectory = { base_x = ... }`` then ``[trajectory.base_theta]`` makes tomllib say "Cannot
declare ('trajectory', 'base_theta') twice", though the table is declared once. The message
now says the rule (TOML forbids adding keys to an inline table later), where the inline table
was written, and how to write it instead; a table really declared twice says so with both
lines. Other TOML errors keep tomllib's words. The CLI cases are in tests/bad_inputs
(toml_inline_table_extended.toml, campaign_inline_table_extended.toml).
"""

from __future__ import annotations

import tomllib

import pytest

from mobman_pin.exceptions import CampaignError, ScenarioError
from mobman_pin.toml_io import loads_toml

EXTENDED = """\
name = "x"
trajectory = { base_x = { kind = "constant", value = 0.0 } }

[trajectory.base_theta]
kind = "constant"
value = 1.0
"""


def _error(text: str, error=ScenarioError) -> Exception:
    with pytest.raises(tomllib.TOMLDecodeError):
        tomllib.loads(text)  # the case is one tomllib refuses
    with pytest.raises(error) as e:
        loads_toml(text, "s.toml", error=error)
    return e.value


def test_the_issues_case_says_the_rule_and_the_fix() -> None:
    e = _error(EXTENDED)
    msg = str(e)
    assert isinstance(e, ScenarioError) and e.key == "trajectory"
    assert "line 4 ([trajectory.base_theta]) adds to trajectory, which line 2 wrote as an " \
           "inline table" in msg
    assert "TOML forbids adding keys to an inline table later" in msg
    assert "write it as a [trajectory.base_x] table instead" in msg
    assert "Cannot declare ('trajectory', 'base_theta') twice" in msg  # tomllib's words kept
    assert msg.endswith("in s.toml") and "\n" not in msg


@pytest.mark.parametrize(("text", "key", "words"), [
    ("a = {b = 1}\n[a.c]\nx = 1\n", "a", ["line 2 ([a.c]) adds to a", "line 1", "[a] table",
                                          "its keys (b)"]),
    ("a = {b = 1}\n[a]\nx = 1\n", "a", ["adds to a", "inline table"]),
    ("a = {b = 1}\n[[a.c]]\nx = 1\n", "a", ["adds to a", "inline table"]),
    ("a = {b = 1}\na.c = 2\n", "a", ["line 2 (a.c = 2) adds to a", "inline table"]),
    ("[t]\na = {b = 1}\n[t.a.c]\nx = 1\n", "t.a", ["adds to t.a, which line 2 wrote as an "
                                                   "inline table", "[t.a] table"]),
    ('x = 1\n"a b" = {c = 1}\n["a b".d]\n', '"a b"', ['["a b"] table']),
    ("a = [1]\n[[a]]\nx = 1\n", "a", ["which line 1 set to an array, not a table"]),
])
def test_inline_tables_and_values_extended_later(text: str, key: str, words: list[str]) -> None:
    e = _error(text)
    assert e.key == key
    for w in words:
        assert w in str(e), (w, str(e))


def test_a_table_declared_twice_names_both_lines() -> None:
    e = _error("[a]\nx = 1\n[b]\n[a]\ny = 2\n")
    assert e.key == "a"
    assert "line 4 ([a]) declares the table [a] a second time (line 1 has the first)" in str(e)
    e = _error("[t]\na.b = 1\n[t.a]\nc = 2\n")
    assert "line 2 has the first: a.b = 1 made it with a dotted key" in str(e)


def test_a_campaign_file_gets_the_same_message() -> None:
    e = _error('name = "c"\nrun = { duration = 0.1 }\n[run.more]\nx = 1\n', CampaignError)
    assert "run" in str(e) and "forbids adding keys to an inline table later" in str(e)


@pytest.mark.parametrize("text", ["a = 1\na = 2\n", "a = 1\n[a.b]\nx = 1\n", "[force\nx = 1\n"])
def test_other_errors_keep_tomllibs_words(text: str) -> None:
    e = _error(text)
    assert e.key == "<file>" and "not valid TOML" in str(e)
