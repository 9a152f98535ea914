"""A cheap progress bar in simulated seconds, for the simulation's inner loop.

:meth:`SimulationProgress.update` is called every integrator step; it only counts, and looks at
the wall clock every ``check_every`` calls. The tqdm bar is created lazily, once the run has
lasted ``delay`` seconds of wall time, so a short run prints nothing, and it is refreshed at most
every ``min_interval`` seconds.
"""

from __future__ import annotations

import sys
import time
from types import TracebackType
from typing import IO, Any

__all__ = ["SimulationProgress", "progress"]


class SimulationProgress:
    """Progress of a simulation in simulated time [s], shown with tqdm.

    Use as a context manager (or call :meth:`close`)::

        with progress(scenario.simulation.duration, enabled=not quiet) as bar:
            for k in range(n_steps):
                ...
                bar.update(t)

    Args:
        total_seconds_simulated: Simulated time the run will reach [s].
        enabled: False to show nothing (quiet mode).
        delay: Wall time [s] before the bar appears; runs shorter than this show nothing.
        min_interval: Least wall time [s] between two refreshes of the bar.
        check_every: Number of :meth:`update` calls between two looks at the wall clock.
        file: Stream for the bar (default stderr).
        tty_only: Show nothing when ``file`` is not a terminal (logs, CI).
        desc: Label in front of the bar.
    """

    def __init__(
        self,
        total_seconds_simulated: float,
        enabled: bool = True,
        *,
        delay: float = 1.0,
        min_interval: float = 0.1,
        check_every: int = 64,
        file: IO[str] | None = None,
        tty_only: bool = True,
        desc: str = "simulating",
    ) -> None:
        if check_every < 1:
            raise ValueError(f"check_every must be >= 1, got {check_every}")
        self.total = float(total_seconds_simulated)
        self.file = file if file is not None else sys.stderr
        is_tty = bool(getattr(self.file, "isatty", lambda: False)())
        self.enabled = bool(enabled) and self.total > 0.0 and (is_tty or not tty_only)
        self.delay = float(delay)
        self.min_interval = float(min_interval)
        self.check_every = int(check_every)
        self.desc = desc
        self.t = 0.0
        self.refreshes = 0
        self._count = 0
        self._start = time.monotonic()
        self._last = self._start
        self._bar: Any = None

    def update(self, t: float) -> None:
        """Records that the simulation has reached time t (cheap; call it every step).

        Args:
            t: Simulated time reached [s].
        """
        self.t = t
        if not self.enabled:
            return
        self._count += 1
        if self._count < self.check_every:
            return
        self._count = 0
        now = time.monotonic()
        if now - self._last < self.min_interval or now - self._start < self.delay:
            return
        self._last = now
        self._refresh()

    def _refresh(self) -> None:
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(
                total=self.total, desc=self.desc, unit="s", file=self.file, leave=True,
                bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} s sim [{elapsed}<{remaining}]",
            )
        self._bar.n = min(self.t, self.total)
        self._bar.refresh()
        self.refreshes += 1

    def close(self) -> None:
        """Shows the final time and closes the bar (if it was shown)."""
        if self._bar is not None:
            self._bar.n = min(self.t, self.total)
            self._bar.close()
            self._bar = None

    def __enter__(self) -> SimulationProgress:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def progress(total_seconds_simulated: float, enabled: bool = True, **kwargs: Any
             ) -> SimulationProgress:
    """A progress bar in simulated seconds; see :class:`SimulationProgress`.

    Args:
        total_seconds_simulated: Simulated time the run will reach [s].
        enabled: False to show nothing.
        **kwargs: Passed to :class:`SimulationProgress`.

    Returns:
        The progress object (a context manager).
    """
    return SimulationProgress(total_seconds_simulated, enabled, **kwargs)
