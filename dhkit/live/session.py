"""A live session in one process: the control server, a view (headless or Meshcat) and an input, started in order
and stopped together whatever ends the session.

``dhkit run`` (a device or the scripted demo, optionally at sea and with anti-sway) and tests and benchmarks
(:func:`run_local`: a scripted path over real loopback sockets, the view's samples recorded) compose the same
parts here; ``dhkit serve`` builds its server with :func:`make_server`. The order: the server starts, then the
view (until it is ready: Meshcat's page up), then the input; when the input ends (or the view fails, or the
session is cancelled) the view is stopped, then the server.
"""

from __future__ import annotations

import asyncio
import logging
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from dhkit.control.mapping import Mapping
from dhkit.net.clients import InputClient, ViewClient
from dhkit.net.config import ServerConfig
from dhkit.net.server import ControlServer

RUN_DRAW_RATE = 20.0  # [Hz] dhkit run: the view draws in the control loop's process (`dhkit view`: 30 Hz)
SWITCH_INTERVAL = 0.001  # [s] dhkit run: how long a thread waits for the GIL before asking the holder for it


def make_server(robot, *, solver, mode: str, config: ServerConfig, mapping: Mapping | None = None, compensator=None,
                anti_sway=None) -> ControlServer:
    """The control server with its controller's at-sea compensation and anti-sway set (either may be None)."""
    server = ControlServer(robot, solver=solver, mapping=mapping, mode=mode, config=config)
    if anti_sway is not None:
        server.controller.set_anti_sway(anti_sway)
    if compensator is not None:
        server.controller.set_compensation(compensator)
    return server


def local_host(host: str) -> str:
    """The address clients on this machine use: a server bound to every interface is reached on the loopback."""
    return "127.0.0.1" if host in ("0.0.0.0", "::", "") else host


@dataclass(frozen=True)
class MeshcatOptions:
    """The Meshcat view of a live session: the page's address (port None: 7000 or the next free one)."""

    host: str = "127.0.0.1"
    port: int | None = None
    draw_rate: float = RUN_DRAW_RATE  # [Hz]


@dataclass(frozen=True)
class LiveRun:
    """What a live session did: the server's ``address`` and ``stats``, the ``inputs`` sent (None: no input
    client), the server's ``errors`` to the input client, the Meshcat view's ``commands`` (None for the
    headless view), the headless ``view`` (None for Meshcat), the controller's ``mapping``, ``url`` of the
    Meshcat page and ``cpu_s`` [s] this process's CPU time (all its threads) when the session ended."""

    address: tuple
    stats: dict
    inputs: int | None
    errors: list = field(repr=False)
    commands: int | None
    view: ViewClient | None = field(repr=False)
    mapping: Mapping
    url: str | None
    cpu_s: float


async def run_session(
    robot,
    make_source: Callable[[dict], Callable] | None,
    *,
    solver,
    mode: str,
    config: ServerConfig,
    duration: float | None,
    mapping: Mapping | None = None,
    lag: float | None = None,
    q0=None,
    at_sea=None,
    anti_sway=None,
    meshcat: MeshcatOptions | None = None,
    input_rate: float | None = None,
    input_name: str = "input",
    settle: float = 0.0,
    view_duration: float | None = None,
    keep_history: bool = False,
    switch_interval: float | None = None,
    on_server: Callable | None = None,
    on_ready: Callable[[str], None] | None = None,
    on_input: Callable | None = None,
    on_status: Callable[[dict], None] | None = None,
    on_state: Callable | None = None,
) -> LiveRun:
    """Serve ``robot``, follow with a view, drive with ``make_source(welcome)`` (None: no input, the dead man
    holds for ``duration`` [s]); every part stops here, whatever stopped the session.

    ``at_sea`` (:class:`dhkit.live.at_sea.AtSea`) makes the MuJoCo plant the view's joints, its MRU feeding the
    controller's compensation in-process; ``anti_sway`` (:class:`dhkit.control.shaping.AntiSway`) shapes the
    tip, feedback reading the plant's hook swing in-process. ``meshcat`` None: the headless view (``q0`` its
    starting joints, ``keep_history`` its received commands kept, ``view_duration`` [s] how long it runs at
    most). After the input, ``settle`` [s] lets the last commands reach the view. ``switch_interval``
    (:data:`SWITCH_INTERVAL` for ``dhkit run``) shortens the process's GIL switch interval. Hooks: ``on_server(server)``
    once it listens, ``on_ready(url)`` when the Meshcat page is up, ``on_input(source)`` when the input starts,
    ``on_status(msg)`` the view's status messages, ``on_state(theta_a, command, view)`` the headless view's.
    """
    from dhkit.live.at_sea import with_swing

    if switch_interval is not None:  # at most this long [s] before a waiting thread asks for the GIL
        sys.setswitchinterval(min(sys.getswitchinterval(), switch_interval))
    if on_status is not None:
        # the server logs its notices (out of reach, falling behind) for `dhkit serve`; here on_status shows them
        logging.getLogger("dhkit.net.server").addFilter(lambda record: not hasattr(record, "notice"))
    if config.tls_cert:  # this process's own view and input trust the server's certificate (self-signed)
        from dhkit.net.client_connection import TLS_CA_ENV

        os.environ.setdefault(TLS_CA_ENV, config.tls_cert)
    plant = on_vessel = compensator = None
    if at_sea is not None:  # the MuJoCo plant as the view's joints; its MRU feeds the controller in-process
        plant, compensator = at_sea.plant, at_sea.compensator
    server = make_server(robot, solver=solver, mode=mode, config=config, mapping=mapping, compensator=compensator,
                         anti_sway=anti_sway)
    if compensator is not None:
        on_vessel = server.controller.receive_vessel
    if anti_sway is not None and plant is not None:  # feedback reads the plant's hook swing in-process
        on_vessel = with_swing(server.controller, plant, on_vessel)
    view_task = waiter = view = None
    url: list[str] = []
    inputs, errors, commands = None, [], None
    host, port = await server.start()
    try:
        local = local_host(host)
        if on_server is not None:
            on_server(server)
        ready = asyncio.Event()

        def page_ready(page: str) -> None:
            url.append(page)
            if on_ready is not None:
                on_ready(page)
            ready.set()

        if meshcat is None:
            def state(theta, command, client) -> None:
                if on_vessel is not None:
                    for sample in plant.mru_samples():  # every MRU output since the last tick
                        on_vessel(sample)
                if on_state is not None:
                    on_state(theta, command, client)

            view = ViewClient(robot, local, port, token=config.token, lag=lag, q0=q0, on_status=on_status,
                              on_state=state if plant is not None or on_state is not None else None,
                              keep_history=keep_history)
            if plant is not None:
                view.actuators = plant
            await view.connect()
            view_task = asyncio.create_task(view.run(duration=view_duration))
            ready.set()
        else:
            from dhkit.viz.view_client import run_view_async

            view_task = asyncio.create_task(run_view_async(
                robot, local, port, token=config.token, lag=lag, meshcat_host=meshcat.host,
                meshcat_port=meshcat.port, on_ready=page_ready, on_status=on_status, plant=plant,
                on_vessel=on_vessel, draw_rate=meshcat.draw_rate))
        waiter = asyncio.create_task(ready.wait())
        await asyncio.wait({view_task, waiter}, return_when=asyncio.FIRST_COMPLETED)
        if view_task.done():
            view_task.result()  # the view failed to start: its error, not a hang
        if make_source is None:
            await asyncio.sleep(duration)
        else:
            async with InputClient(local, port, token=config.token, name=input_name) as client:
                source = make_source(client.welcome)
                if on_input is not None:
                    on_input(source)
                # the input runs while the view (the plant) does: a view that fails (a diverging plant) stops it
                driving = asyncio.create_task(client.run(source, rate=input_rate or config.rate, duration=duration))
                await asyncio.wait({driving, view_task}, return_when=asyncio.FIRST_COMPLETED)
                if view_task.done() and not view_task.cancelled() and view_task.exception() is not None:
                    driving.cancel()
                    raise view_task.exception()
                inputs = await driving
                errors = list(client.errors)
        if settle > 0:
            await asyncio.sleep(settle)  # the last commands reach the view
    finally:
        if waiter is not None:
            waiter.cancel()
        if view_task is not None:
            view_task.cancel()
            try:
                result = await view_task
                if result is not None and hasattr(result, "commands"):
                    commands = result.commands
            except (asyncio.CancelledError, Exception):  # stopping: the view's own errors were reported
                pass
        if view is not None:
            await view.close()
        cpu_s = time.process_time()
        await server.stop()
    return LiveRun(address=(host, port), stats=dict(server.stats), inputs=inputs, errors=errors, commands=commands,
                   view=view, mapping=server.controller.mapping, url=url[0] if url else None, cpu_s=cpu_s)


@dataclass(frozen=True)
class SessionResult:
    """What happened. ``times`` ``(N,)`` [s since start], ``tool`` ``(N, 3)`` [m] actual tool points
    after each command, ``theta`` ``(N, n)``; ``commands`` the command messages as received."""

    times: np.ndarray
    tool: np.ndarray
    theta: np.ndarray
    commands: list = field(repr=False)
    mapping: Mapping | None = None
    inputs_sent: int = 0
    stats: dict = field(default_factory=dict)
    address: tuple = ()


async def run_local_async(
    robot,
    source,
    *,
    solver="dls",
    mode: str = "position",
    duration: float = 5.0,
    rate: float = 50.0,
    input_rate: float | None = None,
    mapping: Mapping | None = None,
    lag: float | None = None,
    q0=None,
    record: str | None = None,
    time_budget: float | None = None,
    port: int = 0,
    on_state: Callable | None = None,
    on_server: Callable | None = None,
) -> SessionResult:
    """Serve ``robot``, follow with a headless view, drive with ``source(t) -> ControlInput``: the same three
    programs as ``dhkit serve``, ``dhkit view --headless`` and ``dhkit input --device script``, on loopback.

    ``source`` is a scripted path (:func:`dhkit.devices.script.make_path`) or any callable; ``None``
    sends nothing (the dead man holds). ``q0`` is the view's starting joints (default home).
    ``on_state(theta_a, command, view)`` is the view's hook (see :class:`ViewClient`);
    ``on_server(server)`` is called once it listens (e.g. to print the address).
    """
    config = ServerConfig(host="127.0.0.1", port=port, rate=rate, record=record, time_budget=time_budget)
    loop = asyncio.get_running_loop()
    start = [loop.time()]
    times, tool, theta = [], [], []

    def listening(server) -> None:
        if on_server is not None:
            on_server(server)
        start[0] = loop.time()  # the times count from here, once the server listens

    def record_state(theta_a, command, view):
        times.append(loop.time() - start[0])
        tool.append(view.tool_position())
        theta.append(theta_a)
        if on_state is not None:
            on_state(theta_a, command, view)

    run = await run_session(
        robot, None if source is None else (lambda welcome: source), solver=solver, mode=mode, config=config,
        duration=duration, mapping=mapping, lag=lag, q0=q0, input_rate=input_rate, settle=2.0 / rate,
        view_duration=duration + 0.5, keep_history=True, on_server=listening, on_state=record_state)
    return SessionResult(
        times=np.array(times),
        tool=np.array(tool).reshape(-1, 3),
        theta=np.array(theta).reshape(-1, robot.n),
        commands=[m for _, m in run.view.received],
        mapping=run.mapping,
        inputs_sent=run.inputs or 0,
        stats=run.stats,
        address=run.address,
    )


def run_local(robot, source, **kwargs) -> SessionResult:
    """:func:`run_local_async` from synchronous code (starts its own event loop)."""
    return asyncio.run(run_local_async(robot, source, **kwargs))
