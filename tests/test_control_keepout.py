"""The controller's keep-out stage: stops at the boundary, says which zone, lets a robot inside back out."""

from __future__ import annotations

import time

import numpy as np
import pytest

import dhkit
from dhkit.control import ControlInput, Controller, SimulatedActuators
from dhkit.control.keepout import KeepOutGuard
from dhkit.model.robot import robot_from_string
from dhkit.solvers.base import make_solver
from tests.armutil import three_joint

DT = 0.02



@pytest.fixture(scope="module")
def walled():
    return three_joint()


def _solver(robot, name="dls"):
    """The solver with its budget on this thread's CPU time, not the wall clock: on a busy machine the wall
    clock runs on while other processes have the CPU and cuts the solves short, and the keep-out stage then
    sees other answers (a push into the wall announced its stop ~29 times instead of once)."""
    solver = make_solver(name, robot)
    solver.clock = time.thread_time
    return solver


def _drive(robot, axes, steps, *, mode="position", q0=None, solver="dls", controller=None):
    """Run ``steps`` ticks of constant input on simulated actuators; every command and event."""
    ctl = controller or Controller(robot, _solver(robot, solver), mode=mode)
    act = SimulatedActuators(robot, q0=robot.home if q0 is None else q0)
    cmds, prev = [], None
    for _ in range(steps):
        cmd = ctl.step(ControlInput(np.asarray(axes, dtype=float)), act.theta, DT)
        cmds.append(cmd)
        act.step(cmd, DT)
        prev = cmd
    return ctl, act, cmds, prev


def _check_clear(robot, cmds, start):
    """No command inside a zone, no step through one (with the margin the controller keeps)."""
    ko = robot.keepout
    q_prev = start
    for cmd in cmds:
        assert ko.hits(cmd.q) == (), cmd
        assert ko.segment_hit(q_prev, cmd.q) is None, cmd
        q_prev = np.array(cmd.q)


@pytest.mark.parametrize("mode", ["position", "velocity"])
def test_a_push_into_the_wall_stops_at_its_boundary_and_says_which(walled, mode):
    # folded up, then the stick pushes the tool out along +x, into the wall at x = 0.75
    q0 = np.radians([0.0, 60.0, -90.0])
    ctl, act, cmds, last = _drive(walled, [1.0, 0.0, -0.3], 150, mode=mode, q0=q0)
    _check_clear(walled, cmds, q0)
    stopped = [c for c in cmds if c.keepout]
    assert stopped and all(c.keepout == "wall" for c in stopped)
    events = [(c.event, c.event_message) for c in cmds if c.event and c.event.startswith("keepout")]
    assert events[0][0] == "keepout_stop" and "'wall'" in events[0][1]
    assert len([e for e in events if e[0] == "keepout_stop"]) <= 3  # announced on a change, not every tick
    # it got close: within a few margins of the wall
    clearance = walled.keepout.clearance(last.q)
    assert 0 <= clearance < 0.02
    assert "keep-out zone 'wall'" in stopped[-1].reason
    # pulling back is free again, and says so (position mode: back to where it started)
    home_axes = (walled.fk_batch(q0[None])[0] - ctl.mapping.x_w) / ctl.mapping.k_p
    back_axes = home_axes if mode == "position" else [-1.0, 0.0, 0.0]
    _, _, back, _ = _drive(walled, back_axes, 60, mode=mode, controller=ctl)
    assert not back[-1].keepout
    assert any(c.event == "keepout_clear" for c in back)


@pytest.mark.parametrize("mode", ["position", "velocity"])
def test_limits_and_one_tick_reach_still_hold_when_stopped(walled, mode):
    q0 = np.radians([0.0, 60.0, -90.0])
    _, _, cmds, _ = _drive(walled, [1.0, 0.0, -0.3], 80, mode=mode, q0=q0)
    q_prev = q0
    for cmd in cmds:
        assert walled.within_limits(cmd.q)
        assert np.all(np.abs(cmd.qdot) <= walled.velocity_limit * (1 + 1e-9))
        if mode == "position":
            assert np.all(np.abs(cmd.q - q_prev) <= walled.velocity_limit * DT * (1 + 1e-9))
        q_prev = np.array(cmd.q)


def test_a_start_inside_may_only_get_out():
    # a deep block from x = 0.7 to 2.0: the straight arm's tip reaches 0.3 m into it
    robot = three_joint('<keepout name="block" type="box" xyz="1.35 0 0.4" size="1.3 2 2"/>')
    guard = KeepOutGuard(robot)
    ko = robot.keepout
    part = np.radians([0.0, 30.0, 0.0])  # the tip at x = 0.87: 0.17 m in
    assert ko.hits(part) == ("block",)
    # lifting further (less deep) is allowed in full, and says where it started
    v = guard.check(part, np.radians([0.0, 50.0, 0.0]))
    assert not v.stopped and v.s == 1.0 and v.inside == ("block",)
    # lowering to straight (deeper) is stopped at once: at most one sample's worth of the step is taken
    v = guard.check(part, np.zeros(3))
    assert v.stopped and v.zone == "block" and v.s < 0.01
    assert "inside keep-out zone(s) block" in v.message
    pen = ko.penetration_batch(np.stack([part, v.q]), margin=guard.margin)
    assert pen[1] <= pen[0] + 1e-6


def test_the_controller_drives_a_robot_out_of_a_zone_it_started_in(walled):
    inside = np.radians([0.0, -10.0, 0.0])
    assert walled.keepout.hits(inside) == ("wall",)
    # pulling the tool back (-x) brings the arm out of the wall; every step is allowed or stops short
    ctl, act, cmds, last = _drive(walled, [-1.0, 0.0, 0.5], 80, mode="velocity", q0=inside)
    assert walled.keepout.hits(last.q) == ()
    pens = walled.keepout.penetration_batch(np.array([c.q for c in cmds]))
    assert np.all(np.diff(pens) <= 1e-6)


def test_no_zones_no_change():
    plain = three_joint("")
    ctl = Controller(plain, _solver(plain))
    assert not ctl.keep_out
    _, _, cmds, _ = _drive(plain, [1.0, 0.0, -0.3], 20, q0=np.radians([0.0, 60.0, -90.0]), controller=ctl)
    assert all(c.keepout is None and c.event is None for c in cmds)


def test_the_winch_stops_the_hook_at_a_hook_zone():
    from importlib import resources

    xml = (resources.files("dhkit.robots") / "knuckle.xml").read_text().replace(
        "</robot>", '<keepout name="sea" type="halfspace" xyz="0 0 -10" normal="0 0 1" applies="hook"/></robot>')
    crane = robot_from_string(xml)
    ctl = Controller(crane, "dls", mode="velocity", chain="end_effector")
    act = SimulatedActuators(crane, q0=crane.home, q_sub0=np.array([5.0]))
    hits = []
    for _ in range(900):  # the winch pays out (axis 2 up = rope longer) at full speed, 1 m/s
        cmd = ctl.step(ControlInput(np.array([0.0, 0.0, 1.0])), act.theta, DT, theta_sub_a=act.theta_sub)
        act.step(cmd, DT)
        hits.append(crane.keepout.hits(cmd.q, q_sub=cmd.q_sub))
        if cmd.keepout:
            break
    assert cmd.keepout == "sea" and not any(hits)
    assert 0 <= crane.keepout.clearance(cmd.q, q_sub=cmd.q_sub) < 0.05
    # the hook's bottom is at the sea, i.e. the rope long enough
    assert cmd.q_sub[0] > 15.0


def test_at_sea_the_vessel_zones_stay_fixed_in_the_base_frame():
    from dhkit.control.compensation import Compensator
    from dhkit.sea.vessel import VesselState

    crane = dhkit.load_robot("knuckle")
    ctl = Controller(crane, "dls", mode="position")
    ctl.set_compensation(Compensator(crane, "tip"))
    # the operator asks for a point low over the deck while the vessel heaves up 2 m: the compensated target
    # goes 2 m lower in the base frame, into the deck; the stage stops the jib at the deck
    ctl.receive_vessel(VesselState(0.0, np.array([0.0, 0.0, 2.0, 0.0, 0.0, 0.0]), np.zeros(6)))
    act = SimulatedActuators(crane, q0=crane.home)
    cmds = []
    for _ in range(400):
        ctl.receive_vessel(VesselState(0.0, np.array([0.0, 0.0, 2.0, 0.0, 0.0, 0.0]), np.zeros(6)))
        cmd = ctl.step(ControlInput(np.array([0.0, 0.0, -1.0])), act.theta, DT)
        act.step(cmd, DT)
        cmds.append(cmd)
    # cut at the deck, or (the crane brakes at its acceleration limits) slowed to brake before it in time
    assert any(c.keepout == "deck" or "keep-out zone 'deck'" in c.reason for c in cmds)
    assert all(crane.keepout.hits(c.q) == () for c in cmds)


def test_the_zone_travels_in_the_command_message(walled):
    from dhkit.net import codec
    from dhkit.net import protocol as proto

    q0 = np.radians([0.0, 60.0, -90.0])
    _, _, cmds, _ = _drive(walled, [1.0, 0.0, -0.3], 150, q0=q0)
    cut = next(c for c in cmds if c.keepout)
    msg = codec.decode_line(codec.encode(proto.command_message(cut, seq=1, input_seq=None, state_seq=None)))
    assert msg["keepout"] == "wall" and proto.command_from_message(msg).keepout == "wall"
    free = proto.command_message(cmds[0], seq=2, input_seq=None, state_seq=None)
    assert "keepout" not in free and proto.command_from_message(free).keepout is None
