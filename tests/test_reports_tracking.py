"""The tracking report: the live control loop on a scripted path, its measures and its files."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

import dhkit
from dhkit.control.mapping import Mapping
from dhkit.devices.script import ScriptedPath
from dhkit.reports.tracking import run_tracking
from dhkit.reports.tracking_files import write_report
from dhkit.reports.tracking_measures import estimate_lag


@pytest.fixture(autouse=True)
def cache(monkeypatch, tmp_path_factory):
    monkeypatch.setenv("DHKIT_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


@pytest.fixture(scope="module")
def youbot():
    return dhkit.load_robot("youbot")


def test_lag_estimate_finds_a_known_delay():
    t = np.arange(0, 6, 0.02)
    desired = np.stack([np.cos(t), np.sin(t), 0.1 * t], axis=1)
    delay = 0.26
    actual = np.stack([np.cos(t - delay), np.sin(t - delay), 0.1 * (t - delay)], axis=1)
    lag, rmse = estimate_lag(t, desired, actual)
    assert lag == pytest.approx(delay, abs=0.005 + 1e-9)
    assert rmse < 2e-3
    assert estimate_lag(t, desired, desired)[0] == 0.0


def test_position_mode_circle(youbot, tmp_path):
    rate, duration = 25.0, 2.0
    small = 0.2  # inside the youBot's reach all around
    result = run_tracking(youbot, "circle", mode="position", solver="dls", rate=rate, duration=duration,
                          period=4.0, radius=small)
    steps = int(rate * duration)
    assert result.t.shape == (steps,) and result.q.shape == (steps, youbot.n)
    np.testing.assert_allclose(result.t, np.arange(steps) / rate)
    # desired = the scripted path through the mapping; actual = FK of the simulated joints
    mapping = Mapping.for_robot(youbot)
    expected = ScriptedPath("circle", radius=small, period=4.0).tool_path(result.t, mapping)
    np.testing.assert_allclose(result.desired, expected, atol=1e-12)
    np.testing.assert_allclose(result.actual, youbot.fk_batch(result.q), atol=1e-12)
    assert result.limit_violations == 0 and result.velocity_violations == 0
    assert np.all(result.reachable)
    # the joints keep up with a small slow circle: a few ticks behind it at most
    assert result.rmse < 0.02
    assert 0.0 <= result.lag <= 0.25
    summary = result.summary()
    assert summary["steps"] == steps and summary["rmse_m"] == pytest.approx(result.rmse)

    files = write_report(result, tmp_path)
    for key in ("xyz", "path3d"):
        data = files[key].read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    page = files["html"].read_text()
    assert page.count("data:image/png;base64,") == 2 and "<script" not in page
    with files["csv"].open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == steps
    assert list(rows[0])[:8] == ["t", "x_d", "y_d", "z_d", "x", "y", "z", "error"]
    k = 17
    assert float(rows[k]["x"]) == result.actual[k, 0] and float(rows[k]["z_d"]) == result.desired[k, 2]
    assert float(rows[k]["error"]) == pytest.approx(result.error[k])
    assert json.loads(files["summary"].read_text())["path"] == "circle"


def test_velocity_mode_and_a_csv_path(youbot, tmp_path):
    script = tmp_path / "wiggle.csv"
    script.write_text("t,x,y,z\n0,0,0,0\n0.4,0.5,0,0\n0.8,0,0.5,0\n1.2,0,0,0\n")
    result = run_tracking(youbot, str(script), mode="velocity", solver="dls", rate=20.0)
    assert result.path == "wiggle.csv" and result.mode == "velocity"
    assert result.t.size == 24  # the CSV's 1.2 s at 20 Hz
    # desired: the start plus the integral of k_v * input, so it starts where the tool is
    np.testing.assert_allclose(result.desired[0], result.actual[0], atol=1e-9)
    assert result.limit_violations == 0 and result.velocity_violations == 0
    moved = np.linalg.norm(result.actual[-1] - result.actual[0])
    assert moved > 1e-3


def test_same_run_same_numbers(youbot):
    a = run_tracking(youbot, "line", solver="dls", rate=20.0, duration=1.0, radius=0.2)
    b = run_tracking(youbot, "line", solver="dls", rate=20.0, duration=1.0, radius=0.2)
    np.testing.assert_array_equal(a.q, b.q)


def test_default_radius_keeps_the_whole_path_reachable(youbot):
    from dhkit.reports.reference import reference
    from dhkit.reports.tracking import plan_tracking
    from dhkit.reports.tracking_paths import RADIUS_CHECK_POINTS

    plan = plan_tracking(youbot, "circle", solver="dls")
    assert plan.radius_auto and plan.radius < 0.5  # 0.5 leaves 45 % of the youBot's circle unreachable
    t = np.linspace(0, plan.period, 2 * RADIUS_CHECK_POINTS)
    assert np.all(reference(youbot, plan.script.tool_path(t, plan.mapping, x_start=plan.mapping.x_w)).reachable)
    wide = plan_tracking(youbot, "circle", solver="dls", radius=0.5)
    assert not wide.radius_auto and wide.radius == 0.5


@pytest.mark.parametrize("kwargs, words", [
    ({"duration": 1e9}, "at most"), ({"rate": 0.0}, "rate"), ({"radius": 1.5}, "radius"),
    ({"lag": -1.0}, "lag"), ({"mode": "torque"}, "mode"), ({"seed": -1}, "seed"),
    ({"params": {"nope": 1}}, "nope"),
])
def test_plan_refuses_bad_options(youbot, kwargs, words):
    from dhkit.errors import DHKitError
    from dhkit.reports.tracking import plan_tracking

    with pytest.raises(DHKitError, match=words):
        plan_tracking(youbot, "circle", **{"solver": "dls", "radius": 0.2, **kwargs})


# ---- no quadratic work after the loop, and progress for every phase (issue 15) ----------------------
class InterpBudget:
    """Counts the samples ``np.interp`` evaluates; raises once past ``limit`` (so a quadratic search
    fails fast instead of running for minutes)."""

    def __init__(self, limit: int):
        self.limit, self.used, self._interp = limit, 0, np.interp

    def __call__(self, x, xp, fp, *args, **kwargs):
        self.used += np.size(x)
        if self.used > self.limit:
            raise AssertionError(f"np.interp evaluated more than {self.limit} samples")
        return self._interp(x, xp, fp, *args, **kwargs)


@pytest.mark.parametrize("rate, duration, delay", [(1000.0, 20.0, 0.2613), (1e6, 0.05, 0.0033), (50.0, 6.0, 0.26)])
def test_lag_estimate_work_is_bounded_and_still_a_quarter_tick(monkeypatch, rate, duration, delay):
    """At --rate 1000 --duration 20 the old search shifted 20000 ticks 8000 times (95 s); at 1e6 Hz it
    never ended. Now at most ~1e7 interpolated samples, and the lag is still found to a quarter tick."""
    from dhkit.reports.tracking_measures import LAG_CANDIDATES, LAG_POINTS, LAG_REFINE

    t = np.arange(int(rate * duration)) / rate
    w = 2 * np.pi / max(duration, 1.0)
    desired = np.stack([np.cos(w * t), np.sin(w * t), 0.1 * t], axis=1)
    actual = np.stack([np.cos(w * (t - delay)), np.sin(w * (t - delay)), 0.1 * (t - delay)], axis=1)
    levels = 4
    budget = InterpBudget(3 * LAG_POINTS * (LAG_CANDIDATES + 1 + levels * (LAG_REFINE + 2)))
    monkeypatch.setattr(np, "interp", budget)
    lag, rmse = estimate_lag(t, desired, actual)
    assert lag == pytest.approx(delay, abs=0.25 / rate + 1e-9)
    assert budget.used > 0


def test_the_lag_is_fitted_once_and_every_phase_is_announced(youbot, tmp_path, monkeypatch):
    import dhkit.reports.tracking as tracking

    calls = []
    real = tracking.estimate_lag
    monkeypatch.setattr(tracking, "estimate_lag", lambda *a, **k: calls.append(1) or real(*a, **k))
    phases = []
    result = run_tracking(youbot, "line", solver="dls", rate=20.0, duration=1.0, radius=0.2, phase=phases.append)
    assert phases == ["closest reachable points", "lag"]
    write_report(result, tmp_path, phase=phases.append)
    assert phases[2:] == ["tracking.csv", "plots", "report.html"]
    result.summary(), result.lag, result.summary()
    assert len(calls) == 1
