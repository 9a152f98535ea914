"""The documentation site (issue 34, point 3): ``mkdocs build --strict`` succeeds and every
internal link of the built site resolves.

The site (mkdocs.yml) is the guide from docs/*.md and an API reference generated from the
docstrings (docs/api/, mkdocstrings). ``--strict`` makes every warning an error: a broken link or
anchor in the guide, a docstring mkdocstrings cannot parse, a page left out of the navigation.
The built HTML is then checked on its own: every ``href`` and ``src`` to a page, file or anchor of
the site leads to a file that exists and, with a ``#fragment``, to an element with that id; and
the API pages hold the public API (the model, the robot, the plant, the controller interface,
the laws, the simulation, run folders, campaigns). One build, about 15 s.
"""

from __future__ import annotations

import os
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

ROOT = Path(__file__).resolve().parents[1]
BUILD_TIMEOUT = 300.0  # [s] (about 15 s on a quiet 2-core machine)

#: API page -> objects it must document (their anchors: mkdocstrings ids, the full path)
API = {
    "api/model.html": ["mobman_pin.model.projections.ConstrainedModel",
                       "mobman_pin.model.projections.ConstrainedModel.evaluate",
                       "mobman_pin.model.projections.ConstrainedModel.forward_dynamics",
                       "mobman_pin.model.projections.ModelTerms",
                       "mobman_pin.model.projections.KKTStep",
                       "mobman_pin.model.constraints.holonomic.PlaneContact",
                       "mobman_pin.model.constraints.wheels.WheelRolling",
                       "mobman_pin.model.initial.consistent_initial_state"],
    "api/robot.html": ["mobman_pin.robot.load.load_robot", "mobman_pin.robot.robot.Robot",
                       "mobman_pin.robot.load.RobotRecipe",
                       "mobman_pin.robot.registry.robot_names"],
    "api/plant.html": ["mobman_pin.plant.plant.Plant", "mobman_pin.plant.motors.MotorParameters",
                       "mobman_pin.plant.motors.MotorBank"],
    "api/control.html": ["mobman_pin.control.interface.Controller",
                         "mobman_pin.control.interface.Measurement",
                         "mobman_pin.control.interface.Reference",
                         "mobman_pin.control.interface.NominalModel",
                         "mobman_pin.control.current_loops.CurrentLoop",
                         "mobman_pin.control.current_loops.PICurrentLoop",
                         "mobman_pin.control.current_loops.RobustCurrentLoop",
                         "mobman_pin.control.current_loops.VoltageOutput"],
    "api/controllers.html": ["mobman_pin.controllers.hybrid.HybridController",
                             "mobman_pin.controllers.laws.RobustMotionLaw",
                             "mobman_pin.controllers.laws.NominalForceLaw",
                             "mobman_pin.controllers.laws.CurrentDrive",
                             "mobman_pin.controllers.autogains.size_gains"],
    "api/sim.html": ["mobman_pin.sim.loop.simulate", "mobman_pin.sim.loop.SimulationResult",
                     "mobman_pin.scenarios.parse.load_scenario",
                     "mobman_pin.scenarios.runner.run_scenario",
                     "mobman_pin.scenarios.stepping.Simulation",
                     "mobman_pin.sim.stepping.SteppedRun", "mobman_pin.sim.stepping.Step"],
    "api/results.html": ["mobman_pin.results.rundir.load", "mobman_pin.results.rundir.RunResult",
                         "mobman_pin.results.rundir.write_run"],
    "api/gym.html": ["mobman_pin.gym.env.ForceMotionEnv", "mobman_pin.gym.env.RewardWeights",
                     "mobman_pin.gym.env.ObservationLayout",
                     "mobman_pin.gym.residual.LinearResidualPolicy",
                     "mobman_pin.gym.residual.search"],
    "api/campaigns.html": ["mobman_pin.campaigns.run.run_campaign",
                           "mobman_pin.campaigns.spec.load_campaign",
                           "mobman_pin.campaigns.table.load_results"],
}


class _Page(HTMLParser):
    """The ids and the link targets (href, src) of one HTML page."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.ids: set[str] = set()
        self.links: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if a.get("id"):
            self.ids.add(str(a["id"]))
        if tag == "a" and a.get("name"):
            self.ids.add(str(a["name"]))
        for key in ("href", "src"):
            if a.get(key) is not None and tag in ("a", "img", "link", "script"):
                self.links.append(str(a[key]))


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The site built with ``mkdocs build --strict`` into a temporary folder."""
    out = tmp_path_factory.mktemp("site") / "site"
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir",
                        str(out)], cwd=ROOT, capture_output=True, text=True, env=env,
                       timeout=BUILD_TIMEOUT)
    problems = [ln for ln in r.stderr.splitlines() if ln.startswith(("WARNING", "ERROR"))]
    assert r.returncode == 0, "mkdocs build --strict failed:\n" + "\n".join(problems or
                                                                            [r.stderr[-3000:]])
    return out


@pytest.fixture(scope="module")
def pages(site: Path) -> dict[Path, _Page]:
    out = {}
    for path in sorted(site.rglob("*.html")):
        page = _Page()
        page.feed(path.read_text(encoding="utf-8"))
        out[path] = page
    return out


def _target(site: Path, page: Path, link: str) -> tuple[Path, str] | None:
    """The file and fragment an internal link leads to (None: an external link)."""
    parts = urlsplit(link)
    if parts.scheme or parts.netloc or link.startswith(("mailto:", "javascript:", "data:")):
        return None
    if not parts.path:
        return page, unquote(parts.fragment)
    path = (site / unquote(parts.path).lstrip("/")) if parts.path.startswith("/") \
        else (page.parent / unquote(parts.path))
    path = Path(os.path.normpath(path))
    if path.is_dir():
        path = path / "index.html"
    return path, unquote(parts.fragment)


def test_every_internal_link_resolves(site: Path, pages: dict[Path, _Page]) -> None:
    assert len(pages) >= 15
    broken = []
    n = 0
    for page, parsed in pages.items():
        for link in parsed.links:
            target = _target(site, page, link)
            if target is None:
                continue
            n += 1
            path, fragment = target
            where = f"{page.relative_to(site)}: {link}"
            if site not in path.parents:
                broken.append(f"{where} (leaves the site)")
            elif not path.is_file():
                broken.append(f"{where} (no file {path.relative_to(site)})")
            elif fragment and path.suffix == ".html" and fragment not in pages[path].ids:
                broken.append(f"{where} (no id {fragment!r} in {path.relative_to(site)})")
    assert n > 500  # the check did look at the links
    assert not broken, f"{len(broken)} broken internal links:\n" + "\n".join(broken[:40])


def test_the_link_check_finds_a_broken_link(site: Path, pages: dict[Path, _Page]) -> None:
    page = site / "usage.html"
    assert _target(site, page, "no-such-page.html") == (site / "no-such-page.html", "")
    assert not (site / "no-such-page.html").exists()
    path, fragment = _target(site, page, "api/model.html#no-such-anchor")
    assert path == site / "api" / "model.html" and fragment not in pages[path].ids
    assert _target(site, page, "https://example.org/x") is None


@pytest.mark.parametrize("page", sorted(API))
def test_the_api_pages_hold_the_public_api(page: str, pages: dict[Path, _Page],
                                           site: Path) -> None:
    ids = pages[site / page].ids
    missing = [name for name in API[page] if name not in ids]
    assert not missing, f"{page} lacks {missing}"


def test_the_guide_is_in_the_site(site: Path) -> None:
    for md in sorted((ROOT / "docs").glob("*.md")):
        assert (site / md.with_suffix(".html").name).is_file(), md.name
