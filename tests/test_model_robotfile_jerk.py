"""Jerk limits in the robot file: read in SI, in the fingerprint, all or none, each bad value one clear error."""

from __future__ import annotations

import numpy as np
import pytest

from dhkit.errors import RobotFileError
from dhkit.model.fingerprint import canonical, fingerprint
from dhkit.model.robot import robot_from_string

ARM = """<?xml version="1.0"?>
<robot name="arm">
  <kinematics convention="standard" angle="deg" length="mm">
    <joint name="j1" type="revolute" theta="0" d="400" a="0" alpha="90" min="-180" max="180" velocity="90" {j1}/>
    <joint name="j2" type="prismatic" theta="0" d="0" a="500" alpha="0" min="0" max="800" velocity="200" {j2}/>
  </kinematics>
</robot>
"""
BOTH = dict(j1='acceleration="180" jerk="360"', j2='acceleration="400" jerk="2000"')


def test_jerk_limits_are_read_in_si_and_change_the_fingerprint():
    robot = robot_from_string(ARM.format(**BOTH))
    assert robot.jerk_limited
    assert robot.jerk_limit == pytest.approx([2 * np.pi, 2.0])  # 360 deg/s^3, 2000 mm/s^3
    plain = robot_from_string(ARM.format(j1='acceleration="180"', j2='acceleration="400"'))
    assert not plain.jerk_limited and np.all(np.isinf(plain.jerk_limit))
    assert fingerprint(robot.spec) != fingerprint(plain.spec)
    # a file without jerk keeps its fingerprint (no "jerk" key): recordings and docs that carry one stay valid
    assert "jerk" not in canonical(plain.spec) and "jerk" in canonical(robot.spec)


@pytest.mark.parametrize("j1, j2, line, message", [
    ('acceleration="180" jerk="0"', 'acceleration="400" jerk="1"', 4, "jerk limit must be positive"),
    ('acceleration="180" jerk="-3"', 'acceleration="400" jerk="1"', 4, "jerk limit must be positive"),
    ('acceleration="180" jerk="fast"', 'acceleration="400" jerk="1"', 4, "'fast' is not a number"),
    ('acceleration="180" jerk="inf"', 'acceleration="400" jerk="1"', 4, "not a finite number"),
    ('jerk="360"', 'acceleration="400" jerk="1"', 4, "no acceleration limit"),
    ('acceleration="180" jerk="360"', 'acceleration="400"', 5, "gives no jerk limit while 'j1' does"),
    ('acceleration="180"', 'acceleration="400" jerk="1"', 4, "gives no jerk limit while 'j2' does"),
])
def test_a_bad_jerk_is_one_line_naming_file_line_and_field(j1, j2, line, message):
    with pytest.raises(RobotFileError) as err:
        robot_from_string(ARM.format(j1=j1, j2=j2), "arm.xml")
    text = str(err.value)
    assert "\n" not in text and text.startswith(f"arm.xml:{line}:") and "jerk" in err.value.field
    assert message in text
