"""``dhkit run --sea``: the MuJoCo plant as the view's joints, its MRU feeding the controller in-process."""

import asyncio
import json

import numpy as np
from typer.testing import CliRunner

from dhkit.live.at_sea import at_sea_setup
from dhkit.model.robot import load_robot
from dhkit_cli.commands.live import live_session
from dhkit_cli.main import app


def test_run_at_sea_headless_compensates_with_the_plants_mru():
    robot = load_robot("knuckle")
    at_sea = at_sea_setup(robot, "kinematic", "hs=2.5,tp=9,seed=4", "tip+winch", "earth")
    summary = asyncio.run(live_session(
        robot, device="script", why="test", solver="dls", mode="position", rate=50.0, host="127.0.0.1", port=0,
        token=None, duration=3.0, lag=None, meshcat_host="127.0.0.1", meshcat_port=None, path="circle",
        radius=0.1, period=None, joystick_index=0, profile=None, profiles_file=None, headless=True, quiet=True,
        at_sea=at_sea))
    plant, comp = at_sea.plant, at_sea.compensator
    assert summary["stats"]["errors"] == 0 and summary["at_sea"].startswith("Hs 2.5 m")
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
