"""The controller's stages (dhkit.control.stages): one order, no state across a reset, each guarantee alone."""

from __future__ import annotations

import collections
import re
from pathlib import Path

import numpy as np
import pytest

import dhkit
from dhkit.control import ControlInput, Controller, SimulatedActuators
from dhkit.control.compensation import ACCEL_SHARE, Compensator
from dhkit.control.controller import STAGES
from dhkit.control.shaping import AntiSway, SwingMeasurement
from dhkit.control.stages import Setup
from dhkit.control.stages.keepout import KeepOutStage
from dhkit.control.stages.sea import SeaShapingStage, WinchStage
from dhkit.control.stages.solve import SolveStage, SpeedStage
from dhkit.control.stages.subchain import SubChainStage
from dhkit.control.tick import Tick
from dhkit.sea.vessel import VesselState
from tests.armutil import three_joint

DT = 0.02
ROOT = Path(__file__).resolve().parents[1]
ORDER = ("input", "anti_sway", "sea_target", "solve", "guard", "speed", "sub_chain", "shaping", "sea_shaping",
         "winch", "keep_out")


@pytest.fixture(scope="module")
def knuckle():
    return dhkit.load_robot("knuckle")


@pytest.fixture(scope="module")
def walled():
    return three_joint()


def _setup(robot, **kw) -> Setup:
    from dhkit.control.mapping import Mapping
    from dhkit.solvers.base import make_solver

    m = robot.end_effector.n if robot.end_effector is not None else 0
    return Setup(robot, make_solver("dls", robot), Mapping.for_robot(robot), False, None, (2, 1, 0)[:m], **kw)


def _tick(robot, q_last, **kw) -> Tick:
    q_last = np.asarray(q_last, dtype=float)
    base = dict(source="input", seq=1, t=0.0, dt=DT, mode="position", chain="arm", theta_a=q_last, q_last=q_last)
    return Tick(**{**base, **kw})


# ---- the order ----------------------------------------------------------------------------------------
def test_the_stage_order_is_written_once_and_the_controller_runs_it(knuckle):
    assert STAGES == ORDER
    ctl = Controller(knuckle)
    assert tuple(stage.name for stage in ctl.stages) == ORDER
    # the docs tell the same order (the table of the controller's module docstring and docs/control.md)
    import dhkit.control.controller as module

    for text in (module.__doc__, (ROOT / "docs" / "control.md").read_text()):
        found = [name for name in re.findall(r"``?(\w+)``?", text) if name in ORDER]
        firsts = list(dict.fromkeys(found))
        assert firsts == list(ORDER), firsts


@pytest.mark.parametrize("source", ["step", "hold"])
def test_a_step_and_a_hold_run_every_stage_in_order_and_only_the_commit_books_the_memory(knuckle, source):
    ctl = Controller(knuckle, mode="velocity")
    ctl.set_compensation(Compensator(knuckle, "tip+winch"))
    ctl.receive_vessel(VesselState(0.0, np.array([0.0, 0.0, 0.5, 0.01, 0.0, 0.0]), np.zeros(6)))
    ctl.step(ControlInput(np.array([0.3, 0.0, 0.2])), knuckle.home, DT)
    seen = []
    memory = lambda: (ctl._q.copy(), ctl._q_sub.copy(), ctl.compensation.winch_offset, ctl._seq, ctl._t)  # noqa: E731
    before = memory()
    for stage in ctl.stages:
        run = stage.run

        def spy(tick, run=run, name=stage.name):
            seen.append(name)
            after = memory()
            assert all(np.array_equal(a, b) for a, b in zip(before, after)), f"memory changed before {name}"
            out = run(tick)
            assert isinstance(out, Tick)
            return out

        stage.run = spy
    if source == "step":
        cmd = ctl.step(ControlInput(np.array([0.3, 0.0, 0.2])), knuckle.home, DT)
    else:
        cmd = ctl.hold(knuckle.home, DT)
        assert cmd.hold and cmd.reason == "dead man"
    assert tuple(seen) == ORDER
    assert cmd.seq == 2 and not np.array_equal(memory()[3], before[3])


# ---- no state across a reset ------------------------------------------------------------------------------
SENSOR_INPUTS = {"_pose", "_velocity", "_received", "_valid", "_lever", "estimator",  # the MRU stream
                 "length", "_swing", "_swing_t"}  # the rope and the swing as measured


def _state(obj, seen=None):
    """``obj``'s state as plain values: arrays, numbers, and (recursively) the attributes of objects."""
    seen = set() if seen is None else seen
    if isinstance(obj, np.ndarray):
        return ("array", obj.shape, tuple(np.nan_to_num(obj.ravel(), nan=1e300).tolist()))
    if obj is None or isinstance(obj, (bool, int, float, str, np.floating, np.integer)):
        return obj
    if isinstance(obj, (tuple, list, collections.deque)):
        return tuple(_state(x, seen) for x in obj)
    if isinstance(obj, dict):
        return {k: _state(v, seen) for k, v in obj.items()}
    if id(obj) in seen or not hasattr(obj, "__dict__"):
        return type(obj).__name__
    seen.add(id(obj))
    skip = SENSOR_INPUTS | {"robot", "setup", "_guard", "keepout", "limits"}
    return {k: _state(v, seen) for k, v in vars(obj).items() if k not in skip}


def _stage_states(ctl):
    out = {stage.name: _state(stage) for stage in ctl.stages}
    out["compensation"] = _state(ctl.compensation)
    out["anti_sway"] = _state(ctl.anti_sway)
    out["memory"] = _state({k: getattr(ctl, k) for k in ("_q", "_q_sub", "_winch_q_sub", "_buttons", "_seq", "_t")})
    return out


def _sea_controller(robot, mode):
    ctl = Controller(robot, mode=mode)
    ctl.set_compensation(Compensator(robot, "tip+winch"))
    ctl.set_anti_sway(AntiSway("zv"))
    return ctl


@pytest.mark.parametrize("mode", ["position", "velocity"])
def test_no_stage_keeps_state_across_a_reset(knuckle, mode):
    ctl = _sea_controller(knuckle, mode)
    act = SimulatedActuators(knuckle, q0=knuckle.home, q_sub0=knuckle.end_effector.home.copy())
    rng = np.random.default_rng(3)
    for k in range(60):  # a sea session: waves, sticks, switches, holds, a branch guard and a shaper at work
        t = k * DT
        ctl.receive_vessel(VesselState(t, np.array([0.0, 0.0, 1.5 * np.sin(0.8 * t), 0.03 * np.sin(0.5 * t), 0, 0]),
                                       np.array([0.0, 0.0, 1.2 * np.cos(0.8 * t), 0.015 * np.cos(0.5 * t), 0, 0])))
        ctl.receive_swing(SwingMeasurement(ctl._t, rng.uniform(-0.05, 0.05, 2), np.zeros(2), 10.0))
        if k % 13 == 12:
            cmd = ctl.hold(act.theta, DT, theta_sub_a=act.theta_sub)
        else:
            cmd = ctl.step(ControlInput(rng.uniform(-1, 1, 3), buttons=(k == 30,)), act.theta, DT,
                           theta_sub_a=act.theta_sub)
        act.step(cmd, DT)
    assert ctl.compensation.ticks > 0 and ctl.compensation.winch_offset != 0.0
    used = _stage_states(ctl)
    fresh = _sea_controller(knuckle, mode)
    assert used != _stage_states(fresh)  # the session left state behind: the comparison can fail
    ctl.reset()
    ctl.mode = mode
    assert _stage_states(ctl) == _stage_states(fresh)
    # sync: the stages start afresh as well (the memory is the robot's actual state)
    ctl.step(ControlInput(np.array([0.5, 0.2, 0.1])), act.theta, DT, theta_sub_a=act.theta_sub)
    ctl.sync(act.theta, act.theta_sub)
    fresh.sync(act.theta, act.theta_sub)
    synced, new = _stage_states(ctl), _stage_states(fresh)
    for name in STAGES:
        assert synced[name] == new[name], name
    assert synced["compensation"] == new["compensation"] and synced["anti_sway"] == new["anti_sway"]


# ---- each stage's guarantee alone ---------------------------------------------------------------------------
def test_the_speed_stage_only_shortens_the_step_along_its_straight_line(walled):
    stage, rng = SpeedStage(_setup(walled)), np.random.default_rng(0)
    limit = walled.velocity_limit
    for _ in range(200):
        q_last = rng.uniform(walled.lower, walled.upper)
        wanted = rng.uniform(walled.lower, walled.upper)
        speed = limit * rng.uniform(0.05, 1.0)
        out = stage.run(_tick(walled, q_last, wanted=wanted, speed_limit=speed))
        assert np.all(np.abs(out.qdot) <= speed * (1 + 1e-12))
        assert np.all(out.q >= walled.lower) and np.all(out.q <= walled.upper)
        step, full = out.q - q_last, wanted - q_last
        f = float(step @ full / (full @ full))
        assert 0.0 <= f <= 1.0 + 1e-12 and np.allclose(step, f * full, atol=1e-12)
    # nothing to scale (velocity mode, a hold): unchanged
    tick = _tick(walled, walled.home)
    assert stage.run(tick) is tick


def test_the_solve_stage_answers_within_the_position_limits_and_holds_where_nothing_is_solved(walled):
    stage = SolveStage(_setup(walled))
    far = _tick(walled, walled.home, target=np.array([5.0, 5.0, 5.0]))
    out = stage.run(far)
    assert out.solved and np.all(out.answer >= walled.lower) and np.all(out.answer <= walled.upper)
    held = stage.run(_tick(walled, walled.home, source="hold", hold=True, reason="dead man"))
    assert not held.solved and held.hold and np.array_equal(held.q, walled.home) and not held.qdot.any()
    released = stage.run(_tick(walled, walled.home, mode="velocity", xdot=np.zeros(3), rate=np.zeros(3)))
    assert released.reason == "stick released" and not released.solved and not released.qdot.any()


def test_the_keep_out_stage_cuts_a_step_through_a_zone_on_its_straight_line_and_says_so(walled):
    stage = KeepOutStage(_setup(walled))
    q0 = np.radians([0.0, 60.0, -90.0])
    through = np.radians([0.0, 10.0, -10.0])  # folded up to stretched out: the tool crosses the wall at x = 0.75
    assert walled.keepout.segment_hit(q0, through) is not None
    out = stage.run(_tick(walled, q0, q=through, qdot=(through - q0) / DT))
    assert out.keepout == "wall" and out.event == "keepout_stop" and "wall" in out.reason
    assert walled.keepout.hits(out.q) == () and walled.keepout.segment_hit(q0, out.q) is None
    step, full = out.q - q0, through - q0
    f = float(step @ full / (full @ full))
    assert 0.0 <= f < 1.0 and np.allclose(step, f * full, atol=1e-12)
    assert np.allclose(out.qdot, step / DT)
    # the next tick starts where this one left, and steps back out: clear, announced once
    back = stage.run(_tick(walled, out.q, seq=2, q=q0, qdot=(q0 - out.q) / DT))
    assert back.keepout is None and back.event == "keepout_clear" and np.array_equal(back.q, q0)
    stage.reset()
    assert stage.sent is None and stage.zone is None and stage.pending is None


def test_the_sea_shaping_stage_keeps_the_arm_within_its_acceleration_limits(knuckle):
    setup = _setup(knuckle, compensation=Compensator(knuckle, "tip"))
    stage = SeaShapingStage(setup)
    amax = ACCEL_SHARE * knuckle.acceleration_limit
    vmax = knuckle.velocity_limit
    q, v = knuckle.home.copy(), np.zeros(knuckle.n)
    far = np.clip(knuckle.home + 0.8, knuckle.lower, knuckle.upper)
    for seq in range(1, 80):
        out = stage.run(_tick(knuckle, q, seq=seq, q=far, qdot=(far - q) / DT, wanted=far, speed_limit=vmax))
        assert np.all(np.abs(out.qdot) <= vmax * (1 + 1e-9))
        assert np.all(np.abs(out.qdot - v) <= amax * DT * (1 + 1e-9) + 1e-12)
        assert out.shaped_fresh == (seq > 1)
        q, v = out.q, out.qdot
    assert v.any()
    # a hold is not shaped (the dead man stops at once), and the next command starts again from rest
    held = _tick(knuckle, q, seq=80, source="hold", hold=True, q=q.copy(), qdot=np.zeros(knuckle.n))
    assert stage.run(held) is held
    nxt = stage.run(_tick(knuckle, q, seq=81, q=far, qdot=(far - q) / DT, wanted=far, speed_limit=vmax))
    assert not nxt.shaped_fresh and np.all(np.abs(nxt.qdot) <= amax * DT * (1 + 1e-9))


def test_the_winch_stage_keeps_the_rope_within_its_limits_and_books_the_offset_in_the_tick(knuckle):
    comp = Compensator(knuckle, "tip+winch")
    setup = _setup(knuckle, compensation=comp)
    stage = WinchStage(setup)
    sub = knuckle.end_effector
    amax, vmax = ACCEL_SHARE * sub.acceleration_limit[0], sub.velocity_limit[0]
    rope, rate, last = sub.home.copy(), 0.0, None
    comp.update(VesselState(0.0, np.zeros(6), np.zeros(6)), 0.0)
    comp.target(np.asarray(setup.mapping.x_w), 0.0, DT)  # the operator's earth goal
    for seq in range(1, 60):
        heave = 2.0 * np.sin(0.9 * seq * DT)
        comp.update(VesselState(seq * DT, np.array([0, 0, heave, 0, 0, 0]), np.zeros(6)), seq * DT)
        tick = _tick(knuckle, knuckle.home, seq=seq, t=seq * DT, q=knuckle.home, qdot=np.zeros(knuckle.n),
                     q_sub=sub.home.copy(), qdot_sub=np.zeros(sub.n), sub_actual=rope, winch_q_sub=last,
                     shaped_fresh=seq > 1, winch_offset=comp.winch_offset)
        out = stage.run(tick)
        assert sub.lower[0] <= out.q_sub[0] <= sub.upper[0]
        assert abs(out.qdot_sub[0]) <= vmax * (1 + 1e-9)
        if seq > 1:
            assert abs(out.qdot_sub[0] - rate) <= amax * DT * (1 + 1e-9) + 1e-12
        assert out.winch_offset == pytest.approx(out.q_sub[0] - sub.home[0])
        assert comp.winch_offset == 0.0  # the stage books the offset in the tick; only the commit writes it
        rope, rate, last = out.q_sub, out.qdot_sub[0], out.winch_q_sub
    assert comp.ticks == 59 and abs(last[0] - sub.home[0]) > 1e-3


def test_the_sub_chain_stage_moves_within_its_limits_and_a_hold_keeps_the_last_command(knuckle):
    stage, sub = SubChainStage(_setup(knuckle)), knuckle.end_effector
    last = sub.home.copy()
    s = ControlInput(np.array([0.0, 0.0, 1.0]))
    for _ in range(50):
        out = stage.run(_tick(knuckle, knuckle.home, s=s, chain="end_effector", q_sub_last=last, sub_operator=last))
        assert np.all(np.abs(out.q_sub - last) <= sub.velocity_limit * DT * (1 + 1e-12))
        assert np.all(out.q_sub >= sub.lower) and np.all(out.q_sub <= sub.upper)
        last = out.q_sub_operator
    held = stage.run(_tick(knuckle, knuckle.home, source="hold", q_sub_last=last))
    assert np.array_equal(held.q_sub, last) and not held.qdot_sub.any()


def test_at_sea_a_hold_keeps_the_winch_where_its_last_compensated_command_left_it(knuckle):
    """tip+winch on a heaving vessel, then the dead man: the hold is the last rope that left (the compensated
    one), never a jump back to the operator's rope by the whole compensation offset (2.3 cm in one tick where
    the winch's limit allows 2 cm, before)."""
    ctl = Controller(knuckle, mode="position")
    ctl.set_compensation(Compensator(knuckle, "tip+winch"))
    plant = SimulatedActuators(knuckle)
    sub = knuckle.end_effector
    last = None
    for k in range(150):
        t = k * DT
        # 1.5 m: more than the arm's vertical takes (0.8 m it takes in full), so the winch pays out
        heave, rate = 1.5 * np.sin(2 * np.pi * t / 8.0), 1.5 * 2 * np.pi / 8.0 * np.cos(2 * np.pi * t / 8.0)
        ctl.receive_vessel(VesselState(t, np.array([0.0, 0.0, heave, 0.0, 0.0, 0.0]),
                                       np.array([0.0, 0.0, rate, 0.0, 0.0, 0.0])))
        last = ctl.step(ControlInput(np.zeros(3)), plant.theta, DT, theta_sub_a=plant.theta_sub)
        plant.step(last, DT)
    # the winch is compensating by more than one tick of its speed: the case at stake (a jump back would show)
    assert abs(ctl.compensation.winch_offset) > sub.velocity_limit[0] * DT
    held = ctl.hold(plant.theta, DT, theta_sub_a=plant.theta_sub)
    assert held.hold
    assert np.array_equal(held.q_sub, last.q_sub) and not held.qdot_sub.any()
    again = ctl.hold(plant.theta, DT, theta_sub_a=plant.theta_sub)  # and it holds
    assert np.array_equal(again.q_sub, last.q_sub)
    assert np.all(np.abs(held.q_sub - last.q_sub) <= sub.velocity_limit * DT)
