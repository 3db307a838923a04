"""Orientation targets in every common form: a 3x3 rotation, a 4x4 transform, a quaternion, a Pinocchio SE3.

One entry point, :func:`as_rotation`, turns any of them into a proper 3x3 rotation matrix without a
detour through Euler angles (roll-pitch-yaw lose accuracy near pitch = +-90 degrees, where roll and
yaw become one angle). Quaternions are ``(x, y, z, w)``: the scalar last, as in ROS, Eigen's
``coeffs()``, SciPy and Pinocchio. :func:`as_pose` also splits a full pose (4x4 or SE3) into its
position and rotation. Errors are :class:`~dhkit.errors.InvalidParameterError` naming the argument.
"""

from __future__ import annotations

import math

import numpy as np

from dhkit.errors import InvalidParameterError

ORTHONORMAL_TOL = 1e-6  # a given matrix may differ from a rotation by this much (then it is projected)


def quaternion_matrix(quaternion) -> np.ndarray:
    """3x3 rotation of a quaternion ``(x, y, z, w)`` (normalised here; its sign does not matter)."""
    x, y, z, w = np.asarray(quaternion, dtype=float) / np.linalg.norm(quaternion)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_quaternion(rotation) -> np.ndarray:
    """Quaternion ``(x, y, z, w)`` with ``w >= 0`` of a 3x3 rotation (Shepperd's method: accurate everywhere)."""
    r = np.asarray(rotation, dtype=float)
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    k = int(np.argmax([trace, r[0, 0], r[1, 1], r[2, 2]]))
    if k == 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, s / 4]
    elif k == 1:
        s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [s / 4, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s]
    elif k == 2:
        s = 2.0 * np.sqrt(1.0 - r[0, 0] + r[1, 1] - r[2, 2])
        q = [(r[0, 1] + r[1, 0]) / s, s / 4, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 - r[0, 0] - r[1, 1] + r[2, 2])
        q = [(r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, s / 4, (r[1, 0] - r[0, 1]) / s]
    q = np.array(q)
    return -q if q[3] < 0 else q


def _se3_parts(value):
    """``(translation, rotation)`` of a Pinocchio ``SE3`` (duck-typed: no Pinocchio import), else None."""
    if hasattr(value, "rotation") and hasattr(value, "translation") and not isinstance(value, np.ndarray):
        return np.asarray(value.translation, dtype=float).reshape(-1), np.asarray(value.rotation, dtype=float)
    return None


_EYE = np.eye(3)


def _checked_matrix(m: np.ndarray, what: str) -> np.ndarray:
    (a, b, c), (d, e, f), (g, h, i) = m.tolist()
    if not math.isfinite(a + b + c + d + e + f + g + h + i) and not np.isfinite(m).all():  # (a sum that overflowed)
        raise InvalidParameterError(f"{what} has a non-finite value")
    off = float(np.abs(m.T @ m - _EYE).max())
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    if off > ORTHONORMAL_TOL or det < 0:
        raise InvalidParameterError(f"{what} is not a rotation matrix (R^T R = I and det R = +1 within "
                                    f"{ORTHONORMAL_TOL:g})")
    if off <= 1e-13:  # a rotation already (the usual case: FK output, a quaternion's matrix)
        return np.array(m, dtype=float)
    u, _, vt = np.linalg.svd(m)  # the nearest rotation: exactly orthonormal
    return u @ vt


def as_rotation(value, what: str = "rotation") -> np.ndarray:
    """A 3x3 rotation matrix from a 3x3 rotation, a 4x4 transform (its rotation part), a quaternion
    ``(x, y, z, w)`` or a Pinocchio ``SE3``; a new array, exactly orthonormal."""
    parts = _se3_parts(value)
    if parts is not None:
        return _checked_matrix(parts[1], what)
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"{what}: expected a 3x3 rotation, a 4x4 transform, a quaternion (x, y, z, w) "
                                    f"or a pinocchio.SE3, got {type(value).__name__}") from None
    if arr.shape == (4,):
        norm = float(np.linalg.norm(arr))
        if not np.isfinite(norm) or norm < 1e-9:
            raise InvalidParameterError(f"{what}: a quaternion (x, y, z, w) needs a finite non-zero norm, "
                                        f"got {arr.tolist()}")
        return quaternion_matrix(arr)
    if arr.shape == (4, 4):
        if not np.allclose(arr[3], [0.0, 0.0, 0.0, 1.0]):
            raise InvalidParameterError(f"{what}: a 4x4 transform's last row must be 0 0 0 1, got {arr[3].tolist()}")
        return _checked_matrix(arr[:3, :3], what)
    if arr.shape == (3, 3):
        return _checked_matrix(arr, what)
    raise InvalidParameterError(f"{what} has shape {arr.shape}; expected (3, 3), (4, 4) or a quaternion (4,)")


def as_pose(value, what: str = "pose") -> tuple[np.ndarray, np.ndarray] | None:
    """``(position (3,), rotation (3, 3))`` of a 4x4 transform or a Pinocchio ``SE3``; None for anything
    else (a plain position)."""
    parts = _se3_parts(value)
    if parts is not None:
        return parts[0], as_rotation(value, what)
    arr = np.asarray(value) if isinstance(value, (np.ndarray, list, tuple)) else None
    if arr is not None and arr.shape == (4, 4):
        return np.asarray(arr[:3, 3], dtype=float), as_rotation(arr, what)
    return None
