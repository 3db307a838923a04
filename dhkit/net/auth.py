"""The token gate: a hello's token checked in constant time, and wrong guesses from one address throttled.

No I/O: the caller passes the time (``time.monotonic()``) and sleeps the :meth:`TokenGate.delay` itself.
"""

from __future__ import annotations

import hmac
import logging

# The server's own logger: its records (and the CLI's filters on them) are the server's.
log = logging.getLogger("dhkit.net.server")

TOKEN_FREE_TRIES = 2  # wrong tokens from one address before its hellos are slowed down
TOKEN_MAX_DELAY = 30.0  # [s] the longest wait imposed on a hello from an address that guessed wrong
TOKEN_FORGET = 600.0  # [s] an address's wrong tokens are forgotten after this long without one
TOKEN_ADDRESSES = 4096  # addresses remembered at most (the oldest is forgotten first): bounded memory


class TokenGate:
    """Admits a hello whose token is the server's (every hello, without a token configured)."""

    def __init__(self, token: str | None):
        self.token = token
        self._bad: dict[str, tuple[int, float]] = {}  # address -> (wrong tokens, last time)

    @property
    def required(self) -> bool:
        return bool(self.token)

    def admits(self, token: str | None) -> bool:
        """Whether ``token`` (a hello's, ``None`` when missing) opens the gate."""
        if not self.token:
            return True
        return token is not None and hmac.compare_digest(token.encode(), self.token.encode())

    def delay(self, ip: str, now: float) -> float:
        """How long a hello from ``ip`` waits [s]: 0 for the first tries, then doubling up to ``TOKEN_MAX_DELAY``."""
        count, last = self._bad.get(ip, (0, 0.0))
        if count and now - last > TOKEN_FORGET:
            del self._bad[ip]
            return 0.0
        if count < TOKEN_FREE_TRIES:
            return 0.0
        return min(TOKEN_MAX_DELAY, 0.5 * 2.0 ** (count - TOKEN_FREE_TRIES))

    def wrong(self, ip: str, peer: str, now: float, *, missing: bool) -> None:
        """Count (and log) a refused hello from ``ip``; a missing token is logged, not counted."""
        if missing:
            log.warning("refused %s: missing token", peer)
            return
        count, _ = self._bad.get(ip, (0, 0.0))
        count += 1
        if len(self._bad) >= TOKEN_ADDRESSES and ip not in self._bad:
            oldest = min(self._bad, key=lambda k: self._bad[k][1])
            del self._bad[oldest]
        self._bad[ip] = (count, now)
        wait = self.delay(ip, now)
        then = f"; its next hellos wait {wait:g} s" if wait else ""
        log.warning("refused %s: wrong token (%d wrong from %s%s)", peer, count, ip, then)

    def forget(self, ip: str) -> None:
        """A right token from ``ip``: its wrong ones are forgiven."""
        self._bad.pop(ip, None)
