"""Telling the operator: out_of_reach / in_reach and falling_behind / on_time status events, and the view
taking its robot from the server's welcome (the robot file's text)."""

from __future__ import annotations

import asyncio
import re
import time
from types import SimpleNamespace

import numpy as np
import pytest
from netutil import run, server_for

import dhkit
from dhkit.control.mapping import ControlInput
from dhkit.errors import RobotNotFoundError
from dhkit.model.robot import Robot
from dhkit.net import protocol as proto
from dhkit.net.clients import InputClient, RobotMismatch, ViewClient, robot_from_welcome
from dhkit.net.notices import LagWatch, ReachWatch
from dhkit.net.robot_wire import robot_file, robot_info
from dhkit.net.server import ControlServer, ServerConfig
from dhkit.solvers.base import Solver


def _cmd(t, error, success, hold=False):
    return SimpleNamespace(t=t, error=error, success=success, hold=hold, target=np.zeros(3))


def test_reach_watch_is_debounced_and_says_each_transition_once():
    watch = ReachWatch(1e-3, debounce=0.3)
    dt = 0.02
    events = []
    errors = [0.0] * 20 + [0.05] * 10 + [0.0] * 3 + [0.08] * 40 + [0.0] * 40  # a 0.2 s miss is no event
    for k, e in enumerate(errors):
        msg = watch.update(_cmd(k * dt, e, e <= 1e-3))
        if msg:
            events.append((k, msg))
    assert [m["event"] for _, m in events] == ["out_of_reach", "in_reach"]
    (k_out, out), (k_in, back) = events
    assert 33 + 15 <= k_out <= 33 + 16  # 0.3 s after the miss started
    assert out["distance"] == pytest.approx(0.08) and "80.0 mm" in out["message"]
    assert back["max_distance"] == pytest.approx(0.08)
    # holds change nothing (no target: nothing missed or reached)
    assert watch.update(_cmd(100.0, None, None, hold=True)) is None


def test_lag_watch_reports_the_fractions_rate_limited_then_on_time():
    period = 0.02
    watch = LagWatch(period, window=1.0, every=5.0)
    got = []
    t = 0.0
    for k in range(500):  # 10 s of slots: every 5th a stale repeat, every 10th (from the 2nd) nothing at all
        t += period
        if k % 10 == 1:
            continue
        msg = watch.tick(t, stale=k % 5 == 0)
        if msg:
            got.append((t, msg))
    events = [m["event"] for _, m in got]
    assert events == ["falling_behind", "falling_behind"]  # once per 5 s, not once per window
    msg = got[0][1]
    assert msg["stale_fraction"] == pytest.approx(0.2, abs=0.03)
    assert msg["late_fraction"] == pytest.approx(0.1, abs=0.03)
    assert f"{100 * msg['stale_fraction']:.0f} % stale" in msg["message"]
    for _ in range(120):  # on time again
        t += period
        msg = watch.tick(t)
        if msg:
            got.append((t, msg))
    assert got[-1][1]["event"] == "on_time"
    assert watch.totals["stale"] == 100 and watch.totals["late"] == pytest.approx(50, abs=2)


async def _drive(server, axes_seq):
    """A headless view and an input client: each (axes, seconds) in turn; returns the input's statuses."""
    host, port = await server.start()
    try:
        view = ViewClient(None, host, port)  # the robot from the server's welcome
        await view.connect()
        task = asyncio.create_task(view.run())
        async with InputClient(host, port) as client:
            for axes, seconds in axes_seq:
                end = time.monotonic() + seconds
                while time.monotonic() < end:
                    await client.send(ControlInput(axes=np.array(axes, dtype=float)))
                    await asyncio.sleep(0.02)
            await asyncio.sleep(0.1)
            statuses = list(client.statuses)
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        await view.close()
        return statuses, view
    finally:
        await server.stop()


def test_out_of_reach_and_back_reach_the_input_client_and_the_view():
    robot = dhkit.load_robot("ur5e")
    server = server_for(robot)

    statuses, view = run(_drive(server, [([0.0, 0.0, 0.0], 0.6), ([1.0, 1.0, 1.0], 1.5), ([0.0, 0.0, 0.0], 2.5)]))
    events = [s["event"] for s in statuses if s["event"] in ("out_of_reach", "in_reach")]
    assert events == ["out_of_reach", "in_reach"], statuses
    out = next(s for s in statuses if s["event"] == "out_of_reach")
    assert out["distance"] > 0.05 and len(out["target"]) == 3
    assert [s["event"] for s in view.statuses if s["event"] == "out_of_reach"] == ["out_of_reach"]


class _Sleepy(Solver):
    """Holds the solve for longer than a tick whatever its deadline: a loop that cannot keep its rate."""

    name = "sleepy"

    def _solve(self, request):
        time.sleep(0.03)
        return request.q_seed, 1, "converged"


def test_a_loop_that_falls_behind_says_so_with_the_fraction():
    robot = dhkit.load_robot("youbot")
    from dhkit.control.controller import Controller

    config = ServerConfig(port=0, rate=50.0)
    controller = Controller(robot, _Sleepy(robot), time_budget=0.01)
    server = ControlServer(robot, config=config, controller=controller)
    server._lag = LagWatch(config.period, window=1.0)  # a shorter window than the server's 5 s: a short test
    statuses, _ = run(_drive(server, [([0.1, 0.0, 0.0], 2.6)]))
    behind = [s for s in statuses if s["event"] == "falling_behind"]
    assert len(behind) == 1, statuses
    assert behind[0]["stale_fraction"] > 0.2
    assert server.stats["stale"] > 0


def test_the_view_builds_the_servers_robot_from_the_welcome(tmp_path):
    # an imported robot named like a shipped one, but another robot: the view must not take the shipped one
    text = dhkit.load_robot("panda").spec.text
    changed = re.sub(r'velocity="([0-9.]+)"', 'velocity="1.0"', text, count=1)  # another limit: another fingerprint
    assert changed != text
    path = tmp_path / "imported_panda.xml"
    path.write_text(changed)
    robot = dhkit.load_robot(path)
    shipped = dhkit.load_robot("panda")
    assert robot.name == "panda" and proto.robot_fingerprint(robot) != proto.robot_fingerprint(shipped)

    async def main():
        server = server_for(robot)
        host, port = await server.start()
        try:
            view = ViewClient(None, host, port)
            welcome = await view.connect()
            assert welcome["robot_file"]["name"] == "imported_panda.xml"
            assert proto.robot_fingerprint(view.robot) == welcome["robot"]["fingerprint"]
            await view.close()
            async with InputClient(host, port) as client:  # an input's welcome has no robot file
                assert "robot_file" not in client.welcome
            with pytest.raises(RobotMismatch, match="fingerprint"):  # a view's own, other model is refused
                await ViewClient(dhkit.load_robot("panda"), host, port).connect()
        finally:
            await server.stop()

    run(main())


def test_a_welcome_without_the_file_falls_back_to_shipped_robots_or_says_what_to_do():
    youbot = dhkit.load_robot("youbot")
    assert robot_from_welcome({"robot": robot_info(youbot)}).name == "youbot"  # an older server
    with pytest.raises(RobotNotFoundError, match=r"not a shipped robot.*--robot FILE.xml"):
        robot_from_welcome({"robot": {"name": "my_crane", "n": 4}}, "10.0.0.2:8765")
    built = dhkit.robot_from_string(robot_file(youbot)["xml"])
    assert proto.robot_fingerprint(built) == proto.robot_fingerprint(youbot)
    from dataclasses import replace

    changed = Robot(replace(youbot.spec, joints=youbot.spec.joints[::-1]))
    assert robot_file(changed) is None  # its text would not give this robot: not sent
