"""Reusable asyncio clients of the control server: :class:`InputClient` and :class:`ViewClient`.

The input client sends input vectors (from a script, a recording, or a device another module reads);
the view client receives commands, runs the simulated actuators and reports ``theta_a`` back, as the
paper's visualisation does. Neither knows about terminals, Meshcat or pygame: a viewer plugs into
:class:`ViewClient` through its callbacks.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable

import numpy as np

from dhkit.control.actuators import SimulatedActuators
from dhkit.control.mapping import ControlInput
from dhkit.errors import DHKitError, InvalidParameterError
from dhkit.jsonable import jsonable
from dhkit.net import codec
from dhkit.net import protocol as proto
from dhkit.net.client_connection import ClientConnection, ConnectionRefused, ServerClosed, closed_reason
from dhkit.net.config import DEFAULT_HOST, DEFAULT_PORT, check_duration, check_rate

log = logging.getLogger(__name__)


class RobotMismatch(ConnectionRefused):
    """The view's robot model is not the one the server drives (name or D-H fingerprint differ)."""


class _Peer:
    """What both clients share: the server's welcome, and why the server closed the connection (taken over,
    stopped, killed, dropped) in one line, from the statuses and errors it sent."""

    _conn: ClientConnection
    statuses: list[dict]
    errors: list[dict]

    @property
    def welcome(self) -> dict:
        return self._conn.welcome

    @property
    def closed_reason(self) -> str:
        return closed_reason(self.statuses, self.errors, f"{self._conn.host}:{self._conn.port}")


class InputClient(_Peer):
    """Sends input vectors to the server. ``async with InputClient(...) as client: await client.run(path)``.

    ``sent_at`` maps each input's ``seq`` to its ``time.monotonic()`` send time (for latency
    measurements); ``errors`` and ``statuses`` collect what the server sent back; ``on_message(msg)``
    sees every message as it arrives.
    """

    def __init__(
        self,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        *,
        token: str | None = None,
        takeover: bool = False,
        name: str = "input",
        on_message: Callable[[dict], None] | None = None,
        keep_send_times: bool = False,
        tls_ca: str | None = None,
    ):
        self._conn = ClientConnection(host, port, "input", token=token, takeover=takeover, name=name, tls_ca=tls_ca)
        self.on_message = on_message
        self.keep_send_times = keep_send_times
        self.sent_at: dict[int, float] = {}
        self.errors: list[dict] = []
        self.statuses: list[dict] = []
        self.closed_by_server = False
        self._seq = 0
        self._listener: asyncio.Task | None = None

    @property
    def mapping(self) -> dict:
        """The server's current mapping (``k_p``, ``x_w``, ``k_v``, ... as lists, SI)."""
        return self._conn.welcome["mapping"]

    async def connect(self) -> dict:
        welcome = await self._conn.open()
        self._listener = asyncio.create_task(self._listen())
        return welcome

    async def _listen(self) -> None:
        while True:
            msg = await self._conn.recv()
            if msg is None:
                self.closed_by_server = True
                return
            kind = msg.get("type")
            if kind == "error":
                self.errors.append(msg)
            elif kind == "status":
                self.statuses.append(msg)
            elif kind == "mapping":
                self._conn.welcome["mapping"] = {k: v for k, v in msg.items() if k != "type"}
            if self.on_message is not None:
                self.on_message(msg)

    async def send(self, s: ControlInput) -> int:
        """Send one input vector; returns its ``seq``."""
        self._seq += 1
        if self.keep_send_times:
            self.sent_at[self._seq] = time.monotonic()
        await self._conn.send(proto.input_message(s, self._seq))
        return self._seq

    async def send_raw(self, message: dict | bytes) -> None:
        """Send any message or raw bytes (tests of the server's validation)."""
        data = message if isinstance(message, bytes) else codec.encode(message)
        self._conn.writer.write(data)
        await self._conn.writer.drain()

    async def set_mapping(self, **changes) -> None:
        """Change ``k_p``, ``x_w`` or ``k_v`` on the server (numbers or 3-lists)."""
        await self._conn.send({"type": "mapping", **{k: jsonable(v) for k, v in changes.items()}})

    async def run(
        self,
        source,
        *,
        rate: float = 50.0,
        duration: float | None = None,
        on_tick: Callable[[float, ControlInput], None] | None = None,
    ) -> int:
        """Stream ``source(t)`` (a path: :mod:`dhkit.devices.script`) at ``rate`` Hz until it is finished.

        ``source`` may have ``finished(t)``; ``duration`` [s] caps the run. Returns the count sent.
        """
        period = 1.0 / check_rate(rate)
        check_duration(duration)
        start = time.monotonic()
        count = 0
        while not self.closed_by_server:
            t = time.monotonic() - start
            if (duration is not None and t >= duration) or getattr(source, "finished", lambda _: False)(t):
                break
            s = source(t)
            try:
                await self.send(s)
            except ServerClosed:
                self.closed_by_server = True
                break
            if on_tick is not None:
                on_tick(t, s)
            count += 1
            next_t = start + count * period
            await asyncio.sleep(max(0.0, next_t - time.monotonic()))
        return count

    async def close(self) -> None:
        if self._listener:  # first: the server closing after our bye is not "closed by the server"
            self._listener.cancel()
        await self._conn.close()

    async def __aenter__(self):
        await self.connect()
        return self

    async def __aexit__(self, *exc):
        await self.close()


class ViewClient(_Peer):
    """Receives commands, runs :class:`SimulatedActuators`, and reports ``theta_a``/``thetadot_a`` back.

    The hook for viewers (the Meshcat view plugs in here)::

        def on_state(theta_a, command, view):   # after each command was applied to the actuators
            ...                                 # theta_a (n,) [rad/m]; command: Command; view: this client
        ViewClient(robot, on_state=on_state, on_status=lambda msg: ..., on_welcome=lambda msg: ...)

    ``view.actuators.theta_sub`` has the sub-chain's joints (the crane's rope) and ``view.robot`` the
    model. Callbacks run in the event loop: keep them short (or hand off to a thread).
    ``robot`` defaults to the one the server names in its welcome (a shipped robot or an existing
    file). ``keep_history`` stores ``(time.monotonic(), command message)`` in ``received``.
    """

    def __init__(
        self,
        robot=None,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        *,
        token: str | None = None,
        lag: float | None = None,
        q0=None,
        q_sub0=None,
        feedback: bool = True,
        name: str = "view",
        on_state: Callable | None = None,
        on_status: Callable[[dict], None] | None = None,
        on_welcome: Callable[[dict], None] | None = None,
        keep_history: bool = False,
        tls_ca: str | None = None,
        publish_vessel: bool = False,
        publish_swing: bool = False,
    ):
        self._conn = ClientConnection(host, port, "view", token=token, feedback=feedback, name=name, tls_ca=tls_ca)
        # A plant on a vessel (anything with ``mru()``) also sends the MRU's pose before each state.
        self.publish_vessel = publish_vessel
        # A plant with a hanging hook (``state().swing``) also sends the hook's swing before each state.
        self.publish_swing = publish_swing
        self.robot = robot
        if lag is not None and not (math.isfinite(lag) and lag > 0):  # before connecting, not after
            raise InvalidParameterError(f"lag must be a time constant > 0 s or None, got {lag}")
        self.lag, self.q0, self.q_sub0 = lag, q0, q_sub0
        self.feedback = feedback
        self.on_state, self.on_status, self.on_welcome = on_state, on_status, on_welcome
        self.keep_history = keep_history
        self.received: list[tuple[float, dict]] = []
        self.statuses: list[dict] = []
        self.errors: list[dict] = []
        self.actuators: SimulatedActuators | None = None
        self.last_command = None
        self.commands = 0
        self.closed_by_server = False  # run() ended because the server closed the connection
        self._last_seq: int | None = None

    async def connect(self) -> dict:
        welcome = await self._conn.open()
        info = welcome["robot"]
        if self.robot is None:
            try:
                self.robot = robot_from_welcome(welcome, f"{self._conn.host}:{self._conn.port}")
            except DHKitError:
                await self._conn.close()
                raise
        mismatch = robot_mismatch(self.robot, info)
        if mismatch:
            await self._conn.close()
            raise RobotMismatch(mismatch)
        if self.actuators is None:
            self.actuators = SimulatedActuators(self.robot, self.lag, q0=self.q0, q_sub0=self.q_sub0)
        if self.on_welcome is not None:
            self.on_welcome(welcome)
        await self._report(None)  # the server resumes from where this robot is
        return welcome

    async def _report(self, seq: int | None) -> None:
        if not self.feedback:
            return
        act = self.actuators
        if self.publish_vessel:
            samples = act.mru_samples() if hasattr(act, "mru_samples") else [act.mru()]
            for sample in samples:  # every MRU output since the last state (100-200 Hz units: several)
                await self._conn.send(proto.vessel_message(sample))
        if self.publish_swing:
            from dhkit.control.shaping import SwingMeasurement

            swing = SwingMeasurement.from_plant(act.state())
            if swing is not None:
                await self._conn.send(proto.swing_message(swing))
        msg = {"type": "state", "theta_a": act.theta, "thetadot_a": act.thetadot}
        if seq is not None:
            msg["seq"] = seq
        if act.theta_sub is not None:
            msg["theta_sub_a"], msg["thetadot_sub_a"] = act.theta_sub, act.thetadot_sub
        await self._conn.send(jsonable(msg))

    async def run(self, *, duration: float | None = None, max_commands: int | None = None) -> int:
        """Follow commands until the server closes, ``duration`` [s] passes or ``max_commands`` arrive.

        ``closed_by_server`` tells afterwards whether the server ended it."""
        check_duration(duration)
        start = time.monotonic()
        while True:
            timeout = None if duration is None else duration - (time.monotonic() - start)
            if timeout is not None and timeout <= 0:
                break
            try:
                msg = await asyncio.wait_for(self._conn.recv(), timeout)
            except asyncio.TimeoutError:
                break
            if msg is None:
                self.closed_by_server = True
                break
            try:
                await self._on_message(msg)
            except ServerClosed:
                self.closed_by_server = True
                break
            if max_commands is not None and self.commands >= max_commands:
                break
        return self.commands

    async def _on_message(self, msg: dict) -> None:
        kind = msg.get("type")
        if kind == "command":
            if self.keep_history:
                self.received.append((time.monotonic(), msg))
            cmd = proto.command_from_message(msg)
            # A watcher gets one tick in several (and any view may lose some when behind): the joints
            # move for the ticks skipped too, at the command's dt each, up to one second.
            gap = 1 if self._last_seq is None or cmd.seq <= self._last_seq else cmd.seq - self._last_seq
            self._last_seq = cmd.seq
            theta, _ = self.actuators.step(cmd, min(1.0, max(cmd.dt, gap * cmd.dt)))
            self.last_command = cmd
            self.commands += 1
            await self._report(msg.get("seq"))
            if self.on_state is not None:
                self.on_state(theta, cmd, self)
        elif kind == "status":
            self.statuses.append(msg)
            if self.on_status is not None:
                self.on_status(msg)
        elif kind == "error":
            self.errors.append(msg)
            log.warning("server error: %s: %s", msg.get("field"), msg.get("message"))

    def tool_position(self) -> np.ndarray:
        return self.actuators.tool_position()

    async def close(self) -> None:
        await self._conn.close()

    async def __aenter__(self):
        await self.connect()
        return self

    async def __aexit__(self, *exc):
        await self.close()


def robot_from_welcome(welcome: dict, where: str = "the server"):
    """The robot a server drives, from its welcome: built from the robot file it sends (``robot_file``), or,
    from a server that sends none (an older one), the shipped robot of that name."""
    from dhkit.errors import RobotNotFoundError
    from dhkit.model.robot import Robot, load_robot, shipped_robots
    from dhkit.model.robotfile import parse_robot

    info = welcome.get("robot") or {}
    sent = welcome.get("robot_file")
    if isinstance(sent, dict) and isinstance(sent.get("xml"), str):
        return Robot(parse_robot(sent["xml"], f"{where}:{sent.get('name') or 'robot.xml'}"))
    name = str(info.get("name"))
    if name in shipped_robots():
        return load_robot(name)
    raise RobotNotFoundError(
        f"the server at {where} drives '{name}', which is not a shipped robot, and does not send its robot file "
        f"(an older dhkit): give the view the server's robot file (--robot FILE.xml)"
    )


def robot_mismatch(robot, info: dict) -> str | None:
    """Why ``robot`` is not the robot the server describes in ``info`` (its welcome), or ``None``.

    Name, joint count and, when the server sends one, the fingerprint of the D-H table, joint names
    and limits (:func:`dhkit.net.protocol.robot_fingerprint`) must all agree.
    """
    theirs = f"'{info.get('name')}' ({info.get('n')} joints)"
    ours = f"'{robot.name}' ({robot.n} joints)"
    if robot.n != info.get("n") or robot.name != info.get("name"):
        return f"the server drives {theirs}; this view has {ours}: give the same robot (or leave --robot out)"
    fingerprint = info.get("fingerprint")
    if fingerprint is not None and fingerprint != proto.robot_fingerprint(robot):
        return (
            f"the server's {theirs} is not this view's model of it: the D-H table, joint names or limits "
            f"differ (fingerprint {fingerprint} vs {proto.robot_fingerprint(robot)}); use the server's robot file"
        )
    return None
