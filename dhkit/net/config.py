"""How the server runs: its defaults and bounds, :class:`ServerConfig` (checked) and its TLS context.

The checks of the numbers a run takes (rate, duration, port) for the clients and the CLI live here too.
"""

from __future__ import annotations

import ipaddress
import math
import os
import ssl
from dataclasses import dataclass

import numpy as np

from dhkit.errors import InvalidParameterError
from dhkit.net import codec

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
DEFAULT_RATE = 50.0  # [Hz]
DEFAULT_DEADMAN = 0.25  # [s]
TOKEN_ENV = "DHKIT_TOKEN"
VIEW_QUEUE = 32  # messages a view may fall behind before its oldest are dropped
MAX_RATE = 1000.0  # [Hz] the loop's bound: above it a tick's own work (solve, encode, send) cannot keep up
DEFAULT_WATCH_RATE = 10.0  # [Hz] commands to a watching view (any view but the driving one)
DEFAULT_MAX_CLIENTS = 256  # connections at once; the next ones are refused with an error


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class ServerConfig:
    """How the server runs. ``rate`` [Hz], ``deadman`` [s], ``time_budget`` [s] per solve."""

    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    rate: float = DEFAULT_RATE
    deadman: float = DEFAULT_DEADMAN
    token: str | None = None
    record: str | None = None
    time_budget: float | None = None
    view_queue: int = VIEW_QUEUE
    max_line: int = codec.MAX_LINE
    watch_rate: float = DEFAULT_WATCH_RATE
    max_clients: int = DEFAULT_MAX_CLIENTS
    tls_cert: str | None = None
    tls_key: str | None = None

    def __post_init__(self):
        if not (self.rate > 0 and np.isfinite(self.rate)):
            raise InvalidParameterError(f"rate must be > 0 Hz, got {self.rate}")
        if self.rate > MAX_RATE:
            raise InvalidParameterError(
                f"rate {self.rate:g} Hz is more than the loop can keep: at most {MAX_RATE:g} Hz"
            )
        if not (np.isfinite(self.watch_rate) and 0 < self.watch_rate):
            raise InvalidParameterError(f"watch rate must be a finite number of Hz > 0, got {self.watch_rate}")
        if not 1 <= self.max_clients <= 100_000:
            raise InvalidParameterError(f"max clients must be in 1..100000, got {self.max_clients}")
        if (self.tls_cert is None) != (self.tls_key is None):
            raise InvalidParameterError("TLS needs both --tls-cert and --tls-key")
        if not self.deadman > 0:
            raise InvalidParameterError(f"deadman must be > 0 s, got {self.deadman}")
        if not 0 <= self.port <= 65535:
            raise InvalidParameterError(f"port must be in 0..65535, got {self.port}")
        if self.view_queue < 1:
            raise InvalidParameterError(f"view_queue must be >= 1, got {self.view_queue}")
        if not is_loopback(self.host) and not self.token:
            raise InvalidParameterError(
                f"binding {self.host} exposes the robot beyond this machine: give --token "
                f"(or set {TOKEN_ENV}); every client must then present it in its hello"
            )
        if not is_loopback(self.host) and not self.tls_cert:
            raise InvalidParameterError(
                f"binding {self.host} would send the token in clear beyond this machine: give --tls-cert "
                "and --tls-key (clients then connect with --tls-ca)"
            )

    def ssl_context(self) -> ssl.SSLContext | None:
        """The server's TLS context (``None`` without a certificate); a bad file is one clear error."""
        if not self.tls_cert:
            return None
        ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
        ctx.minimum_version = ssl.TLSVersion.TLSv1_2
        for option, name in (("--tls-cert", self.tls_cert), ("--tls-key", self.tls_key)):
            if name and not os.path.isfile(name):  # ssl's FileNotFoundError does not name the file
                raise InvalidParameterError(f"{option}: cannot read {name}: no such file")
        try:
            ctx.load_cert_chain(self.tls_cert, self.tls_key)
        except (ssl.SSLError, OSError) as exc:
            raise InvalidParameterError(
                f"TLS: {self.tls_cert} / {self.tls_key} is not a PEM certificate and its key ({exc})"
            ) from None
        return ctx

    @property
    def period(self) -> float:
        return 1.0 / self.rate

    @property
    def watch_every(self) -> int:
        """A watcher gets one tick in this many (1: every tick)."""
        return max(1, round(self.rate / self.watch_rate))


def token_from_env(token: str | None) -> str | None:
    """The ``--token`` value, else the ``DHKIT_TOKEN`` environment variable, else ``None``."""
    return token or os.environ.get(TOKEN_ENV) or None


def check_rate(rate: float, what: str = "rate", *, limit: float = MAX_RATE) -> float:
    """``rate`` [Hz] must be a finite number > 0 and at most ``limit`` (what the loops can keep)."""
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
        raise InvalidParameterError(f"{what} must be a finite number of Hz > 0, got {rate}")
    if rate > limit:
        raise InvalidParameterError(f"{what} {rate:g} Hz is more than the loop can keep: at most {limit:g} Hz")
    return float(rate)


def check_duration(duration: float | None, what: str = "duration") -> float | None:
    """``duration`` [s] is ``None`` (no limit) or a finite number >= 0."""
    if duration is not None and not (math.isfinite(duration) and duration >= 0):
        raise InvalidParameterError(f"{what} must be a finite number of seconds >= 0, got {duration}")
    return duration


def check_port(port: int, what: str = "port", *, allow_zero: bool = False) -> int:
    """A TCP port: 1..65535 (0 too where the system picks a free one)."""
    lowest = 0 if allow_zero else 1
    if not lowest <= port <= 65535:
        valid = "0 (any free port) or 1..65535" if allow_zero else "1..65535"
        raise InvalidParameterError(f"{what} must be {valid}, got {port}")
    return port
