"""Keep-out zones and the joints' acceleration limits: the robot must be able to stop where it is told to.

A cut step (dhkit/control/keepout.py) is a stop within one tick; the MuJoCo plant's servos, like a real
crane's hydraulics, brake at the file's acceleration limits and would run on into the zone. The braking
envelope slows a step towards a zone so that the braking distance always fits into the clearance left.
Checked on the plant: the knuckle crane slews at full tip speed towards a wall; its *actual* joints never
enter it, and without the envelope they do (so the test can fail).
"""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest

from dhkit.control import Controller, Mapping
from dhkit.control.keepout import KeepOutGuard
from dhkit.control.mapping import ControlInput
from dhkit.model.robot import robot_from_string

pytest.importorskip("mujoco")

# A wall beside the crane, 11-13 m to port of its slew axis, in the tip's way when it moves along +y.
WALL = '  <keepout name="wall" type="box" xyz="25 12 5" size="30 2 30" frame="base" applies="arm"/>\n'
DT = 0.05  # [s]


@pytest.fixture(scope="module")
def walled():
    xml = resources.files("dhkit.robots").joinpath("knuckle.xml").read_text()
    return robot_from_string(xml.replace("</robot>", WALL + "</robot>"), path="knuckle-wall.xml")


def _drive(robot, seconds: float = 25.0, speed: float = 1.0):
    """The plant (fixed ground) and the controller in velocity mode, the stick full towards the wall.

    25 s: the clearance starts falling after ~5 s, the tip meets the wall at full speed at ~15 s
    (without the envelope it is inside it then) and is held 20 mm from it from ~17 s on; 40 s only
    repeated that held state (the same clearance).
    """
    from dhkit.sim.plant import MujocoPlant

    mapping = Mapping.for_robot(robot)
    ctrl = Controller(robot, "dls", mapping, mode="velocity")
    plant = MujocoPlant(robot)
    ctrl.sync(plant.theta, plant.theta_sub)
    push = ControlInput(axes=[0.0, speed, 0.0], mode="velocity")
    worst_cmd = worst_actual = 0.0
    clearance, stops = [], 0
    for _ in range(int(seconds / DT)):
        st = plant.state()
        cmd = ctrl.step(push, st.theta, DT, theta_sub_a=st.theta_sub)
        stops += cmd.keepout is not None
        plant.step(cmd, DT)
        worst_cmd = max(worst_cmd, float(robot.keepout.penetration_batch(np.asarray(cmd.q)[None])[0]))
        worst_actual = max(worst_actual, float(robot.keepout.penetration_batch(plant.theta[None])[0]))
        clearance.append(robot.keepout.clearance(plant.theta))
    return worst_cmd, worst_actual, np.array(clearance), stops


@pytest.mark.slow
def test_the_plant_stops_short_of_a_zone_at_full_speed(walled):
    worst_cmd, worst_actual, clearance, stops = _drive(walled)
    assert clearance[0] > 2.0  # it started well clear
    assert clearance.min() < 0.3, clearance.min()  # and came right up to the wall
    assert worst_cmd == 0.0 and worst_actual == 0.0, (worst_cmd, worst_actual)


@pytest.mark.slow
def test_without_the_braking_envelope_the_plant_runs_into_the_zone(walled, monkeypatch):
    monkeypatch.setattr(KeepOutGuard, "envelope", lambda self, *a, **k: (1.0, None))
    worst_cmd, worst_actual, _, stops = _drive(walled)
    assert stops > 0  # the steps were cut at the wall...
    assert worst_actual > 0.02, worst_actual  # ...but the joints could not stop there (and velocity mode's
    # steps start from the measured joints: once inside, the commands followed them in, worst_cmd > 0)


def test_the_envelope_slows_only_steps_towards_a_zone(walled):
    guard = KeepOutGuard(walled)
    q = walled.home.copy()
    q[0] = np.radians(15.0)  # the tip a few metres from the wall
    step = np.zeros(walled.n)
    step[0] = walled.velocity_limit[0] * DT
    f_towards, zone = guard.envelope(q, q + step, DT)
    f_away, none = guard.envelope(q, q - step, DT)
    assert zone == "wall" and 0.0 < f_towards < 1.0
    assert none is None and f_away == 1.0
    slow = guard.envelope(q, q + 0.05 * step, DT)[0]
    assert slow == 1.0  # slow enough to brake in the room left: untouched


def test_without_acceleration_limits_nothing_is_slowed():
    from dhkit.model.robot import load_robot

    ur5e = load_robot("ur5e")  # a floor zone, no acceleration limits in its file
    guard = KeepOutGuard(ur5e)
    q = ur5e.home
    assert guard.braking_distance(q, ur5e.velocity_limit) == 0.0
    assert guard.envelope(q, q + ur5e.velocity_limit * DT, DT) == (1.0, None)
