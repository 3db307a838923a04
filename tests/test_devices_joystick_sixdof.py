"""A 6-DOF input turns the tool of a 6-joint arm: the UR5e through the real server, driven by SDL's virtual
joystick posing as a SpaceMouse (six axes) and as the Extreme 3D Pro (trigger held: the stick turns the
tool), in position and in velocity mode. Tolerances are stated per test; none is on wall-clock time."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from test_devices_joystick import virtual_joystick_or_skip

import dhkit
from dhkit.control.mapping import Mapping, dexterous_configuration
from dhkit.devices.joystick import JoystickSource
from dhkit.devices.profiles import load_profiles
from dhkit.model.dh import matrix_rpy


def angle_between(r1, r2) -> float:
    d = r1.T @ r2
    return float(np.arccos(np.clip((np.trace(d) - 1) / 2, -1, 1)))


@pytest.fixture(scope="module")
def ur5e():
    return dhkit.load_robot("ur5e")


def test_the_default_mapping_asks_for_the_orientation_the_arm_has_at_its_working_point(ur5e):
    m = Mapping.for_robot(ur5e)
    q = dexterous_configuration(ur5e)
    t = ur5e.fk(q)
    assert np.allclose(m.x_w, t[:3, 3]) and np.allclose(m.rpy_w, matrix_rpy(t[:3, :3]))


def test_spacemouse_profile_gives_six_axes():
    profile = load_profiles()["spacemouse"]
    from dhkit.devices.profiles import RawState

    s = profile.apply(RawState(axes=(0, 0, 0, 0.5, 0, 0), buttons=(False, False)))
    assert s.has_orientation and s.axes[3] > 0.5 and np.allclose(s.axes[:3], 0) and np.allclose(s.axes[4:], 0)


def _drive(robot, vjoy, mode: str, steps):
    """Serve ``robot`` in ``mode``, follow it with a headless view started at the working point, and run
    ``steps`` = [(seconds, {axis: value}, {button: pressed})] through the joystick; returns the tool poses
    after each step (4x4) and the client's errors."""
    from dhkit.net.clients import InputClient, ViewClient
    from dhkit.net.server import ControlServer, ServerConfig

    source = JoystickSource.open(vjoy.index)
    q0 = dexterous_configuration(robot)

    async def main():
        server = ControlServer(robot, mode=mode, config=ServerConfig(port=0))
        host, port = await server.start()
        poses = []
        try:
            async with ViewClient(robot, host, port, q0=q0) as view:
                watch = asyncio.create_task(view.run())
                async with InputClient(host, port) as client:
                    src = source.for_robot(client.welcome["robot"])
                    for seconds, axes, buttons in steps:
                        for i, v in axes.items():
                            vjoy.axis(i, v)
                        for i, v in buttons.items():
                            vjoy.button(i, v)
                        await client.run(src, duration=seconds)
                        poses.append(robot.fk(view.actuators.theta))
                watch.cancel()
                return poses, client.errors
        finally:
            await server.stop()

    try:
        return asyncio.run(asyncio.wait_for(main(), 60.0))
    finally:
        source.close()


@pytest.fixture()
def spacemouse():
    js = virtual_joystick_or_skip(name="3Dconnexion SpaceMouse Pro", axes=6, buttons=2, hats=0, vendor=0x256F,
                                  product=0xC62B)
    for i in range(6):  # SDL starts a virtual game controller's axes 4 and 5 (its triggers) at -1
        js.axis(i, 0.0)
    yield js
    js.detach()


@pytest.mark.slow
def test_spacemouse_turns_the_ur5e_in_position_mode(ur5e, spacemouse):
    m = Mapping.for_robot(ur5e)
    rest = ur5e.fk(dexterous_configuration(ur5e))
    poses, errors = _drive(ur5e, spacemouse, "position", [
        (1.5, {}, {}),  # at rest: the working point, in the working orientation
        (2.0, {3: 0.5}, {}),  # tilt (roll) held half way
        (2.0, {3: 0.0}, {}),  # let go: position mode returns to the working orientation
    ])
    assert not errors
    at_rest, tilted, back = poses
    assert np.linalg.norm(at_rest[:3, 3] - m.x_w) < 5e-3 and angle_between(at_rest[:3, :3], rest[:3, :3]) < 0.02
    # roll = rpy_w + k_r * 0.5 * 1.5 (the profile's sensitivity): about 0.59 rad, the position kept
    turned = angle_between(tilted[:3, :3], at_rest[:3, :3])
    assert 0.3 < turned < 0.8, turned
    assert np.linalg.norm(tilted[:3, 3] - m.x_w) < 0.02
    assert angle_between(back[:3, :3], at_rest[:3, :3]) < 0.05


@pytest.mark.slow
def test_spacemouse_spins_the_ur5e_in_velocity_mode_and_stops_when_released(ur5e, spacemouse):
    poses, errors = _drive(ur5e, spacemouse, "velocity", [
        (0.5, {}, {}),
        (1.5, {5: -1.0}, {}),  # twist (yaw, inverted axis): full rate k_w about the world z
        (1.0, {5: 0.0}, {}),  # released: the arm stops where it is
    ])
    assert not errors
    start, spun, stopped = poses
    turned = angle_between(spun[:3, :3], start[:3, :3])
    assert turned > 0.15, turned  # k_w = pi/8 rad/s for ~1.5 s, less the ramp and the solver's misses
    assert np.linalg.norm(spun[:3, 3] - start[:3, 3]) < 0.02  # the tool turns about its own point
    assert angle_between(stopped[:3, :3], spun[:3, :3]) < 0.05
    assert np.linalg.norm(stopped[:3, 3] - spun[:3, 3]) < 5e-3


@pytest.mark.slow
def test_extreme_3d_pro_trigger_turns_the_ur5e_instead_of_moving_it(ur5e):
    js = virtual_joystick_or_skip()  # the Extreme 3D Pro: 4 axes, twist on axis 2, trigger = button 0
    try:
        js.axis(3, -1.0)  # throttle forward: full speed
        poses, errors = _drive(ur5e, js, "velocity", [
            (0.5, {}, {}),
            (1.5, {2: 1.0}, {0: True}),  # trigger held, stick twisted: yaw
            (0.5, {2: 0.0}, {0: False}),
        ])
    finally:
        js.detach()
    assert not errors
    start, turned_pose, _ = poses
    assert angle_between(turned_pose[:3, :3], start[:3, :3]) > 0.15
    assert np.linalg.norm(turned_pose[:3, 3] - start[:3, 3]) < 0.02
