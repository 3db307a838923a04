"""A client's side of one connection to the server: connect (TLS), hello and welcome, send, receive, close.

Also the client's errors (refused, the server gone) and why a server closed a connection, in one line.
"""

from __future__ import annotations

import asyncio
import logging
import os
import ssl

from dhkit.errors import DHKitError, InvalidParameterError
from dhkit.net import codec
from dhkit.net import protocol as proto
from dhkit.net.config import check_port

log = logging.getLogger(__name__)


class ConnectionRefused(DHKitError):
    """The server refused this client (wrong token, another input driving, bad hello) or is not there."""


class ServerClosed(DHKitError):
    """The server closed the connection (it stopped, or closed this client after too many errors)."""


TLS_CA_ENV = "DHKIT_TLS_CA"


def client_ssl_context(tls_ca: str | None) -> ssl.SSLContext | None:
    """A TLS context trusting the certificate authority (or self-signed certificate) in ``tls_ca``
    (default: the file named by the ``DHKIT_TLS_CA`` environment variable; neither: plain TCP)."""
    tls_ca = tls_ca or os.environ.get(TLS_CA_ENV) or None
    if tls_ca is None:
        return None
    try:
        ctx = ssl.create_default_context(cafile=tls_ca)
    except FileNotFoundError:
        raise InvalidParameterError(f"--tls-ca: cannot read {tls_ca}: no such file") from None
    except (ssl.SSLError, OSError) as exc:
        raise InvalidParameterError(f"--tls-ca: {tls_ca} is not a PEM certificate ({exc})") from None
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    return ctx


def closed_reason(statuses: list[dict], errors: list[dict], where: str) -> str:
    """Why the server closed this client's connection, in one line, from the last things it said."""
    for msg in reversed(errors):
        if msg.get("fatal"):
            return f"the server at {where} closed the connection: {msg.get('message')}"
    for msg in reversed(statuses):
        if msg.get("event") == "taken_over":
            return f"{msg.get('message')}; this client stops (the server at {where} closed its connection)"
        if msg.get("event") == "stopping":
            return f"the server at {where} stopped and closed the connection"
    return f"the server at {where} closed the connection without a word (killed, crashed or unreachable)"


class ClientConnection:
    """A newline-delimited JSON connection that said hello and got its welcome."""

    def __init__(
        self,
        host: str,
        port: int,
        role: str,
        *,
        token: str | None,
        takeover: bool = False,
        feedback: bool = True,
        name: str = "",
        tls_ca: str | None = None,
        server_hostname: str | None = None,
    ):
        check_port(port)
        self.host, self.port, self.role = host, port, role
        self.ssl = client_ssl_context(tls_ca)
        self.server_hostname = server_hostname
        self.hello = {"type": "hello", "version": proto.PROTOCOL_VERSION, "role": role, "name": name}
        if token:
            self.hello["token"] = token
        if takeover:
            self.hello["takeover"] = True
        if not feedback:
            self.hello["feedback"] = False
        self.reader: asyncio.StreamReader | None = None
        self.writer: asyncio.StreamWriter | None = None
        self.welcome: dict | None = None

    async def open(self, timeout: float = 5.0) -> dict:
        tls = {}
        if self.ssl is not None:
            tls = {
                "ssl": self.ssl,
                "server_hostname": self.server_hostname or self.host,
                "ssl_handshake_timeout": timeout,
            }
        try:
            self.reader, self.writer = await asyncio.wait_for(
                asyncio.open_connection(self.host, self.port, limit=codec.MAX_LINE * 4, **tls), timeout
            )
        except ssl.SSLCertVerificationError as exc:
            raise ConnectionRefused(
                f"TLS: the server at {self.host}:{self.port} is not the one --tls-ca vouches for ({exc.verify_message})"
            ) from None
        except ssl.SSLError as exc:
            raise ConnectionRefused(
                f"TLS with {self.host}:{self.port} failed ({exc.reason or exc}); does the server use TLS?"
            ) from None
        except (OSError, asyncio.TimeoutError) as exc:
            raise ConnectionRefused(
                f"cannot connect to {self.host}:{self.port}: {exc or 'timed out'}; is `dhkit serve` running?"
            ) from None
        await self.send(self.hello)
        while True:
            try:
                msg = await asyncio.wait_for(self.recv(), timeout)
            except asyncio.TimeoutError:
                raise ConnectionRefused(
                    f"{self.host}:{self.port} did not answer the hello within {timeout:g} s"
                    + ("" if self.ssl else "; if the server uses TLS, give --tls-ca")
                ) from None
            if msg is None:
                raise ConnectionRefused(
                    f"{self.host}:{self.port} closed the connection during the handshake"
                    + ("" if self.ssl else " (if the server uses TLS, give --tls-ca)")
                )
            if msg.get("type") == "welcome":
                self.welcome = msg
                return msg
            if msg.get("type") == "error":
                field = msg.get("field")
                raise ConnectionRefused(
                    f"server refused the {self.role} client: "
                    + (f"{field}: " if field else "")
                    + str(msg.get("message"))
                )

    async def send(self, message: dict) -> None:
        """Send one message; :class:`ServerClosed` when the server has gone."""
        if self.writer is None or self.writer.is_closing():
            raise ServerClosed(f"{self.host}:{self.port} closed the connection")
        try:
            self.writer.write(codec.encode(message))
            await self.writer.drain()
        except (ConnectionError, OSError) as exc:
            raise ServerClosed(f"{self.host}:{self.port} closed the connection ({exc})") from None

    async def recv(self) -> dict | None:
        """The next message, or ``None`` when the server closed the connection."""
        try:
            line = await self.reader.readline()
        except (ConnectionError, ValueError, ssl.SSLError):
            return None
        if not line:
            return None
        try:
            return codec.decode_line(line.rstrip(b"\r\n"))
        except DHKitError as exc:
            log.warning("unreadable message from the server: %s", exc)
            return {"type": "error", "field": None, "message": f"unreadable server message: {exc}"}

    async def close(self) -> None:
        if self.writer is None:
            return
        try:
            self.writer.write(codec.encode({"type": "bye"}))
            await self.writer.drain()
        except (ConnectionError, OSError, RuntimeError):
            pass
        self.writer.close()
        try:
            await asyncio.wait_for(self.writer.wait_closed(), 1.0)
        except (ConnectionError, OSError, asyncio.TimeoutError):
            pass
        self.writer = None
