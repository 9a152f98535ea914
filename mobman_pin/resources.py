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


def _shipped_dir(name: str, what: str, error: type[Exception]) -> Path:
    """The shipped folder ``name`` (the package data's, else the checkout's), or ``error``."""
    cands = (_PACKAGE / "data" / name, _PACKAGE.parent / name)
    for cand in cands:
        if (cand / _MARKERS[name]).is_file():
            return cand
    raise error(f"{name}/", f"the shipped {what} folder is missing (looked in {cands[0]} and "
                            f"{cands[1]}); reinstall mobman-pin")


def urdf_dir() -> Path:
    """The folder of the URDF files shipped with mobman-pin (the paper's robot, the base).

    Raises:
        URDFError: neither the package data nor a source checkout has it (a broken install).
    """
    from mobman_pin.exceptions import URDFError

    return _shipped_dir("urdf", "URDF", URDFError)


def scenario_dir() -> Path:
    """The folder of the scenario files shipped with mobman-pin (paper, ur5, panda, tiago).

    Raises:
        ScenarioError: neither the package data nor a source checkout has it (a broken install).
    """
    from mobman_pin.exceptions import ScenarioError

    return _shipped_dir("scenarios", "scenario", ScenarioError)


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
