"""The simulated joints: follow commands within velocity and position limits, optionally with a lag."""

from __future__ import annotations

import numpy as np
import pytest

import dhkit
from dhkit.control import Command, SimulatedActuators
from dhkit.errors import InvalidParameterError


def _command(robot, q, qdot=None, mode="position", q_sub=None, qdot_sub=None):
    q = np.asarray(q, dtype=float)
    qdot = np.zeros(robot.n) if qdot is None else np.asarray(qdot, dtype=float)
    return Command(
        seq=1,
        t=0.0,
        dt=0.02,
        mode=mode,
        chain="arm",
        q=q,
        qdot=qdot,
        position=robot.fk_batch(q[None])[0],
        q_sub=q_sub,
        qdot_sub=qdot_sub,
    )


@pytest.fixture(scope="module")
def youbot():
    return dhkit.load_robot("youbot")


def test_follows_within_velocity_limits(youbot):
    act = SimulatedActuators(youbot)
    target = youbot.clamp(youbot.home + 1.0)  # 1 rad away: 1.57 rad/s takes 0.64 s
    dt = 0.02
    for _ in range(10):
        theta, thetadot = act.step(_command(youbot, target), dt)
        assert np.all(np.abs(thetadot) <= youbot.velocity_limit + 1e-12)
    np.testing.assert_allclose(theta, youbot.home + youbot.velocity_limit * 10 * dt)
    for _ in range(40):
        theta, _ = act.step(_command(youbot, target), dt)
    np.testing.assert_allclose(theta, target)


def test_lag_is_first_order(youbot):
    tau, dt = 0.1, 0.001
    act = SimulatedActuators(youbot, lag=tau)
    target = youbot.home.copy()
    target[0] += 0.01  # small: the velocity limit never bites
    for _ in range(100):  # one time constant
        theta, _ = act.step(_command(youbot, target), dt)
    assert theta[0] - youbot.home[0] == pytest.approx(0.01 * (1 - np.exp(-1.0)), rel=1e-6)


def test_velocity_mode_integrates_and_respects_limits(youbot):
    act = SimulatedActuators(youbot, q0=youbot.upper - 0.01)
    qdot = np.full(youbot.n, 10.0)  # far over the limit
    theta, thetadot = act.step(_command(youbot, youbot.upper, qdot, mode="velocity"), 0.02)
    np.testing.assert_allclose(theta, youbot.upper)  # stopped by the position limit
    np.testing.assert_allclose(thetadot, 0.01 / 0.02)


def test_sub_chain_and_hook():
    knuckle = dhkit.load_robot("knuckle")
    act = SimulatedActuators(knuckle)
    rope0 = act.theta_sub[0]
    act.step(_command(knuckle, knuckle.home, q_sub=np.array([rope0 + 5.0]), qdot_sub=np.zeros(1)), 1.0)
    assert act.theta_sub[0] == pytest.approx(rope0 + 1.0)  # the winch pays out 1 m/s
    hook, tip = act.hook_position(), act.tool_position()
    np.testing.assert_allclose(hook, tip - [0, 0, rope0 + 1.0], atol=1e-9)  # hangs straight down


def test_bad_arguments(youbot):
    with pytest.raises(InvalidParameterError, match="lag"):
        SimulatedActuators(youbot, lag=0.0)
    with pytest.raises(InvalidParameterError, match="dt"):
        SimulatedActuators(youbot).step(None, -1.0)
