"""Compensation authority (dhkit.control.authority): backs off per axis when the joints cannot follow,
vertical or horizontal first, slowly back up; the compensated target stays between held and earth-fixed."""

import math

import numpy as np
import pytest

from dhkit.control.authority import RATE_SHARE, RECOVER, SHARE, Authority
from dhkit.control.compensation import Compensator, LimitShaper
from dhkit.model.robot import load_robot
from dhkit.sea.vessel import VesselState

DT = 0.05


def drive(auth: Authority, amp_h: float, amp_v: float, seconds: float, period: float = 9.0, t0: float = 0.0):
    """A 2-joint arm whose joint 0 moves the tip horizontally, joint 1 vertically (1 m per rad); the vessel
    asks for displacements ``amp * sin(w t)``. Returns the gains over time."""
    jac = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
    w = 2 * math.pi / period
    out = []
    for i in range(int(seconds / DT)):
        t = t0 + i * DT
        d = (np.array([amp_h, 0, 0]) * math.sin(w * t), np.array([0, 0, amp_v]) * math.sin(w * t))
        r = (np.array([amp_h, 0, 0]) * w * math.cos(w * t), np.array([0, 0, amp_v]) * w * math.cos(w * t))
        out.append(auth.arm(jac, d, r, t))
    return np.array(out)


def test_feasible_motion_is_compensated_in_full():
    auth = Authority([1.0, 1.0], [1.0, 1.0])
    gains = drive(auth, 0.2, 0.2, 40.0)  # 0.14 rad/s, 0.1 rad/s^2: well within the limits
    assert np.all(gains == 1.0)


@pytest.mark.parametrize("priority", ["vertical", "horizontal"])
def test_too_much_motion_backs_off_the_second_axis_first_and_stays_within_the_share(priority):
    # 1.5 m at 9 s: 1.05 rad/s and 0.73 rad/s^2 on joints with 0.5 rad/s, 1 rad/s^2
    auth = Authority([0.5, 0.5], [1.0, 1.0], priority=priority)
    gains = drive(auth, 1.5, 1.5, 40.0)
    k_h, k_v = gains[-1]
    w = 2 * math.pi / 9.0
    demand = 1.5 * w / 0.5  # speed share of full compensation
    first, second = (k_v, k_h) if priority == "vertical" else (k_h, k_v)
    assert SHARE / demand * 0.95 <= first  # as much as the joints can give...
    assert first * demand <= SHARE * 1.1  # ...and no more (the envelope decays 10 % between two peaks)
    assert second == pytest.approx(first)  # here each joint serves one axis: each gets its own joint's share
    # backing off is gradual: a change of gain moves the joints by at most RATE_SHARE of their speed
    move = 1.5 * np.abs(np.sin(w * DT * np.arange(1, len(gains)))) / 0.5
    assert np.all(np.abs(np.diff(gains, axis=0)).max(axis=1) * move <= RATE_SHARE * DT * 1.01)


def test_a_shared_joint_serves_the_priority_axis_first():
    jac = np.array([[1.0], [0.0], [1.0]])  # one joint moves the tip horizontally and vertically
    auth = Authority([0.5], [10.0], priority="vertical")
    w = 2 * math.pi / 9.0
    for i in range(1200):
        t = i * DT
        d = (np.array([0.8, 0, 0]) * math.sin(w * t), np.array([0, 0, 0.8]) * math.sin(w * t))
        r = (np.array([0.8, 0, 0]) * w * math.cos(w * t), np.array([0, 0, 0.8]) * w * math.cos(w * t))
        k_h, k_v = auth.arm(jac, d, r, t)
    assert k_v == 1.0 and k_h < 0.2  # the pseudo-inverse splits the joint's motion; vertical keeps it


def test_gains_recover_slowly_once_the_sea_calms():
    auth = Authority([0.5, 0.5], [1.0, 1.0])
    low = drive(auth, 3.0, 3.0, 30.0)[-1]
    calm = drive(auth, 0.01, 0.01, 10.0, t0=30.0)
    rise = calm[-1] - low
    assert np.all(rise <= RECOVER * 10.0 + 1e-6)  # never faster than RECOVER per second


def test_winch_gain_backs_off_beyond_its_limits():
    auth = Authority([1.0], [1.0], winch=(1.0, 1.0))
    w = 2 * math.pi / 9.0
    for i in range(800):
        k = auth.winch(3.0 * math.sin(w * i * DT), i * DT)  # 2.1 m/s: twice the winch's speed
    assert 0.2 < k < SHARE / (3.0 * w) * 1.2  # within the share, less the envelope's decay between peaks


def test_compensated_target_lies_between_held_and_earth_fixed():
    crane = load_robot("knuckle")
    comp = Compensator(crane, "tip+winch")
    x = np.array([20.0, 5.0, 15.0])
    comp.authority.k_h, comp.authority.k_v = 0.5, 1.0
    comp.authority._arm_last = (10.0, np.zeros(4), np.zeros(4))  # gains held: no update this tick
    comp.update(VesselState(0.0, np.array([0, 0, 1.0, math.radians(3), 0, 0]), np.zeros(6)), 10.0)
    held = x
    target = comp.target(x, 10.0, 0.0)
    comp.authority.k_h = comp.authority.k_v = 1.0
    full = comp.target(x, 10.0, 0.0)
    # k_v = 1: the vertical part is full; k_h = 0.5: half of the horizontal part
    up = np.array([0, math.sin(math.radians(3)), math.cos(math.radians(3))])  # earth z in the rolled frame
    d = full - held
    assert np.allclose(target - held, 0.5 * (d - (d @ up) * up) + (d @ up) * up, atol=1e-9)


def test_the_guard_gives_up_compensation_the_joints_do_not_follow():
    # the feasibility check is told 10 rad/s and 10 rad/s^2, but the joints really accelerate at 0.3 rad/s^2 (a limit it
    # does not know: a slow valve, a heavier load). Full compensation of 1.5 m at 9 s asks 0.73 rad/s^2:
    # the shaped joints lag the wave and move the tip further than no compensation would.
    jac = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
    w, amp = 2 * math.pi / 9.0, 1.5

    def run(guarded: bool) -> tuple[float, float, float]:
        auth = Authority([10.0, 10.0], [10.0, 10.0])
        joints = LimitShaper([-10, -10], [10, 10], [10.0, 10.0], [0.3, 0.3], share=1.0)
        q, target, left, off = np.zeros(2), None, [], []
        for i in range(int(120.0 / DT)):
            t = i * DT
            d = (np.array([amp, 0, 0]) * math.sin(w * t), np.array([0, 0, amp]) * math.sin(w * t))
            r = (np.array([amp, 0, 0]) * w * math.cos(w * t), np.array([0, 0, amp]) * w * math.cos(w * t))
            miss = None if target is None else target - jac @ q
            error = None if miss is None or not guarded else (miss * [1, 1, 0], miss * [0, 0, 1])
            k_h, k_v = auth.arm(jac, d, r, t, error)
            target = k_h * d[0] + k_v * d[1]
            q, _ = joints.track(q, target[[0, 2]], DT)
            if t >= 60.0:  # the earth-frame motion left: full compensation less what the tip did
                left.append(d[0] + d[1] - jac @ q)
                off.append(d[0] + d[1])
        return float(np.std(left, axis=0).max()), float(np.std(off, axis=0).max()), min(k_h, k_v)

    worse, off, _ = run(guarded=False)
    assert worse > 1.05 * off  # the failure the guard is for: compensation moves the tip more than none
    left, off, k = run(guarded=True)
    assert left < 0.9 * off  # never worse than none, and still some compensation
    assert 0.1 < k < 0.8  # backed off towards what 0.3 of the 0.73 rad/s^2 asked allows


def test_the_swing_check_cuts_all_gains_while_the_compensated_hook_swings_more():
    # a 5 m rope (pendulum period 4.5 s); without compensation the tip moves with a 9 s wave, as commanded
    # it moves less but with a jerk at the pendulum's own period: the shadow hook swings more, all caps fall
    w, w0 = 2 * math.pi / 9.0, math.sqrt(9.81 / 5.0)
    caps = []
    for jerk in (0.0, 0.3):
        auth = Authority([1.0], [1.0], winch=(1.0, 1.0))
        for i in range(int(80.0 / DT)):
            t = i * DT
            off = np.array([0.0, 1.0 * math.sin(w * t), 0.0])
            on = 0.5 * off + np.array([0.0, jerk * math.sin(w0 * t), 0.0])
            auth.hook(on, 5.0, off, 5.0, t)
        caps.append(dict(auth.swing_cap))
    assert caps[0] == {"w": 1.0, "v": 1.0, "h": 1.0}  # half the motion, no jerk: it swings less, nothing cut
    assert all(c < 0.2 for c in caps[1].values())  # swinging more than without compensation: all cut


# Hs 2.5 m / Tp 9 s, heading 150 deg: the docs' headline kind of sea, on a tune seed (0-19, not a report seed).
# Without the authority (arm, winch and hook checks off) the same 120 s run's hook z is 99.3 % (measured).
NO_AUTHORITY_HOOK_Z = 0.993


def test_the_authority_does_not_cut_compensation_the_joints_can_follow():
    # A peak-hold envelope at 60 % of the limits cut the arm's vertical to 0 and the winch after it from
    # in the last half minute of this record (hook z 87.7 %): the joints could follow it (no authority: 99.3 %).
    from dhkit.reports.sea import efficiency, run_at_sea
    from dhkit.sea.spectrum import SeaState

    robot, sea = load_robot("knuckle"), SeaState(2.5, 9.0, heading=math.radians(150.0))
    off = run_at_sea(robot, sea, compensation="off", duration=120.0, seed=3)
    on = run_at_sea(robot, sea, compensation="tip+winch", duration=120.0, seed=3)
    assert efficiency(on, off)["hook_z"] >= NO_AUTHORITY_HOOK_Z - 0.02
    assert on.limit_violations == 0
