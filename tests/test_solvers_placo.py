"""The Placo baseline: floating base masked, joint order mapped, limits on, orientation task."""

from __future__ import annotations

import numpy as np
import pytest

import dhkit
from dhkit.errors import InvalidParameterError
from dhkit.solvers import make_solver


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


def test_bad_parameters():
    robot = dhkit.load_robot("scara")
    with pytest.raises(InvalidParameterError, match="placo"):
        make_solver("placo", robot, regularization=0.0)
