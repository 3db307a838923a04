"""The at-sea stages after the solver: the arm shaped within its acceleration limits, the winch's heave compensation.

Both use the controller's :class:`~dhkit.control.compensation.Compensator` (``set_compensation``); without
one they hand the tick on unchanged. What the joints are commanded at sea is what they can do: the arm's
step within the speed AND acceleration limits (:class:`~dhkit.control.compensation.LimitShaper`), and the
winch, shaped the same way, holds the hook against where the arm will really be at the end of the tick.
"""

from __future__ import annotations

import numpy as np

from dhkit.control.stages import CompensatorStage, Setup
from dhkit.control.tick import Tick, join


class SeaShapingStage(CompensatorStage):
    """The arm's command within its joints' speed and acceleration limits (:meth:`Compensator.shape_arm
    <dhkit.control.compensation.Compensator.shape_arm>`): position mode tracks what the guard chose from the
    last command, velocity mode follows the commanded velocity from the measured joints (a released stick
    brakes). A hold is not shaped: the dead man stops at the last command at once, and the next shaped command
    starts again from rest. State: ``last_seq``, the command the shaper last shaped (it goes on from there
    only if no other command came between), and the compensator's arm shaper."""

    name = "sea_shaping"

    def __init__(self, setup: Setup):
        super().__init__(setup)
        self.last_seq = -1

    def reset(self) -> None:
        self.last_seq = -1
        super().reset()

    def run(self, tick: Tick) -> Tick:
        comp = self.setup.compensation
        if comp is None or tick.source == "hold":
            return tick
        fresh = self.last_seq == tick.seq - 1  # no hold (or other command) since the last shaped one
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
    command). State: the compensator's winch shaper, its gains and counters."""

    name = "winch"

    def run(self, tick: Tick) -> Tick:
        comp = self.setup.compensation
        if comp is None or tick.source == "hold":
            return tick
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


__all__ = ["SeaShapingStage", "WinchStage"]
