"""The keep-out geometry's compiled core (numba): capsules of a batch of configurations, their signed distances
to the zones, the golden-section minimum along a segment, and the summed penetrations, one call each.

:class:`dhkit.model.geometry.KeepOut` (the capsules, the checks) and :meth:`dhkit.model.zones.Zone.signed_distance`
call these; this is their only implementation. The data of one robot is packed once by
:mod:`dhkit.model.keepout_arrays` (plain writable arrays, so that every robot uses the same compiled versions),
which also warms the kernels up.

Conventions (those of :mod:`dhkit.model.geometry`): a chain's joint frames are ``C_0 J_1(q_1)``, then
``... C_i J_{i+1}(q_{i+1})``, the tool ``... J_n(q_n) C_n`` (:meth:`Chain.joint_frames_batch`); a plan point
``k`` is ``F[frame[k]] @ local[k]`` (``F[-1]`` the chain's base placement), its local z less ``q[minus[k]]``
where ``minus[k] >= 0``. A zone's signed distance is that of :class:`dhkit.model.zones.Zone` (negative inside).

Compiled on first use and cached on disk (``cache=True``), like :mod:`dhkit.solvers.memetic.compiled`; where
numba finds no writable place for its cache, compiled per process.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

BOX, CYLINDER, HALFSPACE = 0, 1, 2  # zone kinds
KINDS = {"box": BOX, "cylinder": CYLINDER, "halfspace": HALFSPACE}
ALL, ARM, HOOK = 0, 1, 2  # which capsules a zone applies to
APPLIES = {"all": ALL, "arm": ARM, "hook": HOOK}
GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
GOLDEN_STEPS = 32  # the bracket shrinks to 0.618**32 = 2e-7 of the segment
SEGMENT_TOL = GOLDEN ** GOLDEN_STEPS  # [segment lengths]: how far the search's answer may sit from the minimum


def _jit(fn):
    """``njit(cache=True)``, or without the disk cache where numba finds no writable place for it."""
    try:
        return njit(cache=True)(fn)
    except RuntimeError:  # "cannot cache function ...: no locator available" (a read-only install)
        return njit(cache=False)(fn)


# ---- one zone, one point / one segment ----------------------------------------------------------------------


@_jit
def _sd(kind, center, axes, ext, normal, k, x, y, z):
    """Signed distance [m] of point ``(x, y, z)`` to zone ``k``: negative inside."""
    px, py, pz = x - center[k, 0], y - center[k, 1], z - center[k, 2]
    if kind[k] == HALFSPACE:
        return px * normal[k, 0] + py * normal[k, 1] + pz * normal[k, 2]
    a = axes[k]
    l0 = px * a[0, 0] + py * a[1, 0] + pz * a[2, 0]  # base -> zone axes
    l1 = px * a[0, 1] + py * a[1, 1] + pz * a[2, 1]
    l2 = px * a[0, 2] + py * a[1, 2] + pz * a[2, 2]
    if kind[k] == BOX:
        d0, d1, d2 = abs(l0) - ext[k, 0], abs(l1) - ext[k, 1], abs(l2) - ext[k, 2]
        outside = math.sqrt(max(d0, 0.0) ** 2 + max(d1, 0.0) ** 2 + max(d2, 0.0) ** 2)
        return outside + min(max(d0, max(d1, d2)), 0.0)
    d0, d1 = math.hypot(l0, l1) - ext[k, 0], abs(l2) - ext[k, 1]
    outside = math.sqrt(max(d0, 0.0) ** 2 + max(d1, 0.0) ** 2)
    return outside + min(max(d0, d1), 0.0)


@_jit
def _segment_min(kind, center, axes, ext, normal, k, x0, y0, z0, ax, ay, az):
    """``min_t sd(p0 + t axis)`` over ``t in [0, 1]``: golden-section search (``sd`` of a convex set is convex),
    within :data:`SEGMENT_TOL` of the segment's length of the minimiser."""
    a, b = 0.0, 1.0
    c = b - GOLDEN * (b - a)
    d = a + GOLDEN * (b - a)
    fc = _sd(kind, center, axes, ext, normal, k, x0 + c * ax, y0 + c * ay, z0 + c * az)
    fd = _sd(kind, center, axes, ext, normal, k, x0 + d * ax, y0 + d * ay, z0 + d * az)
    for _ in range(GOLDEN_STEPS):
        if fc < fd:  # the minimum is in [a, d]
            b = d
            t = b - GOLDEN * (b - a)
            f = _sd(kind, center, axes, ext, normal, k, x0 + t * ax, y0 + t * ay, z0 + t * az)
            d, fd = c, fc
            c, fc = t, f
        else:
            a = c
            t = a + GOLDEN * (b - a)
            f = _sd(kind, center, axes, ext, normal, k, x0 + t * ax, y0 + t * ay, z0 + t * az)
            c, fc = d, fd
            d, fd = t, f
    return min(fc, fd)


@_jit
def _capsule_distance(kind, center, axes, ext, normal, k, p0, p1, radius, use_cutoff, cutoff):
    """Signed distance [m] of capsule ``p0 p1`` (radius ``radius``) to zone ``k``. With ``use_cutoff``, one
    certainly above ``cutoff`` (``sd`` is 1-Lipschitz: ``sd(mid) - half length`` bounds the segment from below)
    is left at the least of its ends and middle, an upper bound itself above the cutoff."""
    x0, y0, z0 = p0[0], p0[1], p0[2]
    ax, ay, az = p1[0] - x0, p1[1] - y0, p1[2] - z0
    best = min(_sd(kind, center, axes, ext, normal, k, x0, y0, z0),
               _sd(kind, center, axes, ext, normal, k, p1[0], p1[1], p1[2]))
    if kind[k] != HALFSPACE:  # a half-space's sd is linear: the ends are exact
        half = 0.5 * math.sqrt(ax * ax + ay * ay + az * az)
        mid = _sd(kind, center, axes, ext, normal, k, x0 + 0.5 * ax, y0 + 0.5 * ay, z0 + 0.5 * az)
        best = min(best, mid)
        if half > 1e-12 and (not use_cutoff or mid - half - radius <= cutoff):
            best = min(best, _segment_min(kind, center, axes, ext, normal, k, x0, y0, z0, ax, ay, az))
    return best - radius


@_jit
def _skipped(applies, arm, k, c):
    """Zone ``k`` does not apply to capsule ``c`` (an arm zone and the rope or hook, a hook zone and the arm)."""
    return (applies[k] == ARM and not arm[c]) or (applies[k] == HOOK and arm[c])


# ---- the capsules of a batch ------------------------------------------------------------------------------------


@_jit
def _frames(consts, revolute, q, frames, tool):
    """Joint i's moving frame into ``frames[i]`` ``(n, 4, 4)``, the tool into ``tool`` ``(4, 4)``."""
    t = tool
    for r in range(4):
        for col in range(4):
            t[r, col] = consts[0, r, col]
    for i in range(q.shape[0]):
        if revolute[i]:  # t @ Rz(q): columns 0 and 1 turn
            c, s = math.cos(q[i]), math.sin(q[i])
            for r in range(3):
                x, y = t[r, 0], t[r, 1]
                t[r, 0] = c * x + s * y
                t[r, 1] = c * y - s * x
        else:  # t @ Tz(q): column 3 moves along column 2
            for r in range(3):
                t[r, 3] = t[r, 3] + t[r, 2] * q[i]
        for r in range(4):
            for col in range(4):
                frames[i, r, col] = t[r, col]
        _times(frames[i], consts[i + 1], t)


@_jit
def _times(a, b, out):
    """``out = a @ b`` for ``(4, 4)`` arrays (``out`` may not be ``a`` or ``b``)."""
    for r in range(4):
        for col in range(4):
            out[r, col] = a[r, 0] * b[0, col] + a[r, 1] * b[1, col] + a[r, 2] * b[2, col] + a[r, 3] * b[3, col]


@_jit
def _points(base, frame, local, minus, q, frames, out):
    """The plan's points ``(K, 3)`` into ``out`` from the chain's ``frames`` (:func:`_frames`)."""
    for k in range(frame.shape[0]):
        f = base if frame[k] < 0 else frames[frame[k]]
        lx, ly, lz = local[k, 0], local[k, 1], local[k, 2]
        if minus[k] >= 0:  # the fixed part of a telescope, drawn before its slide
            lz = lz - q[minus[k]]
        for r in range(3):
            out[k, r] = f[r, 0] * lx + f[r, 1] * ly + f[r, 2] * lz + f[r, 3]


@_jit
def _hanging(frames, tool, attach, attach_after, world, base_rot, place):
    """Where the sub-chain hangs from into ``place`` ``(4, 4)``: the tool, or a joint's D-H frame; with
    ``world`` (hanging with gravity) the point kept and the base's rotation taken."""
    if attach < 0:
        for r in range(4):
            for col in range(4):
                place[r, col] = tool[r, col]
    else:
        _times(frames[attach], attach_after, place)
    if world:
        for r in range(3):
            for col in range(3):
                place[r, col] = base_rot[r, col]


@_jit
def _capsules_one(arm_consts, arm_revolute, arm_base, arm_frame, arm_local, arm_minus, arm_seg,
                  sub_consts, sub_revolute, sub_base, sub_frame, sub_local, sub_minus,
                  attach, attach_after, world, base_rot, down, hook_radius, with_sub,
                  q, q_sub, p0, p1, frames, tool, pts, sub_frames, sub_tool, sub_pts, place4):
    """The capsules of one configuration into ``p0``, ``p1`` ``(C, 3)``: the arm's checked segments, then (with
    ``with_sub``) the sub-chain's segments and the hook (a sphere: both ends at one point)."""
    _frames(arm_consts, arm_revolute, q, frames, tool)
    _points(arm_base, arm_frame, arm_local, arm_minus, q, frames, pts)
    n_arm = arm_seg.shape[0]
    for c in range(n_arm):
        j = arm_seg[c]
        for r in range(3):
            p0[c, r] = pts[j, r]
            p1[c, r] = pts[j + 1, r]
    if not with_sub:
        return
    place = place4  # where the sub-chain hangs from
    _hanging(frames, tool, attach, attach_after, world, base_rot, place)
    _frames(sub_consts, sub_revolute, q_sub, sub_frames, sub_tool)
    _points(sub_base, sub_frame, sub_local, sub_minus, q_sub, sub_frames, sub_pts)
    k_sub = sub_pts.shape[0]
    for k in range(k_sub):
        x, y, z = sub_pts[k, 0], sub_pts[k, 1], sub_pts[k, 2]
        for r in range(3):
            sub_pts[k, r] = place[r, 0] * x + place[r, 1] * y + place[r, 2] * z + place[r, 3]
    for s in range(k_sub - 1):
        for r in range(3):
            p0[n_arm + s, r] = sub_pts[s, r]
            p1[n_arm + s, r] = sub_pts[s + 1, r]
    h = n_arm + k_sub - 1  # the hook hangs below the sub-chain's end (the viewer draws it there)
    for r in range(3):
        p0[h, r] = sub_pts[k_sub - 1, r] - down[r] * hook_radius
        p1[h, r] = p0[h, r]


@_jit
def capsules(arm_consts, arm_revolute, arm_base, arm_frame, arm_local, arm_minus, arm_seg,
             sub_consts, sub_revolute, sub_base, sub_frame, sub_local, sub_minus,
             attach, attach_after, world, base_rot, down, hook_radius, with_sub, qs, q_subs, p0, p1):
    """The capsules of every row of ``qs`` ``(N, n)`` (and ``q_subs`` ``(N, m)``) into ``p0``, ``p1`` ``(N, C, 3)``."""
    n, m = arm_revolute.shape[0], sub_revolute.shape[0]
    frames, tool, pts = np.empty((n, 4, 4)), np.empty((4, 4)), np.empty((arm_frame.shape[0], 3))
    sub_frames, sub_tool, sub_pts = np.empty((m, 4, 4)), np.empty((4, 4)), np.empty((sub_frame.shape[0], 3))
    place4 = np.empty((4, 4))
    for i in range(qs.shape[0]):
        _capsules_one(arm_consts, arm_revolute, arm_base, arm_frame, arm_local, arm_minus, arm_seg,
                      sub_consts, sub_revolute, sub_base, sub_frame, sub_local, sub_minus,
                      attach, attach_after, world, base_rot, down, hook_radius, with_sub,
                      qs[i], q_subs[i], p0[i], p1[i], frames, tool, pts, sub_frames, sub_tool, sub_pts, place4)


@_jit
def _origin(t, f, out):
    """The origin of ``t @ f`` (both ``(4, 4)``) into ``out`` ``(3,)``."""
    for r in range(3):
        out[r] = t[r, 0] * f[0, 3] + t[r, 1] * f[1, 3] + t[r, 2] * f[2, 3] + t[r, 3]


@_jit
def joint_levers(arm_consts, arm_revolute, arm_base, arm_frame, arm_local, arm_minus, arm_seg,
                 sub_consts, sub_revolute, sub_base, sub_frame, sub_local, sub_minus,
                 attach, attach_after, world, base_rot, down, hook_radius, with_sub, sub_after, q, q_sub, levers):
    """For one configuration, into ``levers`` ``(n,)`` [m]: each arm joint's distance from its axis (the z of its
    moving frame) to the farthest frame origin of the robot: the arm's joints and tool, then (with ``with_sub``)
    the sub-chain's attachment, its D-H frames 0..m (``sub_after`` ``(m, 4, 4)``: after each joint) and its
    tool, the frames of :meth:`SubChain.pose` (0 for a prismatic joint)."""
    n, m = arm_revolute.shape[0], sub_revolute.shape[0]
    frames, tool = np.empty((n, 4, 4)), np.empty((4, 4))
    _frames(arm_consts, arm_revolute, q, frames, tool)
    points = np.empty((n + 1 + (m + 3 if with_sub else 0), 3))
    for i in range(n):
        for r in range(3):
            points[i, r] = frames[i, r, 3]
    for r in range(3):
        points[n, r] = tool[r, 3]
    if with_sub:
        place, tmp = np.empty((4, 4)), np.empty((4, 4))
        _hanging(frames, tool, attach, attach_after, world, base_rot, place)
        sub_frames, sub_tool = np.empty((m, 4, 4)), np.empty((4, 4))
        _frames(sub_consts, sub_revolute, q_sub, sub_frames, sub_tool)
        for r in range(3):
            points[n + 1, r] = place[r, 3]
        _origin(place, sub_base, points[n + 2])
        for i in range(m):
            _times(sub_frames[i], sub_after[i], tmp)
            _origin(place, tmp, points[n + 3 + i])
        _origin(place, sub_tool, points[n + 3 + m])
    for i in range(n):
        best = 0.0
        if arm_revolute[i]:
            zx, zy, zz = frames[i, 0, 2], frames[i, 1, 2], frames[i, 2, 2]
            for k in range(points.shape[0]):
                rx, ry, rz = points[k, 0] - points[i, 0], points[k, 1] - points[i, 1], points[k, 2] - points[i, 2]
                along = rx * zx + ry * zy + rz * zz
                px, py, pz = rx - along * zx, ry - along * zy, rz - along * zz
                best = max(best, math.sqrt(px * px + py * py + pz * pz))
        levers[i] = best


# ---- distances and penetrations -----------------------------------------------------------------------------


@_jit
def distances(kind, center, axes, ext, normal, applies, p0, p1, radii, arm, use_cutoff, cutoff, out):
    """``out (N, C, Z)``: the signed distance of each capsule's surface to each zone (inf where the zone does
    not apply to it; above ``cutoff`` possibly an upper bound, see :func:`_capsule_distance`)."""
    for i in range(p0.shape[0]):
        for c in range(p0.shape[1]):
            for k in range(kind.shape[0]):
                if _skipped(applies, arm, k, c):
                    out[i, c, k] = np.inf
                else:
                    out[i, c, k] = _capsule_distance(kind, center, axes, ext, normal, k, p0[i, c], p1[i, c],
                                                     radii[c], use_cutoff, cutoff)


@_jit
def zone_checks(arm_consts, arm_revolute, arm_base, arm_frame, arm_local, arm_minus, arm_seg,
                sub_consts, sub_revolute, sub_base, sub_frame, sub_local, sub_minus,
                attach, attach_after, world, base_rot, down, hook_radius, with_sub, qs, q_subs,
                kind, center, axes, ext, normal, applies, radii, arm, penetrate, use_cutoff, cutoff, out):
    """``out (N, Z)`` [m] per row of ``qs`` and zone, the capsules built and checked in one pass (no ``(N, C, 3)``
    arrays): with ``penetrate`` the capsules' penetration depths summed (>= 0, 0 = clear), else their least
    signed distance (inf where the zone applies to none); above ``cutoff`` a distance may be an upper bound."""
    n, m, n_cap = arm_revolute.shape[0], sub_revolute.shape[0], radii.shape[0]
    frames, tool, pts = np.empty((n, 4, 4)), np.empty((4, 4)), np.empty((arm_frame.shape[0], 3))
    sub_frames, sub_tool, sub_pts = np.empty((m, 4, 4)), np.empty((4, 4)), np.empty((sub_frame.shape[0], 3))
    p0, p1, place4 = np.empty((n_cap, 3)), np.empty((n_cap, 3)), np.empty((4, 4))
    for i in range(qs.shape[0]):
        _capsules_one(arm_consts, arm_revolute, arm_base, arm_frame, arm_local, arm_minus, arm_seg,
                      sub_consts, sub_revolute, sub_base, sub_frame, sub_local, sub_minus,
                      attach, attach_after, world, base_rot, down, hook_radius, with_sub,
                      qs[i], q_subs[i], p0, p1, frames, tool, pts, sub_frames, sub_tool, sub_pts, place4)
        for k in range(kind.shape[0]):
            acc = 0.0 if penetrate else np.inf
            for c in range(n_cap):
                if not _skipped(applies, arm, k, c):
                    d = _capsule_distance(kind, center, axes, ext, normal, k, p0[c], p1[c], radii[c], use_cutoff,
                                          cutoff)
                    if not penetrate:
                        acc = min(acc, d)
                    elif d < 0.0:
                        acc += -d
            out[i, k] = acc


@_jit
def signed_distances(kind, center, axes, ext, normal, k, points, out):
    """``out (M,)``: the signed distance of each row of ``points (M, 3)`` to zone ``k``."""
    for i in range(points.shape[0]):
        out[i] = _sd(kind, center, axes, ext, normal, k, points[i, 0], points[i, 1], points[i, 2])


@_jit
def segment_minima(kind, center, axes, ext, normal, k, p0, axis, out):
    """``out (M,)``: ``min_t sd(p0 + t axis)``, ``t in [0, 1]``, for rows ``p0``, ``axis`` ``(M, 3)`` (zone ``k``)."""
    for i in range(p0.shape[0]):
        out[i] = _segment_min(kind, center, axes, ext, normal, k, p0[i, 0], p0[i, 1], p0[i, 2],
                              axis[i, 0], axis[i, 1], axis[i, 2])


def dispatchers() -> tuple:
    """Every compiled function of this module (the entry points and the ones they call)."""
    return (_sd, _segment_min, _capsule_distance, _skipped, _frames, _times, _points, _hanging, _capsules_one,
            _origin, capsules, joint_levers, distances, zone_checks, signed_distances, segment_minima)


__all__ = ["capsules", "dispatchers", "distances", "joint_levers", "segment_minima", "signed_distances",
           "zone_checks"]
