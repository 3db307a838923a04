"""The genetic operators the GA and the memetic evolution share: selection, crossover, mutation, elitism.

Pure functions (inputs are not modified, randomness only from ``rng``), each testable alone, plus
:func:`mate`, the one breeding step both solvers take: parents by stochastic universal sampling on
``fitness = 1 / (cost + FITNESS_EPS)``, children by the paper's hybrid crossover.
"""

from __future__ import annotations

import numpy as np

from dhkit.errors import InvalidParameterError

FITNESS_EPS = 1e-6  # keeps 1 / cost finite at cost 0; far below the GA's 0.01 stop


def sus_select(fitness: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """Stochastic universal sampling: ``k`` indices drawn in proportion to ``fitness`` ``(N,)`` >= 0.

    One random offset and ``k`` equally spaced pointers on the cumulative fitness wheel: the
    expected count of each individual is ``k f_i / sum f`` and the spread around it is below one.
    """
    fitness = np.asarray(fitness, dtype=float)
    if fitness.ndim != 1 or fitness.size == 0 or np.any(fitness < 0) or not np.all(np.isfinite(fitness)):
        raise InvalidParameterError("fitness must be a non-empty 1-D array of finite values >= 0")
    total = fitness.sum()
    if total <= 0:  # all equally unfit: uniform choice
        fitness, total = np.ones_like(fitness), float(fitness.size)
    step = total / k
    pointers = rng.uniform(0.0, step) + step * np.arange(k)
    idx = np.searchsorted(np.cumsum(fitness), pointers, side="right")
    return np.minimum(idx, fitness.size - 1)


def single_point_crossover(a: np.ndarray, b: np.ndarray,
                           rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Children of parent rows ``a``, ``b`` ``(P, n)``: genes before a random cut from one parent,
    after it from the other."""
    pairs, n = a.shape
    cut = rng.integers(1, n, size=pairs) if n > 1 else np.zeros(pairs, dtype=int)
    from_a = np.arange(n)[None, :] < cut[:, None]
    return np.where(from_a, a, b), np.where(from_a, b, a)


def uniform_crossover(a: np.ndarray, b: np.ndarray,
                      rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Children of ``a``, ``b`` ``(P, n)``: each gene from either parent with probability 1/2."""
    from_a = rng.random(a.shape) < 0.5
    return np.where(from_a, a, b), np.where(from_a, b, a)


def hybrid_crossover(a: np.ndarray, b: np.ndarray, rng: np.random.Generator,
                     switch: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Per mating, single-point crossover with probability ``switch``, else uniform (the paper's hybrid)."""
    s1, s2 = single_point_crossover(a, b, rng)
    u1, u2 = uniform_crossover(a, b, rng)
    single = (rng.random(a.shape[0]) < switch)[:, None]
    return np.where(single, s1, u1), np.where(single, s2, u2)


def mutate(pop: np.ndarray, rate: float, size: float, lower: np.ndarray, upper: np.ndarray,
           rng: np.random.Generator) -> np.ndarray:
    """Each gene, with probability ``rate``, gets a uniform random value in ``+-size * (upper - lower)``.

    No clamping: a gene may leave its limits; the cost's penalty (the paper's mechanism) weeds it out.
    """
    span = np.asarray(upper, dtype=float) - np.asarray(lower, dtype=float)
    hit = rng.random(pop.shape) < rate
    delta = rng.uniform(-size, size, size=pop.shape) * span
    return np.where(hit, pop + delta, pop)


def elitism(pop: np.ndarray, cost: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` lowest-cost rows of ``pop`` (copies, best first) and their costs."""
    order = np.argsort(cost, kind="stable")[:k]
    return pop[order].copy(), cost[order].copy()


def limit_violation(pop: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Sum over genes of the distance outside the limits, in joint ranges ``(N,)`` (0 inside)."""
    span = np.maximum(upper - lower, 1e-12)
    return ((np.maximum(lower - pop, 0.0) + np.maximum(pop - upper, 0.0)) / span).sum(axis=1)


def mate(pop: np.ndarray, cost: np.ndarray, count: int, rng: np.random.Generator,
         switch: float = 0.5) -> np.ndarray:
    """``count`` children ``(count, n)`` of rows ``pop`` ``(N, n)`` with costs ``(N,)``, before mutation.

    ``2 ceil(count / 2)`` parents drawn by :func:`sus_select` on ``1 / (cost + FITNESS_EPS)`` (shuffled,
    so that mates are not neighbours on the wheel), paired first half with second half, crossed by
    :func:`hybrid_crossover` with probability ``switch`` of single-point.
    """
    pairs = (count + 1) // 2
    parents = pop[rng.permutation(sus_select(1.0 / (cost + FITNESS_EPS), 2 * pairs, rng))]
    c1, c2 = hybrid_crossover(parents[:pairs], parents[pairs:], rng, switch)
    return np.concatenate([c1, c2])[:count]
