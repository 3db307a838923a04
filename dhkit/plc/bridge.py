"""The bridge: the crane's PLC as the server's driving view (``dhkit plc``).

Its rules, in the order they apply:

1. Start: the mapping is checked against the robot, then every node against the PLC (exists, data
   type, writable) before anything is written; any problem is one error and nothing moves.
2. Before the server hears of the robot the bridge writes a hold at the PLC's actual position
   (velocity zero, enable true): reconnection, like the start, resumes only from where the crane is.
3. Drive: each command from the server is written at once (setpoints, velocities, enable, seq); the
   state sent back is the PLC's actual values (subscribed), with the MRU's vessel pose and the hook's
   swing where mapped.
4. Heartbeat both ways: the bridge's counter is written every supervision tick (``rate``); the PLC's
   must change within ``heartbeat_timeout``.
5. PLC fault (its fault flag, a Bad status on a mapped node, a heartbeat standing still, a write not
   answered, the session lost): the bridge writes one last hold (enable false) if the PLC still
   answers, then writes nothing more and leaves the server, which holds (no driving view). It
   reconnects and goes back to rule 2 once the PLC is healthy again.
6. Server gone: the bridge writes a hold (the last actual position, velocity zero), says so, keeps
   its heartbeat and reconnects to the server every second.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable

import numpy as np

from dhkit.errors import DHKitError
from dhkit.net import protocol as proto
from dhkit.net.clients import ConnectionRefused, ServerClosed, ViewClient
from dhkit.plc.link import PlcLink
from dhkit.plc.mapping import PlcError, PlcMap
from dhkit.plc.nodes import Security, connect, disconnect, resolve

log = logging.getLogger(__name__)

RETRY = 1.0  # [s] between reconnection attempts (PLC and server)


class _PlcView(ViewClient):
    """The server's driving view, whose joints are the PLC's: commands go to the PLC, its actuals come back."""

    def __init__(self, bridge: PlcBridge, **kwargs):
        super().__init__(bridge.robot, bridge.host, bridge.port, name="plc", **kwargs)
        self.bridge = bridge
        self.actuators = bridge.link  # the PLC's actual values stand in for the simulated joints

    async def run(self, *, duration: float | None = None, max_commands: int | None = None) -> int:
        """Follow the server until it closes; a command superseded by a newer one already received is not
        written (a bridge behind its server writes the newest setpoint, never a queue of stale ones)."""
        inbox: asyncio.Queue = asyncio.Queue()

        async def read() -> None:
            while True:
                msg = await self._conn.recv()
                inbox.put_nowait(msg)
                if msg is None:
                    return

        reader = asyncio.create_task(read())
        try:
            while True:
                batch = [await inbox.get()]
                while not inbox.empty():
                    batch.append(inbox.get_nowait())
                newest = max((i for i, m in enumerate(batch) if m is not None and m.get("type") == "command"),
                             default=None)
                for i, msg in enumerate(batch):
                    if msg is None:
                        self.closed_by_server = True
                        return self.commands
                    if msg.get("type") == "command" and i != newest:
                        self.bridge.stats["superseded"] += 1
                        continue
                    try:
                        await self._on_message(msg)
                    except ServerClosed:
                        self.closed_by_server = True
                        return self.commands
        finally:
            reader.cancel()

    async def _on_message(self, msg: dict) -> None:
        if msg.get("type") != "command":
            return await super()._on_message(msg)
        if self.keep_history:
            self.received.append((time.monotonic(), msg))
        cmd = proto.command_from_message(msg)
        if not await self.bridge.write_command(cmd):
            return  # no state either: the supervisor is declaring the PLC's fault and takes this view down
        self.last_command = cmd
        self.commands += 1
        await self._report(msg.get("seq"))

    async def _report(self, seq: int | None) -> None:
        link = self.actuators
        pose = link.vector("vessel")
        if pose is not None:
            vel = link.vector("vessel_velocity")
            from dhkit.sea.vessel import VesselState

            await self._conn.send(proto.vessel_message(VesselState(time.monotonic(), pose,
                                                                  np.zeros(6) if vel is None else vel)))
        angle = link.vector("swing")
        if angle is not None:
            from dhkit.control.shaping import SwingMeasurement

            rate, rope = link.vector("swing_rate"), link.vector("rope_length")
            rate = np.zeros(2) if rate is None else rate
            length = None if rope is None else float(rope[0])
            await self._conn.send(proto.swing_message(SwingMeasurement(time.monotonic(), angle, rate, length)))
        await super()._report(seq)


class PlcBridge:
    """``dhkit plc``: runs until ``duration`` [s] passes or it is cancelled; ``say(line)`` tells the operator.

    ``stats`` counts commands received and written, holds and faults (tests and the benchmark read it).
    """

    def __init__(self, robot, plc_map: PlcMap, endpoint: str, *, security: Security | None = None,
                 host: str = "127.0.0.1", port: int = 8765, token: str | None = None, tls_ca: str | None = None,
                 rate: float = 20.0, say: Callable[[str], None] = log.warning):
        self.robot, self.map, self.endpoint = robot, plc_map, endpoint
        self.security = security or Security()
        self.host, self.port, self.token, self.tls_ca = host, port, token, tls_ca
        self.period = 1.0 / rate  # [s] supervision tick: heartbeat, health, holds
        self.say = say
        self.link: PlcLink | None = None
        self.client = None
        self.view: _PlcView | None = None
        self.faulted: str | None = None
        self.fault_at: float | None = None  # [s] time.monotonic() of the last fault declared
        self.stats = {"commands": 0, "written": 0, "superseded": 0, "faults": 0, "server_lost": 0, "holds": 0}
        self._fault_event = asyncio.Event()

    # ---- the PLC ---------------------------------------------------------------------------------------
    async def _open_plc(self) -> PlcLink:
        client = await connect(self.endpoint, self.security)
        try:
            nodes = await resolve(client, self.map)
            link = PlcLink(client, nodes, self.map, self.robot, publish_period=min(0.01, self.period / 4),
                           alarm=self._fault_event.set)
            await link.start()
        except BaseException:
            await disconnect(client)
            raise
        self.client = client
        return link

    async def _wait_healthy(self, link: PlcLink, limit: float | None) -> bool:
        """Poll until the PLC is healthy (heartbeat moving, no fault, actual values read); False on ``limit``."""
        start = time.monotonic()
        link.beat_at = start  # the heartbeat gets its full timeout from now
        while True:
            try:
                await link.poll()
            except Exception:  # the session went while waiting: connect afresh
                return False
            await asyncio.sleep(self.period)
            if link.lost is not None:
                return False
            if link.fault() is None and time.monotonic() - start > 2 * self.period:
                return True
            if limit is not None and time.monotonic() - start > limit:
                return False

    def _timeout(self) -> float:
        return self.map.heartbeat_timeout

    async def write_command(self, cmd) -> bool:
        """Rule 3: write ``cmd`` to the PLC now; False (nothing written) when the PLC is not healthy."""
        self.stats["commands"] += 1
        link = self.link
        why = self.faulted or (link.fault() if link is not None else "no PLC")
        if why is not None:
            log.warning("command %s not written: %s", cmd.seq, why)
            self._fault_event.set()
            return False
        try:
            await link.write_setpoints(cmd.q, cmd.qdot, cmd.q_sub, cmd.qdot_sub, seq=cmd.seq, enable=True,
                                       timeout=self._timeout())
        except Exception:  # link.lost says why; the supervisor declares the fault
            self._fault_event.set()
            return False
        self.stats["written"] += 1
        return True

    async def _supervise(self, link: PlcLink) -> str:
        """Rules 4 and 5: heartbeat out every tick, health in at once (the link's alarm wakes this up);
        returns the fault once there is one."""
        next_beat = time.monotonic()
        while True:
            self._fault_event.clear()  # before looking: an alarm from now on is not lost
            why = link.fault()
            if why is not None:
                return why
            if time.monotonic() >= next_beat:
                try:
                    await link.write_heartbeat(self._timeout())
                    await link.poll()
                except Exception:
                    return link.fault() or "the PLC stopped answering"
                next_beat = max(next_beat + self.period, time.monotonic())
                continue
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(self._fault_event.wait(), next_beat - time.monotonic())

    # ---- the server ------------------------------------------------------------------------------------
    async def _serve(self, first: bool) -> None:
        """Drive as the server's view until the server goes (then hold and retry: rule 6); never returns."""
        while True:
            view = _PlcView(self, token=self.token, tls_ca=self.tls_ca)
            try:
                welcome = await view.connect()
            except ConnectionRefused:
                if first:
                    raise
                await asyncio.sleep(RETRY)
                continue
            self.view = view
            if first:
                self.say(f"driving {welcome['robot']['name']} for the server at {self.host}:{self.port} "
                         f"({welcome['rate']:g} Hz) from the PLC at {self.endpoint}")
            else:
                self.say(f"the server at {self.host}:{self.port} is back: driving again from the PLC's actual position")
            first = False
            try:
                await view.run()
            finally:
                await view.close()
                self.view = None
            if self.faulted or self.link.fault() is not None:
                return  # the PLC's fault, not the server's going: the supervisor handles it
            self.stats["server_lost"] += 1
            try:
                await self.link.write_hold(enable=True, timeout=self._timeout())
            except Exception:  # the PLC went too: the supervisor declares that fault and ends this task
                self._fault_event.set()
                await asyncio.Event().wait()
            self.stats["holds"] += 1
            self.say(f"{view.closed_reason}: holding the crane at its actual position (velocity zero); "
                     "reconnecting every second")
            await asyncio.sleep(RETRY)

    # ---- the whole ---------------------------------------------------------------------------------------
    async def run(self, duration: float | None = None) -> None:
        """Rules 1 to 6 until ``duration`` [s] (None: until cancelled)."""
        if duration is None:
            await self._run()
            return
        with contextlib.suppress(asyncio.TimeoutError):
            await asyncio.wait_for(self._run(), duration)

    async def _run(self) -> None:
        first = True
        serving = supervising = None
        try:
            while True:
                try:
                    self.link = await self._open_plc()
                except PlcError:
                    if first:
                        raise
                    await asyncio.sleep(RETRY)
                    continue
                ready = await self._wait_healthy(self.link, None if not first else 5.0)
                if ready:
                    try:
                        await self.link.write_heartbeat(self._timeout())
                        await self.link.write_hold(enable=True, timeout=self._timeout())  # rule 2
                    except Exception:  # gone again at once: below, as if never ready
                        ready = False
                if not ready:
                    if first:
                        raise PlcError(f"the PLC at {self.endpoint} is not ready: {self.link.fault()}")
                    await disconnect(self.client)
                    self.client = None
                    await asyncio.sleep(RETRY)
                    continue
                self.faulted = None
                if not first:
                    self.say(f"the PLC at {self.endpoint} is healthy again: holding at its actual position, "
                             "then driving")
                serving = asyncio.create_task(self._serve(first))
                supervising = asyncio.create_task(self._supervise(self.link))
                done, _ = await asyncio.wait({serving, supervising}, return_when=asyncio.FIRST_COMPLETED)
                if serving in done and serving.exception() is not None:
                    supervising.cancel()
                    raise serving.exception()
                why = supervising.result() if supervising in done else "the bridge stopped driving"
                await self._fault(why, serving)
                first = False
        finally:
            for task in (serving, supervising):
                if task is not None and not task.done():
                    task.cancel()
                    with contextlib.suppress(BaseException):
                        await task
            await self._close()

    async def _fault(self, why: str, serving: asyncio.Task) -> None:
        """Rule 5: stop writing, one last hold if the PLC still answers, leave the server, drop the session."""
        self.faulted, self.fault_at = why, time.monotonic()
        self.stats["faults"] += 1
        link = self.link
        if link.lost is None:
            with contextlib.suppress(Exception):
                await link.write_hold(enable=False, timeout=min(self._timeout(), self.period))
                self.stats["holds"] += 1
        serving.cancel()
        with contextlib.suppress(asyncio.CancelledError, DHKitError, Exception):
            await serving
        self.say(f"PLC fault: {why}; stopped writing to the PLC, the server holds the robot (dead man); "
                 "reconnecting every second")
        await disconnect(self.client)
        self.client = None
        await asyncio.sleep(RETRY)

    async def _close(self) -> None:
        if self.view is not None:
            with contextlib.suppress(Exception):
                await self.view.close()
        if self.client is not None and self.link is not None and self.link.fault() is None:
            with contextlib.suppress(Exception):  # leave the crane holding, the PLC told we are gone
                await self.link.write_hold(enable=False, timeout=min(self._timeout(), 0.5))
        if self.client is not None:
            await disconnect(self.client)
            self.client = None
