"""The Placo baseline: floating base masked, joint order mapped, limits on, orientation task,
iterated to convergence with an adaptive regularisation, warm start from the seed."""

from __future__ import annotations

import numpy as np
import pytest

import dhkit
from dhkit.errors import InvalidParameterError
from dhkit.solvers import make_solver
from dhkit.solvers.base import SolveRequest


@pytest.mark.parametrize("name", ["youbot", "scara", "knuckle"])
def test_placo_model_matches_dhkit_fk(name):
    robot = dhkit.load_robot(name)
    solver = make_solver("placo", robot)
    q = robot.lower + 0.35 * (robot.upper - robot.lower)
    solver._set_q(q)
    np.testing.assert_allclose(solver._wrapper.get_T_world_frame("tool"), robot.fk(q), atol=1e-9)


def test_floating_base_stays_put_and_a_near_target_is_reached():
    robot = dhkit.load_robot("youbot")
    solver = make_solver("placo", robot)
    q = robot.lower + 0.45 * (robot.upper - robot.lower)
    target = robot.position(q + 0.05)
    res = solver.position(target, q_seed=q)
    assert res.success, (res.error, res.reason)
    base = solver._wrapper.state.q[:7]
    np.testing.assert_allclose(base, [0, 0, 0, 0, 0, 0, 1], atol=1e-12)  # masked: never moved


def test_limits_hold_when_the_target_pulls_past_them():
    robot = dhkit.load_robot("scara")
    solver = make_solver("placo", robot)
    res = solver.position([0.0, 0.0, 2.0])  # far above: the quill wants to retract beyond 0
    assert robot.within_limits(res.q, tol=0.0)
    assert not res.success


def test_orientation_task_turns_the_wrist():
    robot = dhkit.load_robot("scara")  # RRPR: the wrist roll only changes the orientation
    solver = make_solver("placo", robot)
    q = np.array([0.3, -0.5, 0.1, 0.0])
    placement = robot.fk(q)
    from dhkit.model.dh import matrix_rpy, rpy_matrix

    rpy = matrix_rpy(placement[:3, :3] @ rpy_matrix(0.0, 0.0, 0.8))
    res = solver.position(placement[:3, 3], q_seed=q, rpy=rpy)
    assert res.orientation_error < 1e-2 and res.error < 1e-3


def test_the_seed_is_loaded_into_placo_each_call():
    robot = dhkit.load_robot("youbot")
    solver = make_solver("placo", robot)
    solver.position(robot.position(robot.lower + 0.2 * (robot.upper - robot.lower)))  # leaves a state
    q = robot.lower + 0.7 * (robot.upper - robot.lower)
    res = solver.position(robot.position(q), q_seed=q)  # the seed already reaches the target
    assert res.iterations == 0 and res.error < 1e-9
    np.testing.assert_allclose(res.q, q, atol=1e-12)


def test_the_crane_converges_instead_of_crawling():
    # A fixed step penalty over-damps the 134 m crane: the old loop was still 1.3 m off after
    # 300 steps here; the adaptive one reaches it in about a dozen.
    robot = dhkit.load_robot("knuckle")
    solver = make_solver("placo", robot)
    target = robot.position(np.array([-0.386, 1.3512, -0.0329, 6.7538]))
    res = solver.position(target, q_seed=robot.home)
    assert res.success, (res.error, res.iterations, res.reason)
    assert res.iterations < 60


@pytest.mark.parametrize("regularization", [1e-6, 1e-2, 1e2])
def test_an_unreachable_target_converges_whatever_the_starting_weight(regularization):
    # Grid target 26 of the crane lies 1.36995 m outside the workspace (dhkit.reports.reference).
    # A tiny fixed weight oscillates and quits early, a large one crawls; the step undo and the
    # adaptive weight reach the best achievable from any start, by the convergence rule.
    robot = dhkit.load_robot("knuckle")
    target = robot.workspace.grid(8)[26]
    solver = make_solver("placo", robot, regularization=regularization)
    res = solver.position(target, q_seed=robot.home)
    assert res.error == pytest.approx(1.3699469, abs=1e-6)
    assert res.reason == "stationary" and res.iterations < solver.max_iterations


def test_kept_steps_never_raise_the_error():
    robot = dhkit.load_robot("youbot")
    solver = make_solver("placo", robot)
    target = robot.workspace.grid(8)[239]  # unreachable, behind a joint limit
    request = SolveRequest(target, robot.home.copy(), deadline=float("inf"))
    solver._configure(request)
    trace = []
    q, best, err, steps, reason = solver._run(robot.home.copy(), request, trace)
    kept = [value for value, _, _, ok in trace if ok]
    assert len(trace) == steps and not all(ok for *_, ok in trace)  # some steps were undone
    assert all(b < a for a, b in zip(kept, kept[1:]))
    assert best == pytest.approx(kept[-1]) and reason == "stationary"


def test_restarts_reach_what_one_start_cannot():
    robot = dhkit.load_robot("youbot")
    target = robot.workspace.grid(8)[0]  # from home Placo settles on the other arm branch
    plain = make_solver("placo", robot, seed=0).position(target, q_seed=robot.home)
    multi = make_solver("placo", robot, seed=0, restarts=5).position(target, q_seed=robot.home)
    assert multi.error < plain.error - 5e-3
    assert "restarts" in multi.reason


def test_bad_parameters():
    robot = dhkit.load_robot("scara")
    with pytest.raises(InvalidParameterError, match="placo"):
        make_solver("placo", robot, regularization=0.0)
    with pytest.raises(InvalidParameterError, match="placo"):
        make_solver("placo", robot, patience=0)
    with pytest.raises(InvalidParameterError, match="placo"):
        make_solver("placo", robot, stall=-1.0)


def test_placo_best_is_placo_with_its_documented_set_up():
    from dhkit.reports.bench import default_bench_solvers
    from dhkit.solvers.base import solver_parameters
    from dhkit.solvers.placo_ik import PlacoBestSolver, PlacoSolver

    robot = dhkit.load_robot("youbot")
    best = make_solver("placo-best", robot, seed=0)
    assert isinstance(best, PlacoBestSolver) and isinstance(best, PlacoSolver) and best.name == "placo-best"
    assert best.restarts > 0 and solver_parameters(PlacoSolver)["restarts"] == 0  # plain placo stays plain
    assert {"placo", "placo-best"} <= set(default_bench_solvers())  # dhkit bench shows both
    q = robot.lower + 0.7 * (robot.upper - robot.lower)
    res = best.position(robot.position(q))
    assert res.success and robot.within_limits(res.q, tol=0.0)
