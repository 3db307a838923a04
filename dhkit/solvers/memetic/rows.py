"""The bounded step on many rows at once (the evidence check's candidates, the evolution's elites).

:func:`newton_rows` is :func:`dhkit.solvers.memetic.fast_path.refine` vectorised over rows: every row
takes part in the arithmetic (cheaper than gathering the live ones on a handful of rows); only the
live rows' trials are evaluated and accepted.
"""

from __future__ import annotations

import numpy as np

from dhkit.solvers.base import SolveRequest
from dhkit.solvers.memetic.kinematics import Kinematics


def newton_rows(kin: Kinematics, qs: np.ndarray, request: SolveRequest, steps: int, deadline: float,
                damping: float, rows=None, bar: float = np.inf):
    """Bounded damped Gauss-Newton/Newton on rows ``qs`` ``(B, n)``: ``(qs, err, stationary, iterations,
    residuals)``; ``stationary`` is True for rows at a KKT point.

    ``rows`` = ``(r, J, axes)`` of ``qs`` as :meth:`Kinematics.rows` gives them, when already known.
    A row that, at its last gain, cannot catch up with the best row (or get below ``bar`` [m]) within
    the steps left is dropped: it would lose anyway (the evidence check: a row that cannot beat the
    fast path's point proves nothing).
    """
    robot = kin.robot
    lower, upper, span = robot.lower, robot.upper, kin.span
    qs = np.minimum(np.maximum(qs, lower), upper)
    count, n = qs.shape
    position_only = request.rotation is None
    if rows is None:
        rows = kin.rows(qs, request, position_only)
    r, jac, omega = (a.copy() if a is not None else None for a in rows)
    err = np.sqrt(np.einsum("bi,bi->b", r, r))
    mu = np.full(count, damping)
    newton = np.zeros(count, dtype=bool)
    stationary = np.zeros(count, dtype=bool)
    done = kin.reached_rows(r, request)
    it = 0
    eye, outer = kin.eye, kin.outer
    while it < steps and request.clock() < deadline:
        live = np.flatnonzero(~done)
        if live.size == 0:
            break
        it += 1
        ju = jac * span
        g = np.einsum("bmn,bm->bn", ju, r)  # descent direction: minus the gradient of |r|^2 / 2
        blocked = ((qs <= lower) & (g < 0)) | ((qs >= upper) & (g > 0))
        any_blocked = bool(blocked.any())
        if any_blocked:
            g[blocked] = 0.0
        hess = np.einsum("bmi,bmj->bij", ju, ju)
        any_newton = position_only and bool(newton[live].any())
        if any_newton:
            hess -= kin.curvature(r, jac, omega, request.weights) * (outer * newton[:, None, None])
        kkt = np.einsum("bi,bi->b", g, g) <= (1e-9 * (err * np.sqrt(np.einsum("bmn,bmn->b", ju, ju))
                                                       + 1e-15)) ** 2
        if any_blocked:
            free = ~blocked
            hess *= free[:, :, None] & free[:, None, :]
        size = np.maximum(np.abs(hess).max(axis=(1, 2)), 1e-12)
        if any_blocked:
            hess += (blocked * size[:, None])[:, :, None] * eye  # frozen joints: decoupled, a zero step
        if any_newton:  # the Hessian may be indefinite: shift it by its lowest eigenvalue
            evals, evecs = np.linalg.eigh(hess)
            lam = (mu + 1e-9) * size - np.minimum(evals[:, 0], 0.0)
            d = np.einsum("bij,bj->bi", evecs, np.einsum("bij,bi->bj", evecs, g) / (evals + lam[:, None]))
        else:  # J^T J is positive semi-definite: the damping alone makes it definite
            lam = (mu + 1e-9) * size
            d = np.linalg.solve(hess + lam[:, None, None] * eye, g[..., None])[..., 0]
        trial = np.minimum(np.maximum(qs[live] + d[live] * span, lower), upper)
        r_t, jac_t, omega_t = kin.rows(trial, request, position_only)
        err_t = np.sqrt(np.einsum("bi,bi->b", r_t, r_t))
        e_old = err[live]
        better = err_t < e_old
        acc = live[better]
        qs[acc], r[acc], jac[acc], err[acc] = trial[better], r_t[better], jac_t[better], err_t[better]
        if position_only:
            omega[acc] = omega_t[better]
        mu_live = mu[live]
        small = mu_live <= 1e-2
        stalled = kkt[live] | (better & (e_old - err_t < kin.ftol) & small) | (~better & (mu_live > 1e8))
        newton[live] = ~better | (err_t > 0.7 * e_old)
        mu[live] = np.where(better, np.maximum(mu_live / 3.0, 1e-12), mu_live * 4.0)
        stationary[live[stalled]] = True
        best = min(float(err.min()), bar)
        gain = np.where(better, e_old - err_t, 0.0)
        # only for a nearly undamped accepted step: a rejected or damped one says nothing yet
        hopeless = better & small & (err[live] - best > gain * (steps - it) + kin.ftol)
        done[live[stalled | hopeless]] = True
        done |= kin.reached_rows(r, request)
    return qs, err, stationary, it, r
