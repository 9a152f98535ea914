"""Where a compiled closed-loop step's time goes, by part (src/mobman/profile.hpp).

For each robot (scenarios/<name>.toml, its controller, the default integrator ab2 unless
``--integrator``), one run of ``--seconds`` simulated with the engine's step profile on gives
the microseconds per step of each part (exclusive times):

    dynamics   the Pinocchio passes: crba with the constraint Jacobians (mass_pass), the bias
               forces with Adot v and Jdot v (velocity_pass), a full evaluate()'s calls
    kkt        the KKT factorization, its solves, the velocity projection, acceleration_change
    terms      the controller's model terms besides their dynamics (evaluate_control)
    law        the control law's update and its current loop's voltage
    electrics  the electrical substeps (implicit current loop, exact current, energy ledger)
    log        the log rows
    contact    the contact stepper besides its KKT and dynamics (unilateral contact, friction)
    sensors    the sensor models
    rest       the integrator's arithmetic, the fault checks, the running figures

(the profiled run with the smallest total of ``--repeat``), then, best of ``--repeat`` runs
with the profile off, the step without the timers' cost, and
the floor: ClosedLoop.pinocchio_floor, the Pinocchio calls that step makes in a C++ loop.

Run: ``.venv/bin/python benchmarks/profile_step.py [--robots paper ur5 panda tiago]
[--write]`` (``--write``: the table into src/README.md between its profile markers, with the
machine's load).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import re
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "src" / "README.md"
PARTS = ("dynamics", "kkt", "terms", "law", "electrics", "log", "contact", "sensors", "rest")
START, END = "<!-- profile_step.py: start -->", "<!-- profile_step.py: end -->"


def _prepared(name: str, seconds: float, integrator: str):
    """(run, steps) of scenarios/<name>.toml prepared for ``seconds`` on the compiled engine."""
    from mobman_pin.scenarios import load_scenario
    from mobman_pin.scenarios.runner import build
    from mobman_pin.sim.compiled import prepare

    sc = load_scenario(ROOT / "scenarios" / f"{name}.toml")
    st = build(sc)
    s = sc.simulation
    st.reference.tabulate(s.dt_control, int(math.ceil(seconds / s.dt_control)) + 1)
    run = prepare(st.plant, st.controller, st.nominal, st.reference, st.q0, st.v0, seconds,
                  dt_sim=s.dt_sim, dt_control=s.dt_control, log_every=s.log_every,
                  integrator=integrator)
    return run, int(round(seconds / s.dt_sim))


def profile(name: str, seconds: float, integrator: str, repeat: int) -> dict:
    """The step's parts [s per step] (the profiled run of ``repeat`` with the smallest total),
    its time unprofiled (best of ``repeat``) and its floor."""
    from mobman_pin.sim import _engine

    core = _engine.load_core()
    parts: dict[str, float] = {}
    for _ in range(repeat):  # the profiled run with the smallest total (a loaded machine)
        run, steps = _prepared(name, seconds, integrator)
        core.set_step_profile(True)
        try:
            run.sim.advance(steps + 1)
            prof = dict(core.step_profile())
        finally:
            core.set_step_profile(False)
        n = max(int(prof.pop("steps")), 1)
        this = {k: prof[k] / n for k in PARTS}
        if not parts or sum(this.values()) < sum(parts.values()):
            parts = this
    best = math.inf
    for _ in range(repeat):
        run, steps = _prepared(name, seconds, integrator)
        t0 = time.perf_counter()
        run.sim.advance(steps + 1)
        best = min(best, (time.perf_counter() - t0) / max(int(run.sim.step), 1))
    run, _ = _prepared(name, 0.5, integrator)
    run.sim.advance(200)  # a state inside the run
    floor = min(run.sim.pinocchio_floor(2000) for _ in range(repeat))
    return {"parts": parts, "profiled": sum(parts.values()), "step": best, "floor": floor}


def table(rows: dict[str, dict], integrator: str, seconds: float) -> str:
    """The markdown table of µs per step, one row per robot."""
    head = ("| robot | " + " | ".join(PARTS) + " | profiled | step (unprofiled) | floor | "
            "step / floor |")
    lines = [head, "|" + "---|" * (len(PARTS) + 5)]
    for name, r in rows.items():
        cells = [f"{r['parts'][k] * 1e6:.2f}" for k in PARTS]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {r['profiled'] * 1e6:.2f} | "
                     f"{r['step'] * 1e6:.2f} | {r['floor'] * 1e6:.2f} | "
                     f"{r['step'] / r['floor']:.1f}x |")
    load = os.getloadavg()[0]
    lines.append("")
    lines.append(f"µs per 0.5 ms step, {integrator}, {seconds:g} s runs, "
                 f"{platform.machine()} with {os.cpu_count()} cores, load average {load:.1f} "
                 f"({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}); the profiled step "
                 "pays about 40-60 ns per timed scope (two clock reads), the unprofiled step is "
                 "the best of the repeats without the timers.")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", nargs="+", default=["paper", "ur5", "panda", "tiago"])
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--integrator", default="ab2", choices=["ab2", "heun", "euler"])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--write", action="store_true", help="the table into src/README.md")
    a = ap.parse_args()
    from mobman_pin.sim import _engine

    if _engine.load_core() is None:
        raise SystemExit(f"compiled engine unavailable: {_engine.unavailable_reason()}")
    rows = {name: profile(name, a.seconds, a.integrator, a.repeat) for name in a.robots}
    text = table(rows, a.integrator, a.seconds)
    print(text)
    if a.write:
        doc = README.read_text(encoding="utf-8")
        new, n = re.subn(re.escape(START) + ".*?" + re.escape(END),
                         lambda _: f"{START}\n{text}\n{END}", doc, flags=re.S)
        if n != 1:
            raise SystemExit(f"{README}: no '{START}' ... '{END}' block")
        README.write_text(new, encoding="utf-8")


if __name__ == "__main__":
    main()
