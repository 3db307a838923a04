"""Faults over real processes on 127.0.0.1: kill -9 of the input, of the driving view and of the server,
and a view that reports impossible or stale states. Counts of ticks, never wall-clock assertions (the
waits are bounds for a broken build)."""

from __future__ import annotations

import asyncio
import json
import signal

import pytest
from netutil import Lines, free_port, run, start_cli, stop, wait_listening

from dhkit.net import protocol as proto
from dhkit.net.clients import InputClient, ViewClient

WAIT = 30.0
RATE = 50.0  # [Hz]
DEADMAN = 0.25  # [s]


async def until(predicate, timeout: float = WAIT):
    async def poll():
        while not predicate():
            await asyncio.sleep(0.01)

    await asyncio.wait_for(poll(), timeout)


def serve(port: str, *extra: str):
    proc = start_cli("serve", "--robot", "youbot", "--port", port, "--rate", f"{RATE:g}", "-v", *extra)
    wait_listening(int(port), proc)
    return proc


@pytest.mark.slow
@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGSTOP], ids=["kill-9", "frozen"])
def test_the_robot_holds_within_the_dead_man_time_when_the_input_dies_mid_move(youbot, how):
    port = str(free_port())
    server = serve(port)
    inp = start_cli("input", "--port", port, "--path", "circle", "--radius", "0.5", "--period", "4")
    try:

        async def main():
            view = ViewClient(youbot, "127.0.0.1", int(port), keep_history=True)
            await view.connect()
            task = asyncio.create_task(view.run())
            moving = lambda: sum(1 for _, m in view.received if not m["hold"] and m["input_seq"]) > 25  # noqa: E731
            await until(moving)
            inp.send_signal(how)
            at_kill = len(view.received)
            await until(lambda: len(view.received) > at_kill + 60)
            task.cancel()
            await view.close()
            return [m for _, m in view.received[at_kill:]]

        after = run(main())
        first_hold = next(i for i, m in enumerate(after) if m["hold"])
        # Commands already computed when the signal landed, then at most the dead man's ticks.
        assert first_hold <= DEADMAN * RATE + 5, [m["reason"] for m in after[: first_hold + 1]]
        held = after[first_hold:]
        assert all(m["hold"] for m in held)
        assert all(m["q"] == held[0]["q"] for m in held)  # holds means holds: the same joints every tick
        reason = held[0]["reason"]
        assert reason == "no input client" if how == signal.SIGKILL else reason.startswith("dead man")
    finally:
        if how == signal.SIGSTOP:
            inp.send_signal(signal.SIGCONT)
        stop(inp)
        stop(server)


@pytest.mark.slow
def test_the_server_holds_when_the_driving_view_dies_tells_the_others_and_takes_it_back(youbot):
    port = str(free_port())
    server = serve(port)
    robot_view = start_cli("view", "--headless", "--port", port)
    again = None
    try:
        Lines(robot_view).wait_for("dhkit view --headless")  # it is the robot (the first view to report)

        async def main():
            nonlocal again
            watcher = ViewClient(youbot, "127.0.0.1", int(port), feedback=False, keep_history=True)
            await watcher.connect()
            task = asyncio.create_task(watcher.run())
            async with InputClient("127.0.0.1", int(port), takeover=True) as client:
                drive = asyncio.create_task(
                    client.run(lambda t: proto.ControlInput(axes=(0.3, 0.0, 0.2)), rate=RATE, duration=120.0)
                )
                await until(lambda: any(not m["hold"] for _, m in watcher.received))
                robot_view.send_signal(signal.SIGKILL)
                await until(lambda: any(s["event"] == "view_disconnected" for s in watcher.statuses))
                n = len(watcher.received)
                await until(lambda: len(watcher.received) > n + 2)
                assert all(m["hold"] and m["reason"] == "no driving view" for _, m in watcher.received[n:])
                again = start_cli("view", "--headless", "--port", port)  # the robot comes back
                await until(lambda: any(s["event"] == "view_connected" for s in watcher.statuses), timeout=60.0)
                n = len(watcher.received)
                await until(lambda: any(not m["hold"] for _, m in watcher.received[n:]))
                drive.cancel()
            task.cancel()
            await watcher.close()

        run(main(), timeout=120.0)
    finally:
        for p in (robot_view, again, server):
            if p is not None:
                stop(p)


@pytest.mark.slow
def test_when_the_server_is_killed_every_client_exits_and_the_recording_replays(tmp_path):
    port = str(free_port())
    record = tmp_path / "r.jsonl"
    server = serve(port, "--record", str(record))
    view = start_cli("view", "--headless", "--port", port)
    inp = start_cli("input", "--port", port, "--path", "line")
    lines = {"view": Lines(view), "input": Lines(inp)}
    replay_server = None
    try:
        lines["view"].wait_for("#")  # printing commands
        lines["input"].wait_for("t ")  # sending inputs
        server.send_signal(signal.SIGKILL)
        server.wait(timeout=WAIT)
        for name, p in (("view", view), ("input", inp)):
            p.wait(timeout=WAIT)
            err = p.stderr.read()
            assert p.returncode == 1, (name, p.returncode, err)
            assert "closed the connection without a word (killed, crashed or unreachable)" in err, err
            assert "Traceback" not in err
        text = record.read_text()
        assert text.endswith("\n")
        records = [json.loads(line) for line in text.splitlines()]  # every line complete
        assert records[0]["kind"] == "header" and any(r["kind"] == "input" for r in records)
        port2 = str(free_port())
        replay_server = serve(port2)
        replay = start_cli("input", str(record), "--device", "replay", "--port", port2)
        out, err = replay.communicate(timeout=120.0)
        assert replay.returncode == 0, err
        assert "sent" in out
    finally:
        for p in (view, inp, server, replay_server):
            if p is not None:
                stop(p)


@pytest.mark.slow
def test_a_view_reporting_impossible_or_stale_states_is_refused_and_the_robot_stays_put():
    port = str(free_port())
    server = serve(port)
    try:

        async def main():
            reader, writer = await asyncio.open_connection("127.0.0.1", int(port))

            async def send(line: bytes):
                writer.write(line + b"\n")
                await writer.drain()

            async def next_of(kind: str) -> dict:
                while True:
                    msg = json.loads(await asyncio.wait_for(reader.readline(), WAIT))
                    if msg["type"] == kind:
                        return msg

            await send(b'{"type": "hello", "version": 1, "role": "view"}')
            welcome = await next_of("welcome")
            good = [0.0, 0.5, -0.5, 0.5, 0.0]
            await send(json.dumps({"type": "state", "theta_a": good}).encode())
            cmd = await next_of("command")  # the robot is known: commands flow (holds)
            await send(json.dumps({"type": "state", "seq": cmd["seq"], "theta_a": good}).encode())
            bad = [
                (b'{"type": "state", "theta_a": [NaN, 0, 0, 0, 0]}', None, "NaN is not allowed"),
                (b'{"type": "state", "theta_a": [1e999, 0, 0, 0, 0]}', "theta_a[0]", "must be finite"),
                (b'{"type": "state", "theta_a": [0, 0, 0, 0, 100]}', "theta_a[4]", "outside the limits"),
                (b'{"type": "state", "theta_a": [0, 0, 0, 0]}', "theta_a", "expected 5"),
                (f'{{"type": "state", "seq": {cmd["seq"]}, "theta_a": [0,0,0,0,0]}}'.encode(), "seq", "out of order"),
                (b'{"type": "state", "seq": 1000000000, "theta_a": [0,0,0,0,0]}', "seq", "never sent"),
            ]
            for line, field, text in bad:
                await send(line)
                err = await next_of("error")
                assert err["field"] == field and text in err["message"] and not err["fatal"], err
            lower, upper = welcome["robot"]["lower"], welcome["robot"]["upper"]
            for _ in range(5):  # the server still holds where the last valid state put the robot
                cmd = await next_of("command")
                assert cmd["hold"] and all(lo - 1e-9 <= q <= hi + 1e-9 for q, lo, hi in zip(cmd["q"], lower, upper))
                assert max(abs(a - b) for a, b in zip(cmd["q"], good)) < 1e-9
            writer.close()

        run(main())
        assert server.poll() is None
    finally:
        stop(server)
