"""The options of a live run checked before anything starts: rates, ports, durations, lag, period, input rate.

``dhkit run``, ``serve``, ``input``, ``view`` and ``plc-sim`` take these options by the same names; each bad value
is refused with one line naming its option (:class:`~dhkit.errors.InvalidParameterError`).
"""

from __future__ import annotations

import math

from dhkit.errors import InvalidParameterError
from dhkit.net.config import check_duration, check_port, check_rate

MAX_INPUT_RATE = 1000.0  # [Hz] an input client sends at most this often: asyncio's sleep resolution is about
# a millisecond, a joystick's USB report rate is at most 1 kHz, and faster inputs only queue up at the server


def check_options(
    *,
    rate: float | None = None,
    port: int | None = None,
    port_zero: bool = False,
    duration: float | None = None,
    lag: float | None = None,
    meshcat_port: int | None = None,
    every: float | None = None,
    period: float | None = None,
) -> None:
    """Refuse bad option values before anything starts, with one clear line naming the option."""
    if rate is not None:
        check_rate(rate, "--rate")
    if port is not None:
        check_port(port, "--port", allow_zero=port_zero)
    if meshcat_port is not None:
        check_port(meshcat_port, "--meshcat-port")
    check_duration(duration, "--duration")
    if lag is not None and not (math.isfinite(lag) and lag > 0):
        raise InvalidParameterError(f"--lag must be a time constant > 0 s (or left out: no lag), got {lag}")
    if every is not None and not (math.isfinite(every) and every > 0):
        raise InvalidParameterError(f"--every must be a finite number of seconds > 0, got {every}")
    if period is not None and not (math.isfinite(period) and period > 0):
        raise InvalidParameterError(f"--period must be a finite number of seconds > 0, got {period}")


def check_input_rate(rate: float, option: str = "--rate") -> None:
    """Refuse an input rate the client cannot keep, saying the limit."""
    if rate > MAX_INPUT_RATE:
        raise InvalidParameterError(
            f"{option} {rate:g} Hz is more than an input client can send; at most {MAX_INPUT_RATE:g} Hz"
        )
