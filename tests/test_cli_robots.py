"""The inspection commands through Typer's CliRunner: tables, JSON keys, errors as one red line."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

import dhkit
from dhkit_cli.main import app

runner = CliRunner()


def run(*args, ok=True):
    result = runner.invoke(app, list(args))
    if ok:
        assert result.exit_code == 0, result.output
    return result


def test_robots_table_and_json():
    assert all(name in run("robots").output for name in ("knuckle", "scara", "youbot"))
    rows = json.loads(run("robots", "--json").output)
    assert [r["name"] for r in rows] == ["gen3", "iiwa14", "irb120", "knuckle", "panda", "puma560", "scara",
                                         "stiffboom", "sts", "ur5e", "youbot"]
    assert {r["name"]: r["joints"] for r in rows} == {
        "knuckle": "RRRP", "scara": "RRPR", "youbot": "RRRRR", "ur5e": "RRRRRR", "panda": "RRRRRRR",
        "iiwa14": "RRRRRRR", "irb120": "RRRRRR", "puma560": "RRRRRR", "gen3": "RRRRRRR", "stiffboom": "RRP",
        "sts": "PP"}
    by_name = {r["name"]: r for r in rows}
    assert by_name["knuckle"]["end_effector"] == {"name": "winch", "joints": ["rope"]}
    assert by_name["sts"]["end_effector"] == {"name": "hoist", "joints": ["rope"]}
    assert by_name["scara"]["end_effector"] is None
    assert all(r["reach"] > 0 and r["source"] for r in rows)


def test_show_json_keys_are_stable_and_si():
    data = json.loads(run("show", "scara", "--json").output)
    assert {"name", "convention", "units", "joints", "base", "tool"} <= set(data)
    assert data["units"] == {"angle": "deg", "length": "mm"}
    quill = data["joints"][2]
    assert set(quill) == {"name", "type", "theta", "d", "a", "alpha", "lower", "upper", "velocity"}
    assert quill["type"] == "prismatic" and quill["upper"] == pytest.approx(0.2) and quill["a"] == pytest.approx(0.35)
    assert np.array(data["tool"]).shape == (4, 4)


def test_show_table_is_in_file_units():
    out = run("show", "scara").output
    assert "modified" in out and "-152 deg" in out and "200 mm" in out


def test_fk_takes_file_units_and_negative_values():
    data = json.loads(run("fk", "youbot", "0", "90", "0", "0", "0", "--json").output)
    assert data["position"] == pytest.approx([-0.4745, 0, 0.147], abs=1e-9)
    assert data["q"][1] == pytest.approx(np.pi / 2)
    assert np.array(data["rotation"]).shape == (3, 3)
    data = json.loads(run("fk", "knuckle", "-90", "30", "-90", "4", "--json").output)
    assert data["position"] == pytest.approx([0, -26.8205081, 4.1435935], abs=1e-6)
    assert "tool position" in run("fk", "scara", "0", "0", "0", "0").output


def test_fk_warns_outside_limits():
    out = run("fk", "youbot", "0", "120", "0", "0", "0").output
    assert "outside the joint limits: arm_joint_2" in out


def test_fk_a_robot_file_by_path(tmp_path):
    path = tmp_path / "arm.xml"
    path.write_text('<robot name="arm"><kinematics convention="standard" angle="deg" length="m">'
                    '<joint name="j" type="revolute" theta="0" d="0" a="2" alpha="0" min="-90" max="90" '
                    'velocity="10"/></kinematics></robot>')
    data = json.loads(run("fk", str(path), "90", "--json").output)
    assert data["position"] == pytest.approx([0, 2, 0], abs=1e-12)


@pytest.mark.parametrize("args, words", [
    (("fk", "youbot", "1", "2"), "youbot has 5 joints"),
    (("show", "nosuchbot"), "neither a robot file nor a shipped robot"),
    (("fk", "scara", "0", "0", "nan", "0"), "non-finite value: [0.0, 0.0, nan, 0.0]"),
    (("urdf", "youbot", "-o", "/dev/null/y.urdf"), "-o /dev/null/y.urdf: /dev/null is a file, not a folder"),
])
def test_errors_are_one_red_line_exit_1(args, words):
    result = run(*args, ok=False)
    assert result.exit_code == 1
    assert words in result.output
    assert "Traceback" not in result.output
    assert len([line for line in result.output.splitlines() if line.strip()]) == 1


def test_bad_robot_file_error_names_file_and_line(tmp_path):
    path = tmp_path / "bad.xml"
    path.write_text('<robot name="x">\n<kinematics convention="craig" angle="deg" length="m"/>\n</robot>')
    result = run("show", str(path), ok=False)
    assert result.exit_code == 1 and f"{path}:2: kinematics.convention" in result.output.replace("\n", "")


def test_urdf_to_stdout_and_file(tmp_path):
    out = run("urdf", "youbot").output
    assert out.startswith("<?xml") and 'joint name="arm_joint_5" type="revolute"' in out
    target = tmp_path / "y.urdf"
    run("urdf", "youbot", "-o", str(target))
    assert target.read_text() == dhkit.load_robot("youbot").to_urdf()


def test_every_command_has_help():
    for command in ("robots", "show", "fk", "urdf", "tour"):
        assert "Usage" in run(command, "--help").output


def test_tour_shows_every_robot_with_its_home_fk():
    out = run("tour").output
    assert all(name in out for name in ("knuckle", "scara", "youbot"))
    assert "[32.258, 0.000, 8.639]" in out  # the crane's home tool point (boom 35, knuckle -72, telescope 6)


@pytest.mark.parametrize("argv, code, words", [
    (["fk", "youbot", "abc", "0", "0", "0", "0"], 2, "Invalid value for 'q'"),
    (["show"], 2, "Missing argument 'robot'. (see 'dhkit show --help')"),
    (["nosuch"], 2, "No such command 'nosuch'"),
    (["fk", "youbot", "1", "2"], 1, "youbot has 5 joints"),
])
def test_entry_point_turns_usage_errors_into_one_line(argv, code, words, capsys):
    from dhkit_cli.main import main

    with pytest.raises(SystemExit) as info:
        main(argv)
    err = capsys.readouterr().err
    assert info.value.code == code
    assert [line for line in err.splitlines() if line.strip()] == [err.strip()]
    assert err.startswith("error: ") and words in err


def test_version_and_help_exit_zero(capsys):
    from dhkit_cli.main import main

    for argv in (["--version"], ["fk", "--help"]):
        with pytest.raises(SystemExit) as info:
            main(argv)
        assert info.value.code == 0
    assert capsys.readouterr().out.startswith("dhkit ")
