"""The client programs of ``dhkit input`` and ``dhkit view``: an input client playing a source to its end, and
the view's plant and headless run; each returns what happened (the CLI prints it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from dhkit.errors import InvalidParameterError


@dataclass(frozen=True)
class ClientRun:
    """What a client did: ``count`` inputs sent (or commands received), the server's ``errors`` to it and
    ``closed_reason`` when the server closed the connection (None: it ended by itself)."""

    count: int
    errors: list = field(default_factory=list, repr=False)
    closed_reason: str | None = None


async def play_input(host: str, port: int, make_source: Callable[[dict], Callable], *, token: str | None = None,
                     takeover: bool = False, rate: float = 50.0, duration: float | None = None,
                     on_message: Callable[[dict], None] | None = None,
                     on_connect: Callable[[dict, object], None] | None = None,
                     on_tick: Callable | None = None) -> ClientRun:
    """Connect an input client, build its source from the server's welcome (``make_source(welcome)``: a
    scripted path is sized from the server's mapping) and send it until it ends, ``duration`` [s] passes or
    the server closes. A recording (:class:`~dhkit.devices.replay.ReplaySource`) plays each input once at its
    recorded time, after checking it was recorded on this robot. ``on_connect(welcome, source)`` is called
    once the source is built, ``on_tick(t, input)`` after each input sent."""
    from dhkit.devices.replay import ReplaySource
    from dhkit.net.clients import InputClient, ServerClosed

    client = InputClient(host, port, token=token, takeover=takeover, on_message=on_message)
    welcome = await client.connect()
    src = make_source(welcome)
    if on_connect is not None:
        on_connect(welcome, src)
    played = [0]

    async def send_once(s):
        await client.send(s)
        played[0] += 1

    try:
        if isinstance(src, ReplaySource):  # each recorded input once, at its recorded time
            src.check_robot(welcome["robot"])
            sent = await src.play(send_once, duration=duration, stop=lambda: client.closed_by_server, on_sent=on_tick)
        else:
            sent = await client.run(src, rate=rate, duration=duration, on_tick=on_tick)
    except ServerClosed:  # the server went away mid-replay: what was sent, then "closed"
        client.closed_by_server = True
        sent = played[0]
    finally:
        await client.close()
    return ClientRun(sent, list(client.errors), client.closed_reason if client.closed_by_server else None)


def view_plant(robot, plant: str, sea: str | None, mru: str | None):
    """The plant ``dhkit view --plant/--sea/--mru`` steps (a :class:`~dhkit.sim.plant.MujocoPlant`), or None
    for the simulated joints; a plant needs the robot file (``robot`` None: the server's robot)."""
    if plant == "kinematic" and sea is None:
        return None
    from dhkit.live.at_sea import at_sea_setup

    if robot is None:
        raise InvalidParameterError(f"--plant {'mujoco' if sea else plant} needs --robot: the plant is "
                                    "built from the robot file")
    at_sea = at_sea_setup(robot, plant, sea, "off", "earth", mru)
    return at_sea.plant if at_sea else None


def plant_publishes(plant) -> tuple[bool, bool]:
    """``(vessel, swing)``: whether a view on ``plant`` sends the server 'vessel' messages (a plant on a vessel)
    and 'swing' messages (a hanging hook)."""
    if plant is None:
        return False, False
    return getattr(plant, "vessel_motion", None) is not None, plant.state().swing is not None


async def run_headless_view(robot, host: str, port: int, *, plant=None, token: str | None = None,
                            lag: float | None = None, duration: float | None = None, feedback: bool = True,
                            on_state: Callable | None = None, on_status: Callable[[dict], None] | None = None,
                            on_welcome: Callable[[dict], None] | None = None) -> ClientRun:
    """A headless view client (``robot`` None: the server's) following the server until it closes or
    ``duration`` [s] passes; ``plant`` steps instead of the simulated joints and reports the vessel and the
    hook's swing when it has them. ``on_welcome(welcome)`` once connected; returns the commands received."""
    from dhkit.net.clients import ViewClient

    vessel, swing = plant_publishes(plant)
    view = ViewClient(robot, host, port, token=token, lag=lag, feedback=feedback, on_state=on_state,
                      on_status=on_status, publish_vessel=vessel, publish_swing=swing)
    if plant is not None:
        view.actuators = plant  # the MuJoCo plant steps instead of the simulated joints
    welcome = await view.connect()
    if on_welcome is not None:
        on_welcome(welcome)
    try:
        count = await view.run(duration=duration)
    finally:
        await view.close()
    return ClientRun(count, list(view.errors), view.closed_reason if view.closed_by_server else None)
