"""The velocity guard (issue 19 item 1): in velocity mode the tool moves as commanded or less, never elsewhere.

The guard's rules alone (dhkit/control/velocity_guard.py) on a two-link arm whose boundary is easy to write
down, then the controller with every registered solver on the UR5e, the Panda, the iiwa 14 and the youBot,
driven across their workspace boundary and through the base axis (a singularity) at half and full stick,
while two busy processes keep both cores loaded: on every tick the commanded tool step is at most the
commanded one + 1 mm, never more than 90 deg off it, and consecutive commands differ by at most v_max dt.
"""

from __future__ import annotations

import numpy as np
import pytest
from armutil import busy_processes, two_link

import dhkit
from dhkit.control import Controller, Mapping
from dhkit.control.actuators import SimulatedActuators
from dhkit.control.branch import local_refine
from dhkit.control.mapping import ControlInput, dexterous_configuration
from dhkit.control.velocity_guard import BACKWARD, STEP_SLACK, VelocityGuard, damped_step, lagging, stream_limit
from dhkit.errors import InvalidParameterError
from dhkit.solvers.base import Solver, available_solvers, make_solver

DT = 0.02  # [s] the server's default tick

@pytest.fixture(scope="module")
def twolink():
    """Two links of 1 m in the plane, 90 deg/s each: the workspace boundary is the circle of radius 2."""
    return two_link((-170.0, 170.0))


def _tool(robot, q):
    return robot.fk_batch(np.asarray(q, dtype=float)[None])[0]


def _step_ok(robot, theta_a, q, commanded) -> tuple[bool, str]:
    """The issue's bound, measured: the tool step of ``q`` from ``theta_a`` against ``commanded`` (3,)."""
    step = _tool(robot, q) - _tool(robot, theta_a)
    length, wanted = np.linalg.norm(step), np.linalg.norm(commanded)
    backward = -float(step @ commanded) / wanted if wanted > 0 else 0.0
    text = f"step {length * 1e3:.2f} mm for {wanted * 1e3:.2f} mm, {backward * 1e3:.4f} mm backwards"
    return bool(length <= wanted + STEP_SLACK + 1e-12 and backward <= BACKWARD), text


# ---- rule 1: the command stream ---------------------------------------------------------------------
def test_stream_limit_keeps_within_a_tick_of_both_and_the_direction():
    rng = np.random.default_rng(3)
    max_step = np.array([0.1, 0.2, 0.05])
    for _ in range(200):
        theta_a = rng.uniform(-1, 1, 3)
        q_prev = theta_a + rng.uniform(-1, 1, 3) * max_step  # the joints lag the last command by up to a tick
        candidate = theta_a + rng.uniform(-3, 3, 3) * max_step
        q, shortened = stream_limit(theta_a, candidate, q_prev, max_step)
        assert np.all(np.abs(q - theta_a) <= max_step + 1e-12) and np.all(np.abs(q - q_prev) <= max_step + 1e-12)
        d, e = candidate - theta_a, q - theta_a
        assert np.linalg.norm(np.cross(d, e)) <= 1e-9 * np.linalg.norm(d) and d @ e >= 0  # along the same line
        assert shortened == (not np.allclose(q, candidate))
    inside = np.array([0.05, -0.1, 0.0])
    q, shortened = stream_limit(np.zeros(3), inside, inside, max_step)
    assert not shortened and np.array_equal(q, inside)


def test_stream_limit_with_joints_lagging_goes_as_near_the_joints_as_the_stream_allows():
    max_step = np.array([0.1, 0.1])
    # more than two ticks apart (the joints were moved): what they can reach wins, the command holds there
    q, _ = stream_limit(np.zeros(2), np.array([0.5, 0.0]), np.array([0.35, 0.02]), max_step)
    np.testing.assert_array_equal(q, [0.0, 0.0])
    # 1.5 ticks behind: the step starts one tick from the last command and stays within both reaches
    q, shortened = stream_limit(np.zeros(2), np.array([0.3, 0.05]), np.array([0.15, 0.0]), max_step)
    assert shortened
    np.testing.assert_allclose(q, [0.1, 0.05 / 6])  # from (0.05, 0): 1/6 of the way before joint 1 leaves its reach
    q, _ = stream_limit(np.zeros(2), np.zeros(2), np.array([0.15, 0.0]), max_step)  # a hold
    np.testing.assert_allclose(q, [0.05, 0.0])


# ---- rule 2: the step check -------------------------------------------------------------------------
def test_an_answer_that_moves_as_commanded_is_taken_as_it_is(twolink):
    theta_a = np.radians([20.0, 60.0])
    xdot = np.array([-0.05, 0.1, 0.0])  # [m/s]
    q, _ = local_refine(twolink, theta_a, _tool(twolink, theta_a) + xdot * DT)
    verdict = VelocityGuard(twolink).check(theta_a, q, xdot, DT, q_prev=theta_a)
    assert verdict.source == "solver" and verdict.reason == "" and verdict.event is None
    np.testing.assert_array_equal(verdict.q, q)


def test_an_answer_that_moves_the_tool_further_or_backwards_is_not_taken(twolink):
    theta_a = np.radians([20.0, 60.0])
    xdot = np.array([-0.05, 0.1, 0.0])
    max_step = twolink.velocity_limit * DT
    for candidate, words in ((theta_a + max_step, "for a commanded"),  # 50 mm for a commanded 2.2 mm
                             (None, "deg off the commanded direction")):
        if candidate is None:  # exactly the commanded step, backwards
            candidate, _ = local_refine(twolink, theta_a, _tool(twolink, theta_a) - xdot * DT)
        verdict = VelocityGuard(twolink).check(theta_a, candidate, xdot, DT, q_prev=theta_a)
        assert verdict.source != "solver" and words in verdict.reason, verdict.reason
        assert verdict.event is not None and verdict.event.event == "velocity_guard"
        assert _step_ok(twolink, theta_a, verdict.q, xdot * DT)[0]
    # an answer 0.9 mm longer than commanded, on the commanded line, is within the slack
    longer = xdot * DT * (1 + 0.9e-3 / np.linalg.norm(xdot * DT))
    ok = local_refine(twolink, theta_a, _tool(twolink, theta_a) + longer)[0]
    assert VelocityGuard(twolink).check(theta_a, ok, xdot, DT, q_prev=theta_a).source == "solver"


# ---- rule 3: the fallbacks, each alone and in their order ---------------------------------------------
def test_damped_step_follows_the_commanded_step(twolink):
    theta_a = np.radians([20.0, 60.0])
    xdot = np.array([-0.05, 0.1, 0.0])
    jump = theta_a + twolink.velocity_limit * DT
    verdict = VelocityGuard(twolink).check(theta_a, jump, xdot, DT, q_prev=theta_a)
    assert verdict.source == "damped"
    # away from the singularity a damped step goes nearly the commanded way and nearly as far
    step = verdict.step
    assert np.linalg.norm(step - xdot * DT) < 0.1 * np.linalg.norm(xdot * DT)


def test_slide_moves_along_the_boundary_never_out(twolink):
    """Stretched out along x (the boundary), told to go out and up: the slide alone moves the tool up,
    along the boundary, and never further out than the arm reaches."""
    theta_a = np.radians([0.0, 2.0])
    xdot = np.array([0.2, 0.05, 0.0])
    jump = theta_a + np.array([0.0, -1.0]) * twolink.velocity_limit * DT
    verdict = VelocityGuard(twolink, fallbacks=("slide",)).check(theta_a, jump, xdot, DT, q_prev=theta_a)
    assert verdict.source == "slide"
    assert verdict.step[1] > 0.5 * xdot[1] * DT  # it slides up
    assert np.linalg.norm(_tool(twolink, verdict.q)) <= 2.0  # on or inside the boundary
    assert _step_ok(twolink, theta_a, verdict.q, xdot * DT)[0]


def test_hold_when_no_fallback_passes(twolink):
    theta_a = np.radians([0.0, 0.0])  # stretched: nothing moves the tool further out
    xdot = np.array([0.2, 0.0, 0.0])
    jump = theta_a + np.array([1.0, 1.0]) * twolink.velocity_limit * DT
    for fallbacks in ((), ("damped", "slide")):
        verdict = VelocityGuard(twolink, fallbacks=fallbacks).check(theta_a, jump, xdot, DT, q_prev=theta_a)
        assert verdict.source in ("hold", *fallbacks)
        assert _step_ok(twolink, theta_a, verdict.q, xdot * DT)[0]
    verdict = VelocityGuard(twolink, fallbacks=()).check(theta_a, jump, xdot, DT, q_prev=theta_a)
    assert verdict.source == "hold" and np.array_equal(verdict.q, theta_a)
    with pytest.raises(InvalidParameterError, match="fallbacks"):
        VelocityGuard(twolink, fallbacks=("wiggle",))


def test_damped_step_never_pushes_a_joint_through_its_limit(twolink):
    """On the shoulder's 170 deg limit, told to go where more shoulder would take the tool: the damped
    step leaves the shoulder out (active set) and serves what the elbow can, rather than a step the clamp
    would cut to a different one."""
    theta_a = np.radians([170.0, 30.0])
    tangent = np.cross([0.0, 0.0, 1.0], _tool(twolink, theta_a))  # where more shoulder turns the tool
    xdot = 0.1 * tangent / np.linalg.norm(tangent)
    jac = twolink.jacobian(theta_a)[:3]
    free = (np.array([True, True]), np.array([False, True]))  # the shoulder cannot go up
    assert damped_step(jac, xdot * DT)[0] > 0  # unconstrained, the shoulder would go on up
    du = damped_step(jac, xdot * DT, free)
    assert du[0] == 0.0 and du[1] != 0.0
    assert (jac @ du) @ xdot > 0  # the elbow alone still moves the tool forwards
    jump = theta_a - twolink.velocity_limit * DT
    verdict = VelocityGuard(twolink, fallbacks=("damped",)).check(theta_a, jump, xdot, DT, q_prev=theta_a)
    assert verdict.source == "damped" and verdict.q[0] == pytest.approx(theta_a[0])
    assert verdict.step @ xdot > 0 and _step_ok(twolink, theta_a, verdict.q, xdot * DT)[0]


# ---- rule 4: the events -----------------------------------------------------------------------------
def test_one_event_when_the_guard_steps_in_and_one_when_it_stands_back(twolink):
    guard = VelocityGuard(twolink)
    theta_a = np.radians([20.0, 60.0])
    xdot = np.array([-0.05, 0.1, 0.0])
    good = local_refine(twolink, theta_a, _tool(twolink, theta_a) + xdot * DT)[0]
    jump = theta_a + twolink.velocity_limit * DT
    events = []
    for k in range(60):
        candidate = jump if 5 <= k < 10 or k == 12 else good
        verdict = guard.check(theta_a, candidate, xdot, DT, q_prev=theta_a)
        if verdict.event:
            events.append((k, verdict.event.event))
    clear_ticks = round(guard.clear_seconds / DT)
    assert events == [(5, "velocity_guard"), (12 + clear_ticks, "velocity_guard_clear")]
    assert guard.guarded == 6
    guard.check(theta_a, jump, xdot, DT, q_prev=theta_a)
    assert guard.active
    guard.reset()
    assert not guard.active and guard.guarded == 0


class JumpSolver(Solver):
    """Answers every velocity step with a configuration a quarter turn away (a branch jump)."""

    name = "jump"

    def _solve(self, request):
        return request.q_seed + 0.5 * np.pi, 1, "converged"


def test_controller_guards_every_velocity_step_and_announces_it(twolink):
    """A solver that always jumps: every command is the guard's, inside the issue's bounds; the status
    event comes once; a released stick holds; reset and sync forget the guard."""
    mapping = Mapping(k_p=[1, 1, 1], x_w=[1.0, 1.0, 0.0], k_v=[0.2, 0.2, 0.2])
    controller = Controller(twolink, JumpSolver(twolink), mapping, mode="velocity")
    controller.sync(np.radians([20.0, 60.0]))
    theta_a = controller.last_q
    cmds = []
    for _ in range(20):
        cmd = controller.step(ControlInput(axes=np.array([-0.5, 0.5, 0.0])), theta_a, DT)
        assert cmd.guard in ("damped", "slide", "hold") and "solver's answer" in cmd.reason
        assert _step_ok(twolink, theta_a, cmd.q, cmd.xdot * DT)[0]
        theta_a = np.array(cmd.q)
        cmds.append(cmd)
    assert [c.event for c in cmds if c.event] == ["velocity_guard"]
    held = controller.step(ControlInput(axes=np.zeros(3)), theta_a, DT)
    assert held.hold and np.array_equal(held.q, theta_a)
    assert controller.velocity_guard.active
    controller.sync(theta_a)
    assert not controller.velocity_guard.active


# ---- every solver, every robot, on a busy machine --------------------------------------------------------
@pytest.fixture(scope="module")
def busy_cores():
    """Two busy processes, one per core, for this module's load test."""
    with busy_processes() as procs:
        yield procs


ROBOTS = ("ur5e", "panda", "iiwa14", "youbot")
TICKS = 12  # per case: the boundary is two ticks away, so most ticks push against it
INSET_TICKS = 2.0  # the start's distance inside the boundary, in ticks at half stick
BUDGET = 0.004  # [s] per solve: small, so that some solves are cut (the answers the guard is for)
SPEEDS = {"half stick": (0.5, None), "full stick": (1.0, 0.05)}  # deflection, actuator lag [s] (None: exact)
PARAMS = {"ga": {"max_generations": 20}, "dls": {"restarts": 1}, "placo-best": {"restarts": 2},
          "memetic": {"archive_size": 2000}}  # small settings: the per-tick budget is what the test is about


def _outward(robot, x_w) -> np.ndarray:
    """The horizontal direction from the base axis to ``x_w`` (unit ``(3,)``)."""
    radial = np.array([x_w[0], x_w[1], 0.0])
    return radial / np.linalg.norm(radial)


def _scenarios(robot):
    """``{name: (q0, input(k, speed) -> axes (3,))}``: out across the boundary along a line, a circle
    starting outwards, and inwards through the base axis (a singularity of the shoulder)."""
    mapping = Mapping.for_robot(robot)
    q_dex = dexterous_configuration(robot)
    out = _outward(robot, mapping.x_w)
    up = np.array([0.0, 0.0, 1.0])
    side = np.cross(up, out)
    far = mapping.x_w + 3 * robot.workspace.reach * out
    q_edge = local_refine(robot, q_dex, far, iterations=80)[0]
    inset = INSET_TICKS * 0.5 * float(np.min(mapping.k_v)) * DT  # [m]
    q_in = local_refine(robot, q_edge, _tool(robot, q_edge) - inset * out, iterations=40)[0]
    x_axis = np.array([0.0, 0.0, mapping.x_w[2]]) + 0.03 * out
    q_axis = local_refine(robot, q_dex, x_axis, iterations=80)[0]
    omega = 2 * np.pi / (TICKS * DT)  # one turn per case
    return {
        "line out": (q_in, lambda k, v: v * (out + 0.3 * side) / np.linalg.norm(out + 0.3 * side)),
        "circle": (q_in, lambda k, v: v * (np.cos(omega * k * DT) * out + np.sin(omega * k * DT) * side)),
        "through the axis": (q_axis, lambda k, v: -v * out),
    }


@pytest.fixture(scope="module")
def cases():
    built = {}
    for name in ROBOTS:
        robot = dhkit.load_robot(name)
        built[name] = (robot, _scenarios(robot))
    return built


@pytest.mark.parametrize("robot_name", ROBOTS)
@pytest.mark.parametrize("solver", available_solvers())
def test_every_solver_moves_the_tool_as_commanded_under_load(busy_cores, cases, robot_name, solver):
    """On every tick of every scenario and speed: the command's tool step from the measured joints is at
    most the commanded step + 1 mm and at most 90 deg off it; consecutive commands within v_max dt."""
    assert all(p.poll() is None for p in busy_cores)
    robot, scenarios = cases[robot_name]
    controller = Controller(robot, make_solver(solver, robot, **PARAMS.get(solver, {})), mode="velocity",
                            time_budget=BUDGET)
    max_step = robot.velocity_limit * DT
    failures, lags = [], []
    for scenario, (q0, axes) in scenarios.items():
        for speed, (deflection, lag) in SPEEDS.items():
            actuators = SimulatedActuators(robot, lag=lag, q0=q0)
            controller.reset()
            controller.sync(q0)
            theta_a, q_prev = actuators.theta, None
            for k in range(TICKS):
                cmd = controller.step(ControlInput(axes=axes(k, deflection), mode="velocity"), theta_a, DT)
                ok, text = _step_ok(robot, theta_a, cmd.q, cmd.xdot * DT)
                jump = 0.0 if q_prev is None else float(np.max(np.abs(cmd.q - q_prev) / max_step))
                behind = lagging(theta_a, q_prev, max_step)
                lags.append(behind)
                if behind and not ok:  # the stream cannot reach theta_a: as near to it as one tick allows
                    ok = cmd.guard == "hold" and np.allclose(cmd.q, stream_limit(theta_a, theta_a, q_prev, max_step)[0])
                if not ok or jump > 1 + 1e-9:
                    failures.append(f"{scenario}, {speed}, tick {k}: {text}; command step {jump:.3f} v_max dt "
                                    f"({cmd.guard}: {cmd.reason})")
                q_prev = np.array(cmd.q)
                theta_a, _ = actuators.step(cmd, DT)
    assert not failures, f"{solver} on {robot_name}:\n" + "\n".join(failures[:10])
    assert sum(lags) <= 0.05 * len(lags)  # the lagging joints stay mostly within a tick of the command
