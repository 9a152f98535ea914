"""The model of a ``[targets]`` (scenario) or ``[bounds]`` (campaign) table of bounds.

A table of bound name -> :class:`BoundTable` plus ``use_defaults``; :meth:`TargetsTable.bounds`
gives the bounds a run is judged by (:class:`~mobman_pin.results.bounds.Bound`): the acceptance
bounds (unless ``use_defaults = false``) with the table's overrides, then its new bounds.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Literal

from pydantic import ConfigDict, Field, model_validator

from mobman_pin.results.bounds import DEFAULT_BOUNDS, Bound
from mobman_pin.results.metrics import METRICS, STATS
from mobman_pin.schema_base import Bool, ConfigModel, Doc, NonNegativeNumber, PositiveNumber, fail

__all__ = ["BoundTable", "TargetsTable"]

if TYPE_CHECKING:  # the names, for the type checker
    Metric = str
    Stat = str
else:  # for the model: one of the metrics, one of the statistics
    Metric = Literal[tuple(METRICS)]
    Stat = Literal[STATS]


class BoundTable(ConfigModel):
    """[targets.<bound>]: a bound; a default's name overrides it key by key."""

    metric: Annotated[Metric | None, Doc(type="string", default="required (new bound)")] = Field(
        None, description="what is measured (mobman_pin/results/bounds.py)")
    limit: Annotated[PositiveNumber | None, Doc(default="required (new bound)")] = Field(
        None, description="the statistic must stay below it")
    after: Annotated[NonNegativeNumber | None, Doc(default="0")] = Field(
        None, description="the window's start [s]")
    stat: Annotated[Stat | None, Doc(type='"max" | "final" | "rms"', default='"max"')] = Field(
        None, description="the statistic over the window")
    enabled: Bool = Field(True, description="false drops the bound")


class TargetsTable(ConfigModel):
    """[targets]: the bounds the run is judged by; bound name -> :class:`BoundTable`."""

    model_config = ConfigDict(extra="allow")
    __pydantic_extra__: dict[str, BoundTable] = Field(init=False)

    use_defaults: Bool = Field(True, description="keep the default bounds not overridden here")

    @model_validator(mode="after")
    def _new_bounds(self) -> TargetsTable:
        defaults = {b.name for b in DEFAULT_BOUNDS}
        for name, b in (self.__pydantic_extra__ or {}).items():
            if not b.enabled:
                if name not in defaults:
                    fail(f"drops a default bound, and {name!r} is none (they are "
                         f"{', '.join(sorted(defaults))}): drop the table", key=f"{name}.enabled")
                for k in ("metric", "limit", "after", "stat"):
                    if getattr(b, k) is not None:
                        fail("the bound is dropped (enabled = false): drop the key, or "
                             "enabled = false", key=f"{name}.{k}")
            elif name not in defaults:
                for k in ("metric", "limit"):
                    if getattr(b, k) is None:
                        fail("missing required key", key=f"{name}.{k}")
        return self

    def bounds(self) -> tuple[Bound, ...]:
        """The enabled bounds, in order.

        The defaults (unless ``use_defaults = false``) with the table's overrides (a changed
        default loses its reason), then the new bounds.
        """
        defaults = {b.name: b for b in DEFAULT_BOUNDS}
        out: dict[str, Bound | None] = dict(defaults) if self.use_defaults else {}
        for name, b in (self.__pydantic_extra__ or {}).items():
            base = defaults.get(name)
            metric = b.metric or (base.metric if base else "")
            limit = b.limit if b.limit is not None else (base.limit if base else 0.0)
            after = b.after if b.after is not None else (base.after if base else 0.0)
            stat = b.stat or (base.stat if base else "max")
            same = base is not None and (metric, limit, after, stat) == (
                base.metric, base.limit, base.after, base.stat)
            out[name] = Bound(name, metric, limit, after, stat,
                              base.reason if same and base else "") if b.enabled else None
        return tuple(b for b in out.values() if b is not None)


