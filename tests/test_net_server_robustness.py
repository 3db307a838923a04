"""Server and clients under a new user's mistakes: error bursts, wrong robots, impossible states,
the server going away, shutdown by cancellation. Real sockets on 127.0.0.1, ephemeral ports; no
assertion on wall-clock time (waits are bounded only so that a broken server fails instead of hangs)."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import numpy as np
import pytest
from netutil import run, server_for

import dhkit
from dhkit.control import ControlInput
from dhkit.errors import InvalidParameterError
from dhkit.net import codec
from dhkit.net import protocol as proto
from dhkit.net.clients import InputClient, RobotMismatch, ViewClient
from dhkit.net.connection import MAX_ERRORS

WAIT = 10.0
DOC = Path(__file__).resolve().parents[1] / "docs" / "protocol.md"
INPUT_HELLO = {"type": "hello", "version": 1, "role": "input"}
VIEW_HELLO = {"type": "hello", "version": 1, "role": "view"}


async def until(predicate, timeout: float = WAIT):
    async def poll():
        while not predicate():
            await asyncio.sleep(0.01)

    await asyncio.wait_for(poll(), timeout)


async def open_raw(server, hello):
    reader, writer = await asyncio.open_connection(*server.address)
    writer.write(codec.encode(hello))
    await writer.drain()
    while (await read(reader))["type"] != "welcome":
        pass
    return reader, writer


async def read(reader) -> dict | None:
    line = await asyncio.wait_for(reader.readline(), WAIT)
    return json.loads(line) if line else None


async def read_errors(reader, count: int) -> list[dict]:
    errors = []
    while len(errors) < count:
        msg = await read(reader)
        assert msg is not None, f"closed after {len(errors)} errors"
        if msg["type"] == "error":
            errors.append(msg)
    return errors


def test_a_burst_of_bad_lines_gets_one_error_each_even_with_a_small_queue(youbot):
    async def main():
        async with server_for(youbot, view_queue=4) as server:  # the droppable queue holds 4
            reader, writer = await open_raw(server, INPUT_HELLO)
            writer.write(b"{not json\n" * 150)  # one burst
            await writer.drain()
            errors = await read_errors(reader, 150)
            assert all(not e["fatal"] and "malformed JSON" in e["message"] for e in errors)
            writer.write(codec.encode({"type": "ping", "id": 1}))  # still connected and answering
            await writer.drain()
            while (await read(reader))["type"] != "pong":
                pass
            writer.close()

    run(main())


def test_too_many_errors_in_a_row_disconnect_with_a_final_fatal_error(youbot):
    async def main():
        async with server_for(youbot) as server:
            reader, writer = await open_raw(server, INPUT_HELLO)
            # A valid message between bad ones resets the count: 2 x 200 < 2 x MAX_ERRORS keeps it.
            for _ in range(2):
                writer.write(b"[]\n" * (MAX_ERRORS - 56))
                await writer.drain()
                await read_errors(reader, MAX_ERRORS - 56)
                writer.write(codec.encode({"type": "ping", "id": 7}))
                await writer.drain()
                while (await read(reader))["type"] != "pong":
                    pass
            writer.write(b"[]\n" * (MAX_ERRORS + 50))
            await writer.drain()
            errors = await read_errors(reader, MAX_ERRORS + 1)
            assert not any(e["fatal"] for e in errors[:MAX_ERRORS])
            assert errors[-1]["fatal"] and "in a row" in errors[-1]["message"]
            while (msg := await read(reader)) is not None:  # then the server closes the connection
                assert msg["type"] != "error", msg
            writer.close()

    run(main())


def test_over_long_lines_say_what_the_protocol_doc_says(youbot):
    async def main():
        async with server_for(youbot, max_line=1024) as server:
            reader, writer = await open_raw(server, INPUT_HELLO)
            writer.write(b"x" * 3000 + b"\n")  # the whole line in one read
            await writer.drain()
            first = (await read_errors(reader, 1))[0]["message"]
            writer.write(b"y" * 5000)  # a line still coming when it passes the limit
            await writer.drain()
            second = (await read_errors(reader, 1))[0]["message"]
            writer.close()
            return first, second

    first, second = run(main())
    assert first == second == codec.line_limit_message(1024)
    assert f"`{codec.line_limit_message(codec.MAX_LINE)}`" in DOC.read_text()


def test_no_resumed_status_at_startup_only_after_a_dead_man_hold(youbot):
    async def main():
        async with server_for(youbot, deadman=0.15) as server:
            view = ViewClient(youbot, *server.address, keep_history=True)
            await view.connect()
            task = asyncio.create_task(view.run())
            async with InputClient(*server.address) as client:
                await client.send(ControlInput(axes=[0.1, 0, 0], mode="velocity"))
                await until(lambda: any(not m["hold"] for _, m in view.received))
                assert not any(s["event"] == "resumed" for s in view.statuses), view.statuses
                await until(lambda: any(s["event"] == "deadman" for s in view.statuses))
                await client.send(ControlInput(axes=[0.1, 0, 0], mode="velocity"))
                await until(lambda: any(s["event"] == "resumed" for s in view.statuses))
            task.cancel()

    run(main())


def test_a_state_outside_the_joint_limits_is_refused_and_not_taken(knuckle):
    async def main():
        async with server_for(knuckle) as server:
            reader, writer = await open_raw(server, VIEW_HELLO)
            writer.write(codec.encode({"type": "state", "theta_a": [0, 0, 0, 100]}))
            await writer.drain()
            err = (await read_errors(reader, 1))[0]
            assert err["field"] == "theta_a[3]" and "telescope" in err["message"] and "[0, 8]" in err["message"]
            assert server.session.state is None  # not the robot's state
            inside = knuckle.clamp(knuckle.home)
            writer.write(codec.encode({"type": "state", "theta_a": inside.tolist()}))
            await writer.drain()
            await until(lambda: server.session.state is not None)
            np.testing.assert_allclose(server.session.state.theta_a, inside)
            writer.close()

    run(main())


def test_a_view_with_another_robot_model_is_refused(knuckle, tmp_path):
    text = Path(knuckle.path).read_text()
    changed = text.replace('min="0" max="8" velocity="0.5"', 'min="0" max="9" velocity="0.5"', 1)
    assert changed != text
    other = tmp_path / "knuckle.xml"
    other.write_text(changed)
    almost = dhkit.load_robot(str(other))
    assert almost.name == knuckle.name and almost.n == knuckle.n  # only the telescope's limit differs

    async def main():
        async with server_for(knuckle) as server:
            for robot, why in ((dhkit.load_robot("scara"), "'scara'"), (almost, "fingerprint")):
                view = ViewClient(robot, *server.address)
                with pytest.raises(RobotMismatch, match=why):
                    await view.connect()
            same = ViewClient(dhkit.load_robot("knuckle"), *server.address)
            welcome = await same.connect()
            assert welcome["robot"]["fingerprint"] == proto.robot_fingerprint(knuckle)
            await same.close()

    run(main())


def test_clients_know_when_the_server_closed_the_connection(youbot):
    async def main():
        server = server_for(youbot)
        await server.start()
        view = ViewClient(youbot, *server.address)
        await view.connect()
        view_task = asyncio.create_task(view.run())
        client = InputClient(*server.address)
        await client.connect()
        input_task = asyncio.create_task(client.run(lambda t: ControlInput(axes=[0, 0, 0]), rate=50))
        await until(lambda: view.commands > 3)
        await server.stop()
        await asyncio.wait_for(view_task, WAIT)
        await asyncio.wait_for(input_task, WAIT)
        assert view.closed_by_server and client.closed_by_server
        assert any(s["event"] == "stopping" for s in view.statuses)
        await client.close()
        await view.close()

        # A client that ends by itself is not "closed by the server".
        async with server_for(youbot) as again:
            async with InputClient(*again.address) as mine:
                await mine.run(lambda t: ControlInput(axes=[0, 0, 0]), rate=50, duration=0.1)
            assert not mine.closed_by_server

    run(main())


def test_connection_handlers_end_cleanly_when_the_loop_cancels_them(youbot):
    """asyncio (3.11/3.12) prints "Exception in callback StreamReaderProtocol..." for a cancelled
    connection handler; the handlers must end normally when the event loop shuts down around them."""
    seen: list = []

    async def main():
        asyncio.get_running_loop().set_exception_handler(lambda loop, ctx: seen.append(ctx["message"]))
        server = server_for(youbot)
        await server.start()
        await open_raw(server, VIEW_HELLO)
        await open_raw(server, INPUT_HELLO)
        # ... and return without server.stop(): asyncio.run cancels every task left.

    asyncio.run(main())
    assert not seen, seen


def test_clients_refuse_bad_rates_durations_ports_and_lags(youbot):
    async def main():
        client = InputClient("127.0.0.1", 1)
        for kwargs in ({"rate": 0}, {"rate": -5}, {"rate": float("nan")}, {"duration": -1}, {"duration": float("nan")}):
            with pytest.raises(InvalidParameterError):
                await client.run(lambda t: ControlInput(axes=[0]), **kwargs)
        with pytest.raises(InvalidParameterError, match="duration"):
            await ViewClient(youbot, "127.0.0.1", 1).run(duration=-1)

    run(main())
    with pytest.raises(InvalidParameterError, match="port"):
        InputClient("127.0.0.1", 99999)
    with pytest.raises(InvalidParameterError, match="lag"):
        ViewClient(youbot, "127.0.0.1", 1, lag=-1)
