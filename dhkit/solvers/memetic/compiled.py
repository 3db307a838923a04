"""The fast path compiled (numba): D-H forward kinematics, the analytic Jacobian and the bounded LM.

At 0.3 ms per solve the Python fast path spends most of its time in numpy's per-call overhead (a
dozen calls per step, 1-2 us each) rather than in arithmetic. Here the whole iteration runs in one
compiled call: FK and Jacobian of the chain ``world = C_0 J_1(q_1) C_1 ... J_n(q_n) C_n``
(:func:`dhkit.model.dh.chain_constants`; joint ``i`` turns about, or slides along, the z axis of
``C_0 K_1 ... K_{i-1}``), the residual ``(x_t - p, w log(R_t R^T))``, and the same bounded step as
:func:`dhkit.solvers.memetic.fast_path.refine` (scaled joints, active set, projection onto the box,
Marquardt damping, the exact position Hessian after a weak step). :func:`refine_many` runs that from
several starts (restarts, elites) in one call and returns each end point.

Compiled on first use and cached on disk (``cache=True``): the first solve of a fresh install pays
~2-5 s once.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dhkit.solvers.memetic.compiled_pose import _reached, refine_pose
from dhkit.solvers.memetic.kinematics import Kinematics


@njit(cache=True, fastmath=False)
def _kinematics(consts, revolute, q, jac):
    """Tool placement ``(4, 4)``; fills ``jac`` ``(6, n)`` (world frame, linear over angular)."""
    n = q.shape[0]
    t = consts[0].copy()
    z = np.empty((n, 3))
    o = np.empty((n, 3))
    tmp = np.empty((4, 4))
    for i in range(n):
        for k in range(3):
            z[i, k] = t[k, 2]
            o[i, k] = t[k, 3]
        if revolute[i]:  # t = t @ Rz(q)
            c, s = math.cos(q[i]), math.sin(q[i])
            for k in range(3):
                x, y = t[k, 0], t[k, 1]
                t[k, 0] = c * x + s * y
                t[k, 1] = c * y - s * x
        else:  # t = t @ Tz(q)
            for k in range(3):
                t[k, 3] += t[k, 2] * q[i]
        c_i = consts[i + 1]
        for a in range(4):
            for b in range(4):
                acc = 0.0
                for m in range(4):
                    acc += t[a, m] * c_i[m, b]
                tmp[a, b] = acc
        t[:, :] = tmp
    for i in range(n):
        if revolute[i]:
            dx, dy, dz = t[0, 3] - o[i, 0], t[1, 3] - o[i, 1], t[2, 3] - o[i, 2]
            jac[0, i] = z[i, 1] * dz - z[i, 2] * dy
            jac[1, i] = z[i, 2] * dx - z[i, 0] * dz
            jac[2, i] = z[i, 0] * dy - z[i, 1] * dx
            jac[3, i], jac[4, i], jac[5, i] = z[i, 0], z[i, 1], z[i, 2]
        else:
            jac[0, i], jac[1, i], jac[2, i] = z[i, 0], z[i, 1], z[i, 2]
            jac[3, i], jac[4, i], jac[5, i] = 0.0, 0.0, 0.0
    return t


@njit(cache=True)
def _log3(r):
    """Rotation vector [rad] of a rotation matrix ``(3, 3)``."""
    cos = min(1.0, max(-1.0, (r[0, 0] + r[1, 1] + r[2, 2] - 1.0) / 2.0))
    angle = math.acos(cos)
    out = np.empty(3)
    out[0], out[1], out[2] = r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]
    sin = math.sin(angle)
    if sin > 1e-9:
        f = angle / (2.0 * sin)
        out *= f
    elif angle > 1.0:  # near pi: the axis from the diagonal
        for k in range(3):
            out[k] = math.sqrt(max((r[k, k] + 1.0) / 2.0, 0.0)) * math.pi
    else:
        out *= 0.5
    return out


@njit(cache=True)
def _residual(consts, revolute, q, target, rot, weight, pose, wts, r, jac6, jac):
    """Fills residual ``r`` ``(m,)`` and ``J = -dr/dq`` ``(m, n)`` (m = 6 for a pose, else 3); the
    position rows times the per-axis weights ``wts`` ``(3,)`` (ones: unweighted, bit for bit)."""
    t = _kinematics(consts, revolute, q, jac6)
    for k in range(3):
        r[k] = wts[k] * (target[k] - t[k, 3])
        jac[k, :] = wts[k] * jac6[k, :]
    if pose:
        err_rot = np.empty((3, 3))  # R_t R^T
        for a in range(3):
            for b in range(3):
                err_rot[a, b] = rot[a, 0] * t[b, 0] + rot[a, 1] * t[b, 1] + rot[a, 2] * t[b, 2]
        lg = _log3(err_rot)
        for k in range(3):
            r[3 + k] = weight * lg[k]
            jac[3 + k, :] = weight * jac6[3 + k, :]


@njit(cache=True)
def refine(consts, revolute, lower, upper, span, q0, target, rot, weight, pose, wts, steps, damping, goal,
           orientation_goal, ftol):
    """Bounded LM from ``q0``: ``(q, error [m], stationary, iterations, reached)``."""
    n = q0.shape[0]
    if pose:
        return refine_pose(consts, revolute, lower, upper, span, q0, target, rot, weight, wts, steps, damping,
                           goal, orientation_goal, ftol)
    n = q0.shape[0]
    m = 6 if pose else 3
    q = np.minimum(np.maximum(q0, lower), upper)
    r, jac = np.empty(m), np.empty((m, n))
    r_t, jac_t = np.empty(m), np.empty((m, n))
    jac6 = np.empty((6, n))
    jac6_t = np.empty((6, n))
    _residual(consts, revolute, q, target, rot, weight, pose, wts, r, jac6, jac)
    err = math.sqrt(np.sum(r * r))
    mu, newton, stationary, it = damping, False, False, 0
    while it < steps and not _reached(r, pose, weight, goal, orientation_goal):
        it += 1
        ju = jac * span
        g = ju.T @ r
        blocked = np.zeros(n, dtype=np.bool_)
        for i in range(n):
            if (q[i] <= lower[i] and g[i] < 0.0) or (q[i] >= upper[i] and g[i] > 0.0):
                blocked[i] = True
                g[i] = 0.0
        if np.sum(g * g) <= (1e-9 * (err * math.sqrt(np.sum(ju * ju))) + 1e-15) ** 2:
            stationary = True
            break
        hess = ju.T @ ju
        use_newton = newton and not pose
        if use_newton:  # minus sum_k (W r)_k d2p_k: ((W r) x w_a) . J_b for a <= b, w the joint axes
            v0, v1, v2 = wts[0] * r[0], wts[1] * r[1], wts[2] * r[2]
            for a in range(n):
                if not revolute[a]:
                    continue
                wx, wy, wz = jac6[3, a], jac6[4, a], jac6[5, a]
                cx, cy, cz = v1 * wz - v2 * wy, v2 * wx - v0 * wz, v0 * wy - v1 * wx
                for b in range(a, n):  # J_b unweighted: jac6's position rows
                    v = (cx * jac6[0, b] + cy * jac6[1, b] + cz * jac6[2, b]) * span[a] * span[b]
                    hess[a, b] -= v
                    if b != a:
                        hess[b, a] -= v
        size = 1e-12
        for a in range(n):
            for b in range(n):
                if blocked[a] or blocked[b]:
                    hess[a, b] = 0.0
                size = max(size, abs(hess[a, b]))
        for a in range(n):
            if blocked[a]:
                hess[a, a] = size
        if use_newton:
            evals, evecs = np.linalg.eigh(hess)
            lam = mu * size + 1e-9 * size - min(evals[0], 0.0)
            d = evecs @ ((evecs.T @ g) / (evals + lam))
        else:
            for a in range(n):
                hess[a, a] += mu * size + 1e-9 * size
            d = np.linalg.solve(hess, g)
        trial = np.minimum(np.maximum(q + d * span, lower), upper)
        _residual(consts, revolute, trial, target, rot, weight, pose, wts, r_t, jac6_t, jac_t)
        err_t = math.sqrt(np.sum(r_t * r_t))
        if err_t < err:
            gain = err - err_t
            newton = err_t > 0.7 * err
            q = trial
            r[:] = r_t
            jac[:, :] = jac_t
            jac6[:, :] = jac6_t
            err = err_t
            if gain < ftol and mu <= 1e-2:
                stationary = True
                break
            mu = max(mu / 3.0, 1e-12)
        else:
            newton = True
            mu *= 4.0
            if mu > 1e8:
                stationary = True
                break
    return q, err, stationary, it, _reached(r, pose, weight, goal, orientation_goal)


@njit(cache=True)
def refine_many(consts, revolute, lower, upper, span, starts, target, rot, weight, pose, wts, steps, damping,
                goal, orientation_goal, ftol, stop_at_first):
    """:func:`refine` from each row of ``starts`` ``(B, n)``: ``(qs, errors, stationary, iterations,
    reached, rows done)``; with ``stop_at_first`` it stops after the first row that reaches the goal."""
    count, n = starts.shape
    qs = np.empty((count, n))
    errors = np.full(count, np.inf)
    stat = np.zeros(count, dtype=np.bool_)
    hit = np.zeros(count, dtype=np.bool_)
    total = 0
    done = 0
    for b in range(count):
        q, e, s, it, ok = refine(consts, revolute, lower, upper, span, starts[b], target, rot, weight, pose,
                                 wts, steps, damping, goal, orientation_goal, ftol)
        qs[b], errors[b], stat[b], hit[b] = q, e, s, ok
        total += it
        done = b + 1
        if ok and stop_at_first:
            break
    return qs, errors, stat, total, hit, done


@njit(cache=True)
def pose_starts(consts, revolute, lower, upper, span, cand_q, cand_p, cand_r, seed_q, use_seed, target, rot, weight,
                wts, steps, damping, goal, orientation_goal, ftol, max_starts):
    """A pose target's first starts: the candidates ``cand_q`` ``(B, n)`` (tool points ``cand_p``, tool
    rotations ``cand_r`` ``(B, 3, 3)``) and, with ``use_seed``, ``seed_q``, ordered by the score
    ``|p - t|^2 + weight^2 * 2 (1 - cos angle)``, a repeated score once, refined (:func:`refine`) in that
    order, at most ``max_starts``, until one reaches the goal: ``(q, error, stationary, iterations,
    reached)`` of the first that does, else of the lowest error."""
    count, n = cand_q.shape
    w2 = weight * weight
    scores = np.empty(count + 1)
    for b in range(count):
        d0, d1, d2 = cand_p[b, 0] - target[0], cand_p[b, 1] - target[1], cand_p[b, 2] - target[2]
        tr = 0.0
        for i in range(3):
            for j in range(3):
                tr += cand_r[b, i, j] * rot[i, j]
        scores[b] = d0 * d0 + d1 * d1 + d2 * d2 + w2 * (3.0 - tr)
    total = count
    if use_seed:
        jac6 = np.empty((6, n))
        t = _kinematics(consts, revolute, seed_q, jac6)
        tr = 0.0
        for i in range(3):
            for j in range(3):
                tr += t[i, j] * rot[i, j]
        d0, d1, d2 = t[0, 3] - target[0], t[1, 3] - target[1], t[2, 3] - target[2]
        scores[count] = d0 * d0 + d1 * d1 + d2 * d2 + w2 * (3.0 - tr)
        total = count + 1
    order = np.argsort(scores[:total])
    best_q, best_err, best_stat, its = seed_q.copy(), np.inf, False, 0
    tried, last = 0, np.nan
    for k in range(total):
        b = order[k]
        if scores[b] == last:
            continue  # the same optimum again (a cell repeats a row when it has fewer basins)
        last = scores[b]
        start = seed_q if b == count else cand_q[b]
        q, e, st, it, ok = refine(consts, revolute, lower, upper, span, start, target, rot, weight, True, wts,
                                  steps, damping, goal, orientation_goal, ftol)
        its += it
        if ok:
            return q, e, st, its, True
        if e < best_err:
            best_q, best_err, best_stat = q, e, st
        tried += 1
        if tried >= max_starts:
            break
    return best_q, best_err, best_stat, its, False


@njit(cache=True)
def pose_solve(consts, revolute, lower, upper, span, all_q, all_p, all_r, ws_lower, ws_extent, grid, seed_q, use_seed,
               target, rot, weight, wts, steps, damping, goal, orientation_goal, ftol, max_starts):
    """:func:`pose_starts` on the archive cell around ``target`` (``all_q`` ``(cells, 8 K, n)``, ``all_p``,
    ``all_r``: every cell's optima, tool points and rotations; the cell found as
    :meth:`~dhkit.solvers.memetic.archive.Archive.pose_cell` finds it), in one call."""
    g = grid
    index = 0
    for a in range(3):
        c = math.floor((target[a] - ws_lower[a]) / max(ws_extent[a], 1e-12) * (g - 1))
        c = min(max(c, 0.0), g - 2.0)
        index = index * (g - 1) + int(c)
    return pose_starts(consts, revolute, lower, upper, span, all_q[index], all_p[index], all_r[index], seed_q, use_seed,
                       target, rot, weight, wts, steps, damping, goal, orientation_goal, ftol, max_starts)


# numba compiles one version per array type, and a read-only array (the archive's rows, a previous
# answer) is another type: every argument is made a writable C array, so one version serves all.
_WRITABLE = ("C", "W")
_EYE = np.eye(3)
_ONES = np.ones(3)  # the weights of an unweighted request (w * x == x exactly: the same answers bit for bit)


def _c(a) -> np.ndarray:
    """A writable C-contiguous float64 copy of ``a`` (cheaper than ``np.require`` for these small arrays)."""
    return np.array(a, dtype=np.float64, order="C")


class Compiled:
    """The compiled fast path for one robot: :meth:`refine` and :meth:`refine_many` on a request."""

    def __init__(self, kin: Kinematics):
        robot = kin.robot
        self.kin = kin
        self.consts = np.ascontiguousarray(robot.consts, dtype=np.float64)
        self.revolute = np.ascontiguousarray(robot.revolute, dtype=np.bool_)
        self.lower = np.ascontiguousarray(robot.lower, dtype=np.float64)
        self.upper = np.ascontiguousarray(robot.upper, dtype=np.float64)
        self.span = np.ascontiguousarray(kin.span, dtype=np.float64)
        self._archive = None  # the archive whose cells self._cells copies (pose_solve)
        self._cells = None

    def _args(self, request):
        pose = request.rotation is not None
        rot = _c(request.rotation) if pose else _EYE
        goal_r = self.kin.orientation_goal if (pose and self.kin.orientation_goal is not None) else -1.0
        wts = _ONES if request.weights is None else _c(request.weights)
        return _c(request.target), rot, float(request.orientation_weight), pose, wts, goal_r

    def pose_solve(self, archive, workspace, seed_q, use_seed: bool, request, steps: int, damping: float,
                   max_starts: int):
        """:func:`pose_solve`: the pose start on ``archive``'s cell around the target, in one call:
        ``(q, error, stationary, iterations, reached)``."""
        if self._archive is not archive:  # writable float64 copies, once per archive
            self._archive = archive
            self._cells = (np.array(archive.optima), np.array(archive.points),
                           np.array(archive.rotations, dtype=np.float64), _c(workspace.lower), _c(workspace.extent))
        all_q, all_p, all_r, ws_lower, ws_extent = self._cells
        target, rot, weight, _pose, wts, goal_r = self._args(request)
        return pose_solve(self.consts, self.revolute, self.lower, self.upper, self.span, all_q, all_p, all_r, ws_lower,
                          ws_extent, int(archive.grid), _c(seed_q), bool(use_seed), target, rot, weight, wts,
                          int(steps), float(damping), self.kin.goal, goal_r, self.kin.ftol, int(max_starts))

    def refine(self, q0, request, steps: int, damping: float):
        """``(q, error, stationary, iterations, reached)`` from ``q0``."""
        target, rot, weight, pose, wts, goal_r = self._args(request)
        return refine(self.consts, self.revolute, self.lower, self.upper, self.span,
                      _c(q0), target, rot, weight, pose, wts, int(steps),
                      float(damping), self.kin.goal, goal_r, self.kin.ftol)

    def pose_starts(self, cand_q, cand_p, cand_r, seed_q, use_seed: bool, request, steps: int, damping: float,
                    max_starts: int):
        """:func:`pose_starts` for a pose ``request``: ``(q, error, stationary, iterations, reached)``."""
        target, rot, weight, _pose, wts, goal_r = self._args(request)
        return pose_starts(self.consts, self.revolute, self.lower, self.upper, self.span, cand_q, cand_p, cand_r,
                           _c(seed_q), bool(use_seed), target, rot, weight, wts,
                           int(steps), float(damping), self.kin.goal, goal_r, self.kin.ftol, int(max_starts))

    def refine_many(self, starts, request, steps: int, damping: float, stop_at_first: bool):
        """``(qs, errors, stationary, iterations, reached, rows done)`` from each row of ``starts``."""
        target, rot, weight, pose, wts, goal_r = self._args(request)
        return refine_many(self.consts, self.revolute, self.lower, self.upper, self.span,
                           _c(starts), target, rot, weight, pose, wts, int(steps),
                           float(damping), self.kin.goal, goal_r, self.kin.ftol, bool(stop_at_first))
