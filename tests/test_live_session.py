"""End to end over real sockets on 127.0.0.1: scripted input -> server -> headless view, every robot.

Each run is a couple of seconds of real time through :func:`dhkit.live.session.run_local_async`
(ephemeral port, dls, 50 Hz). Tolerances are stated per test; none is on wall-clock time.
"""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

import dhkit
from dhkit.control import ControlInput, Mapping
from dhkit.control.mapping import dexterous_configuration
from dhkit.devices.script import make_path, suggested_period
from dhkit.live.session import run_local_async
from dhkit.solvers.base import make_solver

ROBOTS = ["knuckle", "scara", "youbot"]
RADIUS = {"knuckle": 0.05, "scara": 0.1, "youbot": 0.1}  # [input units]


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request):
    return dhkit.load_robot(request.param)


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 60.0))


def _start(robot, x):
    res = make_solver("dls", robot).position(x, q_seed=dexterous_configuration(robot))
    assert res.success
    return res.q


class Steps:
    """A source holding each ControlInput until its end time [s]."""

    def __init__(self, *steps):
        self.steps = steps

    def __call__(self, t):
        for end, s in self.steps:
            if t < end:
                return s
        return self.steps[-1][1]

    def finished(self, t):
        return t >= self.steps[-1][0]


def _driven(res):
    return [m for m in res.commands if m["input_seq"] is not None and not m["hold"]]


def test_circle_position_mode(robot):
    """Targets lie on the scaled circle (1e-9 m); the tool is within 2 % of its diameter of each target."""
    mapping = Mapping.for_robot(robot)
    r = RADIUS[robot.name]
    path = make_path("circle", radius=r, period=suggested_period(r, mapping.k_p, mapping.k_v))
    q0 = _start(robot, mapping.position(path.point(0.0)))
    res = run(run_local_async(robot, path, duration=1.5, q0=q0))
    driven = _driven(res)
    assert len(driven) > 50
    target = np.array([m["target"] for m in driven])
    unit = (target - mapping.x_w) / mapping.k_p
    np.testing.assert_allclose(np.linalg.norm(unit[:, :2], axis=1), r, atol=1e-9)
    np.testing.assert_allclose(unit[:, 2], 0.0, atol=1e-9)
    diameter = 2 * r * mapping.k_p[:2].min()
    tool = np.array([m["position"] for m in driven])  # FK of the command: the view follows it exactly
    assert np.linalg.norm(tool - target, axis=1).max() < 0.02 * diameter
    np.testing.assert_allclose(res.tool[-1], res.commands[-1]["position"], atol=1e-9)  # the view got there
    assert res.stats["errors"] == 0


def test_circle_velocity_mode(robot):
    """|xdot| = k_v r exactly; the tool moves by the integral of xdot within 2 % of the path length."""
    mapping = Mapping.for_robot(robot)
    r = 0.5
    path = make_path("circle", mode="velocity", radius=r, period=4.0)
    q0 = _start(robot, mapping.x_w)
    res = run(run_local_async(robot, path, mode="velocity", duration=1.5, q0=q0))
    driven = _driven(res)
    assert len(driven) > 50 and all(m["mode"] == "velocity" for m in driven)
    xdot = np.array([m["xdot"] for m in driven])
    np.testing.assert_allclose(np.linalg.norm(xdot, axis=1), mapping.k_v[0] * r, rtol=1e-9)
    dt = np.array([m["dt"] for m in driven])
    expected = (xdot * dt[:, None]).sum(axis=0)
    moved = np.array(driven[-1]["position"]) - robot.fk_batch(q0[None])[0]  # holds before it did not move
    length = float(np.sum(np.linalg.norm(xdot, axis=1) * dt))
    assert np.linalg.norm(moved - expected) < 0.02 * length + 1e-3


def test_release_per_mode(robot):
    """Position mode: back to x_w (0.1 % of the workspace diagonal). Velocity: stops dead (exactly)."""
    mapping = Mapping.for_robot(robot)
    q0 = _start(robot, mapping.x_w)
    push = 0.2 * mapping.k_v[0] / mapping.k_p.max()  # a push the joints undo in well under a second
    source = Steps(
        (0.4, ControlInput(axes=[push, push, 0.0], mode="position")),
        (1.2, ControlInput(axes=[0.0, 0.0, 0.0], mode="position")),
        (1.6, ControlInput(axes=[0.3, 0.0, 0.3], mode="velocity")),
        (2.2, ControlInput(axes=[0.0, 0.0, 0.0], mode="velocity")),
    )
    res = run(run_local_async(robot, source, duration=2.2, q0=q0))
    cmds = [m for m in res.commands if m["input_seq"] is not None]
    pos = [m for m in cmds if m["mode"] == "position"]
    assert np.linalg.norm(np.array(pos[len(pos) // 4]["position"]) - mapping.x_w) > 0  # it moved away...
    assert (
        np.linalg.norm(np.array(pos[-1]["position"]) - mapping.x_w) < 1e-3 * robot.workspace.scale
    )  # ...and back
    vel = [m for m in cmds if m["mode"] == "velocity"]
    moving = [i for i, m in enumerate(vel) if not m["hold"]]
    assert moving, "the velocity stick moved the robot"
    released = vel[moving[-1] + 1 :]
    assert len(released) > 5
    assert all(m["hold"] and not any(m["qdot"]) for m in released)
    # The view's joints (one row per command received) do not move once the stick is released.
    rows = [i for i, m in enumerate(res.commands) if any(m is r for r in released)]
    theta = res.theta[rows]
    np.testing.assert_array_equal(theta, np.broadcast_to(theta[0], theta.shape))


def test_buttons_switch_mode_and_chain_over_the_wire():
    knuckle = dhkit.load_robot("knuckle")
    press_mode = ControlInput(axes=[0, 0, 0.5], buttons=(True, False))
    press_chain = ControlInput(axes=[0, 0, 0.5], buttons=(False, True))
    idle = ControlInput(axes=[0, 0, 0.5], buttons=(False, False))
    source = Steps((0.2, idle), (0.3, press_mode), (0.5, idle), (0.6, press_chain), (1.2, idle))
    res = run(
        run_local_async(knuckle, source, duration=1.2, q0=_start(knuckle, Mapping.for_robot(knuckle).x_w))
    )
    cmds = [m for m in res.commands if m["input_seq"] is not None]
    states = [(m["mode"], m["chain"]) for m in cmds]
    firsts = [s for i, s in enumerate(states) if i == 0 or s != states[i - 1]]
    assert firsts == [("position", "arm"), ("velocity", "arm"), ("velocity", "end_effector")]
    winch = [m for m in cmds if m["chain"] == "end_effector"]
    # axes[2] = 0.5 pays the rope out at half the winch's 1 m/s; the arm holds.
    assert all(m["hold"] for m in winch)
    rope = np.array([m["q_sub"][0] for m in winch])
    assert rope[-1] > rope[0]
    np.testing.assert_allclose([m["qdot_sub"][0] for m in winch[1:]], 0.5, atol=1e-9)
