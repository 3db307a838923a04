"""The network view client drawn in Meshcat (:func:`run_view`), and :func:`open_view` for a scene alone."""

from __future__ import annotations

import signal
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

from dhkit.signals import run_until_signalled, sigterm_as_exit
from dhkit.viz.drawer import SceneDrawer
from dhkit.viz.meshcat_server import DEFAULT_HOST, MeshcatServer, connect_visualizer
from dhkit.viz.scene import RobotScene
from dhkit.viz.scene_label import ViewLabel, sway_label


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
    from dhkit.net.clients import ViewClient  # the network side: imported only when a client runs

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
    result, signum = run_until_signalled(run_view_async(robot, host, port, **kwargs))
    if signum == signal.SIGTERM:
        raise SystemExit(128 + signal.SIGTERM)
    return result


__all__ = ["ViewHandle", "ViewResult", "open_view", "run_view", "run_view_async"]
