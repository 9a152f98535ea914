"""Reading TOML tables with checks: typed getters that name the full dotted key on error.

A :class:`Table` wraps one TOML table of a scenario file. Each getter reads one key, checks its
type and range, and records that the key was read; :meth:`Table.finish` then refuses any key
that was not read (a typo, or a key of another section). Every error is a
:class:`~mobman_pin.exceptions.ScenarioError` naming the dotted key (``simulation.dt_sim``) and
the file.

Only the campaign file's parser (:mod:`mobman_pin.campaigns.spec`) still reads through it; the
scenario file has a declarative model (:mod:`mobman_pin.scenarios.model`). The TOML text limits
are in :mod:`mobman_pin.toml_io` (re-exported here).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import Any, NoReturn, Self

from mobman_pin.exceptions import ScenarioError
from mobman_pin.toml_io import (
    MAX_KEY_LENGTH,
    MAX_TOML_BYTES,
    MAX_TOML_BYTES_ENV,
    MAX_TOML_DEPTH,
    loads_toml,
    max_toml_bytes,
    read_toml_file,
)

__all__ = [
    "MAX_KEY_LENGTH",
    "MAX_TOML_BYTES",
    "MAX_TOML_BYTES_ENV",
    "MAX_TOML_DEPTH",
    "REQUIRED",
    "Numbers",
    "Table",
    "frozen",
    "is_number",
    "loads_toml",
    "max_toml_bytes",
    "read_toml_file",
    "show",
]

Numbers = float | tuple[float, ...]
"""One number, or one number per motor."""


REQUIRED: Any = ...  # marks a key without a default


class Table:
    """A TOML table being read: typed getters, and a check that no key was left unread.

    Each getter takes the key ``name`` and a ``default``; without a default the key is required.

    Args:
        data: The table's content (anything else than a dict is an error).
        key: The table's dotted key (``"simulation"``, ``"plant.true.motors"``; "" at the top).
        source: The file name for error messages, or None.

    Raises:
        ScenarioError: If ``data`` is not a table.
    """

    def __init__(self, data: Any, key: str, source: str | None):
        self.key = key
        self.source = source
        if not isinstance(data, dict):
            self.error(None, f"expected a table, got {show(data)}")
        self.data: dict[str, Any] = data
        self.used: set[str] = set()

    def path(self, name: str | None) -> str:
        """The dotted key of ``name`` in this table (of the table itself for None)."""
        if name is None:
            return self.key or "<top level>"
        return f"{self.key}.{name}" if self.key else name

    def error(self, name: str | None, message: str) -> NoReturn:
        """Raises a :class:`ScenarioError` for key ``name`` (None: the table itself)."""
        raise ScenarioError(self.path(name), message, self.source)

    def has(self, name: str) -> bool:
        """Whether the table sets ``name`` (does not mark it read)."""
        return name in self.data

    def raw(self, name: str, default: Any = REQUIRED) -> Any:
        """The value of ``name`` as parsed by tomllib, or ``default``; marks it read.

        Raises:
            ScenarioError: If the key is missing and has no default.
        """
        self.used.add(name)
        if name in self.data:
            return self.data[name]
        if default is REQUIRED:
            import difflib

            near = difflib.get_close_matches(name, [k for k in self.data if k not in self.used],
                                             n=3, cutoff=0.6)
            hint = (f"; the table has the unknown key {', '.join(map(repr, near))}: a typo of "
                    f"{name!r}?") if near else ""
            self.error(name, f"missing required key{hint}")
        return default

    def table(self, name: str, required: bool = False) -> Self:
        """The sub-table ``name`` (an empty one when it is missing and not required)."""
        value = self.raw(name, REQUIRED if required else {})
        return type(self)(value, self.path(name), self.source)

    def number(self, name: str, default: float = REQUIRED, *, positive: bool = False,
               nonnegative: bool = False) -> float:
        """A finite number (int or float, not bool), optionally > 0 or >= 0."""
        return self._number(name, self.raw(name, default), positive, nonnegative)

    def optional_number(self, name: str, *, positive: bool = False) -> float | None:
        """A finite number as :meth:`number`, or None when the key is missing."""
        value = self.raw(name, None)
        return None if value is None else self._number(name, value, positive, False)

    def _number(self, name: str, value: Any, positive: bool, nonnegative: bool) -> float:
        if not is_number(value):
            self.error(name, f"expected a number, got {show(value)}")
        x = float(value)
        if not math.isfinite(x):
            self.error(name, f"expected a finite number, got {value!r}")
        if positive and x <= 0.0:
            self.error(name, f"expected a number > 0, got {value!r}")
        if nonnegative and x < 0.0:
            self.error(name, f"expected a number >= 0, got {value!r}")
        return x

    def integer(self, name: str, default: int = REQUIRED, *, minimum: int | None = None) -> int:
        """An integer (not bool), optionally >= ``minimum``."""
        value = self.raw(name, default)
        if isinstance(value, bool) or not isinstance(value, int):
            self.error(name, f"expected an integer, got {show(value)}")
        if minimum is not None and value < minimum:
            self.error(name, f"expected an integer >= {minimum}, got {value!r}")
        return int(value)

    def string(self, name: str, default: str = REQUIRED, *,
               choices: Sequence[str] | None = None) -> str:
        """A string, optionally one of ``choices``."""
        value = self.raw(name, default)
        if not isinstance(value, str):
            self.error(name, f"expected a string, got {show(value)}")
        if choices is not None and value not in choices:
            self.error(name, f"expected one of {', '.join(map(repr, choices))}, got {value!r}")
        return value

    def vector(self, name: str, n: int, default: Sequence[float] = REQUIRED
               ) -> tuple[float, ...]:
        """A list of exactly ``n`` finite numbers."""
        value = self.raw(name, default)
        if (not isinstance(value, list) or len(value) != n
                or not all(is_number(x) and math.isfinite(x) for x in value)):
            self.error(name, f"expected a list of {n} numbers, got {show(value)}")
        return tuple(float(x) for x in value)

    def numbers(self, name: str, default: Numbers | None = REQUIRED, *,
                positive: bool = False) -> Numbers | None:
        """One finite number or a non-empty list of them (None if the default is None)."""
        value = self.raw(name, default)
        if value is None:
            return None
        if isinstance(value, tuple):  # an inherited default
            value = list(value)
        ok = is_number(value) or (
            isinstance(value, list) and len(value) > 0 and all(is_number(x) for x in value)
        )
        if not ok:
            self.error(name, f"expected a number or a list of numbers, got {show(value)}")
        vals = [value] if is_number(value) else value
        if not all(math.isfinite(x) and (x > 0 or not positive) for x in vals):
            cond = "finite and > 0" if positive else "finite"
            self.error(name, f"every value must be {cond}, got {value!r}")
        return float(value) if is_number(value) else tuple(float(x) for x in value)

    def names(self, name: str, default: Sequence[str] = REQUIRED, *,
              nonempty: bool = False) -> tuple[str, ...]:
        """A list of distinct strings (joint names), optionally non-empty."""
        value = self.raw(name, default)
        if not isinstance(value, list) or not all(isinstance(x, str) for x in value):
            self.error(name, f"expected a list of joint names (strings), got {show(value)}")
        if nonempty and not value:
            self.error(name, "expected at least one name")
        dup = sorted({x for x in value if value.count(x) > 1})
        if dup:
            self.error(name, f"names listed twice: {', '.join(dup)}")
        return tuple(value)

    def number_map(self, name: str) -> dict[str, float]:
        """A sub-table of name -> finite number (joint values); empty when missing."""
        sub = self.table(name)
        return {k: sub.number(k) for k in list(sub.data)}

    def finish(self) -> None:
        """Checks that every key of the table was read.

        Raises:
            ScenarioError: Naming the first unknown key and listing the known ones.
        """
        unknown = [k for k in self.data if k not in self.used]
        if unknown:
            known = sorted(self.used)
            hint = f"; known keys: {', '.join(known)}" if known else ""
            self.error(unknown[0], f"unknown key{hint}")


def frozen(d: Mapping[str, Any]) -> Mapping[str, Any]:
    """A read-only copy of a mapping (for the frozen dataclasses)."""
    return MappingProxyType(dict(d))


def is_number(x: Any) -> bool:
    """Whether ``x`` is an int or a float (TOML booleans are not numbers)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def show(value: Any) -> str:
    """``repr(value)``, cut to 60 characters for error messages."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
