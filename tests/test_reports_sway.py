"""The sway report: residual swing on the MuJoCo plant per anti-sway method, summary keys, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from dhkit.errors import InvalidParameterError
from dhkit.reports.sway import ROPE_ERRORS, run_manoeuvre, sway_report
from dhkit_cli.main import app

runner = CliRunner()


@pytest.fixture(scope="module")
def luff_runs(knuckle):
    """luff_out at the short rope (6 m, period 4.9 s), each method, a short tail (bounded: ~20 s simulated)."""
    return {m: run_manoeuvre(knuckle, m, "luff_out", rope="short", tail_periods=2.5)
            for m in ("off", "zv", "zvd", "ei", "feedback")}


@pytest.mark.slow
@pytest.mark.parametrize("method", ["zv", "zvd", "ei", "feedback"])
def test_residual_swing_on_the_plant(luff_runs, method):
    off, run = luff_runs["off"], luff_runs[method]
    assert off.residual_swing > 0.01  # the unshaped stop leaves a real swing (> 0.6 deg)
    assert run.residual_swing < 0.2 * off.residual_swing
    assert run.max_swing < off.max_swing * (1.05 if method == "feedback" else 1.0)
    assert run.limit_violations == 0
    if method != "feedback":  # the shaper's delay: at most one period more than the unshaped move
        period = 2 * np.pi * np.sqrt(6.0 / 9.80665)
        assert run.move_time - off.move_time <= 1.05 * period


@pytest.mark.slow
def test_shaper_tuned_for_the_wrong_rope_still_helps(knuckle, luff_runs):
    off = luff_runs["off"]
    for err in (-0.2, 0.2):
        run = run_manoeuvre(knuckle, "zvd", "luff_out", rope="short", rope_error=err, tail_periods=2.5)
        assert run.residual_swing < 0.3 * off.residual_swing


def _check_summary(summary, methods):
    assert set(summary) >= {"runs", "robot", "goals"}
    assert {r["method"] for r in summary["runs"]} == set(methods)
    for r in summary["runs"]:
        assert set(r) >= {"method", "manoeuvre", "rope_error", "max_swing", "residual_swing", "move_time"}
        assert r["rope_error"] in ROPE_ERRORS
        assert r["max_swing"] >= 0 and r["residual_swing"] >= 0 and r["move_time"] > 0
    assert sorted(r["rope_error"] for r in summary["runs"] if r["method"] == "zv") == [-0.2, 0.0, 0.2]


@pytest.mark.slow
def test_sway_report_cli_json_and_files(tmp_path):
    out = tmp_path / "sway"
    result = runner.invoke(app, ["sway-report", "--robot", "knuckle", "--methods", "off,zv", "--manoeuvres",
                                 "luff_out", "--ropes", "short", "--out", str(out), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    _check_summary(summary, ["off", "zv"])
    assert json.loads((out / "summary.json").read_text()) == summary
    for name in ("runs.csv", "timeseries.csv", "sway.png", "report.html"):
        assert (out / name).stat().st_size > 0
    assert "data:image/png;base64" in (out / "report.html").read_text()
    header = (out / "runs.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["method", "manoeuvre", "rope"]


def test_sway_report_refuses_bad_input(knuckle, youbot):
    result = runner.invoke(app, ["sway-report", "--robot", "knuckle", "--methods", "off,wobble"])
    assert result.exit_code == 1
    with pytest.raises(InvalidParameterError, match="no hanging hook"):
        run_manoeuvre(youbot, "zv", "luff_out")
    with pytest.raises(InvalidParameterError, match="manoeuvre"):
        run_manoeuvre(knuckle, "zv", "loop")
    with pytest.raises(InvalidParameterError, match="anti-sway"):
        sway_report(knuckle, methods=("zz",))


def test_anti_sway_option_on_the_other_commands(tmp_path):
    bad = runner.invoke(app, ["serve", "--robot", "knuckle", "--port", "0", "--anti-sway", "wobble"])
    assert bad.exit_code == 1 and "--anti-sway" in bad.output
    nohook = runner.invoke(app, ["serve", "--robot", "youbot", "--port", "0", "--anti-sway", "zv"])
    assert nohook.exit_code == 1 and "no hanging hook" in nohook.output
    fb = runner.invoke(app, ["serve", "--robot", "youbot", "--port", "0", "--anti-sway", "feedback"])
    # serve takes feedback now: tests/test_net_server_swing.py
    assert fb.exit_code == 1 and "no hanging hook" in fb.output
    fb = runner.invoke(app, ["track-report", "--robot", "knuckle", "--anti-sway", "feedback", "--out", str(tmp_path)])
    assert fb.exit_code == 1
    ok = runner.invoke(app, ["track-report", "--robot", "knuckle", "--solver", "dls", "--duration", "2",
                             "--anti-sway", "zvd", "--out", str(tmp_path / "t"), "--json"])
    assert ok.exit_code == 0, ok.output
    summary = json.loads((tmp_path / "t" / "summary.json").read_text())
    assert "anti-sway zvd" in summary["settings"]["anti_sway"]


def test_quick_is_five_nominal_runs_with_a_progress_bar(tmp_path, monkeypatch):
    import dhkit.reports.sway as sway
    from dhkit_cli.common import err_console

    asked = {}

    def fake_report(robot, **kwargs):  # what the CLI asks for; the runs themselves are tested above
        asked.update(kwargs)
        total = len(list(sway.plan(kwargs["methods"], kwargs["manoeuvres"], kwargs["ropes"], kwargs["rope_errors"])))
        for done in range(1, total + 1):
            kwargs["progress"](done, total)
        return {"runs": [], "goals": []}

    monkeypatch.setattr(sway, "sway_report", fake_report)
    monkeypatch.setattr(err_console, "_force_terminal", True)  # the bar shows on a terminal only
    result = runner.invoke(app, ["sway-report", "--robot", "knuckle", "--quick", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert asked["manoeuvres"] == ("slew30",) and asked["ropes"] == ("short",) and asked["rope_errors"] == (0.0,)
    assert len(list(sway.plan(asked["methods"], asked["manoeuvres"], asked["ropes"], asked["rope_errors"]))) == 5
    assert "5/5 runs" in result.stderr and "runs" not in result.stdout.split("files in")[0].replace("runs.csv", "")
    result = runner.invoke(app, ["sway-report", "--robot", "knuckle", "--quick", "--ropes", "long", "--out",
                                 str(tmp_path)])
    assert asked["ropes"] == ("long",)  # an explicit choice wins over --quick's
    assert len(list(sway.plan())) == 78 and "78" in runner.invoke(app, ["sway-report", "--help"]).output
