"""Headless Chromium for the replay tests: start it offline, open files, read its logs.

Needs Debian's ``chromium`` and ``chromium-driver`` (``make browser`` installs them) and
selenium (in the test extras). :func:`browser_or_skip` skips the calling test with the reason
when one of them is missing.

The tests share one Chromium per test process (the ``chromium`` fixture of tests/conftest.py,
session-scoped) instead of starting one per test; each test gets it on ``about:blank`` with
its network and console logs drained (:func:`fresh_page`), so what a test reads from the logs
is what its own pages did.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import signal
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest

CHROMIUM_CANDIDATES = ("chromium", "chromium-browser", "google-chrome")
CHROMEDRIVER = "chromedriver"

# Flags that let Chromium render WebGL in software and keep it off the (closed) network.
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    # 4:3 like the 1000 x 750 the page is laid out for (the control bar fits from ~730 px),
    # with 40 % fewer pixels for the software renderer to draw
    "--window-size=800,600",
)


def _missing() -> str | None:
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install -e '.[test]')"
    if not any(shutil.which(c) for c in CHROMIUM_CANDIDATES):
        return "chromium is not installed (apt-get install chromium chromium-driver; make browser)"
    if shutil.which(CHROMEDRIVER) is None:
        return "chromedriver is not installed (apt-get install chromium-driver; make browser)"
    return None


@contextmanager
def browser_or_skip() -> Iterator[Any]:
    """A headless Chromium WebDriver with a fresh profile, or ``pytest.skip`` with the reason."""
    reason = _missing()
    if reason:
        pytest.skip(reason)
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    binary = next(shutil.which(c) for c in CHROMIUM_CANDIDATES if shutil.which(c))
    profile = tempfile.mkdtemp(prefix="mobman-chromium-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = str(binary)
    for flag in CHROMIUM_FLAGS:
        opts.add_argument(flag)
    opts.add_argument(f"--user-data-dir={profile}")
    opts.set_capability("goog:loggingPrefs", {"performance": "ALL", "browser": "ALL"})
    # chromedriver in its own session: it and the Chromium processes it starts are one process
    # group, killed after quit() (which leaves a hung browser running)
    service = Service(shutil.which(CHROMEDRIVER), popen_kw={"start_new_session": True})
    driver = webdriver.Chrome(options=opts, service=service)
    group = service.process.pid
    try:
        driver.set_page_load_timeout(120)
        driver.set_script_timeout(180)  # wait_for's in-page polls
        yield driver
    finally:
        try:
            driver.quit()
        finally:
            try:
                os.killpg(group, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            shutil.rmtree(profile, ignore_errors=True)


def fresh_page(driver: Any) -> Any:
    """``driver`` on ``about:blank`` with its network and console logs drained; returns it."""
    driver.get("about:blank")
    driver.get_log("performance")
    driver.get_log("browser")
    return driver


def requested_urls(driver: Any) -> list[str]:
    """URLs of every request the page made since the last call (CDP Network events)."""
    urls = []
    for entry in driver.get_log("performance"):
        msg = json.loads(entry["message"])["message"]
        if msg.get("method") == "Network.requestWillBeSent":
            urls.append(msg["params"]["request"]["url"])
        elif msg.get("method") == "Network.webSocketCreated":
            urls.append(msg["params"]["url"])
    return urls


def severe_console(driver: Any) -> list[dict[str, Any]]:
    """Console entries of level SEVERE (errors, uncaught exceptions) since the last call."""
    return [e for e in driver.get_log("browser") if e.get("level") == "SEVERE"]


def wait_for(driver: Any, js: str, timeout: float = 60.0, then_js: str = "",
             then_frames: int = 0) -> Any:
    """Poll a JS expression until it is truthy; return its value (or fail after timeout [s]).

    The polling runs in the page, in one WebDriver command however long it takes: each command
    to a page that is playing waits for its busy software renderer, ~1-2 s a round trip. Once
    the expression is truthy, the statement ``then_js`` runs and ``then_frames`` animation
    frames are drawn (as :func:`render_frames`) in the same command.
    """
    value = driver.execute_async_script("""
        const done = arguments[arguments.length - 1], end = Date.now() + arguments[1] * 1000;
        const expr = new Function("try { return (" + arguments[0] + "); } catch (e) { return null; }");
        const then = new Function(arguments[2]);
        let frames = arguments[3];
        function draw(v) {
          if (frames-- <= 0) { done(v); } else { requestAnimationFrame(() => draw(v)); }
        }
        (function poll() {
          const v = expr();
          if (v) { then(); if (frames > 0) { viewer.set_dirty(); } draw(v); }
          else if (Date.now() > end) { done(null); } else { setTimeout(poll, 20); }
        })();""", js, timeout, then_js, then_frames)
    if not value:
        raise AssertionError(f"timed out after {timeout} s waiting for: {js}")
    return value


def render_frames(driver: Any, n: int = 3) -> None:
    """Let the page draw ``n`` animation frames (the viewer renders on requestAnimationFrame)."""
    driver.execute_async_script(
        "var done = arguments[arguments.length - 1], k = arguments[0];"
        "function step() { if (k-- <= 0) { done(true); } else { requestAnimationFrame(step); } }"
        "viewer.set_dirty(); requestAnimationFrame(step);", n)


def canvas_pixels(driver: Any) -> np.ndarray:
    """The WebGL canvas as an RGB array (H, W, 3) from a screenshot of its element."""
    from PIL import Image
    from selenium.webdriver.common.by import By

    png = driver.find_element(By.TAG_NAME, "canvas").screenshot_as_png
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)


def file_url(path: Path) -> str:
    """The file:// URL of a local path."""
    return Path(path).resolve().as_uri()
