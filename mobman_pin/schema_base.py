"""The base of the declarative file models (scenario, campaign): pydantic v2, errors as ours.

Every TOML file the package reads is described by a tree of :class:`ConfigModel` classes (a
pydantic ``BaseModel``: unknown keys refused, frozen, numbers strict so that a TOML boolean or
string is no number). :func:`validate` checks plain data (what tomllib returns) against such a
model and turns pydantic's ``ValidationError`` into one error of the package's own type
(:class:`~mobman_pin.exceptions.ScenarioError` by default) naming the full dotted TOML key
(``plant.true.motors.suply``), a did-you-mean for an unknown key, the known keys, and the file.

The field types shared by the models (:data:`Number`, :data:`PositiveNumber`, :data:`Integer`,
:data:`Bool`, :data:`Names`, ...) and :func:`fail` (a validator's error on a key, with the
package's message) are here; so is :func:`model_keys`, which lists every dotted key of a model
with its type, default and description (the generated docs and the key tests read it).

pydantic is imported by this module: import it only where a file is parsed (``mobman --help``
stays fast; tests/test_startup.py).
"""

from __future__ import annotations

import difflib
import math
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Annotated, Any, NamedTuple, NoReturn, TypeVar, Union

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    Strict,
    ValidationError,
    ValidationInfo,
    WithJsonSchema,
    model_validator,
)
from pydantic_core import PydanticCustomError, PydanticUndefined

from mobman_pin.exceptions import ScenarioError

__all__ = ["Bool", "ConfigModel", "Doc", "ErrorFactory", "Integer", "KeyInfo", "Names",
           "NonNegativeNumber", "Number", "Numbers", "PositiveNumber", "PositiveNumbers", "String",
           "Vector3", "fail", "file_validator", "inline_schema", "internal", "is_number",
           "json_schema", "model_keys", "numbers_value", "set_internal", "show", "toml_keys",
           "validate", "validate_nested", "vector3_value"]

M = TypeVar("M", bound=BaseModel)

ErrorFactory = Callable[[str, str, str | None], Exception]
"""Makes the error of a file: (dotted key, message, source) -> exception (:class:`ScenarioError`,
:class:`~mobman_pin.exceptions.CampaignError`)."""


class ConfigModel(BaseModel):
    """A table of a TOML file: unknown keys refused, frozen, arbitrary types allowed.

    Numbers are strict through the field types of this module (:data:`Number`: an int or a
    float, never a bool or a string). A field whose TOML key is no Python identifier names it
    with ``alias=``; fields can be given by name too (``populate_by_name``).
    """

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True,
                              arbitrary_types_allowed=True, validate_default=False,
                              hide_input_in_errors=False)

    def replace(self, **changes: Any) -> Any:
        """A copy with some fields changed (not validated again), as ``dataclasses.replace``."""
        return self.model_copy(update=changes)

    def __eq__(self, other: object) -> bool:
        # the fields and the extra keys; not the private caches (numpy tables)
        if type(other) is not type(self):
            return NotImplemented
        assert isinstance(other, BaseModel)
        return bool(self.__dict__ == other.__dict__
                    and self.__pydantic_extra__ == other.__pydantic_extra__)

    def __hash__(self) -> int:
        return hash((type(self), tuple(self.__dict__.values())))

    @model_validator(mode="before")
    @classmethod
    def _refuse_internal(cls, data: Any, info: ValidationInfo) -> Any:
        """A file may not set an internal field (one the parser fills in: a resolved path)."""
        if isinstance(data, dict) and info.context and info.context.get("toml"):
            if _PARSED in data:  # the model's own validator refused and set them
                return {k: v for k, v in data.items() if k != _PARSED}
            _refuse(cls, data)
        return data


_PARSED = "\0parsed"


def _refuse(cls: type[BaseModel], data: Mapping[str, Any]) -> None:
    for name, f in cls.model_fields.items():
        extra = f.json_schema_extra if isinstance(f.json_schema_extra, dict) else {}
        if extra.get("x-internal") and name in data:
            known = ", ".join(sorted(toml_keys(cls)))
            fail(f"unknown key; known keys: {known}", key=name)


def set_internal(cls: type[BaseModel], data: Mapping[str, Any], **values: Any) -> dict[str, Any]:
    """A model validator's data with internal fields set (refused first if the file sets them).

    Args:
        cls: The model.
        data: The table as read.
        **values: Internal field -> value.

    Returns:
        The data to validate.
    """
    _refuse(cls, data)
    return {**data, **values, _PARSED: True}


def file_validator(fn: Any) -> Any:
    """A ``mode="before"`` model validator of a file's table (``@file_validator @classmethod``).

    It runs ``fn(cls, data, info)`` when the data is a table (a dict) read from a file (the
    validation context's ``toml``); other data (a spec built in code) passes unchanged.
    """
    def run(cls: Any, data: Any, info: ValidationInfo) -> Any:
        if isinstance(data, dict) and info.context and info.context.get("toml"):
            return fn.__func__(cls, data, info)
        return data

    return model_validator(mode="before")(classmethod(run))  # type: ignore[arg-type]


def internal(default: Any = None, description: str = "") -> Any:
    """A field the parser fills in, not a key of the file (not in the JSON Schema, refused)."""
    return Field(default, description=description, json_schema_extra={"x-internal": True})


@dataclass(frozen=True)
class Doc:
    """Documentation-only metadata of a field (``Annotated[..., Doc(type=..., default=...)]``).

    Attributes:
        type: The type as the docs write it ("number > 0 [s]"), or "" to derive it.
        default: The default as the docs write it ("the file's stem"), or "" to derive it.
    """

    type: str = ""
    default: str = ""


def show(value: Any) -> str:
    """``repr(value)``, cut to 60 characters for error messages."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def fail(message: str, key: str | None = None) -> NoReturn:
    """Raises a validation error with the package's own message, from inside a validator.

    Args:
        message: The message, as the user reads it (without the key).
        key: A key of the table being validated that the error is on (a model validator's
            cross-field check names the key it refuses), or None for the table itself (a
            field validator: the field).

    Raises:
        PydanticCustomError: Always; :func:`validate` makes it the package's error.
    """
    raise PydanticCustomError("mobman", "{message}", {"message": message, "key": key})


# -- the shared field types -----------------------------------------------------------------------


def is_number(x: Any) -> bool:
    """Whether ``x`` is an int or a float (a TOML boolean is no number)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool)


Number = Annotated[float, Strict(), Field(allow_inf_nan=False)]
"""A finite number: a TOML integer or float (not a boolean, not a string)."""
PositiveNumber = Annotated[float, Strict(), Field(gt=0.0, allow_inf_nan=False)]
"""A finite number > 0."""
NonNegativeNumber = Annotated[float, Strict(), Field(ge=0.0, allow_inf_nan=False)]
"""A finite number >= 0."""
Integer = Annotated[int, Strict()]
"""An integer (not a boolean, not a float)."""
Bool = Annotated[bool, Strict()]
"""true or false."""
String = Annotated[str, Strict()]
"""A string."""


def vector3_value(value: Any) -> tuple[float, float, float]:
    """A list of 3 finite numbers as a tuple (a validator's error otherwise)."""
    if (not isinstance(value, (list, tuple)) or len(value) != 3
            or not all(is_number(x) and math.isfinite(x) for x in value)):
        fail(f"expected a list of 3 numbers, got {show(value)}")
    return (float(value[0]), float(value[1]), float(value[2]))


Vector3 = Annotated[tuple[float, float, float], BeforeValidator(vector3_value),
                    WithJsonSchema({"type": "array", "items": {"type": "number"},
                                    "minItems": 3, "maxItems": 3})]
"""A list of exactly 3 finite numbers (a tuple in the spec)."""


def numbers_value(value: Any, positive: bool = False) -> float | tuple[float, ...]:
    """One finite number or a non-empty list of them (> 0 with ``positive``), checked."""
    if isinstance(value, tuple):
        value = list(value)
    ok = is_number(value) or (isinstance(value, list) and len(value) > 0
                               and all(is_number(x) for x in value))
    if not ok:
        fail(f"expected a number or a list of numbers, got {show(value)}")
    vals = [value] if is_number(value) else value
    if not all(math.isfinite(x) and (x > 0 or not positive) for x in vals):
        fail(f"every value must be {'finite and > 0' if positive else 'finite'}, got {value!r}")
    return float(value) if is_number(value) else tuple(float(x) for x in value)


_NUMBERS_SCHEMA: dict[str, Any] = {"anyOf": [{"type": "number"}, {
    "type": "array", "items": {"type": "number"}, "minItems": 1}]}
_POS_NUMBERS_SCHEMA: dict[str, Any] = {"anyOf": [{"type": "number", "exclusiveMinimum": 0}, {
    "type": "array", "items": {"type": "number", "exclusiveMinimum": 0}, "minItems": 1}]}

Numbers = Annotated[float | tuple[float, ...], BeforeValidator(numbers_value),
                    WithJsonSchema(_NUMBERS_SCHEMA)]
"""One finite number, or a non-empty list of them (one per motor)."""
PositiveNumbers = Annotated[float | tuple[float, ...],
                            BeforeValidator(lambda v: numbers_value(v, positive=True)),
                            WithJsonSchema(_POS_NUMBERS_SCHEMA)]
"""One number > 0, or a non-empty list of them."""


def _names(value: Any) -> tuple[str, ...]:
    if not isinstance(value, (list, tuple)) or not all(isinstance(x, str) for x in value):
        fail(f"expected a list of joint names (strings), got {show(value)}")
    dup = sorted({x for x in value if value.count(x) > 1})
    if dup:
        fail(f"names listed twice: {', '.join(dup)}")
    return tuple(value)


Names = Annotated[tuple[str, ...], BeforeValidator(_names),
                  WithJsonSchema({"type": "array", "items": {"type": "string"},
                                  "uniqueItems": True})]
"""A list of distinct strings (joint names)."""

# -- pydantic errors -> the package's error -------------------------------------------------------


def _unwrap(tp: Any) -> Any:
    """The model class (or container) under Annotated / Optional / a union with one model."""
    while True:
        origin = typing.get_origin(tp)
        if origin is Annotated:
            tp = typing.get_args(tp)[0]
            continue
        if origin in (Union, types.UnionType):
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            models = [a for a in args if isinstance(a, type) and issubclass(a, BaseModel)]
            tp = models[0] if models else (args[0] if len(args) == 1 else tp)
            if len(args) == 1 or models:
                continue
        return tp


def _step(tp: Any, part: str | int) -> Any:
    """The type one key (or index) down from ``tp``, or None when it cannot be followed."""
    tp = _unwrap(tp)
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        for name, f in tp.model_fields.items():
            if part in (name, f.alias, f.validation_alias):
                return f.annotation
        return None
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (dict, Mapping):
        return args[1] if len(args) == 2 else None
    if origin in (tuple, list) and args:
        return args[0]
    return None


def _model_at(root: type[BaseModel], loc: Sequence[str | int]) -> type[BaseModel] | None:
    tp: Any = root
    for part in loc:
        tp = _step(tp, part)
        if tp is None:
            return None
    tp = _unwrap(tp)
    return tp if isinstance(tp, type) and issubclass(tp, BaseModel) else None


def toml_keys(model: type[BaseModel]) -> list[str]:
    """The TOML keys of a model's table (the aliases where given), in field order."""
    out = []
    for name, f in model.model_fields.items():
        if f.exclude or (f.json_schema_extra is not None and isinstance(f.json_schema_extra, dict)
                         and f.json_schema_extra.get("x-internal")):
            continue
        out.append(f.alias or name)
    return out


def _dotted(prefix: str, loc: Sequence[str | int]) -> str:
    out = prefix
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out = f"{out}.{part}" if out else str(part)
    return out or "<top level>"


_EXPECTED = {"float_type": "a number", "float_parsing": "a number", "int_type": "an integer",
             "int_parsing": "an integer", "int_from_float": "an integer", "bool_type": "true or false",
             "bool_parsing": "true or false", "string_type": "a string", "dict_type": "a table",
             "model_type": "a table", "model_attributes_type": "a table", "mapping_type": "a table",
             "tuple_type": "a list", "list_type": "a list"}
_OPS = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<", "less_than_equal": "<="}


def _message(err: Mapping[str, Any], root: type[BaseModel], loc: list[str | int]) -> tuple[
        list[str | int], str]:
    """(the loc of the key the error is on, the message) for one pydantic error."""
    kind = err["type"]
    value = err.get("input")
    ctx = err.get("ctx") or {}
    if kind == "mobman":
        key = ctx.get("key")
        return (loc + [key] if key else loc), str(ctx.get("message", err["msg"]))
    if kind == "extra_forbidden":
        model = _model_at(root, loc[:-1])
        known = toml_keys(model) if model is not None else []
        name = str(loc[-1])
        near = difflib.get_close_matches(name, known, n=3, cutoff=0.6)
        hint = f"; did you mean {', '.join(map(repr, near))}?" if near else ""
        listed = f"; known keys: {', '.join(sorted(known))}" if known else ""
        return loc, f"unknown key{hint}{listed}"
    if kind == "missing":
        parent = err.get("input")
        hint = ""
        if isinstance(parent, Mapping) and loc:
            model = _model_at(root, loc[:-1])
            fields = set(toml_keys(model)) if model is not None else set()
            near = difflib.get_close_matches(str(loc[-1]), [k for k in parent if k not in fields],
                                             n=3, cutoff=0.6)
            if near:
                hint = (f"; the table has the unknown key {', '.join(map(repr, near))}: a typo "
                        f"of {loc[-1]!r}?")
        return loc, f"missing required key{hint}"
    if kind in _EXPECTED:
        return loc, f"expected {_EXPECTED[kind]}, got {show(value)}"
    if kind == "finite_number":
        return loc, f"expected a finite number, got {value!r}"
    if kind in _OPS:
        bound = next(iter(ctx.values()))
        what = "a number" if isinstance(bound, float) else "an integer"
        return loc, f"expected {what} {_OPS[kind]} {bound:g}, got {value!r}"
    if kind == "literal_error":
        expected = str(ctx.get("expected", "")).replace(" or ", ", ")
        return loc, f"expected one of {expected}, got {show(value)}"
    if kind in ("too_short", "too_long"):
        return loc, f"expected {err['msg'].lower().removeprefix('list should have ')}, got " \
                    f"{show(value)}"
    if kind == "value_error":
        return loc, str(err["msg"]).removeprefix("Value error, ")
    if kind == "assertion_error":
        return loc, str(err["msg"]).removeprefix("Assertion failed, ")
    return loc, str(err["msg"])


def validate(model_cls: type[M], data: Any, *, key: str = "", source: str | None = None,
             context: Mapping[str, Any] | None = None,
             error: ErrorFactory = ScenarioError) -> M:
    """Checks plain data against a model, the first failure raised as the package's error.

    Args:
        model_cls: The model of the table.
        data: The table's content (a dict from tomllib).
        key: The table's dotted key in its file ("" for the top level, "plant.true").
        source: The file, for messages (and for the validators, in the context as ``source``).
        context: More of the validation context (read by validators as ``info.context``).
        error: Makes the error (:class:`ScenarioError` by default).

    Returns:
        The validated, frozen model.

    Raises:
        ScenarioError: (or ``error``'s type) naming the full dotted key of the first failure
            and the file: an unknown key (with a did-you-mean and the known keys), a missing
            key, a value of the wrong type or out of range, or a validator's refusal.
    """
    ctx = {"source": source, **(context or {})}
    try:
        return model_cls.model_validate(data, context=ctx)
    except ValidationError as e:
        errs = e.errors(include_url=False)
        first = _first(errs)
        loc, message = _message(first, model_cls, [p for p in first["loc"]])
        raise error(_dotted(key, loc), message, source) from None


def _no_null(node: Any) -> Any:
    """The schema without the ``null`` branches of optional fields (TOML has no null)."""
    if isinstance(node, dict):
        out = {k: _no_null(v) for k, v in node.items()}
        props = out.get("properties")
        if isinstance(props, dict):
            out["properties"] = {k: v for k, v in props.items()
                                 if not (isinstance(v, dict) and v.get("x-internal"))}
        any_of = out.get("anyOf")
        if isinstance(any_of, list):
            rest = [x for x in any_of if x != {"type": "null"}]
            if len(rest) != len(any_of):
                out.pop("anyOf")
                if len(rest) == 1:
                    out = {**rest[0], **out}
                else:
                    out["anyOf"] = rest
        if out.get("default", 0) is None:
            out.pop("default")
        return out
    if isinstance(node, list):
        return [_no_null(x) for x in node]
    return node


def json_schema(model: type[BaseModel], title: str, schema_id: str | None = None
                ) -> dict[str, Any]:
    """The JSON Schema of a file's model, keys by their TOML names, without null branches.

    Args:
        model: The file's model.
        title: The schema's title.
        schema_id: Its ``$id`` (a URL), or None.

    Returns:
        The schema (draft 2020-12), JSON-ready.
    """
    schema = _no_null(model.model_json_schema(by_alias=True, mode="validation"))
    head: dict[str, Any] = {"$schema": "https://json-schema.org/draft/2020-12/schema"}
    if schema_id:
        head["$id"] = schema_id
    head["title"] = title
    return {**head, **{k: v for k, v in schema.items() if k != "title"}}


def validate_nested(model_cls: type[M], data: Any, key: str, info: ValidationInfo) -> M:
    """Validates a sub-table from inside a validator, its errors on ``key``'s dotted keys.

    Args:
        model_cls: The sub-table's model.
        data: Its content.
        key: Its key, relative to the table being validated ("auto", "force").
        info: The validator's info (its context is passed on).

    Returns:
        The validated sub-table.

    Raises:
        PydanticCustomError: (by :func:`fail`) the first failure, on its dotted key.
    """
    try:
        return model_cls.model_validate(data, context=info.context)
    except ValidationError as e:
        first = _first(e.errors(include_url=False))
        loc, message = _message(first, model_cls, list(first["loc"]))
        fail(message, key=_dotted(key, loc) if (key or loc) else None)


def inline_schema(model: type[BaseModel]) -> dict[str, Any]:
    """A model's JSON Schema with its ``$defs`` inlined (for ``WithJsonSchema``)."""
    schema = model.model_json_schema(by_alias=True)
    defs = schema.pop("$defs", {})

    def sub(node: Any) -> Any:
        if isinstance(node, dict):
            ref = node.get("$ref")
            if isinstance(ref, str) and ref.startswith("#/$defs/"):
                return sub(defs[ref.removeprefix("#/$defs/")])
            return {k: sub(v) for k, v in node.items()}
        if isinstance(node, list):
            return [sub(x) for x in node]
        return node

    out: dict[str, Any] = _no_null(sub(schema))
    return out


def _first(errs: Sequence[Any]) -> Any:
    """The error to report: the first, but a table's own error before its unknown keys."""
    for e in errs:
        if e["type"] != "extra_forbidden":
            return e
    return errs[0]


# -- every key of a model, for the docs and the key tests ----------------------------------------


class KeyInfo(NamedTuple):
    """One key of a file's model.

    Attributes:
        table: The dotted table it is in ("" for the top level; ``<coordinate>``, ``<plant>``,
            ``[]`` stand for a name or a list entry), e.g. ``plant.<plant>.motors``.
        key: The key in its table.
        type: The type, as the docs write it (with units in brackets).
        default: The default ("required" for a key that must be given).
        description: What it means.
    """

    table: str
    key: str
    type: str
    default: str
    description: str

    @property
    def dotted(self) -> str:
        """``table.key``."""
        return f"{self.table}.{self.key}" if self.table else self.key


def _doc(f: Any) -> Doc:
    for m in f.metadata:
        if isinstance(m, Doc):
            return m
    return Doc()


def _range(metadata: Sequence[Any]) -> str:
    for c in (c for m in metadata for c in getattr(m, "metadata", [m])):
        for attr, op in (("gt", ">"), ("ge", ">=")):
            if getattr(c, attr, None) is not None:
                return f" {op} {getattr(c, attr):g}"
    return ""


def _type_name(tp: Any, metadata: Sequence[Any] = ()) -> str:
    if typing.get_origin(tp) is Annotated:
        tp, *more = typing.get_args(tp)
        metadata = [*metadata, *more]
    origin = typing.get_origin(tp)
    if tp is bool:
        return "bool"
    if tp is int:
        return "integer"
    if tp is float:
        return "number" + _range(metadata)
    if tp == float | tuple[float, ...]:
        return "number or list" + _range(metadata)
    if tp is str:
        return "string"
    if origin is typing.Literal:
        return " | ".join(f'"{a}"' for a in typing.get_args(tp))
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return "table"
    if origin in (Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return " or ".join(_type_name(a) for a in args)
    if origin in (dict, Mapping):
        return f"table string -> {_type_name(typing.get_args(tp)[1])}"
    if origin in (tuple, list):
        targs = typing.get_args(tp)
        if origin is tuple and targs and targs[-1] is not Ellipsis:
            return f"{len(targs)} numbers" if all(a is float for a in targs) else "list"
        return f"list of {_type_name(targs[0])}"
    return getattr(tp, "__name__", str(tp))


def _default_text(f: Any) -> str:
    if f.is_required():
        return "required"
    d = f.default
    if d is PydanticUndefined:
        d = f.default_factory() if f.default_factory is not None else None
    if d is None:
        return "none"
    if isinstance(d, bool):
        return "true" if d else "false"
    if isinstance(d, str):
        return f'"{d}"'
    if isinstance(d, float):
        return f"{d:g}"
    if isinstance(d, (tuple, list)):
        return "[" + ", ".join(_default_text_value(x) for x in d) + "]"
    if isinstance(d, Mapping) or (isinstance(d, BaseModel) and not d.model_fields_set):
        return "{}"
    return str(d)


def _default_text_value(x: Any) -> str:
    return f"{x:g}" if isinstance(x, float) else repr(x)


def model_keys(model: type[BaseModel], table: str = "",
               names: Mapping[type[BaseModel], str] | None = None) -> list[KeyInfo]:
    """Every key of a model and of its sub-tables, in field order, tables after their keys.

    A field documented as a table of its own (a sub-model) is listed as a key of its table and
    its keys under its dotted name. A mapping of name -> sub-model (the coordinates of
    [trajectory]) is listed under ``<name>`` placeholders given by ``names`` (model -> the
    placeholder, e.g. ``"<coordinate>"``); a list of sub-models under ``key[]``.

    Args:
        model: The model.
        table: Its dotted table name.
        names: Placeholder per model class for the name keys of a mapping.

    Returns:
        The keys.
    """
    names = names or {}
    out: list[KeyInfo] = []
    subs: list[tuple[type[BaseModel], str]] = []
    for name, f in model.model_fields.items():
        extra = f.json_schema_extra if isinstance(f.json_schema_extra, dict) else {}
        if f.exclude or extra.get("x-internal"):
            continue
        key = f.alias or name
        doc = _doc(f)
        out.append(KeyInfo(table, key, doc.type or _type_name(f.annotation, f.metadata),
                           doc.default or _default_text(f), f.description or ""))
        sub_table = f"{table}.{key}" if table else key
        tp = _unwrap(f.annotation)
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            subs.append((tp, sub_table))
        origin = typing.get_origin(tp)
        args = typing.get_args(tp)
        if args:
            inner = _unwrap(args[0] if origin in (tuple, list) else args[-1])
            if isinstance(inner, type) and issubclass(inner, BaseModel):
                if origin in (tuple, list):
                    subs.append((inner, sub_table + "[]"))
                else:
                    subs.append((inner, f"{sub_table}.{names.get(inner, '<name>')}"))
    for sub, sub_table in subs:
        out.extend(model_keys(sub, sub_table, names))
    return out
