"""The robot drawn in a Meshcat visualizer (:class:`RobotScene`), composing its zones, sea, trail and label."""

from __future__ import annotations

import time
from collections import deque

import numpy as np

from dhkit.model.dh import pose, trans
from dhkit.viz.meshcat_server import require_meshcat
from dhkit.viz.scene_label import draw_label
from dhkit.viz.scene_sea import SeaScene
from dhkit.viz.scene_shapes import (
    SceneSizes,
    Skeleton,
    box_edges,
    rotation_between,
    segment_transform,
    skeleton,
    slide_offset,
    z_to_y,
)
from dhkit.viz.scene_zones import ZoneScene

ROOT = "dhkit"  # every object of ours lives under /meshcat/dhkit

# Colours (0xRRGGBB): crane yellow links, dark joints, so the structure reads at a glance.
LINK_COLOR = 0xF2A900
SLIDE_COLOR = 0xD9D9D9
JOINT_COLOR = 0x3A3A3A
BASE_COLOR = 0x6B6B6B
TOOL_COLOR = 0xD62728
ROPE_COLOR = 0x202020
HOOK_COLOR = 0x1F4E79
TARGET_COLOR = 0x2CA02C
TRAIL_COLOR = 0x00B4D8
BOX_COLOR = 0x8C8C8C


class RobotScene:
    """The robot drawn in a Meshcat visualizer; :meth:`update` moves it.

    Objects live under ``/meshcat/dhkit``: ``robot/link_NN`` (one per skeleton segment),
    ``robot/joint_<name>``, ``robot/frame_K`` (D-H frames 0..n and the tool), ``robot/tool``,
    ``robot/base``; for an end-effector sub-chain ``<sub name>/link_NN`` and ``<sub name>/hook``; then
    ``target``, ``trail``, ``workspace``. The sub-chain starts at a quarter of its range (the crane's
    hook on a short rope) until the first state arrives.
    """

    def __init__(self, vis, robot, *, trail_length: int = 400, show_frames: bool = True, show_workspace: bool = True):
        require_meshcat()
        self.vis = vis
        self.robot = robot
        self.sub = robot.end_effector
        self.sizes = SceneSizes.for_reach(float(robot.workspace.reach))
        self.show_frames = show_frames
        self.show_workspace = show_workspace
        self.trail: deque[np.ndarray] = deque(maxlen=trail_length)
        self._trail_sent = 0.0
        self._trail_min_step = 0.004 * self.sizes.reach  # [m] skip points closer than this
        self._sent = {}
        self._same = 1e-7 * self.sizes.reach  # [m] moves smaller than this are not sent
        self._target_shown = False
        self.q = robot.home.copy()
        self.q_sub = None if self.sub is None else self.sub.home.copy()
        self._arm = skeleton(robot, self.q)
        self._sub_skel = None if self.sub is None else self._sub_skeleton(self.q, self.q_sub)
        self._zones = ZoneScene(vis, self.path, robot.keepout.zones, self.sizes.reach)

    # -- layout
    def _sub_skeleton(self, q, q_sub) -> Skeleton:
        attach = self.sub.attachment(self.robot, q)
        return skeleton(self.sub, q_sub, placement=attach)

    def path(self, *parts: str) -> str:
        return "/".join((ROOT,) + parts)

    @property
    def link_paths(self) -> list[str]:
        """Meshcat paths (below /meshcat) of the arm's link segments, in chain order."""
        return [self.path("robot", f"link_{j:02d}") for j in range(self._arm.n_segments)]

    # -- building
    def build(self) -> None:
        """Create every object, the lights, the grid and the camera (idempotent: replaces ours)."""
        import meshcat.geometry as g

        s = self.sizes
        vis = self.vis
        vis[ROOT].delete()
        self._sent: dict[str, np.ndarray] = {}
        self._target_shown = False
        phong = lambda color, **kw: g.MeshPhongMaterial(color=color, reflectivity=0.3, **kw)  # noqa: E731

        geo = self.robot.link_geometry  # the capsules' radii (the file's <joint radius> overrides included)
        for j, kind in enumerate(self._arm.kinds):
            radius = float(geo.arm_radii[j])
            color = LINK_COLOR if kind == "link" else SLIDE_COLOR
            vis[self.link_paths[j]].set_object(g.Cylinder(1.0, radius), phong(color))
        for joint in self.robot.joints:
            node = vis[self.path("robot", f"joint_{joint.name}")]
            if joint.revolute:
                node.set_object(g.Cylinder(s.joint_length, s.joint_radius), phong(JOINT_COLOR))
            else:  # a sleeve the slide runs in
                node.set_object(g.Box([1.7 * s.link_radius, 1.7 * s.link_radius, s.joint_length]), phong(JOINT_COLOR))
        base = self.robot.base
        vis[self.path("robot", "base")].set_object(g.Cylinder(s.base_height, s.base_radius), phong(BASE_COLOR))
        vis[self.path("robot", "base")].set_transform(z_to_y(base @ trans(z=-0.5 * s.base_height)))
        vis[self.path("robot", "tool")].set_object(g.Sphere(s.tool_radius), phong(TOOL_COLOR))
        if self.show_frames:
            for k in range(self.robot.n + 2):
                vis[self.path("robot", f"frame_{k}")].set_object(g.triad(s.frame_scale))
        if self.sub is not None:
            for j in range(self._sub_skel.n_segments):
                radius = float(geo.sub_radii[j])
                vis[self.path(self.sub.name, f"link_{j:02d}")].set_object(g.Cylinder(1.0, radius), phong(ROPE_COLOR))
            hook = vis[self.path(self.sub.name, "hook")]
            hook.set_object(
                g.Cylinder(2.0 * s.tool_radius, radiusTop=1.2 * s.tool_radius, radiusBottom=0.25 * s.tool_radius),
                phong(HOOK_COLOR),
            )
        vis[self.path("target")].set_object(
            g.Sphere(s.target_radius), g.MeshPhongMaterial(color=TARGET_COLOR, opacity=0.45)
        )
        vis[self.path("target")].set_property("visible", False)
        if self.show_workspace:
            ws = self.robot.workspace
            vis[self.path("workspace")].set_object(
                g.LineSegments(g.PointsGeometry(box_edges(ws.lower, ws.upper)), g.LineBasicMaterial(color=BOX_COLOR))
            )
        self.build_zones()
        self._setup_stage()
        self.update(self.q, self.q_sub)

    # -- keep-out zones: translucent, the one that stopped a command lit
    stopped_zone: str | None = None  # set from each command's `keepout`; drawn on the next update

    def build_zones(self) -> None:
        """Draw the robot file's keep-out zones (base frame) under ``zones/<name>``; none lit."""
        self._zones.build()

    def light_zone(self, name: str | None) -> None:
        """Light zone ``name`` (the one that stopped the last command); ``None`` puts every zone back."""
        self._zones.light(name)

    def _setup_stage(self) -> None:
        """Grid, lights and camera scaled to the robot (Meshcat's defaults suit a 1 m robot)."""
        vis, reach = self.vis, self.sizes.reach
        ws = self.robot.workspace
        self.frame_camera()
        grid_scale = 2.5 * reach / 20.0  # Meshcat's grid is 20 m wide
        vis["/Grid"].set_transform(trans(*(-self.view_center)) @ np.diag([grid_scale, grid_scale, grid_scale, 1.0]))
        vis["/Axes"].set_property("visible", False)
        top = float(max(ws.upper[2], reach * 0.3))
        for name, xy in (("PointLightNegativeX", (1.0, 1.2)), ("PointLightPositiveX", (-1.0, -1.2))):
            light = vis[f"/Lights/{name}/<object>"]
            light.set_property("position", [xy[0] * reach, xy[1] * reach, 1.5 * top])
            light.set_property("distance", 0.0)  # no fall-off: Meshcat's 10 m would leave a crane dark
            light.set_property("intensity", 0.55)
        vis["/Lights/FillLight/<object>"].set_property("position", [-reach, -reach, 0.3 * reach])

    def frame_camera(self) -> None:
        """Frame the robot: the camera orbits the middle of its posture and workspace, its reach in view.

        Meshcat 0.3's orbit controls always look at the world origin, so the scene is shifted instead:
        ``/meshcat/dhkit`` (and the grid) carry ``trans(-view_center)``; object transforms below it stay
        in robot coordinates.
        """
        vis, reach = self.vis, self.sizes.reach
        ws = self.robot.workspace
        points = np.vstack([self._arm.points, ws.lower[None], ws.upper[None]])
        lo, hi = points.min(axis=0), points.max(axis=0)
        # Horizontally the box's middle; vertically a third of the way up, where arms spend their time,
        # a little lower for a tool that can go below the base (a crane's hook into the sea).
        z = 0.35 * max(hi[2], 0.0) + 0.3 * min(lo[2], 0.0)
        center = np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), z])
        self.view_center = center
        vis[ROOT].set_transform(trans(*(-center)))
        direction = np.array([1.0, -1.35, 0.6])
        eye = direction / np.linalg.norm(direction) * 1.25 * reach  # 75 deg fov: the reach fills the view
        camera = vis["/Cameras/default/rotated/<object>"]
        # The camera sits in a y-up frame turned +90 deg about x: (x, y, z)_cam = (X, Z, -Y)_world.
        camera.set_property("position", [float(eye[0]), float(eye[2]), float(-eye[1])])
        camera.set_property("near", 0.002 * reach)
        camera.set_property("far", 40.0 * reach)

    # -- at sea: the sea surface, the deck, the base riding on it, the hook as the plant says
    def build_sea(self, waves=None) -> None:
        """Draw the sea surface (from ``waves``, the plant's wave record, if given) and the vessel's hull
        (robots with a ``<mount>``; :mod:`dhkit.viz.scene_sea`); see :meth:`update_sea`."""
        mount = self.robot.mount
        if mount is None:
            return
        self._sea_scene = SeaScene(self.vis, self.path, mount, waves, extent=3.0 * max(mount.length, self.sizes.reach))
        self._sea_scene.build()
        self._sea_inv = np.linalg.inv(mount.placement)  # drawn in the robot's calm-sea frame
        self.update_sea(np.zeros(6), 0.0)

    def update_sea(self, vessel_pose, elevation: float, hook=None, t: float | None = None) -> None:
        """Move the hull and the robot with ``vessel_pose`` (6,) (surge..yaw, earth frame), the sea surface
        to ``elevation`` [m] at the centre of motion (or its waves to plant time ``t`` [s], a few times a
        second); draw the rope to ``hook`` (3,) (robot frame) when the plant says where the hook is."""
        if self.robot.mount is None:
            return
        p = np.asarray(vessel_pose, dtype=float)
        vessel = self._sea_inv @ pose(p[:3], p[3:])  # the vessel frame in the calm robot frame
        self._place(self.path("vessel"), vessel)
        self._place(self.path("sea"), self._sea_inv @ trans(z=self._sea_scene.offset(elevation)))
        self._sea_scene.update(t)
        riding = vessel @ self.robot.mount.placement
        for part in ("robot", "target", "zones") + ((self.sub.name,) if self.sub is not None else ()):
            self._place(self.path(part), riding)
        if hook is not None and self.sub is not None:
            skel = self._sub_skeleton(self.q, self.q_sub)
            top, hanging = skel.points[0], skel.points[-1]
            swing = rotation_between(hanging - top, np.asarray(hook, dtype=float) - top)
            points = top + (skel.points - top) @ swing.T
            for j in range(skel.n_segments):
                self._place(self.path(self.sub.name, f"link_{j:02d}"),
                            segment_transform(points[j], points[j + 1], 1e-6 * self.sizes.reach))
            self._place(self.path(self.sub.name, "hook"),
                        trans(*(points[-1] - np.array([0.0, 0.0, self.sizes.tool_radius]))) @ z_to_y(np.eye(4)))

    # -- moving
    def _place(self, path: str, matrix: np.ndarray) -> None:
        """``set_transform`` unless the node is already there: each message is a ZMQ round trip."""
        last = self._sent.get(path)
        if last is not None and np.allclose(last, matrix, rtol=0.0, atol=self._same):
            return
        self._sent[path] = matrix
        self.vis[path].set_transform(matrix)

    def update(self, q, q_sub=None, target=None) -> None:
        """Move the robot to ``q (n,)`` (the sub-chain to ``q_sub (m,)``); show ``target (3,)`` if given."""
        robot, vis, s = self.robot, self.vis, self.sizes
        q = robot.check_q(q)
        self.q = q
        self._arm = skel = skeleton(robot, q)
        for j in range(skel.n_segments):
            self._place(self.link_paths[j], segment_transform(skel.points[j], skel.points[j + 1], 1e-6 * s.reach))
        frames, _ = robot.joint_frames_batch(q[None])
        for i, joint in enumerate(robot.joints):
            place = frames[0, i]
            if not joint.revolute:  # the sleeve ends where the slide comes out
                place = place @ trans(z=-q[i] + slide_offset(robot, i) - 0.5 * s.joint_length)
            self._place(self.path("robot", f"joint_{joint.name}"), z_to_y(place) if joint.revolute else place)
        dh = robot.dh_frames(q)
        if self.show_frames:
            for k in range(dh.shape[0]):
                self._place(self.path("robot", f"frame_{k}"), dh[k])
        self._place(self.path("robot", "tool"), trans(*dh[-1, :3, 3]))
        tool_point = dh[-1, :3, 3]
        if self.sub is not None:
            if q_sub is not None:
                self.q_sub = np.asarray(q_sub, dtype=float)
            sub_skel = self._sub_skeleton(q, self.q_sub)
            for j in range(sub_skel.n_segments):
                self._place(
                    self.path(self.sub.name, f"link_{j:02d}"),
                    segment_transform(sub_skel.points[j], sub_skel.points[j + 1], 1e-6 * s.reach),
                )
            hook_at = sub_skel.points[-1]
            self._place(
                self.path(self.sub.name, "hook"),
                trans(*(hook_at - np.array([0.0, 0.0, s.tool_radius]))) @ z_to_y(np.eye(4)),
            )
            tool_point = hook_at
        self.light_zone(self.stopped_zone)
        if target is not None:
            self._place(self.path("target"), trans(*np.asarray(target, dtype=float)))
            if not self._target_shown:
                vis[self.path("target")].set_property("visible", True)
                self._target_shown = True
        self._add_trail(tool_point)

    def _add_trail(self, point: np.ndarray, min_period: float = 0.1) -> None:
        import meshcat.geometry as g

        if self.trail and np.linalg.norm(point - self.trail[-1]) < self._trail_min_step:
            return
        self.trail.append(np.array(point, dtype=float))
        now = time.monotonic()
        if len(self.trail) < 2 or now - self._trail_sent < min_period:
            return
        self._trail_sent = now
        pts = np.array(self.trail, dtype=np.float32).T
        self.vis[self.path("trail")].set_object(g.Line(g.PointsGeometry(pts), g.LineBasicMaterial(color=TRAIL_COLOR)))


    # -- the label over the scene: the anti-sway method, the rope and the frequency it is tuned for, notices
    def show_status(self, text: str | None) -> None:
        """A text label ``text`` (lines split at newlines) above the workspace, facing the default camera;
        None or empty hides it. Drawn as a thin textured box at ``/meshcat/dhkit/status``."""
        draw_label(self.vis[self.path("status")], text, self.sizes.reach, self.view_center,
                   float(self.robot.workspace.upper[2]))


__all__ = ["ROOT", "RobotScene"]
