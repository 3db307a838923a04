"""The memetic solver: reachable and unreachable targets, limits, determinism, velocity mode."""

from __future__ import annotations

import numpy as np
import pytest

import dhkit
from dhkit.errors import InvalidParameterError
from dhkit.solvers.base import SolveRequest, make_solver
from dhkit.solvers.memetic import MemeticSolver
from dhkit.solvers.memetic.fast_path import refine
from dhkit.solvers.memetic.rows import newton_rows

ROBOTS = ["knuckle", "scara", "youbot"]


@pytest.fixture(scope="module")
def solvers():
    # one instance per robot: the archive is built once (deterministic, independent of the RNG); the
    # unconstrained solver (the knuckle's keep-out zones: tests/test_solvers_zones.py)
    return {name: make_solver("memetic", dhkit.load_robot(name), seed=0, time_limit=5.0, zones=False)
            for name in ROBOTS}


def _dense_best(robot, target, samples=200_000, seed=11):
    """An upper bound of the best achievable error: the nearest of many FK samples within the limits."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(robot.lower, robot.upper, size=(samples, robot.n))
    # plus samples with joints on their limits, where closest points of unreachable targets lie
    snap = rng.random(q.shape) < 0.4
    q = np.where(snap, np.where(rng.random(q.shape) < 0.5, robot.lower, robot.upper), q)
    return float(np.linalg.norm(robot.fk_batch(q) - target, axis=1).min())


@pytest.mark.parametrize("name", ROBOTS)
def test_reachable_targets_within_tolerance(solvers, name):
    solver = solvers[name]
    robot = solver.robot
    rng = np.random.default_rng(1)
    solver.reset()
    for q in rng.uniform(robot.lower, robot.upper, size=(12, robot.n)):
        res = solver.position(robot.fk_batch(q[None])[0])
        assert res.success, (res.error, res.reason)
        assert res.error <= solver.tolerance
        assert robot.within_limits(res.q, tol=0.0)
        # the error is the FK truth of the returned q
        assert res.error == pytest.approx(np.linalg.norm(robot.position(res.q) - res.target), abs=1e-12)


@pytest.mark.parametrize("name", ROBOTS)
def test_reachable_cold_from_home(solvers, name):
    solver = solvers[name]
    robot = solver.robot
    rng = np.random.default_rng(2)
    for q in rng.uniform(robot.lower, robot.upper, size=(6, robot.n)):
        solver.reset()
        assert solver.position(robot.fk_batch(q[None])[0], q_seed=robot.home).success


@pytest.mark.parametrize("name", ROBOTS)
def test_unreachable_targets_give_the_closest_point(solvers, name):
    solver = solvers[name]
    robot = solver.robot
    ws = robot.workspace
    solver.reset()
    corners = ws.grid(2)  # box corners: mostly out of reach
    beyond = ws.center + 0.8 * ws.extent * np.array([1.0, -0.6, 0.3])
    for target in [*corners, beyond]:
        res = solver.position(target)
        best = _dense_best(robot, target)
        assert res.error <= best + 1e-3 * max(1.0, ws.scale / 2.0), (target, res.error, best)
        assert robot.within_limits(res.q, tol=0.0)
        assert res.success == (res.error <= res.tolerance)
        assert res.reason in {"converged", "stationary"}  # stops by itself, not at the deadline


def test_seeded_runs_are_identical(solvers):
    robot = solvers["youbot"].robot
    targets = robot.workspace.grid(4)[::7]

    def run():
        solver = MemeticSolver(robot, seed=9, time_limit=100.0, max_generations=20)
        return [solver.position(t).q for t in targets]

    for a, b in zip(run(), run(), strict=True):
        np.testing.assert_array_equal(a, b)


def test_population_carries_over_and_reset_clears_it(solvers):
    solver = solvers["youbot"]
    robot = solver.robot
    solver.reset()
    assert solver.population is None
    solver.position(robot.workspace.upper)  # unreachable: the evolution runs
    assert solver.population is not None and solver.population.shape[1] == robot.n
    solver.reset()
    assert solver.population is None


def test_bounded_step_keeps_limits_on_a_limit_bound_target(solvers):
    # a target beyond the SCARA's quill stroke: the closest point has the quill on its limit
    solver = solvers["scara"]
    robot = solver.robot
    q = robot.home.copy()
    q[2] = robot.upper[2]
    target = robot.fk_batch(q[None])[0] - np.array([0.0, 0.0, 0.3])
    res = solver.position(target, q_seed=robot.home)
    assert robot.within_limits(res.q, tol=0.0)
    assert res.q[2] == pytest.approx(robot.upper[2])
    assert res.error == pytest.approx(0.3, abs=1e-3)


@pytest.mark.parametrize("name", ROBOTS)
def test_velocity_mode_moves_the_tool_by_xdot_dt(solvers, name):
    solver = solvers[name]
    robot = solver.robot
    rng = np.random.default_rng(3)
    mid, span = 0.5 * (robot.lower + robot.upper), robot.upper - robot.lower
    dt = 0.02  # [s]
    checked = 0
    for _ in range(20):
        q_a = mid + rng.uniform(-0.2, 0.2, robot.n) * span  # away from the limits
        sigma = np.linalg.svd(robot.jacobian(q_a)[:3], compute_uv=False)
        if sigma[-1] < 0.05 * sigma[0]:
            continue  # near a singularity
        xdot = rng.normal(size=3)
        xdot *= 0.02 * robot.workspace.scale / np.linalg.norm(xdot)  # 2 % of the box per second
        res = solver.velocity(q_a, xdot, dt)
        np.testing.assert_allclose(res.qdot, (res.q - q_a) / dt)
        moved = robot.position(q_a + res.qdot * dt) - robot.position(q_a)
        assert np.linalg.norm(moved - xdot * dt) <= solver.tolerance
        checked += 1
    assert checked >= 5


def test_orientation_is_served_with_a_weight(solvers):
    solver = solvers["youbot"]
    robot = solver.robot
    q = 0.5 * (robot.lower + robot.upper) + 0.2
    placement = robot.fk(q)
    from dhkit.model.dh import matrix_rpy

    res = solver.position(placement[:3, 3], rpy=matrix_rpy(placement[:3, :3]), q_seed=robot.home)
    assert res.error <= 1e-3 and res.orientation_error <= 1e-2
    assert robot.within_limits(res.q, tol=0.0)


def test_refine_reports_stationary_at_a_kkt_point(solvers):
    solver = solvers["knuckle"]
    robot = solver.robot
    target = robot.workspace.center + np.array([0.0, 0.0, 10.0 * robot.workspace.extent[2]])  # far above
    request = SolveRequest(target, robot.home, np.inf)
    q, err, stationary, _ = refine(solver.kin, robot.home, request, 200, np.inf, solver.damping)
    assert stationary and robot.within_limits(q, tol=0.0)
    assert err <= _dense_best(robot, target, samples=50_000) + 1e-3


@pytest.mark.parametrize("bad", [dict(population_size=1), dict(elite_count=0), dict(lm_steps=0),
                                 dict(damping=0.0), dict(immigrant_fraction=2.0),
                                 dict(candidate_damping=0.0)])
def test_bad_parameters_are_named(solvers, bad):
    with pytest.raises(InvalidParameterError, match=next(iter(bad))):
        MemeticSolver(solvers["scara"].robot, **bad)


def test_prepare_builds_the_archive_and_its_kinematics_match_pinocchio(solvers):
    solver = solvers["youbot"]
    robot = solver.robot
    solver.prepare()
    assert "_archive" in solver.__dict__  # built now, not on the first solve
    rng = np.random.default_rng(4)
    target = robot.workspace.center + rng.uniform(-0.3, 0.3, 3) * robot.workspace.extent
    qs, points, jac, axes = solver._cell(target)
    assert qs.shape == (8 * solver.archive_neighbours, robot.n)
    assert all(robot.within_limits(q, tol=0.0) for q in qs)
    for b in rng.choice(len(qs), size=5, replace=False):
        np.testing.assert_allclose(points[b], robot.position(qs[b]), atol=1e-12)
        np.testing.assert_allclose(jac[b], robot.jacobian(qs[b])[:3], atol=1e-12)
        angular = robot.jacobian(qs[b])[3:] * robot.revolute
        np.testing.assert_allclose(axes[b], angular.T, atol=1e-12)


def test_newton_rows_with_known_kinematics_equals_computing_them(solvers):
    solver = solvers["knuckle"]
    robot = solver.robot
    target = robot.workspace.upper  # out of reach: the rows end on the boundary
    request = SolveRequest(target, robot.home, np.inf)
    qs, _, _, _ = solver._cell(target)
    kin = solver.kin.rows(qs[:6], request, True)
    a = newton_rows(solver.kin, qs[:6], request, 4, np.inf, solver.candidate_damping)
    b = newton_rows(solver.kin, qs[:6], request, 4, np.inf, solver.candidate_damping, kin)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert np.all(a[1] <= np.linalg.norm(kin[0], axis=1))  # accepted steps only lower the error


def test_cold_start_begins_at_the_archive_not_home(solvers):
    solver = solvers["scara"]
    robot = solver.robot
    solver.prepare()
    qs, points, _, _ = solver._cell(robot.workspace.center)
    target = robot.position(qs[3])  # reached by that archive optimum exactly
    solver.reset()
    cold = solver.position(target)
    assert cold.iterations == 0 and cold.reason == "converged"
    # one of the archive's rows reaching that point is the start, not home
    assert np.linalg.norm(robot.position(cold.q) - target) <= 1e-9
    assert not np.array_equal(cold.q, robot.home)
    # an explicit seed is honoured: home reaches its own point in 0 iterations
    solver.reset()
    seeded = solver.position(robot.position(robot.home), q_seed=robot.home)
    assert seeded.iterations == 0
    np.testing.assert_array_equal(seeded.q, robot.home)
    # warm: the previous solution is the seed, whatever the archive holds
    warm = solver.position(robot.position(robot.home))
    np.testing.assert_array_equal(warm.q, robot.home)


def test_first_solve_gets_its_whole_time_limit_even_while_the_archive_is_built():
    """Regression: the archive used to be built inside the first stalled solve, which then ran out of
    time (``dhkit ik knuckle 20 5 15 --solver memetic`` answered 4.5 m off, ``time_limit``)."""
    import time as _time

    from dhkit.solvers.memetic import MemeticSolver

    class SlowArchive(MemeticSolver):
        def prepare(self):
            if "_archive" not in self.__dict__:
                _time.sleep(0.3)  # a build slower than the solve's whole time limit
            super().prepare()

    robot = dhkit.load_robot("knuckle")
    solver = SlowArchive(robot, seed=0, time_limit=0.25)
    result = solver.position([20.0, 5.0, 15.0])  # from home this stalls: it needs the archive
    assert result.success and result.reason != "time_limit", result
