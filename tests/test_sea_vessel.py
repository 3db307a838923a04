"""Sea states, JONSWAP records, RAO tables and MRU logs: statistics, provenance and clear errors."""

import math
from importlib import resources

import numpy as np
import pytest

from dhkit.sea.errors import SeaStateError
from dhkit.sea.spectrum import SeaState, jonswap, wave_components
from dhkit.sea.vessel import (
    DOFS,
    VesselMotion,
    bem_rao,
    box_hull_rao,
    parse_mru_log,
    parse_rao_csv,
    rao_to_csv,
)


def test_jonswap_holds_hs_squared_over_16():
    for gamma in (1.0, 3.3, 7.0):
        sea = SeaState(2.5, 9.0, gamma=gamma)
        w = np.linspace(0.01, 8.0, 40000)
        m0 = np.trapezoid(jonswap(w, sea), w)
        assert 4 * math.sqrt(m0) == pytest.approx(2.5, rel=0.02)


def test_same_seed_same_record_other_seed_other_record():
    sea = SeaState(2.5, 9.0)
    a, b, c = wave_components(sea, 1), wave_components(sea, 1), wave_components(sea, 2)
    t = np.linspace(0, 100, 501)
    assert np.array_equal(a.elevation(t), b.elevation(t))
    assert not np.allclose(a.elevation(t), c.elevation(t))


@pytest.mark.slow
@pytest.mark.parametrize("hs, tp, heading", [(2.5, 9.0, 150.0), (4.0, 11.0, 90.0)])
def test_long_heave_record_matches_the_rao_prediction_and_peaks_near_tp(hs, tp, heading):
    sea = SeaState(hs, tp, heading=math.radians(heading))
    motion = VesselMotion(wave_components(sea, seed=7))
    dt = 0.5
    t = np.arange(0.0, 3 * 3600.0, dt)
    heave = np.array([motion.at(ti)[0][2] for ti in t])
    predicted = motion.predicted_std()[2]
    assert 4 * heave.std() == pytest.approx(4 * predicted, rel=0.05)
    eta = motion.waves.elevation(t)
    assert 4 * eta.std() == pytest.approx(hs, rel=0.05)

    def peak_period(x):  # Welch-style averaged periodogram
        seg = 2048
        chunks = x[: (x.size // seg) * seg].reshape(-1, seg) * np.hanning(seg)
        power = (np.abs(np.fft.rfft(chunks, axis=1)) ** 2).mean(axis=0)
        f = np.fft.rfftfreq(seg, dt)
        return 1 / f[1 + np.argmax(power[1:])]

    assert peak_period(eta) == pytest.approx(tp, rel=0.12)
    assert peak_period(heave) == pytest.approx(tp, rel=0.12)


def test_velocity_and_acceleration_are_the_derivatives_of_the_pose():
    motion = VesselMotion(wave_components(SeaState(2.5, 9.0), seed=3))
    h = 1e-4
    p0, v0, a0 = motion.at(50.0)
    p1, v1, _ = motion.at(50.0 + h)
    assert np.allclose((p1 - p0) / h, v0, atol=1e-3)
    assert np.allclose((v1 - v0) / h, a0, atol=1e-3)


@pytest.mark.parametrize("which", ["shipped BEM", "box stand-in"])
def test_shipped_rao_table_and_the_box_alternative(which):
    text = (resources.files("dhkit.sea") / "rao_bem_90m.csv").read_text()
    assert text.startswith("# Capytaine 3.0.0 linear potential-flow BEM (dhkit rao")  # its source, in the header
    table = bem_rao() if which == "shipped BEM" else box_hull_rao()
    assert "90 m x 20 m x 6.5 m" in table.source
    assert parse_rao_csv(rao_to_csv(box_hull_rao()), "box.csv").source == box_hull_rao().source
    # long waves: the hull follows the surface (heave RAO 1), short waves: nothing moves it
    long_, short = table.at([2 * np.pi / 25.0, 2 * np.pi / 3.0], math.radians(180.0))
    assert abs(long_[2]) == pytest.approx(1.0, abs=0.15) and abs(short[2]) < 0.05
    # beam seas roll, head seas do not; mirrored headings flip sway, roll and yaw
    beam = table.at([2 * np.pi / 11.0], math.radians(90.0))[0]
    head = table.at([2 * np.pi / 11.0], math.radians(180.0))[0]
    assert abs(beam[3]) > 10 * abs(head[3]) + 1e-6
    mirrored = table.at([2 * np.pi / 11.0], math.radians(-90.0))[0]
    assert np.allclose(mirrored, beam * np.array([1, -1, 1, -1, 1, -1]))


def test_user_rao_csv_round_trips_and_bad_ones_name_line_and_field():
    table = parse_rao_csv(rao_to_csv(box_hull_rao(headings_deg=[0, 90, 180], periods=[20, 10, 5])), "mine.csv")
    assert table.rao.shape == (3, 3, 6)
    header = "heading_deg,period_s," + ",".join(f"{d}_amp,{d}_phase" for d in DOFS)
    good = "0,10," + ",".join(["0.5,0"] * 6)
    with pytest.raises(SeaStateError, match=r"^r\.csv:3: heave_amp: 'x' is not a number"):
        parse_rao_csv(f"{header}\n{good}\n0,5,0,0,0,0,x,0,0,0,0,0,0,0\n", "r.csv")
    with pytest.raises(SeaStateError, match=r"r\.csv:1: yaw_phase: missing column"):
        parse_rao_csv(header.rsplit(",", 1)[0] + "\n", "r.csv")
    with pytest.raises(SeaStateError, match=r"r\.csv:2: heading_deg: 200 is outside"):
        parse_rao_csv(f"{header}\n200,10," + ",".join(["0.5,0"] * 6) + "\n", "r.csv")
    with pytest.raises(SeaStateError, match=r"r\.csv:3: period_s: .*appears twice"):
        parse_rao_csv(f"{header}\n{good}\n{good}\n", "r.csv")


def test_mru_log_replays_in_si_and_bad_logs_are_refused():
    text = "t,surge,sway,heave,roll,pitch,yaw\n0,0,0,0,0,0,0\n1,0,0,1,2,0,0\n2,0,0,0,0,0,0\n"
    log = parse_mru_log(text, "mru.csv")
    pose, vel, _ = log.at(0.5)
    assert pose[2] == pytest.approx(0.5) and pose[3] == pytest.approx(math.radians(1.0))
    assert vel[2] == pytest.approx(0.5)
    pose, vel, _ = log.at(10.0)  # after the log: held, at rest, never extrapolated
    assert np.allclose(pose, 0) and np.allclose(vel, 0)
    with pytest.raises(SeaStateError, match=r"^mru\.csv:3: t: time 0 s does not increase"):
        parse_mru_log("t,surge,sway,heave,roll,pitch,yaw\n0,0,0,0,0,0,0\n0,0,0,0,0,0,0\n", "mru.csv")
    with pytest.raises(SeaStateError, match=r"mru\.csv:2: heave: 'nan' is not a finite number"):
        parse_mru_log("t,surge,sway,heave,roll,pitch,yaw\n0,0,0,nan,0,0,0\n", "mru.csv")


@pytest.mark.parametrize("text, field", [
    ("hs=2.5", "sea"), ("hs=-1,tp=9", "hs"), ("hs=2.5,tp=x", "tp"), ("hs=2.5,tp=9,wind=3", "sea"),
    ("hs=12,tp=5", "hs"), ("hs=2,tp=9,gamma=0.5", "gamma"),
])
def test_bad_sea_states_name_the_field(text, field):
    with pytest.raises(SeaStateError) as err:
        SeaState.parse(text)
    assert err.value.field == field


def test_sea_state_parse():
    sea = SeaState.parse("hs=2.5, tp=9, heading=90")
    assert (sea.hs, sea.tp, sea.gamma) == (2.5, 9.0, 3.3) and sea.heading == pytest.approx(math.pi / 2)
