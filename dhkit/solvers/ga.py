"""The paper's continuous genetic algorithm (section III-B), vectorised over the population.

One generation, exactly as the paper lists it::

    cost      = |norm(x_t) - norm(x_a)|  (+ penalty for genes outside the limits)       eq. (5)
    select    stochastic universal sampling on fitness = 1 / (cost + eps)
    crossover single-point or uniform, switched with probability 0.5 per mating
    mutation  each gene with probability 0.005 gets a uniform random +-5 % of its joint range
    elitism   the 10 % fittest survive unaltered (also between consecutive targets)
    stop      cost < 0.01, or 100 ms, or ``max_generations``; return the fittest

The time limit is kept inside a generation too: costs are evaluated ``CHUNK_ROWS`` rows at a time
with the clock read in between, and a large population's breeding is followed by a clock read, so a
solve ends within about one chunk's FK of its limit whatever ``population_size`` (itself bounded by
:data:`~dhkit.solvers.base.MAX_ROWS`).

Positions are normalised by the workspace box diagonal (:meth:`Workspace.normalize`), so a cost
of 0.01 is 1 % of the workspace's size on every robot (17 mm on the youBot, 1.3 m on the crane).
A per-axis normalisation would distort distances (a flat SCARA box would weigh z five times more);
one scalar keeps the cost a true, isotropic distance.

The operators are small pure functions in :mod:`dhkit.solvers.operators` (shared with the memetic
solver's evolution), so that each one can be tested alone.

The paper's stop, ``cost < 0.01``, is the default (``step_stop=None``). In velocity mode it hardly
moves the robot: a tick's step (``x_t - x_a``, eq. 7) is far shorter than 1 % of the workspace, so the
seed individual (the actual joints) already has a cost below 0.01 and is returned unchanged. With
``step_stop=f`` the stop is relative to the commanded step instead: the solve ends when the cost is
below ``f`` times the step from the seed's tool point to the target (both normalised), never stricter
than the solver's ``tolerance`` and never looser than ``target_cost``. The step is what the seed
leaves to do, so the same rule applies in position mode (the step between consecutive targets).
In velocity mode the relative stop also asks that the answer be reachable within the step's ``dt`` at the
joint velocity limits (every ``|theta_f - theta_a| <= velocity_limit dt``): the stop and the returned
individual count only those (the seed, no motion, when none is), so the controller never has to scale
down a far answer, which would move the tool off the commanded line (a posture jump). That box (the
joints' reach in ``dt``, within the limits) is then also the search space: individuals outside it are
replaced by uniform draws inside it, each gene mutates with probability ``max(mutation_rate, 1/n)`` by
up to ``LOCAL_MUTATION`` (10 %) of the box, and children are kept in it; a mutation of 5 % of a joint's
range is hundreds of ticks' reach, so without this the stop is met by standing still. Selection,
crossover and elitism are the paper's. On the command line: ``--solver ga:step_stop=0.2``
(``benchmarks/ga_velocity_stop.py --set tune`` chose 0.2 and 10 %; ``--set report`` shows the stops side
by side on other arms, paths and seeds).

Beyond the paper, one fix is on by default (``refresh=True``, turn it off to get the paper's
behaviour): the carried-over population collapses to a tiny spread after each solve (0.1-0.5 %
of the joint range), so a warm start searches worse than a cold one. At each new target a fraction
``immigrant_fraction`` of the non-elite individuals is replaced by fresh random ones and one
individual is set to ``q_seed`` (the previous solution, or the actual joints in velocity mode).
The default fraction is 1: what carries over is then the 10 % elite, which is what the paper's
argument for carrying over is about (consecutive targets are close); the collapsed remainder only
crowds the selection (benchmarks/solvers_quick.py shows both, ``ga`` and ``ga-paper``).
"""

from __future__ import annotations

import numpy as np

from dhkit.errors import InvalidParameterError
from dhkit.solvers.base import (
    MAX_COUNT,
    MAX_ROWS,
    IKResult,
    Solver,
    SolveRequest,
    _replace,
    _vector,
    bounded,
    check_parameters,
    weigh,
)
from dhkit.solvers.operators import elitism, limit_violation, mate, mutate
from dhkit.solvers.zones import penalise

LOCAL_MUTATION = 0.1  # velocity mode with step_stop: mutation size, a fraction of the step's reach box
CHUNK_ROWS = 1024  # costs are evaluated this many rows at a time, the clock read between chunks (~1 ms each)


def rotation_angle_batch(target: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """Angles [rad] ``(N,)`` between a target rotation ``(3, 3)`` and rotations ``(N, 3, 3)``."""
    trace = np.einsum("ij,nij->n", target, rotations)  # trace(target^T R)
    return np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0))


class GASolver(Solver):
    """The paper's GA (section III-B). Every constant is a constructor parameter.

    Parameters (beyond ``tolerance``, ``time_limit`` = 0.1 s, ``seed``, ``orientation_weight``):

    * ``population_size`` = 125 random individuals; genes = joint values within the limits,
      chromosome length = ``robot.n`` (the end-effector sub-chain is not solved here).
    * ``target_cost`` = 0.01: stop when the normalised cost drops below it (1 % of the box diagonal).
    * ``step_stop`` = None (the paper's stop): a fraction in (0, 1]; stop instead when the cost drops
      below ``step_stop`` times the step from the seed's tool point to the target (normalised), bounded
      below by ``tolerance`` and above by ``target_cost`` (see the module docstring; 0.3 is tuned for
      velocity mode).
    * ``penalty`` = 10: an individual with genes outside the limits gets
      ``penalty * (1 + violation in joint ranges)`` added, far above any in-limit cost (<= ~1).
    * ``crossover_switch`` = 0.5: probability of single-point (else uniform) crossover per mating.
    * ``mutation_rate`` = 0.005 per gene; ``mutation_size`` = 0.05 of the joint range (uniform +-).
    * ``elite_fraction`` = 0.1: the fittest 10 % survive unaltered.
    * ``max_generations`` = None (no cap); a cap with a huge ``time_limit`` makes runs reproducible
      independent of the machine's speed.
    * ``refresh`` = True (not in the paper): at each new target, replace ``immigrant_fraction`` = 1.0
      of the non-elite individuals by random ones and put ``q_seed`` in (the elites always carry
      over); False keeps the paper's bare carry-over, to show its population collapse.

    Fitness for selection is ``1 / (cost + 1e-6)``: monotone in the cost and sharp near 0, so
    the fitness-proportionate wheel still discriminates when every cost is small.
    """

    name = "ga"

    def __init__(self, robot, *, population_size: int = 125, target_cost: float = 0.01,
                 penalty: float = 10.0, crossover_switch: float = 0.5, mutation_rate: float = 0.005,
                 mutation_size: float = 0.05, elite_fraction: float = 0.1,
                 max_generations: int | None = None, refresh: bool = True,
                 immigrant_fraction: float = 1.0, time_limit: float = 0.1, step_stop: float | None = None,
                 **common):
        super().__init__(robot, time_limit=time_limit, **common)
        checks = [
            bounded("population_size", population_size, 4, MAX_ROWS,
                    why="each generation evaluates that many configurations"),
            (target_cost >= 0, f"target_cost must be >= 0, got {target_cost}"),
            (penalty > 0, f"penalty must be > 0, got {penalty}"),
            (0 <= crossover_switch <= 1, f"crossover_switch must be in [0, 1], got {crossover_switch}"),
            (0 <= mutation_rate <= 1, f"mutation_rate must be in [0, 1], got {mutation_rate}"),
            (mutation_size >= 0,
             f"mutation_size must be >= 0 (fraction of the joint range), got {mutation_size}"),
            (0 < elite_fraction < 1, f"elite_fraction must be in (0, 1), got {elite_fraction}"),
            bounded("max_generations", max_generations, 0, MAX_COUNT, none_ok=True),
            (0 <= immigrant_fraction <= 1, f"immigrant_fraction must be in [0, 1], got {immigrant_fraction}"),
            (step_stop is None or (isinstance(step_stop, (int, float)) and not isinstance(step_stop, bool)
                                   and 0 < step_stop <= 1),
             f"step_stop must be none (the paper's stop) or a fraction in (0, 1] of the step, got {step_stop!r}"),
        ]
        check_parameters("ga", checks)
        self.population_size = int(population_size)
        self.target_cost = float(target_cost)
        self.penalty = float(penalty)
        self.crossover_switch = float(crossover_switch)
        self.mutation_rate = float(mutation_rate)
        self.mutation_size = float(mutation_size)
        self.elite_count = max(1, int(round(elite_fraction * population_size)))
        self.max_generations = max_generations
        self.refresh = bool(refresh)
        self.immigrant_fraction = float(immigrant_fraction)
        self.step_stop = None if step_stop is None else float(step_stop)
        self.population: np.ndarray | None = None  # (population_size, n), carried between targets
        self.last_generations = 0

    def reset(self) -> None:
        """Forget the carried population and the last solution; re-seed the RNG."""
        super().reset()
        self.population = None

    # ---- cost -----------------------------------------------------------------------------------------
    def cost(self, pop: np.ndarray, request: SolveRequest) -> np.ndarray:
        """Cost ``(N,)`` of rows ``pop`` ``(N, n)``: eq. (5) on normalised positions (+ orientation,
        + penalty); with per-axis ``weights`` the position term is the weighted norm ``|W (x_t - x_a)|``;
        with keep-out zones a penetrating row gets ``penalty * (1 + depth / s)`` added, like a limit."""
        ws = self.robot.workspace
        if request.rotation is None:
            x_a = self.robot.fk_batch(pop)
            cost = np.linalg.norm(weigh(request, ws.normalize(x_a) - ws.normalize(request.target)), axis=1)
        else:
            placements = self.robot.fk_batch_transforms(pop)
            cost = np.linalg.norm(weigh(request, ws.normalize(placements[:, :3, 3]) - ws.normalize(request.target)),
                                  axis=1)
            # orientation_weight is in m/rad: dividing by the same diagonal keeps both terms in one unit
            angle = rotation_angle_batch(request.rotation, placements[:, :3, :3])
            cost = cost + request.orientation_weight * angle / ws.scale
        violation = limit_violation(pop, self.robot.lower, self.robot.upper)
        cost = np.where(violation > 0, cost + self.penalty * (1.0 + violation), cost)
        if self.zone_check:  # keep-out zones: the same penalty, the depth in units of the box diagonal
            cost = penalise(cost, self.zone_check.penetration(pop) / ws.scale, self.penalty)
        return cost

    # ---- population -----------------------------------------------------------------------------------
    def _random(self, k: int) -> np.ndarray:
        return self.rng.uniform(self.robot.lower, self.robot.upper, size=(k, self.robot.n))

    def _local(self, k: int) -> np.ndarray:
        """``k`` rows drawn uniformly in this step's reach box (velocity mode with ``step_stop``)."""
        lo, hi = self._reach_box()
        return self.rng.uniform(lo, hi, size=(k, self.robot.n))

    def _reach_box(self) -> tuple[np.ndarray, np.ndarray]:
        q_actual, reach = self._reach
        return np.maximum(self.robot.lower, q_actual - reach), np.minimum(self.robot.upper, q_actual + reach)

    def _initial_population(self, q_seed: np.ndarray) -> np.ndarray:
        if self._reach is not None:  # velocity mode with step_stop: search this step's reach, not the range
            pop = self._local(self.population_size) if self.population is None else self.population.copy()
            far = ~self._within_reach(pop)
            if far.any():
                pop[far] = self._local(int(far.sum()))
            pop[min(self.elite_count, self.population_size - 1)] = q_seed
            return pop
        if self.population is None:
            return self._random(self.population_size)
        pop = self.population.copy()  # sorted best first by the previous solve
        if self.refresh:
            tail = self.population_size - self.elite_count
            k = int(round(self.immigrant_fraction * tail))
            if k:
                pop[-k:] = self._random(k)
            pop[self.elite_count] = q_seed  # right after the elites, so it never displaces them
        return pop

    def _costs(self, pop: np.ndarray, request: SolveRequest) -> tuple[np.ndarray, bool]:
        """:meth:`cost` in chunks of ``CHUNK_ROWS`` rows, the clock read before each chunk after the
        first: ``(cost (N,), complete)``; rows not evaluated by the deadline cost ``inf`` (never picked).

        This is what keeps the time limit with a large population: one generation's FK is the bulk.
        """
        if len(pop) <= CHUNK_ROWS:
            return self.cost(pop, request), True
        cost = np.full(len(pop), np.inf)
        for start in range(0, len(pop), CHUNK_ROWS):
            if start and request.clock() >= request.deadline:
                return cost, False
            cost[start : start + CHUNK_ROWS] = self.cost(pop[start : start + CHUNK_ROWS], request)
        return cost, True

    # ---- velocity mode with step_stop: the step's reach --------------------------------------------
    _reach: tuple[np.ndarray, np.ndarray] | None = None  # (q_actual (n,), max |q - q_actual| (n,)) while solving

    def _within_reach(self, pop: np.ndarray) -> np.ndarray:
        q_actual, reach = self._reach
        return np.all(np.abs(pop - q_actual) <= reach, axis=1)

    def _reachable_best(self, pop: np.ndarray, cost: np.ndarray) -> float:
        ok = self._within_reach(pop)
        return float(cost[ok].min()) if ok.any() else float("inf")

    def stop_cost(self, request: SolveRequest) -> float:
        """The cost below which this solve stops: ``target_cost`` (the paper's), or with ``step_stop`` that
        fraction of the normalised step from the seed's tool point to the target, within
        ``[tolerance, target_cost]`` (normalised)."""
        if self.step_stop is None:
            return self.target_cost
        ws = self.robot.workspace
        x_seed = self.robot.fk_batch(request.q_seed[None])[0]
        step = float(np.linalg.norm(ws.normalize(request.target) - ws.normalize(x_seed)))
        floor = self.tolerance / ws.scale
        return min(self.target_cost, max(self.step_stop * step, floor))

    def _solve(self, request: SolveRequest) -> tuple[np.ndarray, int, str]:
        lower, upper = self.robot.lower, self.robot.upper
        stop = self.stop_cost(request)
        pop = self._initial_population(request.q_seed)
        cost, _ = self._costs(pop, request)  # the first chunk (the carried elites, the seed) always
        children_count = self.population_size - self.elite_count
        generation = 0
        while True:
            best = float(cost.min()) if self._reach is None else self._reachable_best(pop, cost)
            if best < stop:
                reason = "converged"
                break
            if self.max_generations is not None and generation >= self.max_generations:
                reason = "max_generations"
                break
            if request.clock() >= request.deadline:
                reason = "time_limit"
                break
            elites, elite_cost = elitism(pop, cost, self.elite_count)
            children = mate(pop, cost, children_count, self.rng, self.crossover_switch)
            if self._reach is None:
                children = mutate(children, self.mutation_rate, self.mutation_size, lower, upper, self.rng)
            else:  # the step's reach box is the search space: mutations sized to it, children kept in it
                lo, hi = self._reach_box()
                children = np.clip(mutate(children, max(self.mutation_rate, 1.0 / self.robot.n), LOCAL_MUTATION,
                                          lo, hi, self.rng), lo, hi)
            if len(children) > CHUNK_ROWS and request.clock() >= request.deadline:  # breeding a large one is costly
                reason = "time_limit"
                break
            child_cost, complete = self._costs(children, request)
            pop = np.concatenate([elites, children])
            cost = np.concatenate([elite_cost, child_cost])
            generation += 1
            if not complete:  # the deadline fell inside this generation: its evaluated children count
                reason = "time_limit"
                break
        order = np.argsort(cost, kind="stable")
        pop, cost = pop[order], cost[order]
        self.population = pop
        self.last_generations = generation
        inside = np.all((pop >= lower) & (pop <= upper), axis=1)
        if self.zone_check:  # validity: a penetrating individual never wins over a clear one
            inside &= self.zone_check.penetration(pop) == 0.0
        if self._reach is not None:  # velocity mode with step_stop: only what the joints reach this step
            inside &= self._within_reach(pop)
            if not inside.any():
                return request.q_seed.copy(), generation, reason  # nothing reachable found: no motion
        # the fittest within-limit (and clear) individual; the base class clamps as a last resort
        q = pop[int(np.argmax(inside))] if inside.any() else pop[0]
        return q.copy(), generation, reason

    # ---- eq. (7) and (9) --------------------------------------------------------------------------------
    def velocity(self, q_actual, xdot_target, dt: float, *, rpy=None, orientation_weight=None,
                 time_limit: float | None = None) -> IKResult:
        """Velocity mode: ``x_t = x_a + xdot dt`` (eq. 7), ``thetadot = (theta_f - theta_a) / dt`` (eq. 9).

        The same GA instance and population serve both modes; ``q_actual`` is the seed individual.
        """
        q_actual = self.robot.check_q(q_actual)
        xdot = _vector(xdot_target, 3, "xdot_target")
        if not dt > 0:
            raise InvalidParameterError(f"dt must be > 0 s, got {dt}")
        x_a = self.robot.fk_batch(q_actual[None])[0]
        x_t = x_a + xdot * dt  # eq. (7)
        if self.step_stop is not None:  # the answer must be reachable at the joint speed limits within dt
            self._reach = (q_actual, self.robot.velocity_limit * dt * (1.0 + 1e-9))
        try:
            result = self.position(x_t, q_seed=self.robot.clamp(q_actual), rpy=rpy,
                                   orientation_weight=orientation_weight, time_limit=time_limit)
        finally:
            self._reach = None
        return _replace(result, qdot=(result.q - q_actual) / dt)  # eq. (9)
