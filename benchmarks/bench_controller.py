"""What a Python controller costs on the compiled engine (issue 30, point 6).

Printed, on the paper robot (best of ``--repeat``; the machine's load average is printed with
each figure: a loaded machine inflates every one of them, read the ratios):

1. ``evaluate()`` from Python: one ``self.nominal.model.evaluate(q, v)`` of a controller on the
   compiled engine (``CompiledTermsModel``: the C++ terms written into one buffer, read-only
   views into it made when first read), and the C++ evaluation alone inside it
   (``time_calls``, a loop in C++); target <= 10 us a call;
2. the loop around a Python ``update``: the 20 s paper run with a controller whose ``update``
   returns a fixed ``VoltageOutput`` against the shipped law's (which runs in C++), per step;
   target <= 10 us a step over the shipped law's;
3. the docs' ``MyController`` (docs/usage.md section 6), the 20 s paper run on the compiled
   engine against the python engine (its 20 s run, or ``--python-seconds`` of it
   extrapolated, and said so): the speed-up (goal >= 8), with where the compiled run's time
   goes (the controller's own update, its evaluate() calls inside it, the rest of the loop).

Run: ``.venv/bin/python benchmarks/bench_controller.py [--repeat 3] [--python-seconds 20]``
(``make bench`` runs it).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def paper():
    """The paper scenario."""
    from mobman_pin.scenarios import load_scenario

    return load_scenario(ROOT / "scenarios" / "paper.toml")


def docs_controller_class():
    """The docs' MyController class (docs/usage.md, 'From scratch')."""
    text = (ROOT / "docs" / "usage.md").read_text()
    start = text.index("from mobman_pin.controllers.common import currents_for")
    ns: dict = {}
    exec(compile("import numpy as np\n" + text[start:text.index("```", start)],  # noqa: S102
                 "docs/usage.md", "exec"), ns)
    return ns["MyController"]


def fixed_controller():
    """A controller whose update does nothing: it returns one fixed VoltageOutput."""
    from mobman_pin.control import Controller, VoltageOutput

    class Fixed(Controller):
        name = "fixed_voltage"

        def reset(self, nominal, t0=0.0):
            super().reset(nominal, t0)
            self.cmd = VoltageOutput(np.zeros(nominal.n_motors))

        def update(self, meas, ref):
            return self.cmd

    return Fixed()


def run(sc, controller, duration: float, engine: str):
    """(loop seconds, result) of one run (its info['wall_time_s'])."""
    from mobman_pin.scenarios.runner import build
    from mobman_pin.sim.compiled import simulate_compiled
    from mobman_pin.sim.loop import simulate

    s = sc.simulation
    st = build(sc, controller)
    st.reference.tabulate(s.dt_control, int(math.ceil(duration / s.dt_control)) + 1)
    fn = simulate_compiled if engine == "compiled" else simulate
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = fn(st.plant, st.controller, st.nominal, st.reference, st.q0, st.v0, duration,
                 dt_sim=s.dt_sim, dt_control=s.dt_control, log_every=s.log_every,
                 residual_bound=s.residual_bound, progress=False)
    return float(res.info["wall_time_s"]), res


def load() -> str:
    """The machine's 1-minute load average, for the record."""
    return f"load {os.getloadavg()[0]:.1f}"


def bench_evaluate(repeat: int) -> tuple[float, float]:
    """(evaluate() from Python, its C++ part) [us a call], best of ``repeat``."""
    from mobman_pin.scenarios.runner import build
    from mobman_pin.sim import _engine
    from mobman_pin.sim.compiled import CompiledTermsModel

    st = build(paper())
    cm = st.nominal.model
    core = _engine.load_core().ConstrainedModel(**_engine.compiled_model_kwargs(cm))
    model = CompiledTermsModel(cm, core)
    q, v = st.q0, st.v0 + 0.01
    n = 20000
    py = cpp = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            model.evaluate(q, v)
        py = min(py, (time.perf_counter() - t0) / n)
        cpp = min(cpp, core.time_calls("evaluate", q, v, np.zeros(core.m), 20.0, n))
    return 1e6 * py, 1e6 * cpp


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--python-seconds", type=float, default=20.0,
                    help="seconds of the python engine's MyController run (20: the whole run)")
    a = ap.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}; best of {a.repeat}")
    sc = paper()
    py, cpp = bench_evaluate(a.repeat)
    print(f"1. evaluate() from Python, paper robot: {py:.1f} us a call (its C++ evaluation "
          f"{cpp:.1f} us, the crossing and the terms' buffer {py - cpp:.1f} us; target <= 10: "
          f"{'met' if py <= 10 else 'MISSED'}; {load()})")
    steps = round(20.0 / sc.simulation.dt_sim)
    t_ship = t_fix = math.inf
    for _ in range(a.repeat):  # interleaved: a change of the load hits both alike
        t_ship = min(t_ship, run(sc, None, 20.0, "compiled")[0])
        t_fix = min(t_fix, run(sc, fixed_controller(), 20.0, "compiled")[0])
    extra = 1e6 * (t_fix - t_ship) / steps
    print(f"2. the loop around a Python update (one returning a fixed VoltageOutput), paper "
          f"20 s: {1e6 * t_fix / steps:.2f} us a step against the shipped law's "
          f"{1e6 * t_ship / steps:.2f} us: +{extra:.2f} us a step (target <= 10: "
          f"{'met' if extra <= 10 else 'MISSED'}; {load()})")
    # 3. the docs' controller, its update and its evaluate() calls timed inside the run
    cls = docs_controller_class()
    upd = [0.0, 0]
    orig_update = cls.update

    def timed_update(self, meas, ref):
        t0 = time.perf_counter()
        try:
            return orig_update(self, meas, ref)
        finally:
            upd[0] += time.perf_counter() - t0
            upd[1] += 1

    from mobman_pin.sim.compiled import CompiledTermsModel

    ev = [0.0]
    orig_eval = CompiledTermsModel.evaluate

    def timed_eval(self, q, v):
        t0 = time.perf_counter()
        try:
            return orig_eval(self, q, v)
        finally:
            ev[0] += time.perf_counter() - t0

    run(sc, cls(), 0.2, "compiled")  # imports (scipy's LAPACK wrappers) out of the figures
    best = (math.inf, 0.0, 0, 0.0)
    cls.update = timed_update
    CompiledTermsModel.evaluate = timed_eval  # type: ignore[method-assign]
    try:
        for _ in range(a.repeat):
            upd[:] = [0.0, 0]
            ev[0] = 0.0
            w, _ = run(sc, cls(), 20.0, "compiled")
            if w < best[0]:
                best = (w, upd[0], upd[1], ev[0])
    finally:
        cls.update = orig_update
        CompiledTermsModel.evaluate = orig_eval  # type: ignore[method-assign]
    t_c, t_upd, calls, t_ev = best
    dur = min(20.0, a.python_seconds)
    t_p = run(sc, cls(), dur, "python")[0] * 20.0 / dur
    how = "its 20 s run" if dur >= 20.0 else f"its first {dur:g} s x {20.0 / dur:g}"
    ratio = t_p / t_c
    print(f"3. the docs' MyController, paper 20 s: compiled engine {t_c:.2f} s, python engine "
          f"{t_p:.2f} s ({how}): {ratio:.1f} x (goal >= 8: {'met' if ratio >= 8 else 'MISSED'}; "
          f"{load()})")
    per = 1e6 / calls
    print(f"   where the compiled run's time goes, per control period ({calls} updates): the "
          f"controller's update {per * t_upd:.0f} us (its evaluate() {per * t_ev:.1f} us of it, "
          f"the rest its own numpy arithmetic and the package's helpers it calls), the loop "
          f"around it (the plant's C++ step, the measurement, the reference, the command's "
          f"check and hand-over) {per * (t_c - t_upd):.1f} us; the python engine spends "
          f"{1e6 * t_p / steps:.0f} us a step")


if __name__ == "__main__":
    main()
