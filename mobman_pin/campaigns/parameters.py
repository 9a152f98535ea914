"""The parameters a campaign can vary: a registry of scenario path patterns, one place for each.

Each :class:`ParameterKind` of :data:`PARAMETER_KINDS` is a dotted scenario path with
``{placeholders}`` (``plant.{plant}.motors.{field}``), what it is, its unit and how a value is
applied to the scenario's TOML (by default: set at its path). Everything else about the
parameters is derived from this registry: the check of a campaign's ``[parameters]`` table
(:func:`resolve`, called by :mod:`mobman_pin.campaigns.model`), the ``[parameters]`` part of the
campaign's JSON Schema (:func:`parameters_schema`) and the table of docs/campaigns.md
(tools/docs_models.py). New kinds are added with :func:`register_parameter`.

The fields a kind accepts (a motor's, a sensor model's, a desired signal's ...) and their
units are read from the scenario's model (:func:`_numbers_of`), the one place of the scenario's
keys; the distributions are validated by :mod:`mobman_pin.campaigns.model`.
"""

from __future__ import annotations

import types
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from mobman_pin.exceptions import CampaignError

if TYPE_CHECKING:
    from mobman_pin.campaigns.model import Distribution

__all__ = ["PARAMETER_KINDS", "Applier", "Parameter", "ParameterKind", "parameters_schema",
           "register_parameter", "resolve", "set_at_path", "unregister_parameter"]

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


def _numbers_of(model: Any, skip: Sequence[str] = ()) -> dict[str, str]:
    """The number keys of a scenario table's model -> their units (its descriptions' [unit]).

    The scenario model is the one place of its keys: the fields a parameter kind accepts, and
    their units, are read from it, not listed again here.
    """
    import re
    import typing

    def numeric(tp: Any) -> bool:
        if tp is float:
            return True
        if typing.get_origin(tp) is typing.Annotated:
            return numeric(typing.get_args(tp)[0])
        return typing.get_origin(tp) in (typing.Union, types.UnionType) and any(
            numeric(a) for a in typing.get_args(tp))

    out: dict[str, str] = {}
    for name, f in model.model_fields.items():
        if name not in skip and numeric(f.annotation):
            unit = re.search(r"\[([^\]]+)\]", f.description or "")
            out[name] = unit.group(1) if unit else "-"
    return out


def _scenario_fields() -> dict[str, dict[str, str]]:
    """The number keys (with units) of the scenario tables the parameter kinds reach into."""
    from mobman_pin.plant import sensors
    from mobman_pin.plant.contact import FrictionSpec
    from mobman_pin.scenarios.signals import DisturbanceTerm, ForceProfile, SignalSpec
    from mobman_pin.scenarios.specs import MotorScale, MotorSpec

    return {
        # supply sizes the drives (a sizing input, not a motor parameter of the plant)
        "motors": _numbers_of(MotorSpec, skip=("supply",)), "scale": _numbers_of(MotorScale),
        "disturbance": _numbers_of(DisturbanceTerm), "force": _numbers_of(ForceProfile),
        "trajectory": _numbers_of(SignalSpec), "friction": _numbers_of(FrictionSpec),
        # delay and counts_per_rev are integers: kinds of their own
        "encoders": _numbers_of(sensors.EncoderSpec), "velocity": _numbers_of(
            sensors.VelocitySensorSpec), "force_sensor": _numbers_of(sensors.ForceSensorSpec),
        "current": _numbers_of(sensors.CurrentSensorSpec),
    }


_FIELDS = _scenario_fields()
_PLANT = {"plant": ("true", "nominal")}
_SENSORS = ("encoders", "velocity", "force", "current")


def _fields(table: str) -> Mapping[str, tuple[str, ...]]:
    return {"field": tuple(_FIELDS[table])}


#: The registered parameter kinds, matched in order. Add kinds with :func:`register_parameter`.
PARAMETER_KINDS: list[ParameterKind] = [
    ParameterKind("plant.{plant}.mass_scale", "every link mass x this", "-", set_at_path, _PLANT),
    ParameterKind("plant.{plant}.inertia_scale", "every link rotational inertia x this", "-",
                  set_at_path, _PLANT),
    ParameterKind("plant.{plant}.link_mass_scale.{joint}",
                  "the mass of the body this joint moves x this (after mass_scale; the paper's "
                  "base: base_theta)", "-", set_at_path, _PLANT),
    ParameterKind("plant.{plant}.link_inertia_scale.{joint}",
                  "the rotational inertia of the body this joint moves x this (after "
                  "inertia_scale)", "-", set_at_path, _PLANT),
    ParameterKind("plant.{plant}.motors.{field}", "a motor parameter of every motor", "",
                  set_at_path, {**_PLANT, **_fields("motors")}, field_units=_FIELDS["motors"]),
    ParameterKind("plant.{plant}.motors.scale", "a factor on L_a, R_a, K_e and K_N (replaces "
                  "the scenario's scale)", "-", set_at_path, _PLANT),
    ParameterKind("plant.{plant}.motors.scale.{field}", "a factor on one motor parameter; a "
                  "scenario's single scale = 0.8 is expanded first, so the others keep 0.8",
                  "-", _set_motor_scale_field, {**_PLANT, **_fields("scale")}),
    ParameterKind("disturbance.{field}", "a field of every disturbance force", "",
                  _set_every_disturbance, _fields("disturbance"),
                  field_units=_FIELDS["disturbance"]),
    ParameterKind("disturbance.forces.{index}.{field}", "a field of one disturbance force "
                  "(0-based)", "", _set_disturbance_term, _fields("disturbance"),
                  field_units=_FIELDS["disturbance"]),
    ParameterKind("initial.position.{joint}", "an initial joint value", "m or rad",
                  set_at_path),
    ParameterKind("initial.velocity.{joint}", "an initial motion-coordinate velocity",
                  "m/s or rad/s", set_at_path),
    ParameterKind("initial.offset.{joint}", "added to the scenario's initial.position value "
                  "(which must be given)", "m or rad", _add_initial_offset),
    ParameterKind("force.{field}", "a field of the desired contact force", "", set_at_path,
                  _fields("force"), field_units=_FIELDS["force"]),
    ParameterKind("contact.offset", "the surface height: the plane n . p = offset (n as "
                  "written in the scenario)", "m", set_at_path),
    ParameterKind("trajectory.{joint}.{field}", "a field of a desired signal", "", set_at_path,
                  _fields("trajectory"), field_units=_FIELDS["trajectory"]),
    ParameterKind("controller.gains.{gain}", "a controller gain (a list gain gets the value in "
                  "every entry)", "-", _set_gain),
    # the sensor models (docs/realism.md, mobman_pin/plant/sensors.py): the scenario's
    # [sensors.<sensor>] table is created when missing
    ParameterKind("sensors.{sensor}.delay", "a sensor's transport delay (an integer)",
                  "control periods", set_at_path, {"sensor": _SENSORS}, integer=True),
    ParameterKind("sensors.encoders.counts_per_rev", "encoder counts per revolution, a whole "
                  "number (grid values must be whole, draws are rounded)", "-", set_at_path,
                  integer=True),
    ParameterKind("sensors.encoders.{field}", "an encoder model's value", "", set_at_path,
                  _fields("encoders"), field_units=_FIELDS["encoders"]),
    ParameterKind("sensors.velocity.{field}", "a velocity sensor model's value", "",
                  set_at_path, _fields("velocity"), field_units=_FIELDS["velocity"]),
    ParameterKind("sensors.force.{field}", "the force sensor model's value", "", set_at_path,
                  _fields("force_sensor"), field_units=_FIELDS["force_sensor"]),
    ParameterKind("sensors.current.{field}", "a current sensor model's value", "",
                  set_at_path, _fields("current"), field_units=_FIELDS["current"]),
    ParameterKind("contact.friction.{field}", "contact friction (v_eps: the tanh "
                  "regularization)", "", set_at_path, _fields("friction"),
                  field_units=_FIELDS["friction"]),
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


def resolve(path: str) -> tuple[ParameterKind, dict[str, str]] | None:
    """The registered kind a scenario path is of, with its placeholders' bindings.

    Args:
        path: A dotted scenario path (``plant.true.mass_scale``).

    Returns:
        (kind, bindings) of the first kind of :data:`PARAMETER_KINDS` that matches, or None.
    """
    for kind in PARAMETER_KINDS:
        b = kind.match(path)
        if b is not None:
            return kind, b
    return None


def not_a_parameter(path: str) -> str:
    """The message for a path no registered kind matches: a did-you-mean and the patterns.

    The did-you-mean replaces the first segment of the path that no pattern has there by a
    close name (a typo, or a prefix: ``mass`` for ``mass_scale``).
    """
    import difflib

    segs, node, hint = path.split("."), _trie(), ""
    for i, seg in enumerate(segs):
        if seg in node:
            node = node[seg]
            continue
        if "#" in node and seg.isdigit():
            node = node["#"]
            continue
        if "*" in node:
            node = node["*"]
            continue
        names = [k for k in node if isinstance(k, str) and k not in ("*", "#")]
        near = [k for k in names if k.startswith(seg) or seg.startswith(k)] or \
            difflib.get_close_matches(seg, names, n=1, cutoff=0.75)
        if near:
            hint = f" (did you mean {'.'.join([*segs[:i], near[0], *segs[i + 1:]])}?)"
        break
    known = "; ".join(k.pattern for k in PARAMETER_KINDS)
    return f"not a parameter that can be varied{hint}; the parameters are: {known}"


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
            x = d.points()[grid_index]
        else:
            own = getattr(d, "seed", None)
            key = (1, own, sample) if own is not None else (
                0, zlib.crc32(self.path.encode()), sample)
            rng = np.random.default_rng(np.random.SeedSequence(campaign_seed, spawn_key=key))
            x = d.draw(rng)
        return float(round(x)) if self.kind.integer else x



# ====================================================================== derived: the schema


def _trie() -> dict[str, Any]:
    """The registered patterns as a tree: segment -> subtree.

    ``"*"``: any name, ``"#"``: an index; the key ``None`` holds the kind of a pattern that
    ends there (a distribution).
    """
    root: dict[Any, Any] = {}
    for kind in PARAMETER_KINDS:
        nodes = [root]
        for p in kind.pattern.split("."):
            if p.startswith("{") and p.endswith("}"):
                name = p[1:-1]
                keys = list(kind.choices.get(name, ())) or ["#" if name == "index" else "*"]
            else:
                keys = [p]
            nodes = [n.setdefault(k, {}) for n in nodes for k in keys]
        for n in nodes:
            n[None] = kind
    return root


def _merge(a: dict[Any, Any], b: dict[Any, Any]) -> dict[Any, Any]:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if k in out and k is not None else out.get(k, v)
    return out


_DOTTED = r"^[^.]+(\.[^.]+)+$"


def _node_schema(node: dict[Any, Any], leaf: dict[str, Any], key: str = "") -> dict[str, Any]:
    table: dict[str, Any] = {"type": "object"}
    star, index = node.get("*"), node.get("#")
    props = {k: _node_schema(_merge(v, star) if star else v, leaf, k)
             for k, v in node.items() if k not in (None, "*", "#")}
    if props:
        table["properties"] = props
    # a quoted dotted key ("plant.true.mass_scale" = {...}) names a path below
    pattern: dict[str, Any] = {_DOTTED: {"type": "object"}}
    if index is not None:
        pattern[r"^[0-9]+$"] = _node_schema(index, leaf)
    table["patternProperties"] = pattern
    table["additionalProperties"] = _node_schema(star, leaf) if star is not None else False
    kind = node.get(None)
    if kind is None:
        return table
    unit = kind.field_units.get(key, kind.unit) or "-"
    this = {**leaf, "description": f"{kind.description} [{unit}]"}
    return {"anyOf": [this, table]} if len(node) > 1 else this


def parameters_schema(distribution: dict[str, Any]) -> dict[str, Any]:
    """The JSON Schema of a campaign's ``[parameters]`` table, from :data:`PARAMETER_KINDS`.

    Args:
        distribution: The schema of one distribution (a ``$ref`` to it).

    Returns:
        A schema whose nested tables follow the registered patterns (a placeholder with
        choices: those names; ``{index}``: digits; any other placeholder: any name), each
        pattern's end a distribution.
    """
    return _node_schema(_trie(), distribution)
