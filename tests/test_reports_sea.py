"""The sea report's output: the PSD integrates to the variance, efficiencies are n/a where they mean nothing,
a robot without a hook gets no hook columns, durations are bounded, a calm sea leaks no warning, and MuJoCo
writes no log file into the current folder."""

from __future__ import annotations

import json
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dhkit.reports.sea import AXES, EFFICIENCY_FLOOR, SeaRun, efficiency, efficiency_text
from dhkit.reports.spectra import welch_psd
from dhkit_cli.main import app

runner = CliRunner()
ROBOTS = Path(__file__).parent.parent / "robots"


def _sea_like(seed: int, dt: float = 0.05, n: int = 5800) -> np.ndarray:
    """A sum of random wave components of 0.06-0.2 Hz and a little noise [m]: a heave record's shape."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    comps = zip(rng.rayleigh(0.3, 60), rng.uniform(0.06, 0.2, 60), rng.uniform(0, 2 * np.pi, 60))
    return sum(a * np.cos(2 * np.pi * f * t + p) for a, f, p in comps) + 0.01 * rng.normal(size=n)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_psd_integrates_to_the_variance(seed):
    x = _sea_like(seed)
    f, p = welch_psd(x, 0.05, segment=1450)  # the sea report's segment for a 290 s record
    assert p.sum() * (f[1] - f[0]) == pytest.approx(x.var(), rel=0.04)  # Parseval, within a few %
    white = np.random.default_rng(seed).normal(0, 0.2, 4000)  # white noise: flat at var / (fs / 2)
    f, p = welch_psd(white, 0.05)
    assert p.sum() * (f[1] - f[0]) == pytest.approx(0.04, rel=0.05)
    assert np.median(p[1:-1]) == pytest.approx(0.04 / 10.0, rel=0.15)  # [m^2/Hz], fs/2 = 10 Hz
    f, p = welch_psd(x, 0.05, segment=1450)
    assert 0.06 <= f[np.argmax(p)] <= 0.2


def test_the_psd_agrees_with_scipys_welch():
    signal = pytest.importorskip("scipy.signal")
    x = _sea_like(4)
    f, p = welch_psd(x, 0.05, segment=1200)
    fs, ps = signal.welch(x, fs=20.0, nperseg=1200)
    assert np.allclose(f, fs) and np.allclose(p, ps, rtol=1e-9, atol=1e-15)


def _run(name: str, tip_std, hook_std: float = 0.0) -> SeaRun:
    t = np.arange(400) * 0.05
    wave = np.sin(2 * np.pi * 0.11 * t) * np.sqrt(2)  # std 1
    tip = np.column_stack([s * wave for s in tip_std])
    hook = np.column_stack([tip[:, 0], tip[:, 1], hook_std * wave])
    z = np.zeros(t.size)
    return SeaRun(name, t, tip, hook, np.zeros((t.size, 6)), z, z, np.zeros((t.size, 2)), np.zeros((t.size, 4)),
                  0.0, 0, 0)


def test_efficiency_is_na_for_the_off_run_and_below_the_floor():
    off = _run("off", [0.3, 0.5 * EFFICIENCY_FLOOR, 1.0], hook_std=0.0)
    on = _run("tip", [0.03, 0.02, 0.1], hook_std=0.0)
    assert efficiency(off, off) == dict.fromkeys(AXES)
    eff = efficiency(on, off)
    assert eff["tip_x"] == pytest.approx(0.9) and eff["tip_z"] == pytest.approx(0.9)
    assert eff["tip_y"] is None and eff["hook_z"] is None  # the off run barely moves there: a ratio means nothing
    assert efficiency_text(None) == "n/a" and efficiency_text(0.873) == "87.3 %"
    assert set(efficiency(on, off, AXES[:3])) == set(AXES[:3])


@pytest.mark.slow
def test_calm_sea_on_a_robot_without_hook(tmp_path, monkeypatch):
    text = (ROBOTS / "knuckle.xml").read_text()
    hookless = tmp_path / "knuckle_nohook.xml"
    hookless.write_text(re.sub(r"<end_effector.*?</end_effector>", "", text, flags=re.S))
    monkeypatch.chdir(tmp_path)  # MuJoCo would write MUJOCO_LOG.TXT here
    from dhkit_cli.common import err_console

    monkeypatch.setattr(err_console, "_force_terminal", True)  # the progress bar shows on a terminal only
    out = tmp_path / "sea"
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # matplotlib's "identical low and high ylims"
        warnings.simplefilter("error", RuntimeWarning)
        res = runner.invoke(app, ["sea-report", "--robot", str(hookless), "--hs", "0", "--duration", "11",
                                  "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "compensation tip+winch" in res.stderr and "11/11 s simulated" in res.stderr  # the bar, on stderr
    assert "simulated" not in res.stdout
    header = next(line for line in res.stdout.splitlines() if "compensation" in line)
    assert "hook_z" not in header and "swing" not in header and "eff tip_z" in header
    rows = [line.split() for line in res.stdout.splitlines() if line.split()[:1] in (["off"], ["tip"])]
    assert rows and all(r[1:4] == ["n/a"] * 3 for r in rows)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["axes"] == ["tip_x", "tip_y", "tip_z"] and summary["hook"] is False
    for run in summary["runs"]:
        assert run["efficiency"] == {"tip_x": None, "tip_y": None, "tip_z": None}
        assert run["swing_max_deg"] is None and set(run["std"]) == set(summary["axes"])
    assert (out / "sea.png").stat().st_size > 0 and "n/a" in (out / "report.html").read_text()
    assert "hook_z" not in (out / "report.html").read_text()
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_durations_are_bounded(tmp_path):
    for value in ("1e9", "3601", "10", "nan"):
        res = runner.invoke(app, ["sea-report", "--robot", "knuckle", "--duration", value,
                                  "--out", str(tmp_path / "s")])
        assert res.exit_code == 1
        assert "--duration must be more than 10 s (the settling time) and at most 3600 s per run" in res.output
    assert not (tmp_path / "s").exists()


def test_mujoco_warnings_go_to_logging_not_to_a_file(tmp_path, monkeypatch, caplog):
    from dhkit.sim.plant import _mujoco

    monkeypatch.chdir(tmp_path)
    mujoco = _mujoco()
    model = mujoco.MjModel.from_xml_string('<mujoco><worldbody><body><joint type="hinge"/><geom size="0.1"/>'
                                           "</body></worldbody></mujoco>")
    data = mujoco.MjData(model)
    data.qvel[:] = np.nan
    with caplog.at_level("WARNING", logger="dhkit.sim.plant"):
        mujoco.mj_step(model, data)
    assert any("MuJoCo: Nan, Inf or huge value in QVEL" in r.getMessage() for r in caplog.records)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("scale", [0.0, 1e-160])
def test_plotting_a_still_or_nearly_still_run_warns_of_nothing(tmp_path, scale):
    from dhkit.reports.sea import _plot

    runs = {m: _run(m, [scale, scale, 0.2], hook_std=scale) for m in ("off", "tip")}
    summary = {"robot": "r", "seed": 1, "axes": list(AXES), "sea": {"hs": 0.0, "tp": 9.0, "heading_deg": 180.0}}
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        warnings.simplefilter("error", RuntimeWarning)
        _plot(tmp_path / "sea.png", summary, runs)
    assert (tmp_path / "sea.png").stat().st_size > 0


def test_a_sea_run_does_not_depend_on_how_busy_the_machine_is(monkeypatch):
    """The solver's budget in a simulated run is its own CPU time: a wall clock that runs a second ahead at
    every read (a machine so busy that every solve hits its deadline at once) gives the same run."""
    import itertools
    import time

    from dhkit.model.robot import load_robot
    from dhkit.reports.sea import run_at_sea
    from dhkit.sea.spectrum import SeaState

    def run():
        return run_at_sea(load_robot("knuckle"), SeaState(2.5, 9.0), compensation="tip+winch", duration=3.0,
                          seed=3, settle=0.0)

    quiet = run()
    real, reads = time.perf_counter, itertools.count()
    monkeypatch.setattr(time, "perf_counter", lambda: real() + next(reads))
    busy = run()
    monkeypatch.undo()
    np.testing.assert_array_equal(busy.theta, quiet.theta)  # the wall clock decided 0.07 rad of it before
    np.testing.assert_array_equal(busy.hook, quiet.hook)
