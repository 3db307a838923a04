"""Short-crested seas: the cos-2s directional spreading of the components (dhkit/sea/spectrum.py)."""

import math

import numpy as np
import pytest

from dhkit.sea.errors import SeaStateError
from dhkit.sea.spectrum import SeaState, spreading_angles, wave_components
from dhkit.sea.vessel import VesselMotion, bem_rao, box_hull_rao

HEAD = math.radians(150.0)


def circular_stats(angles, mean):
    """Mean direction [rad] and mean resultant length of ``angles`` (unweighted)."""
    z = np.exp(1j * (np.asarray(angles) - mean)).mean()
    return mean + np.angle(z), abs(z)


@pytest.mark.parametrize("s", [1.0, 4.0, 15.0])
def test_directions_follow_cos_2s(s):
    waves = wave_components(SeaState(2.5, 9.0, heading=HEAD, spreading=s), seed=11, n=4000)
    mean, r = circular_stats(waves.direction, HEAD)
    assert math.remainder(mean - HEAD, 2 * math.pi) == pytest.approx(0.0, abs=0.05)
    # cos-2s: E[cos(theta - theta_0)] = s / (s + 1); circular spread sqrt(2 (1 - R)) = sqrt(2 / (s + 1))
    assert r == pytest.approx(s / (s + 1), abs=0.02)
    assert math.sqrt(2 * (1 - r)) == pytest.approx(math.sqrt(2 / (s + 1)), rel=0.08)


def test_angles_match_the_density_and_the_quantiles():
    s = 4.0
    u = (np.arange(20000) + 0.5) / 20000
    theta = spreading_angles(s, u)
    assert np.all(np.diff(theta) > 0) and theta[0] > -math.pi and theta[-1] < math.pi
    hist, edges = np.histogram(theta, bins=36, range=(-math.pi, math.pi), density=True)
    mid = 0.5 * (edges[1:] + edges[:-1])
    c = 2 ** (2 * s - 1) * math.gamma(s + 1) ** 2 / (math.pi * math.gamma(2 * s + 1))
    np.testing.assert_allclose(hist, c * np.cos(mid / 2) ** (2 * s), atol=0.01)


def test_spreading_keeps_the_variance_and_the_frequencies():
    long = wave_components(SeaState(2.5, 9.0), seed=3)
    short = wave_components(SeaState(2.5, 9.0, spreading=4), seed=3)
    np.testing.assert_array_equal(long.omega, short.omega)
    np.testing.assert_array_equal(long.amplitude, short.amplitude)
    np.testing.assert_array_equal(long.phase, short.phase)  # the same record at the centre of motion
    assert long.direction is None and short.direction is not None
    assert np.sum(short.amplitude**2) / 2 == pytest.approx(2.5**2 / 16, rel=0.03)


def test_large_s_is_long_crested():
    assert SeaState(2.5, 9.0, spreading=math.inf).spreading is None  # infinity is long-crested exactly
    table, t = bem_rao(), np.linspace(0, 60, 61)

    def poses(spreading):
        sea = SeaState(2.5, 9.0, heading=HEAD, spreading=spreading)
        motion = VesselMotion(wave_components(sea, seed=5, n=2000), table)
        return np.array([motion.at(x)[0] for x in t])

    long = poses(None)
    errors = [np.abs(poses(s) - long).max(axis=0) / np.abs(long).max(axis=0) for s in (10.0, 100.0, 1000.0)]
    assert np.all(errors[1] < errors[0]) and np.all(errors[2] < errors[1])  # ~ 1/sqrt(s), the spread
    assert np.all(errors[2] < 0.15)


def test_short_crested_motion_matches_its_prediction_and_rolls_in_head_seas():
    table = box_hull_rao()
    sea = SeaState(2.5, 9.0, heading=math.pi, spreading=4)
    motion = VesselMotion(wave_components(sea, seed=2, n=800), table)
    t = np.arange(0, 3600, 1.7)  # 1.7 s: not a multiple of any period that matters
    poses = np.array([motion.at(x)[0] for x in t])
    predicted = motion.predicted_std()
    np.testing.assert_allclose(poses.std(axis=0)[2:5], predicted[2:5], rtol=0.2)
    assert predicted[3] > 0.1 * predicted[4]  # spread waves roll a vessel heading into them; long-crested ones don't
    assert VesselMotion(wave_components(SeaState(2.5, 9.0, heading=math.pi), 2), table).predicted_std()[3] < 1e-9


def test_same_seed_same_directions_and_rao_at_directions():
    sea = SeaState(2.5, 9.0, spreading=4)
    a, b = wave_components(sea, 8), wave_components(sea, 8)
    np.testing.assert_array_equal(a.direction, b.direction)
    table = bem_rao()
    w = np.linspace(0.3, 1.5, 7)
    for heading in (0.0, 1.0, math.pi, -2.0, 4.0):
        np.testing.assert_allclose(table.at_directions(w, np.full(7, heading)), table.at(w, heading), atol=1e-12)


def test_parse_and_bad_spreading():
    sea = SeaState.parse("hs=2.5,tp=9,spread=4")
    assert sea.spreading == 4.0
    assert SeaState.parse("hs=2.5,tp=9").spreading is None
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(SeaStateError, match="spreading"):
            SeaState(2.5, 9.0, spreading=bad)


def test_surface_at_origin_is_the_record():
    waves = wave_components(SeaState(2.5, 9.0, spreading=4), seed=4)
    for t in (0.0, 3.7, 100.0):
        assert waves.surface(t, 0.0, 0.0) == pytest.approx(waves.elevation(t))
    grid = waves.surface(2.0, *np.meshgrid(np.linspace(-50, 50, 5), np.linspace(-20, 20, 3)))
    assert grid.shape == (3, 5)
