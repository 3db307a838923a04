"""The robot's one fingerprint, and the one cache key of everything derived from a robot.

Both hash the same canonical form of a :class:`~dhkit.model.robotfile.RobotSpec`: the D-H convention
and table (joint names, types, offsets, limits, velocities, accelerations and jerks), base and tool, the
sub-chain's (attachment, orientation, joints, base, tool), the ``<mount>``, the ``<keepout>`` zones, the
link radii and the joints' ``home``: everything that can change an answer. Not the name, the
description or the file's units (the values are in SI). Numbers are rounded to 1e-9 (m, rad), so a
file written in millimetres and one in metres are the same robot.

* :func:`fingerprint` (16 hex digits) is shown and compared: the protocol's ``robot.fingerprint``
  (docs/protocol.md), recording headers, report summaries, the sweeps' ``fingerprint`` column.
* :func:`robot_key` (64 hex digits) starts every cache key: the workspace box, the best-achievable
  reference, a sweep's cells, a worker's robot and solver.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np

_JOINT_NUMBERS = ("theta", "d", "a", "alpha", "lower", "upper", "velocity")
_DIGITS = 9  # rounding of every number [m, rad, m/s, rad/s, ...]


def _number(value) -> float:
    return round(float(value), _DIGITS)


def _matrix(m) -> list[float]:
    return [_number(v) for v in np.asarray(m, dtype=float).ravel()]


def _joints(js) -> list:
    return [[j.name, str(j.type), *(_number(getattr(j, k)) for k in _JOINT_NUMBERS)] for j in js]


def canonical(spec) -> dict:
    """The canonical form both hashes are taken of (JSON values)."""
    sub = spec.end_effector
    canon = {
        "convention": spec.convention,
        "joints": _joints(spec.joints),
        "base": _matrix(spec.base),
        "tool": _matrix(spec.tool),
        "sub": None if sub is None else {
            "attach": sub.attach, "orientation": sub.orientation, "joints": _joints(sub.joints),
            "base": _matrix(sub.base), "tool": _matrix(sub.tool),
        },
    }
    # Added later (issues 12 and after): a key only when the file has it, so older files keep their
    # fingerprint (recordings, golden files and docs/protocol.md carry it).
    every = spec.joints + (sub.joints if sub is not None else ())
    if any(j.acceleration is not None for j in every):
        canon["acceleration"] = [None if j.acceleration is None else _number(j.acceleration) for j in every]
    if any(j.jerk is not None for j in every):
        canon["jerk"] = [None if j.jerk is None else _number(j.jerk) for j in every]
    if spec.mount is not None:
        m = spec.mount
        canon["mount"] = {"placement": _matrix(m.placement), "length": _number(m.length),
                          "beam": _number(m.beam), "deck": _number(m.deck)}
    if spec.keepout:
        canon["keepout"] = [
            [z.name, z.type, z.frame, z.applies, _matrix(z.center), _matrix(z.axes), _matrix(z.size),
             _number(z.radius), _number(z.length), _matrix(z.normal)] for z in spec.keepout
        ]
    if spec.link_radii:
        canon["link_radii"] = [[name, _number(r)] for name, r in spec.link_radii]
    if any(j.home is not None for j in every):  # where the robot starts: a view and a server must agree on it
        canon["home"] = [None if j.home is None else _number(j.home) for j in every]
    return canon


def robot_key(spec) -> str:
    """The start of every cache key of something derived from the robot (64 hex digits); ``spec`` is a
    :class:`~dhkit.model.robotfile.RobotSpec` or a :class:`~dhkit.model.robot.Robot`."""
    spec = getattr(spec, "spec", spec)
    text = json.dumps(canonical(spec), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def fingerprint(spec) -> str:
    """The robot's one fingerprint (16 hex digits; of a spec or a robot): the first digits of :func:`robot_key`."""
    return robot_key(spec)[:16]
