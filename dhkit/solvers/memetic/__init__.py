"""The memetic solver: a fast Newton/LM path, an archive of basins, an evidence check, an evolution.

The BioIK idea (evolution for the global search, a gradient step for the local one), shaped for a
100-500 Hz loop. Each solve reads top-down in :meth:`MemeticSolver._solve`, one module per stage:

1. :mod:`~dhkit.solvers.memetic.fast_path`: bounded damped Gauss-Newton/Newton from the start. A cold
   start (no previous solution, no ``q_seed``) begins at the archive's optimum nearest to the target;
   a warm seed (the previous solution, or the given ``q_seed``) is one more candidate: whichever of the
   seed and that optimum has its tool point nearer the target goes first, the other if it stalls. A pose target
   (orientation given) that does not converge gets up to ``pose_restarts`` fresh uniform starts within
   the time limit (TRAC-IK's recipe). Most targets end here: ``converged``.
2. :mod:`~dhkit.solvers.memetic.archive` and :mod:`~dhkit.solvers.memetic.evidence`: if it stalls
   away from the target (a limit, an unreachable target), the archive's basin optima around the
   target and the carried elites are checked for evidence of a better basin; without any, the
   stalled point is the answer: ``stationary``.
3. :mod:`~dhkit.solvers.memetic.evolution`: otherwise a small population around the evidence evolves,
   elites refined by the vectorised bounded step (:mod:`~dhkit.solvers.memetic.rows`), the rest bred
   with the GA's operators. The final population is carried over to the next solve.

Limits are kept by construction (an active set and projection onto the box), not by clamping at the
end. Call :meth:`MemeticSolver.prepare` before a control loop (and before timing it): it builds the
archive (0.3-0.7 s), which otherwise happens before the first solve's clock starts.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from dhkit.solvers.base import IKResult, Solver, SolveRequest, bounded, check_parameters
from dhkit.solvers.memetic import archive as _archive_mod
from dhkit.solvers.memetic import keepout as _zones
from dhkit.solvers.memetic.evidence import Stalled, candidates, evidence
from dhkit.solvers.memetic.evolution import Breeding, evolve
from dhkit.solvers.memetic.fast_path import refine, restarts
from dhkit.solvers.memetic.kinematics import Kinematics
from dhkit.solvers.memetic.rows import newton_rows

# Upper bounds of the size parameters: beyond them a solve or the archive would not fit a control
# loop's time or the memory of a small computer. Each error names its bound.
BOUNDS = {
    "population_size": 10_000, "elite_count": 10_000, "lm_steps": 1_000, "fast_iterations": 10_000,
    "archive_size": 2_000_000, "archive_neighbours": 32, "archive_grid": 40, "evidence_steps": 1_000,
    "evidence_rows": 1_000, "stall_generations": 10_000, "max_generations": 1_000_000, "pose_restarts": 100_000,
}
ARCHIVE_MEMORY = 1 << 30  # [bytes] the archive's arrays may not need more
RESTART_BATCH = 8  # pose restarts per compiled call: the deadline is checked between batches
POSE_STARTS = 8  # a pose target's first starts: archive optima and the seed, nearest in full pose first

__all__ = ["BOUNDS", "MemeticSolver"]


def archive_bytes(grid: int, neighbours: int, n: int) -> int:
    """Bytes of the archive's arrays: per cell ``8 K`` rows of ``q``, point, Jacobian and axes."""
    return (grid - 1) ** 3 * 8 * neighbours * (n + 3 + 3 * n + 3 * n) * 8


class MemeticSolver(Solver):
    """Fast path, archive, evidence check, evolution; the final population is carried over.

    Parameters (beyond ``tolerance``, ``orientation_tolerance``, ``time_limit``, ``seed``,
    ``orientation_weight``); the upper bounds are in :data:`BOUNDS`:

    * ``fast_iterations`` = 30 steps from the start first; ``damping`` = 1e-3 (initial ``mu`` of the
      fast path, which starts near its optimum when warm); ``pose_restarts`` = 64 fresh starts at most
      for a pose target that the first start does not reach (within the time limit); ``compiled`` =
      True runs the fast path and the restarts compiled (numba); False: the numpy version.
    * ``archive_size`` = 8000 samples, ``archive_seed`` = 0 (independent of ``seed``: ``reset``
      never changes it), ``archive_grid`` = 10 cells per axis, ``archive_neighbours`` = 4 basins kept
      per cell; built on the first solve (or by :meth:`prepare`), ~0.3-0.7 s.
    * ``evidence_rows`` = 8 candidates, ``evidence_steps`` = 6 steps each (2 before the compiled path; 6
      halved the misses on the tune arms 12-23), ``evidence_margin`` =
      0.0005 of the workspace diagonal (0.9 mm on the youBot, 67 mm on the crane);
      ``candidate_damping`` = 0.03 (initial ``mu`` of the vectorised rows: archive candidates and
      elites start far off, and with 1e-3 their first steps overshoot).
    * ``population_size`` = 16 individuals; ``elite_count`` = 4 refined per generation for up to
      ``lm_steps`` = 10 steps; ``stall_generations`` = 1; ``immigrant_fraction`` = 0.25;
      ``mutation_rate`` = 0.25, ``mutation_size`` = 0.1 (of the joint range), ``crossover_switch`` =
      0.5 (the GA's operators); ``max_generations`` = None.
    """

    name = "memetic"

    def __init__(self, robot, *, population_size: int = 16, elite_count: int = 4, lm_steps: int = 10,
                 fast_iterations: int = 30, archive_size: int = 8000, archive_seed: int = 0,
                 archive_neighbours: int = 4, archive_grid: int = 10, evidence_steps: int = 6,
                 evidence_rows: int = 8, immigrant_fraction: float = 0.25,
                 evidence_margin: float = 0.0005, stall_generations: int = 1, mutation_rate: float = 0.25,
                 mutation_size: float = 0.1, crossover_switch: float = 0.5,
                 max_generations: int | None = None, damping: float = 1e-3, candidate_damping: float = 0.03,
                 pose_restarts: int = 64, compiled: bool = True, **common):
        super().__init__(robot, **common)
        sizes = dict(population_size=population_size, elite_count=elite_count, lm_steps=lm_steps,
                     fast_iterations=fast_iterations, archive_size=archive_size,
                     archive_neighbours=archive_neighbours, archive_grid=archive_grid,
                     evidence_steps=evidence_steps, evidence_rows=evidence_rows,
                     stall_generations=stall_generations, pose_restarts=pose_restarts,
                     **({} if max_generations is None else {"max_generations": max_generations}))
        lows = dict(population_size=2, elite_count=1, lm_steps=1, fast_iterations=0, archive_size=0,
                    archive_neighbours=0, archive_grid=2, evidence_steps=0, evidence_rows=1, stall_generations=1,
                    pose_restarts=0, max_generations=0)
        checks = [bounded(key, value, lows[key], BOUNDS[key]) for key, value in sizes.items()]
        check_parameters("memetic", checks)  # whole numbers within bounds before any size is computed with
        checks = [
            (elite_count <= population_size,
             f"elite_count must be in [1, population_size={population_size}], got {elite_count}"),
            (archive_bytes(archive_grid, archive_neighbours, robot.n) <= ARCHIVE_MEMORY,
             f"archive_grid={archive_grid} with archive_neighbours={archive_neighbours} needs "
             f"{archive_bytes(archive_grid, archive_neighbours, robot.n) / 2**20:.0f} MiB, more than the bound of "
             f"{ARCHIVE_MEMORY / 2**20:.0f} MiB"),
            (0 <= immigrant_fraction <= 1, f"immigrant_fraction must be in [0, 1], got {immigrant_fraction}"),
            (evidence_margin >= 0, f"evidence_margin must be >= 0, got {evidence_margin}"),
            (0 <= mutation_rate <= 1, f"mutation_rate must be in [0, 1], got {mutation_rate}"),
            (mutation_size >= 0, f"mutation_size must be >= 0, got {mutation_size}"),
            (0 <= crossover_switch <= 1, f"crossover_switch must be in [0, 1], got {crossover_switch}"),
            (damping > 0, f"damping must be > 0, got {damping}"),
            (candidate_damping > 0, f"candidate_damping must be > 0, got {candidate_damping}"),
        ]
        check_parameters("memetic", checks)
        self.population_size = int(population_size)
        self.elite_count = int(elite_count)
        self.lm_steps = int(lm_steps)
        self.fast_iterations = int(fast_iterations)
        self.archive_size = int(archive_size)
        self.archive_seed = int(archive_seed)
        self.archive_neighbours = int(archive_neighbours)
        self.archive_grid = int(archive_grid)
        self.evidence_steps = int(evidence_steps)
        self.evidence_rows = int(evidence_rows)
        self.immigrant_fraction = float(immigrant_fraction)
        self.evidence_margin = float(evidence_margin)
        self.stall_generations = int(stall_generations)
        self.mutation_rate = float(mutation_rate)
        self.mutation_size = float(mutation_size)
        self.crossover_switch = float(crossover_switch)
        self.max_generations = max_generations
        self.damping = float(damping)
        self.candidate_damping = float(candidate_damping)
        self.pose_restarts = int(pose_restarts)
        self.compiled = bool(compiled)
        self._warmed = False
        self.population: np.ndarray | None = None  # (<= population_size, n), best first
        self.kin = Kinematics(robot, self.tolerance, self.orientation_tolerance)
        self._breeding = Breeding(self.population_size, self.elite_count, self.lm_steps, self.stall_generations,
                                  self.max_generations, self.immigrant_fraction, self.mutation_rate,
                                  self.mutation_size, self.crossover_switch, self.candidate_damping)
        self._cold = False  # set by position() for the duration of a cold solve

    @property
    def _uses_archive(self) -> bool:
        return bool(self.archive_size and self.archive_neighbours)

    def reset(self) -> None:
        """Forget the carried population and the last solution; re-seed the RNG (the archive stays)."""
        super().reset()
        self.population = None

    def prepare(self) -> None:
        """Build the archive and compile the fast path now rather than before the first solve."""
        if self._uses_archive:
            self._archive  # noqa: B018 - the cached property is the work
        if self._compiled is not None and not self._warmed:  # compile (or load from numba's cache) now
            home = self.robot.clamp(self.robot.home)
            request = SolveRequest(self.robot.position(home), home, np.inf, np.eye(3), 1.0)
            self._compiled.refine(home, request, 1, self.damping)
            self._compiled.refine_many(home[None], request, 1, self.damping, True)
            if self._uses_archive:  # and the pose start (the archive's cells, their tool rotations)
                self._pose_starts(request)
            self._warmed = True

    @cached_property
    def _archive(self) -> _archive_mod.Archive:
        return _archive_mod.build(self.kin, self.archive_size, self.archive_seed, self.archive_grid,
                                  self.archive_neighbours, self.damping)

    def _cell(self, target: np.ndarray):
        if not self._uses_archive:
            return _archive_mod.empty_cell(self.robot.n)
        return self._archive.cell(self.robot.workspace, target)

    # ---- the solve -----------------------------------------------------------------------------------------
    def position(self, x_target, *, q_seed=None, **options) -> IKResult:
        """:meth:`Solver.position`; a cold start (no previous solution, no ``q_seed``) begins at the
        archive's basin optimum nearest to the target instead of the robot's home.

        The first call builds the archive (0.3-0.7 s, once per solver) *before* its clock starts, so
        that the solve still gets its whole ``time_limit``; call :meth:`prepare` to pay that up front.
        """
        self.prepare()
        self._cold = q_seed is None and self._last_q is None
        try:
            return super().position(x_target, q_seed=q_seed, **options)
        finally:
            self._cold = False

    def _starts(self, request: SolveRequest) -> tuple[np.ndarray, np.ndarray | None]:
        """The fast path's first start and its alternative (None: there is none).

        Cold: the archive's optimum nearest to the target, alone. Warm: the seed is one candidate beside
        the cold start, not a replacement: whichever of the two has its tool point nearer the target goes
        first, the other is tried if that one does not reach the goal. So a seed that is no better than
        the cold start costs nothing, and a near one (a path, a control loop) is used at once."""
        if not self._uses_archive:
            return request.q_seed, None
        q_archive, d_archive = self._archive.nearest(self.robot.workspace, request.target)
        if self._cold:
            return q_archive, None
        d_seed = float(np.linalg.norm(self.robot.position(request.q_seed) - request.target))
        if d_seed <= d_archive:
            return request.q_seed, q_archive
        return q_archive, request.q_seed

    def _pose_starts(self, request: SolveRequest):
        """A pose target's first starts, in one compiled call: the archive cell's optima and the seed
        (when warm), nearest in full pose (position and orientation) first, up to ``POSE_STARTS`` of
        them, until one reaches the goal: ``(q, error, stationary, iterations, reached)``."""
        return self._compiled.pose_solve(self._archive, self.robot.workspace, request.q_seed, not self._cold, request,
                                         self.fast_iterations, self.damping, POSE_STARTS)

    @cached_property
    def _compiled(self):
        """The compiled fast path (:mod:`~dhkit.solvers.memetic.compiled`), or None with ``compiled=False``."""
        if not self.compiled:
            return None
        from dhkit.solvers.memetic.compiled import Compiled

        return Compiled(self.kin)

    def _refine(self, q0: np.ndarray, request: SolveRequest):
        """The fast path from ``q0``: ``(q, error, stationary, iterations, reached)``."""
        if self._compiled is not None:
            return self._compiled.refine(q0, request, self.fast_iterations, self.damping)
        q, err, stat, it = refine(self.kin, q0, request, self.fast_iterations, request.deadline, self.damping)
        return q, err, stat, it, self.kin.reached(self.kin.one(q, request)[0], request)

    def _restarts(self, request: SolveRequest, q, err, stat):
        """Up to ``pose_restarts`` uniform starts for a pose target, in batches, until one reaches it or
        the deadline: ``(q, error, stationary, iterations, reached)`` of the best."""
        if self._compiled is None:
            (q, err, stat), spent, _ = restarts(self.kin, request, (q, err, stat), self.pose_restarts,
                                                self.fast_iterations, self.damping, self.rng, request.deadline)
            return q, err, stat, spent, self.kin.reached(self.kin.one(q, request)[0], request)
        robot, made, spent = self.robot, 0, 0
        while made < self.pose_restarts and request.clock() < request.deadline:
            batch = min(RESTART_BATCH, self.pose_restarts - made)
            starts = self.rng.uniform(robot.lower, robot.upper, size=(batch, robot.n))
            qs, errors, stats, its, hits, done = self._compiled.refine_many(starts, request, self.fast_iterations,
                                                                            self.damping, True)
            made, spent = made + done, spent + its
            if hits[:done].any():
                i = int(np.flatnonzero(hits[:done])[0])
                return qs[i], float(errors[i]), bool(stats[i]), spent, True
            i = int(np.argmin(errors[:done]))
            if errors[i] < err:
                q, err, stat = qs[i], float(errors[i]), bool(stats[i])
        return q, err, stat, spent, False

    def _rows_refiner(self, request: SolveRequest, with_hits: bool, zoned=None):
        """``refine_rows(qs, steps)`` on the compiled path for the evidence check and the evolution, or
        None (then they use the vectorised numpy step). With keep-out zones (``zoned``) always a refiner
        (compiled or numpy) whose costs are penalised and whose penetrating rows are no hits."""
        if self._compiled is None and zoned is None:
            return None

        def refine_rows(qs, steps):
            if self._compiled is not None:
                out, errors, _, _, hits, _ = self._compiled.refine_many(qs, request, steps, self.candidate_damping,
                                                                        False)
            else:
                out, errors, _, _, r = newton_rows(self.kin, qs, request, steps, request.deadline,
                                                   self.candidate_damping)
                hits = self.kin.reached_rows(r, request)
            if zoned is not None:  # clear starts take the projected step instead: they end clear
                start_clear = self.zone_check.penetration(qs) == 0.0
                for i in np.flatnonzero(start_clear):
                    out[i], errors[i], _, _ = refine(self.kin, qs[i], request, steps, request.deadline,
                                                     self.candidate_damping, zones=self.zone_check)
                    hits[i] = self.kin.reached(self.kin.one(out[i], request)[0], request)
                errors, hits = zoned.judge(out, errors, hits)
            return (out, errors, hits) if with_hits else (out, errors)

        return refine_rows

    def _solve(self, request: SolveRequest) -> tuple[np.ndarray, int, str]:
        kin, deadline = self.kin, request.deadline
        # 1. fast path: the nearer (to the target) of the seed and the archive optimum first, the other if that
        # stalls; a pose target: the nearest few in full pose, in one compiled call
        other = None
        if request.rotation is not None and self._compiled is not None and self._uses_archive:
            q, err, stat, iterations, hit = self._pose_starts(request)
        else:
            start, other = self._starts(request)
            q, err, stat, iterations, hit = self._refine(start, request)
        if not hit and other is not None:
            q_s, err_s, stat_s, it_s, hit = self._refine(other, request)
            iterations += it_s
            if hit or err_s < err:
                q, err, stat = q_s, err_s, stat_s
        if not hit and request.rotation is not None:
            q, err, stat, spent, hit = self._restarts(request, q, err, stat)
            iterations += spent
        zoned = _zones.Zoned(kin, self.zone_check) if self.zone_check else None
        depth = zoned.depth(q) if zoned else 0.0  # keep-out zones: a penetrating answer is no answer
        zone_stage = bool(depth)  # the fast path ran into a zone: the later stages keep out of them
        if depth and zoned.depth(request.q_seed) == 0.0:  # the projected fast path from the (clear) seed
            q, err, stat, it_z = refine(kin, request.q_seed, request, self.fast_iterations, deadline, self.damping,
                                        zones=self.zone_check)
            iterations += it_z
            hit, depth = kin.reached(kin.one(q, request)[0], request), 0.0
        if hit and depth == 0.0:
            self._carry(q[None], np.array([err]))
            return q, iterations, "converged"
        if request.clock() >= deadline:
            self._carry(q[None], np.array([err]))
            return (zoned.fallback(q, request) if depth else q), iterations, "time_limit"
        # 2. evidence of a better basin: the archive's optima around the target and the carried elites
        stalled = Stalled(q, err if not depth else zoned.penalised(err, depth), stat)
        elites = None if self.population is None else self.population[: self.elite_count]
        pool, pool_rows = candidates(kin, request, self._cell(request.target), elites)
        pool, pool_cost = evidence(kin, request, stalled, pool, pool_rows, rows=self.evidence_rows,
                                   steps=self.evidence_steps, margin=self.evidence_margin,
                                   damping=self.candidate_damping, deadline=deadline,
                                   refine_rows=self._rows_refiner(request, with_hits=False, zoned=zoned))
        if len(pool) == 0 and stat and not zone_stage:
            self._carry(q[None], np.array([err]))
            return q, iterations, "stationary"
        # 3. evolution (with zones: the penalised cost, and a penetrating row never wins over a clear one)
        q, generations, reason, population, cost = evolve(zoned or kin, request, stalled, pool, pool_cost,
                                                          self._breeding, self.rng,
                                                          self._rows_refiner(request, with_hits=True, zoned=zoned))
        self._carry(population, cost)
        if zoned:
            if zoned.depth(q) > 0.0:
                q = zoned.fallback(q, request, population)
            if zone_stage and reason != "converged" and zoned.depth(q) == 0.0:  # polish the clear best, projected
                q, _, _, it_p = refine(kin, q, request, self.fast_iterations, deadline, self.damping,
                                       zones=self.zone_check)
                iterations += it_p
        return q, iterations + generations, reason

    def _carry(self, pop: np.ndarray, cost: np.ndarray) -> None:
        """Keep the population (best first) for the next target; a fast-path solve refreshes its head."""
        if len(pop) >= self.population_size or self.population is None:
            self.population = pop[: self.population_size].copy()
            return
        rest = self.population[: self.population_size - len(pop)]
        self.population = np.concatenate([pop, rest])
