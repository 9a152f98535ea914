"""Reading TOML text with limits checked before tomllib parses.

:func:`read_toml_file` and :func:`loads_toml` check a file's size, the nesting depth, a key's
length and the integers' range before (and as) tomllib parses, so that a hostile file is a
one-line error, not a RecursionError, a MemoryError or a long wait. Scenario and campaign files
both go through them; their schema is checked afterwards by the file's model
(:mod:`mobman_pin.scenarios.model`, :mod:`mobman_pin.schema_base`).
"""

from __future__ import annotations

import math
import os
import re
import stat
import tomllib
from collections.abc import Callable
from typing import Any

from mobman_pin.exceptions import ScenarioError

__all__ = ["INT_MAX", "INT_MIN", "MAX_KEY_LENGTH", "MAX_TOML_BYTES", "MAX_TOML_BYTES_ENV",
           "MAX_TOML_DEPTH", "ErrorFactory", "loads_toml", "max_toml_bytes", "read_toml_file"]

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


_DECLARED = re.compile(r"^Cannot (?:declare|mutate immutable namespace) (\(.*?\))(?: twice)? "
                       r"\(at line (\d+), column \d+\)$")
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
_EXPLAIN_BYTES = 200_000  # largest text whose table errors are explained (else tomllib's own)


def _dotted(keys: tuple[str, ...]) -> str:
    """A key path as TOML writes it: ``trajectory.base_x``, ``a."b c"``."""
    import json

    return ".".join(k if _BARE_KEY.fullmatch(k) else json.dumps(k) for k in keys)


def _parses(text: str) -> dict[str, Any] | None:
    try:
        return tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError, ValueError):
        return None


def _frozen_table(text: str, message: str) -> tuple[str, str] | None:
    """The key and message for tomllib's error on a table written inline and extended later.

    ``trajectory = { base_x = ... }`` then ``[trajectory.base_theta]`` makes tomllib say
    "Cannot declare ('trajectory', 'base_theta') twice", though the table is declared once:
    TOML closes a table written inline (or a value, or an array written inline) where it is
    written. The key path is found by extending each of the error's key's prefixes in the text
    before the error's line with a probe table; the first that cannot be extended is it.

    Returns:
        (the dotted key extended, the message), or None for another error (a table really
        declared twice, a value written twice).
    """
    import ast

    m = _DECLARED.match(message)
    if m is None or len(text) > _EXPLAIN_BYTES:  # the probes parse the text ~20 times
        return None
    try:
        keys = tuple(str(k) for k in ast.literal_eval(m.group(1)))
    except (ValueError, SyntaxError, TypeError):
        return None
    line = int(m.group(2))
    lines = text.splitlines(keepends=True)
    before = "".join(lines[:line - 1])
    doc = _parses(before)
    if doc is None or not keys:
        return None
    found: tuple[str, ...] | None = None
    value: Any = doc
    for i in range(1, len(keys) + 1):
        if not isinstance(value, dict) or keys[i - 1] not in value:
            break
        value = value[keys[i - 1]]
        probe = f"{before}\n[{_dotted((*keys[:i], '__mobman_probe__'))}]\n"
        if isinstance(value, list) or _parses(probe) is None:
            found = keys[:i]
            break
    twice = found is None and message.startswith("Cannot declare")
    if twice:  # a table with two headers: the whole key
        found, value = keys, None
    if found is None:
        return None
    name = _dotted(found)
    # the line that wrote it: the first whose text up to it holds the key
    lo, hi = 1, line - 1
    while lo < hi:
        mid = (lo + hi) // 2
        got: Any = _parses("".join(lines[:mid]))
        for k in found:
            got = got.get(k) if isinstance(got, dict) else None
        if got is not None:
            hi = mid
        else:
            lo = mid + 1
    header = lines[line - 1].strip()
    what = f"line {line} ({_cut(header, 60)})"
    said = f" (tomllib: {message})"
    if twice:
        first = lines[lo - 1].strip() if lo <= len(lines) else ""
        how = ("the first" if first.startswith("[") else
               f"the first: {_cut(first, 40)} made it with a dotted key")
        return name, (f"{what} declares the table [{name}] a second time (line {lo} has "
                      f"{how}); a table has one header in TOML: move the keys under one "
                      f"[{name}]{said}")
    rule = ("TOML forbids adding keys to an inline table later (a table written "
            "key = { ... } is complete where it is written)")
    if isinstance(value, dict):
        subs = [k for k, v in value.items() if isinstance(v, dict)]
        if subs:
            fix = (f"write it as {' and '.join(f'a [{_dotted((*found, k))}]' for k in subs[:3])}"
                   f"{' (and so on)' if len(subs) > 3 else ''} table instead, with its keys "
                   f"on the lines below the header")
        else:
            fix = (f"write it as a [{name}] table instead, its keys (" +
                   ", ".join(list(value)[:4]) + ") on the lines below the header")
        return name, (f"{what} adds to {name}, which line {lo} wrote as an inline table; "
                      f"{rule}: {fix}{said}")
    kind = "an array" if isinstance(value, list) else "a value"
    return name, (f"{what} adds to {name}, which line {lo} set to {kind}, not a table; a key "
                  f"is written once in TOML: rename one of them, or make {name} a [{name}] "
                  f"table{said}")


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
        frozen = _frozen_table(text, str(e))
        if frozen is not None:
            raise error(frozen[0], frozen[1], source) from None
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
