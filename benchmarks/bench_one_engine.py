"""One engine for every scenario and every controller (issue 22): what the compiled loop costs.

Printed (best of ``--repeat`` on this machine; a loaded machine inflates every figure, so read
the ratios, each measured within one run of this script):

1. the paper scenario, 20 s: the ideal compiled loop against the same run with every realism
   model on (encoders with noise and quantization, differentiated and filtered velocity, force
   noise, bias, low-pass and saturation, current noise and quantization, every channel delayed
   one control period, unilateral contact, Coulomb and viscous friction): the ratio (target
   <= 1.5);
2. a subclass that only renames the shipped controller (and its motion law): its loop time
   against the shipped one's (target within 10 %);
3. the docs' ``MyController`` (docs/usage.md section 6) on the paper scenario: the 20 s run on
   the compiled plant against the python engine (the python engine's 20 s run with
   ``--full-python``, else its first ``--python-seconds`` extrapolated, and said so): the
   speed-up (target >= 10), with where the compiled run's time goes (the controller's own
   update, the rest of the loop).

Run: ``.venv/bin/python benchmarks/bench_one_engine.py [--repeat 3] [--full-python] [--json PATH]``
(``--json``: the three figures also stored as rows, for docs/performance.md's generated table).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

REALISM = """
[sensors.encoders]
counts_per_rev = 4096
noise_std = 1e-4
delay = 1
[sensors.velocity]
kind = "differentiated"
cutoff_hz = 50.0
delay = 1
[sensors.force]
noise_std = 0.05
bias = 0.2
bandwidth_hz = 100.0
saturation = 50.0
delay = 1
[sensors.current]
noise_std = 0.01
resolution = 0.005
delay = 1
"""
CONTACT = "unilateral = true\nfriction = { mu = 0.3, viscous = 0.5 }\n"


def paper(realism: bool):
    """The paper scenario, ideal or with every realism model on."""
    from mobman_pin.scenarios import parse_scenario

    text = (ROOT / "scenarios" / "paper.toml").read_text()
    if realism:
        text = text.replace("offset = 0.7        # [m]", "offset = 0.7\n" + CONTACT) + REALISM
    return parse_scenario(text, path=ROOT / "scenarios" / "paper.toml")


def docs_controller():
    """A fresh instance of the docs' MyController (docs/usage.md, 'From scratch')."""
    text = (ROOT / "docs" / "usage.md").read_text()
    start = text.index("from mobman_pin.controllers.common import currents_for")
    ns: dict = {}
    exec(compile("import numpy as np\n" + text[start:text.index("```", start)],  # noqa: S102
                 "docs/usage.md", "exec"), ns)
    return ns["MyController"]()


def renamed_controller(sc):
    """The scenario's shipped controller, its class and its motion law's class renamed."""
    from mobman_pin.controllers import HybridController
    from mobman_pin.scenarios.controller_loader import controller_for_scenario

    c = controller_for_scenario(None, sc)
    c.__class__ = type("MyRobust", (HybridController,), {"name": "my_robust"})
    c.motion.__class__ = type("MyMotion", (type(c.motion),), {})
    return c


def run(sc, controller, duration: float, engine: str):
    """(loop seconds, result) of one run (info['wall_time_s'])."""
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


def best(fn, repeat: int) -> float:
    """The smallest of ``repeat`` calls' first returned value."""
    return min(fn()[0] for _ in range(repeat))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--full-python", action="store_true",
                    help="run the python engine's 20 s too (about 30-40 s)")
    ap.add_argument("--python-seconds", type=float, default=2.0)
    ap.add_argument("--json", metavar="PATH", help="also store the figures in PATH (JSON)")
    a = ap.parse_args()
    rows: list[dict[str, str]] = []
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}; best of {a.repeat}")
    ideal, real = paper(False), paper(True)
    t_ideal = best(lambda: run(ideal, None, 20.0, "compiled"), a.repeat)
    t_real = best(lambda: run(real, None, 20.0, "compiled"), a.repeat)
    print(f"1. paper 20 s compiled loop: ideal {t_ideal:.3f} s, every realism model on "
          f"{t_real:.3f} s: ratio {t_real / t_ideal:.2f} (target <= 1.5: "
          f"{'met' if t_real <= 1.5 * t_ideal else 'MISSED'})")
    rows.append({"what": "paper 20 s, every realism model on, compiled loop",
                 "measured": f"{t_real:.3f} s = {t_real / t_ideal:.2f} x the ideal {t_ideal:.3f} s",
                 "target": "1.5 x", "floor": "",
                 "note": "met" if t_real <= 1.5 * t_ideal else "missed"})
    # interleaved, so that a change of the machine's load hits both alike
    t_ship = t_ren = math.inf
    for _ in range(a.repeat):
        t_ship = min(t_ship, run(ideal, None, 20.0, "compiled")[0])
        t_ren = min(t_ren, run(ideal, renamed_controller(ideal), 20.0, "compiled")[0])
    print(f"2. renamed subclass of the shipped controller: {t_ren:.3f} s against {t_ship:.3f} s "
          f"({100 * (t_ren / t_ship - 1):+.1f} %, target within 10 %: "
          f"{'met' if t_ren <= 1.1 * t_ship else 'MISSED'})")
    rows.append({"what": "a subclass that only renames the shipped controller, paper 20 s",
                 "measured": f"{t_ren:.3f} s against {t_ship:.3f} s", "target": "within 10 %",
                 "floor": "", "note": f"{100 * (t_ren / t_ship - 1):+.1f} %"})
    # 3. the docs' controller: the controller's own update timed inside the compiled run
    spent = [0.0, 0]
    c = docs_controller()
    orig = type(c).update

    def timed(self, meas, ref):
        t0 = time.perf_counter()
        try:
            return orig(self, meas, ref)
        finally:
            spent[0] += time.perf_counter() - t0
            spent[1] += 1

    t_c, t_upd, calls = math.inf, 0.0, 0
    for _ in range(a.repeat):
        c = docs_controller()
        type(c).update = timed
        spent[:] = [0.0, 0]
        w, _ = run(ideal, c, 20.0, "compiled")
        if w < t_c:
            t_c, t_upd, calls = w, spent[0], spent[1]
    dur = 20.0 if a.full_python else a.python_seconds
    t_p, _ = run(ideal, docs_controller(), dur, "python")
    t_p20 = t_p * 20.0 / dur
    how = "20 s run" if a.full_python else f"{dur:g} s run x {20.0 / dur:g}"
    print(f"3. docs' MyController, paper 20 s: compiled plant {t_c:.2f} s, python engine "
          f"{t_p20:.2f} s ({how}): speed-up {t_p20 / t_c:.1f} x (target >= 10: "
          f"{'met' if t_p20 >= 10 * t_c else 'MISSED'})")
    print(f"   of the compiled run: the controller's own update {t_upd:.2f} s "
          f"({1e6 * t_upd / calls:.0f} us a call, {calls} calls), the rest of the loop "
          f"{t_c - t_upd:.2f} s ({1e6 * (t_c - t_upd) / calls:.0f} us a control period)")
    rows.append({"what": "the docs' MyController (Python), paper 20 s, compiled plant",
                 "measured": f"{t_c:.2f} s = {t_p20 / t_c:.1f} x faster than the python engine",
                 "target": "10 x", "floor": "",
                 "note": f"python engine {t_p20:.2f} s ({how}); its own update "
                         f"{1e6 * t_upd / calls:.0f} us a call, the loop around it "
                         f"{1e6 * (t_c - t_upd) / calls:.0f} us"})
    if a.json:
        from mobman_pin.io import atomic_write_text

        record = {"script": "benchmarks/bench_one_engine.py", "repeat": a.repeat,
                  "load": [round(x, 2) for x in os.getloadavg()], "rows": rows}
        atomic_write_text(Path(a.json), json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
