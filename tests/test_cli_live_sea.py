"""``dhkit run --sea``: the MuJoCo plant as the view's joints, its MRU feeding the controller in-process."""

import asyncio
import json

import numpy as np
from typer.testing import CliRunner

from dhkit.devices.sources import scripted_source
from dhkit.live.at_sea import at_sea_setup
from dhkit.live.session import run_session
from dhkit.model.robot import load_robot
from dhkit.net.config import ServerConfig
from dhkit_cli.main import app


def test_run_at_sea_headless_compensates_with_the_plants_mru():
    robot = load_robot("knuckle")
    at_sea = at_sea_setup(robot, "kinematic", "hs=2.5,tp=9,seed=4", "tip+winch", "earth")

    def demo(welcome):
        return scripted_source(welcome, path="circle", mode="position", radius=0.1, period=None, duration=3.0)

    run = asyncio.run(run_session(robot, demo, solver="dls", mode="position", duration=3.0, at_sea=at_sea,
                                  config=ServerConfig(host="127.0.0.1", port=0, rate=50.0)))
    plant, comp = at_sea.plant, at_sea.compensator
    assert run.stats["errors"] == 0 and at_sea.description.startswith("Hs 2.5 m")
    assert plant.t > 2.0 and np.any(np.abs(plant.mru().pose) > 1e-3)  # the vessel moved the base
    assert comp.ticks > 50 and comp.stale_ticks < comp.ticks  # the controller compensated, fed by the MRU
    assert comp.status(comp._received).state == "active"


def test_run_sea_options_are_checked_before_anything_starts():
    runner = CliRunner()
    for args, text in ((["--robot", "scara", "--sea", "hs=2,tp=8"], "no <mount>"),
                       (["--robot", "knuckle", "--sea", "hs=2"], "missing tp"),
                       (["--robot", "knuckle", "--plant", "bullet"], "--plant 'bullet'"),
                       (["--robot", "knuckle", "--sea", "hs=2,tp=8", "--compensation", "all"], "--compensation")):
        res = runner.invoke(app, ["run", *args, "--headless", "--duration", "1", "--port", "0"])
        assert res.exit_code == 1 and text in res.output, res.output


def test_run_with_the_mujoco_plant_on_fixed_ground():
    res = CliRunner().invoke(app, ["run", "--robot", "youbot", "--plant", "mujoco", "--headless", "--duration", "1.5",
                                   "--port", "0", "--json", "--quiet"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.output[res.output.index("{"):])
    assert summary["at_sea"] == "MuJoCo plant on fixed ground" and summary["stats"]["errors"] == 0
