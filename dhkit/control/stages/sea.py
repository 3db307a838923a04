"""The at-sea stages after the solver: the arm shaped within its acceleration (and jerk) limits, the winch's heave
compensation.

Both use the controller's :class:`~dhkit.control.compensation.Compensator` (``set_compensation``); without
one they hand the tick on unchanged. What the joints are commanded at sea is what they can do: the arm's
step within the speed AND acceleration limits (:class:`~dhkit.control.compensation.LimitShaper`), and the
winch, shaped the same way, holds the hook against where the arm will really be at the end of the tick. A
robot with jerk limits is shaped within them too: :meth:`SeaShapingStage.attach` gives the compensator
:class:`~dhkit.control.jerk.JerkShaper` s for its arm and winch, and a hold brakes within the limits.
"""

from __future__ import annotations

import numpy as np

from dhkit.control.jerk import JerkShaper, brake, jerk_shaper
from dhkit.control.stages import CompensatorStage, Setup
from dhkit.control.tick import Tick, join


def _jerk_limited(shaper) -> bool:
    return isinstance(shaper, JerkShaper)


class SeaShapingStage(CompensatorStage):
    """The arm's command within its joints' speed and acceleration limits (:meth:`Compensator.shape_arm
    <dhkit.control.compensation.Compensator.shape_arm>`): position mode tracks what the guard chose from the
    last command, velocity mode follows the commanded velocity from the measured joints (a released stick
    brakes). Without jerk limits a hold is not shaped: the dead man stops at the last command at once, and the
    next shaped command starts again from rest; with jerk limits a hold brakes to rest within them from the
    last command and the next command goes on from there. State: ``last_seq``, the command the shaper last
    shaped (it goes on from there only if no other command came between), and the compensator's arm shaper."""

    name = "sea_shaping"

    def __init__(self, setup: Setup):
        super().__init__(setup)
        self.last_seq = -1

    def reset(self) -> None:
        self.last_seq = -1
        super().reset()

    def attach(self, compensator) -> None:
        """A new compensator (or None): the shaper starts again; a robot with jerk limits gets jerk shapers for
        the compensator's arm and winch (what it plans with, its authority's speed and acceleration, is the
        same)."""
        self.last_seq = -1
        robot = self.setup.robot
        if compensator is not None and robot.jerk_limited:
            compensator.arm_shaper = jerk_shaper(robot)
            if compensator.winch_shaper is not None:
                compensator.winch_shaper = jerk_shaper(robot.end_effector, slice(0, 1))  # the winch: its first joint

    def run(self, tick: Tick) -> Tick:
        comp = self.setup.compensation
        if comp is None:
            return tick
        fresh = self.last_seq == tick.seq - 1  # no hold (or other command) since the last shaped one
        if tick.source == "hold":
            if not _jerk_limited(comp.arm_shaper):
                return tick
            if not fresh:
                comp.arm_shaper.reset()
            self.last_seq = tick.seq
            q, qdot = brake(comp.arm_shaper, tick.q_last, tick.dt)
            return tick.replace(q=q, qdot=qdot, shaped_fresh=fresh)
        self.last_seq = tick.seq
        q, qdot = comp.shape_arm(tick.q, tick.qdot, tick.q_last, tick.theta_a, tick.mode, tick.dt,
                                 wanted=tick.wanted, speed_limit=tick.speed_limit, fresh=fresh)
        return tick.replace(q=q, qdot=qdot, shaped_fresh=fresh)


class WinchStage(CompensatorStage):
    """Heave compensation on the winch (the sub-chain's first joint), within its limits, and the compensator's
    status and book-keeping.

    The winch holds the hook against where the arm will be at the end of the tick: the shaped command (which
    the joints can follow) plus the tracking error measured now, so it also takes up the vertical motion the
    arm's own limits leave over. It starts from the last compensated winch command (the controller's memory,
    ``tick.winch_q_sub``; velocity mode and the first tick: the measured rope). A stale or missing MRU is
    said in the tick's reason. A hold is not compensated (the sub-chain stage holds the last compensated winch
    command; with jerk limits the winch brakes to rest from it within them). State: the compensator's winch
    shaper, its gains and counters."""

    name = "winch"

    def run(self, tick: Tick) -> Tick:
        comp = self.setup.compensation
        if comp is None:
            return tick
        if tick.source == "hold":
            return self._hold(tick, comp)
        robot, now, dt = self.setup.robot, tick.t, tick.dt
        sub = robot.end_effector
        changes = {}
        if sub is not None and tick.q_sub is not None:
            rope_op = float(tick.q_sub[0])
            arm_next = np.array(tick.q, dtype=float)
            if tick.mode == "position":  # where the arm will be: the command plus the tracking error now
                arm_next = robot.clamp(arm_next + (tick.theta_a - tick.q_last))
            wanted = comp.winch(rope_op, arm_next, now, dt)
            last = tick.winch_q_sub
            ref = tick.sub_actual if tick.mode == "velocity" or last is None else last
            q_sub, qdot_sub = np.array(tick.q_sub, dtype=float), np.array(tick.qdot_sub, dtype=float)
            q_sub[0], qdot_sub[0] = comp.shape_winch(float(ref[0]), wanted, dt,
                                                     fresh=tick.shaped_fresh and last is not None)
            changes.update(q_sub=q_sub, qdot_sub=qdot_sub, winch_offset=float(q_sub[0] - rope_op),
                           winch_q_sub=q_sub)  # what was really applied
        status = comp.status(now)
        if status.state in ("stale", "waiting"):  # the operator must hear it, whatever else the tick says
            changes["reason"] = join(tick.reason, status.message)
        tick = tick.replace(**changes)
        comp.count(tick, robot.velocity_limit, None if sub is None else sub.velocity_limit, now,
                   getattr(robot, "acceleration_limit", None))
        return tick

    def _hold(self, tick: Tick, comp) -> Tick:
        """A hold: a jerk-limited winch brakes from its last command (else it holds it: the sub-chain stage's)."""
        shaper = comp.winch_shaper
        if not _jerk_limited(shaper) or tick.q_sub is None or tick.winch_q_sub is None:
            return tick
        if not tick.shaped_fresh:
            shaper.reset()
        rope, rate = brake(shaper, np.asarray(tick.winch_q_sub[:1], dtype=float), tick.dt)
        q_sub, qdot_sub = np.array(tick.q_sub, dtype=float), np.array(tick.qdot_sub, dtype=float)
        q_sub[0], qdot_sub[0] = float(rope[0]), float(rate[0])
        operator = tick.q_sub_operator if tick.q_sub_operator is not None else tick.q_sub_last
        return tick.replace(q_sub=q_sub, qdot_sub=qdot_sub, winch_q_sub=q_sub,
                            winch_offset=float(q_sub[0] - operator[0]))


__all__ = ["SeaShapingStage", "WinchStage"]
