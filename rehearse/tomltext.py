"""TOML text a person wrote (configuration, tempo files), read into a dict or refused in one line.

:func:`parse_toml` is :func:`tomllib.loads` with every failure as the caller's own
error (a :class:`~rehearse.errors.RehearseError`) naming the file, the line and the
column, and the field where there is one: a syntax error; arrays or inline tables
nested so deep that the parser overflows the stack; integers beyond TOML's 64 bits
(which the TOML specification says a reader must refuse: Python would otherwise
hand a 5,000-digit integer to ``int()`` and raise a bare ValueError); and ``nan`` or
``inf``, which TOML allows but which no setting of rehearse means.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from .errors import RehearseError

INT_MIN, INT_MAX = -(2**63), 2**63 - 1  # TOML integers are 64-bit signed
MAX_NESTING = 100  # arrays / inline tables; deeper is refused before tomllib recurses into it

# strings and comments (skipped) or the construct a message points at
_SKIP = r'"""[\s\S]*?"""|\'\'\'[\s\S]*?\'\'\'|"(?:[^"\\\n]|\\.)*"|\'[^\'\n]*\'|#[^\n]*'
_SPECIAL_FLOAT = re.compile(_SKIP + r"|(?<![\w.+-])([+-]?(?:nan|inf))(?![\w.])")
_INTEGER = re.compile(_SKIP + r"|(?<![\w.+-])([+-]?(?:0[xob][0-9a-fA-F_]+|[0-9][0-9_]*))(?![\w.:+-])")
_BRACKET = re.compile(_SKIP + r"|([\[\]{}])")
_DECODE_PLACE = re.compile(r"^(.*) \(at line (\d+), column (\d+)\)$")


def _first(pattern: re.Pattern[str], text: str, want: Callable[[str], bool]) -> int | None:
    """Offset of the first construct ``pattern`` captures outside strings and comments for which ``want`` holds."""
    for m in pattern.finditer(text):
        if m.group(1) is not None and want(m.group(1)):
            return m.start(1)
    return None


def _at(name: str, text: str, offset: int | None) -> str:
    """``NAME:LINE:COLUMN`` of ``offset`` (1-based), or ``NAME`` when the place is not known."""
    if offset is None:
        return name
    line, line_start = text.count("\n", 0, offset) + 1, text.rfind("\n", 0, offset) + 1
    return f"{name}:{line}:{offset - line_start + 1}"


def _too_deep(text: str) -> int | None:
    """Offset of the bracket that opens nesting level MAX_NESTING + 1 (table headers are balanced on their line)."""
    if text.count("[") + text.count("{") <= MAX_NESTING:
        return None
    depth = 0
    for m in _BRACKET.finditer(text):
        c = m.group(1)
        if c is None:
            continue
        depth += 1 if c in "[{" else -1
        if depth > MAX_NESTING:
            return m.start(1)
    return None


def _numbers(node: Any, path: str) -> Iterator[tuple[str, int | float]]:
    """(field, value) of every integer and float in a parsed document, in document order."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _numbers(v, f"{path}.{k}" if path else str(k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _numbers(v, f"{path}[{i}]")
    elif isinstance(node, (int, float)) and not isinstance(node, bool):
        yield path, node


def _as_int(literal: str) -> int | None:
    digits = literal.lstrip("+-").replace("_", "")
    if len(digits) > 4000:
        return None
    try:
        return int(literal.replace("_", ""), 0) if digits[:2] in ("0x", "0o", "0b") else int(literal.replace("_", ""))
    except ValueError:
        return None


def _reads_as(value: int) -> Callable[[str], bool]:
    """For :func:`_first`: whether an integer literal's value is ``value`` (bound now, not at the loop's end)."""
    return lambda literal: _as_int(literal) == value


def parse_toml(text: str, name: str, error: type[RehearseError]) -> dict[str, Any]:
    """The TOML document ``text`` as a dict, or ``error`` as ``NAME:LINE:COLUMN: what`` (see the module notes).

    ``name`` names the file in the message.  Fields are dotted paths (``section[1].bpm``).
    """
    deep = _too_deep(text)
    if deep is not None:
        raise error(f"{_at(name, text, deep)}: arrays or inline tables nested more than {MAX_NESTING} deep")
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = _DECODE_PLACE.match(str(exc))
        if m:
            what = m.group(1)
            raise error(f"{name}:{m.group(2)}:{m.group(3)}: {what[:1].lower() + what[1:]} (not valid TOML)") from None
        what = str(exc).replace(" (at end of document)", "")
        line = text.count("\n") + 1
        raise error(f"{name}:{line}: {what[:1].lower() + what[1:]} at the end of the file (not valid TOML)") from None
    except RecursionError:  # not reached after _too_deep; kept so that no input can give a traceback
        raise error(f"{name}: arrays or inline tables nested too deeply") from None
    except ValueError:  # int() refuses more than 4,300 digits
        at = _first(_INTEGER, text, lambda s: len(s.lstrip("+-").replace("_", "")) > 4000)
        raise error(f"{_at(name, text, at)}: an integer with thousands of digits (TOML integers are 64-bit)") from None
    for field, value in _numbers(doc, ""):
        if isinstance(value, float) and not math.isfinite(value):
            at = _first(_SPECIAL_FLOAT, text, lambda s: True)
            raise error(f"{_at(name, text, at)}: {field}: {value!r} is not a finite number")
        if isinstance(value, int) and not INT_MIN <= value <= INT_MAX:
            at = _first(_INTEGER, text, _reads_as(value))
            shown = str(value) if len(str(value)) <= 30 else f"an integer of {len(str(abs(value)))} digits"
            raise error(f"{_at(name, text, at)}: {field}: {shown} is beyond 64 bits (the TOML limit)")
    return doc


def read_latency(path: Path, table: str, error: type[RehearseError], limit_s: float = 5.0) -> float | None:
    """``[table] latency_s`` (seconds, within ±``limit_s``) of the user configuration file ``path``: None when the
    file or the key is missing; ``error`` naming the file and the key for anything else.  The record and camera
    calibrations are kept this way."""
    if not path.is_file():
        return None
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{path}: not a readable TOML file ({exc})") from None
    section = parse_toml(text, str(path), error).get(table, {})
    value = section.get("latency_s") if isinstance(section, dict) else None
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or abs(value) > limit_s:
        raise error(f"{path}: [{table}] latency_s = {value!r}: expected seconds between -{limit_s:g} and {limit_s:g}")
    return float(value)
