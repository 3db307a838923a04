"""The MRU sensor model (dhkit.sea.mru): its statistics against its parameters, and the --mru syntax."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dhkit.model.dh import pose as placement
from dhkit.sea.errors import SeaStateError
from dhkit.sea.mru import MRU, PRESETS, MRUSpec, centre_of_motion, sensor_point


def _stream(spec: MRUSpec, pose_fn, seconds: float, step: float = 0.01):
    """Feed an MRU the true motion ``pose_fn(t) -> (pose (n, 6), vel (n, 6))`` and collect, every ``step``,
    the latest output: ``(times, outputs (m, 6), validity times)``."""
    unit = MRU(spec)
    times, latest, valid = [], [], []
    for now in np.arange(0.0, seconds, step):
        t = unit.sample_times(now)
        p, v = pose_fn(t)
        unit.observe(t, p, v)
        out = unit.output(now)
        if unit.last is not None:
            times.append(now)
            latest.append(unit.last.pose)
            valid.append(unit.last.t)
        for s in out:
            assert s.latency == pytest.approx(now - s.t)
    return np.array(times), np.array(latest), np.array(valid)


def _heave(w: float, amp: float = 1.0):
    def fn(t):
        p, v = np.zeros((t.size, 6)), np.zeros((t.size, 6))
        p[:, 2], v[:, 2] = amp * np.sin(w * t), amp * w * np.cos(w * t)
        return p, v
    return fn


def test_white_noise_has_the_std_it_is_given():
    spec = MRUSpec(heave_noise=0.03, angle_noise=math.radians(0.05), seed=3)
    _, out, _ = _stream(spec, lambda t: (np.zeros((t.size, 6)), np.zeros((t.size, 6))), 20.0)
    std = out.std(axis=0)
    assert std[:3] == pytest.approx([0.03] * 3, rel=0.06)
    assert np.degrees(std[3:]) == pytest.approx([0.05] * 3, rel=0.06)
    # the same seed, the same noise
    _, again, _ = _stream(spec, lambda t: (np.zeros((t.size, 6)), np.zeros((t.size, 6))), 5.0)
    assert np.array_equal(again, out[: again.shape[0]])


def test_latency_is_the_delay_cross_correlation_measures():
    spec = MRUSpec(latency=0.07, rate=100.0)
    rng = np.random.default_rng(0)
    w = rng.uniform(0.5, 6.0, 40)  # a broadband signal, so the correlation peak is sharp
    phase = rng.uniform(0, 2 * np.pi, 40)

    def fn(t):
        p = np.zeros((t.size, 6))
        p[:, 2] = np.cos(np.outer(t, w) + phase).sum(axis=1)
        return p, np.zeros_like(p)

    times, out, valid = _stream(spec, fn, 30.0)
    truth = fn(times)[0][:, 2]
    lags = np.arange(0, 20)
    corr = [np.corrcoef(truth[: truth.size - k], out[k:, 2])[0, 1] for k in lags]
    assert lags[int(np.argmax(corr))] * 0.01 == pytest.approx(0.07, abs=0.0051)
    assert np.all(times - valid >= 0.07 - 1e-9)


def test_heave_gain_and_band_limited_error_and_bias():
    w = 2 * np.pi / 9.0
    _, out, valid = _stream(MRUSpec(heave_gain=0.05), _heave(w), 30.0)
    true = np.sin(w * valid)
    assert np.polyfit(true, out[:, 2], 1)[0] == pytest.approx(1.05, abs=1e-6)
    spec = MRUSpec(heave_error=0.02, angle_error=math.radians(0.02), seed=5)
    t = np.arange(0.0, 3000.0, 0.5)
    err, _ = MRU(spec).deterministic(t, np.zeros((t.size, 6)), np.zeros((t.size, 6)))
    assert err[:, :3].std(axis=0) == pytest.approx([0.02] * 3, rel=0.1)
    assert np.degrees(err[:, 3:].std(axis=0)) == pytest.approx([0.02] * 3, rel=0.1)
    f = np.fft.rfftfreq(t.size, 0.5)
    power = np.abs(np.fft.rfft(err[:, 2])) ** 2
    inside = (f >= 1 / 20.5) & (f <= 1 / 3.9)
    assert power[inside].sum() > 0.99 * power.sum()  # band-limited to the wave band (4-20 s)
    bias, _ = MRU(MRUSpec(heave_bias=0.05, bias_period=60.0)).deterministic(t, np.zeros((t.size, 6)),
                                                                            np.zeros((t.size, 6)))
    assert np.abs(bias[:, 2]).max() == pytest.approx(0.05, rel=1e-3)


@pytest.mark.parametrize("period, corner", [(120.0, 60.0), (60.0, 60.0), (9.0, 60.0), (30.0, 200.0)])
def test_high_pass_heave_loses_long_periods_as_its_filter_says(period, corner):
    w, wc = 2 * np.pi / period, 2 * np.pi / corner
    spec = MRUSpec(heave_period=corner, rate=5.0)
    t = np.arange(0.0, 20 * max(period, corner), 1 / 5.0)
    p, v = _heave(w)(t)
    out, _ = MRU(spec).deterministic(t, p, v)
    late = t > 10 * max(period, corner)  # the filter's start has died away
    amp = np.sqrt(2) * out[late, 2].std()
    expected = abs(-(w**2) / (wc**2 - w**2 + 1j * math.sqrt(2) * wc * w))
    assert amp == pytest.approx(expected, rel=0.02)


def test_lever_arm_kinematics_against_the_rigid_body_formula():
    rng = np.random.default_rng(1)
    lever = np.array([12.0, -4.0, 6.0])
    pose = np.c_[rng.normal(0, 1, (20, 3)), rng.normal(0, 0.1, (20, 3))]
    vel = np.c_[rng.normal(0, 1, (20, 3)), rng.normal(0, 0.05, (20, 3))]
    p, v = sensor_point(pose, vel, lever)
    for i in range(20):
        expected = placement(pose[i, :3], pose[i, 3:]) @ np.append(lever, 1.0)
        assert np.allclose(p[i], expected[:3], atol=1e-12)
        h = 1e-6  # the velocity is the derivative of that position
        ahead = placement(pose[i, :3] + vel[i, :3] * h, pose[i, 3:] + vel[i, 3:] * h) @ np.append(lever, 1.0)
        assert np.allclose(v[i], (ahead[:3] - expected[:3]) / h, atol=1e-4)
    assert np.allclose(centre_of_motion(np.c_[p, pose[:, 3:]], lever), pose, atol=1e-12)


def test_presets_and_key_value_parse_with_one_line_errors():
    assert MRUSpec.parse("perfect") == PRESETS["perfect"]
    mru5 = MRUSpec.parse("mru5")
    assert (mru5.latency, mru5.heave_gain, mru5.heave_error, mru5.heave_noise) == (0.02, 0.05, 0.02, 0.02)
    assert math.degrees(mru5.angle_error) == pytest.approx(0.02)
    assert math.degrees(MRUSpec.parse("mru5plus").angle_error) == pytest.approx(0.01)
    assert math.degrees(MRUSpec.parse("mrue").angle_error) == pytest.approx(0.05)
    spec = MRUSpec.parse("latency=0.05,rate=200,heave_noise=0.02,angle_noise=0.02,heave_gain=0.05,"
                         "heave_error=0.02,angle_error=0.02,heave_bias=0.05,lever=5 -1 2,seed=7")
    assert spec.latency == 0.05 and spec.rate == 200 and spec.lever == (5.0, -1.0, 2.0) and spec.seed == 7
    assert math.degrees(spec.angle_noise) == pytest.approx(0.02)
    assert MRUSpec.parse("mru5,latency=0.05").latency == 0.05
    for bad, says in (("bogus", "not a preset"), ("latency=abc", "not a number"), ("foo=1", "KEY=VALUE"),
                      ("lever=1 2", "needs 3 numbers"), ("rate=0", "out of range"), ("seed=1.5", "integer"),
                      ("heave_period=2", "would filter the waves"), ("angle_noise=10", "valid: 0 to 5 deg")):
        with pytest.raises(SeaStateError, match=says) as info:
            MRUSpec.parse(bad)
        assert "\n" not in str(info.value) and str(info.value).startswith("mru")
