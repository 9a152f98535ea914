"""``@record``: :func:`dataclasses.dataclass` that is quicker to define.

On Python 3.11 ``dataclass`` compiles every method it writes (``__init__``, ``__repr__``,
``__eq__``, ``__hash__``, and for a frozen class ``__setattr__`` and ``__delattr__``) from
generated source, ~0.2-0.3 ms each on the 2-core machine here: the ~30 dataclasses that
``mobman simulate`` imports took ~35 ms of its 0.6 s. ``record`` has ``dataclass`` write only
``__init__`` (and a frozen class's attribute guards) and gives the class ``__repr__``,
``__eq__`` and ``__hash__`` shared by every record, which compute what the generated ones do
from the class's fields:

* ``__repr__``: ``Name(a=..., b=...)`` over the fields with ``repr=True``, ``...`` for a
  recursive reference (as dataclasses' ``recursive_repr``);
* ``__eq__``: the tuples of the fields with ``compare=True`` when both are of the same class,
  else NotImplemented;
* ``__hash__``: a frozen record hashes the tuple of its fields with ``hash=True``, or
  ``compare=True`` and ``hash=None``; a mutable one is unhashable (``__hash__ = None``), as a
  dataclass with ``eq=True``.

On Python 3.11 a frozen record's ``__setattr__`` and ``__delattr__`` (raise
FrozenInstanceError for the class's fields, as dataclass's) are closures instead of compiled
source too: ``record`` lends dataclass its own ``_frozen_get_del_attr`` while it processes the
class (the function of 3.11 that writes them; other versions keep dataclass's).

A method the class body defines itself is kept, as dataclass keeps it. Everything else is
dataclass's: fields, defaults, ``field(default_factory=...)``, ``__post_init__``,
``dataclasses.fields``/``replace``/``asdict``, frozen instances raising FrozenInstanceError,
inheritance. tests/test_records.py checks the methods against dataclass's on the same classes.
"""

from __future__ import annotations

import dataclasses
import sys
import threading
from collections.abc import Callable
from typing import Any, TypeVar, dataclass_transform, overload

__all__ = ["record"]

T = TypeVar("T", bound=type)

_running: set[tuple[int, int]] = set()  # (id, thread) of the records being repr'ed


def _repr(self: Any) -> str:
    key = (id(self), threading.get_ident())
    if key in _running:
        return "..."
    _running.add(key)
    try:
        names = type(self).__record_repr__
        return (f"{type(self).__qualname__}("
                + ", ".join(f"{n}={getattr(self, n)!r}" for n in names) + ")")
    finally:
        _running.discard(key)


def _eq(self: Any, other: Any) -> Any:
    if other.__class__ is self.__class__:
        names = type(self).__record_eq__
        return (tuple(getattr(self, n) for n in names)
                == tuple(getattr(other, n) for n in names))
    return NotImplemented


def _hash(self: Any) -> int:
    return hash(tuple(getattr(self, n) for n in type(self).__record_hash__))


def _frozen_guards(cls: Any, fields: list, globals: dict) -> tuple:
    """dataclasses._frozen_get_del_attr of Python 3.11 (the same conditions and messages), as
    closures."""
    names = frozenset(f.name for f in fields)

    def __setattr__(self: Any, name: str, value: Any) -> None:
        if type(self) is cls or name in names:
            raise dataclasses.FrozenInstanceError(f"cannot assign to field {name!r}")
        super(cls, self).__setattr__(name, value)

    def __delattr__(self: Any, name: str) -> None:
        if type(self) is cls or name in names:
            raise dataclasses.FrozenInstanceError(f"cannot delete field {name!r}")
        super(cls, self).__delattr__(name)

    return __setattr__, __delattr__


# only where dataclasses has the function this replaces, with 3.11's arguments
_LEND_GUARDS = sys.version_info[:2] == (3, 11) and callable(
    getattr(dataclasses, "_frozen_get_del_attr", None))
_lend = threading.Lock()


def _dataclass(cls: T, frozen: bool) -> T:
    if not (frozen and _LEND_GUARDS):
        return dataclasses.dataclass(cls, frozen=frozen, eq=False, repr=False)  # type: ignore[return-value]
    with _lend:
        own = dataclasses._frozen_get_del_attr  # type: ignore[attr-defined]
        dataclasses._frozen_get_del_attr = _frozen_guards  # type: ignore[attr-defined]
        try:
            return dataclasses.dataclass(cls, frozen=True, eq=False, repr=False)  # type: ignore[return-value]
        finally:
            dataclasses._frozen_get_del_attr = own  # type: ignore[attr-defined]


def _process(cls: T, frozen: bool, eq: bool) -> T:
    own = vars(cls)
    had_repr, had_eq = "__repr__" in own, "__eq__" in own
    # a body with __eq__ and no __hash__ gets __hash__ = None from Python: not an explicit one
    had_hash = "__hash__" in own and not (own["__hash__"] is None and had_eq)
    # with eq=False dataclass leaves __hash__ alone and writes no __eq__ and no __repr__
    cls = _dataclass(cls, frozen)
    fields = dataclasses.fields(cls)
    cls.__record_repr__ = tuple(f.name for f in fields if f.repr)  # type: ignore[attr-defined]
    if not had_repr:
        cls.__repr__ = _repr  # type: ignore[assignment]
    if not eq:
        return cls
    cls.__record_eq__ = tuple(f.name for f in fields if f.compare)  # type: ignore[attr-defined]
    if not had_eq:
        cls.__eq__ = _eq  # type: ignore[assignment]
    if not had_hash:  # dataclass's rule for eq=True without unsafe_hash
        if frozen:
            cls.__record_hash__ = tuple(  # type: ignore[attr-defined]
                f.name for f in fields if (f.compare if f.hash is None else f.hash))
            cls.__hash__ = _hash  # type: ignore[assignment]
        else:
            cls.__hash__ = None  # type: ignore[assignment]
    return cls


@overload
def record(cls: T, /) -> T: ...
@overload
def record(*, frozen: bool = False, eq: bool = True) -> Callable[[T], T]: ...


@dataclass_transform(field_specifiers=(dataclasses.field, dataclasses.Field))
def record(cls: T | None = None, /, *, frozen: bool = False,
           eq: bool = True) -> T | Callable[[T], T]:
    """``@record`` / ``@record(frozen=True, eq=...)``: a dataclass (see the module's text) with
    shared ``__repr__``, ``__eq__`` and ``__hash__``."""
    if cls is None:
        return lambda c: _process(c, frozen, eq)
    return _process(cls, frozen, eq)
