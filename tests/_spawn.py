"""Processes the tests start: each in its own session, watched through its output, and killed
with its whole process group when the test ends (passed, failed or interrupted).

The ``spawn`` fixture (tests/conftest.py imports it from here) is a :class:`Spawner`::

    def test_x(spawn):
        child = spawn([sys.executable, "-m", "mobman_pin.cli", "simulate", ...], tty_stderr=True)
        child.wait_for(r"simulating", "stderr")      # a sign the program gives, not a sleep
        child.interrupt()                            # SIGINT to its process group (Ctrl-C)
        code, out, err = child.finish()

A child is started with ``start_new_session=True``: it leads a new process group, so
``os.killpg`` reaches it and everything it started (a shell's pipeline, a Dask nanny's worker,
a multiprocessing pool). At teardown the fixture kills every group it started with SIGKILL and
reaps the leaders; :func:`kill_all_left` (called at the end of the session) kills any group
still registered (a child of a module-scoped helper, or of a test whose teardown never ran).

Waiting is for output: reader threads drain each pipe (so a chatty child never blocks on a
full pipe) and :meth:`Child.wait_for` blocks until a line matches, the child exits, or a
deadline of minutes passes. With ``tty_stderr=True`` the child's stderr is a pseudo-terminal,
so a progress bar that draws only on a terminal (mobman's, mobman_pin/sim/progress.py) draws.
"""

from __future__ import annotations

import errno
import fcntl
import os
import pty
import re
import signal
import struct
import subprocess
import sys
import termios
import threading
import time
import weakref
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import pytest

#: Default limit [s] for a sign to appear or a child to exit: generous (a loaded 2-core machine
#: can be 10x slower than a quiet one); a passing test never waits for it.
PATIENCE = 300.0

_LIVE: weakref.WeakSet[Child] = weakref.WeakSet()

# a launcher that puts SIGINT back to its default before starting the command: a child of a
# process that ignores SIGINT (a background job of a non-interactive shell, e.g. `make test &`)
# would inherit SIGINT ignored, and Python (and mobman) keep it so
_SIGINT_DEFAULT = ("import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); "
                   "os.execvp(sys.argv[1], sys.argv[1:])")


class _Stream:
    """One output of a child (a pipe or a pty master), drained by a thread into a buffer."""

    def __init__(self, name: str, fd: int, changed: threading.Condition) -> None:
        self.name = name
        self.fd = fd
        self.data = bytearray()
        self.eof = False
        self._changed = changed
        self.thread = threading.Thread(target=self._drain, name=f"spawn-{name}", daemon=True)
        self.thread.start()

    def _drain(self) -> None:
        while True:
            try:
                chunk = os.read(self.fd, 65536)
            except OSError as e:  # a pty master reads EIO once the child's side is closed
                if e.errno not in (errno.EIO, errno.EBADF):
                    raise
                chunk = b""
            with self._changed:
                if chunk:
                    self.data += chunk
                else:
                    self.eof = True
                self._changed.notify_all()
            if not chunk:
                return

    def text(self) -> str:
        return self.data.decode("utf-8", "replace")

    def close(self) -> None:
        self.thread.join(timeout=10)
        if self.thread.is_alive():  # a process outside the group still holds the other end:
            return  # keep the fd (closing it under a blocked read could let the number be reused)
        try:
            os.close(self.fd)
        except OSError:
            pass


class Child:
    """A process a test started, leader of its own process group.

    Attributes:
        popen: the :class:`subprocess.Popen`.
        pid: its pid, which is also its process group's id.
    """

    def __init__(self, argv: Sequence[str], *, tty_stderr: bool = False,
                 stdout: Any = subprocess.PIPE, stderr: Any = subprocess.PIPE,
                 **popen_kw: Any) -> None:
        self.argv = [str(a) for a in argv]
        self._changed = threading.Condition()
        self.streams: dict[str, _Stream] = {}
        slave = None
        if tty_stderr:
            master, slave = pty.openpty()
            # a terminal of 100 x 30: tqdm sizes its bar from it (a new pty says 0 x 0)
            fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 30, 100, 0, 0))
            stderr = slave
        argv_run = self.argv
        if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
            argv_run = [sys.executable, "-c", _SIGINT_DEFAULT, *self.argv]
        try:
            self.popen = subprocess.Popen(argv_run, stdin=popen_kw.pop("stdin", subprocess.DEVNULL),
                                          stdout=stdout, stderr=stderr, start_new_session=True,
                                          **popen_kw)
        except BaseException:
            if slave is not None:
                os.close(master)
                os.close(slave)
            raise
        _LIVE.add(self)
        self.pid = self.popen.pid
        self.started = time.monotonic()
        if self.popen.stdout is not None:
            self.streams["stdout"] = _Stream("stdout", os.dup(self.popen.stdout.fileno()),
                                             self._changed)
            self.popen.stdout.close()
        if slave is not None:
            os.close(slave)  # the child holds its own copy: its exit closes the pty
            self.streams["stderr"] = _Stream("stderr", master, self._changed)
        elif self.popen.stderr is not None:
            self.streams["stderr"] = _Stream("stderr", os.dup(self.popen.stderr.fileno()),
                                             self._changed)
            self.popen.stderr.close()

    # ------------------------------------------------------------------------------ output

    def output(self, stream: str = "stderr") -> str:
        """What the child wrote on ``stream`` ("stdout" or "stderr") so far."""
        with self._changed:
            return self.streams[stream].text() if stream in self.streams else ""

    def describe(self, tail: int = 4000) -> str:
        """The command, its state and the end of each output, for a failure message."""
        state = "running" if self.popen.poll() is None else f"exit {self.popen.returncode}"
        parts = [f"$ {' '.join(self.argv)}  [pid {self.pid}, {state}, "
                 f"{time.monotonic() - self.started:.1f} s]"]
        for name in self.streams:
            text = self.output(name)
            parts.append(f"--- {name} ({len(text)} chars){' ...' if len(text) > tail else ''}\n"
                         f"{text[-tail:]}")
        return "\n".join(parts)

    def wait_for(self, pattern: str | re.Pattern[str], stream: str = "stderr",
                 timeout: float = PATIENCE, start: int = 0) -> re.Match[str]:
        """Blocks until ``pattern`` (a regular expression, searched in MULTILINE mode) matches
        the child's ``stream`` from character ``start`` on; returns the match.

        Fails (AssertionError, with the child's output) if the stream ends or the child exits
        without it, or after ``timeout`` seconds.
        """
        rx = re.compile(pattern, re.M) if isinstance(pattern, str) else pattern
        deadline = time.monotonic() + timeout
        s = self.streams[stream]
        with self._changed:
            while True:
                m = rx.search(s.text(), start)
                if m is not None:
                    return m
                if s.eof or self.popen.poll() is not None and all(
                        x.eof for x in self.streams.values()):
                    raise AssertionError(f"the child ended its {stream} without "
                                         f"{rx.pattern!r}:\n{self.describe()}")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"no {rx.pattern!r} on the child's {stream} within "
                                         f"{timeout:g} s:\n{self.describe()}")
                # woken by new output; the 1 s bound only re-checks whether the child exited
                self._changed.wait(min(left, 1.0))

    def wait_until(self, ready: Callable[[], Any], what: str, timeout: float = PATIENCE,
                   poll: float = 0.05) -> Any:
        """Polls ``ready()`` (e.g. "the second part file is there") until it returns a truthy
        value, which it returns; fails if the child exits first or after ``timeout`` [s].

        For a sign the program leaves outside its output (a file it writes)."""
        deadline = time.monotonic() + timeout
        while True:
            value = ready()
            if value:
                return value
            if self.popen.poll() is not None:
                raise AssertionError(f"the child exited before {what}:\n{self.describe()}")
            if time.monotonic() > deadline:
                raise AssertionError(f"not {what} within {timeout:g} s:\n{self.describe()}")
            with self._changed:  # output wakes it early; else it looks again after `poll`
                self._changed.wait(poll)

    # ------------------------------------------------------------------------------ ending

    def alive(self) -> bool:
        return self.popen.poll() is None

    def signal_group(self, sig: int) -> None:
        """Sends ``sig`` to the child's process group (nothing if the group is gone)."""
        try:
            os.killpg(self.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    def interrupt(self) -> None:
        """Ctrl-C: SIGINT to the child's process group, as a terminal sends it (the child must
        still be running: a signal to a finished run would test nothing)."""
        assert self.alive(), f"the child ended before the interrupt:\n{self.describe()}"
        self.signal_group(signal.SIGINT)

    def finish(self, timeout: float = PATIENCE) -> tuple[int, str, str]:
        """Waits for the child to exit and its outputs to end; (exit code, stdout, stderr).

        Fails after ``timeout`` [s] (the teardown then kills the group)."""
        try:
            self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"the child did not exit within {timeout:g} s:\n"
                                 f"{self.describe()}") from None
        for s in self.streams.values():
            s.thread.join(timeout=timeout)  # a grandchild holding the pipe: the group kill ends it
        return self.popen.returncode, self.output("stdout"), self.output("stderr")

    def kill(self) -> None:
        """SIGKILL to the whole process group, then reaps the leader and closes the outputs."""
        self.signal_group(signal.SIGKILL)
        try:
            self.popen.wait(timeout=60)
        except subprocess.TimeoutExpired:  # pragma: no cover - a process in uninterruptible IO
            pass
        for s in self.streams.values():
            s.close()
        _LIVE.discard(self)


class Spawner:
    """Starts :class:`Child` processes and kills them all (with their groups) in :meth:`close`.

    The ``spawn`` fixture is one of these per test.
    """

    def __init__(self) -> None:
        self.children: list[Child] = []

    def __call__(self, argv: Sequence[str], **kw: Any) -> Child:
        """Starts ``argv`` in a new session; keyword arguments as :class:`Child`
        (``tty_stderr``, and Popen's ``cwd``, ``env``, ``stdout``, ``stderr``...)."""
        child = Child(argv, **kw)
        self.children.append(child)
        return child

    def run(self, argv: Sequence[str], timeout: float = PATIENCE, **kw: Any
            ) -> subprocess.CompletedProcess[str]:
        """Runs ``argv`` to its end, like ``subprocess.run(capture_output=True, text=True)``;
        a child still running after ``timeout`` [s] fails the test, and its group is killed."""
        child = self(argv, **kw)
        try:
            code, out, err = child.finish(timeout)
        finally:
            child.kill()  # anything the command left running in its group
        return subprocess.CompletedProcess(child.argv, code, out, err)

    def close(self) -> None:
        for child in reversed(self.children):
            child.kill()


def kill_all_left() -> None:
    """Kills every child still registered (end of the session: a last safety net)."""
    for child in list(_LIVE):
        child.kill()


@pytest.fixture
def spawn(request: pytest.FixtureRequest) -> Iterator[Spawner]:
    """Start processes with ``spawn(argv, ...)``: each in its own session; at teardown (also
    when the test failed) every process group the test started is killed, and on a failure the
    report shows each child's command and the end of its output."""
    spawner = Spawner()
    try:
        yield spawner
    finally:
        for child in spawner.children:
            request.node.add_report_section("teardown", f"child {child.pid}", child.describe())
        spawner.close()
