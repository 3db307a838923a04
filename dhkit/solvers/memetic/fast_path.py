"""Stage 1, the fast path: bounded damped Gauss-Newton/Newton from one start, and restarts for poses.

Most targets end here in a few iterations. :func:`refine` is the bounded step of
:func:`dhkit.solvers.memetic.rows.newton_rows` written for one configuration with 2-D arrays (about
3x fewer numpy calls: every target takes this path). :func:`restarts` is the TRAC-IK recipe for
full-pose targets: when the start does not converge, fresh uniform starts until one does or the
budget is spent.
"""

from __future__ import annotations

import numpy as np

from dhkit.solvers.base import SolveRequest
from dhkit.solvers.memetic.kinematics import Kinematics


def refine(kin: Kinematics, q: np.ndarray, request: SolveRequest, steps: int, deadline: float,
           damping: float, zones=None) -> tuple[np.ndarray, float, bool, int]:
    """Bounded LM from ``q``: ``(q, error [m], stationary, iterations)``; ``stationary`` at a KKT point.

    In scaled joints ``u = (q - lower) / span``; a joint on a limit whose descent direction points
    outwards is frozen (active set); the trial is projected onto the box; ``mu`` starts at
    ``damping``, x4 on a rejected step, /3 on an accepted one. After a rejected or weak (< 30 % gain)
    step a position target uses the exact Hessian ``J^T J - sum r_k d2p_k`` (unreachable targets:
    Gauss-Newton alone crawls), shifted to be positive definite.

    ``zones`` (a :class:`~dhkit.solvers.zones.ZoneCheck`), if given, projects each step from a clear
    point back along itself to a clear one (:meth:`ZoneCheck.back_off`) or refuses it like a step that
    does not descend: from a clear start the iteration stays clear.
    """
    robot = kin.robot
    lower, upper, span = robot.lower, robot.upper, kin.span
    q = np.minimum(np.maximum(q, lower), upper)
    position_only = request.rotation is None
    r, jac, omega = kin.one(q, request)
    err = float(np.sqrt(r @ r))
    mu, newton, stationary, it = damping, False, False, 0
    eye = kin.eye
    while it < steps and not kin.reached(r, request) and request.clock() < deadline:
        it += 1
        ju = jac * span
        g = ju.T @ r  # descent direction in u: minus the gradient of |r|^2 / 2
        blocked = ((q <= lower) & (g < 0)) | ((q >= upper) & (g > 0))
        any_blocked = bool(blocked.any())
        if any_blocked:
            g[blocked] = 0.0
        if float(g @ g) <= (1e-9 * (err * float(np.sqrt((ju * ju).sum())) + 1e-15)) ** 2:
            stationary = True  # KKT: no descent direction left inside the box
            break
        hess = ju.T @ ju
        if newton and position_only:
            hess -= kin.curvature_one(r, jac, omega, request.weights) * kin.outer
        if any_blocked:
            free = ~blocked
            hess *= free[:, None] & free[None, :]
        size = max(float(np.abs(hess).max()), 1e-12)
        if any_blocked:
            hess[blocked, blocked] = size  # frozen joints: decoupled, zero step
        if newton and position_only:
            evals, evecs = np.linalg.eigh(hess)
            lam = mu * size + 1e-9 * size - min(float(evals[0]), 0.0)
            d = evecs @ ((evecs.T @ g) / (evals + lam))
        else:  # J^T J is positive semi-definite: the damping alone makes it definite
            d = np.linalg.solve(hess + (mu * size + 1e-9 * size) * eye, g)
        trial = np.minimum(np.maximum(q + d * span, lower), upper)
        if zones:
            trial = zones.back_off(q, trial)
            if trial is None:  # every point of the step is inside a zone: refused
                newton = True
                mu *= 4.0
                if mu > 1e8:
                    stationary = True
                    break
                continue
        r_t, jac_t, omega_t = kin.one(trial, request)
        err_t = float(np.sqrt(r_t @ r_t))
        if err_t < err:
            gain = err - err_t
            newton = err_t > 0.7 * err
            q, r, jac, err, omega = trial, r_t, jac_t, err_t, omega_t
            if gain < kin.ftol and mu <= 1e-2:
                stationary = True  # tiny gain of a nearly undamped step: stationary
                break
            mu = max(mu / 3.0, 1e-12)
        else:
            newton = True
            mu *= 4.0
            if mu > 1e8:
                stationary = True
                break
    return q, err, stationary, it


def restarts(kin: Kinematics, request: SolveRequest, best: tuple, count: int, steps: int, damping: float,
             rng: np.random.Generator, deadline: float) -> tuple[tuple, int, int]:
    """Up to ``count`` fresh uniform starts for a pose target, each refined by :func:`refine`, until one
    reaches the goal or ``deadline`` (TRAC-IK's random restarts). ``best`` = ``(q, err, stationary)``
    so far; returns the best ``(q, err, stationary)``, the iterations spent and the restarts made."""
    robot = kin.robot
    iterations = made = 0
    while made < count and request.clock() < deadline:
        made += 1
        q, err, stat, it = refine(kin, rng.uniform(robot.lower, robot.upper), request, steps, deadline, damping)
        iterations += it
        if err < best[1]:
            best = (q, err, stat)
        if kin.reached(kin.one(q, request)[0], request):
            break
    return best, iterations, made
