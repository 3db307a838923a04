"""The paper's GA: its operators one by one, then the solver (limits, determinism, eq. 9, carry-over)."""

from __future__ import annotations

import numpy as np
import pytest

import dhkit
from dhkit.errors import InvalidParameterError
from dhkit.solvers.base import SolveRequest, make_solver
from dhkit.solvers.ga import GASolver
from dhkit.solvers.operators import (
    elitism,
    hybrid_crossover,
    mutate,
    single_point_crossover,
    sus_select,
    uniform_crossover,
)

ROBOTS = ["knuckle", "scara", "youbot"]


@pytest.fixture(scope="module")
def robots():
    return {name: dhkit.load_robot(name) for name in ROBOTS}


# ---- operators -----------------------------------------------------------------------------------
def test_sus_picks_in_proportion_to_fitness():
    rng = np.random.default_rng(0)
    fitness = np.array([1.0, 2.0, 3.0, 4.0, 0.0])
    counts = np.zeros(5)
    for _ in range(400):
        counts += np.bincount(sus_select(fitness, 50, rng), minlength=5)
    share = counts / counts.sum()
    np.testing.assert_allclose(share, fitness / fitness.sum(), atol=0.01)
    assert counts[-1] == 0  # zero fitness is never picked


def test_sus_has_minimal_spread():
    # the defining property of SUS: each count is within one of its expectation in every single draw
    rng = np.random.default_rng(1)
    fitness = rng.random(30)
    for _ in range(50):
        counts = np.bincount(sus_select(fitness, 100, rng), minlength=30)
        assert np.all(np.abs(counts - 100 * fitness / fitness.sum()) < 1.0 + 1e-9)


def test_sus_rejects_negative_fitness():
    with pytest.raises(InvalidParameterError):
        sus_select(np.array([1.0, -1.0]), 2, np.random.default_rng(0))


@pytest.mark.parametrize("crossover", [single_point_crossover, uniform_crossover, hybrid_crossover])
def test_crossover_children_take_each_gene_from_a_parent(crossover):
    rng = np.random.default_rng(2)
    a, b = rng.random((200, 6)), rng.random((200, 6)) + 10.0  # disjoint values: the origin is visible
    c1, c2 = crossover(a, b, rng)
    assert np.all((c1 == a) | (c1 == b)) and np.all((c2 == a) | (c2 == b))
    assert np.all(np.where(c1 == a, c2 == b, c2 == a))  # the two children are complementary
    assert np.any(c1 == a) and np.any(c1 == b)


def test_single_point_crossover_is_one_cut():
    rng = np.random.default_rng(3)
    a, b = np.zeros((500, 5)), np.ones((500, 5))
    c1, _ = single_point_crossover(a, b, rng)
    # a prefix from a, then the rest from b: the gene sequence is non-decreasing with one switch
    assert np.all(np.diff(c1, axis=1) >= 0)
    assert np.all(c1[:, 0] == 0) and np.all(c1[:, -1] == 1)
    assert set(np.unique(c1.sum(axis=1))) == {1.0, 2.0, 3.0, 4.0}


def test_hybrid_crossover_uses_both_kinds():
    rng = np.random.default_rng(4)
    a, b = np.zeros((2000, 6)), np.ones((2000, 6))
    c1, _ = hybrid_crossover(a, b, rng, switch=0.5)
    one_cut = np.all(np.diff(c1, axis=1) >= 0, axis=1) & (c1[:, 0] == 0) & (c1[:, -1] == 1)
    # single-point children always look like one cut; uniform ones rarely do (about 5/64 of them)
    assert 0.45 < one_cut.mean() < 0.6


def test_mutation_rate_and_size():
    rng = np.random.default_rng(5)
    lower, upper = np.array([-1.0, 0.0, -3.0]), np.array([1.0, 0.5, 3.0])
    pop = rng.uniform(lower, upper, size=(40000, 3))
    before = pop.copy()
    out = mutate(pop, 0.05, 0.05, lower, upper, rng)
    changed = out != pop
    assert abs(changed.mean() - 0.05) < 0.003
    delta = np.abs(out - pop) / (upper - lower)
    assert delta.max() <= 0.05 + 1e-12
    assert abs(delta[changed].mean() - 0.025) < 0.002  # uniform in +-5 %: mean |delta| is 2.5 %
    np.testing.assert_array_equal(pop, before)  # pure: the input is untouched


def test_mutation_can_leave_the_limits():
    rng = np.random.default_rng(6)
    pop = np.full((1000, 2), 1.0)
    out = mutate(pop, 1.0, 0.05, np.zeros(2), np.ones(2), rng)
    assert np.any(out > 1.0)  # no clamp: the penalty, not the operator, handles limits


def test_elitism_keeps_the_best_unchanged():
    rng = np.random.default_rng(7)
    pop, cost = rng.random((20, 4)), rng.random(20)
    elites, elite_cost = elitism(pop, cost, 3)
    order = np.argsort(cost)[:3]
    np.testing.assert_array_equal(elites, pop[order])
    np.testing.assert_array_equal(elite_cost, cost[order])
    elites[0, 0] = -1.0
    assert pop[order[0], 0] != -1.0  # copies


# ---- the solver ------------------------------------------------------------------------------------
def test_cost_normalised_and_penalised(robots):
    robot = robots["youbot"]
    ga = GASolver(robot, seed=0)
    target = robot.fk_batch(robot.home[None])[0]
    request = SolveRequest(target, robot.home, np.inf)
    q = np.stack([robot.home, robot.home, robot.home])
    q[1, 1] += 0.2
    q[2, 0] = robot.upper[0] + 0.1  # outside the limits
    cost = ga.cost(q, request)
    assert cost[0] == pytest.approx(0.0, abs=1e-12)
    moved = np.linalg.norm(robot.fk_batch(q[1:2])[0] - target)
    assert cost[1] == pytest.approx(moved / robot.workspace.scale)
    assert cost[2] > ga.penalty


def test_orientation_adds_to_the_cost(robots):
    robot = robots["youbot"]
    ga = GASolver(robot, seed=0)
    placement = robot.fk_batch_transforms(robot.home[None])[0]
    q = robot.home[None]
    flipped = placement[:3, :3] @ np.diag([1.0, -1.0, -1.0])  # 180 deg about the tool x axis
    same = ga.cost(q, SolveRequest(placement[:3, 3], robot.home, np.inf, placement[:3, :3], 0.5))
    other = ga.cost(q, SolveRequest(placement[:3, 3], robot.home, np.inf, flipped, 0.5))
    assert same[0] == pytest.approx(0.0, abs=1e-6)
    assert other[0] == pytest.approx(0.5 * np.pi / robot.workspace.scale, rel=1e-6)


@pytest.mark.parametrize("name", ROBOTS)
def test_reaches_the_paper_cost_on_a_reachable_target(robots, name):
    robot = robots[name]
    rng = np.random.default_rng(8)
    ga = make_solver("ga", robot, seed=3, time_limit=100.0, max_generations=400)
    target = robot.fk_batch(rng.uniform(robot.lower, robot.upper, size=(1, robot.n)))[0]
    res = ga.position(target)
    assert res.reason == "converged"
    assert res.error / robot.workspace.scale < ga.target_cost
    assert robot.within_limits(res.q, tol=0.0)


@pytest.mark.parametrize("name", ROBOTS)
def test_returned_q_is_within_limits_even_with_wild_mutation(robots, name):
    robot = robots[name]
    ga = GASolver(robot, seed=1, mutation_rate=0.5, mutation_size=0.5, max_generations=15, time_limit=100.0)
    far = robot.workspace.upper + robot.workspace.extent  # unreachable
    for target in (far, robot.workspace.center):
        res = ga.position(target)
        assert robot.within_limits(res.q, tol=0.0)
        assert res.success == (res.error <= res.tolerance)


def test_seeded_runs_are_identical(robots):
    robot = robots["youbot"]
    targets = robot.workspace.grid(3)[[4, 13, 22]]

    def run():
        ga = make_solver("ga", robot, seed=42, time_limit=1e3, max_generations=12, target_cost=0.0)
        return [ga.position(t).q for t in targets]

    for a, b in zip(run(), run(), strict=True):
        np.testing.assert_array_equal(a, b)


def test_max_generations_caps_the_run(robots):
    ga = GASolver(robots["scara"], seed=0, max_generations=3, target_cost=0.0, time_limit=1e3)
    res = ga.position(robots["scara"].workspace.center)
    assert res.iterations == 3 and res.reason == "max_generations"


def test_elites_make_the_best_cost_monotone(robots):
    robot = robots["knuckle"]
    target = robot.workspace.center + 0.2 * robot.workspace.extent
    request = SolveRequest(target, robot.home, np.inf)
    best = []
    for gens in (0, 2, 5, 10):
        ga = GASolver(robot, seed=5, max_generations=gens, target_cost=0.0, time_limit=1e3)
        ga._solve(request)
        best.append(ga.cost(ga.population[:1], request)[0])
    assert all(b <= a + 1e-15 for a, b in zip(best, best[1:], strict=False))


def test_velocity_mode_is_eq_7_and_9(robots):
    robot = robots["youbot"]
    ga = GASolver(robot, seed=2, max_generations=30, time_limit=1e3, target_cost=0.0)
    q_a = 0.5 * (robot.lower + robot.upper) + 0.1
    xdot, dt = np.array([0.2, -0.1, 0.05]), 0.1
    res = ga.velocity(q_a, xdot, dt)
    np.testing.assert_allclose(res.target, robot.fk_batch(q_a[None])[0] + xdot * dt)  # eq. (7)
    np.testing.assert_allclose(res.qdot, (res.q - q_a) / dt)  # eq. (9)
    assert robot.within_limits(res.q, tol=0.0)


def test_population_carries_over_and_reset_clears_it(robots):
    robot = robots["scara"]
    ga = GASolver(robot, seed=0, max_generations=5, time_limit=1e3)
    assert ga.population is None
    ga.position(robot.workspace.center)
    first = ga.population.copy()
    assert first.shape == (ga.population_size, robot.n)
    start = ga._initial_population(robot.home)
    # the carried elites come first, unaltered; the seed is injected right after them
    np.testing.assert_array_equal(start[: ga.elite_count], first[: ga.elite_count])
    np.testing.assert_array_equal(start[ga.elite_count], robot.home)
    ga.reset()
    assert ga.population is None


def test_refresh_off_is_the_bare_carry_over(robots):
    robot = robots["scara"]
    ga = GASolver(robot, seed=0, max_generations=5, time_limit=1e3, refresh=False)
    ga.position(robot.workspace.center)
    np.testing.assert_array_equal(ga._initial_population(robot.home), ga.population)


def test_immigrants_restore_diversity(robots):
    robot = robots["youbot"]
    ga = GASolver(robot, seed=0, max_generations=60, target_cost=0.0, time_limit=1e3)
    ga.position(robot.fk_batch(robot.home[None] + 0.3)[0])
    span = robot.upper - robot.lower
    collapsed = (ga.population.std(axis=0) / span).mean()
    refreshed = (ga._initial_population(robot.home).std(axis=0) / span).mean()
    assert refreshed > 2 * collapsed


@pytest.mark.parametrize("bad", [dict(population_size=2), dict(mutation_rate=1.5), dict(elite_fraction=0.0),
                                 dict(immigrant_fraction=-0.1), dict(max_generations=-1)])
def test_bad_parameters_are_named(robots, bad):
    with pytest.raises(InvalidParameterError, match=next(iter(bad))):
        GASolver(robots["scara"], **bad)


# ---- the time limit is a promise (issue 15): counted on an injected clock, never on the wall clock ----
class WorkClock:
    """A clock that advances only with the work done: ``per_row`` [s] for every FK row evaluated."""

    def __init__(self, per_row: float):
        self.t, self.per_row, self.reads = 0.0, per_row, 0

    def __call__(self) -> float:
        self.reads += 1
        return self.t

    def attach(self, solver):
        cost = solver.cost

        def counted(pop, request):
            self.t += len(pop) * self.per_row
            return cost(pop, request)

        solver.cost = counted
        solver.clock = self
        return solver


@pytest.mark.parametrize("population", [125, 5000, 100_000])
def test_the_time_limit_holds_inside_a_generation(robots, population):
    """With the work priced so that one generation costs 10x the limit, the solve still ends within
    one chunk of rows past the limit (before: the first generation's whole population)."""
    from dhkit.solvers.ga import CHUNK_ROWS

    limit = 0.01  # [s]
    per_row = 10 * limit / population  # one full evaluation = 10 limits
    robot = robots["youbot"]
    clock = WorkClock(per_row)
    solver = clock.attach(GASolver(robot, population_size=population, target_cost=0.0, seed=3))
    for target in ([0.2, -0.1, 0.4], [0.1, 0.2, 0.3]):  # cold, then warm with a carried population
        start = clock.t
        res = solver.position(target, time_limit=limit)
        assert res.reason == "time_limit"
        assert res.time_s == pytest.approx(clock.t - start)
        assert clock.t - start <= limit + max(min(population, CHUNK_ROWS), solver.elite_count) * per_row + 1e-12
        assert robot.within_limits(res.q)


def test_a_cheap_generation_runs_until_the_limit(robots):
    """The limit is used, not wasted: with 1 us per row the default population runs ~0.1 s / 112 us
    generations."""
    clock = WorkClock(1e-6)
    solver = clock.attach(GASolver(robots["youbot"], target_cost=0.0, seed=3))
    res = solver.position([0.2, -0.1, 0.4], time_limit=0.1)
    generation = (solver.population_size - solver.elite_count) * 1e-6
    assert res.reason == "time_limit"
    assert 0.1 <= res.time_s <= 0.1 + generation + 1e-12
    assert res.iterations >= int((0.1 - 125e-6) / generation) - 1
