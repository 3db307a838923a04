"""What the CLI tells the operator: keep-out zones in show/fk/ik, zones_hit whatever the zones setting, a
hook zone on a robot without a hook, and an orientation a 4-DOF crane cannot serve (issue 19, item 7)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

import dhkit
from dhkit.errors import RobotFileError
from dhkit_cli.main import app

runner = CliRunner()


def run(*args, code=0):
    result = runner.invoke(app, [str(a) for a in args])
    assert result.exit_code == code, result.output
    return result


def test_show_lists_the_keepout_zones():
    out = run("show", "knuckle").output
    assert "keep-out zones" in out and "deck" in out and "bridge" in out and "vessel" in out
    data = json.loads(run("show", "knuckle", "--json").output)
    assert [z["name"] for z in data["keepout"]] == ["deck", "bridge"]
    assert data["keepout"][0]["applies"] == "arm" and data["keepout"][0]["line"] > 0
    assert json.loads(run("show", "scara", "--json").output)["keepout"] == []


def _inside_floor(robot):
    """A UR5e configuration whose arm dips into its 'floor' zone (seeded search)."""
    rng = np.random.default_rng(3)
    qs = rng.uniform(robot.lower, robot.upper, size=(400, robot.n))
    depth = robot.keepout.penetration_batch(qs)
    return qs[int(np.argmax(depth))]


def test_fk_says_when_a_configuration_is_inside_a_zone():
    robot = dhkit.load_robot("ur5e")
    q = _inside_floor(robot)
    deg = np.degrees(q)
    out = run("fk", "ur5e", *deg).output
    assert "inside keep-out zone 'floor'" in out
    data = json.loads(run("fk", "ur5e", *deg, "--json").output)
    assert data["zones_hit"] == ["floor"] and data["zone_clearance"]["floor"] < 0
    clear = json.loads(run("fk", "ur5e", *np.degrees(robot.home), "--json").output)
    assert clear["zones_hit"] == [] and clear["zone_clearance"]["floor"] > 0
    assert "clear of the keep-out zones" in run("fk", "ur5e", *np.degrees(robot.home)).output


def test_ik_names_the_zone_a_target_lies_in_and_zones_hit_is_always_reported():
    target = ("0.3", "0.1", "-0.6")  # under the UR5e's floor (z = -0.5), within its reach
    res = runner.invoke(app, ["ik", "ur5e", *target, "--solver", "dls"])
    assert "inside keep-out zone 'floor'" in res.output, res.output
    data = json.loads(runner.invoke(app, ["ik", "ur5e", *target, "--solver", "dls", "--json"]).output)
    assert data["target_in_zones"] == ["floor"] and "zones_hit" not in data  # the answer stays clear
    # told to ignore the zones, the solver reaches into one: the result says so all the same
    off = json.loads(runner.invoke(app, ["ik", "ur5e", *target, "--solver", "dls:zones=false", "--json",
                                         "--no-reference"]).output)
    assert off["zones_hit"] == ["floor"] and off["penetration"] > 0 and off["success"] is True


def test_every_solver_reports_zones_hit_with_zones_off():
    from dhkit.solvers import make_solver

    robot = dhkit.load_robot("ur5e")
    inside = 0
    for name in ("dls", "ga", "placo", "memetic"):
        solver = make_solver(name, robot, zones=False, seed=0, time_limit=0.3)
        res = solver.position(np.array([0.3, 0.1, -0.6]))  # inside the floor
        assert res.zones_hit == robot.keepout.hits(res.q), name
        assert res.success == (res.error <= res.tolerance), name  # zones off: they do not count against it
        inside += bool(res.zones_hit)
        assert res.to_json().get("zones_hit", []) == list(res.zones_hit)
    assert inside >= 3


def test_a_hook_zone_on_a_robot_without_a_hook_is_refused_at_its_line(tmp_path):
    text = dhkit.load_robot("ur5e").spec.text.replace('normal="0 0 1"/>', 'normal="0 0 1" applies="hook"/>')
    path = tmp_path / "ur5e_hook.xml"
    path.write_text(text)
    line = next(i for i, t in enumerate(text.splitlines(), start=1) if 'applies="hook"' in t)
    with pytest.raises(RobotFileError, match="no <end_effector>"):
        dhkit.load_robot(path)
    res = run("show", path, code=1)
    assert f"{path}:{line}" in res.output and "applies" in res.output and "Traceback" not in res.output


def test_ik_on_a_4dof_crane_with_an_orientation_solves_the_position_and_says_what_it_serves():
    res = run("ik", "knuckle", "20", "5", "15", "--rpy", "0", "0", "0", "--solver", "dls", "--json")
    data = json.loads(res.output)
    assert data["error"] < 1e-3 and data["achieved"] is True  # the position, not traded for the orientation
    note = data["orientation"]
    assert note["full"] is False and note["position_first"] is True
    assert len(note["turn"]) == 2 and len(note["holding"]) == 1  # slew and booms; holding: the booms' pitch
    assert "yaw (about z)" in note["turn"]
    text = run("ik", "knuckle", "20", "5", "15", "--rpy", "0", "0", "0", "--solver", "dls").output
    assert "cannot control" in text and "(but this solver did not reach it)" not in text
    # a 6-DOF arm asked for a pose it can take gets no note
    six = json.loads(run("ik", "ur5e", "0.4", "0.1", "0.3", "--rpy", "180", "0", "0", "--solver", "dls",
                         "--json", code=None if False else 0).output)
    assert "orientation" not in six
