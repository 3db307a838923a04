"""The 'swing' message: the hook's measured swing crosses the network to the controller's anti-sway feedback,
and the anti-sway status (method, rope, frequency) reaches every client (welcome and 'anti_sway' events)."""

import asyncio
import json
import socket

import numpy as np
import pytest

from dhkit.control.mapping import ControlInput
from dhkit.control.shaping import AntiSway, SwingMeasurement, pendulum_frequency
from dhkit.errors import ProtocolError
from dhkit.model.robot import load_robot
from dhkit.net import protocol as proto
from dhkit.net.clients import InputClient, ViewClient
from dhkit.sim.plant import MujocoPlant
from tests.netutil import run, server_for

WAIT = 20.0


async def until(predicate, timeout: float = WAIT):
    async def poll():
        while not predicate():
            await asyncio.sleep(0.01)

    await asyncio.wait_for(poll(), timeout)


@pytest.fixture(scope="module")
def knuckle():
    return load_robot("knuckle")


DIMS = proto.Dimensions(n=4, m=1)


def parse(obj) -> object:
    return proto.parse_line(json.dumps(obj).encode(), DIMS)


# ---- the message -------------------------------------------------------------------------------------
def test_swing_message_parses_and_round_trips():
    m = SwingMeasurement(3.5, np.array([0.05, -0.02]), np.array([0.1, 0.0]), 12.0)
    msg = parse(proto.swing_message(m))
    assert isinstance(msg, proto.SwingMsg)
    assert list(msg.angle) == [0.05, -0.02] and list(msg.rate) == [0.1, 0.0]
    assert msg.rope_length == 12.0 and msg.t == 3.5
    back = msg.measurement(7.0)
    assert back.t == 7.0 and back.length == 12.0 and list(back.angle) == [0.05, -0.02]
    bare = parse({"type": "swing", "angle": [0, 0]})
    assert list(bare.rate) == [0, 0] and bare.rope_length is None and bare.t is None


@pytest.mark.parametrize(
    "obj, field, words",
    [
        ({"type": "swing"}, "angle", "missing"),
        ({"type": "swing", "angle": [0.1]}, "angle", "has 1 values; expected 2"),
        ({"type": "swing", "angle": "0.1,0.2"}, "angle", "must be a list"),
        ({"type": "swing", "angle": [0.1, 2.0]}, "angle[1]", "outside"),
        ({"type": "swing", "angle": [0.1, True]}, "angle[1]", "must be a number"),
        ({"type": "swing", "angle": [0, 0], "rate": [0, 1000]}, "rate[1]", "outside"),
        ({"type": "swing", "angle": [0, 0], "rope_length": 0}, "rope_length", "outside (0, 10000] m"),
        ({"type": "swing", "angle": [0, 0], "rope_length": "long"}, "rope_length", "must be a number"),
        ({"type": "swing", "angle": [0, 0], "rope_length": 10**400}, "rope_length", "outside"),
        ({"type": "swing", "angle": [0, 0], "t": "now"}, "t", "must be a number"),
        ({"type": "swing", "angle": [0, 0], "t": 10**400}, "t", "out of range"),
        ({"type": "vessel", "pose": [0] * 6, "t": 10**400}, "t", "out of range"),  # was an OverflowError
    ],
)
def test_bad_swing_messages_get_one_line_errors(obj, field, words):
    with pytest.raises(ProtocolError) as info:
        parse(obj)
    assert info.value.field == field
    assert words in str(info.value) and "\n" not in str(info.value)


def test_the_plants_swing_is_what_it_sends(knuckle):
    plant = MujocoPlant(knuckle)
    plant.set_swing([0.08, -0.03])
    plant.advance(0.2)
    sent = SwingMeasurement.from_plant(plant.state())
    msg = parse(json.loads(json.dumps(proto.swing_message(sent))))
    np.testing.assert_allclose(msg.angle, sent.angle)
    assert msg.rope_length == pytest.approx(plant.state().rope_length)


# ---- over 127.0.0.1 -----------------------------------------------------------------------------------
async def _drive_released(client: InputClient, stop: asyncio.Event) -> None:
    """A released stick in velocity mode, sent at 20 Hz (the dead man stays away)."""
    while not stop.is_set():
        await client.send(ControlInput(axes=[0, 0, 0], mode="velocity"))
        await asyncio.sleep(0.05)


def test_the_plants_view_feeds_the_servers_swing_feedback(knuckle):
    """serve --anti-sway feedback with a remote plant: the view's 'swing' messages make the released stick move
    the tip towards the hook; when they stop, the measurement goes stale after 250 ms and the damping stops."""

    async def main():
        server = server_for(knuckle, rate=20.0)
        sway = AntiSway("feedback", default_length=20.0)
        server.controller.set_anti_sway(sway)
        await server.start()
        host, port = server.address
        plant = MujocoPlant(knuckle)
        plant.set_swing([0.0, 0.1])  # a 0.1 rad swing about y: the hook is off along -x
        view = ViewClient(knuckle, host, port, publish_swing=True, keep_history=True)
        view.actuators = plant
        stop = asyncio.Event()
        try:
            welcome = await view.connect()
            assert welcome["anti_sway"]["method"] == "feedback"
            view_task = asyncio.create_task(view.run(duration=WAIT))
            async with InputClient(host, port) as client:
                driver = asyncio.create_task(_drive_released(client, stop))
                await until(lambda: any(m["xdot"] is not None and any(m["xdot"]) for _, m in view.received))
                pushed = next(m for _, m in view.received if m["xdot"] is not None and any(m["xdot"]))
                assert not pushed["hold"]
                assert sway._swing is not None and sway.status().message == ""
                # the hook is off along -x (swing about y): the tip is moved towards it
                assert pushed["xdot"][0] < 0 < abs(pushed["xdot"][0]) and abs(pushed["xdot"][2]) < 1e-12
                # the plant's view stops sending: the measurement goes stale, the tip stops being pushed
                view.publish_swing = False
                await until(lambda: sway.status().message == "feedback: swing measurement stale")
                await until(lambda: any(s.get("event") == "anti_sway" and "stale" in s["message"]
                                        for s in view.statuses))
                seen = len(view.received)
                await until(lambda: len(view.received) > seen + 3)
                assert view.received[-1][1]["hold"] and view.received[-1][1]["reason"] == "stick released"
                stop.set()
                await driver
            view_task.cancel()
        finally:
            stop.set()
            await view.close()
            await server.stop()

    run(main())


def test_a_swing_from_an_input_is_refused_and_garbage_never_kills_the_server(knuckle):
    async def main():
        server = server_for(knuckle)
        sway = AntiSway("feedback")
        server.controller.set_anti_sway(sway)
        await server.start()
        host, port = server.address
        client = InputClient(host, port)
        try:
            await client.connect()
            await client.send_raw({"type": "swing", "angle": [0.1, 0.0]})
            await until(lambda: client.errors)
            assert client.errors[0]["field"] == "type" and "view or swing-sensor" in client.errors[0]["message"]
            assert sway._swing is None
            # a raw view that sends broken swing messages gets errors, and the server keeps serving
            reader, writer = await asyncio.open_connection(host, port)
            writer.write(b'{"type": "hello", "version": 1, "role": "view", "feedback": false}\n')
            for junk in (b'{"type": "swing", "angle": [NaN, 0]}', b'{"type": "swing", "angle": [0.1, 1e400]}',
                         b'{"type": "swing", "angle": [0.1, 0.1], "rope_length": -3}', b"\xff\xfe swing",
                         b'{"type": "swing", "angle": [0.1, 0.1], "t": ' + b"9" * 500 + b"}"):
                writer.write(junk + b"\n")
            await writer.drain()
            errors = []
            while len(errors) < 5:
                line = await asyncio.wait_for(reader.readline(), WAIT)
                assert line, "the server closed the connection"
                msg = json.loads(line)
                if msg["type"] == "error":
                    errors.append(msg)
            assert {e["field"] for e in errors} >= {"angle[1]", "rope_length", "t"}
            assert sway._swing is None
            # a good one from that view is taken
            writer.write(b'{"type": "swing", "angle": [0.01, 0.02], "rope_length": 15.0}\n')
            await writer.drain()
            await until(lambda: sway._swing is not None)
            assert list(sway._swing.angle) == [0.01, 0.02] and sway.length == 15.0
            writer.close()
            with socket.create_connection((host, port), timeout=5):
                pass  # still listening
        finally:
            await client.close()
            await server.stop()

    run(main())


def test_anti_sway_status_in_the_welcome_and_events(knuckle):
    """A shaper's status (method, rope, frequency, period) in the welcome; an 'anti_sway' event when the winch
    pays out far enough to retune it."""

    async def main():
        server = server_for(knuckle, rate=20.0)
        server.controller.set_anti_sway(AntiSway("zvd", default_length=10.0))
        await server.start()
        host, port = server.address
        q_sub = np.array([6.0])
        view = ViewClient(knuckle, host, port, q_sub0=q_sub)
        stop = asyncio.Event()

        def events():
            return [s for s in view.statuses if s.get("event") == "anti_sway"]

        try:
            welcome = await view.connect()
            st = welcome["anti_sway"]
            assert st["method"] == "zvd" and st["omega"] == pytest.approx(pendulum_frequency(st["rope_length"]))
            assert st["period"] == pytest.approx(2 * np.pi / st["omega"])
            async with InputClient(host, port) as client:
                driver = asyncio.create_task(_drive_released(client, stop))
                await view.run(max_commands=8, duration=WAIT)
                assert events() and events()[-1]["anti_sway"]["rope_length"] == pytest.approx(6.0)
                assert "zvd" in events()[-1]["message"] and "rad/s" in events()[-1]["message"]
                n = len(events())
                await view.run(max_commands=6, duration=WAIT)  # the same rope: no new event
                assert len(events()) == n
                await view.close()  # the robot comes back with the winch paid out: the view reports it
                view = ViewClient(knuckle, host, port, q_sub0=np.array([24.0]))
                await view.connect()
                await view.run(max_commands=8, duration=WAIT)
                assert len(events()) == 1 and events()[-1]["anti_sway"]["rope_length"] == pytest.approx(24.0)
                assert events()[-1]["anti_sway"]["omega"] == pytest.approx(pendulum_frequency(24.0))
                stop.set()
                await driver
        finally:
            stop.set()
            await view.close()
            await server.stop()

    run(main())


def test_no_anti_sway_no_status(knuckle):
    async def main():
        server = server_for(knuckle)
        await server.start()
        view = ViewClient(knuckle, *server.address)
        try:
            welcome = await view.connect()
            assert welcome["anti_sway"] is None
            await view.run(max_commands=3, duration=WAIT)
            assert not [s for s in view.statuses if s.get("event") == "anti_sway"]
        finally:
            await view.close()
            await server.stop()

    run(main())


@pytest.mark.slow
def test_serve_takes_feedback_and_the_view_cli_sends_the_plants_swing(knuckle):
    """The refusal is lifted: `dhkit serve --anti-sway feedback` runs, and `dhkit view --headless --plant mujoco`
    sends the plant's swing to it: the status goes from no measurement to measured, then stale once it left."""
    from tests.netutil import Lines, free_port, start_cli, stop, wait_listening

    port = free_port()
    server = start_cli("serve", "--robot", "knuckle", "--anti-sway", "feedback", "--port", str(port), "--rate", "20")
    plant_view = None
    try:
        wait_listening(port, server)
        Lines(server).wait_for("feedback damps the swing reported by 'swing' messages")

        async def main():
            nonlocal plant_view
            robot = ViewClient(knuckle, "127.0.0.1", port)  # the driving view (simulated joints, no swing)
            welcome = await robot.connect()
            assert welcome["anti_sway"]["method"] == "feedback"
            task = asyncio.create_task(robot.run(duration=WAIT))
            stop_input = asyncio.Event()
            async with InputClient("127.0.0.1", port) as client:
                driver = asyncio.create_task(_drive_released(client, stop_input))

                def messages():
                    return [s["anti_sway"]["message"] for s in robot.statuses if s.get("event") == "anti_sway"]

                await until(lambda: "feedback: no swing measurement" in messages())
                plant_view = start_cli("view", "--headless", "--robot", "knuckle", "--plant", "mujoco", "--port",
                                       str(port), "--duration", "2")
                await until(lambda: messages()[-1] == "", timeout=60.0)  # the plant's swing arrives
                await until(lambda: messages()[-1] == "feedback: swing measurement stale", timeout=60.0)
                stop_input.set()
                await driver
            task.cancel()
            await robot.close()

        run(main(), timeout=120.0)
    finally:
        if plant_view is not None:
            stop(plant_view)
        stop(server)
