"""``mobman reproduce``: the paper's simulation end to end.

Runs the paper scenario (``scenarios/paper.toml``) with the robust and the non-robust controller,
writes one run folder per controller (``<out>/<controller>/``, with its replay HTML), the paper's
Figures 2-9 and a constraint-residual figure as PNG (``<out>/figures/``), and a markdown table
comparing the controllers (``<out>/summary.md``).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mobman_pin.extras import require
from mobman_pin.io import atomic_write_text, through_links
from mobman_pin.resources import scenario_path

__all__ = ["ReproduceResult", "reproduce", "summary_markdown", "targets_table"]


@dataclass
class ReproduceResult:
    """Where ``reproduce`` wrote its outputs, and the run summaries."""

    out_dir: Path
    runs: dict[str, Path] = field(default_factory=dict)
    replays: dict[str, Path] = field(default_factory=dict)
    figures: list[Path] = field(default_factory=list)
    table: Path | None = None
    summaries: dict[str, dict[str, Any]] = field(default_factory=dict)
    wall_time_s: float = 0.0


def reproduce(out_dir: str | os.PathLike[str] = "results/paper",
              controllers: Sequence[str] = ("robust", "nonrobust"), *,
              scenario: str | os.PathLike[str] | None = None, duration: float | None = None,
              progress: bool = True, replay: bool = True, figures: bool = True,
              log: Callable[..., object] | None = print) -> ReproduceResult:
    """Reproduce the paper's simulation.

    Args:
        out_dir: output folder (created): new, empty, or written by an earlier ``reproduce``
            (marked by :data:`mobman_pin.results.checks.REPRODUCE_MARKER`); its run folders
            are replaced, other files in it are left alone.
        controllers: controller names (see ``mobman_pin.controllers.CONTROLLERS``).
        scenario: scenario file; default the shipped paper scenario.
        duration: override the scenario's duration [s] (for quick checks).
        progress: progress bars.
        replay: write a replay HTML into each run folder.
        figures: write the figures and the summary table.
        log: where progress messages go (``print``; None for silence).

    Returns:
        A :class:`ReproduceResult` with every path written.

    Raises:
        MissingExtraError: With ``figures``, before anything runs, if matplotlib (the
            ``figures`` extra) is not installed.
        ResultsError: Before anything runs, if ``out_dir`` is a file, a folder that reproduce
            did not write (saying what it holds), holds the scenario, or holds something
            other than a run folder where a controller's run goes
            (:func:`mobman_pin.results.checks.check_reproduce_out`).
    """
    if figures:
        require("figures", what="reproduce", hints={"figures": "or pass figures=False"})
    from mobman_pin.results.checks import check_reproduce_out

    scenario = scenario or scenario_path("paper")
    check_reproduce_out(out_dir, controllers, scenario=scenario)  # before anything runs
    from mobman_pin.replay import replay_run
    from mobman_pin.results.rundir import load, load_run_robot
    from mobman_pin.scenarios import load_scenario
    from mobman_pin.scenarios.controller_loader import controller_for_scenario
    from mobman_pin.scenarios.runner import run_scenario

    t0 = time.perf_counter()
    say = log or (lambda *a, **k: None)
    out = Path(out_dir)
    through_links(out).mkdir(parents=True, exist_ok=True)  # a link: its target made
    _mark(out, scenario, controllers)
    sc = load_scenario(scenario)
    res = ReproduceResult(out)
    robot = None
    for name in controllers:
        ctl = controller_for_scenario(name, sc)
        say(f"simulating {sc.name} with the {name} controller ...")
        _, summary, path = run_scenario(sc, out / name, controller=ctl, progress=progress,
                                        duration=duration)
        res.runs[name] = path
        res.summaries[name] = summary
        f = summary["final"]
        say(f"  {path}: final tracking error {f['tracking_error']:.3g}, contact force "
            f"{f['lambda_h_N'][0]:.4g} N, wall {summary['info']['wall_time_s']:.1f} s")
        if replay:
            if robot is None:  # the robot the run recorded (every run has the same one)
                robot = load_run_robot(path)
            res.replays[name] = replay_run(path, path / "replay.html", robot)
            say(f"  replay: {res.replays[name]}")
    if figures and res.runs:
        from mobman_pin.figures.paper import paper_figures, wheel_torque_note

        runs = {n: load(p) for n, p in res.runs.items()}
        if robot is None:
            robot = load_run_robot(next(iter(res.runs.values())))
        note = wheel_torque_note(robot, runs)
        res.figures = paper_figures(runs, out / "figures",
                                    captions={"fig4_torques.png": note} if note else None)
        res.table = out / "summary.md"
        atomic_write_text(res.table, summary_markdown(runs, sc, replays=bool(res.replays)))
        say(f"figures: {out / 'figures'} ({len(res.figures)} PNG); table: {res.table}")
    res.wall_time_s = time.perf_counter() - t0
    say(f"done in {res.wall_time_s:.1f} s")
    return res


def _mark(out: Path, scenario: str | os.PathLike[str], controllers: Sequence[str]) -> None:
    """Writes the marker that says ``out`` is a reproduce folder.

    A later reproduce may write over a folder with this marker; other commands refuse it.
    """
    import json

    from mobman_pin.results.checks import REPRODUCE_FORMAT, REPRODUCE_MARKER
    from mobman_pin.results.rundir import package_versions

    atomic_write_text(out / REPRODUCE_MARKER, json.dumps({
        "format": REPRODUCE_FORMAT, "version": 1, "scenario": os.fspath(scenario),
        "controllers": list(controllers),
        "mobman-pin": package_versions().get("mobman-pin")}, indent=2) + "\n")


def _cell(tg: Any) -> str:
    """A measured value with its verdict, for a markdown cell."""
    if tg.value is None:
        return f"n/a (the run ends before {tg.after:g} s)" if tg.after > 0 else "n/a"
    return f"{tg.value:.3g} ({'met' if tg.met else '**missed**'})"


#: The targets' rows in summary.md: (bound name, what is measured, without "|" so that the
#: markdown stays a table).
_TARGET_ROWS = {
    "force": "max Δλ / λ_d = (λ_h − λ_d) / λ_d, t ≥ {after:g} s",
    "tracking": "max ‖Δζ‖ = ‖ζ − ζ_d‖, t ≥ {after:g} s",
    "current": "max ΔI = I − I_ref(t−) (any motor; the reference being followed), "
               "t ≥ {after:g} s",
    "contact": "max contact residual h(q)",
    "rolling": "max rolling residual ‖A(q) q̇‖",
}


def targets_table(runs: dict[str, Any]) -> str:
    """A markdown table: each acceptance bound, its limit, and each run's value.

    Args:
        runs: Controller label -> :class:`~mobman_pin.results.rundir.RunResult`.

    Returns:
        The table (header, separator, one row per target), values from
        :func:`mobman_pin.results.targets.evaluate_targets`.
    """
    from mobman_pin.results.targets import evaluate_targets

    evaluated = {name: evaluate_targets(r) for name, r in runs.items()}
    first = next(iter(evaluated.values()))
    lines = ["| target | bound | " + " | ".join(evaluated) + " |",
             "|---|---|" + "---|" * len(evaluated)]
    for i, tg in enumerate(first):
        unit = {"m|rad": " (m, rad)", "-": " (of the set-point)"}.get(tg.unit, f" {tg.unit}")
        what = _TARGET_ROWS.get(tg.name, tg.what.replace("|", "")).format(after=tg.after)
        cells = [_cell(ev[i]) for ev in evaluated.values()]
        lines.append(f"| {what} | < {tg.limit:g}{unit} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def summary_markdown(runs: dict[str, Any], scenario: Any, *, replays: bool = True) -> str:
    """The text of ``summary.md``, the summary of a reproduce folder.

    It says what was run, puts the acceptance bounds beside the measured values, and gives
    every error, peak and residual per controller.

    Args:
        runs: Controller label -> :class:`~mobman_pin.results.rundir.RunResult`.
        scenario: The :class:`~mobman_pin.scenarios.Scenario` that was run.
        replays: Whether the run folders hold ``replay.html``.

    Returns:
        The markdown text.
    """
    from mobman_pin.figures.paper import T_SETTLE, summary_table

    first = next(iter(runs.values()))
    duration = float(first["t"][-1])
    names = ", ".join(f"`{n}`" for n in runs)
    where = ("Figures 2-10 are in `figures/`; each controller's run folder (`<controller>/`) "
             "holds the logged signals" + (" and `replay.html`, a 3-D replay that opens "
                                             "offline in a browser" if replays else "") + ".")
    text = [
        f"# {scenario.name.capitalize()} scenario: controllers compared",
        "",
        f"The `{scenario.name}` scenario ({duration:g} s simulated; "
        f"{scenario.description.strip().rstrip('.')}) run with the {names} controllers. The "
        f"first table puts the acceptance bounds (`mobman_pin.results.bounds.ACCEPTANCE_BOUNDS`, "
        f"which campaigns judge runs by: task tolerances, each with its reason in "
        f"docs/acceptance.md; the paper states no numbers) beside each "
        f"run's value: the largest error over the window after the start-up transient, "
        f"Δλ = λ_h − λ_d the contact-force error, Δζ = ζ − ζ_d the motion-tracking error "
        f"[m and rad mixed], ΔI = I − I_ref(t−) the drives' current error against the "
        f"reference they were following (the control period's lag apart); \"met\" means below "
        f"the bound. The second table gives every number per controller, computed from the "
        f"logged samples (`mobman_pin.figures.paper.run_metrics`): the final and RMS tracking error, "
        f"the force and current errors after {T_SETTLE:g} s, and over every step the peak "
        f"voltage and the largest constraint residuals (round-off when the constraints hold). "
        f"{where}",
        "",
        "## The acceptance bounds",
        "",
        targets_table(runs),
        "## All numbers",
        "",
        summary_table(runs),
    ]
    from mobman_pin.results.rundir import energy_markdown

    energy = energy_markdown({n: r.summary for n, r in runs.items()})
    if energy:
        text += ["", energy]
    return "\n".join(text)
