"""Atomic writes (mobman_pin.io): a failure mid-write keeps the old content and leaves no temp."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from mobman_pin import io as mio
from mobman_pin.io import atomic_write, atomic_write_bytes, atomic_write_dir, atomic_write_text


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_write_creates_folders_replaces_and_sets_normal_permissions(tmp_path: Path) -> None:
    """A new file appears with open()'s permissions; a second write replaces it."""
    out = tmp_path / "a" / "b" / "f.txt"
    assert atomic_write_text(out, "one\n") == out
    assert atomic_write_text(out, "two\n") == out
    assert out.read_bytes() == b"two\n"
    assert stat.S_IMODE(out.stat().st_mode) == 0o666 & ~_umask()
    assert sorted(p.name for p in out.parent.iterdir()) == ["f.txt"]
    assert atomic_write_bytes(out, b"\x00\x01") == out
    assert out.read_bytes() == b"\x00\x01"


def test_failure_mid_write_keeps_the_old_file_and_no_temp(tmp_path: Path) -> None:
    """An exception after half the content is written leaves the old file as it was."""
    out = tmp_path / "f.bin"
    atomic_write_bytes(out, b"old content")

    def half_then_fail(f) -> None:
        f.write(b"new con")
        f.flush()
        tmp = [p for p in tmp_path.iterdir() if p.name != "f.bin"]
        assert len(tmp) == 1 and tmp[0].read_bytes() == b"new con"  # really mid-write
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError, match="No space left"):
        atomic_write(out, half_then_fail)
    assert out.read_bytes() == b"old content"
    assert [p.name for p in tmp_path.iterdir()] == ["f.bin"]


def test_failure_of_the_rename_keeps_the_old_file(tmp_path: Path, monkeypatch) -> None:
    """If the final rename fails, the old file stays and the temporary file is removed."""
    out = tmp_path / "f.txt"
    atomic_write_text(out, "old")

    def broken(src, dst) -> None:
        raise OSError(5, "I/O error")

    monkeypatch.setattr(mio.os, "replace", broken)
    with pytest.raises(OSError, match="I/O error"):
        atomic_write_text(out, "new")
    monkeypatch.undo()
    assert out.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["f.txt"]


def test_interrupt_mid_write_is_cleaned_up(tmp_path: Path) -> None:
    """A KeyboardInterrupt (not an Exception) during the write also leaves no temporary file."""
    out = tmp_path / "f.txt"

    def interrupted(f) -> None:
        f.write(b"x")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(out, interrupted)
    assert list(tmp_path.iterdir()) == []


def test_dir_write_replaces_a_folder_as_a_whole(tmp_path: Path) -> None:
    """A folder write creates the folder; a second one replaces it, stale files included."""
    out = tmp_path / "run"
    atomic_write_dir(out, lambda d: (d / "a.txt").write_text("1"))
    (out / "stale").write_text("x")
    atomic_write_dir(out, lambda d: (d / "b.txt").write_text("2"))
    assert sorted(p.name for p in out.iterdir()) == ["b.txt"]
    assert stat.S_IMODE(out.stat().st_mode) == 0o777 & ~_umask()
    assert [p.name for p in tmp_path.iterdir()] == ["run"]


def test_dir_write_failing_midway_keeps_the_old_folder(tmp_path: Path) -> None:
    """A fill that fails after writing some files leaves the old folder intact, no temp."""
    out = tmp_path / "run"
    atomic_write_dir(out, lambda d: (d / "a.txt").write_text("old"))

    def fill(d: Path) -> None:
        (d / "a.txt").write_text("new")
        raise RuntimeError("failed halfway")

    with pytest.raises(RuntimeError, match="halfway"):
        atomic_write_dir(out, fill)
    assert (out / "a.txt").read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["run"]


def test_dir_swap_failure_restores_the_old_folder(tmp_path: Path, monkeypatch) -> None:
    """If moving the new folder into place fails, the old one is moved back."""
    out = tmp_path / "run"
    atomic_write_dir(out, lambda d: (d / "a.txt").write_text("old"))
    real = os.replace
    calls: list[str] = []

    def flaky(src, dst) -> None:
        calls.append(Path(dst).name)
        if len(calls) == 2:  # 1: old folder aside, 2: new folder into place
            raise OSError(5, "I/O error")
        real(src, dst)

    monkeypatch.setattr(mio.os, "replace", flaky)
    with pytest.raises(OSError, match="I/O error"):
        atomic_write_dir(out, lambda d: (d / "a.txt").write_text("new"))
    monkeypatch.undo()
    assert (out / "a.txt").read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["run"]


def test_dir_write_refuses_a_file(tmp_path: Path) -> None:
    """A destination that is a file is refused before anything is written."""
    f = tmp_path / "run"
    f.write_text("not a folder")
    with pytest.raises(NotADirectoryError, match="not a folder"):
        atomic_write_dir(f, lambda d: None)
    assert f.read_text() == "not a folder"
    assert [p.name for p in tmp_path.iterdir()] == ["run"]
