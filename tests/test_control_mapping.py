"""The input vector and the paper's scaling (eq. 1, 2), with defaults derived from each robot."""

from __future__ import annotations

import numpy as np
import pytest

import dhkit
from dhkit.control import ControlInput, Mapping
from dhkit.control.mapping import default_tool_speed
from dhkit.errors import InvalidParameterError
from dhkit.solvers.base import make_solver


@pytest.fixture(scope="module", params=["knuckle", "scara", "youbot"])
def robot(request):
    return dhkit.load_robot(request.param)


def test_equations_1_and_2():
    m = Mapping(k_p=2.0, x_w=[1.0, 2.0, 3.0], k_v=[0.5, 0.5, 0.25])
    np.testing.assert_allclose(m.position([0.5, -1.0, 0.0]), [2.0, 0.0, 3.0])
    np.testing.assert_allclose(m.velocity([1.0, 1.0, 1.0]), [0.5, 0.5, 0.25])
    np.testing.assert_allclose(m.input_for(m.position([0.1, 0.2, 0.3])), [0.1, 0.2, 0.3])
    np.testing.assert_allclose(m.position(np.zeros((4, 3))), np.tile([1.0, 2.0, 3.0], (4, 1)))


def test_defaults_span_the_workspace_from_a_reachable_point(robot):
    m = Mapping.for_robot(robot)
    ws = robot.workspace
    np.testing.assert_allclose(m.k_p, 0.5 * ws.extent)
    assert np.all(m.x_w >= ws.lower) and np.all(m.x_w <= ws.upper)
    assert make_solver("dls", robot).position(m.x_w).success  # the stick's centre can be reached
    assert np.all(m.k_v > 0) and np.ptp(m.k_v) == 0  # isotropic: a circle stays a circle
    # Not faster than the joints can take the tool along any axis (k_v is half a typical speed).
    assert m.k_v[0] == pytest.approx(default_tool_speed(robot))
    if robot.end_effector is not None:
        sub = robot.end_effector
        np.testing.assert_allclose(m.sub_center, sub.home)  # the axis at rest holds the sub-chain's home
        low, high = m.sub_center - m.sub_span, m.sub_center + m.sub_span  # full stroke reaches both limits
        assert np.all(low <= sub.lower + 1e-12) and np.all(high >= sub.upper - 1e-12)
        assert np.all(np.isclose(low, sub.lower) | np.isclose(high, sub.upper))  # and no farther than needed
    else:
        assert m.sub_center.shape == (0,)


def test_origin_choices(robot):
    np.testing.assert_allclose(Mapping.for_robot(robot, origin="center").x_w, robot.workspace.center)
    np.testing.assert_allclose(
        Mapping.for_robot(robot, origin="home").x_w, robot.position(robot.home), atol=1e-9
    )
    with pytest.raises(InvalidParameterError, match="origin"):
        Mapping.for_robot(robot, origin="moon")


def test_frozen_and_checked():
    m = Mapping(k_p=1.0, x_w=[0, 0, 0], k_v=1.0)
    with pytest.raises(ValueError):
        m.k_p[0] = 3.0
    with pytest.raises(AttributeError):
        m.k_p = np.ones(3)
    assert m.replace(k_p=2.0).k_p.tolist() == [2.0, 2.0, 2.0]
    with pytest.raises(InvalidParameterError, match="k_p"):
        Mapping(k_p=[1.0, 2.0], x_w=[0, 0, 0], k_v=1.0)
    with pytest.raises(InvalidParameterError, match="k_v"):
        Mapping(k_p=1.0, x_w=[0, 0, 0], k_v=-1.0)
    with pytest.raises(InvalidParameterError, match="x_w"):
        Mapping(k_p=1.0, x_w=[0, np.inf, 0], k_v=1.0)


def test_control_input_layout():
    s = ControlInput(axes=[2.0, -0.5], buttons=[1, 0])
    np.testing.assert_array_equal(s.axes, [1.0, -0.5])  # clipped to [-1, 1]
    np.testing.assert_array_equal(s.axis(0, 3), [1.0, -0.5, 0.0])  # missing axes are 0
    assert s.button(0) and not s.button(1) and not s.button(7)
    assert not s.has_orientation and ControlInput(axes=np.zeros(6)).has_orientation
    with pytest.raises(InvalidParameterError, match="mode"):
        ControlInput(axes=[0, 0, 0], mode="turbo")
    with pytest.raises(InvalidParameterError, match="non-finite"):
        ControlInput(axes=[0, np.nan, 0])
    assert ControlInput.coerce([0.1, 0.2, 0.3]).axes.tolist() == [0.1, 0.2, 0.3]
