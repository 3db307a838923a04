"""The DLS baseline: limits inside the iteration, error-scaled damping, stationarity, restarts."""

from __future__ import annotations

import numpy as np
import pytest

import dhkit
from dhkit.errors import InvalidParameterError
from dhkit.reports.reference import best_achievable
from dhkit.solvers import SolveRequest, make_solver


@pytest.fixture(scope="module")
def youbot():
    return dhkit.load_robot("youbot")


def test_bounded_step_freezes_joints_pushing_out_of_their_limits(youbot):
    solver = make_solver("dls", youbot)
    q = youbot.home.copy()
    q[1] = youbot.upper[1]  # joint 2 sits on its upper limit
    _, jac, _ = solver._residual(q[None], SolveRequest(np.zeros(3), q, 0.0))
    e = jac[0][:, 1] + 0.3 * jac[0][:, 0]  # an error that joint 2 would reduce by moving up, past its limit
    inside = q.copy()
    inside[1] -= 0.5  # the same Jacobian, but no joint on a limit
    free_step = solver._bounded_step(inside[None], e[None], jac, np.array([1e-3]))[0]
    step = solver._bounded_step(q[None], e[None], jac, np.array([1e-3]))[0]
    assert free_step[1] > 0  # unconstrained, joint 2 would move outwards...
    assert step[1] == 0.0  # ...on its limit it is frozen
    assert abs(step[0]) > 0  # and the others take over
    single, _, _, _ = solver._lm_one(q, SolveRequest(youbot.position(q) + [0.05, 0, 0], q, 1e18))
    assert youbot.within_limits(single, tol=0.0)


def test_unreachable_target_ends_stationary_at_the_closest_point(youbot):
    targets = np.array([[2.0, 0.0, 0.3], [0.0, -1.5, 1.2], [0.1, 0.1, -0.8]])
    best = best_achievable(youbot, targets)
    solver = make_solver("dls", youbot, time_limit=30.0)  # generous: it must stop on its own
    for target, b in zip(targets, best):
        res = solver.position(target)
        assert res.reason.startswith("stationary"), res.reason
        assert not res.success
        assert res.error <= b + 1e-3
        assert np.all(np.isfinite(res.q))


def test_damping_grows_with_the_error_so_far_targets_do_not_blow_up(youbot):
    solver = make_solver("dls", youbot, restarts=0, time_limit=30.0)
    q0 = youbot.home
    res = solver.position([50.0, 50.0, 50.0], q_seed=q0)  # absurdly far: a constant small damping diverges
    assert youbot.within_limits(res.q) and np.all(np.isfinite(res.q)) and res.reason != "diverged"
    start_error = np.linalg.norm(np.array([50.0, 50.0, 50.0]) - youbot.position(q0))
    assert res.error <= start_error  # monotone: a step is kept only if it lowers the cost


def test_restarts_rescue_a_stalled_start(youbot):
    targets = youbot.workspace.grid(4)
    best = best_achievable(youbot, targets)
    single = make_solver("dls", youbot, restarts=0, time_limit=30.0)
    multi = make_solver("dls", youbot, time_limit=30.0)
    e_single = np.array([single.position(t, q_seed=youbot.home).error for t in targets])
    e_multi = np.array([multi.position(t, q_seed=youbot.home).error for t in targets])
    assert np.all(e_multi <= e_single + 1e-9)
    assert np.all(e_multi <= best + 1e-3)
    assert np.sum(e_single > best + 1e-3) > 0  # the grid has targets a single start misses


def test_restart_count_is_bounded(youbot):
    solver = make_solver("dls", youbot, restarts=4, confirm=100, time_limit=30.0)
    res = solver.position([2.0, 0.0, 0.3])
    assert "4 restarts" in res.reason


@pytest.mark.parametrize("bad", [{"max_iterations": 0}, {"damping": 0.0}, {"restarts": -1},
                                 {"pool": 0}, {"confirm": 0}])
def test_bad_parameters(youbot, bad):
    with pytest.raises(InvalidParameterError, match="dls"):
        make_solver("dls", youbot, **bad)


def test_velocity_mode_stays_on_its_branch_at_the_workspace_boundary(youbot):
    solver = make_solver("dls", youbot, time_limit=30.0)
    q_actual = np.array([0.3, 0.2, 0.0, 0.0, 0.4])  # nearly upright, close to full stretch
    dt = 0.01  # [s]
    res = solver.velocity(q_actual, [0.0, 0.0, 5.0], dt)  # straight up, out of the workspace
    assert not res.success
    assert np.max(np.abs(res.qdot * dt)) < 0.2  # a local step, not a jump to another branch [rad]
    assert "restarts" not in res.reason
    assert solver.restarts is None  # position mode keeps its restarts
