"""Motion compensation: earth-frame targets, feed-forward, heave by winch, limits, stale MRU."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from dhkit.control.compensation import Compensator
from dhkit.control.controller import Controller
from dhkit.control.mapping import ControlInput
from dhkit.errors import InvalidParameterError
from dhkit.model.dh import pose
from dhkit.model.robot import load_robot
from dhkit.reports.sea import TIMESERIES_COLUMNS, run_at_sea
from dhkit.sea.spectrum import SeaState
from dhkit.sea.vessel import VesselState
from dhkit_cli.main import app


@pytest.fixture(scope="module")
def knuckle():
    return load_robot("knuckle")


def test_earth_target_is_the_same_earth_point_whatever_the_vessel_does(knuckle):
    comp = Compensator(knuckle, "tip")
    vessel = np.array([0.3, -0.2, 1.1, 0.04, -0.03, 0.02])
    comp.update(VesselState(0.0, vessel, np.zeros(6)), now=0.0)
    x = np.array([20.0, 5.0, 10.0])
    x_base = comp.target(x, now=0.0, lead=0.0)
    earth = pose(vessel[:3], vessel[3:]) @ knuckle.mount.placement @ np.append(x_base, 1.0)
    calm = knuckle.mount.placement @ np.append(x, 1.0)
    assert np.allclose(earth, calm)
    # vessel frame: the operator's point as given
    assert np.allclose(Compensator(knuckle, "tip", frame="vessel").target(x, 0.0, 0.0), x)


def test_feed_forward_is_the_derivative_of_the_base_frame_target(knuckle):
    comp = Compensator(knuckle, "tip")
    p, v = np.array([0.1, 0.2, 0.5, 0.02, 0.01, 0.0]), np.array([0.3, -0.1, 0.8, 0.01, -0.02, 0.005])
    comp.update(VesselState(0.0, p, v), now=0.0)
    x = np.array([18.0, 3.0, 9.0])
    x_base = comp.target(x, 0.0, 0.0)
    h = 1e-4
    numeric = (comp.target(x, 0.0, h) - x_base) / h
    assert np.allclose(comp.velocity(np.zeros(3), x_base, 0.0, 0.0), numeric, atol=1e-3)


def test_stale_mru_stops_compensating_and_says_so(knuckle):
    ctrl = Controller(knuckle, "dls")
    comp = Compensator(knuckle, "tip+winch")
    ctrl.set_compensation(comp)
    ctrl.receive_vessel(VesselState(0.0, np.array([0, 0, 1.0, 0, 0, 0]), np.array([0, 0, 0.5, 0, 0, 0])))
    neutral = ControlInput(axes=np.zeros(3))
    first = ctrl.step(neutral, None, 0.05)
    assert comp.status(ctrl._t).state == "active" and "MRU" not in first.reason
    targets, cmd = [], first
    for _ in range(10):  # 0.5 s without a vessel pose
        cmd = ctrl.step(neutral, cmd.q, 0.05)
        targets.append(cmd.target)
    assert comp.status(ctrl._t).state == "stale"
    assert "MRU stale" in cmd.reason and "compensation stopped" in cmd.reason
    # stale: the last pose is held, not extrapolated: the target stops moving
    assert np.allclose(targets[-1], targets[-2])
    assert comp.stale_ticks > 0
    # a fresh pose resumes it
    ctrl.receive_vessel(VesselState(0.5, np.zeros(6), np.zeros(6)))
    assert "MRU" not in ctrl.step(neutral, cmd.q, 0.05).reason


def test_bad_modes_are_refused(knuckle):
    with pytest.raises(InvalidParameterError, match="compensation 'both'"):
        Compensator(knuckle, "both")
    with pytest.raises(InvalidParameterError, match="frame 'ship'"):
        Compensator(knuckle, "tip", frame="ship")


@pytest.mark.slow
def test_under_the_sea_limits_hold_and_compensation_reaches_the_goal(knuckle):
    sea = SeaState(2.5, 9.0)
    off = run_at_sea(knuckle, sea, compensation="off", duration=40.0, seed=21)
    on = run_at_sea(knuckle, sea, compensation="tip+winch", duration=40.0, seed=21)
    assert off.limit_violations == 0 and on.limit_violations == 0
    assert np.all(on.speed_use <= 1.0 + 0.02)  # the plant's joints too (servo overshoot below 2 %)
    hook_eff = 1 - on.hook[:, 2].std() / off.hook[:, 2].std()
    assert hook_eff >= 0.95
    assert off.hook[:, 2].std() > 0.2  # there was something to compensate


@pytest.mark.slow
def test_stronger_sea_saturates_but_never_violates(knuckle):
    run = run_at_sea(knuckle, SeaState(4.0, 7.0, heading=np.pi / 2), compensation="tip+winch", duration=25.0,
                     seed=3)
    assert run.limit_violations == 0
    assert np.all(run.speed_use <= 1.02)


@pytest.mark.slow
def test_mru_dropout_in_a_run_is_counted_stale(knuckle):
    run = run_at_sea(knuckle, SeaState(2.5, 9.0), compensation="tip", duration=16.0, seed=1, mru_dropout=(11.0, 13.0))
    assert run.stale_ticks > 0 and run.limit_violations == 0


@pytest.mark.slow
def test_cli_sea_report_writes_the_documented_keys(tmp_path):
    out = tmp_path / "sea"
    res = CliRunner().invoke(app, ["sea-report", "--robot", "knuckle", "--hs", "1", "--tp", "7", "--duration", "15",
                                   "--seed", "2", "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.output)
    assert json.loads((out / "summary.json").read_text()) == summary
    assert [r["compensation"] for r in summary["runs"]] == ["off", "tip", "tip+winch"]
    for r in summary["runs"]:
        assert set(r["efficiency"]) == {"tip_x", "tip_y", "tip_z", "hook_z"}
        assert 0.0 <= r["saturation"] <= 1.0 and r["limit_violations"] == 0
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[:8] == list(TIMESERIES_COLUMNS[:8])
    assert (out / "sea.png").stat().st_size > 0 and "<table>" in (out / "index.html").read_text()
    bad = CliRunner().invoke(app, ["sea-report", "--robot", "scara", "--duration", "15", "--out", str(out)])
    assert bad.exit_code == 1


def test_vessel_message_round_trip_and_bad_fields():
    from dhkit.errors import ProtocolError
    from dhkit.net import protocol as proto

    dims = proto.Dimensions(n=4, m=1)
    state = VesselState(1.5, np.array([0.1, 0.2, 1.0, 0.05, -0.02, 3.0]), np.arange(6) * 0.1)
    line = proto.encode(proto.vessel_message(state)).rstrip(b"\n")
    msg = proto.parse_line(line, dims)
    assert isinstance(msg, proto.VesselMsg) and np.allclose(msg.pose, state.pose) and msg.t == 1.5
    assert np.allclose(msg.velocity, state.velocity)
    for bad, field in (({"pose": [0] * 5}, "pose"), ({"pose": [0, 0, 0, 2.0, 0, 0]}, "pose[3]"),
                       ({"pose": [0, 0, 500, 0, 0, 0]}, "pose[2]"), ({"pose": [0] * 6, "t": "now"}, "t")):
        with pytest.raises(ProtocolError) as err:
            proto.parse_message({"type": "vessel", **bad}, dims)
        assert err.value.field == field
