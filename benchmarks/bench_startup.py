"""Start-up cost: wall time of ``import mobman_pin``, ``mobman --help`` and loading a robot, each in
a fresh process (best of 5), beside a bare ``python -c pass`` (the interpreter's own start-up).

With ``--blas`` it also runs a short ``mobman simulate`` (0.25 s of the paper scenario) with the
CLI's default of one BLAS thread and with two, and prints wall and CPU time of each (best of 3):
a threaded BLAS shows as CPU time beyond the wall time (its threads spin on small matrices).

Run: ``.venv/bin/python benchmarks/bench_startup.py [--blas]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
MOBMAN = str(Path(PY).with_name("mobman"))


def _run(cmd: list[str], env: dict[str, str] | None = None) -> tuple[float, float]:
    """(wall time [s], CPU time of the child [s]) of one run of ``cmd``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, cwd=ROOT,
                   env={**os.environ, **(env or {})})
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def best(cmd: list[str], n: int = 5, env: dict[str, str] | None = None) -> tuple[float, float]:
    """The run with the least wall time of ``n``: (wall [s], CPU [s])."""
    return min((_run(cmd, env) for _ in range(n)), key=lambda r: r[0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--blas", action="store_true", help="also time simulate with 1 and 2 "
                        "BLAS threads")
    args = parser.parse_args()
    print(f"# start-up, best of 5, wall time ({platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.2f})")
    cases = [
        ("python -c pass", [PY, "-c", "pass"]),
        ("import mobman_pin", [PY, "-c", "import mobman_pin"]),
        ("mobman --help", [MOBMAN, "--help"]),
        ("import numpy, pinocchio", [PY, "-c", "import numpy, pinocchio"]),
        ("load_robot('paper')", [PY, "-c", "import mobman_pin; mobman_pin.load_robot('paper')"]),
    ]
    for label, cmd in cases:
        wall, _ = best(cmd)
        print(f"{label:<26} {wall * 1e3:8.0f} ms")
    if args.blas:
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [MOBMAN, "simulate", "scenarios/paper.toml", "--out", f"{tmp}/run", "--quiet",
                   "--duration", "0.25"]
            print("# mobman simulate scenarios/paper.toml --duration 0.25, best of 3")
            for label, env in (("1 BLAS thread (default)", None),
                               ("2 BLAS threads", {k: "2" for k in (
                                   "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")})):
                wall, cpu = best(cmd, 3, env)
                print(f"{label:<26} wall {wall:6.2f} s   cpu {cpu:6.2f} s")


if __name__ == "__main__":
    main()
