"""The names and format marker of a run folder's files.

Shared by the writer, the reader and the output checks.
"""

from __future__ import annotations

__all__ = ["FORMAT", "FORMAT_VERSION", "MANIFEST_FILE", "MANIFEST_KEY", "SCENARIO_FILE",
           "SUMMARY_FILE", "TRAJECTORY_FILE"]

#: Name of the manifest entry inside trajectory.npz.
MANIFEST_KEY = "__manifest__"
#: The ``format`` of a run folder's manifest.json (what marks a folder as a run).
FORMAT = "mobman-pin-run"
#: The version of the run-folder format this package writes and reads.
FORMAT_VERSION = 1

TRAJECTORY_FILE = "trajectory.npz"
MANIFEST_FILE = "manifest.json"
SUMMARY_FILE = "summary.json"
SCENARIO_FILE = "scenario.toml"
