"""The control step: modes, release behaviour, buttons, chains, limits whatever the solver returns."""

from __future__ import annotations

import numpy as np
import pytest

import dhkit
from dhkit.control import Command, ControlInput, Controller, Mapping, SimulatedActuators
from dhkit.errors import InvalidParameterError
from dhkit.solvers.base import Solver, available_solvers, make_solver

DT = 0.02  # [s] the server's default tick


@pytest.fixture(scope="module", params=["knuckle", "scara", "youbot"])
def robot(request):
    return dhkit.load_robot(request.param)


@pytest.fixture(scope="module")
def knuckle():
    return dhkit.load_robot("knuckle")


class WildSolver(Solver):
    """Returns far-out, sometimes non-finite joints: the controller must keep every command safe."""

    name = "wild"

    def _solve(self, request):
        q = self.rng.normal(0.0, 50.0, self.robot.n)
        if self.rng.random() < 0.2:
            q[0] = np.nan
        return q, 1, "wild"

    def velocity(self, q_actual, xdot_target, dt, **kwargs):
        res = super().velocity(q_actual, xdot_target, dt, **kwargs)
        from dataclasses import replace

        return replace(res, qdot=self.rng.normal(0.0, 1e3, self.robot.n))


class SpySolver(Solver):
    """Records the time limit and seed of every call; answers with the seed."""

    name = "spy"

    def __init__(self, robot, **kw):
        super().__init__(robot, **kw)
        self.calls = []

    def _solve(self, request):
        self.calls.append(request)
        return request.q_seed, 0, "spy"


def _settle(controller, actuators, s, steps):
    cmd = None
    for _ in range(steps):
        cmd = controller.step(s, actuators.theta, DT, theta_sub_a=actuators.theta_sub)
        actuators.step(cmd, DT)
    return cmd


def _start_at(robot, mapping, axes):
    """A configuration whose tool is at the position-mode target of ``axes`` (solved offline)."""
    res = make_solver("dls", robot).position(
        mapping.position(np.asarray(axes, dtype=float)), q_seed=robot.home
    )
    assert res.success, "the test's start point must be reachable"
    return res.q


def test_command_shapes_and_limits(robot):
    c = Controller(robot, "dls")
    cmd = c.step(ControlInput(axes=[0.1, -0.2, 0.05]), robot.home, DT)
    assert isinstance(cmd, Command)
    assert cmd.q.shape == cmd.qdot.shape == (robot.n,)
    assert cmd.position.shape == cmd.target.shape == (3,)
    assert robot.within_limits(cmd.q)
    assert np.all(np.abs(cmd.qdot) <= robot.velocity_limit * (1 + 1e-9))
    assert (cmd.q_sub is None) == (robot.end_effector is None)
    with pytest.raises(ValueError):
        cmd.q[0] = 1.0  # read-only: commands cross layers


def test_position_mode_release_returns_to_x_w(robot):
    """Position mode: the stick is a replica around x_w; releasing it brings the tool back to x_w."""
    mapping = Mapping.for_robot(robot)
    q0 = _start_at(robot, mapping, [0.0, 0.0, 0.0])
    c = Controller(robot, "dls", mapping)
    act = SimulatedActuators(robot, q0=q0)
    c.sync(q0)
    pushed = _settle(c, act, ControlInput(axes=[0.05, 0.05, 0.0]), 150)
    moved = np.linalg.norm(act.tool_position() - mapping.x_w)
    assert moved > 0.5 * np.linalg.norm(mapping.k_p[:2] * 0.05)  # the stick moved the tool
    assert np.linalg.norm(pushed.target - mapping.position([0.05, 0.05, 0.0])) < 1e-12
    _settle(c, act, ControlInput(axes=[0.0, 0.0, 0.0]), 150)
    tolerance = 1e-3 * robot.workspace.scale  # 0.1 % of the workspace diagonal
    assert np.linalg.norm(act.tool_position() - mapping.x_w) < tolerance


def test_velocity_mode_release_stops_where_it_is(robot):
    """Velocity mode: the stick sets the tool velocity; releasing it stops the robot exactly there."""
    mapping = Mapping.for_robot(robot)
    q0 = _start_at(robot, mapping, [0.0, 0.0, 0.0])
    c = Controller(robot, "dls", mapping, mode="velocity")
    act = SimulatedActuators(robot, q0=q0)
    _settle(c, act, ControlInput(axes=[0.5, 0.0, 0.0]), 25)
    x_moved = act.tool_position()
    expected = 0.5 * mapping.k_v[0] * 25 * DT  # [m] along x
    assert x_moved[0] - mapping.x_w[0] == pytest.approx(expected, rel=0.05)
    q_moved = act.theta
    cmd = _settle(c, act, ControlInput(axes=[0.0, 0.0, 0.0]), 10)
    assert cmd.hold and np.all(cmd.qdot == 0.0)
    np.testing.assert_array_equal(act.theta, q_moved)


def test_velocity_mode_slow_stick_still_moves(knuckle):
    """A step below the solver's tolerance per tick must still move the tool (the look-ahead horizon)."""
    mapping = Mapping.for_robot(knuckle)
    q0 = _start_at(knuckle, mapping, [0.0, 0.0, 0.0])
    c = Controller(knuckle, "dls", mapping, mode="velocity")
    act = SimulatedActuators(knuckle, q0=q0)
    axes = [0.0, 0.0, 0.02]  # 0.02 * k_v * dt is well under 1 mm per tick
    assert 0.02 * mapping.k_v[2] * DT < c.solver.tolerance
    _settle(c, act, ControlInput(axes=axes), 50)
    climbed = act.tool_position()[2] - mapping.x_w[2]
    assert climbed == pytest.approx(0.02 * mapping.k_v[2] * 50 * DT, rel=0.2)


def test_buttons_toggle_on_rising_edges(knuckle):
    c = Controller(knuckle, "dls")
    q = knuckle.home
    assert c.mode == "position" and c.chain == "arm"
    c.step(ControlInput(axes=[0, 0, 0], buttons=(True, False)), q, DT)
    assert c.mode == "velocity"
    c.step(ControlInput(axes=[0, 0, 0], buttons=(True, False)), q, DT)  # still held: no new edge
    assert c.mode == "velocity"
    c.step(ControlInput(axes=[0, 0, 0], buttons=(False, True)), q, DT)
    assert c.mode == "velocity" and c.chain == "end_effector"
    c.step(ControlInput(axes=[0, 0, 0], buttons=(True, False)), q, DT)
    assert c.mode == "position" and c.chain == "end_effector"
    c.step(ControlInput(axes=[0, 0, 0], buttons=(False, True)), q, DT)
    assert c.chain == "arm"
    c.step(ControlInput(axes=[0, 0, 0], mode="velocity", chain="end_effector"), q, DT)
    assert c.mode == "velocity" and c.chain == "end_effector"


def test_chain_button_without_sub_chain_is_ignored():
    youbot = dhkit.load_robot("youbot")
    c = Controller(youbot, "dls")
    c.step(ControlInput(axes=[0, 0, 0], buttons=(False, True)), youbot.home, DT)
    assert c.chain == "arm"
    with pytest.raises(InvalidParameterError, match="no end-effector"):
        c.set_chain("end_effector")


def test_end_effector_chain_drives_the_winch_and_holds_the_arm(knuckle):
    sub = knuckle.end_effector
    c = Controller(knuckle, "dls", mode="velocity", chain="end_effector")
    act = SimulatedActuators(knuckle)
    rope0, q0 = act.theta_sub.copy(), act.theta.copy()
    cmd = _settle(c, act, ControlInput(axes=[0.0, 0.0, 0.5]), 20)  # axes[2] drives the winch
    assert cmd.hold and cmd.reason == "chain is end_effector"
    np.testing.assert_array_equal(act.theta, q0)
    paid_out = act.theta_sub[0] - rope0[0]
    assert paid_out == pytest.approx(0.5 * sub.velocity_limit[0] * 20 * DT, rel=1e-9)
    # Its own input field drives it too, whatever the chain.
    c.set_chain("arm")
    before = act.theta_sub.copy()
    _settle(c, act, ControlInput(axes=[0, 0, 0], sub=[-1.0]), 10)
    assert act.theta_sub[0] == pytest.approx(before[0] - sub.velocity_limit[0] * 10 * DT)


def test_sub_chain_position_mode_spans_its_range(knuckle):
    sub = knuckle.end_effector
    c = Controller(knuckle, "dls")
    act = SimulatedActuators(knuckle)
    dt = 0.1  # [s] coarse ticks: the rope pays out 1 m/s from its home (5 m) to 40 m
    for _ in range(400):
        act.step(
            c.step(ControlInput(axes=[0, 0, 0], sub=[1.0]), act.theta, dt, theta_sub_a=act.theta_sub), dt
        )
    assert act.theta_sub[0] == pytest.approx(sub.upper[0])


def test_hold_keeps_last_command(knuckle):
    c = Controller(knuckle, "dls")
    first = c.step(ControlInput(axes=[0.02, 0, 0]), knuckle.home, DT)
    held = c.hold(first.q, DT)
    np.testing.assert_array_equal(held.q, first.q)
    assert held.hold and held.reason == "dead man" and not np.any(held.qdot)
    assert held.seq == first.seq + 1


def test_time_budget_bounds_the_solver(knuckle):
    """The solver gets at most the per-tick budget: half the tick by default, never its own limit's more."""
    spy = SpySolver(knuckle, time_limit=0.1)
    for budget, expected in ((None, 0.5 * DT), (0.003, 0.003), (1.0, 0.1)):
        c = Controller(knuckle, spy, time_budget=budget)
        c.step([0.1, 0, 0], knuckle.home, DT)
        request = spy.calls[-1]
        # The deadline was set from a perf_counter read just before the call, so it is at most this far away.
        import time

        assert request.deadline - time.perf_counter() <= expected


@pytest.mark.parametrize("mode", ["position", "velocity"])
def test_wild_solver_commands_stay_in_limits(robot, mode):
    c = Controller(robot, WildSolver(robot, seed=3), mode=mode)
    act = SimulatedActuators(robot)
    rng = np.random.default_rng(1)
    for _ in range(40):
        cmd = c.step(ControlInput(axes=rng.uniform(-1, 1, 3)), act.theta, DT)
        _check_command(robot, cmd, DT)
        act.step(cmd, DT)


def test_orientation_axes_reach_the_solver():
    youbot = dhkit.load_robot("youbot")
    spy = SpySolver(youbot)
    c = Controller(youbot, spy, orientation=True)
    c.step(ControlInput(axes=[0, 0, 0, 0.5, 0, 0]), youbot.home, DT)
    assert spy.calls[-1].rotation is not None
    c.step(ControlInput(axes=[0, 0, 0]), youbot.home, DT)  # a 3-axis device: no orientation
    assert spy.calls[-1].rotation is None
    off = Controller(youbot, spy)  # 5 joints: orientation is off by default
    off.step(ControlInput(axes=[0, 0, 0, 0.5, 0, 0]), youbot.home, DT)
    assert spy.calls[-1].rotation is None


def test_invalid_arguments(knuckle):
    with pytest.raises(InvalidParameterError, match="mode"):
        Controller(knuckle, "dls", mode="fast")
    c = Controller(knuckle, "dls")
    with pytest.raises(InvalidParameterError, match="dt"):
        c.step([0, 0, 0], knuckle.home, 0.0)
    with pytest.raises(InvalidParameterError, match="non-finite"):
        c.step([np.nan, 0, 0], knuckle.home, DT)
    with pytest.raises(InvalidParameterError, match="sub-chain"):
        Controller(knuckle, "dls", Mapping.for_robot(dhkit.load_robot("youbot")))


def _check_command(robot, cmd: Command, dt: float, q_prev=None) -> None:
    tol = 1e-9
    assert np.all(np.isfinite(cmd.q)) and np.all(np.isfinite(cmd.qdot))
    assert robot.within_limits(cmd.q), cmd.q
    assert np.all(np.abs(cmd.qdot) <= robot.velocity_limit * (1 + tol) + tol), cmd.qdot
    if q_prev is not None:
        assert np.all(np.abs(cmd.q - q_prev) <= robot.velocity_limit * dt * (1 + tol) + tol)
    if cmd.q_sub is not None:
        sub = robot.end_effector
        assert np.all(cmd.q_sub >= sub.lower - tol) and np.all(cmd.q_sub <= sub.upper + tol)
        assert np.all(np.abs(cmd.qdot_sub) <= sub.velocity_limit * (1 + tol) + tol)


def _solvers():
    out = []
    for name in available_solvers():
        out.append(name)
    return out


@pytest.mark.parametrize("solver_name", _solvers())
def test_property_no_command_leaves_the_limits(robot, solver_name):
    """Over random inputs, buttons, modes, chains and states, with every registered solver."""
    try:
        solver = make_solver(solver_name, robot, seed=0)
    except dhkit.DHKitError as exc:
        pytest.skip(f"solver {solver_name} is not usable here: {exc}")
    except ImportError as exc:  # a built-in whose optional dependency or module is missing
        pytest.skip(f"solver {solver_name} cannot be imported: {exc}")
    rng = np.random.default_rng(7)
    c = Controller(robot, solver, time_budget=0.004)
    theta = robot.home.copy()
    for _ in range(30):
        dt = float(rng.uniform(0.005, 0.1))
        axes = rng.uniform(-1.3, 1.3, int(rng.integers(0, 7)))  # out of range gets clipped
        s = ControlInput(
            axes=axes,
            buttons=tuple(rng.random(2) < 0.2),
            sub=rng.uniform(-1, 1, 1) if rng.random() < 0.5 else None,
        )
        if rng.random() < 0.3:  # the view reports something else than what was commanded
            theta = rng.uniform(robot.lower - 0.1, robot.upper + 0.1)
        q_prev = c.last_q
        cmd = c.step(s, theta, dt)
        _check_command(robot, cmd, dt, q_prev if cmd.mode == "position" else robot.clamp(theta))
        theta = cmd.q.copy()


def test_warm_up_solves_then_forgets(knuckle):
    spy = SpySolver(knuckle)
    c = Controller(knuckle, spy)
    c.step([0.1, 0, 0], knuckle.home, DT)
    before = len(spy.calls)
    c.warm_up()
    assert len(spy.calls) == before + 4 and c.last_q is None
