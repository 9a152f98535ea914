"""The docs' measured blocks: statements about runs, computed from named windows of runs.

A repository tool, not part of the installed package. Every number that README.md and
docs/*.md give about a run sits in a block that cog (cogapp) writes::

    <!-- [[[cog statement("NAME") ]]] -->
    ... written by the statement NAME ...
    <!-- [[[end]]] -->

and is written by the statement of that name (:data:`STATEMENTS`) from the runs it names (the
shipped scenarios, run here) or from a stored result (the robustness campaign's table in
``docs/data/``), each value called what it is: the maximum over a stated interval, a mean ±
standard deviation over one, the value at the last logged instant. Regenerate them with::

    .venv/bin/python tools/docs_statements.py            # rewrites the blocks
    .venv/bin/python tools/docs_statements.py --check    # exit 1 if one differs

or with cog itself (``cog -r -I tools -p "from docs_statements import statement" FILE``).
tests/test_statements.py regenerates every block and compares it with the file (so a change of
the engines that moves a number is seen, and the docs are regenerated with it).

The runs take the scenario's engine ("auto": the compiled engine when it is built); the 20 s
paper runs take about 0.3 s each on it.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["BLOCK", "STATEMENTS", "Context", "blocks", "main", "mean_std", "regenerate",
           "statement", "window", "window_max"]

ROOT = Path(__file__).resolve().parents[1]

#: A generated block (cog's markers in HTML comments): its name and its text between them.
BLOCK = re.compile(r'<!-- \[\[\[cog statement\("(?P<name>[a-z0-9_-]+)"\) \]\]\] -->\n'
                   r"(?P<body>.*?)<!-- \[\[\[end\]\]\] -->", re.S)

#: The files whose blocks are regenerated (relative to the repository).
DOC_FILES = ("README.md", "docs/controllers.md", "docs/acceptance.md", "docs/campaigns.md")

#: The robustness campaign's stored result (results.parquet and campaign.json of
#: ``mobman campaign scenarios/campaigns/paper_robustness.toml``), for docs/campaigns.md.
CAMPAIGN_DATA = ROOT / "docs" / "data" / "paper_robustness"


def window(t: np.ndarray, x: np.ndarray, t0: float, t1: float | None = None) -> np.ndarray:
    """The samples of ``x`` at t0 <= t <= t1 (t1 None: to the end).

    Args:
        t: Times (rows,) [s].
        x: Values (rows, ...).
        t0: Start [s].
        t1: End [s], or None.

    Returns:
        The rows of ``x`` in the window (:func:`mobman_pin.results.metrics.window_mask`).
    """
    from mobman_pin.results.metrics import window_mask

    return np.asarray(x)[window_mask(t, t0, t1)]


def window_max(t: np.ndarray, x: np.ndarray, t0: float, t1: float | None = None) -> float:
    """Max of |x| over t0 <= t <= t1 (NaN ignored; NaN for an empty window)."""
    return _nan(_stat(t, np.abs(np.asarray(x, float)), "max", t0, t1))


def _stat(t: np.ndarray, x: np.ndarray, stat: str, t0: float = 0.0,
          t1: float | None = None) -> float | None:
    """:func:`mobman_pin.results.metrics.statistic` of x over t0 <= t <= t1."""
    from mobman_pin.results.metrics import statistic

    return statistic(t, x, stat, t0, t1)


def _nan(x: float | None) -> float:
    return math.nan if x is None else x


def mean_std(t: np.ndarray, x: np.ndarray, t0: float, t1: float | None = None
             ) -> tuple[float, float]:
    """(mean, standard deviation) of x over t0 <= t <= t1 (NaN for an empty window)."""
    w = window(t, x, t0, t1).astype(float)
    return (float(np.mean(w)), float(np.std(w))) if w.size else (math.nan, math.nan)


def _roundoff(x: float, level: float = 1e-12) -> str:
    """A residual: "< 1e-12" at round-off level (its digits change with any arithmetic)."""
    return f"< {level:g}" if math.isfinite(x) and x < level else _g(x, 2)


def _g(x: float, digits: int = 3) -> str:
    """A number with ``digits`` significant digits ("n/a" for NaN)."""
    if x is None or not math.isfinite(x):
        return "n/a"
    return f"{x:.{digits}g}"


@dataclass
class Context:
    """The runs the statements use, each run once (keyed by its arguments).

    Attributes:
        root: The repository (its scenarios/ and docs/data/).
        runs: (scenario, controller, dt_scale, overrides) -> (SimulationResult, summary).
    """

    root: Path = ROOT
    runs: dict[tuple[Any, ...], tuple[Any, dict]] = field(default_factory=dict)

    def run(self, scenario: str = "paper", controller: str | None = None, *,
            dt_scale: float = 1.0, mass_scale: float | None = None) -> tuple[Any, dict]:
        """A shipped scenario's run (its own duration and engine), cached.

        Args:
            scenario: A scenario of scenarios/ by name.
            controller: A controller name, or None for the scenario's.
            dt_scale: Factor on dt_sim and dt_control.
            mass_scale: The true plant's link masses and inertias x this (None: the
                scenario's).

        Returns:
            (SimulationResult, summary dict).
        """
        key = (scenario, controller, dt_scale, mass_scale)
        if key not in self.runs:

            from mobman_pin.scenarios import load_scenario
            from mobman_pin.scenarios.runner import run_scenario

            sc = load_scenario(self.root / "scenarios" / f"{scenario}.toml")
            if mass_scale is not None:
                pt = sc.plant_true.replace(mass_scale=mass_scale,
                                         inertia_scale=mass_scale)
                sc = sc.replace(plant_true=pt)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res, summary, _ = run_scenario(sc, None, controller=controller, progress=False,
                                               dt_scale=dt_scale)
            self.runs[key] = (res, summary)
        return self.runs[key]


# ---------------------------------------------------------------------------------- statements


def _force_motor(res: Any) -> int:
    """Index of the motor whose current varies with the force (the paper's arm_joint2)."""
    names = list(res.info.get("motor_joints", []))
    return names.index("arm_joint2") if "arm_joint2" in names else len(names) - 1


def _nominal_numbers(ctx: Context) -> dict[str, float]:
    """The robust law's paper run (20 s): the numbers the nominal statements give."""
    from mobman_pin.results.metrics import metric_series

    res, summary = ctx.run("paper")
    t = res["t"]
    end = float(t[-1])
    fe = metric_series(res, "force_error")
    te = metric_series(res, "tracking_error")
    ce = metric_series(res, "current_error")
    lag = metric_series(res, "current_lag")
    k = _force_motor(res)
    i_m, i_s = mean_std(t, res["I"][:, k], 5.0)
    v_m, v_s = mean_std(t, res["voltage"][:, k], 5.0, end - 1e-9)  # the last row: no step
    return {
        "end": end, "force_1": window_max(t, fe, 1.0), "track_5": window_max(t, te, 5.0),
        "track_15": window_max(t, te, 15.0), "track_last": float(te[-1]),
        "current_1": window_max(t, ce, 1.0), "lag_1": window_max(t, lag, 1.0),
        "h": window_max(t, metric_series(res, "residual_h"), 0.0),
        "Av": window_max(t, metric_series(res, "residual_Av"), 0.0),
        "I_mean": i_m, "I_std": i_s, "v_mean": v_m, "v_std": v_s,
        "setpoint": float(np.nanmax(np.abs(res["lambda_d"]))),
    }


def nominal_summary(ctx: Context) -> str:
    """The robust law on the paper scenario, for README.md."""
    n = _nominal_numbers(ctx)
    return (
        f"On the paper scenario ({n['end']:g} s, nominal actuators at 0.8×, disturbance on the "
        f"base) the robust law holds λ_h within {_g(n['force_1'])} N of "
        f"{n['setpoint']:g} N (max over 1–{n['end']:g} s), ‖e_ζ‖ at most "
        f"{_g(n['track_5'])} (max over 5–{n['end']:g} s; {_g(n['track_15'])} over "
        f"15–{n['end']:g} s: it converges to a set, not to zero), the current tracking error "
        f"|I − I_ref(t−)| at most {_g(n['current_1'])} A (max over 1–{n['end']:g} s; the "
        f"reference itself moves up to {_g(n['lag_1'])} A in a control period), and h(q), "
        f"A q̇ at round-off (max {_roundoff(n['h'])} m, {_roundoff(n['Av'])} m/s); "
        f"`docs/controllers.md` compares all controllers.\n")


def robust_findings(ctx: Context) -> str:
    """The robust law's bullet of docs/controllers.md."""
    n = _nominal_numbers(ctx)
    met = _verdict(ctx.run("paper")[0]) == "all met"
    return (
        f"* **robust** {'meets' if met else 'does not meet'} the acceptance bounds "
        f"(docs/acceptance.md): max |Δλ| over 1–{n['end']:g} s {_g(n['force_1'])} N "
        f"({_g(100 * n['force_1'] / n['setpoint'], 2)} % of the set-point), max ‖Δζ‖ over "
        f"5–{n['end']:g} s {_g(n['track_5'])} and over 15–{n['end']:g} s "
        f"{_g(n['track_15'])} ({_g(n['track_last'], 2)} at the last logged instant, "
        f"t = {n['end']:g} s: the error does not vanish, it stays in a set), max current "
        f"tracking error over 1–{n['end']:g} s {_g(n['current_1'])} A (the reference's own "
        f"move in a control period, the lag, up to {_g(n['lag_1'])} A), h and A q̇ at "
        f"round-off. The force motor (arm_joint2) carries {_g(n['I_mean'])} ± "
        f"{_g(n['I_std'], 2)} A and {_g(n['v_mean'])} ± {_g(n['v_std'], 2)} V (mean ± std "
        f"over 5–{n['end']:g} s).\n")


def controllers_table(ctx: Context) -> str:
    """The comparison table of docs/controllers.md (six controllers, 20 s each)."""
    from mobman_pin.figures.paper import summary_table

    names = ("robust", "nonrobust", "robust_printed", "boundary_layer", "computed_torque", "pd")
    runs = {c: _as_run_result(*ctx.run("paper", c)) for c in names}
    first = next(iter(runs.values()))
    return (f"Each controller's run of {float(first['t'][-1]):g} s "
            f"(`mobman_pin.figures.paper.run_metrics`; maxima over the windows named in the "
            f"header, the final value at the last logged instant):\n\n"
            + summary_table(runs, roundoff=1e-12))


def _verdict(res: Any) -> str:
    """"all met", or "missed: <bound names>", for the acceptance bounds on a run."""
    from mobman_pin.results.bounds import ACCEPTANCE_BOUNDS, evaluate_bounds

    got = evaluate_bounds(res, ACCEPTANCE_BOUNDS)
    missed = [b.name for b in ACCEPTANCE_BOUNDS if got[f"pass.{b.name}"] is False]
    return "all met" if not missed else "missed: " + ", ".join(missed)


def _as_run_result(res: Any, summary: dict) -> Any:
    """A SimulationResult with its summary as a run folder read back (nothing written)."""
    from mobman_pin.results.rundir import RunResult

    return RunResult(Path("<in memory>"), {k: v[0] for k, v in res.signals.items()},
                     {k: v[1] for k, v in res.signals.items()}, summary, {})


def printed_and_others(ctx: Context) -> str:
    """The bullets of docs/controllers.md on the other controllers."""
    from mobman_pin.results.metrics import metric_series

    out = []
    res, _ = ctx.run("paper", "robust_printed")
    t = res["t"]
    lm, ls = mean_std(t, res["lambda_h"][:, 0], 5.0)
    out.append(f"* **robust_printed**: the force law (5.7) as printed is biased: λ_h is "
               f"{_g(lm)} ± {_g(ls, 2)} N over 5–{float(t[-1]):g} s (mean ± std) instead of "
               f"{float(res['lambda_d'][0, 0]):g} N, with the motion part unaffected (notes, "
               f"item 15).")
    res, _ = ctx.run("paper", "nonrobust")
    t = res["t"]
    te = metric_series(res, "tracking_error")
    r_rob, _ = ctx.run("paper", "robust")
    te_r = metric_series(r_rob, "tracking_error")
    out.append(f"* **nonrobust**, the comparison the paper promises: under the same disturbance "
               f"and 20 % actuator mismatch its tracking error does not converge (max ‖Δζ‖ "
               f"over 5–{float(t[-1]):g} s {_g(window_max(t, te, 5.0))}, RMS over the run "
               f"{_g(_nan(_stat(t, te, 'rms')))} against the robust law's "
               f"{_g(_nan(_stat(r_rob['t'], te_r, 'rms')))}): its K_p = 1 has nothing to hold "
               f"gravity and the 0.8× actuator model with. Its force loop is the same law (a), "
               f"so the force is held.")
    res, _ = ctx.run("paper", "boundary_layer")
    t = res["t"]
    fe = metric_series(res, "force_error")
    bm, bs = mean_std(t, res["lambda_h"][:, 0], 5.0)
    out.append(f"* **boundary_layer**: without any model in the force law it holds 10 N within "
               f"{_g(window_max(t, fe, 1.0))} N over 1–{float(t[-1]):g} s (λ_h {_g(bm, 5)} ± "
               f"{_g(bs, 2)} N over 5–{float(t[-1]):g} s).")
    res, _ = ctx.run("paper", "computed_torque")
    t = res["t"]
    out.append(f"* **computed_torque** (a model-based reference) tracks well (RMS ‖Δζ‖ "
               f"{_g(_nan(_stat(t, metric_series(res, 'tracking_error'), 'rms')))}) "
               f"but its current tracking error reaches "
               f"{_g(window_max(t, metric_series(res, 'current_error'), 1.0))} A over "
               f"1–{float(t[-1]):g} s: it has no robust voltage terms against the 0.8× "
               f"actuator model; its K_pp = 100 acts on the initial error through the full M_L.")
    res, _ = ctx.run("paper", "pd")
    te = metric_series(res, "tracking_error")
    out.append(f"* **pd** (the simulator's smoke-test controller) holds the force but tracks "
               f"with ‖Δζ‖ = {_g(float(te[-1]))} at the last logged instant "
               f"(t = {float(res['t'][-1]):g} s).")
    return "\n".join(out) + "\n"


def mass_robustness(ctx: Context) -> str:
    """The link-mass table of docs/controllers.md: x0.7 and x1.3 at 4 kHz, with the verdicts."""
    from mobman_pin.results.metrics import metric_series

    rows = ["| plant masses and inertias | max \\|Δλ\\|, 1–20 s | max ‖Δζ‖, 5–20 s | "
            "max \\|ΔI\\| (tracking), 1–20 s | acceptance bounds |", "|---|---:|---:|---:|---|"]
    for s in (0.7, 1.3):
        res, _ = ctx.run("paper", mass_scale=s, dt_scale=0.5)
        t = res["t"]
        rows.append(f"| ×{s:g} | {_g(window_max(t, metric_series(res, 'force_error'), 1.0))} N "
                    f"| {_g(window_max(t, metric_series(res, 'tracking_error'), 5.0))} | "
                    f"{_g(window_max(t, metric_series(res, 'current_error'), 1.0))} A | "
                    f"{_verdict(res)} |")
    return "\n".join(rows) + "\n"


def other_robots(ctx: Context) -> str:
    """docs/controllers.md: the robust law on the ur5, panda and tiago scenarios."""
    from mobman_pin.results.metrics import metric_series

    rows = ["| scenario | max \\|Δλ\\| / λ_d, 2 s – end | max ‖Δζ‖, first second | "
            "max ‖Δζ‖, last second | acceptance bounds |", "|---|---:|---:|---:|---|"]
    for name in ("ur5", "panda", "tiago"):
        res, _ = ctx.run(name)
        t = res["t"]
        end = float(t[-1])
        te = metric_series(res, "tracking_error")
        rows.append(f"| {name} ({end:g} s) | "
                    f"{_g(100 * window_max(t, metric_series(res, 'force_error_rel'), 2.0), 2)} % | "
                    f"{_g(window_max(t, te, 0.0, 1.0), 2)} | {_g(window_max(t, te, end - 1.0), 2)} "
                    f"| {_verdict(res)} |")
    return "\n".join(rows) + "\n"


def acceptance_measured(ctx: Context) -> str:
    """docs/acceptance.md: each acceptance bound and regression value beside the nominal run."""
    from mobman_pin.results.bounds import (
        ACCEPTANCE_BOUNDS,
        REGRESSION_RUN,
        REGRESSION_VALUES,
        evaluate_bounds,
    )
    from mobman_pin.results.metrics import METRICS

    name, controller, duration = REGRESSION_RUN
    res, _ = ctx.run(name, controller)
    end = float(res["t"][-1])
    out = [f"The nominal run ({name} scenario, {controller} law, {end:g} s; each value the "
           f"maximum over the window t ≥ after, to the end of the run):", "",
           "| kind | name | metric | window | limit | nominal run |", "|---|---|---|---|---:|---:|"]
    for kind, bounds in (("acceptance bound", ACCEPTANCE_BOUNDS),
                         ("regression value", REGRESSION_VALUES)):
        got = evaluate_bounds(res, bounds)
        for b in bounds:
            unit = METRICS[b.metric][0]
            unit = "" if unit in ("-", "m|rad") else f" {unit}"
            v = got[f"bound.{b.name}"]
            value = _roundoff(v) if b.metric.startswith("residual") else _g(v)
            out.append(f"| {kind} | `{b.name}` | `{b.metric}` | {b.after:g}–{end:g} s | "
                       f"{b.limit:g}{unit} | {value}{unit} |")
    assert duration == end, (duration, end)
    return "\n".join(out) + "\n"


def _campaign_table() -> tuple[Any, dict]:
    from mobman_pin import campaigns

    df = campaigns.load(CAMPAIGN_DATA)
    return df, df.attrs.get("campaign", {})


def campaign_results(ctx: Context) -> str:
    """docs/campaigns.md: the full paper_robustness campaign from its stored table."""
    from mobman_pin.campaigns.report import wilson_interval

    if not (CAMPAIGN_DATA / "results.parquet").is_file():
        return "(the campaign's table is not stored in docs/data/paper_robustness)\n"
    df, meta = _campaign_table()
    ctl = list(dict.fromkeys(df["controller"].astype(str)))
    bounds = [b["name"] for b in meta.get("bounds", [])]
    dur = float(df["sim_time_s"].max())
    lines = [f"{len(df)} runs ({df['sample'].nunique()} samples × {len(ctl)} controllers, "
             f"{dur:g} s simulated each, engine {', '.join(sorted(set(df['engine'].astype(str))))})"
             f"; pass rates with their 95 % Wilson intervals:", "",
             "| controller | passed | " + " | ".join(f"`{b}` holds" for b in bounds) + " |",
             "|---|---|" + "---|" * len(bounds)]
    for c in ctl:
        d = df[df["controller"] == c]
        k, n = int(d["passed"].fillna(False).astype(bool).sum()), len(d)
        lo, hi = wilson_interval(k, n)
        cells = []
        for b in bounds:
            v = d[f"pass.{b}"]
            ev = v.notna()
            kb = int(v[ev].astype(bool).sum())
            cells.append(f"{kb} / {int(ev.sum())}")
        lines.append(f"| {c} | {k} / {n} ({100 * k / n:.0f} %, {100 * lo:.0f}–{100 * hi:.0f} %) | "
                     + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def campaign_headline(ctx: Context) -> str:
    """README.md: the full campaign's pass rates in one sentence."""
    from mobman_pin.campaigns.report import wilson_interval

    if not (CAMPAIGN_DATA / "results.parquet").is_file():
        return "(the campaign's table is not stored in docs/data/paper_robustness)\n"
    df, _ = _campaign_table()
    parts = []
    for c in dict.fromkeys(df["controller"].astype(str)):
        d = df[df["controller"] == c]
        k, n = int(d["passed"].fillna(False).astype(bool).sum()), len(d)
        lo, hi = wilson_interval(k, n)
        parts.append(f"{c} {k} / {n} ({100 * lo:.0f}–{100 * hi:.0f} %)")
    return (f"Run in full here ({len(df)} runs of {float(df['sim_time_s'].max()):g} s, judged by "
            f"the acceptance bounds), it passes: " + ", ".join(parts) + " (95 % Wilson "
            "intervals); docs/campaigns.md says where each law breaks.\n")


def campaign_breaks(ctx: Context) -> str:
    """docs/campaigns.md: where each controller breaks (worst bound, strongest parameter)."""
    if not (CAMPAIGN_DATA / "results.parquet").is_file():
        return "(the campaign's table is not stored in docs/data/paper_robustness)\n"
    df, meta = _campaign_table()
    params = [p["column"] for p in meta.get("parameters", []) if p["column"] in df.columns]
    lines = []
    for c in dict.fromkeys(df["controller"].astype(str)):
        d = df[df["controller"] == c]
        fail = d[~d["passed"].fillna(False).astype(bool)]
        worst = fail["worst_bound"].astype(str).value_counts()
        which = ", ".join(f"{b} {n}" for b, n in worst.items()) if len(worst) else "none"
        margin = d["margin"].to_numpy(dtype=float, na_value=np.nan)
        best = []
        for p in params:
            x = d[p].to_numpy(dtype=float, na_value=np.nan)
            ok = np.isfinite(x) & np.isfinite(margin)
            if ok.sum() > 3:
                rho = _spearman(x[ok], margin[ok])
                best.append((abs(rho), rho, p[len("param."):]))
        best.sort(reverse=True)
        top = "; ".join(f"`{p}` {r:+.2f}" for _, r, p in best[:2])
        if best and 0 < len(fail) < len(d):
            col = "param." + best[0][2]
            f_lo, f_hi = float(fail[col].min()), float(fail[col].max())
            a_lo, a_hi = float(d[col].min()), float(d[col].max())
            top += (f" (the failed runs have `{best[0][2]}` in {_g(f_lo)}–{_g(f_hi)}, all its "
                    f"runs {_g(a_lo)}–{_g(a_hi)})")
        q = np.nanpercentile(margin, [50, 90]) if np.isfinite(margin).any() else [math.nan] * 2
        lines.append(f"* **{c}**: {len(fail)} of {len(d)} runs fail; the worst bound of a failed "
                     f"run: {which}. Worst ratio (statistic / limit) median {_g(q[0])}, 90th "
                     f"percentile {_g(q[1])}; the parameters it follows most (Spearman rank "
                     f"correlation with the worst ratio): {top or 'none'}.")
    return "\n".join(lines) + "\n"


def campaign_time(ctx: Context) -> str:
    """docs/campaigns.md: how long the full campaign took, and where (docs/data/.../run.json)."""
    import json

    path = CAMPAIGN_DATA / "run.json"
    if not path.is_file() or not (CAMPAIGN_DATA / "results.parquet").is_file():
        return "(the campaign's run record is not stored in docs/data/paper_robustness)\n"
    r = json.loads(path.read_text(encoding="utf-8"))
    df, _ = _campaign_table()
    wall = float(r["wall_time_s"])
    work = float(df["wall_time_s"].sum())
    loops = df["loop_time_s"].to_numpy(dtype=float, na_value=np.nan)
    return (f"**Time.** The {len(df)} runs took {wall:.0f} s of wall time ({wall / 60:.1f} min, "
            f"the whole `mobman campaign` call: cluster start, checks, runs, report) on "
            f"{r['workers']} local workers, on {r['machine']} ({r['cpus']} cores; load average "
            f"{r['load_before']:.1f} before and {r['load_after']:.1f} after: the machine was "
            f"shared with other jobs), at commit {r['commit'][:10]} on {r['date']}. The workers "
            f"spent {work:.0f} s on the runs ({work / len(df):.2f} s a run, of which the "
            f"simulation loop {float(np.nanmean(loops)):.2f} s), {work / wall:.2f} worker-seconds "
            f"per wall second. `make bench` (benchmarks/bench_campaign.py) measures the per-run "
            f"cost and the 2-worker speed-up on the first 200 runs.\n")


def _breakdown(b: dict) -> str:
    """Where a campaign run's time goes (bench_campaign.py's breakdown), in words [ms]."""
    parts = [("parsing its scenario", "parse"), ("the build", "build"),
             ("the compiled engine's set-up", "engine_setup"), ("the loop", "loop"),
             ("the summary and checks", "summary"), ("the bounds and the row", "bounds_row")]
    return ", ".join(f"{what} {1e3 * float(b[k]):.1f}" for what, k in parts)


def campaign_bench(ctx: Context) -> str:
    """docs/campaigns.md: the campaign throughput of benchmarks/bench_campaign.py (its record)."""
    import json

    path = CAMPAIGN_DATA.parent / "bench_campaign.json"
    if not path.is_file():
        return "(no record of benchmarks/bench_campaign.py in docs/data/bench_campaign.json)\n"
    r = json.loads(path.read_text(encoding="utf-8"))
    one = r["one_worker"]
    ratio, speed = float(r["per_run_over_loop"]), float(r["speedup_steady"])
    target = float(r.get("target", 1.3))
    loop = float(one.get("steady_loop_s", one["loop_s"]))
    text = (f"**Throughput** (`benchmarks/bench_campaign.py`, part of `make bench`, on "
            f"{r['date']}; the first {r['runs']} runs of this campaign, {r['cpus']} cores, load "
            f"average {r['load_before']:.1f} before and {r['load_after']:.1f} after): on one "
            f"worker a run costs {one['steady_s_per_run']:.3f} s (steady: between the first and "
            f"the last finished run) against {loop:.3f} s for its simulation loop, "
            f"{ratio:.2f}× (target ≤ {target:g}×: {'met' if ratio <= target else 'missed'}"
            + (f"; issue 23's ≤ 1.3×: {'met' if ratio <= 1.3 else 'missed'}" if target < 1.3
               else "")
            + f"); 2 workers run {speed:.2f}× as many runs a second as one (target ≥ 1.8×: "
            f"{'met' if speed >= 1.8 else 'missed'}; {float(r['speedup_whole']):.2f}× for the "
            f"whole calls, cluster start included; with 2 workers the loop itself took "
            f"{float(r['two_workers']['loop_s']):.3f} s a run against {one['loop_s']:.3f} s "
            f"with one, so the two did not have two free cores).")
    hum = r.get("humanoid")
    if hum:
        h1, hr = hum["one_worker"], float(hum["per_run_over_loop"])
        text += (f" A humanoid campaign (TALOS with `locked_prefixes`: its start pose solved, "
                 f"drives sized, gains automatic; {hum['runs']} runs, {hum['samples']} force "
                 f"set-points x {', '.join(hum['controllers'])}, {hum['duration_s']:g} s each) "
                 f"costs {h1['steady_s_per_run']:.3f} s a run on one worker against "
                 f"{float(h1['steady_loop_s']):.3f} s for its loop, {hr:.2f}× (target ≤ "
                 f"{target:g}×: {'met' if hr <= target else 'missed'}).")
    if r.get("breakdown"):
        text += (" A worker keeps what a run built for the next runs whose inputs it shares "
                 "(the composed robot, the start pose, the models, the feasibility check's "
                 "path, the tabulated reference; `mobman_pin/scenarios/reuse.py`); what is "
                 "left of a run beside its loop is its own. Where a run's time goes, in ms "
                 f"(the same tasks in one process): paper {_breakdown(r['breakdown'])}")
        if hum and hum.get("breakdown"):
            text += f"; humanoid {_breakdown(hum['breakdown'])}"
        fresh = [(name, b) for name, b in (("paper", r.get("breakdown_fresh")),
                                            ("humanoid", (hum or {}).get("breakdown_fresh")))
                 if b]
        if fresh:
            text += ("; built afresh (no worker cache, as before issue 33) the same runs cost "
                     + ", ".join(f"{float(b['task']) / float(b['loop']):.2f}× their loop "
                                 f"({name}: build {1e3 * float(b['build']):.1f} ms)"
                                 for name, b in fresh))
        text += (". The build is the sample's own: the paper's samples change the plant's "
                 "masses and the start pose (the models and the feasibility check are made "
                 "again, once for the three controllers), the humanoid's the force (the "
                 "feasibility needs and the automatic gains, which are sized inside the drives "
                 "the force loads).\n")
    else:
        text += (" A worker keeps what does not change between runs (the package versions, "
                 "the composed robot in its cache, the scenario's files, written once); the "
                 "rest of a run's cost beside its loop is its own (parsing its scenario, "
                 "scaling the plant, building the compiled loop for it, the summary and the "
                 "bounds).\n")
    return text


def _spearman(x: np.ndarray, y: np.ndarray) -> float:
    def rank(a: np.ndarray) -> np.ndarray:
        order = np.argsort(a, kind="mergesort")
        r = np.empty(len(a))
        r[order] = np.arange(len(a))
        return r

    rx, ry = rank(x), rank(y)
    if rx.std() == 0 or ry.std() == 0:
        return 0.0
    return float(np.corrcoef(rx, ry)[0, 1])


#: Statement name -> function (context -> markdown text).
STATEMENTS: Mapping[str, Callable[[Context], str]] = {
    "nominal-summary": nominal_summary,
    "robust-findings": robust_findings,
    "controllers-table": controllers_table,
    "other-controllers": printed_and_others,
    "mass-robustness": mass_robustness,
    "other-robots": other_robots,
    "acceptance-measured": acceptance_measured,
    "campaign-results": campaign_results,
    "campaign-headline": campaign_headline,
    "campaign-breaks": campaign_breaks,
    "campaign-time": campaign_time,
    "campaign-bench": campaign_bench,
}


# ---------------------------------------------------------------------------------- generator


def blocks(text: str) -> list[tuple[str, str]]:
    """The generated blocks of a text: (name, body) in order."""
    return [(m.group("name"), m.group("body")) for m in BLOCK.finditer(text)]


#: The context of the runs that :func:`statement` writes from (one per process: each run once
#: over all the files).
_CONTEXT: list[Context] = []


def statement(name: str, ctx: Context | None = None) -> None:
    """Writes statement ``name``'s text as the output of the cog block that calls it.

    Args:
        name: A name of :data:`STATEMENTS`.
        ctx: The runs (None: one shared by the process).

    Raises:
        KeyError: ``name`` is no statement.
    """
    import cog  # the module cogapp gives the block's code while it runs

    if name not in STATEMENTS:
        raise KeyError(f"generated block {name!r} names no statement; the statements are "
                       f"{sorted(STATEMENTS)}")
    if ctx is None:
        if not _CONTEXT:
            _CONTEXT.append(Context())
        ctx = _CONTEXT[0]
    cog.out(STATEMENTS[name](ctx))


def regenerate(text: str, ctx: Context, where: str = "text") -> str:
    """The text with each generated block written anew by its statement (through cogapp).

    Raises:
        KeyError: A block names no statement of :data:`STATEMENTS`.
    """
    from cogapp import Cog

    for name, _ in blocks(text):
        if name not in STATEMENTS:
            raise KeyError(f"{where}: generated block {name!r} names no statement; the "
                           f"statements are {sorted(STATEMENTS)}")
    cog = Cog()
    cog.options.defines = {"statement": lambda name: statement(name, ctx)}
    return cog.process_string(text, fname=where)


def _files(paths: Sequence[str], root: Path) -> Iterable[Path]:
    return [Path(p) if Path(p).is_absolute() else root / p for p in (paths or DOC_FILES)]


def main(argv: Sequence[str] | None = None) -> int:
    """Regenerate (or ``--check``) the generated blocks of the docs; returns the exit code."""
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("files", nargs="*", help=f"default: {' '.join(DOC_FILES)}")
    ap.add_argument("--check", action="store_true", help="exit 1 if a block differs")
    args = ap.parse_args(argv)
    ctx = Context()
    differ = []
    for path in _files(args.files, ROOT):
        old = path.read_text(encoding="utf-8")
        new = regenerate(old, ctx, str(path))
        if new != old:
            differ.append(path)
            if not args.check:
                path.write_text(new, encoding="utf-8")
    for p in differ:
        print(f"{'differs' if args.check else 'rewritten'}: {p}")
    return 1 if (args.check and differ) else 0


if __name__ == "__main__":
    sys.exit(main())
