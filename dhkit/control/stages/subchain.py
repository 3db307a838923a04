"""The end-effector sub-chain's stage (the winch and the hook's joints): its command from the input.

Its joints follow their own axes (``ControlInput.sub``) and, with the chain ``end_effector``, the main
axes (``sub_axes``): in position mode to ``sub_center + sub_span * v`` at most one tick of their speed
limits from the last command, in velocity mode at ``sub_speed * v`` from the operator's measured joints
(at sea: the rope less the heave compensation), within the position limits. A hold keeps the last command
that left, at rest: at sea the compensated winch's (holding the operator's rope instead would jump the winch
by the whole compensation offset in one tick), while the operator's rope stays the operator's. No state (the
last command is the controller's memory).
"""

from __future__ import annotations

import numpy as np

from dhkit.control.stages import SetupStage
from dhkit.control.tick import Tick


class SubChainStage(SetupStage):
    name = "sub_chain"

    def run(self, tick: Tick) -> Tick:
        sub = self.setup.robot.end_effector
        if sub is None:
            return tick
        if tick.source == "hold":  # the last command that left: at sea, the compensated winch's, else the operator's
            at_sea = self.setup.compensation is not None and tick.winch_q_sub is not None
            q = (tick.winch_q_sub if at_sea else tick.q_sub_last).copy()
            return tick.replace(q_sub=q, qdot_sub=np.zeros(sub.n), q_sub_operator=tick.q_sub_last.copy())
        s, dt = tick.s, tick.dt
        driven = s.sub is not None or tick.chain == "end_effector"
        v = np.zeros(sub.n)
        if s.sub is not None:
            v[: min(sub.n, s.sub.size)] = s.sub[: sub.n]
        if tick.chain == "end_effector":
            v += np.array([s.axes[i] if i < s.axes.size else 0.0 for i in self.setup.sub_axes])
        v = np.clip(v, -1.0, 1.0)
        limit, mapping = sub.velocity_limit, self.setup.mapping
        if tick.mode == "position":
            last = tick.q_sub_last
            wanted = last if not driven else mapping.sub_center + mapping.sub_span * v
            step = np.clip(wanted - last, -limit * dt, limit * dt)
            q = np.clip(last + step, sub.lower, sub.upper)
            return tick.replace(q_sub=q, qdot_sub=(q - last) / dt, q_sub_operator=q,
                                sub_wanted=np.clip(wanted, sub.lower, sub.upper))
        qdot = np.clip(mapping.sub_speed * v, -limit, limit)
        q = np.clip(tick.sub_operator + qdot * dt, sub.lower, sub.upper)
        return tick.replace(q_sub=q, qdot_sub=(q - tick.sub_operator) / dt, q_sub_operator=q)


__all__ = ["SubChainStage"]
