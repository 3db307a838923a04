"""Keep-out zones in the memetic solver: the penalised cost and the validity rule of its later stages.

The fast path (numpy or compiled) knows nothing of zones; its answer is checked once
(:meth:`Zoned.depth`, one call of the compiled keep-out core: 20-25 times cheaper than the numpy checks were,
benchmarks/tick.py). A clear answer is returned as it is
(the same answer as without zones); a penetrating one is no answer: the stalled point gets the
penalised cost and the evidence check and the evolution run on :class:`Zoned`, whose costs add
``penalty (1 + depth / s)`` (``penalty`` = :data:`PENALTY` workspace diagonals ``s``) to a penetrating
row and whose penetrating rows never count as reaching the target. At the end a penetrating best gives way
to the best clear row of the final population, or to the seed if that is clear (:meth:`Zoned.fallback`).
"""

from __future__ import annotations

import numpy as np

from dhkit.solvers.base import SolveRequest
from dhkit.solvers.zones import ZoneCheck, best_clear, penalise

PENALTY = 10.0  # [workspace diagonals] added to a penetrating row's cost: far above any clear error in the box


class Zoned:
    """:class:`~dhkit.solvers.memetic.kinematics.Kinematics` with the keep-out zones in its cost; every
    other attribute is the wrapped one's."""

    def __init__(self, kin, zones: ZoneCheck):
        self._kin = kin
        self.zones = zones
        self.scale = zones.scale
        self.penalty = PENALTY * zones.scale

    def __getattr__(self, name):
        return getattr(self._kin, name)

    def depth(self, q: np.ndarray) -> float:
        return self.zones.depth(q)

    def penalised(self, err: float, depth: float) -> float:
        return float(penalise(np.array([err]), np.array([depth / self.scale]), self.penalty)[0])

    def cost(self, qs: np.ndarray, request: SolveRequest) -> np.ndarray:
        """The weighted position (and orientation) error, penalised where a row penetrates a zone."""
        return penalise(self._kin.cost(qs, request), self.zones.penetration(qs) / self.scale, self.penalty)

    def judge(self, qs: np.ndarray, errors: np.ndarray, hits: np.ndarray):
        """Refined rows' ``(penalised errors, hits that are clear)``."""
        depth = self.zones.penetration(qs)
        return penalise(np.asarray(errors, dtype=float), depth / self.scale, self.penalty), hits & (depth == 0.0)

    def fallback(self, q: np.ndarray, request: SolveRequest, population: np.ndarray | None = None) -> np.ndarray:
        """For a penetrating ``q``: the best clear row of ``population`` and the seed, else ``q`` itself."""
        rows = [q[None], request.q_seed[None]] + ([population] if population is not None and len(population) else [])
        qs = np.concatenate(rows)
        depth = self.zones.penetration(qs)
        if not np.any(depth == 0.0):
            return q
        return qs[best_clear(qs, self._kin.cost(qs, request), depth)]
