"""The Meshcat view draws the keep-out zones (translucent), lights the one that stopped a command, and
draws the links with the model's capsule radii."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest

import dhkit
from dhkit.model.robot import robot_from_string
from dhkit.viz.scene import RobotScene
from dhkit.viz.scene_zones import ZONE_COLOR, ZONE_LIT_COLOR, zone_geometry
from tests.vizutil import RecordingVis


def test_zones_are_drawn_translucent_and_the_stopping_one_lit():
    crane = dhkit.load_robot("knuckle")
    vis = RecordingVis()
    scene = RobotScene(vis, crane)
    scene.build()
    scene.build_sea()
    for zone in crane.keepout.zones:
        entry = vis.log[f"dhkit/zones/{zone.name}"]
        assert entry["material"].color == ZONE_COLOR and entry["material"].transparent
        assert entry["material"].opacity < 0.5
    deck = vis.log["dhkit/zones/deck"]
    np.testing.assert_allclose(deck["transform"][:3, 3], crane.keepout.zones[0].center)
    assert deck["object"].lengths == [90.0, 20.0, 8.0]
    scene.stopped_zone = "deck"
    scene.update(crane.home)
    assert vis.log["dhkit/zones/deck"]["material"].color == ZONE_LIT_COLOR
    assert vis.log["dhkit/zones/bridge"]["material"].color == ZONE_COLOR
    scene.stopped_zone = None
    scene.update(crane.home)
    assert vis.log["dhkit/zones/deck"]["material"].color == ZONE_COLOR
    # at sea the zones ride with the vessel, like the robot
    scene.update_sea(np.array([0.0, 0.0, 1.5, 0.05, 0.0, 0.0]), 0.0)
    np.testing.assert_allclose(vis.log["dhkit/zones"]["transform"], vis.log["dhkit/robot"]["transform"])


def test_a_halfspace_is_a_slab_under_its_plane_and_a_cylinder_stands_on_its_axis():
    ur5e = dhkit.load_robot("ur5e")
    floor = ur5e.keepout.zones[0]
    _, slab = zone_geometry(floor, ur5e.workspace.reach)
    np.testing.assert_allclose(slab[:3, 2], [0, 0, 1])
    assert slab[2, 3] < 0  # just below the plane z = 0
    xml = (resources.files("dhkit.robots") / "youbot.xml").read_text().replace(
        "</robot>", '<keepout name="post" type="cylinder" xyz="0.4 0 0" radius="0.05" length="1"/></robot>')
    robot = robot_from_string(xml)
    _, place = zone_geometry(robot.keepout.zones[0], robot.workspace.reach)
    np.testing.assert_allclose(place[:3, 1], [0, 0, 1])  # Meshcat's cylinder axis (y) along the zone's z


@pytest.mark.parametrize("name", ["knuckle", "ur5e"])
def test_the_links_are_drawn_with_the_models_radii(name):
    robot = dhkit.load_robot(name)
    vis = RecordingVis()
    scene = RobotScene(vis, robot)
    scene.build()
    geo = robot.link_geometry
    for j, path in enumerate(scene.link_paths):
        assert vis.log[path]["object"].radiusTop == pytest.approx(geo.arm_radii[j])
    if robot.end_effector is not None:
        rope = vis.log[f"dhkit/{robot.end_effector.name}/link_00"]["object"]
        assert rope.radiusTop == pytest.approx(geo.sub_radii[0])
