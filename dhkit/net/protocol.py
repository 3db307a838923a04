"""The wire protocol: newline-delimited JSON messages and their validation (no sockets here).

Every line is one JSON object with a ``type``. :func:`parse_line` turns bytes into a validated,
typed message or raises :class:`~dhkit.errors.ProtocolError` naming the field that was wrong; the
server answers that with an ``error`` message and keeps serving. docs/protocol.md documents every
message with examples; this module is its executable form (its line codec is
:mod:`dhkit.net.codec`, its field checks
:mod:`dhkit.net.fields`, the robot a welcome describes :mod:`dhkit.net.robot_wire`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from dhkit.control.mapping import CHAINS, MODES, ControlInput
from dhkit.errors import ProtocolError
from dhkit.net.codec import decode_line
from dhkit.net.fields import MAX_AXES, boolean, integer, is_number, kind_of, numbers, sender_time, string

PROTOCOL_VERSION = 1
MAX_BUTTONS = 32
ROLES = ("input", "view")
CLIENT_TYPES = ("hello", "input", "state", "mapping", "ping", "bye", "vessel", "swing")


STATE_TOLERANCE = 0.01  # a reported joint may be this fraction of its range outside its limits (sensor noise)


@dataclass(frozen=True)
class Dimensions:
    """What the server's robot makes valid: ``n`` arm joints, ``m`` sub-chain joints, and (optional)
    the joint limits a reported state must respect: ``lower``/``upper`` ``(n,)``, ``sub_lower``/
    ``sub_upper`` ``(m,)`` [rad or m] as tuples, ``names``/``sub_names`` for the error messages."""

    n: int
    m: int = 0
    lower: tuple | None = None
    upper: tuple | None = None
    names: tuple | None = None
    sub_lower: tuple | None = None
    sub_upper: tuple | None = None
    sub_names: tuple | None = None

    @classmethod
    def for_robot(cls, robot) -> Dimensions:
        sub = robot.end_effector

        def tup(a):
            return tuple(float(v) for v in a)

        return cls(
            n=robot.n,
            m=sub.n if sub is not None else 0,
            lower=tup(robot.lower),
            upper=tup(robot.upper),
            names=tuple(robot.joint_names),
            sub_lower=tup(sub.lower) if sub is not None else None,
            sub_upper=tup(sub.upper) if sub is not None else None,
            sub_names=tuple(sub.joint_names) if sub is not None else None,
        )


# ---- typed client messages ----------------------------------------------------------------------
@dataclass(frozen=True)
class Hello:
    role: str
    version: int
    token: str | None = None
    takeover: bool = False
    feedback: bool = True  # a view that reports theta_a (False: it only watches)
    name: str = ""


@dataclass(frozen=True)
class InputMsg:
    input: ControlInput
    seq: int | None = None


@dataclass(frozen=True)
class StateMsg:
    """Shapes: ``theta_a``, ``thetadot_a`` ``(n,)``; ``theta_sub_a``, ``thetadot_sub_a`` ``(m,)`` or None."""

    theta_a: np.ndarray
    thetadot_a: np.ndarray | None = None
    theta_sub_a: np.ndarray | None = None
    thetadot_sub_a: np.ndarray | None = None
    seq: int | None = None


@dataclass(frozen=True)
class MappingMsg:
    """A partial mapping change: only the fields given (``k_p``, ``x_w``, ``k_v`` ``(3,)``)."""

    changes: dict


@dataclass(frozen=True)
class Ping:
    id: Any = None


@dataclass(frozen=True)
class Bye:
    pass


# ---- parsing ----------------------------------------------------------------------------------------
def parse_line(line: bytes, dims: Dimensions):
    """Bytes of one line to a typed message (:class:`Hello`, :class:`InputMsg`, ...)."""
    return parse_message(decode_line(line), dims)


def parse_message(obj: dict, dims: Dimensions):
    kind = obj.get("type")
    if kind is None:
        raise ProtocolError("missing; every message has a 'type'", field="type")
    if not isinstance(kind, str) or kind not in CLIENT_TYPES:
        raise ProtocolError(f"unknown message type {kind!r}; valid: {', '.join(CLIENT_TYPES)}", field="type")
    return _PARSERS[kind](obj, dims)


def _hello(obj: dict, dims: Dimensions) -> Hello:
    version = integer(obj, "version", required=True)
    if version != PROTOCOL_VERSION:
        raise ProtocolError(
            f"version {version} is not supported; this server speaks {PROTOCOL_VERSION}", field="version"
        )
    role = string(obj, "role", required=True)
    if role not in ROLES:
        raise ProtocolError(f"'{role}' is not a role; valid: {', '.join(ROLES)}", field="role")
    return Hello(
        role=role,
        version=version,
        token=string(obj, "token"),
        takeover=boolean(obj, "takeover", default=False),
        feedback=boolean(obj, "feedback", default=True),
        name=string(obj, "name") or "",
    )


def _input(obj: dict, dims: Dimensions) -> InputMsg:
    axes = numbers(obj, "axes", required=True, min_len=0, max_len=MAX_AXES, lo=-1.0, hi=1.0)
    buttons = obj.get("buttons", [])
    if not isinstance(buttons, list):
        raise ProtocolError(f"must be a list of booleans (or 0/1), got {kind_of(buttons)}", field="buttons")
    if len(buttons) > MAX_BUTTONS:
        raise ProtocolError(f"has {len(buttons)} entries; at most {MAX_BUTTONS}", field="buttons")
    for i, b in enumerate(buttons):
        if not (isinstance(b, bool) or (type(b) is int and b in (0, 1))):
            raise ProtocolError(f"must be true/false or 0/1, got {b!r}", field=f"buttons[{i}]")
    sub = None
    if obj.get("sub") is not None:
        if dims.m == 0:
            raise ProtocolError("this robot has no end-effector sub-chain; leave 'sub' out", field="sub")
        sub = numbers(obj, "sub", required=True, min_len=dims.m, max_len=dims.m, lo=-1.0, hi=1.0)
    mode = string(obj, "mode")
    if mode is not None and mode not in MODES:
        raise ProtocolError(f"'{mode}' is not a mode; valid: {', '.join(MODES)}", field="mode")
    chain = string(obj, "chain")
    if chain is not None and chain not in CHAINS:
        raise ProtocolError(f"'{chain}' is not a chain; valid: {', '.join(CHAINS)}", field="chain")
    if chain == "end_effector" and dims.m == 0:
        raise ProtocolError("this robot has no end-effector sub-chain; valid: arm", field="chain")
    s = ControlInput(axes=axes, buttons=tuple(bool(b) for b in buttons), sub=sub, mode=mode, chain=chain)
    return InputMsg(input=s, seq=integer(obj, "seq"))


def _state(obj: dict, dims: Dimensions) -> StateMsg:
    theta = numbers(obj, "theta_a", required=True, min_len=dims.n, max_len=dims.n)
    thetadot = numbers(obj, "thetadot_a", min_len=dims.n, max_len=dims.n)
    sub = sub_dot = None
    if dims.m:
        sub = numbers(obj, "theta_sub_a", min_len=dims.m, max_len=dims.m)
        sub_dot = numbers(obj, "thetadot_sub_a", min_len=dims.m, max_len=dims.m)
    elif obj.get("theta_sub_a") is not None:
        raise ProtocolError("this robot has no end-effector sub-chain; leave it out", field="theta_sub_a")
    _within_limits("theta_a", theta, dims.lower, dims.upper, dims.names)
    if sub is not None:
        _within_limits("theta_sub_a", sub, dims.sub_lower, dims.sub_upper, dims.sub_names)
    return StateMsg(theta_a=theta, thetadot_a=thetadot, theta_sub_a=sub, thetadot_sub_a=sub_dot,
                    seq=integer(obj, "seq"))


def _within_limits(field: str, values: np.ndarray, lower, upper, names) -> None:
    """A state the robot cannot be in (a joint beyond its limits by more than ``STATE_TOLERANCE`` of
    its range) is refused: the controller would otherwise resume from an impossible configuration."""
    if lower is None or upper is None:
        return
    for i, (v, lo, hi) in enumerate(zip(values, lower, upper)):
        span = hi - lo if math.isfinite(hi - lo) else 0.0
        slack = max(1e-9, STATE_TOLERANCE * span)
        if v < lo - slack or v > hi + slack:
            name = f" of joint '{names[i]}'" if names else ""
            raise ProtocolError(
                f"{v:g} is outside the limits [{lo:g}, {hi:g}]{name} (rad or m); state ignored",
                field=f"{field}[{i}]",
            )


def _mapping(obj: dict, dims: Dimensions) -> MappingMsg:
    changes = {}
    for name in ("k_p", "k_v"):
        if obj.get(name) is not None:
            value = obj[name]
            if is_number(value):
                if not (value >= 0 and value <= 1e300):
                    raise ProtocolError(f"must be >= 0 (and at most 1e300), got {value:.6g}", field=name)
                changes[name] = float(value)
            else:
                changes[name] = numbers(obj, name, min_len=3, max_len=3, lo=0.0)
    if obj.get("x_w") is not None:
        changes["x_w"] = numbers(obj, "x_w", min_len=3, max_len=3)
    if not changes:
        raise ProtocolError("give at least one of k_p, x_w, k_v", field="k_p")
    return MappingMsg(changes=changes)


def _ping(obj: dict, dims: Dimensions) -> Ping:
    ident = obj.get("id")
    if ident is not None and not (isinstance(ident, (str, bool)) or is_number(ident)):
        raise ProtocolError(f"must be a string or a number, got {kind_of(ident)}", field="id")
    return Ping(id=ident)


# ---- at sea: the vessel's pose from the plant or a real MRU (docs/protocol.md, "vessel") ---------------
VESSEL_MAX_OFFSET = 100.0  # [m] surge, sway, heave beyond this are not a vessel's wave motion
VESSEL_MAX_ANGLE = math.pi / 2  # [rad] roll, pitch; yaw is any finite angle


@dataclass(frozen=True)
class VesselMsg:
    """``pose`` ``(6,)``: surge, sway, heave [m], roll, pitch, yaw [rad] of the vessel in the earth frame;
    ``velocity`` ``(6,)`` their rates [m/s, rad/s] (zeros when not sent); ``t`` [s] the sender's time."""

    pose: np.ndarray
    velocity: np.ndarray
    t: float | None = None
    latency: float = 0.0  # [s] the measurement's age when sent (the sensor's delay), 0: the pose now
    lever: np.ndarray | None = None  # (3,) [m] the vessel-frame point pose[:3] is of (the MRU's place)


def _vessel(obj: dict, dims: Dimensions) -> VesselMsg:
    pose = numbers(obj, "pose", required=True, min_len=6, max_len=6)
    vel = numbers(obj, "velocity", min_len=6, max_len=6)
    for i, name in enumerate(("surge", "sway", "heave")):
        if abs(pose[i]) > VESSEL_MAX_OFFSET:
            raise ProtocolError(f"{name} {pose[i]:g} m is beyond +-{VESSEL_MAX_OFFSET:g} m", field=f"pose[{i}]")
    for i, name in ((3, "roll"), (4, "pitch")):
        if abs(pose[i]) > VESSEL_MAX_ANGLE:
            raise ProtocolError(f"{name} {pose[i]:g} rad is beyond +-pi/2", field=f"pose[{i}]")
    latency = obj.get("latency", 0.0)
    if not is_number(latency) or not 0.0 <= latency <= 10.0:
        raise ProtocolError(f"must be a number 0 to 10 [s], got {latency!r}", field="latency")
    lever = numbers(obj, "lever", min_len=3, max_len=3)
    if lever is not None and np.any(np.abs(lever) > 500.0):
        raise ProtocolError("is beyond +-500 m of the centre of motion", field="lever")
    return VesselMsg(pose=pose, velocity=np.zeros(6) if vel is None else vel, t=sender_time(obj),
                     latency=float(latency), lever=lever)


def vessel_message(state) -> dict:
    """The ``vessel`` message for a ``VesselState`` (what the MuJoCo plant's MRU publishes)."""
    msg = {"type": "vessel", "t": float(state.t), "pose": [float(v) for v in state.pose],
           "velocity": [float(v) for v in state.velocity]}
    if getattr(state, "latency", 0.0):
        msg["latency"] = float(state.latency)
    lever = getattr(state, "lever", None)
    if lever is not None and np.any(lever):
        msg["lever"] = [float(v) for v in lever]
    return msg


# ---- anti-sway: the hook's measured swing from the plant or a rope-angle sensor (docs/protocol.md, "swing") -
SWING_MAX_ANGLE = math.pi / 2  # [rad] a hook offset beyond the rope's length is not a swing
SWING_MAX_RATE = 100.0  # [rad/s] far beyond any pendulum on a rope of 0.5 m or more (sqrt(g/L) ~ 4.4 rad/s)
SWING_MAX_LENGTH = 10_000.0  # [m] rope length


@dataclass(frozen=True)
class SwingMsg:
    """``angle`` ``(2,)`` [rad]: the hook's horizontal offset from straight below the rope's top over the rope
    length (robot frame x, y); ``rate`` ``(2,)`` its rate [rad/s] (zeros when not sent); ``rope_length`` [m]
    (None: the controller's own, from the winch joint); ``t`` [s] the sender's clock."""

    angle: np.ndarray
    rate: np.ndarray
    rope_length: float | None = None
    t: float | None = None

    def measurement(self, t: float = 0.0):
        """As the controller's :class:`~dhkit.control.shaping.SwingMeasurement` (its age counts from receipt)."""
        from dhkit.control.shaping import SwingMeasurement

        return SwingMeasurement(float(t), self.angle.copy(), self.rate.copy(), self.rope_length)


def _swing(obj: dict, dims: Dimensions) -> SwingMsg:
    angle = numbers(obj, "angle", required=True, min_len=2, max_len=2, lo=-SWING_MAX_ANGLE, hi=SWING_MAX_ANGLE)
    rate = numbers(obj, "rate", min_len=2, max_len=2, lo=-SWING_MAX_RATE, hi=SWING_MAX_RATE)
    length = obj.get("rope_length")
    if length is not None:
        if not is_number(length):
            raise ProtocolError(f"must be a number [m], got {kind_of(length)}", field="rope_length")
        if not 0 < length <= SWING_MAX_LENGTH:  # a huge integer compares without overflow
            shown = f"{length:g} m" if abs(length) <= 1e300 else "the value"
            raise ProtocolError(f"{shown} is outside (0, {SWING_MAX_LENGTH:g}] m", field="rope_length")
    t = sender_time(obj)
    return SwingMsg(angle=angle, rate=np.zeros(2) if rate is None else rate,
                    rope_length=None if length is None else float(length), t=None if t is None else float(t))


def swing_message(measurement) -> dict:
    """The ``swing`` message for a :class:`~dhkit.control.shaping.SwingMeasurement` (what the MuJoCo plant's
    view sends, from ``SwingMeasurement.from_plant(plant.state())``)."""
    msg = {"type": "swing", "t": float(measurement.t), "angle": [float(v) for v in measurement.angle],
           "rate": [float(v) for v in measurement.rate]}
    if measurement.length is not None:
        msg["rope_length"] = float(measurement.length)
    return msg


_PARSERS = {
    "hello": _hello,
    "input": _input,
    "state": _state,
    "mapping": _mapping,
    "ping": _ping,
    "bye": lambda obj, dims: Bye(),
    "vessel": _vessel,
    "swing": _swing,
}


# ---- server messages ----------------------------------------------------------------------------------
def error_message(exc: ProtocolError | str, *, fatal: bool = False) -> dict:
    if isinstance(exc, ProtocolError):
        return {"type": "error", "field": exc.field, "message": exc.reason, "fatal": fatal}
    return {"type": "error", "field": None, "message": str(exc), "fatal": fatal}


def command_message(cmd, *, seq: int, input_seq: int | None, state_seq: int | None, stale: bool = False) -> dict:
    """A :class:`~dhkit.control.controller.Command` on the wire (SI units)."""
    msg = {
        "type": "command", "seq": seq, "t": cmd.t, "dt": cmd.dt, "mode": cmd.mode, "chain": cmd.chain,
        "q": cmd.q, "qdot": cmd.qdot, "position": cmd.position, "target": cmd.target, "xdot": cmd.xdot,
        "hold": cmd.hold, "reason": cmd.reason, "input_seq": input_seq, "state_seq": state_seq,
        "solver": cmd.solver, "solve_time_s": cmd.solve_time_s, "error": cmd.error, "stale": stale,
    }
    if cmd.q_sub is not None:
        msg["q_sub"], msg["qdot_sub"] = cmd.q_sub, cmd.qdot_sub
    if getattr(cmd, "keepout", None):  # the keep-out zone this command was stopped at (docs/protocol.md)
        msg["keepout"] = cmd.keepout
    return msg


def command_from_message(msg: dict):
    """A received ``command`` message back into a :class:`~dhkit.control.controller.Command`."""
    from dhkit.control.controller import Command

    def arr(name):
        value = msg.get(name)
        return None if value is None else np.asarray(value, dtype=float)

    return Command(
        seq=int(msg["seq"]),
        t=float(msg["t"]),
        dt=float(msg["dt"]),
        mode=msg["mode"],
        chain=msg["chain"],
        q=arr("q"),
        qdot=arr("qdot"),
        position=arr("position"),
        target=arr("target"),
        xdot=arr("xdot"),
        q_sub=arr("q_sub"),
        qdot_sub=arr("qdot_sub"),
        error=msg.get("error"),
        solver=msg.get("solver"),
        solve_time_s=float(msg.get("solve_time_s") or 0.0),
        hold=bool(msg.get("hold")),
        reason=msg.get("reason") or "",
        keepout=msg.get("keepout") if isinstance(msg.get("keepout"), str) else None,
    )


def input_fields(s: ControlInput) -> dict:
    """An input's fields (``axes``, ``buttons``; ``sub``, ``mode``, ``chain`` when given), as the ``input``
    message and a recording's ``input`` lines carry them."""
    out: dict = {"axes": s.axes, "buttons": list(s.buttons)}
    if s.sub is not None:
        out["sub"] = s.sub
    if s.mode is not None:
        out["mode"] = s.mode
    if s.chain is not None:
        out["chain"] = s.chain
    return out


def input_message(s: ControlInput, seq: int | None = None) -> dict:
    msg = {"type": "input", **input_fields(s)}
    if seq is not None:
        msg["seq"] = seq
    return msg


def robot_fingerprint(robot) -> str:
    """A short hash of what makes two robot models the same robot (the D-H convention and table, the
    joint names, types, limits, base and tool, and the sub-chain's): the robot file's one fingerprint,
    :func:`dhkit.model.fingerprint.fingerprint`. A view checks it against the server's
    (``robot.fingerprint`` in the welcome) so it never reports another robot's joints."""
    from dhkit.model.fingerprint import fingerprint

    return fingerprint(robot.spec)
