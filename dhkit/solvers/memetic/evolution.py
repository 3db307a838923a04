"""Stage 3, the evolution: a small population around the evidence, elites refined, the rest bred.

The population (the stalled point, the evidence, random immigrants) evolves: generation 0 refines
the evidence, later ones the ``elite_count`` best with distinct costs, each for up to ``lm_steps``
bounded steps (:func:`~dhkit.solvers.memetic.rows.newton_rows`); the others are bred with the GA's
operators (:mod:`dhkit.solvers.operators`: stochastic universal sampling, hybrid crossover, mutation)
projected onto the limits, plus immigrants. Stops when the best is within the goal (``converged``),
after ``stall_generations`` without gain (``stationary``), at ``max_generations``, or at the deadline
(``time_limit``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dhkit.solvers.base import SolveRequest
from dhkit.solvers.memetic.evidence import Stalled
from dhkit.solvers.memetic.kinematics import Kinematics
from dhkit.solvers.memetic.rows import newton_rows
from dhkit.solvers.operators import mate, mutate


@dataclass(frozen=True)
class Breeding:
    """The evolution's settings (the memetic solver's parameters of the same names)."""

    population_size: int
    elite_count: int
    lm_steps: int
    stall_generations: int
    max_generations: int | None
    immigrant_fraction: float
    mutation_rate: float
    mutation_size: float
    crossover_switch: float
    damping: float


def distinct_best(cost: np.ndarray, count: int, ftol: float) -> np.ndarray:
    """Indices of up to ``count`` lowest-cost rows with distinct costs: rows that refined to the same
    optimum (or differ only in a joint that does not move the tool) count once."""
    order = np.argsort(cost, kind="stable")
    keep = np.concatenate([[True], np.diff(cost[order]) > ftol])
    return order[keep][:count]


def evolve(kin: Kinematics, request: SolveRequest, stalled: Stalled, pool: np.ndarray, pool_cost: np.ndarray,
           settings: Breeding, rng: np.random.Generator, refine_rows=None):
    """``(best q, generations, reason, final population best first, its costs)``.

    ``refine_rows(qs, steps) -> (qs, errors, reached)``, if given, refines the elites instead of
    :func:`newton_rows` (the compiled fast path)."""
    robot = kin.robot
    lower, upper, n = robot.lower, robot.upper, robot.n
    size = settings.population_size
    pop = np.concatenate([stalled.q[None], pool])[:size]
    cost = np.concatenate([[stalled.error], pool_cost])[:size]
    if len(pop) < size:
        extra = rng.uniform(lower, upper, size=(size - len(pop), n))
        pop, cost = np.concatenate([pop, extra]), np.concatenate([cost, kin.cost(extra, request)])
    done = np.zeros(size, dtype=bool)  # refined to a KKT point, or dropped as hopeless
    done[0] = stalled.stationary
    # the fast path's point is known: a generation that does not beat it counts as no gain
    best_err, best_q = float(stalled.error), stalled.q.copy()
    no_gain, generation, reason = 0, 0, "stationary"
    while True:
        if generation == 0:  # the fast path's point and the candidates with evidence, in order
            elites = np.arange(min(settings.elite_count, len(pop)))
        else:
            elites = distinct_best(cost, settings.elite_count, kin.ftol)
        todo = elites[~done[elites]]
        if len(todo):
            if refine_rows is not None:
                q_e, err_e, hit = refine_rows(pop[todo], settings.lm_steps)
            else:
                q_e, err_e, _, _, r_e = newton_rows(kin, pop[todo], request, settings.lm_steps, request.deadline,
                                                    settings.damping)
                hit = kin.reached_rows(r_e, request)
            pop[todo], cost[todo] = q_e, err_e
            done[todo] = True  # stationary, hopeless or out of steps: not refined again
            if hit.any():
                best_q, best_err = q_e[int(np.flatnonzero(hit)[0])].copy(), 0.0
                generation += 1
                reason = "converged"
                break
        generation += 1
        i = int(np.argmin(cost))
        if cost[i] < best_err - kin.ftol:
            best_err, best_q, no_gain = float(cost[i]), pop[i].copy(), 0
        else:
            no_gain += 1
        if best_err <= kin.goal and (request.rotation is None or kin.orientation_goal is None):
            reason = "converged"
            break
        if no_gain >= settings.stall_generations:
            reason = "stationary"
            break
        if settings.max_generations is not None and generation >= settings.max_generations:
            reason = "max_generations"
            break
        if request.clock() >= request.deadline:
            reason = "time_limit"
            break
        pop, cost, done = _breed(kin, request, pop, cost, done, elites, settings, rng)
    order = np.argsort(cost, kind="stable")
    i = int(order[0])
    if cost[i] < best_err:
        best_q = pop[i].copy()
    return best_q, generation, reason, pop[order], cost[order]


def _breed(kin, request, pop, cost, done, elites, settings: Breeding, rng):
    """The next generation: the elites kept, the rest bred with the GA's operators plus immigrants."""
    lower, upper, n = kin.robot.lower, kin.robot.upper, kin.robot.n
    rest = settings.population_size - len(elites)
    children = mutate(mate(pop, cost, rest, rng, settings.crossover_switch), settings.mutation_rate,
                      settings.mutation_size, lower, upper, rng)
    k = int(round(settings.immigrant_fraction * rest))
    if k:
        children[-k:] = rng.uniform(lower, upper, size=(k, n))
    children = np.clip(children, lower, upper)
    return (np.concatenate([pop[elites], children]), np.concatenate([cost[elites], kin.cost(children, request)]),
            np.concatenate([done[elites], np.zeros(rest, dtype=bool)]))
