"""Property: over random inputs, start poses and EVERY registered solver, in both modes, no commanded
configuration is in a keep-out zone and no commanded step passes through one.

Robots: a 3-joint arm between a wall, a post and a floor (zones it keeps running into), the UR5e on its
floor (6 joints, orientation on), and the knuckle crane with its deck and bridge plus a sea surface for
the hook, a container stack on the deck and a mast (the winch driven too). Starts are clear poses a little
short of a zone; ticks of 20 to 300 ms make short and long steps. Solvers get a small time budget and a fixed
seed; the controller's guarantees do not depend on how good their answers are.
"""

from __future__ import annotations

import inspect
from importlib import resources

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import dhkit
from dhkit.control import ControlInput, Controller, SimulatedActuators
from dhkit.model.robot import robot_from_string
from dhkit.solvers import available_solvers, get_solver_class, make_solver

STEPS = 20
MAX_EXAMPLES = 12

ARM = """<?xml version="1.0"?>
<robot name="caged">
  <kinematics convention="standard" angle="deg" length="m">
    <joint name="j1" type="revolute" theta="0" d="0.4" a="0" alpha="90" min="-170" max="170" velocity="120"/>
    <joint name="j2" type="revolute" theta="0" d="0" a="0.5" alpha="0" min="-170" max="170" velocity="120"/>
    <joint name="j3" type="revolute" theta="0" d="0" a="0.5" alpha="0" min="-170" max="170" velocity="120"/>
  </kinematics>
  <keepout name="wall" type="box" xyz="0.75 0 0.5" size="0.06 2 2"/>
  <keepout name="post" type="cylinder" xyz="-0.3 -0.5 0" radius="0.08" length="3"/>
  <keepout name="floor" type="halfspace" xyz="0 0 0" normal="0 0 1"/>
</robot>
"""


def _robots():
    crane_xml = (resources.files("dhkit.robots") / "knuckle.xml").read_text().replace(
        "</robot>", '<keepout name="sea" type="halfspace" xyz="0 0 -14" normal="0 0 1" applies="hook"/>'
        '<keepout name="stack" type="box" xyz="22 -10 4" size="10 12 8"/>'
        '<keepout name="mast" type="cylinder" xyz="-12 12 10" radius="1.5" length="20"/></robot>')
    return {"caged": robot_from_string(ARM), "ur5e": dhkit.load_robot("ur5e"), "knuckle": robot_from_string(crane_xml)}


ROBOTS = _robots()
SEEN: dict[str, dict[str, int]] = {}  # per robot, over every solver: clear starts, commands, cut commands


def _solver(name, robot):
    cls = get_solver_class(name)
    accepted = inspect.signature(cls.__init__).parameters
    params = {"seed": 3}
    if "max_generations" in accepted:
        params["max_generations"] = 8
    return make_solver(name, robot, **params)


def _clear(robot, q, q_sub):
    return robot.keepout.hits(q, q_sub=q_sub) == ()


@pytest.mark.slow
@pytest.mark.parametrize("solver_name", available_solvers())
@pytest.mark.parametrize("robot_name", sorted(ROBOTS))
def test_no_command_in_or_through_a_zone(solver_name, robot_name):
    robot = ROBOTS[robot_name]
    ko = robot.keepout
    solver = _solver(solver_name, robot)
    sub = robot.end_effector
    seen = SEEN.setdefault(robot_name, {"runs": 0, "commands": 0, "cut": 0})

    rng = np.random.default_rng(11)
    pool = robot.lower + (robot.upper - robot.lower) * (0.05 + 0.9 * rng.random((400, robot.n)))

    @settings(max_examples=MAX_EXAMPLES, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
    @given(
        mode=st.sampled_from(["position", "velocity"]),
        dt=st.sampled_from([0.02, 0.1, 0.3]),  # a slow tick makes long steps: the stage must cut those too
        pick=st.integers(0, 10_000),
        backoff=st.floats(0.0, 0.05),
        rope=st.floats(0.0, 1.0),
        inputs=st.lists(st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4), min_size=3, max_size=3),
        chain_winch=st.booleans(),
    )
    def run(mode, dt, pick, backoff, rope, inputs, chain_winch):
        # the start: a clear pose a little short of a zone, on the way from a clear pose to one inside
        q_sub0 = None if sub is None else sub.lower + (sub.upper - sub.lower) * np.array([0.05 + 0.4 * rope])
        pen = ko.penetration_batch(pool, q_sub=q_sub0)
        clear, inside = pool[pen == 0], pool[pen > 0]
        if not len(clear) or not len(inside):
            return
        a, b = clear[pick % len(clear)], inside[(pick // 7) % len(inside)]
        hit = ko.segment_hit(a, b, q_sub0, q_sub0)
        q0 = a + max(0.0, hit[0] - backoff) * (b - a)
        if not _clear(robot, q0, q_sub0):
            return
        seen["runs"] += 1
        ctl = Controller(robot, solver, mode=mode, time_budget=0.01)
        act = SimulatedActuators(robot, q0=q0, q_sub0=q_sub0)
        prev_q, prev_sub = q0, q_sub0
        for k in range(STEPS):
            axes = np.array(inputs[k % len(inputs)])
            s = ControlInput(axes[:3], sub=axes[3:4] if (sub is not None and chain_winch) else None)
            cmd = ctl.step(s, act.theta, dt, theta_sub_a=act.theta_sub)
            q_sub = None if cmd.q_sub is None else np.array(cmd.q_sub)
            assert _clear(robot, cmd.q, q_sub), (k, cmd)
            # the step from where it started (the actuators follow exactly: that is both modes' reference)
            _, pen, _ = ko.path_penetration(prev_q, cmd.q, prev_sub, q_sub)
            assert pen.max() <= 1e-9, (k, cmd)
            act.step(cmd, dt)
            prev_q, prev_sub = np.array(cmd.q), q_sub
            seen["commands"] += 1
            seen["cut"] += bool(cmd.keepout)

    runs = seen["runs"]
    run()
    assert seen["runs"] - runs >= 3, seen  # clear starts were found and driven


def test_the_property_was_not_vacuous():
    """Over the solvers, each robot had commands cut at a zone (the paper's GA, in velocity mode, hardly moves
    a crane in 20 ticks: the other solvers make up for it)."""
    if len(SEEN) < len(ROBOTS):
        pytest.skip("run with the property test above")
    for name, seen in SEEN.items():
        assert seen["cut"] >= 5 and seen["commands"] >= 100, (name, seen)
