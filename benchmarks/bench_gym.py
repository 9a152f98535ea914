"""The Gymnasium environment's speed (issue 31, point 4): environment steps per second.

Printed, on the paper's task (``mobman/ForceMotion-v0``), one control period (0.5 ms) a step,
current references through the PI current loop (``action="current"``), a fixed action (the
environment's cost does not depend on its value), each figure the best of ``--repeat`` with
the machine's load average (a loaded machine slows every figure; the three one-environment
loops take their tries in turn, so a burst of load slows them alike):

1. one environment on one core: ``env.unwrapped.step`` (target >= 20,000 steps/s) and
   through ``gymnasium.make``'s wrappers (order enforcing, the passive checker);
2. the simulation alone (``Simulation.step`` with the same PI loop): the floor under the
   environment, and what the environment adds a step;
3. the vectorized environments (``gymnasium.make_vec``): ``--envs`` environments in one
   process (``"sync"``) and in one process each (``"async"``), in environment steps per
   second over all of them;
4. with ``--profile``: where a step's time goes (cProfile, the top functions by own time).

Run: ``.venv/bin/python benchmarks/bench_gym.py [--steps 20000] [--repeat 3] [--envs 2]
[--profile]`` (``make bench`` runs it).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import platform
import pstats
import time
import warnings

import numpy as np

TARGET = 20_000  # steps/s, one environment on one core


def _load() -> str:
    return f"load {os.getloadavg()[0]:.2f}"


def _rate(fn, steps: int, repeat: int) -> float:
    """The best steps/s of ``fn(steps)`` over ``repeat`` tries."""
    best = 0.0
    for _ in range(repeat):
        t0 = time.perf_counter()
        done = fn(steps)
        best = max(best, done / (time.perf_counter() - t0))
    return best


def _env_loop(env, action):
    def run(steps: int) -> int:
        env.reset(seed=0)
        for _ in range(steps):
            _, _, term, trunc, _ = env.step(action)
            if term or trunc:
                env.reset()
        return steps
    return run


def _sim_loop(env, action):
    """Simulation.step with the PI loop the environment would build (no observation, reward)."""
    from mobman_pin.control.current_loops import PICurrentLoop

    base = env.unwrapped
    sim = base.simulation
    K_p, K_i = base.current_gains
    R0 = np.asarray(sim.nominal.motors.R_a, dtype=float)

    def run(steps: int) -> int:
        sim.reset()
        loop = None
        for _ in range(steps):
            loop = PICurrentLoop(R0 * action, action, K_p, K_i,
                                 loop.z if loop is not None else None)
            st = sim.step(loop)
            if st.done:
                sim.reset()
                loop = None
        return steps
    return run


def _vector_loop(envs, action):
    batch = np.tile(action, (envs.num_envs, 1))

    def run(steps: int) -> int:
        envs.reset(seed=0)
        n = max(1, steps // envs.num_envs)
        for _ in range(n):
            envs.step(batch)
        return n * envs.num_envs
    return run


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--steps", type=int, default=20_000, help="steps a try (default 20000)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--envs", type=int, default=2, help="vectorized environments (default 2)")
    ap.add_argument("--engine", default=None, choices=("compiled", "python"))
    ap.add_argument("--profile", action="store_true", help="cProfile one try of the env")
    ap.add_argument("--json", metavar="PATH", help="also store the rows in PATH (JSON; "
                    "tools/make_results.py's engines step: docs/gym.md's speed table)")
    args = ap.parse_args(argv)
    rows: list[dict[str, str]] = []

    def row(what: str, rate: float, target: str = "", note: str = "") -> None:
        rows.append({"what": what, "measured": f"{rate:,.0f} steps/s ({1e6 / rate:.1f} us a step)",
                     "target": target, "floor": "", "note": f"{note} ({_load()})".strip()})

    warnings.simplefilter("ignore")
    import gymnasium as gym

    import mobman_pin.gym as mg

    print(f"bench_gym: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, "
          f"python {platform.python_version()}, {_load()}")
    opts = {"engine": args.engine} if args.engine else {}
    env = gym.make(mg.ENV_ID, **opts)
    base = env.unwrapped
    m = base.action_space.shape[0]
    action = np.zeros(m)
    print(f"paper task: {base.observation_space.shape[0]} observations, {m} actions, "
          f"dt = {base.dt * 1e3:g} ms a step, episodes of {base.duration:g} s "
          f"({round(base.duration / base.dt)} steps)")
    # the three loops in turn, each try of each in every round (a load burst then slows all
    # three alike instead of one), the best of each
    loops = (_env_loop(base, action), _env_loop(env, action), _sim_loop(env, action))
    best = [0.0, 0.0, 0.0]
    for _ in range(args.repeat):
        for i, fn in enumerate(loops):
            best[i] = max(best[i], _rate(fn, args.steps, 1))
    raw, wrapped, sim = best
    print(f"1. one environment, env.unwrapped.step: {raw:,.0f} steps/s "
          f"({1e6 / raw:.1f} us a step; target >= {TARGET:,}: "
          f"{'met' if raw >= TARGET else 'MISSED'}), {_load()}")
    print(f"   through gymnasium.make's wrappers: {wrapped:,.0f} steps/s "
          f"({1e6 / wrapped:.1f} us a step), {_load()}")
    row("one environment (`env.unwrapped.step`)", raw, f"{TARGET:,} steps/s",
        "met" if raw >= TARGET else "missed")
    row("through `gymnasium.make`'s wrappers", wrapped)
    row("the simulation alone (`Simulation.step` with the same PI loop)", sim, "",
        f"the environment adds {1e6 / raw - 1e6 / sim:.1f} us a step")
    print(f"2. the simulation alone (Simulation.step with the PI loop): {sim:,.0f} steps/s "
          f"({1e6 / sim:.1f} us a step); the environment adds {1e6 / raw - 1e6 / sim:.1f} us "
          f"a step (observation, reward, checks), {_load()}")
    env.close()
    for mode in ("sync", "async"):
        envs = gym.make_vec(mg.ENV_ID, num_envs=args.envs, vectorization_mode=mode, **opts)
        try:
            rate = _rate(_vector_loop(envs, action), args.steps, args.repeat)
        finally:
            envs.close()
        print(f"3. {args.envs} environments, vectorization_mode={mode!r}: {rate:,.0f} "
              f"environment steps/s over all of them, {_load()}")
        row(f"{args.envs} environments, `vectorization_mode=\"{mode}\"`", rate, "",
            "over all of them")
    if args.json:
        import json
        from pathlib import Path

        from mobman_pin.io import atomic_write_text

        record = {"script": "benchmarks/bench_gym.py", "repeat": args.repeat,
                  "load": [round(x, 2) for x in os.getloadavg()], "rows": rows}
        atomic_write_text(Path(args.json), json.dumps(record, indent=1) + "\n")
    if args.profile or raw < TARGET:
        env = gym.make(mg.ENV_ID, **opts).unwrapped
        prof = cProfile.Profile()
        run = _env_loop(env, action)
        prof.enable()
        run(args.steps)
        prof.disable()
        env.close()
        s = io.StringIO()
        pstats.Stats(prof, stream=s).sort_stats("tottime").print_stats(14)
        print(f"4. where a step's time goes (cProfile of {args.steps} steps, own time; the "
              "profiler inflates Python calls):")
        print("\n".join(line for line in s.getvalue().splitlines()[6:] if line.strip()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
