"""Atomic file and folder writes: every output of mobman-pin goes through these functions.

A file is written to a hidden temporary file in its destination folder (``.<name>.<random>.tmp``),
flushed to disk, and renamed over the destination with :func:`os.replace`, which is atomic on
POSIX and Windows when both names are on one file system. A reader therefore sees the old file
or the new one, never a half-written one; if writing fails, the old file is left as it was and
the temporary file is removed.

A folder (a run folder) is built the same way: filled in a hidden temporary sibling folder, then
swapped into place; the previous folder is moved aside first and deleted only once the new one
is in place, and moved back if the swap fails. A caller's ``check`` sees the previous folder
just before it is moved aside, and raises to keep it (a run folder replaces only a previous
run: :func:`mobman_pin.results.checks.check_replaceable`).

A destination that is a symbolic link is written through: the file or folder it points to is
replaced (the temporary sibling is made beside that target, on its file system), and the link
stays as it was. A folder that is a mount point cannot be swapped (a rename cannot move it):
:func:`atomic_write_dir` refuses it before ``fill`` runs.

New files get the permissions ``0o666`` less the process umask, as :func:`open` would give them
(:func:`tempfile.mkstemp` alone would leave them ``0o600``).
"""

from __future__ import annotations

import errno
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

__all__ = ["atomic_write", "atomic_write_bytes", "atomic_write_dir", "atomic_write_text", "through_links"]

PathLike = str | os.PathLike[str]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _fsync_dir(folder: Path) -> None:
    """Flushes a folder's entries (the rename) to disk, where the platform allows it."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # pragma: no cover - e.g. Windows cannot open folders
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - some file systems refuse fsync on folders
        pass
    finally:
        os.close(fd)


def through_links(path: PathLike) -> Path:
    """The path a write to ``path`` replaces: its target when it is a symbolic link.

    Args:
        path: A destination file or folder.

    Returns:
        ``path`` itself (absolute) when it is no symbolic link; otherwise the absolute path the
        link leads to (links of links followed), which need not exist yet.
    """
    p = Path(path).absolute()
    return Path(os.path.realpath(p)) if p.is_symlink() else p


def atomic_write(path: PathLike, write: Callable[[BinaryIO], object]) -> Path:
    """Writes a file atomically through a callback that writes to a binary file object.

    Args:
        path: The destination file; its folder is created if missing. A symbolic link is
            written through (its target is replaced, the link kept).
        write: Called once with the open temporary file (binary mode); whatever it writes
            becomes the file's content, e.g. ``lambda f: fig.savefig(f, format="png")``.

    Returns:
        The destination path (as given: the link, when it is one).

    Raises:
        OSError: If the folder cannot be created or the file cannot be written; the previous
            file (if any) is unchanged and no temporary file is left behind. Any exception
            raised by ``write`` propagates the same way.
    """
    given = Path(path)
    path = through_links(given)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)
    return given


def atomic_write_bytes(path: PathLike, data: bytes) -> Path:
    """Writes bytes to a file atomically.

    Args:
        path: The destination file; its folder is created if missing.
        data: The content.

    Returns:
        The destination path.

    Raises:
        OSError: As :func:`atomic_write`; the previous file is kept.
    """
    return atomic_write(path, lambda f: f.write(data))


def atomic_write_text(path: PathLike, text: str, encoding: str = "utf-8") -> Path:
    """Writes text to a file atomically (no newline translation).

    Args:
        path: The destination file; its folder is created if missing.
        text: The content.
        encoding: The text encoding.

    Returns:
        The destination path.

    Raises:
        OSError: As :func:`atomic_write`; the previous file is kept.
    """
    return atomic_write_bytes(path, text.encode(encoding))


def atomic_write_dir(path: PathLike, fill: Callable[[Path], object], *,
                     check: Callable[[Path], object] | None = None) -> Path:
    """Creates or replaces a folder atomically: fills a temporary sibling, then swaps it in.

    Args:
        path: The destination folder; its parent is created if missing. An existing folder
            is replaced as a whole (files that ``fill`` does not write disappear). A symbolic
            link is written through: the folder it points to is replaced, the link kept.
        fill: Called once with the empty temporary folder; writes the folder's files there
            (plain writes suffice: nothing is visible at ``path`` until ``fill`` returns).
        check: Called with ``path`` just before an existing folder there is moved aside; it
            raises to keep that folder (e.g.
            :func:`mobman_pin.results.checks.check_replaceable`: only a previous output of
            the same kind may be replaced). The exception propagates as ``fill``'s would.

    Returns:
        The destination folder (as given: the link, when it is one).

    Raises:
        NotADirectoryError: If ``path`` exists and is not a folder.
        OSError: If the folder cannot be written or swapped (e.g. it is a mount point, which
            a rename cannot move; refused before ``fill`` runs); the previous folder (if any)
            is unchanged and no temporary folder is left behind. Any exception raised by
            ``fill`` propagates the same way.
    """
    given = Path(path)
    target = through_links(given)
    if target.exists() and not target.is_dir():
        raise NotADirectoryError(f"{target} exists and is not a folder")
    if target.is_dir() and os.path.ismount(target):
        raise OSError(errno.EBUSY, f"{target} is a mount point: a folder written as a whole "
                                   f"cannot replace it; write into a new folder inside it",
                      str(target))
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
    try:
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp creates 0o700
        fill(tmp)
        _swap_into_place(tmp, target, check)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _fsync_dir(target.parent)
    return given


def _swap_into_place(tmp: Path, target: Path,
                     check: Callable[[Path], object] | None = None) -> None:
    """Renames ``tmp`` to ``target``, moving an existing ``target`` aside until it is done.

    An existing ``target`` is first passed to ``check(target)``, which raises to keep it.
    """
    if not target.exists():
        os.replace(tmp, target)
        return
    if check is not None:
        check(target)
    old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
    os.rmdir(old)  # only the unique name is needed
    os.replace(target, old)
    try:
        os.replace(tmp, target)
    except BaseException:
        os.replace(old, target)
        raise
    shutil.rmtree(old, ignore_errors=True)
