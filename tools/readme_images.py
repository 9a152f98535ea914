"""The README's pictures, made by the package: a figure of `mobman reproduce` and a replay frame.

A repository tool (not installed). It runs ``mobman reproduce`` (the paper scenario with the
robust and the nonrobust controller) into a temporary folder, or reads a reproduce folder you
give, and writes

* ``docs/images/paper_positions.png``: its Figure 2 (the motion coordinates of both controllers
  against the reference), copied as it is;
* ``docs/images/replay_frame.png``: a screenshot of the robust run's replay page
  (``replay.html``) paused at ``--at`` seconds, taken with headless Chromium (Debian's
  ``chromium`` and ``chromium-driver``: ``make browser``; selenium from the test extra).

Usage::

    .venv/bin/python tools/readme_images.py [--from results/paper] [--at 6.0]
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
IMAGES = ROOT / "docs" / "images"
FIGURE = "fig2_positions.png"
WINDOW = (1000, 750)  # [px] the size the replay page is laid out for


def reproduce(out: Path) -> Path:
    """``mobman reproduce --out OUT --quiet`` (with the replays); returns OUT."""
    mobman = Path(sys.executable).with_name("mobman")
    cmd = [str(mobman)] if mobman.exists() else [sys.executable, "-m", "mobman_pin.cli"]
    subprocess.run([*cmd, "reproduce", "--out", str(out), "--quiet"], check=True)
    return out


def screenshot(page: Path, at: float, dest: Path) -> None:
    """A PNG of the replay page paused at ``at`` seconds (headless Chromium, software WebGL)."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    binary = next((shutil.which(c) for c in ("chromium", "chromium-browser", "google-chrome")
                   if shutil.which(c)), None)
    driver_bin = shutil.which("chromedriver")
    if binary is None or driver_bin is None:
        sys.exit("readme_images: chromium and chromedriver are needed (make browser)")
    profile = tempfile.mkdtemp(prefix="mobman-readme-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = binary
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                 "--use-angle=swiftshader", "--disable-background-networking", "--no-first-run",
                 "--hide-scrollbars", f"--window-size={WINDOW[0]},{WINDOW[1]}",
                 f"--user-data-dir={profile}"):
        opts.add_argument(flag)
    service = Service(driver_bin, popen_kw={"start_new_session": True})
    driver = webdriver.Chrome(options=opts, service=service)
    try:
        driver.set_page_load_timeout(120)
        driver.set_script_timeout(180)
        driver.get(page.resolve().as_uri())
        # ready, paused at the time asked, the view framed, then a few frames drawn
        driver.execute_async_script("""
            const done = arguments[arguments.length - 1], at = arguments[0];
            (function poll() {
              if (window.mobmanReplayReady !== true) { setTimeout(poll, 50); return; }
              mobmanReplay.setPlaying(false);
              mobmanReplay.setTime(at);
              mobmanReplay.frameCamera();
              let k = 10;
              (function draw() { if (k-- <= 0) { done(true); } else {
                viewer.set_dirty(); requestAnimationFrame(draw); } })();
            })();""", at)
        dest.parent.mkdir(parents=True, exist_ok=True)
        driver.save_screenshot(str(dest))
    finally:
        try:
            driver.quit()
        finally:
            try:
                os.killpg(service.process.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            shutil.rmtree(profile, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    """Writes docs/images/paper_positions.png and docs/images/replay_frame.png."""
    p = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    p.add_argument("--from", dest="source", type=Path,
                   help="a folder written by mobman reproduce (default: run it anew)")
    p.add_argument("--at", type=float, default=6.0, help="replay time of the frame [s]")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="mobman-readme-") as tmp:
        folder = args.source if args.source is not None else reproduce(Path(tmp) / "paper")
        IMAGES.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(folder / "figures" / FIGURE, IMAGES / "paper_positions.png")
        screenshot(folder / "robust" / "replay.html", args.at, IMAGES / "replay_frame.png")
    print(f"wrote {IMAGES / 'paper_positions.png'} and {IMAGES / 'replay_frame.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
