"""The ``spawn`` fixture (tests/_spawn.py): a test that fails leaves no process behind.

A small test file is generated and run by pytest in a subprocess: its test starts a long-lived
python child (which starts a grandchild, both writing their pids to a file), waits for the
child's ``ready`` line, and then fails an assert. After that inner pytest returns (failed), both
processes must be gone. The same test with a plain ``subprocess.Popen`` is the control: there
the child outlives the failed test, so the check below can tell the difference.
"""

from __future__ import annotations

import os
import select
import signal
import sys
import textwrap
import threading
import uuid
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent

_INNER = '''
import subprocess
import sys

MARK = {mark!r}
PIDS = {pids!r}
# the child: starts a grandchild (in its process group), writes both pids, says ready, sleeps
SLEEPER = """
import os, subprocess, sys, time
g = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)", sys.argv[2]])
with open(sys.argv[1], "w") as f:
    f.write(f"{{os.getpid()}} {{g.pid}}")
print("ready", flush=True)
time.sleep(600)
"""


def test_deliberately_failing(spawn):
    argv = [sys.executable, "-c", SLEEPER, PIDS, MARK]
    if {use_fixture!r}:
        spawn(argv).wait_for("^ready", "stdout")
    else:
        p = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
        assert p.stdout.readline() == "ready\\n"
    assert 1 + 1 == 3, "deliberately failing"
'''


def _running(pid: int, mark: str) -> bool:
    """Whether ``pid`` is a live (not zombie) process of ours (its command line has ``mark``)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
    except (FileNotFoundError, ProcessLookupError):
        return False
    state = stat[stat.rindex(")") + 2]
    return state not in "ZX" and mark in cmdline


def _exits(pid: int, mark: str, timeout: float = 60.0) -> bool:
    """Whether ``pid`` (a process of ours) is gone or exits within ``timeout`` [s]: waits on a
    pidfd, which becomes readable when the process ends."""
    if not _running(pid, mark):
        return True
    try:
        fd = os.pidfd_open(pid)
    except ProcessLookupError:
        return True
    try:
        return bool(select.select([fd], [], [], timeout)[0])
    finally:
        os.close(fd)


def _with_mark(mark: str) -> list[int]:
    """The live processes whose command line holds ``mark``."""
    return [int(d.name) for d in Path("/proc").iterdir()
            if d.name.isdigit() and _running(int(d.name), mark)]


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc (Linux)")
@pytest.mark.parametrize("use_fixture", [True, False], ids=["spawn", "plain-popen"])
def test_a_failing_test_leaves_no_process_behind(tmp_path, spawn, use_fixture):
    mark = f"mobman-spawn-test-{uuid.uuid4().hex}"
    pids = tmp_path / "pids.txt"
    (tmp_path / "pytest.ini").write_text("[pytest]\n")
    (tmp_path / "conftest.py").write_text(
        f"import sys\nsys.path.insert(0, {str(TESTS)!r})\n"
        "from _spawn import spawn  # noqa: E402,F401\n")
    (tmp_path / "test_inner.py").write_text(textwrap.dedent(_INNER).format(
        mark=mark, pids=str(pids), use_fixture=use_fixture))
    # the inner pytest itself through our spawn: if it hangs, this test's teardown kills it
    # (and, in the control case, the child it left in its process group)
    inner = spawn([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                   "-p", "no:xdist", "test_inner.py"], cwd=tmp_path)
    try:
        code, out, err = inner.finish()
        assert code == 1 and "1 failed" in out and "deliberately failing" in out, \
            inner.describe()
        child, grandchild = map(int, pids.read_text().split())
        if not use_fixture:  # the control: the child and its grandchild outlived the test
            assert _running(child, mark) and _running(grandchild, mark)
            return
        assert f"child {child}" in out and "ready" in out  # the report shows its output
        # both were killed before the inner pytest returned; SIGKILL reaches the grandchild
        # (not the inner pytest's child) asynchronously: its exit is awaited (usually gone)
        assert _exits(child, mark) and _exits(grandchild, mark)
        assert _with_mark(mark) == []
    finally:  # whatever happened, leave none of them running
        for pid in _with_mark(mark):
            os.kill(pid, signal.SIGKILL)


@pytest.mark.skipif(threading.current_thread() is not threading.main_thread(),
                    reason="sets a signal handler (main thread only)")
def test_a_child_gets_sigint_even_when_the_tests_ignore_it(spawn):
    """Under a parent that ignores SIGINT (a background job of a shell: `make test &`) a child
    would inherit it ignored, and mobman would keep it so: spawn starts children with SIGINT
    back to its default, so the Ctrl-C tests test what a terminal's user gets."""
    probe = [sys.executable, "-c", "import signal; print(signal.getsignal(signal.SIGINT))"]
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        ignored = spawn(probe)
    finally:
        signal.signal(signal.SIGINT, old)
    code, out, _ = ignored.finish()
    assert code == 0 and "default_int_handler" in out, ignored.describe()
