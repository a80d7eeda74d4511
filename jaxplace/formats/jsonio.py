"""Reading JSON input files and checking their values, with errors that name the
file, the item and the field (``errors.InputError``).

One reader for every JSON input (environments, scenarios, trajectories, parameter
files, sweep configurations): the file must be a regular file of at most
``MAX_BYTES``, UTF-8 (a byte-order mark is dropped: ``files.decode_text``), nested at
most ``MAX_DEPTH`` deep, with no key twice in one object. Numbers that JSON writes
but float32 programs cannot hold are read so that the check of their field can name
it: ``NaN`` and ``Infinity`` become non-finite floats, and integers of more than
``MAX_INT_DIGITS`` digits (``10**400``, a 5000-digit number) become ``inf``.

Before a file is parsed, its parsed size (at most ``BYTES_PER_BYTE`` times its bytes)
is checked against half the available memory (``formats.memory.check_memory``).

``number`` is the one check of a number's type and range: finite, inside float32,
integer where asked, within bounds.
"""

from __future__ import annotations

import json
import math

from jaxplace.base.errors import InputError, Where
from jaxplace.base.settings import FLOAT32_MAX, SETTINGS, check
from jaxplace.formats.files import decode_text, read_bytes
from jaxplace.formats.memory import check_memory, gib

#: Largest JSON input file read (bytes).
MAX_BYTES = 256 * 1024 * 1024
#: Deepest nesting of arrays and objects accepted.
MAX_DEPTH = 64
#: Integers with more digits than this are read as ``inf`` (then rejected by their field's check).
MAX_INT_DIGITS = 30
#: Memory of a parsed document per byte of its text, at most: 18 measured for lists of
#: small lists (Python objects of a few bytes of text each), 1-10 for maps, objects
#: and numbers (``experiments/converter_memory.py``'s JSON part), rounded up.
BYTES_PER_BYTE = 20


def _int(text: str):
    return int(text) if len(text.lstrip("-")) <= MAX_INT_DIGITS else float(text)


def _depth_ok(text: str, limit: int) -> bool:
    """Whether brackets nest at most ``limit`` deep (strings skipped), without parsing."""
    depth = 0
    in_str = esc = False
    for ch in text:
        if in_str:
            if esc:
                esc = False
            elif ch == "\\":
                esc = True
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
        elif ch in "[{":
            depth += 1
            if depth > limit:
                return False
        elif ch in "]}":
            depth -= 1
    return True


class _DuplicateKey(Exception):
    pass


def _object(pairs: list) -> dict:
    out = dict(pairs)
    if len(out) < len(pairs):
        seen = set()
        for k, _ in pairs:
            if k in seen:
                raise _DuplicateKey(k)
            seen.add(k)
    return out


def loads(text: str, file: str | None = None) -> object:
    """Parse JSON text (see the module doc for how numbers are read; a key given twice
    in one object is an error, not the last one silently kept)."""
    if not _depth_ok(text, MAX_DEPTH):
        raise InputError(f"JSON nested more than {MAX_DEPTH} deep", file=file)
    try:
        return json.loads(text, parse_int=_int, parse_constant=float, object_pairs_hook=_object)
    except _DuplicateKey as e:
        raise InputError(f"key {describe(e.args[0])} appears twice in one JSON object", file=file) from None
    except json.JSONDecodeError as e:
        raise InputError(f"invalid JSON at line {e.lineno} column {e.colno}: {e.msg}", file=file) from None
    except RecursionError:
        raise InputError("JSON nested too deeply", file=file) from None


def read_json(path) -> object:
    """The JSON of a file (module doc), sized against the memory before it is parsed.
    ``InputError`` naming the file otherwise."""
    data = read_bytes(path, max_bytes=MAX_BYTES)
    check_memory(len(data) * BYTES_PER_BYTE, f"reading {gib(len(data))} of JSON", "give a smaller file",
                 file=str(path))  # fmt: skip
    return loads(decode_text(data, str(path)), str(path))


# --------------------------------------------------------------------------- values


def describe(x) -> str:
    """A short rendering of a JSON value for an error message (a huge integer by its
    number of digits: Python refuses to write one of more than 4300)."""
    if isinstance(x, int) and not isinstance(x, bool) and x.bit_length() > 190:
        return f"an integer of about {int(x.bit_length() * math.log10(2)) + 1} digits"
    try:
        text = json.dumps(x)
    except (TypeError, ValueError):
        text = repr(x)
    return text if len(text) <= 60 else text[:57] + "..."


def as_dict(x, where: Where) -> dict:
    if not isinstance(x, dict):
        raise where.error(f"must be a JSON object, got {describe(x)}")
    return x


def as_list(x, where: Where, *, nonempty: bool = False) -> list:
    if not isinstance(x, list):
        raise where.error(f"must be a list, got {describe(x)}")
    if nonempty and not x:
        raise where.error("must not be empty")
    return x


def as_str(x, where: Where) -> str:
    if not isinstance(x, str):
        raise where.error(f"must be a string, got {describe(x)}")
    return x


def as_bool(x, where: Where) -> bool:
    if not isinstance(x, bool):
        raise where.error(f"must be true or false, got {describe(x)}")
    return x


def require(obj: dict, key: str, where: Where):
    """``obj[key]``; an error naming the key if it is missing."""
    if not isinstance(obj, dict):
        raise where.error("must be a JSON object")
    if key not in obj:
        raise where.at(key).error("missing required key")
    return obj[key]


def check_keys(obj: dict, allowed, where: Where) -> None:
    """Every key of ``obj`` is one of ``allowed``; else an error naming the first unknown key."""
    for key in obj:
        if key not in allowed:
            raise where.at(str(key)).error(f"unknown key (allowed: {', '.join(allowed)})")


def number(
    x,
    where: Where,
    *,
    low: float | None = None,
    low_open: bool = False,
    high: float | None = None,
    high_open: bool = False,
    integer: bool = False,
) -> float:
    """``x`` as a float after checking it: a JSON number (not a bool), finite, within
    float32's range, a whole number if ``integer``, and within ``[low, high]`` (open
    ends where said). Returns an ``int`` for ``integer``."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise where.error(f"must be a number, got {describe(x)}")
    try:
        v = float(x)
    except OverflowError:  # an int past float64's range (a YAML document's 10**400)
        raise where.error(f"must be within float32's range (|x| <= {FLOAT32_MAX:.3g}), got {describe(x)}") from None
    if not math.isfinite(v):
        raise where.error(f"must be a finite number, got {describe(x)}")
    if abs(v) > FLOAT32_MAX:
        raise where.error(f"must be within float32's range (|x| <= {FLOAT32_MAX:.3g}), got {v:g}")
    if integer and v != math.floor(v):
        raise where.error(f"must be a whole number, got {v:g}")
    if low is not None and (v < low or (low_open and v == low)):
        raise where.error(f"must be {'>' if low_open else '>='} {low:g}, got {v:g}")
    if high is not None and (v > high or (high_open and v == high)):
        raise where.error(f"must be {'<' if high_open else '<='} {high:g}, got {v:g}")
    return int(v) if integer else v



def setting(key: str, x, where: Where):
    """A value of the setting ``key`` (``base.settings.SETTINGS``) read from a JSON or
    YAML document: a number of the setting's type within its range, or ``null`` for an
    optional one (``where.error`` naming the field otherwise)."""
    s = SETTINGS[key]
    if x is None and s.optional:
        return None
    v = number(x, where, integer=s.type is int)
    try:
        check(key, v)
    except ValueError as e:
        raise where.error(str(e).partition(": ")[2]) from None
    return int(v) if s.type is int else float(v)

__all__ = [
    "setting",
    "FLOAT32_MAX",
    "BYTES_PER_BYTE",
    "MAX_BYTES",
    "MAX_DEPTH",
    "MAX_INT_DIGITS",
    "as_bool",
    "as_dict",
    "as_list",
    "as_str",
    "check_keys",
    "describe",
    "loads",
    "number",
    "read_json",
    "require",
]
