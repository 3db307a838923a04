"""``dhkit ik`` and ``dhkit bench`` through Typer's CliRunner: units, JSON keys, CSV errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

import dhkit
from dhkit.solvers import DEFAULT_SOLVER
from dhkit_cli.main import app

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
    assert out["solver"] == DEFAULT_SOLVER and out["success"] is True  # the default of every command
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
    # the orientation is weighed against the position: the position may then miss (exit code 3)
    result = run("ik", "youbot", 0.2, -0.1, 0.4, "--rpy", 0, 90, -10, "--json", ok=False)
    out = json.loads(result.output)
    assert out["target"] == [0.2, -0.1, 0.4]
    assert "orientation_error" in out
    assert result.exit_code == (0 if out["achieved"] else 3)


def test_ik_targets_csv_warm_started_list(tmp_path):
    path = tmp_path / "targets.csv"
    path.write_text("x,y,z\n0.2,0.1,0.3\n0.21,0.1,0.3\n\n2.0,0,0\n")
    rows = json.loads(run("ik", "youbot", "--targets", path, "--json", "--solver", "placo").output)
    assert [r["target"] for r in rows] == [[0.2, 0.1, 0.3], [0.21, 0.1, 0.3], [2.0, 0.0, 0.0]]
    assert all(KEYS <= set(r) and r["solver"] == "placo" for r in rows)
    assert rows[2]["success"] is False and rows[2]["reachable"] is False
    table = run("ik", "youbot", "--targets", path, "--no-reference", ok=False)
    assert "3 targets" in table.output
    assert table.exit_code == 3  # without a reference, the unreachable row counts as missed


@pytest.mark.parametrize("content, where", [
    ("x,y\n1,2\n", ":1:"),
    ("x,y,z\n0.1,0.2,0.3\n0.1,abc,0.3\n", ":3:"),
    ("x,y,z\n0.1,0.2\n", ":2:"),
    ("x,y,z\n", "bad.csv: 0 data rows after the header"),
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


# ---- the new-user trial's findings ---------------------------------------------------------------
def test_ik_negative_seed_is_one_red_line():
    result = run("ik", "youbot", 0.2, 0.1, 0.3, "--seed", -1, ok=False)
    assert result.exit_code == 1 and "--seed" in result.output and "Traceback" not in result.output


def test_ik_targets_not_utf8_names_the_line(tmp_path):
    path = tmp_path / "bin.csv"
    path.write_bytes(b"x,y,z\n0.2,0.1,0.3\n0.2,\xff\xfe,0.3\n")
    result = run("ik", "youbot", "--targets", path, ok=False)
    assert result.exit_code == 1 and "Traceback" not in result.output
    assert f"{path}:3: not UTF-8 text" in " ".join(result.output.split())


def test_ik_solver_spec_with_typed_parameters():
    target = dhkit.load_robot("youbot").position(dhkit.load_robot("youbot").home)
    out = json.loads(run("ik", "youbot", *target, "-s", "ga:population_size=20.0,max_generations=3,refresh=false",
                         "--json", ok=False).output)
    assert out["solver"] == "ga" and out["iterations"] <= 3 and out["reason"] in ("max_generations", "converged")
    bad = run("ik", "youbot", *target, "-s", "ga:max_generations=abc", ok=False)
    assert bad.exit_code == 1 and "max_generations" in bad.output and "integer" in bad.output
    assert "no solver named" not in bad.output


def test_ik_ga_stop_is_told_honestly_and_a_miss_exits_3():
    # the GA stops on its own cost (1 % of the box diagonal: 1.3 m on the crane), far outside 1 mm
    result = run("ik", "knuckle", 25, 5, 15, "-s", "ga", "--time-limit", 5, ok=False)
    assert result.exit_code == 3, result.output
    text = " ".join(result.output.split())
    assert "position error:" in text and "outside the 1 mm tolerance" in text
    assert "stopped: cost < 0.01" in text
    assert not any(line.startswith("error:") for line in result.output.splitlines())
    assert "Exit code 3" in " ".join(run("ik", "--help").output.split())


def test_ik_best_achievable_is_never_worse_than_the_answer():
    # far outside the youBot's reach: the reference's estimate (85.985 m) was once worse than dls's answer
    out = json.loads(run("ik", "youbot", 50, 50, 50, "--json").output)
    assert out["best_error"] <= out["error"] and out["achieved"] is True and out["reachable"] is False
    text = " ".join(run("ik", "youbot", 50, 50, 50).output.split())
    assert "85.98 m from the target" in text and "mm away" not in text


def test_bench_table_keeps_solver_names_and_puts_notes_below(monkeypatch):
    import io

    from rich.console import Console

    from dhkit.reports.bench import BenchRow
    from dhkit_cli import common
    from dhkit_cli.commands import ik as ikcmd

    rows = [BenchRow("scara", "ga:refresh=False", "warm", 64, 0.1, 0.1, 0.129091, 0.5, 0.6, 64, 64, 0, 0, 44),
            BenchRow("scara", "rtb ikine_LM", "cold", 64, note="not installed: No module named 'roboticstoolbox'")]
    buf = io.StringIO()
    monkeypatch.setattr(common, "console", Console(file=buf, width=60, color_system=None))  # a narrow pipe
    common.print_table(ikcmd.bench_table(rows))
    out = buf.getvalue()
    assert "ga:refresh=False" in out and "within 1 mm of best" in out and "129 mm" in out
    assert "note 1: scara rtb ikine_LM cold: not installed: No module named 'roboticstoolbox'" in out
    assert all(len(line) == len(out.splitlines()[2]) for line in out.splitlines()[2:6])  # rows not wrapped


# ---- issue 15 and issue 10's pose targets ---------------------------------------------------------
def test_ik_absurd_targets_are_refused_not_shown_as_dash(tmp_path):
    for target in ((1e300, 0, 0), (0, "nan", 0), (0, 0, -2e4)):
        result = run("ik", "youbot", *target, ok=False)
        assert result.exit_code == 1 and "10 km" in result.output and "Traceback" not in result.output
    path = tmp_path / "t.csv"
    path.write_text("x,y,z\n0.2,0.1,0.3\n1e300,0,0\n")
    result = run("ik", "youbot", "--targets", path, ok=False)
    assert result.exit_code == 1 and f"{path}:3: column 'x'" in " ".join(result.output.split())


def test_ik_unreachable_sentence_is_finished():
    last = run("ik", "youbot", 1, 0, 0).output.strip().splitlines()[-1]
    assert last.startswith("reachable: no") and last.endswith("this answer is that closest point")


def test_ik_unknown_option_is_a_usage_error_not_a_bad_number():
    result = run("ik", "youbot", 0.2, -0.1, 0.4, "--bogus", ok=False)
    assert result.exit_code == 2 and "No such option: --bogus" in result.output
    assert "Invalid value for 'xyz'" not in result.output
    result = run("ik", "youbot", 0.2, "abc", 0.4, ok=False)
    assert result.exit_code == 2 and "'abc' is not a number" in result.output
    assert json.loads(run("ik", "youbot", 0.2, -0.1, 0.4, "--json").output)["target"] == [0.2, -0.1, 0.4]


def test_ik_targets_table_fits_80_columns_and_says_what_at_best_means(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("x,y,z\n0.2,-0.1,0.4\n50,30,20\n")
    result = runner.invoke(app, ["ik", "youbot", "--targets", str(path)], env={"COLUMNS": "80"})
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert max(len(line) for line in lines) <= 80, max(lines, key=len)
    text = " ".join(result.output.split())
    assert "at best" in text and "as close as this robot gets" in text and "ok" not in lines[2].split()


def test_ik_targets_with_orientation_columns_report_orientation_error(tmp_path):
    robot = dhkit.load_robot("youbot")
    q = np.radians([30, 20, 40, 30, 0])
    placement = robot.fk(q)
    from dhkit.model.dh import matrix_rpy

    rpy = matrix_rpy(placement[:3, :3])
    path = tmp_path / "poses.csv"
    path.write_text("x,y,z,roll,pitch,yaw\n" + ",".join(f"{v:.9f}" for v in (*placement[:3, 3], *rpy)) + "\n"
                    + ",".join(f"{v:.9f}" for v in (*placement[:3, 3], 0.0, 0.0, 0.0)) + "\n")
    rows = json.loads(run("ik", "youbot", "--targets", path, "--json", ok=False).output)
    assert all("orientation_error" in r and len(r["target_rpy"]) == 3 for r in rows)
    np.testing.assert_allclose(rows[0]["target_rpy"], rpy, atol=1e-8)
    assert rows[0]["orientation_error"] < np.radians(1.0) and rows[0]["error"] < 1e-3  # a pose the arm has
    assert rows[1]["orientation_error"] > rows[0]["orientation_error"]  # a 5-joint arm cannot turn anywhere
    table = runner.invoke(app, ["ik", "youbot", "--targets", str(path)], env={"COLUMNS": "80"}).output
    assert " deg" in table and "angle to the asked orientation" in " ".join(table.split())
    both = run("ik", "youbot", "--targets", path, "--rpy", 0, 90, 0, ok=False)
    assert both.exit_code == 1 and "leave out --rpy" in both.output


@pytest.mark.parametrize("content, message", [
    ("x,y,z,roll\n0.1,0.2,0.3,0\n", "x,y,z,roll,pitch,yaw"),
    ("x,y,z,yaw,pitch,roll\n0.1,0.2,0.3,0,0,0\n", "in that order"),
    ("\ufeffx,y,z\n0.2,0.1,0.3\n", None),  # a spreadsheet's BOM is dropped, as for scripted paths
])
def test_ik_targets_header_variants(tmp_path, content, message):
    path = tmp_path / "t.csv"
    path.write_text(content, encoding="utf-8")
    result = run("ik", "youbot", "--targets", path, "--json", ok=False)
    if message is None:
        assert result.exit_code == 0, result.output
    else:
        assert result.exit_code == 1 and message in result.output


def test_readme_ik_examples_show_what_they_claim():
    """Every single-target `dhkit ik` line of the README exits 0 (its answer is as good as it can be)."""
    import shlex
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    lines = [ln.split("#")[0].strip() for ln in readme.splitlines() if ln.startswith("dhkit ik ")]
    singles = [shlex.split(ln)[1:] for ln in lines if "--targets" not in ln]
    assert len(singles) >= 2
    for args in singles:
        result = runner.invoke(app, args)
        assert result.exit_code == 0, (args, result.output)
