"""Golden FK values of the shipped robots, each derived by hand from the D-H table (derivation inline)."""

from __future__ import annotations

import numpy as np
import pytest

import dhkit

deg = np.radians


def close(a, b, tol=1e-9):
    return np.allclose(np.asarray(a), np.asarray(b), atol=tol, rtol=0)


@pytest.fixture(scope="module")
def knuckle():
    return dhkit.load_robot("knuckle")


def test_knuckle_stowed_straight(knuckle):
    # q = 0: slew faces +x, boom horizontal, jib in line, telescope in.
    # x = hinge offset 1.5 + boom 20 + jib 12 = 33.5 m, z = hinge height 8 m.
    assert close(knuckle.position([0, 0, 0, 0]), [33.5, 0, 8])


def test_knuckle_luffed_and_folded(knuckle):
    # slew 90°: the radial direction is +y. Boom up 30°: its tip is at radial 1.5 + 20 cos30 = 18.8205,
    # z = 8 + 20 sin30 = 18. Knuckle -90° from the boom: the jib points 60° below horizontal; jib
    # 12 + telescope 4 = 16 m adds radial 16 cos60 = 8 and z -16 sin60 = -13.8564.
    # Tip: (0, 26.8205, 4.1436). The hook on 10 m of rope hangs straight below it: z = -5.8564.
    q = [deg(90), deg(30), deg(-90), 4.0]
    tip = [0, 1.5 + 20 * np.cos(deg(30)) + 8, 8 + 10 - 16 * np.sin(deg(60))]
    assert close(knuckle.position(q), tip)
    assert close(tip, [0, 26.820508075688775, 4.143593539448982])
    hook = knuckle.end_effector.pose(knuckle, q, [10.0]).tool_position
    assert close(hook, [0, 26.820508075688775, -5.856406460551018])


def test_knuckle_hook_hangs_vertically_whatever_the_boom(knuckle):
    for q in ([0.3, 1.0, -2.0, 1.0], [-1.2, -0.2, 0.1, 7.0]):
        pose = knuckle.end_effector.pose(knuckle, q, [25.0])
        assert close(pose.tool_position, knuckle.position(q) - [0, 0, 25.0])


def test_scara_home_and_folded():
    scara = dhkit.load_robot("scara")
    # q = 0: both arms along +x: 300 + 350 mm = 0.65 m; z = 400 mm - 50 mm tool = 0.35 m.
    assert close(scara.position([0, 0, 0, 0]), [0.65, 0, 0.35])
    # shoulder 90°: first arm along +y (0, 0.3); elbow -90°: second arm back along +x, +0.35;
    # quill 100 mm down, tool 50 mm further: z = 0.4 - 0.1 - 0.05 = 0.25. The tool z axis points down.
    t = scara.fk([deg(90), deg(-90), 0.1, deg(45)])
    assert close(t[:3, 3], [0.35, 0.3, 0.25])
    assert close(t[:3, 2], [0, 0, -1])


def test_youbot_candle_and_bends():
    youbot = dhkit.load_robot("youbot")
    # Candle (q = 0): x = a1 = 0.033; z = d1 + a2 + a3 + d5 = 0.147 + 0.155 + 0.135 + 0.2175.
    assert close(youbot.position(np.zeros(5)), [0.033, 0, 0.6545])
    # Joint 2 at +90° lays the whole arm back along -x at the joint-2 height:
    # x = 0.033 - (0.155 + 0.135 + 0.2175) = -0.4745, z = 0.147.
    assert close(youbot.position([0, deg(90), 0, 0, 0]), [-0.4745, 0, 0.147])
    # Joint 3 at +90°: link 2 stays up (elbow at z = 0.302), link 3 and the wrist-to-tip d5 point
    # back along -x: x = 0.033 - 0.135 - 0.2175 = -0.3195.
    assert close(youbot.position([0, 0, deg(90), 0, 0]), [-0.3195, 0, 0.302])
    # Joint 1 turns the candle about z: the 0.033 offset swings to +y.
    assert close(youbot.position([deg(90), 0, 0, 0, 0]), [0, 0.033, 0.6545])


def test_units_are_converted_once_at_load():
    scara = dhkit.load_robot("scara")  # written in mm and degrees
    quill = scara.joints[2]
    assert quill.type == "prismatic" and close([quill.lower, quill.upper], [0, 0.2])
    assert close(scara.joints[0].upper, deg(152))
    assert close(scara.velocity_limit[2], 1.1)
    assert close(scara.to_file_units(scara.from_file_units([10, 20, 30, 40])), [10, 20, 30, 40])
