"""The control server: the paper's loop (its Fig. 1) over TCP, one robot per server; it composes the parts.

The parts, each in its own module: the session's rules without I/O (:mod:`~dhkit.net.session_core`:
roles, takeover, dead man, hold reasons), the configuration and TLS (:mod:`~dhkit.net.config`), one
connection per client (:mod:`~dhkit.net.connection`: reader, sender, queue), the token gate
(:mod:`~dhkit.net.auth`), the tick scheduler and solver thread (:mod:`~dhkit.net.ticker`), the fan-out
to the views (:mod:`~dhkit.net.fanout`) and the recorder (:mod:`~dhkit.net.recorder`).

Each tick it takes the latest input, runs :meth:`Controller.step` with the latest ``theta_a`` reported
by the view, and sends the command to every view. Safety and robustness:

- one input client drives at a time (a second one is refused unless its hello asks to take over);
- the dead man: no input for ``deadman`` seconds (or the input client gone) holds the robot;
- the driving view gone (killed, disconnected), the robot holds at its last reported state and every
  client is told; a view that comes back resumes from the state it reports;
- the driving view (the one whose state is the robot's) gets every tick; every other view (a watcher)
  gets commands at ``watch_rate`` Hz, spread over the ticks, and loses its oldest when it falls behind;
  a tick is serialised once, whatever the number of views; a watcher that reads nothing for
  ``fanout.WATCHER_STALL`` seconds is dropped; at most ``max_clients`` connections, the rest are refused;
- a client that is gone is forgotten at once and logged once, with who it was and why it left;
- the solver has a bounded time per tick, inline while it fits, else in a worker thread (the loop keeps
  reading); a solve there that overruns repeats the last command (``stale``) to keep the rate;
- every message is validated; a bad one gets an ``error`` naming the field, never a crash; errors to
  the client that caused them are never dropped, but ``connection.MAX_ERRORS`` in a row (or
  ``MAX_UNREAD_ERRORS`` it does not read) disconnect it with a final fatal error;
- binds 127.0.0.1 by default; any other address needs a token that every client must present, and
  TLS (``tls_cert``/``tls_key``) so that the token never travels in clear; wrong tokens from one
  address are answered ever more slowly and logged.

Ticks run at ``rate`` Hz, input or not; an input between two ticks may take the next tick's slot early, so
it does not wait for the timer (still at most ``rate`` ticks per second).
"""

from __future__ import annotations

import asyncio
import logging
import os
import sys
import time

from dhkit.control.controller import Command, Controller
from dhkit.control.mapping import Mapping
from dhkit.errors import DHKitError, InvalidParameterError, ProtocolError
from dhkit.net import codec
from dhkit.net import protocol as proto
from dhkit.net import session_core as core
from dhkit.net.auth import TokenGate
from dhkit.net.config import ServerConfig
from dhkit.net.connection import Connection, refuse
from dhkit.net.fanout import FanOut
from dhkit.net.notices import LagWatch, ReachWatch
from dhkit.net.recorder import Recorder
from dhkit.net.robot_wire import robot_file, robot_info
from dhkit.net.session_core import Call, SessionCore
from dhkit.net.ticker import SolveThread, WakeFlag, run_slots, stale_repeat

log = logging.getLogger(__name__)

STOP_FLUSH_S = 2.0  # [s] at stop, how long connection handlers get to flush their last messages and close
SWAY_RETUNE = 0.05  # the anti-sway frequency moved by more than this fraction: a new ``anti_sway`` status event


class ControlServer:
    """The server for one robot. ``await start()``, then ``await serve_forever()`` or ``await stop()``.

    ``controller`` defaults to ``Controller(robot, solver, mapping, mode=mode)``. The parts: the session's
    rules (:attr:`session`, no I/O), the token gate (:attr:`gate`), one :class:`Connection` per client, the
    tick scheduler and solver thread (:mod:`dhkit.net.ticker`), the fan-out to the views and the recorder.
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
        self.stats = dict.fromkeys(("ticks", "overruns", "stale", "late", "errors", "refused", "full",
                                    "watcher_drops"), 0)
        self.gate = TokenGate(self.config.token)
        self.session = SessionCore(self.config.deadman, self.gate, self.stats, records=bool(self.config.record))
        self._fanout = FanOut(self.config.watch_every)
        self._solver = SolveThread()
        self._server: asyncio.base_events.Server | None = None
        self._clients: set[Connection] = set()
        self._input_event: WakeFlag | None = None
        self._last: Command | None = None
        self._loop_task: asyncio.Task | None = None
        self._recorder: Recorder | None = None
        self._stopped: asyncio.Event | None = None
        self._handlers: set[asyncio.Task] = set()
        self._sway_shown: tuple | None = None
        self._robot_file = robot_file(robot)  # the views' welcome carries it: they build the robot from it
        # what the operator is told about the loop (dhkit.net.notices): out of reach, falling behind
        self._reach = ReachWatch(self.controller.solver.tolerance)
        self._lag = LagWatch(self.config.period)

    # ---- lifecycle ----------------------------------------------------------------------------------
    @property
    def address(self) -> tuple[str, int]:
        """``(host, port)`` actually bound (the port is chosen by the system when configured as 0)."""
        if self._server is None:
            raise DHKitError("the server is not started")
        host, port = self._server.sockets[0].getsockname()[:2]
        return host, port

    async def start(self) -> tuple[str, int]:
        self._input_event = WakeFlag()
        self._stopped = asyncio.Event()
        self._solver.start()
        # The solver thread keeps the GIL up to the switch interval (5 ms) while the loop's thread waits: at
        # 500 Hz 2.5 ticks. A tenth of a tick keeps the loop's timers and reads on time (the process's setting).
        sys.setswitchinterval(min(sys.getswitchinterval(), 0.1 * self.config.period))
        if self.config.record:
            self._recorder = Recorder(
                self.config.record,
                {
                    "version": proto.PROTOCOL_VERSION,
                    "robot": robot_info(self.robot),
                    "solver": self.controller.solver.name,
                    "rate": self.config.rate,
                    "mode": self.controller.mode,
                    "mapping": self.controller.mapping.to_json(),
                },
            )
        context = self.config.ssl_context()  # a bad certificate fails before the warm-up
        # A first solve builds solver caches (sample tables, archives) before any client is waiting.
        await self._solver.run(self.controller.warm_up)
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
        self._loop_task = asyncio.create_task(
            run_slots(self.config.period, self._input_event, self._tick), name="dhkit-control-loop"
        )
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
        self._apply(core.status("stopping", "the server is stopping"))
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
        self._solver.shutdown()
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
            cap = self.config.max_clients
            await refuse(writer, f"the server is full: {cap} connections (dhkit serve --max-clients)")
            return
        client = Connection(reader, writer, self.config.view_queue)
        self._clients.add(client)
        await client.serve(self._on_line, self._error, self._disconnect, max_line=self.config.max_line,
                           hello_delay=self._hello_delay)

    def _hello_delay(self, client: Connection) -> float:
        """How long a hello from ``client``'s address waits (it guessed the token wrong before)."""
        return self.gate.delay(client.ip, time.monotonic()) if self.gate.required else 0.0

    def _error(self, client: Connection, exc: ProtocolError | str, *, fatal: bool = False) -> None:
        """Answer the client that sent a bad message (:meth:`Connection.error`: never dropped, bounded)."""
        if client.error(exc, fatal=fatal):
            self.stats["errors"] += 1

    def _on_line(self, client: Connection, line: bytes) -> None:
        try:
            msg = proto.parse_line(line, self.dims)
        except ProtocolError as exc:
            self._error(client, exc)
            return
        client.errors_in_a_row = 0
        self._apply(self.session.receive(client, msg, time.monotonic()))

    def _disconnect(self, client: Connection) -> None:
        """Forget ``client`` at once (idempotent): nothing is sent to it again; one log line says why."""
        if client not in self._clients:
            return
        self._clients.discard(client)
        client.closing = True
        self._apply(self.session.disconnect(client, client.why or "closed the connection"))

    # ---- the session's actions ----------------------------------------------------------------------
    def _apply(self, actions: list) -> None:
        """Carry out the session core's actions, in order."""
        for action in actions:
            if isinstance(action, core.Send):
                action.to.send(action.message, droppable=action.droppable)
            elif isinstance(action, core.Broadcast):
                self._broadcast(action.message)
            elif isinstance(action, core.Record):
                self._record(action.kind, **action.fields)
            elif isinstance(action, core.Error):
                if action.why is not None:
                    action.to.why = action.why
                self._error(action.to, action.error, fatal=action.fatal)
            elif isinstance(action, core.Close):
                action.peer.close_soon(action.why)
            elif isinstance(action, core.Welcome):
                client = action.to
                client.send(self._welcome(client, action.driving), droppable=False)
                if client.role == "view":
                    self._fanout.add(client)
            elif isinstance(action, core.Wake):
                self._input_event.set()
            elif isinstance(action, core.Sync):
                self.controller.sync(action.theta_a, action.theta_sub_a)
                self._record("sync", theta_a=action.theta_a, theta_sub_a=action.theta_sub_a)
            elif isinstance(action, core.Deliver):
                self._deliver(action.peer, action.message)
            else:  # pragma: no cover - a new action the shell does not know is a bug
                raise TypeError(f"unknown session action {action!r}")

    def _deliver(self, client: Connection, msg) -> None:
        """A message for the controller: the driver's mapping change, a view's vessel pose or swing."""
        if isinstance(msg, proto.VesselMsg):  # an MRU's vessel pose (the plant's view or a real MRU client)
            self.controller.receive_vessel(msg)  # pose (6,), velocity (6,); its age counts from now
        elif isinstance(msg, proto.SwingMsg):  # the hook's swing (the plant's view, a rope-angle sensor, a camera)
            self.controller.receive_swing(msg.measurement())  # its age counts from now (stale after 250 ms)
        else:
            try:
                mapping = self.controller.mapping.replace(**msg.changes)
            except DHKitError as exc:
                self._error(client, ProtocolError(str(exc), field=next(iter(msg.changes))))
                return
            self.controller.set_mapping(mapping)  # read by the next step; assignment is atomic
            self._record("mapping", mapping=mapping.to_json())
            self._broadcast({"type": "mapping", **mapping.to_json()})

    def _welcome(self, client: Connection, driving: bool) -> dict:
        c = self.controller
        return {
            "type": "welcome",
            "version": proto.PROTOCOL_VERSION,
            "role": client.role,
            "robot": robot_info(self.robot),
            "solver": c.solver.name,
            "rate": self.config.rate,
            "dt": self.config.period,
            "deadman_s": self.config.deadman,
            "mode": c.mode,
            "chain": c.chain,
            "mapping": c.mapping.to_json(),
            "max_line": self.config.max_line,
            "driving": driving,
            "watch_rate": self.config.rate / self.config.watch_every,
            "max_clients": self.config.max_clients,
            "anti_sway": self.anti_sway_status(),
            **({"robot_file": self._robot_file} if client.role == "view" else {}),
        }

    def _broadcast(self, msg: dict) -> None:
        for c in list(self._clients):
            if c.hello:
                c.send(msg)

    def _record(self, kind: str, **fields) -> None:
        if self._recorder:
            self._recorder.write(kind, **fields)

    # ---- anti-sway status: the method and its current frequency, to every client when it changes ----------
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
        self._broadcast(msg)
        self._record("event", event="anti_sway", message=msg["message"])

    def _notify(self, msg: dict | None) -> None:
        """A status message (dhkit.net.notices: out of reach, falling behind) to every client, logged and recorded."""
        if msg is None:
            return
        self._broadcast(msg)
        warn = msg["event"] in ("out_of_reach", "falling_behind")
        log.log(logging.WARNING if warn else logging.INFO, "%s", msg["message"], extra={"notice": msg["event"]})
        self._record("event", event=msg["event"], message=msg["message"])

    # ---- the loop ---------------------------------------------------------------------------------
    async def _tick(self, dt: float) -> None:
        self.stats["ticks"] += 1
        if self.session.driver is None:  # counted while an input drives (not while the parts start up)
            self._lag.pause()
        else:
            self._notify(self._lag.tick(time.monotonic()))  # slots the loop keeps, repeats stale, or misses
        self.stats["late"] = self._lag.totals["late"]
        call, actions = self.session.plan(time.monotonic(), dt, have_command=self._last is not None)
        self._apply(actions)
        if call is None:
            return
        try:
            cmd = await self._solver.within(self.config.period, lambda: self._overran(call), self._control, call)
        except DHKitError as exc:  # e.g. a view reported a state the controller refuses
            log.warning("control step failed: %s", exc)
            return
        self._last = cmd
        self._sway_event()
        if cmd.event:  # the branch guard starts or ends a deliberate change of branch
            self._apply(core.status(cmd.event, cmd.event_message))
        self._notify(self._reach.update(cmd))
        self._emit(cmd, call)

    def _overran(self, call: Call) -> None:
        """A solve overran its tick: keep the rate by repeating the last command, held (``stale``)."""
        self.stats["overruns"] += 1
        if self._last is None:
            return
        self.stats["stale"] += 1
        if self.session.driver is not None:
            self._notify(self._lag.tick(time.monotonic(), stale=True))
        self._emit(stale_repeat(self._last), call, stale=True)

    def _control(self, call: Call) -> Command:
        """The controller's call for one tick (inline on the loop's thread, or in the solver thread)."""
        if call.kind == "hold":
            return self.controller.hold(call.theta_a, call.dt, call.reason, theta_sub_a=call.theta_sub_a)
        return self.controller.step(call.input, call.theta_a, call.dt, theta_sub_a=call.theta_sub_a)

    def _emit(self, cmd: Command, call: Call, *, stale: bool = False) -> None:
        """Serialise the tick once; the driving view first and every tick, then the watchers due."""
        seq = self.session.next_seq()
        msg = proto.command_message(cmd, seq=seq, input_seq=call.input_seq, state_seq=call.state_seq, stale=stale)
        self._fanout.send(codec.encode(msg), seq, self.session.state_from, self.session.views, time.monotonic(),
                          self._drop_watcher)
        if self._recorder:
            self._recorder.write("command", command=msg, call=None if stale else call.record())

    def _drop_watcher(self, view: Connection) -> None:
        self.stats["watcher_drops"] += 1
        self._disconnect(view)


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
