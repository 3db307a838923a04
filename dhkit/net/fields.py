"""The field checks of a received message: numbers, integers, strings, booleans; each error names its field.

No I/O; :mod:`dhkit.net.protocol` builds its typed messages from these.
"""

from __future__ import annotations

import math

import numpy as np

from dhkit.errors import ProtocolError

MAX_AXES = 16  # numbers in a list field unless told otherwise
MAX_NAME = 200  # [characters] for free-text fields (client name, token)


def kind_of(value) -> str:
    return {
        bool: "a boolean",
        int: "an integer",
        float: "a number",
        str: "a string",
        list: "a list",
        dict: "an object",
        type(None): "null",
    }.get(type(value), type(value).__name__)


def is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def numbers(
    obj: dict,
    name: str,
    *,
    required: bool = False,
    min_len: int = 0,
    max_len: int = MAX_AXES,
    lo: float | None = None,
    hi: float | None = None,
) -> np.ndarray | None:
    value = obj.get(name)
    if value is None:
        if required:
            raise ProtocolError("missing", field=name)
        return None
    if not isinstance(value, list):
        raise ProtocolError(f"must be a list of numbers, got {kind_of(value)}", field=name)
    if not min_len <= len(value) <= max_len:
        expected = f"{min_len}" if min_len == max_len else f"{min_len} to {max_len}"
        raise ProtocolError(f"has {len(value)} values; expected {expected}", field=name)
    for i, v in enumerate(value):
        if not is_number(v):
            raise ProtocolError(f"must be a number, got {kind_of(v)}", field=f"{name}[{i}]")
        if isinstance(v, int) and abs(v) > 1e300:  # float() of it would overflow
            raise ProtocolError("is out of range (|value| <= 1e300)", field=f"{name}[{i}]")
        if not math.isfinite(v):  # 1e999 parses to inf
            raise ProtocolError(f"must be finite, got {v}", field=f"{name}[{i}]")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            bounds = f"[{lo:g}, {hi:g}]" if hi is not None else f">= {lo:g}"
            raise ProtocolError(f"{v} is outside {bounds}", field=f"{name}[{i}]")
    return np.array(value, dtype=float)


def integer(obj: dict, name: str, *, required: bool = False) -> int | None:
    value = obj.get(name)
    if value is None:
        if required:
            raise ProtocolError("missing", field=name)
        return None
    if type(value) is not int:
        raise ProtocolError(f"must be an integer, got {kind_of(value)}", field=name)
    if abs(value) > 2**53:
        raise ProtocolError("is out of range (|value| <= 2^53)", field=name)
    return value


def string(obj: dict, name: str, *, required: bool = False) -> str | None:
    value = obj.get(name)
    if value is None:
        if required:
            raise ProtocolError("missing", field=name)
        return None
    if not isinstance(value, str):
        raise ProtocolError(f"must be a string, got {kind_of(value)}", field=name)
    if len(value) > MAX_NAME:
        raise ProtocolError(f"is {len(value)} characters long; at most {MAX_NAME}", field=name)
    return value


def boolean(obj: dict, name: str, *, default: bool) -> bool:
    value = obj.get(name)
    if value is None:
        return default
    if not isinstance(value, bool):
        raise ProtocolError(f"must be true or false, got {kind_of(value)}", field=name)
    return value


def sender_time(obj: dict) -> float | None:
    """The optional sender's clock ``t`` [s]: a finite number of at most 1e300 (a longer integer would
    overflow a float)."""
    t = obj.get("t")
    if t is None:
        return None
    if not is_number(t):
        raise ProtocolError(f"must be a number [s], got {kind_of(t)}", field="t")
    if abs(t) > 1e300:
        raise ProtocolError("is out of range (|t| <= 1e300 s)", field="t")
    return float(t)
