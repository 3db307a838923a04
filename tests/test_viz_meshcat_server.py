"""Meshcat's process (dhkit.viz.meshcat_server) and the view client: loopback only, cleaned up on every signal."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import dhkit
from dhkit.viz.meshcat_server import MeshcatServer
from tests.procutil import children, pid_alive

ROBOTS = dhkit.shipped_robots()


def _listening_addresses(port: int) -> set[str]:
    """Local addresses listening on ``port`` (IPv4), from /proc/net/tcp."""
    out = set()
    with open("/proc/net/tcp") as f:
        for line in f.readlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, p = local.split(":")
            if int(p, 16) == port and state == "0A":  # LISTEN
                out.add(".".join(str(int(addr[i : i + 2], 16)) for i in (6, 4, 2, 0)))
    return out


@pytest.mark.skipif(not os.path.exists("/proc/net/tcp"), reason="needs Linux /proc/net/tcp")
def test_server_binds_loopback_only_and_stops():
    with MeshcatServer() as server:
        port = int(server.web_url.split(":")[2].split("/")[0])
        assert server.web_url.startswith("http://127.0.0.1:")
        assert _listening_addresses(port) == {"127.0.0.1"}  # Meshcat alone would listen on 0.0.0.0
        assert server.zmq_url.startswith("tcp://127.0.0.1:")
        assert server.alive
    assert not server.alive


CHILD = textwrap.dedent("""
    import sys, time, dhkit
    from dhkit.viz.meshcat_server import MeshcatServer
    from dhkit.viz.view_client import open_view
    if sys.argv[1] == "view":
        with open_view(dhkit.load_robot("scara")) as view:
            print(view.zmq_url, flush=True)
            time.sleep(60)
    else:
        server = MeshcatServer()
        print(server.process.pid, flush=True)
        time.sleep(60)
""")


@pytest.mark.skipif(not os.path.exists("/proc"), reason="needs Linux /proc")
def test_sigterm_to_the_view_stops_its_meshcat_server():
    child = subprocess.Popen([sys.executable, "-c", CHILD, "view"], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().startswith("tcp://127.0.0.1:")
        servers = sorted(children(child.pid))
        assert len(servers) == 1
        child.send_signal(signal.SIGTERM)
        assert child.wait(timeout=20) == 128 + signal.SIGTERM
        # Gone at once: the view stopped (and reaped) it, it did not wait for the server's watchdog.
        assert not pid_alive(servers[0]), "the Meshcat server outlived a SIGTERM to its parent"
    finally:
        child.kill()
        child.wait()


def test_sigkill_to_the_parent_still_stops_the_server():
    child = subprocess.Popen([sys.executable, "-c", CHILD, "server"], stdout=subprocess.PIPE, text=True)
    try:
        server_pid = int(child.stdout.readline())
        assert pid_alive(server_pid)
        child.kill()  # no cleanup code runs: the server's watchdog must notice
        child.wait()
        deadline = time.monotonic() + 10
        while pid_alive(server_pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not pid_alive(server_pid), "the Meshcat server was orphaned"
    finally:
        child.kill()
        child.wait()


def test_meshcat_view_client_follows_commands_and_reports_state(tmp_path):
    """The Meshcat view is a view client like the headless one: it moves and reports theta_a back."""
    import asyncio
    import json

    from dhkit.devices.script import make_path
    from dhkit.net.clients import InputClient
    from dhkit.net.server import ControlServer, ServerConfig
    from dhkit.viz.view_client import run_view_async

    robot = dhkit.load_robot("knuckle")
    record = tmp_path / "rec.jsonl"
    urls: list[str] = []

    async def main():
        server = ControlServer(robot, config=ServerConfig(port=0, record=str(record)))
        host, port = await server.start()
        try:
            view = asyncio.create_task(run_view_async(robot, host, port, duration=3.0, on_ready=urls.append))
            while not urls and not view.done():
                await asyncio.sleep(0.05)
            async with InputClient(host, port) as client:
                await client.run(make_path("circle", radius=0.2, period=4.0), duration=2.0)
            return await view
        finally:
            await server.stop()

    result = asyncio.run(main())
    assert urls and urls[0].startswith("http://127.0.0.1:")
    assert result.commands > 20 and result.frames > 5
    states = [json.loads(line) for line in record.read_text().splitlines()]
    states = [m for m in states if m.get("kind") == "state" and m.get("theta_a") is not None]
    assert len(states) > 20
    theta = np.array([m["theta_a"] for m in states])
    assert theta.shape[1] == robot.n and np.ptp(theta[:, 0]) > 1e-3  # the slew moved, and the server heard it
    assert states[-1]["thetadot_a"] is not None and states[-1]["theta_sub_a"] is not None


def test_a_taken_port_is_told_in_one_sentence_not_a_traceback():
    """A port we occupy ourselves (never 7000, which others use): "port N is in use", nothing of tornado."""
    import socket

    from dhkit.viz.meshcat_server import MeshcatError

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(MeshcatError) as info:
            MeshcatServer(port=port)
    message = str(info.value)
    assert f"port {port} is in use on 127.0.0.1" in message
    assert "Traceback" not in message and "tornado" not in message


def test_a_frame_goes_to_our_meshcat_bridge_as_one_batch():
    """Our bridge takes a frame's commands in one request (the browser then renders once per frame); they
    land in its scene tree as Meshcat's own requests do. A stock Meshcat server is used one by one."""
    import base64
    import re

    import umsgpack

    from dhkit.viz.meshcat_server import batched, connect_visualizer

    with MeshcatServer() as server:
        vis = connect_visualizer(server.zmq_url)
        assert vis.window.can_batch
        sent = []
        send_multipart = vis.window.zmq_socket.send_multipart
        vis.window.zmq_socket.send_multipart = lambda frames: (sent.append(frames[0]), send_multipart(frames))[1]
        with batched(vis):
            for k in range(5):
                vis[f"/dhkit/batch_{k}"].set_transform(np.diag([1.0, 1.0, 1.0, 1.0]) + k * 1e-3)
        assert sent == [b"dhkit_batch"]  # one request for the five
        html = vis.window.get_scene()
        paths = set()
        for blob in re.findall(r"base64,([A-Za-z0-9+/=]+)", html):
            try:
                data = umsgpack.unpackb(base64.b64decode(blob))
            except umsgpack.UnpackException:  # Meshcat's own objects (duplicate keys): not ours
                continue
            if isinstance(data, dict) and data.get("type") == "set_transform":
                paths.add(data["path"])
        assert {f"/dhkit/batch_{k}" for k in range(5)} <= paths
