"""``dhkit ik`` and ``dhkit bench`` through Typer's CliRunner: units, JSON keys, CSV errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from dhkit_cli.main import app
from typer.testing import CliRunner

import dhkit

runner = CliRunner()
KEYS = {"target", "q", "position", "error", "success", "solver", "time_s", "reason"}  # docs/cli-json.md


def run(*args, ok=True):
    result = runner.invoke(app, [str(a) for a in args])
    if ok:
        assert result.exit_code == 0, result.output
    return result


def test_ik_json_single_target_in_si():
    robot = dhkit.load_robot("scara")
    q = robot.lower + 0.4 * (robot.upper - robot.lower)
    target = robot.position(q)
    out = json.loads(run("ik", "scara", *target, "--json", "--seed", 1).output)
    assert KEYS <= set(out)
    assert out["solver"] == "dls" and out["success"] is True
    assert len(out["q"]) == robot.n and robot.within_limits(out["q"])
    np.testing.assert_allclose(robot.position(np.array(out["q"])), target, atol=1e-3)
    assert out["reachable"] is True and out["best_error"] < 1e-4


def test_ik_table_prints_file_units_and_reachability():
    robot = dhkit.load_robot("scara")  # a file in degrees and millimetres
    q = np.array([0.3, -0.4, 0.12, 0.0])  # [rad, rad, m, rad]
    out = run("ik", "scara", *robot.position(q), "--no-reference").output
    assert "mm" in out and "deg" in out
    assert "reachable: yes" in out
    far = run("ik", "youbot", 3, 0, 0.4).output
    assert "reachable: no" in far and "closest reachable point" in far


def test_ik_negative_coordinates_and_rpy():
    out = json.loads(run("ik", "youbot", 0.2, -0.1, 0.4, "--rpy", 0, 90, -10, "--json").output)
    assert out["target"] == [0.2, -0.1, 0.4]
    assert "orientation_error" in out


def test_ik_targets_csv_warm_started_list(tmp_path):
    path = tmp_path / "targets.csv"
    path.write_text("x,y,z\n0.2,0.1,0.3\n0.21,0.1,0.3\n\n2.0,0,0\n")
    rows = json.loads(run("ik", "youbot", "--targets", path, "--json", "--solver", "placo").output)
    assert [r["target"] for r in rows] == [[0.2, 0.1, 0.3], [0.21, 0.1, 0.3], [2.0, 0.0, 0.0]]
    assert all(KEYS <= set(r) and r["solver"] == "placo" for r in rows)
    assert rows[2]["success"] is False and rows[2]["reachable"] is False
    table = run("ik", "youbot", "--targets", path, "--no-reference").output
    assert "3 targets" in table


@pytest.mark.parametrize("content, where", [
    ("x,y\n1,2\n", ":1:"),
    ("x,y,z\n0.1,0.2,0.3\n0.1,abc,0.3\n", ":3:"),
    ("x,y,z\n0.1,0.2\n", ":2:"),
    ("x,y,z\n", "no targets"),
])
def test_ik_bad_csv_is_one_red_line(tmp_path, content, where):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    result = run("ik", "youbot", "--targets", path, ok=False)
    assert result.exit_code == 1
    assert where in result.output and "Traceback" not in result.output
    assert len(result.output.strip().splitlines()) <= 2  # one message (rich may wrap a long path)


def test_ik_argument_errors():
    assert run("ik", "youbot", ok=False).exit_code == 1
    assert run("ik", "youbot", 1, 2, ok=False).exit_code == 1
    result = run("ik", "youbot", 0.1, 0.1, 0.1, "--solver", "nope", ok=False)
    assert result.exit_code == 1 and "available" in result.output


def test_bench_quick_subset_writes_json(tmp_path):
    out = tmp_path / "bench.json"
    result = run("bench", "--robot", "scara", "--solver", "dls", "--no-peers", "--quick", "--mode", "warm",
                 "--json", out)
    assert "within 1 mm" in result.output
    rows = json.loads(out.read_text())
    assert len(rows) == 1 and rows[0]["solver"] == "dls" and rows[0]["targets"] == 64
    assert rows[0]["violations"] == 0 and rows[0]["wrong_claims"] == 0
    assert rows[0]["within"] == 64


def test_bench_bad_solver_is_an_error():
    result = run("bench", "--robot", "scara", "--solver", "nope", "--no-peers", "--quick", ok=False)
    assert result.exit_code == 1 and "nope" in result.output
