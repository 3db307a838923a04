"""Lengths and durations as short text whose unit fits the magnitude (tables, HTML, plot titles).

A youBot's errors read in mm, a 40 m crane's in m; never scientific notation, and anything below a
micrometre (or a microsecond) is printed as 0: those are round-off, not a measurement.
"""

from __future__ import annotations

import math

FLOOR_M = 1e-6  # [m] lengths below 1 µm print as "0 mm"
FLOOR_S = 1e-6  # [s] durations below 1 µs print as "0 ms"


def _sig(value: float, digits: int) -> str:
    """``value`` with about ``digits`` significant digits, in fixed notation (no exponent)."""
    if value == 0:
        return "0"
    decimals = max(0, digits - 1 - math.floor(math.log10(abs(value))))
    text = f"{value:.{decimals}f}"
    return text.rstrip("0").rstrip(".") if "." in text else text  # "1.20" -> "1.2", "1.000" -> "1"


def _milli_or_unit(value: float | None, digits: int, floor: float, unit: str) -> str:
    """``value`` [unit] in milli-units below 1000 of them, else in units; below ``floor``: ``"0 m<unit>"``."""
    if value is None or not math.isfinite(value):
        return "-"
    a = abs(value)
    if a < floor:
        return f"0 m{unit}"
    if round(a * 1e3, max(0, digits - 1 - math.floor(math.log10(a * 1e3)))) < 1000:
        return f"{_sig(value * 1e3, digits)} m{unit}"
    return f"{_sig(value, digits)} {unit}"


def length_text(value: float | None, digits: int = 3) -> str:
    """A length [m] as ``"0 mm"``, ``"0.412 mm"``, ``"129 mm"``, ``"5.78 m"`` or ``"85983 m"``."""
    return _milli_or_unit(value, digits, FLOOR_M, "m")


def duration_text(value: float | None, digits: int = 3) -> str:
    """A duration [s] as ``"0 ms"``, ``"0.35 ms"``, ``"120 ms"`` or ``"1.38 s"``."""
    return _milli_or_unit(value, digits, FLOOR_S, "s")


__all__ = ["duration_text", "length_text"]
