"""The session's rules without I/O: roles, takeover, the dead man, hold reasons and the state sequence checks.

:class:`SessionCore` takes the typed messages of :mod:`dhkit.net.protocol` (and the time) and returns
what the server must do as a list of actions (send, broadcast, close, record, hand to the controller),
in order; :meth:`SessionCore.plan` says what each tick asks of the controller (a step or a hold, and
why). Nothing here touches a socket, a thread or the controller, so every rule is unit-tested alone
(tests/test_net_session_core.py); :mod:`dhkit.net.server` carries the actions out.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from dhkit.control.mapping import ControlInput
from dhkit.errors import ProtocolError
from dhkit.net import protocol as proto
from dhkit.net.auth import TokenGate

# The server's own logger: its records (and the CLI's filters on them) are the server's.
log = logging.getLogger("dhkit.net.server")


class Peer:
    """One client as the session sees it: its address, its hello once said, the last state it answered."""

    def __init__(self, peer: str, ip: str):
        self.peer, self.ip = peer, ip  # "host:port" and host
        self.hello: proto.Hello | None = None
        self.last_state_seq: int | None = None
        self.why: str | None = None  # why its connection ended (for the one log line)

    @property
    def role(self) -> str | None:
        return self.hello.role if self.hello else None

    @property
    def who(self) -> str:
        """``peer (role 'name')`` for the log."""
        if self.hello is None:
            return f"{self.peer} (no hello)"
        return f"{self.peer} ({self.role}" + (f" '{self.hello.name}')" if self.hello.name else ")")


# ---- actions: what the server does, in the order given ------------------------------------------------
@dataclass(frozen=True)
class Send:
    """Queue ``message`` to ``to`` (a droppable one may be dropped when it falls behind)."""

    to: Peer
    message: dict
    droppable: bool = True


@dataclass(frozen=True)
class Error:
    """Answer ``to`` with an error (never dropped); ``fatal`` closes it after; ``why`` is the log's reason."""

    to: Peer
    error: ProtocolError | str
    fatal: bool = False
    why: str | None = None


@dataclass(frozen=True)
class Close:
    """Close ``peer`` once its queue is sent."""

    peer: Peer
    why: str


@dataclass(frozen=True)
class Welcome:
    """Send ``to`` its welcome first in its queue; ``driving``: an input client drives at that moment."""

    to: Peer
    driving: bool


@dataclass(frozen=True)
class Broadcast:
    """``message`` to every client that said hello."""

    message: dict


@dataclass(frozen=True)
class Record:
    """One line of the recording."""

    kind: str
    fields: dict


@dataclass(frozen=True)
class Wake:
    """A new input: the next tick may take its slot early."""


WAKE = Wake()  # frozen and without fields: one for every input


@dataclass(frozen=True)
class Deliver:
    """A message for the controller: ``mapping`` (the driver's change), ``vessel`` or ``swing`` (a view's)."""

    peer: Peer
    message: Any


@dataclass(frozen=True)
class Sync:
    """Resume from where the (re)connected driving view says the robot is, before this tick's call."""

    theta_a: np.ndarray
    theta_sub_a: np.ndarray | None


@dataclass(frozen=True)
class Call:
    """What a tick asks of the controller: ``kind`` "step" (with ``input``) or "hold" (with its ``reason``),
    at the robot's reported ``theta_a`` ``(n,)`` / ``theta_sub_a`` ``(m,)`` (None: not known), ``dt`` [s]."""

    kind: str
    theta_a: np.ndarray | None
    theta_sub_a: np.ndarray | None
    dt: float
    state_seq: int | None
    reason: str | None = None
    input: ControlInput | None = None
    input_seq: int | None = None

    def record(self) -> dict:
        """The call as a ``command`` line of the recording carries it (docs/protocol.md, Recording)."""
        out: dict = {"kind": self.kind}
        if self.kind == "hold":
            out["reason"] = self.reason
        else:
            out["input_seq"] = self.input_seq
        out.update(theta_a=self.theta_a, theta_sub_a=self.theta_sub_a, dt=self.dt, state_seq=self.state_seq)
        if self.kind == "step":
            out["input"] = proto.input_fields(self.input)
        return out


def status(event: str, message: str, *, hold: bool = False) -> list:
    """A status event to every client, and its line in the recording."""
    return [
        Broadcast({"type": "status", "event": event, "message": message, "hold": hold}),
        Record("event", {"event": event, "message": message}),
    ]


class SessionCore:
    """Who drives, which view is the robot, and what each tick asks of the controller.

    - one input client drives at a time; a second is refused unless its hello asks to take over;
    - the first view that reports a state is the robot (the driving view); it gone, the robot holds
      until a view reports again, and the controller resumes (syncs) from that view's state;
    - a state answers a command: never one not sent yet (``seq`` beyond :attr:`seq`), never out of order;
    - the dead man: no input for ``deadman`` seconds holds the robot (so does no input client).
    """

    def __init__(self, deadman: float, gate: TokenGate | None = None, stats: dict | None = None, *,
                 records: bool = True):
        self.deadman = deadman  # [s]
        self.records = records  # False: no Record of each input and state (nobody records; 1000 a second at 500 Hz)
        self.gate = gate or TokenGate(None)
        self.stats = stats if stats is not None else {"refused": 0}
        self.driver: Peer | None = None
        self.views: list[Peer] = []  # in connection order; the first with feedback is the robot
        self.input: ControlInput | None = None
        self.input_seq: int | None = None
        self.input_time = -np.inf  # [s] when the driver's latest input arrived
        self.state: proto.StateMsg | None = None
        self.state_from: Peer | None = None
        self.lost_view: str | None = None  # the driving view that left, until another reports
        self.need_sync = False
        self.seq = 0  # the last command sent
        self.held_for: str | None = None

    # ---- messages -----------------------------------------------------------------------------------
    def receive(self, peer: Peer, msg, now: float) -> list:
        """One valid message from ``peer`` at ``now`` [s, monotonic]: the actions it causes."""
        if peer.hello is None:
            if not isinstance(msg, proto.Hello):
                return [Error(peer, ProtocolError(
                    'send a hello first: {"type": "hello", "version": 1, "role": "input"|"view"}', field="type"))]
            return self._hello(peer, msg, now)
        if isinstance(msg, proto.Hello):
            return [Error(peer, ProtocolError("hello was already received on this connection", field="type"))]
        if isinstance(msg, proto.InputMsg):
            return self._input(peer, msg, now)
        if isinstance(msg, proto.StateMsg):
            return self._state(peer, msg)
        if isinstance(msg, proto.MappingMsg):
            if peer is not self.driver:
                return [Error(peer, ProtocolError("only the driving input client may change the mapping",
                                                  field="type"))]
            return [Deliver(peer, msg)]
        if isinstance(msg, proto.VesselMsg):
            if peer.role != "view":
                return [Error(peer, ProtocolError("'vessel' messages come from a view or MRU client; this is an "
                                                  "input", field="type"))]
            return [Deliver(peer, msg)]
        if isinstance(msg, proto.SwingMsg):
            if peer.role != "view":
                return [Error(peer, ProtocolError("'swing' messages come from a view or swing-sensor client; this "
                                                  "is an input", field="type"))]
            return [Deliver(peer, msg)]
        if isinstance(msg, proto.Ping):
            return [Send(peer, {"type": "pong", "id": msg.id, "time": time.time()})]
        if isinstance(msg, proto.Bye):
            return [Close(peer, "said bye")]
        return []

    def _hello(self, peer: Peer, hello: proto.Hello, now: float) -> list:
        gate = self.gate
        if not gate.admits(hello.token):
            gate.wrong(peer.ip, peer.peer, now, missing=hello.token is None)
            self.stats["refused"] += 1
            return [
                Record("event", {"event": "refused", "peer": peer.peer, "reason": "token"}),
                Error(peer, ProtocolError("wrong or missing token", field="token"), fatal=True,
                      why="refused: wrong or missing token"),
            ]
        if gate.required:
            gate.forget(peer.ip)
        out: list = []
        if hello.role == "input" and self.driver is not None:
            if not hello.takeover:
                self.stats["refused"] += 1
                return [Error(
                    peer,
                    ProtocolError(
                        f"an input client ({self.driver.who}) is already driving; one drives at a time. "
                        'Take over with `dhkit input --takeover` (a hello with "takeover": true)',
                        field="role",
                    ),
                    fatal=True,
                    why=f"refused: {self.driver.who} is driving",
                )]
            old = self.driver
            peer.hello = hello  # for its name in the messages below
            taken = {"type": "status", "event": "taken_over", "message": f"input taken over by {peer.who}",
                     "hold": False, "by": peer.who}
            out += [Send(old, taken, droppable=False), Close(old, f"taken over by {peer.who}")]
            self.driver = None
            log.info("input %s taken over by %s", old.who, peer.who)
        peer.hello = hello
        out.append(Welcome(peer, driving=self.driver is not None))  # first in its queue, before any command
        if hello.role == "input":
            self.driver = peer
            self.input, self.input_seq = None, None
            out += status("input_connected", f"input client {peer.who} is driving")
        else:
            self.views.append(peer)
        out.append(Record("event", {"event": "hello", "peer": peer.peer, "role": hello.role, "name": hello.name}))
        log.info("%s connected", peer.who)
        return out

    def _input(self, peer: Peer, msg: proto.InputMsg, now: float) -> list:
        if peer.role != "input":
            return [Error(peer, ProtocolError("'input' messages come from the input client; this is a view",
                                              field="type"))]
        if peer is not self.driver:
            return []
        self.input, self.input_seq = msg.input, msg.seq
        self.input_time = now
        if not self.records:
            return [WAKE]
        return [Record("input", {"seq": msg.seq, **proto.input_fields(msg.input)}), WAKE]

    def _state(self, peer: Peer, msg: proto.StateMsg) -> list:
        if peer.role != "view":
            return [Error(peer, ProtocolError("'state' messages come from a view client; this is an input",
                                              field="type"))]
        if not peer.hello.feedback:
            return []
        if msg.seq is not None:  # a state answers a command: never one not sent yet, never out of order
            if msg.seq > self.seq:
                return [Error(peer, ProtocolError(
                    f"answers command {msg.seq}, which was never sent (last: {self.seq}); state ignored", field="seq"))]
            if peer.last_state_seq is not None and msg.seq <= peer.last_state_seq:
                return [Error(peer, ProtocolError(
                    f"{msg.seq} is not after the previous state's {peer.last_state_seq} (stale or out of order); "
                    "state ignored", field="seq"))]
            peer.last_state_seq = msg.seq
        out: list = []
        if self.state_from is None:  # the first view to report is the robot; a view that never
            self.state_from = peer  # reports (stuck, or only watching) cannot hold the others up
            self.need_sync = True  # (re)connected: resume from where it says the robot is
            if self.lost_view is not None:
                self.lost_view = None
                out += status("view_connected", f"view {peer.who} is the robot again; resuming")
        if peer is not self.state_from:
            return out
        self.state = msg
        if self.records:
            out.append(Record("state", {"seq": msg.seq, "theta_a": msg.theta_a, "thetadot_a": msg.thetadot_a,
                                        "theta_sub_a": msg.theta_sub_a, "thetadot_sub_a": msg.thetadot_sub_a}))
        return out

    def disconnect(self, peer: Peer, why: str) -> list:
        """``peer`` is gone (``why``): the roles it held are free, and everyone is told what that means."""
        out: list = []
        if peer is self.driver:
            self.driver = None
            self.input = None
            out += status("input_disconnected", f"the input client {peer.who} left ({why}); holding", hold=True)
        if peer in self.views:
            self.views.remove(peer)
            if peer is self.state_from:
                self.state_from = None
                self.lost_view = peer.who
                out += status("view_disconnected", f"the driving view {peer.who} left ({why}); holding until a "
                              "view reports the robot's state", hold=True)
        if peer.hello:
            out.append(Record("event", {"event": "disconnected", "peer": peer.peer, "role": peer.role, "why": why}))
        dropped = why.startswith(("dropped", "too many")) or "bug" in why
        log.log(logging.WARNING if dropped else logging.INFO, "%s left: %s", peer.who, why)
        return out

    # ---- ticks ----------------------------------------------------------------------------------------
    def plan(self, now: float, dt: float, *, have_command: bool) -> tuple[Call | None, list]:
        """This tick's call (None: nothing may move) and the actions before it (a sync, holding news).

        ``have_command``: a command was computed before (a hold then keeps it; without one and without a
        reported state nobody knows where the robot is, and a hold "at home" could move a real one)."""
        out: list = []
        state = self.state
        theta = state.theta_a if state is not None else None
        theta_sub = state.theta_sub_a if state is not None else None
        if self.need_sync and state is not None:
            self.need_sync = False
            out.append(Sync(theta, theta_sub))
        reason = self.hold_reason(now)
        if reason != self.held_for:  # tell the views when the robot starts or stops holding
            if reason is not None and reason.startswith("dead man"):
                out += status("deadman", f"{reason}; holding", hold=True)
            elif reason is None and self.held_for is not None and self.held_for.startswith("dead man"):
                # only after a real hold: the first input after "no input client" is not a resumption
                out += status("resumed", "input is driving again")
            self.held_for = reason
        seq = state.seq if state else None
        if reason is not None:
            if state is None and not have_command:
                return None, out
            return Call("hold", theta, theta_sub, dt, seq, reason=reason), out
        return Call("step", theta, theta_sub, dt, seq, input=self.input, input_seq=self.input_seq), out

    def hold_reason(self, now: float) -> str | None:
        """Why the robot holds at ``now`` [s, monotonic], or None when the input drives it."""
        if self.state_from is None and self.lost_view is not None:
            return "no driving view"  # the robot's own report is gone
        if self.driver is None or self.input is None:
            return "no input client"
        if now - self.input_time > self.deadman:
            return f"dead man: no input for {self.deadman:g} s"
        return None

    def next_seq(self) -> int:
        """The sequence number of the command about to be sent."""
        self.seq += 1
        return self.seq
