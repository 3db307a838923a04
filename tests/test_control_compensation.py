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
    assert (out / "sea.png").stat().st_size > 0 and "<table>" in (out / "report.html").read_text()
    bad = CliRunner().invoke(app, ["sea-report", "--robot", "scara", "--duration", "15", "--out", str(out)])
    assert bad.exit_code == 1


def test_vessel_message_round_trip_and_bad_fields():
    from dhkit.errors import ProtocolError
    from dhkit.net import codec
    from dhkit.net import protocol as proto

    dims = proto.Dimensions(n=4, m=1)
    state = VesselState(1.5, np.array([0.1, 0.2, 1.0, 0.05, -0.02, 3.0]), np.arange(6) * 0.1)
    line = codec.encode(proto.vessel_message(state)).rstrip(b"\n")
    msg = proto.parse_line(line, dims)
    assert isinstance(msg, proto.VesselMsg) and np.allclose(msg.pose, state.pose) and msg.t == 1.5
    assert np.allclose(msg.velocity, state.velocity)
    for bad, field in (({"pose": [0] * 5}, "pose"), ({"pose": [0, 0, 0, 2.0, 0, 0]}, "pose[3]"),
                       ({"pose": [0, 0, 500, 0, 0, 0]}, "pose[2]"), ({"pose": [0] * 6, "t": "now"}, "t")):
        with pytest.raises(ProtocolError) as err:
            proto.parse_message({"type": "vessel", **bad}, dims)
        assert err.value.field == field


@pytest.mark.slow
def test_velocity_mode_at_sea_holds_limits_and_compensates(knuckle):
    """The plant driven in velocity mode (a released stick: only the compensation's feed-forward moves the
    arm), no sockets: every command within position, speed and acceleration limits, the plant's joints
    within their speed limits, and the tip and hook held earth-fixed."""
    sea = SeaState(2.5, 9.0)
    off = run_at_sea(knuckle, sea, compensation="off", duration=25.0, seed=5, mode="velocity")
    on = run_at_sea(knuckle, sea, compensation="tip+winch", duration=25.0, seed=5, mode="velocity")
    assert off.limit_violations == 0 and on.limit_violations == 0
    assert np.all(on.speed_use <= 1.0 + 0.02)
    for axis in range(3):
        assert on.tip[:, axis].std() <= 0.1 * off.tip[:, axis].std()
    assert on.hook[:, 2].std() <= 0.05 * off.hook[:, 2].std()
    assert off.hook[:, 2].std() > 0.2  # there was something to compensate
    assert np.linalg.norm(on.tip[-1] - on.tip[0]) < 0.05  # velocity mode integrates: no drift to speak of


def test_bad_controller_mode_in_a_sea_run_is_refused(knuckle):
    with pytest.raises(InvalidParameterError, match="mode 'fast'"):
        run_at_sea(knuckle, SeaState(1.0, 7.0), compensation="tip", duration=11.0, seed=1, mode="fast")


def _shaper(acceleration=(2.0,), velocity=(1.0,), lower=(-100.0,), upper=(100.0,)):
    from dhkit.control.compensation import LimitShaper

    return LimitShaper(lower, upper, velocity, acceleration)


def test_shaper_keeps_every_command_within_speed_acceleration_and_position_limits():
    from dhkit.control.compensation import ACCEL_SHARE

    rng = np.random.default_rng(4)
    lower, upper = np.array([-1.0, 0.0]), np.array([1.0, 8.0])
    vmax, amax = np.array([0.1, 0.5]), np.array([0.04, 0.25])
    shaper = _shaper(amax, vmax, lower, upper)
    q, v, dt = np.array([0.0, 4.0]), np.zeros(2), 0.05
    for k in range(2000):  # wild wanted positions, some far beyond the limits, every 50 ticks a new one
        if k % 50 == 0:
            wanted = rng.uniform(lower - 1.0, upper + 1.0)
        q_new, v_new = shaper.track(q, wanted + 0.01 * rng.normal(size=2), dt)
        assert np.all(q_new >= lower) and np.all(q_new <= upper)
        assert np.all(np.abs(v_new) <= vmax * (1 + 1e-12))
        assert np.all(np.abs(v_new - v) <= ACCEL_SHARE * amax * dt * (1 + 1e-9))
        q, v = q_new, v_new
    for _ in range(400):  # velocity mode: a wanted speed far beyond the limits, towards a position limit
        q_new, v_new = shaper.follow(q, np.array([5.0, -5.0]), dt)
        assert np.all(q_new >= lower) and np.all(q_new <= upper)
        assert np.all(np.abs(v_new - v) <= ACCEL_SHARE * amax * dt * (1 + 1e-9))
        q, v = q_new, v_new
    assert np.allclose(q, [upper[0], lower[1]], atol=1e-3) and np.allclose(v, 0.0, atol=1e-9)  # braked in time


def test_shaper_follows_what_it_can_exactly_and_stops_on_a_far_target_without_overshoot():
    dt = 0.05
    shaper = _shaper()
    t = np.arange(400) * dt
    wave = 0.3 * np.sin(0.8 * t)  # 0.24 m/s, 0.19 m/s^2: well within the limits
    q = np.array([0.0])
    errors = []
    for k in range(1, t.size):
        q, _ = shaper.track(q, [wave[k]], dt)
        errors.append(abs(q[0] - wave[k]))
    assert max(errors[40:]) < 1e-9 and not shaper.limited  # no lag: the wanted position at the end of each tick
    shaper = _shaper()
    q, path = np.array([0.0]), []
    for _ in range(400):  # 5 m away: full speed, then braking on its curve
        q, qdot = shaper.track(q, [5.0], dt)
        path.append(q[0])
    assert max(path) <= 5.0 + 1e-9 and path[-1] == pytest.approx(5.0, abs=1e-6)
    unbounded = _shaper(acceleration=(np.inf,))  # no acceleration limit: speed only, one tick to any speed
    q, qdot = unbounded.track([0.0], [5.0], dt)
    assert qdot[0] == pytest.approx(1.0)


def test_controller_at_sea_commands_only_what_the_joints_can_do(knuckle):
    """Position mode under a sudden 2 m heave: the commands change speed by at most the acceleration limit
    per tick (without the shaping the arm was told to jump at full speed) and still reach the target."""
    ctrl = Controller(knuckle, "dls")
    comp = Compensator(knuckle, "tip+winch")
    ctrl.set_compensation(comp)
    neutral = ControlInput(axes=np.zeros(3))
    ctrl.receive_vessel(VesselState(0.0, np.zeros(6), np.zeros(6)))
    cmd = ctrl.step(neutral, None, 0.05)
    previous = cmd
    for _ in range(400):
        ctrl.receive_vessel(VesselState(ctrl._t, np.array([0, 0, 2.0, 0, 0, 0]), np.zeros(6)))
        cmd = ctrl.step(neutral, previous.q, 0.05)
        assert np.all(np.abs(cmd.qdot - previous.qdot) <= knuckle.acceleration_limit * 0.05 * (1 + 1e-9))
        assert np.all(np.abs(cmd.qdot) <= knuckle.velocity_limit * (1 + 1e-12))
        assert abs(cmd.qdot_sub[0] - previous.qdot_sub[0]) <= knuckle.end_effector.acceleration_limit[0] * 0.05 * 1.0001
        previous = cmd
    assert np.linalg.norm(cmd.position - cmd.target) < 1e-3  # and it got there: the tip 2 m lower in the base
    assert comp.saturated_ticks > 0


def test_cli_sea_report_refuses_a_bad_mode(tmp_path):
    res = CliRunner().invoke(app, ["sea-report", "--robot", "knuckle", "--mode", "fast", "--duration", "15",
                                   "--out", str(tmp_path / "sea")])
    assert res.exit_code == 1 and "--mode must be position or velocity" in res.output
    assert not (tmp_path / "sea").exists()
