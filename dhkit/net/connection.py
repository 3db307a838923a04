"""One client's connection on the server: its outgoing queue and drop policy, its error budget, reader and sender.

The asyncio half of a client: :meth:`Connection.serve` reads lines (an over-long one skipped, not
fatal) and hands each to the server, while a sender task writes the queue out; the session's rules
are not here (:mod:`dhkit.net.session_core`).
"""

from __future__ import annotations

import asyncio
import collections
import logging
import ssl
from collections.abc import Callable

from dhkit.errors import ProtocolError
from dhkit.net import codec
from dhkit.net import protocol as proto
from dhkit.net.session_core import Peer

# The server's own logger: its records (and the CLI's filters on them) are the server's.
log = logging.getLogger("dhkit.net.server")

READ_CHUNK = 4096
MAX_ERRORS = 256  # malformed messages in a row before a client is disconnected (docs/protocol.md, Errors)
MAX_UNREAD_ERRORS = 1024  # errors queued, not yet sent, before a client that does not read is disconnected
HELLO_TIMEOUT = 10.0  # [s] a connection that has not said a valid hello by then is closed


class Connection(Peer):
    """One connection: its role once it said hello (a :class:`Peer`), and its outgoing queue.

    Commands and status messages are droppable: at most ``queue_size`` of them wait, and a new one
    drops the oldest, so the newest command always goes out. Errors (and the welcome) are never
    dropped: the client that caused an error always hears about it; ``MAX_ERRORS`` bounds them.
    Once ``closing``, nothing more is queued; ``why`` says why it ended (for the one log line).
    """

    def __init__(self, reader, writer, queue_size: int):
        peer = writer.get_extra_info("peername")
        super().__init__(f"{peer[0]}:{peer[1]}" if isinstance(peer, tuple) else str(peer),
                         peer[0] if isinstance(peer, tuple) else str(peer))
        self.reader, self.writer = reader, writer
        self.queue_size = queue_size
        self._items: collections.deque = collections.deque()  # (bytes | None, droppable)
        self._droppable = 0
        self._ready = asyncio.Event()
        self.dropped = 0
        self.errors = 0
        self.errors_in_a_row = 0
        self.closing = False
        self.phase = 0  # a watcher gets the ticks whose seq % watch_every == phase
        self.full_since: float | None = None
        self.high_water = 1 << 16  # [bytes] the transport's buffer above which messages queue (and drop)

    @property
    def pending_errors(self) -> int:
        return len(self._items) - self._droppable

    @property
    def backlog(self) -> int:
        """Droppable messages waiting."""
        return self._droppable

    def send(self, message: dict | bytes, *, droppable: bool = True) -> None:
        """Queue a message (a dict, or a line already encoded); a droppable one over ``queue_size``
        waiting drops the oldest droppable one."""
        if self.closing:
            return
        data = message if isinstance(message, bytes) else codec.encode(message)
        transport = getattr(self.writer, "transport", None)
        if (
            not self._items
            and transport is not None
            and not transport.is_closing()
            and transport.get_write_buffer_size() < self.high_water
        ):
            # Nothing waiting and room in the socket: straight to it, no task switch (order is kept,
            # since the queue is empty); otherwise the queue and its sender task, below.
            transport.write(data)
            return
        if droppable:
            if self._droppable >= self.queue_size:
                for i, (_, can_drop) in enumerate(self._items):
                    if can_drop:
                        del self._items[i]
                        self._droppable -= 1
                        self.dropped += 1
                        break
            self._droppable += 1
        self._items.append((data, droppable))
        self._ready.set()

    def error(self, exc: ProtocolError | str, *, fatal: bool = False) -> bool:
        """Answer a bad message; never dropped. ``MAX_ERRORS`` in a row, or not yet delivered (a client
        that does not read), end with a fatal error and the connection closed. False once closing."""
        if self.closing:
            return False
        self.errors += 1
        self.errors_in_a_row += 1
        self.send(proto.error_message(exc, fatal=fatal), droppable=False)
        if not fatal and (self.errors_in_a_row >= MAX_ERRORS or self.pending_errors >= MAX_UNREAD_ERRORS):
            self.why = self.why or f"too many errors: {self.errors_in_a_row} in a row, {self.pending_errors} unread"
            self.send(
                proto.error_message(f"{MAX_ERRORS} errors in a row (or unread); closing this connection", fatal=True),
                droppable=False,
            )
            fatal = True
        if fatal:
            self.close_soon()
        return True

    async def next_message(self) -> bytes | None:
        """The next queued line, or ``None`` once the connection is to close."""
        while not self._items:
            self._ready.clear()
            await self._ready.wait()
        data, droppable = self._items.popleft()
        if droppable:
            self._droppable -= 1
        return data

    def pending(self) -> list[bytes | None]:
        """What is queued, oldest first (for tests)."""
        return [data for data, _ in self._items]

    def close_soon(self, why: str | None = None) -> None:
        """Stop accepting messages; the sender flushes what is queued, then closes the connection."""
        if self.why is None and why is not None:
            self.why = why
        if self.closing:
            return
        self.closing = True
        self._items.append((None, False))  # the sender's sign to close
        self._ready.set()

    def abort(self, why: str) -> None:
        """Gone or hopeless: drop what is queued and reset the connection now (nothing more is written)."""
        if self.why is None:
            self.why = why
        self.closing = True
        self._items.clear()
        self._droppable = 0
        self._items.append((None, False))
        self._ready.set()
        transport = self.writer.transport
        if transport is not None and not transport.is_closing():
            transport.abort()

    # ---- the asyncio side ----------------------------------------------------------------------------
    async def serve(
        self,
        on_line: Callable[[Connection, bytes], None],
        on_error: Callable[..., None],
        on_gone: Callable[[Connection], None],
        *,
        max_line: int,
        hello_delay: Callable[[Connection], float] = lambda conn: 0.0,
    ) -> None:
        """Read and write until either side ends; ``on_gone`` is told once the connection is lost or done.

        ``on_line(conn, line)`` gets each non-empty line; ``on_error(conn, error, fatal=...)`` answers a bad
        one; ``hello_delay(conn)`` [s] is waited before each line of a connection that has not said hello."""
        sender = asyncio.create_task(self._sender(on_gone))
        reading = asyncio.create_task(self._reader(on_line, on_error, max_line, hello_delay))
        try:
            # The reader ends at EOF; the sender ends when the server closes this client (close_soon),
            # which must also end the reader (a client that never closes its side).
            await asyncio.wait({reading, sender}, return_when=asyncio.FIRST_COMPLETED)
            if not reading.done():
                reading.cancel()
            try:
                await reading
            except asyncio.CancelledError:
                pass
            except (ConnectionError, asyncio.IncompleteReadError, OSError) as exc:
                self.why = self.why or f"connection lost ({type(exc).__name__})"
            except Exception:  # a bug must not kill the server: log it, drop this client, keep serving
                log.exception("client %s: unexpected error; closing that connection", self.peer)
                self.why = self.why or "the server failed on its message (a bug, logged)"
        finally:
            if not reading.done():
                reading.cancel()
            on_gone(self)
            self.close_soon()
            try:
                await asyncio.wait_for(asyncio.shield(sender), 0.5)  # a final error or refusal reaches it
            except (asyncio.TimeoutError, asyncio.CancelledError, ConnectionError):
                sender.cancel()
            self.writer.close()
            try:
                await asyncio.wait_for(self.writer.wait_closed(), 0.5)
            except (ConnectionError, OSError, asyncio.TimeoutError, asyncio.CancelledError, ssl.SSLError):
                self.writer.transport.abort()

    async def _sender(self, on_gone: Callable[[Connection], None]) -> None:
        try:
            while True:
                data = await self.next_message()
                if data is None:
                    break
                self.writer.write(data)
                await self.writer.drain()
        except (ConnectionError, OSError) as exc:
            # Gone: forget it now, not when its reader notices (nothing is queued for it again).
            self.why = self.why or f"connection lost ({exc.strerror or type(exc).__name__})"
            self.closing = True
            on_gone(self)
        finally:
            self.writer.close()  # also ends the reader of a client closed by the server

    async def _reader(self, on_line, on_error, limit: int, hello_delay) -> None:
        """Read lines ourselves so an over-long line is skipped, not fatal."""
        buffer = b""
        skipping = False
        loop = asyncio.get_running_loop()
        hello_deadline = loop.time() + HELLO_TIMEOUT
        while not self.closing:
            if self.hello is None:
                try:
                    chunk = await asyncio.wait_for(self.reader.read(READ_CHUNK), hello_deadline - loop.time())
                except asyncio.TimeoutError:
                    self.why = f"dropped: no valid hello within {HELLO_TIMEOUT:g} s"
                    on_error(self, f"no valid hello within {HELLO_TIMEOUT:g} s; closing", fatal=True)
                    return
            else:
                chunk = await self.reader.read(READ_CHUNK)
            if not chunk:
                self.why = self.why or "closed the connection"
                return
            buffer += chunk
            while True:
                nl = buffer.find(b"\n")
                if nl < 0:
                    if len(buffer) > limit and not skipping:
                        on_error(self, ProtocolError(codec.line_limit_message(limit)))
                        skipping = True
                    if skipping:
                        buffer = b""
                    break
                line, buffer = buffer[:nl], buffer[nl + 1 :]
                if skipping:
                    skipping = False
                    continue
                if len(line) > limit:
                    on_error(self, ProtocolError(codec.line_limit_message(limit)))
                    continue
                line = line.strip()
                if line:
                    if self.hello is None:
                        delay = hello_delay(self)
                        if delay > 0:  # this address guessed wrong before: every hello of its waits
                            await asyncio.sleep(delay)
                            if self.closing:
                                return
                    on_line(self, line)
                if self.closing:
                    return


async def refuse(writer, message: str) -> None:
    """Say one fatal error to a connection never served (the server is full) and close it."""
    try:
        writer.write(codec.encode(proto.error_message(message, fatal=True)))
        writer.close()
        await asyncio.wait_for(writer.wait_closed(), 0.5)
    except (ConnectionError, OSError, asyncio.TimeoutError):
        writer.transport.abort()
