"""Runs command lines of ``mobman`` in forked child processes of one warm interpreter.

The bad-input corpus (tests/test_bad_inputs.py) runs ~170 command lines that each fail within
a fraction of a second; as ``python -m mobman_pin.cli`` processes, ~0.4 s of each is the
interpreter importing numpy, Pinocchio and the package. This server imports them once, then
for each request forks: the child is a fresh process (its own state, files and exit code)
that runs :func:`mobman_pin.cli.main` on the request's arguments in the request's folder with
its output redirected to files, exactly as the console script would after its imports.

Protocol (JSON lines): stdin gets ``{"argv": [...], "cwd": str, "out": str, "err": str,
"timeout": float}``; stdout answers ``{"returncode": int | null}`` (null: killed at the
timeout).
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time


def _child(req: dict) -> None:
    os.chdir(req["cwd"])
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)  # not the server's request pipe
    os.close(null)
    for fd, path in ((1, req["out"]), (2, req["err"])):
        f = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(f, fd)
        os.close(f)
    sys.stdout = open(1, "w", encoding="utf-8", closefd=False, buffering=1)
    sys.stderr = open(2, "w", encoding="utf-8", closefd=False, buffering=1)
    sys.argv = ["mobman", *req["argv"]]
    from mobman_pin.cli import main

    rc = 1
    try:
        rc = main(req["argv"])
    except SystemExit as e:
        rc = e.code if isinstance(e.code, int) else 1
    except BaseException:  # what the console script would print: a traceback
        import traceback

        traceback.print_exc()
        rc = 1
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(rc)


def _wait(pid: int, timeout: float) -> int | None:
    t_end = time.monotonic() + timeout
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return os.waitstatus_to_exitcode(status)
        if time.monotonic() > t_end:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            return None
        time.sleep(0.002)


def main() -> None:
    import mobman_pin.cli  # noqa: F401  (the imports a command line makes, once)
    import mobman_pin.runner  # noqa: F401

    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        req = json.loads(line)
        pid = os.fork()
        if pid == 0:
            _child(req)
        print(json.dumps({"returncode": _wait(pid, float(req["timeout"]))}), flush=True)


if __name__ == "__main__":
    main()
