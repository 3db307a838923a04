"""The wire's line format: one JSON object per newline-terminated line, finite numbers only, at most
:data:`MAX_LINE` bytes (:func:`encode` a message, :func:`decode_line` a line; no sockets, no message types)."""

from __future__ import annotations

import json
import re

import numpy as np
import orjson

from dhkit.errors import ProtocolError
from dhkit.jsonable import jsonable

MAX_LINE = 65536  # [bytes] a longer line is answered with an error and skipped


def line_limit_message(limit: int = MAX_LINE) -> str:
    """The one text for an over-long line (the server and docs/protocol.md say exactly this)."""
    return f"line is over the limit of {limit} bytes; skipped"


def _reject_constant(name: str):
    raise ProtocolError(f"{name} is not allowed; every number must be finite")


_DECODER = json.JSONDecoder(parse_constant=_reject_constant)
_LONG_DIGITS = re.compile(rb"\d{19}")


def decode_line(line: bytes) -> dict:
    """One line (without its newline) as a JSON object; NaN, Infinity and non-objects are refused."""
    if len(line) > MAX_LINE:
        raise ProtocolError(line_limit_message(MAX_LINE))
    if _LONG_DIGITS.search(line):  # orjson reads an integer beyond 64 bits as a float; json keeps it exact
        return _decode_slowly(line)
    try:  # orjson: strict JSON (no NaN, valid UTF-8), 5x faster; what it refuses goes the long way, for its message
        obj = orjson.loads(line)
    except orjson.JSONDecodeError:
        return _decode_slowly(line)
    if not isinstance(obj, dict):
        raise ProtocolError(f"a message is a JSON object with a 'type', got a {type(obj).__name__}")
    return obj


def _decode_slowly(line: bytes) -> dict:
    """:func:`decode_line` with the standard library, whose errors name the column and the problem."""
    try:
        text = line.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ProtocolError(f"line is not UTF-8 (byte {exc.start})") from None
    try:
        obj = _DECODER.decode(text)  # one decoder: json.loads(text, parse_constant=...) builds one per call
    except json.JSONDecodeError as exc:
        raise ProtocolError(f"malformed JSON at column {exc.colno}: {exc.msg}") from None
    except RecursionError:
        raise ProtocolError("JSON nested too deeply") from None
    except ValueError as exc:  # an integer literal of more than 4300 digits (Python's int limit)
        raise ProtocolError(f"a number is too long ({exc})") from None
    if not isinstance(obj, dict):
        raise ProtocolError(f"a message is a JSON object with a 'type', got a {type(obj).__name__}")
    return obj


def _plain(value):
    """orjson's fallback for numpy values: what :func:`jsonable` makes of them (arrays via ``tolist``)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError


def encode(message: dict) -> bytes:
    """One message as a line: compact JSON, finite numbers only (NaN would break strict readers)."""
    try:  # orjson writes NaN/inf as null like jsonable, 20x faster; what it cannot take goes the long way
        return orjson.dumps(message, default=_plain, option=orjson.OPT_APPEND_NEWLINE)
    except TypeError:
        pass
    return json.dumps(jsonable(message), separators=(",", ":"), allow_nan=False).encode("utf-8") + b"\n"
