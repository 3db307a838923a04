"""``dhkit grid-report`` and ``dhkit track-report`` through Typer's CliRunner."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from dhkit_cli.main import app
from typer.testing import CliRunner

from dhkit.solvers import base

runner = CliRunner()


class TinySolver(base.Solver):
    """Best of 16 draws from the solver's RNG: fast, good enough to exercise the report."""

    name = "tiny"

    def _solve(self, request):
        qs = self.rng.uniform(self.robot.lower, self.robot.upper, size=(16, self.robot.n))
        err = np.linalg.norm(self.robot.fk_batch(qs) - request.target, axis=1)
        return qs[int(np.argmin(err))], 16, "sampled"


@pytest.fixture(autouse=True)
def cache(monkeypatch, tmp_path_factory):
    monkeypatch.setenv("DHKIT_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))
    # a fast solver for the runs where the solver's quality does not matter (CliRunner is in-process)
    monkeypatch.setitem(base._BUILTIN, "tiny", f"{__name__}:TinySolver")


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
