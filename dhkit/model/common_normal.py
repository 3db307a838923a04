"""The common-normal construction: D-H frames from joint axis lines (the URDF importer's geometry).

Every moving joint's axis is a line in the base frame at ``q = 0``; consecutive axes give the D-H frames:

* ``standard``: frame ``i`` has ``z_i`` on the axis of joint ``i + 1``, ``x_i`` along the common
  normal from axis ``i`` to axis ``i + 1`` and its origin where that normal meets axis ``i + 1``;
* ``modified`` (Craig): frame ``i`` has ``z_i`` on the axis of joint ``i``, ``x_i`` along the common
  normal to axis ``i + 1`` and its origin where the normal leaves axis ``i``.

Parallel axes have no unique normal: it is taken through the previous frame's origin (so that
``d = 0``); intersecting axes take ``x = ±(z_i × z_{i+1})``, the sign closest to the previous ``x``;
coincident axes keep the previous ``x``.
"""

from __future__ import annotations

import math

import numpy as np

PARALLEL_TOL = 1e-4  # [rad] axes closer to parallel than this are taken as parallel (rounded rpy: 3.1416)
DISTANCE_TOL = 1e-9  # [m] axes closer than this intersect (or coincide)


def closest_points(p1, u1, p2, u2):
    """Closest points ``(c1, c2)`` of two non-parallel lines."""
    w = p1 - p2
    b = u1 @ u2
    den = float(np.cross(u1, u2) @ np.cross(u1, u2))  # 1 - b^2 without its cancellation near parallel
    s = (b * (u2 @ w) - (u1 @ w)) / den
    t = ((u2 @ w) - b * (u1 @ w)) / den
    return p1 + s * u1, p2 + t * u2


def _frame(origin, z, x) -> np.ndarray:
    x = x - (x @ z) * z
    x /= np.linalg.norm(x)
    t = np.eye(4)
    t[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    t[:3, 3] = origin
    return t


def axis_angle(u1, u2) -> float:
    """Angle [rad] between two axis lines (directions ``u1``, ``u2``; antiparallel counts as parallel)."""
    return math.atan2(float(np.linalg.norm(np.cross(u1, u2))), abs(float(u1 @ u2)))


def _normal(o_prev, x_prev, p1, u1, p2, u2, parallel_tol=PARALLEL_TOL):
    """``(x, c1, c2)``: the common normal's direction from line 1 to line 2 and its feet on each line.

    ``o_prev`` (a point on line 1) fixes the normal of parallel lines (within ``parallel_tol`` [rad]),
    ``x_prev`` the sign of an intersection's normal and the direction of coincident lines.
    """
    cross = np.cross(u1, u2)
    if axis_angle(u1, u2) <= parallel_tol:
        c1 = p1 + u1 * ((o_prev - p1) @ u1)
        c2 = p2 + u2 * ((c1 - p2) @ u2)
        gap = c2 - c1
        if np.linalg.norm(gap) < DISTANCE_TOL:
            return x_prev - (x_prev @ u2) * u2, c1, c1
        return gap, c1, c2
    c1, c2 = closest_points(p1, u1, p2, u2)
    gap = c2 - c1
    if np.linalg.norm(gap) < DISTANCE_TOL:
        x = cross / np.linalg.norm(cross)
        return (x if x @ x_prev >= 0 else -x), c1, c1
    return gap, c1, c2


def _perpendicular(z, hint) -> np.ndarray:
    for h in (hint, np.array([1.0, 0, 0]), np.array([0, 1.0, 0])):
        v = h - (h @ z) * z
        if np.linalg.norm(v) > 1e-6:
            return v / np.linalg.norm(v)
    raise AssertionError("unreachable")


def row_standard(m: np.ndarray):
    """``(theta, d, a, alpha)`` of a standard D-H row from its transform ``m`` (4, 4)."""
    theta = math.atan2(m[1, 0], m[0, 0])
    alpha = math.atan2(m[2, 1], m[2, 2])
    d = m[2, 3]
    a = m[0, 3] * math.cos(theta) + m[1, 3] * math.sin(theta)
    return theta, d, a, alpha


def row_modified(m: np.ndarray):
    """``(theta, d, a, alpha)`` of a modified (Craig) D-H row from its transform ``m`` (4, 4)."""
    alpha = math.atan2(-m[1, 2], m[2, 2])
    theta = math.atan2(-m[0, 1], m[0, 0])
    a = m[0, 3]
    d = -m[1, 3] * math.sin(alpha) + m[2, 3] * math.cos(alpha)
    return theta, d, a, alpha


def dh_frames(axes, tip: np.ndarray, convention: str, parallel_tol: float = PARALLEL_TOL):
    """D-H frames ``(F_0 .. F_n)`` (standard) or ``(F_1 .. F_n)`` (modified) for axis lines at ``q = 0``.

    ``axes`` is a list of ``(point, unit direction)`` in the base frame; ``tip`` the tip placement;
    axes within ``parallel_tol`` [rad] of parallel are treated as parallel.
    """
    n = len(axes)
    ps = [np.asarray(p, dtype=float) for p, _ in axes]
    us = [np.asarray(u, dtype=float) for _, u in axes]
    if convention == "standard":
        # Frame 0 on axis 1, at the foot of the base origin; x_0 = x_1 where x_1 is defined.
        o = ps[0] + us[0] * ((np.zeros(3) - ps[0]) @ us[0])
        x_hint = _perpendicular(us[0], np.array([1.0, 0, 0]))
        frames_o, frames_x = [o], [x_hint]
        for i in range(n - 1):
            x, _c1, c2 = _normal(frames_o[-1], frames_x[-1], ps[i], us[i], ps[i + 1], us[i + 1], parallel_tol)
            size = np.linalg.norm(x)
            if i == 0 and size > DISTANCE_TOL and abs(x @ us[0]) < size * max(parallel_tol, 1e-9):
                frames_x[0] = x / np.linalg.norm(x)
            frames_o.append(c2)
            frames_x.append(x / np.linalg.norm(x))
        # Frame n: z along the last axis, x as the frame before, at the foot of the tip origin.
        o_last = ps[-1] + us[-1] * ((tip[:3, 3] - ps[-1]) @ us[-1]) if n > 0 else tip[:3, 3]
        frames_o.append(o_last)
        frames_x.append(frames_x[-1])
        zs = [us[0]] + [us[i + 1] for i in range(n - 1)] + [us[-1]]
        return [_frame(o, z, x) for o, z, x in zip(frames_o, zs, frames_x)]
    # modified: frame i on axis i; its x along the normal to axis i + 1; origin at the normal's foot on axis i
    o = ps[0] + us[0] * ((np.zeros(3) - ps[0]) @ us[0])
    x_prev = _perpendicular(us[0], np.array([1.0, 0, 0]))
    frames = []
    origins, xs = [], []
    for i in range(n):
        if i < n - 1:
            x, c1, c2 = _normal(o, x_prev, ps[i], us[i], ps[i + 1], us[i + 1], parallel_tol)
            x = x / np.linalg.norm(x)
            origins.append(c1)
            xs.append(x)
            o, x_prev = c2, x
        else:
            origins.append(o)
            xs.append(_perpendicular(us[i], x_prev))
    for i in range(n):
        frames.append(_frame(origins[i], us[i], xs[i]))
    return frames
