"""A joint's ``home`` in the robot file: where the robot rests at start-up.

The knuckle crane parks on the branch of its working point with the hook above the deck, so the
start-up of `make demo` / `dhkit run --robot knuckle` needs no change of branch, and the plant's hook
starts where the file says instead of half-way down its 40 m rope (inside the hull).
"""

from __future__ import annotations

import numpy as np
import pytest

import dhkit
from dhkit.control import Controller, Mapping
from dhkit.control.mapping import NEUTRAL, ControlInput
from dhkit.errors import RobotFileError
from dhkit.model.robot import robot_from_string
from dhkit.solvers.base import make_solver

ARM = """<?xml version="1.0"?>
<robot name="homed" format="1">
  <kinematics convention="standard" angle="deg" length="mm">
    <joint name="j1" type="revolute" theta="0" d="0" a="500" alpha="0" min="-90" max="90" velocity="90"{h1}/>
    <joint name="j2" type="prismatic" theta="0" d="0" a="0" alpha="0" min="100" max="300" velocity="50"{h2}/>
  </kinematics>
  <end_effector name="winch" attach="tool" orientation="world">
    <joint name="rope" type="prismatic" theta="0" d="0" a="0" alpha="0" min="1000" max="5000" velocity="100"{h3}/>
  </end_effector>
</robot>
"""


def _robot(h1="", h2="", h3=""):
    return robot_from_string(ARM.format(h1=h1, h2=h2, h3=h3), path="homed.xml")


def test_home_defaults_are_unchanged_without_the_attribute():
    r = _robot()
    np.testing.assert_allclose(r.home, [0.0, 0.2])  # zero where allowed, else mid-range
    np.testing.assert_allclose(r.end_effector.home, [3.0])  # a sub-chain: mid-range


def test_home_is_read_in_the_files_units():
    r = _robot(' home="30"', ' home="250"', ' home="1500"')
    np.testing.assert_allclose(r.home, [np.radians(30), 0.25])
    np.testing.assert_allclose(r.end_effector.home, [1.5])


@pytest.mark.parametrize("h1, h2, h3, field", [(' home="91"', "", "", "home"), ("", ' home="50"', "", "home"),
                                               ("", "", ' home="6000"', "home"), (' home="up"', "", "", "home")])
def test_a_bad_home_names_file_line_and_field(h1, h2, h3, field):
    with pytest.raises(RobotFileError) as exc:
        _robot(h1, h2, h3)
    text = str(exc.value)
    assert text.startswith("homed.xml:") and f".{field}" in text, text


def test_position_mode_sub_axis_at_rest_holds_home_and_reaches_the_farther_limit():
    r = _robot(h3=' home="1500"')
    m = Mapping.for_robot(r)
    np.testing.assert_allclose(m.sub_center, [1.5])
    np.testing.assert_allclose(m.sub_center + m.sub_span, [5.0])  # full stroke reaches the farther limit


def test_the_knuckle_starts_with_its_hook_above_the_deck():
    r = dhkit.load_robot("knuckle")
    hook = r.end_effector.pose(r, r.home, r.end_effector.home).tool_position
    assert hook[2] > 1.0  # frame 0 is on the deck: the hook hangs above it, not in the hull


def test_the_plant_starts_at_the_files_home():
    pytest.importorskip("mujoco")
    from dhkit.sim.plant import MujocoPlant

    r = dhkit.load_robot("knuckle")
    state = MujocoPlant(r).state()
    np.testing.assert_allclose(state.theta, r.home, atol=1e-6)
    np.testing.assert_allclose(state.theta_sub, r.end_effector.home, atol=1e-6)


@pytest.mark.parametrize("mode", ["position", "velocity"])
def test_knuckle_start_up_needs_no_change_of_branch(mode):
    """Stick at rest from the file's home: the default solver reaches x_w on its own branch."""
    r = dhkit.load_robot("knuckle")
    mapping = Mapping.for_robot(r)
    controller = Controller(r, make_solver("memetic", r), mapping)
    controller.sync(r.home)
    rest = NEUTRAL if mode == "position" else ControlInput(axes=np.zeros(3), mode="velocity")
    for _ in range(150):  # 3 s at 50 Hz
        cmd = controller.step(rest, None, 0.02)
        assert cmd.event is None and cmd.guard != "branch_change", (cmd.event, cmd.guard)
    if mode == "position":
        assert np.linalg.norm(cmd.position - mapping.x_w) < 0.5  # heading for x_w (slow crane joints)
