"""The plant as a remote view: its MRU pose crosses the network as 'vessel' messages and compensates."""

import asyncio
import json

import pytest
from typer.testing import CliRunner

from dhkit.control.compensation import Compensator
from dhkit.model.robot import load_robot
from dhkit.net import protocol as proto
from dhkit.net.clients import InputClient, ViewClient
from dhkit.sea.spectrum import SeaState, wave_components
from dhkit.sea.vessel import VesselMotion
from dhkit.sim.plant import MujocoPlant
from dhkit_cli.main import app
from tests.netutil import run, server_for


@pytest.fixture(scope="module")
def knuckle():
    return load_robot("knuckle")


def test_the_plants_view_feeds_the_servers_compensation(knuckle):
    async def main():
        server = server_for(knuckle, rate=20.0)
        comp = Compensator(knuckle, "tip+winch")
        server.controller.set_compensation(comp)
        await server.start()
        _, port = server.address
        plant = MujocoPlant(knuckle, vessel=VesselMotion(wave_components(SeaState(2.5, 9.0), seed=3)))
        view = ViewClient(knuckle, "127.0.0.1", port, publish_vessel=True)
        view.actuators = plant
        try:
            assert comp.status(server.controller._t).state == "waiting"
            await view.connect()
            await view.run(max_commands=10, duration=20.0)
            assert view.commands == 10
            status = comp.status(server.controller._t)
            assert status.state == "active", status.message
            # the pose the server holds is the plant's own (the MRU of the view's simulation)
            assert comp._pose is not None and abs(comp._pose[2]) > 0  # heave moves in a 2.5 m sea
        finally:
            await view.close()
            await server.stop()

    run(main())


def test_a_vessel_message_from_an_input_is_refused(knuckle):
    async def main():
        server = server_for(knuckle)
        server.controller.set_compensation(Compensator(knuckle, "tip"))
        await server.start()
        _, port = server.address
        client = InputClient("127.0.0.1", port)
        try:
            await client.connect()
            await client.send_raw({"type": "vessel", "pose": [0, 0, 1, 0, 0, 0]})
            for _ in range(50):
                if client.errors:
                    break
                await asyncio.sleep(0.05)
            assert client.errors and client.errors[0]["field"] == "type"
            assert "view or MRU" in client.errors[0]["message"]
            assert server.controller.compensation.status(server.controller._t).state == "waiting"
        finally:
            await client.close()
            await server.stop()

    run(main())


def test_view_plant_options_are_checked_before_connecting():
    runner = CliRunner()
    res = runner.invoke(app, ["view", "--headless", "--plant", "mujoco", "--port", "1"])
    assert res.exit_code == 1 and "needs --robot" in res.output
    res = runner.invoke(app, ["view", "--headless", "--robot", "youbot", "--sea", "hs=2,tp=8", "--port", "1"])
    assert res.exit_code == 1 and "no <mount>" in res.output
    res = runner.invoke(app, ["serve", "--robot", "knuckle", "--compensation", "bogus", "--port", "0"])
    assert res.exit_code == 1 and "--compensation 'bogus'" in res.output


def test_vessel_message_is_what_the_plant_reports(knuckle):
    plant = MujocoPlant(knuckle, vessel=VesselMotion(wave_components(SeaState(1.0, 7.0), seed=1)))
    plant.advance(1.0)
    msg = json.loads(json.dumps(proto.vessel_message(plant.mru())))
    parsed = proto.parse_line(json.dumps(msg).encode(), proto.Dimensions.for_robot(knuckle))
    assert list(parsed.pose) == pytest.approx(list(plant.mru().pose))
