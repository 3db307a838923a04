"""Keep-out zones on the solvers' side: what every solver shares to keep its answers out of the zones.

The zones are the robot file's ``<keepout>`` elements (:attr:`Robot.keepout`,
:mod:`dhkit.model.geometry`); a configuration *penetrates* when a capsule of the arm's D-H stick figure
enters a zone (:meth:`KeepOut.penetration_batch`, the summed depth [m]). The solvers see the arm's joints
only, so a zone that applies to the hook alone (``applies="hook"``) is the controller's to keep, not theirs.

How each solver uses this (see docs/solvers.md, Keep-out zones):

* ``ga``: the penetration is added to the cost like the limit penalty (``penalty * (1 + depth / s)``) and
  a penetrating individual is never returned while a clear one exists (validity);
* ``memetic``: when the fast path's answer penetrates, the evidence and the evolution run with the same
  penalised cost and validity rule (:func:`penalise`, :func:`best_clear`);
* ``dls``, ``placo``: first the plain solve, whose answer is kept if clear (:func:`clear_first`); else
  again with a projection step: a step that enters a zone is searched back along itself to a clear point
  (:meth:`ZoneCheck.back_off`), otherwise refused like a step that does not descend; restarts start from
  clear configurations only (:meth:`ZoneCheck.clear_samples`).

A solver's answer is inside a zone only when it found no clear configuration; the result says so
(``IKResult.zones_hit``, ``penetration``, ``success`` False), it never raises.
"""

from __future__ import annotations

import numpy as np

BACK_OFF_STEPS = 5  # a step into a zone is halved this many times at most to find a clear point
SAMPLE_TRIES = 64  # rejection sampling of clear configurations: at most this many draws per one wanted


class ZoneCheck:
    """The zones a solver keeps out of: falsy (and every check free) when the robot has none or
    ``enabled`` is False."""

    def __init__(self, robot, enabled: bool = True):
        keepout = getattr(robot, "keepout", None)
        self.keepout = keepout if (enabled and keepout) else None
        self._all = keepout or None  # what report() checks whether or not the solver keeps out of the zones
        self.robot = robot
        self.scale = float(robot.workspace.scale)
        self.checks = 0  # configurations checked since construction (for the benchmarks)
        self._clear: np.ndarray | None = None  # the last configuration depth() found clear

    def __bool__(self) -> bool:
        return self.keepout is not None

    def penetration(self, qs) -> np.ndarray:
        """``(N,)`` [m] >= 0 for rows ``qs`` ``(N, n)`` (or ``(n,)``): 0 where clear, zeros without zones."""
        qs = np.atleast_2d(np.asarray(qs, dtype=float))
        if self.keepout is None or len(qs) == 0:
            return np.zeros(len(qs))
        self.checks += len(qs)
        return self.keepout.penetration_batch(qs)

    def depth(self, q) -> float:
        """The penetration [m] of one configuration ``(n,)``."""
        d = float(self.penetration(q)[0])
        self._clear = np.array(q, dtype=float) if d == 0.0 else None  # hits(q) of the same q is then ()
        return d

    def hits(self, q) -> tuple[str, ...]:
        """The names of the zones configuration ``q`` penetrates."""
        if self.keepout is None:
            return ()
        # a solver's answer was checked with depth() just before: clear there is clear here (both at
        # margin 0), without building the capsules again (a third of the keep-out time per tick at 500 Hz)
        if self._clear is not None and np.array_equal(self._clear, q):
            return ()
        return self.keepout.hits(q)

    def report(self, q) -> tuple[str, ...]:
        """The zones ``q`` penetrates, also when this check is disabled (``zones=False``): for the result."""
        return () if self._all is None else self._all.hits(q)

    def report_depth(self, q) -> float:
        """The penetration [m] of ``q`` into the robot's zones, enabled or not."""
        if self._all is None:
            return 0.0
        return float(self._all.penetration_batch(np.atleast_2d(np.asarray(q, dtype=float)))[0])

    def back_off(self, q_from: np.ndarray, q_to: np.ndarray) -> np.ndarray | None:
        """The projection step: ``q_to`` if clear, else the first clear point of ``q_from + 2^-k (q_to -
        q_from)``, ``k = 1 ..`` :data:`BACK_OFF_STEPS`, or None (then the step is refused)."""
        if self.depth(q_to) == 0.0:
            return q_to
        step = q_to - q_from
        for k in range(1, BACK_OFF_STEPS + 1):
            trial = q_from + step * 0.5 ** k
            if self.depth(trial) == 0.0:
                return trial
        return None

    def clear_samples(self, rng: np.random.Generator, count: int, lower, upper) -> np.ndarray:
        """Up to ``count`` uniform configurations ``(k, n)`` that are clear (fewer if the zones fill most of
        the joint box), drawn from ``rng``."""
        n = len(lower)
        if count <= 0:
            return np.empty((0, n))
        out = []
        for _ in range(SAMPLE_TRIES):
            qs = rng.uniform(lower, upper, size=(max(count, 8), n))
            out.append(qs[self.penetration(qs) == 0.0])
            if sum(len(o) for o in out) >= count:
                break
        return np.concatenate(out)[:count]


def clear_first(solver, request, solve):
    """Run ``solve(request) -> (q, iterations, reason)`` without the zones first: a clear answer is
    returned as it is (the same answer as without zones, for one check); a penetrating one is solved
    again with the zones (the projection step, clear restarts) in the time left."""
    zones = solver.zone_check
    if not zones:
        return solve(request)
    solver.zone_check = ZoneCheck(solver.robot, enabled=False)
    try:
        q, iterations, reason = solve(request)
    finally:
        solver.zone_check = zones
    if zones.depth(solver.robot.clamp(np.asarray(q, dtype=float))) == 0.0:
        return q, iterations, reason
    q_z, iterations_z, reason_z = solve(request)
    return q_z, iterations + iterations_z, reason_z


def penalise(cost: np.ndarray, depth: np.ndarray, penalty: float) -> np.ndarray:
    """``cost`` where clear, ``cost + penalty * (1 + depth)`` where penetrating (``depth`` in the cost's unit)."""
    return np.where(depth > 0.0, cost + penalty * (1.0 + depth), cost)


def best_clear(qs: np.ndarray, cost: np.ndarray, depth: np.ndarray) -> int:
    """Index of the lowest-cost clear row, or of the least penetrating row when none is clear: a penetrating
    row never wins over a clear one."""
    clear = depth == 0.0
    if clear.any():
        return int(np.flatnonzero(clear)[np.argmin(cost[clear])])
    return int(np.argmin(depth))
