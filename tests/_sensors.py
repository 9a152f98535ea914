"""What several test modules share: the engines to parametrize over and a scenario fragment with
every sensor model on (noisy), to append to a shipped scenario's text."""

from __future__ import annotations

import pytest

from mobman_pin.sim import _engine

#: Both engines; the compiled one skipped (with its reason) when the extension is unavailable.
ENGINES = ["python", pytest.param("compiled", marks=pytest.mark.skipif(
    not _engine.available(), reason="the compiled engine is unavailable"))]

#: Every sensor channel with noise, quantization, a filter or a delay (TOML, appended).
SENSORS = """
[sensors.encoders]
counts_per_rev = 4096
noise_std = 1e-4
delay = 1
[sensors.velocity]
kind = "differentiated"
cutoff_hz = 50.0
[sensors.force]
noise_std = 0.05
bias = 0.2
bandwidth_hz = 100.0
[sensors.current]
noise_std = 0.01
resolution = 0.005
"""
