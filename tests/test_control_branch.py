"""The branch guard (issue 15): a position-mode arm stays on its branch, also on a busy machine.

The guard alone (dhkit/control/branch.py) on a two-link arm whose branches are easy to write down,
then the controller with every registered solver on the youBot's figure 8 and the knuckle crane,
while two busy processes keep both cores loaded (a solve cut by its budget must not hand over an
answer on another branch).
"""

from __future__ import annotations

import numpy as np
import pytest
from armutil import busy_processes, two_link

import dhkit
from dhkit.control import Controller, Mapping
from dhkit.control.branch import LOCAL_ITERATIONS, LOCAL_TRUST, BranchGuard, GuardLimits, local_refine
from dhkit.control.mapping import dexterous_configuration
from dhkit.devices.script import default_period, make_path
from dhkit.solvers.base import Solver, available_solvers, make_solver

DT = 0.02  # [s] the server's default tick
TRACK = 0.05  # [m] the bound: after reaching the path the commanded tool stays this close
REACHED = 0.01  # [m] the arm has reached the path once its commanded tool is this close to its target


# Two links of 1 m in the plane; the shoulder may only turn from 0 to 90 deg, so the elbow-down
# branch (elbow < 0) cannot reach targets near the y axis that elbow-up reaches.
@pytest.fixture(scope="module")
def twolink():
    return two_link((0.0, 90.0))


def _branches(angle: float, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """The two-link arm's elbow-down and elbow-up joints ``(2,)`` for the point at polar (angle, radius)."""
    elbow = np.arccos(radius**2 / 2.0 - 1.0)  # law of cosines with two unit links
    half = elbow / 2.0
    return np.array([angle + half, -elbow]), np.array([angle - half, elbow])


def _guard(robot):
    return BranchGuard(robot, GuardLimits.for_robot(robot, 1e-3))


def _target(robot, q):
    return robot.fk_batch(np.asarray(q, dtype=float)[None])[0]


# ---- the guard alone --------------------------------------------------------------------------------
def test_a_near_answer_is_handed_over(twolink):
    down, _ = _branches(np.radians(40), 1.5)
    answer = down + np.radians([0.5, -0.5])
    verdict = _guard(twolink).check(down, _target(twolink, answer), answer, cut=False,
                                    max_step=twolink.velocity_limit * DT)
    assert verdict.source == "solver"
    np.testing.assert_allclose(verdict.q, answer)


def test_an_answer_on_the_other_branch_is_refused_for_the_nearest(twolink):
    down, up = _branches(np.radians(40), 1.5)
    target = _target(twolink, up)
    for cut in (False, True):
        verdict = _guard(twolink).check(down, target, up, cut=cut, max_step=twolink.velocity_limit * DT)
        assert verdict.source == "local", verdict
        assert verdict.q[1] < 0  # still elbow down
        assert verdict.error < 1e-6  # and at the target: the nearest answer reaches it too
        assert verdict.event is None


def test_a_cut_solve_never_hands_over_a_worse_answer(twolink):
    down, _ = _branches(np.radians(40), 1.5)
    target = _target(twolink, down)
    worse = down + np.radians([1.0, 1.0])  # near, but further from the target than the last command
    verdict = _guard(twolink).check(down, target, worse, cut=True, max_step=twolink.velocity_limit * DT)
    assert verdict.source == "local"
    assert verdict.error <= 1e-9
    # not cut: the solver's own (near, continuous) answer is its business
    verdict = _guard(twolink).check(down, target, worse, cut=False, max_step=twolink.velocity_limit * DT)
    assert verdict.source == "solver"


def test_local_refine_stays_near_and_never_gets_worse(twolink):
    rng = np.random.default_rng(5)
    for _ in range(20):
        q0 = rng.uniform(twolink.lower, twolink.upper)
        target = rng.uniform(-2, 2, size=3) * [1, 1, 0]
        q, err = local_refine(twolink, q0, target)
        assert twolink.within_limits(q)
        assert err <= np.linalg.norm(_target(twolink, q0) - target) + 1e-12
        span = twolink.upper - twolink.lower
        assert np.all(np.abs(q - q0) <= LOCAL_ITERATIONS * LOCAL_TRUST * span + 1e-12)  # near: bounded steps


class BranchSolver(Solver):
    """Always answers on the two-link arm's elbow-up branch (as a global solver may)."""

    name = "elbow-up"

    def _solve(self, request):
        p = request.target
        _, up = _branches(np.arctan2(p[1], p[0]), min(np.hypot(p[0], p[1]), 1.999))
        return up, 1, "converged"


def test_a_change_of_branch_only_when_the_branch_cannot_reach_announced_and_slow(twolink):
    """Near the x axis both branches reach: the arm stays elbow down. Near the y axis only elbow up
    reaches: after the evidence ticks one ``branch_change`` event, a move at half the velocity limit,
    one ``branch_changed`` event, then tracking at the target."""
    mapping = Mapping(k_p=[2, 2, 2], x_w=[0, 0, 0], k_v=[0.1, 0.1, 0.1])
    controller = Controller(twolink, BranchSolver(twolink), mapping)
    down, _ = _branches(np.radians(30), 1.5)
    controller.sync(down)
    reachable = _target(twolink, down)
    for _ in range(30):
        cmd = controller.step(reachable / 2, None, DT)
        assert cmd.guard == "local" and cmd.q[1] < 0 and cmd.event is None
    assert np.linalg.norm(cmd.position - reachable) < 1e-6
    # the target turns on to 85 deg; elbow down needs the shoulder at angle + 41 deg, past its 90 deg limit
    events, cmds = [], []
    for k in range(400):
        angle = np.radians(min(30 + 0.5 * k, 85))
        target = 1.5 * np.array([np.cos(angle), np.sin(angle), 0.0])
        cmd = controller.step(target / 2, None, DT)
        cmds.append(cmd)
        if cmd.event:
            events.append((k, cmd.event))
    far = target
    assert [e for _, e in events] == ["branch_change", "branch_changed"]
    first = next(c for c in cmds if c.event == "branch_change")
    assert "cannot reach" in first.event_message
    # the evidence: the arm first went as near as its branch allows (shoulder on its 90 deg limit)
    assert cmds[0].guard == "local"
    changing = [c for c in cmds if c.guard == "branch_change"]
    assert len(changing) > 10
    speed = np.abs(np.array([c.qdot for c in changing])) / twolink.velocity_limit
    assert speed.max() <= 0.5 + 1e-9
    assert cmds[-1].q[1] > 0 and np.linalg.norm(cmds[-1].position - far) < 1e-3


def test_a_hold_or_velocity_mode_stops_a_change_of_branch(twolink):
    mapping = Mapping(k_p=[2, 2, 2], x_w=[0, 0, 0], k_v=[0.1, 0.1, 0.1])
    controller = Controller(twolink, BranchSolver(twolink), mapping)
    controller.sync(_branches(np.radians(30), 1.5)[0])
    for k in range(400):
        angle = np.radians(min(30 + 0.5 * k, 85))
        controller.step(0.75 * np.array([np.cos(angle), np.sin(angle), 0.0]), None, DT)
        if controller.branch_guard.changing:
            break
    assert controller.branch_guard.changing
    controller.hold(None, DT)
    assert not controller.branch_guard.changing


# ---- every solver, on a busy machine ------------------------------------------------------------------
@pytest.fixture(scope="module")
def busy_cores():
    """Two busy processes, one per core (a laptop compiling something), for this module's load tests."""
    with busy_processes() as procs:
        yield procs


# The paper's GA stops at a cost of 1 % of the workspace diagonal: 1.3 m on the crane, by design and
# far above the 50 mm asked here; with 0.01 % (13 mm) it runs into its time budget on every tick instead,
# which is the case the guard is for.
PARAMS = {("ga", "knuckle"): {"target_cost": 1e-4}}
CASES = {  # robot: (start, path seconds); the youBot starts at home (as `dhkit view` does)
    "youbot": ("home", 8.0),
    "knuckle": ("path", 10.0),  # its slow joints: from home the approach alone takes minutes
}


@pytest.mark.slow
@pytest.mark.parametrize("robot_name", list(CASES))
@pytest.mark.parametrize("solver", available_solvers())
def test_every_solver_stays_on_its_branch_under_load(busy_cores, robot_name, solver):
    """The issue's scenario without sockets: figure 8 at the default period and 50 Hz, the default
    per-tick budget (half the tick), both cores busy. Once the commanded tool has come within 10 mm
    of the path, it stays within 50 mm of its target on every tick."""
    assert all(p.poll() is None for p in busy_cores)
    robot = dhkit.load_robot(robot_name)
    mapping = Mapping.for_robot(robot)
    period = default_period(0.15, mapping.k_p, mapping.k_v, "position", "figure8")
    path = make_path("figure8", radius=0.15, period=period)
    controller = Controller(robot, make_solver(solver, robot, **PARAMS.get((solver, robot_name), {})), mapping)
    controller.warm_up()
    start, seconds = CASES[robot_name]
    controller.sync(robot.home if start == "home" else dexterous_configuration(robot))  # p(0) is x_w
    errors, q = [], []
    for k in range(int(seconds / DT)):
        cmd = controller.step(path(k * DT), None, DT)
        errors.append(float(np.linalg.norm(cmd.position - cmd.target)))
        q.append(cmd.q)
        assert cmd.event is None  # the path lies on one branch: never a change of branch
    errors = np.array(errors)
    reached = np.flatnonzero(errors < REACHED)
    assert reached.size, f"{solver} never reached the path (closest {errors.min():.3f} m)"
    after = errors[reached[0]:]
    worst = int(np.argmax(after)) + int(reached[0])
    assert after.max() < TRACK, (
        f"{solver} on {robot_name}: tick {worst} commanded the tool {after.max() * 1000:.0f} mm from its "
        f"target (joints {np.degrees(q[worst]).round(0).tolist()} deg); {int((after >= TRACK).sum())} ticks "
        f"beyond {TRACK * 1000:.0f} mm"
    )


class OffSolver(Solver):
    """Answers on the elbow-up branch, but 10 deg off the target: nearer than elbow down, not there."""

    name = "off"

    def _solve(self, request):
        p = request.target
        _, up = _branches(np.arctan2(p[1], p[0]) - np.radians(10), min(np.hypot(p[0], p[1]), 1.999))
        return up, 1, "converged"


def test_no_change_of_branch_to_an_answer_that_does_not_reach_either(twolink):
    """The other branch's answer is 0.7 m nearer than the best elbow-down one, yet 0.26 m off: the arm
    stays on its branch (a swing for a target it still misses is no reason to move)."""
    mapping = Mapping(k_p=[2, 2, 2], x_w=[0, 0, 0], k_v=[0.1, 0.1, 0.1])
    controller = Controller(twolink, OffSolver(twolink), mapping)
    controller.sync(_branches(np.radians(30), 1.5)[0])
    for k in range(300):
        angle = np.radians(min(30 + 0.5 * k, 85))
        cmd = controller.step(0.75 * np.array([np.cos(angle), np.sin(angle), 0.0]), None, DT)
        assert cmd.event is None and cmd.guard != "branch_change"
