"""A damaged entry of the composed-robot cache (issue 34, point 4).

Before, a deeply nested JSON entry or a valid JSON entry with a field missing ended in a Python
traceback that did not mention the cache. Now every damaged entry (deeply nested, a field
missing or of the wrong type, truncated, huge, edited after it was written) is set aside
(renamed ``<name>.damaged``, its bytes kept), the robot is composed again and stored anew, and
one warning line says so, naming the entry.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from collections.abc import Callable
from pathlib import Path

import pytest

from mobman_pin.exceptions import strict
from mobman_pin.robot import cache, load_robot
from mobman_pin.robot.cache import MAX_ENTRY_BYTES, CacheEntryWarning

ROBOT = "paper"


@pytest.fixture
def cache_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    folder = tmp_path / "cache"
    monkeypatch.setenv("MOBMAN_CACHE_DIR", str(folder))
    monkeypatch.delenv("MOBMAN_NO_CACHE", raising=False)
    return folder


def _robot_entry(folder: Path) -> Path:
    """The one entry of the composed robot (the cache holds nothing else)."""
    entries = sorted(folder.glob("*.json"))
    assert len(entries) == 1, entries
    return entries[0]


def _nested(path: Path) -> None:
    path.write_text("[" * 200_000 + "]" * 200_000)


def _field_missing(path: Path) -> None:
    entry = json.loads(path.read_text())
    del entry["value"]["urdf"]
    path.write_text(json.dumps(entry))


def _wrong_type(path: Path) -> None:
    entry = json.loads(path.read_text())
    entry["value"]["locked"] = ["not", "a", "table"]
    path.write_text(json.dumps(entry))


def _no_value(path: Path) -> None:
    entry = json.loads(path.read_text())
    del entry["value"]
    path.write_text(json.dumps(entry))


def _edited(path: Path) -> None:  # valid JSON, every field there, the URDF text changed
    entry = json.loads(path.read_text())
    entry["value"]["urdf"] = entry["value"]["urdf"].replace("<robot", "<robot_x", 1)
    path.write_text(json.dumps(entry))


def _truncated(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _huge(path: Path) -> None:
    with open(path, "r+b") as f:  # sparse: no disk used
        f.truncate(MAX_ENTRY_BYTES + 1)


def _not_an_object(path: Path) -> None:
    path.write_text("[1, 2, 3]")


DAMAGES: dict[str, tuple[Callable[[Path], None], str]] = {
    "deeply nested JSON": (_nested, "nested too deeply"),
    "a field missing": (_field_missing, "'urdf' of its value is missing"),
    "a field of the wrong type": (_wrong_type, "'locked' of its value has the wrong type"),
    "no value": (_no_value, "its value is missing"),
    "edited": (_edited, "does not match its SHA-256"),
    "truncated": (_truncated, "not JSON"),
    "huge": (_huge, "more than the"),
    "a JSON list": (_not_an_object, "a JSON list"),
}


@pytest.mark.parametrize("damage", list(DAMAGES))
def test_a_damaged_entry_is_set_aside_and_the_robot_composed_again(damage: str,
                                                                   cache_dir: Path) -> None:
    fresh = load_robot(ROBOT)
    entry = _robot_entry(cache_dir)
    make, why = DAMAGES[damage]
    make(entry)
    damaged = entry.read_bytes() if damage != "huge" else None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        robot = load_robot(ROBOT)
    ours = [w for w in caught if issubclass(w.category, CacheEntryWarning)]
    assert len(ours) == 1, [str(w.message) for w in caught]
    msg = str(ours[0].message)
    assert str(entry) in msg and why in msg and "set aside as" in msg and "composed again" in msg
    assert "\n" not in msg
    # the robot is the one composed from its URDF
    assert robot.joint_names == fresh.joint_names
    assert robot.to_urdf(cache_dir.parent / "a.urdf").read_text() == \
        fresh.to_urdf(cache_dir.parent / "b.urdf").read_text()
    # set aside, not deleted: the damaged bytes kept beside a new, valid entry
    aside = entry.with_name(entry.name + ".damaged")
    assert aside.is_file()
    if damaged is not None:
        assert aside.read_bytes() == damaged
    else:
        assert aside.stat().st_size == MAX_ENTRY_BYTES + 1
    assert _robot_entry(cache_dir) == entry
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the new entry is read without a word
        assert load_robot(ROBOT).joint_names == fresh.joint_names


def test_a_second_damage_keeps_the_first_set_aside(cache_dir: Path) -> None:
    load_robot(ROBOT)
    entry = _robot_entry(cache_dir)
    for n in (1, 2):
        entry.write_text(f"{{damage {n}")
        with pytest.warns(CacheEntryWarning, match="set aside"):
            load_robot(ROBOT)
    assert entry.with_name(entry.name + ".damaged").read_text() == "{damage 1"
    assert entry.with_name(entry.name + ".damaged-2").read_text() == "{damage 2"


def test_the_warning_stays_a_warning_under_strict(cache_dir: Path) -> None:
    load_robot(ROBOT)
    _truncated(_robot_entry(cache_dir))
    with strict(), pytest.warns(CacheEntryWarning):
        load_robot(ROBOT)


def test_an_unreadable_entry_is_composed_again_and_left_in_place(cache_dir: Path,
                                                                  monkeypatch) -> None:
    load_robot(ROBOT)
    entry = _robot_entry(cache_dir)
    real = Path.read_bytes

    def refuse(self: Path) -> bytes:
        if self == entry:
            raise PermissionError(13, "Permission denied", str(self))
        return real(self)

    monkeypatch.setattr(Path, "read_bytes", refuse)
    calls: list[int] = []
    value = cache.cached("probe", ["x"], lambda: calls.append(1) or {"urdf": "<robot/>"},
                         fields={"urdf": str})
    assert value == {"urdf": "<robot/>"} and calls == [1]
    assert not list(cache_dir.glob("*.damaged*"))


def test_the_command_line_says_it_in_one_line(cache_dir: Path) -> None:
    env = {**os.environ, "MOBMAN_CACHE_DIR": str(cache_dir), "COLUMNS": "100"}
    script = Path(sys.executable).with_name("mobman")
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "mobman_pin.cli"]
    first = subprocess.run([*cmd, "describe", ROBOT], capture_output=True, text=True, env=env,
                           timeout=120)
    assert first.returncode == 0, first.stderr
    _field_missing(_robot_entry(cache_dir))
    out = subprocess.run([*cmd, "describe", ROBOT], capture_output=True, text=True, env=env,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert "Traceback" not in out.stderr
    lines = [ln for ln in out.stderr.splitlines() if "cache entry" in ln]
    assert len(lines) == 1 and lines[0].startswith("warning: the composed-robot cache entry")
    assert out.stdout == first.stdout
