"""Replay pages: file size, build time, and load time in headless Chromium.

For each robot (the paper's, the UR5 on the shipped base, TIAGo) a made-up 20 s run at the
default 25 fps: the base drives a wave, the joints swing, the tip presses 10 N. Prints the
page's size [MB], the time to build it [s], and in headless Chromium (if installed: `make
browser`) the time from opening the file to the page being ready (commands run, player
started) and to its first drawn frame [s].

    .venv/bin/python benchmarks/bench_replay.py [--seconds 20] [--robots paper ur5 tiago]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def _run(robot, seconds: float):
    t = np.linspace(0.0, seconds, int(seconds * 200) + 1)
    q = np.tile(robot.q_home, (t.size, 1))
    q[:, 1] = 1.5 * np.sin(t)
    q[:, 2] = np.sin(t)
    q[:, 3:] += 0.2 * np.sin(np.outer(t, np.arange(1, robot.nq - 2)) * 0.3)
    pts = np.column_stack([q[:, 0] + 0.5, q[:, 1], np.full(t.size, 0.7)])
    return t, q, pts


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--robots", nargs="+", default=["paper", "ur5", "tiago"])
    args = parser.parse_args(argv)

    from mobman_pin.replay import build_replay, save_replay
    from mobman_pin.robot import load_robot

    try:
        import _browser
        reason = _browser._missing()
    except ImportError:
        _browser, reason = None, "tests/_browser.py not found"
    print(f"replay of a {args.seconds:g} s run at 25 fps")
    print(f"{'robot':8s} {'size MB':>8s} {'build s':>8s} {'ready s':>8s} {'drawn s':>8s}")
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.robots:
            r = load_robot(name)
            t, q, pts = _run(r, args.seconds)
            t0 = time.perf_counter()
            html = build_replay(r.model, r.urdf_string(), r.package_dirs, t, q,
                                contact_points=pts, forces=10 + np.sin(t), plane=((0, 0, 1), 0.7),
                                base_path=q[:, :2], force_desired=np.full(t.size, 10.0),
                                tracking_error=0.1 * np.exp(-t), translucent_joints=r.wheel_joints,
                                title=name, start="paused")
            path = save_replay(Path(tmp) / f"{name}.html", html)
            build = time.perf_counter() - t0
            ready = drawn = float("nan")
            if reason is None:
                with _browser.browser_or_skip() as driver:
                    driver.get("about:blank")
                    t1 = time.perf_counter()
                    driver.get(_browser.file_url(path))
                    _browser.wait_for(driver, "window.mobmanReplayReady === true", timeout=300)
                    ready = time.perf_counter() - t1
                    _browser.render_frames(driver, 1)
                    drawn = time.perf_counter() - t1
            print(f"{name:8s} {path.stat().st_size / 1e6:8.2f} {build:8.2f} {ready:8.2f} "
                  f"{drawn:8.2f}")
    if reason is not None:
        print(f"(no load times: {reason})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
