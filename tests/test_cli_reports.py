"""``dhkit grid-report`` and ``dhkit track-report`` through Typer's CliRunner."""

from __future__ import annotations

import csv
import json

import pytest
from typer.testing import CliRunner

from dhkit.solvers import base
from dhkit_cli.main import app
from tests.solverutil import TINY

runner = CliRunner()


@pytest.fixture(autouse=True)
def cache(monkeypatch, tmp_path_factory):
    monkeypatch.setenv("DHKIT_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))
    # a fast solver for the runs where the solver's quality does not matter (CliRunner is in-process)
    monkeypatch.setitem(base._BUILTIN, "tiny", TINY)


def run(*args, ok=True):
    result = runner.invoke(app, [str(a) for a in args])
    if ok:
        assert result.exit_code == 0, result.output
    return result


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_grid_report_writes_everything_and_prints_a_table(tmp_path):
    out = tmp_path / "g"
    result = run("grid-report", "--robot", "scara", "--solver", "dls", "--n", 3, "--out", out)
    assert "scara" in result.output and "dls" in result.output and "report:" in result.output
    for name in ("targets.csv", "summary.json", "error_scatter.png", "excess_hist.png", "solve_times.png",
                 "report.html"):
        assert (out / name).stat().st_size > 0, name
    assert len(_rows(out / "targets.csv")) == 27
    summary = json.loads((out / "summary.json").read_text())
    assert summary["targets"] == 27 and summary["solver"] == "dls" and summary["robot"] == "scara"


def test_grid_report_jobs_2_equals_jobs_1(tmp_path):
    common = ("grid-report", "--robot", "youbot", "--solver", "dls", "--n", 3, "--seed", 2,
              "--time-limit", 30)
    run(*common, "--jobs", 1, "--out", tmp_path / "one")
    run(*common, "--jobs", 2, "--out", tmp_path / "two")
    one, two = _rows(tmp_path / "one" / "targets.csv"), _rows(tmp_path / "two" / "targets.csv")
    assert len(one) == len(two) == 27
    for a, b in zip(one, two, strict=True):
        a.pop("time_s"), b.pop("time_s")
        assert a == b


def test_grid_report_comparison_and_json(tmp_path):
    out = tmp_path / "cmp"
    result = run("grid-report", "--robot", "scara", "--robot", "youbot", "--solver", "dls", "--solver", "tiny",
                 "--n", 2, "--out", out, "--json")
    data = json.loads(result.stdout)
    assert [(r["robot"], r["solver"]) for r in data["runs"]] == [
        ("scara", "dls"), ("scara", "tiny"), ("youbot", "dls"), ("youbot", "tiny")]
    assert (out / "report.html").is_file() and (out / "comparison.json").is_file()
    assert (out / "youbot-tiny" / "targets.csv").is_file()
    rows = json.loads((out / "comparison.json").read_text())
    assert len(rows) == 4 and all(r["targets"] == 8 for r in rows)


def test_grid_report_errors_are_one_red_line(tmp_path):
    bad = run("grid-report", "--robot", "scara", "--solver", "nope", "--n", 2, "--out", tmp_path, ok=False)
    assert bad.exit_code == 1 and "no solver named 'nope'" in bad.output
    bad = run("grid-report", "--robot", "scara", "--param", "oops", "--n", 2, "--out", tmp_path, ok=False)
    assert bad.exit_code == 1 and "KEY=VALUE" in bad.output
    bad = run("grid-report", "--robot", "scara", "--warm", "--jobs", 2, "--n", 2, "--out", tmp_path, ok=False)
    assert bad.exit_code == 1 and "one process" in bad.output
    bad = run("grid-report", "--robot", "nosuchrobot", "--out", tmp_path, ok=False)
    assert bad.exit_code == 1 and "Traceback" not in bad.output


def test_grid_report_warm_and_params(tmp_path):
    out = tmp_path / "w"
    run("grid-report", "--robot", "scara", "--solver", "dls", "--n", 2, "--warm", "--param", "restarts=2",
        "--out", out)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["warm"] is True and summary["settings"]["params"] == {"restarts": 2}


def test_track_report(tmp_path):
    out = tmp_path / "t"
    result = run("track-report", "--robot", "youbot", "--path", "figure8", "--solver", "dls", "--rate", 20,
                 "--duration", 1.0, "--radius", 0.2, "--out", out)
    assert "RMSE" in result.output and "lag" in result.output
    for name in ("tracking.csv", "summary.json", "tracking_xyz.png", "tracking_path.png", "report.html"):
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 20 and summary["path"] == "figure8" and summary["rate_hz"] == 20
    assert len(_rows(out / "tracking.csv")) == 20


def test_track_report_bad_path_is_one_red_line(tmp_path):
    bad = run("track-report", "--robot", "youbot", "--path", "spiral", "--out", tmp_path, ok=False)
    assert bad.exit_code == 1 and "spiral" in bad.output


# ---- the new-user trial's findings ---------------------------------------------------------------
def _one_red_line(result, *words):
    text = " ".join(result.output.split())
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output
    for word in words:
        assert word in text, text
    # checked before the work starts: no progress bar was drawn
    import re

    assert not re.search(r"(^|\s)\d+/(\d+|\?)(\s|$)", text), text  # "0/? ticks", "0/512 targets"
    assert "best achievable (cached)" not in text


@pytest.mark.parametrize("n", [-3, 0, 1, 41, 1000])
def test_grid_report_n_out_of_range(tmp_path, n):
    _one_red_line(run("grid-report", "-r", "youbot", "--n", n, "-o", tmp_path, ok=False), "from 2 to 40")


def test_reports_out_is_a_file(tmp_path):
    afile = tmp_path / "passwd"
    afile.write_text("x")
    _one_red_line(run("grid-report", "-r", "youbot", "--n", 2, "-o", afile, ok=False), "is a file, not a folder")
    _one_red_line(run("track-report", "-r", "youbot", "-o", afile, ok=False), "is a file, not a folder")


def test_track_report_duration_is_bounded(tmp_path):
    _one_red_line(run("track-report", "-r", "youbot", "--duration", 1e9, "-o", tmp_path, ok=False),
                  "at most 100000")


def test_solver_parameters_are_typed_by_their_default(tmp_path):
    _one_red_line(run("grid-report", "-r", "youbot", "-p", "max_generations=abc", "--n", 2, "-o", tmp_path, ok=False),
                  "max_generations", "integer")
    _one_red_line(run("grid-report", "-r", "youbot", "-s", "ga:max_generations=abc", "--n", 2, "-o", tmp_path,
                      ok=False), "max_generations", "integer")
    _one_red_line(run("track-report", "-r", "youbot", "-s", "dls:max_iterations=1.5", "-o", tmp_path, ok=False),
                  "max_iterations", "integer")
    out = tmp_path / "ok"
    run("grid-report", "-r", "scara", "-s", "dls:restarts=2.0", "--n", 2, "-o", out)
    assert json.loads((out / "summary.json").read_text())["settings"]["params"] == {"restarts": 2}


def test_track_report_csv_checked_before_the_run(tmp_path):
    path = tmp_path / "bin.csv"
    path.write_bytes(b"t,x,y,z\n0,0,0,0\n1,\xff,0,0\n")
    _one_red_line(run("track-report", "-r", "youbot", "--path", path, "-o", tmp_path / "o", ok=False),
                  ":3: not UTF-8 text")
    _one_red_line(run("track-report", "-r", "youbot", "--seed", -1, "-o", tmp_path / "o", ok=False), "--seed")


def test_help_units_are_escaped():
    import re

    import typer.main

    cmd = typer.main.get_command(app)
    for name in ("grid-report", "track-report", "ik", "bench"):
        for param in cmd.commands[name].params:
            # rich would eat an unescaped "[s]": "per solve  (default ...)"
            assert not re.search(r"(?<!\\)\[(s|m|Hz|deg)\]", param.help or ""), (name, param.name, param.help)


def test_track_report_default_path_is_reachable_and_lengths_fit(tmp_path):
    out = tmp_path / "t"
    result = run("track-report", "--robot", "scara", "--solver", "dls", "--rate", 10, "--duration", 2,
                 "--out", out)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["settings"]["radius_auto"] is True and summary["settings"]["radius"] < 0.5
    assert "largest wholly reachable" in result.output
    assert "e+" not in result.output and "e-" not in result.output  # no scientific notation
    assert "mm" in result.output
