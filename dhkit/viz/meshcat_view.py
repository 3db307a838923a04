"""The Meshcat 3D view: a scene built from the robot's D-H frames, and the Meshcat server it runs in.

Geometry comes from the D-H table only (one source of truth): the chain ``C_0 J_1(q_1) C_1 ... J_n C_n``
is drawn as a stick figure, each constant ``C_i`` as a segment along the joint axis (its ``d``) then
one across it (its ``a``), each prismatic ``J_i`` as a thinner sliding segment. Every size derives from
``robot.workspace.reach``, so a 48 m crane and a 0.65 m youBot both look right.

Meshcat's own server listens on all interfaces; :class:`MeshcatServer` starts it bound to 127.0.0.1
unless told otherwise, and makes sure the process dies with us (SIGTERM included).
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from dhkit.errors import DHKitError, MissingDependencyError
from dhkit.model.dh import rot_z, trans

log = logging.getLogger(__name__)

DEFAULT_HOST = "127.0.0.1"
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
ZONE_COLOR = 0x9B59D0  # keep-out zones, translucent violet (no link yellow); the one that stopped a command lit red
ZONE_LIT_COLOR = 0xE0001B
ZONE_OPACITY, ZONE_LIT_OPACITY = 0.22, 0.6
BATCH_COMMAND = b"dhkit_batch"  # our Meshcat bridge's extra request: a list of [type, path, data] commands
NICE = 5  # the Meshcat bridge process runs this much nicer than the control loop that started it


class MeshcatError(DHKitError):
    """The Meshcat server could not be started or reached."""


def _require_meshcat():
    import warnings

    try:
        # Meshcat 0.3 imports pyzmq's deprecated ioloop: not our users' concern.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            import meshcat  # noqa: F401
            import meshcat.geometry  # noqa: F401
    except ImportError as exc:  # pragma: no cover - meshcat is a core dependency
        raise MissingDependencyError(f"the Meshcat view needs meshcat ({exc}); pip install meshcat") from exc


# ---- geometry from the D-H table (pure numpy, no Meshcat) ------------------------------------------


@dataclass(frozen=True)
class Skeleton:
    """A chain's stick figure: ``points (K, 3)`` world [m]; segment ``j`` joins points ``j`` and ``j+1``.

    ``kinds[j]`` is ``"link"`` (a constant part of the chain) or ``"slide"`` (a prismatic joint's
    travel, whose length changes with q). The number of segments does not depend on q.
    """

    points: np.ndarray
    kinds: tuple[str, ...]

    @property
    def n_segments(self) -> int:
        return len(self.kinds)


def skeleton(chain, q, placement: np.ndarray | None = None, eps: float = 1e-9) -> Skeleton:
    """The stick figure of ``chain`` (a Robot or SubChain) at ``q (n,)``, placed by ``placement (4, 4)``.

    Each constant transform ``C`` is drawn from its start frame A first along A's z (the D-H ``d``, the
    joint axis) and then straight to C's origin (the D-H ``a``), the classic D-H drawing.
    """
    q = np.asarray(q, dtype=float)
    frame = np.array(chain.base if placement is None else placement @ chain.base, dtype=float)
    points = [frame[:3, 3].copy()]
    kinds: list[str] = []

    def add_constant(frame: np.ndarray, const: np.ndarray) -> np.ndarray:
        t = const[:3, 3]
        along = float(t[2])
        across = float(np.hypot(t[0], t[1]))
        if abs(along) > eps and across > eps:
            points.append(frame[:3, 3] + frame[:3, 2] * along)
            kinds.append("link")
        end = frame @ const
        if abs(along) > eps or across > eps:
            points.append(end[:3, 3].copy())
            kinds.append("link")
        return end

    consts = chain.consts
    frame = add_constant(frame, np.linalg.inv(chain.base) @ consts[0])
    for i in range(chain.n):
        if chain.revolute[i]:
            frame = add_constant(frame @ rot_z(q[i]), consts[i + 1])
            continue
        # Tz(q) and the next constant's Tz(d) commute: draw the fixed part first and the slide at its
        # end, as a telescope extends at its tip.
        along = slide_offset(chain, i)
        if abs(along) > eps:
            points.append(frame[:3, 3] + frame[:3, 2] * along)
            kinds.append("link")
        frame = frame @ trans(z=q[i])
        points.append(frame[:3, 3] + frame[:3, 2] * along)
        kinds.append("slide")
        end = frame @ consts[i + 1]
        if np.linalg.norm(end[:3, 3] - points[-1]) > eps:
            points.append(end[:3, 3].copy())
            kinds.append("link")
        frame = end
    return Skeleton(np.array(points), tuple(kinds))


def slide_offset(chain, i: int) -> float:
    """For prismatic joint ``i``: the fixed length [m] along its axis drawn before its slide."""
    return float(chain.consts[i + 1][2, 3])


def segment_transform(p0: np.ndarray, p1: np.ndarray, min_length: float) -> np.ndarray:
    """``(4, 4)`` placing a unit-height Meshcat cylinder (axis y, centred) from ``p0`` to ``p1``."""
    axis = np.asarray(p1, dtype=float) - np.asarray(p0, dtype=float)
    length = float(np.linalg.norm(axis))
    y = axis / length if length > 1e-12 else np.array([0.0, 0.0, 1.0])
    # Any x, z orthogonal to y do: the cylinder is round.
    helper = np.array([1.0, 0.0, 0.0]) if abs(y[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(y, helper)
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    out = np.eye(4)
    out[:3, 0], out[:3, 1], out[:3, 2] = x, y * max(length, min_length), z
    out[:3, 3] = 0.5 * (np.asarray(p0) + np.asarray(p1))
    return out


def _z_to_y(frame: np.ndarray) -> np.ndarray:
    """``frame`` turned so that a Meshcat cylinder (axis y) lies along the frame's z axis."""
    turn = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])  # Rx(+90°): y -> z
    return frame @ turn


@dataclass(frozen=True)
class SceneSizes:
    """Sizes of the drawn parts [m], all proportional to the robot's reach."""

    reach: float
    link_radius: float
    slide_radius: float
    joint_radius: float
    joint_length: float
    tool_radius: float
    target_radius: float
    rope_radius: float
    base_radius: float
    base_height: float
    frame_scale: float

    @classmethod
    def for_reach(cls, reach: float) -> SceneSizes:
        from dhkit.model.keepout import HOOK_FRACTION, ROPE_FRACTION, SLIDE_FRACTION, default_link_radius

        # the model's radius rule (dhkit.model.keepout): the capsules the zones are checked against
        r = default_link_radius(reach)
        return cls(
            reach=reach,
            link_radius=r,
            slide_radius=SLIDE_FRACTION * r,
            joint_radius=1.45 * r,
            joint_length=3.2 * r,
            tool_radius=HOOK_FRACTION * r,
            target_radius=1.3 * r,
            rope_radius=ROPE_FRACTION * r,
            base_radius=4.0 * r,
            base_height=0.8 * r,
            frame_scale=3.5 * r,
        )


# ---- the Meshcat server process -------------------------------------------------------------------------


def _serve_main(host: str, port: int | None, parent_pid: int) -> None:  # pragma: no cover - child process
    """Entry point of the server process: Meshcat's bridge with its web page bound to ``host`` only."""
    import umsgpack
    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    class Swallow:
        def send(self, *_args, **_kwargs) -> None:  # the per-command replies of a batch: one reply for all
            pass

    class Bridge(ZMQWebSocketBridge):
        def make_app(self):
            app = super().make_app()
            listen = app.listen
            # Meshcat calls app.listen(port) with no address: tornado then binds every interface.
            app.listen = lambda p, **kw: listen(p, address=self.host, **kw)
            return app

        def handle_zmq(self, frames):
            # A frame's commands in one request (BATCH_COMMAND): one round trip, and the browser gets them in
            # one burst, so it renders once per drawn frame instead of on every animation frame.
            if frames[0] != BATCH_COMMAND or len(frames) != 3:
                return super().handle_zmq(frames)
            reply, self.zmq_socket = self.zmq_socket, Swallow()
            try:
                for item in umsgpack.unpackb(frames[2]):
                    super().handle_zmq([bytes(part) for part in item])
            finally:
                self.zmq_socket = reply
            reply.send(b"ok")

    def watchdog() -> None:
        # The parent may die without cleaning up (SIGKILL, crash): we go with it.
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os._exit(0)

    threading.Thread(target=watchdog, daemon=True).start()
    bridge = Bridge(host=host, port=port)
    sys.stdout.write(f"zmq_url={bridge.zmq_url}\nweb_url={bridge.web_url}\n")
    sys.stdout.flush()
    try:
        os.nice(NICE)  # the control loop in our parent comes first when the CPU is short
    except OSError:
        pass
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass


class MeshcatServer:
    """Meshcat's ZMQ/web server in a child process bound to ``host``; ``close()`` (or exit) stops it.

    The web page is at :attr:`web_url`; the visualizer talks to :attr:`zmq_url`. The child watches
    its parent and exits when the parent is gone, so even a SIGKILL leaves no orphan.
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int | None = None, timeout: float = 20.0):
        _require_meshcat()
        self.host, self.port = host, port
        if host not in ("127.0.0.1", "localhost", "::1"):
            # Meshcat's page has no authentication: whoever reaches it sees the robot move.
            log.warning("the Meshcat page binds %s: anyone who can reach it can watch", host)
        code = (
            "import sys; from dhkit.viz.meshcat_view import _serve_main; "
            "_serve_main(sys.argv[1], None if sys.argv[2] == '-' else int(sys.argv[2]), int(sys.argv[3]))"
        )
        args = [sys.executable, "-u", "-c", code, host, "-" if port is None else str(port), str(os.getpid())]
        # A session of its own: Ctrl-C in the terminal reaches us, and we stop the server in order.
        self.process = subprocess.Popen(
            args,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        self.zmq_url, self.web_url = self._read_urls(timeout)
        threading.Thread(target=self._drain_stderr, daemon=True).start()
        log.info("meshcat server pid %d at %s (zmq %s)", self.process.pid, self.web_url, self.zmq_url)

    def _read_urls(self, timeout: float) -> tuple[str, str]:
        found: dict[str, str] = {}
        deadline = time.monotonic() + timeout
        assert self.process.stdout is not None
        while len(found) < 2:
            line = self.process.stdout.readline().decode("utf-8", "replace").strip()
            if "=" in line:
                key, value = line.split("=", 1)
                found[key] = value
            elif self.process.poll() is not None or time.monotonic() > deadline:
                err = self.process.stderr.read().decode("utf-8", "replace") if self.process.stderr else ""
                self.close()
                if "Address already in use" in err or "EADDRINUSE" in err:  # not the child's traceback
                    where = f"port {self.port}" if self.port is not None else "a port Meshcat picked"
                    raise MeshcatError(
                        f"{where} is in use on {self.host}: the Meshcat page cannot listen there; choose another "
                        "port (or none: 7000 or the next free one)"
                    )
                raise MeshcatError(f"the Meshcat server on {self.host} did not start: {err.strip()[-500:]}")
        return found["zmq_url"], found["web_url"]

    def _drain_stderr(self) -> None:
        # Meshcat logs each browser connection to stderr; a full pipe would block it.
        stream = self.process.stderr
        if stream is None:
            return
        for raw in iter(stream.readline, b""):
            log.debug("meshcat: %s", raw.decode("utf-8", "replace").rstrip())

    @property
    def alive(self) -> bool:
        return self.process.poll() is None

    def close(self) -> None:
        """Stop the server process (SIGTERM, then SIGKILL after a second)."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=1.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        for stream in (self.process.stdout,):
            if stream is not None:
                stream.close()

    def __enter__(self) -> MeshcatServer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def connect_visualizer(zmq_url: str):
    """A ``meshcat.Visualizer`` on an existing server, without Meshcat's prints to stdout.

    On our own server (:class:`MeshcatServer`) ``batched(vis)`` sends a frame's commands as one request."""
    _require_meshcat()
    import meshcat
    import umsgpack
    from meshcat.visualizer import ViewerWindow

    class QuietWindow(ViewerWindow):
        def __init__(self, url: str):  # ViewerWindow.__init__ prints the URL: the CLI does that
            self.server_proc, self.zmq_url = None, url
            self.connect_zmq()
            self.web_url = self.request_web_url()
            self.connect_zmq()  # Meshcat: a reconnect after the URL request keeps the receiver working
            self._batch: list | None = None
            # our bridge answers an empty batch "ok"; Meshcat's own says the command is unknown
            self.zmq_socket.send_multipart([BATCH_COMMAND, b"", umsgpack.packb([])])
            self.can_batch = self.zmq_socket.recv() == b"ok"

        def send(self, command):
            if self._batch is None:
                return super().send(command)
            data = command.lower()
            self._batch.append([data["type"].encode("utf-8"), data["path"].encode("utf-8"), umsgpack.packb(data)])

        @contextmanager
        def batch(self):
            if not self.can_batch or self._batch is not None:
                yield
                return
            self._batch = []
            try:
                yield
            finally:
                items, self._batch = self._batch, None
                if items:
                    self.zmq_socket.send_multipart([BATCH_COMMAND, b"", umsgpack.packb(items)])
                    self.zmq_socket.recv()

    return meshcat.Visualizer(window=QuietWindow(zmq_url))


def batched(vis):
    """A context in which ``vis``'s commands go out together at its end (when its server can take them)."""
    from contextlib import nullcontext

    batch = getattr(getattr(vis, "window", None), "batch", None)
    return batch() if batch is not None else nullcontext()


@contextmanager
def sigterm_as_exit() -> Iterator[None]:
    """Within the block, SIGTERM raises SystemExit so that ``finally`` clauses (server cleanup) run."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextmanager
def sigterm_cancels() -> Iterator[list]:
    """In a running event loop: SIGTERM cancels the current task, a clean stop like Ctrl-C.

    Yields a list that is non-empty once SIGTERM arrived (so the caller can exit with 143). Raising
    from a plain signal handler instead would tear the loop down mid-select, tasks half-cancelled.
    """
    import asyncio

    loop = asyncio.get_running_loop()
    task = asyncio.current_task()
    fired: list = []

    def on_term() -> None:
        fired.append(signal.SIGTERM)
        task.cancel()

    try:
        loop.add_signal_handler(signal.SIGTERM, on_term)
    except (NotImplementedError, RuntimeError, ValueError):  # not the main thread, or no signals here
        yield fired
        return
    try:
        yield fired
    finally:
        loop.remove_signal_handler(signal.SIGTERM)


# ---- the scene ------------------------------------------------------------------------------------------


def _box_edges(lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """The 12 edges of an axis-aligned box as 24 points ``(3, 24)`` (Meshcat's LineSegments layout)."""
    corners = np.array(
        [[x, y, z] for x in (lower[0], upper[0]) for y in (lower[1], upper[1]) for z in (lower[2], upper[2])]
    )
    pairs = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    return np.array([corners[i] for pair in pairs for i in pair], dtype=np.float32).T


class RobotScene:
    """The robot drawn in a Meshcat visualizer; :meth:`update` moves it.

    Objects live under ``/meshcat/dhkit``: ``robot/link_NN`` (one per skeleton segment),
    ``robot/joint_<name>``, ``robot/frame_K`` (D-H frames 0..n and the tool), ``robot/tool``,
    ``robot/base``; for an end-effector sub-chain ``<sub name>/link_NN`` and ``<sub name>/hook``; then
    ``target``, ``trail``, ``workspace``. The sub-chain starts at a quarter of its range (the crane's
    hook on a short rope) until the first state arrives.
    """

    def __init__(self, vis, robot, *, trail_length: int = 400, show_frames: bool = True, show_workspace: bool = True):
        _require_meshcat()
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
        vis[self.path("robot", "base")].set_transform(_z_to_y(base @ trans(z=-0.5 * s.base_height)))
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
                g.LineSegments(g.PointsGeometry(_box_edges(ws.lower, ws.upper)), g.LineBasicMaterial(color=BOX_COLOR))
            )
        self.build_zones()
        self._setup_stage()
        self.update(self.q, self.q_sub)

    # -- keep-out zones: translucent, the one that stopped a command lit
    stopped_zone: str | None = None  # set from each command's `keepout`; drawn on the next update
    _lit_zone: str | None = None

    def build_zones(self) -> None:
        """Draw the robot file's keep-out zones (base frame) under ``zones/<name>``; none lit."""
        import meshcat.geometry as g

        self._lit_zone = None
        for zone in self.robot.keepout.zones:
            geometry, place = zone_geometry(zone, self.sizes.reach)
            node = self.vis[self.path("zones", zone.name)]
            node.set_object(geometry(g), _zone_material(g, lit=False))
            node.set_transform(place)

    def light_zone(self, name: str | None) -> None:
        """Light zone ``name`` (the one that stopped the last command); ``None`` puts every zone back."""
        import meshcat.geometry as g

        if name == self._lit_zone:
            return
        zones = {z.name: z for z in self.robot.keepout.zones}
        for which, lit in ((self._lit_zone, False), (name, True)):
            if which in zones:
                geometry, _ = zone_geometry(zones[which], self.sizes.reach)
                self.vis[self.path("zones", which)].set_object(geometry(g), _zone_material(g, lit=lit))
        self._lit_zone = name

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
        from dhkit.viz.scene_sea import SeaScene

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
        from dhkit.model.dh import pose as placement

        if self.robot.mount is None:
            return
        p = np.asarray(vessel_pose, dtype=float)
        vessel = self._sea_inv @ placement(p[:3], p[3:])  # the vessel frame in the calm robot frame
        self._place(self.path("vessel"), vessel)
        self._place(self.path("sea"), self._sea_inv @ trans(z=self._sea_scene.offset(elevation)))
        self._sea_scene.update(t)
        riding = vessel @ self.robot.mount.placement
        for part in ("robot", "target", "zones") + ((self.sub.name,) if self.sub is not None else ()):
            self._place(self.path(part), riding)
        if hook is not None and self.sub is not None:
            skel = self._sub_skeleton(self.q, self.q_sub)
            top, hanging = skel.points[0], skel.points[-1]
            swing = _rotation_between(hanging - top, np.asarray(hook, dtype=float) - top)
            points = top + (skel.points - top) @ swing.T
            for j in range(skel.n_segments):
                self._place(self.path(self.sub.name, f"link_{j:02d}"),
                            segment_transform(points[j], points[j + 1], 1e-6 * self.sizes.reach))
            self._place(self.path(self.sub.name, "hook"),
                        trans(*(points[-1] - np.array([0.0, 0.0, self.sizes.tool_radius]))) @ _z_to_y(np.eye(4)))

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
            self._place(self.path("robot", f"joint_{joint.name}"), _z_to_y(place) if joint.revolute else place)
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
                trans(*(hook_at - np.array([0.0, 0.0, s.tool_radius]))) @ _z_to_y(np.eye(4)),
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


    # -- anti-sway status: a label over the scene (the method, the rope and the frequency it is tuned for)
    def show_status(self, text: str | None) -> None:
        """A text label ``text`` (lines split at newlines) above the workspace, facing the default camera;
        None or empty hides it. Drawn as a thin textured box at ``/meshcat/dhkit/status``."""
        import meshcat.geometry as g

        node = self.vis[self.path("status")]
        if not text:
            node.set_property("visible", False)
            return
        png, aspect = status_png(text)
        height = 0.06 * self.sizes.reach * max(1, text.count("\n") + 1)
        width = height * aspect
        node.set_object(
            g.Box([width, height, 1e-4 * self.sizes.reach]),
            g.MeshBasicMaterial(map=g.ImageTexture(image=g.PngImage(png)), transparent=True),
        )
        ws = self.robot.workspace
        up = np.array([0.0, 0.0, 1.0])
        facing = np.array([1.0, -1.35, 0.0]) / np.hypot(1.0, 1.35)  # the default camera's side, horizontal
        right = np.cross(up, facing)
        # over the robot, below the top of the view: halfway from the view's centre to the workspace's top
        where = self.view_center + np.array([0.0, 0.0, 0.55 * max(ws.upper[2] - self.view_center[2], height)])
        place = np.eye(4)
        place[:3, :3] = np.column_stack([right, up, facing])
        place[:3, 3] = where
        node.set_transform(place)
        node.set_property("visible", True)


# status events shown on the view's label: event -> (which line, shown (True) or cleared (False))
NOTICE_EVENTS = {"out_of_reach": ("reach", True), "in_reach": ("reach", False),
                 "falling_behind": ("lag", True), "on_time": ("lag", False)}


class ViewLabel:
    """The text of the view's label: the anti-sway line and the operator's current notices (out of reach, the
    loop falling behind), each line set by its status event and cleared by its opposite."""

    def __init__(self):
        self.sway: str | None = None
        self.notices: dict[str, str | None] = {}

    def take(self, msg: dict) -> bool:
        """Read a server message; True when it changed the label."""
        event = msg.get("event") if msg.get("type") == "status" else None
        if event == "anti_sway":
            self.sway = sway_label(msg.get("anti_sway"))
            return True
        if event in NOTICE_EVENTS:
            kind, shown = NOTICE_EVENTS[event]
            self.notices[kind] = str(msg.get("message", "")) if shown else None
            return True
        return False

    @property
    def text(self) -> str | None:
        return "\n".join(t for t in (self.sway, *self.notices.values()) if t) or None


def sway_label(status: dict | None) -> str | None:
    """The view's anti-sway line for a status ``anti_sway`` dict (``SwayStatus.as_dict()``; the welcome's and
    the ``anti_sway`` status events'): method, rope length, tuned frequency and period; None without one."""
    if not status:
        return None
    method = str(status.get("method", "off"))
    if method == "off":
        return "anti-sway off"
    parts = [f"anti-sway {method.upper() if method != 'feedback' else method}"]
    if status.get("rope_length") is not None:
        parts.append(f"rope {float(status['rope_length']):.1f} m")
    if status.get("omega") is not None:
        parts.append(f"{float(status['omega']):.3f} rad/s")
    if status.get("period") is not None:
        parts.append(f"period {float(status['period']):.2f} s")
    text = " \u00b7 ".join(parts)
    if status.get("message"):
        text += "\n" + str(status["message"])
    return text


def status_png(text: str, font_size: int = 40) -> tuple[bytes, float]:
    """``text`` rendered dark on a light, slightly transparent panel: ``(PNG bytes, width / height)``."""
    import io

    from PIL import Image, ImageDraw, ImageFont

    font = ImageFont.load_default(size=font_size)
    lines = text.split("\n")
    probe = ImageDraw.Draw(Image.new("RGBA", (1, 1)))
    boxes = [probe.textbbox((0, 0), line, font=font) for line in lines]
    pad = font_size // 2
    line_h = int(font_size * 1.3)
    width = max(b[2] - b[0] for b in boxes) + 2 * pad
    height = line_h * len(lines) + 2 * pad
    image = Image.new("RGBA", (width, height), (255, 255, 255, 215))
    draw = ImageDraw.Draw(image)
    for k, line in enumerate(lines):
        draw.text((pad, pad + k * line_h), line, fill=(20, 30, 60, 255), font=font)
    buf = io.BytesIO()
    image.save(buf, format="PNG")
    return buf.getvalue(), width / height


def zone_geometry(zone, reach: float):
    """``(make, placement (4, 4))`` of a keep-out zone in the base frame: ``make(meshcat.geometry)`` builds
    the Meshcat geometry. A half-space is drawn as a slab 2.5 reaches square and 1 % of the reach thick,
    just inside its plane."""
    place = np.eye(4)
    place[:3, :3] = zone.axes
    place[:3, 3] = zone.center
    if zone.type == "box":
        return (lambda g: g.Box(zone.size.tolist())), place
    if zone.type == "cylinder":
        return (lambda g: g.Cylinder(zone.length, zone.radius)), _z_to_y(place)
    n = zone.normal
    z = n / np.linalg.norm(n)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    slab = np.eye(4)
    slab[:3, 0], slab[:3, 1], slab[:3, 2] = x, np.cross(z, x), z
    thick = 0.01 * reach
    slab[:3, 3] = zone.center - z * 0.5 * thick
    side = 2.5 * reach
    return (lambda g: g.Box([side, side, thick])), slab


def _zone_material(g, lit: bool):
    color, opacity = (ZONE_LIT_COLOR, ZONE_LIT_OPACITY) if lit else (ZONE_COLOR, ZONE_OPACITY)
    return g.MeshLambertMaterial(color=color, opacity=opacity, transparent=True, depthWrite=False)


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation ``(3, 3)`` turning direction ``a`` into direction ``b`` (Rodrigues)."""
    a = a / max(np.linalg.norm(a), 1e-12)
    b = b / max(np.linalg.norm(b), 1e-12)
    v, c = np.cross(a, b), float(np.dot(a, b))
    if c < -1.0 + 1e-9:  # opposite: any half turn about an axis normal to a
        axis = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    k = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + k + k @ k / (1.0 + c)


@dataclass(frozen=True)
class ViewHandle:
    """What a running view tells its caller: the page to open and the scene it drives."""

    web_url: str
    zmq_url: str
    scene: RobotScene


@contextmanager
def open_view(
    robot, *, host: str = DEFAULT_HOST, port: int | None = None, zmq_url: str | None = None, **scene_options
) -> Iterator[ViewHandle]:
    """A Meshcat server (ours, bound to ``host``, unless ``zmq_url`` names one) with the robot built.

    The server process stops when the block exits, SIGTERM included.
    """
    server = None if zmq_url else MeshcatServer(host=host, port=port)
    try:
        with sigterm_as_exit():
            vis = connect_visualizer(zmq_url or server.zmq_url)
            scene = RobotScene(vis, robot, **scene_options)
            scene.build()
            yield ViewHandle(web_url=vis.url(), zmq_url=zmq_url or server.zmq_url, scene=scene)
    finally:
        if server is not None:
            server.close()


class SceneDrawer:
    """Draws the latest state in a thread of its own, at most ``rate`` times a second.

    Each Meshcat update is a series of ZMQ round trips (milliseconds); drawing off the event loop keeps
    the view client's feedback to the server on time. Only the newest state is drawn: a slow browser
    or server drops frames, never delays the control loop.
    """

    def __init__(self, scene: RobotScene, rate: float = 30.0):
        self.scene = scene
        self.period = 1.0 / rate
        self.frames = 0
        self.error: BaseException | None = None
        self._latest: tuple | None = None
        self._stop = False
        self._cv = threading.Condition()
        self._thread = threading.Thread(target=self._loop, name="meshcat-drawer", daemon=True)
        self._thread.start()

    def submit(self, q, q_sub=None, target=None, sea=None) -> None:
        """The newest state; ``sea`` is ``(vessel_pose (6,), elevation [m], hook (3,) or None[, t [s]])`` at sea."""
        with self._cv:
            self._latest = (
                np.array(q, dtype=float),
                None if q_sub is None else np.array(q_sub, dtype=float),
                None if target is None else np.array(target, dtype=float),
                sea,
            )
            self._cv.notify()

    _status: str | None = None  # anti-sway: the label text waiting to be drawn (see submit_status)
    _status_new = False

    def submit_status(self, text: str | None) -> None:
        """The anti-sway label's new text (drawn with the next frame, in the drawer's thread)."""
        with self._cv:
            self._status, self._status_new = text, True
            self._cv.notify()

    def _loop(self) -> None:
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._stop or self._latest is not None or self._status_new)
                if self._stop:
                    return
                item, self._latest = self._latest, None
                status, new_status, self._status_new = self._status, self._status_new, False
            started = time.monotonic()
            try:
                if new_status:
                    self.scene.show_status(status)
                if item is None:
                    continue
                with batched(getattr(self.scene, "vis", None)):  # one round trip, one render in the browser, per frame
                    self.scene.update(*item[:3])
                    if item[3] is not None:
                        self.scene.update_sea(*item[3])
                self.frames += 1
            except Exception as exc:  # the Meshcat server went away: stop drawing, keep the client alive
                log.warning("the Meshcat view stopped drawing: %s", exc)
                self.error = exc
                return
            time.sleep(max(0.0, self.period - (time.monotonic() - started)))

    def close(self, timeout: float = 2.0) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._thread.join(timeout)


@dataclass(frozen=True)
class ViewResult:
    """What a Meshcat view session did."""

    web_url: str
    commands: int
    frames: int
    closed_by_server: bool = False  # the control server closed the connection (it stopped)


async def run_view_async(
    robot=None,
    host: str = "127.0.0.1",
    port: int = 8765,
    *,
    token: str | None = None,
    lag: float | None = None,
    duration: float | None = None,
    feedback: bool = True,
    meshcat_host: str = DEFAULT_HOST,
    meshcat_port: int | None = None,
    zmq_url: str | None = None,
    draw_rate: float = 30.0,
    on_ready: Callable[[str], None] | None = None,
    on_status: Callable[[dict], None] | None = None,
    q0=None,
    q_sub0=None,
    plant=None,
    on_vessel: Callable | None = None,
    publish_vessel: bool = False,
    publish_swing: bool = False,
) -> ViewResult:
    """The Meshcat view client: the headless view's simulated joints and feedback, drawn in Meshcat.

    Connects a :class:`~dhkit.net.clients.ViewClient` to the control server at ``host:port``, starts a
    Meshcat server bound to ``meshcat_host`` (127.0.0.1 unless told otherwise; or uses ``zmq_url``),
    builds the robot (``robot`` or the one the server names), calls ``on_ready(web_url)``, then follows
    commands until the server closes or ``duration`` [s] passes. The Meshcat server stops on return.

    ``plant`` (a :class:`~dhkit.sim.plant.MujocoPlant`) replaces the simulated joints: the view then
    draws the sea, the deck riding on it and the hook where the plant says, and calls
    ``on_vessel(sample)`` for each of ``plant.mru_samples()`` after each command (the MRU's output, for the
    controller's compensation).
    ``publish_vessel`` also sends that pose to the server as a ``vessel`` message before each state;
    ``publish_swing`` the plant's hook swing as a ``swing`` message (for ``serve --anti-sway feedback``).
    The server's anti-sway status (welcome, ``anti_sway`` events) is drawn as a label over the scene.
    """
    from dhkit.net.clients import ViewClient

    drawer: SceneDrawer | None = None

    def on_state(theta, command, view) -> None:
        sea = None
        if plant is not None:
            if on_vessel is not None:
                for sample in plant.mru_samples():  # every MRU output since the last command
                    on_vessel(sample)
            mru = plant.vessel_state()  # the scene draws the vessel where it is, not where the MRU says
            motion = getattr(plant, "vessel_motion", None)
            waves = getattr(motion, "waves", None)
            sea = (mru.pose, float(waves.elevation(plant.t)) if waves is not None else 0.0, plant.hook_position(),
                   plant.t)
        if drawer is not None:
            drawer.scene.stopped_zone = getattr(command, "keepout", None)  # lit on the next drawing
            drawer.submit(theta, view.actuators.theta_sub, command.target, sea)

    label = ViewLabel()  # anti-sway (the welcome's, then each 'anti_sway' event) and the operator's notices

    def on_sway_status(msg: dict) -> None:
        if label.take(msg) and drawer is not None:
            drawer.submit_status(label.text)
        if on_status is not None:
            on_status(msg)

    server = None if zmq_url else MeshcatServer(host=meshcat_host, port=meshcat_port)
    client = ViewClient(
        robot,
        host,
        port,
        token=token,
        lag=lag,
        feedback=feedback,
        name="meshcat view",
        on_state=on_state,
        on_status=on_sway_status,
        q0=q0,
        q_sub0=q_sub0,
        publish_vessel=publish_vessel,
        publish_swing=publish_swing,
    )
    if plant is not None:
        client.actuators = plant  # the view client steps it instead of the simulated joints
    try:
        await client.connect()
        vis = connect_visualizer(zmq_url or server.zmq_url)
        scene = RobotScene(vis, client.robot)
        scene.q = client.actuators.theta
        if scene.sub is not None:
            scene.q_sub = client.actuators.theta_sub
        scene.build()
        if plant is not None:
            scene.build_sea(getattr(getattr(plant, "vessel_motion", None), "waves", None))
        drawer = SceneDrawer(scene, rate=draw_rate)
        welcome_sway = (client.welcome or {}).get("anti_sway")
        if label.sway is None and welcome_sway:
            label.sway = sway_label(welcome_sway)
        if label.text:
            drawer.submit_status(label.text)
        web_url = vis.url()
        if on_ready is not None:
            on_ready(web_url)
        try:
            commands = await client.run(duration=duration)
        finally:
            await client.close()
        return ViewResult(
            web_url=web_url, commands=commands, frames=drawer.frames, closed_by_server=client.closed_by_server
        )
    finally:
        if drawer is not None:
            drawer.close()
        if server is not None:
            server.close()


def run_view(robot=None, host: str = "127.0.0.1", port: int = 8765, **kwargs) -> ViewResult | None:
    """:func:`run_view_async` until it ends or Ctrl-C (then ``None``).

    SIGTERM stops it as cleanly as Ctrl-C (the Meshcat server stops too), then exits with 143. A
    repeated signal during that shutdown is ignored (no ``KeyboardInterrupt`` half-way through it).
    """
    from dhkit.net.session import run_until_signalled

    result, signum = run_until_signalled(run_view_async(robot, host, port, **kwargs))
    if signum == signal.SIGTERM:
        raise SystemExit(128 + signal.SIGTERM)
    return result


__all__ = [
    "MeshcatServer",
    "RobotScene",
    "SceneDrawer",
    "SceneSizes",
    "Skeleton",
    "ViewHandle",
    "ViewResult",
    "connect_visualizer",
    "open_view",
    "run_view",
    "run_view_async",
    "segment_transform",
    "sigterm_as_exit",
    "sigterm_cancels",
    "skeleton",
]
