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

from .io import atomic_write_text

__all__ = ["ReproduceResult", "reproduce", "shipped_scenario"]


def shipped_scenario(name: str = "paper") -> Path:
    """Path of a scenario shipped in ``scenarios/`` (``paper``, ``ur5``, ``panda``, ``tiago``):
    see :func:`mobman_pin.resources.scenario_path`."""
    from .resources import scenario_path

    return scenario_path(name)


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
        out_dir: output folder (created).
        controllers: controller names (see ``mobman_pin.controllers.CONTROLLERS``).
        scenario: scenario file; default the shipped paper scenario.
        duration: override the scenario's duration [s] (for quick checks).
        progress: progress bars.
        replay: write a replay HTML into each run folder.
        figures: write the figures and the summary table.
        log: where progress messages go (``print``; None for silence).

    Returns:
        A :class:`ReproduceResult` with every path written.
    """
    from .controllers import controller_for_scenario
    from .replay import replay_run
    from .results import load
    from .runner import build, run_scenario
    from .scenarios import load_scenario

    t0 = time.perf_counter()
    say = log or (lambda *a, **k: None)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sc = load_scenario(scenario or shipped_scenario("paper"))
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
            if robot is None:
                robot = build(sc).robot
            res.replays[name] = replay_run(path, path / "replay.html", robot)
            say(f"  replay: {res.replays[name]}")
    if figures and res.runs:
        from .plots import paper_figures, summary_table

        runs = {n: load(p) for n, p in res.runs.items()}
        res.figures = paper_figures(runs, out / "figures")
        res.table = out / "summary.md"
        atomic_write_text(res.table, "# Paper scenario: controllers compared\n\n"
                           + summary_table(runs) + "\n")
        say(f"figures: {out / 'figures'} ({len(res.figures)} PNG); table: {res.table}")
    res.wall_time_s = time.perf_counter() - t0
    say(f"done in {res.wall_time_s:.1f} s")
    return res
