"""The vessel-motion estimator (dhkit.control.estimator) and how the Compensator takes its input from it."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from dhkit.control.compensation import Compensator
from dhkit.control.estimator import WaveEstimator
from dhkit.model.robot import load_robot
from dhkit.sea.mru import MRU, MRUSpec
from dhkit.sea.spectrum import SeaState, wave_components
from dhkit.sea.vessel import VesselMotion, VesselState


@pytest.fixture(scope="module")
def record():
    """A 90 s, 100 Hz record of the vessel's true motion (Hs 2.5 m, Tp 9 s)."""
    motion = VesselMotion(wave_components(SeaState(2.5, 9.0), 7))
    t = np.arange(0.0, 90.0, 0.01)
    out = [motion.at(x) for x in t]
    return t, np.array([o[0] for o in out]), np.array([o[1] for o in out])


def test_estimate_of_a_noisy_wave_record_is_well_below_the_noise(record):
    t, pose, _ = record
    noise = np.array([0.02] * 3 + [math.radians(0.02)] * 3)
    y = pose + np.random.default_rng(2).standard_normal(pose.shape) * noise
    est = WaveEstimator()
    errors = []
    for i in range(t.size):
        est.update(t[i], y[i])
        if t[i] > 40 and i % 5 == 0 and i + 5 < t.size:
            errors.append(est.predict(t[i] + 0.05)[0] - pose[i + 5])  # one 20 Hz tick ahead
    err = np.array(errors).std(axis=0)
    assert np.all(err < 0.4 * noise), (err / noise).round(3)
    assert est.noise == pytest.approx(noise, rel=0.1)  # it measured the sensor's noise itself
    assert est.tuned and np.all((est.omega[2] > 0.4) & (est.omega[2] < 1.2))  # heave at the waves' frequencies


def test_a_known_latency_is_extrapolated_away(knuckle, record):
    t, pose, vel = record
    unit = MRU(MRUSpec(latency=0.05, lever=(5.0, 0.0, 2.0)))
    comp, raw = Compensator(knuckle), Compensator(knuckle, estimator=None)
    err_est, err_raw = [], []
    for i in range(0, t.size - 5, 5):  # a 20 Hz loop receiving every 100 Hz sample that has left the sensor
        now = t[i]
        times = unit.sample_times(now)
        idx = np.rint(times * 100).astype(int)
        unit.observe(times, pose[idx], vel[idx])
        for sample in unit.output(now):
            comp.update(sample, now)
            raw.update(VesselState(sample.t, sample.pose, sample.velocity, lever=sample.lever), now)
        if now > 30:
            err_est.append(comp.vessel_pose(now + 0.05) - pose[i + 5])
            err_raw.append(raw._centre(raw._pose) - pose[i + 5])
    est, stale = np.abs(err_est)[:, 2].std(), np.abs(err_raw)[:, 2].std()
    assert est < 0.05 * stale, (est, stale)  # 100 ms of delay (latency + the tick) gone
    assert np.abs(np.array(err_est)[:, 2]).max() < 2e-3


def test_the_lever_arm_is_taken_off(knuckle):
    comp = Compensator(knuckle, estimator=None)
    com = np.array([0.1, -0.2, 0.8, 0.05, -0.03, 0.2])
    from dhkit.sea.mru import sensor_point

    p, _ = sensor_point(com[None], np.zeros((1, 6)), (10.0, 3.0, 5.0))
    comp.update(VesselState(0.0, np.r_[p[0], com[3:]], np.zeros(6), lever=np.array([10.0, 3.0, 5.0])), 0.0)
    assert np.allclose(comp.vessel_pose(0.0), com, atol=1e-12)


@pytest.fixture(scope="module")
def knuckle():
    return load_robot("knuckle")


def test_cli_mru_options_and_the_summary_mru_block(tmp_path):
    from dhkit_cli.main import app

    runner = CliRunner()
    for bad, says in (("bogus", "not a preset"), ("latency=x", "not a number"), ("nope=1", "KEY=VALUE")):
        res = runner.invoke(app, ["sea-report", "--robot", "knuckle", "--mru", bad, "-o", str(tmp_path / "x")])
        assert res.exit_code == 1 and says in res.output and "Traceback" not in res.output
    from dhkit.reports.sea import sea_report

    sea_report(load_robot("knuckle"), SeaState(2.5, 9.0), duration=12.0, modes=("tip+winch",),
               mru=MRUSpec.parse("mru5,latency=0.05"), out=tmp_path / "s")
    summary = json.loads((tmp_path / "s" / "summary.json").read_text())
    block = summary["mru"]
    assert block["name"] == "mru5 (modified)" and block["latency"] == 0.05 and block["heave_gain"] == 0.05
    assert block["angle_error_deg"] == pytest.approx(0.02) and block["lever"] == [5.0, 0.0, 2.0]
    winch = next(r for r in summary["runs"] if r["compensation"] == "tip+winch")
    assert winch["estimator_error"]["heave_m"] < winch["mru_error"]["heave_m"]
    assert winch["mru_bound_hook_z_m"] > 0.002  # 5 % of the heave and 2 cm in-band error (2 s of statistics)
