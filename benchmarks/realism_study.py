"""The realism study (docs/realism.md): the paper scenario under sensor noise, encoder resolution
and delay, for the robust, non-robust and computed-torque controllers.

Every run is the paper scenario (scenarios/paper.toml) shortened to ``--duration`` seconds on
the ``--engine`` (default compiled; both engines implement the sensor models), one realism
factor at a time:

* force-sensor noise std [N] (white at the 2 kHz control rate);
* encoder resolution [counts/rev] on the motor shafts (the default ``location = "motor"``: the
  joint-side step is 2 pi / (counts G_r), G_r = 100), and the same counts on the joints
  (``location = "joint"``), the base pose from the wheel odometry (the default), velocities
  differentiated from the measured encoders and pose with a 100 Hz first-order filter;
* a transport delay [control periods] on every channel (0.5 ms a period);

plus "recovery" runs that add a filter or change a gain at the worst point of a sweep. Every step
is logged (``log_every = 1``), so the maxima are over every step. The metrics are the summary's:
max |lambda_h - lambda_d| after 1 s (against 0.015 N, the regression value of
the ideal nominal run, mobman_pin.results.bounds.REGRESSION_VALUES: "as good as with ideal
sensors", not a task tolerance nor the paper's), and the tracking error ||zeta - zeta_d|| at the
end and over the last 0.5 s (the regression value 0.016 after 5 s: a short run is judged against
it at its end, see the doc). The truth (lambda_h, zeta), not
the measurement, is what is judged.

Usage::

    .venv/bin/python benchmarks/realism_study.py [--duration 2.5] [--jobs 2] [--out results/realism]

writes ``results.json`` in --out and the figures docs/figures/realism_*.png, and prints the
tables that docs/realism.md quotes, with the machine and the wall time.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONTROLLERS = ("robust", "nonrobust", "computed_torque")
FORCE_NOISE = (0.0, 0.02, 0.1, 0.5)          # [N]
ENCODER_COUNTS = (0, 65536, 4096, 1024, 256)  # counts/rev (0: exact encoders, true velocity)
DELAYS = (0, 1, 2, 4)                        # [control periods of 0.5 ms]


def sensors_for(factor: str, value: float) -> str:
    """The [sensors] TOML of one sweep point."""
    if factor == "force_noise":
        return f"[sensors.force]\nnoise_std = {value!r}\n" if value else ""
    if factor in ("encoder_counts", "encoder_counts_joint"):
        if not value:
            return ""
        where = "motor" if factor == "encoder_counts" else "joint"
        return (f"[sensors.encoders]\ncounts_per_rev = {value!r}\nlocation = '{where}'\n"
                "[sensors.velocity]\nkind = 'differentiated'\ncutoff_hz = 100.0\n")
    if factor == "delay":
        if not value:
            return ""
        d = int(value)
        return "".join(f"[sensors.{s}]\ndelay = {d}\n"
                       for s in ("encoders", "velocity", "force", "current"))
    if factor == "recovery":
        return str(value)
    raise ValueError(factor)


RECOVERY = {
    # name: (sensors TOML, gain overrides, what it shows)
    "force noise 0.5 N + 20 Hz force filter": (
        "[sensors.force]\nnoise_std = 0.5\nbandwidth_hz = 20.0\n", {}),
    "force noise 0.5 N + K_fI 20 -> 5 1/s": ("[sensors.force]\nnoise_std = 0.5\n", {"K_fI": 5.0}),
    "256 counts (motor), velocity filter 100 -> 20 Hz": (
        "[sensors.encoders]\ncounts_per_rev = 256\n"
        "[sensors.velocity]\nkind = 'differentiated'\ncutoff_hz = 20.0\n", {}),
    "1024 counts (joint), velocity filter 100 -> 20 Hz": (
        "[sensors.encoders]\ncounts_per_rev = 1024\nlocation = 'joint'\n"
        "[sensors.velocity]\nkind = 'differentiated'\ncutoff_hz = 20.0\n", {}),
    "delay 4 + robust rho 0.05 -> 0.2": (
        "".join(f"[sensors.{s}]\ndelay = 4\n" for s in ("encoders", "velocity", "force",
                                                       "current")), {"rho": 0.2}),
    "ideal sensors, K_f 0.995 -> 0": ("", {"K_f": 0.0}),
    "force noise 0.1 N, K_f -> 0": ("[sensors.force]\nnoise_std = 0.1\n", {"K_f": 0.0}),
    "force noise 0.5 N, K_f -> 0": ("[sensors.force]\nnoise_std = 0.5\n", {"K_f": 0.0}),
    "force noise 0.1 N, K_f -> 0, 20 Hz filter": (
        "[sensors.force]\nnoise_std = 0.1\nbandwidth_hz = 20.0\n", {"K_f": 0.0}),
    "65536 counts (joint), velocity filter 20 Hz": (
        "[sensors.encoders]\ncounts_per_rev = 65536\nlocation = 'joint'\n"
        "[sensors.velocity]\nkind = 'differentiated'\ncutoff_hz = 20.0\n", {}),
    "4096 counts (joint), velocity filter 20 Hz": (
        "[sensors.encoders]\ncounts_per_rev = 4096\nlocation = 'joint'\n"
        "[sensors.velocity]\nkind = 'differentiated'\ncutoff_hz = 20.0\n", {}),
    "65536 counts (joint), velocity filter 20 Hz, rho 0.2": (
        "[sensors.encoders]\ncounts_per_rev = 65536\nlocation = 'joint'\n"
        "[sensors.velocity]\nkind = 'differentiated'\ncutoff_hz = 20.0\n", {"rho": 0.2}),
    "4096 counts (joint), exact velocity (a tachometer)": (
        "[sensors.encoders]\ncounts_per_rev = 4096\nlocation = 'joint'\n", {}),
    "4096 counts (motor), exact velocity (a tachometer)": (
        "[sensors.encoders]\ncounts_per_rev = 4096\n", {}),
    "exact encoders, odometric pose, velocity differentiated 100 Hz": (
        "[sensors.encoders]\ncounts_per_rev = 0\n"
        "[sensors.velocity]\nkind = 'differentiated'\ncutoff_hz = 100.0\n", {}),
    "4096 counts (motor), external pose 1 mm / 1 mrad, velocity differentiated 100 Hz": (
        "[sensors.encoders]\ncounts_per_rev = 4096\n[sensors.pose]\nsource = 'external'\n"
        "noise_std_xy = 0.001\nnoise_std_theta = 0.001\n"
        "[sensors.velocity]\nkind = 'differentiated'\ncutoff_hz = 100.0\n", {}),
    "4096 counts (motor), encoder noise 1e-4 rad, velocity differentiated 100 Hz": (
        "[sensors.encoders]\ncounts_per_rev = 4096\nnoise_std = 1e-4\n"
        "[sensors.velocity]\nkind = 'differentiated'\ncutoff_hz = 100.0\n", {}),
    "force noise 0.05 N, K_f -> 0": ("[sensors.force]\nnoise_std = 0.05\n", {"K_f": 0.0}),
}


def scenario_text(sensors: str, gains: dict, duration: float) -> str:
    text = (ROOT / "scenarios" / "paper.toml").read_text()
    for k, v in gains.items():
        lines = text.splitlines()
        for i, line in enumerate(lines):
            if line.split("=")[0].strip() == k:
                lines[i] = f"{k} = {v!r}"
        text = "\n".join(lines) + "\n"
    text = text.replace("duration = 20.0", f"duration = {duration!r}")
    # every step logged: the maxima below are over every step (0.5 ms), not every 10th
    text = text.replace("log_every = 10", "log_every = 1")
    return text + "\n" + sensors


def one(task: dict) -> dict:
    """One run: the task's scenario with the task's controller (on the task's engine)."""
    import numpy as np

    from mobman_pin.exceptions import SimulationDivergedError
    from mobman_pin.scenarios import parse_scenario
    from mobman_pin.scenarios.controller_loader import controller_for_scenario
    from mobman_pin.scenarios.runner import run_scenario

    sc = parse_scenario(task["text"], path=ROOT / "scenarios" / "paper.toml")
    t0 = time.perf_counter()
    out = dict(task)
    out.pop("text")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res, summary, _ = run_scenario(sc, progress=False, engine=task["engine"],
                                           controller=controller_for_scenario(task["controller"],
                                                                              sc))
        from mobman_pin.results.metrics import metric_series, statistic

        t = res["t"]
        e, el = metric_series(res, "tracking_error"), metric_series(res, "force_error")
        ep = np.hypot(*(res["q_meas"][:, :2] - res["q"][:, :2]).T) if "q_meas" in res.signals else None
        out.update(engine_ran=summary["info"]["engine"],
                   pose_error_max=None if ep is None else float(ep.max()), diverged=False,
                   force_max_after_1s=statistic(t, el, "max", 1.0),
                   force_rms_after_1s=statistic(t, el, "rms", 1.0),
                   tracking_final=statistic(t, e, "final"),
                   tracking_max_last_0p5s=statistic(t, e, "max", float(t[-1]) - 0.5),
                   peak_voltage=summary["peak"]["voltage_V"],
                   contact_loss=summary["contact_loss"]["count"],
                   series={"t": t[::4].tolist(), "force_error": el[::4].tolist(),
                           "tracking_error": e[::4].tolist()})
    except SimulationDivergedError as err:
        out.update(diverged=True, error=str(err), diverged_at=err.time)
    out["wall_s"] = time.perf_counter() - t0
    return out


def tasks(duration: float, engine: str = "compiled") -> list[dict]:
    out = []
    for factor, values in (("force_noise", FORCE_NOISE), ("encoder_counts", ENCODER_COUNTS),
                           ("encoder_counts_joint", ENCODER_COUNTS), ("delay", DELAYS)):
        for v in values:
            if v == 0 and factor != "force_noise":
                continue  # the ideal point is shared (force_noise = 0)
            for c in CONTROLLERS:
                out.append({"factor": factor, "value": v, "controller": c, "engine": engine,
                            "text": scenario_text(sensors_for(factor, v), {}, duration)})
    for name, (sens, gains) in RECOVERY.items():
        for c in CONTROLLERS:
            out.append({"factor": "recovery", "value": name, "controller": c, "engine": engine,
                        "text": scenario_text(sens, gains, duration)})
    return out


def pose_table(results: list[dict], factor: str, values) -> str:
    """The measured base position's largest error max_t ||(x, y)_meas - (x, y)|| [m]."""
    rows = [f"| {factor} | " + " | ".join(CONTROLLERS) + " |",
            "|---|" + "---|" * len(CONTROLLERS)]
    for v in values:
        cells = []
        for c in CONTROLLERS:
            r = next((x for x in results if x["controller"] == c and x["value"] == v and
                      x["factor"] == factor), None)
            e = None if r is None or r["diverged"] else r.get("pose_error_max")
            cells.append("-" if e is None else f"{e:.3g} m")
        rows.append(f"| {v} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def table(results: list[dict], factor: str, values) -> str:
    rows = [f"| {factor} | " + " | ".join(CONTROLLERS) + " |",
            "|---|" + "---|" * len(CONTROLLERS)]
    for v in values:
        cells = []
        for c in CONTROLLERS:
            r = next((x for x in results if x["controller"] == c and x["value"] == v and
                      (x["factor"] == factor or (v == 0 and x["factor"] == "force_noise"))),
                     None)
            if r is None:
                cells.append("-")
            elif r["diverged"]:
                cells.append(f"diverged at {r['diverged_at']:.3g} s")
            else:
                ok = "ok" if r["force_max_after_1s"] < 0.015 else "**breaks**"
                cells.append(f"{r['force_max_after_1s']:.3g} N ({ok}), "
                             f"{r['tracking_final']:.3g}")
        rows.append(f"| {v} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def figures(results: list[dict], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    fig, axes = plt.subplots(2, 4, figsize=(17, 7))
    for j, (factor, values, label) in enumerate(
            (("force_noise", FORCE_NOISE, "force-sensor noise std [N]"),
             ("encoder_counts", ENCODER_COUNTS, "counts per motor rev (0: exact)"),
             ("encoder_counts_joint", ENCODER_COUNTS, "counts per joint rev (0: exact)"),
             ("delay", DELAYS, "delay [control periods of 0.5 ms]"))):
        for c in CONTROLLERS:
            xs, f, tr = [], [], []
            for i, v in enumerate(values):
                r = next((x for x in results if x["controller"] == c and x["value"] == v and
                          (x["factor"] == factor or (v == 0 and x["factor"] == "force_noise"))),
                         None)
                if r is None or r["diverged"]:
                    continue
                xs.append(i)
                f.append(r["force_max_after_1s"])
                tr.append(r["tracking_final"])
            axes[0, j].semilogy(xs, f, "o-", label=c)
            axes[1, j].semilogy(xs, tr, "o-", label=c)
        for ax in axes[:, j]:
            ax.set_xticks(range(len(values)))
            ax.set_xticklabels([str(v) for v in values])
            ax.grid(True, which="both", alpha=0.3)
        axes[0, j].axhline(0.015, color="k", ls="--", lw=1, label="nominal run (regression value) 0.015 N")
        axes[1, j].axhline(0.016, color="k", ls="--", lw=1, label="nominal run (regression value) 0.016")
        axes[1, j].set_xlabel(label)
    axes[0, 0].set_ylabel("max |lambda_h - lambda_d| after 1 s [N]")
    axes[1, 0].set_ylabel("final tracking error ||zeta - zeta_d||")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Paper scenario under sensor noise, resolution and delay (missing point: "
                 "diverged)")
    fig.tight_layout()
    p = out / "realism_sweeps.png"
    fig.savefig(p, dpi=90)
    plt.close(fig)
    paths.append(p)
    # the force error over time (robust, force-noise sweep), and the recoveries as bars
    fig, ax = plt.subplots(1, 2, figsize=(14, 5), gridspec_kw={"width_ratios": [1, 1.3]})
    for v in FORCE_NOISE:
        r = next((x for x in results if x["controller"] == "robust" and x["value"] == v and
                  x["factor"] == "force_noise"), None)
        if r is None or r["diverged"]:
            continue
        s = r["series"]
        ax[0].semilogy(s["t"], s["force_error"], lw=0.8, label=f"noise std {v} N")
    ax[0].axhline(0.015, color="k", ls="--", lw=1, label="nominal run (regression value)")
    ax[0].set_xlabel("t [s]")
    ax[0].set_ylabel("|lambda_h - lambda_d| [N]")
    ax[0].set_title("robust controller, force-sensor noise")
    ax[0].legend(fontsize=8)
    ax[0].grid(True, which="both", alpha=0.3)
    names = list(RECOVERY)
    width = 0.27
    for k, c in enumerate(CONTROLLERS):
        vals = []
        for name in names:
            r = next((x for x in results if x["controller"] == c and x["value"] == name and
                      x["factor"] == "recovery"), None)
            vals.append(float("nan") if r is None or r["diverged"] else
                        r["force_max_after_1s"])
        ax[1].barh([i + (k - 1) * width for i in range(len(names))], vals, height=width,
                   label=c, log=True)
    ax[1].axvline(0.015, color="k", ls="--", lw=1, label="nominal run (regression value) 0.015 N")
    ax[1].set_yticks(range(len(names)))
    ax[1].set_yticklabels(names, fontsize=8)
    ax[1].invert_yaxis()
    ax[1].set_xlabel("max |lambda_h - lambda_d| after 1 s [N]")
    ax[1].set_title("filter and gain changes")
    ax[1].legend(fontsize=8)
    ax[1].grid(True, axis="x", which="both", alpha=0.3)
    fig.tight_layout()
    p = out / "realism_force_error.png"
    fig.savefig(p, dpi=90)
    plt.close(fig)
    paths.append(p)
    return paths


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=2.5, help="run length [s]")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes")
    ap.add_argument("--engine", default="compiled", choices=("compiled", "python"),
                    help="the simulation engine of every run")
    ap.add_argument("--out", default=str(ROOT / "results" / "realism"), help="results folder")
    ap.add_argument("--figures", default=str(ROOT / "docs" / "figures"), help="figures folder")
    ap.add_argument("--reuse", action="store_true",
                    help="reuse the runs of --out/results.json whose scenario text and "
                         "controller are unchanged")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    todo = tasks(args.duration, args.engine)
    for x in todo:
        x["key"] = hashlib.sha256((x["engine"] + x["controller"] + x["text"]).encode()
                                  ).hexdigest()[:16]
    old: dict[str, dict] = {}
    if args.reuse and (out / "results.json").is_file():
        old = {r["key"]: r for r in json.loads((out / "results.json").read_text())["results"]
               if "key" in r}
    t0 = time.perf_counter()
    fresh = [x for x in todo if x["key"] not in old]
    with ProcessPoolExecutor(args.jobs) as ex:
        ran = dict(zip([x["key"] for x in fresh], ex.map(one, fresh), strict=True))
    results = []
    for x in todo:
        r = dict(ran.get(x["key"]) or old[x["key"]])
        r.update(factor=x["factor"], value=x["value"])  # a reused run may serve another label
        results.append(r)
    wall = time.perf_counter() - t0
    from mobman_pin.io import atomic_write_text

    meta = {"duration_s": args.duration, "runs": len(results), "ran": len(fresh), "wall_s": wall,
            "jobs": args.jobs, "engine": args.engine,
            "machine": f"{platform.machine()} {platform.processor()} "
                       f"({os.cpu_count()} cpus), python {platform.python_version()}"}
    atomic_write_text(out / "results.json", json.dumps({"meta": meta, "results": results}))
    Path(args.figures).mkdir(parents=True, exist_ok=True)
    figs = figures(results, Path(args.figures))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"{len(results)} runs of {args.duration:g} s ({len(fresh)} run now) on the "
          f"{args.engine} engine in {wall:.0f} s on {meta['machine']}, {args.jobs} jobs "
          f"(load average at the end {load:.1f})")
    print("cells: max force error after 1 s (regression value of the nominal run: 0.015 N), "
          "final tracking error\n")
    for factor, values in (("force_noise", FORCE_NOISE), ("encoder_counts", ENCODER_COUNTS),
                           ("encoder_counts_joint", ENCODER_COUNTS), ("delay", DELAYS),
                           ("recovery", list(RECOVERY))):
        print(table(results, factor, values))
        print()
    print("the odometric base position's largest error over the run, "
          "max ||(x, y)_meas - (x, y)|| [m]\n")
    for factor in ("encoder_counts", "encoder_counts_joint"):
        print(pose_table(results, factor, [v for v in ENCODER_COUNTS if v]))
        print()
    for p in figs:
        print(f"figure: {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
