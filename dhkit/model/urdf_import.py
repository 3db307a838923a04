"""URDF import: a serial chain of a URDF turned into a D-H robot file with the same forward kinematics.

The URDF is read by :mod:`dhkit.model.safexml`; the D-H frames come from the joints' axis lines at
``q = 0`` by the common-normal construction (:mod:`dhkit.model.common_normal`). What D-H cannot
express (where frame 0 sits in the URDF's base link, where the tip link sits in the last D-H frame)
goes into ``<base>`` and ``<tool>``.

The result is written through the robot-file parser and its FK is checked against the URDF itself
(Pinocchio's URDF parser) on seeded random joint vectors before anything is returned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from dhkit.errors import URDFImportError
from dhkit.model.common_normal import (
    PARALLEL_TOL,
    axis_angle,
    closest_points,
    dh_frames,
    row_modified,
    row_standard,
)
from dhkit.model.dh import matrix_rpy, pose
from dhkit.model.safexml import read_tree
from dhkit.model.urdf_check import CHECK_SAMPLES, check_against_urdf

__all__ = ["ImportResult", "URDFImportError", "check_against_urdf", "dh_frames", "import_urdf"]

MAX_URDF_BYTES = 8 << 20  # real URDFs with inline comments reach a few hundred kB
MAX_PARALLEL_TOL = 1e-2  # [rad] the largest --parallel-tol accepted
FAR_NORMAL = 10.0  # a common normal further than this times the chain's length from it: refused
CHECK_TOL = 1e-6  # [m] and [rad]: the written file must reproduce the URDF's FK this closely
SNAPPED_CHECK_TOL = 1e-3  # [m] and [rad]: ... or this closely where axes were taken as parallel


@dataclass(frozen=True)
class URDFJoint:
    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray  # (4, 4) child joint frame in the parent link frame
    axis: np.ndarray  # (3,) unit, in the joint frame
    lower: float | None
    upper: float | None
    velocity: float | None
    line: int
    mimic: bool = False


@dataclass(frozen=True)
class ImportResult:
    """The D-H file text, the robot it loads as, and the FK check against the URDF."""

    xml: str
    robot: object  # dhkit.model.robot.Robot
    warnings: tuple[str, ...]
    position_error: float  # [m] largest deviation over the check samples
    orientation_error: float  # [rad]
    samples: int
    joint_names: tuple[str, ...] = field(default=())


# ---- safe URDF reading -------------------------------------------------------------------------------
def _parse(data: bytes, path: str):
    """``(links, joints, robot_name)`` from URDF bytes, read by :mod:`dhkit.model.safexml`."""
    root = read_tree(data, path, error=URDFImportError, files="URDF files")
    tag, attrs, line, children = root.tag, root.attrs, root.line, root.children
    if tag != "robot":
        raise URDFImportError(f"root element is <{tag}>; expected <robot>", path=path, line=line)
    links: dict[str, int] = {}
    joints: list[URDFJoint] = []
    for c in children:
        ctag, cattrs, cline = c.tag, c.attrs, c.line
        if ctag == "link":
            lname = cattrs.get("name", "")
            if lname in links:
                raise URDFImportError(f"link '{lname}' is declared twice (first on line {links[lname]})",
                                      path=path, line=cline, field="link.name")
            links[lname] = cline
        elif ctag == "joint":
            joints.append(_joint(cattrs, cline, c.children, path))
    if not links:
        hint = " (this is a dhkit robot file, not a URDF)" if any(c.tag == "kinematics" for c in children) else ""
        raise URDFImportError(f"<robot> has no <link>: not a URDF{hint}", path=path, line=line)
    return links, joints, attrs.get("name", "imported")


def _floats(text: str | None, n: int, default, path: str, line: int, what: str) -> np.ndarray:
    if text is None:
        return np.array(default, dtype=float)
    try:
        values = [float(v) for v in text.split()]
    except ValueError:
        raise URDFImportError(f"'{text}' is not {n} numbers", path=path, line=line, field=what) from None
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise URDFImportError(f"'{text}' is not {n} finite numbers", path=path, line=line, field=what)
    return np.array(values)


def _number(attrs: dict, key: str, path: str, line: int) -> float | None:
    if key not in attrs:
        return None
    return float(_floats(attrs[key], 1, [0.0], path, line, f"limit.{key}")[0])


def _joint(attrs: dict, line: int, children, path: str) -> URDFJoint:
    name = attrs.get("name")
    if not name:
        raise URDFImportError("joint without a name", path=path, line=line, field="joint.name")
    jtype = attrs.get("type", "")
    parent = child = None
    origin, axis = np.eye(4), np.array([1.0, 0.0, 0.0])
    lower = upper = velocity = None
    mimic = False
    for node in children:
        tag, a, cline = node.tag, node.attrs, node.line
        if tag == "parent":
            parent = a.get("link")
        elif tag == "child":
            child = a.get("link")
        elif tag == "origin":
            origin = pose(_floats(a.get("xyz"), 3, [0, 0, 0], path, cline, "origin.xyz"),
                          _floats(a.get("rpy"), 3, [0, 0, 0], path, cline, "origin.rpy"))
        elif tag == "axis":
            axis = _floats(a.get("xyz"), 3, [1, 0, 0], path, cline, "axis.xyz")
        elif tag == "limit":
            lower, upper = _number(a, "lower", path, cline), _number(a, "upper", path, cline)
            velocity = _number(a, "velocity", path, cline)
        elif tag == "mimic":
            mimic = True
    if parent is None or child is None:
        raise URDFImportError(f"joint '{name}' needs <parent link=...> and <child link=...>", path=path,
                              line=line, field="joint")
    norm = float(np.linalg.norm(axis))
    if jtype in ("revolute", "continuous", "prismatic") and norm < 1e-12:
        raise URDFImportError(f"joint '{name}' has a zero axis", path=path, line=line, field="axis.xyz")
    return URDFJoint(name=name, type=jtype, parent=parent, child=child, origin=origin,
                     axis=axis / norm if norm > 0 else axis, lower=lower, upper=upper, velocity=velocity,
                     line=line, mimic=mimic)


def _serial_chain(links, joints, base: str, tip: str, path: str) -> list[URDFJoint]:
    for what, link in (("base", base), ("tip", tip)):
        if link not in links:
            near = ", ".join(sorted(links)[:12]) + (" ..." if len(links) > 12 else "")
            raise URDFImportError(f"unknown {what} link '{link}'; links: {near}", path=path, field=what)
    by_child = {}
    for j in joints:
        if j.child in by_child:
            raise URDFImportError(f"link '{j.child}' has two parent joints ('{by_child[j.child].name}' and "
                                  f"'{j.name}'): not a tree", path=path, line=j.line, field="joint.child")
        by_child[j.child] = j
    chain, link = [], tip
    while link != base:
        if link not in by_child:
            raise URDFImportError(f"tip link '{tip}' is not below base link '{base}' (reached the root "
                                  f"'{link}'): no serial chain between base and tip", path=path, field="tip")
        j = by_child[link]
        chain.append(j)
        link = j.parent
        if len(chain) > len(joints):
            raise URDFImportError("the joints form a loop", path=path, field="joint")
    chain.reverse()
    for j in chain:
        if j.type in ("floating", "planar"):
            raise URDFImportError(f"joint '{j.name}' is {j.type}: only revolute, continuous, prismatic and "
                                  "fixed joints have a D-H row", path=path, line=j.line, field="joint.type")
        if j.type not in ("revolute", "continuous", "prismatic", "fixed"):
            raise URDFImportError(f"joint '{j.name}' has type '{j.type}'; valid: revolute, continuous, "
                                  "prismatic, fixed", path=path, line=j.line, field="joint.type")
        if j.mimic:
            raise URDFImportError(f"joint '{j.name}' mimics another joint: a D-H chain has one variable per "
                                  "joint", path=path, line=j.line, field="joint.mimic")
    if not any(j.type != "fixed" for j in chain):
        raise URDFImportError(f"no moving joint between '{base}' and '{tip}'", path=path, field="tip")
    return chain


# ---- the import -------------------------------------------------------------------------------------
def _fmt(v: float) -> str:
    if abs(v) < 1e-12:
        return "0"
    return f"{v:.12g}"


def _placement_xml(tag: str, t: np.ndarray) -> str:
    xyz = " ".join(_fmt(v) for v in t[:3, 3])
    rpy = " ".join(_fmt(v) for v in np.degrees(matrix_rpy(t[:3, :3])))
    return f'    <{tag} xyz="{xyz}" rpy="{rpy}"/>'


def _near_parallel(axes, moving, parallel_tol: float, path: str) -> list[tuple[str, str, float]]:
    """Consecutive axes taken as parallel though not exactly: ``(joint, next joint, angle [rad])``.

    Axes a little further from parallel than ``parallel_tol`` have a common normal far from the
    chain (1e-5 rad off over 0.3 m puts it 30 km away): D-H can write that only with absurd lengths
    and no precision, so it is refused, naming the joints and the likely cause.
    """
    length = max(max(float(np.linalg.norm(p)) for p, _ in axes), 0.01)  # [m] the chain's extent at q = 0
    snapped = []
    for (p1, u1), (p2, u2), j1, j2 in zip(axes, axes[1:], moving, moving[1:]):
        angle = axis_angle(u1, u2)
        if angle <= parallel_tol:
            if angle > 1e-10:  # not float noise of an exact rpy
                snapped.append((j1.name, j2.name, angle))
            continue
        c1, c2 = closest_points(p1, u1, p2, u2)
        far = max(float(np.linalg.norm(c1 - p1)), float(np.linalg.norm(c2 - p2)))
        if far > FAR_NORMAL * length:
            raise URDFImportError(
                f"joints '{j1.name}' and '{j2.name}': axes {angle:.2g} rad from parallel, so their common "
                f"normal lies {far:.3g} m from the chain; rounded rpy (3.1416 for pi)? Axes within "
                f"--parallel-tol ({parallel_tol:g} rad) are taken as parallel; raise it (at most "
                f"{MAX_PARALLEL_TOL:g} rad) or write the rpy exactly", path=path, line=j2.line, field="origin.rpy")
    return snapped


def import_urdf(source: str | Path | bytes, base: str, tip: str, convention: str = "standard",
                name: str | None = None, path: str | None = None,
                parallel_tol: float = PARALLEL_TOL) -> ImportResult:
    """Turn the chain ``base`` → ``tip`` of a URDF (a path, or its text) into a D-H robot file.

    Consecutive axes within ``parallel_tol`` [rad] of parallel are taken as parallel (vendor files
    round pi to 3.1416); the FK deviation that costs is measured and warned of. Raises
    :class:`URDFImportError` naming the joint or link when the chain cannot be converted, and when the
    written file's FK deviates from the URDF's by more than ``CHECK_TOL`` (``SNAPPED_CHECK_TOL`` where
    axes were taken as parallel).
    """
    if convention not in ("standard", "modified"):
        raise URDFImportError(f"convention '{convention}' is not valid; valid: standard, modified",
                              field="convention")
    if not 0.0 <= parallel_tol <= MAX_PARALLEL_TOL:
        raise URDFImportError(f"{parallel_tol:g} rad is not valid; valid: 0 to {MAX_PARALLEL_TOL:g} rad",
                              field="parallel_tol")
    if isinstance(source, Path) or (isinstance(source, str) and not source.lstrip().startswith("<")):
        p = Path(source)
        path = path or str(p)
        try:
            if p.stat().st_size > MAX_URDF_BYTES:
                raise URDFImportError(f"file is larger than {MAX_URDF_BYTES} bytes", path=path)
            data = p.read_bytes()
        except OSError as exc:
            raise URDFImportError(f"cannot read: {exc.strerror}", path=path) from None
    else:
        data = source.encode() if isinstance(source, str) else source
        path = path or "<urdf>"
    links, joints, robot_name = _parse(data, path)
    chain = _serial_chain(links, joints, base, tip, path)
    warnings: list[str] = []

    # Axis lines at q = 0 in the base link's frame.
    t = np.eye(4)
    axes, moving = [], []
    for j in chain:
        t = t @ j.origin
        if j.type != "fixed":
            axes.append((t[:3, 3].copy(), t[:3, :3] @ j.axis))
            moving.append(j)
    tip_t = t
    snapped = _near_parallel(axes, moving, parallel_tol, path)
    frames = dh_frames(axes, tip_t, convention, parallel_tol)

    rows = []
    if convention == "standard":
        base_t = frames[0]
        for i in range(len(moving)):
            rows.append(row_standard(np.linalg.inv(frames[i]) @ frames[i + 1]))
        tool_t = np.linalg.inv(frames[-1]) @ tip_t
    else:
        base_t = frames[0]
        rows.append((0.0, 0.0, 0.0, 0.0))
        for i in range(1, len(moving)):
            rows.append(row_modified(np.linalg.inv(frames[i - 1]) @ frames[i]))
        tool_t = np.linalg.inv(frames[-1]) @ tip_t

    lines = ['<?xml version="1.0" encoding="utf-8"?>',
             f"<!-- Imported from {escape(Path(path).name)} by 'dhkit import' ({convention} D-H, "
             f"base {escape(base)}, tip {escape(tip)}). -->",
             f"<robot name={quoteattr(name or robot_name)} format=\"1\">",
             f"  <description>{escape(robot_name)}: the chain {escape(base)} to {escape(tip)} of "
             f"{escape(Path(path).name)}.</description>",
             "  <source>@SOURCE@</source>",
             f'  <kinematics convention="{convention}" angle="deg" length="m">',
             _placement_xml("base", base_t)]
    for j, (theta, d, a, alpha) in zip(moving, rows):
        revolute = j.type in ("revolute", "continuous")
        if j.type == "continuous" or (revolute and (j.lower is None or j.upper is None)):
            why = "is continuous" if j.type == "continuous" else "has no <limit lower upper>"
            warnings.append(f"joint '{j.name}' {why}: limited to +-180 deg")
            lo, hi = -180.0, 180.0
        elif j.lower is None or j.upper is None:
            raise URDFImportError(f"prismatic joint '{j.name}' needs <limit lower=... upper=...>", path=path,
                                  line=j.line, field="limit")
        else:
            lo, hi = (math.degrees(j.lower), math.degrees(j.upper)) if revolute else (j.lower, j.upper)
        if lo > hi:
            raise URDFImportError(f"joint '{j.name}': lower limit is above the upper", path=path, line=j.line,
                                  field="limit.lower")
        if j.velocity is None or not j.velocity > 0:
            warnings.append(f"joint '{j.name}' has no positive velocity limit: using 1 "
                            + ("rad/s" if revolute else "m/s"))
            vel = 1.0
        else:
            vel = j.velocity
        vel = math.degrees(vel) if revolute else vel
        lines.append(f'    <joint name={quoteattr(j.name)} type="{"revolute" if revolute else "prismatic"}" '
                     f'theta="{_fmt(math.degrees(theta))}" d="{_fmt(d)}" a="{_fmt(a)}" '
                     f'alpha="{_fmt(math.degrees(alpha))}" min="{_fmt(lo)}" max="{_fmt(hi)}" '
                     f'velocity="{_fmt(vel)}"/>')
    lines += [_placement_xml("tool", tool_t), "  </kinematics>", "</robot>", ""]
    draft = "\n".join(lines)

    from dhkit.model.robot import robot_from_string

    robot = robot_from_string(draft.replace("@SOURCE@", "check"), path="<import>")
    pos_err, rot_err = check_against_urdf(robot, data, base, tip, [j.name for j in moving], path=path)
    pairs = ", ".join(f"'{a}' and '{b}' ({angle:.2g} rad from parallel)" for a, b, angle in snapped)
    tol = SNAPPED_CHECK_TOL if snapped else CHECK_TOL
    if pos_err > tol or rot_err > tol:
        why = (f"more than the {tol:g} m and rad allowed where axes are taken as parallel (joints {pairs}: "
               "rounded rpy?); lower --parallel-tol or write the rpy exactly" if snapped else "please report this file")
        raise URDFImportError(f"the D-H chain does not reproduce the URDF (position error {pos_err:.3g} m, "
                              f"orientation error {rot_err:.3g} rad); {why}", path=path)
    if snapped:
        warnings.append(f"the axes of joints {pairs} are taken as parallel (rounded rpy? --parallel-tol "
                        f"{parallel_tol:g} rad): the D-H chain deviates from the URDF by up to {pos_err:.2g} m, "
                        f"{rot_err:.2g} rad")
    source_text = (f"Imported by 'dhkit import' from {escape(Path(path).name)}, chain {escape(base)} to "
                   f"{escape(tip)}, by the common-normal construction; limits and speeds as in the URDF. "
                   f"FK checked against the URDF (Pinocchio) on {CHECK_SAMPLES} seeded joint vectors: largest "
                   f"deviation {pos_err:.2g} m, {rot_err:.2g} rad.")
    xml = draft.replace("@SOURCE@", source_text)
    robot = robot_from_string(xml, path=f"<import {Path(path).name}>")
    return ImportResult(xml=xml, robot=robot, warnings=tuple(warnings), position_error=pos_err,
                        orientation_error=rot_err, samples=CHECK_SAMPLES,
                        joint_names=tuple(j.name for j in moving))
