"""Where the files shipped with mobman-pin are: the robots' URDF files and the example scenarios.

The repository keeps them in its top-level ``urdf/`` and ``scenarios/`` folders; a built wheel
installs them as package data, ``mobman_pin/data/urdf`` and ``mobman_pin/data/scenarios``
(CMakeLists.txt). These functions find them in either layout: the package data first (an
installed wheel), then the source checkout (this file's package beside ``urdf/``; also what an
editable install sees).
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["scenario_dir", "scenario_names", "scenario_path", "urdf_dir"]

_PACKAGE = Path(__file__).resolve().parent
# a file each folder must hold, so that a stray folder of the same name is not taken for it
_MARKERS = {"urdf": "paper_robot.urdf", "scenarios": "paper.toml"}


def _shipped_dir(name: str) -> Path | None:
    for cand in (_PACKAGE / "data" / name, _PACKAGE.parent / name):
        if (cand / _MARKERS[name]).is_file():
            return cand
    return None


def urdf_dir() -> Path:
    """The folder of the URDF files shipped with mobman-pin (the paper's robot, the base).

    Raises:
        URDFError: neither the package data nor a source checkout has it (a broken install).
    """
    d = _shipped_dir("urdf")
    if d is None:
        from mobman_pin.exceptions import URDFError

        raise URDFError("urdf/", f"the shipped URDF folder is missing (looked in "
                                 f"{_PACKAGE / 'data' / 'urdf'} and {_PACKAGE.parent / 'urdf'}); "
                                 "reinstall mobman-pin")
    return d


def scenario_dir() -> Path:
    """The folder of the scenario files shipped with mobman-pin (paper, ur5, panda, tiago).

    Raises:
        ScenarioError: neither the package data nor a source checkout has it (a broken install).
    """
    d = _shipped_dir("scenarios")
    if d is None:
        from mobman_pin.exceptions import ScenarioError

        raise ScenarioError("scenarios/", f"the shipped scenario folder is missing (looked in "
                                          f"{_PACKAGE / 'data' / 'scenarios'} and "
                                          f"{_PACKAGE.parent / 'scenarios'}); reinstall mobman-pin")
    return d


def scenario_names() -> list[str]:
    """Names of the shipped scenarios (file stems), sorted."""
    return sorted(p.stem for p in scenario_dir().glob("*.toml"))


def scenario_path(name: str) -> Path:
    """Path of the shipped scenario ``name`` (e.g. ``"paper"``; a ``.toml`` suffix is allowed).

    Raises:
        ScenarioError: no shipped scenario has that name (the message lists the names).
    """
    stem = name[:-5] if name.endswith(".toml") else name
    p = scenario_dir() / f"{stem}.toml"
    if not p.is_file():
        import difflib

        from mobman_pin.exceptions import ScenarioError

        near = difflib.get_close_matches(stem, scenario_names(), n=3, cutoff=0.5)
        hint = f"did you mean {', '.join(map(repr, near))}? " if near else ""
        raise ScenarioError("scenario", f"no shipped scenario {name!r}; {hint}the shipped ones "
                                        f"are {scenario_names()}")
    return p
