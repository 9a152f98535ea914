"""Parsing scenario TOML into a :class:`~mobman_pin.scenarios.specs.Scenario`.

The text is read with the limits of :mod:`mobman_pin.toml_io`, then validated against the
declarative model (:class:`~mobman_pin.scenarios.specs.Scenario`) by
:func:`mobman_pin.schema_base.validate`: every error is a
:class:`~mobman_pin.exceptions.ScenarioError` naming the dotted key and the file.
"""

from __future__ import annotations

import os
from pathlib import Path

from mobman_pin.scenarios.specs import Scenario
from mobman_pin.toml_io import loads_toml, read_toml_file

__all__ = ["load_scenario", "parse_scenario"]


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Reads and checks a scenario file.

    Args:
        path: The TOML file.

    Returns:
        The scenario.

    Raises:
        ScenarioError: If the file is missing, is not TOML, passes a limit of
            :mod:`mobman_pin.toml_io` (its size: 1 MB unless ``MOBMAN_MAX_TOML_BYTES`` says
            otherwise; nesting, key length, integer range), or has an unknown key, a value of
            the wrong type or inconsistent values.
    """
    path = Path(path)
    return parse_scenario(read_toml_file(path, "scenario"), path=path)


def parse_scenario(text: str, *, path: str | os.PathLike[str] | None = None) -> Scenario:
    """Parses scenario TOML text.

    Args:
        text: The TOML text.
        path: The file it came from (names the file in errors; its folder is where relative
            paths resolve: the robot file, the SRDF, a controller file; without it they
            resolve against the working directory).

    Returns:
        The scenario.

    Raises:
        ScenarioError: As :func:`load_scenario`.
    """
    from mobman_pin.schema_base import validate

    p = Path(path) if path is not None else None
    src = str(p) if p is not None else None
    data = loads_toml(text, src, "scenario")
    base_dir = p.resolve().parent if p is not None else Path.cwd()
    sc = validate(Scenario, data, source=src, context={
        "toml": True, "base_dir": base_dir, "stem": p.stem if p is not None else None})
    return sc.model_copy(update={"path": p, "source_text": text})
