"""The Meshcat scene (dhkit.viz.scene, scene_shapes): its geometry from the D-H table, its sizes, its parts moving."""

from __future__ import annotations

import time

import numpy as np
import pytest

import dhkit
from dhkit.viz.scene import RobotScene
from dhkit.viz.scene_shapes import SceneSizes, segment_transform, skeleton, slide_offset
from tests.vizutil import RecordingVis

ROBOTS = dhkit.shipped_robots()


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request):
    return dhkit.load_robot(request.param)


def test_skeleton_ends_at_the_tool_and_keeps_its_shape(robot):
    rng = np.random.default_rng(1)
    home = skeleton(robot, robot.home)
    for q in rng.uniform(robot.lower, robot.upper, size=(20, robot.n)):
        skel = skeleton(robot, q)
        assert skel.kinds == home.kinds  # the same objects whatever q: the view only moves them
        assert np.allclose(skel.points[-1], robot.position(q), atol=1e-9)
        assert np.allclose(skel.points[0], robot.base[:3, 3])
        # Each prismatic joint's slide is exactly as long as its travel q.
        slides = [j for j, k in enumerate(skel.kinds) if k == "slide"]
        prismatic = [i for i in range(robot.n) if not robot.revolute[i]]
        assert len(slides) == len(prismatic)
        for j, i in zip(slides, prismatic, strict=True):
            assert np.linalg.norm(skel.points[j + 1] - skel.points[j]) == pytest.approx(abs(q[i]), abs=1e-9)


def test_knuckle_skeleton_is_the_crane_of_the_file():
    knuckle = dhkit.load_robot("knuckle")
    level = np.zeros(knuckle.n)  # boom and jib level (not the file's home, which parks the boom up)
    skel = skeleton(knuckle, level)
    # The pedestal: 8 m up the slew axis, then 1.5 m out to the boom hinge, the 20 m boom, the 12 m jib.
    assert np.allclose(skel.points[:3], [[0, 0, 0], [0, 0, 8], [1.5, 0, 8]])
    assert np.allclose(skel.points[3], [21.5, 0, 8])
    assert skel.kinds[-1] == "slide" and slide_offset(knuckle, 3) == pytest.approx(12.0)
    sub = knuckle.end_effector
    hook = skeleton(sub, [10.0], placement=sub.attachment(knuckle, level))
    assert np.allclose(hook.points[-1], sub.pose(knuckle, level, [10.0]).tool_position)
    assert np.allclose(hook.points[-1] - hook.points[0], [0, 0, -10.0])  # the rope hangs straight down


def test_segment_transform_puts_a_unit_cylinder_between_the_points():
    rng = np.random.default_rng(2)
    for _ in range(20):
        p0, p1 = rng.normal(size=3), rng.normal(size=3) * 10
        m = segment_transform(p0, p1, 1e-6)
        ends = m @ np.array([[0, -0.5, 0, 1], [0, 0.5, 0, 1]]).T  # Meshcat's cylinder: axis y, height 1
        assert np.allclose(ends[:3].T, [p0, p1])
        assert abs(np.linalg.norm(m[:3, 0]) - 1) < 1e-9 and abs(np.linalg.norm(m[:3, 2]) - 1) < 1e-9
    assert np.linalg.norm(segment_transform(np.zeros(3), np.zeros(3), 1e-3)[:3, 1]) == pytest.approx(1e-3)


def test_sizes_scale_with_the_reach():
    crane, youbot = dhkit.load_robot("knuckle"), dhkit.load_robot("youbot")
    big, small = SceneSizes.for_reach(crane.workspace.reach), SceneSizes.for_reach(youbot.workspace.reach)
    ratio = crane.workspace.reach / youbot.workspace.reach
    assert big.link_radius / small.link_radius == pytest.approx(ratio)
    assert 0.005 < small.link_radius / youbot.workspace.reach < 0.05


def test_scene_builds_every_part_and_moves_the_links(robot):
    vis = RecordingVis()
    scene = RobotScene(vis, robot)
    scene.build()
    paths = set(vis.log)
    assert set(scene.link_paths) <= paths
    for joint in robot.joints:
        assert f"dhkit/robot/joint_{joint.name}" in paths
    for part in ("base", "tool", "frame_0", f"frame_{robot.n + 1}"):
        assert f"dhkit/robot/{part}" in paths
    assert {"dhkit/target", "dhkit/workspace"} <= paths
    if robot.end_effector is not None:
        assert f"dhkit/{robot.end_effector.name}/hook" in paths
    camera = vis.log["/Cameras/default/rotated/<object>"]
    assert camera["far"] > 2 * robot.workspace.reach  # the whole robot inside the clipping range
    before = {p: vis.log[p]["transform"].copy() for p in scene.link_paths}
    q = robot.clamp(robot.home + 0.3 * (robot.upper - robot.lower))
    scene.update(q, target=robot.position(q))
    moved = [p for p in scene.link_paths if not np.allclose(vis.log[p]["transform"], before[p])]
    assert moved, "no link moved"
    assert vis.log["dhkit/target"]["visible"] is True
    assert np.allclose(vis.log["dhkit/robot/tool"]["transform"][:3, 3], robot.position(q))
    for _ in range(3):
        scene.update(robot.home)
        time.sleep(0.11)
    assert "dhkit/trail" in vis.log and len(scene.trail) >= 2
