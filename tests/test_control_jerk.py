"""Jerk-limited shaping (dhkit.control.jerk, the shaping stage, the at-sea shapers): every command stream keeps
the speed, acceleration AND jerk limits, a position step stops on its target, robots without jerk limits as before.

The limits are checked on the sampled command stream, as the sea report counts them: the speed ``qdot_k``
(position mode ``(q_k - q_k-1) / dt``), its change ``qdot_k - qdot_k-1 <= acceleration * dt`` and that change's
change ``<= jerk * dt^2``. The discrete-time tolerance: a relative 1e-6 and 1e-9 absolute (floating point); the
shaper itself plans with 90 % of the acceleration and jerk limits, so nothing is hidden in the tolerance.
"""

from __future__ import annotations

import re
from importlib.resources import files

import numpy as np
import pytest

from dhkit.control import ControlInput, Controller, SimulatedActuators
from dhkit.control.compensation import Compensator, LimitShaper
from dhkit.control.jerk import JerkShaper
from dhkit.model.robot import robot_from_string
from dhkit.sea.vessel import VesselState
from dhkit.sim.plant import ServoReference

DT = 0.02  # [s]
# the knuckle crane's derived jerk limits (robots/knuckle.xml's source, docs/robot-format.md)
KNUCKLE_JERK = {"slew": "4.8", "main_boom": "4", "knuckle": "5", "telescope": "0.5", "rope": "4"}


def knuckle_text(jerk: bool = True, zones: bool = True) -> str:
    text = (files("dhkit.robots") / "knuckle.xml").read_text()
    if jerk:
        for name, value in KNUCKLE_JERK.items():
            text = re.sub(rf'(<joint name="{name}"[^>]*?)(\s*/>)', rf'\1 jerk="{value}"\2', text)
    if not zones:
        text = re.sub(r"<keepout [^>]*/>", "", text)
    return text


@pytest.fixture(scope="module")
def jerky():
    return robot_from_string(knuckle_text(zones=False), "knuckle_jerk.xml")


@pytest.fixture(scope="module")
def plain():
    return robot_from_string(knuckle_text(jerk=False, zones=False), "knuckle.xml")


def excess(chain, qdots, dt: float) -> tuple[float, float, float]:
    """The worst share of the speed, acceleration and jerk limit ``(k,)`` the stream ``qdots`` ``(T, k)`` uses."""
    qd = np.asarray(qdots, float)
    tol = lambda limit, scale: limit * scale * (1 + 1e-6) + 1e-9  # noqa: E731
    speed = np.max(np.abs(qd) / tol(chain.velocity_limit, 1.0))
    acc = np.max(np.abs(np.diff(qd, axis=0)) / tol(chain.acceleration_limit, dt))
    jerk = np.max(np.abs(np.diff(qd, 2, axis=0)) / tol(chain.jerk_limit, dt * dt))
    return float(speed), float(acc), float(jerk)


def _session(robot, ctl, rng, ticks: int, vessel=None):
    """Random steps and sticks in both modes, releases and holds; the commands' (arm, winch) speed streams."""
    act = SimulatedActuators(robot)
    arm, sub, s = [], [], np.zeros(3)
    for k in range(ticks):
        if vessel is not None:
            ctl.receive_vessel(vessel(k * DT))
        if k % 90 == 0:
            s = rng.uniform(-1, 1, 3) * (rng.random() < 0.8)  # a step of the stick (or a release)
        if k % 300 == 150:
            ctl.mode = "velocity" if ctl.mode == "position" else "position"
        if 40 <= k % 200 < 55:
            cmd = ctl.hold(act.theta, DT, theta_sub_a=act.theta_sub)
        else:
            stick = s + (0.2 * np.sin(0.05 * k) if k % 180 > 120 else 0.0)  # a moving stick now and then
            cmd = ctl.step(ControlInput(stick, sub=np.array([np.sign(s[0])])), act.theta, DT,
                           theta_sub_a=act.theta_sub)
        act.step(cmd, DT)
        arm.append(cmd.qdot)
        sub.append(cmd.qdot_sub)
        assert np.all(cmd.q >= robot.lower - 1e-12) and np.all(cmd.q <= robot.upper + 1e-12)
    return np.array(arm), np.array(sub)


def test_on_fixed_ground_every_command_stream_keeps_speed_acceleration_and_jerk(jerky):
    ctl = Controller(jerky)
    rng = np.random.default_rng(7)
    arm, sub = _session(jerky, ctl, rng, 900)
    assert np.abs(np.diff(arm, axis=0)).max() > 0  # it moved
    for chain, stream in ((jerky, arm), (jerky.end_effector, sub)):
        speed, acc, jerk = excess(chain, stream, DT)
        assert speed <= 1.0 and acc <= 1.0 and jerk <= 1.0, (chain, speed, acc, jerk)
        assert jerk > 0.5  # the limit is what bounds it (the test can fail)


@pytest.mark.parametrize("mode", ["position", "velocity"])
def test_at_sea_every_command_stream_keeps_speed_acceleration_and_jerk(jerky, mode):
    ctl = Controller(jerky, mode=mode)
    ctl.set_compensation(Compensator(jerky, "tip+winch"))
    assert isinstance(ctl.compensation.arm_shaper, JerkShaper) and isinstance(ctl.compensation.winch_shaper, JerkShaper)

    def vessel(t):
        w = 2 * np.pi / 9.0
        pose = np.array([0.0, 0.0, 0.8 * np.sin(w * t), 0.02 * np.sin(0.8 * w * t), 0.01 * np.cos(w * t), 0.0])
        rate = np.array([0.0, 0.0, 0.8 * w * np.cos(w * t), 0.016 * w * np.cos(0.8 * w * t),
                         -0.01 * w * np.sin(w * t), 0.0])
        return VesselState(t, pose, rate)

    arm, sub = _session(jerky, ctl, np.random.default_rng(11), 450, vessel)
    assert ctl.compensation.ticks > 0
    for chain, stream in ((jerky, arm), (jerky.end_effector, sub)):
        speed, acc, jerk = excess(chain, stream, DT)
        assert speed <= 1.0 and acc <= 1.0 and jerk <= 1.0, (chain, speed, acc, jerk)


def _step_overshoot(robot, shaped: bool) -> tuple[np.ndarray, np.ndarray]:
    """A position-mode step (the guard's choice 0.5 rad / 0.5 m from home on every arm joint) through the speed
    stage (and the shaping stage), followed by the plant's servo reference (velocity and acceleration limits,
    as the MuJoCo plant's): how far each joint runs past the step's end ``(n,)``, and ``v^2 / 2a`` of its peak
    commanded speed ``(n,)``."""
    from dhkit.control.mapping import Mapping
    from dhkit.control.stages import Setup
    from dhkit.control.stages.shaping import ShapingStage
    from dhkit.control.stages.solve import SpeedStage
    from dhkit.control.tick import Tick

    setup = Setup(robot, None, Mapping.for_robot(robot), False, None, (2,))
    speed, shaping = SpeedStage(setup), ShapingStage(setup)
    servo = ServoReference(robot.home, robot.lower, robot.upper, robot.velocity_limit, robot.acceleration_limit)
    goal = np.clip(robot.home + 0.5, robot.lower, robot.upper)
    q, peak, top = robot.home.copy(), robot.home.copy(), np.zeros(robot.n)
    for seq in range(1, int(15.0 / DT)):
        tick = Tick(source="input", seq=seq, t=seq * DT, dt=DT, mode="position", chain="arm", theta_a=servo.q,
                    q_last=q, wanted=goal, speed_limit=robot.velocity_limit)
        tick = speed.run(tick)
        if shaped:
            tick = shaping.run(tick)
        q = tick.q
        top = np.maximum(top, np.abs(tick.qdot))
        servo.command(tick.q, tick.qdot, DT)
        for _ in range(2):
            servo.advance(DT / 2)
        peak = np.maximum(peak, servo.q)
    assert np.allclose(q, goal) and np.allclose(servo.q, goal, atol=1e-6)
    return peak - goal, top ** 2 / (2 * robot.acceleration_limit)


def test_a_position_step_stops_on_its_target_where_the_old_stream_overshot_by_v2_over_2a(jerky, plain):
    old, bound = _step_overshoot(plain, shaped=False)  # today's stream (a robot without jerk limits)
    new, _ = _step_overshoot(jerky, shaped=True)
    # the command stops at once, the servo cannot: it runs on by about v^2/2a (slew, knuckle, telescope: 95-99 %)
    assert np.sum(old > 0.9 * bound) >= 3, (old, bound)
    assert np.all(new < 1e-6 * bound + 1e-9), (new, bound)  # a jerk-limited stream stops on its target


def test_a_robot_without_jerk_limits_is_shaped_as_before(plain, jerky):
    ctl = Controller(plain)
    assert ctl.stage("shaping").arm is None
    ctl.set_compensation(Compensator(plain, "tip+winch"))
    shaper = ctl.compensation.arm_shaper
    assert type(shaper) is LimitShaper and type(ctl.compensation.winch_shaper) is LimitShaper
    jc = Controller(jerky)
    assert isinstance(jc.stage("shaping").arm, JerkShaper)


def test_a_hold_brakes_within_the_limits_and_then_stays(jerky):
    ctl = Controller(jerky, mode="velocity")
    act = SimulatedActuators(jerky)
    for _ in range(100):
        act.step(ctl.step(ControlInput(np.array([0.8, 0.0, 0.0])), act.theta, DT), DT)
    moving = np.abs(act.thetadot).max()
    speeds = []
    for _ in range(300):
        cmd = ctl.hold(act.theta, DT)
        act.step(cmd, DT)
        speeds.append(cmd.qdot)
        assert cmd.hold
    assert moving > 0 and np.abs(speeds[0]).max() > 0  # it brakes (no stop at once) ...
    assert not np.any(speeds[-1])  # ... to rest
    assert max(excess(jerky, np.array(speeds), DT)) <= 1.0
