"""Stage 2b, the evidence check: is there a better basin than the one the fast path stalled in?

Candidates: the archive's optima of the target's cell and the carried elites. One row per reached
point; when the fast path ended on a KKT point, rows of its own basin (not apart in joint space) are
left out unless already better: they can only refine back to it. The best ``rows`` take ``steps``
vectorised steps. Evidence: a point better by more than ``ftol``, or nearly as good (``margin`` of the
workspace diagonal) in another basin, apart in joint space and not the same point (a joint that does
not move the tool proves nothing). Without evidence the stalled point is the answer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dhkit.solvers.base import SolveRequest
from dhkit.solvers.memetic.kinematics import Kinematics
from dhkit.solvers.memetic.rows import newton_rows


@dataclass(frozen=True)
class Stalled:
    """Where the fast path ended: ``q`` ``(n,)``, ``error`` [m], ``stationary`` (a KKT point)."""

    q: np.ndarray
    error: float
    stationary: bool


def candidates(kin: Kinematics, request: SolveRequest, cell, elites: np.ndarray | None):
    """The candidates ``(B, n)`` and their kinematics ``(r, J, axes)`` (:meth:`Kinematics.rows`):
    the archive cell's (precomputed for position targets) and the carried ``elites``'."""
    position_only = request.rotation is None
    qs = cell[0]
    if position_only:
        w = request.weights
        if w is None:
            kin_rows = [(request.target - cell[1], cell[2], cell[3])]
        else:  # the archive stores unweighted points and Jacobians
            kin_rows = [((request.target - cell[1]) * w, cell[2] * w[:, None], cell[3])]
    else:
        kin_rows = [kin.rows(qs, request, False)]
    if elites is not None and len(elites):
        qs = np.concatenate([qs, elites])
        kin_rows.append(kin.rows(elites, request, position_only))
    if len(kin_rows) == 1:
        return qs, kin_rows[0]
    return qs, tuple(None if a[0] is None else np.concatenate(a) for a in zip(*kin_rows, strict=True))


def evidence(kin: Kinematics, request: SolveRequest, stalled: Stalled, pool: np.ndarray, pool_rows, *,
             rows: int, steps: int, margin: float, damping: float, deadline: float, refine_rows=None):
    """The rows of ``pool`` that are evidence of a better basin than ``stalled``'s, best first, with
    their costs; ``(0, n)``, ``(0,)`` when none is. ``refine_rows(qs, steps) -> (qs, errors)``, if
    given, refines the rows instead of :func:`newton_rows` (the compiled fast path)."""
    if len(pool) == 0:
        return pool, np.empty(0)
    r, _, _ = pool_rows
    cost = np.sqrt(np.einsum("bi,bi->b", r, r))
    order = np.argsort(cost, kind="stable")
    points = request.target - _unweigh(request, r[order, :3])
    scale = kin.robot.workspace.scale
    # equal cost and equal point sort next to each other: comparing neighbours is enough
    keep = np.ones(len(order), dtype=bool)
    keep[1:] = np.einsum("bi,bi->b", *(2 * [np.diff(points, axis=0)])) > (1e-4 * scale) ** 2
    order = order[keep]
    r_fast, jac_fast, _ = kin.one(stalled.q, request)
    if stalled.stationary:
        own = ~kin.apart(pool[order], stalled.q, jac_fast) & (cost[order] >= stalled.error - kin.ftol)
        order = order[~own]
    order = order[:rows]
    if len(order) == 0:
        return pool[:0], np.empty(0)
    pool, pool_cost = pool[order], cost[order]
    pool_rows = tuple(None if a is None else a[order] for a in pool_rows)
    bar = stalled.error + margin * scale  # the most a row may end at to be evidence
    if steps and refine_rows is not None:
        pool, pool_cost = refine_rows(pool, steps)
        residual = kin.residual(pool, request)
    elif steps:
        pool, pool_cost, _, _, residual = newton_rows(kin, pool, request, steps, deadline, damping, pool_rows, bar)
    else:
        residual = pool_rows[0]
    reached = request.target - _unweigh(request, residual[:, :3])
    apart = kin.apart(pool, stalled.q, jac_fast)
    moved = np.linalg.norm(reached - (request.target - _unweigh(request, r_fast[:3])), axis=1)
    near = (pool_cost < bar) & apart & (moved > 1e-4 * scale)
    found = (pool_cost < stalled.error - kin.ftol) | near
    if not found.any():
        return pool[:0], pool_cost[:0]
    order = np.lexsort((pool_cost, ~found))  # the evidence first, best first: generation 0 refines these
    return pool[order], pool_cost[order]


def _unweigh(request: SolveRequest, r: np.ndarray) -> np.ndarray:
    """Position residuals ``(..., 3)`` without the request's per-axis weights (tool points from them)."""
    return r if request.weights is None else r / request.weights
