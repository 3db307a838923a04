"""The compiled fast path's pose step (numba): a pose target's LM iteration with no LAPACK call and no allocation.

A pose target (``m = 6`` residual rows, Gauss-Newton only) is the TRAC-IK protocol's case and the one
a 500 Hz arm loop asks for. :func:`refine_pose` is :func:`dhkit.solvers.memetic.compiled.refine`'s
iteration for it with every product written as a loop over preallocated buffers and the damped
normal equations solved by a Cholesky factorisation in place (:func:`_cholesky_solve`): for
``n <= 7`` numba's ``np.linalg.solve`` (a LAPACK call with copies) and the temporaries of each step
cost more than the arithmetic. :func:`_pose_residual` is the pose residual and Jacobian without a
matrix temporary. ``compiled.refine`` calls :func:`refine_pose` for a pose target.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _reached(r, pose, weight, goal, orientation_goal):
    if pose and orientation_goal > 0.0:
        p = math.sqrt(r[0] ** 2 + r[1] ** 2 + r[2] ** 2)
        a = math.sqrt(r[3] ** 2 + r[4] ** 2 + r[5] ** 2) / max(weight, 1e-300)
        return p <= goal and a <= orientation_goal
    return math.sqrt(np.sum(r * r)) <= goal


@njit(cache=True)
def _pose_residual(consts, revolute, q, target, rot, weight, wts, r, jac, t, tmp, z, o):
    """:func:`_residual` of a pose target (``m = 6``) into preallocated buffers (``t``, ``tmp`` ``(4, 4)``,
    ``z``, ``o`` ``(n, 3)``): FK, the analytic Jacobian (into ``jac``, weighted) and ``r``, no allocation."""
    n = q.shape[0]
    t[:, :] = consts[0]
    for i in range(n):
        for k in range(3):
            z[i, k] = t[k, 2]
            o[i, k] = t[k, 3]
        if revolute[i]:
            c, s = math.cos(q[i]), math.sin(q[i])
            for k in range(3):
                x, y = t[k, 0], t[k, 1]
                t[k, 0] = c * x + s * y
                t[k, 1] = c * y - s * x
        else:
            for k in range(3):
                t[k, 3] += t[k, 2] * q[i]
        c_i = consts[i + 1]
        for a in range(4):
            for b in range(4):
                tmp[a, b] = t[a, 0] * c_i[0, b] + t[a, 1] * c_i[1, b] + t[a, 2] * c_i[2, b] + t[a, 3] * c_i[3, b]
        t[:, :] = tmp
    for i in range(n):
        if revolute[i]:
            dx, dy, dz = t[0, 3] - o[i, 0], t[1, 3] - o[i, 1], t[2, 3] - o[i, 2]
            jac[0, i] = wts[0] * (z[i, 1] * dz - z[i, 2] * dy)
            jac[1, i] = wts[1] * (z[i, 2] * dx - z[i, 0] * dz)
            jac[2, i] = wts[2] * (z[i, 0] * dy - z[i, 1] * dx)
            jac[3, i], jac[4, i], jac[5, i] = weight * z[i, 0], weight * z[i, 1], weight * z[i, 2]
        else:
            jac[0, i], jac[1, i], jac[2, i] = wts[0] * z[i, 0], wts[1] * z[i, 1], wts[2] * z[i, 2]
            jac[3, i], jac[4, i], jac[5, i] = 0.0, 0.0, 0.0
    for k in range(3):
        r[k] = wts[k] * (target[k] - t[k, 3])
    # log(R_t R^T) without a matrix: its trace and its skew part
    tr = 0.0
    for a in range(3):
        tr += rot[a, 0] * t[a, 0] + rot[a, 1] * t[a, 1] + rot[a, 2] * t[a, 2]
    m21 = rot[2, 0] * t[1, 0] + rot[2, 1] * t[1, 1] + rot[2, 2] * t[1, 2]
    m12 = rot[1, 0] * t[2, 0] + rot[1, 1] * t[2, 1] + rot[1, 2] * t[2, 2]
    m02 = rot[0, 0] * t[2, 0] + rot[0, 1] * t[2, 1] + rot[0, 2] * t[2, 2]
    m20 = rot[2, 0] * t[0, 0] + rot[2, 1] * t[0, 1] + rot[2, 2] * t[0, 2]
    m10 = rot[1, 0] * t[0, 0] + rot[1, 1] * t[0, 1] + rot[1, 2] * t[0, 2]
    m01 = rot[0, 0] * t[1, 0] + rot[0, 1] * t[1, 1] + rot[0, 2] * t[1, 2]
    cos = min(1.0, max(-1.0, (tr - 1.0) / 2.0))
    angle = math.acos(cos)
    v0, v1, v2 = m21 - m12, m02 - m20, m10 - m01
    sin = math.sin(angle)
    if sin > 1e-9:
        f = angle / (2.0 * sin)
        v0, v1, v2 = v0 * f, v1 * f, v2 * f
    elif angle > 1.0:  # near pi: the axis from the diagonal of R_t R^T
        d0 = rot[0, 0] * t[0, 0] + rot[0, 1] * t[0, 1] + rot[0, 2] * t[0, 2]
        d1 = rot[1, 0] * t[1, 0] + rot[1, 1] * t[1, 1] + rot[1, 2] * t[1, 2]
        d2 = rot[2, 0] * t[2, 0] + rot[2, 1] * t[2, 1] + rot[2, 2] * t[2, 2]
        v0 = math.sqrt(max((d0 + 1.0) / 2.0, 0.0)) * math.pi
        v1 = math.sqrt(max((d1 + 1.0) / 2.0, 0.0)) * math.pi
        v2 = math.sqrt(max((d2 + 1.0) / 2.0, 0.0)) * math.pi
    else:
        v0, v1, v2 = v0 * 0.5, v1 * 0.5, v2 * 0.5
    r[3], r[4], r[5] = weight * v0, weight * v1, weight * v2


@njit(cache=True)
def _cholesky_solve(a, b, x):
    """``x = a^-1 b`` for a symmetric positive definite ``a`` ``(n, n)`` (overwritten by its factor);
    False if ``a`` is not numerically positive definite (then ``x`` is undefined)."""
    n = b.shape[0]
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= a[j, k] * a[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        a[j, j] = d
        for i in range(j + 1, n):
            s = a[i, j]
            for k in range(j):
                s -= a[i, k] * a[j, k]
            a[i, j] = s / d
    for i in range(n):  # L y = b
        s = b[i]
        for k in range(i):
            s -= a[i, k] * x[k]
        x[i] = s / a[i, i]
    for i in range(n - 1, -1, -1):  # L^T x = y
        s = x[i]
        for k in range(i + 1, n):
            s -= a[k, i] * x[k]
        x[i] = s / a[i, i]
    return True


@njit(cache=True)
def refine_pose(consts, revolute, lower, upper, span, q0, target, rot, weight, wts, steps, damping, goal,
                orientation_goal, ftol):
    """:func:`refine` for a pose target (``m = 6``, Gauss-Newton only: no position Hessian), written
    for ``n <= 7`` without a LAPACK call or an allocation per iteration: the damped normal equations by
    a Cholesky factorisation in place (``J^T J + lambda I`` is positive definite), every product a loop."""
    n = q0.shape[0]
    q = np.empty(n)
    trial = np.empty(n)
    for i in range(n):
        q[i] = min(max(q0[i], lower[i]), upper[i])
    r, jac, r_t, jac_t = np.empty(6), np.empty((6, n)), np.empty(6), np.empty((6, n))
    t, tmp, z, o = np.empty((4, 4)), np.empty((4, 4)), np.empty((n, 3)), np.empty((n, 3))
    ju, g, hess, d = np.empty((6, n)), np.empty(n), np.empty((n, n)), np.empty(n)
    blocked = np.zeros(n, dtype=np.bool_)
    _pose_residual(consts, revolute, q, target, rot, weight, wts, r, jac, t, tmp, z, o)
    err = math.sqrt(r[0] ** 2 + r[1] ** 2 + r[2] ** 2 + r[3] ** 2 + r[4] ** 2 + r[5] ** 2)
    mu, stationary, it = damping, False, 0
    while it < steps and not _reached(r, True, weight, goal, orientation_goal):
        it += 1
        jj, gg = 0.0, 0.0
        for i in range(n):
            acc = 0.0
            for k in range(6):
                v = jac[k, i] * span[i]
                ju[k, i] = v
                jj += v * v
                acc += v * r[k]
            blocked[i] = (q[i] <= lower[i] and acc < 0.0) or (q[i] >= upper[i] and acc > 0.0)
            if blocked[i]:
                acc = 0.0
            g[i] = acc
            gg += acc * acc
        if gg <= (1e-9 * (err * math.sqrt(jj)) + 1e-15) ** 2:
            stationary = True
            break
        size = 1e-12
        for a in range(n):
            for b in range(a, n):
                if blocked[a] or blocked[b]:
                    v = 0.0
                else:
                    v = 0.0
                    for k in range(6):
                        v += ju[k, a] * ju[k, b]
                hess[a, b] = v
                hess[b, a] = v
                size = max(size, abs(v))
        shift = mu * size + 1e-9 * size
        for a in range(n):
            hess[a, a] = (size if blocked[a] else hess[a, a]) + shift
        if not _cholesky_solve(hess, g, d):  # not definite in floating point: as a rejected step
            mu *= 4.0
            if mu > 1e8:
                stationary = True
                break
            continue
        for i in range(n):
            trial[i] = min(max(q[i] + d[i] * span[i], lower[i]), upper[i])
        _pose_residual(consts, revolute, trial, target, rot, weight, wts, r_t, jac_t, t, tmp, z, o)
        err_t = math.sqrt(r_t[0] ** 2 + r_t[1] ** 2 + r_t[2] ** 2 + r_t[3] ** 2 + r_t[4] ** 2 + r_t[5] ** 2)
        if err_t < err:
            gain = err - err_t
            q, trial = trial, q
            r, r_t = r_t, r
            jac, jac_t = jac_t, jac
            err = err_t
            if gain < ftol and mu <= 1e-2:
                stationary = True
                break
            mu = max(mu / 3.0, 1e-12)
        else:
            mu *= 4.0
            if mu > 1e8:
                stationary = True
                break
    return q, err, stationary, it, _reached(r, True, weight, goal, orientation_goal)
