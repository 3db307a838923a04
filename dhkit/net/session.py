"""Server, headless view and scripted input in one process, over real loopback sockets.

For tests, benchmarks and ``dhkit run``: the same three programs as ``dhkit serve``, ``dhkit view
--headless`` and ``dhkit input --device script``, started together on an ephemeral port.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from dhkit.control.mapping import Mapping
from dhkit.net.clients import InputClient, ViewClient
from dhkit.net.server import ControlServer, ServerConfig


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
    """Serve ``robot``, follow with a headless view, drive with ``source(t) -> ControlInput``.

    ``source`` is a scripted path (:func:`dhkit.devices.script.make_path`) or any callable; ``None``
    sends nothing (the dead man holds). ``q0`` is the view's starting joints (default home).
    ``on_state(theta_a, command, view)`` is the view's hook (see :class:`ViewClient`);
    ``on_server(server)`` is called once it listens (e.g. to print the address).
    """
    config = ServerConfig(host="127.0.0.1", port=port, rate=rate, record=record, time_budget=time_budget)
    server = ControlServer(robot, solver=solver, mapping=mapping, mode=mode, config=config)
    host, bound = await server.start()
    if on_server is not None:
        on_server(server)
    loop = asyncio.get_running_loop()
    start = loop.time()
    times, tool, theta = [], [], []

    def record_state(theta_a, command, view):
        times.append(loop.time() - start)
        tool.append(view.tool_position())
        theta.append(theta_a)
        if on_state is not None:
            on_state(theta_a, command, view)

    view = ViewClient(robot, host, bound, lag=lag, q0=q0, on_state=record_state, keep_history=True)
    sent = 0
    try:
        await view.connect()
        view_task = asyncio.create_task(view.run(duration=duration + 0.5))
        if source is not None:
            async with InputClient(host, bound) as client:
                sent = await client.run(source, rate=input_rate or rate, duration=duration)
        else:
            await asyncio.sleep(duration)
        await asyncio.sleep(2.0 / rate)  # the last commands reach the view
        view_task.cancel()
        try:
            await view_task
        except asyncio.CancelledError:
            pass
        await view.close()
    finally:
        await server.stop()
    return SessionResult(
        times=np.array(times),
        tool=np.array(tool).reshape(-1, 3),
        theta=np.array(theta).reshape(-1, robot.n),
        commands=[m for _, m in view.received],
        mapping=server.controller.mapping,
        inputs_sent=sent,
        stats=dict(server.stats),
        address=(host, bound),
    )


def run_local(robot, source, **kwargs) -> SessionResult:
    """:func:`run_local_async` from synchronous code (starts its own event loop)."""
    return asyncio.run(run_local_async(robot, source, **kwargs))

