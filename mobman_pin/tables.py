"""Reading TOML tables with checks: typed getters that name the full dotted key on error.

A :class:`Table` wraps one TOML table of a scenario file. Each getter reads one key, checks its
type and range, and records that the key was read; :meth:`Table.finish` then refuses any key
that was not read (a typo, or a key of another section). Every error is a
:class:`~mobman_pin.exceptions.ScenarioError` naming the dotted key (``simulation.dt_sim``) and
the file.

The text itself is read by :func:`read_toml_file` and :func:`loads_toml`, which check the limits
before tomllib parses (a file's size, the nesting depth, a key's length, the integers' range) so
that a hostile file is a one-line error, not a RecursionError, a MemoryError or a long wait.
Scenario and campaign files both go through them.
"""

from __future__ import annotations

import math
import os
import re
import stat
import tomllib
from collections.abc import Callable, Mapping, Sequence
from types import MappingProxyType
from typing import Any, NoReturn, Self

from mobman_pin.exceptions import ScenarioError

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


# -- TOML files: limits checked before tomllib parses ---------------------------------------------

MAX_TOML_BYTES = 1_000_000
"""Default largest TOML file (scenario, campaign) [B]; raise it with :data:`MAX_TOML_BYTES_ENV`."""

MAX_TOML_BYTES_ENV = "MOBMAN_MAX_TOML_BYTES"
"""The environment variable that sets the largest TOML file [B] (e.g. ``5000000``)."""

MAX_TOML_DEPTH = 32
"""Deepest nesting of a TOML document: keys and indices on the path to a value (tables, dotted
keys, arrays and inline tables together); the scenarios' deepest is 5."""

MAX_KEY_LENGTH = 1024
"""Longest key of a TOML document [characters] (a dotted key with its dots: tomllib's time grows
with the cube of its parts, a 200 kB key takes minutes)."""

INT_MIN, INT_MAX = -(2**63), 2**63 - 1
"""The integers a TOML document may hold (TOML's own range: 64-bit signed)."""

ErrorFactory = Callable[[str, str, str | None], Exception]
"""Makes the error of a file: (key, message, source) -> exception (:class:`ScenarioError`,
:class:`~mobman_pin.exceptions.CampaignError`)."""


def max_toml_bytes(error: ErrorFactory = ScenarioError) -> int:
    """The largest TOML file accepted [B]: :data:`MAX_TOML_BYTES_ENV` or :data:`MAX_TOML_BYTES`.

    Args:
        error: Makes the error for a malformed environment value.

    Returns:
        The limit [B].

    Raises:
        ScenarioError: (or ``error``'s type) the environment variable is not a positive number.
    """
    raw = os.environ.get(MAX_TOML_BYTES_ENV, "").strip()
    if not raw:
        return MAX_TOML_BYTES
    try:
        value = float(raw)
    except ValueError:
        value = -1.0
    if not (math.isfinite(value) and value >= 1):
        raise error("<environment>", f"{MAX_TOML_BYTES_ENV} must be a number of bytes >= 1 "
                                     f"(e.g. 5000000), got {raw!r}", None)
    return int(value)


def _too_big(size: int, limit: int, what: str, error: ErrorFactory, source: str | None
             ) -> Exception:
    return error("<file>", f"the {what} file is {size:,} bytes, above the limit of {limit:,} "
                           f"bytes for a TOML file ({what}s are a few kB); if it is meant to be "
                           f"this large, raise the limit with the environment variable "
                           f"{MAX_TOML_BYTES_ENV}=<bytes>", source)


def read_toml_file(path: str | os.PathLike[str], what: str = "scenario",
                   error: ErrorFactory = ScenarioError) -> str:
    """Reads a TOML file's text, refusing a file above the size limit before reading it.

    At most :func:`max_toml_bytes` + 1 bytes are read (a device or a growing file cannot make
    it read more); the text must be UTF-8.

    Args:
        path: The file.
        what: What the file is, for messages ("scenario", "campaign").
        error: Makes the error (:class:`ScenarioError` by default).

    Returns:
        The text.

    Raises:
        ScenarioError: (or ``error``'s type) the file cannot be read, is too large, or is not
            UTF-8 (naming the byte and the line).
    """
    src = str(path)
    limit = max_toml_bytes(error)
    try:
        with open(path, "rb") as f:
            st = os.fstat(f.fileno())
            if stat.S_ISREG(st.st_mode) and st.st_size > limit:
                raise _too_big(st.st_size, limit, what, error, src)
            data = f.read(limit + 1)
    except OSError as e:
        raise error("<file>", f"cannot read the {what}: {e.strerror or e}", src) from None
    if len(data) > limit:
        raise _too_big(len(data), limit, what, error, src)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data[: e.start].count(b"\n") + 1
        raise error("<file>", f"the file is not UTF-8 text: byte 0x{data[e.start]:02x} at line "
                              f"{line} (offset {e.start}) is not valid UTF-8; save the file as "
                              f"UTF-8", src) from None


_TOKEN = re.compile(r"\"\"\"|'''|[\"'#\[\]{}=,\n]")
_STRINGS = {
    '"': re.compile(r'"(?:[^"\\\n]|\\.)*"'),
    "'": re.compile(r"'[^'\n]*'"),
    '"""': re.compile(r'"""(?:[^"\\]|\\.|"{1,2}(?!"))*""""{0,2}', re.S),
    "'''": re.compile(r"'''(?:[^']|'{1,2}(?!'))*''''{0,2}", re.S),
}
_LONG_INT = re.compile(r"(?<![\w.\"'])[+-]?\d[\d_]{19,}")


def _line(text: str, pos: int) -> int:
    return text.count("\n", 0, pos) + 1


def _scan(text: str, error: ErrorFactory, source: str | None) -> None:
    """Checks the nesting of arrays and inline tables and the length of keys on the raw text.

    A light tokenizer (strings, comments, brackets): it stops where the text stops being TOML
    and leaves the error to tomllib.
    """
    stack: list[str] = []  # the open arrays and inline tables
    key_start = 0  # where the key being read starts; -1: not in a key
    header = False  # in a [table] header
    pos, n = 0, len(text)
    while True:
        m = _TOKEN.search(text, pos)
        end = m.start() if m is not None else n
        if key_start >= 0 and end - key_start > MAX_KEY_LENGTH:
            length = len(text[key_start:end].strip())
            if length > MAX_KEY_LENGTH:
                raise error("<file>", f"line {_line(text, key_start)}: a key of {length:,} "
                                      f"characters, above the limit of {MAX_KEY_LENGTH} "
                                      f"characters; keys are short names: shorten it", source)
        if m is None:
            return
        tok, pos = m.group(), m.end()
        if tok == "\n":
            if not stack:
                key_start, header = pos, False
        elif tok == "#":
            nl = text.find("\n", pos)
            pos = n if nl < 0 else nl
        elif tok in _STRINGS:
            s = _STRINGS[tok].match(text, m.start())
            if s is None:  # an unterminated string: tomllib says where
                return
            pos = s.end()
        elif tok == "=":
            key_start = -1
        elif tok == ",":
            if stack and stack[-1] == "{":
                key_start = pos
        elif tok == "[" and not stack and not header and key_start >= 0 \
                and not text[key_start:m.start()].strip():
            if text.startswith("[", pos):  # [[array of tables]]
                pos += 1
            key_start, header = pos, True
        elif tok in "[{":
            stack.append(tok)
            if len(stack) > MAX_TOML_DEPTH:
                raise error("<file>", f"line {_line(text, m.start())}: arrays and inline tables "
                                      f"nested more than {MAX_TOML_DEPTH} deep, the limit; a "
                                      f"scenario nests at most a few levels", source)
            key_start = pos if tok == "{" else -1
        elif tok in "]}":
            if header and not stack:
                header, key_start = False, -1
            elif stack:
                stack.pop()
                key_start = -1


def _check_values(data: dict[str, Any], error: ErrorFactory, source: str | None) -> None:
    """Checks the parsed document's depth (dotted keys included) and its integers' range."""
    todo: list[tuple[Any, str, int]] = [(data, "", 0)]
    while todo:
        obj, path, depth = todo.pop()
        if depth > MAX_TOML_DEPTH:
            raise error(_cut(path), f"nested {depth} levels deep (tables, dotted keys, arrays "
                                    f"and inline tables together), above the limit of "
                                    f"{MAX_TOML_DEPTH}", source)
        if isinstance(obj, dict):
            todo.extend((v, f"{path}.{k}" if path else str(k), depth + 1)
                        for k, v in obj.items())
        elif isinstance(obj, list):
            todo.extend((v, f"{path}[{i}]", depth + 1) for i, v in enumerate(obj))
        elif isinstance(obj, int) and not isinstance(obj, bool) \
                and not INT_MIN <= obj <= INT_MAX:
            raise error(_cut(path), f"an integer of {len(str(abs(obj)))} digits, outside the "
                                    f"64-bit range +-9.2e18 of TOML integers; write a float "
                                    f"(e.g. 1e30) for a large number", source)


def _cut(path: str, n: int = 80) -> str:
    return path if len(path) <= n else path[: n - 3] + "..."


def loads_toml(text: str, source: str | None = None, what: str = "scenario",
               error: ErrorFactory = ScenarioError) -> dict[str, Any]:
    """Parses TOML text with the limits checked before tomllib runs.

    The limits: the size (:func:`max_toml_bytes`), the nesting of arrays and inline tables
    and the length of keys (:data:`MAX_TOML_DEPTH`, :data:`MAX_KEY_LENGTH`, on the raw text),
    then, on the parsed document, its depth with dotted keys and the range of its integers
    (:data:`INT_MIN`, :data:`INT_MAX`).

    Args:
        text: The TOML text.
        source: The file it came from, for messages.
        what: What the text is ("scenario", "campaign").
        error: Makes the error (:class:`ScenarioError` by default).

    Returns:
        The document.

    Raises:
        ScenarioError: (or ``error``'s type) naming the limit passed (and the key or line), or
            the TOML error.
    """
    limit = max_toml_bytes(error)
    if len(text) > limit or (4 * len(text) > limit and len(text.encode("utf-8")) > limit):
        raise _too_big(len(text.encode("utf-8")), limit, what, error, source)
    _scan(text, error, source)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise error("<file>", f"not valid TOML: {e}", source) from None
    except RecursionError:
        raise error("<file>", f"nested too deeply for the TOML parser; the limit is "
                              f"{MAX_TOML_DEPTH} levels", source) from None
    except ValueError as e:  # an integer past Python's 4300-digit conversion limit
        m = _LONG_INT.search(text)
        where = f"line {_line(text, m.start())}: " if m is not None else ""
        raise error("<file>", f"{where}an integer of more than 4300 digits ({type(e).__name__}); "
                              f"TOML integers are 64-bit, within +-9.2e18", source) from None
    _check_values(data, error, source)
    return data
