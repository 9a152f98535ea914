"""Improve the shipped robust controller on the paper's task with a residual policy (CMA-ES).

The environment is ``mobman/ForceMotion-v0`` with ``action="residual"``: the shipped robust
controller computes its command every control period, and the policy adds a correction [A] to
its current references, a linear map of the measured tracking and force errors
(:class:`mobman_pin.gym.residual.LinearResidualPolicy`; zero weights are the shipped
controller exactly). CMA-ES (the ``cma`` package) searches the weights on the environment's
return: minus the time integral of the weighted tracking, force and effort costs
(:class:`mobman_pin.gym.env.RewardWeights`), every candidate one episode from the same seeded
reset. The script prints the return before (the shipped controller) and after (the best
residual), and with ``--record`` and ``--figure`` stores the result and its figure (what
docs/gym.md shows: ``tools/make_results.py --only gym`` runs it)::

    .venv/bin/python examples/residual_cma.py                      # the docs' settings
    .venv/bin/python examples/residual_cma.py --duration 0.05 --generations 1 --popsize 2

Needs the ``gym`` extra (gymnasium, cma) and, for ``--figure``, the ``figures`` extra.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

#: The docs' settings: 1.5 s episodes of the paper's task (the start transient, where the
#: shipped controller's error is largest: the paper starts 2 m from the desired y), 16
#: generations of 8 candidates, a first step of 2 A per unit feature; then both controllers
#: for 5 s (past the search's horizon).
DEFAULTS = {"duration": 1.5, "generations": 16, "popsize": 8, "sigma0": 2.0, "seed": 0,
            "eval_duration": 5.0}


#: The stored error series keep every this many steps (the figure's resolution: 5 ms).
SERIES_EVERY = 10


def _load() -> list[float] | None:
    return [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else None


def run(duration: float, generations: int, popsize: int, sigma0: float, seed: int,
        engine: str | None = None, eval_duration: float = 0.0, log: Any = print
        ) -> dict[str, Any]:
    """The search and the before/after episodes; returns the record (JSON-ready).

    With ``eval_duration`` > 0 [s] the shipped controller and the best residual also run one
    episode of that length (past the search's horizon: does the residual still help?).
    """
    from mobman_pin.gym import ForceMotionEnv
    from mobman_pin.gym.residual import LinearResidualPolicy, rollout, search

    load_before = _load()
    t0 = time.perf_counter()
    env = ForceMotionEnv("paper", action="residual", engine=engine, duration=duration)
    try:
        result = search(env, generations=generations, popsize=popsize, sigma0=sigma0,
                        seed=seed, log=log)
        zero = LinearResidualPolicy(env.layout, env.action_limit)
        best = LinearResidualPolicy(env.layout, env.action_limit, result.weights)
        before = rollout(env, zero, seed=seed, record=True)
        after = rollout(env, best, seed=seed, record=True)
    finally:
        env.close()

    def episode(r: Any) -> dict[str, Any]:
        return {"return": r.ret, "terms": r.terms, "steps": r.steps, "terminated": r.terminated,
                "wall_s": r.wall_s,
                "final_tracking_error": float(r.tracking_error[-1]),
                "final_force_error_N": float(r.force_error[-1]),
                "series_every": SERIES_EVERY,
                "t": r.t[::SERIES_EVERY].tolist(),
                "tracking_error": r.tracking_error[::SERIES_EVERY].tolist(),
                "force_error_N": r.force_error[::SERIES_EVERY].tolist()}

    steps = (result.evaluations + 2) * before.steps  # the search's episodes, before, after
    evaluation = None
    if eval_duration > 0:
        longer = ForceMotionEnv("paper", action="residual", engine=engine,
                                duration=eval_duration)
        try:
            ev = {name: rollout(longer, p, seed=seed, record=True)
                  for name, p in (("before", zero), ("after", best))}
        finally:
            longer.close()
        evaluation = {"duration_s": eval_duration,
                      **{name: {"return": r.ret, "terms": r.terms, "steps": r.steps,
                                "terminated": r.terminated,
                                "final_tracking_error": float(r.tracking_error[-1]),
                                "final_force_error_N": float(r.force_error[-1]),
                                "max_force_error_N": float(r.force_error.max())}
                         for name, r in ev.items()}}
    return {"scenario": "paper", "duration_s": duration, "dt_control_s": env.dt,
            "engine": engine or "default", "reward_weights": vars(env.weights),
            "search": result.to_dict(), "before": episode(before), "after": episode(after),
            "evaluation": evaluation,
            "wall_s": time.perf_counter() - t0, "env_steps": steps,
            "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
            "load_before": load_before, "load_after": _load()}


def figure(record: dict[str, Any], path: Path) -> Path:
    """The search's progress and the errors before and after, as a PNG."""
    from mobman_pin.extras import require

    require("figures", what="residual_cma.py --figure")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s, b, a = record["search"], record["before"], record["after"]
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.6), layout="constrained")
    gen = [h["generation"] for h in s["history"]]
    ax[0].semilogy(gen, [-h["best"] for h in s["history"]], "o-", label="best of the generation")
    ax[0].semilogy(gen, [-h["mean"] for h in s["history"]], ".--",
                   label="mean of the generation")
    ax[0].axhline(-s["baseline_return"], color="k", lw=1, label="shipped controller (W = 0)")
    ax[0].set(xlabel="CMA-ES generation", ylabel="cost = -return", title="the search")
    ax[0].legend(fontsize=8)
    for r, name, style in ((b, "shipped robust controller", "k-"),
                           (a, "with the residual policy", "C3-")):
        ax[1].semilogy(r["t"], np.maximum(r["tracking_error"], 1e-9), style, lw=1, label=name)
        ax[2].semilogy(r["t"], np.maximum(r["force_error_N"], 1e-9), style, lw=1, label=name)
    ax[1].set(xlabel="t [s]", ylabel="||zeta - zeta_d|| [m, rad]", title="tracking error")
    ax[2].set(xlabel="t [s]", ylabel="|lambda - lambda_d| [N]", title="force error")
    ax[1].legend(fontsize=8)
    fig.suptitle(f"paper task, {record['duration_s']:g} s episodes: return "
                 f"{s['baseline_return']:.4g} -> {s['best_return']:.4g}", fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    """The command line (see the module docstring); returns the exit code."""
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--duration", type=float, default=DEFAULTS["duration"],
                    help="episode length [s] (default %(default)s)")
    ap.add_argument("--generations", type=int, default=DEFAULTS["generations"])
    ap.add_argument("--popsize", type=int, default=DEFAULTS["popsize"])
    ap.add_argument("--sigma0", type=float, default=DEFAULTS["sigma0"],
                    help="CMA-ES initial step [A per unit feature] (default %(default)s)")
    ap.add_argument("--seed", type=int, default=DEFAULTS["seed"])
    ap.add_argument("--engine", choices=("compiled", "python"), default=None)
    ap.add_argument("--eval-duration", type=float, default=DEFAULTS["eval_duration"],
                    help="also run both controllers for this long [s] (0: not; default "
                         "%(default)s)")
    ap.add_argument("--record", type=Path, help="write the result as JSON here")
    ap.add_argument("--figure", type=Path, help="write the figure (PNG) here")
    args = ap.parse_args(argv)
    record = run(args.duration, args.generations, args.popsize, args.sigma0, args.seed,
                 args.engine, args.eval_duration)
    s = record["search"]
    print(f"return before (the shipped robust controller): {s['baseline_return']:.6g}")
    print(f"return after (with the residual policy):       {s['best_return']:.6g}")
    ev = record["evaluation"]
    if ev is not None:
        print(f"over {ev['duration_s']:g} s: return before {ev['before']['return']:.6g}, after "
              f"{ev['after']['return']:.6g}")
    print(f"{s['evaluations']} episodes of {record['duration_s']:g} s, "
          f"{record['env_steps']} environment steps in {record['wall_s']:.1f} s "
          f"(load {record['load_before']} -> {record['load_after']})")
    if args.record is not None:
        args.record.parent.mkdir(parents=True, exist_ok=True)
        args.record.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
        print(f"wrote {args.record}")
    if args.figure is not None:
        print(f"wrote {figure(record, args.figure)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
