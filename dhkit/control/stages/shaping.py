"""The shaping stage on fixed ground: a robot with jerk limits commanded within its speed, acceleration and jerk.

Runs after ``speed`` and ``sub_chain`` (which say where the joints should go: the guard's choice at the speed
it allows, the sub-chain's axes) and before ``keep_out`` (which may only shorten what leaves). At sea it hands
the tick on: there ``sea_shaping`` and ``winch`` shape with the compensator's shapers, jerk shapers on such a
robot (:meth:`~dhkit.control.stages.sea.SeaShapingStage.attach`), so one tick is never shaped twice. A robot
without jerk limits is not touched (its commands are as before: the speed stage's step).
"""

from __future__ import annotations

import numpy as np

from dhkit.control.jerk import brake, continue_from, jerk_shapers
from dhkit.control.stages import Setup, SetupStage
from dhkit.control.tick import Tick


class ShapingStage(SetupStage):
    """Arm and sub-chain through :class:`~dhkit.control.jerk.JerkShaper`: position mode to the guard's choice
    (``wanted``, at its ``speed_limit``) and the sub-chain's axes' target from the last command, stopping on
    it without overshoot; velocity mode to the commanded velocity from the measured joints; a hold (and an
    arm or sub-chain held) brakes to rest within the limits from the last command. State: ``last_seq`` (the
    shapers go on only from the command just before; after a reset or sync they start from rest) and the
    two shapers' (``arm``, ``sub``: None without jerk limits)."""

    name = "shaping"

    def __init__(self, setup: Setup):
        super().__init__(setup)
        self.arm, self.sub = jerk_shapers(setup.robot)
        self.last_seq = -1

    def reset(self) -> None:
        self.last_seq = -1
        for shaper in (self.arm, self.sub):
            if shaper is not None:
                shaper.reset()

    def run(self, tick: Tick) -> Tick:
        if self.arm is None or self.setup.compensation is not None:
            return tick
        if self.last_seq != tick.seq - 1:
            self.reset()
        self.last_seq = tick.seq
        dt, velocity = tick.dt, tick.source == "input" and tick.mode == "velocity"
        if velocity:
            q, qdot = self.arm.follow(tick.theta_a, tick.qdot, dt)
        elif tick.wanted is not None:
            continue_from(self.arm, tick.q_last, dt)
            q, qdot = self.arm.track(tick.q_last, tick.wanted, dt, vmax=tick.speed_limit)
        else:
            q, qdot = brake(self.arm, tick.q_last, dt)
        changes = dict(q=q, qdot=qdot)
        if self.sub is not None and tick.q_sub is not None:
            if velocity:
                q_sub, qdot_sub = self.sub.follow(tick.sub_operator, tick.qdot_sub, dt)
            elif tick.sub_wanted is not None:
                continue_from(self.sub, tick.q_sub_last, dt)
                q_sub, qdot_sub = self.sub.track(tick.q_sub_last, tick.sub_wanted, dt)
            else:
                q_sub, qdot_sub = brake(self.sub, tick.q_sub_last, dt)
            changes.update(q_sub=q_sub, qdot_sub=qdot_sub, q_sub_operator=np.array(q_sub, dtype=float))
        return tick.replace(**changes)


__all__ = ["ShapingStage"]
