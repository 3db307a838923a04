"""Denavit-Hartenberg rows and their homogeneous transforms (SI units: m, rad).

Two conventions, always named explicitly:

* ``standard`` (Denavit-Hartenberg, as in the paper): ``T_i = Rz(theta) Tz(d) Tx(a) Rx(alpha)``,
  frame ``i`` sits at the far end of link ``i`` and joint ``i`` moves about/along ``z_{i-1}``.
* ``modified`` (Craig): ``T_i = Tx(a) Rx(alpha) Rz(theta) Tz(d)``, where the row's ``a`` and
  ``alpha`` describe the link before joint ``i`` and joint ``i`` moves about/along ``z_i``.

For a revolute joint the variable ``q`` adds to ``theta``; for a prismatic joint it adds to ``d``.
Every row factors as ``T_i(q) = A_i · J(q) · B_i`` with ``J`` a pure rotation about (or translation
along) z; that factorisation is what the Pinocchio model, the URDF and the batch FK all share.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

Convention = Literal["standard", "modified"]
JointType = Literal["revolute", "prismatic"]
CONVENTIONS: tuple[str, ...] = ("standard", "modified")
JOINT_TYPES: tuple[str, ...] = ("revolute", "prismatic")


def rot_x(angle: float) -> np.ndarray:
    """4x4 rotation about x by ``angle`` [rad]."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def rot_z(angle: float) -> np.ndarray:
    """4x4 rotation about z by ``angle`` [rad]."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def trans(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> np.ndarray:
    """4x4 translation [m]."""
    t = np.eye(4)
    t[:3, 3] = (x, y, z)
    return t


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """3x3 rotation ``Rz(yaw) Ry(pitch) Rx(roll)`` (URDF's roll-pitch-yaw, fixed axes x, y, z)."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def matrix_rpy(rotation: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rpy_matrix`: (roll, pitch, yaw) [rad] of a 3x3 rotation."""
    r = np.asarray(rotation, dtype=float)
    pitch = np.arctan2(-r[2, 0], np.hypot(r[0, 0], r[1, 0]))
    if np.hypot(r[0, 0], r[1, 0]) < 1e-12:  # gimbal lock: put all of the z rotation in yaw
        return np.array([0.0, pitch, np.arctan2(-r[0, 1], r[1, 1])])
    return np.array([np.arctan2(r[2, 1], r[2, 2]), pitch, np.arctan2(r[1, 0], r[0, 0])])


def pose(xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> np.ndarray:
    """4x4 placement from a translation [m] and roll-pitch-yaw [rad]."""
    t = np.eye(4)
    t[:3, :3] = rpy_matrix(*rpy)
    t[:3, 3] = xyz
    return t


@dataclass(frozen=True)
class DHJoint:
    """One D-H row with its joint's limits, all in SI units.

    ``theta`` and ``d`` are the fixed offsets: the joint variable ``q`` adds to ``theta`` (revolute)
    or to ``d`` (prismatic). ``lower``/``upper`` bound ``q`` [rad or m]; ``velocity`` bounds ``|dq/dt|``
    [rad/s or m/s]; ``acceleration`` bounds ``|d2q/dt2|`` [rad/s^2 or m/s^2], ``None`` when the file
    gives none (the physics plant then accelerates as fast as its servo does); ``jerk`` bounds
    ``|d3q/dt3|`` [rad/s^3 or m/s^3], ``None`` when the file gives none (commands are then not
    jerk-shaped). ``home`` [rad or m] is
    where the joint rests at start-up, ``None`` when the file gives none (then zero, or mid-range where
    zero is outside the limits).
    """

    name: str
    type: JointType
    theta: float
    d: float
    a: float
    alpha: float
    lower: float
    upper: float
    velocity: float
    acceleration: float | None = None
    home: float | None = None
    jerk: float | None = None

    @property
    def revolute(self) -> bool:
        return self.type == "revolute"

    def transform(self, q: float, convention: Convention) -> np.ndarray:
        """The row's 4x4 transform ``T_i(q)`` from frame i-1 to frame i."""
        theta = self.theta + (q if self.revolute else 0.0)
        d = self.d + (0.0 if self.revolute else q)
        if convention == "standard":
            return rot_z(theta) @ trans(z=d) @ trans(x=self.a) @ rot_x(self.alpha)
        return trans(x=self.a) @ rot_x(self.alpha) @ rot_z(theta) @ trans(z=d)

    def split(self, convention: Convention) -> tuple[np.ndarray, np.ndarray]:
        """``(A, B)`` with ``T(q) = A · J(q) · B``, ``J`` the joint's own z rotation/translation."""
        fixed = rot_z(self.theta) @ trans(z=self.d)
        link = trans(x=self.a) @ rot_x(self.alpha)
        if convention == "standard":
            return np.eye(4), fixed @ link
        return link @ fixed, np.eye(4)


def chain_constants(joints, convention: Convention, base: np.ndarray, tool: np.ndarray):
    """Constants of ``world = C_0 J_1(q_1) C_1 J_2(q_2) ... J_n(q_n) C_n``.

    Returns ``(C, frame_after)`` where ``C`` is ``(n+1, 4, 4)`` (``C_0`` includes the base, ``C_n`` the
    tool) and ``frame_after`` is ``(n, 4, 4)``: D-H frame ``i`` relative to joint ``i``'s moving frame.
    """
    splits = [j.split(convention) for j in joints]
    consts = [base @ splits[0][0]]
    for i in range(len(joints) - 1):
        consts.append(splits[i][1] @ splits[i + 1][0])
    consts.append(splits[-1][1] @ tool)
    return np.array(consts), np.array([b for _, b in splits])

