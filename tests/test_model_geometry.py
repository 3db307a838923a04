"""dhkit.model.geometry: the link plan is the classic D-H drawing, and the viewer's stick figure and the keep-out
capsules are one geometry (the chain's own plan), not two copies of the same points."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import dhkit
from dhkit.model.dh import rot_z, trans
from dhkit.model.geometry import LinkPlan
from dhkit.model.robot import shipped_robots
from dhkit.viz.scene import RobotScene
from dhkit.viz.scene_shapes import skeleton
from tests.vizutil import RecordingVis


def _drawing(chain, q, placement=None, eps=1e-9):
    """The D-H stick figure drawn by walking the chain's frames one by one (the viewer's former own copy):
    each constant along its start frame's z (``d``), then to its origin (``a``); a slide after its fixed part."""
    frame = np.array(chain.base if placement is None else placement @ chain.base, dtype=float)
    points, kinds = [frame[:3, 3].copy()], []

    def constant(frame, const):
        t = const[:3, 3]
        along, across = float(t[2]), float(np.hypot(t[0], t[1]))
        if abs(along) > eps and across > eps:
            points.append(frame[:3, 3] + frame[:3, 2] * along)
            kinds.append("link")
        end = frame @ const
        if abs(along) > eps or across > eps:
            points.append(end[:3, 3].copy())
            kinds.append("link")
        return end

    frame = constant(frame, np.linalg.inv(chain.base) @ chain.consts[0])
    for i in range(chain.n):
        if chain.revolute[i]:
            frame = constant(frame @ rot_z(q[i]), chain.consts[i + 1])
            continue
        along = float(chain.consts[i + 1][2, 3])
        if abs(along) > eps:
            points.append(frame[:3, 3] + frame[:3, 2] * along)
            kinds.append("link")
        frame = frame @ trans(z=q[i])
        points.append(frame[:3, 3] + frame[:3, 2] * along)
        kinds.append("slide")
        end = frame @ chain.consts[i + 1]
        if np.linalg.norm(end[:3, 3] - points[-1]) > eps:
            points.append(end[:3, 3].copy())
            kinds.append("link")
        frame = end
    return np.array(points), tuple(kinds)


@pytest.fixture(scope="module", params=shipped_robots())
def robot(request):
    return dhkit.load_robot(request.param)


def test_the_link_plan_is_the_dh_drawing_of_arm_and_sub_chain(robot):
    rng = np.random.default_rng(3)
    qs = robot.lower + (robot.upper - robot.lower) * rng.random((4, robot.n))
    pts = robot.link_plan.points(robot, qs)
    for k in range(qs.shape[0]):
        ref, kinds = _drawing(robot, qs[k])
        np.testing.assert_allclose(pts[k], ref, atol=1e-9)
        assert robot.link_plan.kinds == kinds == robot.link_geometry.arm_kinds
        np.testing.assert_allclose(ref[-1], robot.position(qs[k]), atol=1e-9)  # it ends at the tool
    sub = robot.end_effector
    if sub is not None:
        q_sub = sub.lower + (sub.upper - sub.lower) * rng.random((4, sub.n))
        attach = sub.attachment_batch(robot, qs)
        sp = sub.link_plan.points(sub, q_sub, placement=attach)
        for k in range(qs.shape[0]):
            np.testing.assert_allclose(attach[k], sub.attachment(robot, qs[k]), atol=1e-12)
            ref, kinds = _drawing(sub, q_sub[k], placement=sub.attachment(robot, qs[k]))
            np.testing.assert_allclose(sp[k], ref, atol=1e-9)
            assert kinds == sub.link_plan.kinds == robot.link_geometry.sub_kinds


def _drawn_segments(vis, paths):
    """``(p0, p1, radius)`` of the unit cylinders a scene placed at ``paths`` (segment_transform's layout)."""
    ends = []
    for path in paths:
        m = vis.log[path]["transform"]
        half = 0.5 * m[:3, 1]
        ends.append((m[:3, 3] - half, m[:3, 3] + half, vis.log[path]["object"].radiusTop))
    return ends


def test_the_view_draws_the_keep_out_capsules(robot):
    """Every drawn link is a capsule the zones are checked against: the same end points and radius."""
    vis = RecordingVis()
    scene = RobotScene(vis, robot, show_frames=False, show_workspace=False)
    scene.build()
    rng = np.random.default_rng(5)
    q = robot.lower + (robot.upper - robot.lower) * rng.random(robot.n)
    sub = robot.end_effector
    q_sub = None if sub is None else sub.lower + 0.7 * (sub.upper - sub.lower)
    scene.update(q, q_sub)
    p0, p1, radii, arm = robot.keepout.capsules(q[None], q_sub)
    geo = robot.link_geometry
    drawn = _drawn_segments(vis, scene.link_paths)
    assert len(drawn) == robot.link_plan.n_segments == len(geo.arm_radii)
    checked = [d for d, c in zip(drawn, geo.arm_checked) if c]
    assert len(checked) == int(np.count_nonzero(arm))
    for (a, b, r), c0, c1, rc in zip(checked, p0[0][arm], p1[0][arm], radii[arm]):
        np.testing.assert_allclose([a, b], [c0, c1], atol=1e-9)
        assert r == pytest.approx(rc)
    if sub is not None:
        rope = _drawn_segments(vis, [scene.path(sub.name, f"link_{j:02d}") for j in range(sub.link_plan.n_segments)])
        assert len(rope) == int(np.count_nonzero(~arm)) - 1  # the sub-chain's capsules, then the hook's sphere
        for (a, b, r), c0, c1, rc in zip(rope, p0[0][~arm], p1[0][~arm], radii[~arm]):
            np.testing.assert_allclose([a, b], [c0, c1], atol=1e-9)
            assert r == pytest.approx(rc)


def test_one_plan_moves_view_and_capsules_alike():
    """A changed plan changes the viewer's stick figure and the capsules together: there is one plan."""
    robot = dhkit.load_robot("knuckle")
    plan = robot.link_plan
    shift = np.zeros_like(plan.local)
    shift[1:, 0] = 0.25  # every point but the base's, 25 cm along its frame's x
    robot.__dict__["link_plan"] = dataclasses.replace(plan, local=plan.local + shift)
    fresh = dhkit.load_robot("knuckle")
    q = robot.home
    moved, kept = skeleton(robot, q).points, skeleton(fresh, q).points
    assert not np.allclose(moved, kept)
    p0, p1, _, arm = robot.keepout.capsules(q[None])
    checked = robot.link_geometry.arm_checked
    np.testing.assert_allclose(p0[0][arm], moved[:-1][checked], atol=1e-12)
    np.testing.assert_allclose(p1[0][arm], moved[1:][checked], atol=1e-12)
    assert isinstance(fresh.link_plan, LinkPlan) and fresh.link_plan is fresh.link_plan  # built once per chain
