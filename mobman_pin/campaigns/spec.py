"""Robustness campaigns: one scenario run many times with varied parameters, on Dask.

A campaign file (TOML) names a base scenario, the controllers to compare, the parameters to vary
(each a grid or a distribution) and the acceptance bounds each run is judged by.
:func:`run_campaign` (``mobman campaign FILE --out DIR``) runs every (sample, controller) pair on a
Dask cluster and writes one row per run to a Parquet table; :func:`load` reads it back as a pandas
DataFrame. See docs/campaigns.md for the outputs and for scaling out to a cluster.

Every variation goes through the scenario parser: a sample is applied to the parsed TOML of the
base scenario (a dict-level override), written back as TOML and parsed by
:func:`mobman_pin.scenarios.parse_scenario`, so a sampled value is checked exactly like a value
written in a scenario file. Each run's scenario names its controller too
(:meth:`Campaign.run_text`): it is what the worker runs and what a kept run folder's
scenario.toml holds, so ``mobman simulate FOLDER/scenario.toml`` runs it again. The base
scenario's own files (its URDF, a controller file) travel with the tasks
(:meth:`Campaign.own_files`).

The file's keys, types, defaults and rules are declared once, by the model
:class:`mobman_pin.campaigns.model.CampaignFile` (docs/campaigns.md lists them, generated from
it; ``mobman schema --campaign`` prints its JSON Schema); the parameters that can be varied are
the registered patterns of :mod:`mobman_pin.campaigns.parameters`. Paths in the file (the base
scenario, a ``"file.py:Class"`` controller of ``controllers``) are relative to the campaign
file's folder; an absolute path is taken as given.

Grids and distributions combine: the grid parameters form a Cartesian product of G points and
every point gets ``samples`` random draws of the distribution parameters, so the campaign has
``samples * G`` samples; every controller runs on every sample (the same plant, disturbance and
seed for each controller). Sample i is grid point ``i % G`` of replicate ``i // G``, so raising
``samples`` adds samples at the end and leaves the others as they were.

Seeds: parameter p of sample i is drawn from ``SeedSequence(seed, spawn_key=(0, crc32(p), i))``
(``(1, p.seed, i)`` when the parameter names its own seed), and the run's ``[simulation] seed``
is drawn from ``SeedSequence(seed, spawn_key=(2, i))`` (written only when a sensor model of the
run draws noise): values depend on the campaign seed, the
parameter and the sample index only, never on the order, the cluster or the number of workers;
adding or removing a parameter does not change the draws of the others.

New parameter kinds (for example the sensor models of a later scenario section) are added with
:func:`mobman_pin.campaigns.parameters.register_parameter`; their values are set at their
scenario path by default.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mobman_pin.campaigns.model import RunOptions, run_id
from mobman_pin.campaigns.parameters import Parameter
from mobman_pin.exceptions import CampaignError, ScenarioError
from mobman_pin.plant.sensors import draws_noise
from mobman_pin.results.bounds import Bound
from mobman_pin.results.metrics import METRICS
from mobman_pin.scenarios import Scenario, parse_scenario

__all__ = ["CHECK_SAMPLES", "Campaign", "RunSpec", "load_campaign", "parse_campaign", "toml_dumps"]


# ====================================================================== the campaign


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign: a sample with a controller.

    Attributes:
        run_id: ``<sample, 5 digits>-<controller>``, the row's key.
        sample: The sample index.
        controller: The controller name.
    """

    run_id: str
    sample: int
    controller: str


CHECK_SAMPLES = 1000
"""Most samples whose scenario :meth:`Campaign.check` parses and checks before the first run
[samples]; the samples after them are checked by their own runs (a sample the scenario
rejects is then an error row)."""


@dataclass(frozen=True)
class Campaign:
    """A parsed campaign file, with its base scenario loaded.

    Built from the file's model, :class:`~mobman_pin.campaigns.model.CampaignFile`.

    Attributes:
        name: Campaign name.
        description: Free text.
        scenario: The base scenario.
        scenario_ref: The base scenario as written in the file.
        controllers: Controller names to compare.
        samples: Random samples per grid point.
        seed: The campaign seed.
        parameters: The varied parameters, in file order.
        bounds: The acceptance bounds.
        run: Run options.
        path: The campaign file, or None.
        source_text: The file's text.
        controller_dir: The folder a ``"file.py:Class"`` of ``controllers`` is found in: the
            campaign file's when the file lists controllers, else the base scenario's (its
            own controller); None: the working directory.
    """

    name: str
    description: str
    scenario: Scenario
    scenario_ref: str
    controllers: tuple[str, ...]
    samples: int
    seed: int
    parameters: tuple[Parameter, ...]
    bounds: tuple[Bound, ...]
    run: RunOptions
    path: Path | None = None
    source_text: str = field(default="", repr=False)
    controller_dir: Path | None = None

    # -- sizes and indices -------------------------------------------------------------------

    @property
    def grid(self) -> tuple[Parameter, ...]:
        """The grid parameters."""
        return tuple(p for p in self.parameters if p.distribution.is_grid)

    @property
    def grid_size(self) -> int:
        """G, the number of grid points (1 without grid parameters)."""
        return math.prod(len(p.distribution.points()) for p in self.grid)

    @property
    def n_samples(self) -> int:
        """Number of samples: ``samples * grid_size``."""
        return self.samples * self.grid_size

    @property
    def n_runs(self) -> int:
        """Number of runs: samples x controllers."""
        return self.n_samples * len(self.controllers)

    def runs(self) -> Iterator[RunSpec]:
        """Every run, sample-major."""
        for i in range(self.n_samples):
            for c in self.controllers:
                yield RunSpec(run_id(i, c), i, c)

    def _grid_indices(self, sample: int) -> dict[str, int]:
        g = sample % self.grid_size
        out: dict[str, int] = {}
        for p in reversed(self.grid):  # the last grid parameter varies fastest
            n = len(p.distribution.points())
            out[p.path] = g % n
            g //= n
        return out

    def sample_values(self, sample: int) -> dict[str, float]:
        """Parameter path -> value for a sample."""
        if not 0 <= sample < self.n_samples:
            raise IndexError(f"sample {sample} out of range 0..{self.n_samples - 1}")
        gi = self._grid_indices(sample)
        return {p.path: p.value(self.seed, sample, gi.get(p.path)) for p in self.parameters}

    def sample_seed(self, sample: int) -> int:
        """The ``[simulation] seed`` of a sample's runs (the same for every controller)."""
        ss = np.random.SeedSequence(self.seed, spawn_key=(2, sample))
        return int(ss.generate_state(1, np.uint32)[0])

    # -- scenarios ---------------------------------------------------------------------------

    def base_doc(self) -> dict[str, Any]:
        """The base scenario's TOML as a dict, made self-contained (name, absolute URDF path)."""
        doc = tomllib.loads(self.scenario.source_text)
        doc["name"] = self.scenario.name
        if self.scenario.robot.urdf_path is not None:
            doc.setdefault("robot", {})["spec"] = str(self.scenario.robot.urdf_path)
        srdf = self._srdf_file()
        if srdf is not None and srdf == self.scenario.robot.srdf:  # resolved, as the URDF
            doc.setdefault("robot", {})["srdf"] = str(srdf)
        else:
            doc.get("robot", {}).pop("srdf", None)  # the start pose is not solved
        return doc

    def scenario_doc(self, sample: int, values: Mapping[str, float] | None = None
                     ) -> dict[str, Any]:
        """The scenario of a sample as a dict: the base with its values and run options applied.

        Args:
            sample: The sample index.
            values: The sample's values (default: drawn).

        Returns:
            The scenario TOML as a dict (its controller: the base scenario's).
        """
        values = self.sample_values(sample) if values is None else values
        doc = self.base_doc()
        for p in self.parameters:
            v = values[p.path]
            try:
                p.kind.apply(doc, p.bindings, int(v) if p.kind.integer else v, p.path)
            except CampaignError as e:
                if e.source is not None or self.path is None:
                    raise
                raise CampaignError(e.key, e.message, str(self.path)) from e
        sim = doc.setdefault("simulation", {})
        if draws_noise(doc.get("sensors")):
            sim["seed"] = self.sample_seed(sample)
        else:
            sim.pop("seed", None)  # no sensor model draws noise: a seed would have no effect
        # a [simulation] table needs its duration: the base's (10 s when it has no table)
        sim["duration"] = (self.run.duration if self.run.duration is not None
                           else sim.get("duration", self.scenario.simulation.duration))
        if self.run.engine is not None:
            sim["engine"] = self.run.engine
        return doc

    def scenario_text(self, sample: int) -> str:
        """The scenario TOML of a sample, with the base scenario's controller.

        A run's own scenario, which names its controller, is :meth:`run_text`.
        """
        return toml_dumps(self.scenario_doc(sample))

    # -- the scenario a run runs -------------------------------------------------------------

    def _controller_file(self, name: str, own: bool = False) -> Path | None:
        """The file of a ``"file.py:Class"`` controller.

        One of ``controllers`` is relative to :attr:`controller_dir`, the base scenario's own
        controller (``own``) to the base scenario's folder.

        None for a built-in, a module or an entry point, or a file that cannot be used
        (:meth:`check` says why).
        """
        where, colon, _ = name.rpartition(":")
        if not colon or not where.endswith(".py"):
            return None
        from mobman_pin.exceptions import ControllerError
        from mobman_pin.scenarios.controller_loader import controller_file

        base = self._scenario_dir() if own else self.controller_dir
        try:
            return controller_file(name, where, base, self.scenario.controller.allow_outside)
        except ControllerError:
            return None

    def _srdf_file(self) -> Path | None:
        """The SRDF the runs read: ``[robot] srdf``, else the one beside a URDF file, or None.

        (A shipped robot's SRDF, found beside its installed URDF, is on every worker.)
        """
        r = self.scenario.robot
        if self.scenario.initial.pose != "auto":
            return None  # only the start-pose collision check reads it
        if r.srdf is not None:
            return Path(r.srdf)
        if r.urdf_path is None:
            return None
        from mobman_pin.robot.srdf import find_srdf

        return find_srdf(r.urdf_path)

    def _local_names(self) -> dict[Path, str]:
        """The base scenario's own files -> the names they have next to a run's scenario."""
        paths: list[Path] = []
        if self.scenario.robot.urdf_path is not None:
            paths.append(Path(self.scenario.robot.urdf_path))
        srdf = self._srdf_file()
        if srdf is not None:
            paths.append(srdf)
        for c, own in ((self.scenario.controller.name, True),
                       *((c, False) for c in self.controllers)):
            f = self._controller_file(c, own)
            if f is not None:
                paths.append(f)
        names: dict[Path, str] = {}
        for f in paths:
            if f in names:
                continue
            name, k = f.name, 1
            while name in names.values():  # two files of one name from different folders
                name, k = f"{k}-{f.name}", k + 1
            names[f] = name
        return names

    def own_files(self) -> dict[str, Path]:
        """The files of the base scenario that travel with every run: name -> file.

        Its URDF (``[robot] spec`` ending in .urdf), the SRDF the runs read (``[robot] srdf``,
        or the one beside that URDF) and the controller files (``"file.py:
        Class"``: the scenario's own controller and those of ``controllers``), each under its
        file name (a second file of the same name gets a numbered prefix): a run's scenario
        (:meth:`run_text`) names them so, and a worker writes them next to it, so that workers
        need no copy of them at any path, and a kept run folder holds them.

        Returns:
            Local name -> the file on this machine.
        """
        return {name: f for f, name in self._local_names().items()}

    def _scenario_dir(self) -> Path | None:
        return self.scenario.path.parent if self.scenario.path is not None else None

    def _local(self, controller: str, names: Mapping[Path, str]) -> str:
        f = self._controller_file(controller)
        if f is None or f not in names:
            return controller
        return f"{names[f]}:{controller.rpartition(':')[2]}"

    def _controller_table(self, table: Any, controller: str, names: Mapping[Path, str] | None
                          ) -> dict[str, Any]:
        """A run's [controller] table: the campaign's controller, named.

        It has the base scenario's gains and options when it is of the base controller's
        family (as :func:`mobman_pin.scenarios.controller_loader.controller_for_scenario` passes
        them: a sibling those its constructor takes), else its own defaults.
        """
        from mobman_pin.scenarios.controller_loader import shared_keywords

        own = self.scenario.controller.name
        # no [controller] (or an empty one) in the base: the robust law with sized gains
        base = dict(table) if isinstance(table, dict) and table else {"gains": "auto"}
        name = controller if names is None else self._local(controller, names)
        keep = shared_keywords(controller, own)
        if keep is None or keep:
            out = {"name": name, **{k: v for k, v in base.items() if k != "name"}}
            for k in ("gains", "options"):  # those the sibling's constructor takes
                entries = out.get(k)
                if keep is not None and isinstance(entries, dict):
                    out[k] = {g: v for g, v in entries.items() if g in keep}
            return out
        # another family: its own defaults; the limits on user code still apply
        return {"name": name, **{k: base[k] for k in ("update_limit_s", "allow_outside")
                                 if k in base}}

    def run_doc(self, sample: int, controller: str, values: Mapping[str, float] | None = None,
                *, local: bool = True) -> dict[str, Any]:
        """The scenario one run runs, as a dict.

        The sample's scenario with ``[controller] name`` the run's controller (and its gains
        and options: see :meth:`run_text`).

        Args:
            sample: The sample index.
            controller: The campaign's controller name.
            values: The sample's values (default: drawn).
            local: Name the base scenario's own files by their names in :meth:`own_files`
                (the scenario of a task; True), or by their absolute paths on this machine.

        Returns:
            The scenario TOML as a dict.
        """
        doc = self.scenario_doc(sample, values)
        names = self._local_names() if local else None
        if names is not None and self.scenario.robot.urdf_path is not None:
            doc.setdefault("robot", {})["spec"] = names[Path(self.scenario.robot.urdf_path)]
        srdf = self._srdf_file()
        if names is not None and srdf is not None:  # the copy beside the run's scenario
            doc.setdefault("robot", {})["srdf"] = names[srdf]
        doc["controller"] = self._controller_table(doc.get("controller"), controller, names)
        return doc

    def run_text(self, sample: int, controller: str, values: Mapping[str, float] | None = None
                 ) -> str:
        """The scenario TOML of one run: what its worker runs.

        A kept run folder's scenario.toml holds it, so ``mobman simulate
        FOLDER/scenario.toml`` (with the files of :meth:`own_files`, which the folder holds
        too) runs it again.

        It names the controller (``[controller] name``); a controller of the base scenario's
        family (the robust law and its variants) gets the base scenario's gains and options,
        another one its own defaults, as
        :func:`mobman_pin.scenarios.controller_loader.controller_for_scenario` gives them; the
        sampled values and the run's ``[simulation] seed`` are in it.

        Args:
            sample: The sample index.
            controller: The campaign's controller name.
            values: The sample's values (default: drawn).

        Returns:
            The TOML text.
        """
        return toml_dumps(self.run_doc(sample, controller, values))

    def scenario_for(self, sample: int) -> Scenario:
        """The parsed scenario of a sample.

        Raises:
            CampaignError: If the sample's values make the scenario invalid (naming the
                parameter when the scenario's complaint is about its key).
        """
        values = self.sample_values(sample)
        text = toml_dumps(self.scenario_doc(sample, values))
        try:
            return parse_scenario(text, path=self.scenario.path)
        except ScenarioError as e:
            raise self._sample_error(sample, values, e) from e

    def _sample_error(self, sample: int, values: Mapping[str, float], e: ScenarioError
                      ) -> CampaignError:
        src = str(self.path) if self.path else None
        why = str(e)
        if e.source and why.endswith(f" in {e.source}"):
            why = why[: -len(f" in {e.source}")]
        for p in self.parameters:
            if e.key == p.path or e.key.startswith(p.path + ".") or p.path.startswith(e.key):
                return CampaignError(f"parameters.{p.path}", f"sample {sample} (value "
                                     f"{values[p.path]:.6g}) is rejected by the scenario: "
                                     f"{why}", src)
        if e.key.startswith("simulation.") and e.key.split(".")[-1] in ("duration", "engine"):
            return CampaignError(f"run.{e.key.split('.')[-1]}",
                                 f"rejected by the scenario: {why}", src)
        shown = ", ".join(f"{k} = {v:.6g}" for k, v in values.items())
        return CampaignError("parameters", f"sample {sample} ({shown or 'no parameters'}) is "
                             f"rejected by the scenario: {why}", src)

    def check(self, robot: Any = None, *, limit: int | None = None) -> int:
        """Checks the campaign before its first run.

        The controllers are found, and the scenario of each sample (the first
        :data:`CHECK_SAMPLES` of a larger campaign, which a warning says first) is parsed, its
        joint and frame names checked against the robot (loaded here when not given), and,
        when a run asks for the compiled engine, whether that engine implements everything the
        sample uses.

        Args:
            robot: The base scenario's robot (default: loaded here).
            limit: Most samples checked (default :data:`CHECK_SAMPLES`).

        Returns:
            The number of samples checked.

        Raises:
            CampaignError: Naming the controller, or the parameter and the sample that make a
                scenario invalid or need a model the compiled engine does not implement.
        """
        from mobman_pin.exceptions import ControllerError
        from mobman_pin.scenarios.controller_loader import locate_controller

        src = str(self.path) if self.path else None
        for i, c in enumerate(self.controllers):
            try:  # a file is imported here, as `mobman simulate` would
                locate_controller(c, self.controller_dir,
                                  allow_outside=self.scenario.controller.allow_outside)
            except ControllerError as e:
                raise CampaignError(f"controllers[{i}]", str(e), src) from None
        n = min(self.n_samples, CHECK_SAMPLES if limit is None else max(1, int(limit)))
        if n < self.n_samples:  # said before the long work
            from mobman_pin.exceptions import warn

            grid = (" (every grid point among them)" if self.grid and self.grid_size <= n
                    else "")
            warn(f"campaign {self.name}: checking the scenarios of samples 0-{n - 1}{grid} of "
                 f"{self.n_samples:,} before the first run; a later sample that the scenario "
                 f"rejects is an error row of its runs")
        if robot is None:  # the one loader of a scenario's robot, as every run loads it
            from mobman_pin.robot.chains import load_scenario_robot

            robot = load_scenario_robot(self.scenario, warn=False)  # its errors name the key
        joints, frames = robot.joint_names, robot.frame_names
        compiled = False
        for i in range(n):
            sc = self.scenario_for(i)
            try:
                sc.check_names(joints, frames, locked=robot.locked)
            except ScenarioError as e:
                raise self._sample_error(i, self.sample_values(i), e) from e
            if sc.simulation.engine == "compiled":
                compiled = True
                why = _python_only(sc)
                if why is not None:
                    raise self._engine_error(i, why)
        if compiled:
            self._check_compiled(robot)
        return n

    def _engine_key(self) -> str:
        return "run.engine" if self.run.engine is not None else "scenario"

    def _engine_error(self, sample: int, why: str) -> CampaignError:
        """The error of a sample that needs a model the compiled engine does not implement."""
        src = str(self.path) if self.path else None
        fix = ("use [run] engine = \"auto\" (the python engine for the runs that need it) or "
               "\"python\"")
        where = ("[run] engine = \"compiled\"" if self.run.engine is not None else
                 "the base scenario's [simulation] engine = \"compiled\"")
        if _python_only(self.scenario) is None:
            values = self.sample_values(sample)
            for p in self.parameters:
                if p.path.startswith(("sensors.", "contact.")):
                    return CampaignError(
                        f"parameters.{p.path}", f"sample {sample} (value {values[p.path]:.6g}) "
                        f"needs {why}; {where} cannot run it: {fix}", src)
        return CampaignError(self._engine_key(), f"{where} cannot run the campaign's runs: "
                             f"sample {sample} needs {why}; {fix}", src)

    def _check_compiled(self, robot: Any) -> None:
        """The compiled engine's own check on sample 0 with each controller.

        :func:`mobman_pin.sim.compiled.unsupported_reason`: the extension, the plant, the
        controller's laws.
        """
        from mobman_pin.scenarios.runner import build
        from mobman_pin.sim.compiled import unsupported_reason

        src = str(self.path) if self.path else None
        for i, c in enumerate(self.controllers):
            text = toml_dumps(self.run_doc(0, c, local=False))
            sc = parse_scenario(text, path=self.scenario.path)
            try:
                setup = build(sc, None, robot=robot)
            except Exception:  # noqa: BLE001 - a run that cannot be built is an error row
                continue
            why = unsupported_reason(setup.plant, setup.controller, setup.nominal,
                                     integrator=sc.simulation.integrator)
            if why is not None:
                where = ("[run] engine = \"compiled\"" if self.run.engine is not None else
                         "the base scenario's [simulation] engine = \"compiled\"")
                raise CampaignError(self._engine_key(), f"{where} cannot run controller {c!r} "
                                    f"(controllers[{i}]): {why}; use [run] engine = \"auto\" "
                                    f"or \"python\"", src)

    # -- identity ----------------------------------------------------------------------------

    def definition(self) -> dict[str, Any]:
        """What defines each run's result (for --resume).

        The base scenario (its text, and its URDF and controller file when it has them), the
        parameters, the seed, the run duration and engine, the bounds. ``samples``,
        ``controllers`` and ``keep`` may change between a campaign and its resumption.
        """
        return {
            "scenario_sha256": hashlib.sha256(self.scenario.source_text.encode()).hexdigest(),
            "parameters": {p.path: p.distribution.to_dict() for p in self.parameters},
            "seed": self.seed,
            "duration": self.run.duration,
            "engine": self.run.engine,
            # the reasons are words, not the definition: a reworded reason resumes
            "bounds": [{k: v for k, v in b.__dict__.items() if k != "reason"}
                       for b in self.bounds],
            **self._files_definition(),
        }

    def _files_definition(self) -> dict[str, Any]:
        """The SHA-256 of the base scenario's URDF, SRDF and controller file, when it has them.

        A campaign's other controllers may change between a campaign and its resumption.
        """
        own = [Path(self.scenario.robot.urdf_path)] if self.scenario.robot.urdf_path else []
        srdf = self._srdf_file()
        own += [srdf] if srdf is not None else []
        f = self._controller_file(self.scenario.controller.name, own=True)
        own += [f] if f is not None else []
        names = self._local_names()
        if not own:
            return {}
        return {"files_sha256": {names[f]: hashlib.sha256(f.read_bytes()).hexdigest()
                                 for f in own}}

    def controller_files(self) -> dict[str, dict[str, str]]:
        """The file of each ``"file.py:Class"`` controller the campaign runs, hashed.

        Part of the campaign's identity beside :meth:`definition`: ``controllers`` may change
        between a campaign and its resumption, but a controller whose file changed cannot
        resume (its rows ran the old code; ``--resume`` refuses it, naming the file).

        Returns:
            Controller name as listed -> ``{"path": the absolute file, "sha256": its
            content's}`` (built-ins, modules and entry points have none).
        """
        out: dict[str, dict[str, str]] = {}
        for c in self.controllers:
            f = self._controller_file(c)
            if f is not None and f.is_file():
                out[c] = {"path": str(f), "sha256": hashlib.sha256(f.read_bytes()).hexdigest()}
        return out

    def to_dict(self) -> dict[str, Any]:
        """The campaign as plain JSON-ready data (written to DIR/campaign.json)."""
        return {
            "name": self.name, "description": self.description,
            "file": str(self.path) if self.path else None,
            "scenario": self.scenario_ref, "scenario_path": str(self.scenario.path),
            "controllers": list(self.controllers), "samples": self.samples,
            "grid_size": self.grid_size, "n_samples": self.n_samples, "n_runs": self.n_runs,
            "seed": self.seed,
            "parameters": [{"path": p.path, "column": p.column, "unit": p.unit,
                            "description": p.kind.description, **p.distribution.to_dict()}
                           for p in self.parameters],
            "bounds": [{**b.__dict__, "unit": METRICS[b.metric][0], "text": b.describe()}
                       for b in self.bounds],
            "run": {"duration": self.run.duration, "engine": self.run.engine,
                    "keep": self.run.keep, "keep_samples": list(self.run.keep_samples)},
            "definition": self.definition(),
            "controller_files": self.controller_files(),
        }

    def keeps(self, sample: int, failed: bool) -> bool:
        """Whether a run keeps its full run folder."""
        if sample in self.run.keep_samples or self.run.keep == "all":
            return True
        return failed and self.run.keep == "failed"


def _python_only(sc: Scenario) -> str | None:
    """The models of a scenario that only the python engine implements, or None.

    Sensor models and a contact that is not ideal, named as
    :func:`mobman_pin.sim.compiled.realism_reason` names them; None when the compiled engine
    can run the scenario's plant.
    """
    from types import SimpleNamespace

    from mobman_pin.scenarios.runner import realism_plant
    from mobman_pin.sim.compiled import realism_reason

    plant: Any = SimpleNamespace()
    realism_plant(plant, sc)  # the plant's sensors and contact, as a run gives them
    why = realism_reason(plant)
    return None if why is None else why.split(" (compiled:")[0]


# ====================================================================== parsing


def load_campaign(path: str | Path) -> Campaign:
    """Reads and checks a campaign file (:class:`mobman_pin.campaigns.model.CampaignFile`).

    The base scenario is read and the first sample applied to it and parsed; every sample is
    checked by :meth:`Campaign.check` (``run_campaign`` does it before starting).

    Args:
        path: The TOML file.

    Returns:
        The campaign.

    Raises:
        CampaignError: Naming the key (e.g. ``parameters.plant.true.mass_scale.low``) of an
            unknown key, a wrong type, an unknown parameter or distribution, or a value the
            scenario rejects.
    """
    from mobman_pin.toml_io import read_toml_file

    path = Path(path)
    # the size limit before the file is read (mobman_pin.toml_io: MOBMAN_MAX_TOML_BYTES)
    text = read_toml_file(path, "campaign", CampaignError)
    return parse_campaign(text, path=path)


def parse_campaign(text: str, *, path: str | Path | None = None) -> Campaign:
    """Parses campaign TOML text; see :func:`load_campaign`.

    Args:
        text: The TOML text.
        path: The file it came from (names it in errors; a relative scenario path, and a
            ``"file.py:Class"`` of ``controllers``, resolve against its folder, else against
            the working directory).
    """
    from mobman_pin.campaigns.model import parse_file
    from mobman_pin.scenarios import load_scenario
    from mobman_pin.toml_io import loads_toml

    p = Path(path) if path is not None else None
    src = str(p) if p is not None else None
    # size, nesting, key length and integer range checked before tomllib parses
    data = loads_toml(text, src, "campaign", CampaignError)
    f = parse_file(data, src)
    base_dir = p.parent if p is not None else Path.cwd()
    sc_path = _scenario_file(f.scenario, base_dir, src)
    try:
        scenario = load_scenario(sc_path)
    except ScenarioError as e:
        raise CampaignError("scenario", f"the base scenario is invalid: {e}", src) from None
    controllers = f.controllers if f.controllers is not None else (scenario.controller.name,)
    c = Campaign(name=f.name if f.name is not None else (p.stem if p is not None else "campaign"),
                 description=f.description, scenario=scenario, scenario_ref=f.scenario,
                 controllers=controllers, samples=f.samples or 1, seed=f.seed,
                 parameters=f.parameters, bounds=f.bounds.bounds(), run=f.run, path=p,
                 source_text=text,
                 controller_dir=base_dir.resolve() if f.controllers is not None
                 else sc_path.parent)
    c.scenario_for(0)  # structural problems (a key the scenario does not have) show up here
    return c


def _scenario_file(ref: str, base_dir: Path, src: str | None) -> Path:
    """The base scenario's file: a shipped name, or a path relative to ``base_dir``."""
    from mobman_pin.resources import scenario_path

    if ref.endswith(".toml") or "/" in ref or "\\" in ref:
        sc_path = (base_dir / ref).resolve()  # an absolute ref stays itself
        if not sc_path.is_file():
            raise CampaignError("scenario", f"scenario file not found: {sc_path}", src)
        return sc_path
    try:
        return scenario_path(ref)
    except ScenarioError:
        raise CampaignError("scenario", f"no shipped scenario {ref!r}; give a shipped name "
                                        "(paper, ur5, panda, tiago) or a path ending in .toml",
                            src) from None


# ====================================================================== TOML writer


def toml_dumps(doc: Mapping[str, Any]) -> str:
    """Plain data (tables, lists, strings, numbers, booleans) as TOML text, by tomli-w.

    ``tomllib.loads(toml_dumps(d)) == d`` for such data; another type is a ``TypeError``.
    """
    import tomli_w

    return tomli_w.dumps(doc)
