"""The MuJoCo plant: generated from the D-H table, servos within limits, the hook a real pendulum."""

import numpy as np
import pytest

from dhkit.control.controller import Command
from dhkit.errors import InvalidParameterError
from dhkit.model.robot import load_robot, robot_from_string
from dhkit.sim.mjcf import build_mjcf
from dhkit.sim.plant import MujocoPlant

G = 9.81


def _command(robot, q, q_sub=None, mode="position"):
    n = robot.n
    return Command(seq=1, t=0.0, dt=0.02, mode=mode, chain="arm", q=np.asarray(q, float), qdot=np.zeros(n),
                   position=np.zeros(3), q_sub=None if q_sub is None else np.asarray(q_sub, float),
                   qdot_sub=None if q_sub is None else np.zeros(len(q_sub)))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["knuckle", "youbot", "scara"])
def test_tip_at_rest_equals_fk_on_100_configurations(name):
    robot = load_robot(name)
    rng = np.random.default_rng(11)
    worst = 0.0
    for q in rng.uniform(robot.lower, robot.upper, size=(100, robot.n)):
        plant = MujocoPlant(robot, q0=q)
        plant.advance(0.2)  # at rest, the hook hanging: the servos hold q against its weight
        worst = max(worst, float(np.linalg.norm(plant.tool_position() - robot.position(q))))
        if robot.mount is None:  # fixed ground: earth is the robot frame
            assert np.allclose(plant.state().tip, plant.tool_position())
        else:  # a vessel at rest: earth = mount placement x robot frame
            want = robot.mount.placement @ np.append(robot.position(q), 1.0)
            assert np.linalg.norm(plant.state().tip - want[:3]) < 1e-3
    assert worst < 1e-3


def test_servo_honours_velocity_and_acceleration_limits():
    robot = load_robot("knuckle")
    plant = MujocoPlant(robot)
    target = robot.home.copy()
    target[0] = robot.upper[0]  # a long slew
    cmd = _command(robot, target)
    speeds, accels, prev = [], [], plant.thetadot
    for _ in range(300):
        plant.step(cmd, 0.02)
        v = plant.thetadot
        speeds.append(np.abs(v))
        accels.append(np.abs(v - prev) / 0.02)
        prev = v
    speeds, accels = np.array(speeds), np.array(accels)
    assert np.all(speeds <= robot.velocity_limit * 1.02 + 1e-9)
    assert np.all(accels <= robot.acceleration_limit * 1.1 + 1e-6)
    assert speeds[:, 0].max() > 0.95 * robot.velocity_limit[0]  # it did use the full speed
    # from rest it needs v/a seconds to reach full speed: not faster
    t_full = int(np.argmax(speeds[:, 0] > 0.9 * robot.velocity_limit[0])) * 0.02
    assert t_full >= 0.85 * robot.velocity_limit[0] / robot.acceleration_limit[0]


@pytest.mark.slow
@pytest.mark.parametrize("length", [5.0, 20.0, 40.0])
def test_small_swing_period_is_the_pendulum_period(length):
    robot = load_robot("knuckle")
    plant = MujocoPlant(robot, q_sub0=[length])
    plant.set_swing([0.02, 0.0])
    expected = 2 * np.pi * np.sqrt(length / G)
    xs, ts = [], []
    while plant.t < 2.2 * expected + 1.0:
        plant.advance(plant.timestep)
        xs.append(plant.state().swing[0])
        ts.append(plant.t)
    xs, ts = np.array(xs), np.array(ts)
    down = np.flatnonzero((xs[:-1] > 0) & (xs[1:] <= 0))  # downward zero crossings, interpolated
    crossings = ts[down] + (ts[down + 1] - ts[down]) * xs[down] / (xs[down] - xs[down + 1])
    period = float(np.mean(np.diff(crossings)))
    assert abs(period - expected) / expected < 0.02
    assert abs(plant.state().rope_length - length) < 1e-3


def test_payload_swings_with_the_hook_and_reports_its_angle():
    robot = load_robot("knuckle")
    plant = MujocoPlant(robot, q_sub0=[10.0], payload_mass=2000.0)
    plant.set_swing([0.0, 0.05])
    st = plant.state()
    assert st.swing_angle == pytest.approx(0.05, abs=1e-6)
    assert np.linalg.norm(st.tip - st.hook) == pytest.approx(10.0, abs=1e-6)
    plant.advance(1.0)
    assert abs(plant.state().swing[1]) < 0.05  # it is swinging back


def test_fixed_ground_without_mount_and_bad_parameters():
    robot = load_robot("scara")
    model = build_mjcf(robot)
    assert model.vessel_joints == () and model.swing_joints == ()
    with pytest.raises(InvalidParameterError, match="hook_mass"):
        MujocoPlant(load_robot("knuckle"), hook_mass=-1)
    with pytest.raises(InvalidParameterError, match="timestep"):
        MujocoPlant(robot, timestep=0.5)


def test_attached_sub_chain_turns_with_the_arm():
    xml = """<robot name="grip"><kinematics convention="standard" angle="deg" length="m">
      <joint name="a" type="revolute" theta="0" d="0.3" a="0.5" alpha="0" velocity="90"/>
      <joint name="b" type="revolute" theta="0" d="0" a="0.4" alpha="0" velocity="90"/></kinematics>
      <end_effector name="finger" attach="tool" orientation="attached">
      <joint name="f" type="prismatic" theta="0" d="0" a="0.05" alpha="0" min="0" max="0.04" velocity="0.1"/>
      </end_effector></robot>"""
    robot = robot_from_string(xml)
    q = np.array([0.4, -0.7])
    plant = MujocoPlant(robot, q0=q, q_sub0=[0.02])
    plant.advance(0.1)
    want = robot.end_effector.pose(robot, q, [0.02]).tool_position
    assert np.linalg.norm(plant.hook_position() - want) < 1e-6


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_velocity_mode_plant_moves_at_the_commanded_speed(axis):
    """The plant follows the command, it adds no catch-up of its own (it used to deliver 1.26-1.38x the
    commanded tip speed): tip speed and joint speeds equal the command's within 1 % once under way."""
    from dhkit.control.controller import Controller
    from dhkit.control.mapping import ControlInput

    robot = load_robot("knuckle")
    ctrl = Controller(robot, "dls", mode="velocity")
    plant = MujocoPlant(robot, q0=ctrl.solver.position(ctrl.mapping.x_w, q_seed=robot.home).q)
    ctrl.sync(plant.theta, plant.theta_sub)
    stick = np.zeros(3)
    stick[axis] = 0.5
    dt, tips, xdot, qdot, thetadot = 0.05, [], [], [], []
    for _ in range(80):
        cmd = ctrl.step(ControlInput(axes=stick), plant.theta, dt, theta_sub_a=plant.theta_sub)
        plant.step(cmd, dt)
        tips.append(plant.tool_position())
        xdot.append(cmd.xdot), qdot.append(cmd.qdot), thetadot.append(plant.thetadot)
    tips, xdot = np.array(tips[30:]), np.array(xdot[30:])
    speed = np.linalg.norm(tips[-1] - tips[0]) / (dt * (len(tips) - 1))
    assert speed == pytest.approx(float(np.linalg.norm(xdot.mean(axis=0))), rel=0.01)
    assert np.allclose(np.mean(thetadot[30:], axis=0), np.mean(qdot[30:], axis=0), atol=1e-3 * robot.velocity_limit)


def test_servo_reference_is_on_a_feasible_command_trajectory():
    """A command (q, qdot, dt) the joint can follow is followed: the reference lands on q at the end of each
    tick within a dt^2 (a change of speed at a tick's start takes part of the tick), exactly once the speed
    has been steady for a few ticks, and it holds the last q once the ticks stop. The ramps use 90 % of the
    acceleration limit, as the controller's shaping does."""
    from dhkit.sim.plant import ServoReference

    amax, dt = 2.0, 0.05
    ref = ServoReference([0.0], [-100.0], [100.0], [1.0], [amax])
    q, v, errors = 0.0, 0.0, []
    for k in range(80):  # up to speed, on at that speed, then braking to a stop; 5 steps of 10 ms a tick
        a = 0.9 * amax * (1 if k < 11 else (0 if k < 40 else -1))
        v = min(max(v + a * dt, 0.0), 1.0)
        q += v * dt
        ref.command([q], [v], dt)
        for _ in range(5):
            ref.advance(0.01)
        errors.append(ref.q[0] - q)
        assert abs(ref.v[0]) <= 1.0 + 1e-12 and abs(ref.a[0]) <= amax + 1e-9
    errors = np.abs(errors)
    assert errors.max() <= amax * dt**2
    assert errors[25:40].max() < 1e-6 and errors[70:].max() < 1e-6
    for _ in range(200):  # no new command: the reference holds the last q
        ref.advance(0.01)
    assert ref.q[0] == pytest.approx(q, abs=1e-6) and abs(ref.v[0]) < 1e-6
