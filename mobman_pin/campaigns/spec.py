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

Schema (units in brackets; "?" marks an optional key, with its default)::

    name = "paper-robustness"         # ? str, default: the file's stem
    description = "..."               # ? str, default ""
    scenario = "paper"                # str: a shipped scenario name ("paper", "ur5", ...) or a
                                      #   path ending in .toml, relative to the campaign file
    controllers = ["robust", "nonrobust"]   # ? controller names (built-in, "module:Class",
                                      #   "file.py:Class" relative to the base scenario's
                                      #   folder, or an entry point), default: the scenario's
    samples = 200                     # ? int >= 1: random samples (per grid point); required
                                      #   when a parameter is a distribution, default 1; the
                                      #   campaign's runs at most max_runs() (MAX_RUNS, or
                                      #   $MOBMAN_MAX_CAMPAIGN_RUNS), checked before drawing
    seed = 0                          # ? int >= 0: the campaign seed, default 0

    [run]                             # ? options applied to every run
    duration = 20.0                   # ? [s], default: the scenario's [simulation] duration
    engine = "python"                 # ? the scenario's [simulation] engine, default: the
                                      #   scenario's own
    keep = "failed"                   # ? which runs keep a full run folder under DIR/runs/:
                                      #   "failed" (default: a bound failed, the run diverged or
                                      #   raised), "all" or "none"
    keep_samples = [0]                # ? sample indices whose runs always keep their folder

    [parameters]                      # ? what to vary: nested tables that follow the scenario's
                                      #   keys, each leaf a distribution or a grid, e.g.
    plant.true.mass_scale = { kind = "uniform", low = 0.7, high = 1.3 }
    plant.nominal.motors.scale.K_N = { kind = "uniform", low = 0.6, high = 1.0, seed = 3 }
    disturbance.amplitude = { kind = "grid", values = [0.0, 0.25, 0.5] }
    initial.offset.base_y = { kind = "normal", mean = 0.0, std = 0.1, low = -0.3, high = 0.3 }
    contact.offset = { kind = "log_uniform", low = 0.6, high = 0.8 }
    force.setpoint = { kind = "grid", start = 5.0, stop = 15.0, num = 3 }
                                      # kinds: uniform (low <= high), normal (mean, std > 0,
                                      #   optional truncation low < high), log_uniform
                                      #   (0 < low <= high), grid (values = [...] or start,
                                      #   stop, num: inclusive linspace); seed (? int) gives a
                                      #   random parameter its own stream

    [bounds]                          # ? acceptance bounds; default: ACCEPTANCE_BOUNDS
                                      #   (mobman_pin.results.bounds, docs/acceptance.md)
    use_defaults = true               # ? start from ACCEPTANCE_BOUNDS, default true
    [bounds.force]                    # a bound: a default one of that name is overridden key
                                      #   by key; a new name needs metric and limit
    metric = "force_error_rel"        # one of METRICS
    limit = 0.01                      # the run passes this bound if the statistic < limit
    after = 1.0                       # ? [s] evaluate over t >= after, default 0
    stat = "max"                      # ? "max" (default), "final" or "rms" over that window
    enabled = true                    # ? false drops the bound

Grids and distributions combine: the grid parameters form a Cartesian product of G points and
every point gets ``samples`` random draws of the distribution parameters, so the campaign has
``samples * G`` samples; every controller runs on every sample (the same plant, disturbance and
seed for each controller). Sample i is grid point ``i % G`` of replicate ``i // G``, so raising
``samples`` adds samples at the end and leaves the others as they were.

Seeds: parameter p of sample i is drawn from ``SeedSequence(seed, spawn_key=(0, crc32(p), i))``
(``(1, p.seed, i)`` when the parameter names its own seed), and the run's ``[simulation] seed``
is drawn from ``SeedSequence(seed, spawn_key=(2, i))``: values depend on the campaign seed, the
parameter and the sample index only, never on the order, the cluster or the number of workers;
adding or removing a parameter does not change the draws of the others.

New parameter kinds (for example the sensor models of a later scenario section) are added with
:func:`register_parameter`; their values are set at their scenario path by default.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import tomllib
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, NoReturn

import numpy as np

from mobman_pin.exceptions import CampaignError, ScenarioError
from mobman_pin.results.bounds import DEFAULT_BOUNDS, METRICS, Bound, parse_bounds
from mobman_pin.scenarios import Scenario, parse_scenario
from mobman_pin.tables import Table as _Table

__all__ = [
    "DEFAULT_BOUNDS",
    "DISTRIBUTION_KINDS",
    "METRICS",
    "PARAMETER_KINDS",
    "Bound",
    "Campaign",
    "CampaignError",
    "Distribution",
    "Parameter",
    "ParameterKind",
    "RunOptions",
    "RunSpec",
    "load_campaign",
    "parse_campaign",
    "register_parameter",
    "toml_dumps",
]


class _CTable(_Table):
    """The scenario file reader (typed getters, unknown keys named), raising CampaignError."""

    def error(self, name: str | None, message: str) -> NoReturn:
        raise CampaignError(self.path(name), message, self.source)


# ====================================================================== metrics and bounds

# METRICS, Bound and DEFAULT_BOUNDS live in mobman_pin.results.bounds (scenarios' [targets] use them
# too, without importing the campaign machinery); they are re-exported here.


# ====================================================================== parameters


Applier = Callable[[dict, Mapping[str, str], float, str], None]


@dataclass(frozen=True)
class ParameterKind:
    """A kind of campaign parameter: a scenario path pattern and how a value is applied.

    Attributes:
        pattern: Dotted path with placeholders, e.g. ``plant.{plant}.motors.{field}``; a
            placeholder matches one path segment.
        description: What the value is.
        unit: Its unit.
        apply: ``apply(doc, bindings, value, path)`` edits the scenario dict ``doc`` (the parsed
            TOML) in place; ``bindings`` maps each placeholder to the segment it matched.
        choices: Placeholder -> the segments it accepts (absent: any segment; ``{index}``
            accepts digits only).
        integer: The value is an integer (grid values must be whole; draws are rounded).
        field_units: The unit per value of the ``{field}`` placeholder, where it differs.
    """

    pattern: str
    description: str
    unit: str
    apply: Applier
    choices: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    integer: bool = False
    field_units: Mapping[str, str] = field(default_factory=dict)

    def unit_of(self, bindings: Mapping[str, str]) -> str:
        """The unit of a parameter of this kind."""
        return self.field_units.get(bindings.get("field", ""), self.unit)

    def match(self, path: str) -> dict[str, str] | None:
        """The placeholder bindings if ``path`` matches this pattern, else None."""
        segs, pats = path.split("."), self.pattern.split(".")
        if len(segs) != len(pats):
            return None
        out: dict[str, str] = {}
        for s, p in zip(segs, pats, strict=True):
            if p.startswith("{") and p.endswith("}"):
                name = p[1:-1]
                if name == "index" and not s.isdigit():
                    return None
                if name in self.choices and s not in self.choices[name]:
                    return None
                if not s:
                    return None
                out[name] = s
            elif s != p:
                return None
        return out


def _walk(doc: dict, segs: Sequence[str], path: str) -> dict:
    """The table at ``segs`` in ``doc``, created as needed."""
    cur = doc
    for i, s in enumerate(segs):
        nxt = cur.setdefault(s, {})
        if not isinstance(nxt, dict):
            raise CampaignError(f"parameters.{path}", f"the scenario's {'.'.join(segs[:i + 1])} "
                                                      f"is {nxt!r}, not a table")
        cur = nxt
    return cur


def set_at_path(doc: dict, bindings: Mapping[str, str], value: float, path: str) -> None:
    """The default applier: sets the scenario key at ``path`` to ``value``."""
    segs = path.split(".")
    _walk(doc, segs[:-1], path)[segs[-1]] = value


def _set_motor_scale_field(doc: dict, b: Mapping[str, str], value: float, path: str) -> None:
    motors = _walk(doc, ["plant", b["plant"], "motors"], path)
    scale = motors.get("scale")
    if isinstance(scale, (int, float)) and not isinstance(scale, bool):
        # a single factor stands for L_a, R_a, K_e and K_N (not G_r): expand it
        scale = {k: float(scale) for k in ("L_a", "R_a", "K_e", "K_N")}
    elif not isinstance(scale, dict):
        scale = {}
    scale[b["field"]] = value
    motors["scale"] = scale


def _set_every_disturbance(doc: dict, b: Mapping[str, str], value: float, path: str) -> None:
    forces = doc.get("disturbance", {}).get("forces") if isinstance(doc.get("disturbance"),
                                                                    dict) else None
    if not isinstance(forces, list) or not forces:
        raise CampaignError(f"parameters.{path}", "the scenario has no [disturbance] forces to "
                            "vary; add one to the scenario (with any amplitude)")
    for term in forces:
        if isinstance(term, dict):
            term[b["field"]] = value


def _set_disturbance_term(doc: dict, b: Mapping[str, str], value: float, path: str) -> None:
    forces = doc.get("disturbance", {}).get("forces") if isinstance(doc.get("disturbance"),
                                                                    dict) else None
    i = int(b["index"])
    if not isinstance(forces, list) or not 0 <= i < len(forces) or not isinstance(forces[i], dict):
        n = len(forces) if isinstance(forces, list) else 0
        raise CampaignError(f"parameters.{path}", f"the scenario has {n} disturbance force(s) "
                            f"(indices 0..{n - 1}); there is no force {i}")
    forces[i][b["field"]] = value


def _add_initial_offset(doc: dict, b: Mapping[str, str], value: float, path: str) -> None:
    pos = doc.get("initial", {}).get("position") if isinstance(doc.get("initial"), dict) else None
    j = b["joint"]
    if not isinstance(pos, dict) or j not in pos:
        raise CampaignError(f"parameters.{path}", f"the scenario gives no initial.position.{j} "
                            f"to offset; vary initial.position.{j} instead")
    pos[j] = pos[j] + value


def _set_gain(doc: dict, b: Mapping[str, str], value: float, path: str) -> None:
    gains = _walk(doc, ["controller", "gains"], path)
    old = gains.get(b["gain"])
    gains[b["gain"]] = [value] * len(old) if isinstance(old, list) and old else value


_PLANT = {"plant": ("true", "nominal")}
_MOTOR_VALUE = ("L_a", "R_a", "K_e", "K_N", "G_r", "v_max")
_MOTOR_SCALED = ("L_a", "R_a", "K_e", "K_N", "G_r")
_DIST_UNITS = {"amplitude": "N or N m", "omega": "rad/s", "phase": "rad"}
_SENSOR_FIELDS = ("noise_std", "bias", "bandwidth_hz", "saturation", "linear_resolution",
                  "linear_noise_std", "cutoff_hz", "resolution")
_SENSOR_UNITS = {"noise_std": "sensor unit", "bias": "N", "bandwidth_hz": "Hz",
                 "saturation": "N", "counts_per_rev": "-", "linear_resolution": "m",
                 "linear_noise_std": "m", "cutoff_hz": "Hz", "resolution": "A"}

#: The registered parameter kinds, matched in order. Add kinds with :func:`register_parameter`.
PARAMETER_KINDS: list[ParameterKind] = [
    ParameterKind("plant.{plant}.mass_scale", "every link mass x this", "-", set_at_path, _PLANT),
    ParameterKind("plant.{plant}.inertia_scale", "every link rotational inertia x this", "-",
                  set_at_path, _PLANT),
    ParameterKind("plant.{plant}.link_mass_scale.{joint}",
                  "mass of the body moved by this joint x this (after mass_scale)", "-",
                  set_at_path, _PLANT),
    ParameterKind("plant.{plant}.link_inertia_scale.{joint}",
                  "rotational inertia of the body moved by this joint x this (after "
                  "inertia_scale)", "-", set_at_path, _PLANT),
    ParameterKind("plant.{plant}.motors.{field}", "this motor parameter, every motor", "",
                  set_at_path, {**_PLANT, "field": _MOTOR_VALUE},
                  field_units={"L_a": "H", "R_a": "Ohm", "K_e": "V s/rad", "K_N": "N m/A",
                               "G_r": "-", "v_max": "V"}),
    ParameterKind("plant.{plant}.motors.scale", "L_a, R_a, K_e, K_N x this (replaces the "
                  "scenario's scale)", "-", set_at_path, _PLANT),
    ParameterKind("plant.{plant}.motors.scale.{field}", "this motor parameter x this", "-",
                  _set_motor_scale_field, {**_PLANT, "field": _MOTOR_SCALED}),
    ParameterKind("disturbance.{field}", "this field of every disturbance force", "",
                  _set_every_disturbance, {"field": ("amplitude", "omega", "phase")},
                  field_units=_DIST_UNITS),
    ParameterKind("disturbance.forces.{index}.{field}", "this field of one disturbance force",
                  "", _set_disturbance_term, {"field": ("amplitude", "omega", "phase")},
                  field_units=_DIST_UNITS),
    ParameterKind("initial.position.{joint}", "initial joint value", "m or rad", set_at_path),
    ParameterKind("initial.velocity.{joint}", "initial motion-coordinate velocity",
                  "m/s or rad/s", set_at_path),
    ParameterKind("initial.offset.{joint}", "added to the scenario's initial.position value",
                  "m or rad", _add_initial_offset),
    ParameterKind("force.{field}", "desired contact force", "N", set_at_path,
                  {"field": ("setpoint", "initial")}),
    ParameterKind("contact.offset", "surface height: the plane n . p = offset (n as written)",
                  "m", set_at_path),
    ParameterKind("trajectory.{joint}.{field}", "a desired-signal field", "m or rad",
                  set_at_path, {"field": ("amplitude", "omega", "phase", "offset", "value")},
                  field_units={"omega": "rad/s", "phase": "rad"}),
    ParameterKind("controller.gains.{gain}", "a controller gain (a list gain gets the value in "
                  "every entry)", "-", _set_gain),
    # issue 16: the sensor models (mobman_pin/plant/sensors.py) and the contact friction
    ParameterKind("sensors.{sensor}.delay", "a sensor's transport delay", "control periods",
                  set_at_path, {"sensor": ("encoders", "velocity", "force", "current")},
                  integer=True),
    ParameterKind("sensors.encoders.counts_per_rev", "encoder counts per revolution (a whole "
                  "number; draws are rounded)", "-", set_at_path, integer=True),
    ParameterKind("sensors.{sensor}.{field}", "a sensor model's value (noise std in the "
                  "sensor's unit: rad or m, rad/s or m/s, N, A)", "", set_at_path,
                  {"sensor": ("encoders", "velocity", "force", "current"),
                   "field": _SENSOR_FIELDS}, field_units=_SENSOR_UNITS),
    ParameterKind("contact.friction.{field}", "contact friction", "", set_at_path,
                  {"field": ("mu", "viscous", "v_eps")},
                  field_units={"mu": "-", "viscous": "N s/m", "v_eps": "m/s"}),
]


def register_parameter(pattern: str, description: str, unit: str = "", *,
                       apply: Applier | None = None,
                       choices: Mapping[str, Sequence[str]] | None = None,
                       integer: bool = False) -> ParameterKind:
    """Adds a kind of campaign parameter (e.g. a sensor model's noise, once scenarios have it).

    Example::

        register_parameter("sensors.force.noise_std", "force sensor noise", "N")

    Args:
        pattern: The scenario path, with ``{placeholders}`` for any one segment (``{index}``:
            digits only).
        description: What the value is.
        unit: Its unit.
        apply: How to apply a value (see :class:`ParameterKind`); default: set it at its path.
        choices: Placeholder -> the segments it accepts.
        integer: The value is an integer.

    Returns:
        The new kind (matched before the kinds registered earlier).

    Raises:
        ValueError: If the pattern is already registered.
    """
    if any(k.pattern == pattern for k in PARAMETER_KINDS):
        raise ValueError(f"parameter pattern {pattern!r} is already registered")
    kind = ParameterKind(pattern, description, unit, apply or set_at_path,
                         {k: tuple(v) for k, v in (choices or {}).items()}, integer)
    PARAMETER_KINDS.insert(0, kind)
    return kind


def unregister_parameter(pattern: str) -> None:
    """Removes a kind added by :func:`register_parameter` (for tests and plugins)."""
    PARAMETER_KINDS[:] = [k for k in PARAMETER_KINDS if k.pattern != pattern]


def _resolve(path: str, where: str, source: str | None) -> tuple[ParameterKind, dict[str, str]]:
    for kind in PARAMETER_KINDS:
        b = kind.match(path)
        if b is not None:
            return kind, b
    known = "; ".join(k.pattern for k in PARAMETER_KINDS)
    raise CampaignError(where, f"not a parameter that can be varied; the parameters are: "
                               f"{known}", source)


# ====================================================================== distributions

DISTRIBUTION_KINDS = ("uniform", "normal", "log_uniform", "grid")


@dataclass(frozen=True)
class Distribution:
    """How one parameter varies: a distribution (one draw per sample) or a grid.

    Attributes:
        kind: "uniform", "normal", "log_uniform" or "grid".
        low, high: uniform / log_uniform bounds; normal truncation (None: none).
        mean, std: normal.
        values: grid values.
        seed: The parameter's own stream, or None (a stream derived from its path).
    """

    kind: str
    low: float | None = None
    high: float | None = None
    mean: float | None = None
    std: float | None = None
    values: tuple[float, ...] = ()
    seed: int | None = None

    @property
    def is_grid(self) -> bool:
        """True for a grid."""
        return self.kind == "grid"

    def draw(self, rng: np.random.Generator) -> float:
        """One draw (not for grids)."""
        if self.kind in ("uniform", "log_uniform"):
            assert self.low is not None and self.high is not None
            if self.kind == "uniform":
                return float(rng.uniform(self.low, self.high))
            return float(math.exp(rng.uniform(math.log(self.low), math.log(self.high))))
        if self.kind == "normal":
            assert self.mean is not None and self.std is not None
            lo = -math.inf if self.low is None else self.low
            hi = math.inf if self.high is None else self.high
            for _ in range(10_000):
                x = float(rng.normal(self.mean, self.std))
                if lo <= x <= hi:
                    return x
            raise CampaignError("parameters", f"the normal distribution (mean {self.mean:g}, std "
                                f"{self.std:g}) almost never falls in [{lo:g}, {hi:g}]")
        raise ValueError(f"a {self.kind} has no draws")

    def to_dict(self) -> dict[str, Any]:
        """The distribution as plain data (keys that apply only)."""
        d: dict[str, Any] = {"kind": self.kind}
        for k in ("low", "high", "mean", "std", "seed"):
            if getattr(self, k) is not None:
                d[k] = getattr(self, k)
        if self.values:
            d["values"] = list(self.values)
        return d


def _distribution(t: _CTable, integer: bool) -> Distribution:
    kind = t.string("kind", choices=DISTRIBUTION_KINDS)
    if kind == "grid":
        if t.has("values"):
            vals = t.raw("values")
            if (not isinstance(vals, list) or not vals
                    or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                               and math.isfinite(v) for v in vals)):
                t.error("values", f"expected a non-empty list of numbers, got {vals!r:.60}")
            values = tuple(float(v) for v in vals)
        else:
            start, stop = t.number("start"), t.number("stop")
            num = t.integer("num", minimum=1)
            limit = max_runs()
            if num > limit:  # before linspace allocates it
                t.error("num", f"a grid of {num:,} points is above the limit of {limit:,} runs "
                               f"of a campaign; use fewer points, or raise the limit with "
                               f"{MAX_RUNS_ENV}=N")
            values = tuple(float(v) for v in np.linspace(start, stop, num))
        if len(set(values)) != len(values):
            t.error("values", "grid values must be distinct")
        if integer and not all(v == round(v) for v in values):
            t.error("values", "this parameter is an integer: grid values must be whole numbers")
        d = Distribution(kind, values=values)
    elif kind in ("uniform", "log_uniform"):
        low, high = t.number("low"), t.number("high")
        if low > high:
            t.error("high", f"must be >= low = {low:g}, got {high:g}")
        if kind == "log_uniform" and low <= 0:
            t.error("low", f"a log-uniform distribution needs low > 0, got {low:g}")
        d = Distribution(kind, low=low, high=high, seed=t.integer("seed")
                         if t.has("seed") else None)
    else:
        mean, std = t.number("mean"), t.number("std", positive=True)
        lo_n = t.optional_number("low")
        hi_n = t.optional_number("high")
        if lo_n is not None and hi_n is not None and lo_n >= hi_n:
            t.error("high", f"must be > low = {lo_n:g}, got {hi_n:g}")
        d = Distribution(kind, low=lo_n, high=hi_n, mean=mean, std=std,
                         seed=t.integer("seed") if t.has("seed") else None)
    if d.seed is not None and d.seed < 0:
        t.error("seed", f"expected an integer >= 0, got {d.seed}")
    t.finish()
    return d


@dataclass(frozen=True)
class Parameter:
    """A varied parameter.

    Attributes:
        path: Its scenario path, e.g. "plant.true.mass_scale".
        kind: Its registered kind.
        bindings: The pattern's placeholders as matched.
        distribution: How it varies.
    """

    path: str
    kind: ParameterKind
    bindings: Mapping[str, str]
    distribution: Distribution

    @property
    def unit(self) -> str:
        """Its unit."""
        return self.kind.unit_of(self.bindings)

    @property
    def column(self) -> str:
        """Its column in the results table: ``param.<path>``."""
        return f"param.{self.path}"

    def value(self, campaign_seed: int, sample: int, grid_index: int | None = None) -> float:
        """The value for a sample: grid value ``grid_index``, or the sample's draw."""
        d = self.distribution
        if d.is_grid:
            assert grid_index is not None
            x = d.values[grid_index]
        else:
            key = (1, d.seed, sample) if d.seed is not None else (
                0, zlib.crc32(self.path.encode()), sample)
            rng = np.random.default_rng(np.random.SeedSequence(campaign_seed, spawn_key=key))
            x = d.draw(rng)
        return float(round(x)) if self.kind.integer else x


def _parameters(t: _CTable) -> tuple[Parameter, ...]:
    out: list[Parameter] = []

    def visit(tab: _CTable, prefix: list[str]) -> None:
        for key in list(tab.data):
            segs = prefix + key.split(".")
            path = ".".join(segs)
            val = tab.raw(key)
            if not isinstance(val, dict):
                tab.error(key, "expected a distribution table, e.g. { kind = \"uniform\", "
                               f"low = 0.7, high = 1.3 }}, got {val!r:.60}")
            if "kind" not in val and not any(isinstance(v, dict) for v in val.values()):
                tab.error(key, f"a distribution needs kind = one of "
                               f"{', '.join(DISTRIBUTION_KINDS)}, got {val!r:.60}")
            if isinstance(val.get("kind"), str) or "kind" in val:
                kind, b = _resolve(path, tab.path(key), tab.source)
                dist = _distribution(_CTable(val, tab.path(key), tab.source), kind.integer)
                if any(p.path == path for p in out):
                    tab.error(key, f"parameter {path} given twice")
                out.append(Parameter(path, kind, MappingProxyType(b), dist))
            else:
                visit(_CTable(val, tab.path(key), tab.source), segs)
        tab.finish()

    visit(t, [])
    return tuple(out)


# ====================================================================== the campaign


@dataclass(frozen=True)
class RunOptions:
    """[run]: options of every run.

    Attributes:
        duration: Simulated time [s], or None for the scenario's.
        engine: The scenario's ``[simulation] engine``, or None for the scenario's own.
        keep: Which runs keep their run folder: "failed", "all" or "none".
        keep_samples: Sample indices whose runs always keep their folder.
    """

    duration: float | None = None
    engine: str | None = None
    keep: str = "failed"
    keep_samples: tuple[int, ...] = ()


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


_RUN_ID_SAFE = re.compile(r"[^A-Za-z0-9_.-]+")


def run_id(sample: int, controller: str) -> str:
    """The stable key of a run, e.g. ``00042-robust``.

    A controller name with characters other than letters, digits, ``_``, ``.`` and ``-`` (a
    file, ``"my_law.py:MyLaw"``) has each run of them replaced by ``_`` (``00042-my_law.py_MyLaw``),
    so that the key is also the name of the run's folder.

    Args:
        sample: The sample index.
        controller: The controller name.

    Returns:
        The key.
    """
    return f"{sample:05d}-{_RUN_ID_SAFE.sub('_', controller)}"


MAX_RUNS = 1_000_000
"""Default largest campaign [runs] (samples x grid points x controllers), checked before any
sample is drawn; raise it with :data:`MAX_RUNS_ENV`."""

MAX_RUNS_ENV = "MOBMAN_MAX_CAMPAIGN_RUNS"
"""The environment variable that sets the largest campaign [runs] (e.g. ``5000000``)."""

CHECK_SAMPLES = 1000
"""Most samples whose scenario :meth:`Campaign.check` parses and checks before the first run
[samples]; the samples after them are checked by their own runs (a sample the scenario
rejects is then an error row)."""


def max_runs() -> int:
    """The largest campaign accepted [runs]: :data:`MAX_RUNS_ENV` or :data:`MAX_RUNS`.

    Returns:
        The limit [runs].

    Raises:
        CampaignError: If the environment variable is not a positive integer.
    """
    import os

    raw = os.environ.get(MAX_RUNS_ENV)
    if raw is None or not raw.strip():
        return MAX_RUNS
    try:
        value = int(raw.strip())
    except ValueError:
        value = 0
    if value < 1:
        raise CampaignError(MAX_RUNS_ENV, f"expected a positive integer, got {raw!r:.40}")
    return value


@dataclass(frozen=True)
class Campaign:
    """A parsed campaign file; see the module docstring for the schema.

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

    # -- sizes and indices -------------------------------------------------------------------

    @property
    def grid(self) -> tuple[Parameter, ...]:
        """The grid parameters."""
        return tuple(p for p in self.parameters if p.distribution.is_grid)

    @property
    def grid_size(self) -> int:
        """G, the number of grid points (1 without grid parameters)."""
        return math.prod(len(p.distribution.values) for p in self.grid)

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
            n = len(p.distribution.values)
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
        if getattr(self.scenario.robot, "srdf", None) is not None:  # resolved, as the URDF
            doc.setdefault("robot", {})["srdf"] = str(self.scenario.robot.srdf)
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
        sim["seed"] = self.sample_seed(sample)
        if self.run.duration is not None:
            sim["duration"] = self.run.duration
        if self.run.engine is not None:
            sim["engine"] = self.run.engine
        return doc

    def scenario_text(self, sample: int) -> str:
        """The scenario TOML of a sample, with the base scenario's controller.

        A run's own scenario, which names its controller, is :meth:`run_text`.
        """
        return toml_dumps(self.scenario_doc(sample))

    # -- the scenario a run runs -------------------------------------------------------------

    def _controller_file(self, name: str) -> Path | None:
        """The file of a ``"file.py:Class"`` controller, relative to the base scenario's folder.

        None for a built-in, a module or an entry point, or a file that cannot be used
        (:meth:`check` says why).
        """
        where, colon, _ = name.rpartition(":")
        if not colon or not where.endswith(".py"):
            return None
        from mobman_pin.exceptions import ControllerError
        from mobman_pin.scenarios.controller_loader import controller_file

        base = self.scenario.path.parent if self.scenario.path is not None else None
        try:
            return controller_file(name, where, base, self.scenario.controller.allow_outside)
        except ControllerError:
            return None

    def _local_names(self) -> dict[Path, str]:
        """The base scenario's own files -> the names they have next to a run's scenario."""
        paths: list[Path] = []
        if self.scenario.robot.urdf_path is not None:
            paths.append(Path(self.scenario.robot.urdf_path))
        for c in (self.scenario.controller.name, *self.controllers):
            f = self._controller_file(c)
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

        Its URDF (``[robot] spec`` ending in .urdf) and the controller files (``"file.py:
        Class"``: the scenario's own controller and those of ``controllers``), each under its
        file name (a second file of the same name gets a numbered prefix): a run's scenario
        (:meth:`run_text`) names them so, and a worker writes them next to it, so that workers
        need no copy of them at any path, and a kept run folder holds them.

        Returns:
            Local name -> the file on this machine.
        """
        return {name: f for f, name in self._local_names().items()}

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
        base = self.scenario.path.parent if self.scenario.path is not None else None
        for i, c in enumerate(self.controllers):
            try:  # a file is imported here, as `mobman simulate` would
                locate_controller(c, base, allow_outside=self.scenario.controller.allow_outside)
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
        """The SHA-256 of the base scenario's URDF and controller file, when it has them.

        A campaign's other controllers may change between a campaign and its resumption.
        """
        own = [Path(self.scenario.robot.urdf_path)] if self.scenario.robot.urdf_path else []
        f = self._controller_file(self.scenario.controller.name)
        own += [f] if f is not None else []
        names = self._local_names()
        if not own:
            return {}
        return {"files_sha256": {names[f]: hashlib.sha256(f.read_bytes()).hexdigest()
                                 for f in own}}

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
    """Reads and checks a campaign file (see the module docstring for the schema).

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
    from mobman_pin.tables import read_toml_file

    path = Path(path)
    # the size limit before the file is read (mobman_pin.tables: MOBMAN_MAX_TOML_BYTES)
    text = read_toml_file(path, "campaign", CampaignError)
    return parse_campaign(text, path=path)


def parse_campaign(text: str, *, path: str | Path | None = None) -> Campaign:
    """Parses campaign TOML text; see :func:`load_campaign`.

    Args:
        text: The TOML text.
        path: The file it came from (names it in errors; a relative scenario path resolves
            against its folder, else against the working directory).
    """
    from mobman_pin.resources import scenario_path
    from mobman_pin.scenarios import load_scenario

    p = Path(path) if path is not None else None
    src = str(p) if p is not None else None
    from mobman_pin.tables import loads_toml

    # size, nesting, key length and integer range checked before tomllib parses
    data = loads_toml(text, src, "campaign", CampaignError)
    top = _CTable(data, "", src)
    name = top.string("name", p.stem if p is not None else "campaign")
    description = top.string("description", "")
    ref = top.string("scenario")
    base_dir = p.parent if p is not None else Path.cwd()
    if ref.endswith(".toml") or "/" in ref or "\\" in ref:
        sc_path = (base_dir / ref).resolve()
        if not sc_path.is_file():
            top.error("scenario", f"scenario file not found: {sc_path}")
    else:
        try:
            sc_path = scenario_path(ref)
        except ScenarioError:
            top.error("scenario", f"no shipped scenario {ref!r}; give a shipped name "
                                  "(paper, ur5, panda, tiago) or a path ending in .toml")
    try:
        scenario = load_scenario(sc_path)
    except ScenarioError as e:
        top.error("scenario", f"the base scenario is invalid: {e}")

    raw_ctl = top.raw("controllers", [scenario.controller.name])
    if (not isinstance(raw_ctl, list) or not raw_ctl
            or not all(isinstance(c, str) for c in raw_ctl)):
        top.error("controllers", f"expected a non-empty list of controller names, got "
                                 f"{raw_ctl!r:.60}")
    if len(set(raw_ctl)) != len(raw_ctl):
        top.error("controllers", "a controller is listed twice")
    params = _parameters(top.table("parameters"))
    has_random = any(not q.distribution.is_grid for q in params)
    if has_random and not top.has("samples"):
        top.error("samples", "missing: required when a parameter is a distribution")
    samples = top.integer("samples", 1, minimum=1)
    _check_size(top, samples, params, len(raw_ctl))
    ids = {run_id(0, c): c for c in raw_ctl}
    if len(ids) != len(raw_ctl):
        same = [c for c in raw_ctl if ids[run_id(0, c)] != c]
        top.error("controllers", f"{same[0]!r} and {ids[run_id(0, same[0])]!r} give the same run "
                                 f"id ({run_id(0, same[0])}); rename one")
    seed = top.integer("seed", 0, minimum=0)
    run = _run_options(top.table("run"))
    bounds = _bounds(top.table("bounds"))
    top.finish()
    c = Campaign(name=name, description=description, scenario=scenario, scenario_ref=ref,
                 controllers=tuple(raw_ctl), samples=samples, seed=seed, parameters=params,
                 bounds=bounds, run=run, path=p, source_text=text)
    bad = [k for k in run.keep_samples if k >= c.n_samples]
    if bad:
        raise CampaignError("run.keep_samples", f"sample {bad[0]} does not exist (the campaign "
                            f"has samples 0..{c.n_samples - 1})", src)
    c.scenario_for(0)  # structural problems (a key the scenario does not have) show up here
    return c


def _check_size(top: _CTable, samples: int, params: Sequence[Parameter],
                n_controllers: int) -> None:
    """Refuses a campaign of more runs than :func:`max_runs`, before any sample is drawn."""
    grid = math.prod(len(p.distribution.values) for p in params if p.distribution.is_grid)
    n = samples * grid * n_controllers
    limit = max_runs()
    if n > limit:
        top.error("samples", f"the campaign has {n:,} runs ({samples:,} samples x {grid:,} grid "
                             f"points x {n_controllers} controllers), above the limit of "
                             f"{limit:,} runs; split it into smaller campaigns (raising samples "
                             f"later adds samples to the same folder with --resume), or raise "
                             f"the limit with {MAX_RUNS_ENV}=N")


def _run_options(t: _CTable) -> RunOptions:
    duration = t.optional_number("duration", positive=True)
    engine = t.string("engine") if t.has("engine") else None
    keep = t.string("keep", "failed", choices=("failed", "all", "none"))
    ks = t.raw("keep_samples", [])
    if not isinstance(ks, list) or not all(isinstance(k, int) and not isinstance(k, bool)
                                           and k >= 0 for k in ks):
        t.error("keep_samples", f"expected a list of sample indices (integers >= 0), got "
                                f"{ks!r:.60}")
    t.finish()
    return RunOptions(duration=duration, engine=engine, keep=keep, keep_samples=tuple(ks))


def _bounds(t: _CTable) -> tuple[Bound, ...]:
    return parse_bounds(t)


# ====================================================================== TOML writer

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE.match(k) else json.dumps(k, ensure_ascii=False)


def _value(v: Any, where: str) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        x = float(v)
        if not math.isfinite(x):
            raise ValueError(f"{where}: TOML cannot hold {x!r} here")
        return repr(x)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # JSON string escapes are TOML's basic ones
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x, f"{where}[{i}]") for i, x in enumerate(v)) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x, f'{where}.{k}')}"
                                for k, x in v.items()) + " }" if v else "{}"
    raise ValueError(f"{where}: cannot write {type(v).__name__} as TOML")


def toml_dumps(doc: Mapping[str, Any]) -> str:
    """Writes plain data (tables, lists, strings, numbers, booleans) as TOML text.

    ``tomllib.loads(toml_dumps(d)) == d`` for such data. Tables become ``[headers]``; tables
    inside lists become inline tables.

    Raises:
        ValueError: For a value TOML cannot hold (NaN, inf, other types), naming where.
    """
    lines: list[str] = []

    def table(d: Mapping[str, Any], prefix: list[str]) -> None:
        subs = [(k, v) for k, v in d.items() if isinstance(v, dict) and v]
        for k, v in d.items():
            if not (isinstance(v, dict) and v):
                lines.append(f"{_key(k)} = {_value(v, '.'.join(prefix + [k]))}")
        for k, v in subs:
            if any(not (isinstance(x, dict) and x) for x in v.values()):  # else implicit
                header = ".".join(_key(s) for s in prefix + [k])
                lines.append("")
                lines.append(f"[{header}]")
            table(v, prefix + [k])

    table(doc, [])
    return "\n".join(lines).lstrip("\n") + "\n"
