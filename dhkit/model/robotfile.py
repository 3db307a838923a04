"""Reading robot files (``robots/*.xml``) safely, with the file and line of every error.

The XML is read by :mod:`dhkit.model.safexml` (no DTD, entities or external references: a crafted
file can neither read local files nor expand entities until memory runs out). The format is
documented in ``docs/robot-format.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from dhkit.errors import RobotFileError
from dhkit.model.dh import CONVENTIONS, JOINT_TYPES, DHJoint, pose
from dhkit.model.safexml import Attributes, XMLNode, read_tree
from dhkit.model.zones import Zone
from dhkit.tables import MAX_COORDINATE

MAX_FILE_BYTES = 1 << 20  # a D-H table is a few kB; refuse anything absurd before parsing it
# Every length (d, a, prismatic limits, base and tool offsets) is at most 10 km [m]: longer than any
# crane or arm, and small enough that sums of squares and products in FK, workspace and URDF stay
# many orders of magnitude from overflow (1e300 squared is inf).
MAX_LENGTH = MAX_COORDINATE  # [m] (dhkit.tables: a target's coordinates have the same bound)
# A revolute joint's limits stay within two full turns either way: real wrists go past one turn (ABB's
# IRB 120 axis 6: +-400 deg, FANUC J6: +-450 deg), while a larger number is almost always radians
# written where degrees were meant (angle="rad" with max="90" is 14 turns).
MAX_REVOLUTE_LIMIT = 4 * math.pi  # [rad]
ANGLE_UNITS = {"deg": math.pi / 180.0, "rad": 1.0}
LENGTH_UNITS = {"m": 1.0, "mm": 1e-3}


@dataclass(frozen=True)
class SubChainSpec:
    """An end-effector sub-chain (winch, gripper) driven separately from the arm."""

    name: str
    attach: str  # "tool" or the name of an arm joint whose D-H frame carries the sub-chain
    orientation: str  # "world": hangs with gravity (a crane's rope); "attached": turns with the frame
    joints: tuple[DHJoint, ...]
    base: np.ndarray  # (4, 4) in the attachment frame
    tool: np.ndarray  # (4, 4) in the last sub-chain D-H frame


@dataclass(frozen=True)
class MountSpec:
    """Where the robot's base stands on a vessel (``<mount>``), in SI units.

    ``placement`` ``(4, 4)``: the robot's world frame in the vessel frame, whose origin is the vessel's
    centre of motion (x forward, y to port, z up). ``length``/``beam`` [m] size the drawn deck;
    ``deck`` [m] is the deck's height above the centre of motion (drawing only).
    """

    placement: np.ndarray
    length: float
    beam: float
    deck: float


@dataclass(frozen=True)
class RobotSpec:
    """Everything a robot file says, converted to SI units."""

    name: str
    description: str
    source: str
    convention: str
    angle_unit: str
    length_unit: str
    joints: tuple[DHJoint, ...]
    base: np.ndarray
    tool: np.ndarray
    end_effector: SubChainSpec | None
    path: str | None
    mount: MountSpec | None = None
    # <keepout> zones, converted to the base frame (the frame Robot.fk answers in), SI units
    keepout: tuple[Zone, ...] = ()
    # per-joint capsule radius overrides from <joint radius=...> [m], (joint name, radius) pairs
    link_radii: tuple[tuple[str, float], ...] = ()
    # the robot file's own text, as parsed (a server hands it to its views: docs/protocol.md, the welcome)
    text: str | None = field(default=None, compare=False, repr=False)


class _Units:
    def __init__(self, angle: str, length: str):
        self.angle, self.length = ANGLE_UNITS[angle], LENGTH_UNITS[length]


def _leaf(node: XMLNode, path: str) -> None:
    """Refuse any element inside ``node`` (a <joint>, <base>, <tool>, <description> or <source>)."""
    if node.children:
        child = node.children[0]
        raise RobotFileError(f"<{child.tag}> is misplaced inside <{node.tag}> (line {node.line}); "
                             f"<{node.tag}> holds no elements", path=path, line=child.line, field=child.tag)


def _check_length(r: Attributes, name: str, value: float) -> float:
    """``value`` [m] within :data:`MAX_LENGTH`, else the attribute ``name`` is refused."""
    if abs(value) > MAX_LENGTH:
        r.fail(f"'{r.node.attrs.get(name)}' is {abs(value):.3g} m; lengths are limited to {MAX_LENGTH:g} m "
               "(10 km, see docs/robot-format.md)", name)
    return value


def _placement(node: XMLNode, path: str, units: _Units) -> np.ndarray:
    _leaf(node, path)
    r = Attributes(node, path, {"xyz", "rpy"})
    xyz = np.array(r.vector("xyz")) * units.length
    for value in xyz:
        _check_length(r, "xyz", float(value))
    rpy = np.array(r.vector("rpy")) * units.angle
    return pose(xyz, rpy)


_JOINT_ATTRS = {"name", "type", "theta", "d", "a", "alpha", "min", "max", "velocity", "acceleration", "jerk",
                "radius", "home"}


def _joint(node: XMLNode, path: str, units: _Units) -> DHJoint:
    _leaf(node, path)
    r = Attributes(node, path, _JOINT_ATTRS)
    name = r.text("name").strip()
    if not name:
        r.fail("joint name is empty", "name")
    jtype = r.choice("type", JOINT_TYPES)
    revolute = jtype == "revolute"
    var_scale = units.angle if revolute else units.length
    if not revolute and ("min" not in node.attrs or "max" not in node.attrs):
        r.fail(f"prismatic joint '{name}' needs length limits 'min' and 'max'",
               "min" if "min" not in node.attrs else "max")
    if revolute and ("min" in node.attrs) != ("max" in node.attrs):
        r.fail(f"joint '{name}' gives only one of 'min' and 'max'", "max" if "min" in node.attrs else "min")
    default_limit = math.pi / var_scale  # a revolute joint without limits turns one full circle
    lower = r.number("min", -default_limit) * var_scale
    upper = r.number("max", default_limit) * var_scale
    if lower > upper:
        r.fail(f"min ({node.attrs.get('min')}) is greater than max ({node.attrs.get('max')})", "min")
    for key, limit in (("min", lower), ("max", upper)):
        if not revolute:
            _check_length(r, key, limit)
        elif abs(limit) > MAX_REVOLUTE_LIMIT + 1e-9:
            hint = "; did the file mean angle=\"deg\"?" if units.angle == 1.0 else ""
            r.fail(f"'{node.attrs.get(key)}' is {math.degrees(limit):.4g} deg; a revolute joint's limits stay "
                   f"within two full turns either way (|limit| <= 720 deg = 4 pi rad){hint}", key)
    velocity = r.number("velocity") * var_scale
    if velocity <= 0:
        r.fail("velocity limit must be positive", "velocity")
    acceleration = None
    if "acceleration" in node.attrs:
        acceleration = r.number("acceleration") * var_scale
        if acceleration <= 0:
            r.fail("acceleration limit must be positive", "acceleration")
    jerk = None
    if "jerk" in node.attrs:
        jerk = r.number("jerk") * var_scale
        if jerk <= 0:
            r.fail("jerk limit must be positive", "jerk")
        if acceleration is None:
            r.fail(f"joint '{name}' gives a jerk limit but no acceleration limit: a jerk limit shapes how the "
                   "acceleration ramps up to its limit, so give 'acceleration' too", "jerk")
    home = None
    if "home" in node.attrs:
        home = r.number("home") * var_scale
        if not lower - 1e-12 <= home <= upper + 1e-12:
            r.fail(f"home {node.attrs['home']} is outside the joint's limits [{node.attrs.get('min')}, "
                   f"{node.attrs.get('max')}]", "home")
    return DHJoint(name=name, type=jtype, theta=r.number("theta") * units.angle,
                   d=_check_length(r, "d", r.number("d") * units.length),
                   a=_check_length(r, "a", r.number("a") * units.length),
                   alpha=r.number("alpha") * units.angle, lower=lower, upper=upper, velocity=velocity,
                   acceleration=acceleration, jerk=jerk, home=home)


def _mount(node: XMLNode, path: str, units: _Units) -> MountSpec:
    """``<mount xyz rpy length beam deck/>``: the base on a vessel (lengths in the kinematics' unit)."""
    r = Attributes(node, path, {"xyz", "rpy", "length", "beam", "deck"})
    placement = _placement(XMLNode(node.tag, {k: v for k, v in node.attrs.items() if k in ("xyz", "rpy")},
                                 node.line), path, units)
    sizes = {}
    for name, default in (("length", 90.0), ("beam", 20.0), ("deck", 0.0)):
        value = r.number(name, default / units.length) * units.length
        if name != "deck" and value <= 0:
            r.fail(f"vessel {name} must be positive", name)
        sizes[name] = value
    return MountSpec(placement=placement, **sizes)


def _link_radius(node: XMLNode, path: str, units: _Units, radii: list) -> None:
    """``<joint radius=...>``: the capsule radius of the link this joint moves (file's length unit)."""
    if "radius" not in node.attrs:
        return
    r = Attributes(node, path, _JOINT_ATTRS)
    value = r.number("radius") * units.length
    if value <= 0:
        r.fail("link radius must be positive", "radius")
    _check_length(r, "radius", value)
    radii.append((node.attrs["name"].strip(), value))


def _chain(node: XMLNode, path: str, units: _Units, names: dict[str, int], radii: list | None = None):
    joints, base, tool = [], np.eye(4), np.eye(4)
    seen_base = seen_tool = False
    for child in node.children:
        if child.tag == "joint":
            if seen_tool:
                raise RobotFileError("<joint> after <tool>: the tool closes the chain", path=path,
                                     line=child.line, field="joint")
            j = _joint(child, path, units)
            if j.name in names:
                raise RobotFileError(f"duplicate joint name '{j.name}' (first on line {names[j.name]})",
                                     path=path, line=child.line, field="joint.name")
            names[j.name] = child.line
            joints.append(j)
            if radii is not None:
                _link_radius(child, path, units, radii)
        elif child.tag in ("base", "tool"):
            if (seen_base if child.tag == "base" else seen_tool):
                raise RobotFileError(f"more than one <{child.tag}>", path=path, line=child.line,
                                     field=child.tag)
            if child.tag == "base":
                if joints:
                    raise RobotFileError("<base> must come before the first <joint>", path=path,
                                         line=child.line, field="base")
                base, seen_base = _placement(child, path, units), True
            else:
                tool, seen_tool = _placement(child, path, units), True
        else:
            raise RobotFileError(f"unknown element <{child.tag}> in <{node.tag}>; valid: base, joint, tool",
                                 path=path, line=child.line, field=child.tag)
    if not joints:
        raise RobotFileError(f"<{node.tag}> has no <joint>", path=path, line=node.line, field=node.tag)
    return tuple(joints), base, tool


def _check_jerk(joints: tuple[DHJoint, ...], lines: dict[str, int], path: str) -> None:
    """Jerk limits are all or none: the commands of a robot with any are shaped on every joint (arm and
    sub-chain), so a joint without one is refused where it stands."""
    limited = [j.name for j in joints if j.jerk is not None]
    for j in joints:
        if limited and j.jerk is None:
            raise RobotFileError(f"joint '{j.name}' gives no jerk limit while '{limited[0]}' does: give every "
                                 "joint (arm and sub-chain) a 'jerk', or none (docs/robot-format.md)",
                                 path=path, line=lines[j.name], field="joint.jerk")


def parse_robot(data: bytes | str, path: str = "<string>") -> RobotSpec:
    """Parse robot-file content; every problem raises one :class:`RobotFileError`."""
    if isinstance(data, str):
        data = data.encode()
    if len(data) > MAX_FILE_BYTES:
        raise RobotFileError(f"file is {len(data)} bytes; robot files are limited to {MAX_FILE_BYTES}",
                             path=path)
    return replace(_parse(data, path), text=data.decode("utf-8", "replace"))


def _parse(data: bytes, path: str) -> RobotSpec:
    root = read_tree(data, path)
    if root.tag != "robot":
        raise RobotFileError(f"root element is <{root.tag}>; expected <robot>", path=path, line=root.line,
                             field=root.tag)
    r = Attributes(root, path, {"name", "format"})
    name = r.text("name").strip()
    if not name:
        r.fail("robot name is empty", "name")
    r.choice("format", ("1",), "1")
    texts = {"description": "", "source": ""}
    kin: XMLNode | None = None
    ee: XMLNode | None = None
    mount_node: XMLNode | None = None
    zone_nodes: list[XMLNode] = []
    for child in root.children:
        if child.tag in texts:
            _leaf(child, path)
            Attributes(child, path, set())
            texts[child.tag] = " ".join(child.text.split())
        elif child.tag == "kinematics":
            if kin is not None:
                raise RobotFileError("more than one <kinematics>", path=path, line=child.line, field="kinematics")
            kin = child
        elif child.tag == "end_effector":
            if ee is not None:
                raise RobotFileError("more than one <end_effector>", path=path, line=child.line,
                                     field="end_effector")
            ee = child
        elif child.tag == "mount":
            if mount_node is not None:
                raise RobotFileError("more than one <mount>", path=path, line=child.line, field="mount")
            mount_node = child
        elif child.tag == "keepout":
            if kin is None:
                raise RobotFileError("<keepout> must come after <kinematics> (zones use its length unit)",
                                     path=path, line=child.line, field="keepout")
            zone_nodes.append(child)
        else:
            raise RobotFileError(f"unknown element <{child.tag}>; valid: description, source, kinematics, "
                                 "end_effector, mount, keepout", path=path, line=child.line, field=child.tag)
    if kin is None:
        raise RobotFileError("missing <kinematics> (the D-H table)", path=path, line=root.line, field="robot")
    kr = Attributes(kin, path, {"convention", "angle", "length"})
    convention = kr.choice("convention", CONVENTIONS)
    angle_unit = kr.choice("angle", tuple(ANGLE_UNITS))
    length_unit = kr.choice("length", tuple(LENGTH_UNITS))
    units = _Units(angle_unit, length_unit)
    names: dict[str, int] = {}
    radii: list[tuple[str, float]] = []
    joints, base, tool = _chain(kin, path, units, names, radii)
    sub = None
    if ee is not None:
        er = Attributes(ee, path, {"name", "attach", "orientation"})
        attach = er.text("attach", "tool")
        if attach != "tool" and attach not in {j.name for j in joints}:
            er.fail(f"'{attach}' is neither 'tool' nor an arm joint; valid: tool, "
                    + ", ".join(j.name for j in joints), "attach")
        orientation = er.choice("orientation", ("world", "attached"), "attached")
        sj, sb, st = _chain(ee, path, units, names, radii)
        sub = SubChainSpec(name=er.text("name"), attach=attach, orientation=orientation, joints=sj,
                           base=sb, tool=st)
    _check_jerk(joints + (sub.joints if sub is not None else ()), names, path)
    mount = _mount(mount_node, path, units) if mount_node is not None else None
    zones = _zones(zone_nodes, path, units, mount, base, has_sub=sub is not None)
    return RobotSpec(name=name, description=texts["description"], source=texts["source"],
                     convention=convention, angle_unit=angle_unit, length_unit=length_unit, joints=joints,
                     base=base, tool=tool, end_effector=sub, path=path, mount=mount, keepout=zones,
                     link_radii=tuple(radii))


_ZONE_ATTRS = {
    "box": {"xyz", "size"},
    "cylinder": {"xyz", "radius", "length"},
    "halfspace": {"xyz", "normal"},
}
ZONE_FRAMES = ("base", "vessel")
ZONE_APPLIES = ("all", "arm", "hook")  # the whole robot, the arm's links only, the sub-chain (rope, hook) only


def _zones(nodes: list[XMLNode], path: str, units: _Units, mount: MountSpec | None, base: np.ndarray,
           has_sub: bool = True) -> tuple:
    """``<keepout>`` elements -> :class:`~dhkit.model.zones.Zone` in the base frame (see docs/robot-format.md)."""
    zones, seen = [], {}
    for node in nodes:
        _leaf(node, path)
        r = Attributes(node, path, {"name", "type", "frame", "applies", "xyz", "size", "radius", "length", "normal"})
        name = r.text("name").strip()
        if not name:
            r.fail("zone name is empty", "name")
        if name in seen:
            r.fail(f"duplicate zone name '{name}' (first on line {seen[name]})", "name")
        seen[name] = node.line
        kind = r.choice("type", tuple(_ZONE_ATTRS))
        extra = sorted(set(node.attrs) - {"name", "type", "frame", "applies"} - _ZONE_ATTRS[kind])
        if extra:
            r.fail(f"'{extra[0]}' does not apply to a {kind} zone; a {kind} takes "
                   + ", ".join(sorted(_ZONE_ATTRS[kind])), extra[0])
        frame = r.choice("frame", ZONE_FRAMES, "base")
        applies = r.choice("applies", ZONE_APPLIES, "all")
        if applies == "hook" and not has_sub:
            r.fail("applies=\"hook\" keeps the rope and hook out, but this robot has no <end_effector> (no hook): "
                   "use applies=\"all\" or \"arm\"", "applies")
        if frame == "vessel" and mount is None:
            r.fail("frame=\"vessel\" needs a <mount> (it places the base on the vessel)", "frame")
        if "xyz" not in node.attrs:
            r.fail("missing required attribute 'xyz'", "xyz")
        xyz = np.array(r.vector("xyz")) * units.length
        for value in xyz:
            _check_length(r, "xyz", float(value))
        size = np.zeros(3)
        radius = length = 0.0
        normal = np.array([0.0, 0.0, 1.0])
        if kind == "box":
            if "size" not in node.attrs:
                r.fail("missing required attribute 'size'", "size")
            size = np.array(r.vector("size")) * units.length
            if np.any(size <= 0):
                r.fail(f"'{node.attrs['size']}': every size must be positive", "size")
            for value in size:
                _check_length(r, "size", float(value))
        elif kind == "cylinder":
            radius = _check_length(r, "radius", r.number("radius") * units.length)
            length = _check_length(r, "length", r.number("length") * units.length)
            if radius <= 0:
                r.fail("cylinder radius must be positive", "radius")
            if length <= 0:
                r.fail("cylinder length must be positive", "length")
        else:
            if "normal" not in node.attrs:
                r.fail("missing required attribute 'normal'", "normal")
            normal = np.array(r.vector("normal"))
            norm = float(np.linalg.norm(normal))
            if norm < 1e-12:
                r.fail(f"'{node.attrs['normal']}' is not a direction (zero length)", "normal")
            normal = normal / norm
        # to the base frame: a vessel zone through base<-vessel = inverse of the mount's placement
        to_base = np.linalg.inv(mount.placement) if frame == "vessel" else np.eye(4)
        zone = Zone(name=name, type=kind, frame=frame, center=to_base[:3, :3] @ xyz + to_base[:3, 3],
                    axes=to_base[:3, :3].copy(), size=size, radius=radius, length=length,
                    normal=to_base[:3, :3] @ normal, applies=applies, line=node.line)
        if zone.signed_distance(base[:3, 3][None])[0] < -1e-9:
            r.fail(f"zone '{name}' contains the robot's base (D-H frame 0 at "
                   f"{np.round(base[:3, 3], 6).tolist()} m): every configuration would be inside it")
        zones.append(zone)
    return tuple(zones)


def read_robot_file(path: str | Path) -> RobotSpec:
    """Read and parse a robot file from disk."""
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > MAX_FILE_BYTES:
            raise RobotFileError(f"file is {size} bytes; robot files are limited to {MAX_FILE_BYTES}",
                                 path=str(p))
        data = p.read_bytes()
    except OSError as exc:
        raise RobotFileError(f"cannot read: {exc.strerror}", path=str(p)) from None
    return parse_robot(data, str(p))
