"""The plant on a moving vessel: the base follows the sea's motion, the hook swings from it."""

import numpy as np

from dhkit.model.dh import pose
from dhkit.model.robot import load_robot
from dhkit.sea.spectrum import SeaState, wave_components
from dhkit.sea.vessel import VesselMotion
from dhkit.sim.plant import MujocoPlant


def test_base_follows_the_vessel_and_the_hook_swings():
    robot = load_robot("knuckle")
    motion = VesselMotion(wave_components(SeaState(2.5, 9.0, heading=np.pi / 2), seed=5))
    plant = MujocoPlant(robot, vessel=motion, q_sub0=[20.0])
    swing = []
    worst_pose = worst_tip = 0.0
    for _ in range(600):  # 30 s at 20 Hz
        plant.advance(0.05)
        st = plant.state()
        want, _, _ = motion.at(plant.t)
        worst_pose = max(worst_pose, float(np.abs(st.vessel.pose - want).max()))
        earth_robot = pose(want[:3], want[3:]) @ robot.mount.placement
        tip = earth_robot @ np.append(robot.position(st.theta), 1.0)
        worst_tip = max(worst_tip, float(np.linalg.norm(st.tip - tip[:3])))
        swing.append(st.swing_angle)
    assert worst_pose < 1e-3  # [m, rad]: the MRU's pose is the sea's
    assert worst_tip < 5e-3  # [m] the crane rides on the deck
    assert max(swing) > 0.005  # [rad] the rolling vessel sets the hook swinging
    assert np.allclose(plant.mru().pose, plant.state().vessel.pose)


def test_robot_without_mount_ignores_the_sea():
    robot = load_robot("scara")
    motion = VesselMotion(wave_components(SeaState(2.5, 9.0), seed=5))
    plant = MujocoPlant(robot, vessel=motion)
    plant.advance(2.0)
    assert np.allclose(plant.mru().pose, 0.0)
    assert np.linalg.norm(plant.tool_position() - robot.position(robot.home)) < 1e-6
