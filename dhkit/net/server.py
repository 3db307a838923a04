"""The control server: the paper's loop (its Fig. 1) over TCP, one robot per server.

Each tick it takes the latest input, runs :meth:`Controller.step` with the latest ``theta_a`` reported
by the view, and sends the command to every view. Safety and robustness:

- one input client drives at a time (a second one is refused unless its hello asks to take over);
- the dead man: no input for ``deadman`` seconds (or the input client gone) holds the robot;
- the driving view gone (killed, disconnected), the robot holds at its last reported state and every
  client is told; a view that comes back resumes from the state it reports;
- the driving view (the one whose state is the robot's) gets every tick; every other view (a watcher)
  gets commands at ``watch_rate`` Hz, spread over the ticks, and loses its oldest when it falls behind;
  a tick is serialised once, whatever the number of views; a watcher that reads nothing for
  ``WATCHER_STALL`` seconds is dropped; at most ``max_clients`` connections, the rest are refused;
- a client that is gone is forgotten at once and logged once, with who it was and why it left;
- the solver runs in a worker thread with a bounded time per tick, so the event loop keeps reading
  sockets; if a solve still overruns, the last command is repeated (``stale``) to keep the rate;
- every message is validated; a bad one gets an ``error`` naming the field, never a crash; errors to
  the client that caused them are never dropped, but ``MAX_ERRORS`` in a row (or
  ``MAX_UNREAD_ERRORS`` it does not read) disconnect it with a final fatal error;
- binds 127.0.0.1 by default; any other address needs a token that every client must present, and
  TLS (``tls_cert``/``tls_key``) so that the token never travels in clear; wrong tokens from one
  address are answered ever more slowly and logged.

Ticks run at ``rate`` Hz, input or not; an input arriving between two ticks may take the next
tick's slot early, so it does not wait for the timer (still at most ``rate`` ticks per second).
"""

from __future__ import annotations

import asyncio
import collections
import concurrent.futures
import hmac
import ipaddress
import json
import logging
import os
import socket
import ssl
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from dhkit.control.controller import Command, Controller
from dhkit.control.mapping import ControlInput, Mapping
from dhkit.errors import DHKitError, InvalidParameterError, ProtocolError
from dhkit.jsonable import jsonable
from dhkit.net import protocol as proto
from dhkit.net.notices import LagWatch, ReachWatch

log = logging.getLogger(__name__)

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
DEFAULT_RATE = 50.0  # [Hz]
DEFAULT_DEADMAN = 0.25  # [s]
TOKEN_ENV = "DHKIT_TOKEN"
VIEW_QUEUE = 32  # messages a view may fall behind before its oldest are dropped
INPUT_QUEUE = 64
READ_CHUNK = 4096
MAX_ERRORS = 256  # malformed messages in a row before a client is disconnected (docs/protocol.md, Errors)
STOP_FLUSH_S = 2.0  # [s] at stop, how long connection handlers get to flush their last messages and close
MAX_UNREAD_ERRORS = 1024  # errors queued, not yet sent, before a client that does not read is disconnected
MAX_RATE = 1000.0  # [Hz] the loop's bound: above it a tick's own work (solve, encode, send) cannot keep up
DEFAULT_WATCH_RATE = 10.0  # [Hz] commands to a watching view (any view but the driving one)
DEFAULT_MAX_CLIENTS = 256  # connections at once; the next ones are refused with an error
WATCHER_QUEUE = 4  # commands a watcher may fall behind before its oldest are dropped
WATCHER_STALL = 10.0  # [s] a watcher whose queue stays full this long (it reads nothing) is dropped
WATCHER_WRITE_BUFFER = 16384  # [bytes] a watcher's transport buffer high-water mark
HELLO_TIMEOUT = 10.0  # [s] a connection that has not said a valid hello by then is closed
TOKEN_FREE_TRIES = 2  # wrong tokens from one address before its hellos are slowed down
TOKEN_MAX_DELAY = 30.0  # [s] the longest wait imposed on a hello from an address that guessed wrong
SWAY_RETUNE = 0.05  # the anti-sway frequency moved by more than this fraction: a new ``anti_sway`` status event
TOKEN_FORGET = 600.0  # [s] an address's wrong tokens are forgotten after this long without one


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
    max_line: int = proto.MAX_LINE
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


class Recorder:
    """JSON lines, one per input, state, command and event, flushed as written (a crash loses nothing).

    Every line: ``{"t": seconds since the recording started, "kind": ..., ...}``. ``command`` lines
    carry the controller call that produced them (``call``), so :func:`dhkit.devices.replay.replay_commands`
    can re-run it offline and compare.
    """

    def __init__(self, path: str | Path, header: dict):
        self.path = Path(path)
        try:
            # One os.write per line: a process killed (even with SIGKILL) never leaves half a line.
            self._fd: int | None = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND, 0o644)
        except OSError as exc:
            raise InvalidParameterError(f"cannot write the recording {self.path}: {exc.strerror}") from None
        self._start = time.monotonic()
        self.write("header", **header)

    def write(self, kind: str, **fields) -> None:
        if self._fd is None:
            return
        line = {"t": round(time.monotonic() - self._start, 6), "kind": kind, **fields}
        os.write(self._fd, (json.dumps(jsonable(line), separators=(",", ":")) + "\n").encode("utf-8"))

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


class _Client:
    """One connection: its role once it said hello, and its outgoing queue.

    Commands and status messages are droppable: at most ``queue_size`` of them wait, and a new one
    drops the oldest, so the newest command always goes out. Errors (and the welcome) are never
    dropped: the client that caused an error always hears about it; ``MAX_ERRORS`` bounds them.
    Once ``closing``, nothing more is queued; ``why`` says why it ended (for the one log line).
    """

    def __init__(self, reader, writer, queue_size: int):
        self.reader, self.writer = reader, writer
        peer = writer.get_extra_info("peername")
        self.peer = f"{peer[0]}:{peer[1]}" if isinstance(peer, tuple) else str(peer)
        self.ip = peer[0] if isinstance(peer, tuple) else str(peer)
        self.hello: proto.Hello | None = None
        self.queue_size = queue_size
        self._items: collections.deque = collections.deque()  # (bytes | None, droppable)
        self._droppable = 0
        self._ready = asyncio.Event()
        self.dropped = 0
        self.errors = 0
        self.errors_in_a_row = 0
        self.closing = False
        self.why: str | None = None
        self.phase = 0  # a watcher gets the ticks whose seq % watch_every == phase
        self.full_since: float | None = None
        self.last_state_seq: int | None = None
        self.high_water = 1 << 16  # [bytes] the transport's buffer above which messages queue (and drop)

    @property
    def role(self) -> str | None:
        return self.hello.role if self.hello else None

    @property
    def who(self) -> str:
        """``peer (role 'name')`` for the log."""
        if self.hello is None:
            return f"{self.peer} (no hello)"
        return f"{self.peer} ({self.role}" + (f" '{self.hello.name}')" if self.hello.name else ")")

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
        data = message if isinstance(message, bytes) else proto.encode(message)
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


class ControlServer:
    """The server for one robot. ``await start()``, then ``await serve_forever()`` or ``await stop()``.

    ``controller`` defaults to ``Controller(robot, solver, mapping, mode=mode)``.
    """

    def __init__(
        self,
        robot,
        *,
        solver="dls",
        mapping: Mapping | None = None,
        mode: str = "position",
        config: ServerConfig | None = None,
        controller: Controller | None = None,
    ):
        self.robot = robot
        self.config = config or ServerConfig()
        # The solver's budget is half the nominal tick, whatever an early tick's measured dt.
        budget = self.config.time_budget if self.config.time_budget is not None else 0.5 * self.config.period
        self.controller = controller or Controller(robot, solver, mapping, mode=mode, time_budget=budget)
        self.dims = proto.Dimensions.for_robot(robot)
        self._server: asyncio.base_events.Server | None = None
        self._clients: set[_Client] = set()
        self._driver: _Client | None = None
        self._views: list[_Client] = []  # in connection order; the first with feedback is the robot
        self._input: ControlInput | None = None
        self._input_seq: int | None = None
        self._input_time = -np.inf
        self._input_event: asyncio.Event | None = None
        self._state: proto.StateMsg | None = None
        self._state_from: _Client | None = None
        self._lost_view: str | None = None  # the driving view that left, until another reports
        self._need_sync = False
        self._last: Command | None = None
        self._seq = 0
        self._held_for: str | None = None
        self._loop_task: asyncio.Task | None = None
        self._pool: concurrent.futures.ThreadPoolExecutor | None = None
        self._recorder: Recorder | None = None
        self._stopped: asyncio.Event | None = None
        self._handlers: set[asyncio.Task] = set()
        self._phases = 0  # the next watcher's phase (spreads the watchers over the ticks)
        self._bad_tokens: dict[str, tuple[int, float]] = {}  # address -> (wrong tokens, last time)
        self._robot_file = proto.robot_file(robot)  # the views' welcome carries it: they build the robot from it
        # what the operator is told about the loop (dhkit.net.notices): out of reach, falling behind
        self._reach = ReachWatch(self.controller.solver.tolerance)
        self._lag = LagWatch(self.config.period)
        self.stats = {
            "ticks": 0,
            "overruns": 0,
            "stale": 0,
            "late": 0,
            "errors": 0,
            "refused": 0,
            "full": 0,
            "watcher_drops": 0,
        }

    # ---- lifecycle ----------------------------------------------------------------------------------
    @property
    def address(self) -> tuple[str, int]:
        """``(host, port)`` actually bound (the port is chosen by the system when configured as 0)."""
        if self._server is None:
            raise DHKitError("the server is not started")
        host, port = self._server.sockets[0].getsockname()[:2]
        return host, port

    async def start(self) -> tuple[str, int]:
        self._input_event = asyncio.Event()
        self._stopped = asyncio.Event()
        self._pool = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="dhkit-solve")
        # The solver thread keeps the GIL up to the switch interval (5 ms) while the loop's thread waits: at
        # 500 Hz 2.5 ticks. A tenth of a tick keeps the loop's timers and reads on time (the process's setting).
        sys.setswitchinterval(min(sys.getswitchinterval(), 0.1 * self.config.period))
        if self.config.record:
            self._recorder = Recorder(
                self.config.record,
                {
                    "version": proto.PROTOCOL_VERSION,
                    "robot": proto.robot_info(self.robot),
                    "solver": self.controller.solver.name,
                    "rate": self.config.rate,
                    "mode": self.controller.mode,
                    "mapping": self.controller.mapping.to_json(),
                },
            )
        context = self.config.ssl_context()  # a bad certificate fails before the warm-up
        # A first solve builds solver caches (sample tables, archives) before any client is waiting.
        await asyncio.get_running_loop().run_in_executor(self._pool, self.controller.warm_up)
        try:
            self._server = await asyncio.start_server(
                self._handle,
                self.config.host,
                self.config.port,
                limit=self.config.max_line + 2,
                ssl=context,
                ssl_handshake_timeout=5.0 if context else None,
            )
        except OSError as exc:
            # asyncio's message repeats the address ("error while attempting to bind on address (...): ...");
            # the errno's own text is the part worth reading
            reason = os.strerror(exc.errno).lower() if exc.errno else (exc.strerror or str(exc))
            raise InvalidParameterError(f"cannot listen on {self.config.host}:{self.config.port}: {reason}") from None
        self._loop_task = asyncio.create_task(self._run_loop(), name="dhkit-control-loop")
        log.info(
            "serving %s on %s:%d%s at %g Hz with %s",
            self.robot.name,
            *self.address,
            " (TLS)" if context else "",
            self.config.rate,
            self.controller.solver.name,
        )
        return self.address

    async def serve_forever(self) -> None:
        await self._stopped.wait()

    async def stop(self) -> None:
        if self._stopped is None or self._stopped.is_set():
            return
        if self._loop_task:
            self._loop_task.cancel()
            try:
                await self._loop_task
            except asyncio.CancelledError:
                pass
        if self._server:
            self._server.close()
        self._broadcast_status("stopping", "the server is stopping")
        for client in list(self._clients):
            client.close_soon("the server stopped")
        # Every connection handler ends by itself (flush, close): a handler cancelled from outside
        # would make asyncio's stream callback print a CancelledError traceback (Python 3.11/3.12).
        # They normally end within a tick; on a loaded CPU 0.5 s was too short and the 'stopping'
        # status was lost (clients said the server closed "without a word"), so wait up to 2 s.
        if self._handlers:
            await asyncio.wait(set(self._handlers), timeout=STOP_FLUSH_S)
        if self._server:
            try:
                await asyncio.wait_for(self._server.wait_closed(), 0.3)
            except asyncio.TimeoutError:
                pass
        if self._pool:  # a solve still running ends by its own time budget; nobody waits for it here
            self._pool.shutdown(wait=False, cancel_futures=True)
        if self._recorder:
            self._recorder.write("event", event="stopped", stats=self.stats)
            self._recorder.close()
        self._stopped.set()

    async def __aenter__(self):
        await self.start()
        return self

    async def __aexit__(self, *exc):
        await self.stop()

    # ---- connections ------------------------------------------------------------------------------
    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        self._handlers.add(task)
        try:
            await self._serve_client(reader, writer)
        except asyncio.CancelledError:
            # Cancelled from outside (the event loop shutting down): the connection is closed below;
            # ending normally keeps asyncio's stream callback from printing a traceback.
            writer.close()
        finally:
            self._handlers.discard(task)

    async def _serve_client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        if len(self._clients) >= self.config.max_clients:  # refused before it costs anything more
            self.stats["full"] += 1
            if self.stats["full"] == 1 or self.stats["full"] % 100 == 0:
                log.warning("refused a connection: %d clients (the cap); %d refused so far",
                            self.config.max_clients, self.stats["full"])
            try:
                writer.write(
                    proto.encode(
                        proto.error_message(
                            f"the server is full: {self.config.max_clients} connections (dhkit serve --max-clients)",
                            fatal=True,
                        )
                    )
                )
                writer.close()
                await asyncio.wait_for(writer.wait_closed(), 0.5)
            except (ConnectionError, OSError, asyncio.TimeoutError):
                writer.transport.abort()
            return
        client = _Client(reader, writer, self.config.view_queue)
        self._clients.add(client)
        sender = asyncio.create_task(self._sender(client))
        reading = asyncio.create_task(self._reader(client))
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
                client.why = client.why or f"connection lost ({type(exc).__name__})"
            except Exception:  # a bug must not kill the server: log it, drop this client, keep serving
                log.exception("client %s: unexpected error; closing that connection", client.peer)
                client.why = client.why or "the server failed on its message (a bug, logged)"
        finally:
            if not reading.done():
                reading.cancel()
            self._disconnect(client)
            client.close_soon()
            try:
                await asyncio.wait_for(asyncio.shield(sender), 0.5)  # a final error or refusal reaches it
            except (asyncio.TimeoutError, asyncio.CancelledError, ConnectionError):
                sender.cancel()
            writer.close()
            try:
                await asyncio.wait_for(writer.wait_closed(), 0.5)
            except (ConnectionError, OSError, asyncio.TimeoutError, asyncio.CancelledError, ssl.SSLError):
                writer.transport.abort()

    async def _sender(self, client: _Client) -> None:
        try:
            while True:
                data = await client.next_message()
                if data is None:
                    break
                client.writer.write(data)
                await client.writer.drain()
        except (ConnectionError, OSError) as exc:
            # Gone: forget it now, not when its reader notices (nothing is queued for it again).
            client.why = client.why or f"connection lost ({exc.strerror or type(exc).__name__})"
            client.closing = True
            self._disconnect(client)
        finally:
            client.writer.close()  # also ends the reader of a client closed by the server

    async def _reader(self, client: _Client) -> None:
        """Read lines ourselves so an over-long line is skipped, not fatal."""
        buffer = b""
        skipping = False
        limit = self.config.max_line
        loop = asyncio.get_running_loop()
        hello_deadline = loop.time() + HELLO_TIMEOUT
        while not client.closing:
            if client.hello is None:
                try:
                    chunk = await asyncio.wait_for(client.reader.read(READ_CHUNK), hello_deadline - loop.time())
                except asyncio.TimeoutError:
                    client.why = f"dropped: no valid hello within {HELLO_TIMEOUT:g} s"
                    self._error(client, f"no valid hello within {HELLO_TIMEOUT:g} s; closing", fatal=True)
                    return
            else:
                chunk = await client.reader.read(READ_CHUNK)
            if not chunk:
                client.why = client.why or "closed the connection"
                return
            buffer += chunk
            while True:
                nl = buffer.find(b"\n")
                if nl < 0:
                    if len(buffer) > limit and not skipping:
                        self._error(client, ProtocolError(proto.line_limit_message(limit)))
                        skipping = True
                    if skipping:
                        buffer = b""
                    break
                line, buffer = buffer[:nl], buffer[nl + 1 :]
                if skipping:
                    skipping = False
                    continue
                if len(line) > limit:
                    self._error(client, ProtocolError(proto.line_limit_message(limit)))
                    continue
                line = line.strip()
                if line:
                    if client.hello is None and self.config.token:
                        delay = self._token_delay(client.ip)
                        if delay > 0:  # this address guessed wrong before: every hello of its waits
                            await asyncio.sleep(delay)
                            if client.closing:
                                return
                    self._on_line(client, line)
                if client.closing:
                    return

    def _token_delay(self, ip: str) -> float:
        """How long a hello from ``ip`` waits: 0 for the first tries, then doubling up to ``TOKEN_MAX_DELAY``."""
        count, last = self._bad_tokens.get(ip, (0, 0.0))
        if count and time.monotonic() - last > TOKEN_FORGET:
            del self._bad_tokens[ip]
            return 0.0
        if count < TOKEN_FREE_TRIES:
            return 0.0
        return min(TOKEN_MAX_DELAY, 0.5 * 2.0 ** (count - TOKEN_FREE_TRIES))

    def _wrong_token(self, client: _Client, missing: bool) -> None:
        count, _ = self._bad_tokens.get(client.ip, (0, 0.0))
        count += 1
        if len(self._bad_tokens) >= 4096 and client.ip not in self._bad_tokens:  # bounded memory
            oldest = min(self._bad_tokens, key=lambda k: self._bad_tokens[k][1])
            del self._bad_tokens[oldest]
        self._bad_tokens[client.ip] = (count, time.monotonic())
        wait = self._token_delay(client.ip)
        log.warning(
            "refused %s: %s token (%d wrong from %s%s)",
            client.peer,
            "missing" if missing else "wrong",
            count,
            client.ip,
            f"; its next hellos wait {wait:g} s" if wait else "",
        )

    def _error(self, client: _Client, exc: ProtocolError | str, *, fatal: bool = False) -> None:
        """Answer the client that sent a bad message; never dropped. ``MAX_ERRORS`` in a row, or not yet
        delivered (a client that does not read), end with a fatal error and the connection closed."""
        if client.closing:
            return
        self.stats["errors"] += 1
        client.errors += 1
        client.errors_in_a_row += 1
        client.send(proto.error_message(exc, fatal=fatal), droppable=False)
        if not fatal and (client.errors_in_a_row >= MAX_ERRORS or client.pending_errors >= MAX_UNREAD_ERRORS):
            client.why = client.why or (
                f"too many errors: {client.errors_in_a_row} in a row, {client.pending_errors} unread"
            )
            client.send(
                proto.error_message(f"{MAX_ERRORS} errors in a row (or unread); closing this connection", fatal=True),
                droppable=False,
            )
            fatal = True
        if fatal:
            client.close_soon()

    def _on_line(self, client: _Client, line: bytes) -> None:
        try:
            msg = proto.parse_line(line, self.dims)
        except ProtocolError as exc:
            self._error(client, exc)
            return
        client.errors_in_a_row = 0
        if client.hello is None:
            if not isinstance(msg, proto.Hello):
                self._error(
                    client,
                    ProtocolError(
                        'send a hello first: {"type": "hello", "version": 1, "role": "input"|"view"}',
                        field="type",
                    ),
                )
                return
            self._on_hello(client, msg)
            return
        if isinstance(msg, proto.Hello):
            self._error(client, ProtocolError("hello was already received on this connection", field="type"))
        elif isinstance(msg, proto.InputMsg):
            self._on_input(client, msg)
        elif isinstance(msg, proto.StateMsg):
            self._on_state(client, msg)
        elif isinstance(msg, proto.MappingMsg):
            self._on_mapping(client, msg)
        elif isinstance(msg, proto.VesselMsg):
            self._on_vessel(client, msg)
        elif isinstance(msg, proto.SwingMsg):
            self._on_swing(client, msg)
        elif isinstance(msg, proto.Ping):
            client.send({"type": "pong", "id": msg.id, "time": time.time()})
        elif isinstance(msg, proto.Bye):
            client.close_soon("said bye")

    def _on_hello(self, client: _Client, hello: proto.Hello) -> None:
        token = self.config.token
        if token and not (hello.token is not None and hmac.compare_digest(hello.token.encode(), token.encode())):
            if hello.token is not None:
                self._wrong_token(client, missing=False)
            else:
                log.warning("refused %s: missing token", client.peer)
            self.stats["refused"] += 1
            self._record("event", event="refused", peer=client.peer, reason="token")
            client.why = "refused: wrong or missing token"
            self._error(client, ProtocolError("wrong or missing token", field="token"), fatal=True)
            return
        if token:
            self._bad_tokens.pop(client.ip, None)
        if hello.role == "input" and self._driver is not None:
            if not hello.takeover:
                self.stats["refused"] += 1
                client.why = f"refused: {self._driver.who} is driving"
                self._error(
                    client,
                    ProtocolError(
                        f"an input client ({self._driver.who}) is already driving; one drives at a time. "
                        'Take over with `dhkit input --takeover` (a hello with "takeover": true)',
                        field="role",
                    ),
                    fatal=True,
                )
                return
            old = self._driver
            client.hello = hello  # for its name in the messages below
            old.send(
                {
                    "type": "status",
                    "event": "taken_over",
                    "message": f"input taken over by {client.who}",
                    "hold": False,
                    "by": client.who,
                },
                droppable=False,
            )
            old.close_soon(f"taken over by {client.who}")
            self._driver = None
            log.info("input %s taken over by %s", old.who, client.who)
        client.hello = hello
        client.send(self._welcome(client), droppable=False)  # first in its queue, before any command
        if hello.role == "input":
            self._driver = client
            self._input, self._input_seq = None, None
            self._broadcast_status("input_connected", f"input client {client.who} is driving")
        else:
            client.phase = self._phases % self.config.watch_every
            self._phases += 1
            self._views.append(client)
            client.writer.transport.set_write_buffer_limits(high=WATCHER_WRITE_BUFFER)
            client.high_water = WATCHER_WRITE_BUFFER
            sock = client.writer.get_extra_info("socket")
            if not hello.feedback and sock is not None:  # a pure watcher: small kernel buffers too
                try:
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, WATCHER_WRITE_BUFFER * 4)
                except OSError:
                    pass
        self._record("event", event="hello", peer=client.peer, role=hello.role, name=hello.name)
        log.info("%s connected", client.who)

    def _welcome(self, client: _Client) -> dict:
        c = self.controller
        return {
            "type": "welcome",
            "version": proto.PROTOCOL_VERSION,
            "role": client.role,
            "robot": proto.robot_info(self.robot),
            "solver": c.solver.name,
            "rate": self.config.rate,
            "dt": self.config.period,
            "deadman_s": self.config.deadman,
            "mode": c.mode,
            "chain": c.chain,
            "mapping": c.mapping.to_json(),
            "max_line": self.config.max_line,
            "driving": self._driver is not None,
            "watch_rate": self.config.rate / self.config.watch_every,
            "max_clients": self.config.max_clients,
            "anti_sway": self.anti_sway_status(),
            **({"robot_file": self._robot_file} if client.role == "view" else {}),
        }

    def _on_input(self, client: _Client, msg: proto.InputMsg) -> None:
        if client.role != "input":
            self._error(
                client,
                ProtocolError("'input' messages come from the input client; this is a view", field="type"),
            )
            return
        if client is not self._driver:
            return
        self._input, self._input_seq = msg.input, msg.seq
        self._input_time = time.monotonic()
        self._record("input", seq=msg.seq, **_input_fields(msg.input))
        self._input_event.set()

    def _on_vessel(self, client: _Client, msg: proto.VesselMsg) -> None:
        """An MRU's vessel pose (from the plant's view or a real MRU client, both views): to the controller."""
        if client.role != "view":
            self._error(client, ProtocolError("'vessel' messages come from a view or MRU client; this is an input",
                                              field="type"))
            return
        self.controller.receive_vessel(msg)  # pose (6,), velocity (6,); its age counts from now

    def _on_swing(self, client: _Client, msg: proto.SwingMsg) -> None:
        """The hook's measured swing (from the plant's view or a rope-angle sensor / camera client, both views):
        to the controller's anti-sway feedback; its age counts from now (stale after 250 ms)."""
        if client.role != "view":
            self._error(client, ProtocolError("'swing' messages come from a view or swing-sensor client; this is an "
                                              "input", field="type"))
            return
        self.controller.receive_swing(msg.measurement())

    # ---- anti-sway status: the method and its current frequency, to every client when it changes ----------
    _sway_shown: tuple | None = None

    def anti_sway_status(self) -> dict | None:
        """The controller's anti-sway status (method, rope length [m], omega [rad/s], period [s], shaper delay
        [s], message), None without anti-sway: in the welcome and in the ``anti_sway`` status events."""
        sway = getattr(self.controller, "anti_sway", None)
        return None if sway is None else sway.status().as_dict()

    def _sway_event(self) -> None:
        """Broadcast ``anti_sway`` when the method's tuning moved by more than 5 % or its message changed."""
        st = self.anti_sway_status()
        if st is None:
            return
        shown = self._sway_shown
        omega = st["omega"]
        if shown is not None and shown[1] == st["message"] and (
            omega is None or (shown[0] is not None and abs(omega - shown[0]) <= SWAY_RETUNE * shown[0])
        ):
            return
        self._sway_shown = (omega, st["message"])
        sway = self.controller.anti_sway
        msg = {"type": "status", "event": "anti_sway", "message": sway.describe(), "hold": False, "anti_sway": st}
        for c in list(self._clients):
            if c.hello:
                c.send(msg)
        self._record("event", event="anti_sway", message=msg["message"])

    def _on_state(self, client: _Client, msg: proto.StateMsg) -> None:
        if client.role != "view":
            self._error(
                client,
                ProtocolError("'state' messages come from a view client; this is an input", field="type"),
            )
            return
        if not client.hello.feedback:
            return
        if msg.seq is not None:  # a state answers a command: never one not sent yet, never out of order
            if msg.seq > self._seq:
                self._error(
                    client,
                    ProtocolError(f"answers command {msg.seq}, which was never sent (last: {self._seq}); "
                                  "state ignored", field="seq"),
                )
                return
            if client.last_state_seq is not None and msg.seq <= client.last_state_seq:
                self._error(
                    client,
                    ProtocolError(f"{msg.seq} is not after the previous state's {client.last_state_seq} "
                                  "(stale or out of order); state ignored", field="seq"),
                )
                return
            client.last_state_seq = msg.seq
        if self._state_from is None:  # the first view to report is the robot; a view that never
            self._state_from = client  # reports (stuck, or only watching) cannot hold the others up
            self._need_sync = True  # (re)connected: resume from where it says the robot is
            if self._lost_view is not None:
                self._lost_view = None
                self._broadcast_status("view_connected", f"view {client.who} is the robot again; resuming")
        if client is not self._state_from:
            return
        self._state = msg
        self._record(
            "state",
            seq=msg.seq,
            theta_a=msg.theta_a,
            thetadot_a=msg.thetadot_a,
            theta_sub_a=msg.theta_sub_a,
            thetadot_sub_a=msg.thetadot_sub_a,
        )

    def _on_mapping(self, client: _Client, msg: proto.MappingMsg) -> None:
        if client is not self._driver:
            self._error(client, ProtocolError("only the driving input client may change the mapping", field="type"))
            return
        try:
            mapping = self.controller.mapping.replace(**msg.changes)
        except DHKitError as exc:
            self._error(client, ProtocolError(str(exc), field=next(iter(msg.changes))))
            return
        self.controller.set_mapping(mapping)  # read by the next step; assignment is atomic
        self._record("mapping", mapping=mapping.to_json())
        for c in self._clients:
            if c.hello:
                c.send({"type": "mapping", **mapping.to_json()})

    def _disconnect(self, client: _Client) -> None:
        """Forget ``client`` at once (idempotent): nothing is sent to it again; one log line says why."""
        if client not in self._clients:
            return
        self._clients.discard(client)
        client.closing = True
        why = client.why or "closed the connection"
        if client is self._driver:
            self._driver = None
            self._input = None
            self._broadcast_status(
                "input_disconnected", f"the input client {client.who} left ({why}); holding", hold=True
            )
        if client in self._views:
            self._views.remove(client)
            if client is self._state_from:
                self._state_from = None
                self._lost_view = client.who
                self._broadcast_status(
                    "view_disconnected",
                    f"the driving view {client.who} left ({why}); holding until a view reports the robot's state",
                    hold=True,
                )
        if client.hello:
            self._record("event", event="disconnected", peer=client.peer, role=client.role, why=why)
        dropped = why.startswith(("dropped", "too many")) or "bug" in why
        log.log(logging.WARNING if dropped else logging.INFO, "%s left: %s", client.who, why)

    def _broadcast_status(self, event: str, message: str, *, hold: bool = False) -> None:
        msg = {"type": "status", "event": event, "message": message, "hold": hold}
        for c in list(self._clients):
            if c.hello:
                c.send(msg)
        self._record("event", event=event, message=message)

    def _record(self, kind: str, **fields) -> None:
        if self._recorder:
            self._recorder.write(kind, **fields)

    # ---- the loop ---------------------------------------------------------------------------------
    async def _run_loop(self) -> None:
        """Ticks on a grid of ``rate`` slots per second; a new input may take its slot early.

        A tick runs at a slot's time, or as soon as an input arrives within one period before it (the
        input then waits for no timer), and every tick uses up one slot: never more than ``rate``
        ticks per second on average, at most one early tick per slot. ``dt`` is the measured time
        since the previous tick, so velocities integrate to the real elapsed time.
        """
        period = self.config.period
        loop = asyncio.get_running_loop()
        t0 = time.monotonic()
        slot_index = 0
        last = t0 - period
        while True:
            slot = t0 + slot_index * period
            now = time.monotonic()
            if now < slot:
                if now < slot - period:  # an early tick already took the slot before this one
                    await asyncio.sleep(slot - period - now)
                if not self._input_event.is_set():
                    try:
                        await asyncio.wait_for(self._input_event.wait(), max(0.0, slot - time.monotonic()))
                    except asyncio.TimeoutError:
                        pass
            now = time.monotonic()
            slot_index = int((now - t0) / period) + 1 if now >= slot else slot_index + 1
            self._input_event.clear()
            dt = float(np.clip(now - last, 1e-4, 2.0 * period))
            last = now
            await self._tick(loop, dt)

    async def _tick(self, loop, dt: float) -> None:
        self.stats["ticks"] += 1
        if self._driver is None:  # counted while an input drives (not while the parts start up)
            self._lag.pause()
        else:
            self._notify(self._lag.tick(time.monotonic()))  # slots the loop keeps, repeats stale, or misses
        self.stats["late"] = self._lag.totals["late"]
        state = self._state
        theta = state.theta_a if state is not None else None
        theta_sub = state.theta_sub_a if state is not None else None
        input_age = time.monotonic() - self._input_time
        call: dict
        if self._need_sync and state is not None:
            self._need_sync = False
            self.controller.sync(theta, theta_sub)
            self._record("sync", theta_a=theta, theta_sub_a=theta_sub)
        if self._state_from is None and self._lost_view is not None:
            call = {"kind": "hold", "reason": "no driving view"}  # the robot's own report is gone
        elif self._driver is None or self._input is None:
            call = {"kind": "hold", "reason": "no input client"}
        elif input_age > self.config.deadman:
            call = {"kind": "hold", "reason": f"dead man: no input for {self.config.deadman:g} s"}
        else:
            call = {"kind": "step", "input": self._input, "input_seq": self._input_seq}
        reason = call.get("reason")
        if reason != self._held_for:  # tell the views when the robot starts or stops holding
            if reason is not None and reason.startswith("dead man"):
                self._broadcast_status("deadman", f"{reason}; holding", hold=True)
            elif reason is None and self._held_for is not None and self._held_for.startswith("dead man"):
                # only after a real hold: the first input after "no input client" is not a resumption
                self._broadcast_status("resumed", "input is driving again")
            self._held_for = reason
        call.update(theta_a=theta, theta_sub_a=theta_sub, dt=dt, state_seq=state.seq if state else None)
        if call["kind"] == "hold" and state is None and self._last is None:
            return  # nobody knows where the robot is yet: a hold "at home" could move a real one

        future = loop.run_in_executor(self._pool, self._control, call)
        done, _ = await asyncio.wait({future}, timeout=self.config.period)
        while not done:  # a solver overran its budget: keep the rate by repeating the last command
            self.stats["overruns"] += 1
            if self._last is not None:
                self.stats["stale"] += 1
                if self._driver is not None:
                    self._notify(self._lag.tick(time.monotonic(), stale=True))
                self._emit(
                    replace(
                        self._last,
                        qdot=np.zeros_like(self._last.qdot),
                        hold=True,
                        reason="solver overran its time budget",
                    ),
                    call,
                    stale=True,
                )
            done, _ = await asyncio.wait({future}, timeout=self.config.period)
        try:
            cmd = future.result()
        except DHKitError as exc:  # e.g. a view reported a state the controller refuses
            log.warning("control step failed: %s", exc)
            return
        self._last = cmd
        self._sway_event()
        if cmd.event:  # the branch guard starts or ends a deliberate change of branch
            self._broadcast_status(cmd.event, cmd.event_message)
        self._notify(self._reach.update(cmd))
        self._emit(cmd, call)

    def _notify(self, msg: dict | None) -> None:
        """A status message (dhkit.net.notices: out of reach, falling behind) to every client, logged and recorded."""
        if msg is None:
            return
        for c in list(self._clients):
            if c.hello:
                c.send(msg)
        warn = msg["event"] in ("out_of_reach", "falling_behind")
        log.log(logging.WARNING if warn else logging.INFO, "%s", msg["message"], extra={"notice": msg["event"]})
        self._record("event", event=msg["event"], message=msg["message"])

    def _control(self, call: dict) -> Command:
        if call["kind"] == "hold":
            return self.controller.hold(call["theta_a"], call["dt"], call["reason"], theta_sub_a=call["theta_sub_a"])
        return self.controller.step(call["input"], call["theta_a"], call["dt"], theta_sub_a=call["theta_sub_a"])

    def _emit(self, cmd: Command, call: dict, *, stale: bool = False) -> None:
        """Serialise the tick once; the driving view first and every tick, then the watchers due."""
        self._seq += 1
        msg = proto.command_message(
            cmd, seq=self._seq, input_seq=call.get("input_seq"), state_seq=call.get("state_seq"), stale=stale
        )
        data = proto.encode(msg)
        driving = self._state_from
        if driving is not None:
            driving.send(data)
        every = self.config.watch_every
        now = time.monotonic()
        for view in list(self._views):  # a copy: a watcher may be dropped on the way
            if view is driving or self._seq % every != view.phase:
                continue
            if view.backlog >= WATCHER_QUEUE:  # behind: it loses this one (decimated further) ...
                view.dropped += 1
                if view.full_since is None:
                    view.full_since = now
                elif now - view.full_since > WATCHER_STALL:  # ... and, reading nothing for long, is dropped
                    self.stats["watcher_drops"] += 1
                    view.abort(f"dropped: read nothing for {WATCHER_STALL:g} s")
                    self._disconnect(view)
                continue
            view.full_since = None
            view.send(data)
        if self._recorder:
            record_call = {k: v for k, v in call.items() if k != "input"}
            if "input" in call:
                record_call["input"] = _input_fields(call["input"])
            self._recorder.write("command", command=msg, call=None if stale else record_call)


def _input_fields(s: ControlInput) -> dict:
    out = {"axes": s.axes, "buttons": list(s.buttons)}
    if s.sub is not None:
        out["sub"] = s.sub
    if s.mode is not None:
        out["mode"] = s.mode
    if s.chain is not None:
        out["chain"] = s.chain
    return out


def token_from_env(token: str | None) -> str | None:
    """The ``--token`` value, else the ``DHKIT_TOKEN`` environment variable, else ``None``."""
    return token or os.environ.get(TOKEN_ENV) or None


async def serve(
    robot,
    *,
    solver="dls",
    mapping: Mapping | None = None,
    mode: str = "position",
    config: ServerConfig | None = None,
    ready=None,
) -> ControlServer:
    """Run a server until cancelled; ``ready(server)`` is called once it listens."""
    server = ControlServer(robot, solver=solver, mapping=mapping, mode=mode, config=config)
    await server.start()
    if ready is not None:
        ready(server)
    try:
        await server.serve_forever()
    finally:
        await server.stop()
    return server
