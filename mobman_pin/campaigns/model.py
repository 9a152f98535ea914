"""The campaign file's model: every key declared once, and everything else derived from it.

A campaign file (TOML, docs/campaigns.md) is described by :class:`CampaignFile` and its tables
(:class:`RunOptions`, the distributions, ``[bounds]``), pydantic models on
:class:`mobman_pin.schema_base.ConfigModel`. From them come:

* the parsing and its errors: :func:`parse_file` checks what tomllib read and raises a
  :class:`~mobman_pin.exceptions.CampaignError` naming the full dotted key of the first
  failure (``parameters.plant.true.mass_scale.hgih``), a did-you-mean and the file; types and
  ranges are the fields', the rules between keys the validators';
* the frozen objects the campaign runner uses: a :class:`RunOptions` and each parameter's
  :class:`Distribution` are these models themselves, the bounds are
  :class:`~mobman_pin.results.bounds.Bound` built by the ``[bounds]`` table (the model of a
  scenario's ``[targets]``, :class:`~mobman_pin.results.bounds_model.TargetsTable`), and
  :class:`~mobman_pin.campaigns.spec.Campaign` is built from a validated :class:`CampaignFile`;
* the campaign's JSON Schema (:func:`campaign_schema`, shipped as
  ``mobman_pin/campaigns/campaign.schema.json`` and printed by ``mobman schema --campaign``),
  whose ``[parameters]`` part follows the registered parameter kinds
  (:mod:`mobman_pin.campaigns.parameters`);
* the tables of docs/campaigns.md (written by tools/docs_models.py).

The base scenario is not described here: it is a scenario file, parsed by the scenario model,
and every sample is checked by the scenario parser (:meth:`Campaign.scenario_for`).

This module imports pydantic: import it only where a campaign file is parsed.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import (
    BeforeValidator,
    Field,
    PlainValidator,
    ValidationInfo,
    WithJsonSchema,
    model_validator,
)

from mobman_pin.campaigns.parameters import Parameter, not_a_parameter, parameters_schema, resolve
from mobman_pin.exceptions import CampaignError
from mobman_pin.results.bounds_model import TargetsTable
from mobman_pin.schema_base import (
    ConfigModel,
    Doc,
    Number,
    PositiveNumber,
    String,
    fail,
    inline_schema,
    json_schema,
    show,
    validate,
    validate_nested,
)

__all__ = ["DISTRIBUTIONS", "DISTRIBUTION_KINDS", "MAX_RUNS", "MAX_RUNS_ENV", "SCHEMA_FILE",
           "CampaignFile", "Distribution", "Grid", "LogUniform", "Normal", "RunOptions", "Uniform",
           "campaign_schema", "distribution", "max_runs", "parse_file", "run_id"]

SCHEMA_FILE = Path(__file__).with_name("campaign.schema.json")
"""The shipped JSON Schema of campaign files (:func:`campaign_schema`, checked by the tests)."""

# ====================================================================== limits and run ids

MAX_RUNS = 1_000_000
"""Default largest campaign [runs] (samples x grid points x controllers), checked before any
sample is drawn; raise it with :data:`MAX_RUNS_ENV`."""

MAX_RUNS_ENV = "MOBMAN_MAX_CAMPAIGN_RUNS"
"""The environment variable that sets the largest campaign [runs] (e.g. ``5000000``)."""


def max_runs() -> int:
    """The largest campaign accepted [runs]: :data:`MAX_RUNS_ENV` or :data:`MAX_RUNS`.

    Returns:
        The limit [runs].

    Raises:
        CampaignError: If the environment variable is not a positive integer.
    """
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


# ====================================================================== distributions

SampleSeed = Annotated[int, Field(strict=True, ge=0)]
"""An integer >= 0 (a seed, a sample index)."""


class Distribution(ConfigModel):
    """How one parameter varies: the base of the distributions (one draw per sample) and the grid.

    Attributes:
        kind: "uniform", "normal", "log_uniform" or "grid".
        is_grid: True for a grid (its values are the grid's points, not draws).
    """

    is_grid: ClassVar[bool] = False
    kind: str

    def draw(self, rng: np.random.Generator) -> float:
        """One draw (not for grids).

        Args:
            rng: The sample's generator.

        Returns:
            The value.
        """
        raise ValueError(f"a {self.kind} has no draws")

    def points(self) -> tuple[float, ...]:
        """A grid's points (its values); () for a distribution."""
        return ()

    def to_dict(self) -> dict[str, Any]:
        """The distribution as plain data: the keys that apply (a grid: its values)."""
        d: dict[str, Any] = {"kind": self.kind}
        for k in ("low", "high", "mean", "std", "seed"):
            v = getattr(self, k, None)
            if v is not None:
                d[k] = v
        values = getattr(self, "values", None)
        if values:
            d["values"] = list(values)
        return d


class Uniform(Distribution):
    """``kind = "uniform"``: uniform on [low, high]."""

    kind: Literal["uniform"]
    low: Number = Field(description="the lower end")
    high: Number = Field(description="the upper end (>= low)")
    seed: SampleSeed | None = Field(default=None, description="the parameter's own random stream "
                                                      "(default: one derived from its path)")

    @model_validator(mode="after")
    def _ordered(self) -> Uniform:
        if self.low > self.high:
            fail(f"must be >= low = {self.low:g}, got {self.high:g}", key="high")
        return self

    def draw(self, rng: np.random.Generator) -> float:
        """One draw."""
        return float(rng.uniform(self.low, self.high))


class LogUniform(Uniform):
    """``kind = "log_uniform"``: exp of a uniform on [ln low, ln high] (0 < low <= high)."""

    kind: Literal["log_uniform"]  # type: ignore[assignment]

    @model_validator(mode="after")
    def _positive(self) -> LogUniform:
        if self.low <= 0:
            fail(f"a log-uniform distribution needs low > 0, got {self.low:g}", key="low")
        return self

    def draw(self, rng: np.random.Generator) -> float:
        """One draw."""
        return float(math.exp(rng.uniform(math.log(self.low), math.log(self.high))))


class Normal(Distribution):
    """``kind = "normal"``: normal, truncated to [low, high] when given (by rejection)."""

    kind: Literal["normal"]
    mean: Number = Field(description="the mean")
    std: PositiveNumber = Field(description="the standard deviation (> 0)")
    low: Number | None = Field(default=None, description="truncation: the lower end")
    high: Number | None = Field(default=None, description="truncation: the upper end (> low)")
    seed: SampleSeed | None = Field(default=None, description="the parameter's own random stream")

    @model_validator(mode="after")
    def _ordered(self) -> Normal:
        if self.low is not None and self.high is not None and self.low >= self.high:
            fail(f"must be > low = {self.low:g}, got {self.high:g}", key="high")
        return self

    def draw(self, rng: np.random.Generator) -> float:
        """One draw, by rejection from the truncation interval."""
        lo = -math.inf if self.low is None else self.low
        hi = math.inf if self.high is None else self.high
        for _ in range(10_000):
            x = float(rng.normal(self.mean, self.std))
            if lo <= x <= hi:
                return x
        raise CampaignError("parameters", f"the normal distribution (mean {self.mean:g}, std "
                            f"{self.std:g}) almost never falls in [{lo:g}, {hi:g}]")


def _grid_values(value: Any) -> tuple[float, ...]:
    if (not isinstance(value, (list, tuple)) or not value
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                       and math.isfinite(v) for v in value)):
        fail(f"expected a non-empty list of numbers, got {show(value)}")
    return tuple(float(v) for v in value)


class Grid(Distribution):
    """``kind = "grid"``: each value in turn.

    ``values = [...]``, or ``start, stop, num`` (an inclusive linspace); ``values`` holds the
    points either way.
    """

    is_grid: ClassVar[bool] = True
    kind: Literal["grid"]
    values: Annotated[tuple[float, ...] | None, BeforeValidator(_grid_values),
                      WithJsonSchema({"type": "array", "items": {"type": "number"},
                                      "minItems": 1})] = Field(
        default=None, description="the points (distinct), or give start, stop and num")
    start: Number | None = Field(default=None, description="the first point of a linspace")
    stop: Number | None = Field(default=None, description="the last point of a linspace")
    num: Annotated[int, Field(strict=True, ge=1)] | None = Field(
        default=None, description="the number of points of a linspace")

    @model_validator(mode="after")
    def _points(self) -> Grid:
        spaced = {k: getattr(self, k) for k in ("start", "stop", "num")}
        if self.values is not None:
            given = [k for k, v in spaced.items() if v is not None]
            if given:
                fail("a grid gives values or start, stop and num, not both", key=given[0])
            values = self.values
        else:
            missing = [k for k, v in spaced.items() if v is None]
            if missing:
                fail("missing required key (a grid needs values = [...], or start, stop and "
                     "num)", key=missing[0])
            assert self.start is not None and self.stop is not None and self.num is not None
            limit = max_runs()
            if self.num > limit:  # before linspace allocates it
                fail(f"a grid of {self.num:,} points is above the limit of {limit:,} runs of a "
                     f"campaign; use fewer points, or raise the limit with {MAX_RUNS_ENV}=N",
                     key="num")
            values = tuple(float(v) for v in np.linspace(self.start, self.stop, self.num))
        if len(set(values)) != len(values):
            fail("grid values must be distinct", key="values")
        return self if values is self.values else self.model_copy(update={"values": values})

    def points(self) -> tuple[float, ...]:
        """The grid's points."""
        return self.values or ()


DISTRIBUTIONS: dict[str, type[Distribution]] = {
    "uniform": Uniform, "normal": Normal, "log_uniform": LogUniform, "grid": Grid}
"""The distribution of each ``kind``."""

DISTRIBUTION_KINDS = tuple(DISTRIBUTIONS)


def _kind_message(kind: Any) -> str:
    return f"expected one of {', '.join(map(repr, DISTRIBUTION_KINDS))}, got {show(kind)}"


def distribution(data: Mapping[str, Any], *, key: str = "", source: str | None = None
                 ) -> Distribution:
    """A distribution table (``{ kind = "uniform", low = 0.7, high = 1.3 }``), checked.

    Args:
        data: The table.
        key: Its dotted key, for errors.
        source: The file, for errors.

    Returns:
        The :class:`Uniform`, :class:`Normal`, :class:`LogUniform` or :class:`Grid`.

    Raises:
        CampaignError: Naming the key of an unknown kind or key, a wrong type or range.
    """
    kind = data.get("kind")
    if not isinstance(kind, str) or kind not in DISTRIBUTIONS:
        raise CampaignError(f"{key}.kind" if key else "kind", _kind_message(kind), source)
    return validate(DISTRIBUTIONS[kind], dict(data), key=key, source=source, error=CampaignError)


# ====================================================================== [parameters]

_EXAMPLE = '{ kind = "uniform", low = 0.7, high = 1.3 }'


def _parameters(tree: Any, info: ValidationInfo) -> tuple[Parameter, ...]:
    """The parameters of a ``[parameters]`` table: nested tables down to distributions."""
    out: list[Parameter] = []

    def visit(table: Any, prefix: list[str], where: str) -> None:
        if not isinstance(table, dict):
            fail(f"expected a table of parameters, got {show(table)}", key=where or None)
        for key, val in table.items():
            segs = prefix + key.split(".")
            path = ".".join(segs)
            here = f"{where}.{key}" if where else key
            if not isinstance(val, dict):
                fail(f"expected a distribution table, e.g. {_EXAMPLE}, got {show(val)}",
                     key=here)
            if "kind" not in val:
                if not any(isinstance(v, dict) for v in val.values()):
                    fail(f"a distribution needs kind = one of {', '.join(DISTRIBUTION_KINDS)}, "
                         f"got {show(val)}", key=here)
                visit(val, segs, here)
                continue
            found = resolve(path)
            if found is None:
                fail(not_a_parameter(path), key=here)
            kind, bindings = found
            name = val["kind"]
            if not isinstance(name, str) or name not in DISTRIBUTIONS:
                fail(_kind_message(name), key=f"{here}.kind")
            dist = validate_nested(DISTRIBUTIONS[name], val, here, info)
            if kind.integer and isinstance(dist, Grid) and dist.values is not None \
                    and not all(v == round(v) for v in dist.values):
                fail("this parameter is an integer: grid values must be whole numbers",
                     key=f"{here}.values")
            if any(p.path == path for p in out):
                fail(f"parameter {path} given twice", key=here)
            out.append(Parameter(path, kind, MappingProxyType(bindings), dist))

    visit(tree, [], "")
    return tuple(out)


# (tuple[Any, ...]: pydantic would otherwise look into the Parameter dataclass)
Parameters = Annotated[tuple[Any, ...], PlainValidator(_parameters),
                       WithJsonSchema({"type": "object"})]
"""The ``[parameters]`` table as its parameters (its schema: :func:`campaign_schema`)."""


# ====================================================================== [run]


class RunOptions(ConfigModel):
    """``[run]``: options applied to every run.

    Attributes:
        duration: Simulated time [s], or None for the scenario's.
        engine: The scenario's ``[simulation] engine``, or None for the scenario's own.
        keep: Which runs keep their run folder: "failed", "all" or "none".
        keep_samples: Sample indices whose runs always keep their folder.
    """

    duration: Annotated[PositiveNumber | None, Doc(default="the scenario's")] = Field(
        default=None, description="simulated time of every run [s]")
    engine: Annotated[String | None, Doc(default="the scenario's")] = Field(
        default=None, description="written to the scenario's [simulation] engine (the "
                                  "scenario parser checks it)")
    keep: Literal["failed", "all", "none"] = Field(
        default="failed", description="which runs keep a full run folder in DIR/runs/: "
                                      "\"failed\" (a bound failed, the run diverged or "
                                      "raised), \"all\" or \"none\"")
    keep_samples: Annotated[tuple[SampleSeed, ...], Doc(type="list of integers >= 0")] = Field(
        default=(), description="sample indices whose runs always keep their folder")


# ====================================================================== the file


def _controllers(value: Any) -> tuple[str, ...]:
    if (not isinstance(value, (list, tuple)) or not value
            or not all(isinstance(c, str) for c in value)):
        fail(f"expected a non-empty list of controller names, got {show(value)}")
    if len(set(value)) != len(value):
        fail("a controller is listed twice")
    return tuple(value)


class CampaignFile(ConfigModel):
    """A campaign file: one scenario run many times with varied parameters (docs/campaigns.md).

    Its keys, types, defaults and rules; :class:`~mobman_pin.campaigns.spec.Campaign` is built
    from it with the base scenario loaded.
    """

    name: Annotated[String | None, Doc(default="the file's stem")] = Field(
        default=None, description="the campaign's name")
    description: String = Field(default="", description="free text")
    scenario: String = Field(
        description="the base scenario: a shipped name (paper, ur5, panda, tiago) or a path "
                    "ending in .toml, relative to the campaign file's folder (an absolute path "
                    "as given)")
    controllers: Annotated[tuple[str, ...] | None, BeforeValidator(_controllers),
                           WithJsonSchema({"type": "array", "items": {"type": "string"},
                                           "minItems": 1, "uniqueItems": True}),
                           Doc(type="list of strings", default="the scenario's")] = Field(
        default=None, description="the controllers to compare, each run on every sample: "
                                  "built-in names (controllers.CONTROLLERS), "
                                  "\"package.module:Class\", \"file.py:Class\" (relative to "
                                  "the campaign file's folder) or entry points")
    samples: Annotated[int | None, Field(strict=True, ge=1),
                       Doc(type="integer >= 1", default="1")] = Field(
        default=None, description="random draws per grid point; required when a parameter is "
                                  "a distribution; a campaign has at most 1,000,000 runs "
                                  f"(${MAX_RUNS_ENV} raises it)")
    seed: Annotated[SampleSeed, Doc(type="integer >= 0")] = Field(
        default=0, description="the campaign seed")
    run: RunOptions = Field(default_factory=RunOptions,
                            description="options applied to every run")
    parameters: Annotated[Parameters, Doc(type="table", default="{}")] = Field(
        default=(), description="what varies: nested tables that follow the scenario's keys "
                                "down to a distribution or a grid (the paths below)")
    bounds: TargetsTable = Field(
        default_factory=lambda: TargetsTable.model_validate({}),
        description="the acceptance bounds each run is judged by (default: ACCEPTANCE_BOUNDS, "
                    "docs/acceptance.md)")

    @property
    def grid_size(self) -> int:
        """G, the number of grid points (1 without grid parameters)."""
        return math.prod(len(p.distribution.points()) for p in self.parameters
                         if p.distribution.is_grid)

    @model_validator(mode="after")
    def _rules(self) -> CampaignFile:
        has_random = any(not p.distribution.is_grid for p in self.parameters)
        if has_random and self.samples is None:
            fail("missing: required when a parameter is a distribution", key="samples")
        samples = self.samples or 1
        n_controllers = len(self.controllers) if self.controllers else 1
        grid = self.grid_size
        n, limit = samples * grid * n_controllers, max_runs()
        if n > limit:
            fail(f"the campaign has {n:,} runs ({samples:,} samples x {grid:,} grid points x "
                 f"{n_controllers} controllers), above the limit of {limit:,} runs; split it "
                 f"into smaller campaigns (raising samples later adds samples to the same "
                 f"folder with --resume), or raise the limit with {MAX_RUNS_ENV}=N",
                 key="samples")
        if self.controllers:
            ids: dict[str, str] = {}
            for c in self.controllers:
                other = ids.setdefault(run_id(0, c), c)
                if other != c:
                    fail(f"{c!r} and {other!r} give the same run id ({run_id(0, c)}); rename "
                         f"one", key="controllers")
        if self.run.keep_samples and self.run.keep == "all":
            fail("has no effect: keep = \"all\" keeps every run's folder; drop keep_samples, "
                 "or give keep = \"failed\" or \"none\" (and these samples' runs besides)",
                 key="run.keep_samples")
        bad = [k for k in self.run.keep_samples if k >= samples * grid]
        if bad:
            fail(f"sample {bad[0]} does not exist (the campaign has samples 0.."
                 f"{samples * grid - 1})", key="run.keep_samples")
        return self


def parse_file(data: Any, source: str | None = None) -> CampaignFile:
    """Checks a campaign file's data (what tomllib read) against :class:`CampaignFile`.

    Args:
        data: The document.
        source: The file, for messages.

    Returns:
        The validated file.

    Raises:
        CampaignError: The first failure, naming its dotted key and the file.
    """
    return validate(CampaignFile, data, source=source, error=CampaignError,
                    context={"toml": True})


# ====================================================================== derived: the schema


def campaign_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of campaign files.

    From :class:`CampaignFile`, its distributions and the registered parameter kinds.

    Returns:
        The schema, JSON-ready: ``json.dumps(campaign_schema(), indent=2)`` is
        :data:`SCHEMA_FILE`'s text (with a newline at the end).
    """
    schema = json_schema(CampaignFile, "mobman-pin campaign file")
    defs = schema.setdefault("$defs", {})
    defs["Distribution"] = {"oneOf": [inline_schema(c) for c in DISTRIBUTIONS.values()]}
    props = schema["properties"]
    props["parameters"] = {**parameters_schema({"$ref": "#/$defs/Distribution"}),
                           "description": CampaignFile.model_fields["parameters"].description}
    return schema


def schema_text() -> str:
    """:func:`campaign_schema` as the text of :data:`SCHEMA_FILE`."""
    return json.dumps(campaign_schema(), indent=2, ensure_ascii=False) + "\n"
