"""What the scenario model derives: its key list and the JSON Schema.

Everything here is derived from the model (:class:`~mobman_pin.scenarios.specs.Scenario` and
its sections): :func:`scenario_keys` lists every dotted key with its type, default and meaning
(tools/docs_models.py writes docs/scenarios.md from it); :func:`scenario_json_schema` is the JSON
Schema shipped as ``mobman_pin/scenarios/scenario.schema.json`` (``mobman schema`` prints it).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mobman_pin.schema_base import KeyInfo, json_schema, model_keys

__all__ = ["SCHEMA_FILE", "SCHEMA_URL", "scenario_json_schema", "scenario_keys", "schema_text"]

SCHEMA_FILE = Path(__file__).with_name("scenario.schema.json")
"""The shipped JSON Schema of scenario files (in the installed package)."""

SCHEMA_URL = ("https://raw.githubusercontent.com/mobman-pin/mobman-pin/main/mobman_pin/"
              "scenarios/scenario.schema.json")
"""The schema's ``$id``: where the repository holds it."""


def scenario_keys() -> list[KeyInfo]:
    """Every key of a scenario file, table by table, from the model.

    Tables keyed by a name are written with a placeholder: ``trajectory.<coordinate>``,
    ``plant.<plant>`` (true and nominal have the same keys), ``targets.<bound>``; a list of
    tables as ``disturbance.forces[]``.

    Returns:
        The keys (:class:`~mobman_pin.schema_base.KeyInfo`), in the model's order.
    """
    from mobman_pin.results.bounds_model import BoundTable, TargetsTable
    from mobman_pin.scenarios.signals import SignalSpec
    from mobman_pin.scenarios.specs import AutoGains, MotorScale, Scenario

    keys = model_keys(Scenario, names={SignalSpec: "<coordinate>"})
    out: list[KeyInfo] = []
    later: list[KeyInfo] = []
    for k in keys:
        if k.table.startswith("plant.nominal") or (k.table == "plant" and k.key == "nominal"):
            continue
        table = k.table.replace("plant.true", "plant.<plant>")
        if k.table == "plant" and k.key == "true":
            k = k._replace(key="<plant>", description="true: the simulated robot; nominal: the "
                                                      "controller's model (same keys; every "
                                                      "motor value not given is the true one)")
        out.append(k._replace(table=table))
        if k.table == "controller" and k.key == "auto":
            out.extend(model_keys(AutoGains, "controller.auto"))
        if k.table == "plant.true.motors" and k.key == "scale":
            out.extend(model_keys(MotorScale, "plant.<plant>.motors.scale"))
        if k.table == "" and k.key == "targets":
            later.extend(model_keys(TargetsTable, "targets"))
            later.append(KeyInfo("targets", "<bound>", "table", "the default bounds",
                                 "a bound: a default's name overrides it key by key; a new "
                                 "name needs metric and limit"))
            later.extend(model_keys(BoundTable, "targets.<bound>"))
        if k.table == "" and k.key == "trajectory":
            later.append(KeyInfo("trajectory", "<coordinate>", "table", "hold the start value",
                                 "the desired signal of one coordinate. Without [coordinates] "
                                 "any coordinate may be named (the partition is then chosen "
                                 "with it moving); a motion coordinate left out holds its "
                                 "start value"))
            later.extend(model_keys(SignalSpec, "trajectory.<coordinate>"))
    return out + later


def scenario_json_schema() -> dict[str, Any]:
    """The JSON Schema of scenario files (draft 2020-12), from the model, TOML key names.

    The model's ``plant`` table holds ``true`` and ``nominal``; fields the parser fills in
    (resolved paths, the file's text) are left out.

    Returns:
        The schema, JSON-ready.
    """
    from mobman_pin.scenarios.specs import Scenario

    return json_schema(Scenario, "mobman-pin scenario file", SCHEMA_URL)


def schema_text() -> str:
    """The JSON Schema as the shipped file holds it (sorted keys, two-space indent)."""
    return json.dumps(scenario_json_schema(), indent=2, sort_keys=True, ensure_ascii=False) + "\n"
