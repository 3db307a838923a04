"""The mapping file (plc.toml): which PLC node holds which joint or field, in which unit and scale.

A node is named by its NodeId (``ns=2;s=Crane.Slew.Setpoint``, ``ns=3;i=1007``) or by a browse path
from the root (``/0:Objects/2:Crane/2:Slew/2:Setpoint``). Values are converted once, here: the PLC's
number = ``scale`` x the value in ``unit`` (deg or rad for a revolute joint, mm or m for a prismatic
one; velocities in unit/s). Nothing here talks to a PLC (that is :mod:`dhkit.plc.nodes`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import tomllib

from dhkit.errors import DHKitError

ANGLE_UNITS = {"rad": 1.0, "deg": 180.0 / math.pi}  # PLC unit per SI unit
LENGTH_UNITS = {"m": 1.0, "mm": 1000.0}
DEFAULT_HEARTBEAT_TIMEOUT = 0.5  # [s] the PLC's heartbeat must change at least this often
JOINT_KEYS = ("setpoint", "velocity", "actual", "actual_velocity", "unit", "scale")


class PlcError(DHKitError):
    """Anything wrong between the bridge and the PLC: the mapping file, a node, security, a fault."""


class PlcMapError(PlcError):
    """The mapping file is wrong, or does not fit the robot or the PLC: names file:line, field and node."""


@dataclass(frozen=True)
class Scaled:
    """A number's way from SI to the PLC: ``plc = si * factor`` (``factor`` = unit conversion x scale)."""

    factor: float

    def to_plc(self, si: float) -> float:
        return si * self.factor

    def from_plc(self, raw: float) -> float:
        return raw / self.factor


@dataclass(frozen=True)
class JointMap:
    """One joint's nodes: ``chain`` is ``arm`` or ``sub`` and ``index`` its place in that chain's vector."""

    name: str
    chain: str
    index: int
    setpoint: str
    actual: str
    velocity: str | None
    actual_velocity: str | None
    unit: str
    scale: Scaled


@dataclass(frozen=True)
class VectorMap:
    """Several nodes read as one SI vector (the MRU's pose, the hook's swing), each with its own scale."""

    nodes: tuple[str, ...]
    scales: tuple[Scaled, ...]


@dataclass(frozen=True)
class PlcMap:
    """The whole mapping. ``heartbeat``/``fault`` are the PLC's (read), ``bridge_heartbeat``/``enable``/``seq``
    the bridge's (written); ``vessel``, ``vessel_velocity``, ``swing``, ``swing_rate``, ``rope_length`` are
    optional measurements."""

    path: str
    robot: str | None
    joints: tuple[JointMap, ...]
    heartbeat: str
    fault: str | None
    bridge_heartbeat: str
    enable: str
    seq: str | None
    heartbeat_timeout: float  # [s]
    vessel: VectorMap | None = None
    vessel_velocity: VectorMap | None = None
    swing: VectorMap | None = None
    swing_rate: VectorMap | None = None
    rope_length: VectorMap | None = None
    lines: tuple[str, ...] = ()

    def where(self, field: str, node: str | None = None) -> str:
        """``plc.toml:LINE: field`` (the line where ``node`` is written, when it can be found)."""
        line = None
        if node is not None:
            needle = f'"{node}"'
            line = next((i + 1 for i, text in enumerate(self.lines) if needle in text), None)
        return f"{self.path}:{line}: {field}" if line else f"{self.path}: {field}"

    def fields(self):
        """Every node with the field it is for: ``(field, node, kind)``; kind: number, counter, bool and
        ``w`` appended for the nodes the bridge writes."""
        yield "plc.heartbeat", self.heartbeat, "counter"
        if self.fault:
            yield "plc.fault", self.fault, "bool"
        yield "bridge.heartbeat", self.bridge_heartbeat, "counter w"
        yield "bridge.enable", self.enable, "bool w"
        if self.seq:
            yield "bridge.seq", self.seq, "counter w"
        for j in self.joints:
            yield f"joints.{j.name}.setpoint", j.setpoint, "number w"
            if j.velocity:
                yield f"joints.{j.name}.velocity", j.velocity, "number w"
            yield f"joints.{j.name}.actual", j.actual, "number"
            if j.actual_velocity:
                yield f"joints.{j.name}.actual_velocity", j.actual_velocity, "number"
        for name in ("vessel", "vessel_velocity", "swing", "swing_rate", "rope_length"):
            vec = getattr(self, name)
            if vec is not None:
                for i, node in enumerate(vec.nodes):
                    yield f"{name.replace('_', '.', 1) if name != 'rope_length' else name}[{i}]", node, "number"


def _node(table: dict, key: str, where: str, *, required: bool = True) -> str | None:
    value = table.get(key)
    if value is None:
        if required:
            raise PlcMapError(f"{where}.{key}: missing (a node id such as \"ns=2;s=Crane.Slew.Setpoint\")")
        return None
    if not isinstance(value, str) or not value.strip():
        raise PlcMapError(f"{where}.{key}: must be a node id or browse path (a string), got {value!r}")
    return value.strip()


def _unit(value, revolute: bool, where: str) -> float:
    units = ANGLE_UNITS if revolute else LENGTH_UNITS
    if value not in units:
        kind = "a revolute joint" if revolute else "a prismatic joint"
        raise PlcMapError(f"{where}: '{value}' is not a unit of {kind}; valid: {', '.join(units)}")
    return units[value]


def _scale(value, where: str) -> float:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value == 0:
        raise PlcMapError(f"{where}: must be a finite number other than 0, got {value!r}")
    return float(value)


def _vector(table: dict, key: str, units: list[dict], where: str, n: int) -> VectorMap | None:
    nodes = table.get(key)
    if nodes is None:
        return None
    if not isinstance(nodes, list) or len(nodes) != n or not all(isinstance(x, str) and x for x in nodes):
        raise PlcMapError(f"{where}.{key}: must be a list of {n} node ids, got {nodes!r}")
    scales = tuple(Scaled(u) for u in units)
    return VectorMap(tuple(x.strip() for x in nodes), scales)


def load_map(path: str | Path, robot) -> PlcMap:
    """Read and check ``path`` against ``robot``: every arm and sub-chain joint needs a setpoint and an actual."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise PlcMapError(f"{path}: no such mapping file (dhkit plc-sim writes one: --map-out)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PlcMapError(f"{path}: cannot read the mapping file ({exc})") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PlcMapError(f"{path}: not valid TOML ({exc})") from None
    name = str(path)
    for section in ("plc", "bridge", "joints"):
        if not isinstance(doc.get(section), dict):
            raise PlcMapError(f"{name}: [{section}]: missing section")
    plc, bridge, joints_doc = doc["plc"], doc["bridge"], doc["joints"]
    timeout = plc.get("heartbeat_timeout", DEFAULT_HEARTBEAT_TIMEOUT)
    if not isinstance(timeout, (int, float)) or isinstance(timeout, bool) or not 0.01 <= timeout <= 60:
        raise PlcMapError(f"{name}: plc.heartbeat_timeout: must be a number of seconds in [0.01, 60], got {timeout!r}")

    chains = [("arm", robot)] + ([("sub", robot.end_effector)] if robot.end_effector is not None else [])
    known = {jn: (chain, i, bool(c.revolute[i])) for chain, c in chains for i, jn in enumerate(c.joint_names)}
    unknown = [k for k in joints_doc if k not in known]
    if unknown:
        raise PlcMapError(f"{name}: joints.{unknown[0]}: robot '{robot.name}' has no joint '{unknown[0]}'; "
                          f"its joints: {', '.join(known)}")
    missing = [k for k in known if k not in joints_doc]
    if missing:
        raise PlcMapError(f"{name}: joints.{missing[0]}: joint '{missing[0]}' of robot '{robot.name}' has no "
                          "nodes (give at least setpoint and actual)")
    joints = []
    for jn, (chain, i, revolute) in known.items():
        t = joints_doc[jn]
        w = f"{name}: joints.{jn}"
        if not isinstance(t, dict):
            raise PlcMapError(f"{w}: must be a table with setpoint, actual, unit")
        extra = [k for k in t if k not in JOINT_KEYS]
        if extra:
            raise PlcMapError(f"{w}.{extra[0]}: unknown key; valid: {', '.join(JOINT_KEYS)}")
        factor = _unit(t.get("unit", "rad" if revolute else "m"), revolute, f"{w}.unit")
        factor *= _scale(t.get("scale", 1.0), f"{w}.scale")
        joints.append(JointMap(
            jn, chain, i, _node(t, "setpoint", w), _node(t, "actual", w), _node(t, "velocity", w, required=False),
            _node(t, "actual_velocity", w, required=False), t.get("unit", "rad" if revolute else "m"), Scaled(factor),
        ))

    def units(table: dict, w: str, keys: tuple[str, ...]) -> list[float]:
        return [(_unit(table.get("angle_unit", "rad"), True, f"{w}.angle_unit") if k == "angle"
                 else _unit(table.get("length_unit", "m"), False, f"{w}.length_unit")) for k in keys]

    vessel = swing = vessel_vel = swing_rate = rope = None
    if isinstance(doc.get("vessel"), dict):
        v, w = doc["vessel"], f"{name}: vessel"
        kinds = ("length",) * 3 + ("angle",) * 3
        vessel = _vector(v, "pose", units(v, w, kinds), w, 6)
        if vessel is None:
            raise PlcMapError(f"{w}.pose: missing (6 node ids: surge, sway, heave, roll, pitch, yaw)")
        vessel_vel = _vector(v, "velocity", units(v, w, kinds), w, 6)
    if isinstance(doc.get("swing"), dict):
        s, w = doc["swing"], f"{name}: swing"
        swing = _vector(s, "angle", units(s, w, ("angle", "angle")), w, 2)
        if swing is None:
            raise PlcMapError(f"{w}.angle: missing (2 node ids: the hook's swing along x and y)")
        swing_rate = _vector(s, "rate", units(s, w, ("angle", "angle")), w, 2)
        if isinstance(s.get("rope_length"), str):  # one node: the rope length sensor
            rope = _vector({"rope_length": [s["rope_length"]]}, "rope_length", units(s, w, ("length",)), w, 1)
    return PlcMap(
        path=name,
        robot=plc.get("robot"),
        joints=tuple(joints),
        heartbeat=_node(plc, "heartbeat", f"{name}: plc"),
        fault=_node(plc, "fault", f"{name}: plc", required=False),
        bridge_heartbeat=_node(bridge, "heartbeat", f"{name}: bridge"),
        enable=_node(bridge, "enable", f"{name}: bridge"),
        seq=_node(bridge, "seq", f"{name}: bridge", required=False),
        heartbeat_timeout=float(timeout),
        vessel=vessel,
        vessel_velocity=vessel_vel,
        swing=swing,
        swing_rate=swing_rate,
        rope_length=rope,
        lines=tuple(text.splitlines()),
    )
