"""The robot file's <mount> and per-joint acceleration limits, and the plant's base on the vessel."""

import numpy as np
import pytest

from dhkit.errors import RobotFileError
from dhkit.model.robot import load_robot, robot_from_string

ARM = """<robot name="m"><kinematics convention="standard" angle="deg" length="mm">
  <joint name="a" type="revolute" theta="0" d="300" a="500" alpha="0" velocity="90" {acc}/></kinematics>
  {mount}</robot>"""


def test_mount_and_acceleration_are_read_in_si():
    robot = robot_from_string(ARM.format(acc='acceleration="180"',
                                         mount='<mount xyz="1000 -2000 500" rpy="0 0 90" length="40000"/>'))
    assert robot.acceleration_limit[0] == pytest.approx(np.pi)
    m = robot.mount
    assert np.allclose(m.placement[:3, 3], [1.0, -2.0, 0.5])
    assert np.allclose(m.placement[:3, 0], [0, 1, 0], atol=1e-12)
    assert (m.length, m.beam, m.deck) == (40.0, 20.0, 0.0)


def test_no_mount_means_fixed_ground_and_no_acceleration_means_unbounded():
    robot = robot_from_string(ARM.format(acc="", mount=""))
    assert robot.mount is None and np.isinf(robot.acceleration_limit[0])
    assert load_robot("knuckle").mount is not None
    assert np.all(np.isfinite(load_robot("knuckle").acceleration_limit))


@pytest.mark.parametrize("acc, mount, field", [
    ('acceleration="0"', "", "joint.acceleration"),
    ('acceleration="fast"', "", "joint.acceleration"),
    ("", '<mount xyz="0 0"/>', "mount.xyz"),
    ("", '<mount beam="-3"/>', "mount.beam"),
    ("", '<mount size="3"/>', "mount.size"),
    ("", '<mount/><mount/>', "mount"),
])
def test_bad_mount_or_acceleration_names_line_and_field(acc, mount, field):
    with pytest.raises(RobotFileError) as err:
        robot_from_string(ARM.format(acc=acc, mount=mount), "arm.xml")
    assert err.value.field == field and err.value.line is not None
    assert str(err.value).startswith("arm.xml:")
